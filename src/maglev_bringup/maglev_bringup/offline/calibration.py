"""The in-process half of the real-time calibration (``maglev launch --mode realtime``): the stages' time per block.

The graph's nodes call the same five stages once per block and code each block's message in and out
(``maglev_msgs_py.cdr``); :func:`block_time` times both here, in this process, on the machine as it is.
The transport's half is ``maglev_bringup.graph.capacity``.
"""
from __future__ import annotations

import time

import numpy as np

from maglev_msgs_py import cdr, contract

from .simulation import ClosedLoop

__all__ = ["block_time"]


def block_time(cfg: dict, blocks: int = 300) -> float:
    """Wall seconds per block of the five stages, as the nodes call them, plus coding their five messages.

    Parameters
    ----------
    cfg : dict
        The graph's configuration ({node: parameters}, config.load), block size and rate included.
    blocks : int
        Blocks timed (after 30 to warm up), from the default lift-off.

    Returns
    -------
    float
        s per block (the minimum of three runs of blocks/3).
    """
    loop = ClosedLoop(cfg)
    M = loop.stages.M
    codecs = [(cdr.JointStateCodec(contract.RAW_NAMES, M * 4), (np.zeros((M, 4)),)),
              (cdr.JointStateCodec(contract.CONDITIONED_NAMES, M * 7, 4, 1), (np.zeros((M, 7)), np.zeros(4), (1.0,))),
              *((cdr.JointStateCodec.for_spec(spec), (np.zeros(sum(spec.values())),))
                for spec in (contract.ESTIMATES_SPEC, contract.command_spec("v"), contract.CURRENTS_SPEC))]
    for _ in range(30):
        loop.step()
    n = max(1, blocks // 3)
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for k in range(n):
            loop.step()
            for codec, args in codecs:
                codec.decode(codec.encode(k, *args))
        best = min(best, (time.perf_counter() - t0) / n)
    return best

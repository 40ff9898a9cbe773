"""Which applied inputs each block of measurements saw: the estimator's pairing of two streams.

Block k of conditioned samples (stamp t_k, its newest sample) was measured while the
plate held the currents the allocator computed at the previous control instant,
t_k - M/f_s. The estimators must run on those inputs (as realised: the allocator's
``applied`` of every input choice), so that every law's estimates stay consistent.

- lockstep: each block waits for the currents message stamped t_k - M/f_s; the
  in-process simulator (``ClosedLoop.step``) pairs them the same way, so the graph
  computes the same numbers;
- real time: the latest currents (what the plate holds), never waiting;
- the first block, and the first after a :meth:`InputPairing.restart`, saw no input
  (the plate at rest, zeros).

A queued block that became obsolete while it waited (the plate moved on: a landing stepped on
without waiting) is dropped with :meth:`InputPairing.drop`, not paired.

If the inputs of a block never arrive (a lost currents message), :meth:`InputPairing.ready`
with ``force`` uses the latest ones, and the blocks after it do not wait again until
currents arrive.
"""
from __future__ import annotations

from collections import deque
from typing import Iterator

import numpy as np

__all__ = ["InputPairing"]

#: Applied inputs kept for blocks not yet arrived, in control periods.
KEEP_PERIODS = 4


class InputPairing:
    """The applied inputs of each block of measurements (see the module docstring).

    Parameters
    ----------
    period_ns : int
        The control period M / f_s, ns (stamps of consecutive blocks differ by it).
    lockstep : bool
        Pair by stamp (lockstep, sim time); else use the latest inputs (real time).

    Attributes
    ----------
    timeouts : int
        Blocks that were given the latest inputs because theirs did not arrive.
    """

    def __init__(self, period_ns: int, lockstep: bool):
        self.period = int(period_ns)
        self.lockstep = bool(lockstep)
        self.blocks: deque = deque()
        self.applied: dict[int, np.ndarray] = {}
        self.latest = np.zeros((4, 3))
        self.first = True
        self.lost = False
        self.timeouts = 0

    @property
    def waiting(self) -> bool:
        """True while a block waits for its inputs."""
        return bool(self.blocks)

    def restart(self) -> None:
        """The next block is a first block again (no input applied before it)."""
        self.first = True

    def drop(self, before: int) -> list[int]:
        """Remove the queued blocks stamped before `before` (ns): obsolete ones (maglev_control.stream).

        Parameters
        ----------
        before : int
            Blocks with a smaller stamp are dropped, ns.

        Returns
        -------
        list of int
            The stamps dropped, oldest first.
        """
        out = []
        while self.blocks and self.blocks[0][0] < before:
            out.append(self.blocks.popleft()[0])
        return out

    def add_block(self, stamp: int, data) -> None:
        """Queue block `stamp` (ns) with the data to hand back with its inputs."""
        self.blocks.append((int(stamp), data))

    def add_applied(self, stamp: int, applied: np.ndarray) -> None:
        """The applied inputs (4, 3) that the allocator computed at `stamp` (ns)."""
        self.applied[int(stamp)] = applied
        self.latest = applied
        self.lost = False

    def ready(self, force: bool = False) -> Iterator[tuple[int, object, np.ndarray, str]]:
        """The queued blocks whose inputs are known, oldest first.

        Parameters
        ----------
        force : bool
            The oldest block stops waiting and takes the latest inputs (its own are lost).

        Yields
        ------
        stamp : int
            The block's stamp, ns.
        data : object
            What :meth:`add_block` was given.
        applied : ndarray of shape (4, 3)
            The inputs the block saw.
        problem : str
            "" or why the latest inputs stand in for the block's own.
        """
        while self.blocks:
            stamp, data = self.blocks[0]
            problem = ""
            if self.first:
                applied = np.zeros((4, 3))
            elif self.lockstep:
                prev = stamp - self.period
                if prev in self.applied:
                    applied = self.applied.pop(prev)
                elif force or self.lost:
                    # waited once: the blocks after this one do not wait again until currents return
                    applied = self.latest
                    self.timeouts += 1
                    self.lost = True
                    problem = f"applied inputs for t={prev * 1e-9:.6f} s never arrived; used the latest"
                else:
                    return
            else:
                applied = self.latest
            self.blocks.popleft()
            force = False
            self.first = False
            if len(self.applied) > KEEP_PERIODS:
                for old in [s for s in self.applied if s < stamp - KEEP_PERIODS * self.period]:
                    del self.applied[old]
            yield stamp, data, applied, problem

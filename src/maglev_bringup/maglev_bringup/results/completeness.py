"""Whether a bag is whole: every block of the run on every block topic, or which topic misses which time span.

A lockstep run is a sequence of blocks, stamped with the newest sample's sim time, equally spaced by M/f_s; every
block topic (:data:`maglev_bringup.results.bag.BLOCK_TOPICS`: the raw and conditioned blocks, the estimates, the
commands, the currents, the plate's truth, and /clock every ``clock_every`` blocks) carries one message per block.
:func:`check_blocks` reads the stamps of those topics (raw CDR, no deserialisation) and reports, per topic, the
spans of the run's block sequence it misses:

- the sequence runs from the first to the newest block stamp of any block topic (and, given ``until_ns``, to
  the end of the run: an experiment's duration), spaced by the block period (the smallest median spacing of
  the topics);
- a topic misses the blocks between two of its stamps further apart than its own spacing, and those before
  its first and after its last stamp within the sequence;
- the recorder's own counts (custom_data ``maglev.blocks`` of metadata.yaml, :meth:`BagWriter.blocks_summary`)
  must match the file's, and the samples DDS reported lost must be none.

A block sent twice (the plate republishes a block whose answer is late) counts once. No rclpy here.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from maglev_msgs_py import cdr, contract

from ..errors import BagError
from .bag import BLOCK_TOPICS, BLOCKS_KEY, bag_custom, bag_info, read_raw


@dataclass(frozen=True)
class Gap:
    """Blocks a topic misses: from the block stamped `first_ns` to the one stamped `last_ns` (both missing).

    Parameters
    ----------
    topic : str
        The block topic.
    first_ns, last_ns : int
        Stamps of the first and the last missing block, ns.
    blocks : int
        How many blocks are missing.
    """

    topic: str
    first_ns: int
    last_ns: int
    blocks: int

    def line(self) -> str:
        """The gap in one line: topic, time span (s) and number of blocks."""
        span = (f"t={_s(self.first_ns)} s" if self.blocks == 1
                else f"t={_s(self.first_ns)} to {_s(self.last_ns)} s")
        return f"{self.topic} misses {self.blocks} block{'s' if self.blocks != 1 else ''}, {span}"


@dataclass
class BlockCheck:
    """The result of :func:`check_blocks`.

    Parameters
    ----------
    path : str
        The bag.
    period_ns : int
        The block period M/f_s, ns (0 when the bag has no block topic with two blocks).
    first_ns, last_ns : int
        The first and the last block stamp of the run's sequence, ns.
    blocks : dict
        ``{topic: distinct block stamps in the bag}``.
    gaps : list of Gap
        What is missing, per topic and span.
    problems : list of str
        Other reasons the bag is not whole (counts that do not match the recorder's, losses DDS reported).
    """

    path: str
    period_ns: int = 0
    first_ns: int = 0
    last_ns: int = 0
    blocks: dict = field(default_factory=dict)
    gaps: list = field(default_factory=list)
    problems: list = field(default_factory=list)

    @property
    def whole(self) -> bool:
        """True when nothing is missing."""
        return not self.gaps and not self.problems

    def lines(self) -> list[str]:
        """One line per gap and problem (none when whole)."""
        return [g.line() for g in self.gaps] + list(self.problems)

    def summary(self) -> str:
        """One line: whole (how many blocks from when to when), or incomplete and what is missing first."""
        n = int(round((self.last_ns - self.first_ns) / self.period_ns)) + 1 if self.period_ns else 0
        if self.whole:
            return (f"whole: {n} blocks on each of {len(self.blocks)} block topics, t={_s(self.first_ns)} to "
                    f"{_s(self.last_ns)} s")
        more = len(self.lines()) - 1
        return f"INCOMPLETE: {self.lines()[0]}" + (f" (and {more} more)" if more else "")


def _s(ns: int) -> str:
    return f"{ns * 1e-9:.6f}"


def _spacing(stamps: np.ndarray) -> int:
    d = np.diff(stamps)
    return int(np.median(d)) if d.size else 0


def check_stamps(stamps: dict, until_ns: int | None = None, recorded: dict | None = None,
                 path: str = "") -> BlockCheck:
    """Whether the block stamps of each topic cover the run's block sequence (the pure part of check_blocks).

    Parameters
    ----------
    stamps : dict
        ``{topic: list of block stamps, ns}`` as found in the bag (repeats allowed).
    until_ns : int, optional
        The end of the run, ns (an experiment's duration): its last block's stamp, the newest sample, lies
        within one block period before it (one sample before it at M = 1).
    recorded : dict, optional
        The recorder's counts, ``{topic: {"count", "first_ns", "last_ns", "lost"}}`` (custom_data maglev.blocks).
    path : str
        The bag's name for the messages.

    Returns
    -------
    BlockCheck
    """
    out = BlockCheck(path=path)
    arrays = {t: np.unique(np.fromiter(v, dtype=np.int64)) for t, v in stamps.items()}
    arrays = {t: a for t, a in arrays.items() if a.size}
    out.blocks = {t: int(a.size) for t, a in arrays.items()}
    for topic, rec in sorted((recorded or {}).items()):
        if rec.get("lost"):
            out.problems.append(f"{topic}: DDS reported {rec['lost']} sample(s) lost while recording")
        if topic not in stamps and rec.get("count"):
            out.problems.append(f"{topic}: the recorder wrote {rec['count']} messages, the bag has none")
    if not arrays:
        return out
    spacings = {t: _spacing(a) for t, a in arrays.items()}
    period = min((s for t, s in spacings.items() if s > 0 and t != contract.CLOCK), default=0) or \
        min((s for s in spacings.values() if s > 0), default=0)
    first = min(int(a[0]) for a in arrays.values())
    last = max(int(a[-1]) for a in arrays.values())
    if until_ns is not None and period and last < until_ns - period:
        last += int(np.ceil((until_ns - period - last) / period)) * period
    out.period_ns, out.first_ns, out.last_ns = period, first, last
    if not period:
        return out
    for topic, a in sorted(arrays.items()):
        step = max(spacings[topic], period) if topic == contract.CLOCK else period
        tol = step // 2
        edges = np.concatenate(([first - step], a, [last + step]))
        d = np.diff(edges)
        for i in np.flatnonzero(d > step + tol):
            lo, hi = int(edges[i]) + step, int(edges[i + 1]) - step
            if i == 0:
                lo = first  # missing from the start of the sequence
            if i == len(d) - 1:
                hi = last
            n = int(round((hi - lo) / step)) + 1
            if n > 0 and hi >= lo:
                out.gaps.append(Gap(topic, lo, hi, n))
        rec = (recorded or {}).get(topic)
        file_count = len(stamps[topic])
        if rec is not None and int(rec.get("count", file_count)) != file_count:
            out.problems.append(f"{topic}: the recorder wrote {rec['count']} messages, the bag has {file_count}")
    return out


def check_blocks(path: str | Path, until_ns: int | None = None) -> BlockCheck:
    """Whether the bag at `path` holds every block of its run on every block topic it records (see the module
    docstring); until_ns: the run lasts at least to this stamp, ns. BagError for a bag that cannot be read."""
    info = bag_info(path)
    topics = [t for t in BLOCK_TOPICS if t in info]
    stamps: dict[str, list] = {t: [] for t in topics}
    for topic, _, data in read_raw(path, topics):
        s = cdr.leading_stamp(data)
        if s is None:
            raise BagError(f"bag {path}: a message on {topic} is not little-endian CDR")
        stamps[topic].append(s)
    recorded = None
    text = bag_custom(path).get(BLOCKS_KEY)
    if text:
        try:
            recorded = json.loads(text)
        except ValueError:
            raise BagError(f"bag {path}: custom_data {BLOCKS_KEY} is not JSON") from None
    return check_stamps(stamps, until_ns, recorded, str(path))

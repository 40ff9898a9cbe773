"""The blocks a node takes: lost, repeated and reordered blocks, and the backlog rule.

Consecutive blocks are stamped exactly M / f_s apart (the newest sample's time), so the stamps alone
tell a node what it missed. :class:`StreamCheck` keeps that bookkeeping for every node of the
control side, and the node's last answer, which it sends again when the plate republishes a block.

The backlog rule
    A block is *obsolete* once the plate has moved past it: its stamp is older than ``newest -
    horizon``, where ``newest`` is the stamp of the newest block the node knows the plate has
    published (:meth:`StreamCheck.accept`).

    - lockstep: ``newest`` is the node's sim clock, the newest stamp the node has received
      (``maglev_msgs_py.node_tools.BlockClock``: the nodes take sim time from the blocks, not from
      ``/clock``), and the horizon is 0. The plate publishes block k+1 only once block k was
      answered, or while it lands after a trip; so a block older than one the node has received is
      one the plate no longer waits for, and its answer could only be ignored ("repeated or late").
      The blocks the plate steps while it lands reach a node in order and are answered (the plate,
      disarmed, ignores the answers); after the re-arm the estimator and the controller drop those
      still queued (``maglev_control.liftoff.DriverWatch``: the driver's status names the last block
      before the re-arm).
    - real time: no horizon (None). There a node's queue keeps only the newest blocks
      (``qos.DATA_REALTIME``, 100 blocks: latest wins) and the controller's ``max_age`` marks stale
      estimates; the stamps carry the simulated plate's own lag when its timer falls behind, so a
      node cannot tell from them how long a block waited in its queue.

    An obsolete block is dropped: not processed, not answered, not answered again; it is counted
    (``dropped_blocks``) and reported. Blocks a node never received because the node before it
    dropped them are counted as ``skipped_blocks`` (not lost: they were obsolete). After a stall
    (a debugger, a loaded machine, a landing that stepped on without waiting) a node therefore
    works through its queue at the cost of a stamp comparison per block and answers the block the
    plate waits for. The block after dropped, skipped or lost ones starts a new stretch
    (:attr:`StreamCheck.gap`): the stages restart from its measurements.

A node's answers also go to their decimated copy (:attr:`StreamCheck.copy`, a
maglev_msgs_py.decimate.DecimatedCopy) when it has one: what a live view takes.
"""
from __future__ import annotations

__all__ = ["StreamCheck"]

NS_PER_S = 1_000_000_000


def _t(ns: int) -> str:
    return f"{ns / NS_PER_S:.6f}"


class StreamCheck:
    """Stream bookkeeping of one node's input: lost, repeated, reordered and obsolete blocks.

    Parameters
    ----------
    fs : float
        Sample rate f_s, Hz.
    M : int
        Samples per block; consecutive stamps differ by M / f_s.
    horizon : float or None
        Seconds a block may be older than the newest one known before it is obsolete (0 in
        lockstep, ``max_age`` in real time); None: no backlog rule.

    Attributes
    ----------
    lost, skipped, dropped, repeated, reordered, resent : int
        Blocks missing that the plate may still have waited for; missing because they were already
        obsolete (a node before this one dropped them); dropped here as obsolete; repeats ignored;
        out-of-order blocks ignored; answers sent again.
    gap : bool
        The block just accepted follows dropped, skipped or lost blocks.
    last_problem : str
        The last thing that went wrong, in one line ("" before the first).
    copy : DecimatedCopy or None
        Where :meth:`publish` also offers each answer (contract.DECIMATED); None: nowhere.
    """

    def __init__(self, fs: float, M: int, horizon: float | None = None):
        self.period = int(round(M * NS_PER_S / fs))
        self.horizon_ns = None if horizon is None else int(round(horizon * NS_PER_S))
        self.last: int | None = None
        self.lost = self.skipped = self.dropped = self.repeated = self.reordered = self.resent = 0
        self.gap = False
        self.last_problem = ""
        self._answer = None  # (stamp, message) last published
        self._after_drop = False  # blocks were dropped since the last accepted one
        self._dropped_now = False  # the block just seen was dropped as obsolete
        self.copy = None

    def set_horizon(self, horizon: float | None) -> None:
        """A new horizon, s (None: no backlog rule)."""
        self.horizon_ns = None if horizon is None else int(round(horizon * NS_PER_S))

    def obsolete(self, stamp: int, newest: int | None) -> bool:
        """True if block `stamp` (ns) is older than ``newest - horizon`` (ns): the plate has moved past it."""
        return self.horizon_ns is not None and newest is not None and stamp < newest - self.horizon_ns

    def publish(self, stamp: int, publisher, message) -> None:
        """Publish the answer to block `stamp` and remember it (and offer it to :attr:`copy`)."""
        publisher.publish(message)
        self._answer = (stamp, message)
        if self.copy is not None:
            self.copy.offer(stamp, message)

    def resend(self, stamp: int, publisher) -> bool:
        """A repeat of block `stamp`: publish its answer again if this node has one and the block is not
        obsolete (True)."""
        if self._dropped_now or self._answer is None or self._answer[0] != stamp:
            return False
        publisher.publish(self._answer[1])
        self.resent += 1
        self.last_problem = f"repeated block t={_t(stamp)} s: answer sent again"
        return True

    def drop(self, stamp: int, why: str, n: int = 1, gap: bool = True) -> None:
        """Count `n` blocks up to `stamp` (ns) as dropped here, because `why`.

        `gap`: the next block accepted follows the dropped ones (its :attr:`gap` is then True); False
        when blocks queued after them were accepted already.
        """
        if n <= 0:
            return
        self.dropped += n
        self._after_drop = self._after_drop or gap
        if self.last is None or stamp > self.last:
            self.last = stamp
        self.last_problem = f"dropped {self.dropped} obsolete block(s) in all, the last t={_t(stamp)} s ({why})"

    def accept(self, stamp: int, newest: int | None = None) -> bool:
        """True if block `stamp` (ns) is new and should be processed; counts what is wrong otherwise.

        Parameters
        ----------
        stamp : int
            The block's stamp, ns.
        newest : int, optional
            The stamp of the newest block the node knows the plate has published, ns (lockstep:
            the sim clock; real time: the wall clock); a block older than ``newest - horizon`` is
            dropped as obsolete (see the module docstring).

        Returns
        -------
        bool
            True for a block to process; False for a repeat (answer it again with
            :meth:`resend`), a block out of order or an obsolete block (dropped; :meth:`resend`
            then does nothing).
        """
        self.gap = False
        self._dropped_now = self.obsolete(stamp, newest)
        if self._dropped_now:
            self.drop(stamp, f"the plate is at t={_t(newest)} s")
            return False
        if self.last is None:
            self.last = stamp
            return True
        d = stamp - self.last
        if d == self.period:
            self.last = stamp
            self.gap, self._after_drop = self._after_drop, False
            return True
        if d == 0:
            self.repeated += 1
            self.last_problem = f"repeated block t={_t(stamp)} s ignored"
            return False
        if d < 0:
            self.reordered += 1
            self.last_problem = f"out-of-order block t={_t(stamp)} s ignored"
            return False
        missing = d // self.period - 1 if d % self.period == 0 else 1
        # blocks before this one that were obsolete by now: a node upstream dropped them
        first_missing = self.last + self.period
        if self.obsolete(first_missing, newest):
            self.skipped += missing
            self.last_problem = (f"{missing} obsolete block(s) skipped before t={_t(stamp)} s "
                                 "(dropped upstream)")
        else:
            self.lost += missing
            self.last_problem = f"{max(1, missing)} block(s) lost before t={_t(stamp)} s"
        self.last = stamp
        self.gap, self._after_drop = True, False
        return True

    def values(self) -> dict:
        """The counters as /diagnostics shows them."""
        return {"lost_blocks": self.lost, "skipped_blocks": self.skipped, "dropped_blocks": self.dropped,
                "repeated_blocks": self.repeated, "reordered_blocks": self.reordered, "answers_resent": self.resent}

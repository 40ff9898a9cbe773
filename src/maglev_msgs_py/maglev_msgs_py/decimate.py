"""Decimation by stamps: the live view's rate, and the graph's decimated copies of its data topics.

:class:`Decimator` keeps the first message of every 1/rate s of stamps (the data's own time
base, sim time in lockstep), so every node that sees the same stamps keeps the same ones.
:class:`DecimatedCopy` is what a publishing node holds for one topic of
:data:`~maglev_msgs_py.contract.DECIMATED`: it sends the kept messages' bytes once more, in a batch
per :data:`~maglev_msgs_py.contract.DECIMATED_BATCH_S` of stamps, to the copy's topic, and only
while something subscribes to it. No rclpy: the publisher is any object with ``publish(bytes)``
and ``get_subscription_count()``.
"""
from __future__ import annotations

import math

from . import cdr, contract

__all__ = ["Decimator", "DecimatedCopy"]


class Decimator:
    """Keeps one message per 1/rate s of stamps.

    Parameters
    ----------
    rate : float
        Hz; 0 keeps every message.

    Raises
    ------
    ValueError
        For a negative, NaN or infinite rate.

    Notes
    -----
    A message is kept when its stamp falls into a later bin of width 1/rate than the last kept one, so
    the kept messages average `rate` per second of stamps whatever the control rate. A stamp that goes
    back (a new run, a restarted plate) starts over.
    """

    def __init__(self, rate: float):
        if not (rate >= 0 and math.isfinite(rate)):
            raise ValueError(f"rate must be a finite number >= 0 Hz, not {rate!r}")
        self.period_ns = int(round(contract.NS_PER_S / rate)) if rate > 0 else 0
        self._bin = None

    def keep(self, stamp_ns: int) -> bool:
        """Whether the message stamped `stamp_ns` (ns) is kept."""
        if not self.period_ns:
            return True
        b = stamp_ns // self.period_ns
        if b == self._bin:
            return False
        self._bin = b
        return True


class DecimatedCopy:
    """The decimated copy of one data topic (contract.DECIMATED): its kept messages, sent in batches.

    Parameters
    ----------
    publisher
        The copy's publisher (std_msgs/UInt8MultiArray, qos.DECIMATED): ``publish(bytes)``,
        ``get_subscription_count()``.
    rate : float
        Hz of stamps at which messages are kept (default contract.DECIMATED_RATE_HZ).
    batch : float
        s of stamps per batch (default contract.DECIMATED_BATCH_S); 0 sends each kept message alone.

    Notes
    -----
    A message to a subscriber in another process costs its publisher a send (about 50 us on the shared 2-core VM,
    a tenth of a lockstep step: docs/graph.md), so the kept messages of each `batch` s of stamps go out as one
    message (:func:`maglev_msgs_py.cdr.batch_bytes`), when the first kept message of the next batch comes (bins of
    the stamps, as :class:`Decimator`'s; a stamp that goes back starts a new batch). The middleware is asked once
    per batch whether anyone listens; nothing is kept, and nothing needs encoding, while no one does (:meth:`due`).
    A batch waits for the next one's first message: while the graph stands still its last batch is held.
    """

    def __init__(self, publisher, rate: float = contract.DECIMATED_RATE_HZ, batch: float = contract.DECIMATED_BATCH_S):
        if not (batch >= 0 and math.isfinite(batch)):
            raise ValueError(f"batch must be a finite number >= 0 s, not {batch!r}")
        self.publisher = publisher
        self.decimator = Decimator(rate)
        self.batch_ns = int(round(batch * contract.NS_PER_S))
        self.sent = 0  #: messages sent
        self.batches = 0  #: batches sent
        self._bin = None  # the batch bin of the messages held
        self._listened = False
        self._held: list[bytes] = []

    def due(self, stamp_ns: int) -> bool:
        """Whether the message stamped `stamp_ns` goes to the copy (then :meth:`send` it): a new bin of stamps, and
        a subscriber at the start of its batch."""
        if not self.decimator.keep(stamp_ns):
            return False
        b = stamp_ns // self.batch_ns if self.batch_ns else stamp_ns
        if b != self._bin:
            self.flush()
            self._bin = b
            self._listened = self.publisher.get_subscription_count() > 0
        return self._listened

    def send(self, message: bytes) -> None:
        """Add `message` (the original's CDR bytes) to the batch; a batch of one message goes at once (`batch` 0)."""
        self._held.append(message)
        if not self.batch_ns:
            self.flush()

    def flush(self) -> None:
        """Publish the messages held as one batch (nothing when none is held)."""
        if self._held:
            self.publisher.publish(cdr.batch_bytes(self._held))
            self.sent += len(self._held)
            self.batches += 1
            self._held = []

    def offer(self, stamp_ns: int, message: bytes) -> None:
        """Send `message` if it is :meth:`due`."""
        if self.due(stamp_ns):
            self.send(message)

"""Decimation by stamps: the live view's rate, and the graph's decimated copies of its data topics.

:class:`Decimator` keeps the first message of every 1/rate s of stamps (the data's own time
base, sim time in lockstep), so every node that sees the same stamps keeps the same ones.
:class:`DecimatedCopy` is what a publishing node holds for one topic of
:data:`~maglev_msgs_py.contract.DECIMATED`: it sends a kept message's bytes once more, to the
copy's topic, and only while something subscribes to it. No rclpy: the publisher is any object
with ``publish(message)`` and ``get_subscription_count()``.
"""
from __future__ import annotations

import math

from . import contract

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
    """The decimated copy of one data topic (contract.DECIMATED), at contract.DECIMATED_RATE_HZ.

    Parameters
    ----------
    publisher
        The copy's publisher (qos.DECIMATED): ``publish(message)``, ``get_subscription_count()``.
    rate : float
        Hz of stamps (default contract.DECIMATED_RATE_HZ).

    Notes
    -----
    Per message the cost is one integer division; a kept stamp asks the middleware once whether anyone
    listens. Nothing is sent, and nothing needs encoding, while no one does (:meth:`due`).
    """

    def __init__(self, publisher, rate: float = contract.DECIMATED_RATE_HZ):
        self.publisher = publisher
        self.decimator = Decimator(rate)
        self.sent = 0

    def due(self, stamp_ns: int) -> bool:
        """Whether the message stamped `stamp_ns` goes to the copy: a new bin of stamps, and a subscriber."""
        return self.decimator.keep(stamp_ns) and self.publisher.get_subscription_count() > 0

    def send(self, message) -> None:
        """Publish `message` (the original's bytes or message) on the copy's topic."""
        self.publisher.publish(message)
        self.sent += 1

    def offer(self, stamp_ns: int, message) -> None:
        """Send `message` if it is :meth:`due`."""
        if self.due(stamp_ns):
            self.send(message)

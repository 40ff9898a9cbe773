"""Decimation by stamps (maglev_msgs_py.decimate): the view's rate and the graph's decimated copies.

The copies on a real graph are tested in tests/test_view.py (the view takes them at its default rate) and
tests/test_recorder*.py (a bag has the originals, not the copies).
"""
from __future__ import annotations

import pytest

from maglev_msgs_py import contract
from maglev_msgs_py.decimate import DecimatedCopy, Decimator


def test_decimator_keeps_one_message_per_period_of_stamps():
    d = Decimator(250.0)
    kept = [n for n in range(4000) if d.keep(n * 1_000_000)]  # 4 s of 1 kHz stamps
    assert len(kept) == 1000 and kept[:3] == [0, 4, 8]
    assert d.keep(0)  # stamps that go back (a new run) start over
    full = Decimator(0.0)
    assert all(full.keep(n) for n in range(100))
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="rate"):
            Decimator(bad)


class _Publisher:
    """What DecimatedCopy needs of an rclpy publisher: a stand-in that records, with a subscriber count."""

    def __init__(self, subscribers: int):
        self.subscribers = subscribers
        self.sent: list = []

    def get_subscription_count(self) -> int:
        return self.subscribers

    def publish(self, message) -> None:
        self.sent.append(message)


def test_a_copy_sends_the_first_message_of_each_bin_only_while_someone_listens():
    pub = _Publisher(subscribers=0)
    copy = DecimatedCopy(pub)
    period = round(contract.NS_PER_S / contract.DECIMATED_RATE_HZ)
    step = 1_000_000  # 1 ms control steps (M = 32 at 32 kHz)
    for k in range(20):
        copy.offer(k * step, k)
    assert pub.sent == [] and copy.sent == 0  # no subscriber: nothing sent
    pub.subscribers = 1
    for k in range(20, 40):
        copy.offer(k * step, k)
    assert pub.sent == [k for k in range(20, 40) if (k * step) % period == 0]
    assert copy.sent == len(pub.sent) == 5


def test_every_node_keeps_the_same_stamps():
    """Bins of the stamps themselves: two copies that see the same stamps keep the same ones, wherever they
    started (the view pairs a command with the estimates of its step)."""
    a, b = DecimatedCopy(_Publisher(1)), DecimatedCopy(_Publisher(1))
    stamps = [k * 1_000_000 + 31_250 for k in range(100)]
    for t in stamps:
        a.offer(t, t)
    for t in stamps[7:]:
        b.offer(t, t)
    assert [t for t in a.publisher.sent if t >= stamps[8]] == [t for t in b.publisher.sent if t >= stamps[8]]


def test_the_copies_are_of_the_four_topics_a_view_plots():
    assert set(contract.DECIMATED) == {contract.ESTIMATES, contract.COMMAND, contract.CURRENTS, contract.PLATE_STATE}
    assert all(copy == f"{topic}/decimated" for topic, copy in contract.DECIMATED.items())
    assert contract.QOS_PROFILES["decimated"][2] == "best_effort"

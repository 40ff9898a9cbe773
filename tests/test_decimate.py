"""Decimation by stamps (maglev_msgs_py.decimate): the view's rate and the graph's decimated copies.

The copies on a real graph are tested in tests/test_view.py (the view takes them at its default rate) and
tests/test_recorder*.py (a bag has the originals, not the copies).
"""
from __future__ import annotations

import pytest

from maglev_msgs_py import cdr, contract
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


def _sent(pub) -> list:
    """The messages of the batches a stand-in publisher sent, in order."""
    return [m for batch in pub.sent for m in cdr.split_batch(batch)]


def _msg(k: int) -> bytes:
    return b"\x00\x01\x00\x00" + k.to_bytes(4, "little")


def test_a_copy_sends_the_first_message_of_each_bin_only_while_someone_listens():
    pub = _Publisher(subscribers=0)
    copy = DecimatedCopy(pub)
    period = round(contract.NS_PER_S / contract.DECIMATED_RATE_HZ)
    step = 1_000_000  # 1 ms control steps (M = 32 at 32 kHz)
    for k in range(80):
        copy.offer(k * step, _msg(k))
    assert pub.sent == [] and copy.sent == 0  # no subscriber: nothing sent
    pub.subscribers = 1
    for k in range(80, 200):
        copy.offer(k * step, _msg(k))
    # the batch of 160-199 ms waits for the next batch's first message
    assert _sent(pub) == [_msg(k) for k in range(80, 160) if (k * step) % period == 0]
    assert copy.sent == 20 and copy.batches == 2


def test_the_copies_go_in_batches_of_their_stamps():
    """One send per DECIMATED_BATCH_S of stamps, each batch the kept messages of its bin, in order; a batch goes
    out when the next one's first message comes, or when the stamps go back (a new run)."""
    pub = _Publisher(subscribers=1)
    copy = DecimatedCopy(pub)
    per_batch = round(contract.DECIMATED_BATCH_S * contract.DECIMATED_RATE_HZ)
    assert per_batch == 10
    for k in range(1000):  # 1 s of 1 ms steps
        copy.offer(k * 1_000_000, _msg(k))
    assert len(pub.sent) == 24 and copy.batches == 24  # the 25th is held
    assert [cdr.split_batch(b) for b in pub.sent[:2]] == [[_msg(k) for k in range(0, 40, 4)],
                                                        [_msg(k) for k in range(40, 80, 4)]]
    copy.offer(0, _msg(0))  # a new run
    assert len(pub.sent) == 25 and cdr.split_batch(pub.sent[-1]) == [_msg(k) for k in range(960, 1000, 4)]
    single = DecimatedCopy(_Publisher(1), batch=0.0)  # batch 0: each kept message alone
    for k in range(8):
        single.offer(k * 1_000_000, _msg(k))
    assert [cdr.split_batch(b) for b in single.publisher.sent] == [[_msg(0)], [_msg(4)]]
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="batch"):
            DecimatedCopy(_Publisher(1), batch=bad)


def test_every_node_keeps_the_same_stamps():
    """Bins of the stamps themselves: two copies that see the same stamps keep the same ones, and batch them
    alike, wherever they started (the view pairs a command with the estimates of its step)."""
    a, b = DecimatedCopy(_Publisher(1)), DecimatedCopy(_Publisher(1))
    stamps = [k * 1_000_000 + 31_250 for k in range(300)]
    for t in stamps:
        a.offer(t, _msg(t))
    for t in stamps[7:]:
        b.offer(t, _msg(t))
    assert len(a.publisher.sent) == 7 and a.publisher.sent[1:] == b.publisher.sent[1:]  # from b's first whole batch


def test_the_copies_are_of_the_four_topics_a_view_plots():
    assert set(contract.DECIMATED) == {contract.ESTIMATES, contract.COMMAND, contract.CURRENTS, contract.PLATE_STATE}
    assert all(copy == f"{topic}/decimated" for topic, copy in contract.DECIMATED.items())
    assert contract.QOS_PROFILES["decimated"][2] == "best_effort"

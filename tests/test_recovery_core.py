"""Recovery after a stall, in the core (no ROS): the backlog rule, the re-arm's restart, the pairing's drop.

The graph tests of the same behaviour are in test_reliability.py; the soak is bench/bench_recovery.py.
"""
import numpy as np

from maglev_control.liftoff import BEFORE_REARM, RESTART, DriverWatch, LiftOff
from maglev_control.pairing import InputPairing
from maglev_control.stream import StreamCheck
from maglev_msgs_py.contract import driver_rearmed_after, driver_rearmed_status

FS, M = 32000.0, 32
P = 1_000_000  # the period M / f_s, ns


class Pub:
    def __init__(self):
        self.sent = []

    def publish(self, message):
        self.sent.append(message)


def test_in_order_blocks_are_accepted_and_repeats_answered_again():
    c = StreamCheck(FS, M, horizon=0.0)
    pub = Pub()
    assert c.accept(0, newest=0)
    c.publish(0, pub, "a0")
    assert c.accept(P, newest=P) and not c.gap
    c.publish(P, pub, "a1")
    assert not c.accept(P, newest=P)  # the plate republished the block it waits for
    assert c.resend(P, pub) and pub.sent == ["a0", "a1", "a1"]
    assert c.values()["repeated_blocks"] == 1 and c.values()["dropped_blocks"] == 0


def test_a_backlog_older_than_the_plate_is_dropped_and_the_block_it_waits_for_answered():
    """Lockstep: the plate landed (stepped on without waiting) to t = 500 ms while the node stalled; the node's
    clock is there, so its queued blocks 2..499 are dropped at a stamp comparison each and 500 is processed."""
    c = StreamCheck(FS, M, horizon=0.0)
    pub = Pub()
    assert c.accept(P, newest=P)
    c.publish(P, pub, "a1")
    processed = [k for k in range(2, 501) if c.accept(k * P, newest=500 * P)]
    assert processed == [500]
    assert c.gap, "the block after dropped ones starts a new stretch"
    assert c.values()["dropped_blocks"] == 498 and c.values()["lost_blocks"] == 0
    assert "dropped 498 obsolete block(s)" in c.last_problem
    assert not c.accept(1 * P, newest=500 * P)  # a repeat of an obsolete block: no answer sent again
    assert not c.resend(P, pub) and pub.sent == ["a1"]


def test_blocks_an_upstream_node_dropped_are_skipped_not_lost():
    c = StreamCheck(FS, M, horizon=0.0)
    assert c.accept(P, newest=P)
    assert c.accept(400 * P, newest=400 * P) and c.gap
    v = c.values()
    assert v["skipped_blocks"] == 398 and v["lost_blocks"] == 0
    # without the rule (or a block missing that the plate may still wait for) it is a loss
    c = StreamCheck(FS, M)
    assert c.accept(P) and c.accept(4 * P) and c.values()["lost_blocks"] == 2


def test_real_time_horizon_is_max_age():
    c = StreamCheck(FS, M, horizon=0.1)
    now = 10 * 10 ** 9
    assert c.accept(now - 50 * P, newest=now)  # 50 ms old: still of use
    assert not c.accept(now - 49 * P - 101 * P, newest=now)  # older than 100 ms
    assert not c.accept(now - 49 * P, newest=now + 200 * P)  # the node stalled 200 ms: obsolete by now
    assert c.values()["dropped_blocks"] == 2
    c.set_horizon(None)
    assert c.accept(now - 48 * P, newest=now + 10 ** 9)  # rule off


def test_the_re_arm_drops_what_came_before_it_and_restarts_at_the_first_block_after():
    w = DriverWatch()
    assert not w.rearmed("armed", 0)  # the first message is the baseline
    assert not w.rearmed("ramping: no current command", 100 * P)
    assert not w.rearmed("disarmed: no current command", 400 * P)
    assert w.gate(300 * P) == ""  # no restart pending
    status = driver_rearmed_status(500 * P)
    assert status == "armed: re-armed after block t=0.500000000 s" and driver_rearmed_after(status) == 500 * P
    assert w.rearmed(status, 520 * P) and w.restart_after == 500 * P, "the block the plate names, not the clock"
    assert w.gate(480 * P) == BEFORE_REARM
    assert w.gate(500 * P) == BEFORE_REARM
    assert w.gate(501 * P) == RESTART
    assert w.gate(502 * P) == "", "the restart is said once"
    assert not w.rearmed(status, 600 * P), "the same message again (a late joiner's copy) is no re-arm"


def test_a_node_stalled_through_the_trip_still_tells_the_re_arm():
    """The driver topic is latched with depth 1: a node stopped while the driver ramped and disarmed sees
    only the last message."""
    w = DriverWatch()
    assert not w.rearmed("armed")
    assert w.rearmed(driver_rearmed_status(2 * 10 ** 9)) and w.restart_after == 2 * 10 ** 9
    assert w.rearmed(driver_rearmed_status(5 * 10 ** 9)), "a second re-arm"
    late = DriverWatch()  # a node respawned after a re-arm: the latched message is its baseline
    assert not late.rearmed(driver_rearmed_status(5 * 10 ** 9)) and late.gate(0) == ""
    plain = DriverWatch()  # a driver that says only "armed" (no block named): the node's clock stands in
    assert not plain.rearmed("disarmed: x") and plain.rearmed("armed", 7 * P) and plain.restart_after == 7 * P
    assert driver_rearmed_after("armed") is None and driver_rearmed_after("armed: re-armed after block t=1.5 s") is None


def test_pairing_drops_blocks_that_became_obsolete_while_waiting():
    p = InputPairing(P, lockstep=True)
    p.add_applied(0, np.ones((4, 3)))
    p.add_block(P, "b1")
    assert [s for s, *_ in p.ready()] == [P]
    p.add_block(2 * P, "b2")  # waits for the inputs of P, which never come: the allocator stalled
    p.add_block(3 * P, "b3")
    assert list(p.ready()) == [] and p.waiting
    assert p.drop(3 * P) == [2 * P]
    assert [b[0] for b in p.blocks] == [3 * P]
    p.restart()  # a re-arm: the next block saw no input
    p.add_applied(2 * P, np.full((4, 3), 2.0))
    out = list(p.ready())
    assert [s for s, *_ in out] == [3 * P] and np.all(out[0][2] == 0.0)


def test_the_lift_off_after_a_re_arm_takes_liftoff_time_wherever_it_starts():
    """The lift-off of a re-arm at t0 reaches the hover gap at t0 + duration (it once lasted t0 + duration: a
    re-arm at t = 30 s lifted the plate over 32 s)."""
    lift = LiftOff(hover_gap=2e-3, duration=2.0)
    y0 = np.array([5.5e-3, 5.4e-3, 5.5e-3])
    for t0 in (0.0, 2.2, 30.0):
        ref = lift.reference(y0, t0)
        assert np.allclose(ref(t0)[0], y0)
        assert np.allclose(ref(t0 + 1.0)[0], (y0 + 2e-3) / 2, atol=1e-9)  # a quintic is half way at mid-time
        assert np.allclose(ref(t0 + 2.0)[0], 2e-3) and np.allclose(ref(t0 + 2.0)[1], 0.0)


def test_a_re_arm_heard_after_the_stage_restarted_past_it_restarts_nothing_more():
    w = DriverWatch()
    w.rearmed("armed")
    w.rearmed("disarmed: x")
    w.restarted(520 * P)  # a gap in the stream after the landing made the stage restart at 520
    assert w.rearmed(driver_rearmed_status(510 * P)) and w.restart_after is None
    assert w.gate(521 * P) == ""
    w.restarted(300 * P)  # a restart during a landing, before the re-arm it then hears of
    assert w.rearmed(driver_rearmed_status(600 * P)) and w.restart_after == 600 * P
    assert w.gate(601 * P) == RESTART

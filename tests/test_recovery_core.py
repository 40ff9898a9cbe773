"""Recovery after a stall, in the core (no ROS): the backlog rule, the re-arm's restart, the pairing's drop.

The graph tests of the same behaviour are in test_reliability.py; the soak is bench/bench_recovery.py.
"""
import os

import numpy as np

from maglev_control.liftoff import BEFORE_REARM, REST_GAP, RESTART, DriverWatch, KeepUp, LiftOff, Regain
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


def test_keep_up_lands_when_most_recent_steps_are_late_and_says_why():
    k = KeepUp(late_age=0.01, landing_time=1.0, window=100, late_fraction=0.5)
    y = np.array([2e-3, 2.1e-3, 2e-3])
    for i in range(100):
        assert k.observe(i * 1e-3, 0.002, y) is None  # on time
    descent = None
    for i in range(100, 151):
        descent = k.observe(i * 1e-3, 0.030, y)
        if descent is not None:
            break
    assert descent is not None and i == 150 and k.state == KeepUp.DESCENDING, "51 late of the last 100"
    t0 = i * 1e-3
    assert np.allclose(descent(t0)[0], y) and np.allclose(descent(t0 + 1.0)[0], REST_GAP)
    assert "cannot keep up: 51 of the last 100 steps" in k.reason and "up to 30 ms" in k.reason
    assert not k.landed(t0 + 0.5) and k.landed(t0 + 1.0)
    assert k.reason.startswith("landed: ") and "rearm" in k.reason
    k.clear()
    assert k.state == KeepUp.FLYING and k.reason == ""
    assert KeepUp(late_age=0.0).observe(0.0, 10.0, y) is None  # off


def test_after_a_re_arm_the_stall_s_backlog_is_not_counted_as_falling_behind():
    """The blocks that queued during a stall drain after the re-arm on late estimates: KeepUp counts from the
    first fresh step (a real-time container stalled 3.5 s landed again on them), but at most
    REARM_GRACE_WINDOWS windows later, so a graph that cannot keep up at all still lands."""
    from maglev_control.liftoff import REARM_GRACE_WINDOWS
    y = np.array([2e-3, 2e-3, 2e-3])
    k = KeepUp(late_age=0.01, window=100)
    k.clear()  # the re-arm
    for i in range(300):  # 300 steps of backlog, 1.5 s down to 0.3 s old
        assert k.observe(i * 3e-3, 1.5 - i * 4e-3, y) is None
    for i in range(300, 400):  # caught up: on time from here
        assert k.observe(i * 3e-3, 0.002, y) is None
    assert k.state == KeepUp.FLYING
    for i in range(400, 600):  # now falling behind counts again
        if k.observe(i * 3e-3, 0.030, y) is not None:
            break
    assert k.state == KeepUp.DESCENDING and i == 450
    never = KeepUp(late_age=0.01, window=100)  # the same from the start: no clear() needed
    n = next(i for i in range(5000) if never.observe(i * 3e-3, 0.5, y) is not None)
    assert n == REARM_GRACE_WINDOWS * 100 + 51 - 1, "never caught up: the grace, then 51 late steps of a window"


def test_the_graph_s_late_age_is_one_control_period_so_a_graph_a_block_behind_lands():
    """stages.keep_up: late after late_periods control periods (default one), over a window of KEEP_UP_WINDOW_S.
    A graph that answers every block a block or two late (ages of 3-4 ms at M = 64, never 10 ms: a process per
    node on a slow hour) lands; one whose steps are under a period old, or only now and then later, or late in
    a burst of 0.4 s (after a re-arm), flies on."""
    from maglev_control.liftoff import LATE_PERIODS
    from maglev_control.stages import keep_up
    assert LATE_PERIODS == 1.0
    assert keep_up({"fs": 32000.0, "block_size": 64}).late_age == 2e-3
    assert keep_up({"fs": 32000.0, "block_size": 96, "late_periods": 2.0}).late_age == 6e-3
    assert keep_up({"late_periods": 0.0}).late_age == 0.0  # off
    y = np.full(3, 2e-3)
    behind, on_time = keep_up({"block_size": 64}), keep_up({"block_size": 64})
    rng = np.random.default_rng(0)
    for i in range(1000):
        t = i * 2e-3
        behind.observe(t, rng.uniform(2.5e-3, 4.5e-3), y)
        on_time.observe(t, 1.5e-3 if rng.random() > 0.2 else 6e-3, y)  # 20 % late: what M = 64 survives
    assert behind.state == KeepUp.DESCENDING and "older than 2 ms" in behind.reason
    assert "of the last 500 steps" in behind.reason  # KEEP_UP_WINDOW_S of steps at M = 64
    assert on_time.state == KeepUp.FLYING
    # a burst after a re-arm: 0.4 s of every step a few blocks late (a respawned node), then on time: flies on
    burst = keep_up({"block_size": 64})
    for i in range(1500):
        burst.observe(i * 2e-3, 8e-3 if 100 <= i < 300 else 1e-3, y)
    assert burst.state == KeepUp.FLYING


def test_regain_gives_up_at_the_third_drop_within_the_window_and_a_re_arm_starts_over():
    """A loop that cannot hold the plate drops it again and again: the give_up-th drop within REGAIN_WINDOW_S
    holds the landing command until clear() and says why; drops farther apart, or give_up 0, go on."""
    from maglev_control.liftoff import REGAIN_WINDOW_S
    ref, far, rest = np.full(3, 2e-3), np.array([0.4e-3, 2e-3, 2e-3]), np.full(3, REST_GAP)

    def drop(r, t):
        """A stretch without control at t, the estimates back far from the reference, the drop, the lift-off."""
        r.step(t, far, ref, acting=True)
        r.step(t + 0.01, far, ref, acting=False)
        hold, _ = r.step(t + 0.02, far, ref, acting=True)
        assert hold
        if r.state == Regain.DROPPING:
            hold, lift = r.step(t + 0.6, rest, ref, acting=True)
            assert not hold and lift is not None

    r = Regain(error=1e-3, drop_time=0.5, give_up=3)
    drop(r, 0.0), drop(r, 5.0)
    assert r.state == Regain.WATCHING and r.count == 2
    drop(r, 10.0)
    assert r.state == Regain.GIVEN_UP and r.count == 3
    assert "gave up taking the plate back: 3 drops within 20 s" in r.reason and "re-arm" in r.reason
    assert r.step(60.0, np.full(3, 2e-3), ref, acting=True) == (True, None), "held whatever the estimates say"
    r.clear()
    assert r.state == Regain.WATCHING and r.step(61.0, far, ref, acting=True) == (False, None)

    spread = Regain(error=1e-3, give_up=3)
    for k in range(6):
        drop(spread, k * (REGAIN_WINDOW_S / 2 + 0.1))
    assert spread.state == Regain.WATCHING and spread.count == 6, "never three within the window"
    never = Regain(error=1e-3, give_up=0)
    for k in range(6):
        drop(never, k * 3.0)
    assert never.state == Regain.WATCHING and never.count == 6


def test_a_step_names_every_cause_of_its_landing_a_new_fault_while_given_up_included():
    """Regain has given up (the landing command until a re-arm); then the estimates turn stale, and invalid too: each
    step's command names every cause, in CAUSES order (the controller node logs a new set of causes at once, so a
    short stale stretch is named even within the give-up; CI, 2026-12-19, named only the give-up)."""
    from maglev_control.estimation import EST_SIZE
    from maglev_control.laws import CAUSE_INVALID, CAUSE_REGAIN, CAUSE_STALE
    from maglev_control.stages import make_controller
    stage = make_controller({"block_size": 32, "late_periods": 0.0})
    est, y, dt = np.zeros(EST_SIZE), np.full(3, 2e-3), 1e-3
    est[:3] = est[12 + 12:12 + 12 + 3] = y
    stage.regain.state, stage.regain.reason = Regain.GIVEN_UP, "gave up taking the plate back: 3 drops within 20 s"
    held = stage.step_vector(0.0, y, est, 0.0, True, "", 0.0)
    assert held.law == "land" and held.causes == (CAUSE_REGAIN,) and held.reason == stage.regain.reason
    stale = stage.step_vector(dt, y, est, 0.0, True, "", dt + 0.25)
    assert stale.law == "land" and stale.causes == (CAUSE_REGAIN, CAUSE_STALE), stale.causes
    assert stale.reason == ("gave up taking the plate back: 3 drops within 20 s; "
                            "estimates stale: 250.0 ms old (max_age 100 ms)"), stale.reason
    assert stage.stale_steps == 1
    both = stage.step_vector(2 * dt, y, est, 0.0, False, "sensor(s) 3 invalid", 2 * dt + 0.25)
    assert both.causes == (CAUSE_REGAIN, CAUSE_INVALID, CAUSE_STALE)
    assert "; estimates invalid: sensor(s) 3 invalid; estimates stale: 250.0 ms old" in both.reason
    stage.regain.clear()
    fresh = stage.step_vector(3 * dt, y, est, 0.0, True, "", 3 * dt)
    assert not fresh.fallback and fresh.causes == () and fresh.reason == ""


def test_regain_stands_down_while_keep_up_lands_the_plate():
    """A descent (KeepUp) with a step of invalid estimates in it, after which a gap is far from the descent's
    reference: the controller goes on landing; Regain neither drops nor lifts off (its lift-off would replace
    the descent: seen on a real-time graph at M = 64 that could not keep up)."""
    from maglev_control.estimation import EST_SIZE
    from maglev_control.stages import make_controller
    stage = make_controller({"block_size": 64})
    est, y, dt = np.zeros(EST_SIZE), np.full(3, 2e-3), 2e-3
    est[:3] = est[12 + 12:12 + 12 + 3] = y
    for k in range(400):  # the law acts (Regain watches), then every step a block late: the descent begins
        stage.step_vector(k * dt, y, est, 0.0, True, "", k * dt + (0.0 if k < 50 else 0.004))
    assert stage.keep_up.state == KeepUp.DESCENDING
    stage.step_vector(400 * dt, y, est, 0.0, False, "a sensor out of range", 400 * dt + 0.004)
    far = np.array([0.4e-3, 2e-3, 2e-3])
    cmd = stage.step_vector(401 * dt, far, est, 0.0, True, "", 401 * dt + 0.004)
    assert stage.regain.count == 0 and stage.regain.state == Regain.WATCHING and cmd.law == "mbc"


def _run(loop, n, age=None):
    """n steps of the in-process loop, the controller told the estimates are `age` s old; gaps and currents."""
    s = loop.stages
    gaps, cur, laws = [], [], []
    for _ in range(n):
        raw = s.plate.step_block(loop.currents, s.M)
        t = (loop.k * s.M + s.M - 1) / s.fs
        cond = s.sensor.process_block(raw)
        est = s.estimator.process_block(cond.y, loop.applied, t, cond.valid, cond.reason)
        cmd = s.controller.step(est, None if age is None else t + age)
        alloc = s.allocator.step(cmd.kind, cmd.values, cond.h[-1])
        loop.currents, loop.applied = alloc.currents, alloc.applied
        loop.k += 1
        gaps.append(s.plate.gaps.copy())
        cur.append(s.plate.currents.copy())
        laws.append(cmd.law)
    return np.array(gaps), np.array(cur), laws


def test_a_graph_that_cannot_keep_up_lands_the_plate_level_and_slowly():
    """The controller is told its estimates are 20 ms old (late, not stale): after 501 steps it descends to the
    screws in landing_time with the active law, level, and arrives slowly; then no current. Cutting the currents
    at once (estimates stale) drops it from 2 mm: several times faster onto the screws."""
    from maglev_bringup.offline.simulation import ClosedLoop
    from maglev_control.stages import keep_up

    def hovering():
        loop = ClosedLoop()
        loop.stages.controller.keep_up = keep_up({})  # the graph's default: late after one period (1 ms), landing 1 s
        _run(loop, 2500, age=0.0005)  # the default lift-off to 2 mm in 2 s, then hover, on time (real time)
        assert np.all(np.abs(loop.stages.plate.gaps - 2e-3) < 0.05e-3)
        return loop

    loop = hovering()
    dt = loop.stages.M / loop.stages.fs
    gaps, cur, laws = _run(loop, 1800, age=0.02)  # descends after 501 steps (half of 1 s), for 1 s
    assert loop.stages.controller.keep_up.state == KeepUp.LANDED
    assert laws[60] == "mbc" and laws[-1] == "land"
    assert np.all(np.abs(gaps[-1] - REST_GAP) < 0.05e-3) and np.all(cur[-1] < 1e-6)
    assert np.max(np.ptp(gaps, axis=1)) < 0.2e-3, "level all the way down"
    speed = np.max(np.abs(np.diff(gaps.mean(axis=1)))) / dt
    assert speed < 0.01, f"descends at most 10 mm/s, got {speed * 1e3:.1f} mm/s"

    cut = hovering()
    cut_gaps, _, cut_laws = _run(cut, 200, age=0.2)  # stale: the landing command at once
    assert cut_laws[0] == "land"
    cut_speed = np.max(np.abs(np.diff(cut_gaps.mean(axis=1)))) / dt
    assert cut_speed > 5 * speed, (cut_speed, speed)



def test_regain_drops_the_plate_after_a_stretch_without_control_far_from_its_reference_then_lifts_off():
    """Invalid estimates after the law acted, then valid ones with a gap 1.6 mm from its reference: no current for
    drop_time, then a lift-off from the gaps measured then; near the reference, or before the law ever acted, or
    with error 0, nothing happens."""
    ref, near, far, rest = np.full(3, 2e-3), np.full(3, 2.5e-3), np.array([0.4e-3, 2e-3, 2e-3]), np.full(3, REST_GAP)
    r = Regain(error=1e-3, drop_time=0.5, liftoff=LiftOff(2e-3, 2.0))
    assert r.step(0.0, far, ref, acting=False) == (False, None)
    assert r.step(0.001, far, ref, acting=True) == (False, None) and r.count == 0  # the start: not a loss
    assert r.step(0.002, far, ref, acting=False) == (False, None) and r.state == Regain.LOST
    assert r.step(0.003, far, ref, acting=True) == (True, None) and r.state == Regain.DROPPING and r.count == 1
    assert "1.60 mm from its reference" in r.reason and "no current for 0.5 s" in r.reason
    assert r.step(0.4, rest, ref, acting=True) == (True, None)  # the drop holds whatever the estimates say
    hold, lift = r.step(0.503, rest, ref, acting=True)
    assert not hold and r.state == Regain.WATCHING
    assert np.allclose(lift(0.503)[0], rest) and np.allclose(lift(2.503)[0], 2e-3)  # the lift-off from there
    r.step(0.6, near, ref, acting=False)
    assert r.step(0.7, near, ref, acting=True) == (False, None) and r.count == 1  # 0.5 mm off: the law goes on
    r.step(0.8, far, ref, acting=False)
    r.clear()  # a re-arm: the control side lifts off by itself
    assert r.state == Regain.WATCHING and r.step(0.9, far, ref, acting=True) == (False, None)
    off = Regain(error=0.0)
    off.step(0.0, far, ref, True), off.step(0.1, far, ref, False)
    assert off.step(0.2, far, ref, True) == (False, None)


def _from_the_magnets(regain_error, late, seed, seconds, M=64):
    """The in-process loop at block size M: the default lift-off, then the plate put against the magnets (a tilt
    that touches two of them, as in the real-time soak's failures) and a fraction `late` of the steps on the
    command before (the real-time plate's late answers, bench/bench_late_blocks.py). Returns the seconds until
    the plate was within 0.1 mm of 2 mm for 1 s (None: not within `seconds`) and the drops."""
    from maglev_bringup import config as configuration
    from maglev_bringup.offline.simulation import ClosedLoop
    cfg = configuration.load(configuration.paper_path())  # the laws as the paper has them
    for n in ("plate_sim", "sensor", "estimator", "controller", "allocator"):
        cfg[n]["block_size"] = M
    cfg["controller"]["regain_error"] = regain_error
    loop = ClosedLoop(cfg)
    s = loop.stages
    for _ in range(int(3.5 * s.fs / M)):
        loop.step()
    s.plate.set_state(np.array([0.0, 0.3, 0.0, 0.4]) * 1e-3, None, s.plate.currents)
    rng, held, since = np.random.default_rng(seed), (loop.currents, loop.applied), None
    for k in range(int(seconds * s.fs / M)):
        if rng.random() < late:
            loop.currents, loop.applied = held
        held = (loop.currents, loop.applied)
        loop.step()
        t = (k + 1) * M / s.fs
        if np.all(np.abs(s.plate.gaps - 2e-3) < 0.1e-3):
            since = t if since is None else since
            if t - since >= 1.0:
                return since, s.controller.regain.count
        else:
            since = None
    return None, s.controller.regain.count


def test_a_plate_at_the_magnets_is_taken_back_in_seconds_where_the_law_alone_bounces_between_the_stops():
    """From the magnets with 2 % late blocks at M = 64 (seed 2): the law alone does not hover again within 10 s
    (it bounces between the stops, the sensors out of range now and then); with Regain (the graph's default) the
    first stretch of invalid estimates drops the plate onto its screws and it lifts off again: hovering within
    5 s."""
    alone, _ = _from_the_magnets(0.0, 0.02, seed=2, seconds=10.0)
    assert alone is None
    back, drops = _from_the_magnets(1e-3, 0.02, seed=2, seconds=10.0)
    assert back is not None and back < 5.0 and drops >= 1, (back, drops)


def test_the_compiled_loop_hands_a_stretch_without_control_to_the_stages_and_agrees_step_for_step():
    """ClosedLoop.steps (the compiled loop) ends at the first step without control and Regain's drop and lift-off
    run in the stages; the result is the step-by-step loop's to the last bit (the noise draws included)."""
    from maglev_bringup import config as configuration
    from maglev_bringup.offline.simulation import ClosedLoop, Log
    cfg = configuration.load()
    for n in ("plate_sim", "sensor", "estimator", "controller", "allocator"):
        cfg[n]["block_size"] = 64
    # the delay options of maglev.yaml hold the plate through the push below: without them it loses control
    cfg["controller"].update(predict_model=False, predict_horizon=1e-3)
    cfg["estimator"]["observer_lowpass_wc"] = 840.0
    cfg["allocator"]["w_mbc"] = [1.0, 1.0, 1.0, 1.0]  # B^+ P: with maglev.yaml's weights the MBC holds the push
    loops = [ClosedLoop(cfg), ClosedLoop(cfg)]
    n_lift, n_after = int(3.5 * 32000 / 64), int(4.0 * 32000 / 64)
    logs = [Log(n_lift + n_after), Log(n_lift + n_after)]
    for loop, log in zip(loops, logs):
        log.append(loop.step())
    loops[0].steps(n_lift - 1, logs[0])
    for _ in range(n_lift - 1):
        logs[1].append(loops[1].step())
    for loop in loops:
        loop.stages.plate.set_state(np.array([0.0, 0.3, 0.0, 0.4]) * 1e-3, None, loop.stages.plate.currents)
    assert loops[0].compiled()
    loops[0].steps(n_after, logs[0])
    for _ in range(n_after):
        logs[1].append(loops[1].step())
    assert loops[0].stages.controller.regain.count == loops[1].stages.controller.regain.count >= 1
    a, b = logs[0].arrays(), logs[1].arrays()
    for key in ("gaps", "currents", "y", "y_r"):
        assert np.array_equal(a[key], b[key]), key


class _Out:
    """A Stepper's node side, recorded (maglev_plant_sim.stepper.Output)."""

    def __init__(self):
        self.blocks, self.statuses, self.heard, self.present = [], [], False, set()

    def publish(self, stamp, raw):
        self.blocks.append(stamp)

    def republish(self):
        self.blocks.append(self.blocks[-1])

    def report(self, level, message, publish=False, log=False):
        pass

    def info(self, message):
        pass

    def error(self, message):
        pass

    def status_changed(self):
        pass

    def driver_changed(self):
        self.statuses.append(self.driver.status())

    def driver_heard(self):
        return self.heard

    def recorders(self):
        return self.present

    def ticks(self, on):
        pass


def _stepper(lockstep=True):
    from maglev_plant_sim.driver import CurrentDriver
    from maglev_plant_sim.factory import make_plate
    from maglev_plant_sim.stepper import make_stepper
    clock = [0.0]
    out = _Out()
    out.driver = CurrentDriver()
    st = make_stepper(make_plate({"block_size": M}), out.driver, FS, M, lockstep, out, monotonic=lambda: clock[0])
    return st, out, clock


def test_after_a_re_arm_the_plate_steps_once_every_node_has_heard_and_names_the_block_before():
    from maglev_plant_sim.stepper import REARM_WAIT_S, State
    st, out, clock = _stepper()
    st.begin()
    for _ in range(3):
        st.command(out.blocks[-1], np.full(4, 1.0))
    st.land("test")
    assert st.state == State.DISARMED
    last = out.blocks[-1]
    ok, msg = st.rearm()
    assert ok and st.state == State.REARMING and out.blocks[-1] == last, "no block before every node heard"
    assert out.statuses[-1] == driver_rearmed_status(last) and driver_rearmed_after(out.statuses[-1]) == last
    out.heard = True
    st.watchdog()
    assert st.state == State.RUNNING and out.blocks[-1] == last + P
    # a node that never answers (stopped) delays it by REARM_WAIT_S at most
    st.land("again")
    out.heard = False
    st.rearm()
    clock[0] += REARM_WAIT_S + 0.01
    st.watchdog()
    assert st.state == State.RUNNING


def test_lockstep_waits_for_a_recorder_of_the_run_that_falls_behind_and_never_for_one_that_went_away():
    """Back-pressure: the plate steps block k only once every holder has written block k - HOLD_WINDOW_BLOCKS; while
    held no lockstep timeout runs; a holder that goes away, or is silent for HOLD_MAX_S, holds no more."""
    from maglev_msgs_py.contract import HOLD_WINDOW_BLOCKS as W
    from maglev_plant_sim.stepper import HOLD_MAX_S
    st, out, clock = _stepper()
    st.lockstep_timeout = 0.2
    rec = "/maglev/recorder"
    out.present = {rec}
    st.begin()
    st.acknowledged(rec, out.blocks[0])  # it has written block 0
    for _ in range(W + 5):
        st.command(out.blocks[-1], np.full(4, 1.0))
    assert len(out.blocks) == W + 1 and st.held_since is not None, "block W+1 waits for the recorder"
    assert "waiting for recorder /maglev/recorder" in st.message()
    for _ in range(20):
        clock[0] += 1.0
        st.watchdog()
    assert len(out.blocks) == W + 1 and st.timeouts == 0, "held: no republishing, no timeout, no trip"
    st.acknowledged(rec, out.blocks[10])
    assert len(out.blocks) == W + 2 and st.held_since is None
    for _ in range(20):
        st.command(out.blocks[-1], np.full(4, 1.0))
    assert len(out.blocks) == W + 11, "it steps on up to block 10 + W, then waits again"
    # a second holder (the experiment runner) far ahead changes nothing; the first one going away releases the plate
    st.acknowledged("/maglev_experiment", out.blocks[-1])
    out.present = {"/maglev_experiment"}
    st.watchdog()
    assert len(out.blocks) == W + 12 and set(st.holds.written) == {"/maglev_experiment"}
    # a holder that is there but silent is let go after HOLD_MAX_S (its bag then misses blocks)
    for _ in range(W + 5):
        st.command(out.blocks[-1], np.full(4, 1.0))
    n = len(out.blocks)
    clock[0] += HOLD_MAX_S + 1.0
    st.watchdog()
    assert len(out.blocks) == n + 1 and st.holds.released == ["/maglev_experiment"] and not st.holds.written
    st.acknowledged("/maglev_experiment", out.blocks[0])  # too late: it holds no more
    st.command(out.blocks[-1], np.full(4, 1.0))
    assert len(out.blocks) == n + 2


def test_the_first_block_after_a_re_arm_trips_the_driver_only_after_the_grace():
    """A node respawned just before the re-arm may answer late (discovery); later blocks trip as always."""
    from maglev_plant_sim.stepper import MAX_TIMEOUTS, REARM_GRACE_S, State
    st, out, clock = _stepper()
    st.lockstep_timeout = 0.2
    st.begin()
    st.command(out.blocks[-1], np.full(4, 1.0))
    st.land("test")
    out.heard = True
    st.rearm()
    st.watchdog()
    first = out.blocks[-1]
    for _ in range(MAX_TIMEOUTS + 5):  # 3 s of timeouts: republished, no trip
        clock[0] += 0.21
        st.watchdog()
    assert st.state == State.RUNNING and st.timeouts_in_row == MAX_TIMEOUTS + 5 and out.blocks[-1] == first
    st.command(first, np.full(4, 1.0))  # the respawned node answers: the next block trips as before
    assert out.blocks[-1] == first + P
    for _ in range(MAX_TIMEOUTS):
        clock[0] += 0.21
        st.watchdog()
    assert st.state == State.DISARMED
    # a first block nobody ever answers trips once the grace is over
    st.rearm()
    st.watchdog()
    for _ in range(MAX_TIMEOUTS):
        clock[0] += 0.21
        st.watchdog()
    assert st.state == State.RUNNING
    clock[0] += REARM_GRACE_S
    st.watchdog()
    assert st.state == State.DISARMED


def _answer(st, out, clock, seconds, currents=np.zeros(4), every=P * 1e-9):
    """Real time: step a block and answer it, every `every` wall s for `seconds`."""
    for _ in range(int(round(seconds / every))):
        clock[0] += every
        st.step()
        st.command(out.blocks[-1], currents)


def test_a_re_arm_while_armed_without_current_lifts_off_again_and_with_current_changes_nothing():
    from maglev_plant_sim.stepper import REARM_STEADY_S
    st, out, clock = _stepper(lockstep=False)
    st.begin()
    n = len(out.statuses)
    st.command(out.blocks[-1], np.full(4, 1.5))
    ok, msg = st.rearm()
    assert ok and msg == "driver already armed" and len(out.statuses) == n
    _answer(st, out, clock, REARM_STEADY_S + 0.01)  # the controller landed the plate by itself
    ok, msg = st.rearm()
    assert ok and "lifts off again" in msg and driver_rearmed_after(out.statuses[-1]) == out.blocks[-1]


def test_the_calibration_puts_a_block_s_chain_on_one_core_in_both_compositions():
    """A block's stages answer one after another, so a second idle core does not shorten the chain; less than
    one idle core lengthens it. A process per node has the larger overhead (five executors)."""
    from maglev_bringup.graph.capacity import (NODE_OVERHEAD, NODE_OVERHEAD_PROCESSES, Capacity,
                                               sustainable_period)
    work = 0.3e-3 + 5.5 * 0.16e-3
    assert np.isclose(sustainable_period(0.3e-3, 0.16e-3, 2.0, True), NODE_OVERHEAD * work), "one executor"
    assert np.isclose(sustainable_period(0.3e-3, 0.16e-3, 2.0, False), NODE_OVERHEAD_PROCESSES * work)
    assert sustainable_period(0.3e-3, 0.16e-3, 8.0, False) == sustainable_period(0.3e-3, 0.16e-3, 1.0, False)
    assert np.isclose(sustainable_period(0.3e-3, 0.16e-3, 0.5, True), 2 * NODE_OVERHEAD * work)
    slow = Capacity(0.3e-3, 0.16e-3, 1.5, False)  # 2.1 x 1.18 ms of CPU in a chain
    assert slow.line(2e-3).startswith("warning: real time at M/f_s = 2.000 ms: this machine sustains about 2.48 ms")
    assert not slow.line(3e-3).startswith("warning") and "\n" not in slow.line(2e-3)


def test_the_free_cores_are_measured_now_not_taken_from_the_load_average(monkeypatch):
    """A launch right after another graph stopped: the 1-minute load average still counts it, the idle time does
    not."""
    import psutil

    from maglev_bringup.graph import capacity
    monkeypatch.setattr(os, "getloadavg", lambda: (2.0, 2.0, 2.0))  # the graph that stopped a moment ago
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1})
    monkeypatch.setattr(psutil, "cpu_percent", lambda interval, percpu: [10.0, 30.0])
    assert np.isclose(capacity.free_cores(), 1.6)
    monkeypatch.setattr(psutil, "cpu_percent", lambda interval, percpu: [100.0, 95.0, 0.0])  # core 2 not ours
    assert capacity.free_cores() == 0.5, "at least half a core"


def test_a_real_time_tick_that_fires_late_steps_every_block_due_and_the_stamps_stay_wall_time():
    """Up to MAX_CATCH_UP blocks due are stepped at once; more (the plate's own process stalled) move its time
    line on instead of catching up for seconds."""
    from maglev_plant_sim.driver import CurrentDriver
    from maglev_plant_sim.factory import make_plate
    from maglev_plant_sim.stepper import MAX_CATCH_UP, make_stepper
    wall = [10 ** 12]
    out = _Out()
    out.driver = CurrentDriver()
    st = make_stepper(make_plate({"block_size": M}), out.driver, FS, M, False, out,
                      monotonic=lambda: wall[0] * 1e-9, wall_ns=lambda: wall[0])
    st.begin()
    assert out.blocks == [wall[0]]
    for _ in range(3):  # on time
        wall[0] += P
        st.tick()
    assert len(out.blocks) == 4 and out.blocks[-1] == wall[0] and st.misses == 3  # nobody answered
    wall[0] += 4 * P  # the timer fired 3 periods late: 4 blocks are due
    st.tick()
    assert len(out.blocks) == 8 and out.blocks[-1] == wall[0] and st.caught_up == 3
    assert np.all(np.diff(out.blocks) == P), "consecutive stamps M/f_s apart"
    wall[0] += 50 * P  # the plate itself stopped: MAX_CATCH_UP blocks now, its time line moves on by the rest
    st.tick()
    assert len(out.blocks) == 8 + MAX_CATCH_UP and st.skipped == 50 - MAX_CATCH_UP
    assert out.blocks[-1] == wall[0] and st.lag == 0, "wall time again at once: no seconds of catching up"
    assert out.blocks[8] - out.blocks[7] == (50 - MAX_CATCH_UP + 1) * P, "the gap the control side sees"
    for _ in range(6):
        wall[0] += P
        st.tick()
    assert out.blocks[-1] == wall[0] and np.all(np.diff(out.blocks[8:]) == P)


def test_in_real_time_a_re_arm_waits_until_the_plate_rests_on_its_screws():
    """A re-arm while the plate is still falling is refused with one line saying why (a lift-off from a moving,
    tilted plate hung in saturation); once it rests the re-arm is taken. Lockstep lands in sim time first."""
    from maglev_plant_sim.stepper import REARM_STEADY_S, REST_TOLERANCE
    st, out, clock = _stepper(lockstep=False)
    st.begin()
    st.driver.trip(st.plate.t, "a test trip")
    st.plate.state[0:4] = st.plate.rest_gaps() - np.array([0.3e-3, 0.3e-3, 1.9e-3, 0.0])  # on its way down
    ok, msg = st.rearm()
    assert not ok and msg.startswith("the plate is still landing (gaps ") and "re-arm once it rests" in msg
    assert st.driver.state != "armed"
    st.plate.state[0:4] = st.plate.rest_gaps() - 0.5 * REST_TOLERANCE
    _answer(st, out, clock, REARM_STEADY_S + 0.01)
    st.plate.state[0:4] = st.plate.rest_gaps() - 0.5 * REST_TOLERANCE
    ok, msg = st.rearm()
    assert ok and st.driver.state == "armed", msg


def test_in_real_time_a_re_arm_waits_until_the_control_side_answers_steadily():
    """A node just respawned or resumed answers, then pauses (a respawned allocator tripped the re-armed driver
    again within its first second): the re-arm waits for REARM_STEADY_S of answers without a gap of half the
    driver's timeout, and says so in one line."""
    from maglev_plant_sim.stepper import REARM_STEADY_S
    st, out, clock = _stepper(lockstep=False)
    st.begin()
    st.driver.trip(st.plate.t, "a test trip")
    st.plate.state[0:4] = st.plate.rest_gaps()
    ok, msg = st.rearm()
    assert not ok and msg == ("the control side does not answer the plate's blocks (answers: none yet): "
                              f"re-arm once it answers steadily for {REARM_STEADY_S:g} s")
    _answer(st, out, clock, 0.5)
    ok, msg = st.rearm()
    assert not ok and msg.startswith("the control side has answered steadily for 0.50 s only"), msg
    clock[0] += 0.2  # a pause longer than half the timeout (0.125 s): steady again from the next answer
    ok, msg = st.rearm()
    assert not ok and "answers: the last 0.20 s ago" in msg, msg
    _answer(st, out, clock, REARM_STEADY_S - 0.1)
    assert not st.rearm()[0]
    _answer(st, out, clock, 0.12, every=0.12)  # gaps up to half the timeout are steady
    st.plate.state[0:4] = st.plate.rest_gaps()
    ok, msg = st.rearm()
    assert ok and st.driver.state == "armed", msg

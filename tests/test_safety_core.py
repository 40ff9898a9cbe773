"""Safety in the core: bad sensor data is caught and bypassed, the current driver lands the plate.

Issue 6: NaN, Inf, out-of-range and frozen readings are detected by the sensor
stage, a failed used sensor is replaced by the redundant fourth one (Remark 2),
NaN never reaches the currents, and when commands stop the driver ramps the
currents to zero within timeout + ramp_time.
"""
from dataclasses import replace

import numpy as np
import pytest

from maglev_bringup.scenarios import load
from maglev_bringup.offline.simulation import simulate
from maglev_control.sensor import SensorConditioning, SensorConfig
from maglev_plant_sim.driver import ARMED, DISARMED, RAMPING, CurrentDriver, DriverConfig
from maglev_plant_sim.faults import Fault, FaultSchedule


# ------------------------------------------------------------------ driver
def test_driver_holds_a_late_command_then_ramps_to_zero_and_stays_disarmed():
    d = CurrentDriver(DriverConfig(timeout=0.05, ramp_time=0.2))
    i = np.array([2.0, 3.0, 4.0, 1.0])
    assert d.command(i, 1.0)
    np.testing.assert_array_equal(d.output(1.04), i)  # late, within the timeout: held
    assert d.state == ARMED
    np.testing.assert_allclose(d.output(1.15), 0.5 * i)  # ramp from t = 1.05: half way at 1.15
    assert d.state == RAMPING and "no current command" in d.status()
    np.testing.assert_array_equal(d.output(1.2501), np.zeros(4))  # timeout + ramp_time after the last command
    assert d.state == DISARMED
    assert not d.command(i, 1.3) and d.ignored == 1  # a command that comes back is not applied
    np.testing.assert_array_equal(d.output(1.3), np.zeros(4))
    d.rearm()
    np.testing.assert_array_equal(d.output(3.0), np.zeros(4))  # no command yet: nothing to watch, no trip
    assert d.state == ARMED and d.command(i, 3.0)
    np.testing.assert_array_equal(d.output(3.001), i)
    d.output(3.06)
    assert d.state == RAMPING, "watched again from the first command after the re-arm"


def test_a_per_sample_command_is_applied_once_and_then_its_last_sample_is_held():
    """Real time, per-sample commands: a block stepped without a new command holds the last sample's currents
    (it does not replay the block's ramp); the ramp-down starts from them."""
    d = CurrentDriver(DriverConfig(timeout=0.05, ramp_time=0.2))
    rows = np.outer(np.arange(1.0, 5.0), [1.0, 2.0, 3.0, 4.0])  # M = 4 samples
    assert d.command(rows, 1.0)
    np.testing.assert_array_equal(d.output(1.001), rows)
    np.testing.assert_array_equal(d.output(1.002), rows[-1])  # no new command: held, not replayed
    np.testing.assert_allclose(d.output(1.15), 0.5 * rows[-1])  # the ramp from the held sample


def test_driver_never_trips_before_the_first_command_and_rejects_bad_settings():
    d = CurrentDriver()
    np.testing.assert_array_equal(d.output(100.0), np.zeros(4))
    assert d.state == ARMED
    with pytest.raises(ValueError):
        DriverConfig(timeout=0.0)


# ------------------------------------------------------------ sensor faults
@pytest.mark.parametrize("kind, value, check", [
    ("sensor_nan", 0.0, np.isnan),
    ("sensor_inf", 0.0, np.isposinf),
    ("sensor_value", 0.02, lambda y: y == 0.02),
])
def test_bad_data_faults_replace_the_reading_while_active(kind, value, check):
    sched = FaultSchedule()
    sched.add(Fault(kind=kind, channel=2, value=value, t_start=0.5, t_end=0.7))
    t = np.array([0.4, 0.5, 0.6, 0.7])
    y = sched.apply_sensor(t, np.full((4, 4), 2e-3))
    assert list(check(y[:, 1])) == [False, True, True, False]
    np.testing.assert_array_equal(y[:, [0, 2, 3]], 2e-3)


def test_a_frozen_sensor_holds_its_first_faulty_reading_across_blocks():
    sched = FaultSchedule()
    sched.add(Fault(kind="sensor_frozen", channel=3, t_start=0.2))
    a = sched.apply_sensor(np.array([0.1, 0.2, 0.3]), np.array([[1.0] * 4, [2.0] * 4, [3.0] * 4]) * 1e-3)
    b = sched.apply_sensor(np.array([0.4]), np.array([[4.0] * 4]) * 1e-3)
    np.testing.assert_array_equal(a[:, 2], [1e-3, 2e-3, 2e-3])
    assert b[0, 2] == 2e-3 and b[0, 0] == 4e-3


# ------------------------------------------------------------ sensor stage
def noisy_blocks(n_blocks, M=32, seed=0, level=2e-3):
    rng = np.random.default_rng(seed)
    return [level + 1e-6 * rng.standard_normal((M, 4)) for _ in range(n_blocks)]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 0.02, "frozen"])
def test_a_failed_used_sensor_is_replaced_by_the_fourth(bad):
    stage = SensorConditioning(SensorConfig(notch_enabled=False))
    outs = []
    for k, raw in enumerate(noisy_blocks(30)):
        raw = raw.copy()
        if k >= 5:
            raw[:, 0] = 2e-3 if bad == "frozen" else bad
        outs.append(stage.process_block(raw))
    assert all(o.valid for o in outs)
    assert stage.sensors == (2, 3, 4)
    assert "switched to sensors 2, 3, 4" in stage.note
    assert ("frozen" in stage.note) == (bad == "frozen")
    for o in outs:
        assert np.all(np.isfinite(o.y)) and np.all(np.isfinite(o.h))
        np.testing.assert_allclose(o.y, 2e-3, atol=2e-5)  # the plane through 2, 3, 4 still gives y_1


def test_two_failed_sensors_make_the_block_invalid_and_name_them():
    stage = SensorConditioning(SensorConfig(notch_enabled=False))
    out = None
    for k, raw in enumerate(noisy_blocks(10)):
        raw = raw.copy()
        if k >= 2:
            raw[:, 1] = np.nan
            raw[:, 2] = 1.0
        out = stage.process_block(raw)
        assert np.all(np.isfinite(out.y))
    assert not out.valid and "2" in out.reason and "3" in out.reason


def test_a_still_plate_with_noise_free_sensors_is_not_a_frozen_fault():
    stage = SensorConditioning(SensorConfig(notch_enabled=False))
    for _ in range(40):
        out = stage.process_block(np.full((32, 4), 5.5e-3))
        assert out.valid and out.invalid.sum() == 0
    assert stage.sensors == (1, 2, 3)


# ------------------------------------------------------------ closed loop
def test_the_plate_keeps_hovering_through_a_nan_sensor():
    """A sensor that turns NaN while hovering: the loop runs on the redundant sensors, no NaN reaches the
    currents, and the plate stays within 50 um of the reference (in-process, the graph's stages)."""
    scenario = load("sensor_step")
    spec = scenario.faults[0]
    bad = replace(scenario, faults=(replace(spec, kind="sensor_nan", value=0.0),))
    log = simulate(bad, law="mfc_v").arrays()
    assert np.all(np.isfinite(log["currents"]))
    t = log["t"]
    after = t > spec.t + 0.05
    assert np.max(np.abs(log["y"][after] - 2e-3)) < 50e-6


def test_stale_estimates_give_the_landing_command_in_the_same_step():
    """Estimates older than max_age when the step is taken: no current (like invalid estimates), reason named;
    fresh estimates give the active law again."""
    from maglev_bringup.offline.simulation import ClosedLoop
    loop = ClosedLoop()
    loop.stages.controller.set_reference(load("lift_off").trajectory())
    for _ in range(5):
        loop.step()
    s = loop.stages
    est = s.estimator.process_block(s.sensor.process_block(s.plate.step_block(loop.currents, s.M)).y,
                                    loop.applied, 0.2)
    assert s.controller.max_age == 0.1  # the default of maglev.yaml
    fresh = s.controller.step(est, now=0.2 + 0.05)
    assert not fresh.fallback and fresh.law == "mbc"
    stale = s.controller.step(est, now=0.2 + 0.15)
    assert stale.fallback and stale.law == "land" and np.all(stale.values == 0.0)
    assert "estimates stale: 150.0 ms old (max_age 100 ms)" in stale.reason
    assert s.controller.stale_steps == 1  # counted (the controller's /diagnostics: stale_steps)
    s.controller.max_age = 0.0  # off
    assert not s.controller.step(est, now=10.0).fallback and s.controller.stale_steps == 1

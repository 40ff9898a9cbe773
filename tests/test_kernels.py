"""The compiled kernels against the numpy stages they replaced, and the compiled loop against the stages.

tests/data/stage_io.npz holds every stage's inputs and outputs over two short closed-loop runs (M = 1 and
M = 32: law switches, current faults, bad sensor data, a sensor step, saturation, the plate on the magnet
faces), recorded with the numpy stages before the kernels replaced them (tests/data/record_stage_io.py).
Each stage is replayed here on the recorded inputs.
"""
import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from maglev_bringup import config as configuration
from maglev_bringup.scenarios import load
from maglev_bringup.offline.simulation import ClosedLoop, Log, to_fault
from maglev_control.estimation import Estimates
from maglev_control.laws import LAW_CODES, LAWS
from maglev_control.stages import make_allocator, make_controller, make_estimator, make_sensor
from maglev_control.trajectory import Trajectory
from maglev_plant_sim.factory import make_plate

DATA = Path(__file__).parent / "data"
_spec = importlib.util.spec_from_file_location("record_stage_io", DATA / "record_stage_io.py")
RECORDING = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(RECORDING)
EST_FIELDS = ("mfc_y", "mfc_yd", "mfc_ydd", "g_s", "mbc_y", "mbc_yd", "mbc_eta")
TOL = 1e-12  # of each signal's range over the run


@pytest.fixture(scope="module")
def rec():
    return np.load(DATA / "stage_io.npz")


def params(node, M):
    p = dict(configuration.load(configuration.paper_path())[node])  # the recording's: the paper's set
    p["block_size"] = M
    return p


def assert_close(got, ref, scale, what):
    got, ref = np.asarray(got, float), np.asarray(ref, float)
    assert np.array_equal(np.isnan(got), np.isnan(ref)), what
    both = ~np.isnan(ref)
    err = np.max(np.abs(got[both] - ref[both])) if both.any() else 0.0
    assert err <= TOL * scale, f"{what}: {err:.3g} > {TOL:g} x {scale:.3g}"


RUNS = [(name, M) for name, (M, *_rest) in RECORDING.RUNS.items()]


@pytest.mark.parametrize("run,M", RUNS)
def test_plate_kernel_reproduces_the_recorded_plate(rec, run, M):
    _, steps, _, faults = RECORDING.RUNS[run]
    plate = make_plate(params("plate_sim", M))
    plate.set_hover(RECORDING.HOVER)
    for f in faults:
        plate.faults.add(f)
    for k in range(steps):
        raw = plate.step_block(rec[f"{run}/plate_in"][k], M)
        assert_close(raw, rec[f"{run}/plate_raw"][k], 1e-3, f"raw readings, step {k}")
        assert_close(plate.gaps, rec[f"{run}/plate_gaps"][k], 1e-3, f"gaps, step {k}")
        assert_close(plate.currents, rec[f"{run}/plate_coil"][k], 1.0, f"coil currents, step {k}")


@pytest.mark.parametrize("run,M", RUNS)
def test_sensor_kernel_reproduces_the_recorded_sensor_stage(rec, run, M):
    stage = make_sensor(params("sensor", M))
    scale = np.ptp(rec[f"{run}/sensor_h"])
    for k in range(rec[f"{run}/plate_raw"].shape[0]):
        cond = stage.process_block(rec[f"{run}/plate_raw"][k])
        assert_close(cond.y, rec[f"{run}/sensor_y"][k], scale, f"y, step {k}")
        assert_close(cond.h, rec[f"{run}/sensor_h"][k], scale, f"h, step {k}")
        assert np.array_equal(cond.invalid, rec[f"{run}/sensor_invalid"][k])
        assert cond.valid == bool(rec[f"{run}/sensor_valid"][k])
        assert stage.sensors == tuple(rec[f"{run}/sensor_selection"][k].astype(int))


@pytest.mark.parametrize("run,M", RUNS)
def test_estimator_kernel_reproduces_the_recorded_estimates(rec, run, M):
    stage = make_estimator(params("estimator", M))
    scales = {f: np.ptp(rec[f"{run}/est_{f}"]) for f in EST_FIELDS}
    for k in range(rec[f"{run}/est_t"].shape[0]):
        est = stage.process_block(rec[f"{run}/sensor_y"][k], rec[f"{run}/est_applied"][k], rec[f"{run}/est_t"][k],
                                  bool(rec[f"{run}/sensor_valid"][k]))
        for f in EST_FIELDS:
            assert_close(getattr(est, f), rec[f"{run}/est_{f}"][k], scales[f], f"{f}, step {k}")
        assert est.valid == bool(rec[f"{run}/est_valid"][k])
    assert stage.bank.path == "direct"


@pytest.mark.parametrize("run,M", RUNS)
def test_controller_kernel_reproduces_the_recorded_commands(rec, run, M):
    # the recording predates liftoff.Regain: m32's plate lands on two invalid sensors and the law takes it back
    # from there, which Regain now does by a drop and a lift-off (tests/test_recovery_core.py); the laws are replayed
    stage = make_controller({**params("controller", M), "regain_error": 0.0})
    stage.set_reference(Trajectory.from_segments([RECORDING.HOVER] * 3, [[(0.05, 0.04, 2.2e-3)]] * 3))
    for k in range(rec[f"{run}/est_t"].shape[0]):
        stage.set_law(LAWS[int(rec[f"{run}/ctl_law"][k])])
        est = Estimates(t=rec[f"{run}/est_t"][k], y=rec[f"{run}/est_y"][k], delay=rec[f"{run}/est_delay"][k],
                        valid=bool(rec[f"{run}/est_valid"][k]), **{f: rec[f"{run}/est_{f}"][k] for f in EST_FIELDS})
        cmd = stage.step(est)
        assert LAW_CODES.index(cmd.law) == rec[f"{run}/ctl_out_law"][k]
        assert "vFui".index(cmd.kind) == rec[f"{run}/ctl_kind"][k]
        assert cmd.fallback == bool(rec[f"{run}/ctl_fallback"][k])
        for f in ("values", "y_r", "e_hat", "y_hat", "f_hat"):
            ref = rec[f"{run}/ctl_{f}"][k]
            assert_close(getattr(cmd, f), ref, np.nanmax(np.abs(ref)) if np.any(np.isfinite(ref)) else 1.0,
                         f"{f}, step {k}")


@pytest.mark.parametrize("run,M", RUNS)
def test_allocator_kernel_reproduces_the_recorded_currents(rec, run, M):
    stage = make_allocator(params("allocator", M))
    for k in range(rec[f"{run}/ctl_kind"].shape[0]):
        alloc = stage.step("vFui"[int(rec[f"{run}/ctl_kind"][k])], rec[f"{run}/ctl_values"][k],
                           rec[f"{run}/alloc_h_in"][k])
        assert_close(alloc.currents, rec[f"{run}/alloc_currents"][k], 8.0, f"currents, step {k}")
        assert_close(alloc.h, rec[f"{run}/alloc_h"][k], 1e-3, f"h, step {k}")
        ref = rec[f"{run}/alloc_applied"][k]
        assert_close(alloc.applied, ref, np.abs(ref).max(), f"applied inputs, step {k}")
        assert np.array_equal(alloc.saturated, rec[f"{run}/alloc_saturated"][k] > 0.5)


@pytest.mark.parametrize("M,experiment,law,per_sample", [(1, "switching", None, False),
                                                         (32, "actuator_additive", "mfc_F", False),
                                                         (8, "sensor_step", "mfc_u", False),
                                                         (32, "actuator_multiplicative", "mfc_i", True),
                                                         (16, "switching", None, True)])
def test_the_compiled_loop_gives_the_bits_of_the_stages_step_by_step(M, experiment, law, per_sample):
    """ClosedLoop.run (the stages' kernels inside one compiled loop) against ClosedLoop.step (the stages one by
    one, as the nodes call them): the same bits, through faults and law switches, with one command held over each
    block and with per-sample commands (controller.per_sample)."""
    scenario = load(experiment)
    short = dataclasses.replace(scenario, duration=min(scenario.duration, 2.7 if M == 1 else 3.6))
    cfg = {k: dict(v) for k, v in configuration.load().items()}
    for node in cfg:
        cfg[node]["block_size"] = M
        cfg[node].update(scenario.parameters.get(node, {}))
    if law:
        cfg["controller"]["law"] = law
    cfg["controller"]["per_sample"] = per_sample
    fused = ClosedLoop(cfg).run(short).arrays()
    loop = ClosedLoop(cfg)
    s = loop.stages
    s.controller.set_reference(short.trajectory())
    for spec in short.faults:
        s.plate.faults.add(to_fault(spec))
    switches = list(short.switches)
    log = Log(len(fused["t"]))
    for _ in range(len(fused["t"])):
        log.append(loop.step())
        while switches and log.t[-1] >= switches[0][0] - 1e-12:
            s.controller.set_law(switches.pop(0)[1])
    stepped = log.arrays()
    for key in fused:
        assert np.array_equal(fused[key], stepped[key], equal_nan=key != "law"), key


def test_a_kernels_cache_is_keyed_by_its_module_its_imports_and_the_kernels_it_calls():
    """maglev_common.jit names no package: a kernel's cache directory hashes its module's source, the modules that
    module imports (numba freezes their constants), and the same for every kernel it can call."""
    from maglev_common import jit
    from maglev_bringup.offline import simulation
    from maglev_control import laws
    files = jit._dependency_files(simulation.closed_loop_steps.py_func)
    names = {f.rsplit("/", 1)[-1] for f in files}
    assert {"simulation.py", "plate.py", "faults.py", "sensor.py", "estimation.py", "laws.py", "allocation.py",
            "trajectory.py", "model.py", "lti.py"} <= names, names
    assert "trajectory.py" in {f.rsplit("/", 1)[-1] for f in jit._dependency_files(laws.law_input.py_func)}
    assert jit.cache_dir(laws.law_input.py_func) != jit.cache_dir(simulation.closed_loop_steps.py_func)

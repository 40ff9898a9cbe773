"""Record every stage's inputs and outputs over two short closed-loop runs (tests/data/stage_io.npz).

The fixture was recorded with the numpy stages of commit f21713e, before the per-sample arithmetic moved
into compiled kernels; tests/test_kernels.py replays each stage on these recorded inputs and compares.
Run from the repository root: ``.venv/bin/python tests/data/record_stage_io.py``.

Both runs start with the plate hovering at 2 mm (truth equilibrium, the estimators at rest on the
hover inputs) and pass through law switches, current faults (additive, multiplicative), bad sensor
data (NaN: the redundant sensor takes over; frozen; two sensors at once: invalid, the plate lands), a
sensor step and saturation.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from maglev_bringup import config as configuration
from maglev_bringup.offline.simulation import build_stages
from maglev_control.stages import sample_time
from maglev_control.trajectory import Trajectory
from maglev_plant_sim.faults import Fault

HOVER = 2e-3
RUNS = {
    # name: (M, steps, [(t, law)], faults)
    "m1": (1, 1000, [(0.0, "mbc"), (0.012, "mfc_v"), (0.022, "mfc_F")],
           [Fault("current_additive", 1, 0.4, 0.004), Fault("sensor_nan", 1, 0.0, 0.008, 0.014),
            Fault("sensor_step", 2, 0.1e-3, 0.018), Fault("current_multiplicative", 3, 0.4, 0.025)]),
    "m32": (32, 120, [(0.0, "mfc_u"), (0.03, "mfc_i"), (0.06, "mbc"), (0.09, "mfc_v")],
            [Fault("current_multiplicative", 1, 2.5, 0.01, 0.05), Fault("sensor_frozen", 3, 0.0, 0.02, 0.04),
             Fault("sensor_value", 2, 0.02, 0.07, 0.08), Fault("sensor_nan", 1, 0.0, 0.074, 0.078),
             Fault("magnet_loss", 4, 0.0, 0.1)]),
}


def record(M: int, steps: int, switches, faults) -> dict:
    cfg = {k: dict(v) for k, v in configuration.load().items()}
    for node in cfg:
        cfg[node]["block_size"] = M
    s = build_stages(cfg)
    h0, i0 = s.plate.hover_state(HOVER)
    s.plate.set_hover(HOVER)
    for f in faults:
        s.plate.faults.add(f)
    s.controller.set_reference(Trajectory.from_segments([HOVER] * 3, [[(0.05, 0.04, 2.2e-3)]] * 3))
    alloc0 = s.allocator.step("i", i0[:3], h0)
    currents, applied = i0.copy(), s.allocator.applied_inputs(i0, np.clip(h0, 0.8e-3, 5.5e-3))
    rec: dict = {}

    def put(key, value):
        rec.setdefault(key, []).append(np.asarray(value, dtype=float))

    sw = list(switches)
    for k in range(steps):
        t = sample_time(k * M + M - 1, s.fs)
        while sw and t >= sw[0][0] - 1e-12:
            s.controller.set_law(sw.pop(0)[1])
        put("plate_in", currents)
        raw = s.plate.step_block(currents, M)
        put("plate_raw", raw)
        put("plate_coil", s.plate.currents)
        put("plate_gaps", s.plate.gaps)
        cond = s.sensor.process_block(raw)
        put("sensor_y", cond.y)
        put("sensor_h", cond.h)
        put("sensor_invalid", cond.invalid)
        put("sensor_valid", float(cond.valid))
        put("sensor_selection", s.sensor.sensors)
        put("est_applied", applied)
        put("est_t", t)
        est = s.estimator.process_block(cond.y, applied, t, cond.valid, cond.reason)
        for f in ("y", "mfc_y", "mfc_yd", "mfc_ydd", "g_s", "mbc_y", "mbc_yd", "mbc_eta", "delay", "valid"):
            put(f"est_{f}", getattr(est, f))
        put("ctl_law", ("mbc", "mfc_v", "mfc_F", "mfc_u", "mfc_i").index(s.controller.law))
        cmd = s.controller.step(est)
        put("ctl_out_law", ("mbc", "mfc_v", "mfc_F", "mfc_u", "mfc_i", "land").index(cmd.law))
        put("ctl_kind", "vFui".index(cmd.kind))
        for f in ("values", "y_r", "e_hat", "y_hat", "f_hat", "fallback"):
            put(f"ctl_{f}", getattr(cmd, f))
        alloc = s.allocator.step(cmd.kind, cmd.values, cond.h[-1])
        put("alloc_h_in", cond.h[-1])
        for f in ("currents", "saturated", "h", "applied"):
            put(f"alloc_{f}", getattr(alloc, f))
        currents, applied = alloc.currents, alloc.applied
    del alloc0
    return {key: np.array(v) for key, v in rec.items()}


def main() -> None:
    out = {}
    for name, (M, steps, switches, faults) in RUNS.items():
        for key, value in record(M, steps, switches, faults).items():
            out[f"{name}/{key}"] = value
    path = Path(__file__).with_name("stage_io.npz")
    np.savez_compressed(path, **out)
    print(f"{path}: {path.stat().st_size / 1e6:.2f} MB, {len(out)} arrays")


if __name__ == "__main__":
    main()

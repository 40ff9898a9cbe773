"""The whole closed loop at the paper's rate (M = 1: one control step per 32 kHz sample), per sample.

    .venv/bin/python bench/bench_paper_rate.py [--quick | --smoke] [--law mfc_v] [--experiment vertical]

1. The in-process loop (maglev_bringup.offline.simulation.ClosedLoop.run: the five stages' kernels in the
   graph's order inside one compiled loop) on one experiment at M = 1, 8 and 32: us per sample and
   simulated seconds per wall second (the minimum over three runs).
2. Each stage's share at M = 1, in us per sample: the same kernels, each called alone in a compiled
   loop on the inputs the closed loop gave it (recorded from a step-by-step run of the same experiment).
3. Two references measured in the same run: the paper's hardware (15.5 us per sample for the MFC
   alone, 49.7 % of the 31.25 us cycle, Sec. 4.2), and the estimator's bare stacked mat-vec (the
   stacked weights (4 x 262) times the window (262 x 15), as numpy does it from Python, and the
   compiled direct sums alone).

--smoke: a few seconds (0.1 sim-s, 1000 recorded samples). The last line is one JSON object
(paper_rate_us_per_sample, paper_rate_sim_per_wall, ...).
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import numba
import numpy as np

from maglev_bringup import config as configuration
from maglev_bringup.scenarios import load
from maglev_bringup.offline.simulation import ClosedLoop, to_fault
from maglev_control.allocation import allocate
from maglev_control.estimation import direct_sums, estimate_block
from maglev_control.laws import LAWS, control_step
from maglev_control.sensor import condition_block
from maglev_control.trajectory import reference_at
from maglev_plant_sim.plate import plate_block

NO_COMMAND = np.array([-1.0, 0.0, 0.0, 0.0])  # no model prediction (laws.input_of)
PAPER_US = 15.5  # the MFC on the paper's hardware, per 31.25 us sample (49.7 %)
FS = 32000.0


def config(law: str, M: int) -> dict:
    cfg = {k: dict(v) for k, v in configuration.load().items()}
    for node in cfg:
        cfg[node]["block_size"] = M
    cfg["controller"]["law"] = law
    return cfg


def loop_seconds(scenario, law: str, M: int, repeats: int = 3) -> float:
    best = np.inf
    for _ in range(repeats):
        loop = ClosedLoop(config(law, M))
        t0 = time.perf_counter()
        loop.run(scenario)
        best = min(best, time.perf_counter() - t0)
    return best


# ------------------------------------------------------------------ each stage alone, on recorded inputs
@numba.njit
def time_plate(state, fs, command, faults, consts, noise, noise_std, quant, Y):
    for k in range(command.shape[0]):
        plate_block(state, k, fs, 1, command[k:k + 1], faults, *consts, noise[k:k + 1], noise_std, quant, Y[k:k + 1])


@numba.njit
def time_sensor(raw, args, y, h, invalid, frozen, failed):
    status = 0
    for k in range(raw.shape[0]):
        status += condition_block(raw[k:k + 1].copy(), *args, y[k:k + 1], h[k:k + 1], invalid, frozen, failed)
    return status


@numba.njit
def time_estimator(y, applied, args):
    ok = 0
    for k in range(y.shape[0]):
        ok += estimate_block(y[k:k + 1], applied[k:k + 1], *args)
    return ok


@numba.njit
def time_controller(t, est, y, law, fallback, gains, g, reference, values, y_hat, f_hat, ref):
    n = 0
    for k in range(t.shape[0]):
        reference_at(*reference, t[k], ref)
        used, kind, why = control_step(law, fallback, True, False, est[k], y[k], ref, gains, g, values, y_hat, f_hat,
                                       0.0, NO_COMMAND)
        n += kind
    return n


@numba.njit
def time_allocator(kinds, values, h, args, currents, saturated, h_c, applied):
    for k in range(kinds.shape[0]):
        allocate(kinds[k], values[k], h[k], *args, currents, saturated, h_c, applied)


@numba.njit
def time_sums(C, hist, out, n):
    for k in range(n):  # the window slides on by a row per estimate, as in the estimator
        direct_sums(C, hist, 4096 + (k % 64), out)


def stage_shares(scenario, law: str, samples: int) -> dict:
    """us per sample of each stage's kernels at M = 1 on the inputs a step-by-step run gave them."""
    loop = ClosedLoop(config(law, 1))
    s = loop.stages
    s.controller.set_reference(scenario.trajectory())
    for spec in scenario.faults:
        s.plate.faults.add(to_fault(spec))
    rec = {k: [] for k in ("cmd", "raw", "y", "h", "applied", "t", "est", "ylast", "kind", "values")}
    currents, applied = np.zeros(4), np.zeros((4, 3))
    for k in range(samples):  # ClosedLoop.step, keeping each stage's inputs
        t = float(k) / s.fs
        raw = s.plate.step_block(currents, 1)
        cond = s.sensor.process_block(raw)
        est = s.estimator.process_block(cond.y, applied, t, cond.valid, cond.reason)
        cmd = s.controller.step(est)
        for key, value in (("cmd", currents), ("applied", applied), ("t", t), ("raw", raw[0]), ("y", cond.y[0]),
                           ("h", cond.h[0]), ("est", est.vector()), ("ylast", est.y), ("kind", "vFui".index(cmd.kind)),
                           ("values", cmd.values)):
            rec[key].append(np.copy(value))
        alloc = s.allocator.step(cmd.kind, cmd.values, cond.h[-1])
        currents, applied = alloc.currents, alloc.applied
    a = {k: np.ascontiguousarray(np.array(v)) for k, v in rec.items()}
    fresh = ClosedLoop(config(law, 1)).stages
    fresh.controller.set_reference(scenario.trajectory())
    out = {}
    # plate
    p = fresh.plate
    Y = np.empty((samples, 4))
    noise = p.noise(samples)
    args = (p.fs, a["cmd"], p.faults.table, p.kernel_args(), noise, p.truth.noise_std, p.truth.quant, Y)
    time_plate(p.state.copy(), *args)
    t0 = time.perf_counter()
    time_plate(p.state.copy(), *args)
    out["plate"] = time.perf_counter() - t0
    # sensor
    sen = fresh.sensor
    sen.process_block(a["raw"][:1])
    z = [np.zeros(4, np.int64) for _ in range(3)]
    y, h = np.empty((samples, 3)), np.empty((samples, 4))
    time_sensor(a["raw"][:10], sen.kernel_args(1), y, h, *z)
    t0 = time.perf_counter()
    time_sensor(a["raw"], sen.kernel_args(1), y, h, *z)
    out["sensor"] = time.perf_counter() - t0
    # estimator
    est = fresh.estimator
    est.process_block(a["y"][:1], a["applied"][0], 0.0)
    time_estimator(a["y"][:10], a["applied"][:10], est.kernel_args(1))
    t0 = time.perf_counter()
    time_estimator(a["y"], a["applied"], est.kernel_args(1))
    out["estimator"] = time.perf_counter() - t0
    # controller (reference + law)
    ctl = fresh.controller
    bufs = [np.empty(3) for _ in range(3)] + [np.empty((3, 3))]
    cargs = (a["t"], a["est"], a["ylast"], LAWS.index(ctl.law), LAWS.index(ctl.fallback), ctl.gain_vector, ctl.g,
             ctl.reference.kernel_args(), *bufs)
    time_controller(*cargs)
    t0 = time.perf_counter()
    time_controller(*cargs)
    out["controller"] = time.perf_counter() - t0
    # allocator
    al = fresh.allocator
    aargs = (a["kind"].astype(np.int64), a["values"], a["h"], al.kernel_args(), np.empty(4), np.empty(4), np.empty(4),
             np.empty((4, 3)))
    time_allocator(*aargs)
    t0 = time.perf_counter()
    time_allocator(*aargs)
    out["allocator"] = time.perf_counter() - t0
    return {k: v / samples * 1e6 for k, v in out.items()}


def matvec_references(repeats: int = 20000) -> dict:
    """us of the estimator's bare stacked mat-vec: numpy from Python, and the compiled direct sums alone."""
    bank = ClosedLoop(config("mfc_v", 1)).stages.estimator.bank
    C = bank.C
    hist = np.random.default_rng(0).standard_normal(bank.hist.shape)
    window = hist[4096 - C.shape[1]:4096]
    out = np.empty((4, hist.shape[1]))
    np.dot(C, window, out)
    t0 = time.perf_counter()
    for _ in range(repeats):
        np.dot(C, window, out)
    numpy_us = (time.perf_counter() - t0) / repeats * 1e6
    o = np.empty(21)
    time_sums(C, hist, o, 10)
    t0 = time.perf_counter()
    time_sums(C, hist, o, 100 * repeats)
    return {"numpy_us": numpy_us, "kernel_us": (time.perf_counter() - t0) / (100 * repeats) * 1e6,
            "taps": C.shape[1]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a shorter experiment and fewer recorded samples")
    ap.add_argument("--law", default="mfc_v")
    ap.add_argument("--experiment", default="vertical")
    ap.add_argument("--smoke", action="store_true", help="a few seconds: 0.1 sim-s, 1000 recorded samples")
    args = ap.parse_args()
    scenario = load(args.experiment)
    if args.quick or args.smoke:
        scenario = replace(scenario, duration=0.1 if args.smoke else 1.0)
    short = args.quick or args.smoke
    res = {}
    for M in (1, 8, 32):
        wall = loop_seconds(replace(scenario, duration=0.01), args.law, M, 1)  # kernels loaded
        wall = loop_seconds(scenario, args.law, M, 1 if short else 3)
        us = wall / (scenario.duration * FS) * 1e6
        res[f"sim_per_wall_M{M}"] = scenario.duration / wall
        print(f"[paper rate] closed loop {args.law}, {args.experiment} ({scenario.duration} sim-s), M = {M:2d}: "
              f"{us:6.2f} us per sample, {scenario.duration / wall:5.2f} sim-s per wall-s")
        if M == 1:
            res["paper_rate_us_per_sample"] = us
            res["paper_rate_sim_per_wall"] = scenario.duration / wall
    shares = stage_shares(replace(scenario, duration=min(scenario.duration, 0.25 if args.quick else 0.5)),
                          args.law, 1000 if args.smoke else 4000 if args.quick else 16000)
    total = sum(shares.values())
    print("[paper rate] each stage's kernels alone at M = 1 (us per sample): "
          + ", ".join(f"{k} {v:.2f}" for k, v in shares.items()) + f"; sum {total:.2f}")
    ref = matvec_references(200 if args.smoke else 2000 if args.quick else 20000)
    print(f"[paper rate] references: the paper's hardware {PAPER_US} us per sample for the MFC alone; "
          f"the estimator's bare stacked mat-vec (4 x {ref['taps']}) @ ({ref['taps']} x 15): numpy from Python "
          f"{ref['numpy_us']:.2f} us, the compiled direct sums {ref['kernel_us']:.2f} us")
    us = res["paper_rate_us_per_sample"]
    print(f"[paper rate] the whole loop at M = 1: {us / PAPER_US:.2f} x the paper's MFC alone, "
          f"{us / ref['numpy_us']:.2f} x numpy's bare mat-vec, {us / ref['kernel_us']:.1f} x the compiled sums")
    res.update({f"stage_us_{k}": v for k, v in shares.items()})
    res.update({"paper_us_per_sample": PAPER_US, "matvec_numpy_us": ref["numpy_us"],
                "matvec_kernel_us": ref["kernel_us"], "paper_rate_ratio_to_paper": us / PAPER_US,
                "paper_rate_ratio_to_matvec": us / ref["numpy_us"]})
    print(json.dumps(res))


if __name__ == "__main__":
    main()

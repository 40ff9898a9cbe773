"""Benchmark of the core (prints numbers; not a test).

    .venv/bin/python bench/bench_core.py [--quick]

1. Per-sample cost of the streaming estimators (alpha = beta = 4, wc = 840 rad/s,
   f_s = 32 kHz, three channels, the estimates of all five laws at once:
   differentiator sums for v, F~, u, i and the MBC observer chain), fed one
   sample at a time (M = 1) and in blocks of M = 32 (cost per sample).
2. The in-process closed loop's simulated seconds per wall second, for each
   law at the configured block size and at M = 1 (control at 32 kHz).
The last line is one JSON object with every number.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from maglev_bringup.scenarios import load
from maglev_bringup.simulation import simulate
from maglev_control.estimation import EstimatorStage
from maglev_control.laws import LAWS

FS = 32000.0


def estimator_cost(M: int, seconds: float) -> float:
    """Wall time per sample, s, of EstimatorStage.process_block in blocks of M."""
    stage = EstimatorStage(fs=FS)
    rng = np.random.default_rng(0)
    n = int(seconds * FS) // M * M
    y = 2e-3 + 1e-6 * rng.standard_normal((n, 3))
    applied = rng.uniform(0.5, 2, (4, 3))
    stage.process_block(y[:M], applied, 0.0)
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for k in range(n // M):
            stage.process_block(y[k * M:(k + 1) * M], applied, k * M / FS)
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def sim_factor(law: str, block: int | None, experiment: str = "lift_off") -> float:
    sc = load(experiment)
    t0 = time.perf_counter()
    simulate(sc, law=law, block=block)
    return sc.duration / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer samples and laws")
    args = ap.parse_args()
    secs = 0.25 if args.quick else 1.0
    res = {"estimator_us_per_sample_M1": estimator_cost(1, secs / 4) * 1e6,
           "estimator_us_per_sample_M32": estimator_cost(32, secs) * 1e6,
           "sample_period_us": 1e6 / FS}
    print(f"estimator, all five laws, per sample: M=1 {res['estimator_us_per_sample_M1']:.2f} us, "
          f"M=32 {res['estimator_us_per_sample_M32']:.3f} us (sample period {res['sample_period_us']:.2f} us)")
    for law in (LAWS[:2] if args.quick else LAWS):
        res[f"sim_realtime_factor_{law}"] = sim_factor(law, None)
        print(f"closed loop {law:6s} at the configured M: {res[f'sim_realtime_factor_{law}']:.2f} sim-s per wall-s")
    res["sim_realtime_factor_M1_mfc_v"] = sim_factor("mfc_v", 1) if not args.quick else None
    if res["sim_realtime_factor_M1_mfc_v"]:
        print(f"closed loop mfc_v at M=1 (32 kHz control): {res['sim_realtime_factor_M1_mfc_v']:.3f} sim-s per wall-s")
    print(json.dumps(res))


if __name__ == "__main__":
    main()

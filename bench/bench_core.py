"""Benchmark 4 of issue #5: the in-process closed loop (prints numbers; not a test).

    .venv/bin/python bench/bench_core.py [--quick | --full | --smoke] [--no-table3]

1. Simulated seconds per wall second of the in-process closed loop (maglev_bringup.offline.simulation:
   plate, sensor, estimator, controller, allocator; f_s = 32 kHz) for one law (mfc_v) on the
   lift_off experiment at the configured block size M = 32, and at M = 1 (control at 32 kHz);
   --full: every law at M = 32.
2. Wall time of ``.venv/bin/maglev sim table3`` (25 runs at the paper's M = 1, two worker processes).

--smoke: a few seconds (the first 0.5 s of lift_off at M = 32 and 0.05 s at M = 1, no table3).

The estimator's own cost is benchmark 1 (bench/bench_estimator.py).  The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

from maglev_bringup.scenarios import load
from maglev_bringup.offline.simulation import simulate
from maglev_control.laws import LAWS

ROOT = Path(__file__).resolve().parents[1]


def sim_factor(law: str, block: int | None, experiment: str = "lift_off", seconds: float | None = None) -> float:
    """Simulated seconds per wall second of one in-process run (seconds: shorten the experiment)."""
    sc = load(experiment)
    if seconds is not None and seconds < sc.duration:
        sc = replace(sc, duration=seconds)
    t0 = time.perf_counter()
    simulate(sc, law=law, block=block)
    return sc.duration / (time.perf_counter() - t0)


def table3_seconds(extra=()) -> float:
    exe = ROOT / ".venv" / "bin" / "maglev"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "maglev_bringup.cli"]
    t0 = time.perf_counter()
    out = subprocess.run(cmd + ["sim", "table3", "--json", *extra], capture_output=True, text=True, timeout=1800)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"maglev sim table3 failed: {out.stderr.strip()[-400:]}")
    json.loads(out.stdout)
    return wall


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="shorter M = 1 run")
    ap.add_argument("--full", action="store_true", help="every law at M = 32, the whole lift_off at M = 1")
    ap.add_argument("--no-table3", action="store_true", help="skip maglev sim table3")
    ap.add_argument("--smoke", action="store_true", help="a few seconds: short runs, no table3")
    args = ap.parse_args()
    res = {}
    res["sim_realtime_factor"] = sim_factor("mfc_v", None, seconds=0.5 if args.smoke else None)
    print(f"[4] closed loop mfc_v, lift_off{' (first 0.5 s)' if args.smoke else ''}, M = 32 (f_s = 32 kHz, "
          f"control at 1 kHz): {res['sim_realtime_factor']:.2f} sim-s per wall-s")
    secs = None if args.full else (0.05 if args.smoke else 0.5 if args.quick else 2.0)
    res["sim_realtime_factor_M1"] = sim_factor("mfc_v", 1, seconds=secs)
    print(f"[4] closed loop mfc_v at M = 1 (control at 32 kHz, first {secs or 'all'} s of lift_off): "
          f"{res['sim_realtime_factor_M1']:.3f} sim-s per wall-s")
    if args.full:
        for law in LAWS:
            res[f"sim_realtime_factor_{law}"] = sim_factor(law, None)
            print(f"[4] closed loop {law:6s} at M = 32: {res[f'sim_realtime_factor_{law}']:.2f} sim-s per wall-s")
    if not (args.no_table3 or args.smoke):
        res["table3_seconds"] = table3_seconds()
        print(f"[4] maglev sim table3 (25 runs, M = 1, {min(2, os.cpu_count() or 1)} workers): "
              f"{res['table3_seconds']:.1f} s wall")
    print(json.dumps(res))


if __name__ == "__main__":
    main()

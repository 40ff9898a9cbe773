"""Lockstep step rate with a recorder that holds the run back (back-pressure) against one that does not, and
against no recorder at all, in one run (prints numbers; not a test).

    .venv/bin/python bench/bench_backpressure.py [--seconds S] [--rounds N] [--block M] [--no-container] [--smoke]

Runs in ROS domain $BENCH_DOMAIN_ID (default 150), discovery on this machine only. Each round runs the graph
(`maglev launch`, lockstep, one container process unless --no-container) three times for S wall seconds: without
a recorder, with `--bag` and ``recorder.hold=false`` (an observer: today's recording), and with `--bag` (the
recorder of the run: the plate waits whenever it is more than contract.HOLD_WINDOW_BLOCKS behind). The rates are
plate_sim's steps per wall second (bench_graph.lockstep_rate); the rounds alternate the three so that the
machine's drift falls on all of them. The goal: with back-pressure within 10 % of the rate without.
--smoke: one 2 s run with back-pressure (that it runs; the numbers mean little). The exit status is 1 when a run gave no
numbers (its "error" is in the JSON). The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_graph import bench_env, lockstep_rate  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0, help="wall seconds per run")
    ap.add_argument("--rounds", type=int, default=2, help="rounds of the three runs")
    ap.add_argument("--block", type=int, default=32, help="block size M")
    ap.add_argument("--container", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--smoke", action="store_true", help="one 2 s run with back-pressure")
    args = ap.parse_args()
    if args.smoke:
        args.seconds, args.rounds = 2.0, 1
    os.environ.update(bench_env())
    tmp = Path(tempfile.mkdtemp(prefix="bench-backpressure-"))
    cases = {"no recorder": (), "recorder, no back-pressure": ("--set", "recorder.hold=false"),
             "recorder with back-pressure": ()}
    if args.smoke:
        cases = {"recorder with back-pressure": ()}
    rates: dict[str, list] = {k: [] for k in cases}
    runs = []
    try:
        for r in range(args.rounds):
            for k, (name, extra) in enumerate(cases.items()):
                bag = () if name == "no recorder" else ("--bag", str(tmp / f"r{r}_{k}"))
                res = lockstep_rate(args.block, args.seconds, container=args.container, extra=(*bag, *extra))
                res["case"] = name
                runs.append(res)
                if "error" in res:
                    print(f"{name}: {res['error']}")
                    continue
                rates[name].append(res["steps_per_s"])
                held = (f", held {res['held_by_recorders']} times for {res['held_by_recorders_s']} s"
                        if "held_by_recorders" in res and name != "no recorder" else "")
                print(f"round {r + 1}, {name}: {res['steps_per_s']:.0f} steps/s{held}", flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    med = {k: statistics.median(v) if v else None for k, v in rates.items()}
    out = {"M": args.block, "container": args.container, "seconds": args.seconds, "rounds": args.rounds,
           "median_steps_per_s": med, "runs": runs}
    errors = [f"{r['case']}: {r['error']}" for r in runs if "error" in r]
    if errors:
        out["error"] = "; ".join(errors)
    base, hold, idle = (med.get(k) for k in ("recorder, no back-pressure", "recorder with back-pressure",
                                             "no recorder"))
    if base and hold:
        out["back_pressure_over_no_back_pressure"] = hold / base
        print(f"median steps/s: no recorder {idle:.0f}, recorder without back-pressure {base:.0f}, with "
              f"back-pressure {hold:.0f}: {hold / base:.3f} x the recorder without"
              + (f", {hold / idle:.3f} x no recorder" if idle else ""))
    print(json.dumps(out))
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())

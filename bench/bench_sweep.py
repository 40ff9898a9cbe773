"""Sweep throughput on Dask (issue 11): points per minute with 1 and 2 workers, and the Dask overhead per point
against the bare in-process run of the same points (prints numbers; not a test).

    .venv/bin/python bench/bench_sweep.py [--points N] [--block M] [--scenario NAME] [--repeats R] [--fig6]
                                          [--smoke]

The points: law (14) on the shipped scenario (default ``vertical``, the Sec. 4.1 procedure, 3.9 s) at
M = 32 (default; M = 1 is the paper's rate), alpha = beta in {4, 5} x omega_c from 940 rad/s up: stable
points of about equal cost. Measured in one run, interleaved when --repeats > 1 (minimum taken):

* bare: the points one after another in this process (``run_point``, as ``--serial``);
* Dask, 1 and 2 workers: a LocalCluster (one single-threaded worker process each) started and warmed up
  (``engine.execute``: the probe builds the stages once per worker, as a real sweep does), then the points
  from the first submission to the last result. Cluster start-up and shutdown are printed apart.

Overhead per point = (Dask with 1 worker - bare) / points, also as a share of the bare point.
Speed-up = time with 1 worker / time with 2 workers (goal: >= 1.8x on 2 cores; overhead goal < 5 %).
--fig6 also times ``maglev sweep fig6`` itself (70 points at the paper's M = 1; long before the numba
kernels). --smoke: two points at M = 64, bare and on one worker (no speed-up). The last line is one JSON
object.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from maglev_bringup.sweep import engine, spec as specs
from maglev_bringup.sweep.points import make_points, run_point, warm_up

ROOT = Path(__file__).resolve().parents[1]


def bench_points(n: int, block: int, scenario: str):
    wcs = [940 + 100 * i for i in range((n + 1) // 2)]  # all stable at M = 32 (fig4 --block 32)
    spec = specs.parse({"name": "bench", "law": "mfc_v", "scenario": scenario, "block": block,
                        "grid": {"estimator.alpha": [4, 5], "estimator.wc": wcs},
                        "same": {"estimator.beta": "estimator.alpha"}}, "<bench>")
    return make_points(spec)[:n]


def bare(points) -> dict:
    warm_up()
    t0 = time.perf_counter()
    rows = [run_point(p) for p in points]
    return {"seconds": time.perf_counter() - t0, "stable": sum(r["stable"] for r in rows),
            "point_wall": sum(r["wall_s"] for r in rows)}


def on_dask(points, workers: int) -> dict:
    marks = {"start": time.perf_counter()}
    rows = []

    def started(where):
        marks["ready"] = time.perf_counter()

    def got(point, row):
        rows.append(row)
        marks["last"] = time.perf_counter()

    outcome = engine.execute(points, got, workers=workers, on_start=started)
    end = time.perf_counter()
    if outcome.failed or outcome.interrupted or len(rows) != len(points):
        raise RuntimeError(f"the Dask run did not finish every point: {outcome}")
    return {"seconds": marks["last"] - marks["ready"], "startup": marks["ready"] - marks["start"],
            "shutdown": end - marks["last"], "stable": sum(r["stable"] for r in rows),
            "point_wall": sum(r["wall_s"] for r in rows)}


def fig6_seconds() -> dict:
    exe = ROOT / ".venv" / "bin" / "maglev"
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        r = subprocess.run([str(exe), "sweep", "fig6", "--out", out, "--json"], capture_output=True, text=True,
                           timeout=4 * 3600)
        wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"maglev sweep fig6 failed: {r.stderr.strip()[-400:]}")
    answer = json.loads(r.stdout.strip().splitlines()[-1])
    return {"seconds": wall, "stable": answer["stable"], "points": answer["points"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, default=8)
    ap.add_argument("--block", type=int, default=32)
    ap.add_argument("--scenario", default="vertical")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--fig6", action="store_true", help="also time `maglev sweep fig6` (M = 1, 70 points)")
    ap.add_argument("--smoke", action="store_true", help="a few seconds: two points at M = 64, bare and on one "
                    "worker")
    args = ap.parse_args()
    if args.smoke:
        args.points, args.block, args.repeats, args.fig6 = 2, 64, 1, False
    points = bench_points(args.points, args.block, args.scenario)
    n = len(points)
    print(f"{n} points: law (14), {args.scenario}, M = {args.block}, on {engine.default_workers()} cores "
          f"(load average {os.getloadavg()[0]:.1f})", flush=True)
    runs = {"bare": [], "dask1": [], "dask2": []}
    for rep in range(args.repeats):
        runs["bare"].append(bare(points))
        runs["dask1"].append(on_dask(points, 1))
        runs["dask2"].append(None if args.smoke else on_dask(points, 2))
        two = "" if args.smoke else f", 2 workers {runs['dask2'][-1]['seconds']:.1f} s"
        print(f"  repeat {rep + 1}: bare {runs['bare'][-1]['seconds']:.1f} s, 1 worker "
              f"{runs['dask1'][-1]['seconds']:.1f} s{two}", flush=True)
    best = {k: min(v, key=lambda r: r["seconds"]) for k, v in runs.items() if None not in v}
    b, d1, d2 = best["bare"], best["dask1"], best.get("dask2")
    per_point = (d1["seconds"] - b["seconds"]) / n
    share = d1["seconds"] / b["seconds"] - 1
    speedup = d1["seconds"] / d2["seconds"] if d2 else None
    for name, r in (("bare in-process", b), ("Dask, 1 worker", d1), ("Dask, 2 workers", d2)):
        if r is None:
            continue
        extra = f"  (+{r['startup']:.1f} s start-up, {r['shutdown']:.1f} s shutdown)" if "startup" in r else ""
        print(f"{name:18s} {r['seconds']:7.1f} s  {60 * n / r['seconds']:6.1f} points/min  "
              f"{r['seconds'] / n:5.2f} s/point  (in the task {r['point_wall'] / n:5.2f} s)  "
              f"{r['stable']}/{n} stable{extra}")
    print(f"Dask overhead per point (1 worker vs bare): {per_point * 1e3:+.0f} ms = {share * 100:+.1f} % "
          f"(goal < 5 %)")
    print(f"  of which outside the point's own run (scheduling, transfer, waiting): "
          f"{(d1['seconds'] - d1['point_wall']) / n * 1e3:+.0f} ms per point; the points' own runs took "
          f"{(d1['point_wall'] / b['point_wall'] - 1) * 100:+.1f} % longer on the worker than in this process")
    if speedup is not None:
        print(f"speed-up 2 workers / 1 worker: {speedup:.2f}x (goal >= 1.8x)")
    result = {"points": n, "block": args.block, "scenario": args.scenario,
              "bare_points_per_min": 60 * n / b["seconds"], "points_per_min_1_worker": 60 * n / d1["seconds"],
              "points_per_min_2_workers": 60 * n / d2["seconds"] if d2 else None, "speedup_2_workers": speedup,
              "overhead_per_point_s": per_point, "overhead_per_point_share": share,
              "outside_task_per_point_s": (d1["seconds"] - d1["point_wall"]) / n,
              "cluster_startup_s": (d2 or d1)["startup"], "load_average": os.getloadavg()[0]}
    if args.fig6:
        f6 = fig6_seconds()
        print(f"maglev sweep fig6 (M = 1, {f6['points']} points): {f6['seconds']:.0f} s, {f6['stable']} stable "
              f"(goal < 300 s)")
        result["fig6_seconds"] = f6["seconds"]
    print(json.dumps(result))


if __name__ == "__main__":
    sys.exit(main())

"""Prediction against simulation time: ``maglev stability --sweep NAME`` beside ``maglev sweep NAME`` (issue 23).

    .venv/bin/python bench/bench_stability.py [--sweep fig6] [--block M] [--workers N[,N...]] [--figure PATH] [--smoke]

The commands run one after the other on the same machine, in fresh processes, each sweep on a fresh output
directory: the simulation (``maglev sweep NAME --out DIR --workers N``) once per worker count of
``--workers`` (default 1 and one per core: the prediction's one core, and the sweep's own default), then the
prediction (``maglev stability --sweep NAME --compare DIR``, one process: one core), against the first
sweep's table, whose agreement with the simulation's verdicts is printed too; ``--figure PATH`` has the
prediction draw its figure there (both verdicts per point). Prints each wall time, the ratios (simulation
over prediction), the load average (1 min) before and after, and, as the last line, one JSON object (not a
test). ``--smoke``: the same on two points of Fig. 7's plane at M = 32 with one worker (a spec file of its
own; that it runs, not its numbers).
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

import yaml

MAGLEV = str(Path(sys.executable).with_name("maglev"))
SWEEPS = Path(__file__).resolve().parents[1] / "src" / "maglev_bringup" / "maglev_bringup" / "sweeps"


def _timed(cmd) -> tuple[float, str]:
    t0 = time.perf_counter()
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return time.perf_counter() - t0, out


def _cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sweep", default="fig6")
    p.add_argument("--block", type=int)
    p.add_argument("--workers", help="the sweep's worker counts, comma-separated (default 1 and one per core)")
    p.add_argument("--figure", metavar="PATH")
    p.add_argument("--smoke", action="store_true", help="two points of Fig. 7's plane at M = 32")
    a = p.parse_args()
    counts = [int(w) for w in a.workers.split(",")] if a.workers else ([1] if a.smoke else sorted({1, _cores()}))
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        if a.smoke:
            spec = yaml.safe_load((SWEEPS / "fig7.yaml").read_text())
            spec.update(name="fig7_smoke", grid={"controller.kp": {"from": 4000, "to": 5000, "step": 1000},
                                                 "controller.kd": {"from": 195, "to": 195, "step": 25}})
            a.sweep, a.block = str(Path(tmp) / "fig7_smoke.yaml"), 32
            Path(a.sweep).write_text(yaml.safe_dump(spec))
        block = ["--block", str(a.block)] if a.block else []
        sim_s = {}
        for n in counts:
            out = str(Path(tmp) / f"sweep_w{n}")
            sim_cmd = [MAGLEV, "sweep", *(["--spec", a.sweep] if a.smoke else [a.sweep]), "--out", out,
                       "--no-report", "--workers", str(n), *block]
            sim_s[n], _ = _timed(sim_cmd)
        figure = ["--figure", a.figure] if a.figure else []
        pred_s, text = _timed([MAGLEV, "stability", "--sweep", a.sweep, "--compare",
                               str(Path(tmp) / f"sweep_w{counts[0]}"), "--json", *block, *figure])
    load1 = os.getloadavg()[0]
    result = json.loads(text.strip().splitlines()[-1])
    sims = ", ".join(f"on {n} worker{'s' if n > 1 else ''} {t:.1f} s (ratio {t / pred_s:.2f})"
                     for n, t in sim_s.items())
    print(f"{a.sweep} (M = {result['block']}): simulation {sims}; prediction in one process {pred_s:.1f} s; "
          f"agreement {result['agree']} of {result['compared']}; load {load0:.1f} before, {load1:.1f} after")
    print(json.dumps({"sweep": a.sweep, "block": result["block"],
                      "simulation_s": {str(n): round(t, 2) for n, t in sim_s.items()},
                      "prediction_s": round(pred_s, 2), "prediction_processes": 1,
                      "agreement": result["agreement"], "load_before": round(load0, 2),
                      "load_after": round(load1, 2)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

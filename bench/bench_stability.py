"""Prediction against simulation time: ``maglev stability --sweep NAME`` beside ``maglev sweep NAME`` (issue 23).

    .venv/bin/python bench/bench_stability.py [--sweep fig6] [--block M] [--workers N] [--figure PATH]

Both commands run one after the other on the same machine, in fresh processes, each on a fresh output
directory: the simulation (``maglev sweep NAME --out DIR --workers N``, default one worker per core) and the
prediction (``maglev stability --sweep NAME --compare DIR``, one process), whose agreement with the
simulation's verdicts is printed too; ``--figure PATH`` has the prediction draw its figure there (both
verdicts per point). Prints the two wall times, their ratio and, as the last line, one JSON object (not a
test). ``--smoke``: the same on the first 3 points of Fig. 7 at M = 32 (that it runs, not its numbers).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

MAGLEV = str(Path(sys.executable).with_name("maglev"))


def _timed(cmd) -> tuple[float, str]:
    t0 = time.perf_counter()
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return time.perf_counter() - t0, out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sweep", default="fig6")
    p.add_argument("--block", type=int)
    p.add_argument("--workers", type=int)
    p.add_argument("--figure", metavar="PATH")
    a = p.parse_args()
    block = ["--block", str(a.block)] if a.block else []
    with tempfile.TemporaryDirectory() as tmp:
        sim_cmd = [MAGLEV, "sweep", a.sweep, "--out", tmp, "--no-report", *block]
        if a.workers:
            sim_cmd += ["--workers", str(a.workers)]
        sim_s, _ = _timed(sim_cmd)
        figure = ["--figure", a.figure] if a.figure else []
        pred_s, out = _timed([MAGLEV, "stability", "--sweep", a.sweep, "--compare", tmp, "--json", *block, *figure])
    result = json.loads(out.strip().splitlines()[-1])
    print(f"{a.sweep} (M = {result['block']}): simulation {sim_s:.1f} s, prediction {pred_s:.1f} s "
          f"(ratio {sim_s / pred_s:.2f}); agreement {result['agree']} of {result['compared']}")
    print(json.dumps({"sweep": a.sweep, "block": result["block"], "simulation_s": round(sim_s, 2),
                      "prediction_s": round(pred_s, 2), "agreement": result["agreement"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

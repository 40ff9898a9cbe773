"""Prediction against simulation time: ``maglev stability --sweep NAME`` beside ``maglev sweep NAME`` (issue 23).

    .venv/bin/python bench/bench_stability.py [--sweep fig6] [--block M] [--workers N] [--figure PATH] [--smoke]

Both commands run one after the other on the same machine, in fresh processes, each on a fresh output
directory: the simulation (``maglev sweep NAME --out DIR --workers N``, default one worker per core) and the
prediction (``maglev stability --sweep NAME --compare DIR``, one process), whose agreement with the
simulation's verdicts is printed too; ``--figure PATH`` has the prediction draw its figure there (both
verdicts per point). Prints the two wall times, their ratio and, as the last line, one JSON object (not a
test). ``--smoke``: the same on two points of Fig. 7's plane at M = 32 (a spec file of its own; that it runs,
not its numbers).
"""
from __future__ import annotations

import argparse
import json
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


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sweep", default="fig6")
    p.add_argument("--block", type=int)
    p.add_argument("--workers", type=int)
    p.add_argument("--figure", metavar="PATH")
    p.add_argument("--smoke", action="store_true", help="two points of Fig. 7's plane at M = 32")
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if a.smoke:
            spec = yaml.safe_load((SWEEPS / "fig7.yaml").read_text())
            spec.update(name="fig7_smoke", grid={"controller.kp": {"from": 4000, "to": 5000, "step": 1000},
                                                 "controller.kd": {"from": 195, "to": 195, "step": 25}})
            a.sweep, a.block = str(Path(tmp) / "fig7_smoke.yaml"), 32
            Path(a.sweep).write_text(yaml.safe_dump(spec))
            tmp = str(Path(tmp) / "out")
        block = ["--block", str(a.block)] if a.block else []
        sim_cmd = [MAGLEV, "sweep", *(["--spec", a.sweep] if a.smoke else [a.sweep]), "--out", tmp, "--no-report",
                   *block]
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

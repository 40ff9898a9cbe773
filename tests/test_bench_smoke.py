"""The benchmarks cannot break silently (issue 25): ``bench/run --smoke`` runs every benchmark of bench/ for a few
seconds, each prints its JSON, and bench/run exits 0.

Only that they run is checked, not their numbers (speeds are measured by the benchmarks themselves, never asserted
in a test). The graph benchmarks run on a domain id of our own (graph_harness.unique_domain_id).
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from graph_harness import ros_env, unique_domain_id

pytestmark = pytest.mark.graph

ROOT = Path(__file__).resolve().parents[1]
PARTS = {"estimator", "core", "paper_rate", "late_blocks", "regain", "sweep", "graph", "realtime_hold", "recovery",
         "soak", "backpressure", "view", "loaded", "stability"}


def test_bench_run_smoke_runs_every_benchmark_and_prints_its_json():
    dom = unique_domain_id()
    env = dict(ros_env(dom), BENCH_DOMAIN_ID=str(dom))
    proc = subprocess.run([sys.executable, str(ROOT / "bench" / "run"), "--smoke"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=1200)
    lines = proc.stdout.splitlines()
    parts = {}
    for line in lines:
        if line.startswith('{"part": '):
            part = json.loads(line)
            parts[part["part"]] = part
    tail = "\n".join(lines[-60:]) + "\n" + proc.stderr[-3000:]
    assert set(parts) == PARTS, f"parts {sorted(parts)}, expected {sorted(PARTS)}\n{tail}"
    failed = {name: p.get("error") for name, p in parts.items() if p["exit"] != 0 or "error" in p}
    assert not failed, f"{failed}\n{tail}"
    for name, p in parts.items():
        assert isinstance(p["result"], dict) and p["result"], f"{name} printed no JSON object\n{tail}"
    summary = json.loads(lines[-1])
    assert "errors" not in summary and "total_seconds" in summary, lines[-1]
    assert proc.returncode == 0, tail

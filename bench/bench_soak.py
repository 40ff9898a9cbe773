"""Soak benchmark: the graph in real-time mode for a long time; memory growth and deadline misses (prints numbers).

    .venv/bin/python bench/bench_soak.py [--minutes 10] [--block 32] [--interval 10] [--smoke]

Starts the whole graph (`maglev_bringup.graph.launcher.Graph`, realtime, its own domain: BENCH_DOMAIN_ID or 157),
samples every node's resident memory (VmRSS from /proc) and plate_sim's diagnostics (steps, deadline
misses) every `interval` seconds, and prints one line per sample, then per node the RSS at the first
sample after warm-up, at the end and the growth rate (MiB per hour, least squares over the samples after
the first minute), and whether the current driver tripped (deadline misses are not counted while it is
disarmed). The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--block", type=int, default=None, help="block size M of every node (default: maglev.yaml)")
    ap.add_argument("--interval", type=float, default=10.0, help="s between samples")
    ap.add_argument("--smoke", action="store_true", help="a few seconds: 6 s, a sample every 2 s")
    args = ap.parse_args()
    if args.smoke:
        args.minutes, args.interval = 0.1, 2.0
    dom = int(os.environ.get("BENCH_DOMAIN_ID", "157"))
    os.environ["ROS_DOMAIN_ID"] = str(dom)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from maglev_bringup.graph.launcher import Graph
    from maglev_msgs_py import contract, qos

    overrides = {}
    if args.block:
        overrides = {f"{n}.block_size": args.block for n in contract.NODES}
    rclpy.init()
    node = rclpy.create_node("bench_soak")
    plate = {}

    def on_diag(msg):
        for st in msg.status:
            if st.name == "maglev/plate_sim":
                plate.clear()
                plate.update({kv.key: kv.value for kv in st.values})
    node.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, on_diag, qos.DIAGNOSTICS)
    samples = []  # (t, {label: rss}, steps, misses)
    with Graph(mode="realtime", overrides=overrides, domain_id=dom, output=lambda *_: None) as graph:
        graph.wait_ready(node, timeout=120)
        pids = graph.pids()
        t0 = time.monotonic()
        end = t0 + 60.0 * args.minutes
        next_at = t0
        print(f"soak: realtime graph on domain {dom} for {args.minutes:g} min, sampling every {args.interval:g} s")
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
            if time.monotonic() < next_at:
                continue
            next_at += args.interval
            rss = {label: rss_mib(pid) for label, pid in pids.items()}
            steps, misses = int(plate.get("steps", 0)), int(plate.get("deadline_misses", 0))
            samples.append((time.monotonic() - t0, rss, steps, misses))
            driver = plate.get("driver", "?")
            print(f"t={samples[-1][0]:7.1f} s  steps {steps:8d}  misses {misses:7d}  driver {driver}  RSS MiB " +
                  " ".join(f"{k}={v:.1f}" for k, v in rss.items()), flush=True)
            if not graph.alive():
                print("soak: a node died: " + str(graph.returncodes()), file=sys.stderr)
                break
        alive = graph.alive()
    node.destroy_node()
    rclpy.shutdown()
    warm = [s for s in samples if s[0] >= 60.0] or samples
    growth = {}
    for label in samples[0][1]:
        t = np.array([s[0] for s in warm]) / 3600.0
        r = np.array([s[1][label] for s in warm])
        slope = float(np.polyfit(t, r, 1)[0]) if len(t) >= 3 else float("nan")
        growth[label] = {"rss_start_mib": round(float(r[0]), 1), "rss_end_mib": round(float(r[-1]), 1),
                         "growth_mib_per_hour": round(slope, 2)}
        print(f"{label:11s} RSS {r[0]:7.1f} -> {r[-1]:7.1f} MiB  ({slope:+.2f} MiB/h)")
    _, _, steps0, misses0 = warm[0]
    _, _, steps1, misses1 = samples[-1]
    ratio = (misses1 - misses0) / max(1, steps1 - steps0)
    print(f"deadline misses after warm-up: {misses1 - misses0} of {steps1 - steps0} steps ({100 * ratio:.2f} %)")
    trips = int(plate.get("driver_trips", 0))
    if trips:  # a disarmed driver ignores commands: misses are not counted while it is disarmed
        print(f"the current driver tripped {trips} time(s) (state {plate.get('driver')}): the plate landed")
    print(json.dumps({"minutes": args.minutes, "block_size": args.block, "alive": alive, "nodes": growth,
                      "steps": steps1, "deadline_misses": misses1, "miss_ratio_after_warmup": ratio,
                      "driver_trips": trips, "sim_per_wall": float(plate.get("sim_per_wall", "nan"))}))
    return 0 if alive else 1


if __name__ == "__main__":
    sys.exit(main())

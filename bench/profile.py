"""Profiles behind the README's performance notes (py-spy; prints where the time goes).

    .venv/bin/python bench/profile.py estimator [--block M] [--seconds S]   # EstimatorStage alone
    .venv/bin/python bench/profile.py loop [--law mfc_v] [--block M]         # in-process closed loop (lift_off)
    .venv/bin/python bench/profile.py node [--node estimator] [--seconds S]  # one node of the lockstep graph
    .venv/bin/python bench/profile.py node --node container                  # the graph in one process
    .venv/bin/python bench/profile.py summary FILE                            # a py-spy raw file as a table

Each command records with ``.venv/bin/py-spy record --nonblocking --format raw`` (the blocking mode
loses most samples in this container) and prints, per function, the share of samples in it or below
it (inclusive) and in it alone (self).  ``node`` starts the graph with ``maglev launch`` in ROS domain
$BENCH_DOMAIN_ID (default 151), attaches py-spy to the node's process, then stops the graph.
"""
from __future__ import annotations

import argparse
import collections
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYSPY = ROOT / ".venv" / "bin" / "py-spy"


def summary(path: str, top: int = 18) -> None:
    """Inclusive and self shares per function (file:function) of a py-spy raw file; import frames dropped."""
    incl, own = collections.Counter(), collections.Counter()
    total = 0
    for line in Path(path).read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        if not stack or "importlib" in stack:
            continue
        n = int(n)
        total += n
        frames = []
        for f in stack.split(";"):
            m = re.match(r"(.*) \((.*?):\d+\)$", f.strip())
            frames.append(f"{m.group(1)} ({m.group(2).split('/')[-1]})" if m else f.strip())
        own[frames[-1]] += n
        for f in set(frames):
            incl[f] += n
    print(f"{path}: {total} samples")
    print("inclusive:")
    for f, n in incl.most_common(top):
        print(f"  {100 * n / total:5.1f} %  {f}")
    print("self:")
    for f, n in own.most_common(top):
        print(f"  {100 * n / total:5.1f} %  {f}")


def record(out: str, target: list[str], rate: int = 400) -> None:
    subprocess.run([str(PYSPY), "record", "--nonblocking", "-r", str(rate), "-f", "raw", "-o", out, *target],
                   check=True, stdout=subprocess.DEVNULL)


def drive_estimator(block: int, seconds: float) -> None:
    import numpy as np
    from maglev_control.estimation import EstimatorStage
    st = EstimatorStage(fs=32000.0)
    rng = np.random.default_rng(0)
    y = 2e-3 + 1e-6 * rng.standard_normal((32000, 3))
    applied = rng.uniform(0.5, 2.0, (4, 3))
    t_end = time.time() + seconds
    while time.time() < t_end:
        for k in range(0, y.shape[0], block):
            st.process_block(y[k:k + block], applied, k / 32000.0)


def drive_loop(law: str, block: int | None) -> None:
    from maglev_bringup.scenarios import load
    from maglev_bringup.offline.simulation import simulate
    simulate(load("lift_off"), law=law, block=block)


def profile_node(node: str, seconds: float, out: str) -> None:
    env = dict(os.environ, ROS_DOMAIN_ID=os.environ.get("BENCH_DOMAIN_ID", "151"),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    container = node == "container"
    launcher = subprocess.Popen([sys.executable, "-m", "maglev_bringup.cli", "launch", "--mode", "lockstep",
                                 "--container" if container else "--no-container"], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(15)  # start-up and discovery; the plate is stepping by then
        kids = subprocess.run(["ps", "--ppid", str(launcher.pid), "-o", "pid=,args="], capture_output=True,
                              text=True).stdout.splitlines()
        key = "maglev_bringup.graph.container" if container else f"{node}_node"
        pid = next((line.split()[0] for line in kids if key in line), None)
        if pid is None:
            raise SystemExit(f"no {node} node among the launcher's children: {kids}")
        subprocess.run([str(PYSPY), "record", "--nonblocking", "-d", str(int(seconds)), "-r", "250", "-f", "raw",
                        "-o", out, "--pid", pid], check=True, stdout=subprocess.DEVNULL)
    finally:
        launcher.send_signal(signal.SIGINT)
        launcher.wait(60)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=("estimator", "loop", "node", "summary", "_drive_estimator", "_drive_loop"))
    ap.add_argument("file", nargs="?")
    ap.add_argument("--block", type=int, default=None)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--law", default="mfc_v")
    ap.add_argument("--node", default="estimator", help="plate (plate_sim), sensor, estimator, controller, allocator, "
                    "or container (the whole graph "
                         "in one process)")
    ap.add_argument("--out", default=None, help="raw py-spy output (default: a temporary file)")
    args = ap.parse_args()
    if args.what == "summary":
        summary(args.file)
        return
    if args.what == "_drive_estimator":
        drive_estimator(args.block or 1, args.seconds)
        return
    if args.what == "_drive_loop":
        drive_loop(args.law, args.block)
        return
    out = args.out or str(Path(tempfile.mkdtemp()) / f"{args.what}.txt")
    me = [sys.executable, str(Path(__file__).resolve())]
    if args.what == "estimator":
        record(out, ["--", *me, "_drive_estimator", "--block", str(args.block or 1), "--seconds", str(args.seconds)])
    elif args.what == "loop":
        record(out, ["--", *me, "_drive_loop", "--law", args.law]
               + (["--block", str(args.block)] if args.block else []))
    else:
        profile_node(args.node, args.seconds, out)
    summary(out)


if __name__ == "__main__":
    main()

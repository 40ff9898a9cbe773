"""Profiles behind the README's performance notes (py-spy; prints where the time goes).

    .venv/bin/python bench/profile.py estimator [--block M] [--seconds S]   # EstimatorStage alone
    .venv/bin/python bench/profile.py loop [--law mfc_v] [--block M]         # in-process closed loop (lift_off)
    .venv/bin/python bench/profile.py node [--node estimator] [--seconds S]  # one node of the lockstep graph
    .venv/bin/python bench/profile.py node --node container                  # the graph in one process
    .venv/bin/python bench/profile.py node --node all [--native]              # every node process at once
    .venv/bin/python bench/profile.py summary FILE                            # a py-spy raw file as a table
    .venv/bin/python bench/profile.py breakdown FILE...                       # per callback and kind of work

Each command records with ``.venv/bin/py-spy record --nonblocking --format raw`` (the blocking mode
loses most samples in this container) and prints, per function, the share of samples in it or below
it (inclusive) and in it alone (self).  ``node`` starts the graph with ``maglev launch`` in ROS domain
$BENCH_DOMAIN_ID (default 151), attaches py-spy to the node's process (``all``: to each of them), then
stops the graph; ``--native`` records the native frames too (py-spy's blocking mode: it stops the process
at every sample, so it records fewer samples and slows the graph, but it sees rclpy's C++, Fast DDS and
the message conversions), and prints :func:`breakdown`. py-spy samples the threads that run Python only:
Fast DDS's own receive threads (a process per node) are not in the profile.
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


#: kinds of work of a sample, by the innermost frame that is not libc or the interpreter: (kind, test)
KINDS = (
    ("transport (rmw/DDS)", lambda f: any(k in f for k in ("fastrtps", "fastcdr", "eprosima", "librmw", "rmw_",
                                                           "librcl.so"))),
    ("serialisation (message objects)", lambda f: any(k in f for k in ("rosidl_generator_py", "rosidl_typesupport",
                                                                       "/msg/_", "serialization.py"))),
    ("kernels (numba)", lambda f: f.endswith("(?)")),
    ("kernel dispatch", lambda f: "_dispatcher.cpp" in f or "numba/" in f),
    ("executor, rclpy C++", lambda f: "rclpy/_rclpy_pybind11" in f),
    ("rclpy Python", lambda f: "rclpy/" in f),
    ("numpy", lambda f: "numpy" in f),
    ("our Python", lambda f: ".py:" in f),
)
_WAIT = re.compile(r"cond_timedwait|cond_wait|cond_clockwait|epoll_wait|futex|nanosleep|^poll |^select ")
_SKIP = re.compile(r"libc\.so|libstdc\+\+|ld-linux|libpthread|libpython|^malloc|^free ")


def kind_of(frames: list[str]) -> str:
    """The kind of work of one sample (its frames, outermost first): see KINDS; "waiting" when it waits."""
    if any(_WAIT.search(f) for f in frames[-3:]):
        return "waiting"
    for f in reversed(frames):
        if _SKIP.search(f):
            continue
        for kind, test in KINDS:
            if test(f):
                return kind
        return "other native"
    return "other native"


def callback_of(frames: list[str]) -> str | None:
    """What the executor was running for one sample: the node's callback, /clock's, a timer's, or the executor
    between callbacks; None outside the spin loop (start-up, shutdown)."""
    spin = [k for k, f in enumerate(frames) if f.startswith("run (") and "node_tools.py" in f]
    if not spin:
        return None
    py = [f for f in frames[spin[-1] + 1:] if ".py:" in f]
    if not py:
        return "executor (between callbacks)"
    for f in py:
        m = re.match(r"(\w+Node)\.(\w+)", f)
        if m:
            data = m.group(2).startswith(("_fast", "_slow", "_process", "_conditioned", "_currents", "_estimates",
                                          "_command"))
            return m.group(1) + ("" if data else "." + m.group(2))
        if "stepper.py" in f:
            return "PlateSimNode"
        if f.startswith("TimeSource.clock_callback") or "rosgraph_msgs/msg/_clock" in f:
            return "/clock (rclpy's time source)"
        if f.startswith("Diagnostics.publish"):
            return "Diagnostics.publish (timer)"
    ours = [f for f in py if f.split(" (")[-1].startswith("maglev")]
    return ours[0].split(" (")[0] if ours else "executor (rclpy around the callbacks)"


def breakdown(paths: list[str]) -> None:
    """Per callback (rows) and kind of work (columns, :data:`KINDS`): the share of the busy samples (not
    waiting for an event) of each py-spy raw file (``--native``), as a markdown table."""
    for path in paths:
        tab: dict = collections.defaultdict(collections.Counter)
        total = waiting = 0
        for line in Path(path).read_text().splitlines():
            stack, _, n = line.rpartition(" ")
            frames = [f.strip() for f in stack.split(";")]
            cb = callback_of(frames) if stack and "importlib" not in stack else None
            if cb is None or cb.endswith("__init__"):  # outside the spin loop, or a node being built
                continue
            kind = kind_of(frames)
            if kind == "waiting":
                waiting += int(n)
                continue
            tab[cb][kind] += int(n)
            total += int(n)
        if not total:
            print(f"{path}: no busy samples in the spin loop")
            continue
        kinds = collections.Counter()
        for c in tab.values():
            kinds.update(c)
        cols = [k for k, _ in kinds.most_common()]
        print(f"{path}: {total} busy samples in the spin loop (% of them below), {waiting} waiting "
              f"({100 * waiting / (total + waiting):.0f} % of the spin loop's)")
        print("| callback | all | " + " | ".join(cols) + " |")
        print("|---" * (len(cols) + 2) + "|")
        for cb, c in sorted(tab.items(), key=lambda kv: -sum(kv[1].values())):
            print(f"| {cb} | {100 * sum(c.values()) / total:.1f} | "
                  + " | ".join(f"{100 * c[k] / total:.1f}" for k in cols) + " |")
        print("| all | 100 | " + " | ".join(f"{100 * kinds[k] / total:.1f}" for k in cols) + " |")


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


def profile_node(node: str, seconds: float, out: str, native: bool = False) -> list[str]:
    """Record the node's process (``container``: the container; ``all``: each node's process at once) of a
    lockstep graph for `seconds`; the raw files written (`out`, or ``out.<node>`` for ``all``)."""
    env = dict(os.environ, ROS_DOMAIN_ID=os.environ.get("BENCH_DOMAIN_ID", "151"),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    container = node == "container"
    launcher = subprocess.Popen([sys.executable, "-m", "maglev_bringup.cli", "launch", "--mode", "lockstep",
                                 "--container" if container else "--no-container"], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    mode = ["--native"] if native else ["--nonblocking"]
    os.environ.setdefault("BENCH_DOMAIN_ID", env["ROS_DOMAIN_ID"])
    from bench_graph import PlateDiagnostics  # the bench's own module (bench/), its ROS domain: env's
    try:
        diag = PlateDiagnostics()  # start-up, discovery and the first blocks (kernels loaded) before recording
        running = diag.wait_running(timeout=180)
        diag.spin(2.0)
        diag.close()
        if not running:
            raise SystemExit("the graph did not step within 180 s")
        kids = subprocess.run(["ps", "--ppid", str(launcher.pid), "-o", "pid=,args="], capture_output=True,
                              text=True).stdout.splitlines()
        keys = ["plate_node", "sensor_node", "estimator_node", "controller_node", "allocator_node"] if node == "all" \
            else ["maglev_bringup.graph.container" if container else f"{node}_node"]
        targets = []
        for key in keys:
            pid = next((line.split()[0] for line in kids if key in line), None)
            if pid is None:
                raise SystemExit(f"no {key} among the launcher's children: {kids}")
            targets.append((pid, out if node != "all" else f"{out}.{key.removesuffix('_node')}"))
        spies = [subprocess.Popen([str(PYSPY), "record", *mode, "-d", str(int(seconds)), "-r", "250", "-f", "raw",
                                   "-o", path, "--pid", pid], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                 for pid, path in targets]
        for spy in spies:
            spy.wait()
    finally:
        launcher.send_signal(signal.SIGINT)
        launcher.wait(60)
    return [path for _, path in targets]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=("estimator", "loop", "node", "summary", "breakdown", "_drive_estimator",
                                     "_drive_loop"))
    ap.add_argument("file", nargs="*")
    ap.add_argument("--block", type=int, default=None)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--law", default="mfc_v")
    ap.add_argument("--node", default="estimator", help="plate (plate_sim), sensor, estimator, controller, allocator, "
                    "or container (the whole graph "
                         "in one process)")
    ap.add_argument("--out", default=None, help="raw py-spy output (default: a temporary file)")
    ap.add_argument("--native", action="store_true", help="node: native frames too (py-spy's blocking mode), "
                    "and the breakdown per callback and kind of work")
    args = ap.parse_args()
    if args.what == "summary":
        for path in args.file:
            summary(path)
        return
    if args.what == "breakdown":
        breakdown(args.file)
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
        paths = profile_node(args.node, args.seconds, out, args.native)
        for path in paths:
            summary(path)
        if args.native:
            breakdown(paths)
        return
    summary(out)


if __name__ == "__main__":
    main()

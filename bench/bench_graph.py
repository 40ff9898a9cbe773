"""The node graph against its transport floor (prints numbers; not a test).

    .venv/bin/python bench/bench_graph.py [--seconds S] [--blocks 32,8] [--clock-every N] [--baseline DIR]
                                          [--rt-blocks 1024,512,256,64,32]
                                          [--rt-seconds S | --full] [--no-realtime] [--no-rt-container]
                                          [--smoke]

Runs in ROS domain $BENCH_DOMAIN_ID (default 150), discovery on this machine only.

1. Transport floor: a bare rclpy ping-pong of what the data path sends (the raw block at the first
   block size M as CDR bytes: publish(bytes), raw subscriptions, EventsExecutor), one-hop latency =
   round trip / 2, between two processes and between two nodes of one process (the hop inside a
   container).
2. Lockstep graph: wall time per control step for each block size M, read
   from plate_sim's diagnostics, against 5 x the one-hop latency (a control
   step is five hops: plate, sensor, estimator, controller, allocator), for the
   graph in one container process (against the in-process hop and against the
   inter-process hop) and with a
   process per node (against the inter-process hop; the headline `lockstep_ratio_to_transport`).
   And the container against what its step must at least cost: the five stages' arithmetic
   (the same stages in-process, `maglev sim`) plus five in-process hops.
3. Real-time mode: for control rates f_s / M in increasing order (f_s = 32 kHz), the share of
   deadline misses (plate_sim's diagnostics: a tick whose previous block was not answered)
   over --rt-seconds (default 10 s; --full: 60 s, the issue's minute); the highest rate with
   fewer than 0.1 % misses (the graph in one container process unless --no-rt-container).
   The search stops at the first rate that fails.  For reference,
   the share of ticks a bare rclpy timer gets a whole period late on this machine.
--baseline DIR: every lockstep graph also runs from the sources of another checkout (DIR/src, e.g. an
`git archive` of the commit before a change; its kernels are cached in DIR/.cache, compiled at its first
start), alternating with this one for
each M and composition: a before/after in one run, under one load (``"tree": "baseline"`` in the JSON).
--smoke: a few seconds per graph (200 pings, lockstep M = 32 in a container for 2 s, one real-time rate
for 1 s); the numbers are rough. The exit status is 1 when a graph gave no numbers (its "error" is in the
JSON). The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import yaml

ECHO = textwrap.dedent('''
    import signal, rclpy
    from rclpy.signals import SignalHandlerOptions
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState
    from maglev_msgs_py import qos
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
    n = rclpy.create_node("bench_echo")
    pub = n.create_publisher(JointState, "/bench/pong", qos.DATA)
    n.create_subscription(JointState, "/bench/ping", pub.publish, qos.DATA, raw=True)
    ex = EventsExecutor(); ex.add_node(n)
    from rclpy.clock import Clock, ClockType
    from rclpy.task import Future
    rounds = [Future()]  # spun as node_tools.run spins a node: in C++ until a wall timer ends the round
    n.create_timer(0.05, lambda: rounds[-1].set_result(True), clock=Clock(clock_type=ClockType.STEADY_TIME))
    while not stop:
        rounds[-1] = Future()
        ex.spin_until_future_complete(rounds[-1], timeout_sec=0.2)
''')


def ping_pong(n: int, in_process: bool = False, M: int = 32) -> float:
    """Median one-hop latency (round trip / 2), s: to an echo in another process, or (in_process) to an
    echo node in this process on the same executor (the hop inside a container). The message is what the
    data path sends: plate_sim's raw block of M samples as CDR bytes, raw subscriptions (no message objects)."""
    import numpy as np
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future
    from sensor_msgs.msg import JointState

    from maglev_msgs_py import cdr, contract, qos
    echo_proc = None if in_process else subprocess.Popen([sys.executable, "-c", ECHO])
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    nodes = [rclpy.create_node("bench_ping", context=ctx)]
    got, pong = [], [Future()]

    def on_pong(_data):
        got.append(time.perf_counter())
        pong[0].set_result(True)
    pub = nodes[0].create_publisher(JointState, "/bench/ping", qos.DATA)
    nodes[0].create_subscription(JointState, "/bench/pong", on_pong, qos.DATA, raw=True)
    ex = EventsExecutor(context=ctx)
    if in_process:
        nodes.append(rclpy.create_node("bench_echo", context=ctx))
        back = nodes[1].create_publisher(JointState, "/bench/pong", qos.DATA)
        nodes[1].create_subscription(JointState, "/bench/ping", back.publish, qos.DATA, raw=True)
    for node in nodes:
        ex.add_node(node)
    n_raw = len(contract.RAW_NAMES)
    msg = cdr.JointStateCodec(contract.RAW_NAMES, M * n_raw).encode(10 ** 9, np.full(M * n_raw, 2e-3))
    t_end = time.monotonic() + 30
    while (pub.get_subscription_count() < 1 or nodes[0].count_publishers("/bench/pong") < 1) \
            and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.05)
    time.sleep(1.0)
    rtts = []
    for _ in range(n):  # the executor stays in C++ from the ping to the pong, as in a node (node_tools.run)
        k = len(got)
        pong[0] = Future()
        t0 = time.perf_counter()
        pub.publish(msg)
        ex.spin_until_future_complete(pong[0], timeout_sec=1.0)
        if len(got) > k:
            rtts.append(got[-1] - t0)
    if echo_proc is not None:
        echo_proc.terminate()
        echo_proc.wait(10)
    for node in nodes:
        node.destroy_node()
    rclpy.shutdown(context=ctx)
    rtts.sort()
    return rtts[len(rtts) // 2] / 2


DOMAIN = os.environ.get("BENCH_DOMAIN_ID", "150")
MISS_LIMIT = 1e-3  #: real-time mode: largest share of deadline misses that passes


def bench_env() -> dict:
    return dict(os.environ, ROS_DOMAIN_ID=DOMAIN, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")


def tree_env(src: str | None) -> dict:
    """The bench's environment; with `src` (a checkout's ``src`` directory) its five packages come first on
    PYTHONPATH, before this checkout's editable installs."""
    env = bench_env()
    if src:
        pkgs = sorted(str(p) for p in Path(src).iterdir() if (p / p.name / "__init__.py").exists())
        env["PYTHONPATH"] = os.pathsep.join(pkgs + [env["PYTHONPATH"]] if env.get("PYTHONPATH") else pkgs)
        # its own kernel cache: numba keys a cached kernel by its source file's time stamp, so two checkouts
        # sharing one cache would recompile each other's kernels at every start
        env["XDG_CACHE_HOME"] = str(Path(src).resolve().parent / ".cache")
    return env


@functools.lru_cache(maxsize=1)
def _params_dir() -> tempfile.TemporaryDirectory:
    """Where the graphs' parameter files live: one temporary directory per bench process, removed at its exit."""
    return tempfile.TemporaryDirectory(prefix="bench_graph_")


def start_graph(M: int, mode: str = "lockstep", container: bool = False,
                clock_every: int | None = None, extra=(), tree: str | None = None) -> subprocess.Popen:
    """`maglev launch` with block size M (a process per node, or all in one container process) on the bench's
    domain, its output discarded. clock_every: plate_sim's parameter (default: maglev.yaml's); extra: more
    `maglev launch` arguments (e.g. --bag DIR); tree: run the sources of another checkout's src (:func:`tree_env`)."""
    from maglev_bringup import config
    src = yaml.safe_load(config.default_path().read_text())
    src["/**"]["ros__parameters"]["block_size"] = M
    if clock_every is not None:
        src["/maglev/plate_sim"]["ros__parameters"]["clock_every"] = clock_every
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", prefix="bench_graph_", dir=_params_dir().name,
                                     delete=False) as f:
        f.write(yaml.safe_dump(src))
    tmp = f.name
    return subprocess.Popen([sys.executable, "-m", "maglev_bringup.cli", "launch", "--mode", mode,
                             "--params", str(tmp), "--container" if container else "--no-container", *extra],
                            env=tree_env(tree), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


class PlateDiagnostics:
    """plate_sim's diagnostics on the bench's domain, as (monotonic arrival time, {key: value}) in `seen`."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor

        from maglev_msgs_py import contract, qos
        os.environ.update(bench_env())
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("bench_diag", context=self.ctx)
        self.seen: list = []
        self.node.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, self._on_diag, qos.DIAGNOSTICS)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def _on_diag(self, arr) -> None:
        for st in arr.status:
            if st.name == "maglev/plate_sim":
                self.seen.append((time.monotonic(), {kv.key: kv.value for kv in st.values}))

    def spin(self, seconds: float, until=None) -> None:
        """Take diagnostics for `seconds` (or until ``until()``)."""
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end and not (until and until()):
            self.ex.spin_once(timeout_sec=0.1)

    def wait_running(self, timeout: float = 60.0) -> bool:
        """Wait until plate_sim reports more than 0.2 s of sim time."""
        self.spin(timeout, lambda: any(float(v.get("sim_time", 0)) > 0.2 for _, v in self.seen))
        return bool(self.seen)

    def close(self) -> None:
        import rclpy
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def step_rate(start, end) -> dict:
    """Steps per wall second between two of plate_sim's diagnostics (PlateDiagnostics.seen entries)."""
    steps = int(end[1]["steps"]) - int(start[1]["steps"])
    wall = end[0] - start[0]
    sim = float(end[1]["sim_time"]) - float(start[1]["sim_time"])
    return {"steps_per_s": steps / wall, "wall_ms_per_step": 1e3 * wall / max(steps, 1),
            "sim_per_wall": sim / wall, "wall_s": wall, "steps": steps}


def lockstep_rate(M: int, seconds: float, mode: str = "lockstep", container: bool = False,
                  clock_every: int | None = None, extra=(), src: str | None = None) -> dict:
    """Run the graph (a process per node, or all in one container process) with block size M for
    `seconds` wall seconds; plate_sim's numbers. clock_every: plate_sim's parameter (default: maglev.yaml's);
    extra: more `maglev launch` arguments (e.g. --bag DIR); src: another checkout's sources (:func:`tree_env`)."""
    proc = start_graph(M, mode, container, clock_every, extra, src)
    diag = PlateDiagnostics()
    diag.wait_running()
    start = diag.seen[-1] if diag.seen else None
    diag.spin(seconds)
    end = diag.seen[-1] if diag.seen else None
    proc.send_signal(2)
    proc.wait(30)
    diag.close()
    if not start or end is start:
        return {"M": M, "mode": mode, "container": container, "error": "no diagnostics from plate_sim"}
    out = {"M": M, "mode": mode, "container": container, **step_rate(start, end)}
    if "held_by_recorders" in end[1]:  # lockstep back-pressure: how often, how long the plate waited for a recorder
        out.update({k: end[1][k] for k in ("recorders_holding", "held_by_recorders", "held_by_recorders_s")})
    if mode == "realtime":
        misses = int(end[1]["deadline_misses"]) - int(start[1]["deadline_misses"])
        out.update({"deadline_misses": misses, "miss_ratio": misses / max(out["steps"], 1),
                    "timer_late_max_ms": float(end[1].get("timer_late_max_ms", "nan"))})
    return out


def timer_floor(period: float, seconds: float) -> dict:
    """A bare rclpy wall timer (EventsExecutor, steady clock, nothing else to do) in this process:
    the share of ticks that come at least one period late -- what the machine's scheduling alone
    does to a real-time deadline (plate_sim counts a miss when the answer is not back by the next tick)."""
    import rclpy
    from rclpy.clock import Clock, ClockType
    from rclpy.experimental import EventsExecutor
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bench_timer", context=ctx)
    late, prev = [], [None]

    def tick():
        now = time.monotonic()
        if prev[0] is not None:
            late.append(now - prev[0] - period)
        prev[0] = now
    node.create_timer(period, tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.05)
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    late.sort()
    n = max(1, len(late))
    return {"ticks": len(late), "late_share": sum(1 for x in late if x >= period) / n,
            "late_max_ms": 1e3 * (late[-1] if late else 0.0),
            "late_p99_ms": 1e3 * late[int(0.99 * (n - 1))] if late else 0.0}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0, help="lockstep: wall seconds per block size")
    ap.add_argument("--blocks", default="32,8", help="lockstep block sizes (the first one gives the headline ratio)")
    ap.add_argument("--clock-every", type=int,
                    help="plate_sim's clock_every for the lockstep runs (default: maglev.yaml's)")
    ap.add_argument("--pings", type=int, default=2000)
    ap.add_argument("--rt-blocks", default="1024,512,256,64,32",
                    help="real time: block sizes (tried from the slowest control rate up)")
    ap.add_argument("--rt-seconds", type=float, default=10.0, help="real time: wall seconds per rate")
    ap.add_argument("--full", action="store_true", help="a minute per real-time rate")
    ap.add_argument("--no-realtime", action="store_true")
    ap.add_argument("--rt-container", action=argparse.BooleanOptionalAction, default=True,
                    help="real time: the graph in one container process (default) or a process per node")
    ap.add_argument("--smoke", action="store_true", help="a few seconds per graph: lockstep in a container only, "
                    "one real-time rate")
    ap.add_argument("--baseline", help="also run every lockstep graph from DIR/src (another checkout), alternating "
                    "with this one: before/after in one run")
    ap.add_argument("--compositions", default="container,processes",
                    help="lockstep: container, processes or both (comma-separated)")
    args = ap.parse_args()
    if args.smoke:
        args.pings, args.blocks, args.seconds, args.rt_blocks, args.rt_seconds = 200, "32", 2.0, "1024", 1.0
    os.environ.update(bench_env())  # the ping-pong too
    M0 = int(args.blocks.split(",")[0])
    hop = ping_pong(args.pings, M=M0)
    hop_in = ping_pong(args.pings, in_process=True, M=M0)
    floors = {False: hop, True: hop_in}
    print(f"transport floor (the raw block at M={M0} as CDR bytes): one hop {hop * 1e6:.0f} us between two "
          f"processes, {hop_in * 1e6:.0f} us between two nodes of one process (medians of {args.pings} round trips "
          f"/ 2); 5 hops {5 * hop * 1e3:.3f} ms and {5 * hop_in * 1e3:.3f} ms")
    out = {"one_hop_us": hop * 1e6, "one_hop_in_process_us": hop_in * 1e6, "lockstep": []}
    comps = {"container": True, "processes": False}
    containers = (True,) if args.smoke else tuple(comps[c] for c in args.compositions.split(","))
    trees = (("baseline", str(Path(args.baseline) / "src")), ("this", None)) if args.baseline else (("this", None),)
    for M in (int(x) for x in args.blocks.split(",")):
        for container, (tree, src) in ((c, t) for c in containers for t in trees):
            r = lockstep_rate(M, args.seconds, container=container, clock_every=args.clock_every, src=src)
            r["tree"] = tree
            what = ("container" if container else "a process per node") + (f" ({tree})" if args.baseline else "")
            if "error" not in r:
                floor = floors[container]
                r["ratio_to_transport"] = r["wall_ms_per_step"] / (5 * floor * 1e3)
                r["ratio_to_interprocess_transport"] = r["wall_ms_per_step"] / (5 * hop * 1e3)
                print(f"lockstep M={M}, {what}: {r['steps_per_s']:.0f} steps/s, {r['wall_ms_per_step']:.3f} ms per "
                      f"step = {r['ratio_to_transport']:.2f} x its floor (5 hops of {floor * 1e6:.0f} us), "
                      f"{r['sim_per_wall']:.2f} sim-s per wall-s")
            else:
                print(f"lockstep M={M}, {what}: {r['error']}")
            out["lockstep"].append(r)
    first = {r["container"]: r for r in out["lockstep"] if r["M"] == M0 and r["tree"] == "this"}
    # headline: the graph (a process per node) against the inter-process hop; then the container
    # against its own (in-process) hop and against the inter-process one
    out["lockstep_ratio_to_transport"] = first.get(False, {}).get("ratio_to_transport")
    out["lockstep_container_ratio_to_transport"] = first.get(True, {}).get("ratio_to_transport")
    out["lockstep_container_ratio_to_interprocess_transport"] = \
        first.get(True, {}).get("ratio_to_interprocess_transport")
    # the container's limit with the stages' arithmetic included: the same five stages in-process
    # (maglev sim, the graph's default law and M, best of 3) plus five in-process hops
    from bench_core import sim_factor

    from maglev_bringup import config
    from maglev_control.stages import sampling
    fs = sampling(config.load()["plate_sim"])[0]
    core_ms = min(1e3 * (M0 / fs) / sim_factor("mbc", M0, seconds=0.5 if args.smoke else 2.0)
                  for _ in range(1 if args.smoke else 3))
    out["core_ms_per_step"] = core_ms
    if True in first and "wall_ms_per_step" in first[True]:
        limit = core_ms + 5 * hop_in * 1e3
        out["lockstep_container_ratio_to_compute_and_transport"] = first[True]["wall_ms_per_step"] / limit
        print(f"lockstep M={M0}, container against its stages in-process ({core_ms:.3f} ms per step) + 5 in-process "
              f"hops: {out['lockstep_container_ratio_to_compute_and_transport']:.2f} x")
    out["lockstep_sim_per_wall"] = {("container" if c else "processes"): r.get("sim_per_wall")
                                    for c, r in first.items()}
    if not args.no_realtime:
        rt_seconds = 60.0 if args.full else args.rt_seconds
        out["realtime"], out["realtime_max_rate_hz"] = [], None
        for M in sorted((int(x) for x in args.rt_blocks.split(",")), reverse=True):
            r = lockstep_rate(M, rt_seconds, mode="realtime", container=args.rt_container)
            r["rate_hz"] = fs / M
            r["bare_timer"] = timer_floor(M / fs, min(rt_seconds, 5.0))
            out["realtime"].append(r)
            if "error" in r:
                print(f"real time {fs / M:.0f} Hz (M={M}): {r['error']}")
                break
            ok = r["miss_ratio"] < MISS_LIMIT
            bt = r["bare_timer"]
            print(f"real time {fs / M:.0f} Hz (M={M}): {r['deadline_misses']} deadline misses in {r['steps']} blocks "
                  f"({100 * r['miss_ratio']:.3f} %) over {r['wall_s']:.0f} s, plate_sim's timer up to "
                  f"{r['timer_late_max_ms']:.0f} ms late in the last report -> {'pass' if ok else 'fail'}; a bare "
                  f"rclpy timer alone: {100 * bt['late_share']:.2f} % of {bt['ticks']} ticks a period late "
                  f"(max {bt['late_max_ms']:.0f} ms)")
            if not ok:
                break
            out["realtime_max_rate_hz"] = fs / M
        print(f"real time: highest control rate with < {100 * MISS_LIMIT:.1f} % misses: "
              f"{out['realtime_max_rate_hz']} Hz "
              f"({rt_seconds:.0f} s per rate)")
    failed = [r for r in out["lockstep"] + out.get("realtime", []) if "error" in r]
    if failed:
        out["error"] = "; ".join(f"{r['mode']} M={r['M']}: {r['error']}" for r in failed)
    print(json.dumps(out))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

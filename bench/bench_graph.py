"""Benchmark of the node graph (prints numbers; not a test).

    .venv/bin/python bench/bench_graph.py [--seconds S] [--blocks 32,8]

1. Transport floor: a bare rclpy ping-pong between two processes
   (JointState of 8 doubles, EventsExecutor), one-hop latency = round trip / 2.
2. Lockstep graph: wall time per control step for each block size M, read
   from plate_sim's diagnostics, against 5 x the one-hop latency (a control
   step is five hops: plate, sensor, estimator, controller, allocator).
The last line is one JSON object.
"""
from __future__ import annotations

import argparse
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
    n.create_subscription(JointState, "/bench/ping", pub.publish, qos.DATA)
    ex = EventsExecutor(); ex.add_node(n)
    while not stop:
        ex.spin_once(timeout_sec=0.1)
''')


def ping_pong(n: int) -> float:
    """Median one-hop latency, s."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState

    from maglev_msgs_py import qos
    echo = subprocess.Popen([sys.executable, "-c", ECHO])
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bench_ping", context=ctx)
    got = []
    pub = node.create_publisher(JointState, "/bench/ping", qos.DATA)
    node.create_subscription(JointState, "/bench/pong", lambda m: got.append(time.perf_counter()), qos.DATA)
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    msg = JointState(name=[f"x{i}" for i in range(8)], position=[0.0] * 8)
    t_end = time.monotonic() + 30
    while (pub.get_subscription_count() < 1 or node.count_publishers("/bench/pong") < 1) and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.05)
    time.sleep(1.0)
    rtts = []
    for _ in range(n):
        k = len(got)
        t0 = time.perf_counter()
        pub.publish(msg)
        while len(got) == k and time.perf_counter() - t0 < 1.0:
            ex.spin_once(timeout_sec=0.01)
        if len(got) > k:
            rtts.append(got[-1] - t0)
    echo.terminate()
    echo.wait(10)
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    rtts.sort()
    return rtts[len(rtts) // 2] / 2


def lockstep_rate(M: int, seconds: float) -> dict:
    """Run the graph in lockstep with block size M for `seconds` wall seconds; plate_sim's numbers."""
    from maglev_bringup import config
    src = yaml.safe_load(config.default_path().read_text())
    src["/**"]["ros__parameters"]["block_size"] = M
    tmp = Path(tempfile.mkdtemp()) / "bench.yaml"
    tmp.write_text(yaml.safe_dump(src))
    env = dict(os.environ, ROS_DOMAIN_ID=os.environ.get("BENCH_DOMAIN_ID", "97"),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.Popen([sys.executable, "-m", "maglev_bringup.cli", "launch", "--params", str(tmp)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor

    from maglev_msgs_py import contract, qos
    os.environ.update(env)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bench_diag", context=ctx)
    seen = []

    def on_diag(arr):
        for st in arr.status:
            if st.name == "maglev/plate_sim":
                seen.append((time.monotonic(), {kv.key: kv.value for kv in st.values}))
    node.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, on_diag, qos.DIAGNOSTICS)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end and not any(float(v.get("sim_time", 0)) > 0.2 for _, v in seen):
        ex.spin_once(timeout_sec=0.1)
    start = seen[-1] if seen else None
    t_stop = time.monotonic() + seconds
    while time.monotonic() < t_stop:
        ex.spin_once(timeout_sec=0.1)
    end = seen[-1] if seen else None
    proc.send_signal(2)
    proc.wait(30)
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    if not start or end is start:
        return {"M": M, "error": "no diagnostics from plate_sim"}
    steps = int(end[1]["steps"]) - int(start[1]["steps"])
    wall = end[0] - start[0]
    sim = float(end[1]["sim_time"]) - float(start[1]["sim_time"])
    return {"M": M, "steps_per_s": steps / wall, "wall_ms_per_step": 1e3 * wall / max(steps, 1),
            "sim_per_wall": sim / wall}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--blocks", default="32,8")
    ap.add_argument("--pings", type=int, default=2000)
    args = ap.parse_args()
    hop = ping_pong(args.pings)
    print(f"transport floor: one hop {hop * 1e6:.0f} us (median of {args.pings} round trips / 2); "
          f"5 hops {5 * hop * 1e3:.3f} ms")
    out = {"one_hop_us": hop * 1e6, "lockstep": []}
    for M in (int(x) for x in args.blocks.split(",")):
        r = lockstep_rate(M, args.seconds)
        if "error" not in r:
            r["ratio_to_transport"] = r["wall_ms_per_step"] / (5 * hop * 1e3)
            print(f"lockstep M={M}: {r['steps_per_s']:.0f} steps/s, {r['wall_ms_per_step']:.3f} ms per step "
                  f"({r['ratio_to_transport']:.2f} x 5 hops), {r['sim_per_wall']:.2f} sim-s per wall-s")
        else:
            print(f"lockstep M={M}: {r['error']}")
        out["lockstep"].append(r)
    print(json.dumps(out))


if __name__ == "__main__":
    main()

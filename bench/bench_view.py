"""The live view's cost to the graph: the lockstep step rate with and without `maglev view` and a client (numbers).

    .venv/bin/python bench/bench_view.py [--seconds S] [--rounds N] [--container] [--rate HZ] [--block M]
                                         [--priority idle|normal] [--bare [originals|copies|none|clients]] [--smoke]

Runs in ROS domain $BENCH_DOMAIN_ID (default 150), discovery on this machine only. One lockstep
graph (bench_graph.start_graph) runs throughout; the windows alternate: without a viewer (no
view process at all), then with `maglev view` running and a Foxglove client (websockets)
connected and subscribed to every channel, N rounds of each, --seconds per window (default 10),
(--bare [originals|copies|none|clients]: a process that only subscribes to the four data topics, or to their decimated
copies (contract.DECIMATED, what the view takes at rates up to 250 Hz), and never takes a message, under
SCHED_IDLE with --priority idle),
each window measured from plate_sim's diagnostics (bench_graph.PlateDiagnostics), and the CPU
time the view process and the graph's processes took in it (psutil), and the client's (its thread's). Alternating on one
graph keeps the machine's drift out of the ratio; on a machine shared with other work the windows
still differ by tens of percent, so take several rounds. The issue's goal: the rate with a
viewer within 5 % of the rate without (ratio >= 0.95). --smoke: one round of 2 s windows (that it runs; the
numbers mean little). When the graph or the viewer gives no numbers it exits 1 with one line saying why.
The last line is one JSON object.
"""
from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import textwrap
import threading
import time

import psutil
from bench_graph import PlateDiagnostics, bench_env, start_graph, step_rate


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Viewer:
    """`maglev view` on the bench's domain and a Foxglove client subscribed to every channel (its own thread)."""

    def __init__(self, rate: float, priority: str = "normal", client_priority: str = "normal"):
        self.client_priority = client_priority
        self.port = _free_port()
        self.proc = subprocess.Popen([sys.executable, "-m", "maglev_bringup.cli", "view", "--port", str(self.port),
                                      "--rate", str(rate), "--priority", priority], env=bench_env(),
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.messages = 0
        self.cpu_s = 0.0  #: the client thread's CPU time, s (time.thread_time)
        self.subscribed = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._client()), daemon=True)
        self._thread.start()

    async def _client(self) -> None:
        import websockets
        if self.client_priority == "idle":  # this thread only (Linux: pid 0 is the calling thread)
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
        for _ in range(300):
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{self.port}", max_size=None,
                                              subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"])
                break
            except OSError:
                await asyncio.sleep(0.1)
        else:
            return
        async with ws:
            while not self._stop.is_set():
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.2)
                except asyncio.TimeoutError:
                    continue
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg.get("op") == "advertise":
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": c["id"], "channelId": c["id"]} for c in msg["channels"]]}))
                elif frame[0] == 1:
                    self.messages += 1
                    self.cpu_s = time.thread_time()
                    if self.messages >= 50:
                        self.subscribed.set()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(10)
        self.proc.send_signal(2)
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def _cpu(procs) -> float:
    total = 0.0
    for p in procs:
        try:
            t = p.cpu_times()
            total += t.user + t.system
        except psutil.Error:
            pass
    return total


BARE = textwrap.dedent('''
    import signal, sys, time, rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import UInt8MultiArray
    from maglev_bringup.graph.view import OBSERVER_QOS
    from maglev_msgs_py import contract
    rclpy.init()
    stop = []
    signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
    node = rclpy.create_node("bench_bare_subscriber")
    topics = (contract.ESTIMATES, contract.COMMAND, contract.CURRENTS, contract.PLATE_STATE)
    kind = JointState
    if sys.argv[1] == "copies":  # their batches (contract.DECIMATED_BATCH_S)
        topics, kind = [contract.DECIMATED[t] for t in topics], UInt8MultiArray
    elif sys.argv[1] in ("none", "clients"):  # a participant on the domain (with the view's service clients)
        topics = []
    if sys.argv[1] == "clients":  # the view's parameter and Trigger clients, never called
        from rclpy.parameter_client import AsyncParameterClient
        from std_srvs.srv import Trigger
        from maglev_bringup.graph.view import SERVICES
        from maglev_bringup.view.params import node_path
        clients = [AsyncParameterClient(node, node_path(n)) for n in contract.NODES]
        clients += [node.create_client(Trigger, name) for name in SERVICES]
    subs = [node.create_subscription(kind, t, lambda m: None, OBSERVER_QOS, raw=True) for t in topics]
    while not stop:  # never takes a message: what the middleware alone costs the graph
        time.sleep(0.1)
''')


class BareSubscriber:
    """A process that subscribes to the view's four data topics with its QoS and never takes a message."""

    def __init__(self, priority: str = "normal", topics: str = "originals"):
        idle = ["chrt", "--idle", "0"] if priority == "idle" else []
        self.proc = subprocess.Popen([*idle, sys.executable, "-c", BARE, topics], env=bench_env())
        self.messages = 0
        self.cpu_s = 0.0
        self.subscribed = threading.Event()
        threading.Timer(8.0, self.subscribed.set).start()  # discovery and matching

    def close(self) -> None:
        self.proc.terminate()
        self.proc.wait(20)


def window(diag: PlateDiagnostics, seconds: float, graph: psutil.Process, view: psutil.Process | None = None) -> dict:
    """plate_sim's step rate over the next `seconds` (from the first diagnostics in the window to the last), and
    the CPU the graph's processes and the view took, % of one core."""
    diag.spin(0.3)  # what queued while this thread waited (closing a viewer) arrives now, stamped late: not a start
    n0 = len(diag.seen)
    diag.spin(1.5, lambda: len(diag.seen) > n0)  # a fresh report to start from
    nodes = graph.children(recursive=True) + [graph]
    c0, v0, t0 = _cpu(nodes), _cpu([view] if view else []), time.monotonic()
    start = diag.seen[-1]
    diag.spin(seconds)
    out = step_rate(start, diag.seen[-1])
    wall = time.monotonic() - t0
    out["graph_cpu_pct"] = 100 * (_cpu(nodes) - c0) / wall
    if view is not None:
        out["view_cpu_pct"] = 100 * (_cpu([view]) - v0) / wall
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0, help="wall seconds per window")
    ap.add_argument("--rounds", type=int, default=4, help="windows without and with a viewer (alternating)")
    ap.add_argument("--container", action="store_true", help="the graph in one container process")
    ap.add_argument("--rate", type=float, default=250.0, help="the view's --rate (0: full rate)")
    ap.add_argument("--block", type=int, default=32, help="block size M")
    ap.add_argument("--priority", choices=("idle", "normal"), default="normal", help="the view's --priority")
    ap.add_argument("--bare", nargs="?", const="originals", choices=("originals", "copies", "none", "clients"),
                    help="instead of the view: a process that subscribes to the four data topics (the originals, or "
                         "their decimated copies) with the view's QoS and never takes a message (the middleware's "
                         "share of the cost); none: a node that subscribes to nothing (another participant alone); "
                         "clients: that node with the view's parameter and Trigger clients, never called")
    ap.add_argument("--client-priority", choices=("idle", "normal"), default="normal",
                    help="the bench's Foxglove client thread under SCHED_IDLE (a client that takes no core from the "
                         "graph, as a Foxglove on another machine) or the normal scheduler")
    ap.add_argument("--smoke", action="store_true", help="one round of 2 s windows")
    args = ap.parse_args()
    if args.smoke:
        args.seconds, args.rounds = 2.0, 1
    proc = start_graph(args.block, container=args.container)
    graph = psutil.Process(proc.pid)
    diag = PlateDiagnostics()
    out = {"container": args.container, "M": args.block, "view_rate_hz": args.rate, "view_priority": args.priority,
           "bare": args.bare, "without": [], "with": []}
    try:
        if not diag.wait_running():
            raise SystemExit("no diagnostics from plate_sim")
        diag.spin(3.0)  # past the lift-off's start
        for _ in range(args.rounds):
            out["without"].append(window(diag, args.seconds, graph))
            viewer = (BareSubscriber(args.priority, args.bare) if args.bare
                      else Viewer(args.rate, args.priority, args.client_priority))
            try:
                t0 = time.monotonic()
                diag.spin(60.0, viewer.subscribed.is_set)
                if not viewer.subscribed.is_set():
                    raise SystemExit("the viewer's client got no data within 60 s")
                n0, c0 = viewer.messages, viewer.cpu_s
                w = window(diag, args.seconds, graph, psutil.Process(viewer.proc.pid))
                w["client_messages_per_s"] = (viewer.messages - n0) / w["wall_s"]
                w["client_cpu_pct"] = 100 * (viewer.cpu_s - c0) / w["wall_s"]
                w["viewer_start_s"] = time.monotonic() - t0 - w["wall_s"]
                out["with"].append(w)
            finally:
                viewer.close()
    finally:
        diag.close()
        proc.send_signal(2)
        proc.wait(30)
    for key in ("without", "with"):
        out[f"{key}_steps_per_s"] = sum(w["steps"] for w in out[key]) / sum(w["wall_s"] for w in out[key])
    out["ratio_with_to_without"] = out["with_steps_per_s"] / out["without_steps_per_s"]
    ratio = out["ratio_with_to_without"]
    out["view_cpu_pct"] = sum(w["view_cpu_pct"] for w in out["with"]) / len(out["with"])
    out["load_average_1min"] = os.getloadavg()[0]
    what = "one container process" if args.container else "a process per node"
    what += f", a bare subscriber of the {args.bare} instead of the view" if args.bare else ""
    for a, b in zip(out["without"], out["with"]):
        print(f"window: without a viewer {a['steps_per_s']:.0f} steps/s (graph {a['graph_cpu_pct']:.0f} % CPU), with "
              f"{b['steps_per_s']:.0f} steps/s (graph {b['graph_cpu_pct']:.0f} %, view {b['view_cpu_pct']:.1f} % CPU; "
              f"client: {b['client_messages_per_s']:.0f} messages/s, {b['client_cpu_pct']:.1f} % CPU)")
    print(f"lockstep M={args.block}, {what}, view at {args.rate:g} Hz ({args.priority}): "
          f"{out['without_steps_per_s']:.0f} steps/s "
          f"without a viewer, {out['with_steps_per_s']:.0f} with one connected: ratio {ratio:.3f} "
          f"({'within' if ratio >= 0.95 else 'NOT within'} 5 %); the view took {out['view_cpu_pct']:.1f} % of one "
          f"core; load average {out['load_average_1min']:.1f} on {os.cpu_count()} cores")
    print(json.dumps(out))


if __name__ == "__main__":
    main()

"""`maglev launch`: start the maglev graph without the `launch` package, supervise it, stop it on a signal.

    maglev launch [--mode lockstep|realtime] [--params FILE] [--network] [--container] [--rt-priority N]
                  [--set NODE.PARAM=VALUE ...] [--exit-on-failure] [--respawn [S]] [--bag DIR]
                  [--view [--view-port P] [--view-rate HZ]]

The graph and its processes are :class:`maglev_bringup.graph.launcher.Graph`.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from maglev_common.params import sampling
from maglev_msgs_py import scheduling

from ..config import load, parse_overrides
from ..errors import ConfigError
from ..graph.launcher import DEFAULT_STOP_TIMEOUT, DISCOVERY_ENV, MODES, Graph, discovery, read_graph

EPILOG = f"""\
environment:
  ROS_DOMAIN_ID                   honoured as set (printed at start); default 0
  {DISCOVERY_ENV}   LOCALHOST unless you set it (over UDP on 127.0.0.1 only); --network sets SUBNET
  {scheduling.ENV}              --rt-priority sets it for the nodes; a node reads it itself

The nodes and the default mode come from the parameters file's /maglev/launcher
section (nodes: ["package/executable", ...] in start order). Every output line
of a node is prefixed with [node]. SIGINT/SIGTERM is forwarded to every node;
nodes still running after {DEFAULT_STOP_TIMEOUT / 2:.0f} s get SIGTERM, after {DEFAULT_STOP_TIMEOUT:.0f} s SIGKILL
(a second Ctrl-C kills at once). A node that dies on its own
is reported with its exit code; the others keep running unless --exit-on-failure.
Exit status: 0 after a clean stop, 1 if a node failed or had to be killed,
2 for a configuration error."""


def add_parser(sub) -> None:
    """Add `maglev launch` to the subparsers `sub`."""
    p = sub.add_parser("launch", help="start the ROS 2 graph, one process per node (no `launch` package needed)",
                       description="Start the maglev graph, one process per node.")
    p.set_defaults(func=run)
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = EPILOG
    p.add_argument("--mode", choices=MODES, help="lockstep: plate_sim drives sim time (/clock), every node uses "
                   "sim time; realtime: wall clock (default: the file's /maglev/launcher mode)")
    p.add_argument("--params", metavar="FILE",
                   help="parameters file given to every node (default: the package's maglev.yaml)")
    p.add_argument("--network", action="store_true", help=f"discover across the subnet ({DISCOVERY_ENV}=SUBNET) "
                   "instead of this machine only")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="NODE.PARAM=VALUE",
                   help="override one parameter of one node (repeatable; VALUE is YAML, e.g. controller.kp=4000.0)")
    p.add_argument("--container", action=argparse.BooleanOptionalAction, default=None,
                   help="every node in one process on one executor, as a component container (lockstep runs "
                        "about 3x faster); --no-container: a process per node (default: the file's "
                        "/maglev/launcher container, false)")
    p.add_argument("--rt-priority", type=int, default=None, metavar="N",
                   help="1-99: once up, every node process runs its threads under SCHED_FIFO at priority N (real "
                        "time on a loaded machine; needs CAP_SYS_NICE or `ulimit -r`); 0: the normal scheduler "
                        "(default: the file's /maglev/launcher rt_priority, 0)")
    p.add_argument("--exit-on-failure", action="store_true", help="stop the whole graph when one node dies")
    p.add_argument("--respawn", type=float, nargs="?", const=1.0, default=None, metavar="S",
                   help="start a node that died on its own again after S seconds (default 1; like ros2 launch's "
                        "respawn=True)")
    p.add_argument("--calibrate", action=argparse.BooleanOptionalAction, default=True,
                   help="real time: first measure what this machine sustains (the stages and a message between "
                        "processes, about a second) and say in one line whether M/f_s can be kept up with "
                        "(default: on; maglev_bringup.graph.capacity)")
    p.add_argument("--view", action="store_true",
                   help="also serve the graph to Foxglove, live: `maglev view` beside the nodes (stopped with them)")
    p.add_argument("--view-port", type=int, default=8765, metavar="P", help="--view: the server's port (default 8765)")
    p.add_argument("--view-rate", default="250", metavar="HZ",
                   help="--view: the data channels' rate, Hz (default 250; 0: full rate)")
    p.add_argument("--bag", metavar="DIR", help="record every /maglev topic, /diagnostics and /clock to this rosbag2 "
                   "(MCAP) directory with a recorder that is part of the run: in lockstep the plate waits for it "
                   "rather than let it lose a block (recorder.hold; --set recorder.hold=false: an observer)")
    p.add_argument("--stop-timeout", type=float, default=DEFAULT_STOP_TIMEOUT, metavar="S",
                   help="seconds to wait for the nodes after SIGINT/SIGTERM before SIGKILL "
                        f"(default {DEFAULT_STOP_TIMEOUT:.0f})")


def calibrate(graph: Graph) -> str:
    """The one line on what this machine sustains in real time against the graph's M/f_s (graph.capacity)."""
    import yaml

    from ..graph.capacity import Capacity, free_cores, message_cost  # rclpy: only when it is needed
    from ..offline.calibration import block_time

    cfg = load(graph.params_file)
    for label, values in graph.parameters.items():  # the --set overrides (block_size, fs, ...)
        cfg.setdefault(label, {}).update({k: yaml.safe_load(v) for k, v in values.items()})
    fs, M = sampling(cfg["plate_sim"])
    cores = free_cores()
    cap = Capacity(block_time(cfg), message_cost(M, not graph.container, env=graph.env), cores, graph.container)
    return cap.line(M / fs)


def _stop_view(view: subprocess.Popen, timeout: float) -> None:
    """Stop the view's process: SIGINT, then SIGKILL after `timeout` s."""
    if view.poll() is None:
        view.send_signal(signal.SIGINT)
    try:
        view.wait(timeout)
    except subprocess.TimeoutExpired:
        view.kill()
        view.wait()


def run(args) -> int:
    """The `maglev launch` command: start, supervise, forward signals, stop."""
    overrides, nodes = parse_overrides(args.overrides), None
    if args.bag:
        if Path(args.bag).exists():
            raise ConfigError(f"--bag {args.bag}: it already exists (refusing to overwrite a bag)")
        nodes = [n for n in read_graph(args.params).nodes] + ["maglev_bringup/recorder"]
        overrides = {"recorder.bag": str(Path(args.bag).resolve()), "recorder.hold": "true", **overrides}
    graph = Graph(mode=args.mode, params=args.params, overrides=overrides, nodes=nodes,
                  network=args.network, exit_on_failure=args.exit_on_failure, stop_timeout=args.stop_timeout,
                  respawn=args.respawn, container=args.container, rt_priority=args.rt_priority)
    env = graph.env
    source = "from the environment" if os.environ.get("ROS_DOMAIN_ID") else "default"
    graph.say(f"ROS_DOMAIN_ID={graph.domain_id} ({source}), {discovery(env)}, "
              f"mode {graph.mode}, params {graph.params_file}"
              + (f", {len(graph.nodes)} nodes in one container process" if graph.container else "")
              + (f", SCHED_FIFO priority {graph.rt_priority}" if graph.rt_priority else ""))
    if graph.mode == "realtime" and args.calibrate and "plate_sim" in graph.parameters:
        try:
            graph.say(calibrate(graph))
        except Exception as exc:  # noqa: BLE001 - a calibration that fails must not stop the graph
            graph.say(f"real time: could not measure what this machine sustains ({type(exc).__name__}: {exc})")
    received: list[int] = []
    view = None

    def on_signal(signum, frame):  # noqa: ARG001
        if received:  # a second signal: do not wait any longer
            graph.kill()
        received.append(signum)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        graph.start()
        graph.say("started " + ", ".join(f"{lab} (pid {pid})" for lab, pid in graph.pids().items()))
        if args.view:  # the same server as `maglev view`, in its own process on the graph's domain
            view = subprocess.Popen([sys.executable, "-m", "maglev_bringup.cli", "view", "--port", str(args.view_port),
                                     "--rate", str(args.view_rate)], env=env, stdin=subprocess.DEVNULL)
            graph.say(f"view (pid {view.pid}) on ws://127.0.0.1:{args.view_port}")
        while not received and graph.any_alive() and not (graph.exit_on_failure and graph.failed.is_set()):
            time.sleep(0.1)
        sig = signal.SIGTERM if received and received[0] != signal.SIGINT else signal.SIGINT
        if view is not None:
            _stop_view(view, graph.stop_timeout)
        if received:
            graph.say(f"{signal.Signals(received[0]).name}: stopping {len(graph.nodes)} nodes")
        elif not graph.any_alive():
            graph.say("every node has exited")
        graph.stop(sig)
    finally:
        if view is not None:
            _stop_view(view, graph.stop_timeout)
        graph.cleanup()
        for s, h in previous.items():
            signal.signal(s, h)
    if graph.failures:
        graph.say("stopped; failed: " + ", ".join(f"{lab} (exit code {code})" for lab, code in graph.failures))
        return 1
    if not received:  # every node ended by itself
        return 1
    graph.say("stopped cleanly" if graph.clean_stop else "stopped, not cleanly")
    return 0 if graph.clean_stop else 1

"""`maglev experiment NAME --law LAW`: one of Section 4's experiments through the node graph.

The runner starts the graph (lockstep, plate waiting for `start`), then drives
it only through its public interface, as a user with `ros2` would:
- parameters: the controller's `law`, the plate's `stop_at` and `faults.<kind>.*`;
- the fault services `inject_<kind>` (each fault scheduled at its sim time);
- the reference topic (a JointTrajectory of the scenario's waypoints);
- the plate's `start` service.
It collects the controller's commands (y_r, y_hat, e_hat per control step) and
the allocator's saturation flags until the scenario's duration, then computes
the same metrics as `maglev sim` (in lockstep the numbers are identical).
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from maglev_msgs_py import contract

from .metrics import evaluate
from .scenarios import Scenario, load


class ExperimentError(RuntimeError):
    """A run that could not be completed; the message says why in one line."""


class _Client:
    """An rclpy node of the runner on its own context (the graph's domain)."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState

        from maglev_msgs_py import qos
        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("maglev_experiment", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.commands: dict[int, dict] = {}
        self.saturated: dict[int, np.ndarray] = {}
        self.node.create_subscription(JointState, contract.COMMAND, self._on_command, qos.DATA)
        self.node.create_subscription(JointState, contract.CURRENTS, self._on_currents, qos.DATA)

    def _on_command(self, msg):
        from maglev_msgs_py import convert
        kind = msg.name[0][:-1]
        self.commands[convert.stamp_ns(msg)] = convert.msg_to_values(msg, contract.command_spec(kind))

    def _on_currents(self, msg):
        from maglev_msgs_py import convert
        self.saturated[convert.stamp_ns(msg)] = convert.msg_to_values(msg, contract.CURRENTS_SPEC)["saturated"]

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def call(self, future, what: str, timeout: float = 20.0):
        self.ex.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done():
            raise ExperimentError(f"no answer from {what} within {timeout:g} s")
        return future.result()

    def set_params(self, node: str, values: dict) -> None:
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient
        client = AsyncParameterClient(self.node, f"{contract.NAMESPACE}/{node}")
        if not client.wait_for_services(timeout_sec=30.0):
            raise ExperimentError(f"node {node} has no parameter services")
        res = self.call(client.set_parameters([Parameter(k, value=v) for k, v in values.items()]),
                        f"{node}/set_parameters")
        for name, r in zip(values, res.results):
            if not r.successful:
                raise ExperimentError(f"{node}.{name}: {r.reason}")

    def trigger(self, service: str) -> str:
        from std_srvs.srv import Trigger
        cli = self.node.create_client(Trigger, service)
        if not cli.wait_for_service(timeout_sec=30.0):
            raise ExperimentError(f"service {service} is not available")
        res = self.call(cli.call_async(Trigger.Request()), service)
        if not res.success:
            raise ExperimentError(f"{service}: {res.message}")
        return res.message

    def close(self):
        self.node.destroy_node()
        self.ex.shutdown()
        self.rclpy.shutdown(context=self.ctx)


def describe(scenario: Scenario, law: str) -> dict:
    """What a recorded bag needs to be analysed on its own (published latched on contract.EXPERIMENT)."""
    return {"experiment": scenario.name, "law": law, "duration": scenario.duration,
            "evaluation": list(scenario.evaluation), "fault_time": min((f.t for f in scenario.faults), default=None)}


def drive(client: _Client, scenario: Scenario, law: str, progress=None, timeout: float = 600.0) -> dict:
    """Drive a running graph (plate waiting for `start`) through one scenario; returns the run's arrays."""
    from std_msgs.msg import String
    from trajectory_msgs.msg import JointTrajectory

    from maglev_msgs_py import convert, qos
    info = client.node.create_publisher(String, contract.EXPERIMENT, qos.LATCHED)
    info.publish(String(data=json.dumps(describe(scenario, law))))
    client.set_params(contract.CONTROLLER_NODE, {"law": law})
    client.set_params(contract.PLATE_NODE, {"stop_at": float(scenario.duration)})
    for f in scenario.faults:
        settings = {f"faults.{f.kind}.channel": f.channel, f"faults.{f.kind}.value": float(f.value),
                    f"faults.{f.kind}.at": float(f.t), f"faults.{f.kind}.delay": 0.0,
                    f"faults.{f.kind}.duration": 0.0 if f.t_end is None else float(f.t_end - f.t)}
        client.set_params(contract.PLATE_NODE, settings)
        client.trigger(contract.INJECT_SERVICE[f.kind])
    wp = scenario.trajectory().waypoints
    pub = client.node.create_publisher(JointTrajectory, contract.REFERENCE, qos.REFERENCE)
    pub.publish(convert.trajectory_to_msg(wp.t, wp.pos, wp.vel, wp.acc))
    t0 = time.monotonic()
    while client.node.count_subscribers(contract.REFERENCE) < 1 or pub.get_subscription_count() < 1:
        client.spin(0.05)
        if time.monotonic() - t0 > 30:
            raise ExperimentError("the controller does not subscribe to the reference")
    client.spin(0.3)  # let the latched reference arrive before the first block
    client.trigger(f"{contract.NAMESPACE}/{contract.PLATE_NODE}/start")
    n_steps = None
    last_progress = t_last = time.monotonic()
    n_seen = 0
    while True:
        client.spin(0.1)
        stamps = client.commands.keys() & client.saturated.keys()
        t_sim = max(client.commands) * 1e-9 if client.commands else 0.0
        if progress is not None and time.monotonic() - last_progress > 0.2:
            progress(min(t_sim, scenario.duration), scenario.duration)
            last_progress = time.monotonic()
        if len(client.commands) != n_seen:
            n_seen, t_last = len(client.commands), time.monotonic()
        if t_sim >= scenario.duration - 1e-9 and len(stamps) >= n_seen:
            n_steps = len(stamps)
            break
        if time.monotonic() - t_last > 30:
            raise ExperimentError(f"the graph stopped at t={t_sim:.3f} s before the end ({scenario.duration} s)")
        if time.monotonic() - t0 > timeout:
            raise ExperimentError(f"the run did not finish within {timeout:g} s wall")
    if progress is not None:
        progress(scenario.duration, scenario.duration)
    from .analysis import run_arrays
    return run_arrays(client.commands, client.saturated, scenario.duration, n_steps)


def run_experiment(name: str, law: str, mode: str = "lockstep", params=None, progress=None, bag=None) -> dict:
    """Bring up the graph (and a recorder writing `bag`), run one scenario, stop the graph."""
    from .launcher import Graph, read_graph
    if mode != "lockstep":
        raise ExperimentError("experiments run in lockstep mode (real-time runs are not reproducible)")
    scenario = load(name)
    nodes = list(read_graph(params).nodes)
    overrides = {"plate_sim.autostart": False}
    if bag is not None:
        from pathlib import Path
        if Path(bag).exists():
            raise ExperimentError(f"bag {bag} already exists: refusing to overwrite it")
        nodes.append("maglev_bringup/recorder")
        overrides["recorder.bag"] = str(Path(bag).resolve())
    with Graph(mode=mode, params=params, nodes=nodes, overrides=overrides, output=lambda *_: None) as graph:
        client = _Client()
        try:
            graph.wait_ready(client.node, timeout=120)
            if bag is not None:  # the recorder discovers the experiment topic within its discovery period
                client.spin(1.5)
            run = drive(client, scenario, law, progress)
            if bag is not None:
                client.spin(1.0)
        finally:
            client.close()
    t_fault = min((f.t for f in scenario.faults), default=None)
    m = evaluate(run["t"], run["e_hat"], run["saturated"], scenario.evaluation, t_fault, run["law"])
    return {"metrics": m, "run": run, "scenario": scenario}


def cmd_experiment(args) -> int:
    from .cli import Progress
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    # The middleware (Fast DDS) may log to stdout; keep stdout for the result alone.
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        res = run_experiment(args.name, args.law, args.mode, args.params,
                             progress=None if args.json else Progress(f"{args.name}/{args.law} (graph)"), bag=args.bag)
    except ExperimentError as exc:
        print(f"maglev: error: {exc}", file=sys.stderr)
        return 1
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
    m = res["metrics"]
    if args.json:
        print(json.dumps({"law": args.law, "experiment": args.name, **m.to_dict()}))
    else:
        print(m.summary(f"{args.name} with {args.law} through the graph"))
    return 0


def add_arguments(sub) -> None:
    from maglev_control.laws import LAWS

    from .cli import SIM_EXPERIMENTS
    e = sub.add_parser("experiment", help="run one of Section 4's experiments through the ROS 2 graph")
    e.add_argument("name", choices=SIM_EXPERIMENTS)
    e.add_argument("--law", choices=LAWS, default="mbc")
    e.add_argument("--mode", choices=("lockstep",), default="lockstep")
    e.add_argument("--params", help="parameters file (default: the package's maglev.yaml)")
    e.add_argument("--bag", help="record every /maglev topic, /diagnostics and /clock to this rosbag2 (MCAP) directory")
    e.add_argument("--json", action="store_true", help="print one JSON object (the keys of `maglev sim --json`)")
    e.set_defaults(func=cmd_experiment)

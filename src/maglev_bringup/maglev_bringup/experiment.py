"""`maglev experiment NAME --law LAW`: one of Section 4's experiments through the node graph.

The runner starts the graph (lockstep, plate waiting for `start`), then drives
it only through its public interface, as a user with `ros2` would:
- parameters: the controller's `law`, the scenario's node parameters, the
  plate's `stop_at` and `faults.<kind>.*`;
- the fault services `inject_<kind>` (each fault scheduled at its sim time);
- the reference topic (a JointTrajectory of the scenario's waypoints);
- the plate's `start` service.
A live law switch of the scenario pauses the plate exactly at the switch time
(`stop_at`), sets `law`, and resumes (a new `stop_at`): the switch lands between
the same two control steps as in `maglev sim`.
It collects the controller's commands (y_r, y_hat, e_hat per control step) and
the allocator's saturation flags until the scenario's duration, then computes
the same metrics as `maglev sim` (in lockstep the numbers are identical).

`maglev experiment suite` runs Table 3's experiments (and `switching`) for every
law, each through its own graph and into its own bag, two at a time on two
domain ids, then analyses the bags into Table 3, the figures and a report.
`ros2 run maglev_bringup experiment --ros-args -p name:=vertical -p law:=mfc_v`
drives a graph that is already running (started with plate_sim.autostart false).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from maglev_msgs_py import contract

from .metrics import evaluate
from .scenarios import TABLE3_EXPERIMENTS, Scenario, available, load


class ExperimentError(RuntimeError):
    """A run that could not be completed; the message says why in one line."""


class _Client:
    """An rclpy node of the runner on its own context (the graph's domain)."""

    def __init__(self, args=None):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState

        from maglev_msgs_py import qos
        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(args=args, context=self.ctx)
        self.node = rclpy.create_node("maglev_experiment", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        from maglev_control.allocation import INPUT_KINDS
        from maglev_msgs_py import cdr
        self.commands: dict[int, dict] = {}
        self.saturated: dict[int, np.ndarray] = {}
        # raw subscriptions decoded by the contract's layouts (cheap: this runs beside the lockstep graph)
        self._command_codecs = [cdr.ValuesCodec(contract.command_spec(k)) for k in INPUT_KINDS]
        self._currents_codec = cdr.ValuesCodec(contract.CURRENTS_SPEC)
        self.node.create_subscription(JointState, contract.COMMAND, self._on_command, qos.DATA, raw=True)
        self.node.create_subscription(JointState, contract.CURRENTS, self._on_currents, qos.DATA, raw=True)

    def _on_command(self, data: bytes):
        from maglev_msgs_py import cdr, convert
        for codec in self._command_codecs:
            got = codec.decode(data)
            if got is not None:
                self.commands[got[0]] = got[1]
                return
        msg = cdr.joint_state(data)  # another layout: the general path names what is wrong
        self.commands[convert.stamp_ns(msg)] = convert.msg_to_values(msg, contract.command_spec(msg.name[0][:-1]))

    def _on_currents(self, data: bytes):
        from maglev_msgs_py import cdr, convert
        got = self._currents_codec.decode(data)
        if got is None:
            msg = cdr.joint_state(data)
            got = convert.stamp_ns(msg), convert.msg_to_values(msg, contract.CURRENTS_SPEC)
        self.saturated[got[0]] = got[1]["saturated"]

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
    for node, values in scenario.parameters.items():
        client.set_params(node, values)
    client.set_params(contract.CONTROLLER_NODE, {"law": law})
    switches = list(scenario.switches)
    stop = switches[0][0] if switches else scenario.duration
    client.set_params(contract.PLATE_NODE, {"stop_at": float(stop)})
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
        if switches and t_sim >= stop - 1e-9:  # the plate pauses at `stop`: switch, then step on
            client.set_params(contract.CONTROLLER_NODE, {"law": switches.pop(0)[1]})
            stop = switches[0][0] if switches else scenario.duration
            client.set_params(contract.PLATE_NODE, {"stop_at": float(stop)})
            continue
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
    run = run_arrays(client.commands, client.saturated, scenario.duration, n_steps)
    lost = lost_steps(run["t"])
    if lost:
        raise ExperimentError(f"{lost} control step(s) of the run did not reach the runner (the graph went on in "
                              "lockstep; the runner's subscriptions fell behind): refusing metrics over a partial run")
    return run


def lost_steps(t) -> int:
    """Control steps missing between the first and the last of the equally spaced stamps t (s)."""
    if len(t) < 3:
        return 0
    d = np.diff(np.asarray(t, dtype=float))
    step = float(np.min(d))
    return int(np.sum(np.rint(d / step) - 1)) if step > 0 else 0


def _wait_recorder(client: _Client, timeout: float = 30.0) -> None:
    """Until the recorder's subscriptions to the data path are visible (then the first block is recorded)."""
    topics = (contract.RAW, contract.CONDITIONED, contract.ESTIMATES, contract.COMMAND, contract.CURRENTS,
              contract.EXPERIMENT)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if all(any(i.node_name == "recorder" for i in client.node.get_subscriptions_info_by_topic(t))
               for t in topics):
            client.spin(0.2)  # discovery of the endpoints goes both ways
            return
        client.spin(0.05)
    raise ExperimentError(f"the recorder did not subscribe to the data path within {timeout:g} s")


def run_experiment(name: str, law: str, mode: str = "lockstep", params=None, progress=None, bag=None,
                   domain_id: int | None = None, container: bool = True) -> dict:
    """Bring up the graph (and a recorder writing `bag`), run one scenario, stop the graph.

    container: every node (and the recorder) in one process, which steps about 3x faster than a
    process per node (False) and gives the same trajectories."""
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
    with Graph(mode=mode, params=params, nodes=nodes, overrides=overrides, output=lambda *_: None,
               domain_id=domain_id, container=container) as graph:
        if domain_id is not None:
            os.environ["ROS_DOMAIN_ID"] = str(domain_id)  # the runner's own node joins the graph's domain
        client = _Client()
        try:
            graph.wait_ready(client.node, timeout=120)
            if bag is not None:  # the recorder subscribes to every contract topic in its constructor: matched?
                _wait_recorder(client)
            run = drive(client, scenario, law, progress)
            if bag is not None:  # the last messages reach the recorder before it is stopped
                client.spin(0.5)
        finally:
            client.close()
    t_fault = min((f.t for f in scenario.faults), default=None)
    m = evaluate(run["t"], run["e_hat"], run["saturated"], scenario.evaluation, t_fault, run["law"])
    return {"metrics": m, "run": run, "scenario": scenario}


#: What `maglev experiment suite` runs: Table 3's experiments for every law, then the live switching run
#: once (it starts with the MBC and switches through all five laws itself).
SUITE = TABLE3_EXPERIMENTS + ("switching",)
ONCE = {"switching": "mbc"}


def run_suite(out_dir, laws=None, experiments=SUITE, jobs: int = 2, domain_ids=None, params=None,
              say=print, container: bool = True) -> list:
    """Each (experiment, law) through its own graph into out_dir/<experiment>_<law>, `jobs` at a time (each on
    its own ROS domain, as a `maglev experiment ... --json` process); returns the bag paths of the runs that
    finished. One line per finished run through `say`."""
    import subprocess
    import threading
    from concurrent.futures import ThreadPoolExecutor
    from pathlib import Path

    from maglev_control.laws import LAWS
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cells = [(e, law) for e in experiments if e not in ONCE for law in (laws or LAWS)]
    cells += [(e, ONCE[e]) for e in experiments if e in ONCE]
    base = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    domains = list(domain_ids) if domain_ids else [(base + k) % 233 for k in range(jobs)]  # valid ids: 0..232
    free = list(domains[:jobs])
    lock = threading.Lock()
    total_sim = sum(load(e).duration for e, _ in cells)
    done = {"sim": 0.0, "runs": 0, "bags": []}
    t0 = time.monotonic()

    def one(cell):
        e, law = cell
        with lock:
            dom = free.pop()
        bag = out / f"{e}_{law}"
        try:
            if bag.exists():
                raise ExperimentError(f"bag {bag} already exists")
            argv = [sys.executable, "-m", "maglev_bringup.cli", "experiment", e, "--law", law, "--bag", str(bag),
                    "--json", "--container" if container else "--no-container"] + \
                (["--params", str(params)] if params else [])
            env = {**os.environ, "ROS_DOMAIN_ID": str(dom)}
            proc = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=1200)
            if proc.returncode != 0:
                lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("maglev: error")]
                raise ExperimentError(lines[-1] if lines else proc.stderr.strip().splitlines()[-1:])
            m = json.loads(proc.stdout.strip().splitlines()[-1])
            text = "stable" if m["stable"] else "NOT STABLE"
            rms = " ".join(f"{x:.1f}" for x in m["rms_um"])
        except (ExperimentError, subprocess.TimeoutExpired, ValueError, IndexError) as exc:
            text, rms, bag = f"failed: {exc}", "-", None
        finally:
            with lock:
                free.append(dom)
        with lock:
            done["runs"] += 1
            done["sim"] += load(e).duration
            if bag is not None:
                done["bags"].append(bag)
            wall = time.monotonic() - t0
            eta = wall / done["sim"] * (total_sim - done["sim"])
            say(f"[{done['runs']:2d}/{len(cells)}] {e}/{law}: {text}, RMS e_hat {rms} um "
                f"({done['sim']:.1f} of {total_sim:.1f} sim-s, {wall:.0f} s wall, about {eta:.0f} s to go)")

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        list(pool.map(one, cells))
    return sorted(done["bags"])


def cmd_suite(args) -> int:
    from .analysis import analyze_bags
    out = args.out or time.strftime("runs/suite_%Y%m%d_%H%M%S")
    t0 = time.monotonic()
    print(f"maglev experiment suite: {', '.join(args.experiments or SUITE)} for {', '.join(args.laws or ['every law'])} "
          f"through the graph (lockstep), {args.jobs} at a time; bags and report in {out}", file=sys.stderr)
    bags = run_suite(out, args.laws, args.experiments or SUITE, jobs=args.jobs, params=args.params,
                     domain_ids=args.domain_ids, say=lambda line: print(line, file=sys.stderr, flush=True),
                     container=args.container)
    if not bags:
        print("maglev: error: no run of the suite finished", file=sys.stderr)
        return 1
    code = analyze_bags(bags, out, as_json=args.json)
    print(f"suite: {len(bags)} runs in {time.monotonic() - t0:.0f} s wall", file=sys.stderr)
    return code


def cmd_experiment(args) -> int:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if args.name == "suite":
        return cmd_suite(args)
    from .cli import Progress
    from .stdout import answers_only
    with answers_only():  # the middleware (Fast DDS) may log to stdout; keep stdout for the result alone
        try:
            res = run_experiment(args.name, args.law, args.mode, args.params,
                                 progress=None if args.json else Progress(f"{args.name}/{args.law} (graph)"),
                                 bag=args.bag, container=args.container)
        except (ExperimentError, ValueError) as exc:  # ScenarioError, ConfigError: one line
            print(f"maglev: error: {exc}", file=sys.stderr)
            return 1
    m = res["metrics"]
    if args.json:
        print(json.dumps({"law": args.law, "experiment": args.name, **m.to_dict()}))
    else:
        print(m.summary(f"{args.name} with {args.law} through the graph"))
    return 0


def add_arguments(sub) -> None:
    from maglev_control.laws import LAWS
    e = sub.add_parser("experiment", help="run one of Section 4's experiments through the ROS 2 graph",
                       description="NAME: a shipped scenario (" + ", ".join(available()) + "), the path of a "
                       "scenario YAML file, or `suite`: " + ", ".join(TABLE3_EXPERIMENTS) + " for every law and "
                       "switching once, each through its own graph and bag, then the analysis (Table 3, "
                       "figures, report).")
    e.add_argument("name", help="scenario name or YAML path, or suite")
    e.add_argument("--law", choices=LAWS, default="mbc")
    e.add_argument("--laws", nargs="+", choices=LAWS, help="suite: only these laws (default: all five)")
    e.add_argument("--jobs", type=int, default=2, help="suite: graphs at a time, each on its own domain id "
                   "(ROS_DOMAIN_ID + k; default 2)")
    e.add_argument("--experiments", nargs="+", choices=SUITE, help="suite: only these experiments")
    e.add_argument("--domain-ids", type=int, nargs="+", metavar="ID",
                   help="suite: the ROS domain ids of the parallel graphs (default ROS_DOMAIN_ID, +1, ...)")
    e.add_argument("--out", help="suite: directory of the bags and the report (default runs/suite_<time>)")
    e.add_argument("--mode", choices=("lockstep",), default="lockstep")
    e.add_argument("--params", help="parameters file (default: the package's maglev.yaml)")
    e.add_argument("--bag", help="record every /maglev topic, /diagnostics and /clock to this rosbag2 (MCAP) directory")
    e.add_argument("--json", action="store_true", help="print one JSON object (the keys of `maglev sim --json`)")
    e.add_argument("--container", action=argparse.BooleanOptionalAction, default=True,
                   help="the graph's nodes and the recorder in one process (default; about 3x faster in "
                        "lockstep, same results); --no-container: a process per node, as `maglev launch`")
    e.set_defaults(func=cmd_experiment)


def main(args=None) -> int:
    """`ros2 run maglev_bringup experiment --ros-args -p name:=NAME -p law:=LAW`: drive a running graph.

    The graph must have been started with plate_sim.autostart false (the run starts it). Prints the
    metrics (one JSON line with -p json:=true)."""
    client = _Client(args=sys.argv if args is None else args)
    node = client.node
    name = node.declare_parameter("name", "vertical").value
    law = node.declare_parameter("law", "mbc").value
    as_json = node.declare_parameter("json", False).value
    try:
        scenario = load(name)
        node.get_logger().info(f"running {scenario.name} with {law} on the running graph")
        run = drive(client, scenario, law)
    except (ExperimentError, ValueError) as exc:
        print(f"maglev experiment: error: {exc}", file=sys.stderr)
        return 1
    finally:
        client.close()
    t_fault = min((f.t for f in scenario.faults), default=None)
    m = evaluate(run["t"], run["e_hat"], run["saturated"], scenario.evaluation, t_fault, run["law"])
    print(json.dumps({"law": law, "experiment": scenario.name, **m.to_dict()}) if as_json
          else m.summary(f"{scenario.name} with {law} through the graph"))
    return 0


if __name__ == "__main__":
    sys.exit(main())

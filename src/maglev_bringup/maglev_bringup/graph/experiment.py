"""One of Section 4's experiments through the node graph (what `maglev experiment NAME --law LAW` runs).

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
The runner and its recorder are part of the run: both acknowledge what they
have (contract.RECORDER_ACK), so on a busy machine the plate waits for them
rather than let them lose a block (back-pressure, maglev_plant_sim.stepper).
With a bag, the metrics are the bag's (:func:`~maglev_bringup.results.runs.load_run`,
after a check that it is whole), so what is reported is what the bag holds.

`maglev experiment suite` (:func:`run_suite`) runs Table 3's experiments (and
`switching`) for every law, each through its own graph and into its own bag,
two at a time on two domain ids; the command then analyses the bags into
Table 3, the figures and a report. :func:`drive` alone is what
`ros2 run maglev_bringup experiment --ros-args -p name:=vertical -p law:=mfc_v`
does on a graph that is already running (started with plate_sim.autostart false).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String
from trajectory_msgs.msg import JointTrajectory

from maglev_control.allocation import INPUT_KINDS
from maglev_control.laws import LAWS
from maglev_msgs_py import cdr, contract, convert, qos
from maglev_msgs_py.node_tools import Acknowledgements, Inbox

from ..errors import ExperimentError, GraphError
from ..results.completeness import check_blocks
from ..results.runs import load_run, lost_steps, metrics_of, run_arrays
from ..scenarios import ONCE, SUITE, Scenario, load
from .client import Client
from .launcher import Graph, read_graph

#: Seconds to wait for a node's services and for an answer (the graph may be starting on busy cores).
TIMEOUT = 30.0


class Runner(Client):
    """The experiment runner's node: a Client that collects the controller's commands and the allocator's
    saturation flags per control step (raw subscriptions decoded by the contract's layouts: cheap beside
    a lockstep graph)."""

    def __init__(self, args=None):
        super().__init__("maglev_experiment", args=args)
        self.commands: dict[int, dict] = {}
        self.saturated: dict[int, np.ndarray] = {}
        # held or per-sample (the controller's per_sample): the same values
        self._command_codecs = [cdr.SampledValuesCodec(contract.command_spec(k), contract.COMMAND_SAMPLE_WIDTH)
                                for k in INPUT_KINDS]
        self._currents_codec = cdr.SampledValuesCodec(contract.CURRENTS_SPEC, contract.CURRENTS_SAMPLE_WIDTH)
        self.inboxes = [Inbox("command", self._fast_command, self._slow_command, self.commands.__setitem__,
                              self._bad),
                        Inbox("currents message", self._currents_codec.decode, self._slow_currents,
                              lambda stamp, v: self.saturated.__setitem__(stamp, v["saturated"]), self._bad)]
        self.node.create_subscription(JointState, contract.COMMAND, self.inboxes[0], qos.DATA, raw=True)
        self.node.create_subscription(JointState, contract.CURRENTS, self.inboxes[1], qos.DATA, raw=True)
        self._acks = Acknowledgements(self.node)
        self.written: dict[str, int] = {}  # the other holders (the recorder): how far each has written, ns
        self.node.create_subscription(Header, contract.RECORDER_ACK, self._on_written, qos.ACKS)

    def _on_written(self, msg: Header) -> None:
        if msg.frame_id != self.node.get_fully_qualified_name():
            stamp = msg.stamp.sec * contract.NS_PER_S + msg.stamp.nanosec
            self.written[msg.frame_id] = max(stamp, self.written.get(msg.frame_id, -1))

    def wait_written(self, stamp: int, timeout: float = 120.0) -> None:
        """Until every recorder of the run has written the block `stamp` (ns): then stopping it loses nothing
        (its drain after the stop signal is bounded). ExperimentError after `timeout` s."""
        end = time.monotonic() + timeout
        while not self.written or min(self.written.values()) < stamp:
            if time.monotonic() > end:
                have = min(self.written.values(), default=-1) * 1e-9
                raise ExperimentError(f"the recorder had not written the run's last block t={stamp * 1e-9:.6f} s "
                                      f"after {timeout:g} s (it has t={have:.6f} s)")
            self.spin(0.05)

    def acknowledge(self) -> None:
        """Back-pressure: tell the plate how far the runner has every control step (it waits past the window)."""
        if self.commands and self.saturated:
            self._acks.advance(min(max(self.commands), max(self.saturated)))

    def _fast_command(self, data: bytes):
        for codec in self._command_codecs:
            got = codec.decode(data)
            if got is not None:
                return got
        return None

    @staticmethod
    def _slow_command(msg):
        return convert.stamp_ns(msg), convert.msg_to_values(msg, contract.command_spec(msg.name[0][:-1]))

    @staticmethod
    def _slow_currents(msg):
        return convert.stamp_ns(msg), convert.msg_to_values(msg, contract.CURRENTS_SPEC)

    @staticmethod
    def _bad(text: str) -> None:
        raise ExperimentError(f"the graph published a message maglev does not record ({text})")

    def set_params(self, node: str, values: dict) -> None:
        """Set `values` on `node`; ExperimentError names a refused value."""
        try:
            self.set_or_fail(node, values, TIMEOUT)
        except GraphError as exc:
            raise ExperimentError(str(exc)) from None

    def call(self, service: str) -> str:
        """Trigger `service`; ExperimentError when it fails."""
        ok, message = self.trigger(service, TIMEOUT)
        if not ok:
            raise ExperimentError(f"{service}: {message}")
        return message


def drive(client: Runner, scenario: Scenario, law: str, progress=None, timeout: float = 600.0) -> dict:
    """Drive a running graph (plate waiting for `start`) through one scenario; returns the run (results.runs)."""
    info = client.node.create_publisher(String, contract.EXPERIMENT, qos.LATCHED)
    info.publish(String(data=json.dumps(scenario.describe(law))))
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
        client.call(contract.INJECT_SERVICE[f.kind])
    wp = scenario.trajectory().waypoints
    pub = client.node.create_publisher(JointTrajectory, contract.REFERENCE, qos.REFERENCE)
    pub.publish(convert.trajectory_to_msg(wp.t, wp.pos, wp.vel, wp.acc))
    t0 = time.monotonic()
    while client.node.count_subscribers(contract.REFERENCE) < 1 or pub.get_subscription_count() < 1:
        client.spin(0.05)
        if time.monotonic() - t0 > 30:
            raise ExperimentError("the controller does not subscribe to the reference")
    client.spin(0.3)  # let the latched reference arrive before the first block
    client.call(f"{contract.NAMESPACE}/{contract.PLATE_NODE}/start")
    n_steps = None
    last_progress = t_last = time.monotonic()
    n_seen = 0
    while True:
        client.spin(0.1)
        client.acknowledge()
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
    run = run_arrays(client.commands, client.saturated, scenario.duration, n_steps)
    run["info"] = scenario.describe(law)
    lost = lost_steps(run["t"])
    if lost:
        raise ExperimentError(f"{lost} control step(s) of the run did not reach the runner (the graph went on in "
                              "lockstep; the runner's subscriptions fell behind): refusing metrics over a partial run")
    return run


def _wait_recorder(client: Runner, timeout: float = 30.0) -> None:
    """Until the recorder's subscriptions to the data path, and its acknowledgements (back-pressure), are visible
    (then the first block is recorded, and the plate waits for it when it falls behind)."""
    topics = (contract.RAW, contract.CONDITIONED, contract.ESTIMATES, contract.COMMAND, contract.CURRENTS,
              contract.EXPERIMENT)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if all(any(i.node_name == "recorder" for i in client.node.get_subscriptions_info_by_topic(t))
               for t in topics) and \
                any(i.node_name == "recorder" for i in client.node.get_publishers_info_by_topic(contract.RECORDER_ACK)):
            client.spin(0.2)  # discovery of the endpoints goes both ways
            return
        client.spin(0.05)
    raise ExperimentError(f"the recorder did not subscribe to the data path within {timeout:g} s")


def run_experiment(name: str, law: str, mode: str = "lockstep", params=None, progress=None, bag=None,
                   domain_id: int | None = None, container: bool = True) -> dict:
    """Bring up the graph (and a recorder writing `bag`), run one scenario, stop the graph.

    container: every node (and the recorder) in one process, which steps about 3x faster than a
    process per node (False) and gives the same trajectories."""
    if mode != "lockstep":
        raise ExperimentError("experiments run in lockstep mode (real-time runs are not reproducible)")
    scenario = load(name)
    nodes = list(read_graph(params).nodes)
    overrides = {"plate_sim.autostart": False}
    if bag is not None:
        if Path(bag).exists():
            raise ExperimentError(f"bag {bag} already exists: refusing to overwrite it")
        nodes.append("maglev_bringup/recorder")
        overrides["recorder.bag"] = str(Path(bag).resolve())
        overrides["recorder.hold"] = True  # part of the run: the plate waits for it rather than let it lose a block
    graph = Graph(mode=mode, params=params, nodes=nodes, overrides=overrides, output=lambda *_: None,
                  domain_id=domain_id, container=container)
    try:
        with graph:
            if domain_id is not None:
                os.environ["ROS_DOMAIN_ID"] = str(domain_id)  # the runner's own node joins the graph's domain
            client = Runner()
            try:
                graph.wait_ready(client.node, timeout=120)
                if bag is not None:  # the recorder subscribes to every contract topic in its constructor: matched?
                    _wait_recorder(client)
                run = drive(client, scenario, law, progress)
                if bag is not None:  # the last block is written before the recorder is stopped
                    client.wait_written(max(client.commands.keys() & client.saturated.keys()))
                    client.spin(0.2)
            finally:
                client.close()
    except (ExperimentError, GraphError):  # the nodes' own lines, to the stop, are the evidence of a failed run
        print(f"maglev: the graph's output ({len(graph.lines)} lines), for the error below:", file=sys.stderr)
        for line in graph.lines:
            print(f"  {line}", file=sys.stderr)
        raise
    if bag is not None:  # the evidence is the bag: whole, and the metrics are its own
        check = check_blocks(bag, until_ns=round(scenario.duration * contract.NS_PER_S))
        if not check.whole:
            raise ExperimentError(f"bag {bag} is incomplete: " + "; ".join(check.lines()[:5]))
        run = load_run(bag)
    return {"metrics": metrics_of(run), "run": run, "scenario": scenario}


@dataclass
class SuiteRuns:
    """What :func:`run_suite` ran: the bags of the runs that finished, and each run that did not with its reason."""
    bags: list = field(default_factory=list)
    failed: list = field(default_factory=list)  # (experiment, law, reason), in the order they ended


def run_suite(out_dir, laws=None, experiments=SUITE, jobs: int = 2, domain_ids=None, params=None,
              say=print, container: bool = True) -> SuiteRuns:
    """Each (experiment, law) through its own graph into out_dir/<experiment>_<law>, `jobs` at a time (each on
    its own ROS domain, as a `maglev experiment ... --json` process); returns the bags of the runs that
    finished and the runs that failed, with the reason (the run's last error line). One line per run through
    `say`."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cells = [(e, law) for e in experiments if e not in ONCE for law in (laws or LAWS)]
    cells += [(e, ONCE[e]) for e in experiments if e in ONCE]
    base = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    domains = list(domain_ids) if domain_ids else [(base + k) % 233 for k in range(jobs)]  # valid ids: 0..232
    free = list(domains[:jobs])
    lock = threading.Lock()
    total_sim = sum(load(e).duration for e, _ in cells)
    done = {"sim": 0.0, "runs": 0}
    runs = SuiteRuns()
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
            if proc.returncode != 0:  # its whole output stays beside the bags, for the diagnosis
                log = out / f"{e}_{law}.failed.log"
                log.write_text(proc.stderr)
                lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("maglev: error")] or \
                    proc.stderr.strip().splitlines()[-1:] or [f"exit status {proc.returncode}, no output"]
                raise ExperimentError(f"{lines[-1]} (its output: {log})")
            m = json.loads(proc.stdout.strip().splitlines()[-1])
            text = "stable" if m["stable"] else "NOT STABLE"
            rms = " ".join(f"{x:.1f}" for x in m["rms_um"])
        except (ExperimentError, subprocess.TimeoutExpired, ValueError, IndexError) as exc:
            text, rms, bag = f"failed: {exc}", "-", None
            with lock:
                runs.failed.append((e, law, str(exc)))
        finally:
            with lock:
                free.append(dom)
        with lock:
            done["runs"] += 1
            done["sim"] += load(e).duration
            if bag is not None:
                runs.bags.append(bag)
            wall = time.monotonic() - t0
            eta = wall / done["sim"] * (total_sim - done["sim"])
            say(f"[{done['runs']:2d}/{len(cells)}] {e}/{law}: {text}, RMS e_hat {rms} um "
                f"({done['sim']:.1f} of {total_sim:.1f} sim-s, {wall:.0f} s wall, about {eta:.0f} s to go)")

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        list(pool.map(one, cells))
    runs.bags.sort()
    return runs



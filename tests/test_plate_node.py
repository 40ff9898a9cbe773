"""The plate_sim node (maglev_plant_sim.plate_node) as a real process on a private ROS domain.

The test process plays the rest of the graph (FakeGraph): it subscribes to the
raw blocks and answers each with a CURRENTS message carrying the block's stamp
(named like the allocator's: more names than i1..i4), and it holds dummy
publishers/subscribers on the other data-path topics so that the node's start
condition holds. An in-process Plate built by the same factory from the same
parameters, fed the same currents, must give the same readings bit for bit.
"""
from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from graph_harness import TestNode, format_value, ros_env, unique_domain_id, wait_for

from diagnostic_msgs.msg import DiagnosticArray
from maglev_bringup import config as configuration
from maglev_control.stages import sample_ns
from maglev_msgs_py import contract, convert, qos
from maglev_plant_sim.factory import make_plate
from maglev_plant_sim.faults import Fault
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

pytestmark = pytest.mark.graph

CFG = configuration.default_path()
FS, M = 32000.0, 32
PERIOD_NS = sample_ns(M, FS)  # 1 ms
TS = 1.0 / FS
TIMEOUT = 30.0  # generous waits (2 cores, latency tails)
NODE = "plate_sim"


# ------------------------------------------------------------------------------------------ helpers
class PlateProcess:
    """`python -m maglev_plant_sim.plate_node` with the default params file and -p overrides."""

    def __init__(self, domain: int, **params):
        self.params = params
        self.argv = [sys.executable, "-m", "maglev_plant_sim.plate_node", "--ros-args", "--params-file", str(CFG),
                     "-r", "__ns:=/maglev"]
        for k, v in params.items():
            self.argv += ["-p", f"{k}:={format_value(v)}"]
        self.proc = subprocess.Popen(self.argv, env=ros_env(domain), stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for raw in iter(self.proc.stdout.readline, b""):
            self.lines.append(raw.decode("utf-8", "replace").rstrip("\n"))

    def output(self) -> str:
        return "\n".join(self.lines)

    def wait_output(self, text: str, timeout: float = TIMEOUT) -> str:
        return wait_for(lambda: next((ln for ln in list(self.lines) if text in ln), None), timeout,
                        f"plate_sim output containing {text!r}", detail=lambda: self.output()[-3000:])

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(5)
        return self.proc.returncode

    def reference_params(self) -> dict:
        p = dict(configuration.load(CFG)["plate_sim"])
        p.update(self.params)
        return p


class FakeGraph:
    """The rest of the graph inside the test process, on TestNode (spun in a background thread)."""

    def __init__(self, domain: int):
        self.t = TestNode(domain, name="plate_test")  # services, parameters, status topics
        # the answering node has its own EventsExecutor (about 3x the rate of TestNode's
        # MultiThreadedExecutor), spun in a thread of its own
        import rclpy
        from rclpy.experimental import EventsExecutor
        node = self.node = rclpy.create_node(f"plate_test_answer_{domain}", context=self.t.context)
        self.executor = EventsExecutor(context=self.t.context)
        self.executor.add_node(node)
        self._running = True
        self._spin_thread = threading.Thread(target=self._spin, daemon=True)
        self.lock = threading.Lock()
        self.blocks: list[tuple[int, np.ndarray]] = []  # every RAW message received (with repeats)
        self.t_recv: list[float] = []
        self.answers: dict[int, np.ndarray] = {}  # stamp -> currents sent (the valid answer)
        self.answering = True
        self.unanswered = None  # newest block left unanswered while paused
        self.currents_fn = lambda stamp: np.zeros(4)
        self.ops: list[tuple[int, str, object]] = []  # (blocks before the op, what, data) for the reference
        self.pub = node.create_publisher(JointState, contract.CURRENTS, qos.DATA)
        node.create_subscription(JointState, contract.RAW, self._on_raw, qos.DATA)
        # dummy endpoints of the other data-path topics: the node's start condition
        self._keep = []
        for topic in (contract.CONDITIONED, contract.ESTIMATES, contract.COMMAND):
            self._keep.append(node.create_publisher(JointState, topic, qos.DATA))
            self._keep.append(node.create_subscription(JointState, topic, lambda m: None, qos.DATA))
        # status topics on the same node and executor (one thread takes every message)
        # /clock: deeper than qos.CLOCK (depth 10, fine for a sim-time clock) so the test sees every stamp
        self.clock = self._collect(contract.CLOCK, Clock, QoSProfile(
            depth=2000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE))
        self.state = self._collect(contract.PLATE_STATE, JointState, qos.DATA)
        self.faults = self._collect(contract.FAULTS, String, qos.LATCHED)
        self.diag = self._collect(contract.DIAGNOSTICS, DiagnosticArray, qos.DIAGNOSTICS)
        self._spin_thread.start()

    def _collect(self, topic, msg_type, profile) -> list:
        out: list = []
        self._keep.append(self.node.create_subscription(msg_type, topic, out.append, profile))
        return out

    def _spin(self):
        while self._running:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self):
        self._running = False
        self._spin_thread.join(5)
        self.executor.shutdown()
        self.node.destroy_node()
        self.t.close()

    # -- answering
    def _on_raw(self, msg: JointState):
        stamp, block = convert.msg_to_block(msg, contract.RAW_NAMES)
        with self.lock:
            self.blocks.append((stamp, block))
            self.t_recv.append(time.monotonic())
            if self.answering:
                self._send(stamp, self.currents_fn(stamp))
            else:
                self.unanswered = stamp

    def _send(self, stamp: int, cur) -> None:
        cur = np.asarray(cur, dtype=float)
        self.answers[stamp] = cur
        # like the allocator's message: more names than i1..i4, and not first
        self.pub.publish(convert.values_to_msg(stamp, {"saturated": np.zeros(4), "i": cur,
                                                       "applied_v": np.zeros(3)}))

    def send_raw(self, msg: JointState) -> None:
        self.pub.publish(msg)

    def pause(self) -> int:
        """Stop answering; returns the stamp of the block the plate now waits for."""
        with self.lock:
            self.answering = False
            self.unanswered = None
        stamp = wait_for(lambda: self.unanswered, TIMEOUT, "a block left unanswered")
        time.sleep(0.05)
        with self.lock:
            assert self.unanswered == stamp == self.blocks[-1][0], "the plate went on without an answer"
        return stamp

    def resume(self) -> None:
        with self.lock:
            stamp = self.unanswered
            self.answering = True
            self.unanswered = None
            if stamp is not None:
                self._send(stamp, self.currents_fn(stamp))

    def op(self, what: str, data=None) -> None:
        """Record a fault operation done while paused: it acts from the next block on."""
        with self.lock:
            self.ops.append((len(self.unique_stamps()), what, data))

    # -- views
    def unique_stamps(self) -> list[int]:
        out = []
        for s, _ in self.blocks:
            if not out or s != out[-1]:
                out.append(s)
        return out

    def unique_blocks(self) -> list[tuple[int, np.ndarray]]:
        out = []
        with self.lock:
            for s, b in self.blocks:
                if out and s == out[-1][0]:
                    assert np.array_equal(b, out[-1][1]), "a republished block differs from the original"
                    continue
                out.append((s, b))
        return out

    def wait_blocks(self, n: int, timeout: float = TIMEOUT) -> None:
        wait_for(lambda: len(self.blocks) >= n, timeout, f"{n} raw blocks (have {len(self.blocks)})")

    def wait_stamp(self, stamp: int, timeout: float = TIMEOUT) -> None:
        wait_for(lambda: self.blocks and self.blocks[-1][0] >= stamp, timeout, f"a block at t >= {stamp} ns")

    def last_faults(self) -> list:
        return json.loads(self.faults[-1].data) if self.faults else None

    def wait_diag(self, pred, what: str, timeout: float = TIMEOUT, start: int = 0):
        """The first plate_sim status (level, message, values) from diag[start:] satisfying pred."""
        def find():
            for arr in list(self.diag)[start:]:
                for st in arr.status:
                    if st.name == "maglev/plate_sim":
                        level = st.level if isinstance(st.level, int) else ord(st.level)
                        item = (level, st.message, {kv.key: kv.value for kv in st.values})
                        if pred(*item):
                            return item
            return None
        last = lambda: str(next((st.message for arr in self.diag[-1:] for st in arr.status), None))  # noqa: E731
        return wait_for(find, timeout, what, detail=lambda: f"last status: {last()}")


def reference_blocks(params: dict, graph: FakeGraph, n: int, skip_kinds=()) -> list[np.ndarray]:
    """The in-process plate fed what the node was fed: block k uses the answer to block k-1 (zeros for k = 0),
    with the fault operations applied before the same blocks."""
    plate = make_plate(params)
    stamps = graph.unique_stamps()[:n]
    ops = list(graph.ops)
    out, cmd = [], np.zeros(4)
    for k in range(n):
        for at, what, data in ops:
            if at == k:
                if what == "clear":
                    plate.faults.clear()
                elif data.kind not in skip_kinds:
                    plate.faults.add(data)
        out.append(plate.step_block(cmd, M))
        cmd = graph.answers[stamps[k]]
    return out


def assert_bit_identical(proc: PlateProcess, graph: FakeGraph) -> int:
    blocks = graph.unique_blocks()
    n = len(blocks) - 1  # the last block may still be unanswered, the ones before all were
    ref = reference_blocks(proc.reference_params(), graph, n)
    for k in range(n):
        assert np.array_equal(blocks[k][1], ref[k]), f"block {k} (t={blocks[k][0]} ns) differs from the reference"
    return n


def faults_to_reference(entries) -> dict:
    """FAULTS JSON entries -> {id: Fault} (t_start/t_end round-trip exactly through JSON)."""
    return {e["id"]: Fault(kind=e["kind"], channel=e["channel"], value=e["value"], t_start=e["t_start"],
                           t_end=e["t_end"]) for e in entries}


@pytest.fixture(scope="module")
def lockstep():
    dom = unique_domain_id()
    proc = PlateProcess(dom, lockstep_timeout=60.0)
    graph = FakeGraph(dom)
    # varied currents, deterministic in the stamp (the plate stays on the screws)
    graph.currents_fn = lambda s: 1.0 + 0.6 * np.sin(2 * np.pi * (s // PERIOD_NS) / 37.0 + np.arange(4))
    try:
        yield proc, graph
    finally:
        graph.close()
        rc = proc.stop()
        print(proc.output()[-4000:])
        assert rc == 0, f"plate_sim exited with {rc}"


# --------------------------------------------------------------------------------------- lockstep
def test_lockstep_stream_clock_and_bit_identical(lockstep):
    proc, graph = lockstep
    graph.wait_blocks(400, timeout=60)
    blocks = graph.unique_blocks()
    stamps = [s for s, _ in blocks]
    # consecutive stamps exactly M/fs apart, the newest sample of each block
    assert stamps[0] == sample_ns(M - 1, FS)
    assert all(b - a == PERIOD_NS for a, b in zip(stamps, stamps[1:]))
    assert all(b.shape == (M, 4) for _, b in blocks)
    # /clock carries the stamp of every block, in order
    wait_for(lambda: len(graph.clock) >= 400, TIMEOUT, "400 clock messages")
    clock = [c.clock.sec * 1_000_000_000 + c.clock.nanosec for c in graph.clock]
    assert clock[:400] == stamps[:400]
    # plate state: coil1..4, gap1..4 with the block's stamp
    st = graph.state[10]
    assert list(st.name) == [f"coil{j}" for j in range(1, 5)] + [f"gap{j}" for j in range(1, 5)]
    assert convert.stamp_ns(st) == stamps[10]
    n = assert_bit_identical(proc, graph)
    assert n >= 399
    t = graph.t_recv
    rate = (len(t) - 1) / (t[-1] - t[0])
    print(f"lockstep rate with the test node answering: {rate:.0f} steps/s ({rate * M / FS:.2f} sim s per wall s)")
    values = graph.wait_diag(lambda lv, m, v: int(v["steps"]) > 100 and float(v["steps_per_s"]) > 0,
                             "diagnostics with a step rate")[2]
    assert values["mode"] == "lockstep" and float(values["sim_per_wall"]) > 0
    for key in ("sim_time", "deadline_misses", "lockstep_timeouts", "rejected_commands", "active_faults",
                "coil1", "gap4"):
        assert key in values


def test_parameters(lockstep):
    proc, graph = lockstep
    t = graph.t
    ok, reason = t.set_param(NODE, "fs", 16000.0)
    assert not ok and "read-only" in reason.lower()
    ok, reason = t.set_param(NODE, "truth.m", 5.0)
    assert not ok and "read-only" in reason.lower()
    ok, reason = t.set_param(NODE, "faults.current_additive.channel", 5)
    assert not ok and reason
    assert t.get_param(NODE, "faults.current_additive.channel") == 1
    ok, reason = t.set_param(NODE, "faults.current_additive.value", 1)  # integer literal for a double
    assert ok, reason
    assert t.get_param(NODE, "faults.current_additive.value") == 1.0
    assert isinstance(t.get_param(NODE, "faults.current_additive.value"), float)
    ok, reason = t.set_param(NODE, "faults.current_additive.value", 0.4)
    assert ok, reason
    ok, reason = t.set_param(NODE, "faults.sensor_step.delay", -1.0)
    assert not ok and reason
    desc = t.describe_param(NODE, "faults.sensor_step.value")
    assert " m" in desc.description and not desc.read_only
    assert t.describe_param(NODE, "truth.d0").read_only
    assert t.get_param(NODE, "truth.d0") == list(make_plate({}).truth.d0)
    names = t.list_params(NODE)
    for kind in contract.FAULT_KINDS:
        for field in ("channel", "value", "at", "delay", "duration"):
            assert f"faults.{kind}.{field}" in names
    assert t.get_param(NODE, "mode") == "lockstep"
    ok, reason = t.set_param(NODE, "mode", "realtime")
    assert not ok and "read-only" in reason.lower()
    ok, reason = t.set_param(NODE, "lockstep_timeout", 45)  # live, integer literal; rebuilds the watchdog
    assert ok, reason
    n = len(graph.blocks)
    graph.wait_blocks(n + 50)  # still stepping


def test_bad_commands_are_reported_and_ignored(lockstep):
    proc, graph = lockstep
    graph.wait_blocks(50)
    start = len(graph.diag)
    waiting = graph.pause()
    prev = waiting - PERIOD_NS
    bad = {
        "repeated or late command": convert.values_to_msg(prev, {"i": [7.0, 7.0, 7.0, 7.0]}),
        "command from the future": convert.values_to_msg(waiting + PERIOD_NS, {"i": [7.0, 7.0, 7.0, 7.0]}),
        "lacks i4": convert.values_to_msg(waiting, {"i": [7.0, 7.0, 7.0]}),
        "non-finite": convert.values_to_msg(waiting, {"i": [7.0, float("nan"), 7.0, 7.0]}),
    }
    for text, msg in bad.items():
        graph.send_raw(msg)
        level, message, _ = graph.wait_diag(lambda lv, m, v, text=text: text in m, f"a report '{text}'",
                                            start=start)
        assert level == 1, message  # WARN
    values = graph.wait_diag(lambda lv, m, v: int(v["rejected_commands"]) >= 4, "rejected_commands >= 4",
                             start=start)[2]
    assert int(values["late_commands"]) >= 1 and int(values["future_commands"]) >= 1
    assert int(values["invalid_commands"]) >= 2
    time.sleep(0.2)
    assert graph.blocks[-1][0] == waiting, "a bad command made the plate step"
    graph.resume()
    graph.wait_stamp(waiting + 20 * PERIOD_NS)
    assert_bit_identical(proc, graph)  # none of the 7 A commands was applied


#: The paper's faults (Sec. 4.4) and magnet loss; the bad-data kinds are tested in test_reliability.py.
PAPER_FAULTS = ("current_additive", "current_multiplicative", "sensor_step", "magnet_loss")


def test_faults_inject_and_clear(lockstep):
    proc, graph = lockstep
    t = graph.t
    i0 = 2.0
    graph.currents_fn = lambda s: np.full(4, i0)
    now_stamp = graph.blocks[-1][0]
    graph.wait_stamp(now_stamp + 20 * PERIOD_NS)  # coil currents settled at 2 A
    waiting = graph.pause()
    now = (waiting + sample_ns(1, FS)) / 1e9  # sim time of the next sample
    # settings (parameters), then one service call per fault
    assert t.set_params(NODE, {"faults.current_additive.channel": 2, "faults.current_additive.delay": 0.005})[0]
    assert t.set_params(NODE, {"faults.current_multiplicative.channel": 3,
                               "faults.current_multiplicative.at": round(now + 0.010, 6)})[0]
    assert t.set_params(NODE, {"faults.magnet_loss.channel": 4, "faults.magnet_loss.delay": 0.015,
                               "faults.magnet_loss.duration": 0.010})[0]
    assert t.set_params(NODE, {"faults.sensor_step.channel": 1, "faults.sensor_step.delay": 0.005})[0]
    n_faults = len(graph.faults)
    messages = {}
    for kind in PAPER_FAULTS:
        ok, message = t.call_trigger(contract.INJECT_SERVICE[kind])
        assert ok, message
        assert kind in message and "from t=" in message
        messages[kind] = message
    assert "until t=" in messages["magnet_loss"] and "until cleared" in messages["current_additive"]
    # an invalid combination is refused with the reason, and nothing is scheduled
    assert t.set_params(NODE, {"faults.sensor_step.at": 0.001})[0]
    ok, message = t.call_trigger(contract.INJECT_SERVICE["sensor_step"])
    assert not ok and "at" in message and "delay" in message
    assert t.set_params(NODE, {"faults.sensor_step.delay": 0.0})[0]
    ok, message = t.call_trigger(contract.INJECT_SERVICE["sensor_step"])
    assert not ok and "past" in message
    assert t.set_params(NODE, {"faults.sensor_step.at": -1.0})[0]
    # FAULTS lists the four, scheduled
    wait_for(lambda: len(graph.faults) >= n_faults + 4 and len(graph.last_faults()) == 4, TIMEOUT,
             "4 faults on the faults topic")
    entries = graph.last_faults()
    assert sorted(e["kind"] for e in entries) == sorted(PAPER_FAULTS)
    assert all(e["state"] == "scheduled" for e in entries)
    by_kind = {e["kind"]: e for e in entries}
    assert by_kind["current_additive"]["t_start"] == now + 0.005
    assert by_kind["current_multiplicative"]["t_start"] == round(now + 0.010, 6)
    assert by_kind["magnet_loss"]["t_end"] == by_kind["magnet_loss"]["t_start"] + 0.010
    for fid, fault in faults_to_reference(entries).items():
        graph.op("add", fault)
    graph.resume()

    # run past every fault, then check what each did at its scheduled sim time
    graph.wait_stamp(int((now + 0.040) * 1e9))
    wait_for(lambda: any(e["state"] == "active" for e in graph.last_faults()), TIMEOUT, "an active fault")
    assert "magnet_loss" not in [e["kind"] for e in graph.last_faults()]  # its duration is over
    states = [(convert.stamp_ns(m), np.asarray(m.position)) for m in list(graph.state)]
    t_add = by_kind["current_additive"]["t_start"]
    t_mul = by_kind["current_multiplicative"]["t_start"]
    t_loss, t_loss_end = by_kind["magnet_loss"]["t_start"], by_kind["magnet_loss"]["t_end"]
    checked = 0
    for s, v in states:
        tn = (s + sample_ns(1, FS)) / 1e9  # the state is the one at the next sample instant
        if s < waiting - 5 * PERIOD_NS or tn > now + 0.040:
            continue
        coil = v[:4]
        assert coil[0] == pytest.approx(i0, abs=1e-9)  # magnet 1 has no fault
        assert coil[1] == pytest.approx(i0 + 0.4 if tn >= t_add - 1e-9 else i0, abs=1e-9), (s, coil)
        assert coil[2] == pytest.approx(i0 * 1.4 if tn >= t_mul - 1e-9 else i0, abs=1e-9), (s, coil)
        lost = t_loss - 1e-9 <= tn < t_loss_end - 1e-9
        assert coil[3] == pytest.approx(0.0 if lost else i0, abs=1e-9), (s, coil)
        checked += 1
    assert checked >= 30
    # sensor step on sensor 1: the readings are the fault-free ones + 0.2 mm from its first sample on
    blocks = graph.unique_blocks()
    n = len(blocks) - 1
    ref_no_sensor = reference_blocks(proc.reference_params(), graph, n, skip_kinds=("sensor_step",))
    raw = np.concatenate([b for _, b in blocks[:n]])
    diff = raw - np.concatenate(ref_no_sensor)
    first = by_kind["sensor_step"]["first_sample"]
    assert first == round(by_kind["sensor_step"]["t_start"] * FS)
    assert np.all(diff[:first] == 0.0)
    assert np.allclose(diff[first:, 0], 0.2e-3, rtol=0, atol=1e-12)
    assert np.all(diff[first:, 1:] == 0.0)
    assert_bit_identical(proc, graph)

    # clear_faults removes them
    waiting = graph.pause()
    ok, message = t.call_trigger(contract.CLEAR_FAULTS)
    assert ok and re.search(r"cleared \d+ fault", message), message
    graph.op("clear")
    wait_for(lambda: graph.last_faults() == [], TIMEOUT, "an empty fault list")
    graph.resume()
    graph.wait_stamp(waiting + 20 * PERIOD_NS)
    s, v = convert.stamp_ns(graph.state[-1]), np.asarray(graph.state[-1].position)
    assert s > waiting + 10 * PERIOD_NS and np.allclose(v[:4], i0, atol=1e-9)
    assert_bit_identical(proc, graph)
    values = graph.wait_diag(lambda lv, m, v: v["active_faults"] == "0" and int(v["steps"]) > 0, "no active faults")
    assert values


def test_stop_at_and_resume(lockstep):
    proc, graph = lockstep
    t = graph.t
    waiting = graph.pause()
    target = waiting + 30 * PERIOD_NS
    ok, reason = t.set_param(NODE, "stop_at", target / 1e9)
    assert ok, reason
    graph.resume()
    graph.wait_diag(lambda lv, m, v: v["state"] == "finished", "stepping finished at stop_at",
                    start=len(graph.diag))
    proc.wait_output("stop_at")
    time.sleep(0.3)
    assert graph.blocks[-1][0] == target  # the block that reaches stop_at is the last one
    ok, reason = t.set_param(NODE, "stop_at", 0.0)  # 0 = never: goes on
    assert ok, reason
    graph.wait_stamp(target + 20 * PERIOD_NS)
    stamps = graph.unique_stamps()
    assert all(b - a == PERIOD_NS for a, b in zip(stamps, stamps[1:]))
    assert_bit_identical(proc, graph)


# ------------------------------------------------------------------ timeouts, start service, stop
def test_start_service_timeout_republish_and_stop():
    dom = unique_domain_id()
    proc = PlateProcess(dom, autostart=False, lockstep_timeout=0.3)
    graph = FakeGraph(dom)
    try:
        # autostart false: connected graph, but no block until the start service is called
        graph.wait_diag(lambda lv, m, v: "start service" in m, "waiting for the start service")
        time.sleep(1.0)
        assert not graph.blocks
        ok, message = graph.t.call_trigger(f"{contract.NAMESPACE}/{NODE}/start")
        assert ok, message
        graph.wait_blocks(20)
        # stop answering: the same block comes again after lockstep_timeout, with an ERROR
        start = len(graph.diag)
        waiting = graph.pause()
        wait_for(lambda: sum(1 for s, _ in graph.blocks if s == waiting) >= 2, TIMEOUT, "a republished block")
        level, message, values = graph.wait_diag(lambda lv, m, v: "no current command" in m, "a timeout report",
                                                 start=start)
        assert level == 2 and "republishing" in message
        assert float(re.search(r"block t=([0-9.]+) s", message).group(1)) == pytest.approx(waiting / 1e9, abs=1e-12)
        assert int(values["lockstep_timeouts"]) >= 1
        proc.wait_output("no current command for block t=")
        # a lost message recovers: answering the repeated block goes on
        graph.resume()
        graph.wait_stamp(waiting + 10 * PERIOD_NS)
        stamps = graph.unique_stamps()
        assert all(b - a == PERIOD_NS for a, b in zip(stamps, stamps[1:]))
        assert_bit_identical(proc, graph)
        # 10 timeouts in a row: the current driver trips, the plate steps on in sim time while the currents
        # ramp to zero and lands, then waits for the rearm service; a clear error, the node stays alive
        waiting = graph.pause()
        line = proc.wait_output("plate landed", timeout=TIMEOUT)
        assert "10 timeouts" in line and "rearm" in line
        level, message, values = graph.wait_diag(lambda lv, m, v: "tripped" in m, "a trip report")
        assert level == 2 and values["driver"] == "disarmed"
        assert sum(1 for s, _ in graph.blocks if s == waiting) == 10  # the block + 9 republished copies
        # the plate steps the landing (ramp_time + 0.3 s of sim time after the trip) before it prints that line,
        # whose stamp is its last block; wait until that block has arrived (taking the newest block received
        # once 400 had come missed the last five in fc46)
        landed_s = float(re.search(r"plate landed at t=([0-9.]+) s", line).group(1))
        wait_for(lambda: abs(graph.blocks[-1][0] * 1e-9 - landed_s) < 0.5 * PERIOD_NS * 1e-9, TIMEOUT,
                 "the landing blocks, up to the one the line names")
        landed = graph.blocks[-1][0]
        assert landed >= waiting + 400 * PERIOD_NS
        graph.resume()
        time.sleep(0.5)
        assert graph.blocks[-1][0] == landed and proc.proc.poll() is None  # answers are ignored: disarmed
        ok, _ = graph.t.call_trigger(f"{contract.NAMESPACE}/{NODE}/start")
        assert not ok
        assert graph.t.get_param(NODE, "mode") == "lockstep"  # still answering
        ok, message = graph.t.call_trigger(contract.REARM)
        assert ok and "re-armed" in message, message
        graph.wait_stamp(landed + 10 * PERIOD_NS)  # lockstep again, one block per answer
    finally:
        graph.close()
        rc = proc.stop()
        print(proc.output()[-3000:])
    assert rc == 0


# ----------------------------------------------------------------------------------------- realtime
def test_realtime_counts_deadline_misses():
    dom = unique_domain_id()
    proc = PlateProcess(dom, mode="realtime")
    graph = FakeGraph(dom)
    graph.answering = False  # nobody answers
    try:
        graph.wait_blocks(200)
        values = graph.wait_diag(lambda lv, m, v: int(v["deadline_misses"]) >= 100, "100 deadline misses")[2]
        assert values["mode"] == "realtime"
        assert float(values["miss_ratio"]) > 0.9
        graph.wait_diag(lambda lv, m, v: lv == 1 and "deadline" in m, "a WARN about deadline misses")
        blocks = graph.unique_blocks()
        stamps = [s for s, _ in blocks]
        # M/fs apart; under load the test process may stall long enough for the 200-deep DATA queue to
        # drop a block in real time (nothing waits), so a gap may be a whole number of periods
        steps = [b - a for a, b in zip(stamps, stamps[1:])]
        assert all(d > 0 and d % PERIOD_NS == 0 for d in steps), sorted(set(steps))[:10]
        assert steps.count(PERIOD_NS) >= 0.9 * len(steps)
        assert abs(stamps[-1] - time.time_ns()) < 2e9  # wall time
        assert not graph.clock  # no /clock in real time
        # answering: the plate applies the most recent command (coil currents reach 2 A)
        with graph.lock:
            graph.currents_fn = lambda s: np.full(4, 2.0)
            graph.answering = True
        wait_for(lambda: np.allclose(np.asarray(graph.state[-1].position)[:4], 2.0, atol=1e-6), TIMEOUT,
                 "coil currents at the commanded 2 A")
    finally:
        graph.close()
        rc = proc.stop()
        print(proc.output()[-3000:])
    assert rc == 0


"""Whatever fails, the plate lands softly and the graph says why (issue 6), with real processes.

- A node killed in lockstep: the plate republishes the unanswered block, the
  nodes that had answered it send their answers again, and the respawned node
  picks the run up where it stopped; when no answer comes at all, the current
  driver ramps the currents to zero, the plate lands on its screws, and the
  rearm service lifts it again.
- A node killed in real time: the driver ramps the currents to zero within
  driver.timeout + driver.ramp_time; rearm lifts the plate again.
- Bad sensor data injected as faults: the sensor node bypasses a failed sensor
  (Remark 2) and says so on /diagnostics; NaN never reaches the currents.
- Two graphs on two domain ids at once do not see each other.
"""
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from graph_harness import GraphProcess, TestNode, descendants, unique_domain_id
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from test_graph import start_experiment

from maglev_bringup.scenarios import load
from maglev_msgs_py import contract, convert, qos

pytestmark = pytest.mark.graph
REST = 5.5e-3  # where the plate lies on its screws, m
HOVER = 2.0e-3


def node_pid(graph: GraphProcess, module: str) -> int:
    """Pid of the node process running `module` (e.g. maglev_control.nodes.controller_node)."""
    for pid in descendants(graph.proc.pid):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if module.encode() in cmd:
            return pid
    raise AssertionError(f"no process runs {module}")


class Watch:
    """Collects what a test needs to watch: plate truth, diagnostics, driver state."""

    def __init__(self, t: TestNode):
        self.t = t
        self.state = t.subscribe_collect(contract.PLATE_STATE, JointState, qos.DATA)
        self.diags = t.subscribe_collect(contract.DIAGNOSTICS, DiagnosticArray, qos.DIAGNOSTICS)
        self.driver = t.subscribe_collect(contract.DRIVER, String, qos.LATCHED)

    def status(self, name: str):
        for arr in reversed(list(self.diags)):
            for st in arr.status:
                if st.name == name:
                    return st
        return None

    def message(self, name: str) -> str:
        st = self.status(name)
        return "" if st is None else st.message

    def values(self, name: str) -> dict:
        st = self.status(name)
        return {} if st is None else {kv.key: kv.value for kv in st.values}

    def truth(self):
        """(stamp s, coil currents (4,) A, gaps (4,) m) of the newest plate state."""
        m = self.state[-1]
        v = convert.msg_to_values(m, contract.PLATE_STATE_SPEC)
        return convert.stamp_ns(m) * 1e-9, v["coil"], v["gap"]

    def driver_state(self) -> str:
        return self.driver[-1].data if self.driver else ""


def wait_hover(w: Watch, what: str, timeout: float = 300):
    w.t.wait_for(lambda: w.state and np.all(np.abs(w.truth()[2] - HOVER) < 0.1e-3), timeout, what,
                 detail=lambda: f"gaps {w.truth()[2] if w.state else None}")


def wait_landed(w: Watch, what: str, timeout: float = 120):
    w.t.wait_for(lambda: w.state and np.all(w.truth()[1] < 1e-6) and np.all(w.truth()[2] > REST - 0.2e-3),
                 timeout, what, detail=lambda: f"truth {w.truth() if w.state else None}, driver {w.driver_state()}")


def test_lockstep_survives_a_killed_node_and_lands_when_none_answers():
    dom = unique_domain_id()
    overrides = {"plate_sim.autostart": False, "plate_sim.lockstep_timeout": 1.0}
    with GraphProcess(mode="lockstep", overrides=overrides, domain_id=dom, args=["--respawn", "0.5"]) as graph, \
            TestNode(dom) as t:
        graph.wait_ready(t, timeout=90)
        w = Watch(t)
        cond, currents, _ = start_experiment(t, load("lift_off"), "mbc", None)
        t.wait_for(lambda: len(currents) > 300, 120, "300 control steps")

        # the controller dies; the launcher respawns it; the run goes on from the unanswered block
        os.kill(node_pid(graph, "maglev_control.nodes.controller_node"), signal.SIGKILL)
        graph.wait_output("respawned controller", 60)
        n = len(currents)
        t.wait_for(lambda: len(currents) > n + 300, 180, "300 more steps after the controller came back")
        stamps = [convert.stamp_ns(m) for m in list(currents)]
        unique = np.unique(stamps)
        assert np.all(np.diff(unique) == unique[1] - unique[0]), "no block is missing from the currents"
        # an answer sent again for a republished block may reach us twice; it is the same block, never more
        assert len(stamps) - len(unique) <= 10 and np.all(np.diff(stamps) >= 0)
        t.wait_for(lambda: int(w.values("maglev/plate_sim").get("lockstep_timeouts", 0)) >= 1, 30,
                   "the plate reports the timeout")
        t.wait_for(lambda: int(w.values("maglev/estimator").get("answers_resent", 0)) >= 1, 30,
                   "the estimator sent its answer to the repeated block again")

        # no answer at all (the allocator hangs): after 10 timeouts the plate lands
        ok, msg = t.set_param("plate_sim", "lockstep_timeout", 0.2)
        assert ok, msg
        pid = node_pid(graph, "maglev_control.nodes.allocator_node")
        os.kill(pid, signal.SIGSTOP)  # alive but silent: no respawn
        try:
            wait_landed(w, "the plate on its screws with zero current")
            t.wait_for(lambda: w.driver_state().startswith("disarmed"), 30, "driver state disarmed")
            t.wait_for(lambda: "tripped" in w.message("maglev/plate_sim"), 30,
                       "plate diagnostics say the driver tripped")
            assert w.status("maglev/plate_sim").level == DiagnosticStatus.ERROR
        finally:
            os.kill(pid, signal.SIGCONT)
        ok, msg = t.call_trigger(contract.REARM)
        assert ok and "re-armed" in msg, msg
        wait_hover(w, "the plate lifted again after rearm")
        assert contract.driver_state(w.driver_state()) == "armed"


def test_realtime_driver_ramps_the_currents_to_zero_when_commands_stop():
    """Real time: the allocator hangs; within driver.timeout + ramp_time the coils carry no current and the
    driver reports itself disarmed; after rearm the commands drive the coils again. (Whether the plate
    hovers in real time depends on the machine keeping up with 1 kHz; this does not need it.)"""
    dom = unique_domain_id()
    # a generous timeout: on a busy machine a start-up stall of a few hundred ms would trip the driver at once
    # max_age off: a process per node cannot keep up with 1 kHz here, its estimates grow stale and the
    # controller would land the plate (tested below); this test needs currents to flow
    # late_periods off: nor may the controller land the plate because its graph cannot keep up (KeepUp)
    overrides = {"plate_sim.driver.timeout": 1.0, "plate_sim.driver.ramp_time": 0.2, "controller.max_age": 0.0,
                 "controller.late_periods": 0.0}
    with GraphProcess(mode="realtime", overrides=overrides, domain_id=dom) as graph, TestNode(dom) as t:
        # the launcher measured what the machine sustains and said it in one line (graph.capacity)
        line = graph.wait_output("real time at M/f_s = 1.000 ms: this machine sustains about", 60)
        assert "ms per block" in line, line
        graph.wait_ready(t, timeout=90)
        w = Watch(t)
        t.wait_for(lambda: w.state and np.any(w.truth()[1] > 0.1), 120, "current in the coils (lift-off)")
        pid = node_pid(graph, "maglev_control.nodes.allocator_node")
        skipped0 = int(w.values("maglev/plate_sim").get("blocks_skipped", 0))
        os.kill(pid, signal.SIGSTOP)
        t_stop = w.truth()[0]
        try:
            t.wait_for(lambda: w.driver_state().startswith("disarmed"), 60, "driver disarmed",
                       detail=lambda: f"driver {w.driver_state()!r}")
            t.wait_for(lambda: np.all(w.truth()[1] < 1e-3), 30, "no current in the coils")
            zero_at = next(convert.stamp_ns(m) * 1e-9 for m in list(w.state)
                           if convert.stamp_ns(m) * 1e-9 > t_stop
                           and np.all(convert.msg_to_values(m, contract.PLATE_STATE_SPEC)["coil"] < 1e-3))
            # timeout + ramp of the plate's own time, plus the age of the last command when the allocator stopped
            # and the coil lag; stamps are wall time, and a starved plate skips wall time it did not simulate
            # (stepper: more than MAX_CATCH_UP blocks due), which its driver's clock never saw
            t.wait_for(lambda: "blocks_skipped" in w.values("maglev/plate_sim"), 30, "plate diagnostics")
            skipped = (int(w.values("maglev/plate_sim")["blocks_skipped"]) - skipped0) * 32 / 32000.0
            assert zero_at - t_stop - skipped < 1.0 + 0.2 + 0.5, \
                f"zero current {zero_at - t_stop:.3f} s after the stop ({skipped:.3f} s of it skipped by the plate)"
            t.wait_for(lambda: "no current command" in w.message("maglev/plate_sim"), 30,
                       "plate diagnostics name the missing commands")
        finally:
            os.kill(pid, signal.SIGCONT)
        time.sleep(1.0)
        assert np.all(w.truth()[1] < 1e-3), "commands from the allocator's backlog are not applied while disarmed"
        answers = []  # refused while the plate still lands or the allocator's answers are not yet steady, then taken
        t.wait_for(lambda: answers.append(t.call_trigger(contract.REARM)) or answers[-1][0], 30,
                   "the re-arm taken once the plate rests", detail=lambda: answers[-1][1])
        assert "re-armed" in answers[-1][1] and all("re-arm once" in m for _, m in answers[:-1]), answers
        t.wait_for(lambda: np.any(w.truth()[1] > 0.1), 60, "current in the coils again after rearm")
        assert contract.driver_state(w.driver_state()) == "armed"


def test_realtime_stale_estimates_give_the_landing_command():
    """Real time: the estimator stalls for 0.4 s (less than driver.timeout); its queue keeps the newest 100 blocks
    (qos.DATA_REALTIME: latest wins), so the backlog it finds is bounded and it counts the blocks it never got;
    the estimates of that backlog, up to 0.1 s old when the estimator resumes, are older than the controller's
    max_age (50 ms here: half of them for certain; at the default 0.1 s the first was 100.1 ms old once) when
    they arrive, and each such step commands the landing, named on the log (with whatever else holds the plate
    down then: on a machine that cannot hold it at 1 kHz, Regain's give-up) and counted on /diagnostics; the
    driver stays armed."""
    dom = unique_domain_id()
    # late_periods off: this test is about the stale estimates themselves; a graph that cannot keep up would
    # otherwise also land the plate gently (KeepUp), and the diagnostics would say that instead
    overrides = {"plate_sim.driver.timeout": 5.0, "controller.late_periods": 0.0, "controller.max_age": 0.05}
    with GraphProcess(mode="realtime", overrides=overrides, domain_id=dom) as graph, TestNode(dom) as t:
        graph.wait_ready(t, timeout=90)
        w = Watch(t)
        t.wait_for(lambda: w.state and w.status("maglev/controller") is not None, 60, "controller diagnostics")
        pid = node_pid(graph, "maglev_control.nodes.estimator_node")
        before = len(graph.lines())
        os.kill(pid, signal.SIGSTOP)
        time.sleep(0.4)
        os.kill(pid, signal.SIGCONT)
        line = graph.wait_output("estimates stale", timeout=30, since=before)
        assert "land took over from mbc" in line and "ms old (max_age 50 ms)" in line, line
        # counted, not only named: the message moves on with whatever the controller did next (a regain, its
        # give-up: fc43 caught neither of two 70 ms windows in which it said "estimates stale")
        t.wait_for(lambda: int(w.values("maglev/controller").get("stale_steps", 0)) > 0, 30,
                   "controller diagnostics count the stale steps")
        t.wait_for(lambda: int(w.values("maglev/estimator").get("lost_blocks", 0)) > 0, 30,
                   "the estimator counts the blocks its bounded queue let go")
        assert contract.driver_state(w.driver_state()) == "armed"


def test_bad_sensor_data_is_bypassed_and_reported():
    dom = unique_domain_id()
    # one container: the fallback is the stages' (the composition is the subject of test_graph's comparison)
    with GraphProcess(mode="lockstep", overrides={"plate_sim.autostart": False}, domain_id=dom,
                      args=["--container"]) as graph, \
            TestNode(dom) as t:
        graph.wait_ready(t, timeout=90)
        w = Watch(t)
        cond, currents, command = start_experiment(t, load("lift_off"), "mfc_v", None)
        wait_hover(w, "hovering at 2 mm")
        ok, msg = t.set_params("plate_sim", {"faults.sensor_nan.channel": 1})
        assert ok, msg
        ok, msg = t.call_trigger(contract.INJECT_SERVICE["sensor_nan"])
        assert ok, msg
        t.wait_for(lambda: "switched to sensors 2, 3, 4" in w.message("maglev/sensor"), 60,
                   "the sensor node reports the switch to the redundant sensor")
        n = len(currents)
        t.wait_for(lambda: len(currents) > n + 300, 120, "300 steps on the redundant sensors")
        i = np.array([convert.msg_to_values(m, contract.CURRENTS_SPEC)["i"] for m in list(currents)])
        assert np.all(np.isfinite(i))
        assert np.all(np.abs(w.truth()[2] - HOVER) < 0.1e-3), "still hovering"

        # a second sensor goes out of range: no sensor left to switch to; the controller lands
        ok, msg = t.set_params("plate_sim", {"faults.sensor_value.channel": 2, "faults.sensor_value.value": 0.02})
        assert ok, msg
        ok, msg = t.call_trigger(contract.INJECT_SERVICE["sensor_value"])
        assert ok, msg
        t.wait_for(lambda: "invalid" in w.message("maglev/sensor"), 60, "sensor node: invalid")
        t.wait_for(lambda: int(w.values("maglev/controller").get("fallback_steps", 0)) > 0, 60,
                   "the controller's fallback took over")
        i = np.array([convert.msg_to_values(m, contract.CURRENTS_SPEC)["i"] for m in list(currents)])
        assert np.all(np.isfinite(i))
        assert graph.alive(), "no node died"


def test_two_graphs_on_two_domains_do_not_cross_talk():
    dom_a, dom_b = unique_domain_id(), unique_domain_id()
    assert dom_a != dom_b
    over = {"plate_sim.autostart": False}
    # two containers: what isolates them is the domain id, not the composition (ten node processes would
    # share the 2 cores for nothing)
    with GraphProcess(mode="lockstep", overrides=over, domain_id=dom_a, args=["--container"]) as ga, \
            GraphProcess(mode="lockstep", overrides=over, domain_id=dom_b, args=["--container"]) as gb, \
            TestNode(dom_a) as ta, TestNode(dom_b) as tb:
        ga.wait_ready(ta, timeout=120)
        gb.wait_ready(tb, timeout=120)
        raw_b = tb.subscribe_collect(contract.RAW, JointState, qos.DATA)
        cond, currents, _ = start_experiment(ta, load("lift_off"), "mbc", None)
        ta.wait_for(lambda: len(currents) > 200, 120, "graph A stepping")
        time.sleep(1.0)
        assert raw_b == [], "graph B's domain saw graph A's blocks"
        names_b = [n for n in tb.node_names() if n.startswith(contract.NAMESPACE + "/")]
        assert len(names_b) == len(contract.NODES), names_b  # five nodes, not ten
        ok, _ = tb.set_param("controller", "law", "mfc_u")
        assert ok
        assert ta.get_param("controller", "law") == "mbc"


def test_a_node_with_another_block_size_refuses_the_blocks_in_one_line():
    """The graph-wide M is set once (the parameters file's /**); a node given another one refuses every block of
    the graph's M with one line that names both sizes, and the graph does not step on its data."""
    dom = unique_domain_id()
    with GraphProcess(mode="lockstep", overrides={"sensor.block_size": 16}, domain_id=dom) as graph:
        line = graph.wait_output("rejected raw message: block of 32 samples, expected 16", 60)
    assert "graph-wide block_size" in line, line

"""The node graph: real nodes in real processes over DDS, driven through their public interface.

Lockstep equals the in-process simulator; the law switches live through the
parameter services `ros2 param set` calls; invalid values are rejected with a
reason; the fault services act on the sensors.
"""
import json

import numpy as np
import pytest
from graph_harness import GraphProcess, TestNode, unique_domain_id
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from maglev_bringup import config as configuration
from maglev_bringup.scenarios import load
from maglev_bringup.offline.simulation import simulate
from maglev_msgs_py import contract, convert, qos

pytestmark = pytest.mark.graph


def reference_msg(scenario):
    wp = scenario.trajectory().waypoints
    return convert.trajectory_to_msg(wp.t, wp.pos, wp.vel, wp.acc)


def blocks(msgs, names):
    return {convert.stamp_ns(m): convert.msg_to_block(m, names)[1] for m in msgs}


def values(msgs, spec):
    return {convert.stamp_ns(m): convert.msg_to_values(m, spec) for m in msgs}


def start_experiment(t, scenario, law, graph_stop_at):
    """Publish the scenario's reference, set the law, start the plate; return the collectors."""
    t.set_param("controller", "law", law)
    ref = t.publisher(contract.REFERENCE, reference_msg(scenario).__class__, qos.REFERENCE)
    ref.publish(reference_msg(scenario))
    cond = t.subscribe_collect(contract.CONDITIONED, JointState, qos.DATA)
    currents = t.subscribe_collect(contract.CURRENTS, JointState, qos.DATA)
    command = t.subscribe_collect(contract.COMMAND, JointState, qos.DATA)
    t.wait_for(lambda: t.node.count_subscribers(contract.REFERENCE) >= 1, 30, "controller subscribed to the reference")
    for topic in (contract.CONDITIONED, contract.CURRENTS, contract.COMMAND):  # matched before the first block
        t.wait_for(lambda: t.node.count_publishers(topic) >= 1, 30, f"a publisher of {topic}")
    ok, msg = t.call_trigger(f"{contract.NAMESPACE}/{contract.PLATE_NODE}/start")
    assert ok, msg
    return cond, currents, command


@pytest.mark.parametrize("law,composition,per_sample", [("mfc_v", "processes", False), ("mfc_F", "container", False),
                                                         ("mfc_i", "container", True), ("mbc", "container", False)])
def test_lockstep_graph_equals_the_in_process_simulator(law, composition, per_sample):
    """A process per node, or every node in one container process: the same trajectories as `maglev sim`; with
    per-sample commands too (controller.per_sample: M inputs per command, applied sample by sample), and the MBC's
    own allocation weights (allocator.w_mbc: the allocator takes the law from the command)."""
    scenario = load("lift_off")
    stop_at = 1.0
    dom = unique_domain_id()
    overrides = {"plate_sim.autostart": False, "plate_sim.stop_at": stop_at, "controller.per_sample": per_sample}
    args = ["--container"] if composition == "container" else []
    with GraphProcess(mode="lockstep", overrides=overrides, domain_id=dom, args=args) as graph, \
            TestNode(dom) as t:
        graph.wait_ready(t, timeout=90)
        started = graph.wait_output("[launch] started")
        assert started.count("(pid") == (1 if composition == "container" else 5), started
        cond, currents, _ = start_experiment(t, scenario, law, stop_at)
        n_expected = int(stop_at * 32000 / 32)

        def blocks_of(collected) -> int:
            return len({convert.stamp_ns(m) for m in list(collected)})
        # both collections: each is its own reader, and one can be behind the other (a sample DDS sends again, or
        # this process's executor serving the other subscription first; fc57, 2026-12-20: 970 of 1000
        # conditioned blocks when the 1000th current had come, a container at ~2000 blocks/s)
        t.wait_for(lambda: blocks_of(currents) >= n_expected and blocks_of(cond) >= n_expected, 240,
                   f"{n_expected} control steps through the graph",
                   detail=lambda: f"{blocks_of(currents)} currents, {blocks_of(cond)} conditioned blocks received; "
                                  f"first stamps {[convert.stamp_ns(m) for m in list(currents)[:3]]}")
        y_graph = blocks(list(cond), contract.CONDITIONED_NAMES)
        i_graph = values(list(currents), contract.CURRENTS_SPEC)
    cfg = configuration.load()
    cfg["controller"]["per_sample"] = per_sample
    log = simulate(scenario, law=law, cfg=cfg).arrays()
    stamps = sorted(y_graph)[:n_expected]
    assert len(stamps) == n_expected
    y_g = np.array([y_graph[s][-1, :3] for s in stamps])
    i_g = np.array([i_graph[s]["i"] for s in stamps])
    np.testing.assert_allclose(y_g, log["y"][:n_expected], rtol=0, atol=1e-9)
    np.testing.assert_allclose(i_g, log["currents"][:n_expected], rtol=0, atol=1e-9)
    assert np.max(np.abs(log["y"][n_expected - 1] - y_g[-1])) <= 1e-9
    assert np.all(log["y"][n_expected - 1] < 5.0e-3)  # the plate has lifted


def test_live_law_switching_rejection_and_faults():
    scenario = load("lift_off")
    dom = unique_domain_id()
    # a process per node: parameters and services are per node in either composition, and this test's three
    # Python collectors (conditioned, currents, commands, each deserialized) keep up with it; a container steps
    # them at ~2000 blocks/s each, and twice (fc35, fc37 of 2026-12-19) they missed 147 and 155 of the 251 blocks
    # of the window below (KEEP_LAST queues of a Python subscriber drop past ~5k msg/s, shared notes)
    with GraphProcess(mode="lockstep", overrides={"plate_sim.autostart": False}, domain_id=dom) as graph, \
            TestNode(dom) as t:
        graph.wait_ready(t, timeout=90)
        laws = t.subscribe_collect(contract.ACTIVE_LAW, String, qos.LATCHED)
        faults = t.subscribe_collect(contract.FAULTS, String, qos.LATCHED)
        cond, currents, command = start_experiment(t, scenario, "mbc", None)

        def sim_time():
            return convert.stamp_ns(cond[-1]) * 1e-9 if cond else 0.0
        t.wait_for(lambda: sim_time() > 2.3, 300, "the plate hovering at 2 mm (t > 2.3 s)")

        # An unknown law is rejected with a reason and the active law stays.
        ok, reason = t.set_param("controller", "law", "pid")
        assert not ok and "mbc" in reason and "mfc_u" in reason
        assert t.get_param("controller", "law") == "mbc"
        # An integer literal for a double gain works, as `ros2 param set /maglev/controller kp 5000` sends it.
        ok, reason = t.set_param("controller", "kp", 5000)
        assert ok, reason
        assert t.get_param("controller", "kp") == 5000.0
        ok, reason = t.set_param("controller", "kd", -3.0)
        assert not ok and reason
        assert t.get_param("controller", "kd") == 195.0
        ok, reason = t.set_param("controller", "fs", 16000.0)  # read-only
        assert not ok

        # Live switch, bump-free: the current changes by no more than the new law's own error demands.
        ok, reason = t.set_param("controller", "law", "mfc_u")
        assert ok, reason
        t.wait_for(lambda: any(m.data == "mfc_u" for m in laws), 30, "active_law says mfc_u")

        def law_of(m):
            return convert.msg_to_values(m, contract.command_spec(m.name[0][:-1]))["law"]
        # the newest commands only: decoding every one at each poll would hold the GIL from the collectors
        t.wait_for(lambda: any(law_of(m) == 3.0 for m in list(command)[-50:]), 120, "commands of mfc_u (law 3)")
        # The window by the stamps, from 50 blocks before the first block of mfc_u to 200 after: the collectors
        # may lag (an index into them is not a time), and a step across a block one did not get is not a step.
        switch_ns = min(convert.stamp_ns(m) for m in list(command) if law_of(m) == 3.0)
        block_ns = int(np.median(np.diff([convert.stamp_ns(m) for m in list(currents)[-100:]])))
        t.wait_for(lambda: convert.stamp_ns(currents[-1]) >= switch_ns + 200 * block_ns, 120, "200 blocks of mfc_u")
        got = {convert.stamp_ns(m): m for m in list(currents)}
        window = [switch_ns + k * block_ns for k in range(-50, 201)]
        missing = [s for s in window if s not in got]
        assert not missing, f"the collector missed {len(missing)} of the {len(window)} blocks around the switch"
        i = np.array([convert.msg_to_values(got[s], contract.CURRENTS_SPEC)["i"] for s in window])
        steps = np.abs(np.diff(i, axis=0)).max()
        assert steps < 0.1, f"current step of {steps:.3f} A at the switch"

        # A fault service changes the sensors: a 0.2 mm step on sensor 1 now. The witness is the
        # redundant-sensor residual of a rigid plane, s1 + s4 - s2 - s3 (Remark 2), whatever the plate does.
        raw = t.subscribe_collect(contract.RAW, JointState, qos.DATA)
        t.wait_for(lambda: len(raw) >= 20, 60, "raw blocks")

        def residual(msgs):
            b = np.vstack([convert.msg_to_block(m, contract.RAW_NAMES)[1] for m in msgs])
            return float(np.mean(b[:, 0] + b[:, 3] - b[:, 1] - b[:, 2]))
        before = residual(list(raw)[-10:])
        ok, msg = t.call_trigger(contract.INJECT_SERVICE["sensor_step"])
        assert ok, msg
        t.wait_for(lambda: any("sensor_step" in m.data for m in faults), 30, "the fault on the faults topic")
        t_start = [f for f in json.loads(faults[-1].data) if f["kind"] == "sensor_step"][0]["t_start"]
        first_ns = (32 - 1) * 31250  # a block's stamp is its newest sample; its oldest is 31 samples earlier

        def faulted():
            return [m for m in list(raw) if (convert.stamp_ns(m) - first_ns) * 1e-9 >= t_start - 1e-12]
        t.wait_for(lambda: len(faulted()) >= 15, 60, "blocks after the fault")
        jump = residual(faulted()[5:15]) - before
        # the residual has the shape of the twist mode, which the controller's reaction excites: +-50 um
        assert jump == pytest.approx(0.2e-3, abs=50e-6), f"residual moved by {jump * 1e6:.1f} um"
        ok, msg = t.call_trigger(contract.CLEAR_FAULTS)
        assert ok and "1" in msg
        t.wait_for(lambda: json.loads(faults[-1].data) == [], 30, "no faults listed after clearing")


def test_realtime_mode_runs_on_the_wall_clock_and_counts_deadline_misses():
    from diagnostic_msgs.msg import DiagnosticArray
    dom = unique_domain_id()
    with GraphProcess(mode="realtime", domain_id=dom) as graph, TestNode(dom) as t:
        graph.wait_ready(t, timeout=90)
        est = t.subscribe_collect(contract.ESTIMATES, JointState, qos.DATA)
        diags = t.subscribe_collect(contract.DIAGNOSTICS, DiagnosticArray, qos.DIAGNOSTICS)
        t.wait_for(lambda: len(est) >= 200, 60, "200 estimates in real time")

        def plate_status():
            for arr in reversed(list(diags)):
                for st in arr.status:
                    if st.name == "maglev/plate_sim":
                        return {kv.key: kv.value for kv in st.values}
            return None
        t.wait_for(lambda: plate_status() is not None and "deadline_misses" in plate_status(), 30,
                   "plate diagnostics with deadline misses")
        st = plate_status()
        assert st["mode"] == "realtime" and int(st["deadline_misses"]) >= 0
        stamps = [convert.stamp_ns(m) for m in list(est)]
        assert stamps[-1] * 1e-9 > 1.0e9  # wall-clock stamps (ns since the epoch), not sim time


def test_maglev_commands_equal_ros2_param_and_service_calls():
    import subprocess
    import sys
    from graph_harness import ros_env
    dom = unique_domain_id()
    env = ros_env(dom)

    def maglev(*args):
        return subprocess.run([sys.executable, "-m", "maglev_bringup.cli", *args], env=env, capture_output=True,
                              text=True, timeout=120)
    with GraphProcess(mode="lockstep", domain_id=dom, args=["--container"]) as graph, TestNode(dom) as t:
        graph.wait_ready(t, timeout=90)
        for _ in range(3):  # like `ros2 node list`, it lists what discovery has found so far: a user re-runs it
            out = maglev("nodes")
            if all(f"/maglev/{n}" in out.stdout for n in contract.NODES):
                break
        assert out.returncode == 0 and all(f"/maglev/{n}" in out.stdout for n in contract.NODES), out.stdout
        out = maglev("param", "set", "controller", "law", "mfc_v")
        assert out.returncode == 0, out.stderr
        assert t.get_param("controller", "law") == "mfc_v"
        out = maglev("param", "set", "controller", "kp", "4000")  # an integer, as ros2 param set sends it
        assert out.returncode == 0 and t.get_param("controller", "kp") == 4000.0
        out = maglev("param", "set", "controller", "law", "pid")
        assert out.returncode == 1 and "must be one of" in out.stderr
        out = maglev("param", "get", "controller", "law")
        assert out.stdout.strip() == "'mfc_v'"
        out = maglev("fault", "inject", "current_multiplicative", "--channel", "3", "--value", "0.2")
        assert out.returncode == 0 and "magnet 3" in out.stdout, out.stdout + out.stderr
        assert t.get_param("plate_sim", "faults.current_multiplicative.value") == 0.2
        out = maglev("fault", "clear")
        assert out.returncode == 0 and "cleared 1" in out.stdout
        out = maglev("fault", "inject", "current_additive", "--channel", "7")
        # one line from maglev (the middleware may add its own warnings), no traceback
        ours = [line for line in out.stderr.splitlines() if line.startswith("maglev:")]
        assert out.returncode == 2 and len(ours) == 1 and "out of range" in ours[0] and "Traceback" not in out.stderr

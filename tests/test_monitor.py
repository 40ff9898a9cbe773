"""`maglev monitor`: the pure render() of a snapshot, and `--once` against a real graph and an empty domain."""
import subprocess
import sys

import pytest
from graph_harness import GraphProcess, TestNode, ros_env, unique_domain_id
from sensor_msgs.msg import JointState

from maglev_bringup.graph.monitor import render
from maglev_msgs_py import contract, qos


def _snapshot():
    plate_values = {"mode": "lockstep", "state": "running", "sim_time": "1.250000", "steps_per_s": "480.5",
                    "sim_per_wall": "0.4805", "deadline_misses": "3", "miss_ratio": "0.0012",
                    "lockstep_timeouts": "2", "rejected_commands": "0", "driver": "armed"}
    return {
        "domain_id": "7",
        "plate_state": {"coil": [1.2, 1.25, 1.3, 1.1], "gap": [2.0e-3, 2.1e-3, 1.95e-3, 2.05e-3], "stamp": 1.25,
                        "age": 0.05},
        "estimates": {"y": [2.01e-3, 2.09e-3, 1.96e-3], "valid": 1.0, "age": 0.05},
        "currents": {"i": [1.2, 8.0, 1.3, 1.1], "saturated": [0, 1, 0, 0], "age": 0.05},
        "rates": {"plate_state": 480.0, "estimates": 479.0, "currents": 481.0},
        "active_law": "mfc_v (fallback from mbc)",
        "driver": "ramping: command timeout",
        "faults": [{"id": 1, "kind": "current_additive", "channel": 1, "value": 0.4, "unit": "A",
                    "t_start": 1.0, "t_end": None, "state": "active"},
                   {"id": 2, "kind": "sensor_step", "channel": 2, "value": 2e-4, "unit": "m",
                    "t_start": 3.0, "t_end": 4.0, "state": "scheduled"}],
        "diagnostics": {
            "plate_sim": {"level": "ok", "message": "stepping in lockstep, t=1.25 s", "values": plate_values,
                          "age": 0.2},
            "sensor": {"level": "ok", "message": "conditioning", "values": {}, "age": 0.4},
            "estimator": {"level": "warn", "message": "1 block lost", "values": {}, "age": 0.4},
            "controller": {"level": "ok", "message": "law mbc active",
                           "values": {"fallback_law": "mfc_v", "fallback_steps": "12"}, "age": 0.4},
            "allocator": {"level": "ok", "message": "allocating", "values": {}, "age": 7.2},
        },
    }


def _line(text, start):
    return next(ln for ln in text.splitlines() if ln.startswith(start))


def test_render_shows_values_with_units_law_faults_driver_and_stale_nodes():
    text = render(_snapshot())
    gaps = _line(text, "gaps")
    assert "mm" in gaps and "2.000" in gaps and "2.100" in gaps and "1.950" in gaps and "2.050" in gaps
    y = _line(text, "measured y")
    assert "mm" in y and "2.010" in y and "2.090" in y and "1.960" in y
    coil = _line(text, "coil")
    assert " A " in coil and "1.250" in coil
    cmd = _line(text, "commanded")
    assert " A " in cmd and "8.000*" in cmd and "1.200 " in cmd and "saturated" in cmd  # i2 saturated only
    assert "1.250 s" in _line(text, "sim") and "lockstep" in _line(text, "sim") and "480" in _line(text, "sim")
    law = _line(text, "law")
    assert "mfc_v (fallback from mbc)" in law and "12 fallback steps" in law
    assert "ramping: command timeout" in _line(text, "driver")
    assert "ACTIVE" in text and "current_additive magnet 1 +0.4 A" in text
    assert "SCHEDULED" in text and "sensor_step sensor 2 +0.2 mm" in text
    timing = _line(text, "timing")
    assert "deadline misses 3" in timing and "0.0012" in timing and "lockstep timeouts 2" in timing
    nodes = {ln.split()[0]: ln for ln in text.splitlines()[text.splitlines().index("nodes") + 1:]}
    assert set(nodes) == set(contract.NODES)
    assert "OK" in nodes["plate_sim"] and "stepping in lockstep" in nodes["plate_sim"]
    assert "WARN" in nodes["estimator"] and "1 block lost" in nodes["estimator"]
    assert "STALE" in nodes["allocator"] and "7 s" in nodes["allocator"]
    assert "STALE" not in nodes["sensor"]


def test_render_of_an_empty_snapshot_names_every_node():
    text = render({})
    for n in contract.NODES:
        assert f"  {n} " in text
    assert "faults  -" in text and "no active_law yet" in text


def _monitor(env, *args, timeout=60):
    return subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "monitor", *args], env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.graph
def test_monitor_once_on_a_running_graph():
    dom = unique_domain_id()
    with GraphProcess(mode="lockstep", domain_id=dom, args=["--container"]) as graph, TestNode(dom) as t:
        graph.wait_ready(t, timeout=60)
        currents = t.subscribe_collect(contract.CURRENTS, JointState, qos.DATA)
        t.wait_for(lambda: len(currents) >= 10, 30, "the plate stepping (10 current messages)")
        out = _monitor(ros_env(dom), "--once", "--timeout", "20")
        assert out.returncode == 0, out.stdout + out.stderr
        text = out.stdout
        nodes = text.splitlines()[text.splitlines().index("nodes") + 1:]
        for n in contract.NODES:
            line = next((ln for ln in nodes if ln.split()[0] == n), "")
            assert line and "no diagnostics" not in line and "STALE" not in line, text
        gaps = _line(text, "gaps")
        assert "mm" in gaps and len([w for w in gaps.split() if w.replace(".", "").isdigit()]) == 4, text
        assert "mbc" in _line(text, "law"), text  # the default law
        assert "armed" in _line(text, "driver") and "lockstep" in _line(text, "sim"), text
        assert "\x1b[" not in text  # not a terminal: no screen control


def test_monitor_once_on_an_empty_domain_fails_with_one_line():
    dom = unique_domain_id()
    out = _monitor(ros_env(dom), "--once", "--timeout", "3", timeout=30)
    assert out.returncode == 2, out.stdout + out.stderr  # a `maglev: error:` line: exit status 2
    ours = [ln for ln in out.stderr.splitlines() if ln.startswith("maglev:")]
    assert len(ours) == 1 and f"no maglev graph on ROS_DOMAIN_ID={dom}" in ours[0], out.stderr
    assert "Traceback" not in out.stderr and out.stdout == ""


def test_the_monitor_is_an_observer_that_counts_the_blocks_it_skipped():
    """The monitor never holds the run back (no acknowledgement): what it skips, it counts from the stamps."""
    import numpy as np

    from maglev_bringup.graph.monitor import _Counter
    from maglev_msgs_py import cdr, contract
    codec = cdr.ValuesCodec(contract.CURRENTS_SPEC)
    c = _Counter()
    for k in (0, 1, 2, 5, 6, 6, 10):  # 3, 4 and 7..9 skipped; a repeat is not a skip
        c(codec.encode(31_000 + k * 1_000_000, np.zeros(sum(contract.CURRENTS_SPEC.values()))))
    assert c.skipped == 5 and c.n == 7
    assert "observer skipped currents 5 blocks" in render({"skipped": {"currents": 5}})

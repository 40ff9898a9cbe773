"""The suite through the graph and the experiment runner as a node (issue 4).

`maglev experiment suite` runs several graphs at once, one per domain id, each
into its own bag, and analyses the bags into the same metrics `maglev sim`
computes; the live switching run (pauses at each switch, sets the law, steps
on) equals the in-process run; `ros2 run maglev_bringup experiment` drives a
graph that is already running.
"""
import json
import subprocess
import sys

import pytest
from graph_harness import GraphProcess, TestNode, ros_env, unique_domain_id

from maglev_bringup.scenarios import load
from maglev_bringup.offline.simulation import simulate
from maglev_bringup.results.metrics import evaluate

pytestmark = pytest.mark.graph


def sim_metrics(name, law):
    sc = load(name)
    log = simulate(sc, law=law).arrays()
    t_fault = min((f.t for f in sc.faults), default=None)
    return evaluate(log["t"], log["e_hat"], log["saturated"], sc.evaluation, t_fault, log["law"]).to_dict()


def test_suite_runs_graphs_in_parallel_and_equals_the_simulator(tmp_path):
    doms = [unique_domain_id(), unique_domain_id()]
    out = tmp_path / "suite"
    proc = subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "experiment", "suite", "--experiments",
                           "sensor_step", "switching", "--laws", "mfc_v", "--jobs", "2", "--domain-ids",
                           *map(str, doms), "--out", str(out), "--json"],
                          env=ros_env(doms[0]), capture_output=True, text=True, timeout=900)
    logs = "".join(f"\n--- {p.name}:\n" + p.read_text()[-4000:] for p in out.glob("*.failed.log"))
    assert proc.returncode == 0, proc.stderr[-3000:] + logs
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["failed"] == [] and " 2/2]" in proc.stderr and "report:" in proc.stderr
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["sensor_step_mfc_v", "switching_mbc"]
    assert (out / "report.html").exists() and (out / "report.md").exists()
    want = sim_metrics("sensor_step", "mfc_v")
    assert result["experiments"]["sensor_step"]["mfc_v"] == pytest.approx(want["rms_um"], rel=1e-9, abs=1e-9)
    assert result["stable"]["sensor_step"]["mfc_v"] is True

    # the switching run: every law took part, and the graph's run equals the in-process one
    sw = subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "analyze", str(out / "switching_mbc"),
                         "--json"], env=ros_env(doms[0]), capture_output=True, text=True, timeout=300)
    assert sw.returncode == 0, sw.stderr
    got = json.loads(sw.stdout)
    want = sim_metrics("switching", "mbc")
    assert got["rms_um"] == pytest.approx(want["rms_um"], rel=1e-9, abs=1e-9)
    assert got["max_abs_um"] == pytest.approx(want["max_abs_um"], rel=1e-9, abs=1e-9)


def test_a_failed_run_of_the_suite_is_named_kept_and_its_exit_status(tmp_path):
    """A run that fails leaves its output beside the bags and a line that says why; no run finished: one error
    line naming the first failure, exit status 2 (one failed among finished runs: exit status 1, `failed` in the
    JSON, checked by the test above staying empty)."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("/maglev/controller: {ros__parameters: {kp: [1, 2}\n")
    out = tmp_path / "suite"
    proc = subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "experiment", "suite", "--experiments",
                           "vertical", "--laws", "mbc", "--jobs", "1", "--params", str(bad), "--out", str(out),
                           "--json"], env=ros_env(unique_domain_id()), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert "vertical/mbc: failed: maglev: error:" in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("maglev: error: no run of the suite finished (first failure: maglev: error:"), last
    log = out / "vertical_mbc.failed.log"
    assert log.exists() and "maglev: error:" in log.read_text()


def test_the_experiment_node_drives_a_running_graph():
    dom = unique_domain_id()
    with GraphProcess(mode="lockstep", overrides={"plate_sim.autostart": False}, domain_id=dom,
                      args=["--container"]) as graph, \
            TestNode(dom) as t:
        graph.wait_ready(t, timeout=90)
        proc = subprocess.run([sys.executable, "-m", "maglev_bringup.cli.ros_experiment", "--ros-args", "-p",
                               "name:=lift_off", "-p", "law:=mfc_v", "-p", "json:=true"],
                              env=ros_env(dom), capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["experiment"] == "lift_off" and got["law"] == "mfc_v"
    assert got["rms_um"] == pytest.approx(sim_metrics("lift_off", "mfc_v")["rms_um"], rel=1e-9, abs=1e-9)

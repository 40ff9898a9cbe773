"""`maglev experiment` through the graph gives the metrics of `maglev sim` (lockstep is exact)."""
import json
import subprocess
import sys

import pytest
from graph_harness import ros_env, unique_domain_id

from maglev_bringup import config

pytestmark = pytest.mark.graph


def maglev(*args, env=None, timeout=900):
    return subprocess.run([sys.executable, "-m", "maglev_bringup.cli", *args], capture_output=True, text=True,
                          env=env, timeout=timeout)


def test_fault_experiment_through_the_graph_and_its_bag_equal_the_in_process_run(tmp_path):
    """The additive actuator fault, scheduled through parameters and the inject service, recorded to a bag."""
    bag = tmp_path / "run"
    out = maglev("experiment", "actuator_additive", "--law", "mfc_F", "--bag", str(bag), "--json",
                 env=ros_env(unique_domain_id()))
    assert out.returncode == 0, out.stderr[-3000:]
    graph = json.loads(out.stdout)
    # the same block size as the graph (maglev.yaml); `maglev sim` alone runs at the paper's M = 1
    block = str(config.load()["controller"]["block_size"])
    sim = json.loads(maglev("sim", "--law", "mfc_F", "--experiment", "actuator_additive", "--block", block,
                            "--json").stdout)
    out = maglev("analyze", str(bag), "--json")
    assert out.returncode == 0, out.stderr
    analysed = json.loads(out.stdout)
    assert graph["stable"] and sim["stable"]
    for run in (graph, analysed):
        assert run["rms_um"] == pytest.approx(sim["rms_um"], rel=1e-9, abs=1e-6)
        assert run["max_abs_um"] == pytest.approx(sim["max_abs_um"], rel=1e-9, abs=1e-6)
        assert run["recovery_ms"] == pytest.approx(sim["recovery_ms"])
    assert (bag / "metadata.yaml").exists()


def test_analyze_gives_one_clear_line_for_a_missing_bag_or_missing_topics(tmp_path):
    out = maglev("analyze", str(tmp_path / "nope"))
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "nope" in out.stderr
    from maglev_bringup.results.bag import BagWriter
    bag = tmp_path / "empty"
    w = BagWriter(bag)
    w.close()
    out = maglev("analyze", str(bag))
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "/maglev/experiment" in out.stderr


def test_a_run_with_lost_control_steps_is_refused_not_measured():
    """The runner counts the steps between the first and the last stamp: a gap means lost messages."""
    import numpy as np

    from maglev_bringup.results.runs import lost_steps
    t = np.arange(1000) * 1e-3  # the stamps of 1000 blocks of M = 32 at 32 kHz
    assert lost_steps(t) == 0
    assert lost_steps(np.delete(t, [10, 500, 501])) == 3
    assert lost_steps(t[:2]) == 0

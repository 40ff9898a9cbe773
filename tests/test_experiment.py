"""`maglev experiment` through the graph gives the metrics of `maglev sim` (lockstep is exact)."""
import json
import subprocess
import sys

import pytest
from graph_harness import ros_env, unique_domain_id

pytestmark = pytest.mark.graph


def maglev(*args, env=None, timeout=900):
    return subprocess.run([sys.executable, "-m", "maglev_bringup.cli", *args], capture_output=True, text=True,
                          env=env, timeout=timeout)


def test_fault_experiment_through_the_graph_equals_the_in_process_run():
    """The additive actuator fault, scheduled through parameters and the inject service."""
    out = maglev("experiment", "actuator_additive", "--law", "mfc_F", "--json", env=ros_env(unique_domain_id()))
    assert out.returncode == 0, out.stderr[-3000:]
    graph = json.loads(out.stdout)
    sim = json.loads(maglev("sim", "--law", "mfc_F", "--experiment", "actuator_additive", "--json").stdout)
    assert graph["stable"] and sim["stable"]
    assert graph["rms_um"] == pytest.approx(sim["rms_um"], rel=1e-9, abs=1e-6)
    assert graph["max_abs_um"] == pytest.approx(sim["max_abs_um"], rel=1e-9, abs=1e-6)
    assert graph["recovery_ms"] == pytest.approx(sim["recovery_ms"])

"""Closed-loop claims of Section 4, in-process (the same five stages the graph runs).

The tracking tests run at the paper's rate, M = 1 (one control step per 32 kHz sample), with the paper's gains,
and check the laws and experiments that are stable there; docs/results.md explains the cells that are not.
"""
import json
import subprocess
import sys

import numpy as np
import pytest

from maglev_bringup import config as configuration
from maglev_bringup.results.metrics import evaluate_log
from maglev_bringup.scenarios import load
from maglev_bringup.offline.simulation import simulate
from maglev_control.laws import LAWS

PAPER_M = 1  # the paper's rate: a control step per 32 kHz sample
PAPER = configuration.load(configuration.paper_path())  # the paper's own set (its gains, no compensation)
#: Table 3's cells that are not stable with the paper's gains at M = 1 (docs/results.md: gamma_i0 = 40 is 1.75 x
#: this plate's current gain; the notch's phase lag under the multiplicative fault)
NOT_STABLE_AT_M1 = {("tilt", "mfc_i"), ("actuator_additive", "mfc_i"), ("actuator_multiplicative", "mbc"),
                    ("actuator_multiplicative", "mfc_v"), ("sensor_step", "mfc_i")}


@pytest.fixture(scope="module")
def vertical_runs():
    sc = load("vertical")
    return sc, {law: simulate(sc, law=law, block=PAPER_M, cfg=PAPER) for law in LAWS}


@pytest.mark.parametrize("law", LAWS)
def test_every_law_lifts_the_plate_and_tracks_the_vertical_experiment(vertical_runs, law):
    sc, runs = vertical_runs
    log = runs[law].arrays()
    m = evaluate_log(runs[law], sc)
    assert m.stable, f"{law}: {m}"
    lifted = log["t"] >= 2.0
    assert np.all(log["gaps"][lifted] > 0.8e-3) and np.all(log["gaps"][lifted] < 5.5e-3)  # never at a limit
    assert not np.any(log["saturated"][lifted]), f"{law} saturated a current"
    assert max(m.max_abs_um) < 100.0
    assert np.abs(log["y"][-1] - 2e-3).max() < 20e-6  # back at 2 mm


def test_mfc_v_is_more_accurate_than_the_mbc(vertical_runs):
    """Table 3: the MFC law (14) roughly halves the MBC's RMS error."""
    sc, runs = vertical_runs
    mbc, mfc = evaluate_log(runs["mbc"], sc).rms_um, evaluate_log(runs["mfc_v"], sc).rms_um
    assert all(a < b for a, b in zip(mfc, mbc)), (mfc, mbc)


def test_less_model_information_means_larger_errors(vertical_runs):
    """Sec. 4.3.1: the current law (21), using the least model information, has the largest errors."""
    sc, runs = vertical_runs
    rms = {law: np.mean(evaluate_log(runs[law], sc).rms_um) for law in LAWS}
    assert rms["mfc_i"] == max(rms.values())


def test_same_seed_same_result_other_seed_other_noise():
    sc = load("lift_off")
    a = simulate(sc, law="mfc_v", seed=5).arrays()
    b = simulate(sc, law="mfc_v", seed=5).arrays()
    c = simulate(sc, law="mfc_v", seed=6).arrays()
    assert np.array_equal(a["y"], b["y"]) and np.array_equal(a["currents"], b["currents"])
    assert not np.array_equal(a["y"], c["y"])


def test_actuator_fault_is_rejected_by_the_mfc():
    """Sec. 4.4.1: after the abrupt additive fault the MFC brings the plate back to 2 mm."""
    sc = load("actuator_additive")
    log = simulate(sc, law="mfc_v", block=PAPER_M, cfg=PAPER)
    m = evaluate_log(log, sc)
    assert m.stable and m.recovery_ms is not None and m.recovery_ms < 400


def run_cli(*args, timeout=600):
    out = subprocess.run([sys.executable, "-m", "maglev_bringup.cli", *args], capture_output=True, text=True,
                         timeout=timeout)
    return out


def test_sim_json_output():
    out = run_cli("sim", "--law", "mfc_u", "--experiment", "lift_off", "--json")
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert d["law"] == "mfc_u" and d["experiment"] == "lift_off" and d["stable"] is True
    assert len(d["rms_um"]) == 3 and len(d["max_abs_um"]) == 3


def test_table3_at_the_papers_rate_holds_every_cell_but_the_five_explained():
    """`maglev sim table3 --params maglev_paper.yaml` (M = 1, the paper's set): all 25 cells, each stable except
    NOT_STABLE_AT_M1."""
    out = run_cli("sim", "table3", "--json", "--params", str(configuration.paper_path()), timeout=900)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert set(d["experiments"]) == {"vertical", "tilt", "actuator_additive", "actuator_multiplicative", "sensor_step"}
    for row in d["experiments"].values():
        assert set(row) == set(LAWS) and all(len(v) == 3 for v in row.values())
    not_stable = {(e, law) for e, row in d["stable"].items() for law, ok in row.items() if not ok}
    assert not_stable == NOT_STABLE_AT_M1


def test_clear_errors_for_bad_input(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/maglev/controller: [1, 2\n")
    out = run_cli("sim", "--experiment", "vertical", "--params", str(bad))
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "not valid YAML" in out.stderr
    out = run_cli("sim", "--experiment", "vertical", "--params", str(tmp_path / "missing.yaml"))
    assert out.returncode == 2 and "not found" in out.stderr

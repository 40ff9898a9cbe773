"""The sweep prediction's verdict along the scenario's reference (maglev_bringup.analysis.predict): the growth
integral from the sensor noise, the simulation's own rules on its amplitude, and one real Fig. 8 point whose
2 mm hover is unstable and whose run holds ("grows after the window")."""
import math

import numpy as np
import pytest

from maglev_bringup.analysis import predict
from maglev_bringup.results import metrics
from maglev_bringup.scenarios import load
from maglev_bringup.sweep.spec import Stabilised


def test_the_amplitude_grows_decays_to_the_noise_floor_and_grows_again():
    """+2 1/s for 1 s, -5 1/s for 1 s, +2 1/s for 0.5 s from 1 um: e^2 um, back to 1 um (not below), e um."""
    t = np.arange(0.0, 2.5 + 1e-9, 1e-3)
    sigma = np.where(t <= 1.0, 2.0, np.where(t <= 2.0, -5.0, 2.0))
    a = predict.mode_amplitude(t, sigma, 1e-6)
    assert a[0] == pytest.approx(1e-6)
    assert a[np.searchsorted(t, 1.0)] == pytest.approx(math.e ** 2 * 1e-6, rel=1e-3)
    assert np.min(a) == pytest.approx(1e-6) and a[np.searchsorted(t, 1.9)] == pytest.approx(1e-6)
    assert a[-1] == pytest.approx(math.e * 1e-6, rel=1e-3)
    held = predict.mode_amplitude(t, np.where(t < 1.0, -math.inf, 2.0), 1e-6)
    assert held[np.searchsorted(t, 0.99)] == pytest.approx(1e-6)
    assert held[-1] == pytest.approx(math.e ** 3 * 1e-6, rel=1e-2)


def test_the_simulations_rules_on_a_constant_growth_along_vertical():
    """vertical with the sweeps' lift-off rule (max |e_hat| < 100 um over 2.25-2.5 s): from 1 um at t = 0 a
    constant growth rate s reaches 100 um at 2.5 s when s = ln(100) / 2.5; just below it the run goes on and
    fails the settle test at 3.9 s (1.3 mm, below the 1.5 mm loss); a decaying mode stays at 1 um and passes."""
    sc, rule = load("vertical"), Stabilised(at=2.5, window=0.25, max_error=100e-6)
    t, gap = predict.reference_gap(sc)
    assert t[-1] == pytest.approx(sc.duration) and gap[0] == pytest.approx(5.5e-3)
    assert gap[np.searchsorted(t, 2.2)] == pytest.approx(2e-3) and gap[np.searchsorted(t, 3.1)] == pytest.approx(5e-3)
    edge = math.log(100) / 2.5

    def verdict(s):
        return predict.amplitude_verdict(t, predict.mode_amplitude(t, np.full(t.size, s), 1e-6), sc, rule)

    above, below, decaying = verdict(edge * 1.01), verdict(edge * 0.99), verdict(-3.0)
    assert above["check"] == "not stabilised" and above["at_check_um"] > 100
    assert below["check"] == "not settled" and below["at_check_um"] < 100
    assert below["max_um"] == pytest.approx(1e6 * 1e-6 * math.exp(3.9 * edge * 0.99), rel=1e-2)
    assert below["max_um"] < metrics.LOST_BOUND * 1e6
    assert decaying["stable"] and decaying["check"] == "" and decaying["end_rms_um"] == pytest.approx(1 / math.sqrt(2))


def test_the_start_amplitude_is_the_sensor_noise():
    assert predict.start_amplitude({"plate_sim": {}}) == pytest.approx(1e-6)
    assert predict.start_amplitude({"plate_sim": {"truth.noise_std": 0.0}}) == pytest.approx(0.5e-6)
    assert predict.start_amplitude({"plate_sim": {"truth.noise_std": 0.0, "truth.quant": 0.0}}) == 0.0


def test_classify_keeps_other_verdicts_and_takes_the_late_one():
    T = 1e-3
    unstable = {"verdict": "unstable", "stable": False, "spectral_radius": math.exp(T / 0.4), "T": T}
    late = predict.classify(unstable, {"verdict": predict.LATE})
    assert late["verdict"] == predict.LATE and late["stable"] and late["growth_s"] == pytest.approx(0.4)
    assert predict.classify(unstable, {"verdict": "unstable"})["verdict"] == "unstable"
    assert predict.classify(unstable)["verdict"] == "unstable" and predict.classify(unstable)["profile"] is None
    kept = predict.classify({"verdict": "offset", "stable": False, "spectral_radius": 0.99, "T": T},
                            {"verdict": predict.LATE})
    assert kept["verdict"] == "offset" and not kept["stable"] and kept["growth_s"] == math.inf


def test_a_fig8_point_unstable_at_2mm_grows_after_the_window_and_its_run_holds():
    """MFC-u with the paper's gamma_u = 1.6e-5 at M = 32: its 174 rad/s mode grows by e in 0.36 s at 2 mm and
    decays at 2.5-5 mm, so along vertical it stays below the run's bounds; the sweep's own run is stable."""
    from maglev_bringup.sweep import points as sweep_points
    from maglev_bringup.sweep import spec as specs

    base = sweep_points.load_config(None)
    p = next(p for p in sweep_points.make_points(specs.load("fig8"), base, block=32)
             if p.law == "mfc_u" and p.values["controller.gamma_u"] == pytest.approx(1.6e-5))
    refs = {}
    pred = predict.predict_point(p, base, refs)
    assert pred["verdict"] == "unstable" and pred["freq_rad_s"] == pytest.approx(174, rel=0.05)
    profile = predict.profile_verdict(p, pred, base, refs)
    assert profile["linearisations"] == len(predict.PROFILE_GAPS) and not profile["note"]
    assert profile["sigma_per_s"][0] > 0 and all(s < 0 for s in profile["sigma_per_s"][1:])
    out = predict.classify(pred, profile)
    assert out["verdict"] == predict.LATE and out["stable"]
    assert profile["at_check_um"] < 100 and profile["end_rms_um"] < 10
    assert sweep_points.run_point(p)["stable"] is True


def test_vertical_holds_the_2mm_hover_for_0_91_s():
    """The reference within the 10 um band of 2 mm: around the holds 2.0-2.5 and 3.7-3.9 s."""
    assert predict.hover_time(load("vertical")) == pytest.approx(0.907, abs=0.01)


def test_stability_sweep_compare_json_has_the_issues_keys(tmp_path, capsys):
    """`maglev sweep --spec F --out DIR` then `maglev stability --sweep F --compare DIR --json` in-process, on
    two points of Fig. 7's plane at M = 32: the JSON's points, agree, agreement and disagree, against the
    sweep's own points.csv."""
    import json

    import yaml

    from maglev_bringup import cli
    from maglev_bringup.sweep import spec as specs

    spec = yaml.safe_load(specs.resolve("fig7").read_text())
    spec.update(name="fig7_two", grid={"controller.kp": {"from": 4000, "to": 5000, "step": 1000},
                                       "controller.kd": {"from": 195, "to": 195, "step": 25}})
    path, out = tmp_path / "fig7_two.yaml", tmp_path / "sweep"
    path.write_text(yaml.safe_dump(spec))
    assert cli.main(["sweep", "--spec", str(path), "--out", str(out), "--no-report", "--workers", "1",
                     "--block", "32"]) == 0
    capsys.readouterr()
    assert cli.main(["stability", "--sweep", str(path), "--block", "32", "--compare", str(out), "--json"]) == 0
    r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(r["points"]) == 2 and r["compared"] == 2
    assert {"verdict", "stable", "spectral_radius", "freq_rad_s", "profile"} <= set(r["points"][0])
    assert r["agreement"] == r["agree"] / 2 and len(r["disagree"]) == 2 - r["agree"]
    assert all({"values", "predicted", "simulated", "reason"} <= set(d) for d in r["disagree"])

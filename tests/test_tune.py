"""`maglev tune` (maglev_bringup.analysis.tune): the gain model against the stages' own Jacobian, a tuning on a
cheap configuration that meets its criterion, and the figure of a sweep's prediction."""

import numpy as np
import pytest

from maglev_bringup import config as configuration
from maglev_bringup.analysis import figures, tune
from maglev_bringup.analysis import linearise as lin
from maglev_bringup.analysis import stability
from maglev_bringup.cli import main


def _paper(law, block=32):
    base = configuration.load(configuration.paper_path())
    return lin.analysis_config(base, law=law, block=block), base


def test_the_ranking_takes_the_criterion_in_its_order():
    """A candidate that passes more gain checks ranks above a better damped one (a fault on a magnet is a gain
    on its input); among equal gain checks the damping up to DAMPING (to 0.01), then the delay margin, decide;
    any stable candidate ranks above an unstable one, and one that meets the criterion above all."""
    def cand(gain_ok, damping, delay=1e-3, rho=0.99):
        return {"stable": rho < 1.0, "spectral_radius": rho, "gain_ok": gain_ok, "damping": damping,
                "delay_s": delay, "kp": 5000.0}
    key, speed = tune.Criterion().key, tune.Criterion(objective="speed").key
    margins, damped = cand(4, 0.17), cand(0, 0.31)  # every upper bound >= 2, the lower ones not; no bound
    assert key(margins) > key(damped)
    assert key(cand(4, 0.25)) > key(cand(4, 0.2))
    assert key(cand(4, 0.4, delay=2e-3)) > key(cand(4, 0.35, delay=1e-3))
    assert key(cand(0, 0.0)) > key(cand(8, 0.5, rho=1.001))
    assert key(cand(8, 0.3, delay=1e-4)) > key(cand(8, 0.29, delay=5e-3))
    assert key(cand(8, 0.2501, delay=3e-3)) > key(cand(8, 0.2504, delay=2e-3))  # the same damping
    fast, slow = cand(8, 0.3, delay=1e-3) | {"kp": 2000.0}, cand(8, 0.3, delay=3e-3) | {"kp": 1000.0}
    assert key(slow) > key(fast) and speed(fast) > speed(slow)
    assert speed(fast | {"gain_ok": 4}) < speed(slow)  # the bounds first


def test_the_law_rows_are_affine_in_the_gains_as_the_model_says():
    """A(k_p, k_d, b) = R + (S + (k_p - k_p0) P + (k_d - k_d0) Q) / b from four Jacobians of the stages' step
    equals the stages' Jacobian at a fifth set of gains (law (14) at M = 32) to round-off."""
    cfg, base = _paper("mfc_v")
    op, kept, _ = stability.equilibrium(stability.operating_point(cfg, base=base))
    model = tune.GainModel(op, kept, "gamma_v", "mfc_v")
    assert model.error < 1e-8
    J = model.jacobian(kp_mfc_v=3000.0, kd_mfc_v=150.0, gamma_v=1.7)
    diff = J - model.A(3000.0, 150.0, 1.7)
    assert np.sqrt(diff.multiply(diff).sum()) < 1e-8 * np.sqrt(J.multiply(J).sum())


def test_tune_on_a_cheap_configuration_returns_gains_that_meet_its_criterion(monkeypatch):
    """The MBC at M = 32 (its observer: a few dozen states), a small grid, gain margins >= 1.5: the choice,
    analysed again from scratch at its own fixed point, is stable with every magnet's gain interval around
    [1/1.5, 1.5] and its least damped loop mode damped by >= 0.3; and its margins beat the paper's gains'."""
    monkeypatch.setattr(tune, "GRID", {"kp": (0.25, 0.5), "kd": (0.35, 0.5), "gain": (1.0,)})
    monkeypatch.setattr(tune, "WC_FACTORS", (1.0,))
    monkeypatch.setattr(tune, "ROUNDS", 1)
    cfg, base = _paper("mbc")
    r = tune.tune(cfg, "mbc", base=base, criterion=tune.Criterion(gain_margin=1.5))
    assert r["meets"], r["search"]
    m = r["margins"]
    assert m["stable"] and m["spectral_radius"] < 1
    for low, high in m["gain_margin"]:
        assert low <= 1 / 1.5 and high >= 1.5
    assert m["least_damping"] >= tune.DAMPING
    assert r["search"]["model_error_max"] < 1e-6
    assert set(r) >= {"gains", "margins", "paper_margins"}
    assert r["gains"]["gain_name"] is None and r["gains"]["wc_name"] == "observer_lowpass_wc"
    assert r["paper_gains"]["kp"] == 5000.0 and r["paper_gains"]["kd"] == 195.0
    assert m["siso_delay_margin_s"] > r["paper_margins"]["siso_delay_margin_s"]
    assert "criterion" in r and "1.5" in r["criterion"]


def test_the_speed_objective_takes_the_fastest_loop_within_the_bounds(monkeypatch):
    """On the cheap configuration, --objective speed chooses a k_p at least the default's, within the same
    bounds, and says so in its criterion."""
    monkeypatch.setattr(tune, "GRID", {"kp": (0.25, 0.5), "kd": (0.35, 0.5), "gain": (1.0,)})
    monkeypatch.setattr(tune, "WC_FACTORS", (1.0,))
    monkeypatch.setattr(tune, "ROUNDS", 1)
    cfg, base = _paper("mbc")
    delay = tune.tune(cfg, "mbc", base=base, criterion=tune.Criterion(gain_margin=1.5))
    speed = tune.tune(cfg, "mbc", base=base, criterion=tune.Criterion(gain_margin=1.5, objective="speed"))
    assert speed["meets"] and speed["gains"]["kp"] >= delay["gains"]["kp"]
    assert speed["gains"]["kp"] > delay["gains"]["kp"] or speed["gains"] == delay["gains"]
    assert "the largest k_p" in speed["criterion"]
    for low, high in speed["margins"]["gain_margin"]:
        assert low <= 1 / 1.5 and high >= 1.5


def test_an_unknown_law_is_one_line(capsys):
    assert main(["tune", "--law", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown law 'nope'" in err[0]


@pytest.mark.parametrize("args, what", [(["--gain-margin", "1"], "gain margin 1: it must be in (1, 100)"),
                                        (["--gain-margin", "nan"], "gain margin nan: it must be in (1, 100)"),
                                        (["--damping", "1.2"], "damping 1.2: it must be in [0, 1)"),
                                        (["--damping", "-0.1"], "damping -0.1: it must be in [0, 1)")])
def test_a_bad_criterion_bound_is_one_line(capsys, args, what):
    assert main(["tune", "--law", "mbc", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and what in err[0]


def test_an_unknown_objective_is_argparse_s_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["tune", "--law", "mbc", "--objective", "fast"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "invalid choice: 'fast'" in err[-1]


def test_the_stated_criterion_names_its_bounds():
    default = tune.Criterion().text()
    assert "gain margin >= 2 both ways (gain x0.5 and x2" in default and "damping >= 0.3;" in default
    text = tune.Criterion(1.8, 0.15).text()
    assert "gain margin >= 1.8 both ways (gain x0.556 and x1.8" in text and "damping >= 0.15;" in text
    assert "then the largest k_p" in tune.Criterion(objective="speed").text() and "k_p" not in default
    with pytest.raises(tune.AnalysisError, match="objective 'fast': one of delay, speed"):
        tune.Criterion(objective="fast")


def _point(values, stable, freq, damping, h):
    return {"values": values, "config_hash": h, "stable": stable, "spectral_radius": 1.0 - damping * 0.01,
            "freq_rad_s": freq, "damping": damping, "reason": ""}


def test_the_figure_of_a_two_parameter_sweep_and_of_a_gain_sweep_is_drawn(tmp_path):
    pts = [_point({"estimator.alpha": a, "estimator.wc": w, "estimator.beta": a}, a * 100 < w, 943.0 if a < 4 else
                  200.0, 0.01 if a * 100 < w else -0.01, f"{a}-{w}") for a in (2.0, 4.0, 6.0) for w in (540.0, 840.0)]
    result = {"sweep": "fig6", "block": 32, "points": pts, "predicted_stable": sum(p["stable"] for p in pts),
              "agree": 5, "compared": 6, "agreement": 5 / 6,
              "disagree": [{"values": pts[0]["values"], "predicted": "stable", "simulated": "unstable"}]}
    path = figures.draw(result, tmp_path / "fig6.png")
    assert path.is_file() and path.stat().st_size > 10_000
    assert [figures._letter({"stable": s, "verdict": v}) for s, v in (
        (True, "stable"), (False, "unstable"), (False, "offset"), (True, "grows after the window"))] == list("SUOL")
    gains = [_point({"controller.gamma_v": g, "controller.gamma_F": 1.0, "controller.law": law}, g > 0.5, 250.0,
                    0.02 if g > 0.5 else -0.02, f"{law}{g}") for law in ("mfc_v", "mfc_F") for g in (0.4, 0.6, 1.0)]
    result = {"sweep": "fig8", "block": 1, "points": gains, "predicted_stable": 4}
    assert figures.draw(result, tmp_path / "fig8.png").stat().st_size > 10_000
    with pytest.raises(ValueError):
        figures.draw({**result, "points": [_point({"a": 1, "b": 2, "c": 3}, True, 1, 1, "x"),
                                           _point({"a": 2, "b": 3, "c": 4}, True, 1, 1, "y")]}, tmp_path / "x.png")

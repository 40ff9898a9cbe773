"""A law's own k_p and k_d (controller.kp_<law>, kd_<law>; laws.own_gains): 0 is the shared kp, kd of (25), bit for
bit; a value is that law's alone, in the stage, the compiled loop, the node's parameters, `--set` and `maglev tune`."""
from dataclasses import replace

import numpy as np
import pytest

from maglev_bringup import config as configuration
from maglev_bringup.analysis import tune
from maglev_bringup.cli.overrides import apply_sets, shadowed
from maglev_bringup.errors import ConfigError
from maglev_bringup.offline.simulation import simulate
from maglev_bringup.scenarios import load
from maglev_control.laws import LAWS, ControllerStage, Gains, error_gain_names
from maglev_control.laws import error_gains, law_gains, shadow_notes
from maglev_control.laws import shadowed as shadowed_in_core
from maglev_control.layout import EST_SIZE, G_S, MBC_Y, MFC_Y, MFC_YD, MFC_YDD
from maglev_control.nodes import controller_node


def _estimates():
    est = np.zeros(EST_SIZE)
    est[MFC_Y:MFC_Y + 3] = est[MBC_Y:MBC_Y + 3] = 2.01e-3  # 10 um below the reference
    est[MFC_YD:MFC_YD + 3] = 1e-3
    est[MFC_YDD:MFC_YDD + 3] = 9.81
    est[G_S:G_S + 12] = 0.5
    return est


def _values(gains, law):
    return ControllerStage(gains, law=law).step_vector(1.0, np.full(3, 2e-3), _estimates(), 0.004, True).values


@pytest.mark.parametrize("law", LAWS)
def test_a_laws_own_gains_are_its_alone_and_zero_is_the_shared_one(law):
    own = dict(zip(("kp", "kd"), (n for n, _ in error_gain_names(law))))
    assert own == {"kp": f"kp_{law}", "kd": f"kd_{law}"}
    shared = _values(Gains(kp=4000.0, kd=100.0), law)
    np.testing.assert_array_equal(_values(Gains(**{own["kp"]: 4000.0, own["kd"]: 100.0}), law), shared)
    np.testing.assert_array_equal(_values(Gains(kp=4000.0, kd=100.0, **{own["kp"]: 0.0, own["kd"]: 0.0}), law),
                                  shared)
    assert Gains(**{own["kd"]: 100.0}).error_gains(law) == (5000.0, 100.0)
    for other in set(LAWS) - {law}:  # nobody else's
        np.testing.assert_array_equal(_values(Gains(**{own["kp"]: 4000.0, own["kd"]: 100.0}), other),
                                      _values(Gains(), other))


@pytest.mark.parametrize("bad, why", [({"kd_mfc_u": -1.0}, "kd_mfc_u must be a positive finite number or 0"),
                                      ({"kp_mbc": float("nan")}, "kp_mbc"), ({"kd": 0.0}, r"kd must .*, got 0.0")])
def test_a_bad_own_gain_is_refused_with_the_reason(bad, why):
    with pytest.raises(ValueError, match=why):
        Gains(**bad)


def test_the_controller_node_declares_each_laws_own_gains_with_zero_allowed():
    params = {p.name: p for p in controller_node.PARAMS}
    for law in LAWS:
        for name, shared in error_gain_names(law):
            p = params[name]
            assert p.default == 0.0 and p.check(0.0) is None and p.check(-1.0) is not None
            assert p.range[1] == params[shared].range[1] and f"the shared {shared}" in p.description


def test_the_compiled_loop_runs_a_laws_own_gain_as_the_shared_one_set_alike():
    """mfc_u with kd_mfc_u = 120 is the run with kd = 120, bit for bit, at the graph's M."""
    short = replace(load("vertical"), duration=0.6)
    cfg = configuration.load()
    a = {n: dict(v) for n, v in cfg.items()}
    a["controller"].update(kd=120.0, kd_mfc_u=0.0)
    b = {n: dict(v) for n, v in cfg.items()}
    b["controller"].update(kd=195.0, kd_mfc_u=120.0)
    ea = simulate(short, law="mfc_u", cfg=a, block=32).arrays()["e_hat"]
    eb = simulate(short, law="mfc_u", cfg=b, block=32).arrays()["e_hat"]
    np.testing.assert_array_equal(ea, eb)


def test_a_shared_gain_set_where_a_law_has_its_own_says_which_laws_it_does_not_reach(capsys):
    cfg = configuration.load()
    cfg["controller"].update({own: 0.0 for law in LAWS for own, _ in error_gain_names(law)}, kd_mfc_u=97.5)
    out = apply_sets(["controller.kd=150"], cfg)
    assert out["controller"]["kd"] == 150.0
    err = capsys.readouterr().err
    assert "does not reach" in err and "kd_mfc_u=97.5" in err and "kd_mfc_F" not in err
    assert shadowed({"controller.kd": "150", "controller.kd_mfc_u": "0"}, out) == []
    with pytest.raises(ConfigError, match="kd_mfc_u"):
        apply_sets(["controller.kd_mfc_u=-5"], cfg)


def test_tune_varies_the_laws_own_gains_from_the_values_it_runs_with():
    cfg = configuration.load()
    cfg["controller"].update(kp=5000.0, kd=195.0, kp_mfc_u=0.0, kd_mfc_u=97.5)
    assert tune.tuned("mfc_u")["kd"] == ("controller", "kd_mfc_u")
    values = tune.values_of(cfg, "mfc_u")
    assert (values["kp"], values["kd"]) == (5000.0, 97.5)
    out = tune.with_values(cfg, "mfc_u", {"kp": 3000.0, "kd": 80.0})
    assert (out["controller"]["kp_mfc_u"], out["controller"]["kd_mfc_u"]) == (3000.0, 80.0)
    assert (out["controller"]["kp"], out["controller"]["kd"]) == (5000.0, 195.0)  # the other laws' unchanged


def test_shadowed_names_the_laws_own_gains_a_shared_change_does_not_reach():
    values = {"kd": 150.0, "kd_mfc_u": 97.5, "kd_mfc_F": 0.0, "kp_mfc_v": 9000.0}
    assert shadowed_in_core(values, ["kd"]) == {"kd": ["kd_mfc_u"]}
    assert shadowed_in_core(values, ["kd", "kd_mfc_u"]) == {}
    assert shadowed_in_core(values, ["kp", "gamma_v"]) == {"kp": ["kp_mfc_v"]}
    assert shadowed_in_core({"kd": 1.0}, ["kd"]) == {}  # own gains absent: 0


def test_the_rule_on_gains_by_name_is_the_kernels():
    """laws.error_gains on a mapping (a parameters file without the own keys, too) gives what the kernel runs."""
    assert error_gains({"kp": 5000.0, "kd": 195.0}, "mfc_u") == (5000.0, 195.0)
    g = Gains(kd_mfc_u=97.5, kp_mfc_v=9000.0)
    for code, law in enumerate(LAWS):
        assert error_gains(vars(g), law) == g.error_gains(law) == law_gains(code, g.vector())[1:]
    assert shadow_notes({"kd": 150.0, "kd_mfc_u": 97.5}, ["kd"]) == [
        "kd does not reach the laws with their own kd (kd_mfc_u=97.5)"]

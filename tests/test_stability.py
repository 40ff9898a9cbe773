"""The linearised closed loop (maglev_bringup.analysis): known answers of the LTI tools, the linearisation
against the simulator's own small-signal response, and predicted verdicts against simulated ones."""
import math

import numpy as np
import pytest
import scipy.linalg

from maglev_bringup.analysis import linearise as lin
from maglev_bringup.analysis import lti, stability
from maglev_bringup.cli.overrides import apply_sets
from maglev_bringup.errors import ConfigError
from maglev_bringup import config as configuration
from maglev_common.state import field_slices


def _double_integrator_pd(T, kp=5000.0, kd=195.0):
    """x = (p, v, u): p'' = u held over T (exact ZOH), u_{k+1} = -(kp p_k + kd v_k): the loop's one-step transport."""
    return np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [-kp, -kd, 0.0]])


def test_a_double_integrator_under_pd_has_the_analytic_delay_margin():
    """L(s) = (kp + kd s) / s^2: crossover w^4 = kp^2 + kd^2 w^2, phase margin atan(kd w / kp), delay margin
    PM / w (7.33 ms for the paper's gains). Sampled at 32 kHz, the loop carries one step of transport and the
    hold half a step: the delay margin in steps by augmentation is the analytic one less those 1.5 steps."""
    kp, kd, T = 5000.0, 195.0, 1 / 32000
    w = math.sqrt((kd ** 2 + math.sqrt(kd ** 4 + 4 * kp ** 2)) / 2)
    pm = math.atan2(kd * w, kp)
    analytic = pm / w
    assert analytic == pytest.approx(7.33e-3, abs=0.01e-3)
    A = _double_integrator_pd(T, kp, kd)
    d = lti.delay_margin_steps(A, [2], d_max=400)
    assert abs((d + 1.5) * T - analytic) <= 1.5 * T
    omega = np.logspace(0, math.log10(0.98 * math.pi / T), 2000)
    G = lti.loop_responses(A, [2], omega, T)[0]
    m = lti.margins(G, omega, T)
    assert m["crossover_rad_s"] == pytest.approx(w, rel=2e-3)
    assert m["delay_margin_s"] == pytest.approx(analytic - 1.5 * T, rel=2e-2)


@pytest.mark.parametrize("M", [1, 32])
def test_a_loop_with_a_block_hold_has_the_jury_gain_margin(M):
    """x' = a x + b u, u held over a block of M samples (phi = e^{a T_b}, gamma = b (phi - 1) / a), u_{k+1} =
    -k x_k: z^2 - phi z + g gamma k = 0 with a gain g on u is stable for (phi - 1) / (gamma k) < g < 1 / (gamma k)
    (Jury); lti.gain_margin and the crossings of the broken loop's response give that interval."""
    a, b, k, fs = 30.0, 2.0, None, 32000.0
    Tb = M / fs
    phi = math.exp(a * Tb)
    gamma = b * (phi - 1) / a
    k = 1.6 * (phi - 1) / gamma  # between the two bounds
    A = np.array([[phi, gamma], [-k, 0.0]])
    low, high = lti.gain_margin(A, 1, iterations=40)
    assert low == pytest.approx((phi - 1) / (gamma * k), rel=1e-6)
    assert high == pytest.approx(1 / (gamma * k), rel=1e-6)
    assert max(abs(scipy.linalg.eigvals(A))) < 1
    omega = np.concatenate([[0.0], np.logspace(0, math.log10(0.999 * math.pi / Tb), 400), [math.pi / Tb]])
    G = lti.loop_responses(A, [1], omega, Tb)[0]
    lo2, hi2 = stability._gain_interval(A, 1, omega, G)
    assert lo2 == pytest.approx(low, rel=1e-3) and hi2 == pytest.approx(high, rel=1e-3)


def test_poles_as_s_and_the_delayed_loop():
    T = 1e-3
    s = np.array([-3.0 + 40j, -50.0])
    f, d = lti.continuous(np.exp(s * T), T)
    np.testing.assert_allclose(f, [40.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(d, [3 / abs(s[0]), 1.0], rtol=1e-9)
    A = _double_integrator_pd(T / 32)
    D = lti.delayed(A, [2], 3).toarray()
    assert D.shape == (6, 6)
    # the plant reads the third copy; the copies shift
    assert D[0, 5] == A[0, 2] and D[0, 2] == 0 and D[3, 2] == 1 and D[4, 3] == 1 and D[5, 4] == 1


@pytest.fixture(scope="module")
def hover32():
    cfg = lin.analysis_config(law="mfc_v", block=32)
    return stability.equilibrium(stability.operating_point(cfg))


def test_the_linearised_loop_answers_a_small_perturbation_as_the_simulator_does(hover32):
    """The small-signal response of the stages (half the difference of two nonlinear runs from x* + delta and
    x* - delta, so that the even orders cancel; delta 1e-6 of the scale of the plate's gaps, rates and coil
    currents) against A^k delta over ten steps, on the entries that reach the loop: within 1e-6 of the
    response's size (measured 1e-7: the round-off of the Jacobian's differences of step 1e-5 and of the
    response itself; the cubic term is 2e-6 only at delta = 1e-4)."""
    op, kept, A = hover32
    F = lin.step_map(op)
    D = lin.scales(op.record)
    x0 = op.x
    plate = field_slices(op.record)["plate.x"]
    delta = np.zeros_like(x0)
    delta[plate] = 1e-6 * D[plate] * np.random.default_rng(3).standard_normal(12)
    a, b, lin_x = x0 + delta, x0 - delta, delta[kept]
    for _ in range(10):
        a, b = F(a), F(b)
        lin_x = A @ lin_x
        sim = 0.5 * (a - b)[kept]
        err = np.max(np.abs(sim - lin_x) / D[kept])
        assert err <= 1e-6 * np.max(np.abs(sim) / D[kept])


def test_the_hover_is_a_fixed_point_and_the_paper_loop_at_m32_is_stable_with_its_bending_mode(hover32):
    op, kept, A = hover32
    assert lin.fixed_point_residual(op.loop, op.record, kept) < 1e-6
    z = lti.dominant(A, 8)
    assert max(abs(z)) < 1
    f, d = lti.continuous(z, op.T)
    assert np.any(np.abs(f - 942.0) < 10), "the plate's bending mode (942 rad/s) is among the dominant poles"


def test_the_analysis_reports_the_json_keys_and_a_gain_fault_beyond_the_margin_is_unstable():
    cfg = lin.analysis_config(law="mfc_v", block=32)
    r = stability.analyse(cfg)
    for key in ("stable", "spectral_radius", "poles", "gain_margin", "delay_margin_s", "seconds"):
        assert key in r
    assert r["stable"] and len(r["gain_margin"]) == 4
    assert all({"freq_rad_s", "damping", "part"} <= set(p) for p in r["poles"])
    lo, hi = r["gain_margin"][0]
    assert lo < 1 < hi
    over = stability.make_fault("current_multiplicative", 1, 1.05 * hi - 1, as_gain=True)
    assert not stability.analyse(cfg, over, margins=False)["stable"]
    under = stability.make_fault("current_multiplicative", 1, 0.95 * hi - 1, as_gain=True)
    assert stability.analyse(cfg, under, margins=False)["stable"]


def test_set_overrides_are_parsed_and_bad_ones_named():
    cfg = configuration.load()
    out = apply_sets(["controller.kp=4000", "estimator.alpha=3"], cfg)
    assert out["controller"]["kp"] == 4000.0 and out["estimator"]["alpha"] == 3  # (the stages take ints as floats)
    assert cfg["controller"]["kp"] == 5000.0
    with pytest.raises(ConfigError, match="NODE.PARAM=VALUE"):
        apply_sets(["kp4000"], cfg)
    with pytest.raises(ConfigError, match="no node 'plate'"):
        apply_sets(["plate.kp=1"], cfg)
    with pytest.raises(ConfigError, match="no parameter 'kq'"):
        apply_sets(["controller.kq=1"], cfg)
    with pytest.raises(stability.AnalysisError, match="cannot be linearised"):
        stability.make_fault("sensor_nan")


def test_a_few_fig6_points_predicted_as_simulated():
    """Fig. 6 at M = 32: (alpha, omega_c) = (4, 840) stable, (3, 540) unstable and (2, 940) stable but held
    40 um off the set-point (above the metrics' 10 um settle band), by the linearised loop and by the sweep's
    own simulated run; the unstable one oscillates at the predicted frequency (within 10 %)."""
    from maglev_bringup.analysis import predict
    from maglev_bringup.sweep import points as sweep_points
    from maglev_bringup.sweep import spec as specs

    base = sweep_points.load_config(None)
    pts = {(p.values["estimator.alpha"], p.values["estimator.wc"]): p
           for p in sweep_points.make_points(specs.load("fig6"), base, block=32)}
    refs = {}
    for key, expected, verdict in (((4.0, 840.0), True, "stable"), ((3.0, 540.0), False, "unstable"),
                                   ((2.0, 940.0), False, "offset")):
        p = pts[key]
        pred = predict.predict_point(p, base, refs)
        assert pred["verdict"] == verdict and pred["stable"] is expected, key
        assert sweep_points.run_point(p)["stable"] is expected, key
        if verdict == "offset":
            assert pred["linear_stable"] and pred["offset_um"] == pytest.approx(40.1, abs=1.0)
        if verdict == "unstable":
            f = predict.simulated_frequency(p, pred["freq_rad_s"])
            assert f["simulated_rad_s"] == pytest.approx(pred["freq_rad_s"], rel=predict.FREQ_TOLERANCE)


def test_a_loop_unstable_at_2mm_decays_at_the_5mm_hover():
    """Fig. 6's (4, 740) at M = 32: its loop mode near 242 rad/s grows at the 2 mm hover and decays at 5 mm
    (the reason the vertical run, which moves to 5 mm at 2.5 s, does not show it)."""
    from maglev_bringup.sweep import points as sweep_points
    from maglev_bringup.sweep import spec as specs

    base = sweep_points.load_config(None)
    p = next(p for p in sweep_points.make_points(specs.load("fig6"), base, block=32)
             if (p.values["estimator.alpha"], p.values["estimator.wc"]) == (4.0, 740.0))
    cfg = lin.analysis_config(p.cfg, law=p.law)
    at2 = stability.analyse(cfg, margins=False, base=base)
    at5 = stability.analyse(cfg, margins=False, base=base, gap=5e-3)
    assert at5["gap_m"] == 5e-3 and at2["gap_m"] == lin.HOVER
    assert not at2["stable"] and at5["stable"]
    assert at2["poles"][0]["freq_rad_s"] == pytest.approx(242, rel=0.05)

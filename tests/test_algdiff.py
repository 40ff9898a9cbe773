"""Tests for maglev_control.algdiff and the ``maglev design`` CLI (Appendix A, B, Table 1)."""
from __future__ import annotations

import contextlib
import io
import json
import math
import subprocess
import sys
import warnings

import numpy as np
import pytest
from scipy import integrate, signal, special

from maglev_control import algdiff
from maglev_control.algdiff import AlgebraicDifferentiator, DiscreteDifferentiator, design
from maglev_control import design_cli

FS = 32000.0
TS = 1.0 / FS

#: (alpha, beta, N, theta) -- theta None means the default.
PARAMS = [
    (2.0, 2.0, 0, None),
    (4.0, 4.0, 0, None),
    (2.5, 1.5, 0, None),
    (3.0, 3.0, 1, None),
    (4.0, 2.0, 2, None),
    (1.5, 3.0, 1, 0.3),   # theta not a root of P_2: exactness degree n + N
    (0.6, 0.8, 0, None),  # n = 1 allowed with an integrable end singularity
]


def _integral(f, T):
    """int_0^T f, accurate relative to int_0^T |f| (quad, integrable end singularities)."""
    with warnings.catch_warnings():  # accuracy is checked by the assertions themselves
        warnings.simplefilter("ignore", integrate.IntegrationWarning)
        size, _ = integrate.quad(lambda t: abs(f(t)), 0.0, T, limit=400)
        val, _ = integrate.quad(f, 0.0, T, limit=400, epsabs=1e-13 * size, epsrel=1e-12)
    return val


def _orders(d, top=2):
    return [n for n in range(top + 1) if d.allows(n)]


# -- continuous kernel ------------------------------------------------------------
@pytest.mark.parametrize("alpha,beta,N,theta", PARAMS)
def test_unit_integral_and_moment_conditions(alpha, beta, N, theta):
    """int g^(n)(tau) (-tau)^m / m! dtau = delta_{mn} for m <= n (Appendix A, A.1)."""
    T = 0.01
    d = AlgebraicDifferentiator(alpha, beta, N, T, theta)
    assert _integral(lambda t: d.kernel(t, 0), T) == pytest.approx(1.0, abs=1e-9)
    for n in _orders(d, 3 if min(alpha, beta) > 2 else 2):
        scale = _integral(lambda t: abs(d.kernel(t, n)), T) * T ** n
        for m in range(n + 1):
            mom = _integral(lambda t: d.kernel(t, n) * (-t) ** m / math.factorial(m), T)
            expected = 1.0 if m == n else 0.0
            assert mom == pytest.approx(expected, abs=1e-8 * scale / T ** m), (n, m)


@pytest.mark.parametrize("alpha,beta,N,theta", PARAMS)
def test_exactness_and_delay(alpha, beta, N, theta):
    """For polynomials of degree <= gamma: xhat^(n)(t) = x^(n)(t - delta_t)."""
    T, t0 = 0.02, 0.137
    d = AlgebraicDifferentiator(alpha, beta, N, T, theta)
    for n in _orders(d):
        gamma = d.exactness_degree(n)
        coef = np.random.default_rng(gamma + n).normal(size=gamma + 1)
        x = np.polynomial.Polynomial(coef)
        est = _integral(lambda tau: d.kernel(tau, n) * x(t0 - tau), T)
        ref = x.deriv(n)(t0 - d.delay) if n else x(t0 - d.delay)
        size = _integral(lambda tau: abs(d.kernel(tau, n) * x(t0 - tau)), T)
        assert est == pytest.approx(ref, abs=1e-8 * size), n
    # ... and one degree more is not exact (the test can fail).
    n = 0
    x = np.polynomial.Polynomial([0.0] * (d.exactness_degree(0) + 1) + [1.0])
    est = _integral(lambda tau: d.kernel(tau, n) * x(t0 - tau), T)
    assert abs(est - x(t0 - d.delay)) > 1e-9 * T ** x.degree()


def test_delay_formulas_and_default_theta():
    T = 0.01
    assert AlgebraicDifferentiator(2, 2, 0, T).delay == pytest.approx(T / 2)
    assert AlgebraicDifferentiator(3, 1, 0, T).delay == pytest.approx(4 / 6 * T)
    d = AlgebraicDifferentiator(2, 3, 2, T)
    roots = special.roots_jacobi(3, 2, 3)[0]
    assert d.theta == pytest.approx(roots.max())
    assert d.delay == pytest.approx((1 - roots.max()) * T / 2)
    assert AlgebraicDifferentiator(2, 3, 2, T, theta=1.0).delay == 0.0  # delay-free choice
    assert AlgebraicDifferentiator(2, 2, 0, T).theta == 0.0


def test_closed_forms_B9_B10():
    """alpha = beta = 2, N = 0: (B.8), (B.9) and (B.10)."""
    T = 0.004
    d = AlgebraicDifferentiator(2, 2, 0, T)
    tau = np.linspace(-0.1 * T, 1.1 * T, 241)
    inside = (tau >= 0) & (tau <= T)
    g_b9 = np.where(inside, 0.5 * math.factorial(5) / (2 * T ** 5) * tau ** 2 * (T - tau) ** 2, 0)
    g_b10 = np.where(inside, math.factorial(5) / (2 * T ** 5) * (6 * tau ** 2 - 6 * T * tau + T ** 2), 0)
    np.testing.assert_allclose(d.kernel(tau, 0), g_b9, rtol=1e-12, atol=1e-12 * g_b9.max())
    np.testing.assert_allclose(d.kernel(tau, 2), g_b10, rtol=1e-12, atol=1e-12 * abs(g_b10).max())
    # (B.8) for alpha != beta
    a, b = 3.0, 1.5
    d = AlgebraicDifferentiator(a, b, 0, T)
    tau = np.linspace(0, T, 101)
    b8 = (math.gamma(a + b + 2) / (math.gamma(a + 1) * math.gamma(b + 1) * T ** (a + b + 1))
          * tau ** a * (T - tau) ** b)
    np.testing.assert_allclose(d.kernel(tau), b8, rtol=1e-12, atol=1e-14 * b8.max())


@pytest.mark.parametrize("alpha,beta,N,theta", PARAMS + [(4.0, 4.0, 0, None)])
def test_kernel_derivatives_against_finite_differences(alpha, beta, N, theta):
    T = 1.0
    d = AlgebraicDifferentiator(alpha, beta, N, T, theta)
    tau = np.linspace(0.05, 0.95, 37)
    h = 1e-5
    for n in [n for n in range(1, 4) if d.allows(n)]:
        fd = (d.kernel(tau + h, n - 1) - d.kernel(tau - h, n - 1)) / (2 * h)
        np.testing.assert_allclose(d.kernel(tau, n), fd, rtol=1e-6,
                                   atol=1e-7 * np.abs(fd).max(), err_msg=f"n={n}")


def test_kernel_support_and_errors():
    d = AlgebraicDifferentiator(2, 2, 0, 0.01)
    assert np.all(d.kernel(np.array([-1e-3, 0.011, 1.0]), 1) == 0)
    assert d.kernel(np.zeros((2, 3))).shape == (2, 3)
    with pytest.raises(ValueError, match="min\\(alpha, beta\\) > n - 1"):
        d.kernel(0.001, 3)
    with pytest.raises(ValueError, match="non-negative integer"):
        d.kernel(0.001, 1.5)
    for bad in [dict(alpha=-1.0, beta=1), dict(alpha=1, beta=1, N=-1), dict(alpha=1, beta=1, N=1.5),
                dict(alpha=1, beta=1, T=0.0), dict(alpha=1, beta=1, N=1, theta=1.5),
                dict(alpha=float("nan"), beta=1)]:
        with pytest.raises(ValueError):
            AlgebraicDifferentiator(**bad)


# -- window length and cutoff --------------------------------------------------------
@pytest.mark.parametrize("alpha", [1.0, 2.0, 3.5, 4.0, 8.0])
def test_cutoff_formula_N0_symmetric(alpha):
    """Issue: T = (Gamma(2a+2)/Gamma(a+1))^(1/(a+1)) / wc for N = 0, alpha = beta."""
    wc = 840.0
    d = AlgebraicDifferentiator.from_cutoff(alpha, alpha, 0, wc)
    ref = math.exp((special.gammaln(2 * alpha + 2) - special.gammaln(alpha + 1)) / (alpha + 1)) / wc
    assert d.T == pytest.approx(ref, rel=1e-13)
    assert d.cutoff_frequency == pytest.approx(wc, rel=1e-13)


def test_flooring_to_samples():
    d0 = AlgebraicDifferentiator.from_cutoff(4, 4, 0, 840.0)
    d = AlgebraicDifferentiator.from_cutoff(4, 4, 0, 840.0, ts=TS)
    n_s = math.floor(d0.T / TS)
    assert n_s == 261 and d.T == pytest.approx(n_s * TS, rel=1e-15)
    assert d.cutoff_frequency > 840.0  # shorter window, higher actual cutoff
    assert d.cutoff_frequency == pytest.approx(d0.T / d.T * 840.0, rel=1e-12)
    w = AlgebraicDifferentiator.from_window(2, 2, 0, 0.0050001, ts=TS)
    assert round(w.T / TS) == 160
    assert AlgebraicDifferentiator.from_window(2, 2, 0, 160 * TS, ts=TS).T == pytest.approx(160 * TS)
    with pytest.raises(ValueError, match="shorter than one sampling period"):
        AlgebraicDifferentiator.from_cutoff(2, 2, 0, 1e7, ts=TS)
    with pytest.raises(ValueError, match="whole number of samples"):
        DiscreteDifferentiator(AlgebraicDifferentiator(2, 2, 0, 100.5 * TS), TS)


# -- discretisation -------------------------------------------------------------------
@pytest.mark.parametrize("method", ["midpoint", "trapezoidal", "simpson"])
@pytest.mark.parametrize("alpha,beta,N,theta", [(4.0, 4.0, 0, None), (3.0, 2.0, 1, None),
                                                (2.0, 2.0, 0, None)])
def test_weight_normalisation(method, alpha, beta, N, theta):
    d = AlgebraicDifferentiator.from_cutoff(alpha, beta, N, 900.0, ts=TS, theta=theta)
    D = DiscreteDifferentiator(d, TS, method)
    assert D.L == (D.n_samples if method == "midpoint" else D.n_samples + 1)
    j = np.arange(D.L)
    for n in _orders(d):
        w = D.weights(n)
        assert w.shape == (D.L,)
        assert np.sum(w * (-j * TS) ** n) / math.factorial(n) == pytest.approx(1.0, rel=1e-12)
        np.testing.assert_allclose(w * D.normalisation(n), D.raw_weights(n), rtol=1e-13)
        # Phi_n approximates the continuous moment int g^(n) (-tau)^n/n! = 1
        assert D.normalisation(n) == pytest.approx(1.0, rel=0.05 if method == "simpson" else 0.01)
        # newest sample first: tau_j = (j + shift) ts
        inner = d.kernel(D.nodes[1:-1], n) * (
            1.0 if method != "simpson" else algdiff._simpson_factors(D.n_samples)[1:-1])
        np.testing.assert_allclose(D.raw_weights(n)[1:-1] / TS, inner, rtol=1e-12,
                                   atol=1e-12 * np.abs(inner).max())


def test_discrete_delays():
    d = AlgebraicDifferentiator.from_cutoff(3, 3, 0, 840.0, ts=TS)
    assert DiscreteDifferentiator(d, TS, "midpoint").delay == pytest.approx(d.delay - TS / 2)
    assert DiscreteDifferentiator(d, TS, "trapezoidal").delay == pytest.approx(d.delay)
    assert DiscreteDifferentiator(d, TS, "simpson").delay == pytest.approx(d.delay)
    # a ramp is reproduced exactly, delayed by the discrete delay (symmetric kernel)
    for method in ("midpoint", "trapezoidal"):
        D = DiscreteDifferentiator(d, TS, method)
        t = np.arange(3 * D.L) * TS
        est = D.estimate(t, 0)[D.L - 1:]
        np.testing.assert_allclose(est, t[D.L - 1:] - D.delay, atol=1e-12)
        np.testing.assert_allclose(D.estimate(t, 1)[D.L - 1:], 1.0, rtol=1e-9)


def test_simpson_factors_odd_and_even():
    for n_s in (2, 3, 4, 5, 8, 11):
        q = algdiff._simpson_factors(n_s)
        assert q.shape == (n_s + 1,)
        j = np.arange(n_s + 1.0)
        for deg in range(4):  # Simpson 1/3 and 3/8 are exact for cubics
            assert np.sum(q * j ** deg) == pytest.approx(n_s ** (deg + 1) / (deg + 1), rel=1e-13)
    with pytest.raises(ValueError):
        algdiff._simpson_factors(1)


def test_endpoint_singularity_restrictions():
    d = AlgebraicDifferentiator.from_window(1.5, 1.5, 0, 100 * TS, ts=TS)
    assert np.all(np.isfinite(DiscreteDifferentiator(d, TS, "midpoint").weights(2)))
    for method in ("trapezoidal", "simpson"):
        D = DiscreteDifferentiator(d, TS, method)
        assert D.allows(1) and not D.allows(2)
        with pytest.raises(ValueError, match="window ends"):
            D.weights(2)
    with pytest.raises(ValueError, match="unknown discretisation method"):
        DiscreteDifferentiator(d, TS, "euler")


def test_B3_validation_continuous_and_discrete():
    """Appendix B.3: y = F t^2/2 gives F-hat = F."""
    F = 3.7
    T = 261 * TS
    d = AlgebraicDifferentiator(2, 2, 0, T)
    for t in (T + TS, 0.3, 2.0):
        est = _integral(lambda tau: d.kernel(tau, 2) * 0.5 * F * (t - tau) ** 2, T)
        assert est == pytest.approx(F, rel=1e-9)
    for alpha in (2.0, 4.0):
        D = DiscreteDifferentiator(AlgebraicDifferentiator.from_cutoff(alpha, alpha, 0, 840.0, ts=TS),
                                   TS, "midpoint")
        k = np.arange(4 * D.L)
        est = D.estimate(0.5 * F * (k * TS) ** 2, 2)[D.L - 1:]
        kk = k[D.L - 1:]
        # exact identity: F + F/2 ts^2 S0 k (k - n_s + 1), S0 = sum w (DC leakage of the rule)
        s0 = np.sum(D.weights(2))
        pred = F + 0.5 * F * TS ** 2 * s0 * kk * (kk - D.n_samples + 1)
        np.testing.assert_allclose(est, pred, rtol=1e-10)
        if alpha == 4.0:  # the paper's design: F-hat = F to ~1e-9 in the first samples
            np.testing.assert_allclose(est[:4], F, rtol=2e-9)
        else:  # alpha = beta = 2 leaks DC: the discretisation error of Table 1
            assert abs(est[-1] / F - 1) > 1e-3


@pytest.mark.parametrize("method", ["midpoint", "trapezoidal", "simpson"])
def test_discrete_spectrum_against_freqz(method):
    d = AlgebraicDifferentiator.from_cutoff(3, 2, 1, 1200.0, ts=TS)
    D = DiscreteDifferentiator(d, TS, method)
    omega = np.linspace(0, math.pi / TS, 257)
    for n in _orders(d):
        _, h = signal.freqz(D.weights(n), 1, worN=omega * TS)
        np.testing.assert_allclose(D.spectrum(omega, n), h, rtol=1e-10, atol=1e-12 * abs(h).max())
        np.testing.assert_allclose(D.spectrum(omega, n, shifted=True),
                                   h * np.exp(-1j * omega * D.shift * TS), rtol=1e-10,
                                   atol=1e-12 * abs(h).max())


def test_continuous_spectrum_against_quadrature():
    d = AlgebraicDifferentiator(3, 1.5, 1, 0.01)
    for w in (0.0, 50.0, 700.0, 3000.0):
        re = _integral(lambda t: d.kernel(t) * math.cos(w * t), d.T)
        im = -_integral(lambda t: d.kernel(t) * math.sin(w * t), d.T)
        assert d.spectrum(w, 0) == pytest.approx(re + 1j * im, abs=1e-10)
        assert d.spectrum(w, 2) == pytest.approx(-(w ** 2) * (re + 1j * im), abs=1e-10 * w ** 2 + 1e-12)
    amp, phase = algdiff.amplitude_phase(d.spectrum(np.array([0.0, 10.0])))
    assert amp[0] == pytest.approx(1.0) and phase[0] == pytest.approx(0.0)


# -- Table 1 ----------------------------------------------------------------------------
def _J2(alpha, wc, method):
    d = AlgebraicDifferentiator.from_cutoff(alpha, alpha, 0, wc, ts=TS)
    return DiscreteDifferentiator(d, TS, method).discretisation_error_db(2)


def test_table1_ordering_at_alpha4():
    mid, trap, simp = (_J2(4, 840.0, m) for m in ("midpoint", "trapezoidal", "simpson"))
    assert mid < trap < simp
    assert mid < -200 and simp > -30


@pytest.mark.parametrize("alpha,mid,trap", [(2, -67.1, -56.5), (3, -130.6, -120.7),
                                            (4, -222.1, -220.7)])
def test_table1_values_reproduced_at_640(alpha, mid, trap):
    """Table 1's mid-point/trapezoidal rows are J_2 at wc = 640 rad/s (see module docstring)."""
    assert _J2(alpha, 640.0, "midpoint") == pytest.approx(mid, abs=0.1)
    assert _J2(alpha, 640.0, "trapezoidal") == pytest.approx(trap, abs=0.1)


def test_simpson_mirror_limit():
    """Composite Simpson mirrors 1/3 of the response to Nyquist: J -> 1/9."""
    d = AlgebraicDifferentiator.from_cutoff(4, 4, 0, 840.0, ts=TS)
    for n_s_offset in (0, 1):  # odd and even n_s
        dd = AlgebraicDifferentiator(4, 4, 0, d.T + n_s_offset * TS)
        D = DiscreteDifferentiator(dd, TS, "simpson")
        assert D.discretisation_error_db(1) == pytest.approx(20 * math.log10(1 / 9), abs=0.1)


def test_J_quadrature_converged(monkeypatch):
    d = AlgebraicDifferentiator.from_cutoff(3, 3, 0, 840.0, ts=TS)
    D = DiscreteDifferentiator(d, TS)
    ref = D.discretisation_error_db(2)
    monkeypatch.setattr(algdiff, "_J_NODES_PER_PANEL", 24)
    assert D.discretisation_error_db(2) == pytest.approx(ref, abs=1e-3)


def test_unshifted_comparison_would_not_match_table1():
    """Without removing the half-sample shift J_2 is far above Table 1's -222 dB."""
    d = AlgebraicDifferentiator.from_cutoff(4, 4, 0, 640.0, ts=TS)
    D = DiscreteDifferentiator(d, TS)
    omega, wq = algdiff._panel_grid(math.pi / TS, math.pi / d.T)
    cont = d.spectrum(omega, 2)
    J = np.sum(wq * abs(D.spectrum(omega, 2) - cont) ** 2) / np.sum(wq * abs(cont) ** 2)
    assert -100 < 20 * math.log10(J) < -50


# -- AlgDiff 2.4 oracle -------------------------------------------------------------------
@pytest.fixture(scope="module")
def AD():
    mod = pytest.importorskip("AlgDiff", reason="AlgDiff==2.4 (oracle) not importable; "
                                                "pip install AlgDiff==2.4 mpmath")
    return mod.AlgebraicDifferentiator


def _oracle(AD, **kw):
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        return AD(ts=TS, display=False, **kw)


ORACLE_CASES = [(4, 4, 0, 840.0), (2, 2, 0, 840.0), (3, 1.5, 0, 500.0), (2.5, 4, 1, 300.0),
                (4, 4, 2, 840.0), (3, 5, 3, 1000.0)]


@pytest.mark.parametrize("alpha,beta,N,wc", ORACLE_CASES)
def test_agreement_with_algdiff(AD, alpha, beta, N, wc):
    ref = _oracle(AD, alpha=alpha, beta=beta, N=N, T=None, wc=wc)
    d = AlgebraicDifferentiator.from_cutoff(alpha, beta, N, wc, ts=TS)
    assert d.T == pytest.approx(ref.get_T(), rel=1e-12)
    assert d.cutoff_frequency == pytest.approx(ref.get_cutoffFreq(), rel=1e-12)
    assert d.theta == pytest.approx(ref.get_theta(), abs=1e-14)
    assert d.delay == pytest.approx(ref.get_delay(), rel=1e-12)
    # window mode: AlgDiff computes wc from T
    refT = _oracle(AD, alpha=alpha, beta=beta, N=N, T=d.T, wc=None)
    assert AlgebraicDifferentiator.from_window(alpha, beta, N, d.T, ts=TS).cutoff_frequency == \
        pytest.approx(refT.get_cutoffFreq(), rel=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for method, ref_method in (("midpoint", "mid-point"), ("trapezoidal", "trapezoidal")):
            D = DiscreteDifferentiator(d, TS, method)
            for n in [n for n in range(3) if D.allows(n)]:
                w_ref = ref.discretize(n, ref_method)[n][ref_method]
                np.testing.assert_allclose(D.weights(n), w_ref, rtol=1e-9,
                                           atol=1e-12 * np.abs(w_ref).max())
                assert D.delay == pytest.approx(ref.get_delayDiscrete()[ref_method], rel=1e-12)
    omega = np.array([1.0, 300.0, 840.0, 5000.0])
    amp, phase = ref.get_ampAndPhaseFilter(omega)
    G = d.spectrum(omega)
    np.testing.assert_allclose(np.abs(G), amp, rtol=1e-9, atol=1e-14)


@pytest.mark.parametrize("theta", [-0.5, 0.2, 1.0])
def test_agreement_with_algdiff_user_theta(AD, theta):
    ref = _oracle(AD, alpha=3, beta=3, N=1, T=None, wc=840.0)
    with contextlib.redirect_stdout(io.StringIO()):
        ref.set_theta(theta, False)  # recomputes T from wc
    d = AlgebraicDifferentiator.from_cutoff(3, 3, 1, 840.0, ts=TS, theta=theta)
    assert d.T == pytest.approx(ref.get_T(), rel=1e-12)
    assert d.cutoff_frequency == pytest.approx(ref.get_cutoffFreq(), rel=1e-12)
    assert d.delay == pytest.approx(ref.get_delay(), abs=1e-15)
    assert d.exactness_degree(1) == ref.get_degreeExactness(1)


def test_J_agrees_with_algdiff(AD, monkeypatch):
    if not hasattr(np, "trapz"):  # AlgDiff 2.4 still calls np.trapz (removed in numpy 2)
        monkeypatch.setattr(np, "trapz", np.trapezoid, raising=False)
    ref = _oracle(AD, alpha=4, beta=4, N=0, T=None, wc=640.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        J_ref = 20 * np.log10(ref.get_discretizationError(2, math.pi / TS, method="mid-point"))
    assert _J2(4, 640.0, "midpoint") == pytest.approx(J_ref, abs=0.05)


# -- design() and CLI -------------------------------------------------------------------
def test_design_dict():
    r = design(4, 4, 0, FS, wc=840.0)
    assert r["n_samples"] == 261 and r["L"] == 261
    assert r["T"] == pytest.approx(261 * TS)
    assert r["delay"] == pytest.approx(r["T"] / 2)
    assert r["delay_discrete"] == pytest.approx(r["T"] / 2 - TS / 2)
    assert set(r["J"]) == {"0", "1", "2"} and r["J"]["2"] == pytest.approx(-210.4, abs=0.1)
    assert len(r["weights"]["2"]) == 261
    json.dumps(r, allow_nan=False)
    r = design(0.5, 0.5, 0, FS, T=0.004)
    assert r["J"]["2"] is None and r["weights"]["2"] is None and r["J"]["1"] is not None
    assert r["notes"]
    with pytest.raises(ValueError, match="exactly one"):
        design(4, 4, 0, FS, wc=840.0, T=0.01)


def test_cli_json_in_process(capsys):
    assert design_cli.main(["--alpha", "3", "--beta", "3", "--N", "0", "--wc", "840",
                            "--fs", "32000", "--json"]) == 0
    out = capsys.readouterr().out
    r = json.loads(out)
    for key in ("T", "n_samples", "wc", "delay", "delay_discrete", "J", "weights"):
        assert key in r
    assert r["n_samples"] == 205 and set(r["weights"]) == {"0", "1", "2"}
    w = np.array(r["weights"]["1"])
    assert np.sum(w * (-np.arange(w.size) * TS)) == pytest.approx(1.0, rel=1e-12)
    # the table
    assert design_cli.main(["--T", "0.005", "--method", "trapezoidal"]) == 0
    out = capsys.readouterr().out
    assert "160 samples" in out and "trapezoidal*" in out


def test_cli_as_subcommand_and_errors(capsys, tmp_path):
    parser = design_cli.OneLineErrorParser(prog="maglev")
    sub = parser.add_subparsers(dest="cmd", parser_class=design_cli.OneLineErrorParser)
    design_cli.add_arguments(sub.add_parser("design"))
    args = parser.parse_args(["design", "--wc", "840", "--json", "--plot", str(tmp_path / "f.png")])
    assert design_cli.run(args) == 0
    assert json.loads(capsys.readouterr().out)["n_samples"] == 261
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for argv in (["--alpha", "-2"], ["--wc", "1e9"], ["--N", "1", "--theta", "3"], ["--fs", "0"],
                 ["--plot", str(tmp_path / "missing" / "f.png")]):
        assert design_cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("maglev design: error:"), err
    for argv in (["--wc", "840", "--T", "0.01"], ["--fs", "abc"], ["--method", "euler"]):
        with pytest.raises(SystemExit) as exc:
            design_cli.main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "error" in err


def test_cli_subprocess():
    proc = subprocess.run([sys.executable, "-m", "maglev_control.design_cli", "--json"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert r["n_samples"] == 261 and r["wc"] == pytest.approx(840.27, abs=0.01)
    proc = subprocess.run([sys.executable, "-m", "maglev_control.design_cli", "--alpha", "x"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1


# -- batch (offline) differentiation --------------------------------------------------------------
def _gap_signal(n, seed=0):
    """A 2 mm gap moving by micrometres, with sensor noise: large offset, small variation."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * TS
    return 2e-3 + 1e-4 * np.sin(2 * np.pi * 3 * t) + 2e-5 * np.sin(2 * np.pi * 40 * t) + 1e-6 * rng.standard_normal(n)


@pytest.mark.parametrize("alpha,wc,method", [(4, 840.0, "midpoint"), (2, 1440.0, "trapezoidal"),
                                             (8, 540.0, "midpoint"), (3.5, 700.0, "simpson")])
def test_apply_fft_equals_np_convolve(alpha, wc, method):
    """Overlap-save batch estimates equal np.convolve (AlgDiff's estimateDer) to 1e-12 of their range."""
    D = DiscreteDifferentiator(AlgebraicDifferentiator.from_cutoff(alpha, alpha, 0, wc, ts=TS), TS, method)
    x = _gap_signal(150_000)
    orders = [n for n in range(3) if D.allows(n)]
    got = D.apply(x, orders, algorithm="fft")
    assert got.shape == (len(orders), x.size)
    for i, n in enumerate(orders):
        ref = D.estimate(x, n)
        assert np.array_equal(np.isnan(got[i]), np.isnan(ref))
        valid = ~np.isnan(ref)
        err = np.abs(got[i][valid] - ref[valid]).max() / np.abs(ref[valid]).max()
        assert err <= 1e-12, (n, err)
        assert np.array_equal(D.apply(x, n, algorithm="direct"), ref, equal_nan=True)


def test_apply_shapes_axes_and_short_signals():
    D = DiscreteDifferentiator(AlgebraicDifferentiator.from_cutoff(4, 4, 0, 840.0, ts=TS), TS)
    x = np.stack([_gap_signal(20_000, s) for s in range(3)], axis=1)  # (samples, channels)
    ref = np.stack([D.estimate(x[:, c], 1) for c in range(3)], axis=1)
    for alg in ("auto", "fft", "direct"):
        got = D.apply(x, 1, axis=0, algorithm=alg)
        assert got.shape == x.shape
        np.testing.assert_allclose(got[D.L - 1:], ref[D.L - 1:], rtol=0, atol=1e-12 * np.abs(ref[D.L - 1:]).max())
    both = D.apply(x.T, (0, 2))  # (channels, samples), last axis
    assert both.shape == (2, 3, 20_000)
    ref2 = D.estimate(x[:, 2], 2)[D.L - 1:]
    np.testing.assert_allclose(both[1, 2, D.L - 1:], ref2, rtol=0, atol=1e-12 * np.abs(ref2).max())
    assert np.isnan(D.apply(x[:100, 0], 0)).all() and D.apply(x[:100, 0], 0).shape == (100,)
    first = D.apply(x[:D.L, 0], 0, algorithm="fft")  # exactly one valid sample
    assert np.isnan(first[:-1]).all() and first[-1] == pytest.approx(D.estimate(x[:D.L, 0], 0)[-1], rel=1e-12)
    with pytest.raises(ValueError):
        D.apply(x[:, 0], 0, algorithm="fast")
    with pytest.raises(ValueError):
        D.apply(x[:, 0], 5)  # needs min(alpha, beta) > 4

"""Recursive sliding-window sums for polynomial kernels (maglev_control.recursive_fir, issue #5).

Accuracy is checked against the direct FIR; no test here measures time.
"""
import numpy as np
import pytest

from maglev_control import recursive_fir as rf
from maglev_control.algdiff import AlgebraicDifferentiator, DiscreteDifferentiator
from maglev_control.estimation import DifferentiatorBank, EstimatorConfig, EstimatorStage

FS = 32000.0
TS = 1.0 / FS


def disc(alpha, wc, method="midpoint", N=0, beta=None):
    beta = alpha if beta is None else beta
    return DiscreteDifferentiator(AlgebraicDifferentiator.from_cutoff(alpha, beta, N, wc, ts=TS), TS, method)


def bank_weights(D):
    """The four rows of DifferentiatorBank (newest tap first, window L + 1)."""
    L = D.L
    w = np.zeros((4, L + 1))
    w[0, :L], w[1, :L] = D.weights(0), D.weights(1)
    w[2, 1:], w[3, 1:] = D.weights(2), D.weights(0)
    return w


def plate_like(n, seed=0):
    """Gap-like signal (2 mm, slow motion, sensor noise) and an input-like one (offset 9.81)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    y = 2e-3 + 1e-4 * np.sin(2 * np.pi * 3 * t) + 2e-5 * np.sin(2 * np.pi * 40 * t) + 1e-6 * rng.standard_normal(n)
    s = 9.81 + 0.5 * np.sin(2 * np.pi * 5 * t + 1.0) + 1e-2 * rng.standard_normal(n)
    return np.column_stack([y, s])


def rel_error(a, b):
    """Largest |a - b| relative to the largest |b|, per output (reduced over the samples)."""
    return np.abs(a - b).max(axis=0) / np.abs(b).max(axis=0)


# -- the weights are polynomials in the tap index --------------------------------------------
@pytest.mark.parametrize("alpha,beta,N,method", [(2, 2, 0, "midpoint"), (4, 4, 0, "midpoint"), (3, 5, 0, "midpoint"),
                                                 (4, 4, 1, "midpoint"), (8, 8, 0, "midpoint"),
                                                 (4, 4, 0, "trapezoidal"), (3, 3, 0, "simpson"),
                                                 (4, 4, 0, "simpson")])
def test_discrete_weights_are_polynomials_plus_end_taps(alpha, beta, N, method):
    D = disc(alpha, 840.0, method, N, beta)
    for n in range(3):
        degree, signs, ends = rf.kernel_structure(D, n)
        assert degree == alpha + beta + N - n
        w = D.weights(n)
        poly = rf.WindowPolynomial.fit(w, degree, signs, ends)
        assert poly.fit_error < 1e-13
        np.testing.assert_allclose(poly.weights()[0], w, rtol=0, atol=1e-13 * np.abs(w).max())
        assert np.abs(poly.coef).sum() < 10 * np.abs(w).max()  # Legendre basis: well conditioned


def test_mid_point_needs_no_taps_but_the_other_rules_do():
    """Trapezoidal (halved end weights) and Simpson (alternating factors, 3/8 end) are not plain polynomials."""
    rf.WindowPolynomial.fit(disc(4, 840.0, "midpoint").weights(1), 7, (1,), (0, 0))
    # alpha = beta = n: g^(n) is non-zero at the window ends, where the trapezoidal rule halves it
    w = disc(2, 840.0, "trapezoidal").weights(2)
    with pytest.raises(rf.NotPolynomialError):
        rf.WindowPolynomial.fit(w, 2, (1,), (0, 0))
    rf.WindowPolynomial.fit(w, 2, (1,), (1, 1))
    for alpha, n, signs in ((4, 0, (1,)), (4, 0, (1, -1)), (2, 2, (1, -1))):
        w = disc(alpha, 840.0, "simpson").weights(n)
        with pytest.raises(rf.NotPolynomialError):
            rf.WindowPolynomial.fit(w, 2 * alpha - n, signs, (0, 0))
        rf.WindowPolynomial.fit(w, 2 * alpha - n, (1, -1), (1, 4))
    # odd n_s: the oldest three intervals use the 3/8 rule, four taps at the old end
    D = disc(2, 840.0, "simpson")
    assert D.n_samples % 2 == 1
    w = D.weights(2)
    with pytest.raises(rf.NotPolynomialError):
        rf.WindowPolynomial.fit(w, 2, (1, -1), (1, 3))
    rf.WindowPolynomial.fit(w, 2, (1, -1), (1, 4))


@pytest.mark.parametrize("alpha,beta", [(4.5, 4.5), (2.0, 3.5)])
def test_non_integer_exponents_are_not_polynomial(alpha, beta):
    D = disc(alpha, 840.0, beta=beta)
    assert rf.kernel_structure(D) is None
    with pytest.raises(rf.NotPolynomialError):
        rf.WindowPolynomial.fit(D.weights(0), int(alpha + beta), (1,), (0, 0))


def test_too_low_a_degree_is_detected():
    D = disc(4, 840.0)
    with pytest.raises(rf.NotPolynomialError):
        rf.WindowPolynomial.fit(D.weights(0), 7, (1,), (0, 0))


# -- recursion against the direct FIR -------------------------------------------------------
CASES = [(2, 1440.0, "midpoint", 0), (4, 840.0, "midpoint", 0), (8, 540.0, "midpoint", 0),
         (8, 1440.0, "midpoint", 0), (4, 840.0, "trapezoidal", 0), (3, 1000.0, "simpson", 0),
         (3, 840.0, "midpoint", 1)]


@pytest.mark.parametrize("alpha,wc,method,N", CASES)
def test_recursion_matches_the_direct_fir_over_a_long_signal(alpha, wc, method, N):
    """Error <= 1e-9 of each estimate's range over 2e5 samples (1e7 in bench/bench_estimator.py)."""
    D = disc(alpha, wc, method, N)
    w = bank_weights(D)
    degree, signs, ends = rf.kernel_structure(D, shift=1)
    poly = rf.WindowPolynomial.fit(w, degree, signs, ends)
    x = plate_like(200_000)
    ks, y = rf.stream(poly, x, block=32)
    err = rel_error(y, rf.direct(w, x, ks))
    assert err.max() <= 1e-9, err


def test_without_resynchronisation_the_drift_shows():
    """The recursion alone is marginally stable: a long interval between exact
    re-synchronisations lets the error grow past the bound, so the check above can fail."""
    D = disc(4, 840.0)
    w = bank_weights(D)
    poly = rf.WindowPolynomial.fit(w, *rf.kernel_structure(D, shift=1))
    x = plate_like(60_000)
    ks, y = rf.stream(poly, x, block=32, resync=32 * 1024)
    assert rel_error(y, rf.direct(w, x, ks)).max() > 1e-9


def test_one_sample_or_blocks_give_identical_estimates():
    D = disc(4, 840.0)
    w = bank_weights(D)
    poly = rf.WindowPolynomial.fit(w, *rf.kernel_structure(D, shift=1))
    x = plate_like(6_000)
    k1, y1 = rf.stream(poly, x, block=1)
    for block in (7, 32, 96):
        kb, yb = rf.stream(poly, x, block=block)
        common = np.isin(k1, kb)
        assert np.array_equal(y1[common], yb[np.isin(kb, k1)]), block


def test_short_history_and_bad_parameters_are_rejected():
    poly = rf.WindowPolynomial.fit(disc(4, 840.0).weights(0), 8, (1,), (0, 0))
    fir = rf.SlidingPolynomialFIR(poly)
    with pytest.raises(ValueError):
        fir.estimate(np.zeros((100, 1)), 100, 99)
    with pytest.raises(ValueError):
        rf.SlidingPolynomialFIR(poly, anchor=32, resync=48)


def test_modelled_crossover_falls_with_the_estimate_rate():
    """The model of the two paths' cost: for estimates every sample the recursion wins at long
    windows; for blocks of 32 the single direct product wins over the whole Fig. 6 grid."""
    costs = lambda W, M: rf.modelled_cost_us(W, 4, 15, M, 9, 32, 32 * max(1, W // 128))
    assert costs(2000, 1)["recursive"] < costs(2000, 1)["direct"]
    assert costs(100, 1)["recursive"] > costs(100, 1)["direct"]
    assert costs(755, 32)["recursive"] > costs(755, 32)["direct"]


# -- the bank chooses its path ---------------------------------------------------------------
def feed(stage, y, s, M):
    return [stage.process_block(y[k:k + M], s[k // M], (k + M - 1) / FS) for k in range(0, y.shape[0] - M + 1, M)]


def stage_with(config, path):
    st = EstimatorStage(config, fs=FS)
    st.bank = DifferentiatorBank(st.config.differentiator(FS), path=path)
    return st


@pytest.mark.parametrize("config", [EstimatorConfig(), EstimatorConfig(alpha=8, beta=8, wc=540.0),
                                    EstimatorConfig(alpha=3, beta=3, wc=1000.0, method="simpson")])
def test_recursive_bank_equals_the_direct_bank(config):
    rng = np.random.default_rng(5)
    n, M = 6_000, 8
    y = 2e-3 + 1e-5 * np.cumsum(rng.standard_normal((n, 3)), axis=0) / 30
    s = rng.uniform(0.5, 2.0, (n // M, 4, 3))
    a = feed(stage_with(config, "direct"), y, s, M)
    b = feed(stage_with(config, "recursive"), y, s, M)
    for field in ("mfc_y", "mfc_yd", "mfc_ydd", "g_s"):
        ref = np.array([getattr(e, field) for e in a])
        got = np.array([getattr(e, field) for e in b])
        assert rel_error(got, ref).max() <= 1e-9, field


def test_auto_path_follows_the_model():
    long = EstimatorConfig(alpha=8, beta=8, wc=540.0).differentiator(FS)
    for D, M in ((EstimatorConfig().differentiator(FS), 1), (EstimatorConfig().differentiator(FS), 32),
                 (long, 1), (long, 32)):
        bank = DifferentiatorBank(D)
        assert bank.path is None
        bank.push(np.zeros((M, 3)), np.zeros((M, 4, 3)))
        cost = bank.modelled_costs(M)
        expected = "recursive" if cost["recursive"] < rf.RECURSIVE_GAIN * cost["direct"] else "direct"
        assert bank.path == expected
    # with the compiled direct sums every window of Fig. 6 stays on the direct path, even per sample
    bank = DifferentiatorBank(long)
    bank.push(np.zeros((1, 3)), np.zeros((1, 4, 3)))
    assert bank.path == "direct"
    bank = DifferentiatorBank(EstimatorConfig().differentiator(FS))
    bank.push(np.zeros((32, 3)), np.zeros((32, 4, 3)))
    assert bank.path == "direct"
    # not polynomial: always direct, and the recursion is refused
    odd = EstimatorConfig(alpha=4.5, beta=4.5).differentiator(FS)
    bank = DifferentiatorBank(odd)
    bank.push(np.zeros((1, 3)), np.zeros((1, 4, 3)))
    assert bank.path == "direct"
    with pytest.raises(ValueError):
        DifferentiatorBank(odd, path="recursive")


def test_a_stage_on_the_recursion_per_sample_agrees_with_the_direct_sums():
    """A long window fed sample by sample (the paper's 32 kHz control) on the recursion."""
    config = EstimatorConfig(alpha=8, beta=8, wc=540.0)
    rng = np.random.default_rng(9)
    n = 3_000
    y = 2e-3 + 1e-5 * np.cumsum(rng.standard_normal((n, 3)), axis=0) / 30
    s = np.repeat(rng.uniform(0.5, 2.0, (n // 30, 4, 3)), 30, axis=0)
    auto = stage_with(config, "recursive")
    got = feed(auto, y, s, 1)
    assert auto.bank.path == "recursive"
    ref = feed(stage_with(config, "direct"), y, s, 1)
    for field in ("mfc_y", "mfc_yd", "mfc_ydd", "g_s"):
        assert rel_error(np.array([getattr(e, field) for e in got]),
                         np.array([getattr(e, field) for e in ref])).max() <= 1e-9, field


def test_redesign_and_history_wrap_on_the_recursive_path():
    rng = np.random.default_rng(2)
    D1, D2 = disc(4, 840.0), disc(6, 700.0)
    banks = [DifferentiatorBank(D1, path=p) for p in ("direct", "recursive")]
    for b in banks:
        b.reset(np.full(3, 2e-3), np.ones((4, 3)))
    rows = [[], []]
    for k in range(2400):  # 2400 blocks of 8 samples: the 8192-row history is compacted several times
        y = 2e-3 + 1e-6 * rng.standard_normal((8, 3))
        s = rng.uniform(0.5, 2.0, (8, 4, 3))
        if k == 1200:
            for b in banks:
                b.redesign(D2)
        for b, out in zip(banks, rows):
            b.push(y, s)
            out.append(np.concatenate([np.ravel(v) for v in b.estimate()]))
    assert banks[1].path == "recursive" and banks[1].diff is D2
    ref, got = np.array(rows[0]), np.array(rows[1])
    assert rel_error(got[:1200], ref[:1200]).max() <= 1e-9
    assert rel_error(got[1200:], ref[1200:]).max() <= 1e-9

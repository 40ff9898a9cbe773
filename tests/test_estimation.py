"""Streaming estimation (Sec. 3.3): the differentiator sums, f_hat by (24b), per-block = per-sample."""
import numpy as np
import pytest

from maglev_control.allocation import INPUT_KINDS
from maglev_control.estimation import EstimatorConfig, EstimatorStage

FS = 32000.0


def feed(stage, y, s, M):
    """Feed samples y (n, 3) with held inputs s (n // M, 4, 3) in blocks of M; estimates at block ends."""
    out = []
    for k in range(y.shape[0] // M):
        est = stage.process_block(y[k * M:(k + 1) * M], s[k], (k * M + M - 1) / FS)
        out.append(est)
    return out


def test_per_block_and_per_sample_paths_agree():
    rng = np.random.default_rng(3)
    n, M = 32 * 40, 32
    y = 2e-3 + 1e-5 * np.cumsum(rng.standard_normal((n, 3)), axis=0) / 30
    s_blocks = rng.uniform(0.5, 2.0, (n // M, 4, 3))
    blockwise = feed(EstimatorStage(fs=FS), y, s_blocks, M)
    s_samples = np.repeat(s_blocks, M, axis=0)
    samplewise = feed(EstimatorStage(fs=FS), y, s_samples, 1)[M - 1::M]
    for a, b in zip(blockwise, samplewise):
        for field in ("mfc_y", "mfc_yd", "mfc_ydd", "g_s"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), field  # identical: same sums
        for field in ("mbc_y", "mbc_yd", "mbc_eta"):
            np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=1e-11, atol=1e-13)


def test_delayed_derivative_estimates_of_a_parabola():
    """N = 0: y_hat^(n) is exact for polynomials of degree n + 1 up to the known delay (Appendix A)."""
    stage = EstimatorStage(fs=FS)
    d = stage.delay
    t = np.arange(32 * 60) / FS
    a = 0.3  # m/s^2
    y = np.column_stack([1e-3 + 0.5 * a * t**2] * 3)
    ests = feed(stage, y, np.zeros((len(t) // 32, 4, 3)), 32)
    est, tk = ests[-1], t[-1]
    assert est.mfc_yd[0] == pytest.approx(a * (tk - d), rel=1e-9)
    # mid-point discretisation only: the second-derivative weights let a little of y itself through
    assert est.mfc_ydd[0] == pytest.approx(a, rel=5e-5)


@pytest.mark.parametrize("kind,b", [("v", 1.0), ("F", -1.0), ("u", -1.6e-5), ("i", -40.0)])
def test_f_hat_of_24b_recovers_the_unknown_part(kind, b):
    """For y'' = f + b s with constant f, (24b) gives f_hat = f whatever the input s does.

    For the current (20) the input enters as b (y_ref / y) i.
    """
    f, w, amp = 13.0, 40.0, {"v": 5.0, "F": 6.0, "u": 4e5, "i": 0.2}[kind]
    M = 32
    n = M * 80
    k_of = np.arange(n) // M
    # Held input per block, and the exact response of y'' = f + b s to it (piecewise quadratic).
    s_block = amp * (1.5 + np.sin(w * np.arange(n // M) * M / FS))
    y = np.empty(n)
    yv, vv = 2e-3, 0.0
    ts = 1 / FS
    for i in range(n):
        y[i] = yv
        acc = f + b * s_block[k_of[i]] * (1e-3 / yv if kind == "i" else 1.0)
        yv, vv = yv + vv * ts + 0.5 * acc * ts**2, vv + acc * ts
    s = np.zeros((n // M, 4, 3))
    j = INPUT_KINDS.index(kind)
    y3 = np.column_stack([y] * 3)
    stage = EstimatorStage(fs=FS)
    s[:, j] = s_block[:, None]
    est = feed(stage, y3, s, M)[-1]
    # the held input's steps reach the discretisation error of the mid-point rule
    assert est.f_hat(kind, b)[0] == pytest.approx(f, rel=1e-3)


def test_invalid_design_is_rejected_and_nothing_changes():
    stage = EstimatorStage(fs=FS)
    before = stage.bank.diff.n_samples
    with pytest.raises(ValueError):
        stage.reconfigure(EstimatorConfig(alpha=0.5, beta=0.5))  # second derivative needs min(alpha, beta) > 1
    assert stage.bank.diff.n_samples == before
    rebuilt = stage.reconfigure(EstimatorConfig(wc=640.0))
    assert rebuilt and stage.bank.diff.n_samples > before

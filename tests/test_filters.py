"""Tests of maglev_control.lti (Tustin, LinearFilter) and maglev_control.filters (notch, Butterworth)."""
import numpy as np
import pytest
import scipy.signal

from maglev_control.filters import (NOTCH_Q_DEFAULT, butterworth_continuous, butterworth_lowpass,
                                    notch, notch_continuous, series)
from maglev_control.lti import LinearFilter, prewarp_step, tustin

FS = 32000.0


def cont_response(sys, omega):
    """C (j w I - A)^-1 B + D, (len(omega), p, m), evaluated independently of the code under test."""
    A, B, C, D = (np.asarray(M, float) for M in sys)
    out = []
    for w in np.atleast_1d(omega):
        if A.shape[0]:
            out.append(C @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B) + D)
        else:
            out.append(D.astype(complex))
    return np.array(out)


def random_stable(rng, n=4, m=2, p=3, scale=2000.0):
    """A random stable continuous system with poles of order `scale` rad/s."""
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    lam = -scale * (0.2 + rng.random(n))
    A = Q @ np.diag(lam) @ Q.T + scale * 0.3 * (rng.standard_normal((n, n)) - 0) * np.triu(np.ones((n, n)), 1)
    assert np.all(np.linalg.eigvals(A).real < 0)
    return A, rng.standard_normal((n, m)) * scale, rng.standard_normal((p, n)), rng.standard_normal((p, m))


def db(x):
    return 20 * np.log10(np.abs(x))


# ------------------------------------------------------------------------------ tustin

@pytest.mark.parametrize("wp", [840.0, 5000.0, 40000.0])
def test_tustin_prewarp_is_exact_at_prewarp_frequency(wp):
    rng = np.random.default_rng(1)
    sysc = random_stable(rng)
    sysd = tustin(*sysc, fs=FS, prewarp=wp)
    Hd = LinearFilter(*sysd, channels=1).frequency_response([wp], FS)
    Hc = cont_response(sysc, [wp])
    np.testing.assert_allclose(Hd, Hc, rtol=1e-11, atol=1e-11 * np.abs(Hc).max())
    # plain Tustin is not exact there (so the check above can fail)
    Hd0 = LinearFilter(*tustin(*sysc, fs=FS), channels=1).frequency_response([wp], FS)
    if wp > 1000:
        assert np.abs(Hd0 - Hc).max() > 1e-4 * np.abs(Hc).max()
    # DC gain is preserved by any bilinear step
    np.testing.assert_allclose(LinearFilter(*sysd, channels=1).frequency_response([0.0], FS),
                               cont_response(sysc, [0.0]), rtol=1e-11, atol=1e-12)


def test_tustin_maps_poles_bilinearly_and_matches_scipy_bilinear_zpk():
    rng = np.random.default_rng(2)
    sysc = random_stable(rng, n=3, m=1, p=1)
    wp = 3000.0
    h = prewarp_step(FS, wp)
    assert h == pytest.approx(2 * np.tan(wp / (2 * FS)) / wp, rel=1e-15)
    Ad, Bd, Cd, Dd = tustin(*sysc, fs=FS, prewarp=wp)
    p = np.linalg.eigvals(sysc[0])
    zmap = (1 + p * h / 2) / (1 - p * h / 2)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(Ad)), np.sort_complex(zmap), rtol=1e-12)
    # independent route: transfer function -> scipy.signal.bilinear with the prewarped rate 1/h
    b, a = scipy.signal.ss2tf(*sysc)
    bd, ad = scipy.signal.bilinear(b[0], a, fs=1.0 / h)
    w = np.array([10.0, 500.0, 3000.0, 20000.0, 90000.0])
    _, H_ref = scipy.signal.freqz(bd, ad, worN=w / FS)
    H = LinearFilter(Ad, Bd, Cd, Dd, channels=1).frequency_response(w, FS)[:, 0, 0]
    np.testing.assert_allclose(H, H_ref, rtol=1e-8)


def test_tustin_validation():
    sysc = (np.array([[-1.0]]), np.array([[1.0]]), np.array([[1.0]]), np.array([[0.0]]))
    for fs in (0.0, -1.0, np.nan, np.inf):
        with pytest.raises(ValueError, match="fs"):
            tustin(*sysc, fs=fs)
    for wp in (0.0, -5.0, np.pi * FS, 1e9, np.nan):
        with pytest.raises(ValueError, match="prewarp"):
            tustin(*sysc, fs=FS, prewarp=wp)
    with pytest.raises(ValueError, match="D must have shape"):
        tustin(sysc[0], sysc[1], sysc[2], np.zeros((2, 1)), fs=FS)
    with pytest.raises(ValueError, match="square"):
        tustin(np.zeros((2, 3)), np.zeros((2, 1)), np.zeros((1, 2)), np.zeros((1, 1)), fs=FS)
    with pytest.raises(ValueError, match="z = infinity"):  # eigenvalue exactly at 2/h
        tustin(np.array([[2 * FS]]), [[1.0]], [[1.0]], [[0.0]], fs=FS)


# ------------------------------------------------------------------------ LinearFilter

def make_filter(channels=3, seed=3):
    rng = np.random.default_rng(seed)
    return LinearFilter(*tustin(*random_stable(rng), fs=FS, prewarp=2000.0), channels=channels)


def test_linear_filter_matches_scipy_dlsim_per_channel():
    f = make_filter()
    rng = np.random.default_rng(4)
    u = rng.standard_normal((500, 3, 2))
    x0 = rng.standard_normal((3, f.n_states))
    f.set_state(x0)
    y = f.process_block(u)
    assert y.shape == (500, 3, 3)
    for ch in range(3):
        _, y_ref, _ = scipy.signal.dlsim((*f.matrices, 1.0 / FS), u[:, ch, :], x0=x0[ch])
        np.testing.assert_allclose(y[:, ch, :], y_ref, rtol=1e-10, atol=1e-10 * np.abs(y_ref).max())


def test_block_size_does_not_change_result():
    rng = np.random.default_rng(5)
    u = rng.standard_normal((1000, 3, 2))
    f1, f2, f3 = make_filter(), make_filter(), make_filter()
    y1 = f1.process_block(u)  # longer than MAX_LIFT: chunked path
    y2 = np.concatenate([f2.process_block(u[k:k + 1]) for k in range(len(u))])
    parts, k = [], 0
    while k < len(u):
        n = int(rng.integers(1, 70))
        parts.append(f3.process_block(u[k:k + n]))
        k += n
    y3 = np.concatenate(parts)
    scale = np.abs(y2).max()
    assert np.abs(y1 - y2).max() <= 1e-12 * scale
    assert np.abs(y3 - y2).max() <= 1e-12 * scale
    assert np.abs(f1.get_state() - f2.get_state()).max() <= 1e-12 * np.abs(f2.get_state()).max()
    assert f1.process_block(u[:0]).shape == (0, 3, 3)


def test_channels_are_independent_and_deterministic():
    rng = np.random.default_rng(6)
    u = rng.standard_normal((64, 3, 2))
    f, g = make_filter(), make_filter(channels=1)
    y = f.process_block(u)
    y1 = g.process_block(u[:, 1:2, :])
    np.testing.assert_allclose(y[:, 1:2], y1, rtol=1e-13, atol=1e-13 * np.abs(y1).max())
    h = make_filter()
    assert np.array_equal(h.process_block(u), y)  # bitwise deterministic


def test_reset_steady_state_and_state_roundtrip():
    f = make_filter()
    u0 = np.array([[1.0, -2.0], [0.5, 0.0], [3.0, 1.0]])
    f.reset(u0)
    y = f.process_block(np.broadcast_to(u0, (100, 3, 2)))
    dc = f.frequency_response([0.0], FS)[0].real  # (p, m)
    np.testing.assert_allclose(y, np.broadcast_to(u0 @ dc.T, y.shape), rtol=1e-12, atol=1e-12)
    x = f.get_state()
    f.reset()
    assert np.all(f.get_state() == 0)
    f.set_state(x)
    np.testing.assert_array_equal(f.get_state(), x)
    with pytest.raises(ValueError, match="state must have shape"):
        f.set_state(np.zeros((2, f.n_states)))
    with pytest.raises(ValueError, match="u0"):
        f.reset(np.zeros((3, 5)))
    integrator = LinearFilter([[1.0]], [[1.0]], [[1.0]], [[0.0]], channels=1)
    with pytest.raises(ValueError, match="z = 1"):
        integrator.reset(np.ones((1, 1)))


def test_linear_filter_validation():
    with pytest.raises(ValueError, match="channels"):
        LinearFilter([[0.5]], [[1.0]], [[1.0]], [[0.0]], channels=0)
    with pytest.raises(ValueError, match="B must have"):
        LinearFilter([[0.5]], [[1.0], [2.0]], [[1.0]], [[0.0]], channels=1)
    with pytest.raises(ValueError, match="non-finite"):
        LinearFilter([[np.nan]], [[1.0]], [[1.0]], [[0.0]], channels=1)
    f = make_filter()
    with pytest.raises(ValueError, match="u must have shape"):
        f.process_block(np.zeros((10, 3)))
    with pytest.raises(ValueError, match="u must have shape"):
        f.process_block(np.zeros((10, 2, 2)))
    with pytest.raises(ValueError, match="non-finite"):
        f.process_block(np.full((2, 3, 2), np.nan))
    with pytest.raises(ValueError, match="fs"):
        f.frequency_response([1.0])


def test_frequency_response_matches_dfreqresp_and_simulation():
    f = butterworth_lowpass(3, 840.0, FS)
    w = np.array([50.0, 840.0, 2000.0])
    _, H_ref = scipy.signal.dfreqresp((*f.matrices, 1.0 / FS), w=w / FS)
    np.testing.assert_allclose(f.frequency_response(w)[:, 0, 0], H_ref, rtol=1e-10)
    # steady-state sinusoid amplitude/phase from the time domain
    wt = 2000.0
    k = np.arange(20000)
    u = np.sin(wt * k / FS)
    y = f.process_block(u[:, None, None])[:, 0, 0]
    H = f.frequency_response([wt])[0, 0, 0]
    tail = slice(10000, None)
    np.testing.assert_allclose(y[tail], np.abs(H) * np.sin(wt * k[tail] / FS + np.angle(H)), atol=1e-9)


# ------------------------------------------------------------------------------- notch

def test_notch_design_against_scipy():
    f = notch()
    assert NOTCH_Q_DEFAULT == 2.0 and f.n_states == 2 and f.fs == FS
    b, a = scipy.signal.ss2tf(*f.matrices)
    w = np.array([0.0, 1.0, 10.0, 942.0, 3000.0, 30000.0, 0.99 * np.pi * FS])
    _, H_fz = scipy.signal.freqz(b[0], a, worN=w / FS)
    _, H_dr = scipy.signal.dfreqresp((*f.matrices, 1.0 / FS), w=w / FS)
    H = f.frequency_response(w)[:, 0, 0]
    np.testing.assert_allclose(H, H_fz, atol=1e-10)
    np.testing.assert_allclose(H, H_dr, atol=1e-10)
    g = db(np.maximum(np.abs(H), 1e-300))
    assert g[3] < -40.0                              # 942 rad/s removed
    assert abs(g[0]) < 1e-9 and abs(g[1]) < 1e-3     # DC / far below
    assert abs(g[2]) < 1e-3 and abs(g[5]) < 0.01 and abs(g[6]) < 1e-3  # far from w0
    assert -0.2 < g[4] < -0.05                        # 3000 rad/s: still in the skirt of Q = 2
    # -3 dB band edges of the continuous notch, w0 (+-1/(2Q) + sqrt(1/(4Q^2) + 1)): bandwidth w0/Q
    q = 1 / (2 * NOTCH_Q_DEFAULT)
    edges = 942.0 * (np.array([-q, q]) + np.sqrt(q**2 + 1))
    assert edges[1] - edges[0] == pytest.approx(942.0 / NOTCH_Q_DEFAULT)
    np.testing.assert_allclose(db(f.frequency_response(edges)[:, 0, 0]), -3.0103, atol=0.01)
    # zeros exactly on the unit circle at exp(+-j w0/fs), as prewarping promises
    zeros = np.roots(b[0])
    np.testing.assert_allclose(np.abs(zeros), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.sort(np.abs(np.angle(zeros))), [942.0 / FS] * 2, rtol=1e-9)
    # the continuous design is H(s) = (s^2 + w0^2)/(s^2 + w0/Q s + w0^2)
    s = 1j * np.array([100.0, 942.0 * 1.1])
    np.testing.assert_allclose(cont_response(notch_continuous(942.0, 2.0), s.imag)[:, 0, 0],
                               (s**2 + 942.0**2) / (s**2 + 942.0 / 2 * s + 942.0**2), rtol=1e-12)


def test_notch_time_domain_and_quality():
    f = notch(942.0, Q=2.0, channels=2)
    k = np.arange(32000)
    u = np.stack([np.sin(942.0 * k / FS), np.sin(30.0 * k / FS)], axis=1)[:, :, None]
    y = f.process_block(u)[:, :, 0]
    tail = slice(16000, None)
    assert np.abs(y[tail, 0]).max() < 1e-2        # < -40 dB in the time domain
    assert np.abs(y[tail, 1] - u[tail, 1, 0]).max() < 0.05  # passes slow motion (small phase lag)
    b, a = scipy.signal.ss2tf(*f.matrices)
    y_ref = scipy.signal.lfilter(b[0], a, u[:, 0, 0])
    np.testing.assert_allclose(y[:, 0], y_ref, atol=1e-10)
    # a higher Q gives a narrower notch
    w_off = 942.0 * 1.05
    assert abs(notch(Q=5.0).frequency_response([w_off])[0, 0, 0]) > abs(
        notch(Q=1.0).frequency_response([w_off])[0, 0, 0])


def test_notch_validation():
    for kw in ({"Q": 0.0}, {"Q": -1.0}, {"omega0": 0.0}, {"omega0": 2e5}, {"fs": 0.0}, {"channels": 0}):
        with pytest.raises(ValueError):
            notch(**kw)


# --------------------------------------------------------------------------- low-pass

@pytest.mark.parametrize("order", [1, 2, 3, 4, 5, 6])
def test_butterworth_matches_scipy_digital_design(order):
    wc = 840.0
    f = butterworth_lowpass(order, wc, FS, channels=2)
    assert f.n_states == order and f.channels == 2
    # scipy's digital Butterworth is the bilinear transform prewarped at the cutoff
    z, p, k = scipy.signal.butter(order, wc / (2 * np.pi), fs=FS, output="zpk")
    w = np.logspace(0, np.log10(3e4), 60)
    _, H_ref = scipy.signal.freqz_zpk(z, p, k, worN=w / FS)
    H = f.frequency_response(w)[:, 0, 0]
    np.testing.assert_allclose(H, H_ref, rtol=1e-9)
    np.testing.assert_allclose(np.sort_complex(f.poles), np.sort_complex(p), atol=1e-12)
    assert abs(f.frequency_response([wc])[0, 0, 0]) ** 2 == pytest.approx(0.5, rel=1e-12)
    # the continuous prototype as well
    Hc = cont_response(butterworth_continuous(order, wc), [wc, 10 * wc])[:, 0, 0]
    np.testing.assert_allclose(np.abs(Hc), [2 ** -0.5, (1 + 10.0 ** (2 * order)) ** -0.5], rtol=1e-12)


def test_butterworth_order0_is_identity():
    f = butterworth_lowpass(0, 840.0, FS, channels=3)
    assert f.n_states == 0
    u = np.random.default_rng(7).standard_normal((40, 3, 1))
    np.testing.assert_array_equal(f.process_block(u), u)
    f.reset(np.ones((3, 1)))
    np.testing.assert_array_equal(f.frequency_response([1.0, 1e4]), np.ones((2, 1, 1)))


def test_butterworth_validation():
    for args in ((-1, 840.0, FS), (2.5, 840.0, FS), (2, 0.0, FS), (2, 2e5, FS), (2, 840.0, -FS)):
        with pytest.raises(ValueError):
            butterworth_lowpass(*args)


def test_series_is_product_of_responses():
    n, lp = notch(channels=2), butterworth_lowpass(2, 840.0, FS, channels=2)
    s = series(n, lp)
    assert s.n_states == 4 and s.channels == 2
    w = np.array([10.0, 500.0, 942.0, 5000.0])
    np.testing.assert_allclose(s.frequency_response(w), n.frequency_response(w) * lp.frequency_response(w),
                               rtol=1e-12, atol=1e-15)
    u = np.random.default_rng(8).standard_normal((100, 2, 1))
    np.testing.assert_allclose(s.process_block(u), lp.process_block(n.process_block(u)), rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError, match="channels"):
        series(notch(channels=1), lp)

"""Tests of maglev_control.observer: the disturbance observer (10) with the low-passes of Fig. 10a."""

import numpy as np
import pytest

from maglev_control.filters import notch
from maglev_control.observer import DisturbanceObserver, lowpass_orders, model_matrices, observer_gain

FS = 32000.0
T = 1.0 / FS
G = 9.81
POLES = (-820.0, -840.0, -860.0)


def simulate_plant(v, eta, y0=2e-3, yd0=0.0):
    """Exact sampled double integrator y'' = v + g + eta with v held over each sample interval."""
    y, yd = np.empty(len(v)), np.empty(len(v))
    Y, D = y0, yd0
    for k, vk in enumerate(v):
        y[k], yd[k] = Y, D
        a = vk + G + eta
        Y, D = Y + T * D + 0.5 * T * T * a, D + T * a
    return y, yd


# ------------------------------------------------------------------------------ gain

def test_gain_places_error_dynamics_eigenvalues():
    obs = DisturbanceObserver()
    A, b, c = model_matrices()
    l = obs.gain
    assert l.shape == (3,)
    eig = np.sort(np.linalg.eigvals(A - np.outer(l, c)).real)
    np.testing.assert_allclose(eig, sorted(POLES), rtol=1e-9)
    # observability form: l are the coefficients of (s + 820)(s + 840)(s + 860)
    np.testing.assert_allclose(l, [2520.0, 2116400.0, 592368000.0], rtol=1e-12)


@pytest.mark.parametrize("poles", [(-800 + 300j, -800 - 300j, -900.0), (-840.0, -840.0, -840.0),
                                   (-100.0, -2000.0, -5000.0)])
def test_gain_other_pole_sets(poles):
    A, _, c = model_matrices()
    l = observer_gain(poles)
    eig = np.linalg.eigvals(A - np.outer(l, c))
    if len(set(poles)) == 1:  # a triple eigenvalue is ill-conditioned: compare the polynomial
        np.testing.assert_allclose(np.poly(A - np.outer(l, c)), np.real(np.poly(poles)), rtol=1e-12)
    else:
        np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(np.array(poles, complex)), rtol=1e-9)


@pytest.mark.parametrize("poles,match", [((820.0, 840.0, 860.0), "negative real"),
                                         ((-820.0, 0.0, -860.0), "negative real"),
                                         ((-820.0, -840.0), "three"),
                                         ((-800 + 300j, -800 - 200j, -900.0), "conjugate"),
                                         ((-800 + 300j, -900.0, -700.0), "conjugate"),
                                         ((-820.0, np.nan, -860.0), "finite")])
def test_invalid_poles(poles, match):
    with pytest.raises(ValueError, match=match):
        DisturbanceObserver(poles=poles)


@pytest.mark.parametrize("kw,match", [({"fs": 0.0}, "fs"), ({"fs": -1.0}, "fs"),
                                      ({"lowpass_wc": 0.0}, "lowpass_wc"), ({"lowpass_wc": 2e5}, "lowpass_wc"),
                                      ({"mu": 0.0}, "mu"), ({"mu": np.inf}, "mu"), ({"channels": 0}, "channels"),
                                      ({"g": np.nan}, "g"), ({"fs": 100.0}, "Nyquist")])
def test_invalid_parameters(kw, match):
    with pytest.raises(ValueError, match=match):
        DisturbanceObserver(**kw)


def test_input_shape_validation():
    obs = DisturbanceObserver()
    with pytest.raises(ValueError, match="y must have shape"):
        obs.process_block(np.zeros((4, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="v must have"):
        obs.process_block(np.zeros((4, 3)), np.zeros((5, 3)))


# ----------------------------------------------------------------------- discretisation

def test_discrete_poles_are_tustin_images_of_the_continuous_ones():
    obs = DisturbanceObserver()
    h = 2 * np.tan(840.0 / (2 * FS)) / 840.0  # prewarped at the observer cutoff, 840 rad/s
    assert obs.prewarp == 840.0 and obs.step_eff == pytest.approx(h, rel=1e-15)
    p = np.array(POLES)
    z_obs = (1 + p * h / 2) / (1 - p * h / 2)
    Ad = obs.observer_discrete[0]
    # the characteristic polynomial is well conditioned; the clustered eigenvalues
    # (spacing 6e-4) of a non-normal matrix only to ~1e-11
    np.testing.assert_allclose(np.poly(Ad), np.poly(z_obs), rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(Ad).real), np.sort(z_obs), rtol=1e-9)
    np.testing.assert_allclose(np.sort(z_obs), np.sort(np.exp(p * T)), rtol=1e-5)  # ~ exp(p t_s)
    # the whole chain: observer poles plus the Tustin images of the Butterworth poles
    zs = [z_obs]
    hl = 2 * np.tan(840.0 / (2 * FS)) / 840.0
    for n in obs.lowpass_orders:
        k = np.arange(n)
        s = 840.0 * np.exp(1j * np.pi * (2 * k + n + 1) / (2 * n))
        zs.append((1 + s * hl / 2) / (1 - s * hl / 2))
    expected = np.concatenate(zs)
    # compared as characteristic polynomials: the eigenvalues of the non-normal chain
    # cluster near z = 0.974 and are perturbed by ~1e-7 in floating point
    c_ref = np.real(np.poly(expected))
    np.testing.assert_allclose(np.poly(obs.filter.Ad), c_ref, rtol=0, atol=1e-11 * np.abs(c_ref).max())
    np.testing.assert_allclose(np.sort_complex(obs.filter.poles), np.sort_complex(expected), atol=1e-6)
    assert obs.filter.n_states == 3 + sum(obs.lowpass_orders) == 12


def test_observer_alone_is_trapezoidal_rule_with_held_input():
    """mu = 1: no low-passes; compare with a hand-written prewarped trapezoidal recursion of (10)."""
    obs = DisturbanceObserver(mu=1.0, channels=1)
    assert obs.lowpass_orders == (0, 0, 0)
    A, b, c = model_matrices()
    l = obs.gain
    AL = A - np.outer(l, c)
    h = obs.step_eff
    M = np.linalg.inv(np.eye(3) - h / 2 * AL)
    rng = np.random.default_rng(11)
    N = 400
    y = 1e-3 * rng.standard_normal(N)
    y[0] = 0.0  # both start from rest
    v = rng.standard_normal(N)
    x = np.zeros(3)
    ref = [x]
    for k in range(N - 1):
        x = M @ ((np.eye(3) + h / 2 * AL) @ x + h / 2 * l * (y[k] + y[k + 1]) + h * b * (v[k] + G))
        ref.append(x)
    ref = np.array(ref)
    out = obs.process_block(y[:, None], v[:, None])[:, 0, :]
    assert np.all(np.abs(out - ref).max(axis=0) <= 1e-12 * np.abs(ref).max(axis=0))


def test_held_input_has_no_feedthrough():
    obs1, obs2 = DisturbanceObserver(), DisturbanceObserver()
    y = np.full((10, 3), 1e-3)
    v = np.zeros((10, 3))
    v2 = v.copy()
    v2[5] = 1.0
    a, b = obs1.process_block(y, v), obs2.process_block(y, v2)
    np.testing.assert_array_equal(a[:6], b[:6])  # v[5] is applied after t_5
    assert np.abs(a[6:] - b[6:]).max() > 0


# ------------------------------------------------------------------------ steady states

def test_constant_measurement_with_v_minus_g_gives_zero_disturbance():
    """y = y0, v = -g: model (9) at rest needs eta = -(v + g) = 0, so x_hat -> (y0, 0, 0)."""
    obs = DisturbanceObserver()
    N = int(0.1 * FS)
    y0 = np.array([2e-3, 1.5e-3, -1e-3])
    out = obs.process_block(np.broadcast_to(y0, (N, 3)), np.full((N, 3), -G))
    final = out[-1]
    np.testing.assert_allclose(final[:, 0], y0, rtol=1e-9)
    np.testing.assert_allclose(final[:, 1], 0.0, atol=1e-9)
    np.testing.assert_allclose(final[:, 2], 0.0, atol=1e-6)
    assert np.abs(out[10:200, :, 2]).max() > 1.0  # it did start somewhere else


def test_reset_plate_resting_is_a_steady_state():
    obs = DisturbanceObserver()
    y0 = np.array([2e-3, 2.1e-3, 1.9e-3])
    obs.reset(y0, np.zeros(3))  # plate resting: v0 = 0, so eta_hat = -g
    out = obs.process_block(np.broadcast_to(y0, (500, 3)), np.zeros((500, 3)))
    np.testing.assert_allclose(out[..., 0], np.broadcast_to(y0, (500, 3)), rtol=1e-12)
    np.testing.assert_allclose(out[..., 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(out[..., 2], -G, rtol=1e-12)
    ptp = np.ptp(out, axis=0).max(axis=0)  # constant (to rounding) over time
    assert np.all(ptp <= 1e-12 * np.array([y0.max(), 1.0, G])), ptp
    # scalar arguments and another input level
    obs.reset(1e-3, -G + 2.0)
    out = obs.process_block(np.full((50, 3), 1e-3), np.full((50, 3), -G + 2.0))
    np.testing.assert_allclose(out[..., 2], -2.0, rtol=1e-12)


def test_double_integrator_estimates_converge_without_lowpass():
    """y'' = v + g + eta, eta constant, v varying and held: (10) alone tracks (y, y', eta)."""
    N = int(0.1 * FS)
    t = np.arange(N) * T
    eta = 2.5
    v = -G - eta + 3.0 * np.sin(2 * np.pi * 20 * t)
    y, yd = simulate_plant(v, eta)
    obs = DisturbanceObserver(mu=1.0, channels=1)
    obs.reset(y[0], 0.0)  # wrong initial disturbance estimate (-g)
    est = obs.process_block(y[:, None], v[:, None])[:, 0]
    tail = slice(N // 2, None)
    assert np.abs(est[tail, 0] - y[tail]).max() < 1e-7 * np.abs(y).max()
    # prewarping scales time by T / h = 1 - 5.7e-5 at low frequencies: velocity bias of that order
    assert np.abs(est[tail, 1] - yd[tail]).max() < 2e-4 * np.abs(yd).max()
    assert np.abs(est[tail, 2] - eta).max() < 1e-3
    assert np.abs(est[:20, 2] - eta).max() > 1.0


def test_double_integrator_estimates_converge_with_lowpass():
    """Default chain: constant disturbance, plate drifting at constant speed."""
    N = int(0.1 * FS)
    eta, yd0 = -1.7, 1e-3
    v = np.full(N, -G - eta)
    y, yd = simulate_plant(v, eta, yd0=yd0)
    obs = DisturbanceObserver(channels=1)
    obs.reset(y[0], 0.0)
    est = obs.process_block(y[:, None], v[:, None])[:, 0]
    np.testing.assert_allclose(est[-1, 1], yd0, rtol=1e-4)       # prewarp time-scale bias 5.7e-5
    np.testing.assert_allclose(est[-1, 2], eta, rtol=0, atol=1e-6)
    # y_hat lags a ramp by the low-pass group delay at DC (4th-order Butterworth: 2.613/wc)
    lag = (y[-1] - est[-1, 0]) / yd0
    assert lag == pytest.approx(2.6131259 / 840.0, rel=1e-3)


# ------------------------------------------------------------------------ frequency domain

def test_frequency_response_matches_continuous_at_prewarp_and_low_frequency():
    obs = DisturbanceObserver()
    for lp in (True, False):
        Hd, Hc = obs.frequency_response([840.0], lowpass=lp), obs.continuous_response([840.0], lowpass=lp)
        np.testing.assert_allclose(Hd, Hc, rtol=1e-11)
        # elsewhere prewarping rescales frequency by T/h = 1 - 5.7e-5 at low frequency,
        # i.e. relative errors of 5.7e-5 n for the n-th derivative
        Hd, Hc = obs.frequency_response([10.0], lowpass=lp), obs.continuous_response([10.0], lowpass=lp)
        np.testing.assert_allclose(Hd, Hc, rtol=2e-4)
    # low frequency: estimates of y, y', y'' (eta_hat ~ s^2 y)
    w = 1.0
    H = obs.frequency_response([w])[0]
    np.testing.assert_allclose(np.abs(H), [1.0, w, w**2], rtol=2e-4)  # (phase: low-pass delay)
    assert obs.frequency_response([840.0, 1e4]).shape == (2, 3)


@pytest.mark.parametrize("mu", [5.0, 4.0, 6.0])
def test_stopband_slopes_match_algebraic_differentiator(mu):
    obs = DisturbanceObserver(mu=mu)
    w1, w2 = 5e3, 2e4
    H = np.abs(obs.frequency_response([w1, w2]))
    slope = 20 * np.log10(H[1] / H[0]) / np.log10(w2 / w1)  # dB/decade per estimate
    np.testing.assert_allclose(slope, [-20 * (mu - n) for n in range(3)], atol=3.0)
    # without the added low-passes every path falls with only -20 dB/decade
    H0 = np.abs(obs.frequency_response([w1, w2], lowpass=False))
    np.testing.assert_allclose(20 * np.log10(H0[1] / H0[0]) / np.log10(w2 / w1), [-20.0] * 3, atol=1.5)


def test_lowpass_orders_rounding():
    assert lowpass_orders(5) == (4, 3, 2)
    assert lowpass_orders(5.0) == (4, 3, 2)
    assert lowpass_orders(3.5) == (3, 2, 1)   # halves round up
    assert lowpass_orders(3.4) == (2, 1, 0)
    assert lowpass_orders(1.0) == (0, 0, 0)
    assert lowpass_orders(0.5) == (0, 0, 0)   # never a negative order
    assert DisturbanceObserver(mu=4.6).lowpass_orders == (4, 3, 2)


def test_fig9_chain_with_notch():
    obs, n = DisturbanceObserver(), notch()
    w = np.array([942.0])
    H = obs.frequency_response(w) * n.frequency_response(w)[:, 0, 0][:, None]
    assert np.all(np.abs(H) < 1e-9 * np.abs(obs.frequency_response(w)))


# ---------------------------------------------------------------- exactness and speed

def test_block_size_does_not_change_result():
    rng = np.random.default_rng(12)
    N = 2000
    t = np.arange(N) * T
    y = 2e-3 + 1e-4 * np.sin(2 * np.pi * 50 * t)[:, None] * [1.0, -0.5, 0.3] + 1e-6 * rng.standard_normal((N, 3))
    v = -G + rng.standard_normal((N, 3))
    a, b, c = DisturbanceObserver(), DisturbanceObserver(), DisturbanceObserver()
    for o in (a, b, c):
        o.reset(2e-3, 0.0)
    ya = np.concatenate([a.process_block(y[k:k + 32], v[k:k + 32]) for k in range(0, N, 32)])
    yb = np.concatenate([b.process_block(y[k:k + 1], v[k:k + 1]) for k in range(N)])
    yc = c.process_block(y, v)
    scale = np.abs(yb).max(axis=(0, 1))  # per estimate
    assert np.all(np.abs(ya - yb).max(axis=(0, 1)) <= 1e-12 * scale)
    assert np.all(np.abs(yc - yb).max(axis=(0, 1)) <= 1e-12 * scale)
    # deterministic
    d = DisturbanceObserver()
    d.reset(2e-3, 0.0)
    assert np.array_equal(np.concatenate([d.process_block(y[k:k + 32], v[k:k + 32]) for k in range(0, N, 32)]), ya)

"""The MBC disturbance observer chain of Sec. 3.1 / 4.2 and Fig. 10a (pure numpy/scipy).

Per decoupled channel k (index dropped), model (9) with ``x = (y, y', eta)``::

    x' = A x + b (v + g),   y = c^T x,   A = [[0,1,0],[0,0,1],[0,0,0]], b = (0,1,0), c = (1,0,0)

and observer (10)::

    x_hat' = A x_hat + b (v + g) + l (y - c^T x_hat).

``l`` is placed with :func:`scipy.signal.place_poles` on the dual pair ``(A^T, c)``
(on frequency-normalised poles for accuracy, see :func:`observer_gain`) so
that ``eig(A - l c^T)`` are the requested error-dynamics eigenvalues (default
-820, -840, -860 1/s: the paper's "820, 840, 860 s^-1" are the moduli of stable eigenvalues).
Because ``(A, c)`` is in observability form,
``det(sI - A + l c^T) = s^3 + l1 s^2 + l2 s + l3``: ``l`` are the coefficients of the
desired characteristic polynomial, which is used as a check (and as the fallback for
repeated poles, which place_poles refuses for a single output).

Transfer functions from the measurement ``y`` (p(s) = s^3 + l1 s^2 + l2 s + l3)::

    y_hat   : (l1 s^2 + l2 s + l3) / p(s)   ~ 1    at low, ~ l1/s    at high frequency
    y'_hat  : (l2 s^2 + l3 s) / p(s)        ~ s    at low, ~ l2/s    at high frequency
    eta_hat : l3 s^2 / p(s)                 ~ s^2  at low, ~ l3/s    at high frequency

All three have relative degree 1, i.e. a stopband slope of -20 dB/decade, whereas
the algebraic differentiator for the n-th derivative falls with -20 (mu - n) dB/decade
(mu = 1 + min(alpha, beta)). Matching the slopes (Fig. 10a) therefore needs a
Butterworth low-pass of order ``mu - n - 1`` after the estimate of the n-th derivative
(n = 0: y_hat, n = 1: y'_hat, n = 2: eta_hat, which at low frequency is the second
derivative y'' minus the known input): orders (4, 3, 2) for mu = 5. For a real mu the
order is ``mu - n - 1`` rounded to the nearest integer, halves rounded up (never less
attenuation than the differentiator in that case), and clipped at 0 (the observer is
not made to fall *slower* than it does by itself).

Discretisation: the observer is discretised with Tustin prewarped at its cutoff
(default: the mean modulus of the poles, 840 rad/s), the low-passes with Tustin
prewarped at ``lowpass_wc`` (840 rad/s), see :mod:`maglev_control.filters`.

Input timing. ``y[k]`` is the sample at ``t_k``; ``v[k]`` is the input held (zero-order
hold) over ``[t_k, t_{k+1})``; the outputs at ``k`` are the estimates at ``t_k``. The
measurement path is plain Tustin (trapezoidal rule). For the *held* input the trapezoid
``h/2 (v[k] + v[k+1])`` would be wrong (and would make the estimate at ``t_k`` depend on
``v[k]``, an algebraic loop with the control law (7) that computes ``v[k]`` from it);
its exact integral over the hold interval is ``h v[k]``. So the input column of the
discretised observer is ``h b`` with zero feedthrough (in scipy's Tustin realisation,
see :func:`maglev_control.lti.tustin`): the estimate at ``t_k`` depends on ``v[0..k-1]``
only, and the control law can use it to compute ``v[k]``. ``h`` is the prewarped step,
so the DC gains are exactly the continuous ones (steady states exact). The response from
``y`` is unchanged by this choice.
"""
from __future__ import annotations

import math
from numbers import Real

import numpy as np
import scipy.linalg

from .filters import butterworth_continuous
from .lti import (LinearFilter, _check_channels, _check_frequency, _check_fs, prewarp_step,
                  ss_append, ss_series, tustin)

__all__ = ["DisturbanceObserver", "model_matrices", "observer_gain", "lowpass_orders"]


def model_matrices() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``A, b, c`` of model (9): a chain of three integrators, input into the second.

    Returns
    -------
    A : ndarray, shape (3, 3)
        Dynamics of x = (y, y', eta).
    b : ndarray, shape (3,)
        Input vector of v + g.
    c : ndarray, shape (3,)
        Output vector (y = c^T x).
    """
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    b = np.array([0.0, 1.0, 0.0])
    c = np.array([1.0, 0.0, 0.0])
    return A, b, c


def _check_poles(poles) -> np.ndarray:
    try:
        p = np.asarray(poles, dtype=complex).ravel()
    except (TypeError, ValueError):
        raise ValueError(f"poles must be three numbers, got {poles!r}") from None
    if p.size != 3:
        raise ValueError(f"the observer of (9) has three error-dynamics eigenvalues; got {p.size} poles")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"poles must be finite, got {poles!r}")
    if np.any(p.real >= 0):
        raise ValueError(
            f"observer poles must be three numbers with negative real parts, 1/s (stable error dynamics: the "
            f"paper's 820, 840, 860 1/s are -820, -840, -860), got {poles!r}")
    # complex poles must come in conjugate pairs (real gain l)
    tol = 1e-9 * np.max(np.abs(p))
    cplx = p[np.abs(p.imag) > tol]
    if cplx.size:
        upper = np.sort_complex(cplx[cplx.imag > 0])
        lower = np.sort_complex(np.conj(cplx[cplx.imag < 0]))
        if upper.size != lower.size or np.any(np.abs(upper - lower) > tol):
            raise ValueError(f"complex poles must come in conjugate pairs, got {poles!r}")
    p = np.where(np.abs(p.imag) > tol, p, p.real)
    return p


def observer_gain(poles=(-820.0, -840.0, -860.0)) -> np.ndarray:
    """Gain ``l`` of (10) with ``eig(A - l c^T) = poles``, via scipy.signal.place_poles on ``(A^T, c)``.

    Parameters
    ----------
    poles : sequence of 3 complex, optional
        Error-dynamics eigenvalues, 1/s: negative real parts, complex ones in conjugate pairs;
        default (-820, -840, -860) (Sec. 4.2).

    Returns
    -------
    ndarray, shape (3,)
        l = (l1, l2, l3), 1/s, 1/s^2, 1/s^3: the coefficients of prod (s - p_i).

    Raises
    ------
    ValueError
        If the poles are not three finite stable eigenvalues in conjugate pairs.
    """
    import scipy.signal  # here, not at import time: it costs ~1 s of start-up per process
    p = _check_poles(poles)
    A, _, c = model_matrices()
    # coefficients of prod (s - p_i) = s^3 + l1 s^2 + l2 s + l3 (observability form)
    l_poly = np.real(np.poly(p))[1:]
    repeated = any(np.sum(np.abs(p - pi) <= 1e-9 * np.abs(pi)) > 1 for pi in p)
    if repeated:
        # place_poles refuses poles repeated more often than rank(c) = 1; the pole
        # placement problem itself has the unique solution l = polynomial coefficients.
        return l_poly
    # place_poles on the raw problem (poles ~ 1e3, l3 ~ 6e8) is only accurate to ~1e-6
    # relative; so place the frequency-normalised poles p/w (|p/w| ~ 1) and scale back:
    # with l_i = w^i lt_i, det(sI - A + l c^T) = w^3 det(sigma I - A + lt c^T), sigma = s/w,
    # an exact identity for this chain of integrators.
    w = float(np.mean(np.abs(p)))
    res = scipy.signal.place_poles(A.T, c.reshape(3, 1), p / w)
    l = res.gain_matrix.ravel().astype(float) * w ** np.arange(1, 4)
    if not np.allclose(l, l_poly, rtol=1e-8, atol=0.0):  # pragma: no cover - scipy sanity check
        raise RuntimeError(f"place_poles gain {l} disagrees with the characteristic polynomial {l_poly}")
    return l


def lowpass_orders(mu: float) -> tuple[int, int, int]:
    """Butterworth orders added after (y_hat, y'_hat, eta_hat) to reach -20 (mu - n) dB/decade.

    The observer alone falls with -20 dB/decade on each path (relative degree 1), so the
    missing order is ``mu - n - 1`` for n = 0, 1, 2; rounded half up, clipped at 0.

    Parameters
    ----------
    mu : float
        1 + min(alpha, beta) of the algebraic differentiator to be matched, > 0.

    Returns
    -------
    tuple of 3 int
        Orders after y_hat, y'_hat and eta_hat ((4, 3, 2) for mu = 5).

    Raises
    ------
    ValueError
        If mu is not a finite number > 0.
    """
    if isinstance(mu, bool) or not isinstance(mu, Real) or not np.isfinite(mu) or mu <= 0:
        raise ValueError(f"mu = 1 + min(alpha, beta) must be a finite number > 0, got {mu!r}")
    return tuple(max(0, math.floor(float(mu) - n - 1 + 0.5)) for n in range(3))


class DisturbanceObserver:
    """Linear disturbance observer (10) on x = (y, y', eta) of (9), with the low-pass filters of Fig. 10a.

    One observer per decoupled channel (3).

    Parameters
    ----------
    fs : float, optional
        Sampling rate, Hz; default 32000.
    poles : sequence of 3 complex, optional
        Error-dynamics eigenvalues, 1/s (real negative, or complex-conjugate pairs with negative
        real part); default (-820, -840, -860).
    g : float, optional
        Gravity, m/s^2.
    lowpass_wc : float, optional
        Cutoff of the added Butterworth low-passes, rad/s; default 840.
    mu : float, optional
        1 + min(alpha, beta) of the algebraic differentiator to be matched; default 5.
    channels : int, optional
        Number of channels; default 3.
    prewarp : float, optional
        Keyword only: Tustin prewarp frequency of the observer, rad/s; default the mean modulus of
        the poles (840 rad/s for the defaults).

    Attributes
    ----------
    gain : ndarray, shape (3,)
        l of (10).
    lowpass_orders : tuple of 3 int
        Orders of the low-passes after y_hat, y'_hat, eta_hat (:func:`lowpass_orders`).
    prewarp : float
        The observer's prewarp frequency, rad/s.
    fs, g : float
        Sampling rate (Hz) and gravity (m/s^2).
    filter : LinearFilter
        The whole chain, inputs (y, v + g), outputs (y_hat, y'_hat, eta_hat).
    observer_discrete : tuple of 4 ndarray
        Ad, Bd, Cd, Dd of the observer alone, same input/output convention, in scipy's Tustin
        coordinates of the unscaled (10); the chain itself uses a power-of-two diagonally
        balanced realisation.

    Raises
    ------
    ValueError
        For invalid poles, g, frequencies or channels, or poles beyond the Nyquist frequency.
    """

    def __init__(self, fs: float = 32000.0, poles=(-820.0, -840.0, -860.0), g: float = 9.81,
                 lowpass_wc: float = 840.0, mu: float = 5.0, channels: int = 3, *,
                 prewarp: float | None = None):
        self.fs = _check_fs(fs)
        self.poles = _check_poles(poles)
        if isinstance(g, bool) or not isinstance(g, Real) or not np.isfinite(g):
            raise ValueError(f"g must be a finite number (m/s^2), got {g!r}")
        self.g = float(g)
        self.lowpass_wc = _check_frequency(lowpass_wc, self.fs, "lowpass_wc")
        self.lowpass_orders = lowpass_orders(mu)
        self.mu = float(mu)
        self.channels = _check_channels(channels)
        if prewarp is None:
            prewarp = float(np.mean(np.abs(self.poles)))
            if not prewarp < np.pi * self.fs:
                raise ValueError(
                    f"observer poles (mean modulus {prewarp:.6g} rad/s) are beyond the Nyquist frequency "
                    f"pi*fs = {np.pi * self.fs:.6g} rad/s: raise fs or slow the observer down")
        self.prewarp = _check_frequency(prewarp, self.fs, "prewarp")
        self.step_eff = prewarp_step(self.fs, self.prewarp)  #: prewarped Tustin step h

        self.A, self.b, self.c = model_matrices()
        self._gain = observer_gain(self.poles)
        l = self._gain
        A_L = self.A - np.outer(l, self.c)

        # Continuous observer, inputs (y, w = v + g), outputs x_hat; balanced by a diagonal
        # power-of-two similarity (scipy.linalg.matrix_balance, exact in floating point)
        # since the physical states y, y', eta differ by factors ~840 and ~840^2.
        _, (scale, _) = scipy.linalg.matrix_balance(A_L, permute=False, separate=True)
        Ac = A_L * (1.0 / scale)[:, None] * scale[None, :]
        Bc = np.column_stack([l, self.b]) / scale[:, None]
        Cc = np.diag(scale)
        Dc = np.zeros((3, 2))
        Ad, Bd, Cd, Dd = tustin(Ac, Bc, Cc, Dc, fs=self.fs, prewarp=self.prewarp)
        # Held input w: exact integral h*b over the hold interval, no feedthrough
        # (see the module docstring).
        Bd = Bd.copy()
        Dd = Dd.copy()
        Bd[:, 1] = self.step_eff * Bc[:, 1]
        Dd[:, 1] = 0.0
        obs = (Ad, Bd, Cd, Dd)
        self._obs_balanced = obs
        # observer alone, unbalanced coordinates (for analysis and tests)
        S, Si = np.diag(scale), np.diag(1.0 / scale)
        self.observer_discrete = (S @ Ad @ Si, S @ Bd, Cd @ Si, Dd)

        lps = [butterworth_continuous(n, self.lowpass_wc) for n in self.lowpass_orders]
        lp_d = ss_append(*[tustin(*sc, fs=self.fs, prewarp=self.lowpass_wc) for sc in lps])
        chain = ss_series(obs, lp_d)
        self.filter = LinearFilter(*chain, channels=self.channels, fs=self.fs)

    @property
    def gain(self) -> np.ndarray:
        """Observer gain ``l = (l1, l2, l3)`` of (10)."""
        return self._gain.copy()

    # ------------------------------------------------------------------ processing
    def _inputs(self, y, v) -> np.ndarray:
        y = np.asarray(y, dtype=float)
        v = np.asarray(v, dtype=float)
        if y.ndim != 2 or y.shape[1] != self.channels:
            raise ValueError(f"y must have shape (M, channels={self.channels}), got {y.shape}")
        if v.shape != y.shape:
            raise ValueError(f"v must have the shape of y {y.shape}, got {v.shape}")
        u = np.empty(y.shape + (2,))
        u[..., 0] = y
        np.add(v, self.g, out=u[..., 1])
        return u

    def process_block(self, y: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Estimates for a block of samples.

        ``v[k]`` does not affect row ``k`` (only later rows), so a control law may compute
        ``v[k]`` from row ``k``. The state is carried across calls; the block length does not
        change the result (to rounding).

        Parameters
        ----------
        y : array_like, shape (M, channels)
            Measurements at t_k, m (already notch-filtered by the sensor stage).
        v : array_like, shape (M, channels)
            Input of (6) held over [t_k, t_{k+1}), m/s^2.

        Returns
        -------
        ndarray, shape (M, channels, 3)
            ``[..., 0] = y_hat`` (m), ``[..., 1] = y'_hat`` (m/s), ``[..., 2] = eta_hat`` (m/s^2)
            at t_k, each after its low-pass.
        """
        return self.filter.process_block(self._inputs(y, v))

    def _u0(self, y0, v0) -> np.ndarray:
        y0 = np.broadcast_to(np.asarray(y0, dtype=float), (self.channels,))
        v0 = np.broadcast_to(np.asarray(v0, dtype=float), (self.channels,))
        return np.column_stack([y0, v0 + self.g])

    def reset(self, y0: np.ndarray, v0: np.ndarray) -> None:
        """Steady state for constant measurements and inputs.

        Then y_hat = y0, y'_hat = 0 and eta_hat = -(v0 + g) (e.g. the plate resting on
        its support with v0 = 0: eta_hat = -g), and the outputs stay constant while the
        inputs do.

        Parameters
        ----------
        y0 : float or array_like, shape (channels,)
            Measurements, m.
        v0 : float or array_like, shape (channels,)
            Inputs v, m/s^2.
        """
        self.filter.reset(self._u0(y0, v0))

    def get_state(self) -> np.ndarray:
        """Internal state of the whole chain; opaque coordinates.

        Returns
        -------
        ndarray, shape (channels, n_states)
        """
        return self.filter.get_state()

    def set_state(self, x) -> None:
        """Set the internal state of the whole chain (as :meth:`get_state` returns it).

        Parameters
        ----------
        x : array_like, shape (channels, n_states)
            The state, in the chain's opaque coordinates.
        """
        self.filter.set_state(x)

    # ------------------------------------------------------------------ analysis
    def frequency_response(self, omega, *, lowpass: bool = True) -> np.ndarray:
        """Discrete responses from ``y`` to (y_hat, y'_hat, eta_hat) (Fig. 9).

        The sensor notch is not part of this chain; multiply by
        ``notch(...).frequency_response(omega)[:, 0, 0][:, None]`` for Fig. 9's curves.

        Parameters
        ----------
        omega : array_like
            Frequencies, rad/s.
        lowpass : bool, optional
            Keyword only: with the low-passes (default), or the observer alone.

        Returns
        -------
        ndarray of complex, shape (len(omega), 3)
            Per unit of y: -, 1/s, 1/s^2.
        """
        if lowpass:
            H = self.filter.frequency_response(omega, self.fs)
        else:
            H = LinearFilter(*self._obs_balanced, channels=1).frequency_response(omega, self.fs)
        return H[:, :, 0]

    def continuous_response(self, omega, *, lowpass: bool = True) -> np.ndarray:
        """The continuous-time counterpart of :meth:`frequency_response` (analysis/tests).

        Parameters
        ----------
        omega : array_like
            Frequencies, rad/s.
        lowpass : bool, optional
            Keyword only: with the (analog) low-passes (default), or the observer alone.

        Returns
        -------
        ndarray of complex, shape (len(omega), 3)
            The module's transfer functions from y at s = j omega.
        """
        import scipy.signal  # here, not at import time: it costs ~1 s of start-up per process
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        s = 1j * omega
        l1, l2, l3 = self._gain
        p = s ** 3 + l1 * s ** 2 + l2 * s + l3
        G = np.column_stack([(l1 * s ** 2 + l2 * s + l3) / p, (l2 * s ** 2 + l3 * s) / p, l3 * s ** 2 / p])
        if lowpass:
            for i, n in enumerate(self.lowpass_orders):
                if n:
                    b, a = scipy.signal.butter(n, self.lowpass_wc, analog=True)
                    G[:, i] *= np.polyval(b, s) / np.polyval(a, s)
        return G

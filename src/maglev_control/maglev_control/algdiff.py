"""Algebraic differentiators: design, discretisation and analysis (Appendix A).

Pure numpy/scipy; no ROS imports.  All times are in s, angular frequencies in
rad/s, and the n-th derivative kernel ``g^(n)`` is in 1/s^(n+1).

Continuous-time estimator (Appendix A, eq. (A.1))::

    xhat^(n)(t) = int_0^T g^(n)(tau) x(t - tau) dtau,      g = g^{(alpha,beta)}_{N,T,theta}

    g(tau) = 2/T w^{(alpha,beta)}(nu) sum_{j=0}^N P_j(theta)/||P_j||^2 P_j(nu),
    nu = 1 - 2 tau / T,  w^{(alpha,beta)}(nu) = (1-nu)^alpha (1+nu)^beta,

with the Jacobi polynomials ``P_j = P_j^{(alpha,beta)}``; for N = 0 this is the
Beta kernel (B.8).  Exact derivatives follow from DLMF 18.9.16 applied n times
(d/dtau = -2/T d/dnu)::

    g^(n)(tau) = 2/T (4/T)^n sum_j P_j(theta)/||P_j||^2 (j+1)_n
                 (1-nu)^(alpha-n) (1+nu)^(beta-n) P_{j+n}^{(alpha-n,beta-n)}(nu),

which requires min(alpha, beta) > n - 1 (Appendix A).  The estimate is delayed
by delta_t of Appendix A (:attr:`AlgebraicDifferentiator.delay`).

Cutoff frequency.  ``wc`` uses the definition of the AlgDiff toolbox
(Othmane 2022; Othmane, Kiltz, Rudolph 2022, Int. J. Syst. Sci.): with
mu = 1 + min(alpha, beta) and kappa = |alpha - beta|, the amplitude of G is
bounded for large omega by |r|/(omega T)^mu + |s|/(omega T)^(mu+kappa), and wc
is where the dominant asymptote crosses 0 dB:
(wc T)^mu = max(|r|, |s|) for alpha = beta and |r| otherwise
(:meth:`AlgebraicDifferentiator._wc_times_T`).  For N = 0, alpha = beta this is
wc T = (Gamma(2 alpha + 2) / Gamma(alpha + 1))^(1/(alpha+1)).  AlgDiff 2.4
takes max(r, s) without absolute values when it computes wc from T but with
absolute values when it computes T from wc; here |r|, |s| are used for both, so
the two directions are inverse to each other (they agree with AlgDiff whenever
r, s > 0, e.g. for every N = 0 design).

Discretisation (Appendix A and Sec. 3.3.1, the sums after eq. (25)) with
T = n_s t_s::

    xhat^(n)[k + theta_m] = 1/Phi_n sum_{j=0}^{L-1} w_n[j] x[k - j],
    Phi_n = t_s^n / n! sum_j w_n[j] (-j)^n,

so that the normalised weights ``w_n/Phi_n`` (:meth:`DiscreteDifferentiator.weights`,
newest sample first) satisfy sum_j w[j] (-j t_s)^n / n! = 1.  Methods:

* ``midpoint``: L = n_s, w_n[j] = t_s g^(n)((j + 1/2) t_s), shift theta_m = 1/2.
* ``trapezoidal``: L = n_s + 1, nodes j t_s, end weights halved, theta_m = 0.
* ``simpson``: L = n_s + 1, nodes j t_s, composite Simpson 1/3 rule
  (t_s/3 [1, 4, 2, ..., 4, 1]), theta_m = 0.  For odd n_s the 1/3 rule covers
  the newest n_s - 3 intervals and Simpson's 3/8 rule (3 t_s/8 [1, 3, 3, 1]) the
  oldest three, so the window stays exactly T (n_s = 1 is rejected).
  AlgDiff 2.4's "simpson rule" differs (it evaluates the kernel on
  linspace(0, T, L) with L rounded up to a multiple of 3, i.e. not on the
  sampling grid); its Simpson weights are not comparable with these.

Trapezoidal and Simpson evaluate g^(n) at tau = 0 and tau = T, so they need
min(alpha, beta) >= n (g^(n) is unbounded at the window ends otherwise); the
mid-point rule only needs min(alpha, beta) > n - 1.

The discrete estimate of a method is delayed by delta_t - theta_m t_s
(:attr:`DiscreteDifferentiator.delay`).

Discretisation error (Kiltz 2017, Sec. 3.4.2; Othmane et al. 2022; Table 1)::

    J_n = int_0^Omega |G_{n,d}(w) - (jw)^n G(w)|^2 dw / int_0^Omega |(jw)^n G(w)|^2 dw,
    Omega = pi / t_s,  reported as 20 log10(J_n) dB,

with G_{n,d}(w) = e^{-j w theta_m t_s} sum_j w[j] e^{-j w j t_s}, i.e. the
discrete response is referred to the time instant k + theta_m it estimates
(Appendix A), so the *known* half-sample shift of the mid-point rule is
removed before comparing; the discrete delay delta_t - theta_m t_s is not an
error.  This is also how AlgDiff evaluates its discrete spectra.  Without the
shift the mid-point J_2 is dominated by |e^{j w t_s/2} - 1|^2 ~ (w t_s/2)^2
(-34.5/-65.5/-70.0 dB for alpha = beta = 2/3/4 at wc = 840 rad/s), which
cannot give Table 1's -222 dB.  Both
integrals are evaluated by composite Gauss-Legendre quadrature on panels of
width pi/T (the integrands are band-limited to "time" T), the continuous
spectrum by Gauss-Jacobi quadrature of its defining integral.

Table 1 (N = 0, fs = 32 kHz, alpha = beta in {2, 3, 4}), 20 log10(J_2) in dB;
this module at the caption's wc = 840 rad/s, at wc = 640 rad/s, and the paper::

                 wc = 840 rad/s           wc = 640 rad/s           paper
    mid-point    -64.8  -123.1  -210.4    -67.2  -130.7  -222.1    -67.1  -130.6  -222.1
    trapezoidal  -54.2  -113.0  -209.0    -56.6  -120.7  -220.7    -56.5  -120.7  -220.7
    Simpson      -19.8  -19.1   -19.1     -19.7  -19.1   -19.1     -22.5  -33.4   -31.2

(n_s = 149/205/261 at 840 rad/s, 195/269/342 at 640 rad/s.)  The paper's
mid-point and trapezoidal values are those of wc = 640 rad/s (to the
truncated last digit), not of the 840 rad/s in the caption; AlgDiff 2.4's
``get_discretizationError`` (trapezoidal rule on 1000 points; needs
np.trapz = np.trapezoid under numpy 2) gives the same numbers as this
module for both cutoffs, so the definition of J_n used here (shift removed,
Omega = pi/t_s, normalised weights) is the paper's.  Simpson: the composite
rule's alternating 4/3, 2/3 factors modulate the kernel with (-1)^j, which
mirrors one third of the estimator's response to the Nyquist frequency, so
J_n -> (1/3)^2, i.e. -19.1 dB for every n and alpha.  AlgDiff 2.4's off-grid
Simpson gives -17.5/-19.1/-18.9 dB (640 rad/s); the paper's Simpson row matches
neither, but every variant confirms the ranking mid-point < trapezoidal <<
Simpson and the paper's choice of the mid-point rule.

Batch evaluation (:meth:`DiscreteDifferentiator.apply`).  The sums above over a
whole recorded signal, by overlap-save FFT convolution (scipy.fft, real
transforms) with the kernels' spectra cached and the forward transforms shared
by all requested orders; the signal's mean is taken out before the transforms
so their rounding error scales with its variation.  Equal to np.convolve (the
direct sums, as in AlgDiff's ``estimateDer``) to about 1e-13 of the estimate's
range, and 2x (one order) to 3.5x (orders 0, 1, 2 together) faster than it on
1e6 samples with n_s = 261 (bench/bench_estimator.py).  For streaming, see
:mod:`.recursive_fir` and :class:`.estimation.DifferentiatorBank`.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy import fft as sfft
from scipy import special

#: Discretisation methods and their shift theta_m (in samples, Appendix A).
METHOD_SHIFT = {"midpoint": 0.5, "trapezoidal": 0.0, "simpson": 0.0}
_METHOD_ALIASES = {"mid-point": "midpoint", "mid_point": "midpoint",
                   "trapezoid": "trapezoidal", "simpson rule": "simpson"}
#: Derivative orders reported by :func:`design`.
DESIGN_ORDERS = (0, 1, 2)
#: Gauss-Legendre nodes per panel of width pi/T in :meth:`DiscreteDifferentiator.discretisation_error`.
_J_NODES_PER_PANEL = 12
#: Work-array budget (complex entries) for chunked spectrum evaluation.
_CHUNK = 1 << 21
#: Windows shorter than this are convolved directly by :meth:`DiscreteDifferentiator.apply`.
_FFT_MIN_TAPS = 32
#: Samples per overlap-save batch (bounds the work arrays of :func:`_overlap_save`).
_OLS_BATCH = 1 << 16


def _real(value, name: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return out


def _positive(value, name: str) -> float:
    out = _real(value, name)
    if out <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return out


def _order(n) -> int:
    if isinstance(n, (bool, np.bool_)) or int(n) != n or n < 0:
        raise ValueError(f"derivative order n must be a non-negative integer, got {n!r}")
    return int(n)


def _normalise_method(method: str) -> str:
    key = str(method).strip().lower()
    key = _METHOD_ALIASES.get(key, key)
    if key not in METHOD_SHIFT:
        raise ValueError(f"unknown discretisation method {method!r}; "
                         f"choose one of {', '.join(METHOD_SHIFT)}")
    return key


def _log_jacobi_norm_sq(j: int, a: float, b: float) -> float:
    """log ||P_j^{(a,b)}||^2 for the inner product of Appendix A (DLMF 18.3)."""
    log2 = (a + b + 1.0) * math.log(2.0)
    if j == 0:
        return log2 + special.gammaln(a + 1) + special.gammaln(b + 1) - special.gammaln(a + b + 2)
    return (log2 + special.gammaln(j + a + 1) + special.gammaln(j + b + 1)
            - special.gammaln(j + a + b + 1) - special.gammaln(j + 1)
            - math.log(2 * j + a + b + 1))


@lru_cache(maxsize=64)
def _gauss_jacobi(m: int, a: float, b: float):
    nodes, weights = special.roots_jacobi(m, a, b)
    nodes.setflags(write=False)
    weights.setflags(write=False)
    return nodes, weights


def amplitude_phase(response) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude (linear) and unwrapped phase (rad) of a complex frequency response.

    Parameters
    ----------
    response : array_like of complex
        A frequency response, e.g. :meth:`AlgebraicDifferentiator.spectrum`.

    Returns
    -------
    amplitude, phase : ndarray
        ``abs(response)`` and its phase unwrapped along the last axis, rad.
    """
    response = np.asarray(response)
    return np.abs(response), np.unwrap(np.angle(response))


class AlgebraicDifferentiator:
    """Continuous-time algebraic differentiator g^{(alpha,beta)}_{N,T,theta} (Appendix A).

    Parameters
    ----------
    alpha, beta : float
        Weight-function exponents, > -1.  The n-th derivative needs min(alpha, beta) > n - 1.
    N : int, optional
        Truncation order of the generalised Fourier expansion, >= 0; default 0.
    T : float, optional
        Window length, s; default 1.
    theta : float, optional
        Delay parameter in [-1, 1]; default 0 for N = 0 and the largest root of
        P_{N+1}^{(alpha,beta)} for N >= 1 (minimal delay, as in AlgDiff).

    Raises
    ------
    ValueError
        For parameters outside these ranges.
    """

    def __init__(self, alpha: float, beta: float, N: int = 0, T: float = 1.0,
                 theta: float | None = None):
        alpha = _real(alpha, "alpha")
        beta = _real(beta, "beta")
        if alpha <= -1.0 or beta <= -1.0:
            raise ValueError(f"alpha and beta must be > -1, got alpha={alpha}, beta={beta}")
        if isinstance(N, (bool, np.bool_)) or int(N) != N or N < 0:
            raise ValueError(f"N must be a non-negative integer, got {N!r}")
        N = int(N)
        T = _positive(T, "T")
        if theta is None:
            theta = 0.0 if N == 0 else float(np.max(special.roots_jacobi(N + 1, alpha, beta)[0]))
        else:
            theta = _real(theta, "theta")
            if not -1.0 <= theta <= 1.0:
                raise ValueError(f"theta must lie in [-1, 1], got {theta}")
        self._alpha, self._beta, self._N, self._T, self._theta = alpha, beta, N, T, theta
        # Expansion coefficients P_j(theta) / ||P_j||^2, j = 0..N.
        self._coef = np.array([special.eval_jacobi(j, alpha, beta, theta)
                               * math.exp(-_log_jacobi_norm_sq(j, alpha, beta))
                               for j in range(N + 1)])
        self._quad_cache: dict = {}
        self._grid_cache: dict = {}

    # -- construction ------------------------------------------------------
    @classmethod
    def from_cutoff(cls, alpha, beta, N, wc, ts=None, theta=None) -> "AlgebraicDifferentiator":
        """Design from the cutoff frequency (AlgDiff definition, module docstring).

        T = (wc T)/wc with (wc T) from :meth:`_wc_times_T`; if ts is given, T is floored to
        n_s ts and the actual cutoff is ``cutoff_frequency``.

        Parameters
        ----------
        alpha, beta, N, theta
            As the class.
        wc : float
            Cutoff frequency, rad/s.
        ts : float, optional
            Sampling period, s; T is then a whole number n_s >= 1 of samples.

        Returns
        -------
        AlgebraicDifferentiator

        Raises
        ------
        ValueError
            For invalid parameters, or a window shorter than one sampling period.
        """
        wc = _positive(wc, "wc")
        proto = cls(alpha, beta, N, 1.0, theta)
        return cls._floored(proto, proto._wc_times_T() / wc, ts)

    @classmethod
    def from_window(cls, alpha, beta, N, T, ts=None, theta=None) -> "AlgebraicDifferentiator":
        """Design from the window length.

        Parameters
        ----------
        alpha, beta, N, theta
            As the class.
        T : float
            Window length, s.
        ts : float, optional
            Sampling period, s; T is then floored to a whole number n_s >= 1 of samples.

        Returns
        -------
        AlgebraicDifferentiator

        Raises
        ------
        ValueError
            For invalid parameters, or a window shorter than one sampling period.
        """
        proto = cls(alpha, beta, N, T, theta)
        return cls._floored(proto, proto.T, ts)

    @classmethod
    def _floored(cls, proto, T, ts):
        if ts is None:
            return cls(proto.alpha, proto.beta, proto.N, T, proto.theta)
        ts = _positive(ts, "ts")
        n_s = math.floor(T / ts * (1.0 + 1e-12))
        if n_s < 1:
            raise ValueError(f"window T = {T:.6g} s is shorter than one sampling period "
                             f"ts = {ts:.6g} s; lower wc or raise fs")
        return cls(proto.alpha, proto.beta, proto.N, n_s * ts, proto.theta)

    # -- parameters --------------------------------------------------------
    alpha = property(lambda self: self._alpha, doc="weight exponent alpha (at tau = 0 end)")
    beta = property(lambda self: self._beta, doc="weight exponent beta (at tau = T end)")
    N = property(lambda self: self._N, doc="truncation order N")
    T = property(lambda self: self._T, doc="window length T, s")
    theta = property(lambda self: self._theta, doc="delay parameter theta in [-1, 1]")

    @property
    def mu(self) -> float:
        """Stop-band slope mu = 1 + min(alpha, beta) (amplitude falls 20 mu dB/decade)."""
        return 1.0 + min(self._alpha, self._beta)

    def __repr__(self) -> str:
        return (f"AlgebraicDifferentiator(alpha={self._alpha}, beta={self._beta}, N={self._N}, "
                f"T={self._T!r}, theta={self._theta!r})")

    def check_order(self, n) -> int:
        """Check that the n-th derivative can be estimated: min(alpha, beta) > n - 1 (Appendix A).

        Parameters
        ----------
        n : int
            Derivative order, >= 0.

        Returns
        -------
        int
            n.

        Raises
        ------
        ValueError
            If n is not a non-negative integer or min(alpha, beta) <= n - 1.
        """
        n = _order(n)
        if not min(self._alpha, self._beta) > n - 1:
            raise ValueError(f"derivative order n={n} needs min(alpha, beta) > n - 1 = {n - 1}, "
                             f"got alpha={self._alpha}, beta={self._beta}")
        return n

    def allows(self, n) -> bool:
        """Whether the n-th derivative can be estimated (min(alpha, beta) > n - 1).

        Parameters
        ----------
        n : int
            Derivative order.

        Returns
        -------
        bool
        """
        try:
            self.check_order(n)
        except ValueError:
            return False
        return True

    def exactness_degree(self, n) -> int:
        """Degree of exactness gamma (Kiltz 2017) of the n-th derivative estimate.

        Polynomials of degree <= gamma are differentiated exactly up to the delay.

        Parameters
        ----------
        n : int
            Derivative order (:meth:`check_order`).

        Returns
        -------
        int
            n + N + 1 for N = 0 or theta a root of P_{N+1}, n + N otherwise.
        """
        n = self.check_order(n)
        a, b, N = self._alpha, self._beta, self._N
        if N == 0:
            return n + 1
        scale = max(1.0, abs(float(special.eval_jacobi(N + 1, a, b, 1.0))))
        root = abs(float(special.eval_jacobi(N + 1, a, b, self._theta))) <= 1e-10 * scale
        return n + N + 1 if root else n + N

    # -- time domain -------------------------------------------------------
    def _kernel_nu(self, nu, n: int) -> np.ndarray:
        """g^(n) as a function of nu = 1 - 2 tau/T (module docstring), zero for |nu| > 1."""
        a, b, T = self._alpha, self._beta, self._T
        nu = np.asarray(nu, dtype=float)
        inside = np.abs(nu) <= 1.0
        x = np.where(inside, nu, 0.0)
        series = np.zeros_like(x)
        for j, c in enumerate(self._coef):
            rising = math.exp(special.gammaln(j + 1 + n) - special.gammaln(j + 1))
            series += c * rising * special.eval_jacobi(j + n, a - n, b - n, x)
        with np.errstate(divide="ignore", invalid="ignore"):
            weight = np.power(1.0 - x, a - n) * np.power(1.0 + x, b - n)
            out = 2.0 / T * (4.0 / T) ** n * weight * series
        return np.where(inside, out, 0.0)

    def kernel(self, tau, n: int = 0) -> np.ndarray:
        """The kernel g^(n)(tau) of Appendix A, zero outside [0, T].

        Derivatives via DLMF 18.9.16 (module docstring).  For n - 1 < min(alpha, beta) < n the
        value at the corresponding window end is inf.

        Parameters
        ----------
        tau : array_like
            Times, s.
        n : int, optional
            Derivative order (:meth:`check_order`); default 0.

        Returns
        -------
        ndarray
            g^(n)(tau), 1/s^(n+1), shaped like `tau`.
        """
        n = self.check_order(n)
        tau = np.asarray(tau, dtype=float)
        return self._kernel_nu(1.0 - 2.0 * tau / self._T, n)

    @property
    def delay(self) -> float:
        """Estimation delay delta_t, s (Appendix A): (alpha+1)/(alpha+beta+2) T for N = 0, else (1 - theta) T / 2."""
        if self._N == 0:
            return (self._alpha + 1.0) / (self._alpha + self._beta + 2.0) * self._T
        return (1.0 - self._theta) * self._T / 2.0

    # -- frequency domain --------------------------------------------------
    def _wc_times_T(self) -> float:
        """Dimensionless product wc T of the AlgDiff cutoff definition (module docstring).

        r = sum_i c_i / Gamma(mu+kappa+i) P_i, s = sum_i (-1)^i c_i / Gamma(mu+i) P_i with
        c_i = (2 mu + kappa + 2 i - 1) Gamma(2 mu + kappa + i - 1) and
        P_i = P_i^{(mu-1, mu+kappa-1)}(sigma theta), sigma = sign(beta - alpha) (+1 if equal).
        """
        a, b = self._alpha, self._beta
        mu, kappa = self.mu, abs(b - a)
        sigma = 1.0 if b >= a else -1.0
        r = s = 0.0
        for i in range(self._N + 1):
            z = 2 * mu + kappa + i - 1  # (z + i) Gamma(z) == Gamma(z + 1) for i = 0
            if i == 0:
                log_c, sign_c = special.gammaln(z + 1), special.gammasgn(z + 1)
            else:
                log_c = math.log(z + i) + special.gammaln(z)
                sign_c = special.gammasgn(z)
            p = special.eval_jacobi(i, mu - 1, mu + kappa - 1, sigma * self._theta)
            r += sign_c * math.exp(log_c - special.gammaln(mu + kappa + i)) * p
            s += (-1) ** i * sign_c * math.exp(log_c - special.gammaln(mu + i)) * p
        level = max(abs(r), abs(s)) if kappa == 0.0 else abs(r)
        return level ** (1.0 / mu)

    @property
    def cutoff_frequency(self) -> float:
        """Cutoff frequency wc in rad/s for this T (AlgDiff definition, module docstring)."""
        return self._wc_times_T() / self._T

    def _quadrature(self, c_max: float):
        """Gauss-Jacobi nodes nu_i and weights W_i p(nu_i) exact enough for
        e^{-j c (1 - nu)}, |c| <= c_max (p: polynomial part of the kernel)."""
        need = (c_max + 10.0 * c_max ** (1.0 / 3.0) + self._N + 40.0) / 2.0
        m = int(32 * 2 ** (math.ceil(2.0 * math.log2(max(need, 32.0) / 32.0)) / 2.0))
        key = (m, self._alpha, self._beta)
        if key not in self._quad_cache:
            nu, wts = _gauss_jacobi(m, self._alpha, self._beta)
            poly = np.zeros_like(nu)
            for j, c in enumerate(self._coef):
                poly += c * special.eval_jacobi(j, self._alpha, self._beta, nu)
            self._quad_cache[key] = (nu, wts * poly)
        return self._quad_cache[key]

    def _J_grid(self, omega_max: float):
        """Composite Gauss-Legendre grid on [0, omega_max] (panels pi/T) with G on it, cached."""
        key = (omega_max, _J_NODES_PER_PANEL)
        if key not in self._grid_cache:
            omega, wq = _panel_grid(omega_max, math.pi / self._T)
            self._grid_cache[key] = (omega, wq, self.transfer(omega))
        return self._grid_cache[key]

    def transfer(self, omega) -> np.ndarray:
        """The transfer function G(j omega) = int_0^T g(tau) e^{-j omega tau} dtau (G(0) = 1).

        Evaluated as int_{-1}^{1} w^{(alpha,beta)}(nu) p(nu) e^{-j omega T (1-nu)/2} dnu by
        Gauss-Jacobi quadrature with enough nodes for each |omega| T (absolute error ~1e-15).

        Parameters
        ----------
        omega : array_like
            Angular frequencies, rad/s.

        Returns
        -------
        ndarray of complex
            G(j omega), -, shaped like `omega`.
        """
        omega = np.asarray(omega, dtype=float)
        flat = omega.ravel()
        order = np.argsort(np.abs(flat))
        out = np.empty(flat.shape, dtype=complex)
        for start in range(0, flat.size, 512):  # blocks of sorted frequencies
            block = order[start:start + 512]
            nu, amp = self._quadrature(0.5 * self._T * abs(flat[block[-1]]))
            lag = 0.5 * self._T * (1.0 - nu)  # tau at the nodes, s
            step = max(1, _CHUNK // nu.size)
            for k in range(0, block.size, step):
                idx = block[k:k + step]
                out[idx] = np.exp(-1j * np.outer(flat[idx], lag)) @ amp
        return out.reshape(omega.shape)

    def spectrum(self, omega, n: int = 0) -> np.ndarray:
        """Frequency response (j omega)^n G(j omega) of the n-th derivative estimator (A.1).

        Use :func:`amplitude_phase` for amplitude and phase.

        Parameters
        ----------
        omega : array_like
            Angular frequencies, rad/s.
        n : int, optional
            Derivative order (:meth:`check_order`); default 0.

        Returns
        -------
        ndarray of complex
            The response, (rad/s)^n, shaped like `omega`.
        """
        n = self.check_order(n)
        omega = np.asarray(omega, dtype=float)
        return (1j * omega) ** n * self.transfer(omega)


def _simpson_factors(n_s: int) -> np.ndarray:
    """Composite Simpson factors (multiples of t_s) on nodes j t_s, j = 0..n_s (module docstring)."""
    if n_s < 2:
        raise ValueError(f"Simpson's rule needs at least 2 samples per window, got n_s={n_s}")
    q = np.zeros(n_s + 1)
    m = n_s if n_s % 2 == 0 else n_s - 3  # intervals covered by the 1/3 rule
    if m > 0:
        q[0:m + 1:2] += 2.0 / 3.0
        q[1:m:2] += 4.0 / 3.0
        q[0] -= 1.0 / 3.0
        q[m] -= 1.0 / 3.0
    if n_s % 2:
        q[m:m + 4] += np.array([3.0, 9.0, 9.0, 3.0]) / 8.0
    return q


class DiscreteDifferentiator:
    """FIR realisation of an :class:`AlgebraicDifferentiator` sampled with ts (Appendix A).

    Parameters
    ----------
    diff : AlgebraicDifferentiator
        The continuous differentiator; its T must be a whole number n_s of ts (use
        ``from_cutoff``/``from_window`` with ``ts``).
    ts : float
        Sampling period, s.
    method : str, optional
        ``"midpoint"`` (default), ``"trapezoidal"`` or ``"simpson"`` (module docstring; aliases
        such as "mid-point" are accepted).

    Attributes
    ----------
    n_samples : int
        n_s = T / ts.
    L : int
        Number of taps (n_s for the mid-point rule, n_s + 1 otherwise).
    shift : float
        The method's shift theta_m, samples.

    Raises
    ------
    ValueError
        For an unknown method, a T that is not a whole number of samples, or Simpson's rule with
        n_s < 2.
    """

    def __init__(self, diff: AlgebraicDifferentiator, ts: float, method: str = "midpoint"):
        if not isinstance(diff, AlgebraicDifferentiator):
            raise ValueError("diff must be an AlgebraicDifferentiator")
        ts = _positive(ts, "ts")
        self.method = _normalise_method(method)
        ratio = diff.T / ts
        n_s = int(round(ratio))
        if n_s < 1 or abs(ratio - n_s) > 1e-9 * max(1.0, ratio):
            raise ValueError(f"T = {diff.T:.9g} s is not a whole number of samples ts = {ts:.9g} s "
                             f"(T/ts = {ratio:.9g}); design with ts= to floor T")
        if self.method == "simpson" and n_s < 2:
            raise ValueError(f"Simpson's rule needs at least 2 samples per window, got n_s={n_s}")
        self.diff = diff
        self.ts = ts
        self.n_samples = n_s
        #: shift theta_m of the method in samples (Appendix A)
        self.shift = METHOD_SHIFT[self.method]
        self.L = n_s if self.method == "midpoint" else n_s + 1
        self._cache: dict[int, np.ndarray] = {}

    def __repr__(self) -> str:
        return f"DiscreteDifferentiator({self.diff!r}, ts={self.ts!r}, method={self.method!r})"

    @property
    def nodes(self) -> np.ndarray:
        """Quadrature nodes tau_j = (j + theta_m) t_s in s, j = 0..L-1."""
        return (np.arange(self.L) + self.shift) * self.ts

    def check_order(self, n) -> int:
        """Like :meth:`AlgebraicDifferentiator.check_order`, for this method.

        Trapezoidal and Simpson also need min(alpha, beta) >= n because they sample g^(n) at the
        window ends.

        Parameters
        ----------
        n : int
            Derivative order.

        Returns
        -------
        int
            n.

        Raises
        ------
        ValueError
            If the n-th derivative cannot be estimated with this method.
        """
        n = self.diff.check_order(n)
        if self.method != "midpoint" and min(self.diff.alpha, self.diff.beta) < n:
            raise ValueError(f"the {self.method} rule samples g^({n}) at the window ends, where it "
                             f"is unbounded for min(alpha, beta) < {n}; use the mid-point rule")
        return n

    def allows(self, n) -> bool:
        """Whether the n-th derivative can be estimated with this method (:meth:`check_order`).

        Parameters
        ----------
        n : int
            Derivative order.

        Returns
        -------
        bool
        """
        try:
            self.check_order(n)
        except ValueError:
            return False
        return True

    def raw_weights(self, n: int) -> np.ndarray:
        """Unnormalised weights w_n[j] = t_s q_j g^(n)(tau_j), newest sample first.

        Parameters
        ----------
        n : int
            Derivative order (:meth:`check_order`).

        Returns
        -------
        ndarray, shape (L,)
            w_n (q_j: the method's quadrature factors), 1/s^n.
        """
        n = self.check_order(n)
        n_s = self.n_samples
        nu = 1.0 - 2.0 * (np.arange(self.L) + self.shift) / n_s  # exact at the window ends
        w = self.ts * self.diff._kernel_nu(nu, n)
        if self.method == "trapezoidal":
            w[0] *= 0.5
            w[-1] *= 0.5
        elif self.method == "simpson":
            w *= _simpson_factors(n_s)
        return w

    def normalisation(self, n: int) -> float:
        """The normalisation Phi_n = t_s^n / n! sum_j w_n[j] (-j)^n (Appendix A).

        Parameters
        ----------
        n : int
            Derivative order (:meth:`check_order`).

        Returns
        -------
        float
            Phi_n, -.
        """
        w = self.raw_weights(n)
        j = np.arange(self.L, dtype=float)
        return float(self.ts ** n / math.factorial(n) * np.sum(w * (-j) ** n))

    def weights(self, n: int) -> np.ndarray:
        """Normalised weights w_n[j]/Phi_n, newest sample first: xhat^(n)[k] = sum_j w[j] x[k-j].

        Parameters
        ----------
        n : int
            Derivative order (:meth:`check_order`).

        Returns
        -------
        ndarray, shape (L,)
            The weights, 1/s^n (a copy).
        """
        n = self.check_order(n)
        if n not in self._cache:
            w = self.raw_weights(n) / self.normalisation(n)
            w.setflags(write=False)
            self._cache[n] = w
        return self._cache[n].copy()

    def estimate(self, x, n: int) -> np.ndarray:
        """Causal FIR estimate xhat^(n)[k] = sum_j w[j] x[k-j], delayed by :attr:`delay`.

        Parameters
        ----------
        x : array_like, shape (n_x,)
            Samples x[0..n_x-1], 1/ts apart.
        n : int
            Derivative order (:meth:`check_order`).

        Returns
        -------
        ndarray, shape (n_x,)
            xhat^(n)[k] for k >= L-1 (NaN before), units of x per s^n.
        """
        x = np.asarray(x, dtype=float)
        w = self.weights(n)
        out = np.full(x.shape, np.nan)
        if x.size >= w.size:
            out[w.size - 1:] = np.convolve(x, w, mode="valid")
        return out

    def apply(self, x, n=0, axis: int = -1, algorithm: str = "auto") -> np.ndarray:
        """Batch (offline) estimates xhat^(n)[k] = sum_j w[j] x[k-j] along `axis` (NaN for k < L-1).

        The same sums as :meth:`estimate` (np.convolve, which AlgDiff's ``estimateDer`` also uses)
        for signals of any shape and several orders at once: n an int gives an array shaped like
        x, a sequence of orders an array (len(n),) + x.shape.  Delayed by :attr:`delay`.

        The fft result equals the direct one to about 1e-13 of the estimate's range
        (bench/bench_estimator.py).

        Parameters
        ----------
        x : array_like
            Samples, 1/ts apart along `axis`.
        n : int or sequence of int, optional
            Derivative order(s) (:meth:`check_order`); default 0.
        axis : int, optional
            The time axis of `x`; default the last.
        algorithm : {"auto", "direct", "fft"}, optional
            ``"direct"`` (np.convolve per lane), ``"fft"`` (overlap-save, see
            :func:`_overlap_save`), ``"auto"`` (fft unless the window or the signal is short).

        Returns
        -------
        ndarray
            Shaped like x for an int n, (len(n),) + x.shape for a sequence; NaN for k < L-1.

        Raises
        ------
        ValueError
            For an unknown algorithm or an order the method cannot estimate.
        """
        orders = [n] if np.ndim(n) == 0 else list(n)
        ws = [self.weights(k) for k in orders]
        x = np.asarray(x, dtype=float)
        lanes = np.moveaxis(x, axis, -1)
        N = lanes.shape[-1]
        flat = lanes.reshape(-1, N)
        L = self.L
        if algorithm not in ("auto", "direct", "fft"):
            raise ValueError(f"algorithm must be auto, direct or fft, got {algorithm!r}")
        if algorithm == "auto":
            algorithm = "fft" if L >= _FFT_MIN_TAPS and N >= 4 * L else "direct"
        out = np.full((len(orders),) + flat.shape, np.nan)
        if N >= L:
            if algorithm == "direct":
                for i, w in enumerate(ws):
                    for r in range(flat.shape[0]):
                        out[i, r, L - 1:] = np.convolve(flat[r], w, mode="valid")
            else:
                nfft = _fft_length(N, L)
                spectra = [self._spectrum_cache(k, nfft) for k in orders]
                _overlap_save(flat, spectra, [float(np.sum(w)) for w in ws], L, nfft, out[:, :, L - 1:])
        out = np.moveaxis(out.reshape((len(orders),) + lanes.shape), -1, axis if axis < 0 else axis + 1)
        return out[0] if np.ndim(n) == 0 else out

    def _spectrum_cache(self, n: int, nfft: int) -> np.ndarray:
        key = ("rfft", n, nfft)
        if key not in self._cache:
            spec = sfft.rfft(self.weights(n), nfft)
            spec.setflags(write=False)
            self._cache[key] = spec
        return self._cache[key]

    @property
    def delay(self) -> float:
        """Delay of the discrete estimate in s: delta_t - theta_m t_s."""
        return self.diff.delay - self.shift * self.ts

    def spectrum(self, omega, n: int, shifted: bool = False) -> np.ndarray:
        """DTFT sum_j w[j] e^{-j omega j t_s} of :meth:`weights` (== scipy.signal.freqz(weights(n), 1, omega ts)).

        Parameters
        ----------
        omega : array_like
            Angular frequencies, rad/s.
        n : int
            Derivative order (:meth:`check_order`).
        shifted : bool, optional
            Multiply by e^{-j omega theta_m t_s}: the response referred to the instant k + theta_m
            that the method estimates (G_{n,d} of J_n); default False.

        Returns
        -------
        ndarray of complex
            The response, (rad/s)^n, shaped like `omega`.
        """
        omega = np.asarray(omega, dtype=float)
        z = np.exp(-1j * omega * self.ts)
        out = np.polynomial.polynomial.polyval(z, self.weights(n))
        if shifted and self.shift:
            out = out * np.exp(-1j * omega * self.shift * self.ts)
        return out

    def discretisation_error(self, n: int, omega_max: float | None = None) -> float:
        """The discretisation error J_n (module docstring).

        Parameters
        ----------
        n : int
            Derivative order (:meth:`check_order`).
        omega_max : float, optional
            Upper end Omega of the integrals, rad/s; default the Nyquist frequency pi/t_s.

        Returns
        -------
        float
            J_n, - (linear).
        """
        n = self.check_order(n)
        omega_max = math.pi / self.ts if omega_max is None else _positive(omega_max, "omega_max")
        omega, wq, G = self.diff._J_grid(omega_max)
        cont = (1j * omega) ** n * G
        disc = self.spectrum(omega, n, shifted=True)
        return float(np.sum(wq * np.abs(disc - cont) ** 2) / np.sum(wq * np.abs(cont) ** 2))

    def discretisation_error_db(self, n: int) -> float:
        """20 log10(J_n) in dB, as in Table 1 (-inf if J_n == 0).

        Parameters
        ----------
        n : int
            Derivative order (:meth:`check_order`).

        Returns
        -------
        float
            The error on [0, pi/t_s], dB.
        """
        J = self.discretisation_error(n)
        return float(20.0 * np.log10(J)) if J > 0 else -math.inf


def _fft_length(N: int, L: int) -> int:
    """Overlap-save transform length: the power of two >= 4 L (at least 1024), or one block for
    short signals.  Measured on 1e6 samples in batches of _OLS_BATCH: L = 86, 261, 754 are fastest
    at 1024, 1024..4096 and 4096 (8192 and up are 1.3..1.5x slower, 1024 at L = 754 2.7x)."""
    size = max(1024, 1 << math.ceil(math.log2(4 * L)))
    return size if size < N + L - 1 else sfft.next_fast_len(N + L - 1, real=True)


def _overlap_save(x, spectra, gains, L: int, nfft: int, out) -> None:
    """Linear convolutions, valid part, of the rows of x (lanes, N) with the kernels whose nfft-point
    rfft are `spectra` (sum of each kernel: `gains`), written to out (len(spectra), lanes, N - L + 1).

    Overlap-save: blocks of nfft samples advancing by nfft - L + 1; each block is transformed once
    for all kernels (scipy.fft, real transforms), multiplied by each spectrum and transformed back;
    the last nfft - L + 1 samples of each block are the valid outputs.  Each lane's mean c is
    removed first and c sum(w) added back (in the DC bin), so the rounding error of the transforms
    scales with the signal's variation rather than with its offset (a gap of 2 mm moving by
    micrometres).  The signal is processed in batches of about _OLS_BATCH samples, which keeps
    the work arrays in cache.  scipy.signal.oaconvolve does the same convolution but per kernel,
    with the kernel's transform recomputed and the whole signal's blocks in memory at once.
    """
    step = nfft - L + 1
    n_out = out.shape[-1]
    per = max(1, _OLS_BATCH // step)  # blocks per batch
    seg = np.empty((per - 1) * step + nfft)
    last = len(spectra) - 1
    for r in range(x.shape[0]):
        lane = x[r]
        c = float(np.mean(lane))
        for b0 in range(0, n_out, per * step):
            n_here = min(per * step, n_out - b0)
            nb = -(-n_here // step)
            need = (nb - 1) * step + nfft
            stop = min(lane.size - b0, need)
            np.subtract(lane[b0:b0 + stop], c, out=seg[:stop])
            seg[stop:need] = 0.0
            spec = sfft.rfft(sliding_window_view(seg[:need], nfft)[::step], axis=1)
            for i, (S, g) in enumerate(zip(spectra, gains)):
                prod = np.multiply(spec, S, out=spec if i == last else None)
                prod[:, 0] += c * g * nfft
                y = sfft.irfft(prod, nfft, axis=1)
                o = out[i, r, b0:b0 + n_here]
                full = n_here // step
                o[:full * step].reshape(full, step)[:] = y[:full, L - 1:]
                if full < nb:
                    o[full * step:] = y[full, L - 1:L - 1 + n_here - full * step]


def _panel_grid(upper: float, width: float, nodes: int = _J_NODES_PER_PANEL):
    """Composite Gauss-Legendre nodes and weights on [0, upper], panels of width <= width."""
    panels = max(1, int(math.ceil(upper / width * (1.0 - 1e-12))))
    x, w = np.polynomial.legendre.leggauss(nodes)
    edges = np.linspace(0.0, upper, panels + 1)
    half = 0.5 * np.diff(edges)
    mid = 0.5 * (edges[1:] + edges[:-1])
    omega = (mid[:, None] + half[:, None] * x[None, :]).ravel()
    weights = (half[:, None] * w[None, :]).ravel()
    return omega, weights


def _finite_or_none(value: float):
    return float(value) if value is not None and math.isfinite(value) else None


def design(alpha, beta, N, fs, wc=None, T=None, theta=None, method="midpoint") -> dict:
    """Design and analyse a sampled algebraic differentiator; returns a JSON-ready dict.

    Exactly one of wc or T must be given.  T is floored to n_s/fs and the actual cutoff reported.

    Parameters
    ----------
    alpha, beta : float
        Weight exponents (Appendix A).
    N : int
        Truncation order.
    fs : float
        Sample rate, Hz.
    wc : float, optional
        Cutoff frequency, rad/s.
    T : float, optional
        Window length, s.
    theta : float, optional
        Delay parameter (default as :class:`AlgebraicDifferentiator`).
    method : str, optional
        Discretisation method; default "midpoint".

    Returns
    -------
    dict
        Keys: alpha, beta, N, theta, mu, fs, ts, method, T, n_samples, L, wc, wc_requested,
        T_requested, delay (s, continuous delta_t), delay_discrete (s), J ("0", "1", "2" -> dB or
        None), J_by_method (method -> the same), weights ("0", "1", "2" -> list, newest sample
        first, or None), notes (why entries are None).

    Raises
    ------
    ValueError
        If not exactly one of wc and T is given, or the design is impossible.
    """
    fs = _positive(fs, "fs")
    ts = 1.0 / fs
    method = _normalise_method(method)
    if (wc is None) == (T is None):
        raise ValueError("give exactly one of wc (cutoff, rad/s) or T (window, s)")
    if wc is not None:
        diff = AlgebraicDifferentiator.from_cutoff(alpha, beta, N, wc, ts=ts, theta=theta)
    else:
        diff = AlgebraicDifferentiator.from_window(alpha, beta, N, T, ts=ts, theta=theta)
    discs = {m: DiscreteDifferentiator(diff, ts, m) for m in METHOD_SHIFT
             if m == method or m != "simpson" or diff.T / ts >= 2 - 1e-9}
    disc = discs[method]
    notes = []
    J_by_method = {}
    for m, d in discs.items():
        J_by_method[m] = {str(n): (_finite_or_none(d.discretisation_error_db(n))
                                   if d.allows(n) else None) for n in DESIGN_ORDERS}
    weights = {}
    for n in DESIGN_ORDERS:
        if disc.allows(n):
            weights[str(n)] = [float(v) for v in disc.weights(n)]
        else:
            weights[str(n)] = None
            try:
                disc.check_order(n)
            except ValueError as exc:
                notes.append(f"order {n}: {exc}")
    return {
        "alpha": diff.alpha, "beta": diff.beta, "N": diff.N, "theta": diff.theta, "mu": diff.mu,
        "fs": fs, "ts": ts, "method": method,
        "T": diff.T, "n_samples": disc.n_samples, "L": disc.L,
        "wc": diff.cutoff_frequency,
        "wc_requested": None if wc is None else float(wc),
        "T_requested": None if T is None else float(T),
        "delay": diff.delay, "delay_discrete": disc.delay,
        "J": J_by_method[method], "J_by_method": J_by_method,
        "weights": weights, "notes": notes,
    }

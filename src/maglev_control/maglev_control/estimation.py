"""Streaming estimation for every law at once (Sec. 3.3, Fig. 10).

MFC path (Fig. 10b): mid-point-discretised algebraic differentiators give
y_hat^(n)[k] = sum_j w_n[j] y[k-j], n = 0, 1 (Sec. 3.3.1), and the unknown part
of each ultra-local model by (24b) with eps = t_s,

    f_hat[k] = sum_j w_2[j] y[k-1-j] - b sum_j w_0[j] s[k-1-j],

where s is the applied input of that law's choice (v, F~, u, or i scaled by
y_ref/y, see laws.input_scale) and b its constant signed gain. The estimator
keeps the two FIR sums separately (``mfc_ydd`` and ``g_s``) and the controller
forms f_hat with its live gain (:func:`disturbance_estimate`), so a gain change
acts on the law and the estimate at once.

MBC path (Fig. 10a): the disturbance observer (10) with its low-pass filters,
driven by the applied v.

All windows come from one contiguous history, and the estimate at a sample is
a fixed function of the samples (DifferentiatorBank: direct sums, or for long
windows fed sample by sample the recursion of recursive_fir), so the
per-sample and the per-block paths give identical results on the same
evaluation path (and agree to about 1e-11 of the range across paths).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from . import recursive_fir
from .algdiff import AlgebraicDifferentiator, DiscreteDifferentiator
from .allocation import INPUT_KINDS
from .laws import input_scale
from .observer import DisturbanceObserver

N_KINDS = len(INPUT_KINDS)
_I = INPUT_KINDS.index("i")
_dot = np.dot


def disturbance_estimate(ydd_shifted, g_s, b):
    """Eq. (24b) discretised (Sec. 3.3.1): f_hat = (g'' * y) - b (g * s), eps = t_s."""
    return ydd_shifted - b * g_s


@dataclass
class Estimates:
    """Estimates at one control instant (time t, s); SI units."""

    t: float
    y: np.ndarray  #: latest conditioned measurement y_1..y_3, m
    mfc_y: np.ndarray  #: differentiator y_hat, m
    mfc_yd: np.ndarray  #: differentiator y'_hat, m/s
    mfc_ydd: np.ndarray  #: sum_j w_2[j] y[k-1-j], m/s^2
    g_s: np.ndarray  #: (4, 3) sum_j w_0[j] s[k-1-j] per input kind
    mbc_y: np.ndarray  #: observer y_hat after low-pass, m
    mbc_yd: np.ndarray  #: observer y'_hat after low-pass, m/s
    mbc_eta: np.ndarray  #: observer eta_hat after low-pass, m/s^2
    delay: float = 0.0  #: discrete delay of the differentiator estimates, s
    valid: bool = True
    reason: str = ""

    def f_hat(self, kind: str, b: float) -> np.ndarray:
        """f_hat of the ultra-local model with input choice `kind` and signed gain b."""
        return disturbance_estimate(self.mfc_ydd, self.g_s[INPUT_KINDS.index(kind)], b)


@dataclass(frozen=True)
class EstimatorConfig:
    """Design of the estimators (defaults: Sec. 4.1, 4.2)."""

    alpha: float = 4.0  #: differentiator alpha
    beta: float = 4.0  #: differentiator beta
    N: int = 0  #: differentiator truncation order
    wc: float = 840.0  #: differentiator cutoff, rad/s (used when T == 0)
    T: float = 0.0  #: differentiator window, s (0: design from wc)
    theta: float = float("nan")  #: differentiator theta (nan: toolbox default)
    method: str = "midpoint"  #: discretisation: midpoint | trapezoidal | simpson
    observer_poles: tuple = (-820.0, -840.0, -860.0)  #: error-dynamics eigenvalues, 1/s
    observer_lowpass_wc: float = 840.0  #: cutoff of the observer's extra low-pass filters, rad/s

    def differentiator(self, fs: float) -> DiscreteDifferentiator:
        theta = None if math.isnan(self.theta) else self.theta
        ts = 1.0 / fs
        if self.T > 0:
            cont = AlgebraicDifferentiator.from_window(self.alpha, self.beta, self.N, self.T, ts=ts, theta=theta)
        else:
            cont = AlgebraicDifferentiator.from_cutoff(self.alpha, self.beta, self.N, self.wc, ts=ts, theta=theta)
        return DiscreteDifferentiator(cont, ts, self.method)


class DifferentiatorBank:
    """Sliding-window FIR sums of the MFC path over one contiguous history.

    Columns of the history: y_1..y_3, then s[kind, channel] for the four input
    kinds. Rows: samples, oldest first.

    Two evaluations of the same sums (Sec. 3.3.1, Appendix A):

    * ``direct``: one product of the stacked weights (4, L+1) with the window (L+1, 15) per
      estimate, O(L) per estimate;
    * ``recursive``: the moment recursion of :mod:`.recursive_fir` for weights that are
      polynomials in the tap index (integer alpha, beta), O(alpha + beta) per sample whatever L,
      equal to the direct sums within about 1e-11 of their range.

    ``path="auto"`` (default) picks the one that :func:`.recursive_fir.modelled_cost_us` predicts
    faster for the block size M of the first push (the recursion wins for estimates every sample
    and long windows; with blocks of M >= 32 the single direct product is cheaper across the
    Fig. 6 grid), keeping the direct path unless the recursion is predicted at least
    RECURSIVE_GAIN cheaper. ``path`` reports the choice (None before the first push).
    On either path an estimate is a fixed function of the samples and the sample index, so
    feeding samples one at a time or in blocks gives identical results when the path is the same.
    """

    def __init__(self, diff: DiscreteDifferentiator, channels: int = 3, capacity: int | None = None,
                 path: str = "auto"):
        if path not in ("auto", "direct", "recursive"):
            raise ValueError(f"path must be auto, direct or recursive, got {path!r}")
        self.diff = diff
        self.channels = channels
        self.L = diff.L
        self.width = channels * (1 + N_KINDS)
        self.capacity = max(capacity or 0, 4 * (self.L + 1), 8192)
        self._hist = np.zeros((self.capacity, self.width))
        hist3 = self._hist.reshape(self.capacity, 1 + N_KINDS, channels)
        self._hy, self._hs = hist3[:, 0], hist3[:, 1:]  # views: y (cap, 3), s (cap, 4, 3)
        self._w = self.capacity // 2  # rows written (the first half: zeros, as after reset)
        self._n = 0  # samples pushed since the reset; the newest has index _n - 1
        self.requested_path = path
        self.block = None  # M of the first push
        self._build(diff)

    def _build(self, diff: DiscreteDifferentiator) -> None:
        """Stacked coefficient rows over a window of L+1 samples (newest last), and the recursion
        where the weights are polynomials; raises (changing nothing) if the requested path is impossible."""
        L = diff.L
        w0, w1, w2 = diff.weights(0), diff.weights(1), diff.weights(2)
        C = np.zeros((4, L + 1))
        C[0, 1:] = w0[::-1]  # y_hat[k]: samples k-L+1..k
        C[1, 1:] = w1[::-1]  # y'_hat[k]
        C[2, :-1] = w2[::-1]  # eps = t_s: samples k-L..k-1
        C[3, :-1] = w0[::-1]  # input sums, eps = t_s
        structure = recursive_fir.kernel_structure(diff, shift=1)
        fir = self._recursion(C, structure) if self.requested_path == "recursive" else None
        if self.requested_path == "recursive" and fir is None:
            raise ValueError(f"the recursive path needs integer alpha, beta (polynomial kernels); got "
                             f"alpha={diff.diff.alpha}, beta={diff.diff.beta}")
        self.diff, self.L, self._C, self._span = diff, L, C, L + 1
        self._structure, self._fir = structure, fir
        self.path = None
        self._recursive = False
        self._out = np.zeros((4, self.width))
        self._views(self._out)
        if self.block is not None:
            self._choose(self.block)

    def _views(self, out) -> None:
        c = self.channels
        self._result = (out[0, :c], out[1, :c], out[2, :c], out[3, c:].reshape(N_KINDS, c))

    @staticmethod
    def _recursion(C, structure):
        """The recursion for the stacked weights C, or None if they are not polynomials (checked by the fit)."""
        if structure is None:
            return None
        try:
            return recursive_fir.SlidingPolynomialFIR(recursive_fir.WindowPolynomial.fit(C[:, ::-1], *structure))
        except recursive_fir.NotPolynomialError:
            return None

    def modelled_costs(self, block: int) -> dict:
        """Modelled us per estimate of both paths for estimates every `block` samples (None: not polynomial)."""
        if self._structure is None:
            return {"direct": None, "recursive": None}
        shape = recursive_fir.engine_shape(self.L + 1, *self._structure)
        return recursive_fir.modelled_cost_us(self.L + 1, 4, self.width, block, shape["nz"], shape["K"],
                                              shape["S"], shape["e1"])

    def _choose(self, block: int) -> None:
        self.block = int(block)
        if self.requested_path != "auto":
            self.path = self.requested_path
        elif self._structure is None:
            self.path = "direct"
        else:
            cost = self.modelled_costs(self.block)
            faster = cost["recursive"] < recursive_fir.RECURSIVE_GAIN * cost["direct"]
            if faster and self._fir is None:
                self._fir = self._recursion(self._C, self._structure)  # built only when it is used
            self.path = "recursive" if faster and self._fir is not None else "direct"
        self._recursive = self.path == "recursive"
        if self._recursive:
            self._fir.reset()

    def redesign(self, diff: DiscreteDifferentiator) -> None:
        """New weights on the same history (a design change keeps the past samples)."""
        if diff.L + 1 > self.capacity // 2:
            raise ValueError(f"differentiator window of {diff.L} samples exceeds the history of {self.capacity}")
        self._build(diff)

    def reset(self, y0, s0) -> None:
        """Fill the history with constant y0 (3,) and inputs s0 (4, 3)."""
        row = np.concatenate([np.asarray(y0, float).reshape(-1), np.asarray(s0, float).reshape(-1)])
        self._hist[:] = row
        self._w = self.capacity // 2
        self._n = 0
        if self._fir is not None:
            self._fir.reset()

    def push(self, y, s) -> None:
        """Append samples: y (M, 3), s (M, 4, 3)."""
        M = len(y)
        w = self._w
        end = w + M
        if end > self.capacity or self.path is None:
            w = self._prepare(M)
            end = w + M
        self._hy[w:end] = y
        self._hs[w:end] = s
        self._w = end
        self._n += M

    def _prepare(self, M: int) -> int:
        """Before a push of M rows: choose the path (first push) and compact the history if full."""
        if self.path is None:
            self._choose(M)
        w = self._w
        if w + M > self.capacity:
            keep = self.capacity // 2
            self._hist[:keep] = self._hist[w - keep:w]
            w = self._w = keep
        return w

    def estimate(self):
        """(y_hat, y'_hat, y''-sum, g_s (4, 3)) at the newest sample.

        Views of an internal buffer: valid until the next call (copy to keep them)."""
        w = self._w
        if self._recursive:
            out = self._fir.estimate(self._hist, w, self._n - 1)
            if out is not self._out:
                self._out = out
                self._views(out)
            return self._result
        _dot(self._C, self._hist[w - self._span:w], self._out)
        return self._result


class EstimatorStage:
    """The estimation stage: conditioned y + applied inputs -> Estimates of every law."""

    def __init__(self, config: EstimatorConfig | None = None, fs: float = 32000.0, g: float = 9.81):
        self.config = config or EstimatorConfig()
        self.fs = float(fs)
        self.g = float(g)
        self.bank = DifferentiatorBank(self.config.differentiator(self.fs))
        self.observer = self._observer(self.config)
        self._y_last = np.full(3, np.nan)
        self._v_last = np.zeros(3)
        self.n = 0  # samples processed
        self.started = False

    def _observer(self, cfg: EstimatorConfig) -> DisturbanceObserver:
        return DisturbanceObserver(fs=self.fs, poles=tuple(cfg.observer_poles), g=self.g,
                                   lowpass_wc=cfg.observer_lowpass_wc, mu=1.0 + min(cfg.alpha, cfg.beta))

    @property
    def delay(self) -> float:
        """Discrete delay of the differentiator estimates, s (Appendix A)."""
        return self.bank.diff.delay

    def reconfigure(self, config: EstimatorConfig) -> list[str]:
        """Apply a new design; returns what was rebuilt. Invalid designs raise and change nothing."""
        diff = config.differentiator(self.fs)  # validates first
        observer = self._observer(config)
        rebuilt = []
        old = self.config
        if any(getattr(old, k) != getattr(config, k) for k in ("alpha", "beta", "N", "wc", "T", "method")) or \
                not (math.isnan(old.theta) and math.isnan(config.theta) or old.theta == config.theta):
            self.bank.redesign(diff)
            rebuilt.append(f"differentiator (n_s = {diff.n_samples}, delay = {diff.delay * 1e3:.3f} ms)")
        if (old.observer_poles != config.observer_poles or old.observer_lowpass_wc != config.observer_lowpass_wc
                or min(old.alpha, old.beta) != min(config.alpha, config.beta)):
            observer.reset(np.nan_to_num(self._y_last), self._v_last)
            self.observer = observer
            rebuilt.append("observer")
        self.config = config
        return rebuilt

    @staticmethod
    def _signals(applied, y) -> np.ndarray:
        """Input signals s (M, 4, 3) of the MFC estimators: applied inputs (4, 3) held over samples y (M, 3).

        The current enters (20) through gamma_i(y) i, so its signal is i y_ref / y at each sample.
        """
        s = np.empty((y.shape[0],) + np.shape(applied))
        s[:] = applied
        s[:, _I] *= input_scale("i", y)
        return s

    def reset(self, y0, applied0) -> None:
        """Steady state for a plate at rest at y0 (3,) with applied inputs applied0 (4, 3)."""
        self._y_last = np.asarray(y0, dtype=float).copy()
        self._v_last = np.asarray(applied0, dtype=float)[0].copy()
        self.bank.reset(y0, self._signals(applied0, self._y_last[None])[0])
        self.observer.reset(self._y_last, self._v_last)
        self.n = 0
        self.started = True

    def restart(self) -> None:
        """Start again as at the first block: the next block sets the initial state (plate at rest at its
        first sample, no input). Used after the current driver re-arms: the inputs applied meanwhile were
        not the commanded ones."""
        self.started = False

    @property
    def differentiator(self) -> DiscreteDifferentiator:
        """The discrete differentiator in use (design, n_s, delay)."""
        return self.bank.diff

    def process_block(self, y, applied, t: float, valid: bool = True, reason: str = "") -> Estimates:
        """Process M conditioned samples y (M, 3) that saw the held inputs `applied` (4, 3).

        t is the time of the newest sample (the control instant), s. The first
        block also sets the initial state (plate at rest at its first sample).
        """
        y = np.asarray(y, dtype=float)
        if not self.started:
            self.reset(np.nan_to_num(y[0], nan=5.5e-3), applied)
        M = y.shape[0]
        applied = np.asarray(applied, dtype=float)
        v = np.empty((M, 3))  # the applied v, held over the block
        v[:] = applied[0]
        self.bank.push(y, self._signals(applied, y))
        x_mbc = self.observer.process_block(y, v)[-1]
        y_hat, yd_hat, ydd, g_s = self.bank.estimate()
        self._y_last = y[-1].copy()
        self._v_last = applied[0].copy()
        self.n += M
        ok = valid and bool(np.isfinite(y_hat).all() and np.isfinite(x_mbc).all())
        return Estimates(t=t, y=y[-1].copy(), mfc_y=y_hat.copy(), mfc_yd=yd_hat.copy(), mfc_ydd=ydd.copy(),
                         g_s=g_s.copy(), mbc_y=x_mbc[:, 0].copy(), mbc_yd=x_mbc[:, 1].copy(),
                         mbc_eta=x_mbc[:, 2].copy(), delay=self.delay, valid=ok,
                         reason=reason if not valid else ("" if ok else "non-finite estimate"))

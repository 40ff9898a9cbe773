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

import copy
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from maglev_common.jit import kernel
from maglev_common.state import Memory

from . import recursive_fir
from .algdiff import AlgebraicDifferentiator, DiscreteDifferentiator
from .laws import current_scale, disturbance_estimate
# the estimates vector the kernels fill (the fields of :class:`Estimates`, in this order), by name
from .layout import (EST_FIELDS, EST_SIZE, G_S, INPUT_KINDS, MBC_ETA, MBC_Y, MBC_YD, MFC_Y, MFC_YD,  # noqa: F401
                     MFC_YDD, N_KINDS)  # (EST_FIELDS: the layout the estimates follow)
from .lti import filter_block
from .observer import DisturbanceObserver


@kernel
def input_signals(applied, y, s):
    """The input signals of the MFC estimators: the applied inputs of the samples.

    The current enters (20) through gamma_i(y) i, so its signal is i y_ref / y at each sample
    (:func:`.laws.current_scale`); v, F~ and u are taken as they are.

    Parameters
    ----------
    applied : ndarray, shape (R, 4, 3)
        Inputs applied, rows v (m/s^2), F~ (N), u (A^2/m^2), i (A) (allocation.INPUT_KINDS), one column per
        channel: R = 1, held over the block; R = M, one per sample (per-sample commands, option 2b).
    y : ndarray, shape (M, 3)
        Conditioned measurements, m.
    s : ndarray, shape (M, 4, 3)
        Filled with the input signals s[k, kind, channel].
    """
    held = applied.shape[0] == 1
    for k in range(y.shape[0]):
        a = applied[0] if held else applied[k]
        for kind in range(4):
            for c in range(3):
                s[k, kind, c] = a[kind, c]
        for c in range(3):
            s[k, 3, c] = a[3, c] * current_scale(y[k, c])


@kernel
def push_samples(hist, pos, y, s):
    """Append M samples to the estimators' history (the columns of :class:`DifferentiatorBank`).

    Parameters
    ----------
    hist : ndarray, shape (capacity, 15)
        Rows of samples, oldest first: y_1..y_3, then the input signals s[kind, channel] of the
        kinds v, F~, u, i (allocation.INPUT_KINDS). When full, the newest half moves to the front.
    pos : ndarray of int64, shape (2,)
        (rows written, samples pushed since the reset); both advance by M.
    y : ndarray, shape (M, 3)
        Conditioned measurements, m.
    s : ndarray, shape (M, 4, 3)
        Input signals (:func:`input_signals`).
    """
    M = y.shape[0]
    capacity = hist.shape[0]
    w = pos[0]
    if w + M > capacity:
        keep = capacity // 2
        hist[:keep] = hist[w - keep:w]
        w = keep
    for k in range(M):
        for c in range(3):
            hist[w, c] = y[k, c]
        for kind in range(4):
            for c in range(3):
                hist[w, 3 + 3 * kind + c] = s[k, kind, c]
        w += 1
    pos[0] = w
    pos[1] += M


@kernel
def direct_sums(C, hist, end, out):
    """The MFC sums of Sec. 3.3.1 and (24b) at the newest sample, by the direct FIR.

    The 21 sums run in scalar accumulators (kept in registers; accumulating into an array would
    store at every tap and cost about 30 times more).

    Parameters
    ----------
    C : ndarray, shape (4, L + 1)
        The stacked weights of :class:`DifferentiatorBank`, newest tap last: rows w_0 and w_1 for
        y_hat and y'_hat (samples k-L+1..k), w_2 and w_0 shifted by one sample (eps = t_s in (24b):
        samples k-L..k-1).
    hist : ndarray, shape (capacity, 15)
        The history of :func:`push_samples`.
    end : int
        One past the row of the newest sample k; the window is the ``C.shape[1]`` rows before it.
    out : ndarray, shape (>= 21,)
        Filled with ``out[0:3]`` = y_hat (m), ``out[3:6]`` = y'_hat (m/s), ``out[6:9]`` =
        sum_j w_2[j] y[k-1-j] (m/s^2), ``out[9:21]`` = sum_j w_0[j] s[k-1-j] per input kind and
        channel (units of each input kind).
    """
    base = end - C.shape[1]
    y0 = y1 = y2 = d0 = d1 = d2 = a0 = a1 = a2 = 0.0
    v0 = v1 = v2 = f0 = f1 = f2 = u0 = u1 = u2 = i0 = i1 = i2 = 0.0
    for j in range(C.shape[1]):
        r = hist[base + j]
        w0, w1, w2, ws = C[0, j], C[1, j], C[2, j], C[3, j]
        y0 += w0 * r[0]
        y1 += w0 * r[1]
        y2 += w0 * r[2]
        d0 += w1 * r[0]
        d1 += w1 * r[1]
        d2 += w1 * r[2]
        a0 += w2 * r[0]
        a1 += w2 * r[1]
        a2 += w2 * r[2]
        v0 += ws * r[3]
        v1 += ws * r[4]
        v2 += ws * r[5]
        f0 += ws * r[6]
        f1 += ws * r[7]
        f2 += ws * r[8]
        u0 += ws * r[9]
        u1 += ws * r[10]
        u2 += ws * r[11]
        i0 += ws * r[12]
        i1 += ws * r[13]
        i2 += ws * r[14]
    out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7], out[8] = y0, y1, y2, d0, d1, d2, a0, a1, a2
    out[9], out[10], out[11], out[12], out[13], out[14] = v0, v1, v2, f0, f1, f2
    out[15], out[16], out[17], out[18], out[19], out[20] = u0, u1, u2, i0, i1, i2


@kernel
def estimate_block(y, applied, g, hist, pos, C, oA, oB, oC, oD, ox, out, s, u, x, scratch):
    """The estimation stage's arithmetic for one block (direct path): history, observer, sums.

    Parameters
    ----------
    y : ndarray, shape (M, 3)
        Conditioned measurements, m.
    applied : ndarray, shape (R, 4, 3)
        Inputs applied, rows v, F~, u, i (allocation.INPUT_KINDS): R = 1 held over the block, R = M one per
        sample (:func:`input_signals`).
    g : float
        Gravity of model (9), m/s^2.
    hist, pos, C
        The bank's history, its positions and stacked weights (:func:`push_samples`,
        :func:`direct_sums`).
    oA, oB, oC, oD, ox
        The MBC chain (observer (10) and its low-passes, Fig. 10a) and its state (3, n).
    out : ndarray, shape (30,)
        Filled with the estimates in the order of :data:`EST_FIELDS`.
    s, u, x, scratch : ndarray, shapes (M, 4, 3), (M, 3, 2), (M, 3, 3), (n,)
        Scratch space (input signals, the observer's inputs and outputs, the observer's).

    Returns
    -------
    bool
        True if every estimate is finite.
    """
    M = y.shape[0]
    input_signals(applied, y, s)
    push_samples(hist, pos, y, s)
    held = applied.shape[0] == 1
    for k in range(M):
        for c in range(3):
            u[k, c, 0] = y[k, c]
            u[k, c, 1] = (applied[0, 0, c] if held else applied[k, 0, c]) + g
    filter_block(oA, oB, oC, oD, ox, u, x, scratch)
    direct_sums(C, hist, pos[0], out)
    finite = True
    for c in range(3):
        for n in range(3):
            out[MBC_Y + 3 * n + c] = x[M - 1, c, n]
    for i in range(MFC_Y, MFC_Y + 3):  # y_hat
        if not np.isfinite(out[i]):
            finite = False
    for i in range(MBC_Y, EST_SIZE):  # the MBC chain's outputs
        if not np.isfinite(out[i]):
            finite = False
    return finite


@dataclass
class Estimates:
    """Estimates at one control instant; SI units.

    Parameters
    ----------
    t : float
        Time of the newest sample (the control instant), s.
    y : ndarray, shape (3,)
        Latest conditioned measurement y_1..y_3, m.
    mfc_y, mfc_yd : ndarray, shape (3,)
        Differentiator estimates y_hat (m) and y'_hat (m/s), Sec. 3.3.1.
    mfc_ydd : ndarray, shape (3,)
        sum_j w_2[j] y[k-1-j], the y-part of (24b), m/s^2.
    g_s : ndarray, shape (4, 3)
        sum_j w_0[j] s[k-1-j] per input kind (allocation.INPUT_KINDS), the input part of (24b).
    mbc_y, mbc_yd, mbc_eta : ndarray, shape (3,)
        Observer (10) estimates y_hat (m), y'_hat (m/s), eta_hat (m/s^2), each after its low-pass.
    delay : float
        Discrete delay of the differentiator estimates, s (Appendix A).
    valid : bool
        False if the conditioned block was invalid or an estimate is not finite.
    reason : str
        Why the estimates are invalid ("" when valid).
    """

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

    def vector(self) -> np.ndarray:
        """The estimates as one vector in the order of :data:`EST_FIELDS` (what the kernels take).

        Returns
        -------
        ndarray, shape (30,)
            mfc_y, mfc_yd, mfc_ydd, g_s (row by row), mbc_y, mbc_yd, mbc_eta.
        """
        return np.concatenate([self.mfc_y, self.mfc_yd, self.mfc_ydd, np.ravel(self.g_s), self.mbc_y, self.mbc_yd,
                               self.mbc_eta]).astype(float)

    def f_hat(self, kind: str, b: float) -> np.ndarray:
        """f_hat of (24b) for one input choice (:func:`.laws.disturbance_estimate`).

        Parameters
        ----------
        kind : str
            Input choice, one of allocation.INPUT_KINDS ("v", "F", "u", "i").
        b : float
            Signed constant input gain of the ultra-local model (:meth:`.laws.Gains.input_gain`).

        Returns
        -------
        ndarray, shape (3,)
            f_hat per channel, m/s^2.
        """
        return disturbance_estimate(self.mfc_ydd, self.g_s[INPUT_KINDS.index(kind)], b)


@dataclass(frozen=True)
class EstimatorConfig:
    """Design of the estimators (defaults: Sec. 4.1, 4.2).

    Parameters
    ----------
    alpha, beta : float
        Differentiator weight exponents (Appendix A), > -1; min(alpha, beta) > 1 for the second
        derivative of (24b).
    N : int
        Differentiator truncation order.
    wc : float
        Differentiator cutoff, rad/s (used when T == 0).
    T : float
        Differentiator window, s (0: designed from wc); floored to whole samples.
    theta : float
        Differentiator theta in [-1, 1] (NaN: the toolbox default).
    method : str
        Discretisation: "midpoint", "trapezoidal" or "simpson" (Table 1).
    observer_poles : tuple of 3 float
        Error-dynamics eigenvalues of the observer (10), 1/s.
    observer_lowpass_wc : float
        Cutoff of the observer's extra low-pass filters (Fig. 10a), rad/s.
    """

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
        """The discrete differentiator of this design (Appendix A), its window floored to whole samples.

        Parameters
        ----------
        fs : float
            Sample rate f_s, Hz.

        Returns
        -------
        DiscreteDifferentiator

        Raises
        ------
        ValueError
            If the design is impossible (e.g. a window shorter than one sample).
        """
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
    kinds. Rows: samples, oldest first (:func:`push_samples`).

    Two evaluations of the same sums (Sec. 3.3.1, Appendix A):

    * ``direct``: the kernel :func:`direct_sums`, O(L) per estimate; the path of the
      compiled loop;
    * ``recursive``: the moment recursion of :mod:`.recursive_fir` for weights that are
      polynomials in the tap index (integer alpha, beta), O(alpha + beta) per sample whatever L,
      equal to the direct sums within about 1e-11 of their range.

    ``path="auto"`` (default) picks the one that :func:`.recursive_fir.modelled_cost_us` predicts
    faster for the block size M of the first push, keeping the direct path unless the recursion's
    predicted cost is below RECURSIVE_GAIN (0.8) times the direct path's (with the compiled direct
    sums that is beyond every window of the paper's grids). ``path`` reports the choice (None
    before the first push). On either path an estimate is a fixed function of the samples and the
    sample index, so feeding samples one at a time or in blocks gives identical results when the
    path is the same.

    Parameters
    ----------
    diff : DiscreteDifferentiator
        The differentiator whose weights w_0, w_1, w_2 the sums use.
    channels : int, optional
        Must be 3 (the three decoupled channels).
    capacity : int, optional
        Rows of the history; at least max(4 (L + 1), 8192).
    path : {"auto", "direct", "recursive"}, optional
        How the sums are evaluated (above).

    Attributes
    ----------
    hist : ndarray, shape (capacity, 15)
        The history (:func:`push_samples`).
    pos : ndarray of int64, shape (2,)
        Rows written, samples pushed since the reset.
    C : ndarray, shape (4, L + 1)
        The stacked weights (:func:`direct_sums`).
    out : ndarray, shape (30,)
        The estimates vector the direct path fills.
    path : str or None
        The path in use.

    Raises
    ------
    ValueError
        For an unknown path, channels other than 3, or ``path="recursive"`` with weights that are
        not polynomials (non-integer alpha, beta).
    """

    def __init__(self, diff: DiscreteDifferentiator, channels: int = 3, capacity: int | None = None,
                 path: str = "auto"):
        if path not in ("auto", "direct", "recursive"):
            raise ValueError(f"path must be auto, direct or recursive, got {path!r}")
        if channels != 3:
            raise ValueError(f"the estimators run on the three decoupled channels, got channels={channels}")
        self.diff = diff
        self.channels = channels
        self.L = diff.L
        self.width = channels * (1 + N_KINDS)
        self.capacity = max(capacity or 0, 4 * (self.L + 1), 8192)
        self.hist = np.zeros((self.capacity, self.width))
        self.pos = np.array([self.capacity // 2, 0], dtype=np.int64)  # rows written (the first half: zeros), samples
        self.requested_path = path
        self.block = None  # M of the first push
        self.out = np.zeros(EST_SIZE)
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
        self.diff, self.L, self.C = diff, L, C
        self._structure, self._fir = structure, fir
        self.path = None
        self._recursive = False
        if self.block is not None:
            self._choose(self.block)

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
        """Modelled cost of both paths (:func:`.recursive_fir.modelled_cost_us`).

        Parameters
        ----------
        block : int
            Samples per estimate (the block size M).

        Returns
        -------
        dict
            ``{"direct": us, "recursive": us}`` per estimate; both None when the weights are not
            polynomials (no recursion).
        """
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
                self._fir = self._recursion(self.C, self._structure)  # built only when it is used
            self.path = "recursive" if faster and self._fir is not None else "direct"
        self._recursive = self.path == "recursive"
        if self._recursive:
            self._fir.reset()

    def redesign(self, diff: DiscreteDifferentiator) -> None:
        """New weights on the same history (a design change keeps the past samples).

        Parameters
        ----------
        diff : DiscreteDifferentiator
            The new differentiator.

        Raises
        ------
        ValueError
            If its window exceeds half the history, or the requested recursive path is impossible
            for it; the bank is then unchanged.
        """
        if diff.L + 1 > self.capacity // 2:
            raise ValueError(f"differentiator window of {diff.L} samples exceeds the history of {self.capacity}")
        self._build(diff)

    def reset(self, y0, s0) -> None:
        """Fill the history with constant samples (a plate at rest).

        Parameters
        ----------
        y0 : array_like, shape (3,)
            Measurements, m.
        s0 : array_like, shape (4, 3)
            Input signals per kind and channel (:func:`input_signals`).
        """
        self.hist[:] = np.concatenate([np.asarray(y0, float).reshape(-1), np.asarray(s0, float).reshape(-1)])
        self.pos[:] = (self.capacity // 2, 0)
        if self._fir is not None:
            self._fir.reset()

    def saved(self) -> tuple:
        """The bank's state (copies), as :meth:`restore` takes it.

        Returns
        -------
        tuple
            ``(hist[:pos[0]], pos, block, recursion)``: the rows written, (rows written, samples pushed),
            the block size the path was chosen for (None before the first push), the recursive path's
            state (None on the direct path).
        """
        recursion = copy.deepcopy(self._fir) if self._recursive else None
        return self.hist[:self.pos[0]].copy(), self.pos.copy(), self.block, recursion

    def restore(self, hist, pos, block=None, recursion=None) -> None:
        """Return to a :meth:`saved` state of a bank with the same design.

        Parameters
        ----------
        hist : ndarray, shape (rows, 15)
            The rows written, oldest first.
        pos : ndarray of int64, shape (2,)
            (rows written, samples pushed since the reset).
        block : int, optional
            The block size the path was chosen for (None: chosen at the next push).
        recursion : object, optional
            The recursive path's state when it is in use (a copy is taken).
        """
        if block is not None and self.block != block:
            self._choose(block)
        self.hist[:len(hist)] = hist
        self.pos[:] = pos
        if recursion is not None:
            self._fir = copy.deepcopy(recursion)

    def push(self, y, s) -> None:
        """Append samples to the history (:func:`push_samples`); the first push chooses the path.

        Parameters
        ----------
        y : array_like, shape (M, 3)
            Conditioned measurements, m.
        s : array_like, shape (M, 4, 3)
            Their input signals (:func:`input_signals`).
        """
        y = np.ascontiguousarray(y, dtype=float)
        if self.path is None:
            self._choose(len(y))
        push_samples(self.hist, self.pos, y, np.ascontiguousarray(s, dtype=float))

    def estimate(self):
        """The MFC sums at the newest sample, on the bank's path.

        Returns
        -------
        y_hat, yd_hat, ydd_sum : ndarray, shape (3,)
            y_hat (m), y'_hat (m/s) and sum_j w_2[j] y[k-1-j] (m/s^2).
        g_s : ndarray, shape (4, 3)
            sum_j w_0[j] s[k-1-j] per input kind and channel.

        Notes
        -----
        Views of an internal buffer: valid until the next call (copy to keep them).
        """
        if self._recursive:
            w, n = int(self.pos[0]), int(self.pos[1])
            out = self._fir.estimate(self.hist, w, n - 1)
            return out[0, :3], out[1, :3], out[2, :3], out[3, 3:].reshape(N_KINDS, 3)
        direct_sums(self.C, self.hist, self.pos[0], self.out)
        o = self.out
        return (o[MFC_Y:MFC_Y + 3], o[MFC_YD:MFC_YD + 3], o[MFC_YDD:MFC_YDD + 3],
                o[G_S:G_S + 3 * N_KINDS].reshape(N_KINDS, 3))


class EstimatorState(NamedTuple):
    """The estimation stage's state (:meth:`EstimatorStage.checkpoint`)."""

    started: bool  #: whether the first block has set the initial state
    n: int  #: samples processed
    window: np.ndarray  #: the history rows the estimates read: the newest L + 1 (y_1..3, then s per kind, channel)
    past: Memory  #: the rows written before the window (kept for a redesign to a longer window)
    pos: np.ndarray  #: (rows written, samples pushed since the reset)
    block: object  #: the block size the bank chose its path for (None before the first block)
    recursion: object  #: the recursive path's state (a copy), None on the direct path
    observer: np.ndarray  #: the observer chain's state (3 channels x its states), Fig. 10a
    y_last: np.ndarray  #: the last conditioned sample, m
    v_last: np.ndarray  #: the last applied v, m/s^2


class EstimatorStage:
    """The estimation stage: conditioned y + applied inputs -> :class:`Estimates` of every law.

    Parameters
    ----------
    config : EstimatorConfig, optional
        The design; default ``EstimatorConfig()``.
    fs : float, optional
        Sample rate f_s, Hz; default 32000.
    g : float, optional
        Gravity of model (9), m/s^2; default 9.81.

    Attributes
    ----------
    bank : DifferentiatorBank
        The MFC path's sums.
    observer : DisturbanceObserver
        The MBC path (Fig. 10a).
    n : int
        Samples processed.
    started : bool
        False until the first block (or :meth:`reset`) sets the initial state.
    """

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
        self._work = (np.zeros((0, N_KINDS, 3)),)

    def _observer(self, cfg: EstimatorConfig) -> DisturbanceObserver:
        return DisturbanceObserver(fs=self.fs, poles=tuple(cfg.observer_poles), g=self.g,
                                   lowpass_wc=cfg.observer_lowpass_wc, mu=1.0 + min(cfg.alpha, cfg.beta))

    @property
    def delay(self) -> float:
        """Discrete delay of the differentiator estimates, s (Appendix A)."""
        return self.bank.diff.delay

    def reconfigure(self, config: EstimatorConfig) -> list[str]:
        """Apply a new design; invalid designs raise and change nothing.

        Parameters
        ----------
        config : EstimatorConfig
            The new design.

        Returns
        -------
        list of str
            What was rebuilt: the differentiator (with n_s and its delay) and/or the observer.

        Raises
        ------
        ValueError
            If the differentiator or the observer cannot be designed.
        """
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
        """Input signals s (M, 4, 3) of the MFC estimators for samples y (M, 3) under applied (4, 3) or (M, 4, 3)
        (:func:`input_signals`)."""
        y = np.ascontiguousarray(y, dtype=float)
        s = np.empty((y.shape[0], N_KINDS, 3))
        input_signals(np.ascontiguousarray(applied, dtype=float).reshape(-1, N_KINDS, 3), y, s)
        return s

    def reset(self, y0, applied0) -> None:
        """Steady state for a plate at rest.

        Parameters
        ----------
        y0 : array_like, shape (3,)
            Measurements, m.
        applied0 : array_like, shape (4, 3)
            Applied inputs, rows v, F~, u, i (allocation.INPUT_KINDS).
        """
        self._y_last = np.asarray(y0, dtype=float).copy()
        self._v_last = np.asarray(applied0, dtype=float)[0].copy()
        self.bank.reset(y0, self._signals(applied0, self._y_last[None])[0])
        self.observer.reset(self._y_last, self._v_last)
        self.n = 0
        self.started = True

    def warm(self, M: int) -> None:
        """Load (or compile) the kernels for blocks of M on a copy of this stage; the stage is unchanged.

        Parameters
        ----------
        M : int
            Samples per block (see SensorConditioning.warm).
        """
        copy.deepcopy(self).process_block(np.full((M, 3), 5.5e-3), np.zeros((N_KINDS, 3)), 0.0)

    def checkpoint(self) -> EstimatorState:
        """The stage's state as one record (copies): :meth:`restore` returns to it.

        Returns
        -------
        EstimatorState
        """
        hist, pos, block, recursion = self.bank.saved()
        split = max(0, len(hist) - (self.bank.L + 1))
        return EstimatorState(self.started, self.n, hist[split:], Memory(hist[:split]), pos, block, recursion,
                              self.observer.filter.state.copy(), self._y_last.copy(), self._v_last.copy())

    def restore(self, record: EstimatorState) -> None:
        """Return to a :meth:`checkpoint` of a stage with the same design.

        Parameters
        ----------
        record : EstimatorState
        """
        self.bank.restore(np.concatenate([record.past.array, record.window]), record.pos, record.block,
                          record.recursion)
        self.observer.filter.state[:] = record.observer
        self.started, self.n = bool(record.started), int(record.n)
        self._y_last, self._v_last = record.y_last.copy(), record.v_last.copy()

    def advance(self, samples: int) -> None:
        """Count samples that a compiled loop estimated with :func:`estimate_block` on :meth:`kernel_args`.

        Parameters
        ----------
        samples : int
            Samples processed, >= 0.
        """
        self.n += int(samples)

    def restart(self) -> None:
        """Start again as at the first block: the next block sets the initial state.

        That state is a plate at rest at the block's first sample under the block's applied inputs.
        Used after the current driver re-arms: the inputs applied meanwhile were not the commanded ones.
        """
        self.started = False

    @property
    def differentiator(self) -> DiscreteDifferentiator:
        """The discrete differentiator in use (design, n_s, delay)."""
        return self.bank.diff

    def kernel_args(self, M: int) -> tuple:
        """The state, constants and scratch space :func:`estimate_block` takes after (y, applied).

        Parameters
        ----------
        M : int
            Samples per block (the size of the scratch space).

        Returns
        -------
        tuple
            ``(g, hist, pos, C, oA, oB, oC, oD, ox, out, s, u, x, scratch)``: the stage's own arrays,
            which the kernel updates in place.
        """
        f = self.observer.filter
        if self._work[0].shape[0] != M:
            self._work = (np.zeros((M, N_KINDS, 3)), np.zeros((M, 3, 2)), np.zeros((M, 3, 3)))
        return (self.g, self.bank.hist, self.bank.pos, self.bank.C, *f.kernel_args(), self.bank.out, *self._work,
                f.scratch)

    def process_block(self, y, applied, t: float, valid: bool = True, reason: str = "") -> Estimates:
        """Estimates after a block of conditioned samples (kernel :func:`estimate_block` on the direct path).

        The first block also sets the initial state (plate at rest at its first sample, y = 5.5 mm
        where that is NaN, under `applied`).

        Parameters
        ----------
        y : array_like, shape (M, 3)
            Conditioned measurements, m.
        applied : array_like, shape (4, 3) or (M, 4, 3)
            The inputs held over these samples, rows v, F~, u, i (allocation.INPUT_KINDS); or (M, 4, 3), those
            of each sample (per-sample commands, option 2b).
        t : float
            Time of the newest sample (the control instant), s.
        valid : bool, optional
            False if the conditioned block is invalid.
        reason : str, optional
            Why it is invalid.

        Returns
        -------
        Estimates
        """
        y = np.ascontiguousarray(y, dtype=float)
        applied = np.ascontiguousarray(applied, dtype=float).reshape(-1, N_KINDS, 3)
        if applied.shape[0] not in (1, y.shape[0]):
            raise ValueError(f"applied inputs of {applied.shape[0]} samples for a block of {y.shape[0]}")
        if not self.started:
            self.reset(np.nan_to_num(y[0], nan=5.5e-3), applied[0])
        bank = self.bank
        if bank.path is None:
            bank._choose(y.shape[0])
        if bank.path == "direct":
            finite = estimate_block(y, applied, *self.kernel_args(y.shape[0]))
            out = bank.out
        else:  # the recursion of recursive_fir on the same history
            bank.push(y, self._signals(applied, y))
            x_mbc = self.observer.process_block(y, np.broadcast_to(applied[:, 0], y.shape))[-1]
            out = np.concatenate([np.ravel(a) for a in bank.estimate()] + [x_mbc.T.ravel()])
            finite = bool(np.isfinite(out[MFC_Y:MFC_Y + 3]).all() and np.isfinite(out[MBC_Y:]).all())
        self._y_last = y[-1].copy()
        self._v_last = applied[-1, 0].copy()
        self.n += y.shape[0]
        return self.estimates(t, y[-1], out, valid, reason, finite)

    def estimates(self, t: float, y_last, out, valid: bool, reason: str, finite: bool) -> Estimates:
        """The :class:`Estimates` record of an estimates vector.

        Parameters
        ----------
        t : float
            Time of the newest sample, s.
        y_last : array_like, shape (3,)
            Latest conditioned measurement, m.
        out : ndarray, shape (30,)
            The estimates in the layout of :data:`EST_FIELDS`.
        valid : bool
            Whether the conditioned block was valid.
        reason : str
            Why it was not.
        finite : bool
            Whether the estimates are finite.

        Returns
        -------
        Estimates
            Copies of the slices of `out`; valid only if `valid` and `finite` (reason
            "non-finite estimate" for the latter).
        """
        ok = valid and finite
        return Estimates(t=t, y=np.array(y_last, dtype=float), mfc_y=out[MFC_Y:MFC_Y + 3].copy(),
                         mfc_yd=out[MFC_YD:MFC_YD + 3].copy(), mfc_ydd=out[MFC_YDD:MFC_YDD + 3].copy(),
                         g_s=out[G_S:G_S + 3 * N_KINDS].reshape(N_KINDS, 3).copy(),
                         mbc_y=out[MBC_Y:MBC_Y + 3].copy(), mbc_yd=out[MBC_YD:MBC_YD + 3].copy(),
                         mbc_eta=out[MBC_ETA:MBC_ETA + 3].copy(),
                         delay=self.delay, valid=ok,
                         reason=reason if not valid else ("" if ok else "non-finite estimate"))

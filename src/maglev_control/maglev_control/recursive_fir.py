"""Recursive evaluation of sliding-window FIR sums with polynomial weights (Sec. 3.3.1, Appendix A).

Pure numpy; no ROS imports.  Sample indices are dimensionless; the weights
carry the unit of the estimate (1/s^n for the n-th derivative).

The direct FIR of Appendix A, y_r[k] = sum_{j=0}^{W-1} w_r[j] x[k-j] (newest
sample first, W taps), costs O(W) per sample.  For integer alpha, beta the
algebraic differentiator's kernel g^(n) is a polynomial of degree
alpha + beta + N - n in tau (DLMF 18.9.16, module docstring of :mod:`.algdiff`),
so the mid-point weights w_n[j] = t_s g^(n)((j + 1/2) t_s) / Phi_n are that
polynomial in the tap index j.  Trapezoidal weights are that polynomial except
at the two window ends (halved end weights, which matter where g^(n) does not
vanish there, alpha = n or beta = n); Simpson's are the polynomial times
1 - (-1)^j / 3 in the interior, with end corrections (the 1/3 end weights and,
for odd n_s, the 3/8 rule over the oldest three intervals, four taps).  Hence
the decomposition used here (:class:`WindowPolynomial`, checked by a fit)::

    w_r[j] = sum_f sigma_f^j sum_{p=0}^{d} c[r, f, p] P_p(t_j) + tau_r[j],
    t_j = (j - (W - 1)/2) / h,  h = max((W - 1)/2, 1)   (t in [-1, 1]),

with the Legendre polynomials P_p, the families sigma_f in {+1} (mid-point,
trapezoidal) or {+1, -1} (Simpson) and end taps tau_r[j] that are non-zero only
for j < e0 or j >= W - e1.  In the centred, scaled Legendre basis the
coefficients stay of the order of the peak weight (sum |c| <= 3.5 peaks over
the Fig. 6 grid; monomials t^p would need up to 1000 peaks at alpha = 8, and
monomials in j itself far more), which is what keeps the recursion accurate.

Moments and their shift (the recursion).  With a reference offset r per column::

    Z_{f,p}[k] = sum_{j=0}^{W-1} sigma_f^j P_p(t_j) (x[k-j] - r),
    y_r[k]     = sum_{f,p} c[r,f,p] Z_{f,p}[k] + sum_j tau_r[j] x[k-j] + r sum_j (w_r[j] - tau_r[j]),

and moving the window on by m samples (t_{j+m} = t_j + m/h, so
P_p(t + m/h) = sum_{q<=p} B_pq(m) P_q(t) with a lower-triangular B)::

    Z_{f,p}[k+m] = sigma_f^m sum_{q<=p} B_pq(m) Z_{f,q}[k]
                   + sum_{i=k+1}^{k+m}   sigma_f^(k+m-i) P_p(t_{k+m-i}) (x[i] - r)    (entering)
                   - sum_{i=k-W+1}^{k+m-W} sigma_f^(k+m-i) P_p(t_{k+m-i}) (x[i] - r)  (leaving).

The update costs O(F (d+1) (d+1 + 2m)) per column for m samples, i.e. O(d) per
sample: nothing grows with W.

Bounded drift.  The shift is marginally stable: an error in Z is carried along
like the kernel polynomial continued past its window end, which grows quickly
(a run without re-synchronisation drifts past 1e-9 within a few thousand
samples, tests/test_recursive_fir.py).  So the state is kept at anchors,
the absolute sample indices a with a + 1 = 0 (mod K) (blocks of K samples
counted from sample 0 end on anchors), and an anchor with a + 1 = 0 (mod S) is an
*exact re-synchronisation*: Z is recomputed from the window directly
(O(d W) every S samples, i.e. O(d) per sample since S is a fixed fraction of
W, by default about W/4) and the offset r is set to the newest sample, so
rounding errors are carried over at most S samples and scale with the
signal's variation since the last re-synchronisation rather than with its
offset (a gap of 2 mm moving by micrometres).  The other anchors follow from
the previous one by the shift with m = K; an estimate between anchors
(k = a + m, 0 < m < K) applies the shift with that m to the anchor's state.
Every estimate is therefore a fixed function of the samples and of the
absolute index k: feeding one sample at a time or blocks of any size gives
identical results.

Error against the direct FIR (bench/bench_estimator.py): at most about 1e-11
of the estimate's range over the Fig. 6 grid, on the order of the direct FIR's
own rounding error.

Why not scipy.signal.lfilter: the same sums as a transfer function have a
(d+1)-fold pole at z = 1, and a direct-form realisation of it loses the leaving
samples' cancellation in floating point (errors grow like k^d); the moment
recursion keeps every state a bounded window sum and the re-synchronisation
bounds what is left.  The recursion is a sequence of small matrix products
(numpy, OpenBLAS); no compiled extension is needed.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.polynomial import legendre as _leg

#: Default anchor spacing K, samples (the graph's default blocks of M = 32 end on anchors).
DEFAULT_ANCHOR = 32
#: Fitted weights must match the given ones to this fraction of their peak (else not a polynomial).
FIT_RTOL = 1e-10


class NotPolynomialError(ValueError):
    """The weights are not (sign families of) a polynomial of the given degree plus end taps."""


def _scale(W: int) -> tuple[float, float]:
    centre = 0.5 * (W - 1)
    return centre, max(centre, 1.0)


def _moment_rows(j, W: int, degree: int, signs) -> np.ndarray:
    """P[(f, p), i] = sigma_f^{j_i} P_p(t_{j_i}) for tap positions j (any integers), shape (F (d+1), len(j))."""
    j = np.asarray(j, dtype=np.int64)
    centre, h = _scale(W)
    basis = _leg.legvander((j - centre) / h, degree).T
    rows = []
    for s in signs:
        sign = np.where(j % 2 == 0, 1.0, float(s))
        rows.append(basis * sign[None, :])
    return np.vstack(rows)


def _shift_matrix(m: int, W: int, degree: int, signs) -> np.ndarray:
    """Block-diagonal moment transfer for a window move of m samples (Legendre basis).

    P_p(t + delta) = sum_q B[p, q] P_q(t) with delta = m/h; B is lower triangular, obtained by a
    Legendre least-squares fit at 2(d+1) Chebyshev points (exact for polynomials, well conditioned).
    """
    _, h = _scale(W)
    delta = m / h
    nodes = np.cos(np.pi * (np.arange(2 * degree + 2) + 0.5) / (2 * degree + 2))
    vals = _leg.legvander(nodes + delta, degree)  # column p: P_p(t + delta)
    B = _leg.legfit(nodes, vals, degree).T  # row p: Legendre coefficients of P_p(. + delta)
    B = np.tril(B)
    F = len(signs)
    out = np.zeros((F * (degree + 1), F * (degree + 1)))
    for f, s in enumerate(signs):
        k = slice(f * (degree + 1), (f + 1) * (degree + 1))
        out[k, k] = B * (float(s) ** m)
    return out


class WindowPolynomial:
    """Weights w_r[j] (R rows, W taps, newest first) as sign families of one polynomial plus end taps.

    Use :meth:`fit`; the constructor takes its results as they are.

    Parameters
    ----------
    W : int
        Number of taps.
    coef : array_like, shape (R, F, d + 1)
        Legendre coefficients c[r, f, p] on t_j (module docstring), F = len(signs).
    signs : sequence of int
        The sign families sigma_f: (1,) or (1, -1).
    taps_new : array_like, shape (R, e0)
        End taps tau_r[j] for j = 0..e0-1 (newest end).
    taps_old : array_like, shape (R, e1)
        End taps for j = W-e1..W-1 (oldest end).
    ref_gain : array_like, shape (R,)
        sum_j (w_r[j] - tau_r[j]), the polynomial part's gain on the offset r.
    fit_error : float
        Largest residual of the fit over the interior, relative to each row's peak weight.

    Attributes
    ----------
    R : int
        Number of weight rows.
    degree : int
        The polynomial degree d.
    """

    def __init__(self, W, coef, signs, taps_new, taps_old, ref_gain, fit_error):
        self.W = int(W)
        self.coef = np.asarray(coef, dtype=float)
        self.R = self.coef.shape[0]
        self.degree = self.coef.shape[2] - 1
        self.signs = tuple(int(s) for s in signs)
        self.taps_new = np.asarray(taps_new, dtype=float).reshape(self.R, -1)
        self.taps_old = np.asarray(taps_old, dtype=float).reshape(self.R, -1)
        self.ref_gain = np.asarray(ref_gain, dtype=float)
        self.fit_error = float(fit_error)

    e0 = property(lambda self: self.taps_new.shape[1], doc="number of taps at the newest end")
    e1 = property(lambda self: self.taps_old.shape[1], doc="number of taps at the oldest end")

    @classmethod
    def fit(cls, weights, degree: int, signs=(1,), ends=(0, 0), rtol: float = FIT_RTOL) -> "WindowPolynomial":
        """Decompose FIR weights into sign families of a polynomial plus end taps.

        The polynomial part is fitted (Legendre least squares on t, numpy.polynomial.legendre) on the
        interior taps e0 <= j < W - e1, separately on even and odd j when signs = (1, -1); what the
        polynomial leaves at the ends becomes the taps.

        Parameters
        ----------
        weights : array_like, shape (W,) or (R, W)
            The weights, newest tap first.
        degree : int
            Polynomial degree d, >= 0.
        signs : (1,) or (1, -1), optional
            The sign families (module docstring); default (1,).
        ends : tuple of 2 int, optional
            (e0, e1): taps at the newest and at the oldest end left out of the fit; default (0, 0).
        rtol : float, optional
            Largest interior residual, relative to the row's peak |w|; default :data:`FIT_RTOL`.

        Returns
        -------
        WindowPolynomial

        Raises
        ------
        NotPolynomialError
            If the interior residual exceeds rtol times the row's peak |w|, or if the interior is too
            short to check (it needs degree + 2 taps per parity class).
        ValueError
            For a negative degree or other signs.
        """
        w = np.atleast_2d(np.asarray(weights, dtype=float))
        R, W = w.shape
        degree = int(degree)
        signs = tuple(int(s) for s in signs)
        if degree < 0 or signs not in ((1,), (1, -1)):
            raise ValueError(f"degree must be >= 0 and signs (1,) or (1, -1), got {degree}, {signs}")
        e0, e1 = (int(e) for e in ends)
        lo, hi = e0, W - e1
        classes = [np.arange(lo, hi)] if len(signs) == 1 else [np.arange(lo + (lo % 2), hi, 2),
                                                                   np.arange(lo + 1 - (lo % 2), hi, 2)]
        if min(c.size for c in classes) < degree + 2:
            raise NotPolynomialError(f"window of {W} taps with {e0} + {e1} end taps is too short to fit and "
                                     f"check a polynomial of degree {degree}")
        centre, h = _scale(W)
        F = len(signs)
        coef = np.zeros((R, F, degree + 1))
        for r in range(R):
            fits = []
            for jj in classes:
                fits.append(_leg.legfit((jj - centre) / h, w[r, jj], degree))
            if F == 1:
                coef[r, 0] = fits[0]
            else:  # classes[0] holds the even j: p_plus + p_minus there, p_plus - p_minus at odd j
                p_even, p_odd = fits
                coef[r, 0] = 0.5 * (p_even + p_odd)
                coef[r, 1] = 0.5 * (p_even - p_odd)
        P = _moment_rows(np.arange(W), W, degree, signs)
        poly = coef.reshape(R, -1) @ P
        peak = np.abs(w).max(axis=1)
        peak[peak == 0] = 1.0
        resid = np.abs(poly[:, lo:hi] - w[:, lo:hi]).max(axis=1) / peak
        err = float(resid.max()) if resid.size else 0.0
        if not err <= rtol:
            raise NotPolynomialError(f"weights are not a polynomial of degree {degree} in the tap index "
                                     f"(interior residual {err:.2e} of the peak weight > {rtol:.1e})")
        tau = w - poly
        taps_new, taps_old = tau[:, :e0], tau[:, W - e1:]
        ref_gain = poly.sum(axis=1)
        return cls(W, coef, signs, taps_new, taps_old, ref_gain, err)

    def weights(self) -> np.ndarray:
        """The represented weights, newest tap first.

        Returns
        -------
        ndarray, shape (R, W)
        """
        P = _moment_rows(np.arange(self.W), self.W, self.degree, self.signs)
        out = self.coef.reshape(self.R, -1) @ P
        out[:, :self.e0] += self.taps_new
        out[:, self.W - self.e1:] += self.taps_old
        return out


def kernel_structure(disc, n: int | None = None, shift: int = 0):
    """(degree, signs, ends) of the weights of a DiscreteDifferentiator, or None if not polynomial.

    The kernel g^(n) is a polynomial of degree alpha + beta + N - n in tau when alpha and beta are
    integers >= n (DLMF 18.9.16, module docstring of :mod:`.algdiff`); with n = None the degree of
    g^(0) (which covers every order) is returned.

    Parameters
    ----------
    disc : DiscreteDifferentiator
        The differentiator (its alpha, beta, N and method).
    n : int, optional
        Derivative order; None: the structure of g^(0), which covers every order.
    shift : int, optional
        Widens the end regions, for windows that hold the weights moved by that many taps
        (eps = t_s in (24b)); default 0.

    Returns
    -------
    tuple or None
        (degree, signs, (e0, e1)) as :meth:`WindowPolynomial.fit` takes them; None for non-integer
        alpha or beta, or min(alpha, beta) < n.
    """
    a, b, N = disc.diff.alpha, disc.diff.beta, disc.diff.N
    order = 0 if n is None else int(n)
    if not (float(a).is_integer() and float(b).is_integer()) or min(a, b) < order:
        return None
    degree = int(a + b) + N - order
    signs, ends = {"midpoint": ((1,), (0, 0)), "trapezoidal": ((1,), (1, 1)),
                   "simpson": ((1, -1), (1, 4))}[disc.method]
    return degree, signs, (ends[0] + shift, ends[1] + shift)


def default_anchor(W: int, e0: int = 0) -> int:
    """Anchor spacing K: DEFAULT_ANCHOR, or for short windows the largest power of two <= W/4 (>= e0, >= 1).

    Parameters
    ----------
    W : int
        Number of taps.
    e0 : int, optional
        Taps at the newest end (K must not be smaller); default 0.

    Returns
    -------
    int
        K, samples.
    """
    K = DEFAULT_ANCHOR
    while K > 1 and 4 * K > W:
        K //= 2
    return max(K, e0, 1)


def default_resync(W: int, K: int) -> int:
    """Re-synchronisation interval S: the largest multiple of K <= W/4, at least K (see SlidingPolynomialFIR).

    Parameters
    ----------
    W : int
        Number of taps.
    K : int
        Anchor spacing, samples.

    Returns
    -------
    int
        S, samples.
    """
    return K * max(1, W // (4 * K))


def engine_shape(W: int, degree: int, signs, ends) -> dict:
    """Sizes of the SlidingPolynomialFIR with default anchor and resync, without building it (for the cost model).

    Parameters
    ----------
    W : int
        Number of taps.
    degree : int
        Polynomial degree d.
    signs : sequence of int
        The sign families.
    ends : tuple of 2 int
        (e0, e1) end taps.

    Returns
    -------
    dict
        ``{"nz": moments F (d + 1), "K": anchor spacing, "S": resync interval, "e1": old-end taps}``.
    """
    K = default_anchor(W, ends[0])
    return {"nz": len(signs) * (degree + 1), "K": K, "S": default_resync(W, K), "e1": ends[1]}


class SlidingPolynomialFIR:
    """Streaming evaluation of y_r[k] = sum_j w_r[j] x[k-j] by the moment recursion (module docstring).

    The caller owns the history: :meth:`estimate` reads rows of a 2-D array (samples oldest first,
    one column per signal) and is told the absolute index k of the newest row.  State is kept at
    anchors a with a + 1 = 0 (mod K); exact re-synchronisation where a + 1 = 0 (mod S).

    Work per anchor (every K samples): the shift, entering and leaving products (three small
    matrix products, O(F (d+1) K) per column), and, only if an estimate between anchors is asked
    for, a table of the anchor's part of the K estimates that follow (two products).  An estimate
    at an anchor is a by-product of the shift; between anchors it costs one product over the m
    samples entered since the anchor.  Every S samples: one product over the window (O(F (d+1) W)).

    Parameters
    ----------
    poly : WindowPolynomial
        The decomposed weights.
    anchor : int, optional
        Anchor spacing K, samples, >= max(1, e0) (default :func:`default_anchor`).
    resync : int, optional
        Re-synchronisation interval S, samples, a multiple of K (default :func:`default_resync`:
        the largest multiple of K <= W/4, at least K).  The shift by s samples magnifies rounding
        errors of the state about like the kernel polynomial continued s samples past its window
        end, so S stays a fraction of W (measured: W/4 keeps the error at the direct FIR's own
        rounding level over the Fig. 6 grid, W/2 costs a factor 10-100).

    Raises
    ------
    ValueError
        For an anchor spacing below max(1, e0), or a resync interval that is not a positive
        multiple of it.
    """

    def __init__(self, poly: WindowPolynomial, anchor: int | None = None, resync: int | None = None):
        W = poly.W
        K = default_anchor(W, poly.e0) if anchor is None else int(anchor)
        if K < max(1, poly.e0):
            raise ValueError(f"anchor spacing {K} must be >= 1 and >= the {poly.e0} taps at the newest end")
        S = default_resync(W, K) if resync is None else int(resync)
        if S < K or S % K:
            raise ValueError(f"resync interval {S} must be a positive multiple of the anchor spacing {K}")
        self.poly, self.K, self.S, self.W = poly, K, S, W
        d, signs, R = poly.degree, poly.signs, poly.R
        self.nz = nz = len(signs) * (d + 1)
        e0, e1 = poly.e0, poly.e1
        Cp = poly.coef.reshape(R, nz)

        def P(j):
            return _moment_rows(j, W, d, signs)

        # Exact moments from the window rows a-W+1..a (oldest first: j = W-1..0), stacked with the
        # weights themselves: a re-synchronisation also gives the direct estimate at its anchor.
        T = P(np.arange(W - 1, -1, -1))
        self._T1 = T.sum(axis=1)
        self._T = np.zeros((nz + 1 + R, W))
        self._T[:nz] = T
        self._T[nz + 1:] = poly.weights()[:, ::-1]
        # Advance by K with the estimate at the new anchor; state rows: Z (nz), r (1), y (R).
        j_in = np.arange(K - 1, -1, -1)  # IN rows i = a+1..a+K
        j_out = np.arange(W + K - 1, W - 1, -1)  # leaving rows i = a-W+1..a+K-W
        Pin, Pout = P(j_in), P(j_out)
        n_state = nz + 1 + R
        GZ = np.zeros((n_state, nz + 1))
        GZ[:nz, :nz] = _shift_matrix(K, W, d, signs)
        GZ[:nz, nz] = -(Pin.sum(axis=1) - Pout.sum(axis=1))
        GZ[nz, nz] = 1.0
        GZ[nz + 1:] = Cp @ GZ[:nz]
        GZ[nz + 1:, nz] += poly.ref_gain
        GIN = np.zeros((n_state, K))
        GIN[:nz] = Pin
        GIN[nz + 1:] = Cp @ Pin
        for j in range(e0):
            GIN[nz + 1:, K - 1 - j] += poly.taps_new[:, j]
        GOUT = np.zeros((n_state, K + e1))  # rows i = a-W+1..a+K-W+e1
        GOUT[:nz, :K] = -Pout
        GOUT[nz + 1:, :K] = -Cp @ Pout
        for q in range(K, K + e1):
            GOUT[nz + 1:, q] += poly.taps_old[:, W + K - 1 - q - (W - e1)]
        self._GZ, self._GIN, self._GOUT = GZ, GIN, GOUT
        # Estimates at k = a + m from the anchor's state: y = HZ_m [Z; r] + HOUT_m x[a-W+1..a+m-W+e1]
        # + HIN_m x[k-nin+1..k], nin = max(m, e0).  The first two are known at the anchor: stacked
        # over m they give the table (K, R, cols).
        HZ_all = np.zeros((K, R, nz + 1))
        HOUT_all = np.zeros((K, R, K - 1 + e1))
        self._HIN = []
        for m in range(K):
            nin = max(m, e0)
            jin = np.arange(nin - 1, -1, -1)  # IN rows i = k-nin+1..k
            jout = np.arange(W + m - 1, W - e1 - 1, -1)  # rows i = a-W+1..a+m-W+e1
            Pi = P(jin) * (jin < m)[None, :]
            Po = P(jout) * (jout >= W)[None, :]
            HZ_all[m, :, :nz] = Cp @ _shift_matrix(m, W, d, signs)
            HZ_all[m, :, nz] = -Cp @ (Pi.sum(axis=1) - Po.sum(axis=1)) + poly.ref_gain
            HIN = Cp @ Pi
            for j in range(e0):
                HIN[:, nin - 1 - j] += poly.taps_new[:, j]
            HOUT = -Cp @ Po
            for q in range(m, m + e1):
                HOUT[:, q] += poly.taps_old[:, W + m - 1 - q - (W - e1)]
            HOUT_all[m, :, :m + e1] = HOUT
            self._HIN.append((np.ascontiguousarray(HIN), nin))
        self._HZ_all = np.ascontiguousarray(HZ_all.reshape(K * R, nz + 1))
        self._HOUT_all = np.ascontiguousarray(HOUT_all.reshape(K * R, K - 1 + e1))
        self.reset()

    def reset(self) -> None:
        """Forget the state (the next estimate re-synchronises exactly)."""
        self._a = None  # anchor index of the state (its rows: Z, r and the estimate at the anchor)
        self._tab_a = None  # anchor of the table
        self._cols = None

    def _buffers(self, cols: int) -> None:
        rows = self.nz + 1 + self.poly.R
        self._cur = np.zeros((rows, cols))
        self._new = np.zeros((rows, cols))
        self._tmp = np.zeros((rows, cols))
        self._tab = np.zeros((self.K * self.poly.R, cols))
        self._tab2 = np.zeros((self.K * self.poly.R, cols))
        self._tab3 = self._tab.reshape(self.K, self.poly.R, cols)
        self._est = np.zeros((self.poly.R, cols))
        self._cols = cols
        self._a = None

    def _resync(self, hist, end: int, k: int, a: int) -> None:
        """Exact moments at anchor a, offset r = x[a]."""
        ra = end - 1 - (k - a)
        z = self._cur
        np.dot(self._T, hist[ra - self.W + 1:ra + 1], out=z)
        r = hist[ra]
        z[self.nz] = r
        z[:self.nz] -= self._T1[:, None] * r[None, :]
        self._a = a

    def _advance(self, hist, end: int, k: int) -> None:
        a, K, W = self._a, self.K, self.W
        ra = end - 1 - (k - a)
        cur, new, tmp = self._cur, self._new, self._tmp
        np.dot(self._GZ, cur[:self.nz + 1], out=new)
        np.dot(self._GIN, hist[ra + 1:ra + K + 1], out=tmp)
        new += tmp
        np.dot(self._GOUT, hist[ra + 1 - W:ra + 1 - W + K + self.poly.e1], out=tmp)
        new += tmp
        self._cur, self._new = new, cur
        self._a = a + K

    def estimate(self, hist, end: int, k: int) -> np.ndarray:
        """The sums y_r[k] at the absolute sample index k, whose sample is row end-1 of `hist`.

        Needs rows back to the window start of the anchor in use (W + K rows are always enough
        when estimates are asked for at least once per anchor); with fewer, it re-synchronises
        at the newest anchor whose window is there.

        Parameters
        ----------
        hist : ndarray, shape (rows, cols)
            The history: samples oldest first, one column per signal.
        end : int
            One past the row of sample k.
        k : int
            Absolute index of the newest sample (counted from sample 0; anchors are where
            k + 1 = 0 (mod K)).

        Returns
        -------
        ndarray, shape (R, cols)
            y_r[k] for each weight row and column: an internal buffer, overwritten by the next call.

        Raises
        ------
        ValueError
            If `hist` does not hold a whole window for the anchor before k.
        """
        m = (k + 1) % self.K  # anchors end every K-th sample: k + 1 = 0 (mod K)
        a_t = k - m
        if a_t != self._a or self._cols != hist.shape[1]:
            self._catch_up(hist, end, k, a_t, m)
        est = self._est
        if m == 0:  # a by-product of the shift (or of the re-synchronisation) to this anchor
            est[:] = self._cur[self.nz + 1:]
            return est
        if self._tab_a != a_t:
            ra = end - 1 - m
            np.dot(self._HZ_all, self._cur[:self.nz + 1], out=self._tab)
            np.dot(self._HOUT_all, hist[ra + 1 - self.W:ra + self.K - self.W + self.poly.e1], out=self._tab2)
            self._tab += self._tab2
            self._tab_a = a_t
        HIN, nin = self._HIN[m]
        np.dot(HIN, hist[end - nin:end], out=est)
        est += self._tab3[m]
        return est

    def _catch_up(self, hist, end: int, k: int, a_t: int, m: int) -> None:
        """Bring the state to anchor a_t: shifts and re-synchronisations, or a restart."""
        K, S, W = self.K, self.S, self.W
        if self._cols != hist.shape[1]:
            self._buffers(hist.shape[1])
        oldest = k - end + 1  # absolute index of row 0
        if a_t - W + 1 < oldest:
            raise ValueError(f"history of {end} rows is shorter than the window of {W} (+ anchor offset {m})")
        if self._a is None or self._a > a_t or self._a - W + 1 < oldest:
            a_e = a_t - (a_t + 1) % S
            self._resync(hist, end, k, a_e if a_e - W + 1 >= oldest else a_t)
        while self._a < a_t:
            nxt = self._a + K
            if (nxt + 1) % S == 0:
                self._resync(hist, end, k, nxt)
            else:
                self._advance(hist, end, k)


def stream(poly: WindowPolynomial, x, block: int = 1, anchor: int | None = None, resync: int | None = None):
    """Estimates of the recursion, fed by blocks, at k = a0 + block, a0 + 2 block, ... (a test helper).

    a0 = S ceil(W/S) - 1 is the first re-synchronisation anchor with a complete window.

    Parameters
    ----------
    poly : WindowPolynomial
        The decomposed weights.
    x : array_like, shape (n,) or (n, cols)
        Samples, all in memory (they are the history).
    block : int, optional
        Samples between estimates; default 1.
    anchor, resync : int, optional
        As :class:`SlidingPolynomialFIR`.

    Returns
    -------
    k : ndarray, shape (n_est,)
        The sample indices of the estimates.
    y : ndarray, shape (n_est, R, cols)
        The estimates.
    """
    x = np.asarray(x, dtype=float)
    x2 = x.reshape(x.shape[0], -1)
    fir = SlidingPolynomialFIR(poly, anchor, resync)
    first = fir.S * math.ceil(poly.W / fir.S) - 1  # a re-synchronisation anchor with a full window
    ks = np.arange(first + block, x2.shape[0], block)
    out = np.empty((ks.size, poly.R, x2.shape[1]))
    for i, k in enumerate(ks):
        out[i] = fir.estimate(x2, k + 1, k)
    return ks, out


def direct(weights, x, ks) -> np.ndarray:
    """Direct FIR y[k] = sum_j w[j] x[k-j] at given sample indices (the reference for the recursion).

    Parameters
    ----------
    weights : array_like, shape (W,) or (R, W)
        The weights, newest tap first.
    x : array_like, shape (n,) or (n, cols)
        Samples.
    ks : array_like of int, shape (n_k,)
        Sample indices, each >= W - 1.

    Returns
    -------
    ndarray, shape (n_k, R, cols)
    """
    w = np.atleast_2d(np.asarray(weights, dtype=float))
    x2 = np.asarray(x, dtype=float).reshape(np.shape(x)[0], -1)
    W = w.shape[1]
    ks = np.asarray(ks)
    out = np.empty((ks.size, w.shape[0], x2.shape[1]))
    wr = np.ascontiguousarray(w[:, ::-1])
    step = max(1, (1 << 22) // max(1, W * x2.shape[1]))
    for s in range(0, ks.size, step):
        kk = ks[s:s + step]
        idx = kk[:, None] - W + 1 + np.arange(W)[None, :]
        out[s:s + step] = np.einsum("rj,njc->nrc", wr, x2[idx], optimize=True)
    return out


# -- cost model --------------------------------------------------------------------------------
#: Cost of one small matrix product (numpy -> OpenBLAS, one thread) on the development machine:
#: CALL_US per call plus MAC_US per multiply-add; PY_US: interpreter work of one estimate call.
#: ``bench/bench_estimator.py`` measures both paths and prints the measured crossover beside the
#: modelled one.
CALL_US = 0.45
MAC_US = 1.1e-4
PY_US = 0.8
#: The direct path is the compiled kernel estimation.direct_sums: DIRECT_US plus DIRECT_US_PER_TAP
#: per tap of the window (its 21 sums), measured by bench/bench_estimator.py.
DIRECT_US = 0.05
DIRECT_US_PER_TAP = 1.6e-3
#: The recursion is chosen only where the model predicts it at least this much cheaper
#: (hysteresis: near the crossover the direct path, bit-identical to the plain FIR, is kept).
RECURSIVE_GAIN = 0.8


def _product_us(macs: float) -> float:
    return CALL_US + MAC_US * macs


def modelled_cost_us(W: int, R: int, cols: int, block: int, nz: int, K: int, S: int, e1: int = 1) -> dict:
    """Modelled wall time per estimate (one every `block` samples), us, of the two paths.

    direct: the compiled direct sums over W taps.  recursive: per anchor the shift with its three
    products and two additions, per S samples one exact ((nz + 1 + R) x W) product, and between
    anchors the anchor table (two products, once per anchor) and one (R x m) product per estimate.

    Parameters
    ----------
    W : int
        Number of taps.
    R : int
        Number of weight rows.
    cols : int
        Number of signal columns.
    block : int
        Samples per estimate (the block size M).
    nz : int
        Number of moments F (d + 1).
    K, S : int
        Anchor spacing and re-synchronisation interval, samples.
    e1 : int, optional
        Taps at the oldest end; default 1.

    Returns
    -------
    dict
        ``{"direct": us, "recursive": us}`` per estimate.
    """
    M = max(1, int(block))
    direct = DIRECT_US + DIRECT_US_PER_TAP * W
    n_state = nz + 1 + R
    advance = (_product_us(n_state * (nz + 1) * cols) + _product_us(n_state * K * cols)
               + _product_us(n_state * (K + e1) * cols) + 2 * CALL_US)
    resync = _product_us((nz + 1 + R) * W * cols) + 2 * CALL_US
    between = M % K != 0
    table = (_product_us(K * R * (nz + 1) * cols) + _product_us(K * R * (K + e1) * cols) + CALL_US) if between else 0.0
    est = (_product_us(R * K / 2 * cols) + CALL_US) if between else CALL_US
    per_anchor = advance + table
    recursive = PY_US + est + (M / K) * per_anchor + (M / S) * resync
    return {"direct": direct, "recursive": recursive}

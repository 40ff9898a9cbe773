"""Discrete-time LTI tools on the linearised loop x_{k+1} = A x_k (A sparse or dense, one step = one block).

What the stability analysis asks of a matrix, and nothing of the plate or the laws:

* the dominant eigenvalues z (ARPACK on a sparse A, LAPACK on a small one), the spectral radius, and each
  pole as s = ln(z) / T (T the step, s): frequency |Im s| in rad/s, damping -Re s / |s|;
* the loop broken at one state entry j (an input the plant receives, carried from one step to the next):
  ``x_{k+1} = A_o x_k + e_j w_k``, ``y_k = a_j x_k`` with A_o = A without row j and a_j that row, so that
  w = k y closes it as A with row j scaled by k; the gain margin [low, high] is the interval of k around 1
  with spectral radius < 1 (bisection), the frequency response G(e^{iwT}) = a_j (zI - A_o)^{-1} e_j by sparse
  solves, and python-control's ``stability_margins`` on it (negative feedback on L = -G);
* a transport delay of d steps on a set of state entries (all the plant's inputs at once) by state
  augmentation, and the largest d that keeps the spectral radius below 1.
"""
from __future__ import annotations

import math

import control
import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

#: Below this size the eigenvalues are computed densely (LAPACK), above it by ARPACK.
DENSE_LIMIT = 600
#: How many eigenvalues ARPACK computes (the dominant ones, largest |z|).
N_DOMINANT = 16
#: The span of time, s, whose power of A ARPACK iterates on (:func:`power_for`).
POWER_SPAN = 2e-3


def power_for(T: float) -> int:
    """The power p of A on which ARPACK finds the dominant eigenvalues of a loop of step T: p T ~ POWER_SPAN.

    At M = 1 (T = 31 us) the poles crowd near z = 1 (|z| = 0.9996 against 0.9991), and ARPACK on A needs tens
    of thousands of products; on A^p (eigenvalues z^p, the same eigenvectors) their moduli are p times as far
    apart, and it needs a few hundred products of p sparse steps each.

    Parameters
    ----------
    T : float
        The loop's step, s.

    Returns
    -------
    int
        At least 1.
    """
    return max(1, int(round(POWER_SPAN / T)))


def _csr(A):
    return A.tocsr() if sp.issparse(A) else sp.csr_matrix(np.asarray(A, dtype=float))


def dominant(A, k: int = N_DOMINANT, vectors: bool = False, tol: float = 1e-8, power: int = 1):
    """The eigenvalues of largest modulus, largest first.

    With `power` p > 1 (a sparse A above :data:`DENSE_LIMIT`), ARPACK iterates on A^p (p sparse products a
    step) and each eigenvalue is the Rayleigh quotient v^H A v / v^H v of its Ritz vector v (:func:`power_for`).

    Parameters
    ----------
    A : ndarray or sparse matrix, shape (n, n)
        The one-step map of the linearised loop.
    k : int, optional
        How many (all of them below :data:`DENSE_LIMIT`).
    vectors : bool, optional
        Also return the eigenvectors.
    tol : float, optional
        ARPACK's relative accuracy (at M = 1 the loop's poles crowd near z = 1 and a tight one is slow).
    power : int, optional
        The power of A ARPACK iterates on (1: A itself).

    Returns
    -------
    z : ndarray of complex, shape (k,)
        The eigenvalues, by decreasing |z|.
    V : ndarray of complex, shape (n, k)
        Their eigenvectors (columns), only when `vectors`.
    """
    n = A.shape[0]
    if n <= DENSE_LIMIT or k >= n - 2:
        dense = A.toarray() if sp.issparse(A) else np.asarray(A, dtype=float)
        if vectors:
            z, V = scipy.linalg.eig(dense)
        else:
            z, V = scipy.linalg.eigvals(dense), None
        order = np.argsort(-np.abs(z), kind="stable")[:k]
        return (z[order], V[:, order]) if vectors else z[order]
    M = _csr(A)
    rng = np.random.default_rng(0)  # ARPACK's start vector: fixed, so the answers repeat
    v0 = rng.standard_normal(n)
    if power > 1:
        def steps(v):
            for _ in range(power):
                v = M @ v
            return v

        op = spla.LinearOperator((n, n), matvec=steps, dtype=float)
        _, V = spla.eigs(op, k=k, which="LM", v0=v0, tol=min(tol, 1e-8), maxiter=20 * n,
                         ncv=min(n - 1, max(2 * k + 1, 30)))
        V = V / np.linalg.norm(V, axis=0)
        z = np.einsum("ij,ij->j", V.conj(), M @ V)
    else:
        z, V = spla.eigs(M, k=k, which="LM", v0=v0, tol=tol, maxiter=20 * n, ncv=min(n - 1, max(2 * k + 1, 48)))
    order = np.argsort(-np.abs(z), kind="stable")
    return (z[order], V[:, order]) if vectors else z[order]


def spectral_radius(A, power: int = 1) -> float:
    """max |z| over the eigenvalues of A: the loop is stable when it is below 1.

    Parameters
    ----------
    A : ndarray or sparse matrix, shape (n, n)
    power : int, optional
        As :func:`dominant`.

    Returns
    -------
    float
    """
    return float(np.max(np.abs(dominant(A, k=6 if A.shape[0] > DENSE_LIMIT else A.shape[0], tol=1e-6,
                                        power=power))))


def continuous(z, T: float):
    """The poles z as s = ln(z) / T: frequency |Im s| (rad/s) and damping -Re s / |s|.

    Parameters
    ----------
    z : array_like of complex
        Discrete-time poles (z = 0 has no s: frequency nan, damping 1).
    T : float
        The step, s (M / f_s).

    Returns
    -------
    freq : ndarray
        |Im s|, rad/s.
    damping : ndarray
        -Re s / |s| (1: no oscillation and decaying, < 0: growing).
    """
    z = np.asarray(z, dtype=complex)
    freq, damping = np.full(z.shape, math.nan), np.ones(z.shape)
    live = np.abs(z) > 1e-300
    s = np.log(z[live]) / T
    freq[live] = np.abs(s.imag)
    damping[live] = -s.real / np.abs(s)
    return freq, damping


def scale_row(A, j: int, k: float):
    """A with row j scaled by k: the loop broken at state entry j, closed again through a gain k.

    Parameters
    ----------
    A : ndarray or sparse matrix, shape (n, n)
    j : int
        The state entry (an input the plant receives).
    k : float
        The gain.

    Returns
    -------
    sparse matrix (CSR)
    """
    d = np.ones(A.shape[0])
    d[j] = k
    return sp.diags(d) @ _csr(A)


def gain_margin(A, j: int, k_max: float = 1e3, iterations: int = 24, power: int = 1) -> tuple[float, float]:
    """The gains k at entry j between which the loop stays stable: [low, high] around 1.

    Bisection on the spectral radius of :func:`scale_row` (stable at k = 1 is required): ``low`` is 0
    when the loop is stable with entry j held at zero, ``high`` is inf when it is stable up to `k_max`.

    Parameters
    ----------
    A : ndarray or sparse matrix, shape (n, n)
    j : int
        The state entry.
    k_max : float, optional
        The largest gain tried.
    iterations : int, optional
        Bisection steps on each side (on log k above 1).
    power : int, optional
        As :func:`dominant`.

    Returns
    -------
    low, high : float
        (nan, nan) when the loop is unstable at k = 1.
    """
    def stable(k):
        return spectral_radius(scale_row(A, j, k), power) < 1.0

    if not stable(1.0):
        return math.nan, math.nan
    if stable(k_max):
        high = math.inf
    else:
        lo, hi = 0.0, math.log(k_max)
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if stable(math.exp(mid)) else (lo, mid)
        high = math.exp(lo)
    if stable(0.0):
        low = 0.0
    else:
        lo, hi = 0.0, 1.0
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if stable(mid) else (mid, hi)
        low = hi
    return low, high


def broken(A, j: int):
    """The loop broken at state entry j: (A_o, B, C) with x+ = A_o x + B w, y = C x (w = y closes it).

    Parameters
    ----------
    A : ndarray or sparse matrix, shape (n, n)
    j : int

    Returns
    -------
    A_o : sparse matrix (CSR), shape (n, n)
        A with row j zeroed.
    B : ndarray, shape (n,)
        e_j.
    C : ndarray, shape (n,)
        Row j of A.
    """
    M = _csr(A)
    C = np.asarray(M.getrow(j).todense()).reshape(-1)
    B = np.zeros(M.shape[0])
    B[j] = 1.0
    return scale_row(M, j, 0.0), B, C


def frequency_response(A_o, B, C, omega, T: float) -> np.ndarray:
    """G(e^{i w T}) = C (zI - A_o)^{-1} B at each frequency, by sparse LU.

    Parameters
    ----------
    A_o : sparse matrix, shape (n, n)
    B, C : ndarray, shape (n,)
    omega : array_like
        Frequencies, rad/s (below pi / T).
    T : float
        The step, s.

    Returns
    -------
    ndarray of complex
    """
    M = _csr(A_o).astype(complex)
    eye = sp.identity(M.shape[0], dtype=complex, format="csc")
    out = np.empty(len(omega), dtype=complex)
    for i, w in enumerate(omega):
        z = np.exp(1j * w * T)
        x = spla.splu((z * eye - M).tocsc()).solve(B.astype(complex))
        out[i] = C @ x
    return out


def loop_responses(A, entries, omega, T: float) -> np.ndarray:
    """Each input's loop broken alone, the others closed: G_j(e^{i w T}) for every entry j, one LU per frequency.

    With all of `entries` broken at once (their rows of A zeroed: A_o; B the unit columns; C those rows),
    P = C (zI - A_o)^{-1} B is the 4 x 4 response from the inputs to what the loop commands; closing all
    but j (w_o = y_o) leaves G_j = P_jj + P_jo (I - P_oo)^{-1} P_oj, the loop broken at j alone.

    Parameters
    ----------
    A : ndarray or sparse matrix, shape (n, n)
    entries : sequence of int
        The inputs (state entries).
    omega : array_like
        Frequencies, rad/s.
    T : float
        The step, s.

    Returns
    -------
    ndarray of complex, shape (len(entries), len(omega))
    """
    M = _csr(A)
    entries = list(entries)
    m = len(entries)
    C = M[entries, :].toarray()
    d = np.ones(M.shape[0])
    d[entries] = 0.0
    A_o = (sp.diags(d) @ M).astype(complex).tocsc()
    B = np.zeros((M.shape[0], m), dtype=complex)
    B[entries, np.arange(m)] = 1.0
    eye = sp.identity(M.shape[0], dtype=complex, format="csc")
    out = np.empty((m, len(omega)), dtype=complex)
    for i, w in enumerate(omega):
        z = np.exp(1j * w * T)
        P = C @ spla.splu(z * eye - A_o).solve(B)
        for j in range(m):
            o = [k for k in range(m) if k != j]
            Poo = P[np.ix_(o, o)]
            out[j, i] = P[j, j] + P[j, o] @ np.linalg.solve(np.eye(m - 1) - Poo, P[o, j])
    return out


def margins(G, omega, T: float) -> dict:
    """Phase margin, crossover and delay margin of a broken loop's response G (python-control).

    L = -G (negative feedback, python-control's convention) as an FRD; ``control.stability_margins`` gives
    the gain and phase margins and the crossovers.

    Parameters
    ----------
    G : array_like of complex
        The broken loop's response at `omega` (w = y closes it).
    omega : array_like
        Frequencies, rad/s (ascending, > 0).
    T : float
        The step, s.

    Returns
    -------
    dict
        ``phase_margin_deg``, ``crossover_rad_s``, ``delay_margin_s`` (phase margin / crossover; inf when
        |L| never reaches 1), ``gain_margin`` (python-control's, the factor to the nearest -1 crossing),
        ``phase_crossover_rad_s``.
    """
    gm, pm, _, wpc, wgc, _ = control.stability_margins(control.frd(-np.asarray(G), np.asarray(omega), dt=T))
    delay = math.inf if not np.isfinite(wgc) or wgc <= 0 or not np.isfinite(pm) else math.radians(pm) / wgc
    return {"phase_margin_deg": float(pm), "crossover_rad_s": float(wgc), "delay_margin_s": float(delay),
            "gain_margin": float(gm), "phase_crossover_rad_s": float(wpc)}


def delayed(A, entries, d: int):
    """The loop with d steps of transport delay on the state entries `entries` (where the plant reads them).

    The columns of `entries` (what the rest of the state reads of them) move to the last of d new copies,
    shifted one step each: entry -> copy 1 -> ... -> copy d -> the plant.

    Parameters
    ----------
    A : ndarray or sparse matrix, shape (n, n)
    entries : sequence of int
        The delayed entries (the inputs the plant receives).
    d : int
        Steps of delay, >= 0.

    Returns
    -------
    sparse matrix (CSR), shape (n + d len(entries), n + d len(entries))
    """
    M = _csr(A)
    if d == 0:
        return M
    n, m = M.shape[0], len(entries)
    entries = list(entries)
    cols = M[:, entries]  # (n, m): who reads the inputs
    keep = M.tolil()
    keep[:, entries] = 0.0
    blocks = [[keep.tocsr(), None], [None, None]]
    reads = sp.lil_matrix((n, d * m))
    reads[:, (d - 1) * m:] = cols
    blocks[0][1] = reads.tocsr()
    feed = sp.lil_matrix((d * m, n))
    for i, e in enumerate(entries):
        feed[i, e] = 1.0
    blocks[1][0] = feed.tocsr()
    shift = sp.lil_matrix((d * m, d * m))
    for s in range(1, d):
        for i in range(m):
            shift[s * m + i, (s - 1) * m + i] = 1.0
    blocks[1][1] = shift.tocsr()
    return sp.bmat(blocks, format="csr")


def delay_margin_steps(A, entries, d_max: int = 4096, power: int = 1) -> int:
    """The largest transport delay, in steps, on all of `entries` at once that keeps the loop stable.

    Parameters
    ----------
    A : ndarray or sparse matrix, shape (n, n)
    entries : sequence of int
        The plant's inputs.
    d_max : int, optional
        The largest delay tried.
    power : int, optional
        As :func:`dominant`.

    Returns
    -------
    int
        -1 when the loop is unstable without delay, d_max when it is stable with d_max.
    """
    def stable(d):
        return spectral_radius(delayed(A, entries, d), power) < 1.0

    if not stable(0):
        return -1
    lo, hi = 0, 1
    while hi <= d_max and stable(hi):
        lo, hi = hi, 2 * hi
    if hi > d_max:
        return d_max if stable(d_max) else _bisect(stable, lo, d_max)
    return _bisect(stable, lo, hi)


def _bisect(stable, lo: int, hi: int) -> int:
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo

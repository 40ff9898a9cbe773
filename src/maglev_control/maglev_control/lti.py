"""Discrete LTI machinery: Tustin discretisation and a block-processing state-space filter.

Pure numpy/scipy (no rclpy). Conventions:

* Continuous systems are state-space tuples ``(A, B, C, D)``; discrete ones are the
  same tuple of the sampled system ``x[k+1] = Ad x[k] + Bd u[k]``,
  ``y[k] = Cd x[k] + Dd u[k]``.
* Frequencies are in rad/s, sampling rates in Hz (samples per second).

:func:`tustin` implements the prewarped bilinear transform of Sec. 4.2 of the paper
("Tustin's method with frequency prewarp of their respective cutoff frequency").
:class:`LinearFilter` runs a discrete system on several identical, independent channels; a
block of samples is one call of the compiled recursion :func:`filter_block` (a kernel, see
:mod:`maglev_common.jit`).
"""
from __future__ import annotations

from numbers import Integral, Real

import numpy as np

from maglev_common.jit import kernel

__all__ = [
    "tustin",
    "prewarp_step",
    "ss_series",
    "ss_append",
    "LinearFilter",
    "filter_block",
]


# ----------------------------------------------------------------------------- helpers

def _check_fs(fs) -> float:
    if isinstance(fs, bool) or not isinstance(fs, Real) or not np.isfinite(fs) or fs <= 0:
        raise ValueError(f"sampling rate fs must be a finite number > 0 Hz, got {fs!r}")
    return float(fs)


def _check_frequency(w, fs: float, name: str) -> float:
    """A frequency in rad/s strictly between 0 and the Nyquist frequency pi*fs."""
    if isinstance(w, bool) or not isinstance(w, Real) or not np.isfinite(w):
        raise ValueError(f"{name} must be a finite number in rad/s, got {w!r}")
    w = float(w)
    nyq = np.pi * fs
    if not 0.0 < w < nyq:
        raise ValueError(
            f"{name} = {w} rad/s must lie strictly between 0 and the Nyquist frequency "
            f"pi*fs = {nyq:.6g} rad/s (fs = {fs} Hz)")
    return w


def _check_channels(channels) -> int:
    if isinstance(channels, bool) or not isinstance(channels, Integral) or channels < 1:
        raise ValueError(f"channels must be an integer >= 1, got {channels!r}")
    return int(channels)


def _as_ss(A, B, C, D) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Validate and convert a state-space quadruple (real, finite, consistent shapes).

    Empty state dimension is allowed (a static gain): A (0, 0), B (0, m), C (p, 0).
    """
    mats = []
    for name, M in (("A", A), ("B", B), ("C", C), ("D", D)):
        M = np.asarray(M)
        if np.iscomplexobj(M):
            raise ValueError(f"{name} must be real, got a complex array")
        try:
            M = M.astype(float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} must be a real numeric matrix: {exc}") from None
        if M.ndim != 2:
            raise ValueError(f"{name} must be a 2-D matrix, got shape {M.shape}")
        if not np.all(np.isfinite(M)):
            raise ValueError(f"{name} contains non-finite values")
        mats.append(M)
    A, B, C, D = mats
    n = A.shape[0]
    if A.shape != (n, n):
        raise ValueError(f"A must be square, got shape {A.shape}")
    if B.shape[0] != n:
        raise ValueError(f"B must have {n} rows (the state dimension of A), got shape {B.shape}")
    if C.shape[1] != n:
        raise ValueError(f"C must have {n} columns (the state dimension of A), got shape {C.shape}")
    m, p = B.shape[1], C.shape[0]
    if D.shape != (p, m):
        raise ValueError(f"D must have shape (n_outputs, n_inputs) = ({p}, {m}), got {D.shape}")
    if m < 1 or p < 1:
        raise ValueError(f"a system needs at least one input and one output, got {m} and {p}")
    return A, B, C, D


# ------------------------------------------------------------------------ discretisation

def prewarp_step(fs: float, prewarp: float | None = None) -> float:
    """Effective step of the (prewarped) bilinear transform.

    Tustin maps ``s = (2/h) (z - 1)/(z + 1)``. Plain Tustin uses ``h = 1/fs``; prewarping at
    ``w_p`` uses ``h = 2 tan(w_p/(2 fs)) / w_p`` so that ``s = j w_p`` maps exactly onto
    ``z = exp(j w_p / fs)``.

    Parameters
    ----------
    fs : float
        Sampling rate, Hz.
    prewarp : float, optional
        Prewarp frequency w_p, rad/s, strictly between 0 and pi fs; None: plain Tustin.

    Returns
    -------
    float
        h, s.

    Raises
    ------
    ValueError
        If ``fs <= 0`` or the prewarp frequency is outside ``(0, pi fs)``.
    """
    fs = _check_fs(fs)
    if prewarp is None:
        return 1.0 / fs
    wp = _check_frequency(prewarp, fs, "prewarp")
    return 2.0 * np.tan(wp / (2.0 * fs)) / wp


def tustin(A, B, C, D, fs: float, prewarp: float | None = None
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Tustin (bilinear) discretisation of ``(A, B, C, D)`` at ``fs`` Hz, prewarped at ``prewarp`` rad/s.

    Uses :func:`scipy.signal.cont2discrete` (``method="bilinear"``) with the effective step
    :func:`prewarp_step`; with ``prewarp=None`` it is plain Tustin. The discrete frequency
    response equals the continuous one exactly at ``prewarp`` (and at DC, for any choice).

    The returned realisation is scipy's: ``Ad = M (I + h/2 A)``, ``Bd = M h B``,
    ``Cd = C M``, ``Dd = D + C M B h/2`` with ``M = (I - h/2 A)^-1``.

    Parameters
    ----------
    A, B, C, D : array_like
        The continuous realisation, (n, n), (n, m), (p, n), (p, m); n = 0 (a static gain) is allowed.
    fs : float
        Sampling rate, Hz.
    prewarp : float, optional
        Prewarp frequency, rad/s; None: plain Tustin.

    Returns
    -------
    Ad, Bd, Cd, Dd : ndarray
        The discrete realisation, same shapes.

    Raises
    ------
    ValueError
        For inconsistent shapes, ``fs <= 0``, a prewarp frequency outside ``(0, pi fs)``, or a
        continuous system with an eigenvalue at ``s = 2/h`` (it would be mapped to ``z = infinity``).
    """
    import scipy.signal  # here, not at import time: it costs ~1 s of start-up per process
    A, B, C, D = _as_ss(A, B, C, D)
    h = prewarp_step(fs, prewarp)
    n = A.shape[0]
    if n == 0:  # a static gain is its own discretisation
        return A.copy(), B.copy(), C.copy(), D.copy()
    # I - h/2 A singular <=> A has the eigenvalue 2/h (checked on eigenvalues, not on the
    # condition number, which is large for merely badly scaled but harmless realisations).
    lam = np.linalg.eigvals(A)
    if np.any(np.abs(1.0 - 0.5 * h * lam) < 1e-9):
        raise ValueError(
            f"continuous system has an eigenvalue at (or extremely close to) s = 2/h = {2.0 / h:.6g} 1/s, "
            "which Tustin maps to z = infinity")
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((A, B, C, D), h, method="bilinear")
    return (np.asarray(Ad, float), np.asarray(Bd, float), np.asarray(Cd, float),
            np.asarray(Dd, float))


# ------------------------------------------------------------------ state-space algebra

def ss_series(first, second) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cascade ``u -> first -> second -> y`` of two state-space systems (continuous or discrete).

    State ordering ``x = (x_first, x_second)``. Written out because scipy has no
    state-space interconnection routine; it is the textbook block formula.

    Parameters
    ----------
    first, second : tuple of 4 array_like
        ``(A, B, C, D)`` of the two systems; the outputs of `first` are the inputs of `second`.

    Returns
    -------
    A, B, C, D : ndarray
        The cascade.

    Raises
    ------
    ValueError
        If the output count of `first` is not the input count of `second`, or a realisation is invalid.
    """
    A1, B1, C1, D1 = _as_ss(*first)
    A2, B2, C2, D2 = _as_ss(*second)
    if C1.shape[0] != B2.shape[1]:
        raise ValueError(
            f"cannot cascade: first system has {C1.shape[0]} outputs, second has {B2.shape[1]} inputs")
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.block([[A1, np.zeros((n1, n2))], [B2 @ C1, A2]])
    B = np.vstack([B1, B2 @ D1])
    C = np.hstack([D2 @ C1, C2])
    D = D2 @ D1
    return A, B, C, D


def ss_append(*systems) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Block-diagonal stacking of independent systems (inputs, outputs and states concatenated).

    Parameters
    ----------
    *systems : tuple of 4 array_like
        ``(A, B, C, D)`` of each system (static gains with no states allowed).

    Returns
    -------
    A, B, C, D : ndarray
        The stacked system.

    Raises
    ------
    ValueError
        If no system is given, or a realisation is invalid.
    """
    if not systems:
        raise ValueError("ss_append needs at least one system")
    quads = [_as_ss(*s) for s in systems]
    # Assembled by hand: scipy.linalg.block_diag cannot express empty blocks such as the
    # (0, m) input matrix of a static gain.
    ns = [q[0].shape[0] for q in quads]
    ms = [q[1].shape[1] for q in quads]
    ps = [q[2].shape[0] for q in quads]
    n, m, p = sum(ns), sum(ms), sum(ps)
    A, B, C, D = np.zeros((n, n)), np.zeros((n, m)), np.zeros((p, n)), np.zeros((p, m))
    i = j = k = 0
    for (Ai, Bi, Ci, Di), ni, mi, pi in zip(quads, ns, ms, ps):
        A[i:i + ni, i:i + ni] = Ai
        B[i:i + ni, j:j + mi] = Bi
        C[k:k + pi, i:i + ni] = Ci
        D[k:k + pi, j:j + mi] = Di
        i, j, k = i + ni, j + mi, k + pi
    return A, B, C, D


# ------------------------------------------------------------------------- the filter

@kernel
def filter_block(A, B, C, D, x, u, y, xn):
    """Run ``x[k+1] = A x[k] + B u[k]``, ``y[k] = C x[k] + D u[k]`` over a block, channel by channel.

    Parameters
    ----------
    A, B, C, D : ndarray
        The discrete realisation, (n, n), (n, m), (p, n), (p, m).
    x : ndarray, shape (channels, n)
        The state at the block's first sample; replaced by the state after its last sample.
    u : ndarray, shape (M, channels, m)
        The inputs, sample by sample.
    y : ndarray, shape (M, channels, p)
        Filled with the outputs (it must not be ``u``).
    xn : ndarray, shape (n,)
        Scratch space.
    """
    M, channels, m = u.shape
    for k in range(M):
        for c in range(channels):
            for i in range(C.shape[0]):
                y[k, c, i] = _row(C, D, i, x[c], u[k, c])
            for i in range(A.shape[0]):
                xn[i] = _row(A, B, i, x[c], u[k, c])
            for i in range(A.shape[0]):
                x[c, i] = xn[i]


@kernel
def _row(F, G, i, x, u):
    """Row i of F x + G u, summed in order (x first)."""
    acc = 0.0
    for j in range(x.shape[0]):
        acc += F[i, j] * x[j]
    for j in range(u.shape[0]):
        acc += G[i, j] * u[j]
    return acc


class LinearFilter:
    """Discrete LTI state-space filter x[k+1] = Ad x[k] + Bd u[k], y[k] = Cd x[k] + Dd u[k].

    It runs on `channels` independent channels with identical dynamics.

    A block of samples is one call of the compiled recursion :func:`filter_block`, so feeding a
    signal in one block or in many smaller blocks gives the same bits.

    Parameters
    ----------
    Ad, Bd, Cd, Dd : array_like
        The discrete realisation, (n, n), (n, m), (p, n), (p, m).
    channels : int
        Number of independent channels, >= 1.
    fs : float, optional
        Sampling rate, Hz (informational: the default of :meth:`frequency_response`).

    Attributes
    ----------
    n_states, n_inputs, n_outputs : int
        n, m and p.
    channels : int
        Number of channels.
    fs : float or None
        Sampling rate, Hz.
    state : ndarray, shape (channels, n_states)
        The state, the array the kernel updates in place.
    scratch : ndarray, shape (n_states,)
        The kernel's scratch space.
    """

    def __init__(self, Ad, Bd, Cd, Dd, channels: int, *, fs: float | None = None):
        Ad, Bd, Cd, Dd = (np.ascontiguousarray(M) for M in _as_ss(Ad, Bd, Cd, Dd))
        self.Ad, self.Bd, self.Cd, self.Dd = Ad, Bd, Cd, Dd
        self.n_states = Ad.shape[0]
        self.n_inputs = Bd.shape[1]
        self.n_outputs = Cd.shape[0]
        self.channels = _check_channels(channels)
        self.fs = None if fs is None else _check_fs(fs)
        self.state = np.zeros((self.channels, self.n_states))
        self.scratch = np.zeros(self.n_states)  #: the kernel's scratch space

    def kernel_args(self) -> tuple:
        """The realisation and the state as :func:`filter_block` takes them before (u, y).

        Returns
        -------
        tuple
            ``(Ad, Bd, Cd, Dd, state)``; the scratch space the kernel takes after (u, y) is :attr:`scratch`.
        """
        return self.Ad, self.Bd, self.Cd, self.Dd, self.state

    def __repr__(self) -> str:
        return (f"LinearFilter(n_states={self.n_states}, n_inputs={self.n_inputs}, "
                f"n_outputs={self.n_outputs}, channels={self.channels}, fs={self.fs})")

    @property
    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The discrete realisation ``(Ad, Bd, Cd, Dd)``."""
        return self.Ad, self.Bd, self.Cd, self.Dd

    @property
    def poles(self) -> np.ndarray:
        """Eigenvalues of ``Ad`` (discrete poles, not necessarily minimal)."""
        return np.linalg.eigvals(self.Ad) if self.n_states else np.zeros(0, complex)

    # ------------------------------------------------------------------ processing
    def process_block(self, u: np.ndarray) -> np.ndarray:
        """Filter a block of samples (kernel :func:`filter_block`).

        The state is carried across calls, so feeding a signal in one block or in many
        smaller blocks gives the same output.

        Parameters
        ----------
        u : array_like, shape (M, channels, n_inputs)
            The inputs, sample by sample.

        Returns
        -------
        ndarray, shape (M, channels, n_outputs)
            The outputs.

        Raises
        ------
        ValueError
            For a wrong shape or non-finite inputs.
        """
        u = np.ascontiguousarray(u, dtype=float)
        if u.ndim != 3 or u.shape[1:] != (self.channels, self.n_inputs):
            raise ValueError(
                f"u must have shape (M, channels={self.channels}, n_inputs={self.n_inputs}), got {u.shape}")
        if not np.isfinite(u).all():
            raise ValueError("u contains non-finite values")
        y = np.empty((u.shape[0], self.channels, self.n_outputs))
        filter_block(*self.kernel_args(), u, y, self.scratch)
        return y

    def step(self, u: np.ndarray) -> np.ndarray:
        """Filter one sample (:meth:`process_block` of one row).

        Parameters
        ----------
        u : array_like, shape (channels, n_inputs)
            The input.

        Returns
        -------
        ndarray, shape (channels, n_outputs)
            The output.
        """
        u = np.asarray(u, dtype=float)
        return self.process_block(u[None])[0]

    def steady_state(self, u0: np.ndarray) -> np.ndarray:
        """The state that stays put under a constant input.

        Parameters
        ----------
        u0 : array_like, shape (channels, n_inputs) or (n_inputs,)
            The constant input (one row for all channels).

        Returns
        -------
        ndarray, shape (channels, n_states)
            x with x = Ad x + Bd u0.

        Raises
        ------
        ValueError
            For a wrong shape, non-finite values, or a pole at z = 1 (no unique steady state).
        """
        u0 = self._check_u0(u0)
        if self.n_states == 0:
            return np.zeros((self.channels, 0))
        I_A = np.eye(self.n_states) - self.Ad
        if np.any(np.abs(1.0 - np.linalg.eigvals(self.Ad)) < 1e-12):
            raise ValueError("the filter has a pole at z = 1 (integrator): no unique steady state "
                             "for a constant input")
        # x = A x + B u0  <=>  (I - A) x = B u0, for all channels at once
        return np.linalg.solve(I_A, self.Bd @ u0.T).T

    def _check_u0(self, u0) -> np.ndarray:
        u0 = np.asarray(u0, dtype=float)
        if u0.shape == (self.n_inputs,):
            u0 = np.broadcast_to(u0, (self.channels, self.n_inputs))
        if u0.shape != (self.channels, self.n_inputs):
            raise ValueError(
                f"u0 must have shape (channels={self.channels}, n_inputs={self.n_inputs}) "
                f"or ({self.n_inputs},), got {u0.shape}")
        if not np.all(np.isfinite(u0)):
            raise ValueError("u0 contains non-finite values")
        return u0

    def reset(self, u0: np.ndarray | None = None) -> None:
        """Zero state, or the steady state for a constant input.

        Parameters
        ----------
        u0 : array_like, shape (channels, n_inputs) or (n_inputs,), optional
            The constant input (:meth:`steady_state`); None: zero state.
        """
        self.state[:] = 0.0 if u0 is None else self.steady_state(u0)

    def get_state(self) -> np.ndarray:
        """Copy of the state.

        Returns
        -------
        ndarray, shape (channels, n_states)
        """
        return self.state.copy()

    def set_state(self, x) -> None:
        """Set the state.

        Parameters
        ----------
        x : array_like, shape (channels, n_states)
            The new state (finite).

        Raises
        ------
        ValueError
            For a wrong shape or non-finite values.
        """
        x = np.asarray(x, dtype=float)
        if x.shape != (self.channels, self.n_states):
            raise ValueError(
                f"state must have shape (channels={self.channels}, n_states={self.n_states}), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("state contains non-finite values")
        self.state[:] = x

    # ----------------------------------------------------------------- analysis
    def frequency_response(self, omega, fs: float | None = None) -> np.ndarray:
        """The frequency response ``H(exp(j omega / fs))``.

        Evaluated directly as ``Cd (zI - Ad)^-1 Bd + Dd`` (batched solve) because
        :func:`scipy.signal.dfreqresp` handles SISO systems only.

        Parameters
        ----------
        omega : array_like
            Frequencies, rad/s (scalar or 1-D).
        fs : float, optional
            Sampling rate, Hz; default the filter's :attr:`fs`.

        Returns
        -------
        ndarray of complex, shape (len(omega), n_outputs, n_inputs)

        Raises
        ------
        ValueError
            If no sampling rate is known, or omega is not a finite 1-D array.
        """
        if fs is None:
            if self.fs is None:
                raise ValueError("fs is required (this filter has no fs attribute)")
            fs = self.fs
        fs = _check_fs(fs)
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        if omega.ndim != 1 or not np.all(np.isfinite(omega)):
            raise ValueError("omega must be a finite 1-D array of frequencies in rad/s")
        z = np.exp(1j * omega / fs)
        H = np.broadcast_to(self.Dd.astype(complex), (omega.size, self.n_outputs, self.n_inputs)).copy()
        if self.n_states:
            n = self.n_states
            zIA = z[:, None, None] * np.eye(n) - self.Ad
            X = np.linalg.solve(zIA, np.broadcast_to(self.Bd.astype(complex), (omega.size, n, self.n_inputs)))
            H += self.Cd @ X
        return H

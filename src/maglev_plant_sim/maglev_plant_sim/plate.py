"""The simulated plate: rigid 3-DOF body + one bending mode, four magnets,
current drivers, gap sensors, mechanical stops and fault injection.

Physics (SI units, derived from first principles, see :mod:`.truth`)
-------------------------------------------------------------------
The frame-to-plate distance of the rigid body is s(x, y) = z + p x + q y (z at
the centre of mass, grows downward; p, q slopes). A twist (saddle) mode with
modal coordinate a adds a * phi(x, y); its shape is given at the magnet corners
(``bend_shape_f``) and at the sensor corners (``bend_shape_d``). Upward corner
forces U_j act at the magnet corners (x_j, y_j) = (+-l_fx, +-l_fy)::

    m   z'' = m g - sum U_j
    J_y p'' =     - sum U_j x_j
    J_x q'' =     - sum U_j y_j
    m_b a'' = -m_b (2 zeta w a' + w^2 a) - sum U_j phi_f,j

with U_j = F_j + (screw contact) - (magnet-face contact) and the magnet force
F_j = F0_j / (1 + F0_j / f_sat), F0_j = i_j^2 / d_j(max(h_j, 0))^2,
d_j(h) = (d0_j + d1_j h)(1 + e_j), i.e. eq. (2) with a model error. The gap is
h_j = s(x_j, y_j) + a phi_f,j and sensor j reads s(+-l_dx, +-l_dy) + a phi_d,j.

The four magnet gaps (h_1..h_4) are an invertible linear image of (z, p, q, a),
so the integrator works directly on h and h' (8 states)::

    h'' = g 1 + phi_f (-2 zeta w a' - w^2 a) - G U,
    G_jk = 1/m + x_j x_k / J_y + y_j y_k / J_x + phi_f,j phi_f,k / m_b.

Stops: four screws under the magnet corners at h = h_rest (5.5 mm) are
unilateral spring-dampers, U_j += max(0, k (h_j - h_rest) + c h_j') for
h_j > h_rest; the magnet faces (h_j < 0) likewise push down. The magnetic force
is evaluated at max(h, 0).

Current driver: i_cmd is limited to [i_min, i_max] and held over each sample;
the coil current follows it with a first-order lag (time constant tau_i),
integrated exactly (exponential). Faults (:mod:`.faults`) then act on the
actual current (affine map evaluated at the sample instant, limited again to
[i_min, i_max]) and on the raw reading.

Timing: sample n is taken at t_n = n ts (readings of the state at t_n), then the
state is integrated over [t_n, t_n + ts) with the held command, by classical
RK4 with ``substeps`` steps per sample.

The equations above are the kernels :func:`corner_forces` and :func:`gap_accelerations`,
integrated by :func:`rk4_substep`; :func:`plate_block` steps a block of samples and
reads the sensors (noise, quantisation, sensor faults). The :class:`Plate` stage holds
the state (h, h', i) in one array the kernels update in place.
"""
from __future__ import annotations

import copy
import math
from typing import NamedTuple

import numpy as np

from maglev_common.jit import kernel
from maglev_common.model import CORNER_SIGNS, magnet_current, magnet_force

from .faults import FaultSchedule, current_map, faulty_current, sensor_faults
from .truth import SADDLE, TruthParameters

#: Indices of the scalar constants of the equations of motion in the kernels' parameter vector.
H_REST, K_STOP, C_STOP, K_FACE, C_FACE, OMEGA2, C2, GRAVITY, INV_F_SAT = range(9)


@kernel
def truth_force(x, h, d0, d1, inv_f_sat):
    """True magnet force: eq. (2) at max(h, 0) with the true d_j, then the iron saturation F = F0 / (1 + F0 / f_sat).

    Parameters
    ----------
    x : float
        Coil current, A.
    h : float
        Air gap, m.
    d0, d1 : float
        The magnet's true force law d(h) = d0 + d1 h, A/sqrt(N) and A/(sqrt(N) m).
    inv_f_sat : float
        1 / f_sat, 1/N (0: no saturation).

    Returns
    -------
    float
        F, N.
    """
    F0 = magnet_force(x, max(h, 0.0), d0, d1)
    return F0 / (1.0 + F0 * inv_f_sat)


@kernel
def contact_force(h, v, P):
    """Upward force of the stops at a corner (unilateral spring-dampers).

    The screw pushes up for h > h_rest, the magnet face pushes down for h <= 0.

    Parameters
    ----------
    h : float
        Air gap, m.
    v : float
        Gap rate h', m/s.
    P : ndarray, shape (9,)
        The scalar constants of the equations of motion (indices H_REST, K_STOP, C_STOP, K_FACE,
        C_FACE, ...; :meth:`Plate.kernel_args`).

    Returns
    -------
    float
        The force, N (> 0 up, from a screw; < 0 down, from a magnet face; 0 between).
    """
    if h > P[H_REST]:
        return max(0.0, P[K_STOP] * (h - P[H_REST]) + P[C_STOP] * v)
    if h <= 0.0:
        return -max(0.0, -P[K_FACE] * h - P[C_FACE] * v)
    return 0.0


@kernel
def gap_accelerations(h, v, x, G, w, phi, D0, D1, P, acc):
    """The gap accelerations h'' = g 1 + phi (-2 zeta omega a' - omega^2 a) - G U (the module docstring).

    U_j = F_j (:func:`truth_force`) + the stops (:func:`contact_force`); a = w . h is the modal
    coordinate.

    Parameters
    ----------
    h, v : ndarray, shape (4,)
        Gaps (m) and gap rates (m/s) at the magnet corners.
    x : ndarray, shape (4,)
        Coil currents, A.
    G : ndarray, shape (4, 4)
        Compliance of the corners to corner forces, 1/kg (G_jk of the module docstring).
    w : ndarray, shape (4,)
        The modal coordinate's row: a = w . h (zero without the bending mode).
    phi : ndarray, shape (4,)
        The mode shape at the magnet corners, -.
    D0, D1 : ndarray, shape (4,)
        The true force law of each magnet.
    P : ndarray, shape (9,)
        The scalar constants (H_REST, ..., OMEGA2 = omega^2, C2 = 2 zeta omega, GRAVITY, INV_F_SAT).
    acc : ndarray, shape (4,)
        Filled with h'', m/s^2.
    """
    U0 = truth_force(x[0], h[0], D0[0], D1[0], P[INV_F_SAT]) + contact_force(h[0], v[0], P)
    U1 = truth_force(x[1], h[1], D0[1], D1[1], P[INV_F_SAT]) + contact_force(h[1], v[1], P)
    U2 = truth_force(x[2], h[2], D0[2], D1[2], P[INV_F_SAT]) + contact_force(h[2], v[2], P)
    U3 = truth_force(x[3], h[3], D0[3], D1[3], P[INV_F_SAT]) + contact_force(h[3], v[3], P)
    mode = -(P[C2] * (w[0] * v[0] + w[1] * v[1] + w[2] * v[2] + w[3] * v[3])
             + P[OMEGA2] * (w[0] * h[0] + w[1] * h[1] + w[2] * h[2] + w[3] * h[3]))  # the mode's own force
    for j in range(4):
        acc[j] = P[GRAVITY] + phi[j] * mode - (G[j, 0] * U0 + G[j, 1] * U1 + G[j, 2] * U2 + G[j, 3] * U3)


@kernel
def rk4_substep(state, command, a, b, faulted, lo, hi, dt, Eh, Ef, G, w, phi, D0, D1, P, work):
    """One classical RK4 step of the gaps and rates, with the exact first-order current lag.

    The currents at the step's start, middle and end are the lag's exact values there.

    Parameters
    ----------
    state : ndarray, shape (12,)
        (h, h', i) in m, m/s, A (i: the current loop's output, before faults); updated in place.
    command : ndarray, shape (4,)
        The held coil command, A.
    a, b : ndarray, shape (4,)
        The current faults' map i -> a i + b (:func:`.faults.current_map`), acting on the lagged current.
    faulted : bool
        Whether any current fault is active (else a, b are not used).
    lo, hi : float
        Current limits i_min, i_max, A (after the faults).
    dt : float
        Step, s.
    Eh, Ef : float
        exp(-dt / (2 tau_i)) and exp(-dt / tau_i): the lag over half and the whole step.
    G, w, phi, D0, D1, P
        As :func:`gap_accelerations`.
    work : ndarray, shape (>= 11, 4)
        Scratch space.
    """
    h, v, i = state[0:4], state[4:8], state[8:12]
    xa, xm, xe, k1, k2, k3, k4, v2, v3, v4, hs = (work[0], work[1], work[2], work[3], work[4], work[5], work[6],
                                                   work[7], work[8], work[9], work[10])
    for j in range(4):
        c = command[j]
        mid = c + (i[j] - c) * Eh
        xa[j] = faulty_current(i[j], a[j], b[j], lo, hi) if faulted else i[j]
        xm[j] = faulty_current(mid, a[j], b[j], lo, hi) if faulted else mid
        i[j] = c + (i[j] - c) * Ef
        xe[j] = faulty_current(i[j], a[j], b[j], lo, hi) if faulted else i[j]
    hdt, dt6 = 0.5 * dt, dt / 6.0
    gap_accelerations(h, v, xa, G, w, phi, D0, D1, P, k1)
    for j in range(4):
        v2[j] = v[j] + hdt * k1[j]
        hs[j] = h[j] + hdt * v[j]
    gap_accelerations(hs, v2, xm, G, w, phi, D0, D1, P, k2)
    for j in range(4):
        v3[j] = v[j] + hdt * k2[j]
        hs[j] = h[j] + hdt * v2[j]
    gap_accelerations(hs, v3, xm, G, w, phi, D0, D1, P, k3)
    for j in range(4):
        v4[j] = v[j] + dt * k3[j]
        hs[j] = h[j] + dt * v3[j]
    gap_accelerations(hs, v4, xe, G, w, phi, D0, D1, P, k4)
    for j in range(4):
        h[j] += dt6 * (v[j] + 2.0 * (v2[j] + v3[j]) + v4[j])
        v[j] += dt6 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j])


@kernel
def limit_command(i_cmd, lo, hi, out):
    """The current driver's limits on the coil command: out = min(max(i_cmd, lo), hi).

    Parameters
    ----------
    i_cmd : ndarray, shape (4,)
        Commanded currents, A.
    lo, hi : float
        The driver's limits i_min, i_max, A.
    out : ndarray, shape (4,)
        Filled with the limited command, A.
    """
    for j in range(4):
        out[j] = min(max(i_cmd[j], lo), hi)


class PlateState(NamedTuple):
    """The plate stage's state (:meth:`Plate.checkpoint`)."""

    n: int  #: samples done
    x: np.ndarray  #: (h_1..4 m, h'_1..4 m/s, i_1..4 A), what :func:`plate_block` integrates
    noise: dict  #: the sensor noise generator's state
    faults: FaultSchedule  #: the fault schedule (a copy; its table's HELD columns are state too)


@kernel
def plate_block(state, n0, fs, substeps, command, faults, lo, hi, dt, Eh, Ef, G, w, phi, D0, D1, P, S, noise,
                noise_std, quant, Y):
    """Apply the coil command to the M = Y.shape[0] samples n0, n0 + 1, ... and read the sensors.

    Row k of Y is the raw reading of sample n0 + k at t = (n0 + k) / fs, taken before the state is
    integrated over that sample period: the sensors S h (rigid and bending), plus
    noise_std * noise[k], quantised to quant (0: not), then the sensor faults. The current map is
    evaluated at each sample instant and held over the period.

    Parameters
    ----------
    state : ndarray, shape (12,)
        (h, h', i) in m, m/s, A; updated in place.
    n0 : int
        Index of the block's first sample.
    fs : float
        Sample rate, Hz.
    substeps : int
        RK4 steps per sample.
    command : ndarray, shape (R, 4)
        The coil command, A, already limited to [lo, hi]: R = 1, one held over the block; R = M, one per
        sample (row k for sample n0 + k: per-sample commands, option 2b of issue 22).
    faults : ndarray, shape (n_faults, 7)
        The fault table (:attr:`.faults.FaultSchedule.table`); its HELD columns are updated.
    lo, hi, dt, Eh, Ef, G, w, phi, D0, D1, P
        As :func:`rk4_substep` (dt = 1 / (fs substeps)).
    S : ndarray, shape (4, 4)
        Sensor readings per gaps: readings = S h.
    noise : ndarray, shape (M, 4)
        Standard normal draws of the sensor noise.
    noise_std : float
        Noise standard deviation, m.
    quant : float
        Quantisation step, m (0: none).
    Y : ndarray, shape (M, 4)
        Filled with the raw readings of sensors 1..4, m.
    """
    M = Y.shape[0]
    work = np.empty((13, 4))
    a, b = work[11], work[12]
    held = command.shape[0] == 1
    for k in range(M):
        t = (n0 + k) / fs
        for i in range(4):
            Y[k, i] = S[i, 0] * state[0] + S[i, 1] * state[1] + S[i, 2] * state[2] + S[i, 3] * state[3]
        faulted = current_map(faults, t, a, b)
        row = command[0] if held else command[k]
        for _ in range(substeps):
            rk4_substep(state, row, a, b, faulted, lo, hi, dt, Eh, Ef, G, w, phi, D0, D1, P, work)
    for k in range(M):
        t = (n0 + k) / fs
        for i in range(4):
            if noise_std > 0.0:
                Y[k, i] += noise_std * noise[k, i]
            if quant > 0.0:
                Y[k, i] = quant * np.rint(Y[k, i] * (1.0 / quant))
        sensor_faults(faults, t, Y[k])


class Plate:
    """Simulated plate stage, stepped in blocks of samples at fs (kernel :func:`plate_block`).

    Parameters
    ----------
    truth : TruthParameters or dict, optional
        The plant's parameters (a dict goes through :meth:`TruthParameters.from_dict`); default
        ``TruthParameters()``.
    fs : float, optional
        Sample rate f_s, Hz; default 32000.
    seed : int, optional
        Seed of the sensor noise; default 0.
    substeps : int, optional
        RK4 steps per sample, >= 1; default 1.

    Attributes
    ----------
    state : ndarray, shape (12,)
        (h_1..4 m, h'_1..4 m/s, i_1..4 A), the array the kernels update in place.
    faults : FaultSchedule
        The fault injection.
    ts : float
        Sampling period, s.

    Raises
    ------
    ValueError
        For invalid truth parameters, fs or substeps, or a bending mode shape that is a rigid-body pattern.
    """

    def __init__(self, truth: TruthParameters | None = None, fs: float = 32000.0,
                 seed: int = 0, substeps: int = 1):
        if truth is None:
            truth = TruthParameters()
        elif isinstance(truth, dict):
            truth = TruthParameters.from_dict(truth)
        elif not isinstance(truth, TruthParameters):
            raise ValueError(f"truth must be TruthParameters, a dict or None, got {type(truth).__name__}")
        fs = float(fs)
        if not math.isfinite(fs) or fs <= 0.0:
            raise ValueError(f"fs must be a positive finite sampling rate in Hz, got {fs}")
        if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        self.truth = truth
        self.fs = fs
        self.ts = 1.0 / fs
        self.seed = seed
        self.substeps = int(substeps)
        self.faults = FaultSchedule(truth.i_min, truth.i_max)
        self.state = np.zeros(12)  #: (h_1..4 m, h'_1..4 m/s, i_1..4 A): the kernels update it in place
        self._build()
        self.reset()

    # ------------------------------------------------------------------ setup
    def _build(self) -> None:
        tp = self.truth
        sx, sy = CORNER_SIGNS[:, 0], CORNER_SIGNS[:, 1]
        xf, yf = sx * tp.lfx, sy * tp.lfy
        xs, ys = sx * tp.ldx, sy * tp.ldy
        bend = tp.bend_enabled
        phi_f = np.array(tp.bend_shape_f if bend else SADDLE, dtype=float)
        phi_d = np.array(tp.bend_shape_d, dtype=float) if bend else np.zeros(4)
        # h = T (z, p, q, a); y = Ts (z, p, q, a)
        T = np.column_stack([np.ones(4), xf, yf, phi_f])
        if abs(np.linalg.det(T)) < 1e-12 * np.abs(T).max() ** 4:
            raise ValueError("bend_shape_f is a rigid-body pattern; the mode must be a true deformation")
        Tinv = np.linalg.inv(T)
        Ts = np.column_stack([np.ones(4), xs, ys, phi_d])
        m, Jx, Jy = tp.m_true, tp.Jx_true, tp.Jy_true
        # h'' = g 1 + phi (mode) - G U: compliance of the corners to corner forces
        self._Gr = 1.0 / m + np.outer(xf, xf) / Jy + np.outer(yf, yf) / Jx  # rigid part
        G = self._Gr + np.outer(phi_f, phi_f) / tp.bend_mass if bend else self._Gr
        self._T, self._Tinv, self._G = T, Tinv, np.ascontiguousarray(G)
        self._S = np.ascontiguousarray(Ts @ Tinv)  # sensors = S h
        self._w = Tinv[3].copy()  # a = w . h
        self._phi = phi_f if bend else np.zeros(4)
        self._D0 = np.array(tp.d0_true)
        self._D1 = np.array(tp.d1_true)
        self._P = np.zeros(9)
        self._P[[H_REST, K_STOP, C_STOP, K_FACE, C_FACE]] = tp.h_rest, tp.k_stop, tp.c_stop, tp.k_face, tp.c_face
        self._P[OMEGA2] = tp.bend_omega ** 2 if bend else 0.0
        self._P[C2] = 2.0 * tp.bend_zeta * tp.bend_omega if bend else 0.0
        self._P[GRAVITY] = tp.g
        self._P[INV_F_SAT] = 1.0 / tp.f_sat if tp.f_sat > 0.0 else 0.0
        dt = self.ts / self.substeps
        self._dt = dt
        self._Eh = math.exp(-0.5 * dt / tp.tau_i)
        self._Ef = math.exp(-dt / tp.tau_i)

    def reset(self) -> None:
        """Plate resting on the screws (static equilibrium), currents 0, t = 0, RNG re-seeded.

        The fault schedule is configuration and is kept (use ``faults.clear()``)."""
        self._n = 0
        self.state[:] = 0.0
        self.state[0:4] = self.rest_gaps()
        self._rng = np.random.default_rng(self.seed)

    def rest_gaps(self) -> np.ndarray:
        """Magnet gaps of the static equilibrium on the four screws.

        Returns
        -------
        ndarray, shape (4,)
            h_1..h_4, m.
        """
        tp = self.truth
        k, hs = tp.k_stop, tp.h_rest
        if k == 0.0 or tp.g == 0.0:
            return np.full(4, hs)
        g1 = np.full(4, tp.g)
        if tp.bend_enabled:
            # 0 = g 1 - G k (h - hs 1) - w^2 phi (w . h)
            A = self._G * k + self._P[OMEGA2] * np.outer(self._phi, self._w)
            return np.linalg.solve(A, g1 + self._G @ np.full(4, k * hs))
        # rigid: h = hs 1 + T_r c, G k T_r c = g 1 (consistent, rank 3)
        Tr = self._T[:, :3]
        c = np.linalg.lstsq(self._G @ Tr * k, g1, rcond=None)[0]
        return hs + Tr @ c

    # --------------------------------------------------------------- helpers
    def hover_state(self, gap: float) -> tuple[np.ndarray, np.ndarray]:
        """Equilibrium with the rigid plate flat at a distance.

        Corner forces are the minimum-norm solution of the rigid equations
        (equal forces m g / 4 for the symmetric layout), the bending mode sits
        at its static deflection under them. Gaps and currents are computed from the truth
        (mass, force-law error, saturation); with them the plate has zero acceleration.

        Parameters
        ----------
        gap : float
            Distance of the rigid plate, m.

        Returns
        -------
        h : ndarray, shape (4,)
            Magnet gaps, m.
        i : ndarray, shape (4,)
            Coil currents, A.

        Raises
        ------
        ValueError
            If a hover force exceeds the saturation force f_sat.
        """
        tp = self.truth
        U = np.linalg.pinv(self._Gr) @ np.full(4, tp.g)
        a = -(self._phi @ U) / (tp.bend_mass * tp.bend_omega ** 2) if tp.bend_enabled else 0.0
        h = float(gap) + self._phi * a
        ifs = self._P[INV_F_SAT]
        if ifs > 0.0:
            if np.any(U * ifs >= 1.0):
                raise ValueError("hover force exceeds the saturation force f_sat")
            U = U / (1.0 - U * ifs)
        return h, magnet_current(U, np.maximum(h, 0.0), self._D0, self._D1)  # (12) with the true d_j

    def hover_currents(self, gap: float) -> np.ndarray:
        """Coil currents of :meth:`hover_state`.

        Parameters
        ----------
        gap : float
            Distance of the rigid plate, m.

        Returns
        -------
        ndarray, shape (4,)
            Currents, A.
        """
        return self.hover_state(gap)[1]

    def set_hover(self, gap: float) -> np.ndarray:
        """Put the plate into the (unstable) hover equilibrium: zero rates, coil currents at their hover values.

        Parameters
        ----------
        gap : float
            Distance of the rigid plate, m (:meth:`hover_state`).

        Returns
        -------
        ndarray, shape (4,)
            The hover currents, A.
        """
        h, i = self.hover_state(gap)
        self.set_state(h, None, i)
        return i

    def set_state(self, gaps, rates=None, currents=None) -> None:
        """Set the gaps, rates and coil currents; t, n and the RNG are kept.

        Parameters
        ----------
        gaps : array_like, shape (4,)
            Magnet gaps h, m.
        rates : array_like, shape (4,), optional
            Gap rates h', m/s; default 0.
        currents : array_like, shape (4,), optional
            Coil currents (the current loop's output), A, within [i_min, i_max]; default 0.

        Raises
        ------
        ValueError
            For non-finite values or currents outside [i_min, i_max].
        """
        h = np.asarray(gaps, dtype=float).reshape(4)
        v = np.zeros(4) if rates is None else np.asarray(rates, dtype=float).reshape(4)
        i = np.zeros(4) if currents is None else np.asarray(currents, dtype=float).reshape(4)
        if not (np.all(np.isfinite(h)) and np.all(np.isfinite(v)) and np.all(np.isfinite(i))):
            raise ValueError("set_state: gaps, rates and currents must be finite")
        if np.any(i < self.truth.i_min) or np.any(i > self.truth.i_max):
            raise ValueError(f"set_state: currents must lie in [{self.truth.i_min}, {self.truth.i_max}] A")
        self.state[:] = np.concatenate([h, v, i])

    # ------------------------------------------------------------ properties
    @property
    def t(self) -> float:
        """Simulated time t_n = n ts of the next sample, s."""
        return self._n / self.fs

    @property
    def n(self) -> int:
        """Number of samples done."""
        return self._n

    @property
    def currents(self) -> np.ndarray:
        """Actual coil currents (after lag, faults and limits) at t, A."""
        return self.faults.apply_current(self.t, self.state[8:12])

    @property
    def currents_lag(self) -> np.ndarray:
        """Coil currents of the current loop before faults, A."""
        return self.state[8:12].copy()

    @property
    def gaps(self) -> np.ndarray:
        """True air gaps h_j at the magnets, m."""
        return self.state[0:4].copy()

    @property
    def gap_rates(self) -> np.ndarray:
        """True gap rates h_j', m/s."""
        return self.state[4:8].copy()

    @property
    def sensors_true(self) -> np.ndarray:
        """Noise-free, fault-free sensor readings (rigid + bending), m."""
        return self._S @ self.state[0:4]

    @property
    def bend(self) -> float:
        """Modal coordinate a of the bending mode (value at the magnet corners), m."""
        return float(self._w @ self.state[0:4]) if self.truth.bend_enabled else 0.0

    @property
    def rigid_state(self) -> np.ndarray:
        """(z, p, q) of the rigid plate: distance at the centre of mass (m) and slopes."""
        return (self._Tinv @ self.state[0:4])[:3]

    def magnet_forces(self, currents=None, gaps=None) -> np.ndarray:
        """True magnet forces F_j (:func:`truth_force`).

        Parameters
        ----------
        currents : array_like, shape (4,), optional
            Coil currents, A; default the actual ones (:attr:`currents`).
        gaps : array_like, shape (4,), optional
            Air gaps, m; default the actual ones.

        Returns
        -------
        ndarray, shape (4,)
            F_j, N.
        """
        i = self.currents if currents is None else np.asarray(currents, dtype=float)
        h = self.gaps if gaps is None else np.asarray(gaps, dtype=float)
        return np.array([truth_force(float(i[j]), float(h[j]), self._D0[j], self._D1[j], self._P[INV_F_SAT])
                         for j in range(4)])

    @property
    def forces(self) -> np.ndarray:
        """True magnet forces at the present state, N."""
        return self.magnet_forces()

    def contact_forces(self) -> np.ndarray:
        """Upward contact forces at the magnet corners (:func:`contact_force`).

        Returns
        -------
        ndarray, shape (4,)
            N: screws > 0, faces < 0.
        """
        return np.array([contact_force(self.state[j], self.state[4 + j], self._P) for j in range(4)])

    def gap_accelerations(self) -> np.ndarray:
        """h'' at the present state and actual currents (:func:`gap_accelerations`).

        Returns
        -------
        ndarray, shape (4,)
            m/s^2.
        """
        acc = np.empty(4)
        gap_accelerations(self.state[0:4].copy(), self.state[4:8].copy(), self.currents, self._G, self._w,
                          self._phi, self._D0, self._D1, self._P, acc)
        return acc

    def sensor_accelerations(self) -> np.ndarray:
        """Noise-free sensor accelerations y'' at the present state.

        Returns
        -------
        ndarray, shape (4,)
            m/s^2.
        """
        return self._S @ self.gap_accelerations()

    def current_gains(self, gap: float, step: float = 1e-4) -> np.ndarray:
        """The input gain of the current law (20) at hover: -d y_k'' / d i_k.

        A step test on a copy of this plate hovering at ``gap``: the current of channel k steps by
        ``step``, with i_4 = (i_2 + i_3) / 2 as in (18), and the sensor acceleration of that channel is read.

        Parameters
        ----------
        gap : float
            Hover distance, m (:meth:`hover_state`).
        step : float, optional
            Current step, A; default 1e-4.

        Returns
        -------
        ndarray, shape (3,)
            The gains of channels 1..3, m/(A s^2).
        """
        plate = copy.deepcopy(self)
        h, i0 = plate.hover_state(gap)

        def accelerations(i):
            plate.set_state(h, None, i)
            return plate.sensor_accelerations()[:3]

        gains = np.empty(3)
        for k in range(3):
            di = np.zeros(4)
            di[k] = step
            di[3] = 0.5 * (di[1] + di[2])
            gains[k] = -(accelerations(i0 + di) - accelerations(i0))[k] / step
        return gains

    # -------------------------------------------------------------- stepping
    def kernel_args(self) -> tuple:
        """The constants :func:`plate_block` takes after (state, n0, fs, substeps, command, faults).

        Returns
        -------
        tuple
            ``(lo, hi, dt, Eh, Ef, G, w, phi, D0, D1, P, S)``.
        """
        tp = self.truth
        return (tp.i_min, tp.i_max, self._dt, self._Eh, self._Ef, self._G, self._w, self._phi, self._D0, self._D1,
                self._P, self._S)

    def noise(self, samples: int) -> np.ndarray:
        """Standard normal draws for the sensor noise of the next samples.

        The generator's stream does not depend on how it is cut into blocks; without noise
        (``noise_std == 0``) nothing is drawn.

        Parameters
        ----------
        samples : int
            Number of samples.

        Returns
        -------
        ndarray, shape (samples, 4)
            The draws (zeros without noise).
        """
        return self._rng.standard_normal((samples, 4)) if self.truth.noise_std > 0.0 else np.zeros((samples, 4))

    def noise_state(self) -> dict:
        """The noise generator's state: :meth:`set_noise_state` returns to it."""
        return self._rng.bit_generator.state

    def set_noise_state(self, state: dict, samples: int = 0) -> None:
        """Return the noise generator to a state, then past the draws of some samples.

        Parameters
        ----------
        state : dict
            A :meth:`noise_state`.
        samples : int, optional
            Samples whose draws (:meth:`noise`) to pass.
        """
        self._rng.bit_generator.state = state
        self.noise(samples)

    def checkpoint(self) -> PlateState:
        """The plate's state as one record (copies): :meth:`restore` returns to it.

        Returns
        -------
        PlateState
        """
        return PlateState(self._n, self.state.copy(), copy.deepcopy(self.noise_state()), copy.deepcopy(self.faults))

    def restore(self, record: PlateState) -> None:
        """Return to a :meth:`checkpoint`: the next blocks give the same readings as after it.

        Parameters
        ----------
        record : PlateState
            A checkpoint of a plate with the same truth parameters.
        """
        self._n = int(record.n)
        self.state[:] = record.x
        self.set_noise_state(copy.deepcopy(record.noise))
        self.faults = copy.deepcopy(record.faults)

    def loop_args(self) -> tuple:
        """What a compiled loop passes for this plate (``offline.simulation.closed_loop_steps``).

        Returns
        -------
        tuple
            ``(state, substeps, faults table, kernel_args(), noise_std, quant)``: the state array the
            kernels update in place, then the constants of :func:`plate_block`.
        """
        tp = self.truth
        return self.state, self.substeps, self.faults.table, self.kernel_args(), tp.noise_std, tp.quant

    def advance(self, samples: int) -> None:
        """Count samples that a compiled loop stepped with :func:`plate_block` on :meth:`loop_args`.

        Parameters
        ----------
        samples : int
            Samples stepped, >= 0 (their noise draws taken with :meth:`noise`).
        """
        self._n += int(samples)

    def warm(self, M: int) -> None:
        """Load (or compile) the kernels for blocks of M on a copy of this plate; the plate is unchanged.

        Parameters
        ----------
        M : int
            Samples per block (as the sensor stage's ``warm``).
        """
        copy.deepcopy(self).step_block(np.zeros(4), M)

    def command(self, i_cmd) -> np.ndarray:
        """The coil command limited to [i_min, i_max].

        Parameters
        ----------
        i_cmd : array_like, 4 values, or shape (R, 4)
            Commanded currents, A; R rows: one per sample (per-sample commands).

        Returns
        -------
        ndarray, shape (4,) or (R, 4)
            The limited command, A.

        Raises
        ------
        ValueError
            For a bad shape or non-finite values.
        """
        ic = np.array(i_cmd, dtype=float)
        rows = ic.reshape(-1, 4) if ic.ndim == 2 and ic.shape[1:] == (4,) and ic.shape[0] >= 1 else None
        if rows is None:
            ic = ic.reshape(-1)
            if ic.size != 4:
                raise ValueError(f"i_cmd must have 4 entries (or one row of 4 per sample), got shape "
                                 f"{np.shape(i_cmd)}")
            rows = ic[None]
        if not np.all(np.isfinite(rows)):
            raise ValueError(f"i_cmd must be finite, got {rows.tolist()}")
        out = np.empty(rows.shape)
        for r in range(rows.shape[0]):
            limit_command(rows[r], self.truth.i_min, self.truth.i_max, out[r])
        return out if ic.ndim == 2 else out[0]

    def step_block(self, i_cmd, M: int) -> np.ndarray:
        """Apply the commanded currents to M samples (kernel :func:`plate_block`).

        Parameters
        ----------
        i_cmd : array_like, 4 values, or shape (M, 4)
            Commanded currents, A (limited by :meth:`command`): held over the M samples, or one row per sample
            (per-sample commands, option 2b of issue 22).
        M : int
            Number of samples, >= 0.

        Returns
        -------
        ndarray, shape (M, 4)
            The raw readings of sensors 1..4, m: row k is sample n0 + k (n0 = :attr:`n` before the
            call) taken at t = (n0 + k) ts, before the state is integrated over that sample period.

        Raises
        ------
        ValueError
            For a bad M or command.
        """
        if isinstance(M, bool) or int(M) != M or M < 0:
            raise ValueError(f"M must be a non-negative integer, got {M!r}")
        M = int(M)
        command = self.command(i_cmd).reshape(-1, 4)
        if command.shape[0] not in (1, M):
            raise ValueError(f"a command of {command.shape[0]} samples for a block of {M}")
        Y = np.empty((M, 4))
        if M == 0:
            return Y
        tp = self.truth
        plate_block(self.state, self._n, self.fs, self.substeps, command, self.faults.table, *self.kernel_args(),
                    self.noise(M), tp.noise_std, tp.quant, Y)
        self._n += M
        return Y

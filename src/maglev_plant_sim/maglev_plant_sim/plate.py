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
RK4 with ``substeps`` steps per sample. The inner loop works on plain Python
floats (no small numpy arrays); noise, quantisation and sensor faults are
vectorised per block.
"""
from __future__ import annotations

import math

import numpy as np

from maglev_control.model import CORNER_SIGNS

from .faults import FaultSchedule
from .truth import SADDLE, TruthParameters


class Plate:
    """Simulated plate stage, stepped in blocks of samples at fs."""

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
        self._T, self._Tinv, self._G = T, Tinv, G
        self._S = Ts @ Tinv  # sensors = S h
        self._St = np.ascontiguousarray(self._S.T)
        self._w = Tinv[3].copy()  # a = w . h
        self._phi = phi_f if bend else np.zeros(4)
        self._om2 = tp.bend_omega ** 2 if bend else 0.0
        self._c2 = 2.0 * tp.bend_zeta * tp.bend_omega if bend else 0.0
        self._D0 = np.array(tp.d0_true)
        self._D1 = np.array(tp.d1_true)
        self._ifs = 1.0 / tp.f_sat if tp.f_sat > 0.0 else 0.0
        dt = self.ts / self.substeps
        self._dt = dt
        self._Eh = math.exp(-0.5 * dt / tp.tau_i)
        self._Ef = math.exp(-dt / tp.tau_i)
        self._kernels = (_kernel(bend, False), _kernel(bend, True))
        # constants of the inner loop as one flat tuple of Python floats
        self._consts = (tuple(float(v) for v in G.ravel())
                        + tuple(float(v) for v in self._w)
                        + tuple(float(v) for v in self._phi)
                        + tuple(float(v) for v in self._D0)
                        + tuple(float(v) for v in self._D1)
                        + (float(tp.h_rest), float(tp.k_stop), float(tp.c_stop),
                           float(tp.k_face), float(tp.c_face), float(self._om2),
                           float(self._c2), float(tp.g), float(self._ifs)))

    def reset(self) -> None:
        """Plate resting on the screws (static equilibrium), currents 0, t = 0, RNG re-seeded.

        The fault schedule is configuration and is kept (use ``faults.clear()``)."""
        self._n = 0
        self._h = [float(v) for v in self.rest_gaps()]
        self._v = [0.0, 0.0, 0.0, 0.0]
        self._i = [0.0, 0.0, 0.0, 0.0]
        self._rng = np.random.default_rng(self.seed)

    def rest_gaps(self) -> np.ndarray:
        """Magnet gaps of the static equilibrium on the four screws, m."""
        tp = self.truth
        k, hs = tp.k_stop, tp.h_rest
        if k == 0.0 or tp.g == 0.0:
            return np.full(4, hs)
        g1 = np.full(4, tp.g)
        if tp.bend_enabled:
            # 0 = g 1 - G k (h - hs 1) - w^2 phi (w . h)
            A = self._G * k + self._om2 * np.outer(self._phi, self._w)
            return np.linalg.solve(A, g1 + self._G @ np.full(4, k * hs))
        # rigid: h = hs 1 + T_r c, G k T_r c = g 1 (consistent, rank 3)
        Tr = self._T[:, :3]
        c = np.linalg.lstsq(self._G @ Tr * k, g1, rcond=None)[0]
        return hs + Tr @ c

    # --------------------------------------------------------------- helpers
    def hover_state(self, gap: float) -> tuple[np.ndarray, np.ndarray]:
        """Equilibrium with the rigid plate flat at distance ``gap`` (m).

        Corner forces are the minimum-norm solution of the rigid equations
        (equal forces m g / 4 for the symmetric layout), the bending mode sits
        at its static deflection under them. Returns (gaps h_j in m, coil
        currents in A) computed from the truth (mass, force-law error,
        saturation); with them the plate has zero acceleration.
        """
        tp = self.truth
        U = np.linalg.pinv(self._Gr) @ np.full(4, tp.g)
        a = -(self._phi @ U) / (tp.bend_mass * tp.bend_omega ** 2) if tp.bend_enabled else 0.0
        h = float(gap) + self._phi * a
        if self._ifs > 0.0:
            if np.any(U * self._ifs >= 1.0):
                raise ValueError("hover force exceeds the saturation force f_sat")
            U = U / (1.0 - U * self._ifs)
        d = self._D0 + self._D1 * np.maximum(h, 0.0)
        return h, d * np.sqrt(np.maximum(U, 0.0))

    def hover_currents(self, gap: float) -> np.ndarray:
        """Coil currents (A) of :meth:`hover_state` at ``gap`` (m)."""
        return self.hover_state(gap)[1]

    def set_hover(self, gap: float) -> np.ndarray:
        """Put the plate into the (unstable) hover equilibrium at ``gap`` (m),
        zero rates, coil currents at their hover values; returns those currents."""
        h, i = self.hover_state(gap)
        self.set_state(h, None, i)
        return i

    def set_state(self, gaps, rates=None, currents=None) -> None:
        """Set magnet gaps h (4, m), gap rates h' (4, m/s; default 0) and coil
        currents (4, A; default 0). t, n and the RNG are kept."""
        h = np.asarray(gaps, dtype=float).reshape(4)
        v = np.zeros(4) if rates is None else np.asarray(rates, dtype=float).reshape(4)
        i = np.zeros(4) if currents is None else np.asarray(currents, dtype=float).reshape(4)
        if not (np.all(np.isfinite(h)) and np.all(np.isfinite(v)) and np.all(np.isfinite(i))):
            raise ValueError("set_state: gaps, rates and currents must be finite")
        if np.any(i < self.truth.i_min) or np.any(i > self.truth.i_max):
            raise ValueError(f"set_state: currents must lie in [{self.truth.i_min}, {self.truth.i_max}] A")
        self._h = [float(x) for x in h]
        self._v = [float(x) for x in v]
        self._i = [float(x) for x in i]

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
        return self.faults.apply_current(self.t, np.array(self._i))

    @property
    def currents_lag(self) -> np.ndarray:
        """Coil currents of the current loop before faults, A."""
        return np.array(self._i)

    @property
    def gaps(self) -> np.ndarray:
        """True air gaps h_j at the magnets, m."""
        return np.array(self._h)

    @property
    def gap_rates(self) -> np.ndarray:
        """True gap rates h_j', m/s."""
        return np.array(self._v)

    @property
    def sensors_true(self) -> np.ndarray:
        """Noise-free, fault-free sensor readings (rigid + bending), m."""
        return self._S @ np.array(self._h)

    @property
    def bend(self) -> float:
        """Modal coordinate a of the bending mode (value at the magnet corners), m."""
        return float(self._w @ np.array(self._h)) if self.truth.bend_enabled else 0.0

    @property
    def rigid_state(self) -> np.ndarray:
        """(z, p, q) of the rigid plate: distance at the centre of mass (m) and slopes."""
        return (self._Tinv @ np.array(self._h))[:3]

    def magnet_forces(self, currents=None, gaps=None) -> np.ndarray:
        """True magnet forces F_j (N) for the given (default: actual) currents and gaps."""
        i = self.currents if currents is None else np.asarray(currents, dtype=float)
        h = self.gaps if gaps is None else np.asarray(gaps, dtype=float)
        d = self._D0 + self._D1 * np.maximum(h, 0.0)
        F0 = i * i / (d * d)
        return F0 / (1.0 + F0 * self._ifs)

    @property
    def forces(self) -> np.ndarray:
        """True magnet forces at the present state, N."""
        return self.magnet_forces()

    def contact_forces(self) -> np.ndarray:
        """Upward contact forces at the magnet corners (screws > 0, faces < 0), N."""
        tp = self.truth
        out = np.zeros(4)
        for j in range(4):
            h, v = self._h[j], self._v[j]
            if h > tp.h_rest:
                out[j] = max(0.0, tp.k_stop * (h - tp.h_rest) + tp.c_stop * v)
            elif h < 0.0:
                out[j] = -max(0.0, -tp.k_face * h - tp.c_face * v)
        return out

    def gap_accelerations(self) -> np.ndarray:
        """h'' at the present state and actual currents, m/s^2."""
        U = self.forces + self.contact_forces()
        h, v = np.array(self._h), np.array(self._v)
        mac = -(self._c2 * (self._w @ v) + self._om2 * (self._w @ h))
        return self.truth.g + self._phi * mac - self._G @ U

    def sensor_accelerations(self) -> np.ndarray:
        """Noise-free sensor accelerations y'' (4,) at the present state, m/s^2."""
        return self._S @ self.gap_accelerations()

    # -------------------------------------------------------------- stepping
    def step_block(self, i_cmd, M: int) -> np.ndarray:
        """Hold the commanded currents ``i_cmd`` (4, A) for ``M`` samples.

        Returns the raw readings (M, 4) in m: row k is sample n0 + k taken at
        t = (n0 + k) ts, before the state is integrated over that sample period.
        """
        if isinstance(M, bool) or int(M) != M or M < 0:
            raise ValueError(f"M must be a non-negative integer, got {M!r}")
        M = int(M)
        # plain-float input handling (cheap for lockstep M = 1)
        try:
            ic = [float(x) for x in i_cmd]
        except TypeError:
            ic = [float(x) for x in np.asarray(i_cmd, dtype=float).reshape(-1)]
        if len(ic) != 4:
            raise ValueError(f"i_cmd must have 4 entries, got shape {np.shape(i_cmd)}")
        lo, hi = self.truth.i_min, self.truth.i_max
        for k, x in enumerate(ic):
            if not math.isfinite(x):
                raise ValueError(f"i_cmd must be finite, got {ic}")
            ic[k] = lo if x < lo else (hi if x > hi else x)
        if M == 0:
            return np.zeros((0, 4))
        n0 = self._n
        H = []
        ict = tuple(ic)
        faults = self.faults
        if faults._faults and faults.has_current_faults:
            t_arr = (n0 + np.arange(M)) / self.fs
            a, b = faults.current_affine(t_arr)
            ab = np.concatenate([a, b], axis=1)
            change = np.flatnonzero(np.any(ab[1:] != ab[:-1], axis=1)) + 1
            bounds = [0, *change.tolist(), M]
            ident = (1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0)
            for k0, k1 in zip(bounds[:-1], bounds[1:]):
                aff = tuple(float(x) for x in ab[k0])
                self._integrate(k1 - k0, ict, None if aff == ident else aff, H)
        else:
            self._integrate(M, ict, None, H)
        self._n = n0 + M
        Y = np.array(H) @ self._St
        tp = self.truth
        if tp.noise_std > 0.0:
            Y += tp.noise_std * self._rng.standard_normal((M, 4))
        if tp.quant > 0.0:
            Y = tp.quant * np.rint(Y * (1.0 / tp.quant))
        if faults._faults and faults.has_sensor_faults:
            Y = faults.apply_sensor((n0 + np.arange(M)) / self.fs, Y)
        return Y

    def _integrate(self, nsamp: int, ic: tuple, aff: tuple, H: list) -> None:
        """Integrate nsamp samples with held command ic and current-fault map aff
        (a1..a4, b1..b4, or None for no current fault); appends the gaps at each
        sample instant to H."""
        kernel = self._kernels[aff is not None]
        state = kernel(nsamp, self.substeps, (*self._h, *self._v, *self._i), ic, aff or (),
                       self._consts, self.truth.i_min, self.truth.i_max, self._Eh, self._Ef,
                       self._dt, H)
        self._h = list(state[0:4])
        self._v = list(state[4:8])
        self._i = list(state[8:12])


# ---------------------------------------------------------------------------
# Inner loop. It is generated once per variant (bending mode on/off, current
# faults on/off) from the templates below, fully unrolled over the 4 magnets
# and the 4 RK4 stages so that it runs on plain Python floats without function
# calls or small arrays (about 3x faster than a generic formulation).
# ---------------------------------------------------------------------------
_CONST_NAMES = ("G11, G12, G13, G14, G21, G22, G23, G24, G31, G32, G33, G34, "
                "G41, G42, G43, G44, w1, w2, w3, w4, p1, p2, p3, p4, "
                "D01, D02, D03, D04, D11, D12, D13, D14, "
                "hs, ks, cs, kf, cf, om2, c2, g, ifs")

# Upward corner force U{j} (magnet + contacts) at gap X{j}, gap rate Y{j}, i^2 {q}{j}.
_FORCE = """
            if X{j} > 0.0:
                d = D0{j} + D1{j} * X{j}
                F = {q}{j} / (d * d)
                U{j} = F / (1.0 + F * ifs)
                if X{j} > hs:
                    f = ks * (X{j} - hs) + cs * Y{j}
                    if f > 0.0:
                        U{j} += f
            else:
                F = {q}{j} / (D0{j} * D0{j})
                U{j} = F / (1.0 + F * ifs)
                f = -kf * X{j} - cf * Y{j}
                if f > 0.0:
                    U{j} -= f"""

# Gap acceleration {out}{j} from the corner forces (and the bending mode term).
_ACC = "\n            {out}{j} = g{mac} - (G{j}1 * U1 + G{j}2 * U2 + G{j}3 * U3 + G{j}4 * U4)"
_MAC = ("\n            mac = -(c2 * (w1 * Y1 + w2 * Y2 + w3 * Y3 + w4 * Y4)"
        " + om2 * (w1 * X1 + w2 * X2 + w3 * X3 + w4 * X4))")

# Coil current -> squared effective current (faults: affine map, then limits).
_CUR_FAULT = """
                x = a{j} * ({expr}) + b{j}
                if x < lo:
                    x = lo
                elif x > hi:
                    x = hi
                {q}{j} = x * x"""
_CUR_PLAIN = "\n                x = {expr}\n                {q}{j} = x * x"


def _indent(code: str, n: int = 4) -> str:
    return "\n".join((" " * n + line) if line.strip() else line for line in code.split("\n"))


def _gen_kernel(bend: bool, faults: bool) -> str:
    J = (1, 2, 3, 4)
    cur = _CUR_FAULT if faults else _CUR_PLAIN

    def stage(xs, ys, q, out):
        """Evaluate the right-hand side at gaps xs[j], rates ys[j], currents q."""
        code = "".join(f"\n            X{j} = {xs.format(j=j)}\n            Y{j} = {ys.format(j=j)}"
                       for j in J)
        code += "".join(_FORCE.format(j=j, q=q) for j in J)
        if bend:
            code += _MAC
        code += "".join(_ACC.format(j=j, out=out, mac=f" + p{j} * mac" if bend else "")
                        for j in J)
        return _indent(code)

    lines = [
        "def kernel(nsamp, sub, state, ic, aff, consts, lo, hi, Eh, Ef, dt, H):",
        f"    ({_CONST_NAMES}) = consts",
        "    h1, h2, h3, h4, v1, v2, v3, v4, i1, i2, i3, i4 = state",
        "    c1, c2_, c3, c4 = ic",
    ]
    if faults:
        lines.append("    a1, a2, a3, a4, b1, b2, b3, b4 = aff")
    lines += [
        "    hdt = 0.5 * dt",
        "    dt6 = dt / 6.0",
        "    append = H.append",
        "    for _ in range(nsamp):",
        "        append((h1, h2, h3, h4))",
        "        for _s in range(sub):",
    ]
    body = ""
    cmd = {1: "c1", 2: "c2_", 3: "c3", 4: "c4"}
    body += "".join(cur.format(j=j, expr=f"i{j}", q="qa") for j in J)
    body += "".join(cur.format(j=j, expr=f"{cmd[j]} + (i{j} - {cmd[j]}) * Eh", q="qm") for j in J)
    body += "".join(f"\n                i{j} = {cmd[j]} + (i{j} - {cmd[j]}) * Ef" for j in J)
    body += "".join(cur.format(j=j, expr=f"i{j}", q="qe") for j in J)
    body += stage("h{j}", "v{j}", "qa", "k")
    body += "".join(f"\n                u{j} = v{j} + hdt * k{j}" for j in J)
    body += stage("h{j} + hdt * v{j}", "u{j}", "qm", "l")
    body += "".join(f"\n                r{j} = v{j} + hdt * l{j}" for j in J)
    body += stage("h{j} + hdt * u{j}", "r{j}", "qm", "m")
    body += "".join(f"\n                e{j} = v{j} + dt * m{j}" for j in J)
    body += stage("h{j} + dt * r{j}", "e{j}", "qe", "n")
    body += "".join(f"\n                h{j} += dt6 * (v{j} + 2.0 * (u{j} + r{j}) + e{j})" for j in J)
    body += "".join(f"\n                v{j} += dt6 * (k{j} + 2.0 * (l{j} + m{j}) + n{j})" for j in J)
    lines.append(body)
    lines.append("    return (h1, h2, h3, h4, v1, v2, v3, v4, i1, i2, i3, i4)")
    return "\n".join(lines) + "\n"


_KERNELS: dict = {}


def _kernel(bend: bool, faults: bool):
    key = (bool(bend), bool(faults))
    if key not in _KERNELS:
        namespace: dict = {}
        exec(compile(_gen_kernel(*key), f"<maglev_plant_sim.plate kernel {key}>", "exec"), namespace)
        _KERNELS[key] = namespace["kernel"]
    return _KERNELS[key]

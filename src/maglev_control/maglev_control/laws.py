"""Control laws (7), (14), (17), (19), (21) and the controller-selection stage.

All five laws share one structure. Each decoupled channel obeys an
ultra-local model y'' = f + b u with a signed input gain b (Sec. 3.2):

=========  ======  ====================================  =========
law        input   b                                     f
=========  ======  ====================================  =========
mbc (7)    v       1                                     g + eta (observer)
mfc_v (14) v       +gamma_v                              f_v
mfc_F (17) F~      -gamma_F                              f_F
mfc_u (19) u       -gamma_u                              f_u
mfc_i (21) i       -gamma_i(y) = -gamma_i0 y_ref / y     f_i
=========  ======  ====================================  =========

and every law is its inverse with the error dynamics e'' + k_d e' + k_p e = 0,
u = (y_r'' - k_p e - k_d e' - f_hat) / b, e = y_hat - y_r (25). For the MBC
this is exactly (7) with f = g + eta, c_P = k_p, c_D = k_d.

gamma_i(y): the paper's gamma_i0 = 40 m/(A s^2) is dimensionally consistent
with gamma_i = gamma_i0 / y only when y is taken in millimetres, so here
gamma_i(y) = gamma_i0 * y_ref / y with y_ref = 1 mm (Sec. 3.2.4).
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, fields, replace
from typing import NamedTuple

import numpy as np

from maglev_common.jit import kernel
from .liftoff import KeepUp, Regain
from .trajectory import Trajectory

LAWS = ("mbc", "mfc_v", "mfc_F", "mfc_u", "mfc_i")
#: Which input choice of allocation.INPUT_KINDS each law commands.
LAW_INPUT = {"mbc": "v", "mfc_v": "v", "mfc_F": "F", "mfc_u": "u", "mfc_i": "i"}
#: The last resort after the laws: no current at all, the plate lands on its screws.
LAND = "land"
#: Law codes of the kernels: the index in LAWS, and LAND after them.
LAW_CODES = LAWS + (LAND,)
_KINDS = "vFui"  # allocation.INPUT_KINDS, in its order
_LAW_KIND = np.array([_KINDS.index(LAW_INPUT[law]) for law in LAWS], dtype=np.int64)
#: Why the requested law did not give the step's input (codes of :func:`control_step`).
NO_REASON, INVALID_ESTIMATES, STALE_ESTIMATES, NON_FINITE = 0, 1, 2, 3
#: The causes a step's LawCommand names (LawCommand.causes): KeepUp's landing, Regain's drop or give-up,
#: invalid estimates, stale estimates, a non-finite input of the law.
CAUSES = CAUSE_KEEP_UP, CAUSE_REGAIN, CAUSE_INVALID, CAUSE_STALE, CAUSE_NON_FINITE = (
    "keep up", "regain", "invalid", "stale", "non-finite")

Y_REF_I = 1e-3  #: y_ref of gamma_i(y) = gamma_i0 y_ref / y, m
Y_MIN_I = 0.8e-3  #: smallest y used in gamma_i(y) (the safety limit of Sec. 3.2.4), m
MAX_AGE = 0.1  #: default age (s) beyond which the controller takes estimates as stale


@dataclass(frozen=True)
class Gains:
    """Controller gains, defaults from Sec. 4.1/4.2 (SI units).

    Parameters
    ----------
    kp : float
        k_p = c_P of (7), (14), (17), (19), (21), 1/s^2.
    kd : float
        k_d = c_D, 1/s.
    gamma_v : float
        Input gain of (13), -.
    gamma_F : float
        Input gain of (16), 1/kg.
    gamma_u : float
        Input gain of (19), m^3/(A^2 s^2).
    gamma_i0 : float
        Input gain of (20) at y = 1 mm, m/(A s^2).

    Raises
    ------
    ValueError
        If a gain is not a positive finite number.
    """

    kp: float = 5000.0  #: k_p = c_P, 1/s^2
    kd: float = 195.0  #: k_d = c_D, 1/s
    gamma_v: float = 1.0  #: input gain of (13), 1
    gamma_F: float = 1.0  #: input gain of (16), 1/kg
    gamma_u: float = 1.6e-5  #: input gain of (19), m^3/(A^2 s^2)
    gamma_i0: float = 40.0  #: input gain of (20) at y = 1 mm, m/(A s^2)

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"gain {f.name} must be a positive finite number, got {value!r}")

    def input_gain(self, kind: str) -> float:
        """Signed constant part of the input gain b for one input choice (the module's table).

        Parameters
        ----------
        kind : str
            Input choice, one of allocation.INPUT_KINDS ("v", "F", "u", "i").

        Returns
        -------
        float
            +gamma_v, -gamma_F, -gamma_u or -gamma_i0.
        """
        return {"v": self.gamma_v, "F": -self.gamma_F, "u": -self.gamma_u, "i": -self.gamma_i0}[kind]


@kernel
def current_scale(y):
    """gamma_i(y) / gamma_i0 = y_ref / y of (20), with y limited to >= Y_MIN_I (Sec. 3.2.4).

    Parameters
    ----------
    y : float or ndarray
        Conditioned measurement, m.

    Returns
    -------
    float or ndarray
        Y_REF_I / max(y, Y_MIN_I), -.
    """
    return Y_REF_I / np.maximum(y, Y_MIN_I)


def input_scale(kind: str, y) -> np.ndarray:
    """Position-dependent factor of the input gain b: y_ref / y for the current input (20), else 1.

    Parameters
    ----------
    kind : str
        Input choice, one of allocation.INPUT_KINDS.
    y : array_like
        Conditioned measurements, m.

    Returns
    -------
    ndarray
        The factor, shaped like `y` (:func:`current_scale` for "i").
    """
    if kind == "i":
        return current_scale(np.asarray(y, dtype=float))
    return np.ones(np.shape(y))


@kernel
def ultra_local_law(ydd_r, e, ed, f_hat, b, kp, kd):
    """The input of a law, u = (y_r'' - k_p e - k_d e' - f_hat) / b: eqs. (7), (14), (17), (19), (21), (25).

    Parameters
    ----------
    ydd_r : float
        Reference acceleration y_r'', m/s^2.
    e, ed : float
        Error e = y_hat - y_r (m) and its rate e' (m/s).
    f_hat : float
        Estimate of f, m/s^2 (g + eta_hat for the MBC).
    b : float
        Signed input gain, m/s^2 per unit of the input.
    kp, kd : float
        Gains k_p (1/s^2) and k_d (1/s).

    Returns
    -------
    float
        The input, in the units of the law's input choice.
    """
    return (ydd_r - kp * e - kd * ed - f_hat) / b


@kernel
def disturbance_estimate(ydd_shifted, g_s, b):
    """Eq. (24b) discretised (Sec. 3.3.1): f_hat = (g'' * y) - b (g * s), eps = t_s.

    Parameters
    ----------
    ydd_shifted : float or ndarray
        sum_j w_2[j] y[k-1-j], m/s^2 (:func:`.estimation.direct_sums`).
    g_s : float or ndarray
        sum_j w_0[j] s[k-1-j] of the law's input signal, units of the input.
    b : float
        Signed constant input gain (:meth:`Gains.input_gain`).

    Returns
    -------
    float or ndarray
        f_hat, m/s^2.
    """
    return ydd_shifted - b * g_s


@kernel
def law_input(law, est, y, ref, gains, g, values, y_hat, f_hat):
    """Input of law ``law`` (code, index in LAWS) on the estimates: the module's table, eq. (25).

    Parameters
    ----------
    law : int
        Index in LAWS.
    est : ndarray, shape (30,)
        Estimates in the order of estimation.EST_FIELDS (mfc_y, mfc_yd, mfc_ydd, g_s (4 x 3),
        mbc_y, mbc_yd, mbc_eta).
    y : ndarray, shape (3,)
        Latest conditioned measurement, m (for gamma_i(y)).
    ref : ndarray, shape (3, 3)
        y_r, y_r', y_r'' (m, m/s, m/s^2).
    gains : ndarray, shape (6,)
        kp, kd, gamma_v, gamma_F, gamma_u, gamma_i0 (the fields of :class:`Gains`).
    g : float
        Gravity, m/s^2.
    values, y_hat, f_hat : ndarray, shape (3,)
        Filled with the input (units of the law's input choice), its filtered measurement (m) and
        its estimate of f (m/s^2).

    Returns
    -------
    int
        The input choice (index in allocation.INPUT_KINDS).
    """
    kind = _LAW_KIND[law]
    kp, kd = gains[0], gains[1]
    for c in range(3):
        if law == 0:  # mbc (7): f = g + eta_hat, b = 1
            y_hat[c] = est[21 + c]
            yd_hat = est[24 + c]
            f_hat[c] = g + est[27 + c]
            b = 1.0
        else:
            gain = gains[2] if kind == 0 else -gains[2 + kind]  # signed constant part of b
            y_hat[c] = est[c]
            yd_hat = est[3 + c]
            f_hat[c] = disturbance_estimate(est[6 + c], est[9 + 3 * kind + c], gain)
            b = gain * current_scale(y[c]) if kind == 3 else gain
        values[c] = ultra_local_law(ref[2, c], y_hat[c] - ref[0, c], yd_hat - ref[1, c], f_hat[c], b, kp, kd)
    return kind


@kernel
def control_step(law, fallback, valid, stale, est, y, ref, gains, g, values, y_hat, f_hat):
    """The controller stage's choice for one step: the active law, else the fallback law, else landing.

    The requested law gives the input when the estimates are valid and fresh and its input is
    finite; otherwise, if its input was not finite, the fallback law does, if it differs and its
    input is finite; otherwise (invalid or stale estimates included) no current at all (LAND: the
    plate lands on its screws).

    Parameters
    ----------
    law, fallback : int
        Codes (indices in LAWS) of the requested and of the fallback law.
    valid : bool
        Whether the estimates are valid.
    stale : bool
        Whether the estimates are too old.
    est, y, ref, gains, g
        As :func:`law_input`.
    values, y_hat, f_hat : ndarray, shape (3,)
        Filled as by :func:`law_input`; for LAND, zero currents, y_hat the differentiator's (NaN if
        not finite) and f_hat NaN.

    Returns
    -------
    tuple of int
        (law that gave the input, index in LAW_CODES, LAND included; input choice, index in
        allocation.INPUT_KINDS, 3 (i) for LAND; reason code: NO_REASON, INVALID_ESTIMATES,
        STALE_ESTIMATES or NON_FINITE).
    """
    reason = NO_REASON
    if not valid:
        reason = INVALID_ESTIMATES
    elif stale:
        reason = STALE_ESTIMATES
    else:
        kind = law_input(law, est, y, ref, gains, g, values, y_hat, f_hat)
        if np.all(np.isfinite(values)):
            return law, kind, NO_REASON
        reason = NON_FINITE
    if reason == NON_FINITE and fallback != law:
        kind = law_input(fallback, est, y, ref, gains, g, values, y_hat, f_hat)
        if np.all(np.isfinite(values)):
            return fallback, kind, reason
    finite = np.all(np.isfinite(est[0:3]))
    for c in range(3):
        values[c] = 0.0
        y_hat[c] = est[c] if finite else np.nan
        f_hat[c] = np.nan
    return len(LAWS), 3, reason


@dataclass
class LawCommand:
    """The controller stage's output for one control step.

    Parameters
    ----------
    law : str
        The law that produced `values` (the fallback when it took over, "land" for the landing).
    kind : str
        Input choice, one of allocation.INPUT_KINDS.
    values : ndarray, shape (3,)
        Input for channels 1..3, in the units of `kind`.
    y_r : ndarray, shape (3,)
        Reference used, m.
    e_hat : ndarray, shape (3,)
        Filtered error y_hat - y_r, m.
    y_hat : ndarray, shape (3,)
        The law's filtered measurement, m.
    f_hat : ndarray, shape (3,)
        The law's estimate of f (g + eta_hat for the MBC), m/s^2.
    fallback : bool
        True when the requested law was replaced this step (by the fallback law or the landing).
    reason : str
        Why it was replaced ("" otherwise): each cause's text, joined by "; ".
    causes : tuple of str
        The causes named in `reason`, in its order (of CAUSES).
    """

    law: str  #: the law that produced `values` (the fallback when it took over)
    kind: str  #: input choice, one of allocation.INPUT_KINDS
    values: np.ndarray  #: input for channels 1..3 (units of `kind`)
    y_r: np.ndarray  #: reference used, m
    e_hat: np.ndarray  #: filtered error y_hat - y_r, m
    y_hat: np.ndarray  #: the law's filtered measurement, m
    f_hat: np.ndarray  #: the law's estimate of f (g + eta_hat for the MBC), m/s^2
    fallback: bool = False  #: True when the requested law was replaced this step
    reason: str = ""  #: why the fallback took over
    causes: tuple = ()  #: the causes named in `reason` (of CAUSES), in its order


class ControllerState(NamedTuple):
    """The controller stage's state (:meth:`ControllerStage.checkpoint`); the laws themselves keep none."""

    law: str  #: the active law
    fallback: str  #: the fallback law
    gains: Gains  #: the gains
    reference: Trajectory  #: the reference y_r(t)
    keep_up: KeepUp  #: the watch on late estimates (a copy)
    regain: Regain  #: the taking back after a stretch without control (a copy)
    stale_steps: int  #: steps taken on stale estimates


class ControllerStage:
    """Controller selection: runs the active law on the estimates of every law.

    Switching (set_law) takes effect at the next step, so a switch is atomic
    between two control steps; since every law's estimates run all the time on
    the applied inputs, the new law starts from consistent estimates (no bump
    beyond what its own error demands).

    Parameters
    ----------
    gains : Gains, optional
        The gains; default ``Gains()``.
    law : str, optional
        The active law, one of LAWS; default "mbc".
    reference : Trajectory, optional
        The reference y_r(t); default a hold at 2 mm on all three channels.
    reference_delay : bool, optional
        Delay the reference by the differentiator's delay (Fig. 11); default False.
    g : float, optional
        Gravity, m/s^2 (the MBC's f = g + eta).
    fallback : str, optional
        The law that takes over when the active law's input is not finite; default "mbc".
    max_age : float, optional
        Estimates older than this (s) at ``step(est, now)`` are stale; 0: no check.
    keep_up : liftoff.KeepUp, optional
        The watch on late estimates and the gentle landing when the graph cannot keep up;
        default off (``KeepUp(late_age=0)``).
    regain : liftoff.Regain, optional
        Taking the plate back after a stretch without control that left it far from its reference
        (no current until it rests on its screws, then a lift-off); default off (``Regain(error=0)``).

    Raises
    ------
    ValueError
        For an unknown law or fallback.
    """

    def __init__(self, gains: Gains | None = None, law: str = "mbc", reference: Trajectory | None = None,
                 reference_delay: bool = False, g: float = 9.81, fallback: str = "mbc", max_age: float = MAX_AGE,
                 keep_up: KeepUp | None = None, regain: Regain | None = None):
        self.gains = gains or Gains()
        self.max_age = float(max_age)  #: estimates older than this (s) at step(est, now) are stale; 0: no check
        self.stale_steps = 0  #: steps taken on stale estimates (each commands the landing)
        #: the watch on late estimates and the gentle landing (liftoff.KeepUp); off unless given
        self.keep_up = keep_up or KeepUp(late_age=0.0)
        #: taking the plate back after a stretch without control (liftoff.Regain); off unless given
        self.regain = regain or Regain(error=0.0)
        self._law = self._check_law(law)
        self._fallback = self._check_law(fallback)
        self.reference = reference or Trajectory.hold([2e-3, 2e-3, 2e-3])
        self.reference_delay = bool(reference_delay)
        self.g = float(g)

    @staticmethod
    def _check_law(law: str) -> str:
        if law not in LAWS:
            raise ValueError(f"unknown law {law!r}; expected one of {', '.join(LAWS)}")
        return law

    @property
    def law(self) -> str:
        """The active law, one of LAWS."""
        return self._law

    def set_law(self, law: str) -> None:
        """Select the active law; an unknown name raises and leaves the active law.

        Parameters
        ----------
        law : str
            One of LAWS.
        """
        self._law = self._check_law(law)

    @property
    def fallback(self) -> str:
        """The law that takes over in the same step when the active law's input is not finite."""
        return self._fallback

    def set_fallback(self, law: str) -> None:
        """Select the fallback law; an unknown name raises and leaves the fallback.

        Parameters
        ----------
        law : str
            One of LAWS.
        """
        self._fallback = self._check_law(law)

    def set_gains(self, **changes) -> None:
        """Change gains atomically: all or none (ValueError names the bad one).

        Parameters
        ----------
        **changes : float
            New values by field name of :class:`Gains` (kp in 1/s^2, kd in 1/s, gamma_v, gamma_F,
            gamma_u, gamma_i0 in their units).
        """
        unknown = set(changes) - {f.name for f in fields(Gains)}
        if unknown:
            raise ValueError(f"unknown gain(s): {', '.join(sorted(unknown))}")
        self.gains = replace(self.gains, **{k: float(v) for k, v in changes.items()})

    def set_reference(self, reference: Trajectory) -> None:
        """Replace the reference (from the next step on).

        Parameters
        ----------
        reference : Trajectory
            The new y_r(t) of the three channels.
        """
        self.reference = reference

    def reference_at(self, t: float, delay: float = 0.0):
        """The reference at a time; with reference_delay, delayed by the estimates' delay (Fig. 11).

        Parameters
        ----------
        t : float
            Time, s.
        delay : float, optional
            The differentiator's delay, s (used only with reference_delay).

        Returns
        -------
        tuple of ndarray, shape (3,)
            (y_r, y_r', y_r''), m, m/s, m/s^2.
        """
        return self.reference(t - delay if self.reference_delay else t)

    def warm(self) -> None:
        """Load (or compile) the kernels of :meth:`step` (see SensorConditioning.warm); the stage is unchanged."""
        keep_up, regain, self.keep_up, self.regain = self.keep_up, self.regain, KeepUp(late_age=0.0), Regain(error=0.0)
        try:
            self.step_vector(0.0, np.full(3, 5.5e-3), np.zeros(30), 0.0, True, "", now=0.0)
        finally:
            self.keep_up, self.regain = keep_up, regain

    def checkpoint(self) -> ControllerState:
        """The stage's state as one record (copies): :meth:`restore` returns to it.

        Returns
        -------
        ControllerState
        """
        return ControllerState(self._law, self._fallback, self.gains, self.reference, copy.deepcopy(self.keep_up),
                               copy.deepcopy(self.regain), self.stale_steps)

    def restore(self, record: ControllerState) -> None:
        """Return to a :meth:`checkpoint`.

        Parameters
        ----------
        record : ControllerState
        """
        self._law, self._fallback = self._check_law(record.law), self._check_law(record.fallback)
        self.gains, self.reference, self.stale_steps = record.gains, record.reference, int(record.stale_steps)
        self.keep_up, self.regain = copy.deepcopy(record.keep_up), copy.deepcopy(record.regain)

    def loop_args(self, delay: float) -> tuple:
        """What a compiled loop passes for this stage (``offline.simulation.closed_loop_steps``).

        Parameters
        ----------
        delay : float
            The differentiator's delay, s (used only with reference_delay, as :meth:`reference_at`).

        Returns
        -------
        tuple
            ``(law code, fallback code, gain vector, g, the reference's kernel_args(), reference delay)``,
            the delay in s (0 without reference_delay).
        """
        return (LAWS.index(self._law), LAWS.index(self._fallback), self.gain_vector, self.g,
                self.reference.kernel_args(), delay if self.reference_delay else 0.0)

    @property
    def gain_vector(self) -> np.ndarray:
        """kp, kd, gamma_v, gamma_F, gamma_u, gamma_i0 as the kernels take them."""
        gains = self.gains
        return np.array([gains.kp, gains.kd, gains.gamma_v, gains.gamma_F, gains.gamma_u, gains.gamma_i0])

    def evaluate(self, law: str, est, ref):
        """The input of one law on given estimates and reference (kernel :func:`law_input`).

        Parameters
        ----------
        law : str
            One of LAWS.
        est : estimation.Estimates
            The estimates.
        ref : array_like, shape (3, 3)
            (y_r, y_r', y_r''), m, m/s, m/s^2.

        Returns
        -------
        kind : str
            The law's input choice.
        values, y_hat, f_hat : ndarray, shape (3,)
            The input (units of `kind`), the filtered measurement (m), the estimate of f (m/s^2).
        """
        values, y_hat, f_hat = np.empty(3), np.empty(3), np.empty(3)
        kind = law_input(LAWS.index(law), est.vector(), np.ascontiguousarray(est.y, dtype=float), np.array(ref),
                         self.gain_vector, self.g, values, y_hat, f_hat)
        return _KINDS[kind], values, y_hat, f_hat

    def step(self, est, now: float | None = None) -> LawCommand:
        """One control step at the estimates' time est.t (kernel :func:`control_step`).

        Parameters
        ----------
        est : estimation.Estimates
            The estimates of every law.
        now : float, optional
            The time the step is taken (s, same clock as est.t); estimates older than max_age
            are stale and, like invalid ones, give the landing command (no current). With `now`,
            the age of every step also feeds :attr:`keep_up` (liftoff.KeepUp): when the graph
            cannot keep up, the reference becomes a descent to the screws and, after it, the
            command the landing. None: no check.

        Returns
        -------
        LawCommand
        """
        return self.step_vector(est.t, est.y, est.vector(), est.delay, est.valid, est.reason, now)

    def step_vector(self, t: float, y, est, delay: float, valid: bool, why_invalid: str = "",
                    now: float | None = None) -> LawCommand:
        """:meth:`step` on the estimates as one vector.

        Parameters
        ----------
        t : float
            Time of the estimates, s.
        y : array_like, shape (3,)
            Latest conditioned measurement, m.
        est : array_like, shape (30,)
            The estimates in the order of estimation.EST_FIELDS.
        delay : float
            The differentiator's delay, s.
        valid : bool
            Whether the estimates are valid.
        why_invalid : str, optional
            Why not (goes into the command's reason).
        now : float, optional
            The time the step is taken, s (see :meth:`step`).

        Returns
        -------
        LawCommand
        """
        if now is not None:
            descent = self.keep_up.observe(t, now - t, y)
            if descent is not None:
                self.reference = descent
        landed = self.keep_up.landed(t)
        ref = np.array(self.reference_at(t, delay))
        stale = now is not None and self.max_age > 0 and now - t > self.max_age
        self.stale_steps += stale
        # Regain stands down while KeepUp lands the plate: its lift-off would replace the descent
        hold, lift = ((False, None) if self.keep_up.state != KeepUp.FLYING else
                      self.regain.step(t, y, ref[0], bool(valid) and not stale))
        if lift is not None:
            self.reference = lift
            ref = np.array(self.reference_at(t, delay))
        values, y_hat, f_hat = np.empty(3), np.empty(3), np.empty(3)
        law, kind, why = control_step(LAWS.index(self._law), LAWS.index(self._fallback),
                                      bool(valid) and not landed and not hold, stale,
                                      np.ascontiguousarray(est, dtype=float), np.ascontiguousarray(y, dtype=float),
                                      ref, self.gain_vector, self.g, values, y_hat, f_hat)
        # every cause of this step's landing or fallback, the state's (KeepUp, Regain) before the input's: a new
        # fault is named even while the plate is already held on its screws for another reason
        causes = {}
        if landed:
            causes[CAUSE_KEEP_UP] = self.keep_up.reason
        elif hold:
            causes[CAUSE_REGAIN] = self.regain.reason
        if not valid:
            causes[CAUSE_INVALID] = f"estimates invalid: {why_invalid}"
        if stale:
            causes[CAUSE_STALE] = f"estimates stale: {(now - t) * 1e3:.1f} ms old (max_age {self.max_age * 1e3:g} ms)"
        if why == NON_FINITE:
            causes[CAUSE_NON_FINITE] = f"law {self._law} gave a non-finite input"
        reason = "; ".join(causes.values())
        return LawCommand(LAW_CODES[law], _KINDS[kind], values, ref[0], y_hat - ref[0], y_hat, f_hat,
                          law != LAWS.index(self._law), reason, tuple(causes))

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

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from .trajectory import Trajectory

LAWS = ("mbc", "mfc_v", "mfc_F", "mfc_u", "mfc_i")
#: Which input choice of allocation.INPUT_KINDS each law commands.
LAW_INPUT = {"mbc": "v", "mfc_v": "v", "mfc_F": "F", "mfc_u": "u", "mfc_i": "i"}

Y_REF_I = 1e-3  #: y_ref of gamma_i(y) = gamma_i0 y_ref / y, m
Y_MIN_I = 0.8e-3  #: smallest y used in gamma_i(y) (the safety limit of Sec. 3.2.4), m
MAX_AGE = 0.1  #: default age (s) beyond which the controller takes estimates as stale


@dataclass(frozen=True)
class Gains:
    """Controller gains, defaults from Sec. 4.1/4.2 (SI units)."""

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
        """Signed constant part of b for input choice `kind` (the table above)."""
        return {"v": self.gamma_v, "F": -self.gamma_F, "u": -self.gamma_u, "i": -self.gamma_i0}[kind]


def input_scale(kind: str, y) -> np.ndarray:
    """Position-dependent factor of b: y_ref / y for the current input (20), else 1."""
    if kind == "i":
        return Y_REF_I / np.maximum(np.asarray(y, dtype=float), Y_MIN_I)
    return np.ones(np.shape(y))


def ultra_local_law(ydd_r, e, ed, f_hat, b, kp, kd):
    """u = (y_r'' - k_p e - k_d e' - f_hat) / b: eqs. (7), (14), (17), (19), (21), (25)."""
    return (ydd_r - kp * e - kd * ed - f_hat) / b


@dataclass
class LawCommand:
    """The controller stage's output for one control step."""

    law: str  #: the law that produced `values` (the fallback when it took over)
    kind: str  #: input choice, one of allocation.INPUT_KINDS
    values: np.ndarray  #: input for channels 1..3 (units of `kind`)
    y_r: np.ndarray  #: reference used, m
    e_hat: np.ndarray  #: filtered error y_hat - y_r, m
    y_hat: np.ndarray  #: the law's filtered measurement, m
    f_hat: np.ndarray  #: the law's estimate of f (g + eta_hat for the MBC), m/s^2
    fallback: bool = False  #: True when the requested law was replaced this step
    reason: str = ""  #: why the fallback took over


class ControllerStage:
    """Controller selection: runs the active law on the estimates of every law.

    Switching (set_law) takes effect at the next step, so a switch is atomic
    between two control steps; since every law's estimates run all the time on
    the applied inputs, the new law starts from consistent estimates (no bump
    beyond what its own error demands).
    """

    def __init__(self, gains: Gains | None = None, law: str = "mbc", reference: Trajectory | None = None,
                 reference_delay: bool = False, g: float = 9.81, fallback: str = "mbc", max_age: float = MAX_AGE):
        self.gains = gains or Gains()
        self.max_age = float(max_age)  #: estimates older than this (s) at step(est, now) are stale; 0: no check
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
        return self._law

    def set_law(self, law: str) -> None:
        """Select the active law; an unknown name raises and leaves the active law."""
        self._law = self._check_law(law)

    @property
    def fallback(self) -> str:
        """The law that takes over in the same step when the active law's input is not finite."""
        return self._fallback

    def set_fallback(self, law: str) -> None:
        """Select the fallback law; an unknown name raises and leaves the fallback."""
        self._fallback = self._check_law(law)

    def set_gains(self, **changes) -> None:
        """Change gains atomically: all or none (ValueError names the bad one)."""
        unknown = set(changes) - {f.name for f in fields(Gains)}
        if unknown:
            raise ValueError(f"unknown gain(s): {', '.join(sorted(unknown))}")
        self.gains = replace(self.gains, **{k: float(v) for k, v in changes.items()})

    def set_reference(self, reference: Trajectory) -> None:
        self.reference = reference

    def reference_at(self, t: float, delay: float = 0.0):
        """(y_r, y_r', y_r'') at t; with reference_delay, delayed by the estimates' delay (Fig. 11)."""
        return self.reference(t - delay if self.reference_delay else t)

    def evaluate(self, law: str, est, ref):
        """Input of `law` on estimates `est` (estimation.Estimates) and reference ref = (y_r, y_r', y_r'')."""
        y_r, yd_r, ydd_r = ref
        kind = LAW_INPUT[law]
        if law == "mbc":
            y_hat, yd_hat, f_hat = est.mbc_y, est.mbc_yd, self.g + est.mbc_eta
            b = 1.0
        else:
            gain = self.gains.input_gain(kind)
            y_hat, yd_hat, f_hat = est.mfc_y, est.mfc_yd, est.f_hat(kind, gain)
            b = gain * input_scale(kind, est.y)
        e, ed = y_hat - y_r, yd_hat - yd_r
        return kind, ultra_local_law(ydd_r, e, ed, f_hat, b, self.gains.kp, self.gains.kd), y_hat, f_hat

    def step(self, est, now: float | None = None) -> LawCommand:
        """One control step at the estimates' time est.t.

        now: the time the step is taken (s, same clock as est.t); estimates older than
        max_age are stale and, like invalid ones, give the landing command (no current).
        """
        ref = self.reference_at(est.t, est.delay)
        law, reason = self._law, ""
        stale = now is not None and self.max_age > 0 and now - est.t > self.max_age
        if not est.valid:
            reason = f"estimates invalid: {est.reason}"
        elif stale:
            reason = f"estimates stale: {(now - est.t) * 1e3:.1f} ms old (max_age {self.max_age * 1e3:g} ms)"
        else:
            kind, values, y_hat, f_hat = self.evaluate(law, est, ref)
            if np.all(np.isfinite(values)):
                return LawCommand(law, kind, values, ref[0], y_hat - ref[0], y_hat, f_hat)
            reason = f"law {law} gave a non-finite input"
        if est.valid and not stale and self._fallback != law:
            kind, values, y_hat, f_hat = self.evaluate(self._fallback, est, ref)
            if np.all(np.isfinite(values)):
                return LawCommand(self._fallback, kind, values, ref[0], y_hat - ref[0], y_hat, f_hat, True, reason)
        # Last resort: no current at all; the plate lands on its screws.
        y_hat = est.mfc_y if np.all(np.isfinite(est.mfc_y)) else np.full(3, np.nan)
        return LawCommand("land", "i", np.zeros(3), ref[0], y_hat - ref[0], y_hat, np.full(3, np.nan), True, reason)

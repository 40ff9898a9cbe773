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

This table is :data:`LAW_SPECS`, one :class:`LawSpec` per law (name, equation,
input choice, input gain with its unit and range, sign of b, the estimates it
reads, label and line style). Everything else follows from it: ``LAWS`` and the
law codes, each law's input choice, the fields of :class:`Gains` and the gains
vector of the kernels, the kernels' table (:func:`law_table`), the controller
node's ``law`` and gain parameters, and the figures' labels and styles. The
arithmetic is the kernel :func:`input_of`, by input choice and estimates.

gamma_i(y): the paper's gamma_i0 = 40 m/(A s^2) is dimensionally consistent
with gamma_i = gamma_i0 / y only when y is taken in millimetres, so here
gamma_i(y) = gamma_i0 * y_ref / y with y_ref = 1 mm (Sec. 3.2.4).
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, fields, make_dataclass, replace
from typing import NamedTuple

import numpy as np

from maglev_common.jit import kernel

from .layout import EST_SIZE, G_S, INPUT_KINDS, KIND_I, MBC_ETA, MBC_Y, MBC_YD, MFC_Y, MFC_YD, MFC_YDD
from .liftoff import KeepUp, Regain
from .trajectory import Trajectory


class GainSpec(NamedTuple):
    """One gain of the laws: a field of :class:`Gains` and a parameter of the controller node.

    Parameters
    ----------
    name : str
        Field and parameter name, e.g. "gamma_v".
    default : float
        Default value (Sec. 4.1/4.2), in `unit`.
    unit : str
        SI unit as text ("dimensionless" for none).
    meaning : str
        What it is, with its equation, e.g. "Input gain of (13)".
    low, high : float
        The range the controller node accepts, in `unit` (from 0 for a gain with `shared`).
    shared : str, optional
        For a law's own k_p or k_d: the shared gain it stands for when it is 0 ("kp" or "kd"); "" (default)
        for a gain that is always its own value.
    """

    name: str  #: field and parameter name
    default: float  #: default value, in `unit`
    unit: str  #: SI unit as text
    meaning: str  #: what it is, with its equation
    low: float  #: smallest accepted value
    high: float  #: largest accepted value
    shared: str = ""  #: a law's own k_p/k_d: the shared gain that 0 stands for


class LawSpec(NamedTuple):
    """One control law: everything the stage, the node, the kernels and the figures know of it.

    Its input is u = (y_r'' - k_p e - k_d e' - f_hat) / b (25) on the estimates named by `estimate`, in the
    input choice `kind`, with b = sign * gain (times gamma_i(y) / gamma_i0 for the current, (20)).

    Parameters
    ----------
    name : str
        The law's name (the controller's ``law`` parameter); its index in :data:`LAW_SPECS` is its code
        (kernels, the command topic's ``law``).
    equation : str
        The paper's equation of the law, e.g. "(14)".
    kind : str
        Input choice it commands, one of layout.INPUT_KINDS.
    gain : GainSpec or None
        Its input gain; None for b = 1 (the MBC (7)).
    sign : float
        Sign of b = sign * gain, +1.0 or -1.0 (Sec. 3.2).
    estimate : str
        The estimates it reads: "mfc" (differentiators, f_hat by (24b)) or "mbc" (observer (10), f = g + eta).
    label : str
        Its name in the figures' legends and captions.
    style : dict
        matplotlib line style of its curves (color, ls).
    """

    name: str  #: the ``law`` parameter's value; its index in LAW_SPECS is its code
    equation: str  #: the paper's equation
    kind: str  #: input choice, one of layout.INPUT_KINDS
    gain: GainSpec | None  #: its input gain (None: b = 1)
    sign: float  #: sign of b
    estimate: str  #: "mfc" or "mbc"
    label: str  #: label in the figures
    style: dict  #: matplotlib line style in the figures


#: The gains every law shares: the error dynamics e'' + k_d e' + k_p e = 0 (25).
COMMON_GAINS = (GainSpec("kp", 5000.0, "1/s^2", "k_p = c_P of (7), (14), (17), (19), (21)", 1.0, 1.0e6),
                GainSpec("kd", 195.0, "1/s", "k_d = c_D", 0.1, 1.0e4))


def own_gains(spec: LawSpec) -> tuple:
    """A law's own k_p and k_d (25): ``kp_<law>``, ``kd_<law>``, each 0 (the default) for the shared one.

    The paper gives every law the same k_p = c_P and k_d = c_D (Sec. 4.1, 4.2); a law's own gains let its
    error dynamics differ from the others' (a value the paper does not have).

    Parameters
    ----------
    spec : LawSpec

    Returns
    -------
    tuple of GainSpec
        ``kp_<name>`` (1/s^2) and ``kd_<name>`` (1/s), default 0, from 0 to the shared gain's upper bound.
    """
    return tuple(GainSpec(f"{g.name}_{spec.name}", 0.0, g.unit, f"{g.name.replace('k', 'k_', 1)} of law "
                          f"{spec.name} {spec.equation} alone (not in the paper); 0: the shared {g.name}", 0.0,
                          g.high, shared=g.name) for g in COMMON_GAINS)
#: The laws, in the order of their codes. Adding a law: its specification here; its branch in the kernel
#: :func:`input_of` only if no input kind and estimates already give its arithmetic; its estimate in estimation
#: (a field of layout.EST_FIELDS) only if it needs a new one (docs/developer.md, "How to add a law").
LAW_SPECS = (
    LawSpec("mbc", "(7)", "v", None, 1.0, "mbc", "MBC (7)", {"color": "tab:blue", "ls": "--"}),
    LawSpec("mfc_v", "(14)", "v", GainSpec("gamma_v", 1.0, "dimensionless", "Input gain of (13)", 0.01, 100.0),
            1.0, "mfc", "MFC v (14)", {"color": "tab:green"}),
    LawSpec("mfc_F", "(17)", "F", GainSpec("gamma_F", 1.0, "1/kg", "Input gain of (16)", 0.01, 100.0),
            -1.0, "mfc", "MFC F (17)", {"color": "tab:orange"}),
    LawSpec("mfc_u", "(19)", "u", GainSpec("gamma_u", 1.6e-5, "m^3/(A^2 s^2)", "Input gain of (19)", 1.0e-8, 1.0e-2),
            -1.0, "mfc", "MFC u (19)", {"color": "tab:purple"}),
    LawSpec("mfc_i", "(21)", "i", GainSpec("gamma_i0", 40.0, "m/(A s^2)", "Input gain of (20) at y = 1 mm", 0.1,
                                           1.0e4), -1.0, "mfc", "MFC i (21)", {"color": "tab:red"}),
)
ESTIMATES = ("mfc", "mbc")  #: the estimates a law may read (LawSpec.estimate)


class LawTable(NamedTuple):
    """What the kernels and the stage derive from a table of :class:`LawSpec` (:func:`law_table`).

    Parameters
    ----------
    names : tuple of str
        The laws' names, in the order of their codes.
    gains : tuple of GainSpec
        :data:`COMMON_GAINS`, then each law's input gain once, in the table's order, then each law's own k_p
        and k_d (:func:`own_gains`): the fields of the gains vector the kernels take.
    kind : ndarray of int64
        Per law, its input choice (index in layout.INPUT_KINDS).
    observer : ndarray of bool
        Per law, whether it reads the observer's estimates ("mbc") instead of the differentiators'.
    gain : ndarray of int64
        Per law, the index of its input gain in `gains`; -1 for b = 1.
    sign : ndarray of float
        Per law, the sign of b.
    own : ndarray of int64, shape (laws, 2)
        Per law, the indices in `gains` of its own k_p and k_d (0 there: the shared ones, indices 0 and 1).
    """

    names: tuple  #: the laws' names, in the order of their codes
    gains: tuple  #: the gains vector's fields (GainSpec)
    kind: np.ndarray  #: per law: index in layout.INPUT_KINDS
    observer: np.ndarray  #: per law: reads the observer's estimates
    gain: np.ndarray  #: per law: index of its input gain in `gains`, -1 for b = 1
    sign: np.ndarray  #: per law: sign of b
    own: np.ndarray  #: per law: indices of its own k_p, k_d in `gains`


def law_table(specs=LAW_SPECS) -> LawTable:
    """The kernels' and the stage's view of a table of laws, checked.

    Parameters
    ----------
    specs : sequence of LawSpec, optional
        The laws, in the order of their codes; default :data:`LAW_SPECS`.

    Returns
    -------
    LawTable

    Raises
    ------
    ValueError
        For a repeated name, an unknown input kind or estimate, a sign other than +-1, an "mfc" law
        without an input gain, or two laws that give one gain name different specifications.
    """
    names = tuple(s.name for s in specs)
    gains = {g.name: g for g in COMMON_GAINS}
    for s in specs:
        if names.count(s.name) > 1 or s.name == LAND:
            raise ValueError(f"law {s.name!r}: its name is taken")
        if s.kind not in INPUT_KINDS or s.estimate not in ESTIMATES or s.sign not in (1.0, -1.0):
            raise ValueError(f"law {s.name!r}: kind {s.kind!r} (one of {INPUT_KINDS}), estimate {s.estimate!r} "
                             f"(one of {ESTIMATES}), sign {s.sign!r} (+1.0 or -1.0)")
        if s.gain is None and s.estimate == "mfc":
            raise ValueError(f"law {s.name!r}: an ultra-local law (24b) needs its input gain")
        if s.gain is not None and gains.setdefault(s.gain.name, s.gain) != s.gain:
            raise ValueError(f"law {s.name!r}: gain {s.gain.name!r} differs from the one of the same name")
    for s in specs:
        for g in own_gains(s):
            if gains.setdefault(g.name, g) != g:
                raise ValueError(f"law {s.name!r}: its own gain {g.name!r} is another gain's name")
    order = list(gains)
    return LawTable(names, tuple(gains.values()),
                    np.array([INPUT_KINDS.index(s.kind) for s in specs], dtype=np.int64),
                    np.array([s.estimate == "mbc" for s in specs], dtype=np.bool_),
                    np.array([-1 if s.gain is None else order.index(s.gain.name) for s in specs], dtype=np.int64),
                    np.array([s.sign for s in specs], dtype=np.float64),
                    np.array([[order.index(g.name) for g in own_gains(s)] for s in specs], dtype=np.int64))


#: The last resort after the laws: no current at all, the plate lands on its screws.
LAND = "land"
TABLE = law_table()  #: the laws of :data:`LAW_SPECS` as the kernels and the stage take them
LAWS = TABLE.names  #: the laws' names; the index is the law's code
#: Which input choice of layout.INPUT_KINDS each law commands.
LAW_INPUT = {s.name: s.kind for s in LAW_SPECS}
#: Law codes of the kernels: the index in LAWS, and LAND after them.
LAW_CODES = LAWS + (LAND,)
LAND_CODE = len(LAWS)  #: the kernels' code of LAND
GAIN_FIELDS = tuple(g.name for g in TABLE.gains)  #: the gains vector's fields, in its order


def error_gain_names(law: str) -> tuple:
    """The fields of :class:`Gains` that give law `law` its k_p and k_d: ((own, shared) for k_p, for k_d).

    Parameters
    ----------
    law : str
        One of LAWS.

    Returns
    -------
    tuple of tuple of str
        ``(("kp_<law>", "kp"), ("kd_<law>", "kd"))``: the law's own gain, and the shared one that its 0 stands for.

    Raises
    ------
    ValueError
        For an unknown law.
    """
    if law not in LAWS:
        raise ValueError(f"unknown law {law!r}; expected one of {', '.join(LAWS)}")
    return tuple((GAIN_FIELDS[i], TABLE.gains[i].shared) for i in TABLE.own[LAWS.index(law)])


def error_gains(values, law: str) -> tuple:
    """The k_p and k_d law `law` runs with (25): its own, or the shared ones where its own is 0 or absent.

    The rule of the kernel :func:`law_gains`, on gains by name (a :class:`Gains`, a parameters mapping).

    Parameters
    ----------
    values : mapping of str to float
        The gains by field name of :class:`Gains` (the controller node's parameters).
    law : str
        One of LAWS.

    Returns
    -------
    tuple of float
        (k_p 1/s^2, k_d 1/s).
    """
    return tuple(float(values.get(own, 0.0) or values[shared]) for own, shared in error_gain_names(law))


def shadowed(values, changed) -> dict:
    """Which laws' own gains keep a shared k_p or k_d that is being changed from reaching them.

    Parameters
    ----------
    values : mapping of str to float
        The gains by field name of :class:`Gains` (the own ones absent count as 0).
    changed : iterable of str
        The names being set.

    Returns
    -------
    dict
        {shared name: [own names not 0 and not among `changed`]} for each changed shared gain that some law's own
        shadows; empty when the change reaches every law.
    """
    changed = set(changed)
    out = {}
    for name in changed:
        own = [g.name for g in TABLE.gains if g.shared == name and values.get(g.name, 0.0) and g.name not in changed]
        if own:
            out[name] = own
    return out


def shadow_notes(values, changed) -> list:
    """:func:`shadowed` as lines, e.g. "kd does not reach the laws with their own kd (kd_mfc_u=97.5)".

    Parameters
    ----------
    values, changed
        As :func:`shadowed`.

    Returns
    -------
    list of str
        One line per shared gain changed that some law's own shadows.
    """
    return [f"{name} does not reach the laws with their own {name} (" + ", ".join(f"{n}={values[n]:g}" for n in own)
            + ")" for name, own in sorted(shadowed(values, changed).items())]

# the table as compile-time constants of the kernels (module-level arrays)
_LAW_KIND, _LAW_OBSERVER, _LAW_GAIN, _LAW_SIGN = TABLE.kind, TABLE.observer, TABLE.gain, TABLE.sign
_LAW_OWN = TABLE.own
#: Why the requested law did not give the step's input (codes of :func:`control_step`).
NO_REASON, INVALID_ESTIMATES, STALE_ESTIMATES, NON_FINITE = 0, 1, 2, 3
#: The causes a step's LawCommand names (LawCommand.causes): KeepUp's landing, Regain's drop or give-up,
#: invalid estimates, stale estimates, a non-finite input of the law.
CAUSES = CAUSE_KEEP_UP, CAUSE_REGAIN, CAUSE_INVALID, CAUSE_STALE, CAUSE_NON_FINITE = (
    "keep up", "regain", "invalid", "stale", "non-finite")

Y_REF_I = 1e-3  #: y_ref of gamma_i(y) = gamma_i0 y_ref / y, m
Y_MIN_I = 0.8e-3  #: smallest y used in gamma_i(y) (the safety limit of Sec. 3.2.4), m
MAX_AGE = 0.1  #: default age (s) beyond which the controller takes estimates as stale


class _GainChecks:
    """The methods of :class:`Gains` (its fields come from the table of laws)."""

    def __post_init__(self):
        for spec in TABLE.gains:
            value = getattr(self, spec.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)
                    and (value > 0 or (spec.shared and value == 0))):
                own = f" or 0 (the shared {spec.shared})" if spec.shared else ""
                raise ValueError(f"gain {spec.name} must be a positive finite number{own}, got {value!r}")

    def error_gains(self, law: str) -> tuple:
        """The k_p and k_d law `law` runs with (25): its own (:func:`own_gains`), or the shared ones where 0.

        Parameters
        ----------
        law : str
            One of LAWS.

        Returns
        -------
        tuple of float
            (k_p 1/s^2, k_d 1/s).
        """
        return error_gains(self.__dict__, law)

    def input_gain(self, kind: str) -> float:
        """Signed constant part of the input gain b for one input choice (of the first "mfc" law of that kind).

        Parameters
        ----------
        kind : str
            Input choice, one of layout.INPUT_KINDS ("v", "F", "u", "i").

        Returns
        -------
        float
            +gamma_v, -gamma_F, -gamma_u or -gamma_i0.
        """
        spec = next(s for s in LAW_SPECS if s.kind == kind and s.estimate == "mfc")
        return spec.sign * getattr(self, spec.gain.name)

    def vector(self) -> np.ndarray:
        """The gains as the kernels take them, in the order of :data:`GAIN_FIELDS`.

        Returns
        -------
        ndarray
            kp (1/s^2), kd (1/s), each law's input gain (its unit), then each law's own kp, kd (0: the shared).
        """
        return np.array([getattr(self, name) for name in GAIN_FIELDS])


def _gains_doc(gains) -> str:
    lines = ["Controller gains, defaults from Sec. 4.1/4.2 (SI units): one field per gain of the table of laws.",
             "", "Parameters", "----------"]
    for g in gains:
        lines += [f"{g.name} : float", f"    {g.meaning}, {g.unit}."]
    return "\n".join(lines + ["", "Raises", "------", "ValueError", "    If a gain is not a positive finite number."])


#: The controller's gains: a frozen dataclass with one float field per GainSpec of :data:`TABLE` (kp, kd, gamma_v,
#: gamma_F, gamma_u, gamma_i0), their defaults from Sec. 4.1/4.2.
Gains = make_dataclass("Gains", [(g.name, float, field(default=g.default)) for g in TABLE.gains],
                       bases=(_GainChecks,), frozen=True, namespace={"__doc__": _gains_doc(TABLE.gains)})
Gains.__module__ = __name__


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
        Input choice, one of layout.INPUT_KINDS.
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
def predicted_error(e, ed, edd, tau):
    """The error and its rate predicted over a horizon: e + e' tau + e'' tau^2 / 2 and e' + e'' tau.

    Parameters
    ----------
    e, ed, edd : float
        The error e = y_hat - y_r (m), its rate (m/s) and its acceleration (m/s^2) now.
    tau : float
        The horizon, s.

    Returns
    -------
    tuple of float
        (e(t + tau) m, e'(t + tau) m/s), to second order.
    """
    return e + ed * tau + 0.5 * edd * tau * tau, ed + edd * tau


@kernel
def input_of(observer, kind, b0, est, y, ref, kp, kd, g, values, y_hat, f_hat, tau, last):
    """Input of one law, given by its row of the table of laws, on the estimates: eq. (25).

    Parameters
    ----------
    observer : bool
        True: the observer's estimates with f = g + eta_hat (the MBC (7)); False: the differentiators'
        with f_hat of (24b) on the input signal of `kind`.
    kind : int
        The law's input choice (index in layout.INPUT_KINDS).
    b0 : float
        Signed constant part of its input gain b, sign * gain (1 for the MBC).
    est : ndarray, shape (layout.EST_SIZE,)
        Estimates in the layout of layout.EST_FIELDS.
    y : ndarray, shape (3,)
        Latest conditioned measurement, m (for gamma_i(y)).
    ref : ndarray, shape (3, 3)
        y_r, y_r', y_r'' (m, m/s, m/s^2).
    kp, kd : float
        Gains k_p (1/s^2) and k_d (1/s).
    g : float
        Gravity, m/s^2.
    values, y_hat, f_hat : ndarray, shape (3,)
        Filled with the input (units of `kind`), its filtered measurement (m) and its estimate of f (m/s^2).
    tau : float
        Prediction horizon, s: the law acts on e and e' predicted tau ahead (:func:`predicted_error`) with the
        differentiators' y''_hat and the reference's y_r''; 0: the paper's law on e and e' as estimated.
    last : ndarray, shape (4,)
        The command already sent, for the prediction with the law's own model: ``last[0]`` its input choice
        (index in layout.INPUT_KINDS; -1: none, or the model prediction off), ``last[1:4]`` its values. When
        its choice is the law's, the prediction's y'' is the ultra-local model's, f_hat + b u with the input u
        that is held over the horizon (for the MBC: g + eta_hat + v, model (9)), instead of the
        differentiators' delayed y''_hat; otherwise the latter.
    """
    for c in range(3):
        y_hat[c], f_hat[c], b, e, ed = channel_state(observer, kind, b0, est, y, ref, g, tau, last, c)
        values[c] = ultra_local_law(ref[2, c], e, ed, f_hat[c], b, kp, kd)


@kernel
def channel_state(observer, kind, b0, est, y, ref, g, tau, last, c):
    """What a law's input on channel c is computed from (:func:`input_of`): its estimates and its error.

    Parameters
    ----------
    observer, kind, b0, est, y, ref, g, tau, last
        As :func:`input_of`.
    c : int
        The channel, 0..2.

    Returns
    -------
    tuple of float
        (y_hat m, f_hat m/s^2, b the signed input gain, e m, e' m/s): e and e' predicted tau ahead when tau > 0
        (:func:`predicted_error`, y'' of the law's own model with the command already sent when its input choice
        is the law's, else the differentiators'), else as estimated.
    """
    if observer:  # mbc (7): f = g + eta_hat, b = 1
        y_hat = est[MBC_Y + c]
        yd_hat = est[MBC_YD + c]
        f_hat = g + est[MBC_ETA + c]
        b = b0
    else:
        y_hat = est[MFC_Y + c]
        yd_hat = est[MFC_YD + c]
        f_hat = disturbance_estimate(est[MFC_YDD + c], est[G_S + 3 * kind + c], b0)
        b = b0 * current_scale(y[c]) if kind == KIND_I else b0
    if tau > 0.0:
        # y'' over the horizon: the law's own model with the input held (last), else the differentiators'
        ydd = f_hat + b * last[1 + c] if last[0] == kind else est[MFC_YDD + c]
        e, ed = predicted_error(y_hat - ref[0, c], yd_hat - ref[1, c], ydd - ref[2, c], tau)
        return y_hat, f_hat, b, e, ed
    return y_hat, f_hat, b, y_hat - ref[0, c], yd_hat - ref[1, c]


@kernel
def law_gains(law, gains):
    """A law's signed constant input gain b0 and its k_p, k_d, from the gains vector: its row of :data:`TABLE`.

    Parameters
    ----------
    law : int
        Index in LAWS.
    gains : ndarray
        The gains in the order of :data:`GAIN_FIELDS` (:meth:`Gains.vector`).

    Returns
    -------
    tuple of float
        (b0 = sign * gain, 1 for b = 1; k_p 1/s^2 and k_d 1/s: the law's own, or the shared ones where its own is 0).
    """
    b0 = 1.0 if _LAW_GAIN[law] < 0 else _LAW_SIGN[law] * gains[_LAW_GAIN[law]]
    kp = gains[_LAW_OWN[law, 0]]
    kd = gains[_LAW_OWN[law, 1]]
    return b0, kp if kp > 0.0 else gains[0], kd if kd > 0.0 else gains[1]


@kernel
def sample_inputs(law, est, y, ref, gains, g, tau, last, dt, out):
    """Per-sample inputs of the coming block (option 2b of issue 22): one input per sample, each on its own state.

    Row 0 is the input of :func:`law_input` with horizon `tau` (the state predicted tau ahead with the command
    already sent). Each next row acts on the state predicted one sample further with the law's own ultra-local
    model y'' = f_hat + b u driven by the row before: e(j + 1) = e + e' dt + (y'' - y_r'') dt^2 / 2,
    e'(j + 1) = e' + (y'' - y_r'') dt, y'' = f_hat + b out[j] (the MBC: g + eta_hat + v), eq. (25) at each row.

    Parameters
    ----------
    law : int
        Index in LAWS (the law that gave the step's input).
    est, y, ref, gains, g
        As :func:`law_input`.
    tau : float
        Horizon of row 0, s.
    last : ndarray, shape (4,)
        The command already sent (:func:`input_of`).
    dt : float
        The sample period 1/f_s, s.
    out : ndarray, shape (M, 3)
        Filled with the inputs of the block's M samples, oldest first (units of the law's input choice).
    """
    kind = _LAW_KIND[law]
    b0, kp, kd = law_gains(law, gains)
    for c in range(3):
        _, f_hat, b, e, ed = channel_state(_LAW_OBSERVER[law], kind, b0, est, y, ref, g, tau, last, c)
        for j in range(out.shape[0]):
            u = ultra_local_law(ref[2, c], e, ed, f_hat, b, kp, kd)
            out[j, c] = u
            edd = f_hat + b * u - ref[2, c]
            e, ed = e + ed * dt + 0.5 * edd * dt * dt, ed + edd * dt


@kernel
def law_input(law, est, y, ref, gains, g, values, y_hat, f_hat, tau, last):
    """Input of law ``law`` (code, index in LAWS) on the estimates: its row of :data:`TABLE`, eq. (25).

    Parameters
    ----------
    law : int
        Index in LAWS.
    est : ndarray, shape (layout.EST_SIZE,)
        Estimates in the layout of layout.EST_FIELDS (mfc_y, mfc_yd, mfc_ydd, g_s (4 x 3), mbc_y, mbc_yd,
        mbc_eta).
    y : ndarray, shape (3,)
        Latest conditioned measurement, m (for gamma_i(y)).
    ref : ndarray, shape (3, 3)
        y_r, y_r', y_r'' (m, m/s, m/s^2).
    gains : ndarray
        The gains in the order of :data:`GAIN_FIELDS` (kp, kd, gamma_v, gamma_F, gamma_u, gamma_i0, then each
        law's own kp, kd: :meth:`Gains.vector`).
    g : float
        Gravity, m/s^2.
    values, y_hat, f_hat : ndarray, shape (3,)
        Filled with the input (units of the law's input choice), its filtered measurement (m) and
        its estimate of f (m/s^2).
    tau : float
        Prediction horizon, s (:func:`input_of`); 0: the paper's law.
    last : ndarray, shape (4,)
        The command already sent (:func:`input_of`); ``last[0] = -1``: the differentiators' y''_hat.

    Returns
    -------
    int
        The input choice (index in layout.INPUT_KINDS).
    """
    kind = _LAW_KIND[law]
    b0, kp, kd = law_gains(law, gains)  # signed constant part of b; the law's k_p, k_d
    input_of(_LAW_OBSERVER[law], kind, b0, est, y, ref, kp, kd, g, values, y_hat, f_hat, tau, last)
    return kind


@kernel
def control_step(law, fallback, valid, stale, est, y, ref, gains, g, values, y_hat, f_hat, tau, last):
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
    tau : float
        Prediction horizon of the laws, s (:func:`input_of`); 0: off.
    last : ndarray, shape (4,)
        The command already sent (:func:`input_of`); ``last[0] = -1``: the differentiators' y''_hat. The
        caller stores the step's command in it when the model prediction is on.

    Returns
    -------
    tuple of int
        (law that gave the input, index in LAW_CODES, LAND included; input choice, index in
        layout.INPUT_KINDS, 3 (i) for LAND; reason code: NO_REASON, INVALID_ESTIMATES,
        STALE_ESTIMATES or NON_FINITE).
    """
    reason = NO_REASON
    if not valid:
        reason = INVALID_ESTIMATES
    elif stale:
        reason = STALE_ESTIMATES
    else:
        kind = law_input(law, est, y, ref, gains, g, values, y_hat, f_hat, tau, last)
        if np.all(np.isfinite(values)):
            return law, kind, NO_REASON
        reason = NON_FINITE
    if reason == NON_FINITE and fallback != law:
        kind = law_input(fallback, est, y, ref, gains, g, values, y_hat, f_hat, tau, last)
        if np.all(np.isfinite(values)):
            return fallback, kind, reason
    finite = np.all(np.isfinite(est[MFC_Y:MFC_Y + 3]))
    for c in range(3):
        values[c] = 0.0
        y_hat[c] = est[MFC_Y + c] if finite else np.nan
        f_hat[c] = np.nan
    return LAND_CODE, KIND_I, reason


@kernel
def remember_command(last, kind, values):
    """Store a step's command as the one already sent (:func:`input_of`'s ``last``).

    Parameters
    ----------
    last : ndarray, shape (4,)
        Filled with the input choice (index in layout.INPUT_KINDS) and the three values.
    kind : int
        The command's input choice.
    values : ndarray, shape (3,)
        Its values, in the units of `kind`.
    """
    last[0] = kind
    for c in range(3):
        last[1 + c] = values[c]


@kernel
def command_samples(used, est, y, ref, gains, g, tau, last, dt, values, out):
    """A step's per-sample inputs (option 2b): :func:`sample_inputs` of the law that gave it, the landing held.

    Parameters
    ----------
    used : int
        The law that gave the step's input (:func:`control_step`; LAND_CODE for the landing).
    est, y, ref, gains, g, tau, last, dt
        As :func:`sample_inputs` (`last` before the step's command is stored in it).
    values : ndarray, shape (3,)
        The step's input (:func:`control_step`): row 0 of a law's, every row of the landing's.
    out : ndarray, shape (M, 3)
        Filled with the inputs of the block's M samples, oldest first.
    """
    if used == LAND_CODE:
        for j in range(out.shape[0]):
            for c in range(3):
                out[j, c] = values[c]
    else:
        sample_inputs(used, est, y, ref, gains, g, tau, last, dt, out)


@dataclass
class LawCommand:
    """The controller stage's output for one control step.

    Parameters
    ----------
    law : str
        The law that produced `values` (the fallback when it took over, "land" for the landing).
    kind : str
        Input choice, one of layout.INPUT_KINDS.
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
    samples : ndarray, shape (M, 3), or None
        With per-sample commands (option 2b), the inputs of the coming block's M samples, oldest first (row 0 is
        `values`); None: `values` is held over the block.
    """

    law: str  #: the law that produced `values` (the fallback when it took over)
    kind: str  #: input choice, one of layout.INPUT_KINDS
    values: np.ndarray  #: input for channels 1..3 (units of `kind`)
    y_r: np.ndarray  #: reference used, m
    e_hat: np.ndarray  #: filtered error y_hat - y_r, m
    y_hat: np.ndarray  #: the law's filtered measurement, m
    f_hat: np.ndarray  #: the law's estimate of f (g + eta_hat for the MBC), m/s^2
    fallback: bool = False  #: True when the requested law was replaced this step
    reason: str = ""  #: why the fallback took over
    causes: tuple = ()  #: the causes named in `reason` (of CAUSES), in its order
    samples: np.ndarray | None = None  #: per-sample commands: (M, 3) inputs of the coming block; None: held


class ControllerState(NamedTuple):
    """The controller stage's state (:meth:`ControllerStage.checkpoint`); the laws themselves keep none."""

    law: str  #: the active law
    fallback: str  #: the fallback law
    gains: Gains  #: the gains
    reference: Trajectory  #: the reference y_r(t)
    keep_up: KeepUp  #: the watch on late estimates (a copy)
    regain: Regain  #: the taking back after a stretch without control (a copy)
    stale_steps: int  #: steps taken on stale estimates
    last: np.ndarray  #: the command already sent (kind, 3 values) for the model prediction; kind -1: none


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
    predict_horizon : float, optional
        Prediction horizon tau of the laws, s: each law acts on its error and rate predicted tau ahead
        (:func:`input_of`); default 0, the paper's laws.
    predict_model : bool, optional
        Predict with each law's own ultra-local model y'' = f_hat + b u and the input already sent (held over
        the horizon) instead of the differentiators' delayed y''_hat (:func:`input_of`); default False.
    samples : int, optional
        Inputs per command: 1 (default) one input held over the block; M > 1, per-sample commands (option 2b of
        issue 22): the M inputs of the coming block, each on the state predicted for its sample
        (:func:`command_samples`), their horizons centred on `predict_horizon` (:attr:`first_horizon`).
    fs : float, optional
        Sample rate f_s, Hz (the samples' spacing with `samples` > 1); default 32 kHz.

    Raises
    ------
    ValueError
        For an unknown law or fallback, a horizon that is negative or not finite, or samples < 1.
    """

    def __init__(self, gains: Gains | None = None, law: str = "mbc", reference: Trajectory | None = None,
                 reference_delay: bool = False, g: float = 9.81, fallback: str = "mbc", max_age: float = MAX_AGE,
                 keep_up: KeepUp | None = None, regain: Regain | None = None, predict_horizon: float = 0.0,
                 predict_model: bool = False, samples: int = 1, fs: float = 32000.0):
        if not (math.isfinite(predict_horizon) and predict_horizon >= 0.0):
            raise ValueError(f"predict_horizon must be a finite number of seconds >= 0, got {predict_horizon!r}")
        if isinstance(samples, bool) or int(samples) != samples or samples < 1 or not fs > 0:
            raise ValueError(f"samples must be an integer >= 1 and fs > 0, got {samples!r}, {fs!r}")
        #: inputs per command: 1, one held over the block; M > 1, per-sample commands (option 2b)
        self.samples = int(samples)
        self.fs = float(fs)  #: sample rate, Hz
        #: prediction horizon of the laws, s (0: the paper's laws on the estimates as they are)
        self.predict_horizon = float(predict_horizon)
        #: the command already sent: its input choice (-1: none yet, or the model prediction off), its three values
        self.last_command = np.array([-1.0, 0.0, 0.0, 0.0])
        self.predict_model = predict_model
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

    @property
    def predict_model(self) -> bool:
        """Whether the prediction uses the law's own model and the command already sent (:func:`input_of`)."""
        return self._predict_model

    @predict_model.setter
    def predict_model(self, on: bool) -> None:
        self._predict_model = bool(on)
        if not self._predict_model:  # off: no command is remembered, the differentiators' y''_hat predicts
            self.last_command[:] = (-1.0, 0.0, 0.0, 0.0)

    @property
    def first_horizon(self) -> float:
        """The horizon of a command's first input, s: predict_horizon - (samples - 1) / (2 fs), at least 0."""
        # per-sample commands: sample j of the coming block (j + 1 samples after the newest one) acts on the state
        # predicted predict_horizon + (j - (M - 1)/2)/f_s ahead, so the block's mean horizon is predict_horizon, as
        # for the input held over the block (samples = 1: predict_horizon itself)
        return max(0.0, self.predict_horizon - 0.5 * (self.samples - 1) / self.fs)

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
        last = self.last_command.copy()  # the warm-up's command is not one sent to the plate
        try:
            self.step_vector(0.0, np.full(3, 5.5e-3), np.zeros(EST_SIZE), 0.0, True, "", now=0.0)
        finally:
            self.keep_up, self.regain = keep_up, regain
            self.last_command[:] = last

    def checkpoint(self) -> ControllerState:
        """The stage's state as one record (copies): :meth:`restore` returns to it.

        Returns
        -------
        ControllerState
        """
        return ControllerState(self._law, self._fallback, self.gains, self.reference, copy.deepcopy(self.keep_up),
                               copy.deepcopy(self.regain), self.stale_steps, self.last_command.copy())

    def restore(self, record: ControllerState) -> None:
        """Return to a :meth:`checkpoint`.

        Parameters
        ----------
        record : ControllerState
        """
        self._law, self._fallback = self._check_law(record.law), self._check_law(record.fallback)
        self.gains, self.reference, self.stale_steps = record.gains, record.reference, int(record.stale_steps)
        self.keep_up, self.regain = copy.deepcopy(record.keep_up), copy.deepcopy(record.regain)
        self.last_command[:] = record.last

    def loop_args(self, delay: float) -> tuple:
        """What a compiled loop passes for this stage (``offline.simulation.closed_loop_steps``).

        Parameters
        ----------
        delay : float
            The differentiator's delay, s (used only with reference_delay, as :meth:`reference_at`).

        Returns
        -------
        tuple
            ``(law code, fallback code, gain vector, g, the reference's kernel_args(), reference delay,
            prediction horizon of the first input (:attr:`first_horizon`), model prediction, command already sent,
            inputs per command (:attr:`samples`), sample period)``, the delay, the horizon and the period in s
            (the delay 0 without reference_delay); the loop stores each step's command (its last input) in the
            command already sent (the stage's own array) when the model prediction is on, as :meth:`step_vector`
            does.
        """
        return (LAWS.index(self._law), LAWS.index(self._fallback), self.gain_vector, self.g,
                self.reference.kernel_args(), delay if self.reference_delay else 0.0, self.first_horizon,
                self.predict_model, self.last_command, self.samples, 1.0 / self.fs)

    @property
    def gain_vector(self) -> np.ndarray:
        """The gains as the kernels take them, in the order of :data:`GAIN_FIELDS` (:meth:`Gains.vector`)."""
        return self.gains.vector()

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
                         self.gain_vector, self.g, values, y_hat, f_hat, self.predict_horizon, self.last_command)
        return INPUT_KINDS[kind], values, y_hat, f_hat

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
        est : array_like, shape (layout.EST_SIZE,)
            The estimates in the layout of layout.EST_FIELDS.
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
                                      ref, self.gain_vector, self.g, values, y_hat, f_hat, self.first_horizon,
                                      self.last_command)
        samples = None
        if self.samples > 1:  # per-sample commands (option 2b), predicted before the command is remembered
            samples = np.empty((self.samples, 3))
            command_samples(law, np.ascontiguousarray(est, dtype=float), np.ascontiguousarray(y, dtype=float), ref,
                            self.gain_vector, self.g, self.first_horizon, self.last_command, 1.0 / self.fs, values,
                            samples)
        if self.predict_model:
            remember_command(self.last_command, kind, values if samples is None else samples[-1])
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
        return LawCommand(LAW_CODES[law], INPUT_KINDS[kind], values, ref[0], y_hat - ref[0], y_hat, f_hat,
                          law != LAWS.index(self._law), reason, tuple(causes), samples)

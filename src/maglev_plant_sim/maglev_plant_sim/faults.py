"""Fault injection for the simulated plate (Sec. 4.4 of the paper).

Faults are abrupt, switched on by the shifted Heaviside step (26)
theta(t, tau) = 1 for t >= tau, and optionally switched off again at ``t_end``
(exclusive). Kinds:

``current_additive``
    i_j -> i_j + value (A). Paper: K_i = 0.4 A on magnet 1.
``current_multiplicative``
    i_j -> (1 + value) i_j (value = K-bar_i, -). Paper: 0.4 on magnet 1.
``sensor_step``
    y_j -> y_j + value (m) on the raw reading. Paper: K_y = 0.2e-3 m on sensor 1.
``sensor_nan`` / ``sensor_inf``
    y_j -> NaN / +Inf (a broken cable, an overflowing converter); ``value`` is ignored.
``sensor_frozen``
    y_j holds the reading of the fault's first sample (a stuck converter); ``value`` is ignored.
``sensor_value``
    y_j -> value (m), e.g. outside the sensor's range.
``magnet_loss``
    i_j = 0 (coil open); ``value`` is ignored. Dominates every other current
    fault on the same magnet.

Bad-data faults (NaN, Inf, frozen, out of range) exercise the sensor node's checks.

Current faults act on the actual coil current (after the current-loop lag);
the result is limited to [i_min, i_max] (0..8 A). Several current faults on one
magnet compose in the order they were added. Sensor faults act on the raw
(noisy, quantised) reading, in the order they were added.

Timing: a fault is active at time t iff t_start <= t < t_end, evaluated with a
tolerance of :data:`T_EPS` (1 ns) so that a fault with t_start = n * ts takes
effect exactly at sample n however t_start was computed. The plate evaluates
the schedule at the sample instants t_n = n ts and holds the result over
[t_n, t_n + ts), so a fault takes effect at the first sample with t_n >= t_start
(:meth:`Fault.first_sample`).

Scheduling from settings (what plate_sim's ``inject_<kind>`` service does with its
parameters ``faults.<kind>.{channel,value,at,delay,duration}``): :func:`from_settings`.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
from maglev_common.jit import kernel
from maglev_msgs_py.contract import FAULT_KINDS

#: Allowed fault kinds (the contract's list: one place).
KINDS = FAULT_KINDS
#: Kinds acting on the coil currents.
CURRENT_KINDS = ("current_additive", "current_multiplicative", "magnet_loss")
#: Kinds acting on the sensor readings.
SENSOR_KINDS = ("sensor_step", "sensor_nan", "sensor_inf", "sensor_frozen", "sensor_value")
#: Time tolerance of the activation test, s.
T_EPS = 1e-9

# Codes of the kinds in the fault table the kernels read (the index in KINDS), and its columns.
ADDITIVE, MULTIPLICATIVE, STEP, LOSS, NAN, INF, FROZEN, VALUE = range(len(KINDS))
KIND, CHANNEL, VALUE_COL, START, END, HELD, HELD_VALUE = range(7)
_CURRENT_CODES = tuple(KINDS.index(k) for k in CURRENT_KINDS)


@kernel
def active(t_start, t_end, t):
    """Whether a fault is active at time t: the Heaviside steps (26), t_start <= t < t_end, within T_EPS.

    Within T_EPS, so that a fault with t_start = n ts acts from sample n on however t_start was computed.

    Parameters
    ----------
    t_start, t_end : float
        The fault's start and (exclusive) end, s; inf: forever.
    t : float
        Time, s.

    Returns
    -------
    bool
    """
    return t >= t_start - T_EPS and t < t_end - T_EPS


@kernel
def fault_active(row, t):
    """Whether the fault of a table row is active at time t (:func:`active`).

    Parameters
    ----------
    row : ndarray, shape (7,)
        A row of :attr:`FaultSchedule.table`.
    t : float
        Time, s.

    Returns
    -------
    bool
    """
    return active(row[START], row[END], t)


@kernel
def current_map(table, t, a, b):
    """The affine map i -> a i + b of the current faults active at time t.

    In the order added: additive i + K, multiplicative (1 + K) i; a lost magnet gives 0.

    Parameters
    ----------
    table : ndarray, shape (n_faults, 7)
        The fault table (:attr:`FaultSchedule.table`).
    t : float
        Time, s.
    a, b : ndarray, shape (4,)
        Filled with the map of magnets 1..4 (a: -, b: A); identity where no fault is active.

    Returns
    -------
    bool
        True if any current fault is active.
    """
    any_on = False
    dead = 0  # bit j: magnet j + 1 is lost
    for j in range(4):
        a[j], b[j] = 1.0, 0.0
    for r in range(table.shape[0]):
        kind = int(table[r, KIND])
        if (kind != ADDITIVE and kind != MULTIPLICATIVE and kind != LOSS) or not fault_active(table[r], t):
            continue
        any_on = True
        j = int(table[r, CHANNEL])
        if kind == LOSS:
            dead |= 1 << j
        elif kind == ADDITIVE:
            b[j] = b[j] + table[r, VALUE_COL]
        else:
            k = 1.0 + table[r, VALUE_COL]
            a[j] = a[j] * k
            b[j] = b[j] * k
    for j in range(4):
        if dead & (1 << j):
            a[j], b[j] = 0.0, 0.0
    return any_on


@kernel
def faulty_current(x, a, b, lo, hi):
    """The actual coil current under the current map: a x + b limited to [lo, hi].

    Parameters
    ----------
    x : float
        The current loop's current, A.
    a, b : float
        The map of :func:`current_map` (-, A).
    lo, hi : float
        Current limits i_min, i_max, A.

    Returns
    -------
    float
        The current, A.
    """
    return min(max(a * x + b, lo), hi)


@kernel
def sensor_faults(table, t, y):
    """Apply the sensor faults active at time t to one row of raw readings, in the order added.

    Steps add; NaN, Inf and a value replace; a frozen sensor holds the reading of its first active
    sample (kept in the table's HELD columns, across blocks).

    Parameters
    ----------
    table : ndarray, shape (n_faults, 7)
        The fault table (:attr:`FaultSchedule.table`); the HELD columns of frozen sensors are updated.
    t : float
        Time of the sample, s.
    y : ndarray, shape (4,)
        Raw readings of sensors 1..4, m; changed in place.
    """
    for r in range(table.shape[0]):
        kind = int(table[r, KIND])
        if kind == ADDITIVE or kind == MULTIPLICATIVE or kind == LOSS or not fault_active(table[r], t):
            continue
        j = int(table[r, CHANNEL])
        if kind == STEP:
            y[j] = y[j] + table[r, VALUE_COL]
        elif kind == NAN:
            y[j] = np.nan
        elif kind == INF:
            y[j] = np.inf
        elif kind == VALUE:
            y[j] = table[r, VALUE_COL]
        else:  # FROZEN
            if table[r, HELD] == 0.0:
                table[r, HELD] = 1.0
                table[r, HELD_VALUE] = y[j]
            y[j] = table[r, HELD_VALUE]


@dataclass(frozen=True)
class KindSpec:
    """What a fault kind acts on and the unit and range of its value.

    Parameters
    ----------
    default : float
        Default value (the paper's fault where there is one).
    unit : str
        Unit of the value: "A", "m" or "-".
    range : tuple of 2 float
        (low, high) allowed values.
    target : str
        "magnet" or "sensor": what the channel numbers.
    doc : str
        What the value means.
    """

    default: float  #: default value (the paper's fault where there is one)
    unit: str  #: unit of the value: "A", "m" or "-"
    range: tuple  #: (low, high) allowed values
    target: str  #: "magnet" or "sensor": what the channel numbers
    doc: str  #: what the value means


#: Per fault kind: default value, unit, range, target and meaning of the value.
KIND_SPEC = {
    "current_additive": KindSpec(0.4, "A", (-8.0, 8.0), "magnet",
                                 "Current offset K_i added to the actual coil current, A (paper: 0.4 A)."),
    "current_multiplicative": KindSpec(0.4, "-", (-1.0, 10.0), "magnet",
                                       "Relative current gain error K-bar_i, - (i -> (1 + value) i; paper: 0.4)."),
    "sensor_step": KindSpec(0.2e-3, "m", (-0.01, 0.01), "sensor",
                            "Step K_y added to the raw reading, m (paper: 0.2e-3 m)."),
    "magnet_loss": KindSpec(0.0, "-", (-1e9, 1e9), "magnet", "Ignored (the coil is open, its current is 0)."),
    "sensor_nan": KindSpec(0.0, "-", (-1e9, 1e9), "sensor", "Ignored (the reading is NaN)."),
    "sensor_inf": KindSpec(0.0, "-", (-1e9, 1e9), "sensor", "Ignored (the reading is +Inf)."),
    "sensor_frozen": KindSpec(0.0, "-", (-1e9, 1e9), "sensor",
                              "Ignored (the reading holds its value at the fault's first sample)."),
    "sensor_value": KindSpec(20e-3, "m", (-1.0, 1.0), "sensor",
                             "The reading while the fault is active, m (default 20 mm: out of range)."),
}
#: Kinds whose value is ignored.
NO_VALUE = ("magnet_loss", "sensor_nan", "sensor_inf", "sensor_frozen")


def _check_kind(kind) -> str:
    if kind not in KINDS:
        raise ValueError(f"unknown fault kind {kind!r}; expected one of {', '.join(KINDS)}")
    return kind


def _check_channel(channel) -> int:
    if isinstance(channel, bool) or not isinstance(channel, numbers.Integral):
        if isinstance(channel, numbers.Real) and float(channel).is_integer():
            channel = int(channel)
        else:
            raise ValueError(f"fault channel must be an integer 1..4, got {channel!r}")
    channel = int(channel)
    if not 1 <= channel <= 4:
        raise ValueError(f"fault channel must be in 1..4 (magnet/sensor number), got {channel}")
    return channel


def _check_real(name, value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"fault {name} must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"fault {name} must be finite, got {value!r}")
    return value


@dataclass(frozen=True)
class Fault:
    """One abrupt fault on magnet/sensor ``channel`` (1..4).

    Parameters
    ----------
    kind : str
        One of :data:`KINDS`.
    channel : int
        1..4: the magnet number for current faults, the sensor number for sensor faults.
    value : float
        A (current_additive), - (current_multiplicative, K-bar_i), m (sensor_step, sensor_value);
        ignored for magnet_loss, sensor_nan, sensor_inf and sensor_frozen (:data:`KIND_SPEC`).
    t_start : float
        Start, s: the Heaviside step (26) at t_start.
    t_end : float or None
        Exclusive end, s, after t_start; None: forever.

    Raises
    ------
    ValueError
        For an unknown kind, a channel outside 1..4, non-finite numbers or t_end <= t_start.
    """

    kind: str  #: one of :data:`KINDS`
    channel: int  #: 1..4 (magnet number for current faults, sensor number for sensor faults)
    value: float = 0.0  #: A (current_additive), - (multiplicative K), m (sensor_step, sensor_value); else ignored
    t_start: float = 0.0  #: s, Heaviside step (26) at t_start
    t_end: float | None = None  #: s, exclusive end; None = forever

    def __post_init__(self):
        _check_kind(self.kind)
        object.__setattr__(self, "channel", _check_channel(self.channel))
        object.__setattr__(self, "value", _check_real("value", self.value))
        object.__setattr__(self, "t_start", _check_real("t_start", self.t_start))
        if self.t_end is not None:
            t_end = _check_real("t_end", self.t_end)
            if t_end <= self.t_start:
                raise ValueError(f"fault t_end ({t_end}) must be after t_start ({self.t_start})")
            object.__setattr__(self, "t_end", t_end)

    @property
    def acts_on_current(self) -> bool:
        """Whether the fault acts on a coil current (:data:`CURRENT_KINDS`)."""
        return self.kind in CURRENT_KINDS

    def mask(self, t) -> np.ndarray | bool:
        """Whether the fault is active: t_start <= t < t_end, within T_EPS (:func:`active`).

        Parameters
        ----------
        t : float or array_like
            Time(s), s.

        Returns
        -------
        bool or ndarray of bool
            A bool for a scalar t, else an array shaped like t.
        """
        t = np.asarray(t, dtype=float)
        end = math.inf if self.t_end is None else self.t_end
        on = np.array([active(self.t_start, end, float(x)) for x in t.ravel()], dtype=bool).reshape(t.shape)
        return on if on.ndim else bool(on)

    def first_sample(self, fs: float) -> int:
        """The first sample the fault acts on: the first n with n/fs >= t_start - T_EPS (:meth:`mask`).

        Parameters
        ----------
        fs : float
            Sample rate f_s, Hz.

        Returns
        -------
        int
            n, >= 0.
        """
        n = max(0, math.ceil((self.t_start - T_EPS) * fs))
        while n / fs < self.t_start - T_EPS:
            n += 1
        while n > 0 and (n - 1) / fs >= self.t_start - T_EPS:
            n -= 1
        return n


def from_settings(kind: str, channel, value, at: float, delay: float, duration: float, now: float) -> Fault:
    """The fault that ``inject_<kind>`` schedules from its settings; ValueError names a bad combination.

    Parameters
    ----------
    kind : str
        One of :data:`KINDS`.
    channel : int
        Magnet or sensor 1..4.
    value : float
        The fault's value (:class:`Fault`).
    at : float
        >= 0: the fault starts at sim time `at`, s (not before `now`); < 0: see `delay`.
    delay : float
        With at < 0: the fault starts `delay` s after `now`; with at >= 0 it must not be positive.
    duration : float
        > 0: the fault ends `duration` s after its start (exclusive); 0: it lasts until cleared.
    now : float
        The next sample's time, s.

    Returns
    -------
    Fault

    Raises
    ------
    ValueError
        If both at >= 0 and delay > 0 are set, `at` is in the past, or the fault itself is invalid.
    """
    pre = f"faults.{kind}."
    if at >= 0.0 and delay > 0.0:
        raise ValueError(f"{pre}at = {at} and {pre}delay = {delay} are both set; use one "
                         "(at >= 0: absolute sim time; at < 0: now + delay)")
    t_start = at if at >= 0.0 else now + delay
    if at >= 0.0 and t_start < now - T_EPS:
        raise ValueError(f"{pre}at = {at} s is in the past (next sample at t={format_time(now)} s)")
    t_end = t_start + duration if duration > 0.0 else None
    return Fault(kind=kind, channel=channel, value=value, t_start=t_start, t_end=t_end)


def format_time(t: float) -> str:
    """A sim time as the plate's messages print it: to the us, or to the ns where it needs them.

    Parameters
    ----------
    t : float
        Time, s.

    Returns
    -------
    str
        Six decimals, or nine when the time is not a whole number of microseconds.
    """
    return f"{t:.6f}" if abs(t * 1e6 - round(t * 1e6)) < 1e-6 else f"{t:.9f}"


class FaultSchedule:
    """A set of faults with the current and sensor maps they induce.

    Parameters
    ----------
    i_min, i_max : float, optional
        Current limits of the faulty currents, A; default 0 and 8.

    Attributes
    ----------
    table : ndarray, shape (n_faults, 7)
        The faults as the kernels read them, one row each, in the order added (columns KIND,
        CHANNEL, VALUE_COL, START, END, HELD, HELD_VALUE).
    version : int
        Incremented on every change (cache key for users).

    Raises
    ------
    ValueError
        Unless i_min < i_max are finite.
    """

    def __init__(self, i_min: float = 0.0, i_max: float = 8.0):
        if not (math.isfinite(i_min) and math.isfinite(i_max)) or i_max <= i_min:
            raise ValueError(f"need finite i_min < i_max, got {i_min}, {i_max}")
        self.i_min = float(i_min)
        self.i_max = float(i_max)
        self._faults: dict[int, Fault] = {}
        self._next_id = 1
        self.table = np.zeros((0, 7))  #: the faults as the kernels read them, one row each, in the order added
        self._rows: list[int] = []  # fault id of each row of the table
        self.version = 0  #: incremented on every change (cache key for users)

    def _changed(self) -> None:
        """Rebuild the table after a change; a frozen sensor that stays keeps its held reading."""
        held = {fid: self.table[r, HELD:] for r, fid in enumerate(self._rows)}
        rows = []
        for fid, f in self._faults.items():
            row = [KINDS.index(f.kind), f.channel - 1, f.value, f.t_start, math.inf if f.t_end is None else f.t_end,
                   0.0, 0.0]
            if fid in held:
                row[HELD:] = held[fid]
            rows.append(row)
        self.table = np.array(rows, dtype=float).reshape(-1, 7)
        self._rows = list(self._faults)
        self.version += 1

    # --- editing -----------------------------------------------------------------
    def add(self, fault) -> int:
        """Add a fault.

        Parameters
        ----------
        fault : Fault or mapping
            The fault, or a mapping of its fields.

        Returns
        -------
        int
            Its id (for :meth:`remove`).
        """
        if not isinstance(fault, Fault):
            if hasattr(fault, "keys"):
                fault = Fault(**dict(fault))
            else:
                raise ValueError(f"expected a Fault or a mapping, got {type(fault).__name__}")
        fid = self._next_id
        self._next_id += 1
        self._faults[fid] = fault
        self._changed()
        return fid

    def remove(self, fault_id: int) -> bool:
        """Remove a fault.

        Parameters
        ----------
        fault_id : int
            Its id (:meth:`add`).

        Returns
        -------
        bool
            True if it existed.
        """
        found = self._faults.pop(fault_id, None) is not None
        if found:
            self._changed()
        return found

    def clear(self, kind=None, channel=None) -> int:
        """Remove the faults matching a kind and a channel.

        Parameters
        ----------
        kind : str, optional
            One of :data:`KINDS`; None: any.
        channel : int, optional
            1..4; None: any.

        Returns
        -------
        int
            The number removed.
        """
        if kind is not None:
            _check_kind(kind)
        if channel is not None:
            channel = _check_channel(channel)
        drop = [fid for fid, f in self._faults.items()
                if (kind is None or f.kind == kind) and (channel is None or f.channel == channel)]
        for fid in drop:
            del self._faults[fid]
        if drop:
            self._changed()
        return len(drop)

    # --- queries -------------------------------------------------------------------
    @property
    def faults(self) -> list[Fault]:
        """All faults, in the order added."""
        return list(self._faults.values())

    def items(self) -> list[tuple[int, Fault]]:
        """The faults with their ids, in the order added.

        Returns
        -------
        list of (int, Fault)
        """
        return list(self._faults.items())

    def __len__(self) -> int:
        return len(self._faults)

    @property
    def has_current_faults(self) -> bool:
        """Whether any fault (active or not) acts on a coil current."""
        return any(f.acts_on_current for f in self._faults.values())

    @property
    def has_sensor_faults(self) -> bool:
        """Whether any fault (active or not) acts on a sensor reading."""
        return any(f.kind in SENSOR_KINDS for f in self._faults.values())

    def active(self, t) -> list[Fault]:
        """The faults active at a time, in the order added.

        Parameters
        ----------
        t : float
            Time, s.

        Returns
        -------
        list of Fault
        """
        t = float(t)
        return [f for f in self._faults.values() if f.mask(t)]

    def listing(self, t: float | None, fs: float) -> list[dict]:
        """Active and scheduled faults at the newest sample's time; faults ended by then are removed.

        Parameters
        ----------
        t : float or None
            The newest sample's time, s; None: before the first sample.
        fs : float
            Sample rate f_s, Hz (for first_sample).

        Returns
        -------
        list of dict
            One per remaining fault: id, kind, channel, value, unit, t_start, t_end, first_sample,
            state "active" | "scheduled".
        """
        out = []
        for fid, f in self.items():
            if t is not None and f.t_end is not None and t >= f.t_end - T_EPS:
                self.remove(fid)
                continue
            active = t is not None and f.mask(t)
            out.append({"id": fid, "kind": f.kind, "channel": f.channel, "value": f.value,
                        "unit": KIND_SPEC[f.kind].unit, "t_start": f.t_start, "t_end": f.t_end,
                        "first_sample": f.first_sample(fs), "state": "active" if active else "scheduled"})
        return out

    def current_affine(self, t):
        """Affine current map at time(s) t: i_faulty = clip(a * i + b) (:func:`current_map`).

        Parameters
        ----------
        t : float or array_like
            Time(s), s.

        Returns
        -------
        a, b : ndarray, shape t.shape + (4,)
            The map of magnets 1..4 (-, A).
        """
        t = np.asarray(t, dtype=float)
        a, b = np.empty(t.shape + (4,)), np.empty(t.shape + (4,))
        for idx in np.ndindex(t.shape):
            current_map(self.table, float(t[idx]), a[idx], b[idx])
        return a, b

    def apply_current(self, t, i) -> np.ndarray:
        """The faulty currents of given actual coil currents at a time, limited to [i_min, i_max].

        Parameters
        ----------
        t : float
            Time, s.
        i : array_like, shape (4,)
            Coil currents (the current loop's output), A.

        Returns
        -------
        ndarray, shape (4,)
            The currents in the coils, A.
        """
        i = np.asarray(i, dtype=float)
        a, b = self.current_affine(t)
        return np.array([faulty_current(x, p, q, self.i_min, self.i_max)
                         for x, p, q in zip(np.ravel(i), np.ravel(a), np.ravel(b))]).reshape(np.shape(a))

    def apply_sensor(self, t, y) -> np.ndarray:
        """The faulty readings of given raw readings (kernel :func:`sensor_faults`, sample by sample).

        A frozen sensor holds the reading of its first active sample (kept in the table, across blocks).

        Parameters
        ----------
        t : float or array_like, shape (M,)
            Time(s) of the samples, s.
        y : array_like, shape (4,) or (M, 4)
            Raw readings of sensors 1..4, m (copied).

        Returns
        -------
        ndarray
            The faulty readings, m, shaped like y.
        """
        y = np.array(y, dtype=float)
        rows = y.reshape(-1, 4)
        times = np.broadcast_to(np.asarray(t, dtype=float), rows.shape[:1])
        for k in range(rows.shape[0]):
            sensor_faults(self.table, float(times[k]), rows[k])
        return rows.reshape(y.shape)

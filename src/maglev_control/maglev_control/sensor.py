"""Sensor conditioning: raw gap readings -> controlled outputs y and air gaps h.

Per block of M raw samples of the four sensors: range, NaN/Inf and frozen-value
checks (an invalid sample is replaced by the sensor's last valid value and
counted; a used sensor invalid for ``hold_limit`` samples is replaced by the
fourth, redundant sensor (Remark 2), or the block is flagged invalid), the
notch filter at the plate's bending mode (Sec. 4.2, Fig. 10), the selection of
three sensors (Remark 2) and the plane geometry (3): the outputs are the plane
evaluated at sensors 1, 2, 3 (y, the controlled outputs) and at the four
magnets (h). With sensors (1, 2, 3) selected this is exactly the gap map (4).

The per-sample arithmetic is the kernel :func:`condition_block`; the
:class:`SensorConditioning` stage holds its state arrays and turns the kernel's
status codes into the messages a user reads.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from maglev_common.jit import kernel
from maglev_common.model import PlateModel

from .filters import notch
from .lti import filter_block

#: Status codes of :func:`condition_block`.
OK, SWITCHED, INVALID = 0, 1, 2


def plane_maps(plate: PlateModel, sensors=(1, 2, 3)):
    """The plane maps of eq. (3)/(4) for a selection of three sensors (Remark 2).

    Parameters
    ----------
    plate : PlateModel
        Sensor and magnet positions.
    sensors : sequence of 3 int, optional
        The three different sensors S (numbers 1..4) the plane goes through; default (1, 2, 3).

    Returns
    -------
    Y : ndarray, shape (3, 3)
        y_123 = Y y_S: the plane evaluated at sensors 1, 2, 3 (the controlled outputs).
    H : ndarray, shape (4, 3)
        h = H y_S: the plane at the four magnets (the air gaps); for S = (1, 2, 3) this is K of (4).

    Raises
    ------
    ValueError
        If `sensors` is not three different numbers of 1..4.
    """
    sensors = tuple(int(s) for s in sensors)
    if len(set(sensors)) != 3 or not all(1 <= s <= 4 for s in sensors):
        raise ValueError(f"sensor selection must be three different sensors of 1..4, got {sensors}")

    def rows(xy):
        return np.column_stack([np.ones(len(xy)), xy])
    A_S = rows(plate.sensor_positions[[s - 1 for s in sensors]])
    inv = np.linalg.inv(A_S)
    return rows(plate.sensor_positions[:3]) @ inv, rows(plate.magnet_positions) @ inv


@dataclass(frozen=True)
class SensorConfig:
    """Conditioning settings (SI units).

    Parameters
    ----------
    notch_enabled : bool
        Notch filter on the raw readings (Sec. 4.2).
    notch_frequency : float
        Notch centre, rad/s (the plate's dominant mode, Remark 9).
    notch_q : float
        Notch quality factor Q, - (:mod:`.filters`).
    sensors : tuple of 3 int
        The three sensors used at the start (Remark 2).
    y_min, y_max : float
        Plausible range of a reading, m; readings outside it (NaN, Inf too) are invalid.
    hold_limit : int
        Consecutive invalid samples of a used sensor after which it is replaced by the spare sensor
        (with ``redundancy``) or the block is invalid.
    frozen_limit : int
        Samples a reading may stay bit-identical before it counts as frozen (invalid); 0: no check.
    redundancy : bool
        A failed used sensor is replaced by the fourth one (Remark 2).
    """

    notch_enabled: bool = True  #: notch filter on the raw readings
    notch_frequency: float = 942.0  #: notch centre, rad/s (dominant plate mode, Remark 9)
    notch_q: float = 2.0  #: notch quality factor Q
    sensors: tuple = (1, 2, 3)  #: the three sensors used (Remark 2)
    y_min: float = -0.5e-3  #: smallest plausible reading, m
    y_max: float = 7.0e-3  #: largest plausible reading, m
    hold_limit: int = 64  #: consecutive invalid samples of a used sensor before the block is invalid
    frozen_limit: int = 320  #: samples a reading may stay bit-identical before it counts as frozen; 0: off
    redundancy: bool = True  #: a failed used sensor is replaced by the fourth one (Remark 2)


@dataclass
class Conditioned:
    """A conditioned block.

    Parameters
    ----------
    y : ndarray, shape (M, 3)
        Controlled outputs at sensors 1..3 (notched), m.
    h : ndarray, shape (M, 4)
        Air gaps at the magnets, m.
    invalid : ndarray of int64, shape (4,)
        Invalid raw samples per sensor in this block.
    valid : bool
        False when a used sensor has been invalid for hold_limit samples or more and could not
        be replaced.
    reason : str
        Why the block is invalid, or which sensor was replaced; "" otherwise.
    """

    y: np.ndarray  #: (M, 3) controlled outputs at sensors 1..3 (notched), m
    h: np.ndarray  #: (M, 4) air gaps at the magnets, m
    invalid: np.ndarray  #: (4,) invalid raw samples per sensor in this block
    valid: bool  #: False when a used sensor has been invalid for hold_limit samples or more
    reason: str = ""


@kernel
def condition_block(raw, limits, rules, last, last_raw, bad_run, same_run, selection, notch_on, nA, nB, nC, nD,
                    nx, Ymaps, Hmaps, filtered, scratch, y, h, invalid, frozen, failed):
    """Condition one block of raw readings (the sensor stage's arithmetic).

    Parameters
    ----------
    raw : ndarray, shape (M, 4)
        Raw readings of sensors 1..4, m. Invalid samples are replaced in place by the sensor's
        last valid reading.
    limits : ndarray, shape (2,)
        Plausible range (y_min, y_max) of a reading, m.
    rules : ndarray of int64, shape (3,)
        (hold_limit, frozen_limit, redundancy): samples a used sensor may stay invalid, samples a
        reading may stay bit-identical (0: no check), 1 if the fourth sensor may replace a failed one.
    last, last_raw : ndarray, shape (4,)
        State: the last valid reading, and the last raw reading (for the frozen test), m.
    bad_run, same_run : ndarray of int64, shape (4,)
        State: consecutive invalid samples, and samples since a reading last changed.
    selection : ndarray of int64, shape (1,)
        State: index (0..3) of the sensor not used; the other three, in ascending order, are.
    notch_on : int
        1: the notch filters the readings; 0: it is bypassed.
    nA, nB, nC, nD, nx : ndarray
        The notch's discrete realisation (as :func:`.lti.filter_block` takes it) and its state,
        shape (4, 2): one channel per sensor.
    Ymaps, Hmaps : ndarray, shapes (4, 3, 3) and (4, 4, 3)
        Plane maps of eq. (3)/(4) for each excluded sensor: y = Y y_S, h = H y_S.
    filtered, scratch : ndarray, shapes (M, 4, 1) and (2,)
        Scratch space (the notched readings, the notch's).
    y, h : ndarray, shapes (M, 3) and (M, 4)
        Filled with the controlled outputs and the magnet gaps, m.
    invalid, frozen, failed : ndarray of int64, shape (4,)
        Filled with the invalid samples per sensor in this block, 1 where a reading counts as
        frozen, and 1 where a used sensor has been invalid for hold_limit samples.

    Returns
    -------
    int
        OK, SWITCHED (a failed used sensor was replaced by the spare: ``selection`` changed) or
        INVALID (the block cannot be used).
    """
    M = raw.shape[0]
    hold_limit, frozen_limit, redundancy = rules[0], rules[1], rules[2]
    # frozen readings: bit-identical for frozen_limit samples while another sensor's changes
    for j in range(4):
        prev = last_raw[j]
        change = -1
        for k in range(M):
            if raw[k, j] != prev:  # NaN != NaN: a NaN sensor is caught by the range test
                change = k
            prev = raw[k, j]
        same_run[j] = same_run[j] + M if change < 0 else M - 1 - change
        last_raw[j] = raw[M - 1, j]
    n_frozen = 0
    for j in range(4):
        frozen[j] = 1 if frozen_limit > 0 and same_run[j] >= frozen_limit else 0
        n_frozen += frozen[j]
    if n_frozen == 4:  # a still plate with noise-free sensors freezes all four: that is no fault
        frozen[:] = 0
    # range test, hold the last valid value
    invalid[:] = 0
    for k in range(M):
        for j in range(4):
            x = raw[k, j]
            if frozen[j] == 1 or not (x >= limits[0] and x <= limits[1]):  # NaN and Inf fail too
                invalid[j] += 1
                raw[k, j] = last[j]
                bad_run[j] += 1
            else:
                last[j] = x
                bad_run[j] = 0
    # Remark 2: a used sensor that failed is replaced by the fourth, if that one is fine
    status = OK
    n_failed = 0
    for j in range(4):
        failed[j] = 1 if j != selection[0] and bad_run[j] >= hold_limit else 0
        n_failed += failed[j]
    if n_failed > 0:
        spare = selection[0]
        if redundancy == 1 and n_failed == 1 and bad_run[spare] == 0:
            for j in range(4):
                if failed[j] == 1:
                    selection[0] = j
            status = SWITCHED
        else:
            status = INVALID
    # notch (Sec. 4.2), then the plane through the selected sensors (3)
    if notch_on == 1:
        filter_block(nA, nB, nC, nD, nx, raw.reshape((M, 4, 1)), filtered, scratch)
    else:
        filtered[:, :, 0] = raw
    plane(filtered, Ymaps[selection[0]], selection[0], y)
    plane(filtered, Hmaps[selection[0]], selection[0], h)
    return status


@kernel
def plane(readings, P, excluded, out):
    """The plane (3) through the three used sensors, evaluated where the rows of P say, sample by sample.

    Parameters
    ----------
    readings : ndarray, shape (M, 4, 1)
        Readings of sensors 1..4, m.
    P : ndarray, shape (n, 3)
        A plane map of :func:`plane_maps` (Y for the outputs y, n = 3; H for the gaps h, n = 4)
        for the used sensors in ascending order.
    excluded : int
        Index (0..3) of the sensor not used.
    out : ndarray, shape (M, n)
        Filled with ``out[k] = P @ (readings of the used sensors at sample k)``, m.
    """
    for k in range(readings.shape[0]):
        for i in range(P.shape[0]):
            acc = 0.0
            c = 0
            for j in range(4):
                if j != excluded:
                    acc += readings[k, j, 0] * P[i, c]
                    c += 1
            out[k, i] = acc


class SensorState(NamedTuple):
    """The sensor stage's state (:meth:`SensorConditioning.checkpoint`)."""

    started: bool  #: whether the first block has set the initial state
    last: np.ndarray  #: the last valid reading per sensor, m
    last_raw: np.ndarray  #: the last raw reading per sensor, m
    bad_run: np.ndarray  #: invalid samples in a row per sensor
    same_run: np.ndarray  #: identical samples in a row per sensor
    selection: np.ndarray  #: the excluded sensor (index)
    notch: np.ndarray  #: the notch's state (4 channels x its states; empty without the notch)
    note: str  #: the last change of the sensor selection


class SensorConditioning:
    """The sensor stage: raw readings (M, 4) -> :class:`Conditioned` blocks (kernel :func:`condition_block`).

    Parameters
    ----------
    config : SensorConfig, optional
        Conditioning settings; default ``SensorConfig()``.
    plate : PlateModel, optional
        Sensor and magnet positions of the plane maps; default ``PlateModel()``.
    fs : float, optional
        Sample rate f_s of the readings, Hz (for the notch); default 32000.

    Attributes
    ----------
    note : str
        The last change of the sensor selection, if any.
    notch : LinearFilter or None
        The notch on the four raw channels (None when disabled).
    started : bool
        False until the first block (or :meth:`reset`) sets the initial state.

    Raises
    ------
    ValueError
        If ``config.sensors`` is not three different sensors of 1..4.
    """

    def __init__(self, config: SensorConfig | None = None, plate: PlateModel | None = None, fs: float = 32000.0):
        self.config = config or SensorConfig()
        self.plate = plate or PlateModel()
        self.fs = float(fs)
        cfg = self.config
        plane_maps(self.plate, cfg.sensors)  # validates the selection
        self.Ymaps = np.empty((4, 3, 3))
        self.Hmaps = np.empty((4, 4, 3))
        for j in range(4):
            self.Ymaps[j], self.Hmaps[j] = plane_maps(self.plate, [s for s in (1, 2, 3, 4) if s != j + 1])
        self.limits = np.array([cfg.y_min, cfg.y_max], dtype=float)
        self.rules = np.array([cfg.hold_limit, cfg.frozen_limit, int(cfg.redundancy)], dtype=np.int64)
        self.selection = np.array([({1, 2, 3, 4} - set(cfg.sensors)).pop() - 1], dtype=np.int64)
        self.note = ""  #: the last change of the sensor selection, if any
        self.notch = notch(cfg.notch_frequency, cfg.notch_q, self.fs, channels=4) if cfg.notch_enabled else None
        self.last = np.full(4, np.nan)
        self.last_raw = np.full(4, np.nan)
        self.bad_run = np.zeros(4, dtype=np.int64)
        self.same_run = np.zeros(4, dtype=np.int64)
        self._filtered = np.zeros((0, 4, 1))
        self.started = False

    def warm(self, M: int) -> None:
        """Load (or compile) the kernel for blocks of M on a copy of this stage; the stage is unchanged.

        A node calls it before its first message, so that the first block is not slowed by it.

        Parameters
        ----------
        M : int
            Samples per block.
        """
        copy.deepcopy(self).process_block(np.full((M, 4), self.config.y_max))

    @property
    def sensors(self) -> tuple:
        """The three sensors in use (Remark 2)."""
        return tuple(s for s in (1, 2, 3, 4) if s != self.selection[0] + 1)

    def reset(self, raw0) -> None:
        """Steady state for constant raw readings (the last valid values, the notch's state).

        Parameters
        ----------
        raw0 : array_like, shape (4,)
            Raw readings of sensors 1..4, m.
        """
        raw0 = np.asarray(raw0, dtype=float)
        self.started = True
        self.last[:] = raw0
        self.bad_run[:] = 0
        self.same_run[:] = 0
        if self.notch is not None:
            self.notch.reset(raw0.reshape(4, 1))

    def checkpoint(self) -> SensorState:
        """The stage's state as one record (copies): :meth:`restore` returns to it.

        Returns
        -------
        SensorState
        """
        return SensorState(self.started, self.last.copy(), self.last_raw.copy(), self.bad_run.copy(),
                           self.same_run.copy(), self.selection.copy(),
                           np.zeros((4, 0)) if self.notch is None else self.notch.state.copy(), self.note)

    def restore(self, record: SensorState) -> None:
        """Return to a :meth:`checkpoint` of a stage with the same configuration.

        Parameters
        ----------
        record : SensorState
        """
        self.started = bool(record.started)
        for name in ("last", "last_raw", "bad_run", "same_run", "selection"):
            getattr(self, name)[:] = getattr(record, name)
        if self.notch is not None:
            self.notch.state[:] = record.notch
        self.note = record.note

    def restart(self) -> None:
        """Start again as at the first block (after a gap in the stream); the sensor selection stays.

        The next block sets the filters' state from its first readings, so the filters do not see a jump.
        """
        self.started = False

    def kernel_args(self, M: int) -> tuple:
        """The state, constants and scratch space :func:`condition_block` takes after ``raw``.

        Parameters
        ----------
        M : int
            Samples per block (the size of the scratch space).

        Returns
        -------
        tuple
            ``(limits, rules, last, last_raw, bad_run, same_run, selection, notch_on, nA, nB, nC, nD, nx,
            Ymaps, Hmaps, filtered, scratch)``: the stage's own arrays, which the kernel updates in place.
        """
        n = self.notch
        notch_args = (1, *n.kernel_args()) if n is not None else \
            (0, np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.zeros((1, 1)), np.zeros((4, 0)))
        if self._filtered.shape[0] != M:
            self._filtered = np.zeros((M, 4, 1))
        return (self.limits, self.rules, self.last, self.last_raw, self.bad_run, self.same_run, self.selection,
                *notch_args, self.Ymaps, self.Hmaps, self._filtered, np.zeros(2) if n is None else n.scratch)

    def process_block(self, raw) -> Conditioned:
        """Condition a block of raw readings (kernel :func:`condition_block`).

        The first block also sets the initial state (:meth:`reset` at its first readings, y_max for a
        non-finite one).

        Parameters
        ----------
        raw : array_like, shape (M, 4)
            Raw readings of sensors 1..4, m (copied; not changed).

        Returns
        -------
        Conditioned
            y, h, the invalid samples per sensor, and whether the block is valid (with the reason).

        Raises
        ------
        ValueError
            If `raw` does not have shape (M, 4).
        """
        raw = np.array(raw, dtype=float, order="C")
        if raw.ndim != 2 or raw.shape[1] != 4:
            raise ValueError(f"raw readings must have shape (M, 4), got {raw.shape}")
        if not self.started:
            self.reset(np.where(np.isfinite(raw[0]), raw[0], self.config.y_max))
            self.last_raw[:] = raw[0]
        M = raw.shape[0]
        y, h = np.empty((M, 3)), np.empty((M, 4))
        invalid, frozen, failed = (np.zeros(4, dtype=np.int64) for _ in range(3))
        before = self.sensors
        status = condition_block(raw, *self.kernel_args(M), y, h, invalid, frozen, failed)
        reason = ""
        if status != OK:
            what = ", ".join(f"{s} ({'frozen' if frozen[s - 1] else 'NaN, Inf or out of range'})"
                             for s in before if failed[s - 1])
            if status == SWITCHED:
                self.note = f"sensor {what} invalid: switched to sensors {', '.join(map(str, self.sensors))}"
                reason = self.note
            else:
                reason = f"sensor(s) {what} invalid"
        return Conditioned(y=y, h=h, invalid=invalid, valid=status != INVALID, reason=reason)


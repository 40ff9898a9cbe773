"""Sensor conditioning: raw gap readings -> controlled outputs y and air gaps h.

Per block of M raw samples of the four sensors: range, NaN/Inf and frozen-value
checks (an invalid sample is replaced by the sensor's last valid value and
counted; a used sensor invalid for ``hold_limit`` samples is replaced by the
fourth, redundant sensor (Remark 2), or the block is flagged invalid), the
notch filter at the plate's bending mode (Sec. 4.2, Fig. 10), the selection of
three sensors (Remark 2) and the plane geometry (3): the outputs are the plane
evaluated at sensors 1, 2, 3 (y, the controlled outputs) and at the four
magnets (h). With sensors (1, 2, 3) selected this is exactly the gap map (4).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .filters import notch
from .model import PlateModel


def plane_maps(plate: PlateModel, sensors=(1, 2, 3)):
    """Matrices (Y, H) with y_123 = Y y_S and h = H y_S for the selected sensors S, eq. (3)/(4)."""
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
    """Conditioning settings (SI units)."""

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
    """A conditioned block."""

    y: np.ndarray  #: (M, 3) controlled outputs at sensors 1..3 (notched), m
    h: np.ndarray  #: (M, 4) air gaps at the magnets, m
    invalid: np.ndarray  #: (4,) invalid raw samples per sensor in this block
    valid: bool  #: False when a used sensor has been invalid for hold_limit samples or more
    reason: str = ""


class SensorConditioning:
    """The sensor stage."""

    def __init__(self, config: SensorConfig | None = None, plate: PlateModel | None = None, fs: float = 32000.0):
        self.config = config or SensorConfig()
        self.plate = plate or PlateModel()
        self.fs = float(fs)
        self._select(self.config.sensors)
        self.note = ""  #: the last change of the sensor selection, if any
        self._notch = notch(self.config.notch_frequency, self.config.notch_q, self.fs, channels=4) \
            if self.config.notch_enabled else None
        self._last = np.full(4, np.nan)
        self._bad_run = np.zeros(4, dtype=int)
        self._same_run = np.zeros(4, dtype=int)  # samples each reading has not changed
        self._last_raw = np.full(4, np.nan)
        self.started = False

    def reset(self, raw0) -> None:
        """Steady state for constant raw readings raw0 (4,), m."""
        raw0 = np.asarray(raw0, dtype=float)
        self.started = True
        self._last = raw0.copy()
        self._bad_run[:] = 0
        self._same_run[:] = 0
        if self._notch is not None:
            self._notch.reset(raw0.reshape(4, 1))

    def _select(self, sensors) -> None:
        self.sensors = tuple(sensors)
        self._Y, self._H = plane_maps(self.plate, self.sensors)
        self._used = np.array([s - 1 for s in self.sensors])

    def _frozen(self, raw: np.ndarray) -> np.ndarray:
        """(4,) bool: the sensor's reading has not changed for frozen_limit samples while another
        sensor's has (a still plate with noise-free sensors freezes all four: that is no fault)."""
        prev = np.vstack([self._last_raw[None], raw])
        same = prev[1:] == prev[:-1]  # (M, 4); NaN != NaN: a NaN sensor is caught by the range test
        changed = ~same
        M = raw.shape[0]
        last_change = np.where(changed.any(axis=0), M - 1 - np.argmax(changed[::-1], axis=0), -1)
        self._same_run = np.where(last_change < 0, self._same_run + M, M - 1 - last_change)
        self._last_raw = raw[-1].copy()
        limit = self.config.frozen_limit
        if limit <= 0:
            return np.zeros(4, dtype=bool)
        frozen = self._same_run >= limit
        return frozen if not frozen.all() else np.zeros(4, dtype=bool)

    def process_block(self, raw) -> Conditioned:
        """Condition raw readings (M, 4) in m; the first block also sets the filters' initial state."""
        raw = np.array(raw, dtype=float)
        cfg = self.config
        if not self.started:
            self.reset(np.where(np.isfinite(raw[0]), raw[0], cfg.y_max))
            self._last_raw = raw[0].copy()
        bad = ~((raw >= cfg.y_min) & (raw <= cfg.y_max))  # NaN and Inf fail the test too
        frozen = self._frozen(raw)
        bad[:, frozen] = True
        invalid = bad.sum(axis=0)
        if bad.any():
            for n in range(raw.shape[0]):  # hold the last valid value
                row_bad = bad[n]
                raw[n, row_bad] = self._last[row_bad]
                self._last[~row_bad] = raw[n, ~row_bad]
                self._bad_run = np.where(row_bad, self._bad_run + 1, 0)
        else:
            self._last = raw[-1].copy()
            self._bad_run[:] = 0
        reason = ""
        valid = True
        stuck = self._bad_run[self._used] >= cfg.hold_limit
        if np.any(stuck):
            spare = [s for s in range(1, 5) if s not in self.sensors and self._bad_run[s - 1] == 0]
            failed = [s for s, x in zip(self.sensors, stuck) if x]
            what = ", ".join(f"{s} ({'frozen' if frozen[s - 1] else 'NaN, Inf or out of range'})" for s in failed)
            if cfg.redundancy and len(failed) == 1 and spare:
                self._select(sorted(set(self.sensors) - set(failed) | {spare[0]}))  # Remark 2
                self.note = f"sensor {what} invalid: switched to sensors {', '.join(map(str, self.sensors))}"
                reason = self.note
            else:
                valid = False
                reason = f"sensor(s) {what} invalid"
        filtered = raw if self._notch is None else self._notch.process_block(raw[:, :, None])[:, :, 0]
        sel = filtered[:, self._used]
        return Conditioned(y=sel @ self._Y.T, h=sel @ self._H.T, invalid=invalid, valid=valid, reason=reason)

"""Sensor conditioning: raw gap readings -> controlled outputs y and air gaps h.

Per block of M raw samples of the four sensors: range and NaN checks (an
invalid sample is replaced by the sensor's last valid value and counted), the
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
        self._Y, self._H = plane_maps(self.plate, self.config.sensors)
        self._used = np.array([s - 1 for s in self.config.sensors])
        self._notch = notch(self.config.notch_frequency, self.config.notch_q, self.fs, channels=4) \
            if self.config.notch_enabled else None
        self._last = np.full(4, np.nan)
        self._bad_run = np.zeros(4, dtype=int)
        self.started = False

    def reset(self, raw0) -> None:
        """Steady state for constant raw readings raw0 (4,), m."""
        raw0 = np.asarray(raw0, dtype=float)
        self.started = True
        self._last = raw0.copy()
        self._bad_run[:] = 0
        if self._notch is not None:
            self._notch.reset(raw0.reshape(4, 1))

    def process_block(self, raw) -> Conditioned:
        """Condition raw readings (M, 4) in m; the first block also sets the filters' initial state."""
        raw = np.array(raw, dtype=float)
        if not self.started:
            self.reset(np.where(np.isfinite(raw[0]), raw[0], self.config.y_max))
        cfg = self.config
        if raw.size and cfg.y_min <= raw.min() and raw.max() <= cfg.y_max:  # all valid (NaN fails the tests)
            self._last = raw[-1].copy()
            self._bad_run[:] = 0
            filtered = raw if self._notch is None else self._notch.process_block(raw[:, :, None])[:, :, 0]
            sel = filtered[:, self._used]
            return Conditioned(y=sel @ self._Y.T, h=sel @ self._H.T, invalid=np.zeros(raw.shape[1], dtype=int),
                               valid=True)
        bad = ~np.isfinite(raw) | (raw < cfg.y_min) | (raw > cfg.y_max)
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
        if np.any(stuck) or np.any(~np.isfinite(self._last[self._used])):
            valid = False
            reason = "sensor(s) " + ", ".join(str(s) for s, x in zip(cfg.sensors, stuck) if x) + " invalid"
        filtered = raw if self._notch is None else self._notch.process_block(raw[:, :, None])[:, :, 0]
        sel = filtered[:, self._used]
        return Conditioned(y=sel @ self._Y.T, h=sel @ self._H.T, invalid=invalid, valid=valid, reason=reason)

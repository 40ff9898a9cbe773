"""Current allocation: from a law's input to the four coil currents, and back.

Forward (Sec. 3.1, 3.2): v -> forces by the pseudo-inverse V = B^+ P (11);
F~ -> forces by F_d,k = F~_k and the F_d4 rule (18); u and i likewise with (18)
applied to u and i. Forces -> currents by the inverse of (2),
i_j = d_j(h_j) sqrt(F_j) (12); u -> currents by i_j = sqrt(u_j) h_j (Sec. 3.2.3).
Limits of the test bed (Sec. 4): gaps clamped to 0.8-5.5 mm before use,
currents to 0-8 A, negative forces (or u, i) to 0. Every clamp is reported.

Backward: from the currents actually commanded (after the limits) the
allocator reconstructs what each input choice v, F~, u, i would have been, so
that the estimators of all five laws run on the applied inputs and any law can
take over without a bump.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .model import ControllerModel

#: The four input choices of Sec. 3, in a fixed order used by every array below.
INPUT_KINDS = ("v", "F", "u", "i")


@dataclass(frozen=True)
class AllocatorConfig:
    """Limits and the over-actuation rule; SI units."""

    h_min: float = 0.8e-3  #: smallest air gap used for allocation, m
    h_max: float = 5.5e-3  #: largest air gap used for allocation, m
    i_max: float = 8.0  #: largest coil current, A
    a: tuple = (0.0, 0.5, 0.5)  #: weights a_k of the F_d4 rule (18), sum 1, a_k >= 0

    def __post_init__(self):
        a = np.asarray(self.a, dtype=float)
        if a.shape != (3,) or np.any(a < 0) or not np.isclose(a.sum(), 1.0):
            raise ValueError(f"allocator: a must be 3 non-negative weights summing to 1, got {self.a}")
        if not (0 < self.h_min < self.h_max):
            raise ValueError("allocator: need 0 < h_min < h_max")
        if not self.i_max > 0:
            raise ValueError("allocator: i_max must be positive")


@dataclass
class Allocation:
    """One allocation result."""

    currents: np.ndarray  #: commanded currents i_1..i_4 after limits, A
    saturated: np.ndarray  #: per magnet: True where a limit changed the command
    h: np.ndarray  #: gaps used (after clamping), m
    applied: np.ndarray = field(default=None)  #: (4, 3) applied inputs, rows in INPUT_KINDS order


class Allocator:
    """The allocation stage: law input + gaps -> currents (+ the applied inputs)."""

    def __init__(self, model: ControllerModel | None = None, config: AllocatorConfig | None = None):
        self.model = model or ControllerModel()
        self.config = config or AllocatorConfig()
        self._V = self.model.plate.V
        self._M = self.model.plate.input_matrix  # P^-1 B of (5)
        self._a = (None, None)  # (config, its a as an array)

    def _fourth(self, x3: np.ndarray) -> np.ndarray:
        """Eq. (18): x_4 = sum a_k x_k, appended to x_1..x_3."""
        cfg, a = self._a
        if cfg is not self.config:
            cfg, a = self._a = (self.config, np.array(self.config.a, dtype=float))
        out = np.empty(4)
        out[:3] = x3
        out[3] = np.dot(a, x3)
        return out

    def step(self, kind: str, values, h) -> Allocation:
        """Allocate the input `values` (3,) of input choice `kind` at gaps `h` (4,) in m."""
        values = np.asarray(values, dtype=float)
        cfg = self.config
        h_raw = np.asarray(h, dtype=float)
        h_c = np.clip(np.where(np.isfinite(h_raw), h_raw, cfg.h_max), cfg.h_min, cfg.h_max)
        if kind == "v":
            raw = self._V @ values  # (11)
            i_des = self.model.magnets.current(raw, h_c)  # (12)
        elif kind == "F":
            raw = self._fourth(values)  # (18)
            i_des = self.model.magnets.current(raw, h_c)  # (12)
        elif kind == "u":
            raw = self._fourth(values)
            i_des = np.sqrt(np.maximum(raw, 0.0)) * h_c  # i = sqrt(u) h, Sec. 3.2.3
        elif kind == "i":
            raw = self._fourth(values)
            i_des = np.maximum(raw, 0.0)
        else:
            raise ValueError(f"allocator: unknown input kind {kind!r}; expected one of {INPUT_KINDS}")
        finite = np.isfinite(i_des)
        i_cmd = np.clip(np.where(finite, i_des, 0.0), 0.0, cfg.i_max)
        saturated = (raw < 0) | ~finite | (i_des > cfg.i_max)
        return Allocation(currents=i_cmd, saturated=saturated, h=h_c, applied=self.applied_inputs(i_cmd, h_c))

    def applied_inputs(self, currents, h_c) -> np.ndarray:
        """(4, 3): the inputs v, F~, u, i that the currents realise at gaps h_c (model inverse)."""
        F = self.model.magnets.force(currents, h_c)  # (2)
        out = np.empty((4, 3))
        out[0] = self._M @ F  # v = P^-1 B f, (5)
        out[1] = F[:3]
        out[2] = (currents[:3] / h_c[:3]) ** 2
        out[3] = currents[:3]
        return out

    def rest(self, h) -> Allocation:
        """Zero currents (plate on its screws)."""
        h_c = np.clip(np.asarray(h, dtype=float), self.config.h_min, self.config.h_max)
        z = np.zeros(4)
        return Allocation(currents=z, saturated=np.zeros(4, bool), h=h_c, applied=self.applied_inputs(z, h_c))

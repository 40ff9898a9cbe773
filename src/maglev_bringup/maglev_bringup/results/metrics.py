"""The paper's quality gauges (Sec. 4.3.1, Table 3) on recorded or simulated runs.

All inputs are arrays over control steps: t (n,), e_hat (n, 3) = y_hat - y_r
in m, saturated (n, 4). RMS and maxima are taken over the scenario's
evaluation window.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

#: Bound on |e_hat| that counts as a lost plate, m (half the 0.8-5.5 mm range).
LOST_BOUND = 1.5e-3


@dataclass
class RunMetrics:
    """The metrics of one run (Sec. 4.3.1, Table 3), per channel y_1..y_3 where a list."""

    rms_um: list  #: RMS of e_hat_k over the evaluation window, um
    max_abs_um: list  #: max |e_hat_k| over the window, um
    recovery_ms: float | None  #: time after the first fault until |e_hat| stays below the band, ms
    saturation_ms: float  #: time with any current limited in the window, ms
    stable: bool  #: finite, bounded error and never landed

    def to_dict(self) -> dict:
        return asdict(self)

    def summary(self, title: str) -> str:
        """The readable report of a run (maglev sim, experiment and analyze print it)."""
        lines = [f"{title}: {'stable' if self.stable else 'NOT STABLE'}",
                 "  RMS e_hat [um]:  " + "  ".join(f"y{k + 1} {v:8.2f}" for k, v in enumerate(self.rms_um)),
                 "  max |e_hat| [um]:" + "  ".join(f"y{k + 1} {v:8.2f}" for k, v in enumerate(self.max_abs_um))]
        if self.recovery_ms is not None:
            lines.append(f"  recovery after the fault: {self.recovery_ms:.1f} ms")
        lines.append(f"  saturation: {self.saturation_ms:.1f} ms")
        return "\n".join(lines)


def window(t, start: float, end: float) -> np.ndarray:
    """The steps of times t (s) inside [start, end], as a boolean mask."""
    t = np.asarray(t)
    return (t >= start) & (t <= end)


def rms(e) -> np.ndarray:
    """RMS over steps (axis 0) of e, per channel."""
    return np.sqrt(np.mean(np.square(e), axis=0))


def recovery_time(t, e_hat, t_fault: float, band: float = 10e-6) -> float | None:
    """Time (s) from t_fault until every |e_hat_k| stays within `band` to the end; None if never."""
    t = np.asarray(t)
    after = t >= t_fault
    outside = np.any(np.abs(np.asarray(e_hat)[after]) > band, axis=1)
    if not np.any(after):
        return None
    if outside[-1]:
        return None
    idx = np.nonzero(outside)[0]
    t_after = t[after]
    return float((t_after[idx[-1] + 1] if idx.size else t_after[0]) - t_fault)


def evaluate(t, e_hat, saturated, evaluation: tuple, fault_time: float | None = None, laws=None,
             band: float = 10e-6) -> RunMetrics:
    """The metrics of per-step arrays t (s), e_hat (m), saturated over the window `evaluation` (s, s).

    fault_time (s): recovery is measured from it; laws: the law per step ("land" makes the run
    not stable); band: |e_hat| that counts as recovered, m.
    """
    t = np.asarray(t, dtype=float)
    e_hat = np.asarray(e_hat, dtype=float)
    w = window(t, *evaluation)
    ew = e_hat[w]
    finite = bool(np.all(np.isfinite(e_hat[t <= evaluation[1]])))
    landed = laws is not None and any(law == "land" for law in np.asarray(laws)[w])
    stable = finite and not landed and bool(np.all(np.abs(ew) < LOST_BOUND))
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    sat = np.asarray(saturated, dtype=bool)[w]
    rec = None
    if fault_time is not None and finite:
        r = recovery_time(t[t <= evaluation[1]], e_hat[t <= evaluation[1]], fault_time, band)
        rec = None if r is None else r * 1e3
    return RunMetrics(rms_um=[float(x) for x in rms(ew) * 1e6] if finite else [float("nan")] * 3,
                      max_abs_um=[float(x) for x in np.max(np.abs(ew), axis=0) * 1e6] if finite else [float("nan")] * 3,
                      recovery_ms=rec, saturation_ms=float(np.any(sat, axis=1).sum() * dt * 1e3), stable=stable)


def evaluate_log(log, scenario) -> RunMetrics:
    """The metrics of an in-process simulation log (offline.simulation.Log) of `scenario`."""
    a = log.arrays()
    return evaluate(a["t"], a["e_hat"], a["saturated"], scenario.evaluation, scenario.fault_time, a["law"])

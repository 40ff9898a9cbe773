"""The paper's quality gauges (Sec. 4.3.1, Table 3) on recorded or simulated runs.

All inputs are arrays over control steps: t (n,), e_hat (n, 3) = y_hat - y_r
in m, saturated (n, 4). RMS and maxima are taken over the scenario's
evaluation window.

The verdict ``stable`` is a tracking-quality criterion, the same for ``maglev sim``, the experiments
through the graph, the suite and the report. A run is stable when, over its evaluation window,

* every e_hat is finite and no step landed the plate (the controller's last resort),
* |e_hat| stays below LOST_BOUND (1.5 mm, half the usable 0.8-5.5 mm range), and
* the error has settled or is dying out: the RMS of each e_hat over the window's last SETTLE_S (0.1 s)
  is at most SETTLE_RMS (10 um, the band of the recovery time), or at most DECAY (half) of its RMS over
  the whole window.

A limit cycle (an oscillation that keeps its size to the window's end) therefore counts as not stable,
however bounded it is; a fault's transient that is still dying out at the end does not. ``verdict`` says
which condition failed.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

#: Bound on |e_hat| that counts as a lost plate, m (half the 0.8-5.5 mm range).
LOST_BOUND = 1.5e-3
#: The end of the evaluation window over which the tracking must have settled, s.
SETTLE_S = 0.1
#: Largest RMS of each e_hat over that end that counts as settled, m (the recovery band).
SETTLE_RMS = 10e-6
#: An error whose RMS over that end is at most this share of its RMS over the window is dying out.
DECAY = 0.5


@dataclass
class RunMetrics:
    """The metrics of one run (Sec. 4.3.1, Table 3), per channel y_1..y_3 where a list."""

    rms_um: list  #: RMS of e_hat_k over the evaluation window, um
    max_abs_um: list  #: max |e_hat_k| over the window, um
    recovery_ms: float | None  #: time after the first fault until |e_hat| stays below the band, ms
    saturation_ms: float  #: time with any current limited in the window, ms
    stable: bool  #: the verdict of the module docstring
    verdict: str = "stable"  #: "stable", or which condition failed

    def to_dict(self) -> dict:
        return asdict(self)

    def summary(self, title: str) -> str:
        """The readable report of a run (maglev sim, experiment and analyze print it)."""
        lines = [f"{title}: {'stable' if self.stable else 'NOT STABLE: ' + self.verdict}",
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


def verdict(t, e_hat, evaluation: tuple, laws=None) -> str:
    """The verdict of the module docstring: "stable", or the condition that failed."""
    w = window(t, *evaluation)
    ew = e_hat[w]
    if not np.all(np.isfinite(e_hat[t <= evaluation[1]])):
        return "non-finite error"
    if laws is not None and any(law == "land" for law in np.asarray(laws)[w]):
        return "landed"
    if not np.all(np.abs(ew) < LOST_BOUND):
        return f"lost: |e_hat| reached {np.max(np.abs(ew)) * 1e6:.0f} um (bound {LOST_BOUND * 1e6:.0f} um)"
    end = e_hat[window(t, evaluation[1] - SETTLE_S, evaluation[1])]
    if end.size:
        last, whole = rms(end), rms(ew)
        k = int(np.argmax(last / np.maximum(SETTLE_RMS, DECAY * whole)))
        if last[k] > max(SETTLE_RMS, DECAY * whole[k]):
            return (f"not settled: RMS of e_hat_{k + 1} over the last {SETTLE_S * 1e3:.0f} ms {last[k] * 1e6:.1f} um, "
                    f"over the window {whole[k] * 1e6:.1f} um (settled: <= {SETTLE_RMS * 1e6:.0f} um or <= "
                    f"{DECAY:g} x the window's)")
    return "stable"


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
    why = verdict(t, e_hat, evaluation, laws)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    sat = np.asarray(saturated, dtype=bool)[w]
    rec = None
    if fault_time is not None and finite:
        r = recovery_time(t[t <= evaluation[1]], e_hat[t <= evaluation[1]], fault_time, band)
        rec = None if r is None else r * 1e3
    return RunMetrics(rms_um=[float(x) for x in rms(ew) * 1e6] if finite else [float("nan")] * 3,
                      max_abs_um=[float(x) for x in np.max(np.abs(ew), axis=0) * 1e6] if finite else [float("nan")] * 3,
                      recovery_ms=rec, saturation_ms=float(np.any(sat, axis=1).sum() * dt * 1e3),
                      stable=why == "stable", verdict=why)


def evaluate_log(log, scenario) -> RunMetrics:
    """The metrics of an in-process simulation log (offline.simulation.Log) of `scenario`."""
    a = log.arrays()
    return evaluate(a["t"], a["e_hat"], a["saturated"], scenario.evaluation, scenario.fault_time, a["law"])

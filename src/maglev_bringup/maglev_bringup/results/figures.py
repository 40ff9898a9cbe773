"""The figures of Section 4 (Figs. 11-15) and the currents, as PNG files, from run dicts.

Pure functions on the run dicts of :mod:`maglev_bringup.results.runs` (from a bag
or from the in-process simulator; SI units inside: s, m, A, m/s^2). Units are
converted at the axes only: gaps in mm, errors in um, currents in A,
disturbance estimates in m/s^2, time in s. matplotlib's object API with the
Agg canvas is used (no pyplot, no global backend, no rclpy), so the module
works headless and in worker processes.

Runs are grouped as {experiment: {law: run}} (:func:`group_runs` also takes a
list of runs or {law: run}). Each figure needs certain experiments; a figure
whose experiment is not among the runs is skipped and reported as missing with
the reason (:class:`FigureResult`.missing; the figure functions raise
:class:`~maglev_bringup.errors.FigureMissing`).

=========================  ===================================  ==========================================
file                       experiment (preferred law)           content
=========================  ===================================  ==========================================
fig11_tracking.png         vertical (mfc_v, law (14))           y, y_hat, y_r, delay-compensated y; errors
fig12_tilt.png             tilt (mfc_F, law (17))               y, y_r; e, e_hat; f_hat
fig13_faults.png           actuator_*, sensor_step (all laws)   e_hat after the fault, every law
fig14_disturbance.png      actuator_additive (all laws)         f_hat after the actuator fault
fig15_sensor_fault.png     sensor_step (all laws)               e_hat and f_hat after the sensor fault
currents_saturation.png    every run                            commanded currents, saturated intervals
=========================  ===================================  ==========================================
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from maglev_control.laws import LAW_SPECS, LAWS

from .. import config as configuration
from ..errors import FigureMissing
from .runs import differentiator_delay, metrics_of

if TYPE_CHECKING:
    from matplotlib.figure import Figure

MM, UM = 1e3, 1e6  #: m -> mm, m -> um (at the axes only)
#: Experiments in the order of Section 4 (the rows of Table 3 after lift_off).
EXPERIMENTS = ("lift_off", "vertical", "tilt", "actuator_additive", "actuator_multiplicative", "sensor_step",
               "switching")
FAULT_EXPERIMENTS = ("actuator_additive", "actuator_multiplicative", "sensor_step")
FAULT_TITLES = {"actuator_additive": "additive fault i_1 (+0.4 A)",
                "actuator_multiplicative": "multiplicative fault (1 + 0.4) i_1",
                "sensor_step": "sensor fault y_1 (+0.2 mm)"}


def law_labels(specs=LAW_SPECS) -> dict:
    """{law: label} of a table of laws (maglev_control.laws.LawSpec.label)."""
    return {s.name: s.label for s in specs}


def law_styles(specs=LAW_SPECS) -> dict:
    """{law: matplotlib line style} of a table of laws (maglev_control.laws.LawSpec.style)."""
    return {s.name: dict(s.style) for s in specs}


LAW_LABELS = law_labels()  #: each law's label in legends and captions (from the table of laws)
LAW_STYLE = law_styles()  #: each law's line style (from the table of laws)
DPI = 110


def _figure(**kw) -> Figure:
    """A matplotlib Figure on the Agg canvas (no pyplot, no global backend)."""
    from matplotlib.figure import Figure  # here, not at import: matplotlib takes seconds to import
    return Figure(**kw)


@dataclass
class FigureResult:
    name: str  #: file name, e.g. fig11_tracking.png
    title: str
    path: Path | None = None  #: written file (None: skipped)
    caption: str = ""
    missing: str | None = None  #: why the figure was skipped


# ---------------------------------------------------------------- runs


def group_runs(runs) -> dict:
    """{experiment: {law: run}} from a list of runs, {law: run} or {experiment: {law: run}}.

    A run's experiment and law are read from run["info"]; ordered as Section 4 and LAWS.
    """
    if isinstance(runs, dict):
        values = list(runs.values())
        if values and all(isinstance(v, dict) and "t" not in v for v in values):  # already nested
            flat = [r for row in values for r in row.values()]
        else:
            flat = values
    else:
        flat = list(runs)
    grouped: dict = {}
    for run in flat:
        info = run["info"]
        grouped.setdefault(info["experiment"], {})[info["law"]] = run
    order = {e: i for i, e in enumerate(EXPERIMENTS)}
    return {e: {law: grouped[e][law] for law in sorted(grouped[e], key=_law_key)}
            for e in sorted(grouped, key=lambda e: (order.get(e, len(order)), e))}


def _law_key(law: str):
    return (LAWS.index(law), law) if law in LAWS else (len(LAWS), law)


@lru_cache(maxsize=1)
def _defaults() -> tuple[float, float]:
    """(differentiator delay s, current limit A) of the package's configuration."""
    cfg = configuration.load()
    return differentiator_delay(cfg), float(cfg["allocator"].get("i_max", 8.0))


def delay_of(run: dict) -> float:
    """The differentiator delay delta_t of a run (recorded, else the configuration's), s."""
    d = run.get("delay")
    return float(d) if d is not None and np.isfinite(d) else _defaults()[0]


def _pick(row: dict, preferred: str) -> str:
    return preferred if preferred in row else next(iter(row))


def _window(run: dict, start: float, end: float) -> np.ndarray:
    t = run["t"]
    return (t >= start) & (t <= end)


def _fault_time(run: dict) -> float:
    ft = run["info"].get("fault_time")
    return float(ft) if ft is not None else float(run["info"]["evaluation"][0])


def _need(runs: dict, experiment: str) -> dict:
    if experiment not in runs or not runs[experiment]:
        raise FigureMissing(f"needs a run of '{experiment}' (none among the runs)")
    return runs[experiment]


def _rms(x) -> np.ndarray:
    return np.sqrt(np.nanmean(np.square(x), axis=0))


def _legend_once(ax, **kw) -> None:
    ax.legend(fontsize=7, loc=kw.pop("loc", "best"), **kw)


def _stable(run: dict) -> bool:
    """The run's metrics call it stable (metrics.evaluate: bounded, finite, never landed)."""
    return metrics_of(run).stable


def _style(law: str, stable: bool) -> dict:
    """Line label and style of a law; an unstable run is drawn faint and named so."""
    kw = dict(LAW_STYLE.get(law, {}), lw=0.9, label=LAW_LABELS.get(law, law))
    if not stable:
        kw.update(alpha=0.25, lw=0.5, zorder=0, label=kw["label"] + " (not stable)")
    return kw


class _Limits:
    """y-limits from the stable runs' data alone: an unstable run (mm of error) would flatten the others."""

    def __init__(self):
        self.data: dict = {}

    def add(self, ax, y, stable: bool) -> None:
        y = np.asarray(y, dtype=float)
        if stable and np.isfinite(y).any():
            self.data.setdefault(ax, []).append(y[np.isfinite(y)])

    def apply(self) -> None:
        for ax, ys in self.data.items():
            y = np.concatenate(ys)
            lo, hi = float(y.min()), float(y.max())
            pad = 0.08 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.1
            ax.set_ylim(lo - pad, hi + pad)


def _laws_text(row: dict) -> str:
    return ", ".join(LAW_LABELS.get(law, law) for law in row)


# ---------------------------------------------------------------- Fig. 11


def delay_compensated(run: dict, delay: float | None = None) -> np.ndarray:
    """The measurement delayed by the differentiator delay, y_bar(t) = y(t - delta) (n, 3), m.

    The law drives y_hat (which lags y by delta) onto y_r, so y runs ahead of y_r
    by delta; y_bar is the measurement on the reference's time base (Fig. 11).
    delay: delta in s (default :func:`delay_of`). Linear interpolation between
    control steps; before t_0 + delta the first sample is held.
    """
    delta = delay_of(run) if delay is None else float(delay)
    t = run["t"]
    return np.column_stack([np.interp(t - delta, t, run["y"][:, k]) for k in range(run["y"].shape[1])])


def _zoom(ax, t, w, series, k: int, y_r_k, half: float = 0.015) -> None:
    """An inset of +-half s around the reference's steepest point in window w: the lead of y is visible."""
    idx = np.nonzero(w)[0]
    if idx.size < 3:
        return
    i = idx[np.argmax(np.abs(np.gradient(y_r_k[idx])))]
    z = w & (np.abs(t - t[i]) <= half)
    ins = ax.inset_axes([0.3, 0.06, 0.38, 0.4])
    for x, color, ls in series:
        ins.plot(t[z], x[z, k] * MM, color=color, ls=ls, lw=1)
    ins.set_title(f"zoom ±{half * 1e3:.0f} ms", fontsize=7)
    ins.tick_params(labelsize=6)
    ins.grid(alpha=0.3)


def fig11_tracking(runs: dict) -> tuple[Figure, str]:
    """Fig. 11: tracking of the vertical motion, measured vs filtered vs reference, with delay compensation."""
    row = _need(runs, "vertical")
    law = _pick(row, "mfc_v")
    run = row[law]
    if "y" not in run:
        raise FigureMissing("the vertical run has no measurement y (record /maglev/estimator/estimates)")
    delta = delay_of(run)
    t0, t1 = run["info"]["evaluation"]
    w = _window(run, t0 - 0.1, t1)
    t = run["t"]
    y_bar = delay_compensated(run, delta)
    y, y_hat, y_r = run["y"], run["y_hat"], run["y_r"]
    fig = _figure(figsize=(13, 6.5), layout="constrained")
    axes = fig.subplots(2, 3, sharex=True)
    for k in range(3):
        a = axes[0, k]
        a.plot(t[w], y[w, k] * MM, color="tab:green", lw=1, label=f"measured $y_{k + 1}$")
        a.plot(t[w], y_hat[w, k] * MM, color="tab:orange", lw=1, label=f"filtered $\\hat y_{k + 1}$")
        a.plot(t[w], y_bar[w, k] * MM, color="tab:blue", lw=1, label=f"$\\bar y_{k + 1}(t) = y_{k + 1}(t-\\delta)$")
        a.plot(t[w], y_r[w, k] * MM, color="tab:red", ls="--", lw=1.2, label=f"reference $y_{{r,{k + 1}}}$")
        a.set_ylabel(f"$y_{k + 1}$ in mm")
        a.set_title(f"sensor {k + 1}")
        _zoom(a, t, w, [(y, "tab:green", "-"), (y_hat, "tab:orange", "-"), (y_bar, "tab:blue", "-"),
                        (y_r, "tab:red", "--")], k, y_r[:, k])
        b = axes[1, k]
        n = k + 1
        b.plot(t[w], (y[w, k] - y_r[w, k]) * UM, color="tab:green", lw=0.8, label=f"$e_{n} = y - y_r$")
        b.plot(t[w], (y_bar[w, k] - y_r[w, k]) * UM, color="tab:blue", lw=0.8,
               label=f"$\\bar e_{n} = \\bar y - y_r$")
        b.plot(t[w], (y_hat[w, k] - y_r[w, k]) * UM, color="tab:orange", lw=1,
               label=f"$\\hat e_{n} = \\hat y - y_r$")
        b.set_ylabel("error in µm")
        b.set_xlabel("t in s")
        for a_ in (a, b):
            a_.grid(alpha=0.3)
    _legend_once(axes[0, 0], loc="upper left")
    _legend_once(axes[1, 0], loc="lower left")
    fig.suptitle(f"Fig. 11: trajectory tracking, vertical motion, {LAW_LABELS.get(law, law)}, "
                 f"δ = {delta * 1e3:.2f} ms")
    ev = _window(run, t0, t1)

    def rms(e) -> str:
        return ", ".join(f"{v:.1f}" for v in _rms(e[ev]) * UM)

    text = (f"Trajectory tracking of the vertical motion 2 → 5 → 2 mm with {LAW_LABELS.get(law, law)}. "
            f"Top: measured y_k (green), filtered ŷ_k (orange, the differentiator output the law uses), "
            f"reference y_r,k (red, dashed), in mm; bottom: errors in µm. The law drives ŷ_k onto y_r,k, and ŷ_k "
            f"lags y_k by the known differentiator delay δ = {delta * 1e3:.2f} ms, so the measurement runs ahead "
            f"of the reference. Delay compensation: the measurement is plotted delayed by δ, ȳ_k(t) = y_k(t − δ) "
            f"(blue; the same as advancing the reference by δ), which lies on the reference, and ē_k = ȳ_k − y_r,k "
            f"follows ê_k up to noise. RMS over the evaluation window {t0:g}-{t1:g} s (y_1, y_2, y_3), µm: "
            f"e {rms(y - y_r)}; ē {rms(y_bar - y_r)}; ê {rms(y_hat - y_r)}.")
    return fig, text


# ---------------------------------------------------------------- Fig. 12


def _transitions(y_r: np.ndarray, t: np.ndarray) -> list:
    """Start and end times of the reference's transitions (where it moves), s."""
    moving = np.abs(np.diff(y_r)) > 1e-12
    edges = np.nonzero(np.diff(moving.astype(int)))[0]
    return [float(t[i + 1]) for i in edges]


def fig12_tilt(runs: dict) -> tuple[Figure, str]:
    """Fig. 12: tilting the plate; references and y, errors, f_hat estimates."""
    row = _need(runs, "tilt")
    law = _pick(row, "mfc_F")
    run = row[law]
    t0, t1 = run["info"]["evaluation"]
    w = _window(run, t0 - 0.1, t1)
    t = run["t"]
    has_y = "y" in run
    fig = _figure(figsize=(13, 8), layout="constrained")
    axes = fig.subplots(3, 3, sharex=True)
    for k in range(3):
        a, b, c = axes[:, k]
        if has_y:
            a.plot(t[w], run["y"][w, k] * MM, color="tab:green", lw=1, label=f"measured $y_{k + 1}$")
        a.plot(t[w], run["y_r"][w, k] * MM, color="tab:red", ls="--", lw=1.2, label=f"reference $y_{{r,{k + 1}}}$")
        a.set_ylabel(f"$y_{k + 1}$ in mm")
        a.set_title(f"sensor {k + 1}")
        if has_y:
            b.plot(t[w], (run["y"][w, k] - run["y_r"][w, k]) * UM, color="tab:green", lw=0.8, label=f"$e_{k + 1}$")
        b.plot(t[w], run["e_hat"][w, k] * UM, color="tab:orange", lw=1, label=f"$\\hat e_{k + 1}$")
        b.set_ylabel("error in µm")
        c.plot(t[w], run["f_hat"][w, k], color="tab:blue", lw=1, label=f"$\\hat f_{k + 1}$")
        c.set_ylabel(f"$\\hat f_{k + 1}$ in m/s²")
        c.set_xlabel("t in s")
        for edge in _transitions(run["y_r"][:, k], t):
            if t0 - 0.1 <= edge <= t1:
                for ax in (a, b, c):
                    ax.axvline(edge, color="gray", ls="--", lw=0.7)
        for ax in (a, b, c):
            ax.grid(alpha=0.3)
    for ax in axes[:, 0]:
        _legend_once(ax)
    fig.suptitle(f"Fig. 12: tilting the plate, {LAW_LABELS.get(law, law)}")
    late = _window(run, t1 - 0.05, t1)
    f_end = ", ".join(f"{v:.2f}" for v in np.nanmean(run["f_hat"][late], axis=0))
    text = (f"Tilting the plate with {LAW_LABELS.get(law, law)}: three individual references with different "
            f"transition times (dashed vertical lines: start and end of each channel's transitions). Rows: "
            f"reference y_r,k{' and measured y_k' if has_y else ''} in mm; errors "
            f"{'e_k, ' if has_y else ''}ê_k in µm; disturbance estimates f̂_k in m/s². With a decoupling law the "
            f"error of one channel stays small while the others move; the decoupling shows in f̂_k. Mean f̂_k over "
            f"the last 50 ms (k = 1, 2, 3): {f_end} m/s².")
    return fig, text


# ---------------------------------------------------------------- Fig. 13


def fig13_faults(runs: dict) -> tuple[Figure, str]:
    """Fig. 13: e_hat of every law after each fault experiment among the runs."""
    present = [e for e in FAULT_EXPERIMENTS if runs.get(e)]
    if not present:
        raise FigureMissing("needs a fault experiment run (actuator_additive, actuator_multiplicative or sensor_step)")
    fig = _figure(figsize=(13, 3.2 * len(present) + 0.6), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(present), 3, sharex="row", squeeze=False))
    notes, limits, unstable = [], _Limits(), []
    for r, e in enumerate(present):
        mins = []
        for law, run in runs[e].items():
            tf = _fault_time(run)
            w = _window(run, tf - 0.05, run["info"]["evaluation"][1])
            stable = _stable(run)
            for k in range(3):
                axes[r, k].plot(run["t"][w], run["e_hat"][w, k] * UM, **_style(law, stable))
                limits.add(axes[r, k], run["e_hat"][w, k] * UM, stable)
            after = run["t"] >= tf
            mins.append(f"{law} {np.nanmin(run['e_hat'][after, 0]) * UM:.1f}")
            if not stable:
                unstable.append(f"{e}/{law}")
        for k in range(3):
            ax = axes[r, k]
            ax.axvline(tf, color="gray", ls=":", lw=0.8)
            ax.set_title(f"{FAULT_TITLES.get(e, e)}: $\\hat e_{k + 1}$")
            ax.set_ylabel("$\\hat e$ in µm")
            ax.set_xlabel("t in s")
            ax.grid(alpha=0.3)
        _legend_once(axes[r, 0])
        notes.append(f"{e}: min ê_1 in µm: {', '.join(mins)}")
    limits.apply()
    fig.suptitle("Fig. 13: responses of the control laws to the faults")
    missing = [e for e in FAULT_EXPERIMENTS if e not in present]
    text = (f"Errors ê_k = ŷ_k − y_r,k in µm of the laws among the runs after each fault (dotted line: the "
            f"fault's onset); rows: {', '.join(present)}. " + "; ".join(notes) + "."
            + (f" Not among the runs: {', '.join(missing)}." if missing else "")
            + (f" Not stable (faint, y-axis scaled to the stable runs): {', '.join(unstable)}." if unstable else ""))
    return fig, text


# ---------------------------------------------------------------- Fig. 14


def fig14_disturbance(runs: dict) -> tuple[Figure, str]:
    """Fig. 14: f_hat of every law under the additive (else multiplicative) actuator fault."""
    e = "actuator_additive" if runs.get("actuator_additive") else "actuator_multiplicative"
    if not runs.get(e):
        raise FigureMissing("needs a run of 'actuator_additive' or 'actuator_multiplicative' (none among the runs)")
    row = runs[e]
    fig = _figure(figsize=(13, 3.8), layout="constrained")
    axes = fig.subplots(1, 3, sharex=True)
    ends, limits = [], _Limits()
    for law, run in row.items():
        tf = _fault_time(run)
        t1 = run["info"]["evaluation"][1]
        w = _window(run, tf - 0.05, t1)
        stable = _stable(run)
        for k in range(3):
            axes[k].plot(run["t"][w], run["f_hat"][w, k], **_style(law, stable))
            limits.add(axes[k], run["f_hat"][w, k], stable)
        before = _window(run, tf - 0.05, tf - 1e-9)
        late = _window(run, t1 - 0.05, t1)
        f0, f1 = np.nanmean(run["f_hat"][before], axis=0), np.nanmean(run["f_hat"][late], axis=0)
        ends.append(f"{law} " + "/".join(f"{a:.1f}→{b:.1f}" for a, b in zip(f0, f1)))
    for k, ax in enumerate(axes):
        ax.axvline(tf, color="gray", ls=":", lw=0.8)
        ax.set_title(f"$\\hat f_{k + 1}$")
        ax.set_ylabel(f"$\\hat f_{k + 1}$ in m/s²")
        ax.set_xlabel("t in s")
        ax.grid(alpha=0.3)
    _legend_once(axes[0])
    limits.apply()
    fig.suptitle(f"Fig. 14: disturbance estimates under the {FAULT_TITLES.get(e, e)}")
    text = (f"Disturbance estimates f̂_k in m/s² (MBC: g + η̂_k, dashed) under the {FAULT_TITLES.get(e, e)} "
            f"({e}), laws {_laws_text(row)}. The MBC and MFC v (14) decouple with the pseudo inverse B⁺ and split "
            f"the reaction evenly; MFC F, u, i decouple through f̂ (allocation rule F_d,4 = (F_2 + F_3)/2), so the "
            f"fault shows mainly in f̂_1. Mean f̂_k 50 ms before the fault → over the last 50 ms (k = 1/2/3): "
            + "; ".join(ends) + ".")
    return fig, text


# ---------------------------------------------------------------- Fig. 15


def fig15_sensor_fault(runs: dict) -> tuple[Figure, str]:
    """Fig. 15: e_hat and f_hat of every law after the sensor fault on y_1."""
    row = _need(runs, "sensor_step")
    fig = _figure(figsize=(13, 6.5), layout="constrained")
    axes = fig.subplots(2, 3, sharex=True)
    peaks, limits = [], _Limits()
    for law, run in row.items():
        tf = _fault_time(run)
        w = _window(run, tf - 0.02, run["info"]["evaluation"][1])
        stable = _stable(run)
        for k in range(3):
            axes[0, k].plot(run["t"][w], run["e_hat"][w, k] * UM, **_style(law, stable))
            axes[1, k].plot(run["t"][w], run["f_hat"][w, k], **_style(law, stable))
            limits.add(axes[0, k], run["e_hat"][w, k] * UM, stable)
            limits.add(axes[1, k], run["f_hat"][w, k], stable)
        before = np.nanmean(run["f_hat"][_window(run, tf - 0.02, tf - 1e-9), 0])
        after = run["t"] >= tf
        peaks.append(f"{law} {np.nanmax(np.abs(run['f_hat'][after, 0] - before)):.0f}")
    for k in range(3):
        axes[0, k].set_title(f"$\\hat e_{k + 1}$")
        axes[0, k].set_ylabel("$\\hat e$ in µm")
        axes[1, k].set_title(f"$\\hat f_{k + 1}$")
        axes[1, k].set_ylabel("$\\hat f$ in m/s²")
        axes[1, k].set_xlabel("t in s")
        for ax in axes[:, k]:
            ax.axvline(tf, color="gray", ls=":", lw=0.8)
            ax.grid(alpha=0.3)
    _legend_once(axes[0, 0])
    limits.apply()
    fig.suptitle("Fig. 15: sensor fault +0.2 mm on y_1")
    text = (f"Abrupt sensor fault of 0.2 mm on y_1 (dotted line), laws {_laws_text(row)}: errors ê_k in µm "
            f"(top) and disturbance estimates f̂_k in m/s² (bottom; MBC: η̂_k + g). Largest "
            f"|f̂_1 − f̂_1(before the fault)| after the fault, m/s²: {', '.join(peaks)}; the paper finds the MFC v "
            f"peak about twice the MBC's (the MBC's extra low-pass filters). The paper's panel of filter step "
            f"responses is not reproduced.")
    return fig, text


# ---------------------------------------------------------------- currents


def currents_saturation(runs: dict) -> tuple[Figure, str]:
    """Commanded currents i_1..i_4 (A) of every run with its saturated intervals."""
    cells = [(e, law, run) for e, row in runs.items() for law, run in row.items() if "currents" in run]
    if not cells:
        raise FigureMissing("no run has currents (record /maglev/allocator/currents)")
    exps = list(dict.fromkeys(e for e, _, _ in cells))
    laws = sorted(dict.fromkeys(law for _, law, _ in cells), key=_law_key)
    i_max = _defaults()[1]
    fig = _figure(figsize=(2.9 * len(laws) + 0.8, 2.1 * len(exps) + 0.8), layout="constrained")
    axes = fig.subplots(len(exps), len(laws), sharex="row", sharey=True, squeeze=False)
    for ax in axes.flat:
        ax.set_visible(False)
    colors = ("tab:blue", "tab:orange", "tab:green", "tab:red")
    sat_notes = []
    for e, law, run in cells:
        ax = axes[exps.index(e), laws.index(law)]
        ax.set_visible(True)
        t, i = run["t"], run["currents"]
        for j in range(i.shape[1]):
            ax.plot(t, i[:, j], lw=0.6, color=colors[j % 4], label=f"$i_{j + 1}$")
        sat = np.any(np.asarray(run["saturated"], dtype=bool), axis=1)
        if sat.any():
            ax.fill_between(t, 0, 1, where=sat, color="red", alpha=0.25, transform=ax.get_xaxis_transform(),
                            label="saturated", step="mid")
            dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
            sat_notes.append(f"{e}/{law} {sat.sum() * dt * 1e3:.0f} ms")
        ax.axhline(i_max, color="gray", ls="--", lw=0.7)
        ax.set_title(f"{e} / {law}", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for r in range(len(exps)):
        axes[r, 0].set_ylabel("i in A", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t in s", fontsize=8)
    first = axes[exps.index(cells[0][0]), laws.index(cells[0][1])]
    first.legend(fontsize=6, loc="upper right")
    fig.suptitle("Commanded currents and saturation")
    text = (f"Commanded currents i_1..i_4 in A over the whole run (rows: experiments, columns: laws); red bands: "
            f"steps with any current limited by the allocator; dashed: i_max = {i_max:g} A. Saturated time over the "
            f"whole run: {', '.join(sat_notes) if sat_notes else 'none'}.")
    return fig, text


def fig_switching(runs: dict) -> tuple[Figure, str]:
    """The live switching run: gaps and reference (mm), e_hat (um) and currents (A), the law in charge shaded."""
    row = _need(runs, "switching")
    run = row[next(iter(row))]
    t, laws = run["t"], np.asarray(run["law"])
    fig = _figure(figsize=(9.0, 7.0), layout="constrained")
    ax_y, ax_e, ax_i = fig.subplots(3, 1, sharex=True)
    for k in range(3):
        ax_y.plot(t, run["y"][:, k] * 1e3, lw=0.7, label=f"$y_{k + 1}$")
        ax_e.plot(t, run["e_hat"][:, k] * 1e6, lw=0.6, label=rf"$\hat e_{k + 1}$")
    ax_y.plot(t, run["y_r"][:, 0] * 1e3, "k--", lw=0.7, label="$y_r$")
    if "currents" in run:
        for j in range(run["currents"].shape[1]):
            ax_i.plot(t, run["currents"][:, j], lw=0.6, label=f"$i_{j + 1}$")
    change = [0, *(np.flatnonzero(laws[1:] != laws[:-1]) + 1).tolist(), len(laws)]
    shades = ("0.93", "0.82")
    spans = []
    for n, (a, b) in enumerate(zip(change[:-1], change[1:])):
        t0, t1 = t[a], t[b - 1]
        spans.append(f"{laws[a]} from {t0:.3f} s")
        for ax in (ax_y, ax_e, ax_i):
            ax.axvspan(t0, t1, color=shades[n % 2], zorder=0)
        ax_y.text((t0 + t1) / 2, 1.02, str(laws[a]), transform=ax_y.get_xaxis_transform(), ha="center", fontsize=7)
    ev = run["info"]["evaluation"]
    w = _window(run, ev[0], t[-1] + 1.0)
    stable_e = run["e_hat"][w] * 1e6
    lim = float(np.nanmax(np.abs(stable_e))) * 1.1 if stable_e.size else 1.0
    ax_e.set_ylim(-lim, lim)
    ax_y.set_ylabel("gap in mm")
    ax_e.set_ylabel(r"$\hat e$ in µm")
    ax_i.set_ylabel("i in A")
    ax_i.set_xlabel("t in s")
    for ax in (ax_y, ax_e, ax_i):
        ax.legend(fontsize=7, loc="upper right", ncol=4)
        ax.grid(alpha=0.3)
    fig.suptitle("Live law switching, then a current fault injected and cleared")
    ft = run["info"].get("fault_time")
    text = (f"One run of the switching scenario: the law in charge per control step (shaded; {'; '.join(spans)}), "
            f"measured gaps y_k and the reference in mm, the estimated errors ê_k in µm (scaled to the window "
            f"from {ev[0]:g} s) and the commanded currents in A."
            + (f" The first fault starts at {ft:g} s." if ft is not None else ""))
    return fig, text


# ---------------------------------------------------------------- all

#: (file, title, function) in report order.
FIGURES: tuple[tuple[str, str, Callable], ...] = (
    ("fig11_tracking.png", "Fig. 11 — trajectory tracking and delay compensation", fig11_tracking),
    ("fig12_tilt.png", "Fig. 12 — tilting the plate", fig12_tilt),
    ("fig13_faults.png", "Fig. 13 — fault responses of all laws", fig13_faults),
    ("fig14_disturbance.png", "Fig. 14 — disturbance estimates under an actuator fault", fig14_disturbance),
    ("fig15_sensor_fault.png", "Fig. 15 — sensor fault", fig15_sensor_fault),
    ("fig_switching.png", "Live law switching", fig_switching),
    ("currents_saturation.png", "Currents and saturation", currents_saturation),
)


def write_figures(runs, out_dir) -> list[FigureResult]:
    """Write every figure the runs allow to out_dir (created); one FigureResult per figure, in report order.

    Each figure function takes grouped runs ({experiment: {law: run}}) and returns
    (matplotlib Figure, caption) or raises FigureMissing; a skipped figure's old PNG is removed.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    grouped = group_runs(runs)
    incomplete = [f"{e}/{law}" for e, row in grouped.items() for law, r in row.items() if r.get("missing")]
    results = []
    for name, title, fn in FIGURES:
        path = out / name
        try:
            fig, caption = fn(grouped)
        except FigureMissing as exc:
            if path.exists():  # a stale figure of an earlier report would look current
                path.unlink()
            results.append(FigureResult(name, title, missing=str(exc)))
            continue
        if incomplete:  # metrics and curves over a gap (maglev analyze --allow-gaps): say so on the figure
            mark = f"INCOMPLETE BAG (blocks missing): {', '.join(incomplete)}"
            fig.text(0.5, 0.005, mark, ha="center", va="bottom", fontsize=8, color="red")
            caption = f"{mark}. {caption}"
        fig.savefig(path, dpi=DPI)
        results.append(FigureResult(name, title, path=path, caption=caption))
    return results

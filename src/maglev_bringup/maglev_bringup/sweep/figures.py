"""The figures of the tuning studies (Figs. 4, 6, 7, 8 of Sec. 4.1) from a sweep's table, as PNG files.

Pure functions of the table's rows (dicts of strings, :func:`maglev_bringup.sweep.table.read`), so a
partial or resumed table draws too: a point not in the table yet is an empty (white) cell. matplotlib's
object API with the Agg canvas (no pyplot, no global state), as ``maglev_bringup.figures``. Units at the
axes: RMS and errors in um, currents in A, frequencies in rad/s, gains in SI.

==========================  ===============================================================================
file                        content
==========================  ===============================================================================
fig4_rms.png                RMS of e_hat_k over alpha = beta x omega_c, one heat map per sensor; unstable
                            cells grey with a red x, unrealisable ones (direct FIR) framed in black (Fig. 4)
fig6_stability.png          stable (green), unstable (red), unrealisable (black) over the same grid: with
                            the paper's direct FIR, and again with the O(1) recursive evaluation (Fig. 6)
fig7_kp_kd.png              the k_p-k_d plane of law (14): maximal current and the three RMS values,
                            unstable points marked, the chosen (5000 s^-2, 195 s^-1) as a red dot (Fig. 7)
fig8_gains.png              RMS of e_hat_k over gamma_v, gamma_F, gamma_u and gamma_i0, unstable values
                            marked, the paper's choice as a blue square (Fig. 8)
==========================  ===============================================================================
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.colors import LinearSegmentedColormap, LogNorm
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from . import realisability
from .table import number

DPI = 110
ALPHA, BETA, WC = "estimator.alpha", "estimator.beta", "estimator.wc"
KP, KD = "controller.kp", "controller.kd"
#: Fig. 8: the input gain of each law, the paper's chosen value, its label and unit.
GAINS = {"mfc_v": ("controller.gamma_v", 1.0, "γ_v", "1"), "mfc_F": ("controller.gamma_F", 1.0, "γ_F", "1/kg"),
         "mfc_u": ("controller.gamma_u", 1.6e-5, "γ_u", "m³/(A² s²)"),
         "mfc_i": ("controller.gamma_i0", 40.0, "γ_i0", "m/(A s²)")}
CHOSEN_KP_KD = (5000.0, 195.0)  #: the paper's choice for law (14) (Sec. 4.1, red dot of Fig. 7)
RAMP = ["#0b3c5d", "#328cc1", "#d9b310", "#e0452b"]  #: colour ramp of the heat maps, low to high
STATUS_COLOURS = {"stable": "#2ca02c", "unstable": "#d62728", "unrealisable": "black", "missing": "white"}


@dataclass
class FigureResult:
    name: str  #: file name
    title: str
    path: Path | None = None  #: None when it could not be drawn
    caption: str = ""
    missing: str | None = None  #: why it was not drawn


def stable(row: dict) -> bool:
    return row.get("stable") == "true"


def rms(row: dict) -> list[float]:
    return [number(row.get(f"rms_um_{k}", "")) for k in (1, 2, 3)]


def _axis(rows, col) -> list[float]:
    return sorted({number(r[col]) for r in rows if not math.isnan(number(r.get(col, "")))})


def _grid(rows, xcol, ycol):
    """(x values, y values, {(i_y, j_x): row}) of rows on a (not necessarily complete) rectangular grid."""
    xs, ys = _axis(rows, xcol), _axis(rows, ycol)
    cells = {}
    for r in rows:
        x, y = number(r.get(xcol, "")), number(r.get(ycol, ""))
        if x in xs and y in ys:
            cells[(ys.index(y), xs.index(x))] = r
    return xs, ys, cells


def _ticks(ax, xs, ys, xlabel, ylabel, xfmt="{:g}", yfmt="{:g}") -> None:
    ax.set_xticks(range(len(xs)), [xfmt.format(x) for x in xs], rotation=90 if len(xs) > 8 else 0, fontsize=8)
    ax.set_yticks(range(len(ys)), [yfmt.format(y) for y in ys], fontsize=8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_xlim(-0.5, len(xs) - 0.5)
    ax.set_ylim(-0.5, len(ys) - 0.5)


def _cross(ax, j, i, **kw) -> None:
    ax.plot([j], [i], marker="x", color=kw.get("color", "#d62728"), markersize=kw.get("size", 9),
            markeredgewidth=2, linestyle="none")


def _realisability_grid(xs, ys, rows_cells, fs: float = 32000.0):
    """{(i, j): Realisability} for an alpha = beta x omega_c grid (None where the design is impossible)."""
    out = {}
    for i, a in enumerate(ys):
        for j, wc in enumerate(xs):
            r = rows_cells.get((i, j))
            beta = number(r[BETA]) if r is not None and BETA in r else a
            try:
                out[(i, j)] = realisability.assess(a, beta, wc, fs=fs)
            except ValueError:
                out[(i, j)] = None
    return out


def fig4_rms(rows) -> tuple[Figure, str]:
    """Fig. 4: RMS of e_hat_k over alpha = beta and omega_c, one panel per sensor."""
    xs, ys, cells = _grid(rows, WC, ALPHA)
    if not cells:
        raise ValueError(f"the table has no points with {ALPHA} and {WC}")
    real = _realisability_grid(xs, ys, cells)
    values = [rms(r)[k] for r in cells.values() if stable(r) for k in range(3)]
    finite = [v for v in values if math.isfinite(v) and v > 0]
    norm = LogNorm(vmin=min(finite), vmax=max(finite)) if finite else None
    fig = Figure(figsize=(16, 5.4), layout="constrained")
    axes = fig.subplots(1, 3, sharey=True)
    cmap = LinearSegmentedColormap.from_list("rms", RAMP).with_extremes(bad="#d0d0d0")
    for k, ax in enumerate(axes):
        Z = np.full((len(ys), len(xs)), np.nan)
        for (i, j), r in cells.items():
            if stable(r):
                Z[i, j] = rms(r)[k]
        im = ax.imshow(np.ma.masked_invalid(Z), origin="lower", aspect="auto", cmap=cmap, norm=norm)
        for (i, j), r in cells.items():
            if stable(r) and math.isfinite(Z[i, j]):
                ax.text(j, i, f"{Z[i, j]:.2g}", ha="center", va="center", fontsize=6.5,
                        color="white" if norm is None or Z[i, j] < math.sqrt(norm.vmin * norm.vmax) else "black")
            else:
                _cross(ax, j, i)
        for (i, j), x in real.items():
            if x is not None and not x.direct_ok:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, edgecolor="black", linewidth=2.5))
            if (i, j) not in cells:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, facecolor="white", edgecolor="#bbbbbb"))
        _ticks(ax, xs, ys, "ω_c (rad/s)", "α = β" if k == 0 else "")
        ax.set_title(f"RMS of ê_{k + 1} (µm)")
    if norm is not None:
        fig.colorbar(im, ax=axes, shrink=0.9, label="RMS of ê_k over the transition (µm)")
    n_unst = sum(not stable(r) for r in cells.values())
    caption = (f"RMS of the delayed error ê_k over the 2 → 5 → 2 mm transition for every α = β and ω_c "
               f"(Fig. 4), simulated, {len(cells)} of {len(xs) * len(ys)} points run. Grey with a red × : not "
               f"stable ({n_unst}); black frame: unrealisable with the paper's direct FIR (modelled from its "
               f"49.7 % at n_s = 261; n_s ≥ {realisability.direct_limit()}); white: not run yet.")
    return fig, caption


def fig6_stability(rows) -> tuple[Figure, str]:
    """Fig. 6: stable / unstable / unrealisable, with the direct FIR and with the recursive evaluation."""
    xs, ys, cells = _grid(rows, WC, ALPHA)
    if not cells:
        raise ValueError(f"the table has no points with {ALPHA} and {WC}")
    real = _realisability_grid(xs, ys, cells)
    fig = Figure(figsize=(15, 5.8), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    counts = []
    for ax, path in zip(axes, ("direct", "recursive")):
        n = {"stable": 0, "unstable": 0, "unrealisable": 0, "missing": 0}
        for i in range(len(ys)):
            for j in range(len(xs)):
                r, x = cells.get((i, j)), real.get((i, j))
                ok = x is not None and (x.direct_ok if path == "direct" else x.recursive_ok)
                status = "missing" if r is None else ("unrealisable" if not ok else
                                                      ("stable" if stable(r) else "unstable"))
                n[status] += 1
                ax.add_patch(Rectangle((j - 0.45, i - 0.45), 0.9, 0.9, facecolor=STATUS_COLOURS[status],
                                       edgecolor="#999999" if status == "missing" else STATUS_COLOURS[status]))
                if x is not None:
                    share = x.direct_share if path == "direct" else x.recursive_share
                    sim = "" if r is None or status != "unrealisable" else ("\nsim: stable" if stable(r)
                                                                           else "\nsim: unstable")
                    ax.text(j, i, f"n_s={x.n_s}\n{share * 100:.0f} %{sim}", ha="center", va="center", fontsize=6,
                            color="black" if status == "missing" else "white")
        counts.append(n)
        _ticks(ax, xs, ys, "ω_c (rad/s)", "α = β" if path == "direct" else "")
        ax.set_title("direct FIR, as the paper (modelled)" if path == "direct" else
                     "recursive evaluation, O(1) per sample (modelled)")
        ax.set_aspect("auto")
    for status, colour in STATUS_COLOURS.items():
        axes[1].plot([], [], "s", color=colour, markeredgecolor="#999999", markersize=10, label=status)
    axes[1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9)
    d, rcount = counts
    caption = (f"Stable (green), unstable (red) and unrealisable (black) parameter combinations (Fig. 6), "
               f"simulated. Each cell: the window length n_s and the modelled share of the 31.25 µs cycle on "
               f"the paper's hardware (its 49.7 % for the MFC at n_s = 261, scaled with the convolutions' "
               f"multiply-accumulates). Left, the paper's direct FIR: {d['stable']} stable, {d['unstable']} "
               f"unstable, {d['unrealisable']} unrealisable (a black cell says what the simulation gave there). "
               f"Right, the same grid with the recursive evaluation: {rcount['stable']} stable, "
               f"{rcount['unstable']} unstable, {rcount['unrealisable']} unrealisable."
               + (f" {d['missing']} points not run yet (white)." if d["missing"] else ""))
    return fig, caption


def fig7_kp_kd(rows) -> tuple[Figure, str]:
    """Fig. 7: maximal current and RMS over the k_p-k_d plane, the chosen point marked."""
    xs, ys, cells = _grid(rows, KP, KD)
    if not cells:
        raise ValueError(f"the table has no points with {KP} and {KD}")
    fig = Figure(figsize=(15, 11), layout="constrained")
    axes = fig.subplots(2, 2).ravel()
    cx = float(np.interp(CHOSEN_KP_KD[0], xs, range(len(xs)))) if len(xs) > 1 else 0.0
    cy = float(np.interp(CHOSEN_KP_KD[1], ys, range(len(ys)))) if len(ys) > 1 else 0.0
    for n, ax in enumerate(axes):
        Z = np.full((len(ys), len(xs)), np.nan)
        for (i, j), r in cells.items():
            Z[i, j] = number(r.get("max_current_A", "")) if n == 0 else (rms(r)[n - 1] if stable(r) else np.nan)
        finite = Z[np.isfinite(Z) & (Z > 0)]
        cmap = LinearSegmentedColormap.from_list("m", RAMP).with_extremes(bad="#d0d0d0")
        norm = None if n == 0 or finite.size == 0 else LogNorm(vmin=finite.min(), vmax=finite.max())
        im = ax.imshow(np.ma.masked_invalid(Z), origin="lower", aspect="auto", cmap=cmap, norm=norm,
                       vmin=0.0 if n == 0 else None, vmax=8.0 if n == 0 else None)
        for (i, j), r in cells.items():
            if not stable(r):
                _cross(ax, j, i, size=6)
        for i in range(len(ys)):
            for j in range(len(xs)):
                if (i, j) not in cells:
                    ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, facecolor="white", edgecolor="#bbbbbb"))
        ax.plot([cx], [cy], "o", color="red", markersize=9, markeredgecolor="white", markeredgewidth=1.5)
        _ticks(ax, xs, ys, "k_p (s⁻²)", "k_d (s⁻¹)")
        ax.set_title("maximal commanded current (A)" if n == 0 else f"RMS of ê_{n} (µm)")
        fig.colorbar(im, ax=ax, label="A" if n == 0 else "µm")
    n_st = sum(stable(r) for r in cells.values())
    caption = (f"Sweep of law (14) with γ_v = 1 over the k_p-k_d plane (Fig. 7), simulated: {len(cells)} points, "
               f"{n_st} stable. Top left: the largest commanded current over the whole run (lift-off included); "
               f"the others: RMS of ê_k over the transition (stable points only). Red ×: not stable (aborted or "
               f"lost); red dot: k_p = 5000 s⁻², k_d = 195 s⁻¹, the paper's choice.")
    return fig, caption


def fig8_gains(rows) -> tuple[Figure, str]:
    """Fig. 8: RMS over each law's input gain, unstable values marked, the paper's choice marked."""
    present = {}
    for law, (col, *_rest) in GAINS.items():
        sel = [r for r in rows if col in r and (r.get("controller.law", law) == law)]
        if sel:
            present[law] = sel
    if not present:
        raise ValueError("the table has no input-gain points (controller.gamma_v, gamma_F, gamma_u, gamma_i0)")
    shape = {1: (1, 1), 2: (1, 2)}.get(len(present), (2, 2))
    fig = Figure(figsize=(7.5 * shape[1], 4.5 * shape[0] + 0.5), layout="constrained")
    axes = np.atleast_1d(fig.subplots(*shape)).ravel()
    for ax in axes[len(present):]:
        ax.set_visible(False)
    notes = []
    for ax, (law, sel) in zip(axes, present.items()):
        col, chosen, label, unit = GAINS[law]
        ax.set_title(f"{label} (law {law})")
        ax.set_xlabel(f"{label} ({unit})")
        ax.set_ylabel("RMS of ê_k (µm)")
        sel.sort(key=lambda r: number(r[col]))
        g = np.array([number(r[col]) for r in sel])
        ok = np.array([stable(r) for r in sel])
        R = np.array([rms(r) for r in sel])
        for k, colour in enumerate(("tab:green", "tab:orange", "tab:purple")):
            y = np.where(ok, R[:, k], np.nan)
            ax.plot(g, y, "o-", color=colour, markersize=4, label=f"ê_{k + 1}")
        if np.any(ok & np.isfinite(R).all(axis=1)):
            ax.set_yscale("log")
        top = ax.get_ylim()[1]
        if np.any(~ok):
            ax.plot(g[~ok], np.full((~ok).sum(), top), "x", color="#d62728", markersize=9, markeredgewidth=2,
                    linestyle="none", label="not stable", clip_on=False)
        ax.plot([chosen], [top], "s", color="tab:blue", markersize=10, clip_on=False, label="the paper's choice")
        ax.axvline(chosen, color="tab:blue", lw=0.8, ls=":")
        ax.legend(fontsize=8)
        notes.append(f"{label}: {len(sel)} values, {int(ok.sum())} stable")
    caption = ("RMS of ê_k over the transition against the input gain of each MFC law with k_p = 5000 s⁻² and "
               "k_d = 195 s⁻¹ (Fig. 8), simulated; red ×: not stable; blue square: the value the paper used "
               "(γ_v = 1, γ_F = 1 kg⁻¹, γ_u = 1.6·10⁻⁵ m³/(A² s²), γ_i0 = 40 m/(A s²)). " + "; ".join(notes) + ".")
    return fig, caption


#: figure key of a spec -> (file, title, function)
FIGURES = {"fig4": ("fig4_rms.png", "Fig. 4: RMS of ê over α = β and ω_c", fig4_rms),
           "fig6": ("fig6_stability.png", "Fig. 6: stable, unstable, unrealisable", fig6_stability),
           "fig7": ("fig7_kp_kd.png", "Fig. 7: the k_p-k_d plane of law (14)", fig7_kp_kd),
           "fig8": ("fig8_gains.png", "Fig. 8: the input gains", fig8_gains)}


def write_figures(rows, keys, out_dir) -> list[FigureResult]:
    """Draw the figures `keys` (a spec's ``figures``) from `rows` into out_dir; one FigureResult each."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for key in keys:
        name, title, draw = FIGURES[key]
        try:
            fig, caption = draw(rows)
        except ValueError as exc:
            results.append(FigureResult(name, title, missing=str(exc)))
            continue
        path = out / name
        fig.savefig(path, dpi=DPI)
        results.append(FigureResult(name, title, path, caption))
    return results

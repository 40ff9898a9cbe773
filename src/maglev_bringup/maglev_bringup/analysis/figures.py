"""The figure of a sweep's prediction (``maglev stability --sweep NAME --figure PATH``), as a PNG file.

Per point of the sweep, the dominant pole of the linearised loop (:func:`.predict.predict_sweep`): its
frequency |Im s| in rad/s and its damping -Re s / |s| (s = ln(z) / T; negative: a growing mode), with the
predicted verdict and, when the prediction was compared with a sweep's table, the simulated one.

* A sweep over two parameters (Fig. 6: alpha = beta x omega_c; Fig. 7: k_p x k_d): two heat maps over the
  grid, the frequency and the damping; each cell says the predicted and the simulated verdict (S stable,
  U unstable, O stable but off the set-point, L unstable at 2 mm but growing after the run's window, - not
  simulated, x invalid design) and the value.
* A sweep of one parameter per law (Fig. 8): per law the damping over the gain, the points coloured by the
  dominant pole's frequency, the unstable ones (damping < 0) below the zero line.

matplotlib's object API on the Agg canvas (no pyplot), imported when a figure is drawn (start-up time).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .predict import LATE

#: Swept columns that only repeat another (Fig. 6's beta = alpha) or name the law (Fig. 8).
REPEATS = ("estimator.beta", "controller.law")
#: Frequencies above this are the plate's bending mode (942 rad/s), below it the rigid loop modes: the
#: colour scale's split.
BENDING_RAD_S = 700.0


def _columns(points) -> list[str]:
    """The swept columns that vary (Fig. 8's other gains are constant within a law's group)."""
    cols = [c for c in points[0]["values"] if c not in REPEATS]
    return [c for c in cols if len({p["values"][c] for p in points}) > 1]


def _simulated(result: dict) -> dict:
    """config_hash -> the simulated verdict ("S"/"U"), when the prediction was compared; else {}."""
    if "agree" not in result:
        return {}
    flipped = {tuple(sorted(d["values"].items())) for d in result["disagree"]}
    out = {}
    for p in result["points"]:
        predicted = "S" if p["stable"] else "U"
        other = "U" if predicted == "S" else "S"
        out[p["config_hash"]] = other if tuple(sorted(p["values"].items())) in flipped else predicted
    return out


def _letter(p: dict) -> str:
    if p.get("reason", "").startswith("invalid"):
        return "x"
    if p.get("verdict") == LATE:
        return "L"
    return "S" if p["stable"] else ("O" if p.get("verdict") == "offset" else "U")


def draw(result: dict, path: str | Path) -> Path:
    """Write the figure of a prediction to `path` (PNG).

    Parameters
    ----------
    result : dict
        :func:`.predict.predict_sweep`'s (``points`` with ``values``, ``stable``, ``freq_rad_s``,
        ``damping``; with a comparison also ``agree`` and ``disagree``).
    path : str or Path
        The PNG file to write (its directory is created).

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        For a sweep of more than two parameters (no figure of it here).
    """
    from matplotlib.figure import Figure  # here, not at import: matplotlib takes seconds to import

    points = result["points"]
    sim = _simulated(result)
    cols = _columns(points)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    title = (f"{result['sweep']} at M = {result['block']}: the linearised loop's dominant pole "
             f"({result['predicted_stable']} of {len(points)} predicted stable"
             + (f"; agreement with the simulation {result['agree']} of {result['compared']}" if sim else "") + ")")
    laws = sorted({p["values"].get("controller.law") for p in points} - {None})
    if len(cols) == 2 and not laws:
        fig = Figure(figsize=(13, 5.2), layout="constrained")
        axes = fig.subplots(1, 2)
        xcol, ycol = (cols[1], cols[0]) if "alpha" in cols[0] or "kd" in cols[1] else (cols[0], cols[1])
        xs = sorted({p["values"][xcol] for p in points})
        ys = sorted({p["values"][ycol] for p in points})
        freq = np.full((len(ys), len(xs)), np.nan)
        damp = np.full((len(ys), len(xs)), np.nan)
        text = {}
        for p in points:
            i, j = ys.index(p["values"][ycol]), xs.index(p["values"][xcol])
            freq[i, j], damp[i, j] = p["freq_rad_s"], p["damping"]
            text[(i, j)] = _letter(p) + (sim.get(p["config_hash"], "-") if sim else "")
        for ax, data, label, cmap, fmt in (
                (axes[0], freq, "dominant pole's frequency, rad/s", "viridis", "{:.0f}"),
                (axes[1], damp, "dominant pole's damping (< 0: growing)", "RdYlGn", "{:.3f}")):
            finite = data[np.isfinite(data)]
            kw = {}
            if ax is axes[1] and finite.size:
                lim = max(float(np.max(np.abs(finite))), 1e-3)
                kw = {"vmin": -lim, "vmax": lim}
            im = ax.imshow(data, origin="lower", aspect="auto", cmap=cmap, **kw)
            fig.colorbar(im, ax=ax, label=label)
            for (i, j), t in text.items():
                v = data[i, j]
                ax.text(j, i, t + ("\n" + fmt.format(v) if math.isfinite(v) else ""), ha="center", va="center",
                        fontsize=6.5, color="white" if ax is axes[0] and math.isfinite(v) and v < 600 else "black")
            ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs], fontsize=8)
            ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys], fontsize=8)
            ax.set_xlabel(xcol.replace("estimator.wc", "omega_c, rad/s").replace("controller.", ""))
            ax.set_ylabel(ycol.replace("estimator.alpha", "alpha = beta").replace("controller.", ""))
        letters = ("S stable, U unstable, O stable but off the set-point by more than the settle band, L unstable "
                   "at 2 mm but growing after the window, x invalid")
        fig.suptitle(title + (f"\ncell: predicted and simulated verdict ({letters}), value"
                              if sim else f"\ncell: predicted verdict ({letters}), value"),
                     fontsize=9)
    elif laws:
        fig = Figure(figsize=(13, 3.6), layout="constrained")
        axes = np.atleast_1d(fig.subplots(1, len(laws)))
        for ax, law in zip(axes, laws):
            group = [p for p in points if p["values"].get("controller.law") == law]
            col = [c for c in group[0]["values"] if c not in REPEATS
                   and len({p["values"][c] for p in group}) > 1]
            col = col[0] if col else next(iter(group[0]["values"]))
            x = np.array([p["values"][col] for p in group])
            d = np.array([p["damping"] for p in group])
            f = np.array([p["freq_rad_s"] for p in group])
            sc = ax.scatter(x, d, c=f, cmap="viridis", vmin=0.0, vmax=1000.0, s=24)
            for p, xi, di in zip(group, x, d):
                s = sim.get(p["config_hash"])
                if s is not None and s != ("S" if p["stable"] else "U"):  # the simulated verdict differs
                    ax.annotate(f"sim {s}", (xi, di), fontsize=6, xytext=(2, 4), textcoords="offset points")
            ax.axhline(0.0, color="grey", lw=0.8)
            ax.set_xlabel(col.replace("controller.", ""))
            ax.set_title(law, fontsize=9)
            ax.set_ylabel("dominant pole's damping")
        fig.colorbar(sc, ax=list(axes), label="dominant pole's frequency, rad/s")
        fig.suptitle(title, fontsize=9)
    else:
        raise ValueError(f"no figure for a sweep over {len(cols)} parameters ({', '.join(cols)})")
    fig.savefig(path, dpi=110)
    return path

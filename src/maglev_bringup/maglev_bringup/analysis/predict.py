"""``maglev stability --sweep``: every point of a sweep predicted from its linearised loop, and compared.

The points are the sweep's own (:func:`maglev_bringup.sweep.points.make_points`: the same effective parameters
as ``maglev sweep`` runs). Per point: the stages' own validation (an unrealisable or invalid design is
"invalid", as in the sweep's table); the loop put onto the hover of its reference loop (one lift-off per law
and M for the whole sweep, :func:`.stability.operating_point`); the entries that reach the loop
(:func:`.linearise.live`); their Jacobian and its dominant eigenvalues (ARPACK on the sparse A, relative
accuracy 1e-6: the largest |z| is what converges first), hence the verdict (spectral radius < 1) and the
dominant pole. (ARPACK on the matrix-free operator, :func:`.linearise.operator`, needs thousands of products
at M = 1, where the poles crowd near z = 1: the Jacobian's 2 n steps are cheaper.)

With a sweep's output directory, the verdicts are compared with its ``points.csv`` (rows matched by their
configuration hash). A disagreement gets a measured reason: for a point predicted unstable that the
simulation found stable, the dominant mode's growth time against the evaluation window; for a point predicted
stable that the simulation lost, the simulation's own reason with its largest current and its time in
saturation (the lift-off's saturation is outside a linearisation about the hover).
"""
from __future__ import annotations

import csv
import math
import time
from pathlib import Path

import numpy as np
import scipy.sparse.linalg as spla

from ..errors import SweepError
from ..sweep import points as sweep_points
from ..sweep import spec as specs
from . import linearise as lin
from . import lti
from .linearise import AnalysisError
from .stability import equilibrium, operating_point, reference_config

#: Eigenvalues ARPACK computes per point (the dominant ones).
K_POINT = 6


def predict_point(point, base: dict, references: dict) -> dict:
    """One point's predicted verdict.

    Parameters
    ----------
    point : maglev_bringup.sweep.points.Point
    base : dict
        The sweep's base configuration (its parameters file).
    references : dict
        Cache of reference hovers, by (law, M); filled here.

    Returns
    -------
    dict
        ``stable``, ``spectral_radius``, ``freq_rad_s``, ``damping`` (of the dominant pole), ``reason``
        ("invalid: ..." for a design the stages refuse), ``config_hash``, ``values``.
    """
    out = {"values": point.values, "config_hash": point.config_hash, "stable": False, "spectral_radius": math.nan,
           "freq_rad_s": math.nan, "damping": math.nan, "reason": ""}
    try:
        sweep_points.validate(point.cfg)
    except (ValueError, TypeError, ArithmeticError) as exc:
        out["reason"] = "invalid: " + (" ".join(str(exc).split()) or type(exc).__name__)
        return out
    cfg = lin.analysis_config(point.cfg, law=point.law)
    key = (point.law, point.block)
    if key not in references:
        try:
            references[key] = lin.hover(reference_config(cfg, base))
        except AnalysisError:
            references[key] = None
    try:
        op, kept, A = equilibrium(operating_point(cfg, reference=references[key]))
        z = lti.dominant(lin.scaled(A, op, kept), k=K_POINT, tol=1e-6, power=lti.power_for(op.T))
    except (AnalysisError, ArithmeticError, np.linalg.LinAlgError, spla.ArpackError) as exc:
        out["reason"] = "error: " + " ".join(str(exc).split())
        return out
    freq, damping = lti.continuous(z[:1], op.T)
    rho = float(abs(z[0]))
    out.update(stable=rho < 1.0, spectral_radius=rho, freq_rad_s=float(freq[0]), damping=float(damping[0]),
               T=op.T)
    return out


def _simulated(compare: str) -> dict:
    path = Path(compare) / "points.csv"
    if not path.is_file():
        raise SweepError(f"--compare {compare}: no points.csv there (a `maglev sweep ... --out DIR` directory)")
    with path.open(newline="", encoding="utf-8") as f:
        return {row["config_hash"]: row for row in csv.DictReader(f)}


def _why(pred: dict, sim: dict, window_s: float) -> str:
    if pred["stable"] and sim["stable"] != "true" and not sim.get("reason"):
        return (f"the simulation ran to its end with RMS {sim.get('rms_um_1', '?')} um and failed the metrics' "
                "settle test (the RMS of its last 100 ms above 10 um and above half the window's): an error that "
                f"keeps its size (noise through the loop, a lightly damped mode: here |z| = "
                f"{pred['spectral_radius']:.6f} at {pred['freq_rad_s']:.0f} rad/s), not a growing mode")
    if pred["stable"] and sim["stable"] != "true":
        cur = sim.get("max_current_A", "")
        sat = sim.get("saturation_ms", "")
        return (f"the simulation: {sim.get('reason') or 'unstable by its metrics'} (largest current {cur} A, "
                f"saturated {sat or '-'} ms); the linearisation about the hover cannot see the lift-off's "
                "saturation or a large-signal limit cycle")
    if not pred["stable"] and sim["stable"] == "true":
        if pred["reason"]:
            return f"no prediction: {pred['reason']}"
        rho, T = pred["spectral_radius"], pred.get("T", math.nan)
        grow = T / math.log(rho) if rho > 1 else math.inf
        where = "longer than" if grow > window_s else "within"
        return (f"slow mode: |z| = {rho:.6f} at {pred['freq_rad_s']:.0f} rad/s grows by e in {grow:.3f} s, "
                f"{where} the run's {window_s:g} s")
    return ""


def predict_sweep(name: str, block: int | None = None, params: str | None = None, compare: str | None = None,
                  progress=None) -> dict:
    """Predict every point of a sweep; with `compare`, the agreement with a sweep's table.

    Parameters
    ----------
    name : str
        A shipped sweep or a spec file.
    block : int, optional
        M for every point (default the spec's).
    params : str, optional
        The base parameters file.
    compare : str, optional
        A ``maglev sweep --out`` directory.
    progress : callable, optional
        ``progress(text)``, a line per point.

    Returns
    -------
    dict
        ``sweep``, ``block``, ``points`` (the predictions), ``predicted_stable``, ``seconds``; with `compare`
        also ``agree``, ``agreement`` (a fraction of the points in both), ``disagree`` (the points with both
        verdicts and the reason).
    """
    t0 = time.perf_counter()
    spec = specs.load(name)
    base = sweep_points.load_config(params)
    pts = sweep_points.make_points(spec, base, block=block)
    sim = _simulated(compare) if compare else None
    references: dict = {}
    preds = []
    for i, p in enumerate(pts):
        with np.errstate(all="ignore"):
            pred = predict_point(p, base, references)
        preds.append(pred)
        if progress is not None:
            verdict = "stable" if pred["stable"] else ("invalid" if pred["reason"].startswith("invalid") else
                                                       "unstable")
            progress(f"{spec.name} {i + 1}/{len(pts)} {p.values}: {verdict} (rho {pred['spectral_radius']:.6f}, "
                     f"{pred['freq_rad_s']:.0f} rad/s)")
    blocks = sorted({p.block for p in pts})
    out = {"sweep": spec.name, "block": blocks[0] if len(blocks) == 1 else blocks, "points": preds,
           "predicted_stable": sum(p["stable"] for p in preds)}
    if sim is not None:
        scenario = pts[0].scenario if pts else None
        window = scenario.duration if scenario is not None else math.nan
        agree, disagree, both = 0, [], 0
        for pred in preds:
            row = sim.get(pred["config_hash"])
            if row is None:
                continue
            both += 1
            sim_stable = row["stable"] == "true"
            if sim_stable == pred["stable"]:
                agree += 1
            else:
                disagree.append({"values": pred["values"], "predicted": "stable" if pred["stable"] else "unstable",
                                 "simulated": "stable" if sim_stable else "unstable",
                                 "spectral_radius": pred["spectral_radius"], "freq_rad_s": pred["freq_rad_s"],
                                 "simulated_reason": row.get("reason", ""), "reason": _why(pred, row, window)})
        out.update(compared=both, agree=agree, agreement=agree / both if both else math.nan, disagree=disagree)
    out["seconds"] = time.perf_counter() - t0
    return out


def text(result: dict) -> str:
    """A sweep's prediction as lines for a terminal.

    Parameters
    ----------
    result : dict
        :func:`predict_sweep`'s.

    Returns
    -------
    str
    """
    r = result
    lines = [f"{r['sweep']} (M = {r['block']}): {r['predicted_stable']} of {len(r['points'])} points predicted "
             f"stable ({r['seconds']:.1f} s)"]
    if "agree" in r:
        lines.append(f"agreement with the simulation: {r['agree']} of {r['compared']} "
                     f"({100 * r['agreement']:.1f} %)")
        for d in r["disagree"]:
            lines.append(f"  {d['values']}: predicted {d['predicted']}, simulated {d['simulated']}: {d['reason']}")
    return "\n".join(lines)

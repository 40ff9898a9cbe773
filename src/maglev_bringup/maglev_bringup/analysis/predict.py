"""``maglev stability --sweep``: every point of a sweep predicted from its linearised loop, and compared.

The points are the sweep's own (:func:`maglev_bringup.sweep.points.make_points`: the same effective parameters
as ``maglev sweep`` runs). Per point: the stages' own validation (an unrealisable or invalid design is
"invalid", as in the sweep's table); the loop put onto the hover of its reference loop (one lift-off per law
and M for the whole sweep, :func:`.stability.operating_point`); the entries that reach the loop
(:func:`.linearise.live`); their Jacobian and its dominant eigenvalues (ARPACK on the sparse A, relative
accuracy 1e-6: the largest |z| is what converges first), hence the verdict (spectral radius < 1) and the
dominant pole. (ARPACK on the matrix-free operator, :func:`.linearise.operator`, needs thousands of products
at M = 1, where the poles crowd near z = 1: the Jacobian's 2 n steps are cheaper.)

The predicted verdict is the sweep's (:func:`predict_point`, :func:`classify`): "stable"; "unstable";
"offset" (stable, but its equilibrium holds the error above the metrics' settle band: the run cannot
settle); "grows after the window" (:data:`LATE`: unstable at the 2 mm hover, but the loop's fastest mode,
its growth rate taken from linearisations at the gaps the scenario's reference visits and summed along the
reference from the sensor noise, stays below the simulation's own thresholds to the window's end:
:func:`profile_verdict`; it predicts a stable run). With a sweep's output directory, the verdicts are compared
with its ``points.csv`` (rows matched by their configuration hash), and also the spectral radius alone
(``linear_agreement``). A disagreement gets a measured reason: for a point predicted unstable that the
simulation found stable, the dominant mode's growth at the hover and along the reference; for a point predicted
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
from threadpoolctl import threadpool_limits

from maglev_plant_sim.factory import truth_parameters

from ..errors import SweepError
from ..offline import simulation
from ..results import metrics
from ..sweep import points as sweep_points
from ..sweep import spec as specs
from . import linearise as lin
from . import lti
from .linearise import AnalysisError
from .stability import equilibrium, operating_point, reference_config

#: Eigenvalues ARPACK computes per point (the dominant ones).
K_POINT = 6
#: The simulated oscillation's window ends where some |e_hat_k| first exceeds this, m: the growth is still
#: small-signal there (a tenth of the 2 mm hover gap), before the loss's large moves.
GROWN = 0.2e-3
#: The window's length: this many periods of the predicted frequency, at least :data:`WINDOW_MIN_S`, s.
WINDOW_PERIODS = 12
WINDOW_MIN_S = 0.05
#: A predicted frequency within this fraction of the simulated one agrees (the issue's 10 %).
FREQ_TOLERANCE = 0.10
#: The verdict of a point unstable at the 2 mm hover whose mode, summed along the scenario's reference, stays
#: below the simulation's thresholds to the window's end (:func:`profile_verdict`): it predicts a stable run.
LATE = "grows after the window"
#: The gaps besides the 2 mm hover at which such a point is linearised again, m: the ``vertical`` reference's
#: other rest (5 mm) and two on the ramp between, denser near 2 mm, where the quintic ramps linger and the
#: growth rate changes fastest (measured on MFC-u at M = 32: sigma 2.8, -0.8, -3.3, -5.2 1/s at 2, 2.5, 3,
#: 3.5 mm). Between them the growth rate is interpolated linearly, and held beyond 2 and 5 mm.
PROFILE_GAPS = (2.5e-3, 3.5e-3, 5.0e-3)
#: Time step of the growth integral along the reference, s.
PROFILE_DT = 1e-3


def predict_point(point, base: dict, references: dict) -> dict:
    """One point's predicted verdict.

    The sweep's verdict asks two things of a run (``results.metrics``): that the loop is stable and that its
    error settles into the band :data:`metrics.SETTLE_RMS` by the end of the evaluation window. The linearised
    loop answers the first (spectral radius below 1); its equilibrium the second: a law without integral
    action holds the error e_hat* at which its terms balance (:func:`.linearise.tracking_error`), and when
    that offset exceeds the band the run cannot settle, however stable the loop ("offset"). The offset grows
    with the gap (the differentiator's estimate of y'' at rest is proportional to y), so the window's RMS,
    which includes the 5 mm hold, is no more than twice the final 2 mm hold's: the metrics' "dying out"
    alternative does not rescue it.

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
        ``stable`` (the predicted sweep verdict: linearly stable and settled), ``linear_stable``
        (spectral radius < 1), ``verdict`` ("stable", "unstable", "offset" or "invalid"/"error"),
        ``spectral_radius``, ``freq_rad_s``, ``damping`` (of the dominant pole), ``offset_um`` (max |e_hat*|),
        ``reason`` ("invalid: ..." for a design the stages refuse), ``config_hash``, ``values``.
    """
    out = {"values": point.values, "config_hash": point.config_hash, "stable": False, "linear_stable": False,
           "verdict": "invalid", "spectral_radius": math.nan, "freq_rad_s": math.nan, "damping": math.nan,
           "offset_um": math.nan, "reason": ""}
    try:
        sweep_points.validate(point.cfg)
    except (ValueError, TypeError, ArithmeticError) as exc:
        out["reason"] = "invalid: " + (" ".join(str(exc).split()) or type(exc).__name__)
        return out
    try:
        op, z = _dominant_at(point, base, references, lin.HOVER)
        offset = float(np.max(np.abs(lin.tracking_error(op))))
    except _FAILURES as exc:
        out["reason"] = "error: " + " ".join(str(exc).split())
        out["verdict"] = "error"
        return out
    freq, damping = lti.continuous(z[:1], op.T)
    rho = float(abs(z[0]))
    settled = offset <= metrics.SETTLE_RMS
    verdict = "unstable" if rho >= 1.0 else ("stable" if settled else "offset")
    out.update(stable=verdict == "stable", linear_stable=rho < 1.0, verdict=verdict, spectral_radius=rho,
               freq_rad_s=float(freq[0]), damping=float(damping[0]), offset_um=offset * 1e6, T=op.T)
    return out


_FAILURES = (AnalysisError, ArithmeticError, np.linalg.LinAlgError, spla.ArpackError)


def _dominant_at(point, base: dict, references: dict, gap: float):
    """A point's loop at its fixed point near the hover at `gap` (m) and its dominant eigenvalues.

    The hover is the reference loop's (:func:`.stability.reference_config`, lifted once per law, M and gap
    into `references`); when the reference does not hover there, the point's own loop lifts."""
    cfg = lin.analysis_config(point.cfg, law=point.law)
    key = (point.law, point.block) if gap == lin.HOVER else (point.law, point.block, gap)
    if key not in references:
        try:
            references[key] = lin.hover(reference_config(cfg, base), gap=gap)
        except AnalysisError:
            references[key] = None
    op, kept, A = equilibrium(operating_point(cfg, reference=references[key], gap=gap))
    return op, lti.dominant(lin.scaled(A, op, kept), k=K_POINT, tol=1e-6, power=lti.power_for(op.T))


def _at_hover(scenario, t: np.ndarray) -> np.ndarray:
    """Whether the scenario's reference holds every channel within the settle band of the hover at times t."""
    y = scenario.trajectory()(np.asarray(t, dtype=float))[0]
    return np.all(np.abs(y - lin.HOVER) <= metrics.SETTLE_RMS, axis=1)


def hover_time(scenario) -> float:
    """The time a scenario's reference holds the plate at the analysed hover, s: where every channel's y_r is
    within the settle band (metrics.SETTLE_RMS) of :data:`.linearise.HOVER` (``vertical``: 0.91 s, around
    the holds 2.0-2.5 and 3.7-3.9 s; the rest is the lift-off from 5.5 mm and the 5 mm excursion).

    Parameters
    ----------
    scenario : maglev_bringup.scenarios.Scenario

    Returns
    -------
    float
    """
    return float(np.sum(_at_hover(scenario, np.arange(0.0, scenario.duration, 1e-3))) * 1e-3)


def start_amplitude(cfg: dict) -> float:
    """The amplitude a0 of the loop's fastest mode where the growth integral starts and to which a decaying mode
    falls back, m: the plate's sensor noise (``truth.noise_std``, 1 um in maglev.yaml; the quantisation step
    ``truth.quant`` when the noise is off), which excites every mode of the loop at every sample.

    The order of it is measured once (Fig. 6's (4, 740) at M = 32, the ``lift_off`` reference held at 2 mm,
    where that mode grows by e in 0.40 s: max |e_hat| 3.1 um over 2.0-2.5 s, so about 0.9 um at 2.0 s).

    Parameters
    ----------
    cfg : dict
        A point's parameters per node (its ``plate_sim`` truth.* keys; defaults for the others).

    Returns
    -------
    float
        m; 0 when the plate has neither noise nor quantisation.
    """
    truth = truth_parameters(cfg.get("plate_sim", {}))
    return float(truth.noise_std if truth.noise_std > 0 else truth.quant)


def reference_gap(scenario, dt: float = PROFILE_DT) -> tuple[np.ndarray, np.ndarray]:
    """The gap the scenario's reference asks over its run: the mean of its channels' y_r at steps of `dt`.

    Parameters
    ----------
    scenario : maglev_bringup.scenarios.Scenario
    dt : float, optional
        s.

    Returns
    -------
    t, gap : ndarray, shape (n,)
        s, m; t from 0 to the scenario's duration.
    """
    t = np.arange(0.0, scenario.duration + 0.5 * dt, dt)
    y = scenario.trajectory()(t)[0]
    return t, np.mean(np.asarray(y, dtype=float), axis=1)


def mode_amplitude(t: np.ndarray, sigma: np.ndarray, a0: float) -> np.ndarray:
    """The amplitude of a mode growing at the rate sigma(t) (1/s), from `a0` and never below it, m.

    a' = sigma(t) a while a > a0; the noise that sets a0 keeps exciting the mode, so a decaying mode comes back
    to a0 and no lower: log a_k = max(log a0, log a_(k-1) + sigma_k (t_k - t_(k-1))), a_0 = a0. A sigma of
    -inf holds a at a0.

    Parameters
    ----------
    t : ndarray, shape (n,)
        s, ascending.
    sigma : ndarray, shape (n,)
        The growth rate over the step ending at each t, 1/s (ln|z| / T of the loop's fastest mode).
    a0 : float
        m, positive.

    Returns
    -------
    ndarray, shape (n,)
        m.
    """
    log_a0 = math.log(a0)
    out = np.empty(t.size)
    la = log_a0
    dt = np.diff(t, prepend=t[0])
    for k in range(t.size):
        la = max(log_a0, la + sigma[k] * dt[k]) if sigma[k] > -math.inf else log_a0
        out[k] = la
    return np.exp(out)


def amplitude_verdict(t: np.ndarray, a: np.ndarray, scenario, stabilised) -> dict:
    """The simulation's own rules on a mode of amplitude a(t): whether the sweep's run of it would fail.

    a is the mode's peak |e_hat| (m), its RMS a / sqrt(2) (a sinusoid). The rules are the sweep's (the
    point's ``SafetyRoutine`` and ``metrics.verdict``): "lost" when a reaches metrics.LOST_BOUND within the
    run; "not stabilised" when a reaches the rule's ``max_error`` over [at - window, at] (when ``at`` lies
    within the run); "not settled" when the RMS over the window's last metrics.SETTLE_S exceeds both
    metrics.SETTLE_RMS and metrics.DECAY times the RMS over the whole evaluation window.

    Parameters
    ----------
    t, a : ndarray, shape (n,)
        s, m (:func:`mode_amplitude`).
    scenario : maglev_bringup.scenarios.Scenario
        Its ``duration`` and ``evaluation``.
    stabilised : maglev_bringup.sweep.spec.Stabilised

    Returns
    -------
    dict
        ``stable`` (no rule fired), ``check`` (the first that fired: "lost", "not stabilised", "not
        settled"; "" for none), ``max_um``, ``at_check_um`` (max a over the stabilised rule's window; nan
        when not checked), ``check_bound_um`` (the rule's max_error), ``end_rms_um``, ``window_rms_um``.
    """
    run = t <= scenario.duration + 1e-12
    check, at_check = "", math.nan
    if np.any(a[run] >= metrics.LOST_BOUND):
        check = "lost"
    if stabilised.at <= scenario.duration:
        w = (t >= stabilised.at - stabilised.window - 1e-12) & (t <= stabilised.at + 1e-12)
        at_check = float(np.max(a[w])) if w.any() else math.nan
        if not check and at_check >= stabilised.max_error:
            check = "not stabilised"
    start, end = scenario.evaluation
    whole = float(np.sqrt(np.mean(a[metrics.window(t, start, end)] ** 2) / 2))
    last = float(np.sqrt(np.mean(a[metrics.window(t, end - metrics.SETTLE_S, end)] ** 2) / 2))
    if not check and last > max(metrics.SETTLE_RMS, metrics.DECAY * whole):
        check = "not settled"
    return {"stable": not check, "check": check, "max_um": float(np.max(a[run])) * 1e6,
            "at_check_um": at_check * 1e6, "check_bound_um": stabilised.max_error * 1e6, "end_rms_um": last * 1e6,
            "window_rms_um": whole * 1e6}


def profile_verdict(point, pred: dict, base: dict, references: dict, gaps=PROFILE_GAPS) -> dict | None:
    """The verdict of a point unstable at the 2 mm hover from its growth summed along the scenario's reference.

    The loop's fastest mode grows at sigma(g) = ln(rho(g)) / T at the hover at gap g (rho the spectral radius
    of the loop linearised there: an upper bound on every mode's growth at g, whichever mode it is). Along
    the reference's gap g(t) (:func:`reference_gap`, from t = 0: the lift-off, the holds, the ramps, each
    instant taken as the hover at its gap) the amplitude grows from the sensor noise a0
    (:func:`start_amplitude`) and falls back to it no lower (:func:`mode_amplitude`), and the simulation's own
    rules are applied to it (:func:`amplitude_verdict`). When the rules fire: "unstable"; otherwise
    :data:`LATE` (the mode is there, but the run ends before it shows).

    The 2 mm linearisation alone decides first, with no other: the amplitude is at least what the 2 mm growth
    gives over the stretches where the reference rests at 2 mm (a0 elsewhere; the amplitude is monotone in
    the growth rate), so if that already reaches the lost or the stabilised rule's bound, the point is
    "unstable". The others are linearised at `gaps` in ascending order, and after each the same bound with
    the growth known up to that gap (a0 beyond) may decide "unstable" before the next (``linearisations``
    counts those made).

    Parameters
    ----------
    point : maglev_bringup.sweep.points.Point
    pred : dict
        :func:`predict_point`'s, verdict "unstable".
    base : dict
        The sweep's base configuration.
    references : dict
        Reference hovers, by (law, M) and (law, M, gap); filled here.
    gaps : sequence of float, optional
        m, besides the 2 mm hover.

    Returns
    -------
    dict or None
        None when it does not apply (another verdict, a scenario with faults or switches, whose operating
        point moves, or a plate without noise or quantisation). Else ``verdict`` ("unstable" or
        :data:`LATE`), ``a0_um``, ``gaps_mm`` and ``sigma_per_s`` (the growth rates used; only 2 mm when
        the 2 mm growth decided), ``linearisations`` (extra ones made), ``note`` (a linearisation that
        failed: the 2 mm verdict stands), and :func:`amplitude_verdict`'s keys.
    """
    sc = point.scenario
    a0 = start_amplitude(point.cfg)
    if pred.get("verdict") != "unstable" or sc.faults or sc.switches or not a0 > 0:
        return None
    t, g = reference_gap(sc)
    sigma2 = math.log(pred["spectral_radius"]) / pred["T"]
    out = {"a0_um": a0 * 1e6, "gaps_mm": [lin.HOVER * 1e3], "sigma_per_s": [sigma2], "linearisations": 0,
           "note": ""}
    hover = g <= lin.HOVER * (1 + 1e-9)  # the reference at rest at 2 mm (the ramps end exactly there)
    bound = amplitude_verdict(t, mode_amplitude(t, np.where(hover, sigma2, -math.inf), a0), sc, point.stabilised)
    if bound["check"] in ("lost", "not stabilised"):
        return {**out, **bound, "verdict": "unstable"}
    at, sigmas = [lin.HOVER], [sigma2]
    v = amplitude_verdict(t, mode_amplitude(t, np.full(t.size, sigma2), a0), sc, point.stabilised)  # no gaps
    for gap in sorted(gaps):
        out["linearisations"] += 1
        try:
            op, z = _dominant_at(point, base, references, gap)
        except _FAILURES as exc:
            out["note"] = f"no linearisation at {gap * 1e3:g} mm ({' '.join(str(exc).split())})"
            return {**out, **bound, "verdict": "unstable"}
        at.append(gap)
        sigmas.append(math.log(float(abs(z[0]))) / op.T)
        out.update(gaps_mm=[x * 1e3 for x in at], sigma_per_s=list(sigmas))
        # The gaps known so far (ascending from 2 mm) give the growth up to `gap` as the full profile will;
        # beyond it a0: a lower bound on the amplitude, so a bound it reaches is reached (no more needed).
        last = gap == max(gaps)
        sigma = np.interp(g, at, sigmas) if last else np.where(g <= gap, np.interp(g, at, sigmas), -math.inf)
        v = amplitude_verdict(t, mode_amplitude(t, sigma, a0), sc, point.stabilised)
        if last or v["check"] in ("lost", "not stabilised"):
            break
    return {**out, **v, "verdict": "unstable" if not v["stable"] else LATE}


def simulated_frequency(point, predicted_rad_s: float) -> dict:
    """The frequency of a point's simulated oscillation at the hover, rad/s: the spectral peak of e_hat.

    The point's scenario is simulated in-process (the sweep's run, without the check after the lift-off, up to
    the plate's loss: |e_hat| > metrics.LOST_BOUND). The window lies where the reference first holds the
    hover the loop is linearised at (:func:`hover_time`'s band; ``vertical``: from about 1.9 s until the move
    to 5 mm at 2.5 s) and ends earlier where some |e_hat_k| first exceeds :data:`GROWN` (the growth still
    small-signal: ``amplitude`` "small"); when the error came to the hover already that large (grown during
    the lift-off), the stretch to the loss is taken instead (``amplitude`` "large": a large-signal
    oscillation, reported apart). The window is the last :data:`WINDOW_PERIODS` periods of the predicted
    frequency of that stretch (at least :data:`WINDOW_MIN_S`, at most the stretch). In it, each channel less
    its linear trend, under a Hann window and padded to 8 times its length, gives its spectrum; the peak of
    the channels' summed power above a fifth of the predicted frequency is the simulated one. A run lost
    before the reference reaches the hover (during the lift-off from 5.5 mm) has no oscillation at the hover
    to compare.

    Parameters
    ----------
    point : maglev_bringup.sweep.points.Point
    predicted_rad_s : float
        The linearised loop's dominant frequency (sets the window's length), rad/s.

    Returns
    -------
    dict
        ``simulated_rad_s`` (nan without a window), ``window_s`` ([start, end], s), ``ratio`` (predicted /
        simulated), ``amplitude`` ("small" or "large", above), ``note`` (why there is no window, else "").
    """
    routine = sweep_points.SafetyRoutine(point.law, specs.Stabilised(at=math.inf), switches=point.scenario.switches)
    with np.errstate(all="ignore"):
        log = simulation.simulate(point.scenario, law=point.law, cfg=point.cfg, block=point.block, abort=routine)
    a = log.arrays()
    t, e = a["t"], np.asarray(a["e_hat"], dtype=float).reshape(-1, 3)
    out = {"simulated_rad_s": math.nan, "window_s": [math.nan, math.nan], "ratio": math.nan, "amplitude": "",
           "note": ""}
    ok = np.all(np.isfinite(e), axis=1) & np.all(np.abs(e) <= metrics.LOST_BOUND, axis=1)
    if not ok.all():
        t, e = t[: int(np.argmin(ok))], e[: int(np.argmin(ok))]
    if not predicted_rad_s > 0:
        out["note"] = "no oscillation predicted"
        return out
    hold = _at_hover(point.scenario, t) if t.size else np.zeros(0, dtype=bool)
    if not hold.any():
        out["note"] = (f"lost at t = {t[-1] if t.size else 0:.3f} s, before the reference reached the hover "
                       "(the lift-off's large moves)")
        return out
    first = int(np.argmax(hold))
    stretch = first + (int(np.argmin(hold[first:])) if not hold[first:].all() else t.size - first)
    grown = np.nonzero(np.max(np.abs(e[first:stretch]), axis=1) > GROWN)[0]
    end = first + (int(grown[0]) if grown.size else stretch - first)
    out["amplitude"] = "small"
    if end - first < 16 or t[end - 1] - t[first] < 3 * 2 * math.pi / predicted_rad_s:
        end, out["amplitude"] = stretch, "large"  # grown during the lift-off: the whole stretch, to the loss
    length = max(WINDOW_MIN_S, WINDOW_PERIODS * 2 * math.pi / predicted_rad_s)
    span = float(t[end - 1] - t[first]) if end > first else 0.0
    w = np.zeros(t.size, dtype=bool)
    w[first:end] = True
    w &= t > t[max(end - 1, 0)] - length
    if w.sum() < 16 or span < 3 * 2 * math.pi / predicted_rad_s:
        out["note"] = (f"the plate was lost {span:.3f} s after the reference reached the hover: fewer than three "
                       "predicted periods")
        return out
    tw, ew = t[w], e[w]
    dt = float(np.median(np.diff(tw)))
    coef = np.polyfit(tw - tw[0], ew, 1)
    x = (ew - (np.outer(tw - tw[0], coef[0]) + coef[1])) * np.hanning(tw.size)[:, None]
    n = 8 * tw.size
    power = np.sum(np.abs(np.fft.rfft(x, n, axis=0)) ** 2, axis=1)
    f = 2 * math.pi * np.fft.rfftfreq(n, dt)
    band = f > 0.2 * predicted_rad_s
    peak = float(f[band][np.argmax(power[band])])
    out.update(simulated_rad_s=peak, window_s=[float(tw[0]), float(tw[-1])], ratio=predicted_rad_s / peak)
    return out


def classify(pred: dict, profile: dict | None = None) -> dict:
    """A predicted point's verdict, with its growth along the scenario's reference when there is one: a point
    unstable at the 2 mm hover whose :func:`profile_verdict` is :data:`LATE` predicts the run's verdict
    "stable". Other verdicts are kept.

    Parameters
    ----------
    pred : dict
        :func:`predict_point`'s (``verdict``, ``spectral_radius``, ``T``).
    profile : dict, optional
        :func:`profile_verdict`'s.

    Returns
    -------
    dict
        `pred` with ``verdict``, ``stable``, ``growth_s`` (the e-folding time at 2 mm, s; inf when decaying)
        and ``profile`` (`profile`, or None).
    """
    out = dict(pred)
    rho, T = pred.get("spectral_radius", math.nan), pred.get("T", math.nan)
    out["growth_s"] = T / math.log(rho) if rho > 1 else math.inf
    out["profile"] = profile
    if pred.get("verdict") == "unstable" and profile is not None and profile["verdict"] == LATE:
        out.update(verdict=LATE, stable=True)
    return out


def _simulated(compare: str) -> dict:
    path = Path(compare) / "points.csv"
    if not path.is_file():
        raise SweepError(f"--compare {compare}: no points.csv there (a `maglev sweep ... --out DIR` directory)")
    with path.open(newline="", encoding="utf-8") as f:
        return {row["config_hash"]: row for row in csv.DictReader(f)}


def _why(pred: dict, sim: dict, hold_s: float) -> str:
    if pred["verdict"] == "offset" and sim["stable"] == "true":
        return (f"the equilibrium's offset |e_hat*| = {pred['offset_um']:.1f} um is above the settle band "
                f"{metrics.SETTLE_RMS * 1e6:g} um, yet the run settled (RMS {sim.get('rms_um_1', '?')} um)")
    prof = pred.get("profile")
    if pred["verdict"] == LATE and sim["stable"] != "true":
        return (f"|z| = {pred['spectral_radius']:.6f} at {pred['freq_rad_s']:.0f} rad/s grows by e in "
                f"{pred['growth_s']:.3f} s at 2 mm; summed along the reference from {prof['a0_um']:g} um it reaches "
                f"{prof['at_check_um']:.1f} um at the lift-off check and an RMS of {prof['end_rms_um']:.1f} um at "
                f"the window's end, below the run's bounds, yet the run failed: "
                f"{sim.get('reason') or 'its metrics (RMS ' + sim.get('rms_um_1', '?') + ' um)'}")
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
        rho, grow = pred["spectral_radius"], pred.get("growth_s", math.nan)
        text = (f"|z| = {rho:.6f} at {pred['freq_rad_s']:.0f} rad/s grows by e in {grow:.3f} s at the 2 mm "
                f"hover, which the run holds for {hold_s:g} s (a factor {math.exp(hold_s / grow):.3g})")
        if prof is None:
            return text
        if prof["note"]:
            return f"{text}; {prof['note']}"
        rates = ", ".join(f"{s:+.2f}" for s in prof["sigma_per_s"])
        gaps = ", ".join(f"{g:g}" for g in prof["gaps_mm"])
        return (f"{text}; summed along the reference (growth {rates} 1/s at {gaps} mm) from {prof['a0_um']:g} um "
                f"it is '{prof['check']}' (at the lift-off check {prof['at_check_um']:.3g} um, bound "
                f"{prof['check_bound_um']:g} um; RMS at the window's end {prof['end_rms_um']:.3g} um), yet the "
                "run held")
    return ""


def predict_sweep(name: str, block: int | None = None, params: str | None = None, compare: str | None = None,
                  progress=None, frequency: bool = False) -> dict:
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
    frequency : bool, optional
        With `compare`: simulate every point that both call unstable with an oscillating dominant mode again
        and compare its oscillation's frequency with the predicted one (:func:`simulated_frequency`).

    Returns
    -------
    dict
        ``sweep``, ``block``, ``points`` (the predictions), ``predicted_stable``, ``verdicts`` (count per
        predicted verdict), ``seconds``; with `compare` also ``agree``, ``agreement`` (a fraction of the
        points in both), ``linear_agreement`` (the spectral radius alone against the simulation, the offset
        left out), ``disagree`` (the points with both verdicts and the reason); with `frequency` also
        ``frequency`` (``compared``, ``within`` (the predicted frequency within :data:`FREQ_TOLERANCE` of the
        simulated), ``fraction``, ``points``).
    """
    t0 = time.perf_counter()
    spec = specs.load(name)
    base = sweep_points.load_config(params)
    pts = sweep_points.make_points(spec, base, block=block)
    sim = _simulated(compare) if compare else None
    references: dict = {}
    preds = []
    hold = {}
    extra, extra_s = 0, 0.0
    for i, p in enumerate(pts):
        if p.scenario.name not in hold:
            hold[p.scenario.name] = hover_time(p.scenario)
        # one BLAS thread: the matrices are small, and BLAS's spinning threads cost more than they give
        with np.errstate(all="ignore"), threadpool_limits(limits=1):
            pred = predict_point(p, base, references)
            t1 = time.perf_counter()
            profile = profile_verdict(p, pred, base, references)
            if profile is not None and profile["linearisations"]:
                extra += profile["linearisations"]
                extra_s += time.perf_counter() - t1
            pred = classify(pred, profile)
        preds.append(pred)
        if progress is not None:
            along = "" if profile is None else (f"; along the reference from {profile['a0_um']:g} um: "
                                                f"{profile['check'] or 'below the bounds'}, "
                                                f"{profile['linearisations']} more linearisations")
            progress(f"{spec.name} {i + 1}/{len(pts)} {p.values}: {pred['verdict']} (rho "
                     f"{pred['spectral_radius']:.6f}, {pred['freq_rad_s']:.0f} rad/s, "
                     f"offset {pred['offset_um']:.1f} um{along})")
    blocks = sorted({p.block for p in pts})
    verdicts: dict = {}
    for pred in preds:
        verdicts[pred["verdict"]] = verdicts.get(pred["verdict"], 0) + 1
    out = {"sweep": spec.name, "block": blocks[0] if len(blocks) == 1 else blocks, "points": preds,
           "predicted_stable": sum(p["stable"] for p in preds), "verdicts": verdicts,
           "profile_linearisations": extra, "profile_points": sum(p["profile"] is not None and
                                                                  p["profile"]["linearisations"] > 0 for p in preds),
           "profile_seconds": extra_s}
    if sim is not None:
        agree, linear_agree, disagree, both, freqs = 0, 0, [], 0, []
        for p, pred in zip(pts, preds):
            row = sim.get(pred["config_hash"])
            if row is None:
                continue
            both += 1
            sim_stable = row["stable"] == "true"
            linear_agree += sim_stable == pred["linear_stable"]
            if sim_stable == pred["stable"]:
                agree += 1
            else:
                disagree.append({"values": pred["values"], "predicted": pred["verdict"],
                                 "simulated": "stable" if sim_stable else "unstable",
                                 "spectral_radius": pred["spectral_radius"], "freq_rad_s": pred["freq_rad_s"],
                                 "offset_um": pred["offset_um"], "simulated_reason": row.get("reason", ""),
                                 "reason": _why(pred, row, hold[p.scenario.name])})
            if frequency and pred["verdict"] == "unstable" and not sim_stable and pred["freq_rad_s"] > 0:
                f = simulated_frequency(p, pred["freq_rad_s"])
                freqs.append({"values": pred["values"], "predicted_rad_s": pred["freq_rad_s"], **f,
                              "within": bool(abs(f["ratio"] - 1.0) <= FREQ_TOLERANCE) if not f["note"] else None})
                if progress is not None:
                    progress(f"  frequency {pred['values']}: predicted {pred['freq_rad_s']:.0f}, simulated "
                             f"{f['simulated_rad_s']:.0f} rad/s")
        out.update(compared=both, agree=agree, agreement=agree / both if both else math.nan,
                   linear_agreement=linear_agree / both if both else math.nan, disagree=disagree)
        if frequency:
            measured = [f for f in freqs if not f["note"] and f["amplitude"] == "small"]
            large = [f for f in freqs if not f["note"] and f["amplitude"] == "large"]
            within = sum(bool(f["within"]) for f in measured)
            out["frequency"] = {"compared": len(measured), "within": within, "tolerance": FREQ_TOLERANCE,
                                "fraction": within / len(measured) if measured else math.nan,
                                "large_compared": len(large), "large_within": sum(bool(f["within"]) for f in large),
                                "no_window": len(freqs) - len(measured) - len(large), "points": freqs}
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
             f"stable ({r['seconds']:.1f} s)",
             "  verdicts: " + ", ".join(f"{k} {v}" for k, v in sorted(r["verdicts"].items())),
             f"  {r['profile_linearisations']} more linearisations along the reference for {r['profile_points']} "
             f"points unstable at 2 mm ({r['profile_seconds']:.1f} s)"]
    if "agree" in r:
        lines.append(f"agreement with the simulation: {r['agree']} of {r['compared']} "
                     f"({100 * r['agreement']:.1f} %)")
        lines.append(f"  (the spectral radius alone: {100 * r['linear_agreement']:.1f} %)")
        for d in r["disagree"]:
            lines.append(f"  {d['values']}: predicted {d['predicted']}, simulated {d['simulated']}: {d['reason']}")
    if "frequency" in r:
        fr = r["frequency"]
        lines.append(f"oscillation frequency of the points both call unstable: {fr['within']} of {fr['compared']} "
                     f"within {100 * fr['tolerance']:g} % of the simulated as the oscillation grows at the hover; "
                     f"{fr['large_within']} of {fr['large_compared']} where it came to the hover already large")
        if fr["no_window"]:
            lines.append(f"  {fr['no_window']} without an oscillation at the hover to measure (lost in the lift-off)")
        for f in fr["points"]:
            if f["within"] is False:
                lines.append(f"  {f['values']}: predicted {f['predicted_rad_s']:.0f}, simulated "
                             f"{f['simulated_rad_s']:.0f} rad/s (window {f['window_s'][0]:.3f}-"
                             f"{f['window_s'][1]:.3f} s)")
    return "\n".join(lines)

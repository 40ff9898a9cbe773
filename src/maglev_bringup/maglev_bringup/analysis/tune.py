"""``maglev tune``: a law's gains and filter chosen from the linearised loop, without simulation.

What is tuned, per law (:func:`tuned`): the law's own k_p and k_d (25) (``controller.kp_<law>``,
``controller.kd_<law>``; where the file leaves them 0, the shared ``kp``, ``kd`` are the centre), the law's
input gain (the gain of its ``LawSpec``: gamma_v (14), gamma_F (17), gamma_u (19), gamma_i0 (21); the MBC (7)
has none) and the cutoff of the filter its estimates go through: the algebraic differentiator's omega_c
(``estimator.wc``, Appendix A) for the MFC laws, the observer's low-pass (``estimator.observer_lowpass_wc``,
Fig. 10a) for the MBC, whose estimates do not pass through the differentiator.

**The criterion** (:class:`Criterion`: its bounds, objective, ranking and statement), in this order:

1. the loop is stable (spectral radius < 1);
2. every magnet's gain margin is at least ``gain_margin`` (default :data:`GAIN_MARGIN`) both ways: the loop
   stays stable with the gain on that magnet's commanded current scaled by 1 / gain_margin and by gain_margin
   (four magnets, each alone);
3. the least damped loop mode (the dominant poles' but the plate's own bending mode, whose damping the loop
   barely moves) has a damping of at least ``damping`` (default :data:`DAMPING`);
4. among those, the largest delay margin: the smallest over the magnets of each input's phase margin over its
   crossover (python-control on the broken loop, :func:`.lti.margins`), in s; or, with ``objective="speed"``,
   the largest k_p (the error dynamics (25) the law is designed for, e'' + k_d e' + k_p e = 0, have the natural
   frequency sqrt(k_p) rad/s, and a disturbance's deviation goes as 1 / k_p), then the delay margin.

A candidate that fails a condition is ranked in the same order: stable, then the checks of 2 it passes (of 8,
the upper bounds first), its damping (capped at ``damping``, to 0.01), its delay margin. So a loop that holds a larger
current on every magnet ranks above a better damped one: a fault of a magnet is a gain on its input (the
multiplicative fault of +40 % raises the loop gain in its direction by about 1.72), and the upper gain margins
are what predict which fault a loop holds. When no candidate meets 1-3, the answer says so and gives the best
by that order.

**The search.** Per filter cutoff of a coarse grid on a log scale (:data:`WC_FACTORS` times the parameters
file's), the loop is linearised once at its hover (:func:`.stability.operating_point`,
:func:`.linearise.linearised`). The gains enter the loop only through the law (25), u = (y_r'' - k_p e -
k_d e' - f_hat) / b with f_hat = y''_hat - b u_prev for the MFC laws (24b): the law's rows of the Jacobian A
are affine in (1 / b, k_p / b, k_d / b) (in (k_p, k_d) for the MBC, whose b is the model's). So four
Jacobians of the stages' own step at one operating point (the gains as they are, k_p, k_d and b each doubled)
give A for every gain (:class:`GainModel`), and the model is checked against a fifth Jacobian
(``model_error``, relative, reported). On that model a coarse grid on log scales (:data:`GRID`) is screened
on conditions 1 and 3 (one sparse eigenvalue problem a candidate), the :data:`N_GAINS` best damped stable
ones are checked on condition 2 (to the first failing magnet), the :data:`N_DELAY` best by the order get
their delay margin, and :data:`ROUNDS` rounds of a star search (:data:`STAR`) around the best refine it.
The choice is then analysed again from scratch at its own
fixed point (:func:`.stability.analyse`, the margins reported), and so is the paper's choice
(``maglev_paper.yaml``'s k_p, k_d, gain and cutoff, on the same configuration).
"""
from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse.linalg as spla

from maglev_control.laws import LAW_SPECS, error_gain_names, error_gains

from .. import config as configuration
from . import linearise as lin
from . import lti
from .linearise import AnalysisError
from .stability import analyse, equilibrium, input_entries, operating_point, reference_config

#: The gain margin each magnet must have both ways (condition 2).
GAIN_MARGIN = 2.0
#: The damping the least damped loop mode must have (condition 3).
DAMPING = 0.3
#: What condition 4 maximises: the delay margin, or the speed of the designed error dynamics (k_p).
OBJECTIVES = ("delay", "speed")
#: Decimals of the damping the ranking compares: candidates whose least damping agrees to 0.01 (often the same
#: mode, which the gains barely move) are told apart by their delay margin, not by a difference of 1e-4.
DAMPING_DIGITS = 2


@dataclass(frozen=True)
class Criterion:
    """The criterion (module docstring): its bounds, its objective, its ranking and its statement, in one place.

    Parameters
    ----------
    gain_margin : float
        Condition 2's gain margin at every magnet, both ways, in (1, 100) (default :data:`GAIN_MARGIN`).
    damping : float
        Condition 3's least damping of a loop mode, in [0, 1) (default :data:`DAMPING`).
    objective : str
        Condition 4, one of :data:`OBJECTIVES`: "delay", the largest delay margin, or "speed", the largest k_p
        (then the delay margin).

    Raises
    ------
    AnalysisError
        For a value out of its range, with the reason.
    """

    gain_margin: float = GAIN_MARGIN
    damping: float = DAMPING
    objective: str = "delay"

    def __post_init__(self):
        if not 1.0 < self.gain_margin < 100.0:
            raise AnalysisError(f"gain margin {self.gain_margin:g}: it must be in (1, 100), e.g. 2 (the loop is "
                                "scaled by it and by its inverse)")
        if not 0.0 <= self.damping < 1.0:
            raise AnalysisError(f"damping {self.damping:g}: it must be in [0, 1), e.g. 0.3")
        if self.objective not in OBJECTIVES:
            raise AnalysisError(f"objective {self.objective!r}: one of {', '.join(OBJECTIVES)}")

    def text(self) -> str:
        """The criterion, as the answer states it."""
        gm = self.gain_margin
        return (f"stable; every magnet's gain margin >= {gm:g} both ways (gain x{1 / gm:.3g} and x{gm:g} on "
                f"that magnet alone); least damped loop mode (the bending mode aside) damping >= {self.damping:g}; "
                "then " + ("the largest k_p (the designed error dynamics' speed), then "
                           if self.objective == "speed" else "")
                + "the largest delay margin (the smallest over the magnets of phase margin / crossover)")

    def meets(self, c: dict) -> bool:
        """Whether a candidate meets conditions 1-3."""
        return bool(c["stable"] and c["gain_ok"] == 8 and c["damping"] >= self.damping)

    def key(self, c: dict) -> tuple:
        """The ranking, lexicographic in the criterion's order: stable, then the gain checks passed (the upper
        bounds first, so a candidate that holds a larger current on every magnet ranks above one that is better
        damped), the damping up to ``damping`` (to :data:`DAMPING_DIGITS` decimals), then the objective."""
        if not c["stable"]:
            return (False, False, -1, -math.inf, 0.0, 0.0, -c["spectral_radius"])
        return (self.meets(c), True, c["gain_ok"], round(min(c["damping"], self.damping), DAMPING_DIGITS),
                c["kp"] if self.objective == "speed" else 0.0, c.get("delay_s", 0.0), -c["spectral_radius"])


#: The coarse grid: factors on the parameters file's k_p, k_d and input gain (log scale, base 2). It holds the
#: file's values and lower loop gains: the margins are bounded by the loop's delays, which a higher bandwidth
#: (k_p, k_d up) or a bolder input (its gain down) only eats into.
GRID = {"kp": (0.25, 0.5, 1.0), "kd": (0.5, 0.71, 1.0), "gain": (1.0, 2.0, 4.0)}
#: The local refinement: rounds of a star search (each quantity x and / this factor, the best kept).
STAR = {"kp": 2 ** 0.5, "kd": 2 ** 0.25, "gain": 2 ** 0.5}
ROUNDS = 2
#: The filter cutoffs tried: factors on the parameters file's.
WC_FACTORS = (0.71, 1.0, 1.41)
#: Candidates of a grid whose gain margins are checked: the best damped stable ones (conditions 1, 3).
N_GAINS = 8
#: Candidates of a grid whose delay margin is computed (the best by conditions 1-3).
N_DELAY = 3
#: What an eigenvalue problem of a candidate far outside the stable set may raise: that candidate fails.
NUMERICAL = (spla.ArpackError, ValueError, ArithmeticError, np.linalg.LinAlgError)
#: Dominant poles looked at for the damping (condition 3).
N_POLES = 12
#: Frequencies of the broken loops' responses for the delay margin (log spaced up to Nyquist).
N_FREQ = 120


def tuned(law: str) -> dict:
    """What is tuned for a law: node and parameter of each quantity.

    Parameters
    ----------
    law : str
        One of the laws of ``LAW_SPECS``.

    Returns
    -------
    dict
        ``kp``, ``kd`` (the law's own: ``kp_<law>``, ``kd_<law>``), ``gain`` (None for the MBC) and ``wc``, each
        ``(node, parameter)``.

    Raises
    ------
    AnalysisError
        For an unknown law.
    """
    spec = {s.name: s for s in LAW_SPECS}.get(law)
    if spec is None:
        raise AnalysisError(f"unknown law {law!r}: one of {', '.join(s.name for s in LAW_SPECS)}")
    (kp, _), (kd, _) = error_gain_names(law)
    return {"kp": ("controller", kp), "kd": ("controller", kd),
            "gain": ("controller", spec.gain.name) if spec.gain is not None else None,
            "wc": ("estimator", "observer_lowpass_wc" if spec.estimate == "mbc" else "wc")}


def values_of(cfg: dict, law: str) -> dict:
    """The tuned quantities' values in a configuration: ``kp``, ``kd``, ``gain`` (None for the MBC), ``wc``.

    Parameters
    ----------
    cfg : dict
        Parameters per node.
    law : str

    Returns
    -------
    dict
        The values the law runs with: its own k_p and k_d, or the shared ones where its own are 0 or absent.
    """
    out = {k: (float(cfg[where[0]][where[1]]) if where is not None else None)
           for k, where in tuned(law).items() if k not in ("kp", "kd")}
    out["kp"], out["kd"] = error_gains(cfg["controller"], law)
    return out


def with_values(cfg: dict, law: str, values: dict) -> dict:
    """A copy of a configuration with the tuned quantities set.

    Parameters
    ----------
    cfg : dict
    law : str
    values : dict
        As :func:`values_of` (a missing or None entry is left as it is).

    Returns
    -------
    dict
    """
    out = {node: dict(v) for node, v in cfg.items()}
    for k, where in tuned(law).items():
        if where is not None and values.get(k) is not None:
            out[where[0]][where[1]] = float(values[k])
    return out


class GainModel:
    """A of the loop at one operating point as a function of (k_p, k_d, b): four Jacobians of the stages' step.

    The law (25) is affine in k_p and k_d and, for the MFC laws, u = u_prev + (y_r'' - y''_hat - k_p e -
    k_d e') / b (24b): A(k_p, k_d, b) = R + (S + (k_p - k_p0) P + (k_d - k_d0) Q) / b. With J0 the Jacobian at
    the gains as they are and J_p, J_d, J_b with k_p, k_d, b doubled: P = b0 (J_p - J0) / k_p0, Q likewise,
    S = 2 b0 (J0 - J_b), R = J0 - S / b0. For the MBC (no b): A = J0 + (k_p / k_p0 - 1)(J_p - J0) + (k_d / k_d0
    - 1)(J_d - J0). All in scaled coordinates (:func:`.linearise.scaled`).

    Parameters
    ----------
    op : OperatingPoint
        The loop at its fixed point.
    kept : ndarray of int
        The entries that reach the loop.
    gain : str or None
        The field of ``Gains`` that is the law's input gain.
    law : str
        The law: its own k_p and k_d (``kp_<law>``, ``kd_<law>``) are the ones varied.
    """

    def __init__(self, op, kept, gain: str | None, law: str):
        self.op, self.kept, self.gain = op, kept, gain
        g0 = op.record.controller.gains
        (self._kp, _), (self._kd, _) = error_gain_names(law)
        self.kp0, self.kd0 = g0.error_gains(law)
        self.b0 = float(getattr(g0, gain)) if gain else None
        J0 = self.jacobian()
        Jp = self.jacobian(**{self._kp: 2 * self.kp0, self._kd: self.kd0})
        Jd = self.jacobian(**{self._kp: self.kp0, self._kd: 2 * self.kd0})
        if gain is None:
            self.R, self.P, self.Q, self.S = J0, (Jp - J0) / self.kp0, (Jd - J0) / self.kd0, None
        else:
            Jb = self.jacobian(**{gain: 2 * self.b0})
            self.P = self.b0 * (Jp - J0) / self.kp0
            self.Q = self.b0 * (Jd - J0) / self.kd0
            self.S = 2 * self.b0 * (J0 - Jb)
            self.R = J0 - self.S / self.b0
        check = {self._kp: 0.6 * self.kp0, self._kd: 1.3 * self.kd0}
        if gain is not None:
            check[gain] = 1.5 * self.b0
        Jc = self.jacobian(**check)
        diff = Jc - self.A(check[self._kp], check[self._kd], check.get(gain))
        #: The model's error at a fifth point against the stages' Jacobian there (Frobenius, relative).
        self.error = float(np.sqrt(diff.multiply(diff).sum()) / np.sqrt(Jc.multiply(Jc).sum()))

    def jacobian(self, **gains):
        """The stages' Jacobian (scaled) at the operating point with some gains changed.

        Parameters
        ----------
        **gains : float
            Fields of ``Gains``.

        Returns
        -------
        scipy.sparse.csr_matrix
        """
        rec = self.op.record
        ctl = rec.controller._replace(gains=replace(rec.controller.gains, **gains))
        op = lin.OperatingPoint(self.op.loop, rec._replace(controller=ctl), self.op.residual, self.op.gap)
        A = lin.scaled(lin.jacobian(op, self.kept), op, self.kept)
        self.op.loop.restore(self.op.record)
        return A

    def A(self, kp: float, kd: float, b: float | None = None):
        """A at the gains (k_p 1/s^2, k_d 1/s, b in the law's gain's unit; ignored for the MBC).

        Parameters
        ----------
        kp, kd : float
        b : float, optional

        Returns
        -------
        scipy.sparse.csr_matrix
        """
        if self.gain is None:
            return (self.R + (kp / self.kp0 - 1.0) * (self.P * self.kp0) + (kd / self.kd0 - 1.0) * (self.Q * self.kd0)
                    ).tocsr()
        return (self.R + (self.S + (kp - self.kp0) * self.P + (kd - self.kd0) * self.Q) / b).tocsr()


def _screen(A, op, kept) -> dict:
    """Conditions 1 and 3 of one candidate: the spectral radius, the least damped loop mode."""
    try:
        with np.errstate(all="ignore"):
            z, V = lti.dominant(A, k=N_POLES, vectors=True, tol=1e-6, power=lti.power_for(op.T))
    except NUMERICAL:  # a candidate far outside the stable set (A^p overflows, ARPACK does not converge)
        return {"spectral_radius": math.inf, "stable": False, "damping": math.nan, "gain_ok": -1}
    rho = float(np.max(np.abs(z)))
    out = {"spectral_radius": rho, "stable": rho < 1.0, "damping": math.nan, "gain_ok": -1}
    if not rho < 1.0:
        return out
    freq, damping = lti.continuous(z, op.T)
    D = lin.scales(op.record)[kept]
    worst = 1.0
    for i in range(len(z)):
        if not freq[i] > 0:
            continue
        v = np.zeros(op.x.size, dtype=complex)
        v[kept] = D * V[:, i]
        if lin.part_of(op.record, op.loop.stages.plate, v)[0] == "bending mode":
            continue
        worst = min(worst, float(damping[i]))
    out["damping"] = worst
    return out


def _gains(c: dict, A, inputs, power: int, gain_margin: float) -> None:
    """Condition 2 of a candidate screened stable: the loop with x2 and x1/2 on each magnet, the upper bounds
    first (the tight ones), to the first failure (``gain_ok``: the checks passed, 8 when all)."""
    ok = 0
    for k in (gain_margin, 1.0 / gain_margin):
        for j in inputs:
            try:
                with np.errstate(all="ignore"):
                    rho = lti.spectral_radius(lti.scale_row(A, j, k), power)
            except NUMERICAL:
                rho = math.inf
            if not rho < 1.0:
                c["gain_ok"] = ok
                return
            ok += 1
    c["gain_ok"] = ok


def _delay(A, op, inputs) -> float:
    """Condition 4: the smallest over the magnets of phase margin / crossover, s (python-control)."""
    T = op.T
    omega = np.logspace(0.0, math.log10(0.999 * math.pi / T), N_FREQ)
    try:
        with np.errstate(all="ignore"):
            responses = lti.loop_responses(A, inputs, omega, T)
    except NUMERICAL:
        return 0.0
    out = math.inf
    for G in responses:
        d = lti.margins(G, omega, T)["delay_margin_s"]
        out = min(out, d if math.isfinite(d) and d > 0 else (math.inf if math.isinf(d) else 0.0))
    return out


def tune(cfg: dict, law: str, base: dict | None = None, progress=None, cutoffs=None,
         criterion: Criterion | None = None) -> dict:
    """Choose k_p, k_d, the law's input gain and its filter's cutoff by a :class:`Criterion` (no simulation).

    Parameters
    ----------
    cfg : dict
        Parameters per node (:func:`.linearise.analysis_config` applied, the law and M set); its values of the
        tuned quantities are the grid's centre.
    law : str
        The law.
    base : dict, optional
        The parameters file the reference hover's defaults come from (default ``config.load()``).
    progress : callable, optional
        ``progress(text)``, a line per stage of the search.
    cutoffs : sequence of float, optional
        The filter cutoffs tried, as factors on the configuration's (default :data:`WC_FACTORS`).
    criterion : Criterion, optional
        The bounds and the objective (default ``Criterion()``: gain margins 2, damping 0.3, the delay margin).

    Returns
    -------
    dict
        ``law``, ``block``, ``criterion``, ``meets`` (whether the choice meets conditions 1-3), ``gains`` (the
        choice: ``kp``, ``kd`` with ``kp_name``, ``kd_name`` (the law's own), ``gain`` with ``gain_name``, ``wc``
        with ``wc_name``), ``margins`` (the choice analysed from scratch: :func:`.stability.analyse`'s ``stable``,
        ``spectral_radius``, ``gain_margin``, ``delay_margin_s``, ``siso``, ``poles``, with ``least_damping``),
        ``paper_gains``, ``paper_margins``,
        ``search`` (candidates, model errors, the best per cutoff), ``seconds``.
    """
    t0 = time.perf_counter()
    say = progress or (lambda text: None)
    crit = Criterion() if criterion is None else criterion
    key, meets = crit.key, crit.meets

    what = tuned(law)
    centre = values_of(cfg, law)
    gain = what["gain"][1] if what["gain"] else None
    reference = None
    try:
        reference = lin.hover(reference_config(cfg, base))
    except AnalysisError:
        pass
    best, per_wc, errors, count = None, [], [], 0
    for fw in (WC_FACTORS if cutoffs is None else cutoffs):
        wc = centre["wc"] * fw
        point = with_values(cfg, law, {"wc": wc})
        try:
            op, kept, _ = equilibrium(operating_point(point, reference=reference, base=base))
            model = GainModel(op, kept, gain, law)
        except (AnalysisError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            say(f"wc {wc:.0f} rad/s: no linearisation ({' '.join(str(exc).split())})")
            continue
        errors.append(model.error)
        inputs = input_entries(op, kept)

        def evaluate(kp, kd, b, _model=model, _op=op, _kept=kept, _wc=wc):
            A = _model.A(kp, kd, b)
            c = _screen(A, _op, _kept)
            c.update(kp=kp, kd=kd, gain=b, wc=_wc)
            return c, A

        def rank(cands, _op=op, _inputs=inputs):
            cands.sort(key=lambda ca: (ca[0]["stable"], ca[0]["damping"] if ca[0]["stable"] else -ca[0][
                "spectral_radius"]), reverse=True)
            for c, A in cands[:N_GAINS]:
                if c["stable"]:
                    _gains(c, A, _inputs, lti.power_for(_op.T), crit.gain_margin)
            cands.sort(key=lambda ca: key(ca[0]), reverse=True)
            for c, A in cands[:N_DELAY]:
                if c["stable"]:
                    c["delay_s"] = _delay(A, _op, _inputs)
            return max((ca[0] for ca in cands[:N_DELAY]), key=key)

        grid = [(centre["kp"] * a, centre["kd"] * d, centre["gain"] * g if gain else None)
                for a, d, g in itertools.product(GRID["kp"], GRID["kd"], GRID["gain"] if gain else (1.0,))]
        top = rank([evaluate(*x) for x in grid])
        count += len(grid)
        # the local refinement: a star search around the best of this cutoff
        for _ in range(ROUNDS):
            star = []
            for q, f in STAR.items():
                if q == "gain" and not gain:
                    continue
                for e in (f, 1.0 / f):
                    x = {"kp": top["kp"], "kd": top["kd"], "gain": top["gain"]}
                    x[q] *= e
                    star.append((x["kp"], x["kd"], x["gain"]))
            count += len(star)
            best_star = rank([evaluate(*x) for x in star])
            if key(best_star) <= key(top):
                break
            top = best_star
        per_wc.append({k: top.get(k) for k in ("wc", "kp", "kd", "gain", "spectral_radius", "damping", "gain_ok",
                                                "delay_s")} | {"meets": meets(top), "model_error": model.error})
        say(f"wc {wc:.0f} rad/s: best kp {top['kp']:.0f}, kd {top['kd']:.1f}"
            + (f", {gain} {top['gain']:.4g}" if gain else "")
            + f": rho {top['spectral_radius']:.5f}, damping {top['damping']:.3f}, gain margins "
              f"{top['gain_ok']}/8 checks, delay {1e3 * top.get('delay_s', 0.0):.3f} ms"
              f"{' (meets the criterion)' if meets(top) else ''}; model error {model.error:.1e}")
        if best is None or key(top) > key(best):
            best = top
    if best is None:
        raise AnalysisError(f"no cutoff of the grid could be linearised for {law}")
    choice = {"kp": best["kp"], "kd": best["kd"], "gain": best["gain"], "wc": best["wc"]}
    say("the choice analysed from scratch, and the paper's")
    margins = _summary(analyse(with_values(cfg, law, choice), reference=reference, base=base, n_poles=N_POLES))
    paper = values_of(configuration.load(configuration.paper_path()), law)
    try:
        paper_margins = _summary(analyse(with_values(cfg, law, paper), reference=reference, base=base,
                                         n_poles=N_POLES))
    except (AnalysisError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:  # no hover of its own
        paper_margins = {"stable": False, "spectral_radius": math.nan, "gain_margin": None, "delay_margin_s": None,
                         "delay_margin_steps": None, "siso": None, "poles": [], "least_damping": math.nan,
                         "siso_delay_margin_s": None, "error": " ".join(str(exc).split())}
    names = {"kp_name": what["kp"][1], "kd_name": what["kd"][1], "gain_name": gain, "wc_name": what["wc"][1]}
    return {"law": law, "block": int(cfg["controller"]["block_size"]),
            "criterion": crit.text(),
            "meets": meets(best), "gains": choice | names, "margins": margins, "paper_gains": paper | names,
            "paper_margins": paper_margins,
            "search": {"candidates": count, "per_wc": per_wc, "model_error_max": max(errors)},
            "seconds": time.perf_counter() - t0}


def _summary(result: dict) -> dict:
    keys = ("stable", "spectral_radius", "gain_margin", "delay_margin_s", "delay_margin_steps", "siso", "poles")
    out = {k: result.get(k) for k in keys}
    loop = [p["damping"] for p in result["poles"] if p["part"] != "bending mode" and p["freq_rad_s"] > 0]
    out["least_damping"] = min(loop) if loop else 1.0
    siso = result.get("siso") or []
    d = [s["delay_margin_s"] for s in siso]
    out["siso_delay_margin_s"] = min(d) if d else None
    return out


def text(result: dict) -> str:
    """The choice beside the paper's, as lines for a terminal.

    Parameters
    ----------
    result : dict
        :func:`tune`'s.

    Returns
    -------
    str
    """
    r = result
    g, p = r["gains"], r["paper_gains"]
    lines = [f"maglev tune {r['law']}, M = {r['block']}: {r['search']['candidates']} candidates in "
             f"{r['seconds']:.0f} s",
             f"criterion: {r['criterion']}",
             "the choice " + ("meets it" if r["meets"] else "is the best by that order; NO candidate meets it")]
    rows = [(f"{g['kp_name']}, 1/s^2", g["kp"], p["kp"]), (f"{g['kd_name']}, 1/s", g["kd"], p["kd"])]
    if g["gain_name"]:
        rows.append((g["gain_name"], g["gain"], p["gain"]))
    rows.append((f"{g['wc_name']}, rad/s", g["wc"], p["wc"]))
    lines.append(f"{'':24s}{'tuned':>14s}{'paper':>14s}")
    for name, a, b in rows:
        lines.append(f"{name:24s}{a:14.5g}{b:14.5g}")
    m, q = r["margins"], r["paper_margins"]

    def fmt(x, scale=1.0, f="{:.3f}"):
        return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f.format(x * scale)

    def verdict(x):
        return ("yes " if x["stable"] else "NO ") + fmt(x["spectral_radius"], f="{:.5f}")

    lines.append(f"{'stable (rho)':24s}{verdict(m):>14s}{verdict(q):>14s}")
    def interval(gm, j):
        lo, hi = gm[j] if gm else (math.nan, math.nan)
        return f"[{fmt(lo, f='{:.2f}')}, {fmt(hi, f='{:.2f}')}]"

    for j in range(4):
        lines.append(f"{f'gain on i_{j + 1}':24s}{interval(m['gain_margin'], j):>14s}"
                     f"{interval(q['gain_margin'], j):>14s}")
    lines.append(f"{'least loop damping':24s}{fmt(m['least_damping']):>14s}{fmt(q['least_damping']):>14s}")
    lines.append(f"{'delay margin, ms':24s}{fmt(m['siso_delay_margin_s'], 1e3):>14s}"
                 f"{fmt(q['siso_delay_margin_s'], 1e3):>14s}")
    lines.append(f"{'  all four, steps':24s}{fmt(m['delay_margin_steps'], f='{:.0f}'):>14s}"
                 f"{fmt(q['delay_margin_steps'], f='{:.0f}'):>14s}")
    lines.append(f"(the gain model's largest error against the stages' Jacobian: {r['search']['model_error_max']:.1e})")
    return "\n".join(lines)

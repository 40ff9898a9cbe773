"""The paper's claims about its tuning studies (Sec. 4.1), judged one by one on a sweep's table.

Each :class:`Claim` names the columns it needs; a table without them leaves the claim "not in this sweep".
A verdict is ``agrees``, ``partly``, ``disagrees`` or ``not evaluable`` (the points it needs did not run or
failed), with the numbers it rests on. The rules (what "much worse" or "near the minimum" means here) are
stated in each claim's ``rule``, so a reader can disagree with the rule rather than with a hidden threshold.
The ``note`` says what differs between the simulated plate and the test bed that bears on the claim; the
report prints it where the simulation does not agree.

Scores: the mean over the three sensors of the RMS of e_hat_k (um); a point that is not stable has no score.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from . import realisability
from .figures import ALPHA, KD, KP, WC, rms, stable
from .table import number

AGREES, PARTLY, DISAGREES, NOT_EVALUABLE, NOT_IN_SWEEP = ("agrees", "partly", "disagrees", "not evaluable",
                                                         "not in this sweep")


@dataclass(frozen=True)
class Verdict:
    status: str
    detail: str


@dataclass(frozen=True)
class Claim:
    key: str
    figure: str
    text: str  #: the paper's claim
    rule: str  #: how it is judged here
    needs: tuple  #: columns the table must have
    judge: Callable
    note: str  #: what differs in the simulation, bearing on this claim
    law: str | None = None  #: rows of this controller.law only (when the table has that column)

    def evaluate(self, rows) -> Verdict:
        if not rows or any(c not in rows[0] for c in self.needs):
            return Verdict(NOT_IN_SWEEP, "needs " + ", ".join(self.needs))
        if self.law is not None and "controller.law" in rows[0]:
            rows = [r for r in rows if r["controller.law"] == self.law]
            if not rows:
                return Verdict(NOT_IN_SWEEP, f"no points of law {self.law}")
        try:
            return self.judge(rows)
        except _Missing as exc:
            return Verdict(NOT_EVALUABLE, str(exc))


class _Missing(Exception):
    pass


def score(row) -> float:
    """Mean RMS of e_hat over the three sensors, um; NaN if not stable."""
    if not stable(row):
        return math.nan
    r = rms(row)
    return sum(r) / 3 if all(math.isfinite(x) for x in r) else math.nan


def _at(rows, **where) -> dict:
    """The row whose columns equal the given values (names with '__' for '.', e.g. estimator__alpha=4)."""
    want = {k.replace("__", "."): float(v) for k, v in where.items()}
    for r in rows:
        if all(math.isclose(number(r.get(c, "")), v, rel_tol=1e-9) for c, v in want.items()):
            return r
    raise _Missing("no point at " + ", ".join(f"{c} = {v:g}" for c, v in want.items()))


def _fmt(x: float) -> str:
    return "–" if not math.isfinite(x) else f"{x:.3g} µm"


def _median(xs) -> float:
    xs = sorted(xs)
    if not xs:
        return math.nan
    n = len(xs)
    return xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])


def _low_alpha(rows) -> Verdict:
    low = [r for r in rows if number(r[ALPHA]) in (2.0, 3.0)]
    high = [r for r in rows if number(r[ALPHA]) > 3.0]
    if not low or not high:
        raise _Missing("needs points with alpha = beta in {2, 3} and above 3")
    lo = _median([score(r) for r in low if math.isfinite(score(r))])
    hi = _median([score(r) for r in high if math.isfinite(score(r))])
    detail = (f"median score of the stable points, α = β ∈ {{2, 3}}: {_fmt(lo)} ({sum(stable(r) for r in low)} "
              f"of {len(low)} stable); α = β > 3: {_fmt(hi)} ({sum(stable(r) for r in high)} of {len(high)} stable)")
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise _Missing(detail + "; a group without stable points")
    ratio = lo / hi
    detail += f"; ratio {ratio:.1f}"
    return Verdict(AGREES if ratio >= 2 else PARTLY if ratio > 1 else DISAGREES, detail)


def _best_design(rows) -> Verdict:
    paper = _at(rows, estimator__alpha=4, estimator__wc=840)
    cand = []
    for r in rows:
        s = score(r)
        if not math.isfinite(s):
            continue
        try:
            ok = realisability.assess(number(r[ALPHA]), number(r.get("estimator.beta", r[ALPHA])),
                                      number(r[WC])).direct_ok
        except ValueError:
            ok = False
        if ok:
            cand.append((s, number(r[ALPHA]), number(r[WC])))
    if not cand:
        raise _Missing("no stable, realisable point")
    cand.sort()
    best = cand[0]
    s = score(paper)
    if not math.isfinite(s):
        why = paper.get('reason') or 'metrics'
        return Verdict(DISAGREES, f"α = β = 4, ω_c = 840 rad/s is not stable here ({why}); "
                                  f"best: α = β = {best[1]:g}, ω_c = {best[2]:g} rad/s, {_fmt(best[0])}")
    rank = 1 + sum(c[0] < s for c in cand)
    detail = (f"α = β = 4, ω_c = 840 rad/s: {_fmt(s)}, rank {rank} of {len(cand)} stable realisable points; "
              f"best: α = β = {best[1]:g}, ω_c = {best[2]:g} rad/s, {_fmt(best[0])}")
    return Verdict(AGREES if rank == 1 else PARTLY if s <= 1.1 * best[0] else DISAGREES, detail)


def _unrealisable_corner(rows) -> Verdict:
    x = realisability.assess(8, 8, 540)
    return Verdict(AGREES if not x.direct_ok else DISAGREES,
                   f"n_s = {x.n_s}: modelled {x.direct_share * 100:.0f} % of the cycle with the direct FIR "
                   f"(limit n_s < {realisability.direct_limit()}); {x.recursive_share * 100:.0f} % recursive")


def _kp_kd(rows) -> Verdict:
    paper = _at(rows, controller__kp=5000, controller__kd=195)
    if not stable(paper):
        return Verdict(DISAGREES, f"k_p = 5000, k_d = 195 is not stable here ({paper.get('reason') or 'metrics'})")
    ok = [r for r in rows if stable(r)]
    ratios, parts = [], []
    for k in range(3):
        best = min(ok, key=lambda r: rms(r)[k])
        ratio = rms(paper)[k] / rms(best)[k]
        ratios.append(ratio)
        parts.append(f"ê_{k + 1}: {_fmt(rms(paper)[k])} = {ratio:.2f} × the minimum {_fmt(rms(best)[k])} at "
                     f"({number(best[KP]):g}, {number(best[KD]):g})")
    status = AGREES if max(ratios) <= 1.25 else PARTLY if max(ratios) <= 2 else DISAGREES
    return Verdict(status, "; ".join(parts))


def _gain_claim(col: str, best_value: float | None = None, unstable_value: float | None = None,
                stable_value: float | None = None):
    """A judge for Fig. 8: the lowest score at best_value, instability at unstable_value, stable at stable_value."""

    def judge(rows) -> Verdict:
        parts, hits, total = [], 0, 0
        scored = sorted((score(r), number(r[col])) for r in rows if math.isfinite(score(r)))
        if best_value is not None:
            total += 1
            if not scored:
                raise _Missing("no stable point")
            at = score(_at(rows, **{col.replace(".", "__"): best_value}))
            lowest = scored[0]
            hit = math.isclose(lowest[1], best_value, rel_tol=1e-9)
            hits += hit
            parts.append(f"lowest score at {lowest[1]:g} ({_fmt(lowest[0])}); at {best_value:g}: "
                         f"{_fmt(at) if math.isfinite(at) else 'not stable'}")
        if unstable_value is not None:
            total += 1
            r = _at(rows, **{col.replace(".", "__"): unstable_value})
            hits += not stable(r)
            parts.append(f"{unstable_value:g} is " + (f"not stable ({r.get('reason') or 'metrics'})" if not stable(r)
                                                     else f"stable ({_fmt(score(r))})"))
        if stable_value is not None:
            total += 1
            r = _at(rows, **{col.replace(".", "__"): stable_value})
            hits += stable(r)
            parts.append(f"{stable_value:g} is " + (f"stable ({_fmt(score(r))})" if stable(r) else
                                                   f"not stable ({r.get('reason') or 'metrics'})"))
        return Verdict(AGREES if hits == total else PARTLY if hits else DISAGREES, "; ".join(parts))

    return judge


def _better(col: str, better: float, worse: float):
    def judge(rows) -> Verdict:
        a, b = score(_at(rows, **{col.replace(".", "__"): better})), score(_at(rows, **{col.replace(".", "__"): worse}))
        detail = f"{better:g}: {_fmt(a) if math.isfinite(a) else 'not stable'}; {worse:g}: " \
                 f"{_fmt(b) if math.isfinite(b) else 'not stable'}"
        if not math.isfinite(a):
            return Verdict(DISAGREES, detail)
        if not math.isfinite(b):
            return Verdict(AGREES, detail + f" ({worse:g} not stable)")
        return Verdict(AGREES if a < b else DISAGREES, detail + f"; ratio {a / b:.2f}")
    return judge


def _chosen_near_best(col: str, chosen: float):
    def judge(rows) -> Verdict:
        scored = sorted((score(r), number(r[col])) for r in rows if math.isfinite(score(r)))
        if not scored:
            raise _Missing("no stable point")
        s = score(_at(rows, **{col.replace(".", "__"): chosen}))
        best = scored[0]
        detail = f"{chosen:g}: {_fmt(s) if math.isfinite(s) else 'not stable'}; lowest at {best[1]:g} ({_fmt(best[0])})"
        if not math.isfinite(s):
            return Verdict(DISAGREES, detail)
        return Verdict(AGREES if math.isclose(best[1], chosen) else PARTLY if s <= 1.25 * best[0] else DISAGREES,
                       detail + f"; {s / best[0]:.2f} × the lowest")
    return judge


_SIM = ("the simulated plate has no unmodelled dynamics beyond those of maglev_plant_sim.truth (a bending mode, "
        "current lag, mild saturation, the controller's model off by a few per cent), so its errors are several "
        "times smaller than the test bed's and its stability margins differ")

CLAIMS = (
    Claim("alpha_low", "fig4", "α = β ∈ {2, 3} gives much larger RMS values than α = β > 3.",
          "median score of the stable points with α = β ∈ {2, 3} at least twice that with α = β > 3 (more "
          "than once: partly); stability itself is Fig. 6's question",
          (ALPHA, WC), _low_alpha,
          "the cause the paper names, the discretisation error J_n of the low orders (Fig. 5, Table 1), is "
          "reproduced exactly by maglev_control.algdiff; a different outcome would come from the plant: " + _SIM),
    Claim("best_design", "fig4", "α = β = 4 with ω_c = 840 rad/s gives the smallest RMS values.",
          "rank of (4, 840 rad/s) among the stable points realisable with the direct FIR: 1 agrees, within 10 % "
          "of the best is partly", (ALPHA, WC), _best_design,
          "the RMS surface is flat near its minimum and " + _SIM + "; the simulated sensor noise (1 µm, 0.5 µm "
          "quantisation) sets how much a longer window gains"),
    Claim("unrealisable", "fig6", "Some combinations, e.g. ω_c = 540 rad/s with α = β = 8, need windows too long "
          "for the real-time hardware.", "the modelled share of the cycle of the direct FIR exceeds 100 %",
          (ALPHA, WC), _unrealisable_corner,
          "modelled, not measured: the paper's one timing (49.7 % at n_s = 261) scaled with the convolutions"),
    Claim("kp_kd", "fig7", "k_p = 5000 s⁻² and k_d = 195 s⁻¹ lie near the minimum of all three RMS values.",
          "each RMS of (5000, 195) within 1.25 × the stable minimum of that sensor (within 2 ×: partly)",
          (KP, KD), _kp_kd,
          "the k_p-k_d optimum depends on the loop's delay and noise: " + _SIM),
    Claim("gamma_v", "fig8", "γ_v = 0.6 gives the lowest RMS value, and γ_v = 0.5 is unstable.",
          "lowest score at γ_v = 0.6, and γ_v = 0.5 not stable (one of the two: partly)",
          ("controller.gamma_v",), _gain_claim("controller.gamma_v", best_value=0.6, unstable_value=0.5),
          "γ_v scales the whole feedback of (14); the value where the loop loses stability depends on the "
          "delay and gain margins of the plant: " + _SIM, law="mfc_v"),
    Claim("gamma_F", "fig8", "γ_F = 0.84 kg⁻¹ (from the model, (15) and Table 2) was unstable on the test bed, "
          "so 1.0 kg⁻¹ was used.", "γ_F = 0.84 not stable and γ_F = 1.0 stable (one of the two: partly)",
          ("controller.gamma_F",), _gain_claim("controller.gamma_F", unstable_value=0.84, stable_value=1.0),
          "the paper suspects model errors; the simulated truth differs from the controller's model only by the "
          "documented few per cent, so a model-based 0.84 need not fail here", law="mfc_F"),
    Claim("gamma_u", "fig8", "γ_u = 1.4·10⁻⁵ m³/(A² s²) does better than 1.6·10⁻⁵.",
          "score at 1.4·10⁻⁵ below the score at 1.6·10⁻⁵", ("controller.gamma_u",),
          _better("controller.gamma_u", 1.4e-5, 1.6e-5),
          "γ_u = λ γ_F follows from the identified force model (λ^-1/2 = 250 A s/(kg m³)^1/2); the simulated "
          "magnets follow that model up to the documented d_j(h) errors: " + _SIM, law="mfc_u"),
    Claim("gamma_i0", "fig8", "γ_i0 = 40 m/(A s²) was chosen from Fig. 8.",
          "lowest score at 40 agrees; within 1.25 × the lowest: partly", ("controller.gamma_i0",),
          _chosen_near_best("controller.gamma_i0", 40.0),
          "at 2 mm the simulated plate's physical current gain is 11.4 m/(A s²) by (2), Table 2 and Fig. 3 "
          "(γ_i0 = 22.9), against γ_i(2 mm) = 20 with γ_i0 = 40: the law overestimates its gain 1.75-fold, "
          "and law (21) alone must cancel the magnets' negative stiffness through the delayed estimate "
          "(docs/results.md)", law="mfc_i"),
)


def evaluate(rows) -> list[tuple[Claim, Verdict]]:
    """Every claim with its verdict on `rows` (claims whose columns are missing: "not in this sweep")."""
    return [(c, c.evaluate(rows)) for c in CLAIMS]

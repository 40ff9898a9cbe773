"""The report of one sweep: ``DIR/report.md`` and ``DIR/report.html`` (same content, images beside them).

What it holds: how the sweep was run (command, engine, M, scenario, date), the counts (stable, aborted and
why, failed), the paper's claims that the table can judge with their verdicts (:mod:`.claims`), and the
figures (:mod:`.figures`) with their captions. ``DIR/points.csv`` is the data; ``DIR/sweep.yaml`` the spec.
"""
from __future__ import annotations

import datetime
import html
from collections import Counter
from pathlib import Path

from . import claims as claim_rules
from . import realisability
from .figures import FigureResult, stable

REALISABILITY_TEXT = (
    "Unrealisable, modelled: the paper's MFC took 49.7 % of the 31.25 µs cycle with a direct FIR of n_s = 261 "
    "(Sec. 4.2). Scaled with the multiply-accumulates of the convolutions (4 sums over n_s + 1 samples), a "
    f"direct FIR exceeds the sample period from n_s = {realisability.direct_limit()} on "
    f"({realisability.direct_limit(realisability.MBC_SHARE)} if the MBC's 11.6 % is taken as a fixed part). "
    "The recursive evaluation (maglev_control.recursive_fir) needs O(α + β) operations per sample whatever "
    "n_s; priced the same way it takes 10–22 % of the cycle over the whole grid.")


def _reason_kind(reason: str) -> str:
    if not reason:
        return "completed, not stable by the metrics"
    head = reason.split(":", 1)[0]
    return {"invalid": "invalid parameter", "error": "numerical error"}.get(head, head.split(" at t")[0])


def summary(rows) -> dict:
    """Counts of a table: points, stable, and the not-stable ones by reason."""
    reasons = Counter(_reason_kind(r.get("reason", "")) for r in rows if not stable(r))
    return {"points": len(rows), "stable": sum(stable(r) for r in rows), "reasons": dict(reasons.most_common())}


def _claim_rows(rows, figure_keys):
    out = []
    for claim, verdict in claim_rules.evaluate(rows):
        if verdict.status == claim_rules.NOT_IN_SWEEP:
            continue
        out.append((claim, verdict))
    return out


def write(out_dir, spec, rows, figures: list[FigureResult], run_info: dict) -> Path:
    """Write report.md and report.html into out_dir; returns the HTML's path.

    run_info: {"command", "engine", "block", "seconds"} of this invocation (shown as given).
    """
    out = Path(out_dir)
    when = datetime.datetime.now().astimezone().isoformat(timespec="seconds")
    s = summary(rows)
    judged = _claim_rows(rows, spec.figures)
    facts = [("sweep", spec.name), ("description", spec.description), ("generated", when),
             ("command", run_info.get("command", "")), ("engine", run_info.get("engine", "")),
             ("control period", f"M = {run_info.get('block')} sample(s) at 32 kHz"
                                + (" (the paper's rate)" if run_info.get("block") == 1 else "")),
             ("scenario", spec.scenario), ("abort rule", f"|ê_k| < {spec.stabilised.max_error * 1e6:g} µm over "
                                                         f"{spec.stabilised.at - spec.stabilised.window:g}–"
                                                         f"{spec.stabilised.at:g} s, and never lost (1.5 mm) or "
                                                         f"handed to the fallback law"),
             ("points", f"{s['points']}, {s['stable']} stable"),
             ("wall time of this invocation", f"{run_info.get('seconds', 0):.0f} s")]
    md = [f"# maglev sweep {spec.name}", ""]
    md += [f"- **{k}**: {v}" for k, v in facts if v not in ("", None)]
    md += ["", "Data: [points.csv](points.csv), spec: [sweep.yaml](sweep.yaml).", ""]
    if s["reasons"]:
        md += ["## Points that are not stable", "", "| why | points |", "|---|---|"]
        md += [f"| {k} | {n} |" for k, n in s["reasons"].items()] + [""]
    caveat = None if run_info.get("block") == 1 else (
        f"These points ran at M = {run_info.get('block')} (control every {run_info.get('block')} samples), not at "
        f"the paper's M = 1: the longer control period adds delay, which favours short windows and small gains, "
        f"so the verdicts below are about that rate, not the paper's.")
    if judged:
        md += ["## The paper's claims", ""] + ([caveat, ""] if caveat else [])
        md += ["| claim | rule | simulated | verdict |", "|---|---|---|---|"]
        for claim, v in judged:
            md.append(f"| {claim.text} | {claim.rule} | {v.detail} | **{v.status}** |")
        md.append("")
        why = [(c, v) for c, v in judged if v.status not in (claim_rules.AGREES,)]
        if why:
            md += ["Where the simulation does not agree (or cannot tell):", ""]
            md += [f"- *{c.text}* {v.status}: {c.note}." for c, v in why] + [""]
    if "fig6" in spec.figures or "fig4" in spec.figures:
        md += ["## Unrealisable", "", REALISABILITY_TEXT, ""]
    md += ["## Figures", ""]
    for f in figures:
        if f.path is not None:
            md += [f"### {f.title}", "", f"![{f.title}]({f.name})", "", f.caption, ""]
        else:
            md += [f"### {f.title}", "", f"Not drawn: {f.missing}", ""]
    (out / "report.md").write_text("\n".join(md), encoding="utf-8")

    esc = html.escape
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>maglev sweep {esc(spec.name)}</title>",
             "<style>body{font-family:sans-serif;max-width:1400px;margin:1em auto;padding:0 1em}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:.3em .6em;"
             "vertical-align:top;font-size:14px}img{max-width:100%}figcaption{font-size:14px;max-width:1100px}"
             ".agrees{color:#1a7f37}.disagrees{color:#c62828}.partly{color:#b26a00}</style></head><body>",
             f"<h1>maglev sweep {esc(spec.name)}</h1>", "<ul>"]
    parts += [f"<li><b>{esc(k)}</b>: {esc(str(v))}</li>" for k, v in facts if v not in ("", None)]
    parts += ["</ul>", '<p>Data: <a href="points.csv">points.csv</a>, spec: <a href="sweep.yaml">sweep.yaml</a>.</p>']
    if s["reasons"]:
        parts += ["<h2>Points that are not stable</h2>", "<table><tr><th>why</th><th>points</th></tr>"]
        parts += [f"<tr><td>{esc(k)}</td><td>{n}</td></tr>" for k, n in s["reasons"].items()] + ["</table>"]
    if judged:
        parts += ["<h2>The paper's claims</h2>"] + ([f"<p><b>{esc(caveat)}</b></p>"] if caveat else [])
        parts += ["<table><tr><th>claim</th><th>rule</th><th>simulated</th><th>verdict</th></tr>"]
        for claim, v in judged:
            parts.append(f"<tr><td>{esc(claim.text)}</td><td>{esc(claim.rule)}</td><td>{esc(v.detail)}</td>"
                         f'<td class="{esc(v.status.replace(" ", "-"))}"><b>{esc(v.status)}</b></td></tr>')
        parts.append("</table>")
        why = [(c, v) for c, v in judged if v.status != claim_rules.AGREES]
        if why:
            parts += ["<p>Where the simulation does not agree (or cannot tell):</p>", "<ul>"]
            parts += [f"<li><i>{esc(c.text)}</i> {esc(v.status)}: {esc(c.note)}.</li>" for c, v in why]
            parts.append("</ul>")
    if "fig6" in spec.figures or "fig4" in spec.figures:
        parts += ["<h2>Unrealisable</h2>", f"<p>{esc(REALISABILITY_TEXT)}</p>"]
    parts.append("<h2>Figures</h2>")
    for f in figures:
        if f.path is not None:
            parts.append(f'<figure><h3>{esc(f.title)}</h3><img src="{esc(f.name)}" alt="{esc(f.title)}">'
                         f"<figcaption>{esc(f.caption)}</figcaption></figure>")
        else:
            parts.append(f"<h3>{esc(f.title)}</h3><p>Not drawn: {esc(f.missing or '')}</p>")
    parts.append("</body></html>")
    path = out / "report.html"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path

"""One report of a set of runs: Table 3 beside the paper's values, per-run metrics and the figures of Sec. 4.

:func:`write_report` writes out_dir/report.md (Markdown, images referenced
relatively) and out_dir/report.html (the same content; images referenced
relatively, or embedded as base64 with embed=True so the one file can be
moved on its own), plus the PNG figures of :mod:`maglev_bringup.results.figures`.
The table is the text of ``maglev sim table3`` (:func:`.tables.table3_text`):
RMS of e_hat in um, the paper's value in parentheses; cells not among the runs
show nan. Figures whose experiment is not among the runs are listed as missing.
"""
from __future__ import annotations

import base64
import datetime
import html
from pathlib import Path

from .figures import FigureResult, group_runs, write_figures
from .metrics import RunMetrics
from .tables import metrics_table, table3_text


def _summaries(runs: dict, table: dict) -> list[str]:
    out = []
    for e, row in runs.items():
        for law in row:
            m = table.get(e, {}).get(law)
            if m is not None and {"rms_um", "max_abs_um", "recovery_ms", "saturation_ms", "stable"} <= set(m):
                out.append(RunMetrics(**{k: m[k] for k in ("rms_um", "max_abs_um", "recovery_ms", "saturation_ms",
                                                           "stable", "verdict") if k in m}).summary(f"{e} with {law}"))
    return out


def _markdown(title: str, when: str, runs: dict, table_text, summaries, figures: list[FigureResult]) -> str:
    lines = [f"# {title}", "", f"Generated {when} from {sum(len(r) for r in runs.values())} run(s): "
             + "; ".join(f"{e} ({', '.join(row)})" for e, row in runs.items()) + ".", "", "## Table 3", ""]
    if table_text is None:
        lines += ["No experiment of Table 3 among the runs.", ""]
    else:
        lines += ["RMS of ê_k over each experiment's evaluation window, µm; the paper's value in parentheses.", "",
                  "```text", table_text, "```", ""]
    if summaries:
        lines += ["## Runs", "", "```text", "\n".join(summaries), "```", ""]
    lines += ["## Figures", ""]
    for f in figures:
        if f.path is not None:
            lines += [f"### {f.title}", "", f"![{f.title}]({f.name})", "", f.caption, ""]
    missing = [f for f in figures if f.path is None]
    if missing:
        lines += ["## Missing figures", ""] + [f"- {f.title} (`{f.name}`): {f.missing}" for f in missing] + [""]
    return "\n".join(lines)


def _html(title: str, when: str, runs: dict, table_text, summaries, figures: list[FigureResult], embed: bool) -> str:
    esc = html.escape
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">', f"<title>{esc(title)}</title>",
             "<style>body{font-family:sans-serif;max-width:1400px;margin:1em auto;padding:0 1em}"
             "pre{background:#f6f6f6;padding:.6em;overflow-x:auto;font-size:12px}"
             "figure{margin:1.5em 0}img{max-width:100%}figcaption{font-size:14px;max-width:1100px}</style>",
             "</head><body>", f"<h1>{esc(title)}</h1>",
             f"<p>Generated {esc(when)} from {sum(len(r) for r in runs.values())} run(s): "
             + esc("; ".join(f"{e} ({', '.join(row)})" for e, row in runs.items())) + ".</p>", "<h2>Table 3</h2>"]
    if table_text is None:
        parts.append("<p>No experiment of Table 3 among the runs.</p>")
    else:
        parts += ["<p>RMS of ê<sub>k</sub> over each experiment's evaluation window, µm; the paper's value in "
                  "parentheses.</p>", f"<pre>{esc(table_text)}</pre>"]
    if summaries:
        parts += ["<h2>Runs</h2>", f"<pre>{esc(chr(10).join(summaries))}</pre>"]
    parts.append("<h2>Figures</h2>")
    for f in figures:
        if f.path is None:
            continue
        src = ("data:image/png;base64," + base64.b64encode(Path(f.path).read_bytes()).decode("ascii")) if embed \
            else f.name
        parts.append(f'<figure id="{esc(Path(f.name).stem)}"><h3>{esc(f.title)}</h3>'
                     f'<img src="{esc(src)}" alt="{esc(f.title)}"><figcaption>{esc(f.caption)}</figcaption></figure>')
    missing = [f for f in figures if f.path is None]
    if missing:
        parts += ["<h2>Missing figures</h2>", "<ul>"]
        parts += [f"<li>{esc(f.title)} (<code>{esc(f.name)}</code>): {esc(f.missing or '')}</li>" for f in missing]
        parts.append("</ul>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(runs, out_dir, table: dict | None = None, title: str = "maglev report",
                 embed: bool = False) -> Path:
    """Write the figures, out_dir/report.md and out_dir/report.html; returns the HTML report's path.

    runs: run dicts (runs.load_run / run_from_log) as a list, {law: run} or {experiment: {law: run}}.
    table: {experiment: {law: metrics dict}} (offline.table3.run_table3); default: computed from runs.
    embed: put the PNGs into the HTML as base64 (else referenced relatively, next to it).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    grouped = group_runs(runs)
    table = metrics_table(grouped) if table is None else table
    figures = write_figures(grouped, out)
    table_text = table3_text(table)
    summaries = _summaries(grouped, table)
    when = datetime.datetime.now().isoformat(timespec="seconds")
    (out / "report.md").write_text(_markdown(title, when, grouped, table_text, summaries, figures), encoding="utf-8")
    path = out / "report.html"
    path.write_text(_html(title, when, grouped, table_text, summaries, figures, embed), encoding="utf-8")
    return path

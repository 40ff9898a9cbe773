"""One report of a set of runs: Table 3 beside the paper's values, per-run metrics and the figures of Sec. 4.

:func:`write_report` writes out_dir/report.md (Markdown, images referenced
relatively) and out_dir/report.html (the same content; images referenced
relatively, or embedded as base64 with embed=True so the one file can be
moved on its own), plus the PNG figures of :mod:`maglev_bringup.results.figures`.
In report.md the table is the text of ``maglev sim table3`` (:func:`.tables.table3_text`):
RMS of e_hat in um, the paper's value in parentheses; cells not among the runs
show nan. Figures whose experiment is not among the runs are listed as missing.

report.html reads as a page and works offline (no script or style from the network):

- Table 3 as an HTML table (:func:`table3_html`): one cell per experiment and law
  (``data-experiment``, ``data-law``) with the three sensors' RMS beside the paper's value,
  its class the verdict (``verdict-stable``, ``verdict-unstable``, ``not-run``), the verdict's
  reason on hover (``title``);
- the runs as a table that sorts by any column on a click (:func:`runs_html`: law, experiment,
  RMS per sensor, max |e_hat|, saturation, recovery time, verdict; a few lines of inline
  script), each run linked to the figure that shows it;
- each figure with its caption, and what the paper's figure shows and what differs here
  (:data:`PAPER_FIGURES`).
"""
from __future__ import annotations

import base64
import datetime
import html
from pathlib import Path

from maglev_control.laws import LAWS

from ..scenarios import TABLE3_EXPERIMENTS
from .figures import LAW_LABELS, FigureResult, group_runs, write_figures
from .metrics import RunMetrics
from .tables import PAPER_TABLE3, ROW_NAMES, metrics_table, table3_text

#: What the paper's figure shows, and what differs in this report's figure of the same name.
PAPER_FIGURES = {
    "fig11_tracking.png": ("Fig. 11 of the paper: the lab plate's measured y_1 (ahead of the reference), the "
                           "reference y_r,1 and the delay-compensated y_1 under MFC law (14), on the set-point "
                           "transition 2 -> 5 -> 2 mm, and the errors.",
                           "Here the plate is simulated (Table 2's model, bending mode and sensor noise of "
                           "maglev_plant_sim), so the curves are smoother than the measurement."),
    "fig12_tilt.png": ("Fig. 12 of the paper: tilting the plate with MFC law (17): three references with their "
                       "own transition times, the errors and the disturbance estimates, showing the decoupling of "
                       "the three ultra-local models.",
                       "Simulated plate; the same references and law."),
    "fig13_faults.png": ("Fig. 13 of the paper: every law's response to the abrupt additive actuator fault on "
                         "i_1; about 150 ms back to 2 mm, MFC law (14) with about half the MBC's error.",
                         "Here the multiplicative actuator fault and the sensor fault are drawn as well, when "
                         "they are among the runs."),
    "fig14_disturbance.png": ("Fig. 14 of the paper: the disturbance estimates of MFC laws (14) and (17) after "
                              "the additive actuator fault, beside the MBC: the pseudo inverse against "
                              "F_d,4 = (F_2 + F_3)/2.",
                              "Here every law that ran is drawn."),
    "fig15_sensor_fault.png": ("Fig. 15 of the paper: f_hat_v,1 of MFC law (14) against eta_hat_1 + g of the MBC "
                               "after the 0.2 mm sensor step, and the step responses of the filters.",
                               "Here the errors and the disturbance estimates are drawn; the filters' step "
                               "responses are not."),
    "fig_switching.png": ("Not a figure of the paper.", "The live law switch of the graph (parameter law)."),
    "currents_saturation.png": ("Not a figure of the paper.", "The commanded currents of every run and where "
                                "they were at their limit."),
}
#: The figure that shows an experiment's runs (the runs table links there).
EXPERIMENT_FIGURE = {"vertical": "fig11_tracking", "tilt": "fig12_tilt", "actuator_additive": "fig13_faults",
                     "actuator_multiplicative": "fig13_faults", "sensor_step": "fig15_sensor_fault",
                     "switching": "fig_switching"}
_STYLE = ("body{font-family:sans-serif;max-width:1400px;margin:1em auto;padding:0 1em;color:#222}"
          "pre{background:#f6f6f6;padding:.6em;overflow-x:auto;font-size:12px}"
          "table{border-collapse:collapse;margin:.5em 0 1.5em}th,td{border:1px solid #ccc;padding:.3em .5em}"
          "th{background:#eee}td.num{text-align:right;font-variant-numeric:tabular-nums}"
          "td.cell{font-size:13px;white-space:nowrap;font-variant-numeric:tabular-nums}"
          ".verdict-stable{background:#e3f4e1}.verdict-unstable{background:#f9d9d6}.not-run{background:#f3f3f3;"
          "color:#999}.paper{color:#666}.k{color:#555;font-size:11px}"
          "table.sortable th{cursor:pointer}table.sortable th:after{content:' \\2195';color:#999}"
          "figure{margin:1.5em 0}img{max-width:100%}figcaption{font-size:14px;max-width:1100px}"
          "figcaption .paper-note{display:block;margin-top:.3em;color:#555}")
#: The runs table's sorting: a click on a header sorts by that column (numbers by data-value), again reverses.
_SORT_JS = """document.querySelectorAll('table.sortable').forEach(function(t){t.dataset.ready='1';
 t.querySelectorAll('th').forEach(function(th,i){th.addEventListener('click',function(){
  var b=t.tBodies[0],rows=Array.from(b.rows),up=th.dataset.dir!=='up';th.dataset.dir=up?'up':'down';
  rows.sort(function(r,s){var a=r.cells[i].dataset.value,c=s.cells[i].dataset.value;
   var x=parseFloat(a),y=parseFloat(c);var d=(isNaN(x)||isNaN(y))?String(a).localeCompare(String(c)):x-y;
   return up?d:-d;});rows.forEach(function(r){b.appendChild(r);});});});});"""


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
            note = " ".join(PAPER_FIGURES.get(f.name, ())).strip()
            lines += [f"### {f.title}", "", f"![{f.title}]({f.name})", "", f.caption, ""] + ([note, ""] if note else [])
    missing = [f for f in figures if f.path is None]
    if missing:
        lines += ["## Missing figures", ""] + [f"- {f.title} (`{f.name}`): {f.missing}" for f in missing] + [""]
    return "\n".join(lines)


def _verdict_class(m: dict | None) -> str:
    if m is None:
        return "not-run"
    return "verdict-stable" if m.get("stable") else "verdict-unstable"


def _num(x, fmt: str = ".1f") -> str:
    return "–" if x is None or x != x else format(x, fmt)


def table3_html(table: dict) -> str | None:
    """Table 3 of `table` ({experiment: {law: metrics dict}}) as an HTML table; None without a row of Table 3.

    Parameters
    ----------
    table : dict
        ``{experiment: {law: metrics dict}}`` (``RunMetrics.to_dict()``: rms_um in um, stable, verdict).

    Returns
    -------
    str or None
        A ``<table id="table3">`` with a row per experiment of Table 3 among the runs and a cell per law:
        ``y_k`` RMS (paper's value), class by the verdict, the verdict's reason in ``title``.
    """
    esc = html.escape
    rows = [e for e in TABLE3_EXPERIMENTS if e in table and e in PAPER_TABLE3]
    if not rows:
        return None
    out = ['<table id="table3"><thead><tr><th>Experiment</th>'
           + "".join(f"<th>{esc(LAW_LABELS.get(law, law))}</th>" for law in LAWS) + "</tr></thead><tbody>"]
    for e in rows:
        cells = []
        for law in LAWS:
            m = table[e].get(law)
            paper = PAPER_TABLE3[e][law]
            if m is None:
                lines = [f'<span class="k">y{k + 1}</span> – <span class="paper">({paper[k]:.1f})</span>'
                         for k in range(3)]
                why = "not among the runs"
            else:
                lines = [f'<span class="k">y{k + 1}</span> {_num(m["rms_um"][k])} '
                         f'<span class="paper">({paper[k]:.1f})</span>' for k in range(3)]
                why = m.get("verdict") or ("stable" if m.get("stable") else "not stable")
            cells.append(f'<td class="cell {_verdict_class(m)}" data-experiment="{esc(e)}" data-law="{esc(law)}" '
                         f'title="{esc(why)}">' + "<br>".join(lines) + "</td>")
        out.append(f"<tr><th>{esc(ROW_NAMES.get(e, e))}</th>" + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def runs_html(runs: dict, table: dict, figures: list[FigureResult]) -> str | None:
    """The runs as a sortable HTML table, each linked to the figure that shows it; None without metrics.

    Parameters
    ----------
    runs : dict
        ``{experiment: {law: run}}``.
    table : dict
        ``{experiment: {law: metrics dict}}``.
    figures : list of FigureResult
        The report's figures (a run links to its experiment's figure when it was drawn, else to the currents).

    Returns
    -------
    str or None
        A ``<table id="runs" class="sortable">``; numeric cells carry ``data-value`` for the sort.
    """
    esc = html.escape
    drawn = {Path(f.name).stem for f in figures if f.path is not None}
    head = [("law", "Law"), ("experiment", "Experiment"), ("rms1", "RMS ê<sub>1</sub> µm"),
            ("rms2", "RMS ê<sub>2</sub> µm"), ("rms3", "RMS ê<sub>3</sub> µm"), ("max", "max |ê| µm"),
            ("sat", "saturation ms"), ("rec", "recovery ms"), ("verdict", "verdict"), ("fig", "figure")]
    body = []
    for e, row in runs.items():
        for law in row:
            m = table.get(e, {}).get(law)
            if m is None or "rms_um" not in m:
                continue
            fig = EXPERIMENT_FIGURE.get(e)
            fig = fig if fig in drawn else ("currents_saturation" if "currents_saturation" in drawn else None)
            mx = max(m.get("max_abs_um") or [float("nan")])
            rec = m.get("recovery_ms")
            verdict = m.get("verdict") or ("stable" if m.get("stable") else "not stable")
            nums = [*m["rms_um"][:3], mx, m.get("saturation_ms"), rec]
            cells = [f'<td data-value="{esc(law)}">{esc(LAW_LABELS.get(law, law))}</td>',
                     f'<td data-value="{esc(e)}">{esc(e)}</td>']
            cells += [f'<td class="num" data-value="{"" if v is None else v}">{_num(v)}</td>' for v in nums]
            cells.append(f'<td class="{_verdict_class(m)}" data-value="{esc(verdict)}">{esc(verdict)}</td>')
            cells.append(f'<td data-value="{esc(fig or "")}">'
                         + (f'<a href="#{esc(fig)}">{esc(fig)}</a>' if fig else "–") + "</td>")
            body.append(f'<tr data-experiment="{esc(e)}" data-law="{esc(law)}">' + "".join(cells) + "</tr>")
    if not body:
        return None
    return ('<table id="runs" class="sortable"><thead><tr>'
            + "".join(f'<th data-key="{k}">{label}</th>' for k, label in head)
            + "</tr></thead><tbody>" + "".join(body) + "</tbody></table>")


def _html(title: str, when: str, runs: dict, table: dict, figures: list[FigureResult], embed: bool) -> str:
    esc = html.escape
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">', f"<title>{esc(title)}</title>",
             f"<style>{_STYLE}</style>", "</head><body>", f"<h1>{esc(title)}</h1>",
             f"<p>Generated {esc(when)} from {sum(len(r) for r in runs.values())} run(s): "
             + esc("; ".join(f"{e} ({', '.join(row)})" for e, row in runs.items())) + ".</p>", "<h2>Table 3</h2>"]
    t3 = table3_html(table)
    if t3 is None:
        parts.append("<p>No experiment of Table 3 among the runs.</p>")
    else:
        parts += ["<p>RMS of ê<sub>k</sub> over each experiment's evaluation window, µm, for the sensors y<sub>1"
                  "</sub>..y<sub>3</sub>; the paper's value in parentheses. Green: stable, red: not stable (lost, "
                  "landed, or still oscillating at the window's end; the reason on hover), grey: not among the "
                  "runs.</p>", t3]
    runs_table = runs_html(runs, table, figures)
    if runs_table:
        parts += ["<h2>Runs</h2>", "<p>Click a column's header to sort by it (again: the other way).</p>",
                  runs_table]
    parts.append("<h2>Figures</h2>")
    for f in figures:
        if f.path is None:
            continue
        src = ("data:image/png;base64," + base64.b64encode(Path(f.path).read_bytes()).decode("ascii")) if embed \
            else f.name
        paper, here = PAPER_FIGURES.get(f.name, ("", ""))
        note = (f'<span class="paper-note">{esc(paper)} {esc(here)}</span>' if paper or here else "")
        parts.append(f'<figure id="{esc(Path(f.name).stem)}"><h3>{esc(f.title)}</h3>'
                     f'<img src="{esc(src)}" alt="{esc(f.title)}"><figcaption>{esc(f.caption)}{note}</figcaption>'
                     "</figure>")
    missing = [f for f in figures if f.path is None]
    if missing:
        parts += ["<h2>Missing figures</h2>", "<ul>"]
        parts += [f"<li>{esc(f.title)} (<code>{esc(f.name)}</code>): {esc(f.missing or '')}</li>" for f in missing]
        parts.append("</ul>")
    if runs_table:
        parts.append(f"<script>{_SORT_JS}</script>")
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
    path.write_text(_html(title, when, grouped, table, figures, embed), encoding="utf-8")
    return path

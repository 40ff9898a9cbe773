"""Table 3: the RMS of e_hat per experiment, law and channel, beside the paper's values.

A *table* is {experiment: {law: metrics dict}} (``RunMetrics.to_dict()``), from
the in-process cells (``maglev sim table3``) or from runs (:func:`metrics_table`).
:func:`format_table3` is the text ``maglev sim table3`` prints; :func:`table3_json`
the object its ``--json`` prints (and ``maglev analyze`` over several bags).
"""
from __future__ import annotations

import math

from maglev_control.laws import LAWS

from ..scenarios import TABLE3_EXPERIMENTS
from .runs import metrics_of

#: Table 3 of the paper, RMS of e_hat in um: {experiment: {law: [y1, y2, y3]}}.
PAPER_TABLE3 = {
    "vertical": {"mbc": [8.1, 11.7, 7.5], "mfc_v": [5.1, 6.2, 4.2], "mfc_F": [6.0, 7.8, 6.5],
                 "mfc_u": [6.6, 8.6, 8.8], "mfc_i": [31.4, 31.4, 31.0]},
    "tilt": {"mbc": [6.2, 4.7, 3.4], "mfc_v": [3.6, 2.3, 1.8], "mfc_F": [4.6, 3.8, 3.8],
             "mfc_u": [4.5, 4.0, 5.0], "mfc_i": [24.6, 15.9, 19.9]},
    "actuator_additive": {"mbc": [37.2, 6.5, 10.7], "mfc_v": [20.1, 3.6, 5.6], "mfc_F": [22.3, 5.0, 5.3],
                          "mfc_u": [23.8, 6.3, 6.7], "mfc_i": [29.9, 10.9, 16.8]},
    "actuator_multiplicative": {"mbc": [46.4, 8.6, 13.5], "mfc_v": [27.2, 4.9, 7.2], "mfc_F": [42.8, 7.7, 11.3],
                                "mfc_u": [29.4, 6.3, 6.9], "mfc_i": [35.3, 12.0, 18.6]},
    "sensor_step": {"mbc": [41.9, 10.6, 10.4], "mfc_v": [56.4, 8.8, 5.7], "mfc_F": [45.8, 21.0, 24.9],
                    "mfc_u": [17.0, 14.6, 19.2], "mfc_i": [46.1, 28.6, 50.3]},
}
#: Row names of Table 3.
ROW_NAMES = {"vertical": "Vertical movement", "tilt": "Tilting the plate", "actuator_additive": "Additive fault i_1",
             "actuator_multiplicative": "Multiplicative fault i_1", "sensor_step": "Sensor fault y_1"}
_NOT_RUN = {"rms_um": [math.nan] * 3, "stable": True}


def format_table3(results: dict) -> str:
    """The table as text: RMS of e_hat in um, the paper's value in parentheses ("-": none), "!" where not stable."""
    head = f"{'Experiment':26s}{'Sensor':7s}" + "".join(f"{law:>18s}" for law in LAWS)
    lines = ["RMS of e_hat in um: simulated (paper)", head, "-" * len(head)]
    for e, row in results.items():
        for k in range(3):
            cells = []
            for law in LAWS:
                m = row[law]
                sim = m["rms_um"][k]
                mark = "" if m["stable"] else "!"
                paper = PAPER_TABLE3.get(e, {}).get(law)  # None: a law the paper does not have
                cells.append(f"{sim:9.1f}{mark:1s}(" + (f"{paper[k]:5.1f}" if paper else f"{'-':>5s}") + ")")
            lines.append(f"{(ROW_NAMES.get(e, e) if k == 0 else ''):26s}{'y_' + str(k + 1):7s}"
                         + "".join(f"{c:>18s}" for c in cells))
    lines.append("! = not stable (lost, landed, or still oscillating at the window's end: results.metrics)")
    return "\n".join(lines)


def table3_json(results: dict) -> dict:
    """{experiments: {e: {law: rms_um}}, stable: {e: {law: bool}}, paper: Table 3}: the --json object of
    `maglev sim table3` and of `maglev analyze` over several bags."""
    return {"experiments": {e: {law: m["rms_um"] for law, m in row.items()} for e, row in results.items()},
            "stable": {e: {law: m["stable"] for law, m in row.items()} for e, row in results.items()},
            "paper": PAPER_TABLE3}


def table3_text(table: dict) -> str | None:
    """Table 3 of `table` ({experiment: {law: metrics dict}}) as `maglev sim table3` prints it; None if empty.

    Only Table 3's experiments, in its row order; a law not run shows nan.
    """
    rows = {e: {law: table[e].get(law, _NOT_RUN) for law in LAWS} for e in TABLE3_EXPERIMENTS
            if e in table and e in PAPER_TABLE3}
    if not rows:
        return None
    text = format_table3(rows)
    if any(law not in table[e] for e in rows for law in LAWS):
        text += "\nnan = this law was not among the runs"
    return text


def metrics_table(runs: dict) -> dict:
    """{experiment: {law: metrics dict}} of grouped runs ({experiment: {law: run}})."""
    return {e: {law: metrics_of(run).to_dict() for law, run in row.items()} for e, row in runs.items()}

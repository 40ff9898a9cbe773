"""`maglev analyze BAG... [--json] [--out DIR]`: the paper's metrics, Table 3, figures and a report from bags."""
from __future__ import annotations

import json
import sys

from ..results.figures import group_runs
from ..results.report import write_report
from ..results.runs import load_run, metrics_of
from ..results.tables import metrics_table, table3_json, table3_text


def add_parser(sub) -> None:
    """Add `maglev analyze` to the subparsers `sub`."""
    a = sub.add_parser("analyze", help="the paper's metrics (and figures, report) from recorded bags")
    a.add_argument("bags", nargs="+", help="rosbag2 directories")
    a.add_argument("--json", action="store_true", help="one JSON object (one bag: the keys of `maglev sim --json`; "
                                                        "several: {experiments: {EXPERIMENT: {LAW: rms}}})")
    a.add_argument("--out", metavar="DIR", help="write the figures of Sec. 4 (PNG) and report.md/report.html to DIR")
    a.add_argument("--allow-gaps", action="store_true", help="compute the metrics of a bag that misses blocks "
                   "anyway (refused otherwise); its summary, JSON and figures are marked incomplete")
    a.set_defaults(func=run)


def run(args) -> int:
    """`maglev analyze`."""
    return analyze_bags(args.bags, args.out, args.json, allow_gaps=args.allow_gaps)


def analyze_bags(bags, out=None, as_json: bool = False, allow_gaps: bool = False, failed=None) -> int:
    """Metrics of each bag; several bags, or a suite (failed not None): Table 3 beside the paper's values
    (--json: the object `maglev sim table3 --json` prints, with the suite's "failed" runs); out: figures and
    report. An incomplete bag is refused (BagError naming the topic and the span) unless allow_gaps, which marks
    it. failed: the suite's runs that did not finish, (experiment, law, reason). Returns the exit status: 1 if a
    run of the suite failed."""
    runs = [load_run(path, allow_gaps=allow_gaps) for path in bags]
    results = [(path, run["info"], metrics_of(run)) for path, run in zip(bags, runs)]
    report = str(write_report(runs, out)) if out else None
    table = metrics_table(group_runs(runs)) if len(results) > 1 or failed is not None else None
    if as_json:
        if table is not None and failed is not None:
            print(json.dumps({**table3_json(table), "failed": [{"experiment": e, "law": law, "reason": why}
                                                               for e, law, why in failed]}))
        elif len(results) == 1:
            path, info, m = results[0]
            missing = {"missing": runs[0]["missing"]} if runs[0].get("missing") else {}
            print(json.dumps({"law": info["law"], "experiment": info["experiment"], **m.to_dict(), **missing}))
        else:
            print(json.dumps(table3_json(table)))
    else:
        for (path, info, m), run in zip(results, runs):
            print(m.summary(f"{path}: {info['experiment']} with {info['law']}"))
            for line in run.get("missing", []):
                print(f"  INCOMPLETE BAG (--allow-gaps): {line}")
        text = table3_text(table) if table else None
        if text:
            print(text)
        for e, law, why in failed or ():
            print(f"FAILED RUN {e}/{law}: {why}")
    if report is not None:  # with --json, stdout holds the JSON object alone
        print(f"report: {report}", file=sys.stderr if as_json else sys.stdout)
    return 1 if failed else 0

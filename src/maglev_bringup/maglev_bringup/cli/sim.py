"""`maglev sim`: one experiment in-process, or `maglev sim table3`: the 25 cells of Table 3."""
from __future__ import annotations

import json
import sys
import time

from maglev_control.laws import LAWS

from .. import config as configuration
from ..errors import MaglevError
from ..offline.simulation import PAPER_BLOCK
from ..offline.table3 import run_table3, simulate_run
from ..results.report import write_report
from ..results.tables import format_table3, table3_json
from ..scenarios import available
from .output import Progress
from .overrides import apply_sets


def add_parser(sub) -> None:
    """Add `maglev sim` to the subparsers `sub`."""
    s = sub.add_parser("sim", help="in-process closed-loop simulation (`maglev sim table3` for Table 3)")
    s.add_argument("what", nargs="?", help="'table3' runs all 25 cells of Table 3")
    s.add_argument("--law", choices=LAWS)
    s.add_argument("--experiment", metavar="NAME|FILE.yaml",
                   help=f"a shipped scenario ({', '.join(available())}) or the path of a scenario YAML file")
    s.add_argument("--fs", type=float, help="sample rate, Hz (default from the configuration: 32000)")
    s.add_argument("--block", type=int,
                   help="block size M: samples per control period (default 1: the paper's 32 kHz control; the "
                        "graph's M is block_size in the configuration)")
    s.add_argument("--seed", type=int, help="noise seed")
    s.add_argument("--params", help="parameters file (default: the package's maglev.yaml)")
    s.add_argument("--set", dest="overrides", action="append", default=[], metavar="NODE.PARAM=VALUE",
                   help="override one parameter of the file for one node (repeatable; VALUE is YAML, e.g. "
                        "controller.gamma_i0=25), as `maglev launch --set` does")
    s.add_argument("--jobs", type=int, help="worker processes for table3 (default 2)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--out", metavar="DIR",
                   help="also write the figures of Sec. 4 and report.md/.html of the run(s) to DIR")
    s.set_defaults(func=run)


def run(args) -> int:
    """One run (--experiment) or Table 3 (`table3`)."""
    if args.what == "table3":
        return _table3(args)
    if args.what is not None:
        raise MaglevError(f"unknown sim target {args.what!r} (only 'table3')")
    if args.experiment is None:
        raise MaglevError("sim needs --experiment (or the target 'table3')")
    t0 = time.perf_counter()
    label = f"{args.experiment}/{args.law}" if args.law else args.experiment
    r = simulate_run(args.experiment, args.law, _config(args), args.fs, _block(args), args.seed,
                     progress=None if args.json else Progress(label), keep_run=bool(args.out))
    wall = time.perf_counter() - t0
    if args.json:
        print(json.dumps({"law": r.law, "experiment": args.experiment, **r.metrics.to_dict(),
                          "sim_seconds": r.scenario.duration, "wall_seconds": wall}))
    else:
        print(r.metrics.summary(f"{args.experiment} with {r.law}"))
        print(f"  {r.scenario.duration:.2f} s simulated in {wall:.1f} s wall")
    if args.out:
        report = write_report([r.run], args.out, title=f"maglev sim {r.scenario.name} with {r.law}")
        _say_report(report, args.json)
    return 0


def _table3(args) -> int:
    t0 = time.perf_counter()
    runs = {} if args.out else None
    results = run_table3(args.fs, _block(args), args.seed, _config(args),
                         progress=None if args.json else Progress("table3", None), jobs=args.jobs, runs=runs)
    if args.json:
        print(json.dumps({**table3_json(results), "wall_seconds": time.perf_counter() - t0}))
    else:
        print(format_table3(results))
        print(f"(25 runs in {time.perf_counter() - t0:.0f} s wall)")
    if runs is not None:
        _say_report(write_report(runs, args.out, table=results, title="maglev sim table3"), args.json)
    return 0


def _config(args):
    """The parameters file (--params), or with --set the configuration loaded from it with the overrides in."""
    if not args.overrides:
        return args.params
    return apply_sets(args.overrides, configuration.load(args.params), args.params)


def _block(args) -> int:
    """--block, else the paper's rate (offline.simulation.PAPER_BLOCK: M = 1)."""
    return PAPER_BLOCK if args.block is None else args.block


def _say_report(path, as_json: bool) -> None:
    """The report's path; with --json on stderr (stdout holds the JSON object alone)."""
    print(f"report: {path}", file=sys.stderr if as_json else sys.stdout)

"""``maglev sweep``: the tuning studies of Sec. 4.1 (Figs. 4, 6, 7, 8), or any spec file, on Dask.

    maglev sweep fig4|fig6|fig7|fig8 [--out DIR] [--json]      the paper's grids (shipped specs)
    maglev sweep --spec FILE.yaml [--out DIR]                   any parameters of maglev.yaml
    maglev sweep ... --block M                                  M samples per control step (default 1)
    maglev sweep ... --scheduler tcp://HOST:PORT                an existing Dask cluster
    maglev sweep --list                                         the shipped specs

:func:`add_parser` adds the sub-command, :func:`run` turns its arguments into calls on
:mod:`maglev_bringup.sweep`. stdout holds only the answer (with ``--json`` one JSON object, the last
line); notes and the progress bar go to stderr. A user error raises SweepError (``maglev: error: ...``,
exit status 2).
"""
from __future__ import annotations

import json
import shlex
import sys
import time
from pathlib import Path

from ..errors import SweepError
from ..sweep import engine
from ..sweep import spec as specs
from ..sweep.progress import Progress, clock
from ..sweep.table import Table


def add_parser(sub) -> None:
    """Add `maglev sweep` to the subparsers `sub`."""
    p = sub.add_parser("sweep", help="parameter sweeps of Sec. 4.1 (Figs. 4, 6, 7, 8) on Dask, with a report",
                       description="Run a sweep: one closed-loop run of the Sec. 4.1 procedure per point, in "
                                   "parallel on Dask, into DIR/points.csv (resumable), figures and a report.")
    p.add_argument("name", nargs="?", metavar="SWEEP", help="a shipped sweep: " + ", ".join(specs.available()))
    p.add_argument("--spec", metavar="FILE.yaml", help="a sweep spec file instead of a shipped sweep "
                                                      "(format: docs/sweeps.md)")
    p.add_argument("--out", metavar="DIR", help="where the table, figures and report go (default "
                                                "runs/sweep_<name>); an existing table there is resumed")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line of stdout")
    p.add_argument("--block", type=int, metavar="M",
                   help="samples per control step for every point (default: the spec's, normally 1 = 32 kHz)")
    p.add_argument("--seed", type=int, help="noise seed of every point (default: the spec's or the configuration's)")
    p.add_argument("--params", metavar="FILE", help="base parameters file (default: the package's maglev.yaml)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run on an existing Dask scheduler (default: a LocalCluster for this sweep)")
    p.add_argument("--workers", type=int, metavar="N", help="LocalCluster worker processes (default: one per core)")
    p.add_argument("--serial", action="store_true", help="run every point in this process, without Dask")
    p.add_argument("--no-report", action="store_true", help="only the table: no figures, no report")
    p.add_argument("--list", action="store_true", help="list the shipped sweeps and exit")
    p.set_defaults(func=run)


def _list() -> int:
    for name in specs.available():
        s = specs.load(name)
        print(f"{name:12s} {len(s):4d} points  {s.description}")
    return 0


def _command(args) -> str:
    """The command line as typed (when this process is `maglev`), else the sweep's own options."""
    if sys.argv and Path(sys.argv[0]).name == "maglev" and sys.argv[1:2] == ["sweep"]:
        return "maglev " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    opts = [args.name or f"--spec {args.spec}"] + [f"--{k.replace('_', '-')} {v}" for k, v in
                                                   (("out", args.out), ("block", args.block), ("seed", args.seed),
                                                    ("params", args.params), ("scheduler", args.scheduler),
                                                    ("workers", args.workers)) if v is not None]
    return "maglev sweep " + " ".join(opts + (["--serial"] if args.serial else []))


def run(args) -> int:
    t0 = time.perf_counter()
    if args.list:
        return _list()
    if bool(args.name) == bool(args.spec):
        raise SweepError("sweep needs a shipped sweep (" + ", ".join(specs.available()) + ") or --spec FILE.yaml, "
                         "not both")
    if args.serial and (args.scheduler or args.workers):
        raise SweepError("--serial runs without Dask: it takes no --scheduler or --workers")
    if args.scheduler and args.workers:
        raise SweepError("--workers sizes the LocalCluster; with --scheduler the cluster's workers are used")
    spec = specs.load(args.spec or args.name)
    from ..sweep import points as point_runs  # numba and the simulator: only when a sweep runs (start-up time)
    cfg = point_runs.load_config(args.params)
    pts = point_runs.make_points(spec, cfg, block=args.block, seed=args.seed)
    out = Path(args.out or f"runs/sweep_{spec.name}")
    table = Table(out, spec.columns()).open()
    if spec.text:
        (out / "sweep.yaml").write_text(spec.text, encoding="utf-8")
    order = [p.config_hash for p in pts]
    todo = [p for p in pts if p.config_hash not in table]
    before = [table.rows[h] for h in order if h in table.rows]
    blocks = sorted({p.block for p in pts})
    block_text = str(blocks[0]) if len(blocks) == 1 else "/".join(map(str, blocks))

    def note(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    note(f"maglev sweep {spec.name}: {len(pts)} points at M = {block_text} ({spec.scenario}); "
         f"{len(before)} already in {table.path}, {len(todo)} to run")
    progress = Progress(f"sweep {spec.name}", len(pts), done=len(before),
                        stable=sum(r["stable"] == "true" for r in before))

    def on_start(where: str) -> None:
        note(f"maglev sweep {spec.name}: running on {where}")
        progress.start()

    def on_row(point, row) -> None:
        cells = table.append(row)
        progress.update(cells["stable"] == "true")

    try:
        if todo:
            outcome = engine.execute(todo, on_row, scheduler=args.scheduler, workers=args.workers,
                                     serial=args.serial, log=note, on_start=on_start)
        else:
            outcome = engine.Outcome(where="nothing to run (every point is in the table)")
    finally:
        progress.close()
        table.close(order)
    rows = [table.rows[h] for h in order if h in table.rows]
    n_stable = sum(r["stable"] == "true" for r in rows)
    figures, report_path = [], None
    if outcome.interrupted:
        note(f"maglev sweep {spec.name}: interrupted; {len(rows)} of {len(pts)} points are in {table.path} "
             f"(run the same command again to resume)")
    elif not args.no_report:
        from ..sweep import report  # matplotlib: only when figures are drawn (start-up time)
        from ..sweep.figures import write_figures
        results = write_figures(rows, spec.figures, out)
        figures = [str(f.path) for f in results if f.path is not None]
        report_path = report.write(out, spec, rows, results, {
            "command": _command(args),
            "engine": outcome.where, "block": blocks[0] if len(blocks) == 1 else block_text,
            "seconds": time.perf_counter() - t0})
    if outcome.failed:
        note(f"maglev sweep {spec.name}: {len(outcome.failed)} point(s) failed as tasks and have no row; "
             f"a re-run tries them again")
    seconds = time.perf_counter() - t0
    if args.json:
        print(json.dumps({"sweep": spec.name, "points": len(rows), "stable": n_stable, "table": str(table.path),
                          "figures": figures, "seconds": round(seconds, 3),
                          "report": str(report_path) if report_path else None, "failed": len(outcome.failed),
                          "interrupted": outcome.interrupted}))
    else:
        print(f"{spec.name}: {len(rows)} of {len(pts)} points, {n_stable} stable (M = {block_text}; "
              f"{outcome.where}; {clock(seconds)})")
        print(f"table: {table.path}")
        if report_path:
            print(f"report: {report_path}")
    if outcome.interrupted:
        return 130
    return 1 if outcome.failed else 0

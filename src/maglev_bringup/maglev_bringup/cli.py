"""The `maglev` command.

    maglev design ...                     differentiator design (Appendix A)
    maglev sim --law L --experiment E     one in-process run
    maglev sim table3                     all 25 cells of Table 3
    maglev launch [--mode M] [--network]  the ROS 2 graph, one process per node
    maglev nodes | topics | param ... | fault ...   ros2 node/topic/param/service for machines without ros2
    maglev experiment NAME --law L        one of Section 4's experiments through the graph
    maglev experiment suite               every experiment and law through the graph, bags, report (the demo)
    maglev analyze BAG... [--out DIR]     the paper's metrics, Table 3, figures and a report from bags
    maglev monitor [--once]               a live terminal view of the running graph
    maglev sweep fig4|fig6|fig7|fig8      the tuning studies of Sec. 4.1 on Dask (maglev_bringup.sweep)

Errors a user can cause (bad file, unknown law or experiment) print one line
`maglev: error: ...` and exit with status 2, never a traceback.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

from maglev_control.laws import LAWS

from .metrics import PAPER_TABLE3

SIM_EXPERIMENTS = ("lift_off", "vertical", "tilt", "actuator_additive", "actuator_multiplicative", "sensor_step")


class Progress:
    """A one-line progress bar on stderr (only when it is a terminal or forced)."""

    def __init__(self, label: str, enabled: bool | None = None):
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._last = -1

    def __call__(self, done: float, total: float) -> None:
        if not self.enabled or total <= 0:
            return
        pct = int(100 * min(done / total, 1.0))
        if pct == self._last:
            return
        self._last = pct
        bar = "#" * (pct // 4) + "-" * (25 - pct // 4)
        sys.stderr.write(f"\r{self.label} [{bar}] {pct:3d}% ({done:.2f}/{total:.2f} s sim)")
        if pct >= 100:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _run_cell(args):
    """One (experiment, law) run; a top-level function so worker processes can run it."""
    experiment, law, fs, block, seed, config = args
    from . import config as configuration
    from .metrics import evaluate_log
    from .scenarios import load
    from .simulation import simulate
    scenario = load(experiment)
    cfg = configuration.load(config)
    log = simulate(scenario, law=law, cfg=cfg, fs=fs, block=block, seed=seed)
    return experiment, law, evaluate_log(log, scenario).to_dict()


def cmd_sim(args) -> int:
    if args.what == "table3":
        return cmd_table3(args)
    if args.what is not None:
        raise SystemExit(f"maglev: error: unknown sim target {args.what!r} (only 'table3')")
    if args.experiment is None:
        raise SystemExit("maglev: error: sim needs --experiment (or the target 'table3')")
    from . import config as configuration
    from .metrics import evaluate_log
    from .scenarios import load
    from .simulation import simulate
    scenario = load(args.experiment)
    cfg = configuration.load(args.params)
    law = args.law or cfg["controller"].get("law", "mbc")
    t0 = time.perf_counter()
    log = simulate(scenario, law=law, cfg=cfg, fs=args.fs, block=args.block, seed=args.seed,
                   progress=None if args.json else Progress(f"{args.experiment}/{law}"))
    wall = time.perf_counter() - t0
    m = evaluate_log(log, scenario)
    out = {"law": law, "experiment": args.experiment, **m.to_dict(),
           "sim_seconds": scenario.duration, "wall_seconds": wall}
    if args.json:
        print(json.dumps(out))
    else:
        print(m.summary(f"{args.experiment} with {law}"))
        print(f"  {scenario.duration:.2f} s simulated in {wall:.1f} s wall")
    if getattr(args, "out", None):
        from .analysis import differentiator_delay, run_from_log
        from .report import write_report
        run = run_from_log(log, scenario, law, differentiator_delay(cfg, args.fs))
        report = write_report([run], args.out, title=f"maglev sim {scenario.name} with {law}")
        print(f"report: {report}", file=sys.stderr if args.json else sys.stdout)
    return 0


def table3_cells(fs=None, block=None, seed=None, config=None):
    from .scenarios import TABLE3_EXPERIMENTS
    return [(e, law, fs, block, seed, config) for e in TABLE3_EXPERIMENTS for law in LAWS]


def run_table3(fs=None, block=None, seed=None, config=None, jobs=None, progress=None, runs=None) -> dict:
    """{experiment: {law: metrics dict}}; a dict `runs` also receives {experiment: {law: run}} (for figures)."""
    cells = table3_cells(fs, block, seed, config)
    results: dict = {}
    jobs = jobs or min(2, os.cpu_count() or 1)
    worker = _run_cell
    if runs is not None:
        from .analysis import simulate_cell as worker
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for i, (e, law, m, *run) in enumerate(pool.map(worker, cells)):
            results.setdefault(e, {})[law] = m
            if run:
                runs.setdefault(e, {})[law] = run[0]
            if progress:
                progress(i + 1, len(cells))
    return results


def format_table3(results: dict) -> str:
    names = {"vertical": "Vertical movement", "tilt": "Tilting the plate", "actuator_additive": "Additive fault i_1",
             "actuator_multiplicative": "Multiplicative fault i_1", "sensor_step": "Sensor fault y_1"}
    head = f"{'Experiment':26s}{'Sensor':7s}" + "".join(f"{law:>18s}" for law in LAWS)
    lines = ["RMS of e_hat in um: simulated (paper)", head, "-" * len(head)]
    for e, row in results.items():
        for k in range(3):
            cells = []
            for law in LAWS:
                m = row[law]
                sim = m["rms_um"][k]
                mark = "" if m["stable"] else "!"
                cells.append(f"{sim:9.1f}{mark:1s}({PAPER_TABLE3[e][law][k]:5.1f})")
            lines.append(f"{(names.get(e, e) if k == 0 else ''):26s}{'y_' + str(k + 1):7s}" + "".join(f"{c:>18s}" for c in cells))
    lines.append("! = not stable (error bound exceeded or landed)")
    return "\n".join(lines)


def table3_json(results: dict) -> dict:
    """{experiments: {e: {law: rms_um}}, stable: {e: {law: bool}}, paper: Table 3}: the --json object of
    `maglev sim table3` and of `maglev analyze` over several bags."""
    return {"experiments": {e: {law: m["rms_um"] for law, m in row.items()} for e, row in results.items()},
            "stable": {e: {law: m["stable"] for law, m in row.items()} for e, row in results.items()},
            "paper": PAPER_TABLE3}


def cmd_table3(args) -> int:
    t0 = time.perf_counter()
    runs = {} if getattr(args, "out", None) else None
    results = run_table3(args.fs, args.block, args.seed, args.params,
                         progress=None if args.json else Progress("table3", None), jobs=args.jobs, runs=runs)
    if args.json:
        print(json.dumps({**table3_json(results), "wall_seconds": time.perf_counter() - t0}))
    else:
        print(format_table3(results))
        print(f"(25 runs in {time.perf_counter() - t0:.0f} s wall)")
    if runs is not None:
        from .report import write_report
        report = write_report(runs, args.out, table=results, title="maglev sim table3")
        print(f"report: {report}", file=sys.stderr if args.json else sys.stdout)  # stdout: the JSON alone
    return 0


def cmd_design(args) -> int:
    from maglev_control import design_cli
    return design_cli.run(args)


def cmd_launch(args) -> int:
    from . import launcher
    return launcher.run(args)


class _Parser(argparse.ArgumentParser):
    """A usage error is one line on stderr (exit status 2): `maglev sim: error: argument --law: invalid choice ...`."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="maglev", description="Model-free vs model-based control of a magnetically supported plate.")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("design", help="design an algebraic differentiator (Appendix A)")
    from maglev_control import design_cli
    design_cli.add_arguments(d)
    d.set_defaults(func=cmd_design)
    s = sub.add_parser("sim", help="in-process closed-loop simulation (`maglev sim table3` for Table 3)")
    s.add_argument("what", nargs="?", help="'table3' runs all 25 cells of Table 3")
    s.add_argument("--law", choices=LAWS)
    s.add_argument("--experiment", metavar="NAME|FILE.yaml",
                   help=f"a shipped scenario ({', '.join(SIM_EXPERIMENTS)}) or the path of a scenario YAML file")
    s.add_argument("--fs", type=float, help="sample rate, Hz (default from the configuration: 32000)")
    s.add_argument("--block", type=int, help="block size M: samples per control period (default from the configuration)")
    s.add_argument("--seed", type=int, help="noise seed")
    s.add_argument("--params", help="parameters file (default: the package's maglev.yaml)")
    s.add_argument("--jobs", type=int, help="worker processes for table3 (default 2)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--out", metavar="DIR", help="also write the figures of Sec. 4 and report.md/.html of the run(s) to DIR")
    s.set_defaults(func=cmd_sim)
    from . import launcher
    la = sub.add_parser("launch", help="start the ROS 2 graph, one process per node (no `launch` package needed)",
                        description="Start the maglev graph, one process per node.")
    launcher.add_arguments(la)
    la.set_defaults(func=cmd_launch)
    from . import analysis, experiment, ros_cli
    ros_cli.add_arguments(sub)
    experiment.add_arguments(sub)
    analysis.add_arguments(sub)
    from . import monitor
    monitor.add_arguments(sub)
    from .sweep import cli as sweep_cli
    sweep_cli.add_arguments(sub)
    return p


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def main(argv=None) -> int:
    """Run one command. Errors a user can cause print one line `maglev: error: ...` and exit 2:
    ConfigError, ScenarioError, BagError and other ValueErrors (what validation raises for a bad
    file or value), and files that cannot be read or written. Anything else is a bug and keeps its
    traceback; MAGLEV_DEBUG=1 shows the traceback of the one-line errors too.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    debug = os.environ.get("MAGLEV_DEBUG", "") not in ("", "0")
    try:
        return args.func(args) or 0
    except KeyboardInterrupt:
        return 130
    except ValueError as exc:  # ConfigError, ScenarioError, BagError, validation of values
        if debug:
            raise
        print(f"maglev: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except (FileNotFoundError, FileExistsError, IsADirectoryError, NotADirectoryError, PermissionError) as exc:
        if debug:
            raise
        what = f"{exc.strerror}: {exc.filename}" if exc.filename else _one_line(exc)
        print(f"maglev: error: {what}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

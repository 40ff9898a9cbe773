"""`maglev analyze BAG... [--json] [--out DIR]`: the paper's metrics, figures and a report from recorded bags.

A bag written by `maglev experiment --bag` (or by `ros2 bag record` of the same
topics) holds the controller's commands (y_r, y_hat, e_hat, f_hat, law per
control step), the allocator's currents and saturation flags, the estimator's
estimates (the conditioned measurement y and the differentiator delay) and, on
/maglev/experiment, the run's description (experiment, law, evaluation
window, fault time). The metrics are those of `maglev sim`
(maglev_bringup.metrics), so a lockstep bag gives the in-process numbers.

A *run* is a dict of per-control-step arrays, SI units (s, m, A, m/s^2), the
same whether it comes from a bag (:func:`load_run`) or from the in-process
simulator (:func:`run_from_log`):

=========  ========  =====================================================
key        shape     content
=========  ========  =====================================================
info       dict      experiment, law, duration, evaluation, fault_time
t          (n,)      control instants, s
y_r        (n, 3)    reference the controller used, m
y_hat      (n, 3)    the active law's filtered measurement, m
e_hat      (n, 3)    y_hat - y_r, m
f_hat      (n, 3)    the active law's disturbance estimate, m/s^2
law        (n,)      active law per step ("land": no law in charge)
saturated  (n, 4)    current limited, per magnet
y          (n, 3)    conditioned measurement (if recorded), m
currents   (n, 4)    commanded currents i_1..i_4 (if recorded), A
coil/gaps  (n, 4)    simulated truth: coil currents, A; air gaps, m (if recorded)
delay      float     differentiator delay delta_t (if known), s
=========  ========  =====================================================
"""
from __future__ import annotations

import json
import sys

import numpy as np

from maglev_control.laws import LAWS
from maglev_msgs_py import contract

from .bag import BagError, bag_info, read_bag
from .metrics import evaluate


def load_run(path) -> dict:
    """The arrays of one recorded run and its description (keys: see the module docstring).

    y, currents, coil/gaps and delay are there when the bag holds the estimator's
    estimates, the allocator's currents and the plate's state (maglev experiment --bag
    records them all); the metrics need only the commands and the saturation flags.
    """
    from maglev_msgs_py import convert
    info, commands, saturated = None, {}, {}
    extra: dict = {"y": {}, "delay": {}, "currents": {}, "coil": {}, "gaps": {}}
    topics = [contract.EXPERIMENT, contract.COMMAND, contract.CURRENTS]  # read_bag names any of these missing
    topics += [t for t in (contract.ESTIMATES, contract.PLATE_STATE) if t in bag_info(path)]  # optional
    for topic, _, msg in read_bag(path, topics):
        if topic == contract.EXPERIMENT:
            info = json.loads(msg.data)
        elif topic == contract.COMMAND:
            commands[convert.stamp_ns(msg)] = convert.msg_to_values(msg, contract.command_spec(msg.name[0][:-1]))
        elif topic == contract.CURRENTS:
            c = convert.msg_to_values(msg, contract.CURRENTS_SPEC)
            saturated[convert.stamp_ns(msg)] = c["saturated"]
            extra["currents"][convert.stamp_ns(msg)] = c["i"]
        elif topic == contract.ESTIMATES:
            e = convert.msg_to_values(msg, contract.ESTIMATES_SPEC)
            extra["y"][convert.stamp_ns(msg)] = e["y"]
            extra["delay"][convert.stamp_ns(msg)] = e["delay"]
        else:
            p = convert.msg_to_values(msg, contract.PLATE_STATE_SPEC)
            extra["coil"][convert.stamp_ns(msg)] = p["coil"]
            extra["gaps"][convert.stamp_ns(msg)] = p["gap"]
    if info is None:
        raise BagError(f"{path}: no {contract.EXPERIMENT} message (record it with `maglev experiment --bag`)")
    if not commands:
        raise BagError(f"{path}: no messages on {contract.COMMAND}")
    missing = [k for k in ("experiment", "law", "duration", "evaluation", "fault_time")
               if not isinstance(info, dict) or k not in info]
    if missing:
        raise BagError(f"{path}: the {contract.EXPERIMENT} message lacks {', '.join(missing)}")
    return {"info": info, **run_arrays(commands, saturated, info["duration"], extra=extra)}


def run_arrays(commands: dict, saturated: dict, duration: float, n_max: int | None = None,
               extra: dict | None = None) -> dict:
    """Per control step arrays from {stamp ns: command values} and {stamp ns: saturation flags}.

    extra: optional {key: {stamp ns: value}} (y, currents, coil, gaps: arrays; delay:
    scalar) added as arrays over the same steps (NaN where a step has none); a key
    without any value is left out, and delay becomes one number (the median), s.
    """
    stamps = sorted(s for s in commands.keys() & saturated.keys() if s <= round(duration * 1e9))[:n_max]
    c = [commands[s] for s in stamps]
    run = {"t": np.array(stamps) * 1e-9, "e_hat": np.array([x["e_hat"] for x in c]),
           "y_hat": np.array([x["y_hat"] for x in c]), "y_r": np.array([x["y_r"] for x in c]),
           "f_hat": np.array([x["f_hat"] for x in c]),
           "law": [LAWS[int(x["law"])] if x["law"] >= 0 else "land" for x in c],
           "saturated": np.array([saturated[s] > 0.5 for s in stamps])}
    for key, values in (extra or {}).items():
        if not values:
            continue
        if key == "delay":
            run["delay"] = float(np.median(list(values.values())))
            continue
        width = np.size(next(iter(values.values())))
        run[key] = np.array([values.get(s, np.full(width, np.nan)) for s in stamps], dtype=float)
    return run


def differentiator_delay(cfg: dict | None = None, fs: float | None = None) -> float:
    """The differentiator delay delta_t of a configuration (config.load()), s; fs overrides f_s, Hz."""
    from maglev_control.stages import make_estimator

    from . import config as configuration
    params = dict((cfg or configuration.load())["estimator"])
    if fs is not None:
        params["fs"] = float(fs)
    return float(make_estimator(params).delay)


def run_from_log(log, scenario, law: str, delay: float | None = None) -> dict:
    """A run dict (the keys of load_run) from an in-process simulation log (simulation.Log)."""
    from .experiment import describe
    a = log.arrays()
    run = {k: v for k, v in a.items()}
    run["law"] = list(a["law"])
    run["info"] = describe(scenario, law)
    run["delay"] = differentiator_delay() if delay is None else float(delay)
    return run


def simulate_run(experiment: str, law: str, fs=None, block=None, seed=None, config=None):
    """One in-process run as (metrics dict, run dict); top-level so worker processes can run it."""
    from . import config as configuration
    from .metrics import evaluate_log
    from .scenarios import load
    from .simulation import simulate
    scenario = load(experiment)
    cfg = configuration.load(config)
    log = simulate(scenario, law=law, cfg=cfg, fs=fs, block=block, seed=seed)
    return evaluate_log(log, scenario).to_dict(), run_from_log(log, scenario, law, differentiator_delay(cfg, fs))


def simulate_cell(cell):
    """(experiment, law, metrics dict, run) of one cli.table3_cells() cell; top-level for worker processes."""
    experiment, law, fs, block, seed, config = cell
    m, run = simulate_run(experiment, law, fs, block, seed, config)
    return experiment, law, m, run


def metrics_of(run: dict):
    i = run["info"]
    return evaluate(run["t"], run["e_hat"], run["saturated"], tuple(i["evaluation"]), i["fault_time"], run["law"])


def write_outputs(runs: list, out_dir) -> str:
    """Figures and the report (report.md, report.html) of runs in out_dir; returns the report's path."""
    from .report import write_report
    return str(write_report(runs, out_dir))


def analyze_bags(bags, out=None, as_json: bool = False) -> int:
    """`maglev analyze`: metrics of each bag; several bags: Table 3 beside the paper's values (--json: the
    object `maglev sim table3 --json` prints); out: figures and report. Returns the exit code."""
    from .cli import table3_json
    from .figures import group_runs
    from .report import metrics_table, table3_text
    results, runs = [], []
    path = None
    try:
        for path in bags:
            run = load_run(path)
            results.append((path, run["info"], metrics_of(run)))
            runs.append(run)
    except BagError as exc:
        print(f"maglev: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # messages that are not what maglev records (layout, JSON); bugs keep their traceback
        print(f"maglev: error: bag {path}: unexpected message content: {' '.join(str(exc).split())}",
              file=sys.stderr)
        return 2
    report = write_outputs(runs, out) if out else None
    table = metrics_table(group_runs(runs)) if len(results) > 1 else None
    if as_json:
        if len(results) == 1:
            path, info, m = results[0]
            print(json.dumps({"law": info["law"], "experiment": info["experiment"], **m.to_dict()}))
        else:
            print(json.dumps(table3_json(table)))
    else:
        for path, info, m in results:
            print(m.summary(f"{path}: {info['experiment']} with {info['law']}"))
        text = table3_text(table) if table else None
        if text:
            print(text)
    if report is not None:  # with --json, stdout holds the JSON object alone
        print(f"report: {report}", file=sys.stderr if as_json else sys.stdout)
    return 0


def cmd_analyze(args) -> int:
    return analyze_bags(args.bags, getattr(args, "out", None), args.json)


def add_arguments(sub) -> None:
    a = sub.add_parser("analyze", help="the paper's metrics (and figures, report) from recorded bags")
    a.add_argument("bags", nargs="+", help="rosbag2 directories")
    a.add_argument("--json", action="store_true", help="one JSON object (one bag: the keys of `maglev sim --json`; "
                                                        "several: {experiments: {EXPERIMENT: {LAW: rms}}})")
    a.add_argument("--out", metavar="DIR", help="write the figures of Sec. 4 (PNG) and report.md/report.html to DIR")
    a.set_defaults(func=cmd_analyze)

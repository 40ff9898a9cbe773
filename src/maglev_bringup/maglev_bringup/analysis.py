"""`maglev analyze BAG... [--json]`: the paper's metrics from recorded bags (rosbags; no ROS needed).

A bag written by `maglev experiment --bag` (or by `ros2 bag record` of the same
topics) holds the controller's commands (y_r, y_hat, e_hat, law per control
step), the allocator's saturation flags and, on /maglev/experiment, the run's
description (experiment, law, evaluation window, fault time). The metrics are
those of `maglev sim` (maglev_bringup.metrics), so a lockstep bag gives the
in-process numbers.
"""
from __future__ import annotations

import json
import sys

import numpy as np

from maglev_control.laws import LAWS
from maglev_msgs_py import contract

from .bag import BagError, read_bag
from .metrics import evaluate


def load_run(path) -> dict:
    """The arrays of one recorded run and its description."""
    from maglev_msgs_py import convert
    info, commands, saturated = None, {}, {}
    for topic, _, msg in read_bag(path, [contract.EXPERIMENT, contract.COMMAND, contract.CURRENTS]):
        if topic == contract.EXPERIMENT:
            info = json.loads(msg.data)
        elif topic == contract.COMMAND:
            commands[convert.stamp_ns(msg)] = convert.msg_to_values(msg, contract.command_spec(msg.name[0][:-1]))
        else:
            saturated[convert.stamp_ns(msg)] = convert.msg_to_values(msg, contract.CURRENTS_SPEC)["saturated"]
    if info is None:
        raise BagError(f"{path}: no {contract.EXPERIMENT} message (record it with `maglev experiment --bag`)")
    if not commands:
        raise BagError(f"{path}: no messages on {contract.COMMAND}")
    return {"info": info, **run_arrays(commands, saturated, info["duration"])}


def run_arrays(commands: dict, saturated: dict, duration: float, n_max: int | None = None) -> dict:
    """Per control step arrays from {stamp ns: command values} and {stamp ns: saturation flags}."""
    stamps = sorted(s for s in commands.keys() & saturated.keys() if s <= round(duration * 1e9))[:n_max]
    c = [commands[s] for s in stamps]
    return {"t": np.array(stamps) * 1e-9, "e_hat": np.array([x["e_hat"] for x in c]),
            "y_hat": np.array([x["y_hat"] for x in c]), "y_r": np.array([x["y_r"] for x in c]),
            "f_hat": np.array([x["f_hat"] for x in c]),
            "law": [LAWS[int(x["law"])] if x["law"] >= 0 else "land" for x in c],
            "saturated": np.array([saturated[s] > 0.5 for s in stamps])}


def metrics_of(run: dict):
    i = run["info"]
    return evaluate(run["t"], run["e_hat"], run["saturated"], tuple(i["evaluation"]), i["fault_time"], run["law"])


def cmd_analyze(args) -> int:
    results = []
    try:
        for path in args.bags:
            run = load_run(path)
            results.append((path, run["info"], metrics_of(run)))
    except BagError as exc:
        print(f"maglev: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        if len(results) == 1:
            path, info, m = results[0]
            print(json.dumps({"law": info["law"], "experiment": info["experiment"], **m.to_dict()}))
        else:
            exps: dict = {}
            for _, info, m in results:
                exps.setdefault(info["experiment"], {})[info["law"]] = m.rms_um
            print(json.dumps({"experiments": exps}))
        return 0
    for path, info, m in results:
        print(m.summary(f"{path}: {info['experiment']} with {info['law']}"))
    return 0


def add_arguments(sub) -> None:
    a = sub.add_parser("analyze", help="the paper's metrics from recorded bags")
    a.add_argument("bags", nargs="+", help="rosbag2 directories")
    a.add_argument("--json", action="store_true", help="one JSON object (one bag: the keys of `maglev sim --json`; "
                                                        "several: {experiments: {EXPERIMENT: {LAW: rms}}})")
    a.set_defaults(func=cmd_analyze)

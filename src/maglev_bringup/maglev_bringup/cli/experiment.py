"""`maglev experiment NAME --law LAW` and `maglev experiment suite`: Section 4's experiments through the graph.

The runner is :mod:`maglev_bringup.graph.experiment`; the suite's bags are analysed as `maglev analyze`
does. The `experiment` executable (``ros2 run maglev_bringup experiment``) is :mod:`.ros_experiment`.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

from maglev_control.laws import LAWS

from ..errors import ExperimentError
from ..scenarios import SUITE, TABLE3_EXPERIMENTS, available
from . import analyze
from .output import Progress, answers_only


def add_parser(sub) -> None:
    """Add `maglev experiment` to the subparsers `sub`."""
    e = sub.add_parser("experiment", help="run one of Section 4's experiments through the ROS 2 graph",
                       description="NAME: a shipped scenario (" + ", ".join(available()) + "), the path of a "
                       "scenario YAML file, or `suite`: " + ", ".join(TABLE3_EXPERIMENTS) + " for every law and "
                       "switching once, each through its own graph and bag, then the analysis (Table 3, "
                       "figures, report).")
    e.add_argument("name", help="scenario name or YAML path, or suite")
    e.add_argument("--law", choices=LAWS, default="mbc")
    e.add_argument("--laws", nargs="+", choices=LAWS, help="suite: only these laws (default: all five)")
    e.add_argument("--jobs", type=int, default=2, help="suite: graphs at a time, each on its own domain id "
                   "(ROS_DOMAIN_ID + k; default 2)")
    e.add_argument("--experiments", nargs="+", choices=SUITE, help="suite: only these experiments")
    e.add_argument("--domain-ids", type=int, nargs="+", metavar="ID",
                   help="suite: the ROS domain ids of the parallel graphs (default ROS_DOMAIN_ID, +1, ...)")
    e.add_argument("--out", help="suite: directory of the bags and the report (default runs/suite_<time>)")
    e.add_argument("--mode", choices=("lockstep",), default="lockstep")
    e.add_argument("--params", help="parameters file (default: the package's maglev.yaml)")
    e.add_argument("--bag", help="record every /maglev topic, /diagnostics and /clock to this rosbag2 (MCAP) directory")
    e.add_argument("--json", action="store_true", help="print one JSON object (the keys of `maglev sim --json`)")
    e.add_argument("--container", action=argparse.BooleanOptionalAction, default=True,
                   help="the graph's nodes and the recorder in one process (default; about 3x faster in "
                        "lockstep, same results); --no-container: a process per node, as `maglev launch`")
    e.set_defaults(func=run)


def run(args) -> int:
    """One experiment through its own graph, or the suite."""
    from ..graph import experiment  # rclpy: imported when the command runs, so `maglev --help` works without ROS
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if args.name == "suite":
        return _suite(args, experiment)
    with answers_only():  # the middleware (Fast DDS) may log to stdout; keep stdout for the result alone
        res = experiment.run_experiment(args.name, args.law, args.mode, args.params,
                                        progress=None if args.json else Progress(f"{args.name}/{args.law} (graph)"),
                                        bag=args.bag, container=args.container)
    print_metrics(res["metrics"], args.law, args.name, args.json)
    return 0


def _suite(args, experiment) -> int:
    out = args.out or time.strftime("runs/suite_%Y%m%d_%H%M%S")
    t0 = time.monotonic()
    print(f"maglev experiment suite: {', '.join(args.experiments or SUITE)} "
          f"for {', '.join(args.laws or ['every law'])} "
          f"through the graph (lockstep), {args.jobs} at a time; bags and report in {out}", file=sys.stderr)
    runs = experiment.run_suite(out, args.laws, args.experiments or SUITE, jobs=args.jobs, params=args.params,
                                domain_ids=args.domain_ids, say=lambda line: print(line, file=sys.stderr, flush=True),
                                container=args.container)
    if not runs.bags:
        raise ExperimentError(f"no run of the suite finished (first failure: {runs.failed[0][2]})")
    code = analyze.analyze_bags(runs.bags, out, as_json=args.json, failed=runs.failed)
    failed = f"; {len(runs.failed)} FAILED (exit status 1)" if runs.failed else ""
    print(f"suite: {len(runs.bags)} runs in {time.monotonic() - t0:.0f} s wall{failed}", file=sys.stderr)
    return code


def print_metrics(m, law: str, name: str, as_json: bool) -> None:
    """The metrics of a run through the graph: one JSON object, or the readable summary."""
    print(json.dumps({"law": law, "experiment": name, **m.to_dict()}) if as_json
          else m.summary(f"{name} with {law} through the graph"))

"""The `maglev` command: one module per command, and the one error policy.

    maglev design ...                     differentiator design (Appendix A)
    maglev sim --law L --experiment E     one in-process run
    maglev sim table3                     all 25 cells of Table 3
    maglev launch [--mode M] [--network]  the ROS 2 graph, one process per node
    maglev nodes | topics | param ... | fault ...   ros2 node/topic/param/service for machines without ros2
    maglev experiment NAME --law L        one of Section 4's experiments through the graph
    maglev experiment suite               every experiment and law through the graph, bags, report (the demo)
    maglev analyze BAG... [--out DIR]     the paper's metrics, Table 3, figures and a report from bags
    maglev bag info|recover BAG           a bag's topics, or a bag rebuilt after a hard kill
    maglev monitor [--once]               a live terminal view of the running graph
    maglev view [--port P] [--rate HZ]    the running graph in Foxglove, live (a WebSocket server)
    maglev sweep fig4|fig6|fig7|fig8      the tuning studies of Sec. 4.1 on Dask, figures and a report
    maglev stability [--law L] [--sweep S] the linearised loop: verdict, dominant poles, margins; a sweep predicted
    maglev tune --law L [--block M]       gains and filter cutoff chosen from the linearised loop (no simulation)

Layering (as rosbags' ``convert``): this package parses the command line and reports; each
command module (:data:`COMMANDS`) adds its arguments (``add_parser(sub)``) and turns them into
calls on ``offline``, ``results`` or ``graph``, where the work is done. It may import every other
part of maglev_bringup; nothing imports it. A command that needs rclpy imports its graph module
when it runs, so ``maglev ... --help`` works without ROS. A new command is one module here and
one entry in COMMANDS. The `experiment` executable of ``ros2 run`` is :mod:`.ros_experiment`, under the
same error policy.

Errors a user can cause (a bad file, an unknown law or experiment, a graph that does not
answer: :mod:`maglev_bringup.errors`, ValueError, files that cannot be read or written, a
missing ROS installation) print one line ``maglev: error: ...`` and exit with status 2, never a
traceback (:func:`.output.guard`). Anything else is a bug and keeps its traceback; MAGLEV_DEBUG=1 shows
the traceback of the one-line errors too.
"""
from __future__ import annotations

import argparse

from . import analyze, bag, design, experiment, launch, monitor, ros, sim, stability, sweep, tune, view
from .output import EXIT_ERROR, guard

#: The command modules, in the order of `maglev --help`.
COMMANDS = (design, sim, launch, ros, experiment, analyze, bag, monitor, view, sweep, stability, tune)


class _Parser(argparse.ArgumentParser):
    """A usage error is one line on stderr (exit status 2): `maglev sim: error: argument --law: invalid choice ...`."""

    def error(self, message):
        self.exit(EXIT_ERROR, f"{self.prog}: error: {' '.join(message.split())} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command."""
    p = _Parser(prog="maglev", description="Model-free vs model-based control of a magnetically supported plate.")
    sub = p.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.add_parser(sub)
    return p


def main(argv=None) -> int:
    """The `maglev` console script: parse `argv`, run the command under :func:`guard`."""
    args = build_parser().parse_args(argv)
    return guard(args.func, args)

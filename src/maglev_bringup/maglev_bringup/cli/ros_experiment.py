"""The `experiment` executable: ``ros2 run maglev_bringup experiment --ros-args -p name:=NAME -p law:=LAW``.

It drives a graph that is already running (started with plate_sim.autostart false; the run starts it)
through one scenario and prints its metrics, as `maglev experiment` does for a graph of its own
(-p json:=true: one JSON object). Errors are one `maglev: error:` line, exit status 2.
"""
from __future__ import annotations

import sys

from ..results.runs import metrics_of
from ..scenarios import load
from .experiment import print_metrics
from .output import guard


def main(args=None) -> int:
    """The console script: run under the error policy with `args` (default sys.argv) for rclpy."""
    return guard(_run, sys.argv if args is None else args)


def _run(argv) -> int:
    from ..graph.experiment import Runner, drive  # rclpy: imported when the command runs
    client = Runner(args=argv)
    try:
        node = client.node
        name = node.declare_parameter("name", "vertical").value
        law = node.declare_parameter("law", "mbc").value
        as_json = node.declare_parameter("json", False).value
        scenario = load(name)
        node.get_logger().info(f"running {scenario.name} with {law} on the running graph")
        run = drive(client, scenario, law)
    finally:
        client.close()
    print_metrics(metrics_of(run), law, scenario.name, as_json)
    return 0


if __name__ == "__main__":
    sys.exit(main())

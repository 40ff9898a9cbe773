"""What every maglev node shares: the main() wrapper, the executor and /diagnostics."""
from __future__ import annotations

import os
import signal
import sys
import time
from typing import Callable

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

from . import contract, qos


def make_executor():
    """EventsExecutor where available (about 4x the message rate of the default one in Python).

    MAGLEV_EXECUTOR=single selects rclpy's SingleThreadedExecutor (for comparisons).
    """
    if os.environ.get("MAGLEV_EXECUTOR") == "single":
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor()
    try:
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    except ImportError:  # pragma: no cover - older rclpy
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor()


def run(node_factories, args=None) -> int:
    """Create the node(s), spin until SIGINT/SIGTERM, shut down cleanly (exit status 0).

    `node_factories`: one node class (a process per node, as `ros2 run` starts it) or a
    list of them (a container: every node in this process on one executor; see
    maglev_bringup.container). The EventsExecutor's spin() never returns to Python, so
    neither rclpy's nor Python's signal handling can stop it; the nodes are spun with
    spin_once in a loop instead, and Python's handlers (rclpy's are switched off) end
    the loop. A node that cannot start (bad parameter file) prints one line and exits 2.
    """
    factories = list(node_factories) if isinstance(node_factories, (list, tuple)) else [node_factories]
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    nodes = []
    executor = None
    try:
        try:
            for factory in factories:
                nodes.append(factory())
        except ValueError as exc:
            print(f"maglev: error: {exc}", file=sys.stderr)
            return 2
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        checked = time.monotonic()
        while not stop:
            executor.spin_once(timeout_sec=0.1)
            now = time.monotonic()
            if now - checked > 0.05:  # rclpy.ok() at every event cost 5 % of a container's time
                checked = now
                if not rclpy.ok():
                    break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in reversed(nodes):
            close = getattr(node, "close", None)
            if close is not None:
                try:
                    close()
                except Exception as exc:  # noqa: BLE001 - report, then shut down anyway
                    print(f"maglev: error while closing {node.get_name()}: {exc}", file=sys.stderr)
        if executor is not None:
            executor.shutdown()
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def node_main(node_class) -> Callable:
    """The console-script `main` of a node module: runs `node_class` alone in its process.

    The class stays reachable as ``main.node_class``, so a container can host the node
    through the same entry point `ros2 run` uses (maglev_bringup.container).
    """
    def main(args=None) -> int:
        return run(node_class, args)
    main.node_class = node_class
    main.__doc__ = f"Run {node_class.__name__} in this process until SIGINT/SIGTERM."
    return main


def wall_timer(node, period: float, callback):
    """A timer on the steady clock: it ticks in wall time even when the node uses sim time."""
    return node.create_timer(period, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


class Diagnostics:
    """Publishes the node's DiagnosticStatus list on /diagnostics once a second and on demand."""

    def __init__(self, node, status: Callable[[], list], period: float = 1.0):
        self.node = node
        self.status = status
        self.pub = node.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, qos.DIAGNOSTICS)
        self.timer = wall_timer(node, period, self.publish)

    def publish(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.status = list(self.status())
        self.pub.publish(msg)

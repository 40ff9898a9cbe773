"""What every maglev node shares: the main() wrapper, the executor and /diagnostics."""
from __future__ import annotations

import os
import signal
import sys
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


def run(node_factory: Callable, args=None) -> int:
    """Create the node, spin until SIGINT/SIGTERM, shut down cleanly (exit status 0).

    The EventsExecutor's spin() never returns to Python, so neither rclpy's nor
    Python's signal handling can stop it; the node is spun with spin_once in a
    loop instead, and Python's handlers (rclpy's are switched off) end the loop.
    A node that cannot start (bad parameter file) prints one line and exits 2.
    """
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    node = None
    executor = None
    try:
        try:
            node = node_factory()
        except ValueError as exc:
            print(f"maglev: error: {exc}", file=sys.stderr)
            return 2
        executor = make_executor()
        executor.add_node(node)
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                try:
                    close()
                except Exception as exc:  # noqa: BLE001 - report, then shut down anyway
                    print(f"maglev: error while closing {node.get_name()}: {exc}", file=sys.stderr)
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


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

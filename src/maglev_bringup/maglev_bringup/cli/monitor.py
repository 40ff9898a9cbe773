"""`maglev monitor [--rate HZ] [--once] [--timeout S]`: a live terminal view of the running graph.

On a terminal the screen is redrawn at --rate; when stdout is not a terminal one snapshot is
printed per refresh, separated by a blank line. --once waits for the plate's diagnostics (at
most --timeout s), prints one snapshot and exits 0; when nothing of the graph arrives it is one
`maglev: error:` line. Ctrl-C (or SIGTERM) exits with status 0. The view is
:mod:`maglev_bringup.graph.monitor`; only it reaches the real stdout (the middleware may log to
stdout at any time).
"""
from __future__ import annotations

import argparse
import math
import signal

from .output import answers_only, warning


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not v > 0 or math.isinf(v):
        raise argparse.ArgumentTypeError(f"{text} must be a positive number")
    return v


def add_parser(sub) -> None:
    """Add `maglev monitor` to the subparsers `sub`."""
    m = sub.add_parser("monitor", help="live terminal view of the running graph (gaps, currents, law, faults, health)",
                       description="A live view of the maglev graph on ROS_DOMAIN_ID: gaps, currents, active law, "
                                   "driver, faults, deadline misses and every node's diagnostics.")
    m.add_argument("--rate", type=_positive, default=4.0, metavar="HZ", help="refresh rate, Hz (default 4)")
    m.add_argument("--once", action="store_true",
                   help="wait for the graph (the plate's diagnostics), print one snapshot and exit")
    m.add_argument("--timeout", type=_positive, default=10.0, metavar="S",
                   help="--once: how long to wait for the graph, s (default 10)")
    m.set_defaults(func=run)


def run(args) -> int:
    """`maglev monitor`."""
    from ..graph import monitor  # rclpy: imported when the command runs, so `maglev --help` works without ROS
    stopped: list = []
    previous = {sig: signal.signal(sig, lambda *_: stopped.append(True)) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with answers_only() as out:
            mon = monitor.Monitor()
            try:
                if not args.once:
                    monitor.watch(mon, args.rate, out, lambda: bool(stopped))
                    return 0
                snapshot, note = monitor.once(mon, args.timeout, lambda: bool(stopped))
                if stopped:
                    return 0
                if note:
                    warning(note)
                out.write(monitor.render(snapshot) + "\n")
                out.flush()
                return 0
            finally:
                mon.close()
    except (BrokenPipeError, KeyboardInterrupt):  # `maglev monitor | head`; Ctrl-C before the handlers
        return 0
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)

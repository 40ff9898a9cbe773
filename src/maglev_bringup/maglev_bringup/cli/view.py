"""`maglev view [--port 8765] [--host 127.0.0.1] [--rate HZ | --full-rate]`: the running graph in Foxglove, live.

A Foxglove WebSocket server (foxglove-sdk) on the graph of ROS_DOMAIN_ID: the plots' channels,
every node's parameters and plate_sim's fault services (:mod:`maglev_bringup.graph.view`). In
Foxglove: Open connection -> Foxglove WebSocket -> the printed address; then Layout -> Import
from file -> config/foxglove_layout.json. Ctrl-C (or SIGTERM) stops it, exit status 0.

``--priority idle`` runs the view's threads (Fast DDS's receive threads, the executor, the
server's) under Linux's SCHED_IDLE policy: only on a core that nothing else wants, so the view
lags and drops its own samples (best effort) rather than take a core from a node. The default is
the normal scheduler.
"""
from __future__ import annotations

import argparse
import math
import os
import signal
from pathlib import Path

from ..view.channels import CHANNELS, DEFAULT_RATE_HZ
from .output import warning

#: The shipped Foxglove layout (docs/graph.md says how to open it).
LAYOUT = Path(__file__).resolve().parents[1] / "config" / "foxglove_layout.json"


def _rate(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not v >= 0 or math.isinf(v):
        raise argparse.ArgumentTypeError(f"{text} must be a number >= 0 (0: full rate)")
    return v


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"{text} is not a port number (0..65535; 0: any free port)")
    return v


def add_view_arguments(p) -> None:
    """The server's options (shared with `maglev launch --view`)."""
    p.add_argument("--port", type=_port, default=8765, help="TCP port of the WebSocket server (default 8765)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only; 0.0.0.0: every interface)")
    p.add_argument("--rate", type=_rate, default=DEFAULT_RATE_HZ, metavar="HZ",
                   help=f"the data channels' rate, Hz of message stamps (default {DEFAULT_RATE_HZ:g}; 0: full rate)")
    p.add_argument("--full-rate", dest="rate", action="store_const", const=0.0,
                   help="every control step (same as --rate 0)")
    p.add_argument("--priority", choices=("idle", "normal"), default="normal",
                   help="idle: run under SCHED_IDLE (only on cores nothing else wants); normal: the normal "
                        "scheduler (default)")


def background() -> str:
    """This thread, and every thread it starts from now on, under SCHED_IDLE; "" or why not (one line)."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError) as exc:  # not Linux, or a policy the kernel refuses
        return f"the view keeps the normal scheduler (SCHED_IDLE: {exc})"
    return ""


def add_parser(sub) -> None:
    """Add `maglev view` to the subparsers `sub`."""
    p = sub.add_parser("view", help="serve the running graph to Foxglove, live (plots, parameters, fault services)",
                       description="A Foxglove WebSocket server on the maglev graph of ROS_DOMAIN_ID.")
    add_view_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    """`maglev view`: serve until SIGINT/SIGTERM."""
    from ..graph.view import View  # rclpy: imported when the command runs, so `maglev --help` works without ROS
    if args.priority == "idle":  # before rclpy and the server start their threads: they inherit it
        note = background()
        if note:
            warning(note)
    stopped: list = []
    previous = {sig: signal.signal(sig, lambda *_: stopped.append(True)) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        view = View(host=args.host, port=args.port, rate=args.rate)
        try:
            rate = "every control step" if not args.rate else f"{args.rate:g} Hz"
            print(f"maglev view: Foxglove WebSocket server on {view.url()} (data channels at {rate}; "
                  f"{len(CHANNELS)} channels, parameters, fault services); layout: {LAYOUT}", flush=True)
            if args.host not in ("127.0.0.1", "localhost", "::1"):
                warning(f"the view listens on {args.host}: anyone who reaches it can set parameters and inject faults")
            view.run(lambda: bool(stopped))
            return 0
        finally:
            view.close()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)

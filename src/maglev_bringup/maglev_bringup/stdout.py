"""A clean stdout for commands that start the middleware.

Fast DDS may print to stdout (for example about stale shared-memory segments) at
any time while rclpy runs, which would corrupt a command's answer (`--json`,
`maglev nodes`). Inside :func:`answers_only`, file descriptor 1 points to stderr
and the command writes its answer to the file it is given: the real stdout.
"""
from __future__ import annotations

import os
import sys
from contextlib import contextmanager


@contextmanager
def answers_only():
    """fd 1 -> stderr for the block; yields the real stdout (line-buffered); restores fd 1 afterwards."""
    sys.stdout.flush()
    out = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    try:
        yield out
    finally:
        try:
            sys.stdout.flush()
            out.flush()
        except BrokenPipeError:  # `maglev monitor | head`
            pass
        os.dup2(out.fileno(), 1)
        try:
            out.close()
        except BrokenPipeError:
            pass


def start_ros(factory):
    """factory() (an object that starts rclpy); on failure one `maglev: error:` line and None.

    For commands that need the middleware: a missing or broken rclpy is a one-line error, not a traceback.
    """
    try:
        return factory()
    except Exception as exc:  # noqa: BLE001 - rclpy missing or broken: one line
        print(f"maglev: error: cannot start rclpy: {' '.join(str(exc).split())}", file=sys.stderr)
        return None

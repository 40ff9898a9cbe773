"""What the commands write: the one error policy (:func:`guard`), a progress bar, a clean stdout.

Fast DDS may print to stdout (for example about stale shared-memory segments) at any time while
rclpy runs, which would corrupt a command's answer (`--json`, `maglev nodes`). Inside
:func:`answers_only`, file descriptor 1 points to stderr and the command writes its answer to
the file it is given: the real stdout.
"""
from __future__ import annotations

import os
import sys
from contextlib import contextmanager

from ..errors import MaglevError

#: The exit status of every `maglev: error:` line.
EXIT_ERROR = 2


def error(message: str) -> int:
    """Print the one line ``maglev: error: <message>`` on stderr; returns :data:`EXIT_ERROR`."""
    print(f"maglev: error: {' '.join(str(message).split())}", file=sys.stderr)
    return EXIT_ERROR


def warning(message: str) -> None:
    """Print the line ``maglev: warning: <message>`` on stderr."""
    print(f"maglev: warning: {' '.join(str(message).split())}", file=sys.stderr)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def guard(func, *args) -> int:
    """Run one command, ``func(*args)``; returns its exit status.

    The one place a command's error becomes the line ``maglev: error: ...`` and exit status 2:
    MaglevError (ConfigError, ScenarioError, BagError, GraphError) and other ValueErrors (what
    validation raises for a bad file or value), files that cannot be read or written, and a
    module that cannot be imported (no ROS 2 in this environment). KeyboardInterrupt exits 130.
    """
    debug = os.environ.get("MAGLEV_DEBUG", "") not in ("", "0")
    try:
        return func(*args) or 0
    except KeyboardInterrupt:
        return 130
    except (MaglevError, ValueError) as exc:
        if debug:
            raise
        return error(_one_line(exc))
    except (FileNotFoundError, FileExistsError, IsADirectoryError, NotADirectoryError, PermissionError) as exc:
        if debug:
            raise
        return error(f"{exc.strerror}: {exc.filename}" if exc.filename else _one_line(exc))
    except ImportError as exc:
        if debug:
            raise
        return error(f"cannot import what the command needs (is ROS 2 installed here?): {_one_line(exc)}")


class Progress:
    """A one-line progress bar on stderr (only when it is a terminal or forced)."""

    def __init__(self, label: str, enabled: bool | None = None):
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._last = -1

    def __call__(self, done: float, total: float) -> None:
        if not self.enabled or total <= 0:
            return
        pct = int(100 * min(done / total, 1.0))
        if pct == self._last:
            return
        self._last = pct
        bar = "#" * (pct // 4) + "-" * (25 - pct // 4)
        sys.stderr.write(f"\r{self.label} [{bar}] {pct:3d}% ({done:.2f}/{total:.2f} s sim)")
        if pct >= 100:
            sys.stderr.write("\n")
        sys.stderr.flush()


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

"""The sweep's progress bar on stderr: points done of the total, stable so far, elapsed time and an ETA.

On a terminal one line is redrawn in place; otherwise (a pipe, a log file, CI) a plain line is printed
about every 5 % of the points and at the end. stdout is never touched (it keeps the command's answer).
"""
from __future__ import annotations

import sys
import time


def clock(seconds: float) -> str:
    """h:mm:ss or m:ss."""
    s = int(round(max(seconds, 0.0)))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """Points done/total, stable so far and the ETA from this run's own rate (resumed points excluded)."""

    def __init__(self, label: str, total: int, done: int = 0, stable: int = 0, stream=None,
                 tty: bool | None = None):
        self.label, self.total = label, int(total)
        self.done, self.stable = int(done), int(stable)
        self.resumed = int(done)
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.t0 = time.monotonic()
        self._step = max(1, self.total // 20)
        self._last_line = -1

    def eta(self) -> float | None:
        """Seconds left at this run's rate so far (None before the first point of this run)."""
        new = self.done - self.resumed
        if new <= 0:
            return None
        return (time.monotonic() - self.t0) / new * (self.total - self.done)

    def text(self) -> str:
        width = 24
        filled = int(width * self.done / self.total) if self.total else width
        eta = self.eta()
        return (f"{self.label} [{'#' * filled}{'-' * (width - filled)}] {self.done}/{self.total} points, "
                f"{self.stable} stable, {clock(time.monotonic() - self.t0)} elapsed, "
                f"ETA {clock(eta) if eta is not None else '?'}")

    def start(self) -> None:
        if self.tty:
            self._draw()

    def update(self, stable: bool) -> None:
        """One more point finished (stable or not)."""
        self.done += 1
        self.stable += bool(stable)
        if self.tty:
            self._draw()
        elif self.done == self.total or self.done // self._step != self._last_line:
            self._last_line = self.done // self._step
            self.stream.write(self.text() + "\n")
            self.stream.flush()

    def _draw(self) -> None:
        self.stream.write("\r" + self.text() + "\x1b[K")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()

"""The table of a sweep: ``DIR/points.csv``, one row per point, written as points finish, with resume.

Columns: every swept parameter under its ``node.name``, then ``stable`` (true/false), ``reason`` (why the
run was aborted or the point failed; empty otherwise), ``rms_um_1..3`` (RMS of e_hat_k over the evaluation
window, um), ``max_abs_um`` (largest |e_hat_k| there, um), ``max_current_A`` (largest commanded coil current
over the whole run, A), ``saturation_ms`` (time with a limited current in the window, ms), ``n_samples``
(the differentiator's window length n_s), ``wall_s`` (the point's wall time, s) and ``config_hash``.

Every row is flushed when it is written, so an interrupted sweep keeps every finished point, and a re-run
skips the points whose config hash is already in the table. A torn last line (a kill in mid-write) is cut
off when the table is opened again. Plain ``csv`` module; numbers as text (floats with 6 significant digits,
parameters exactly as given).
"""
from __future__ import annotations

import csv
import math
import os
from pathlib import Path

from ..errors import SweepError
FILE_NAME = "points.csv"
#: The columns every row has after its swept parameters. Units: um, A, ms, samples, s.
RESULT_COLUMNS = ("stable", "reason", "rms_um_1", "rms_um_2", "rms_um_3", "max_abs_um", "max_current_A",
                  "saturation_ms", "n_samples", "wall_s", "config_hash")


def format_value(value) -> str:
    """One cell: booleans true/false, None and NaN empty, result floats %.6g (see :func:`format_row`)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    if isinstance(value, (list, tuple)):
        return " ".join(format_value(v) for v in value)
    return str(value)


def format_row(row: dict, columns) -> dict:
    out = {}
    for c in columns:
        v = row.get(c)
        if c in ("rms_um_1", "rms_um_2", "rms_um_3", "max_abs_um", "max_current_A", "saturation_ms") and \
                isinstance(v, float) and math.isfinite(v):
            out[c] = f"{v:.6g}"
        elif c == "wall_s" and isinstance(v, float):
            out[c] = f"{v:.3f}"
        else:
            out[c] = format_value(v)
    return out


def number(text: str) -> float:
    """A cell as a float (NaN when empty)."""
    try:
        return float(text) if text not in ("", None) else math.nan
    except ValueError:
        return math.nan


class Table:
    """``DIR/points.csv`` of one sweep: the rows already there (for resume) and appending new ones."""

    def __init__(self, out_dir, columns):
        self.dir = Path(out_dir)
        self.path = self.dir / FILE_NAME
        self.columns = list(columns) + [c for c in RESULT_COLUMNS if c not in columns]
        self.rows: dict[str, dict] = {}  #: config_hash -> row (strings), in file order
        self._file = None
        self._writer = None

    def open(self) -> "Table":
        """Read the rows already written (checking that they are this sweep's columns) and open for appending."""
        self.dir.mkdir(parents=True, exist_ok=True)
        if self.path.exists() and self.path.stat().st_size > 0:
            self._cut_torn_line()
            with self.path.open(newline="", encoding="utf-8") as f:
                reader = csv.reader(f)
                header = next(reader, None)
                if header != self.columns:
                    raise SweepError(f"{self.path} holds another sweep (columns {', '.join(header or [])}; this "
                                     f"sweep has {', '.join(self.columns)}); choose another --out")
                for cells in reader:
                    if len(cells) == len(self.columns) and cells[-1]:
                        row = dict(zip(self.columns, cells))
                        self.rows[row["config_hash"]] = row
            self._file = self.path.open("a", newline="", encoding="utf-8")
            self._writer = csv.DictWriter(self._file, self.columns)
        else:
            self._file = self.path.open("w", newline="", encoding="utf-8")
            self._writer = csv.DictWriter(self._file, self.columns)
            self._writer.writeheader()
            self._file.flush()
        return self

    def _cut_torn_line(self) -> None:
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            keep = data.rfind(b"\n") + 1
            with self.path.open("r+b") as f:
                f.truncate(keep)

    def __contains__(self, config_hash: str) -> bool:
        return config_hash in self.rows

    def append(self, row: dict) -> dict:
        """Write one finished point now (flushed); returns its cells.

        The row is kept in memory before it is written: :meth:`close` rewrites the file from memory, and a Ctrl-C
        between the write and the bookkeeping (as soon as the line was on disk) would lose the row from the
        table."""
        cells = format_row(row, self.columns)
        self.rows[cells["config_hash"]] = cells
        self._writer.writerow(cells)
        self._file.flush()
        return cells

    def close(self, order=None) -> None:
        """Close; with `order` (config hashes), rewrite the file in that order (rows of other points after it),
        atomically."""
        if self._file is not None:
            self._file.close()
            self._file = None
        if order is None:
            return
        rank = {h: i for i, h in enumerate(order)}
        rows = sorted(self.rows.values(), key=lambda r: rank.get(r["config_hash"], len(rank)))
        tmp = self.path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, self.columns)
            w.writeheader()
            w.writerows(rows)
        os.replace(tmp, self.path)

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()


def read(path) -> list[dict]:
    """The rows of a points.csv as dicts of strings."""
    with Path(path).open(newline="", encoding="utf-8") as f:
        return [r for r in csv.DictReader(f) if r.get("config_hash")]

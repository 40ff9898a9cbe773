"""Experiment scenarios as data (YAML files in maglev_bringup/scenarios).

A scenario file::

    name: vertical
    description: ...
    initial_mm: [5.5, 5.5, 5.5]          # reference at t = 0 (the plate rests on its screws)
    reference:                            # rest-to-rest quintic transitions
      all: [[t_start_s, duration_s, target_mm], ...]    # or y1:, y2:, y3: per channel
    faults:                               # optional, Heaviside steps (26)
      - {kind: current_additive, channel: 1, value: 0.4, t: 3.0}
    duration: 3.9                         # s
    evaluation: [2.5, 3.9]                # window of the metrics, s

Fault kinds and value units: current_additive (A), current_multiplicative
(factor K of (1 + K) i), sensor_step (m), magnet_loss (value unused).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from maglev_control.trajectory import Trajectory

from .config import read_yaml

FAULT_KINDS = ("current_additive", "current_multiplicative", "sensor_step", "magnet_loss")
#: The experiments of Section 4 that make up Table 3, in its row order.
TABLE3_EXPERIMENTS = ("vertical", "tilt", "actuator_additive", "actuator_multiplicative", "sensor_step")


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the file and the problem."""


@dataclass(frozen=True)
class FaultSpec:
    kind: str
    channel: int
    value: float
    t: float
    t_end: float | None = None


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    initial: np.ndarray  #: (3,) m
    segments: tuple  #: per channel: tuple of (t_start, duration, target m)
    duration: float  #: s
    evaluation: tuple  #: (start, end) s
    faults: tuple = field(default=())

    def trajectory(self) -> Trajectory:
        return Trajectory.from_segments(self.initial, [list(s) for s in self.segments])


def scenario_dir() -> Path:
    return Path(str(resources.files("maglev_bringup") / "scenarios"))


def available() -> list[str]:
    return sorted(p.stem for p in scenario_dir().glob("*.yaml"))


def _num(where: str, value, positive=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise ScenarioError(f"{where}: expected a finite number, got {value!r}")
    if positive and value <= 0:
        raise ScenarioError(f"{where}: must be positive, got {value!r}")
    return float(value)


def parse(data, source: str = "<scenario>") -> Scenario:
    """Validate a scenario mapping; ScenarioError says what is wrong and where."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario must be a mapping")
    known = {"name", "description", "initial_mm", "reference", "faults", "duration", "evaluation"}
    unknown = set(data) - known
    if unknown:
        raise ScenarioError(f"{source}: unknown key(s) {', '.join(sorted(unknown))}")
    for key in ("name", "reference", "duration"):
        if key not in data:
            raise ScenarioError(f"{source}: missing key '{key}'")
    duration = _num(f"{source}: duration", data["duration"], positive=True)
    initial = data.get("initial_mm", [5.5, 5.5, 5.5])
    if not isinstance(initial, list) or len(initial) != 3:
        raise ScenarioError(f"{source}: initial_mm must be a list of 3 numbers")
    initial = np.array([_num(f"{source}: initial_mm", x) for x in initial]) * 1e-3
    ref = data["reference"]
    if not isinstance(ref, dict) or not ref:
        raise ScenarioError(f"{source}: reference must map 'all' or 'y1'/'y2'/'y3' to lists of [t, duration, mm]")
    bad = set(ref) - {"all", "y1", "y2", "y3"}
    if bad:
        raise ScenarioError(f"{source}: reference has unknown channel(s) {', '.join(sorted(bad))}")
    segments = []
    for ch in ("y1", "y2", "y3"):
        segs = ref.get(ch, ref.get("all", []))
        if not isinstance(segs, list):
            raise ScenarioError(f"{source}: reference.{ch} must be a list")
        parsed = []
        for seg in segs:
            if not isinstance(seg, list) or len(seg) != 3:
                raise ScenarioError(f"{source}: reference.{ch}: each transition is [t_start, duration, target_mm]")
            t0 = _num(f"{source}: reference.{ch} t_start", seg[0])
            dur = _num(f"{source}: reference.{ch} duration", seg[1], positive=True)
            target = _num(f"{source}: reference.{ch} target", seg[2]) * 1e-3
            if not 0.8e-3 <= target <= 5.5e-3:
                raise ScenarioError(f"{source}: reference.{ch} target {seg[2]} mm is outside 0.8-5.5 mm")
            parsed.append((t0, dur, target))
        segments.append(tuple(parsed))
    faults = []
    for i, f in enumerate(data.get("faults") or []):
        where = f"{source}: faults[{i}]"
        if not isinstance(f, dict) or not {"kind", "channel", "t"} <= set(f):
            raise ScenarioError(f"{where}: needs kind, channel, t (and value)")
        if f["kind"] not in FAULT_KINDS:
            raise ScenarioError(f"{where}: unknown kind {f['kind']!r}; expected one of {', '.join(FAULT_KINDS)}")
        if f["channel"] not in (1, 2, 3, 4):
            raise ScenarioError(f"{where}: channel must be 1..4, got {f['channel']!r}")
        t_end = f.get("t_end")
        faults.append(FaultSpec(f["kind"], int(f["channel"]), _num(f"{where}: value", f.get("value", 0.0)),
                                _num(f"{where}: t", f["t"]), None if t_end is None else _num(f"{where}: t_end", t_end)))
    ev = data.get("evaluation", [0.0, duration])
    if not isinstance(ev, list) or len(ev) != 2:
        raise ScenarioError(f"{source}: evaluation must be [start, end] in s")
    ev = (_num(f"{source}: evaluation", ev[0]), _num(f"{source}: evaluation", ev[1]))
    if not 0 <= ev[0] < ev[1] <= duration:
        raise ScenarioError(f"{source}: evaluation window {list(ev)} must lie inside [0, duration]")
    scenario = Scenario(str(data["name"]), str(data.get("description", "")), initial, tuple(segments),
                        duration, ev, tuple(faults))
    try:
        scenario.trajectory()
    except ValueError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    return scenario


def load(name_or_path: str) -> Scenario:
    """A scenario by name (shipped) or by path to a YAML file."""
    path = Path(name_or_path)
    if not path.suffix:
        path = scenario_dir() / f"{name_or_path}.yaml"
        if not path.exists():
            raise ScenarioError(f"unknown experiment {name_or_path!r}; available: {', '.join(available())}")
    return parse(read_yaml(path, "scenario file", ScenarioError), str(path))

"""Experiment scenarios as data (YAML files in maglev_bringup/scenarios).

A scenario file::

    name: vertical
    description: ...
    initial_mm: [5.5, 5.5, 5.5]          # reference at t = 0 (the plate rests on its screws)
    reference:                            # rest-to-rest quintic transitions
      all: [[t_start_s, duration_s, target_mm], ...]    # or y1:, y2:, y3: per channel
    faults:                               # optional, Heaviside steps (26)
      - {kind: current_additive, channel: 1, value: 0.4, t: 3.0}
    switches:                             # optional: live law switches (the law from this time on)
      - {t: 2.5, law: mfc_v}
    parameters:                           # optional: node parameters for this run
      controller: {gamma_i0: 25.0}
    duration: 3.9                         # s
    evaluation: [2.5, 3.9]                # window of the metrics, s

Fault kinds and value units: current_additive (A), current_multiplicative
(factor K of (1 + K) i), sensor_step (m), magnet_loss (value unused); the
other kinds of maglev_msgs_py.contract.FAULT_KINDS as plate_sim takes them
(their units and ranges: maglev_plant_sim.faults.KIND_SPEC).

:func:`parse` validates every key, type and range and raises ScenarioError
with one line naming the file, the key and the problem, e.g.
``my.yaml: faults[0]: channel must be 1, 2, 3 or 4, got 5``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from maglev_control.laws import LAWS
from maglev_control.trajectory import Trajectory
from maglev_msgs_py.contract import FAULT_KINDS, NODES
from maglev_plant_sim.faults import KIND_SPEC

from .config import check_keys, read_yaml
from .errors import ScenarioError

#: The experiments of Section 4 that make up Table 3, in its row order.
TABLE3_EXPERIMENTS = ("vertical", "tilt", "actuator_additive", "actuator_multiplicative", "sensor_step")
#: What `maglev experiment suite` runs: Table 3's experiments for every law, then the live switching run
#: once, with the law it starts with (it switches through all five laws itself).
SUITE = TABLE3_EXPERIMENTS + ("switching",)
ONCE = {"switching": "mbc"}


@dataclass(frozen=True)
class FaultSpec:
    """One fault of a scenario: `kind` on magnet or sensor `channel` from `t` (to `t_end`), value in its unit."""

    kind: str
    channel: int
    value: float
    t: float
    t_end: float | None = None


@dataclass(frozen=True)
class Scenario:
    """One experiment as data (see the module docstring); times in s, gaps in m."""

    name: str
    description: str
    initial: np.ndarray  #: (3,) m
    segments: tuple  #: per channel: tuple of (t_start, duration, target m)
    duration: float  #: s
    evaluation: tuple  #: (start, end) s
    faults: tuple = field(default=())
    switches: tuple = field(default=())  #: ((t s, law), ...) in time order: the law from the first step after t
    parameters: dict = field(default_factory=dict)  #: {node: {parameter: value}} for this run

    def trajectory(self) -> Trajectory:
        """The reference y_r of channels 1..3 (rest-to-rest quintics from `initial`)."""
        return Trajectory.from_segments(self.initial, [list(s) for s in self.segments])

    @property
    def fault_time(self) -> float | None:
        """Start of the first fault, s (None: no fault); the metrics' recovery is measured from it."""
        return min((f.t for f in self.faults), default=None)

    def describe(self, law: str) -> dict:
        """What a recorded run needs to be analysed on its own (published latched on contract.EXPERIMENT)."""
        return {"experiment": self.name, "law": law, "duration": self.duration,
                "evaluation": list(self.evaluation), "fault_time": self.fault_time}


def scenario_dir() -> Path:
    """The directory of the shipped scenarios, maglev_bringup/scenarios."""
    return Path(str(resources.files("maglev_bringup") / "scenarios"))


def available() -> list[str]:
    """The names of the shipped scenarios, sorted."""
    return sorted(p.stem for p in scenario_dir().glob("*.yaml"))


def _num(where: str, value, positive=False, low=None, high=None, unit: str = "") -> float:
    """A finite number (int or float, not bool) at `where`, optionally positive and inside [low, high]."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        hint = " (YAML reads 1e-3 as a string: write 1.0e-3)" if isinstance(value, str) and "e" in value.lower() \
            else ""
        raise ScenarioError(f"{where}: expected a finite number, got {value!r}{hint}")
    if positive and value <= 0:
        raise ScenarioError(f"{where}: must be positive, got {value!r}")
    if (low is not None and value < low) or (high is not None and value > high):
        bounds = f"{low:g}..{high:g}" if low is not None and high is not None else \
            (f">= {low:g}" if low is not None else f"<= {high:g}")
        raise ScenarioError(f"{where}: {value!r}{unit} is outside {bounds}{unit}")
    return float(value)


def _list(where: str, value, n: int | None = None, what: str = "numbers") -> list:
    if not isinstance(value, list) or (n is not None and len(value) != n):
        size = f"{n} " if n is not None else ""
        raise ScenarioError(f"{where}: expected a list of {size}{what}, got {value!r}")
    return value


def _keys(where: str, data: dict, allowed, required=()) -> None:
    check_keys(where, data, allowed, required, ScenarioError)


#: Keys of a scenario file and of one of its faults.
KEYS = ("name", "description", "initial_mm", "reference", "faults", "switches", "parameters", "duration",
        "evaluation")
SWITCH_KEYS = ("t", "law")
FAULT_KEYS = ("kind", "channel", "value", "t", "t_end")
#: Reference gaps a scenario may ask for, mm (safety limit 0.8 mm; the plate rests on its screws at 5.5 mm).
GAP_MM = (0.8, 5.5)


def parse(data, source: str = "<scenario>") -> Scenario:
    """Validate a scenario mapping: keys, types, ranges. ScenarioError names the file, the key and the problem."""
    if data is None:
        raise ScenarioError(f"{source}: the file is empty (expected a scenario: {', '.join(KEYS)})")
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario must be a mapping of {', '.join(KEYS)}, "
                            f"got a {type(data).__name__}")
    _keys(source, data, KEYS, ("name", "reference", "duration"))
    name = data["name"]
    if not isinstance(name, str) or not name.strip():
        raise ScenarioError(f"{source}: name must be a non-empty string, got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError(f"{source}: description must be a string, got {description!r}")
    duration = _num(f"{source}: duration", data["duration"], positive=True)
    initial = _list(f"{source}: initial_mm", data.get("initial_mm", [5.5, 5.5, 5.5]), 3)
    initial = np.array([_num(f"{source}: initial_mm[{i}]", x, low=GAP_MM[0], high=GAP_MM[1], unit=" mm")
                        for i, x in enumerate(initial)]) * 1e-3
    ref = data["reference"]
    if not isinstance(ref, dict) or not ref:
        raise ScenarioError(f"{source}: reference must map 'all' or 'y1'/'y2'/'y3' to lists of "
                            f"[t_start_s, duration_s, target_mm], got {ref!r}")
    _keys(f"{source}: reference", ref, ("all", "y1", "y2", "y3"))
    segments = []
    for ch in ("y1", "y2", "y3"):
        key = ch if ch in ref else "all"
        segs = ref.get(key) or []
        where = f"{source}: reference.{key}"
        _list(where, segs, what="transitions [t_start_s, duration_s, target_mm]")
        parsed = []
        for j, seg in enumerate(segs):
            at = f"{where}[{j}]"
            _list(at, seg, 3, "numbers [t_start_s, duration_s, target_mm]")
            t0 = _num(f"{at} t_start", seg[0], low=0.0, high=duration, unit=" s")
            dur = _num(f"{at} duration", seg[1], positive=True)
            target = _num(f"{at} target", seg[2], low=GAP_MM[0], high=GAP_MM[1], unit=" mm") * 1e-3
            parsed.append((t0, dur, target))
        segments.append(tuple(parsed))
    faults = []
    raw_faults = data.get("faults")
    for i, f in enumerate(_list(f"{source}: faults", raw_faults, what="faults") if raw_faults is not None else []):
        where = f"{source}: faults[{i}]"
        if not isinstance(f, dict):
            raise ScenarioError(f"{where}: expected a mapping {{kind, channel, value, t}}, got {f!r}")
        _keys(where, f, FAULT_KEYS, ("kind", "channel", "t"))
        kind = f["kind"]
        if not isinstance(kind, str) or kind not in FAULT_KINDS:
            raise ScenarioError(f"{where}: unknown kind {kind!r}; expected one of {', '.join(FAULT_KINDS)}")
        channel = f["channel"]
        if isinstance(channel, bool) or not isinstance(channel, int) or channel not in (1, 2, 3, 4):
            raise ScenarioError(f"{where}: channel must be 1, 2, 3 or 4, got {channel!r}")
        low, high = KIND_SPEC[kind].range  # the range of the plate_sim parameter faults.<kind>.value
        value = _num(f"{where}: value", f.get("value", 0.0), low=low, high=high)
        t = _num(f"{where}: t", f["t"], low=0.0, high=duration, unit=" s")
        t_end = f.get("t_end")
        if t_end is not None:
            t_end = _num(f"{where}: t_end", t_end)
            if t_end <= t:
                raise ScenarioError(f"{where}: t_end {t_end:g} s must be after t {t:g} s")
        faults.append(FaultSpec(kind, channel, value, t, t_end))
    switches = []
    raw_switches = data.get("switches")
    for i, sw in enumerate(_list(f"{source}: switches", raw_switches, what="switches") if raw_switches else []):
        where = f"{source}: switches[{i}]"
        if not isinstance(sw, dict):
            raise ScenarioError(f"{where}: expected a mapping {{t, law}}, got {sw!r}")
        _keys(where, sw, SWITCH_KEYS, SWITCH_KEYS)
        t = _num(f"{where}: t", sw["t"], low=0.0, high=duration, unit=" s")
        if sw["law"] not in LAWS:
            raise ScenarioError(f"{where}: unknown law {sw['law']!r}; expected one of {', '.join(LAWS)}")
        if switches and t <= switches[-1][0]:
            raise ScenarioError(f"{where}: t {t:g} s must be after the previous switch ({switches[-1][0]:g} s)")
        switches.append((t, sw["law"]))
    parameters = data.get("parameters") or {}
    if not isinstance(parameters, dict):
        raise ScenarioError(f"{source}: parameters must map node names to {{parameter: value}}, got {parameters!r}")
    _keys(f"{source}: parameters", parameters, NODES)
    for node, values in parameters.items():
        if not isinstance(values, dict) or not all(isinstance(v, (bool, int, float, str)) for v in values.values()):
            raise ScenarioError(f"{source}: parameters.{node} must map parameter names to numbers, strings "
                                f"or booleans, got {values!r}")
    ev = _list(f"{source}: evaluation", data.get("evaluation", [0.0, duration]), 2, "times [start_s, end_s]")
    ev = (_num(f"{source}: evaluation start", ev[0]), _num(f"{source}: evaluation end", ev[1]))
    if not 0 <= ev[0] < ev[1] <= duration:
        raise ScenarioError(f"{source}: evaluation window {list(ev)} must lie inside [0, duration = {duration:g}] s "
                            f"with start < end")
    scenario = Scenario(name, description, initial, tuple(segments), duration, ev, tuple(faults),
                        tuple(switches), {k: dict(v) for k, v in parameters.items()})
    try:
        scenario.trajectory()
    except ValueError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    return scenario


def load(name_or_path: str) -> Scenario:
    """A scenario by name (shipped: `available()`) or by path to a YAML file (a name with a suffix or a '/')."""
    text = str(name_or_path)
    path = Path(text)
    if not path.suffix and "/" not in text:
        path = scenario_dir() / f"{text}.yaml"
        if not path.exists():
            raise ScenarioError(f"unknown experiment {text!r}; available: {', '.join(available())} "
                                f"(or the path of a scenario YAML file)")
    return parse(read_yaml(path, "scenario file", ScenarioError), str(path))

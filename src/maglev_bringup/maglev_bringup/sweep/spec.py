"""Sweep specifications: YAML files that name the parameters of ``maglev.yaml`` to vary and how.

A spec file (the shipped ones are in ``maglev_bringup/sweeps/``)::

    name: fig4
    description: Fig. 4 -- RMS of e_hat over alpha = beta and omega_c (Sec. 4.1)
    figures: [fig4, fig6]              # what the report draws: fig4 | fig6 | fig7 | fig8 (default: none)
    law: mfc_v                         # controller.law of every point (default: the configuration's)
    scenario: vertical                 # a shipped scenario or a scenario file (relative to this file)
    block: 1                           # M, samples per control step (default 1: the paper's 32 kHz)
    seed: 1                            # noise seed (default: the configuration's)
    stabilised:                        # the safety routine of Sec. 4.1 after the lift-off
      at: 2.5                          #   s: checked once, at the first control step at or after this time
      window: 0.25                     #   s: over the last `window` s before `at`
      max_error_um: 100.0              #   every |e_hat_k| must stay below this bound, um
    set:                               # fixed parameters of every point, node.name: value
      controller.kp: 5000.0
    grid:                              # swept parameters: every combination (the last one varies fastest)
      estimator.alpha: [2, 3, 4, 5, 6, 7, 8]
      estimator.wc: {from: 540, to: 1440, step: 100}       # inclusive; or {from, to, num[, scale: log]}
    same:                              # parameters that follow a swept one
      estimator.beta: estimator.alpha

Instead of one ``grid`` a spec may list several ``grids``, each a mapping with its own ``grid`` and
optionally ``law``, ``set``, ``same`` and ``label`` (Fig. 8 sweeps one input gain per law). The points
of the groups are run in the order of the file.

Parameters are named ``node.name`` as in ``maglev.yaml`` (``estimator.alpha``, ``controller.gamma_v``,
``plate_sim.truth.mass``); ``fs`` and ``block_size`` are common to every node, so ``estimator.fs`` sets the
rate of every stage. Names and laws are checked against the configuration when the points are made
(:func:`maglev_bringup.sweep.points.make_points`); values are checked by the stages themselves, per point.

This module only reads and checks the file's structure; it imports nothing of the simulator.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import yaml

from ..config import check_keys
from ..errors import SweepError

#: Keys of a spec file, and of one of its ``grids``.
KEYS = ("name", "description", "figures", "law", "scenario", "block", "seed", "stabilised", "set", "grid",
        "same", "grids")
GROUP_KEYS = ("label", "law", "set", "grid", "same")
STABILISED_KEYS = ("at", "window", "max_error_um")
RANGE_KEYS = ("from", "to", "step", "num", "scale")
#: Figures a spec may ask for (drawn by maglev_bringup.sweep.figures).
FIGURES = ("fig4", "fig6", "fig7", "fig8")
#: The paper's rate: one control step per sample (M = 1, 32 kHz).
PAPER_BLOCK = 1


@dataclass(frozen=True)
class Stabilised:
    """The check "abort if the plate is not stabilised" after the lift-off (Sec. 4.1).

    At the first control step at or after ``at`` (s), every |e_hat_k| over the last ``window`` s must be
    below ``max_error`` (m); otherwise the run stops there with the reason.
    """

    at: float = 2.5
    window: float = 0.25
    max_error: float = 100e-6

    def to_dict(self) -> dict:
        return {"at": self.at, "window": self.window, "max_error": self.max_error}


@dataclass(frozen=True)
class Group:
    """One grid of a spec: the product of its swept values, with its law and fixed parameters."""

    label: str
    law: str | None  #: controller.law of its points (None: the spec's, else the configuration's)
    set: dict  #: {node.name: value} fixed for its points
    grid: dict  #: {node.name: [values]} in file order
    same: dict  #: {node.name: node.name of a swept or set parameter}

    def combinations(self):
        """Every combination of the grid as {node.name: value}, the last parameter varying fastest."""
        names = list(self.grid)
        for values in itertools.product(*(self.grid[n] for n in names)):
            yield dict(zip(names, values))

    def __len__(self) -> int:
        return math.prod(len(v) for v in self.grid.values())


@dataclass(frozen=True)
class Spec:
    """A parsed sweep specification (see the module docstring)."""

    name: str
    description: str
    figures: tuple
    scenario: str  #: shipped scenario name, or an absolute path
    block: int
    seed: int | None
    stabilised: Stabilised
    groups: tuple
    source: str = ""  #: the file it came from
    law: str | None = None  #: the spec-wide law (groups may override it)
    text: str = field(default="", repr=False)  #: the file's text (kept beside the table)

    def columns(self) -> list[str]:
        """The swept parameters, as the table's first columns: grids, ``same`` ties, and controller.law when
        the groups run different laws."""
        cols: list[str] = []
        for g in self.groups:
            for name in list(g.grid) + list(g.same):
                if name not in cols:
                    cols.append(name)
        laws = {g.law or self.law for g in self.groups}
        if len(laws) > 1 and "controller.law" not in cols:
            cols.append("controller.law")
        return cols

    def __len__(self) -> int:
        return sum(len(g) for g in self.groups)


def spec_dir() -> Path:
    """The shipped specs (package data ``maglev_bringup/sweeps/*.yaml``)."""
    return Path(str(resources.files("maglev_bringup") / "sweeps"))


def available() -> list[str]:
    return sorted(p.stem for p in spec_dir().glob("*.yaml"))


def resolve(name_or_path: str) -> Path:
    """The file of a shipped spec by name (``fig4``), or the given path (a name with a suffix or a '/')."""
    text = str(name_or_path)
    if Path(text).suffix or "/" in text:
        return Path(text)
    path = spec_dir() / f"{text}.yaml"
    if not path.exists():
        raise SweepError(f"unknown sweep {text!r}; shipped: {', '.join(available())} (or --spec FILE.yaml)")
    return path


def load(name_or_path: str) -> Spec:
    """Read and check a spec by name or path; SweepError names the file, the key and the problem."""
    path = resolve(name_or_path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SweepError(f"sweep spec not found: {path}") from None
    except IsADirectoryError:
        raise SweepError(f"sweep spec {path} is a directory, not a YAML file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError(f"cannot read sweep spec {path}: {exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise SweepError(f"{where}: not valid YAML: {' '.join(str(problem).split())}") from None
    return parse(data, str(path), text)


def _keys(where: str, data: dict, allowed, required=()) -> None:
    check_keys(where, data, allowed, required, SweepError)


def _number(where: str, value, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        hint = " (YAML reads 1e-3 as a string: write 1.0e-3)" if isinstance(value, str) and "e" in value.lower() \
            else ""
        raise SweepError(f"{where}: expected a finite number, got {value!r}{hint}")
    if positive and value <= 0:
        raise SweepError(f"{where}: must be positive, got {value!r}")
    return value


def _name(where: str, name) -> str:
    if not isinstance(name, str) or "." not in name or not name.split(".", 1)[0] or not name.split(".", 1)[1]:
        raise SweepError(f"{where}: parameter names are node.name (e.g. estimator.alpha), got {name!r}")
    return name


def _value(where: str, value):
    if isinstance(value, bool) or isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return _number(where, value)
    if isinstance(value, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
        return [_number(where, x) for x in value]
    raise SweepError(f"{where}: expected a number, string, boolean or list of numbers, got {value!r}")


def _tidy(x: float) -> float:
    """A range value without the float noise of accumulation (0.1 + 0.2 -> 0.3): 12 significant digits."""
    return float(f"{x:.12g}")


def values(where: str, spec) -> list:
    """The values of one swept parameter: a list, or a range {from, to, step} / {from, to, num[, scale]}."""
    if isinstance(spec, list):
        if not spec:
            raise SweepError(f"{where}: the list of values is empty")
        out = [_value(f"{where}[{i}]", v) for i, v in enumerate(spec)]
        return out
    if isinstance(spec, dict):
        _keys(where, spec, RANGE_KEYS, ("from", "to"))
        lo, hi = _number(f"{where}.from", spec["from"]), _number(f"{where}.to", spec["to"])
        if ("step" in spec) == ("num" in spec):
            raise SweepError(f"{where}: a range needs exactly one of step or num")
        scale = spec.get("scale", "linear")
        if scale not in ("linear", "log"):
            raise SweepError(f"{where}.scale: expected linear or log, got {scale!r}")
        integers = all(isinstance(v, int) and not isinstance(v, bool) for v in (spec["from"], spec["to"],
                                                                                 spec.get("step", 1)))
        if "step" in spec:
            if scale == "log":
                raise SweepError(f"{where}: scale: log needs num, not step")
            step = _number(f"{where}.step", spec["step"], positive=True)
            if hi < lo:
                raise SweepError(f"{where}: to ({hi!r}) must not be below from ({lo!r}) with a step")
            n = int(math.floor((hi - lo) / step + 1e-9)) + 1
            if n > 100_000:
                raise SweepError(f"{where}: {n} values; a grid axis is limited to 100000")
            out = [lo + i * step for i in range(n)]
            return [int(round(v)) for v in out] if integers else [_tidy(v) for v in out]
        num = spec["num"]
        if isinstance(num, bool) or not isinstance(num, int) or not 1 <= num <= 100_000:
            raise SweepError(f"{where}.num: expected a whole number of values 1..100000, got {num!r}")
        if scale == "log":
            if lo <= 0 or hi <= 0:
                raise SweepError(f"{where}: scale: log needs positive from and to")
            out = [lo * (hi / lo) ** (i / (num - 1)) if num > 1 else lo for i in range(num)]
        else:
            out = [lo + (hi - lo) * i / (num - 1) if num > 1 else lo for i in range(num)]
        return [_tidy(v) for v in out]
    raise SweepError(f"{where}: expected a list of values or a range {{from, to, step}} / {{from, to, num}}, "
                     f"got {spec!r}")


def _law(where: str, law):
    if law is None:
        return None
    if not isinstance(law, str) or not law:
        raise SweepError(f"{where}: expected a law name, got {law!r}")
    return law


def _mapping(where: str, data, what: str) -> dict:
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise SweepError(f"{where}: expected a mapping of {what}, got {data!r}")
    return data


def _group(where: str, data: dict, label: str) -> Group:
    _keys(where, data, GROUP_KEYS, ("grid",))
    grid_data = _mapping(f"{where}: grid", data["grid"], "node.name: values")
    if not grid_data:
        raise SweepError(f"{where}: grid is empty")
    grid = {_name(f"{where}: grid", k): values(f"{where}: grid.{k}", v) for k, v in grid_data.items()}
    fixed = {_name(f"{where}: set", k): _value(f"{where}: set.{k}", v)
             for k, v in _mapping(f"{where}: set", data.get("set"), "node.name: value").items()}
    same = {}
    for k, v in _mapping(f"{where}: same", data.get("same"), "node.name: node.name").items():
        _name(f"{where}: same", k)
        if not isinstance(v, str) or v not in grid and v not in fixed:
            raise SweepError(f"{where}: same.{k}: {v!r} is not a swept or set parameter of this grid")
        if k in grid:
            raise SweepError(f"{where}: same.{k}: {k} is swept itself")
        same[k] = v
    for k in fixed:
        if k in grid:
            raise SweepError(f"{where}: {k} is both set and swept")
    label = data.get("label", label)
    if not isinstance(label, str):
        raise SweepError(f"{where}: label must be a string, got {label!r}")
    return Group(label, _law(f"{where}: law", data.get("law")), fixed, grid, same)


def parse(data, source: str = "<spec>", text: str = "") -> Spec:
    """Check a spec mapping (the module docstring); SweepError names the file, the key and the problem."""
    if not isinstance(data, dict):
        raise SweepError(f"{source}: a sweep spec must be a mapping of {', '.join(KEYS)}, got "
                         f"{type(data).__name__ if data is not None else 'an empty file'}")
    _keys(source, data, KEYS, ("name",))
    name = data["name"]
    if not isinstance(name, str) or not name.strip():
        raise SweepError(f"{source}: name must be a non-empty string, got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise SweepError(f"{source}: description must be a string, got {description!r}")
    figures = data.get("figures") or []
    if not isinstance(figures, list) or any(f not in FIGURES for f in figures):
        raise SweepError(f"{source}: figures must be a list of {', '.join(FIGURES)}, got {figures!r}")
    block = data.get("block", PAPER_BLOCK)
    if isinstance(block, bool) or not isinstance(block, int) or block < 1:
        raise SweepError(f"{source}: block must be a whole number of samples >= 1, got {block!r}")
    seed = data.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise SweepError(f"{source}: seed must be a whole number, got {seed!r}")
    st = _mapping(f"{source}: stabilised", data.get("stabilised"), "at, window, max_error_um")
    _keys(f"{source}: stabilised", st, STABILISED_KEYS)
    d = Stabilised()
    stabilised = Stabilised(float(_number(f"{source}: stabilised.at", st.get("at", d.at))),
                            float(_number(f"{source}: stabilised.window", st.get("window", d.window), True)),
                            float(_number(f"{source}: stabilised.max_error_um",
                                          st.get("max_error_um", d.max_error * 1e6), True)) * 1e-6)
    scenario = data.get("scenario", "vertical")
    if not isinstance(scenario, str) or not scenario:
        raise SweepError(f"{source}: scenario must be a scenario name or file, got {scenario!r}")
    if Path(scenario).suffix or "/" in scenario:
        base = Path(source).parent if source and not source.startswith("<") else Path.cwd()
        scenario = str((base / scenario).resolve())
    law = _law(f"{source}: law", data.get("law"))
    if ("grid" in data) == ("grids" in data):
        raise SweepError(f"{source}: needs exactly one of grid (one grid) or grids (a list of grids)")
    top_set = _mapping(f"{source}: set", data.get("set"), "node.name: value")
    if "grid" in data:
        groups = [_group(source, {k: data[k] for k in ("grid", "set", "same") if k in data}, name)]
    else:
        if data.get("same") is not None:
            raise SweepError(f"{source}: same belongs into each of the grids")
        raw = data["grids"]
        if not isinstance(raw, list) or not raw:
            raise SweepError(f"{source}: grids must be a non-empty list of grids, got {raw!r}")
        groups = []
        for i, g in enumerate(raw):
            if not isinstance(g, dict):
                raise SweepError(f"{source}: grids[{i}]: expected a mapping with a grid, got {g!r}")
            group = _group(f"{source}: grids[{i}]", g, f"{name}[{i}]")
            for k, v in top_set.items():  # the spec's set applies to every grid (a grid's own set wins)
                if k not in group.set and k not in group.grid:
                    group.set[k] = _value(f"{source}: set.{k}", v)
            groups.append(group)
    return Spec(name, description, tuple(figures), scenario, block, seed, stabilised, tuple(groups), source, law,
                text)

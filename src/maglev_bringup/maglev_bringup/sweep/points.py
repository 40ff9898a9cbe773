"""One point of a sweep = one closed-loop run of the procedure of Sec. 4.1, and its row of the table.

The procedure (Sec. 4.1): the plate rests on its screws (5.5 mm); quintic references lift it to 2 mm in
2 s; "if the algorithm can lift and afterwards stabilise the plate, the experiment will continue, otherwise
it is aborted"; then the set-point transition 2 -> 5 -> 2 mm (0.5 s transitions, 0.2 s hold), over which the
RMS of e_hat_k = y_hat_k - y_r,k is the quality gauge. The shipped scenario ``vertical`` is exactly this
reference (lift-off 0-2 s, hold, transitions from 2.5 s, evaluation window 2.5-3.9 s).

A point runs in-process through :func:`maglev_bringup.simulation.simulate` with the swept parameters
applied to the loaded configuration, at M = 1 (the paper's 32 kHz) unless the spec or ``--block`` says
otherwise. Its ``abort`` predicate is the :class:`SafetyRoutine`. The verdict ``stable`` is the metrics'
own (:class:`maglev_bringup.metrics.RunMetrics`.stable) for a run that was not aborted; an aborted run is not
stable and its row says why.

This module holds the sweep's only imports of other ``maglev_bringup`` modules (the line below), so that a
move of those modules touches one place.
"""
from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, fields

import numpy as np

from maglev_common.params import config_from_params
from maglev_control.allocation import AllocatorConfig
from maglev_control.estimation import EstimatorConfig
from maglev_control.laws import LAWS, Gains
from maglev_control.sensor import SensorConfig
from maglev_control.stages import make_allocator, make_controller, make_sensor, sampling
from maglev_plant_sim.factory import make_plate
from maglev_msgs_py.contract import GRAPH_WIDE
from maglev_plant_sim.truth import TruthParameters

from .. import config as configuration, scenarios  # with the two below, the sweep's only maglev_bringup imports
from ..offline import simulation
from ..results import metrics
from ..errors import SweepError
from .spec import Spec, Stabilised
from .table import RESULT_COLUMNS  # noqa: F401  (the row's columns after the swept ones)

#: Nodes whose parameters a point can change (the in-process loop's five stages).
STAGE_NODES = ("plate_sim", "sensor", "estimator", "controller", "allocator")
#: Parameters of the ``/**`` section: common to every node, so setting one sets it everywhere.
COMMON = tuple(GRAPH_WIDE)  # the graph-wide values: one per graph, so a point sets them for every node
#: Controller parameters that are not gains (laws.ControllerStage's arguments).
CONTROLLER_EXTRA = {"law": "mbc", "fallback": "mbc", "max_age": 0.1, "reference_delay": False}
#: Bump this when the procedure of a point changes (it enters every config hash, so old rows are run again).
PROCEDURE_VERSION = 2

load_config = configuration.load
load_scenario = scenarios.load


def _defaults(cls) -> dict:
    out = {}
    for f in fields(cls):
        out[f.name] = f.default if not callable(f.default_factory) else f.default_factory()
    return out


def known_parameters(cfg: dict) -> dict:
    """{node: {name: value or default}}: what a sweep may set, from the configuration and the stages' own
    configuration dataclasses (a name missing from maglev.yaml, e.g. estimator.theta, keeps its default)."""
    truth = {f"truth.{k}": v for k, v in _defaults(TruthParameters).items()}
    known = {"plate_sim": {"seed": 0, "substeps": 1, **truth},
             "sensor": _defaults(SensorConfig), "estimator": _defaults(EstimatorConfig),
             "controller": {**_defaults(Gains), **CONTROLLER_EXTRA}, "allocator": _defaults(AllocatorConfig)}
    for node in STAGE_NODES:
        known[node].update({k: cfg.get(node, {}).get(k, GRAPH_WIDE[k][0]) for k in COMMON})
        known[node].update(cfg.get(node, {}))
    return known


def _coerce_like(base, value):
    """As the nodes' pre-set step: an integer for a float parameter becomes a float; lists stay lists."""
    if isinstance(base, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, tuple):
        return list(value)
    return value


@dataclass(frozen=True)
class Point:
    """One closed-loop run: its swept values (the row's first columns) and everything it needs."""

    index: int  #: position in the spec's order
    values: dict  #: {column: value} of the swept parameters
    cfg: dict  #: effective configuration {node: {param: value}} of the five stages
    scenario: object  #: maglev_bringup.scenarios.Scenario
    block: int  #: M, samples per control step
    law: str  #: controller.law
    stabilised: Stabilised
    config_hash: str


def _scenario_data(sc) -> dict:
    return {"name": sc.name, "initial": [float(x) for x in sc.initial], "segments": [list(map(list, s)) for s in
                                                                                        sc.segments],
            "duration": sc.duration, "evaluation": list(sc.evaluation),
            "faults": [[f.kind, f.channel, f.value, f.t, f.t_end] for f in sc.faults],
            "switches": [list(s) for s in sc.switches], "parameters": sc.parameters}


def config_hash(cfg: dict, scenario, stabilised: Stabilised) -> str:
    """16 hex digits of the SHA-256 of everything that determines a point's run: the five stages' effective
    parameters, the scenario, the abort rule and :data:`PROCEDURE_VERSION` (canonical JSON)."""
    data = {"version": PROCEDURE_VERSION, "cfg": {n: cfg[n] for n in STAGE_NODES},
            "scenario": _scenario_data(scenario), "stabilised": stabilised.to_dict()}
    text = json.dumps(data, sort_keys=True, default=lambda o: list(o) if isinstance(o, tuple) else str(o))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _assign(cfg: dict, known: dict, name: str, value, where: str) -> None:
    node, param = name.split(".", 1)
    if node not in STAGE_NODES:
        hint = " (the launcher's parameters do not affect an in-process run)" if node == "launcher" else ""
        raise SweepError(f"{where}: unknown node {node!r} in {name!r}; a sweep sets parameters of "
                         f"{', '.join(STAGE_NODES)}{hint}")
    if param not in known[node]:
        close = sorted(k for k in known[node] if k.split(".")[-1][:3] == param.split(".")[-1][:3])
        hint = f"; did you mean {', '.join(f'{node}.{k}' for k in close)}?" if close else ""
        raise SweepError(f"{where}: unknown parameter {name!r}{hint}")
    if param in COMMON:
        for n in STAGE_NODES:
            cfg[n][param] = _coerce_like(known[n][param], value)
    else:
        cfg[node][param] = _coerce_like(known[node][param], value)


def make_points(spec: Spec, cfg: dict | None = None, block: int | None = None, seed: int | None = None) -> list:
    """The points of a spec on a configuration (default: the package's maglev.yaml), in the spec's order.

    block: M for every point (``--block``; default the spec's, which defaults to 1). Unknown nodes,
    parameters or laws and an unreadable scenario raise SweepError (a user error); the values themselves
    are checked by each point's run. Points with equal configuration hashes are kept once.
    """
    cfg = cfg if cfg is not None else load_config()
    known = known_parameters(cfg)
    scenario = load_scenario(spec.scenario)
    swept_block = [n for g in spec.groups for n in list(g.grid) + list(g.set) + list(g.same)
                   if n.split(".", 1)[1] == "block_size"]
    if block is not None and swept_block:
        raise SweepError(f"--block conflicts with {swept_block[0]} in {spec.source or spec.name}")
    M = int(block if block is not None else spec.block)
    if M < 1:
        raise SweepError(f"--block must be >= 1, got {M}")
    columns = spec.columns()
    fixed_by_scenario = {f"{node}.{k}" for node, values in scenario.parameters.items() for k in values}
    for group in spec.groups:
        clash = sorted(fixed_by_scenario & (set(group.grid) | set(group.set) | set(group.same)))
        if clash:
            raise SweepError(f"{spec.source or spec.name}: the scenario {scenario.name!r} sets {', '.join(clash)} "
                             f"itself (its parameters:), so a sweep cannot vary it")
    points, seen = [], set()
    for group in spec.groups:
        law = group.law or spec.law
        for combo in group.combinations():
            eff = {n: dict(cfg.get(n, {})) for n in STAGE_NODES}
            for n in STAGE_NODES:
                eff[n]["block_size"] = M
            if seed is not None or spec.seed is not None:
                eff["plate_sim"]["seed"] = int(seed if seed is not None else spec.seed)
            if law is not None:
                _assign(eff, known, "controller.law", law, spec.source or spec.name)
            where = f"{spec.source or spec.name} ({group.label})"
            for name, value in list(group.set.items()) + list(combo.items()):
                _assign(eff, known, name, value, where)
            for name, other in group.same.items():
                node, param = other.split(".", 1)
                _assign(eff, known, name, eff[node][param], where)
            for node, values in scenario.parameters.items():  # as simulate() applies them
                if node in eff:
                    eff[node].update(values)
            run_law = eff["controller"].get("law", "mbc")
            if run_law not in LAWS:
                raise SweepError(f"{where}: unknown law {run_law!r}; expected one of {', '.join(LAWS)}")
            h = config_hash(eff, scenario, spec.stabilised)
            if h in seen:
                continue
            seen.add(h)
            values = {}
            for col in columns:
                node, param = col.split(".", 1)
                values[col] = eff[node].get(param, known[node].get(param))
            points.append(Point(len(points), values, eff, scenario, int(eff["estimator"]["block_size"]), run_law,
                                spec.stabilised, h))
            for _, switched in scenario.switches:
                if switched not in LAWS:
                    raise SweepError(f"{scenario.name}: unknown law {switched!r} in its switches")
    return points


class SafetyRoutine:
    """The ``abort(t, log)`` predicate of a point (simulation.ClosedLoop.run calls it ~100 times a run).

    It stops the run, with the reason, when
    * the requested law (or one the scenario switches to) is no longer in charge: the controller's fallback
      took over or it landed the plate;
    * e_hat is not finite, or some |e_hat_k| exceeds metrics.LOST_BOUND (1.5 mm: the plate is lost, the same
      bound the metrics' verdict uses);
    * at the first call at or after ``stabilised.at`` (the end of the hold after the lift-off): some
      |e_hat_k| over [at - window, at] reached ``stabilised.max_error`` -- "abort if the plate is not
      stabilised" (Sec. 4.1). A rule whose time lies beyond the scenario's end is never checked.
    """

    def __init__(self, law: str, rule: Stabilised, lost_bound: float = metrics.LOST_BOUND, switches=()):
        self.law, self.rule, self.lost_bound = law, rule, float(lost_bound)
        self.laws = {law} | {switched for _, switched in switches}  #: a scenario's own switches are no handover
        self._seen = 0
        self._checked = False

    def __call__(self, t: float, log) -> str:
        start, self._seen = self._seen, len(log.t)
        ts = log.t[start:]
        for law, tk in zip(log.law[start:], ts):
            if law not in self.laws:
                what = "the controller landed the plate" if law == "land" else f"the fallback {law} took over"
                return f"{what} at t = {tk:.3f} s (law {self.law} gave no usable input)"
        e = np.asarray(log.e_hat[start:], dtype=float).reshape(-1, 3)
        bad = ~np.isfinite(e).all(axis=1)
        if bad.any():
            return f"non-finite error e_hat at t = {ts[int(np.argmax(bad))]:.3f} s"
        lost = (np.abs(e) > self.lost_bound).any(axis=1)
        if lost.any():
            i = int(np.argmax(lost))
            return (f"plate lost: |e_hat| = {np.max(np.abs(e[i])) * 1e3:.2f} mm > {self.lost_bound * 1e3:g} mm "
                    f"at t = {ts[i]:.3f} s")
        if not self._checked and t >= self.rule.at - 1e-12:
            self._checked = True
            tt = np.asarray(log.t)
            w = (tt >= self.rule.at - self.rule.window - 1e-12) & (tt <= self.rule.at + 1e-12)
            if w.any():
                peak = float(np.max(np.abs(np.asarray(log.e_hat)[w])))
                if peak >= self.rule.max_error:
                    return (f"not stabilised after the lift-off: max |e_hat| = {peak * 1e6:.1f} um over "
                            f"t = {self.rule.at - self.rule.window:g}-{self.rule.at:g} s "
                            f"(bound {self.rule.max_error * 1e6:g} um)")
        return ""


def validate(cfg: dict) -> int:
    """Check a point's parameters with the stages' own validation; returns the differentiator's n_s.

    The same checks as the nodes: the sampling parameters, the estimator node's (three negative observer
    poles, a realisable differentiator design: config_from_params(EstimatorConfig, ...).differentiator(fs)),
    and the other stage factories (gains, laws, sensor, allocator, plate). Raises ValueError with the reason.
    """
    for node in STAGE_NODES:
        sampling(cfg[node])
    fs, _ = sampling(cfg["estimator"])
    est = config_from_params(EstimatorConfig, cfg["estimator"])
    poles = est.observer_poles
    if len(poles) != 3 or any(not x < 0 for x in poles):
        raise ValueError("observer_poles must be three negative numbers, 1/s")
    n_s = est.differentiator(fs).n_samples
    make_sensor(cfg["sensor"])
    make_controller(cfg["controller"])
    make_allocator(cfg["allocator"])
    make_plate(cfg["plate_sim"])
    return int(n_s)


def warm_up() -> None:
    """Build the five stages of the default configuration once: the first build in a process pays lazy imports
    and design caches (about 1.5 s), which then do not land on the first point's ``wall_s``. Results do not
    change."""
    simulation.build_stages(load_config())


#: What a point's run may raise that is its own result (a numerical failure), not a bug of the sweep.
RUN_ERRORS = (ValueError, ArithmeticError, np.linalg.LinAlgError)


def _nan_row() -> dict:
    return {"rms_um_1": math.nan, "rms_um_2": math.nan, "rms_um_3": math.nan, "max_abs_um": math.nan,
            "max_current_A": math.nan, "saturation_ms": math.nan, "n_samples": None}


def run_point(point: Point) -> dict:
    """Run one point; its row: {column: value} with the swept values and :data:`RESULT_COLUMNS`.

    An invalid value gives ``stable = False`` and ``reason = "invalid: ..."`` without a run; a numerical
    error during the run ``reason = "error: ..."``; an aborted run the SafetyRoutine's reason, its largest
    current and no RMS (the RMS is over the whole evaluation window or not at all). A bug (any other
    exception) propagates.
    """
    t0 = time.perf_counter()
    row = {**point.values, "stable": False, "reason": "", **_nan_row(), "config_hash": point.config_hash}
    try:
        row["n_samples"] = validate(point.cfg)
    except (ValueError, TypeError, ArithmeticError) as exc:
        row["reason"] = "invalid: " + (" ".join(str(exc).split()) or type(exc).__name__)
        row["wall_s"] = time.perf_counter() - t0
        return row
    sc = point.scenario
    routine = SafetyRoutine(point.law, point.stabilised, switches=sc.switches)
    try:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            log = simulation.simulate(sc, law=point.law, cfg=point.cfg, block=point.block, abort=routine)
    except RUN_ERRORS as exc:
        row["reason"] = f"error: {type(exc).__name__}: " + " ".join(str(exc).split())
        row["wall_s"] = time.perf_counter() - t0
        return row
    a = log.arrays()
    if a["currents"].size:
        row["max_current_A"] = float(np.max(a["currents"]))
    if not log.aborted or (a["t"].size and a["t"][-1] >= sc.evaluation[1] - 1e-9):  # the whole window ran
        with np.errstate(over="ignore", invalid="ignore"):
            m = metrics.evaluate_log(log, sc)
        row.update(rms_um_1=m.rms_um[0], rms_um_2=m.rms_um[1], rms_um_3=m.rms_um[2],
                   max_abs_um=float(np.max(m.max_abs_um)), saturation_ms=m.saturation_ms)
        row["stable"] = bool(m.stable) and not log.aborted
    row["reason"] = log.aborted
    row["wall_s"] = time.perf_counter() - t0
    return row

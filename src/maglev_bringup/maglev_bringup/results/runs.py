"""Runs: the per-control-step arrays of one experiment, from a bag or from the in-process simulator.

A bag written by `maglev experiment --bag` (or by `ros2 bag record` of the same
topics) holds the controller's commands (y_r, y_hat, e_hat, f_hat, law per
control step), the allocator's currents and saturation flags, the estimator's
estimates (the conditioned measurement y and the differentiator delay) and, on
/maglev/experiment, the run's description (experiment, law, evaluation
window, fault time). The metrics (:func:`metrics_of`) are those of `maglev sim`
(:mod:`maglev_bringup.results.metrics`), so a lockstep bag gives the in-process numbers.

A *run* is a dict of per-control-step arrays, SI units (s, m, A, m/s^2), the
same whether it comes from a bag (:func:`load_run`) or from the in-process
simulator (:func:`run_from_log`):

=========  ========  =====================================================
key        shape     content
=========  ========  =====================================================
info       dict      experiment, law, duration, evaluation, fault_time
t          (n,)      control instants, s
y_r        (n, 3)    reference the controller used, m
y_hat      (n, 3)    the active law's filtered measurement, m
e_hat      (n, 3)    y_hat - y_r, m
f_hat      (n, 3)    the active law's disturbance estimate, m/s^2
law        (n,)      active law per step ("land": no law in charge)
saturated  (n, 4)    current limited, per magnet
y          (n, 3)    conditioned measurement (if recorded), m
currents   (n, 4)    commanded currents i_1..i_4 (if recorded), A
coil/gaps  (n, 4)    simulated truth: coil currents, A; air gaps, m (if recorded)
delay      float     differentiator delay delta_t (if known), s
missing    list      an incomplete bag's missing spans, one line each (only when loaded with allow_gaps)
=========  ========  =====================================================

A bag is loaded only when it is whole (:func:`maglev_bringup.results.completeness.check_blocks`, to the
experiment's duration); ``allow_gaps`` loads an incomplete one and says what it misses in ``missing``.
"""
from __future__ import annotations

import json

import numpy as np

from maglev_control.messages import law_name
from maglev_control.stages import make_estimator
from maglev_msgs_py import contract

from .. import config as configuration
from ..errors import BagError
from ..scenarios import Scenario
from .bag import bag_info, read_bag
from .completeness import check_blocks
from .metrics import RunMetrics, evaluate


def _values(msg, spec: dict) -> dict:
    return contract.unpack(spec, msg.name, msg.position)


def load_run(path, allow_gaps: bool = False) -> dict:
    """The arrays of one recorded run and its description (keys: see the module docstring).

    An incomplete bag (a block topic misses blocks of the run) is refused with a BagError naming the topic and
    the span, unless `allow_gaps`: then the run has ``missing``, one line per missing span.

    y, currents, coil/gaps and delay are there when the bag holds the estimator's
    estimates, the allocator's currents and the plate's state (maglev experiment --bag
    records them all); the metrics need only the commands and the saturation flags.
    BagError names a missing topic or message, or a message that is not what maglev records.
    """
    try:
        run = _load_run(path)
    except BagError:
        raise
    except (ValueError, IndexError, TypeError) as exc:  # not what maglev records (layout, JSON)
        raise BagError(f"bag {path}: unexpected message content: {' '.join(str(exc).split())}") from None
    check = check_blocks(path, until_ns=round(float(run["info"]["duration"]) * contract.NS_PER_S))
    if not check.whole:
        if not allow_gaps:
            lines = check.lines()
            more = f" (and {len(lines) - 3} more)" if len(lines) > 3 else ""
            raise BagError(f"bag {path} is incomplete: {'; '.join(lines[:3])}{more}; refusing metrics over a gap "
                           "(--allow-gaps computes them anyway, marked)")
        run["missing"] = check.lines()
    return run


def _load_run(path) -> dict:
    info, commands, saturated = None, {}, {}
    extra: dict = {"y": {}, "delay": {}, "currents": {}, "coil": {}, "gaps": {}}
    topics = [contract.EXPERIMENT, contract.COMMAND, contract.CURRENTS]  # read_bag names any of these missing
    topics += [t for t in (contract.ESTIMATES, contract.PLATE_STATE) if t in bag_info(path)]  # optional
    for topic, _, msg in read_bag(path, topics):
        t = contract.stamp_ns(msg) if topic != contract.EXPERIMENT else None
        if topic == contract.EXPERIMENT:
            info = json.loads(msg.data)
        elif topic == contract.COMMAND:
            commands[t] = _values(msg, contract.command_spec(msg.name[0][:-1]))
        elif topic == contract.CURRENTS:
            c = _values(msg, contract.CURRENTS_SPEC)
            saturated[t], extra["currents"][t] = c["saturated"], c["i"]
        elif topic == contract.ESTIMATES:
            e = _values(msg, contract.ESTIMATES_SPEC)
            extra["y"][t], extra["delay"][t] = e["y"], e["delay"]
        else:
            p = _values(msg, contract.PLATE_STATE_SPEC)
            extra["coil"][t], extra["gaps"][t] = p["coil"], p["gap"]
    if info is None:
        raise BagError(f"{path}: no {contract.EXPERIMENT} message (record it with `maglev experiment --bag`)")
    if not commands:
        raise BagError(f"{path}: no messages on {contract.COMMAND}")
    missing = [k for k in ("experiment", "law", "duration", "evaluation", "fault_time")
               if not isinstance(info, dict) or k not in info]
    if missing:
        raise BagError(f"{path}: the {contract.EXPERIMENT} message lacks {', '.join(missing)}")
    return {"info": info, **run_arrays(commands, saturated, info["duration"], extra=extra)}


def run_arrays(commands: dict, saturated: dict, duration: float, n_max: int | None = None,
               extra: dict | None = None) -> dict:
    """Per control step arrays from {stamp ns: command values} and {stamp ns: saturation flags}.

    extra: optional {key: {stamp ns: value}} (y, currents, coil, gaps: arrays; delay:
    scalar) added as arrays over the same steps (NaN where a step has none); a key
    without any value is left out, and delay becomes one number (the median), s.
    """
    stamps = sorted(s for s in commands.keys() & saturated.keys() if s <= round(duration * contract.NS_PER_S))[:n_max]
    c = [commands[s] for s in stamps]
    run = {"t": np.array(stamps) * 1e-9, "e_hat": np.array([x["e_hat"] for x in c]),
           "y_hat": np.array([x["y_hat"] for x in c]), "y_r": np.array([x["y_r"] for x in c]),
           "f_hat": np.array([x["f_hat"] for x in c]),
           "law": [law_name(x["law"]) for x in c],
           "saturated": np.array([saturated[s] > 0.5 for s in stamps])}
    for key, values in (extra or {}).items():
        if not values:
            continue
        if key == "delay":
            run["delay"] = float(np.median(list(values.values())))
            continue
        width = np.size(next(iter(values.values())))
        run[key] = np.array([values.get(s, np.full(width, np.nan)) for s in stamps], dtype=float)
    return run


def differentiator_delay(cfg: dict | None = None, fs: float | None = None) -> float:
    """The differentiator delay delta_t of a configuration (config.load()), s; fs overrides f_s, Hz."""
    params = dict((cfg or configuration.load())["estimator"])
    if fs is not None:
        params["fs"] = float(fs)
    return float(make_estimator(params).delay)


def run_from_log(log, scenario: Scenario, law: str, delay: float | None = None) -> dict:
    """A run dict (the keys of load_run) from an in-process simulation log (offline.simulation.Log)."""
    a = log.arrays()
    run = {k: v for k, v in a.items()}
    run["law"] = list(a["law"])
    run["info"] = scenario.describe(law)
    run["delay"] = differentiator_delay() if delay is None else float(delay)
    return run


def metrics_of(run: dict) -> RunMetrics:
    """The paper's metrics (Sec. 4.3.1) of a run dict over its evaluation window."""
    i = run["info"]
    return evaluate(run["t"], run["e_hat"], run["saturated"], tuple(i["evaluation"]), i["fault_time"], run["law"])


def lost_steps(t) -> int:
    """Control steps missing between the first and the last of the equally spaced stamps t (s)."""
    if len(t) < 3:
        return 0
    d = np.diff(np.asarray(t, dtype=float))
    step = float(np.min(d))
    return int(np.sum(np.rint(d / step) - 1)) if step > 0 else 0

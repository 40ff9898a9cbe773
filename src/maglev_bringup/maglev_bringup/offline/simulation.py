"""The in-process simulator: the graph's five stages called in the graph's order.

One control step (the plate's block k of M samples):

    raw      = plate.step_block(currents, M)            # plate_sim node
    cond     = sensor.process_block(raw)                # sensor node
    est      = estimator.process_block(cond.y, applied)  # estimator node
    cmd      = controller.step(est)                     # controller node
    alloc    = allocator.step(cmd.kind, cmd.values, h)  # allocator node
    currents, applied = alloc.currents, alloc.applied   # back to plate and estimator

The ROS nodes wrap exactly these stage objects, built from the same
parameters file by the same functions (:func:`build_stages`), so a lockstep
graph and this loop compute the same numbers.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from maglev_control.allocation import Allocator
from maglev_control.estimation import EstimatorStage
from maglev_control.laws import ControllerStage
from maglev_control.sensor import SensorConditioning
from maglev_control.stages import (make_allocator, make_controller, make_estimator, make_sensor, sample_time,
                                  sampling)
from maglev_plant_sim.factory import make_plate
from maglev_plant_sim.faults import Fault
from maglev_plant_sim.plate import Plate

from .. import config as configuration
from ..scenarios import Scenario


@dataclass
class Stages:
    """The five stages of one closed loop, and its sampling (f_s in Hz, M samples per block)."""

    plate: Plate
    sensor: SensorConditioning
    estimator: EstimatorStage
    controller: ControllerStage
    allocator: Allocator
    fs: float
    M: int


def build_stages(cfg: dict | None = None) -> Stages:
    """The five stages from a loaded configuration (config.load())."""
    cfg = cfg or configuration.load()
    est = make_estimator(cfg["estimator"])
    fs, M = sampling(cfg["plate_sim"])
    return Stages(make_plate(cfg["plate_sim"]), make_sensor(cfg["sensor"]), est,
                  make_controller(cfg["controller"]), make_allocator(cfg["allocator"]), fs, M)


def to_fault(spec) -> Fault:
    """The plate's Fault of a scenario's FaultSpec."""
    return Fault(kind=spec.kind, channel=spec.channel, value=spec.value, t_start=spec.t, t_end=spec.t_end)


@dataclass
class Log:
    """Per control step records (rows), SI units."""

    t: list = field(default_factory=list)
    y: list = field(default_factory=list)  #: conditioned measurement y_1..y_3
    y_hat: list = field(default_factory=list)  #: the active law's filtered measurement
    y_r: list = field(default_factory=list)
    e_hat: list = field(default_factory=list)
    f_hat: list = field(default_factory=list)  #: the active law's f_hat (g + eta_hat for the MBC)
    currents: list = field(default_factory=list)  #: commanded, A
    coil: list = field(default_factory=list)  #: actual coil currents, A
    saturated: list = field(default_factory=list)
    gaps: list = field(default_factory=list)  #: true air gaps, m
    law: list = field(default_factory=list)
    aborted: str = ""  #: why the run stopped before the scenario's end ("" when it ran to the end)

    def arrays(self) -> dict:
        return {k: np.asarray(v) for k, v in self.__dict__.items() if k != "aborted"}


class ClosedLoop:
    """Runs the five stages in the graph's order."""

    def __init__(self, cfg: dict | None = None, stages: Stages | None = None):
        self.stages = stages or build_stages(cfg)
        self.currents = np.zeros(4)
        self.applied = np.zeros((4, 3))  # plate at rest: no current, no input of any kind
        self.k = 0

    def step(self) -> dict:
        """One control step; returns the records of this step."""
        s = self.stages
        raw = s.plate.step_block(self.currents, s.M)
        t = sample_time(self.k * s.M + s.M - 1, s.fs)
        cond = s.sensor.process_block(raw)
        est = s.estimator.process_block(cond.y, self.applied, t, cond.valid, cond.reason)
        cmd = s.controller.step(est)
        alloc = s.allocator.step(cmd.kind, cmd.values, cond.h[-1])
        self.currents, self.applied = alloc.currents, alloc.applied
        self.k += 1
        return dict(t=t, y=cond.y[-1], y_hat=cmd.y_hat, y_r=cmd.y_r, e_hat=cmd.e_hat, f_hat=cmd.f_hat,
                    currents=alloc.currents, coil=s.plate.currents, saturated=alloc.saturated,
                    gaps=s.plate.gaps, law=cmd.law)

    def run(self, scenario: Scenario, progress=None, abort=None) -> Log:
        """Run a scenario from rest; `progress(t, duration)` is called now and then.

        `abort(t, log)`, when given, is called at the same points (about 100 times per run) with the
        log so far; a non-empty string it returns stops the run there and is kept as `log.aborted`.
        """
        s = self.stages
        s.controller.set_reference(scenario.trajectory())
        for spec in scenario.faults:
            s.plate.faults.add(to_fault(spec))
        n_steps = int(round(scenario.duration * s.fs / s.M))
        log = Log()
        every = max(1, n_steps // 100)
        switches = list(scenario.switches)
        for k in range(n_steps):
            rec = self.step()
            for key, value in rec.items():
                getattr(log, key).append(value)
            while switches and rec["t"] >= switches[0][0] - 1e-12:  # as the graph: between two steps
                s.controller.set_law(switches.pop(0)[1])
            if k % every == 0 or k == n_steps - 1:
                if progress is not None:
                    progress(rec["t"], scenario.duration)
                if abort is not None:
                    log.aborted = abort(rec["t"], log) or ""
                    if log.aborted:
                        break
        return log


def simulate(scenario: Scenario, law: str | None = None, cfg: dict | None = None, fs: float | None = None,
             block: int | None = None, seed: int | None = None, progress=None, abort=None) -> Log:
    """Run one scenario in-process with optional overrides of law, f_s, M and seed (`abort`: see ClosedLoop.run)."""
    cfg = {k: dict(v) for k, v in (cfg or configuration.load()).items()}
    for node in cfg:
        if fs is not None:
            cfg[node]["fs"] = float(fs)
        if block is not None:
            cfg[node]["block_size"] = int(block)
    if seed is not None:
        cfg["plate_sim"]["seed"] = int(seed)
    for node, values in scenario.parameters.items():
        cfg[node].update(values)
    if law is not None:
        cfg["controller"]["law"] = law
    return ClosedLoop(cfg).run(scenario, progress, abort)

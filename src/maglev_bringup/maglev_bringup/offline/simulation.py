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

Each stage's per-sample arithmetic is a compiled kernel (:mod:`maglev_common.jit`).
:meth:`ClosedLoop.step` calls the stages one by one, as the nodes do;
:meth:`ClosedLoop.run` calls the same kernels in the same order inside one
compiled loop (:func:`closed_loop_steps`), which is what makes the paper's
rate (M = 1, control at 32 kHz) affordable. Both give the same bits
(tests/test_kernels.py).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from maglev_control.allocation import Allocator, allocate_block
from maglev_control.estimation import EstimatorStage, estimate_block
from maglev_common.jit import kernel
from maglev_control.laws import LAW_CODES, ControllerStage, command_samples, control_step, remember_command
from maglev_control.sensor import INVALID, SensorConditioning, condition_block
from maglev_control.stages import make_allocator, make_controller, make_estimator, make_sensor, sample_time, sampling
from maglev_control.trajectory import reference_at
from maglev_plant_sim.factory import make_plate
from maglev_plant_sim.faults import Fault, current_map, faulty_current
from maglev_plant_sim.plate import Plate, limit_command, plate_block

from .. import config as configuration
from ..scenarios import Scenario
from ..scenarios import load as load_scenario


#: The in-process simulator's default block size: the paper's rate, one control step per 32 kHz sample
#: (``maglev sim``; ``--block`` overrides it; the graph uses ``block_size`` of maglev.yaml).
PAPER_BLOCK = 1


@dataclass
class Stages:
    """The five stages of one closed loop, and its sampling.

    Parameters
    ----------
    plate : Plate
    sensor : SensorConditioning
    estimator : EstimatorStage
    controller : ControllerStage
    allocator : Allocator
        The stages, in the graph's order.
    fs : float
        Sample rate f_s, Hz.
    M : int
        Samples per block (per control step).
    """

    plate: Plate
    sensor: SensorConditioning
    estimator: EstimatorStage
    controller: ControllerStage
    allocator: Allocator
    fs: float
    M: int


def build_stages(cfg: dict | None = None) -> Stages:
    """The five stages from a loaded configuration, built as the nodes build them.

    Parameters
    ----------
    cfg : dict, optional
        Parameters per node (``config.load()``, the default): plate_sim, sensor, estimator,
        controller, allocator.

    Returns
    -------
    Stages
        f_s and M from the plate_sim node's parameters.
    """
    cfg = cfg or configuration.load()
    est = make_estimator(cfg["estimator"])
    fs, M = sampling(cfg["plate_sim"])
    return Stages(make_plate(cfg["plate_sim"]), make_sensor(cfg["sensor"]), est,
                  make_controller(cfg["controller"]), make_allocator(cfg["allocator"]), fs, M)


def to_fault(spec) -> Fault:
    """The plate's Fault of a scenario's FaultSpec.

    Parameters
    ----------
    spec : FaultSpec
        A scenario's fault (kind, channel, value, t and t_end in s).

    Returns
    -------
    Fault
    """
    return Fault(kind=spec.kind, channel=spec.channel, value=spec.value, t_start=spec.t, t_end=spec.t_end)


#: Per control step records of a run: name -> values per step (SI units).
LOG_FIELDS = {
    "t": (),  #: time of the step's newest sample, s
    "y": (3,),  #: conditioned measurement y_1..y_3, m
    "y_hat": (3,),  #: the active law's filtered measurement, m
    "y_r": (3,),  #: reference, m
    "e_hat": (3,),  #: y_hat - y_r, m
    "f_hat": (3,),  #: the active law's f_hat (g + eta_hat for the MBC), m/s^2
    "currents": (4,),  #: commanded, A
    "coil": (4,),  #: actual coil currents, A
    "saturated": (4,),  #: 1 where a limit changed the command
    "gaps": (4,),  #: true air gaps, m
    "law": (),  #: code of the law in charge (laws.LAW_CODES)
}


class Log:
    """The records of a run, one row per control step (arrays preallocated).

    Each field of :data:`LOG_FIELDS` is an attribute holding the rows so far; ``law`` holds the
    laws' names, ``saturated`` booleans.

    Parameters
    ----------
    steps : int
        Rows to preallocate.

    Attributes
    ----------
    buffers : dict of str to ndarray
        The preallocated arrays, one per field of :data:`LOG_FIELDS` (``law`` as codes into
        laws.LAW_CODES).
    n : int
        Rows written.
    aborted : str
        Why the run stopped before the scenario's end ("" when it ran to the end).
    """

    def __init__(self, steps: int):
        self.buffers = {k: np.zeros((steps,) + shape) for k, shape in LOG_FIELDS.items()}
        self.n = 0  #: rows written
        self.aborted = ""

    def __getattr__(self, name):
        buffers = self.__dict__.get("buffers")
        if buffers is None or name not in buffers:
            raise AttributeError(name)
        if name == "law":
            return np.array(LAW_CODES)[buffers["law"][:self.n].astype(int)]
        if name == "saturated":
            return buffers[name][:self.n] > 0.5
        return buffers[name][:self.n]

    def append(self, record: dict) -> None:
        """Write one step's records as the next row.

        Parameters
        ----------
        record : dict
            The dict :meth:`ClosedLoop.step` returns (keys of :data:`LOG_FIELDS`; ``law`` a name).
        """
        for key, value in record.items():
            self.buffers[key][self.n] = LAW_CODES.index(value) if key == "law" else value
        self.n += 1

    def arrays(self) -> dict:
        """Copies of the rows so far.

        Returns
        -------
        dict of str to ndarray
            One per field of :data:`LOG_FIELDS`, as the attributes give them.
        """
        return {k: getattr(self, k).copy() for k in LOG_FIELDS}


@kernel
def closed_loop_steps(steps, n0, M, fs, plate, sensor, estimator, est, controller, allocator, currents, applied,
                      noise, times, log, row, acted, watch_lost):
    """Control steps of the five stages' kernels in the graph's order (as :meth:`ClosedLoop.step`).

    The stage arguments are the stages' kernel arguments as :meth:`ClosedLoop.steps` assembles them.
    Estimates are never stale here (as :meth:`ClosedLoop.step`, which gives the controller no ``now``).
    With `watch_lost` the steps end after the first one without control once the law has acted (what
    the controller's liftoff.Regain watches): the stages take over from there, step by step.

    Parameters
    ----------
    steps : int
        Number of control steps.
    n0 : int
        Index of the first step's first sample.
    M : int
        Samples per block.
    fs : float
        Sample rate, Hz.
    plate : tuple
        ``Plate.loop_args()``: ``(state, substeps, fault table, Plate.kernel_args(), noise_std, quant)``.
    sensor : tuple
        ``SensorConditioning.kernel_args(M)``.
    estimator : tuple
        ``EstimatorStage.kernel_args(M)``.
    est : ndarray, shape (30,)
        The estimates vector the estimator's kernel fills (the estimator's ``bank.out``).
    controller : tuple
        ``ControllerStage.loop_args(delay)``: ``(law code, fallback code, gain vector, g,
        Trajectory.kernel_args(), reference delay, prediction horizon of the first input, model prediction,
        command already sent, inputs per command R, sample period)`` (s; the delay 0 without reference_delay;
        the command already sent updated in place).
    allocator : tuple
        ``Allocator.loop_args()`` (the allocation (11) by law code: each step takes its law's).
    currents : ndarray, shape (R, 4)
        The commanded currents, A, one row held over the block (R = 1) or one per sample (R = M, per-sample
        commands); carried from step to step (in: the previous step's).
    applied : ndarray, shape (R, 4, 3)
        The applied inputs, carried likewise.
    noise : ndarray, shape (steps M, 4)
        The plate's standard normal sensor noise draws for all samples.
    times : ndarray, shape (steps,)
        Each step's time: the graph's stamp of its newest sample (stages.sample_time), s.
    log : tuple of ndarray
        The log buffers, in the order of :data:`LOG_FIELDS`.
    row : int
        The row of the first step's records.
    acted : bool
        Whether the law has acted before the first step (liftoff.Regain.acted).
    watch_lost : bool
        End after the first step without control once the law has acted (liftoff.Regain on).

    Returns
    -------
    done : int
        Steps taken (`steps`, or fewer when a stretch without control began).
    acted : bool
        Whether the law has acted by then.
    """
    state, substeps, faults, plate_consts, noise_std, quant = plate
    law, fallback, gains, g, reference, delay, horizon, model, last, R, dt = controller
    t_log, y_log, yhat_log, yr_log, ehat_log, fhat_log, cur_log, coil_log, sat_log, gaps_log, law_log = log
    raw, y, h = np.empty((M, 4)), np.empty((M, 3)), np.empty((M, 4))
    invalid, frozen, failed = np.zeros(4, np.int64), np.zeros(4, np.int64), np.zeros(4, np.int64)
    ref, values, y_hat, f_hat = np.empty((3, 3)), np.empty(3), np.empty(3), np.empty(3)
    saturated, h_c, a, b, command = np.empty((R, 4)), np.empty(4), np.empty(4), np.empty(4), np.empty((R, 4))
    inputs = np.empty((R, 3))
    for k in range(steps):
        n = n0 + k * M
        for r in range(R):  # Plate.command: the driver's limits
            limit_command(currents[r], plate_consts[0], plate_consts[1], command[r])
        plate_block(state, n, fs, substeps, command, faults, *plate_consts, noise[k * M:(k + 1) * M], noise_std,
                    quant, raw)
        status = condition_block(raw, *sensor, y, h, invalid, frozen, failed)
        t = times[k]
        finite = estimate_block(y, applied, *estimator)
        reference_at(*reference, t - delay, ref)
        acting = status != INVALID and finite
        used, kind, _ = control_step(law, fallback, acting, False, est, y[M - 1], ref, gains, g, values, y_hat, f_hat,
                                     horizon, last)
        if R > 1:  # per-sample commands (ControllerStage.step_vector)
            command_samples(used, est, y[M - 1], ref, gains, g, horizon, last, dt, values, inputs)
        else:
            for c in range(3):
                inputs[0, c] = values[c]
        if model:
            remember_command(last, kind, inputs[R - 1])
        allocate_block(kind, inputs, h[M - 1], allocator[0][used], allocator[1], allocator[2], allocator[3],
                       allocator[4], allocator[5], currents, saturated, h_c, applied)  # V by the law's code
        r = row + k
        t_log[r] = t
        current_map(faults, (n + M) / fs, a, b)
        for j in range(4):
            cur_log[r, j] = currents[R - 1, j]
            coil_log[r, j] = faulty_current(state[8 + j], a[j], b[j], plate_consts[0], plate_consts[1])
            sat = 0.0
            for q in range(R):
                sat = max(sat, saturated[q, j])
            sat_log[r, j] = sat
            gaps_log[r, j] = state[j]
        for c in range(3):
            y_log[r, c] = y[M - 1, c]
            yhat_log[r, c] = y_hat[c]
            yr_log[r, c] = ref[0, c]
            ehat_log[r, c] = y_hat[c] - ref[0, c]
            fhat_log[r, c] = f_hat[c]
        law_log[r] = used
        if acting:
            acted = True
        elif acted and watch_lost:  # a stretch without control begins: the stages' Regain takes it from here
            return k + 1, acted
    return steps, acted


class LoopState(NamedTuple):
    """The closed loop's state (:meth:`ClosedLoop.checkpoint`): each stage's record, and what the loop carries."""

    k: int  #: control steps done
    currents: np.ndarray  #: the commanded currents of the last step, A
    applied: np.ndarray  #: the inputs they realise (allocation.INPUT_KINDS rows)
    plate: tuple  #: Plate.checkpoint()
    sensor: tuple  #: SensorConditioning.checkpoint()
    estimator: tuple  #: EstimatorStage.checkpoint()
    controller: tuple  #: ControllerStage.checkpoint()
    allocator: tuple  #: Allocator.checkpoint()


class ClosedLoop:
    """Runs the five stages in the graph's order.

    Parameters
    ----------
    cfg : dict, optional
        Parameters per node for :func:`build_stages` (default ``config.load()``).
    stages : Stages, optional
        The stages to run, instead of building them from `cfg`.

    Attributes
    ----------
    currents : ndarray, shape (4,) or (M, 4)
        The commanded currents of the last step, A (one row per sample with per-sample commands).
    applied : ndarray, shape (4, 3) or (M, 4, 3)
        The inputs they realise (allocation.INPUT_KINDS rows), likewise.
    k : int
        Control steps done.
    """

    def __init__(self, cfg: dict | None = None, stages: Stages | None = None):
        self.stages = stages or build_stages(cfg)
        self.currents = np.zeros(4)
        self.applied = np.zeros((4, 3))  # plate at rest: no current, no input of any kind
        self.k = 0

    def step(self) -> dict:
        """One control step, the stages called one by one.

        Returns
        -------
        dict
            The step's records, keys of :data:`LOG_FIELDS` (``law`` a name).
        """
        s = self.stages
        raw = s.plate.step_block(self.currents, s.M)
        t = sample_time(self.k * s.M + s.M - 1, s.fs)
        cond = s.sensor.process_block(raw)
        est = s.estimator.process_block(cond.y, self.applied, t, cond.valid, cond.reason)
        cmd = s.controller.step(est)
        alloc = s.allocator.step(cmd.kind, cmd.values if cmd.samples is None else cmd.samples, cond.h[-1],
                                 LAW_CODES.index(cmd.law))
        if alloc.currents_samples is None:
            self.currents, self.applied = alloc.currents, alloc.applied
        else:  # per-sample commands: the next block gets one command per sample
            self.currents, self.applied = alloc.currents_samples, alloc.applied_samples
        self.k += 1
        return dict(t=t, y=cond.y[-1], y_hat=cmd.y_hat, y_r=cmd.y_r, e_hat=cmd.e_hat, f_hat=cmd.f_hat,
                    currents=alloc.currents, coil=s.plate.currents, saturated=alloc.saturated,
                    gaps=s.plate.gaps, law=cmd.law)

    def checkpoint(self) -> LoopState:
        """The loop's state as one record of the stages' records (copies): :meth:`restore` returns to it.

        A loop built from the same parameters and restored from it continues as this loop does, to the bit.

        Returns
        -------
        LoopState
        """
        s = self.stages
        return LoopState(self.k, np.array(self.currents, dtype=float), np.array(self.applied, dtype=float),
                         s.plate.checkpoint(), s.sensor.checkpoint(), s.estimator.checkpoint(),
                         s.controller.checkpoint(), s.allocator.checkpoint())

    def restore(self, record: LoopState) -> None:
        """Return to a :meth:`checkpoint` of a loop built from the same parameters.

        Parameters
        ----------
        record : LoopState
        """
        s = self.stages
        for name in ("plate", "sensor", "estimator", "controller", "allocator"):
            getattr(s, name).restore(getattr(record, name))
        self.k = int(record.k)
        self.currents, self.applied = record.currents.copy(), record.applied.copy()

    def compiled(self) -> bool:
        """Whether :meth:`steps` can run the compiled loop: every stage started, the direct differentiator.

        Returns
        -------
        bool
        """
        s = self.stages
        return s.sensor.started and s.estimator.started and s.estimator.bank.path == "direct"

    def steps(self, n: int, log: Log) -> None:
        """Control steps into a log, in the compiled loop when :meth:`compiled`, else step by step.

        Parameters
        ----------
        n : int
            Number of steps.
        log : Log
            Receives one row per step.

        Raises
        ------
        ValueError
            If the log has no room left for n rows.
        """
        room = len(log.buffers["t"]) - log.n
        if n > room:
            raise ValueError(f"the log has room for {room} more steps, not {n}")
        s = self.stages
        regain = s.controller.regain
        while n > 0:
            if not self.compiled() or regain.state != regain.WATCHING:  # Regain's drop and lift-off: the stages
                log.append(self.step())
                n -= 1
                continue
            done = self._compiled_steps(n, log)
            if done < n:  # a stretch without control began at the last step taken
                regain.lose()
            n -= done

    def _compiled_steps(self, n: int, log: Log) -> int:
        """Up to n steps in the compiled loop (:func:`closed_loop_steps`); returns the number taken."""
        s = self.stages
        ctl = s.controller
        R = ctl.samples  # rows of each step's command: 1 held, M per sample (a held command repeated before)
        currents = np.array(np.broadcast_to(np.reshape(self.currents, (-1, 4)), (R, 4)), dtype=float)  # copies
        applied = np.array(np.broadcast_to(np.reshape(self.applied, (-1, 4, 3)), (R, 4, 3)), dtype=float)
        noise_at = s.plate.noise_state()
        done, ctl.regain.acted = closed_loop_steps(
            n, s.plate.n, s.M, s.fs, s.plate.loop_args(), s.sensor.kernel_args(s.M), s.estimator.kernel_args(s.M),
            s.estimator.bank.out, ctl.loop_args(s.estimator.delay), s.allocator.loop_args(), currents,
            applied, s.plate.noise(n * s.M),
            np.array([sample_time((self.k + j) * s.M + s.M - 1, s.fs) for j in range(n)]),
            tuple(log.buffers.values()), log.n, ctl.regain.acted, ctl.regain.error > 0)
        self.currents, self.applied = (currents[0], applied[0]) if R == 1 else (currents, applied)
        if done < n:  # the draws of the steps not taken are the next steps' again
            s.plate.set_noise_state(noise_at, done * s.M)
        s.plate.advance(done * s.M)
        s.estimator.advance(done * s.M)
        log.n += done
        self.k += done
        return done

    def first_step_at(self, t: float, k: int) -> int:
        """The first step index >= k whose time (its newest sample's stamp) is >= t.

        Parameters
        ----------
        t : float
            Time, s.
        k : int
            Smallest step index.

        Returns
        -------
        int
        """
        s = self.stages
        k = max(k, int(np.floor((t * s.fs - s.M + 1) / s.M)) - 1)
        while sample_time(k * s.M + s.M - 1, s.fs) < t:
            k += 1
        return k

    def run(self, scenario: Scenario, progress=None, abort=None) -> Log:
        """Run a scenario: its reference, its faults (added to the plate's) and its law switches.

        The run starts from the stages' present state: from rest for a new ClosedLoop.

        Parameters
        ----------
        scenario : Scenario
            The scenario (duration in s).
        progress : callable, optional
            ``progress(t, duration)``, called now and then (about 100 times per run), t in s.
        abort : callable, optional
            ``abort(t, log)``, called at the same points with the log so far; a non-empty string it
            returns stops the run there and is kept as ``log.aborted``.

        Returns
        -------
        Log
            One row per control step.
        """
        s = self.stages
        s.controller.set_reference(scenario.trajectory())
        for spec in scenario.faults:
            s.plate.faults.add(to_fault(spec))
        n_steps = int(round(scenario.duration * s.fs / s.M))
        log = Log(n_steps)
        every = max(1, n_steps // 100)
        switches = list(scenario.switches)
        while log.n < n_steps:
            if log.n == 0:
                log.append(self.step())  # the first block also sets the stages' initial states
            else:
                # up to the next progress point, or the step after which a switch takes effect
                end = min(n_steps, (log.n // every + 1) * every + 1)
                if switches:
                    end = min(end, self.first_step_at(switches[0][0] - 1e-12, log.n) + 1)
                self.steps(end - log.n, log)
            t = float(log.buffers["t"][log.n - 1])
            while switches and t >= switches[0][0] - 1e-12:  # as the graph: between two steps
                s.controller.set_law(switches.pop(0)[1])
            k = log.n - 1
            if k % every == 0 or k == n_steps - 1:
                if progress is not None:
                    progress(t, scenario.duration)
                if abort is not None:
                    log.aborted = abort(t, log) or ""
                    if log.aborted:
                        break
        return log


def simulate(scenario: Scenario, law: str | None = None, cfg: dict | None = None, fs: float | None = None,
             block: int | None = None, seed: int | None = None, progress=None, abort=None) -> Log:
    """Run one scenario in-process with optional overrides of law, f_s, M and seed.

    The scenario's own parameters override the configuration; `law` overrides those.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    law : str, optional
        The controller's law (one of laws.LAWS).
    cfg : dict, optional
        Parameters per node; default ``config.load()`` (copied, not changed).
    fs : float, optional
        Sample rate f_s of every node, Hz.
    block : int, optional
        Block size M of every node.
    seed : int, optional
        The plate's noise seed.
    progress, abort : callable, optional
        As :meth:`ClosedLoop.run`.

    Returns
    -------
    Log
    """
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


def compile_kernels() -> None:
    """Compile (or load from the cache) every kernel the nodes and the in-process loop call.

    It runs a few steps of the stages one by one and of the compiled loop, at M = 1 and M = 32.
    ``scripts/setup.sh`` runs it once, so that no node compiles at start-up.
    """
    scenario = load_scenario("vertical")
    for M in (1, 32):
        short = replace(scenario, duration=4 * M / 32000.0)
        loop = ClosedLoop({node: {**values, "block_size": M} for node, values in configuration.load().items()})
        loop.run(short)
        loop.step()
    scenario.trajectory()(np.linspace(0.0, 1.0, 3))

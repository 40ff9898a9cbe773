"""How the simulated plate steps in a graph: the start, the lockstep and real-time protocols, the landing.

The plate (:class:`~maglev_plant_sim.plate.Plate`) computes block k, ``plate.step_block(currents, M)``,
with the currents that answered block k-1 (zeros before the first answer), as
``maglev_bringup.offline.simulation.ClosedLoop`` calls it. A stepper decides when to step and with
which currents; it uses no ROS (the plate_sim node gives it the messages and the clock, and publishes
what it steps through :class:`Output`). :class:`Stepper` holds what both protocols share (the start,
stop_at, one block's step, the re-arm's driver side); :class:`LockstepStepper` and
:class:`RealtimeStepper` are the two protocols below, and :func:`make_stepper` picks one.

States (:class:`State`)::

    IDLE --start--> CONNECTING --graph complete--> SETTLING --SETTLE_S--> RUNNING
    RUNNING --stop_at reached--> FINISHED --stop_at moved on--> RUNNING
    RUNNING --MAX_TIMEOUTS lockstep timeouts--> DISARMED --rearm--> REARMING --every node heard--> RUNNING

lockstep
    The plate is the only clock. After block k it waits for the currents stamped with block k's
    stamp and steps block k+1 when they arrive. Currents with other stamps are reported and
    ignored. Without an answer for ``lockstep_timeout`` wall seconds the block is published again;
    after MAX_TIMEOUTS in a row the current driver trips, the plate steps on by itself while the
    currents ramp to zero and it falls onto its screws (LAND_S), and waits for ``rearm``. After
    the re-arm it publishes the driver's status naming the last block before it
    (``contract.driver_rearmed_status``) and steps the next block only once every subscriber has
    that message (at most REARM_WAIT_S): a node that was stalled, or is busy dropping its backlog,
    then takes the re-arm before the first block after it, and restarts there. That first block is
    republished as any other, but its timeouts trip the driver only after REARM_GRACE_S (a node
    respawned just before the re-arm may still be discovering its peers). A ``rearm`` while the
    driver is armed but commands no current (the controller landed the plate by itself because the
    graph could not keep up: the controller's KeepUp) publishes such a status too, so the
    control side lifts off again.
    Back-pressure (:class:`RecorderHolds`): a recorder that is part of the run acknowledges the blocks it has
    written (``contract.RECORDER_ACK``); the plate steps block k+1 only while every such recorder has written
    block k+1-HOLD_WINDOW_BLOCKS, so no block leaves the writers' history before the recorder has it, however
    long it stalls. Held, the plate waits (no lockstep timeout runs); a recorder that goes away stops holding,
    one that has not acknowledged for HOLD_MAX_S is let go with an error (its bag then misses blocks).
    Observers that do not acknowledge (the monitor, live views) never hold the plate.
real time
    ``tick`` (a wall timer of period M/f_s) steps one block with the latest currents (the last are
    held when the answer is late). Stamps are wall time: start_wall_ns + sample_ns(n, f_s). A tick
    at which the previous block has not been answered is a deadline miss. A tick that fires late
    steps every block due by then (at most MAX_CATCH_UP), each a deadline miss but the last: the
    plant does not wait for the computer, and the stamps stay wall time (a plate that fell behind
    would make every estimate look old to the controller). More than MAX_CATCH_UP blocks due means
    the plate itself was stopped (its process stalled): it steps MAX_CATCH_UP and moves its time line
    on by the rest (``skipped``), so the stamps are wall time again at once and the control side sees
    a gap. A simulated plant catching up seconds at twice real time is what no real plant does, and
    no control loop can follow it (a real-time container stalled for seconds does not fly again
    until such a catch-up is over).
    ``rearm`` lifts off only from a plate at rest on its screws and once the control side has answered
    the blocks steadily for REARM_STEADY_S; until then it is refused with one line saying which.
"""
from __future__ import annotations

import enum
import time
from typing import Callable, Protocol

import numpy as np

from maglev_msgs_py.contract import HOLD_WINDOW_BLOCKS, NS_PER_S, REARM, driver_rearmed_note, sample_ns

from .driver import ARMED, CurrentDriver
from .faults import format_time
from .plate import Plate

__all__ = ["State", "Output", "Stepper", "LockstepStepper", "RealtimeStepper", "make_stepper", "RecorderHolds",
           "HOLD_MAX_S", "SETTLE_S", "MAX_TIMEOUTS", "LAND_S", "REARM_WAIT_S", "MAX_CATCH_UP",
           "REARM_STEADY_S", "REST_TOLERANCE", "format_stamp"]

#: Wall seconds between "graph connected" and block 0 (discovery of the matching endpoints).
SETTLE_S = 0.5
#: Lockstep timeouts in a row after which the driver trips and the plate lands.
MAX_TIMEOUTS = 10
#: Sim seconds the plate keeps stepping after a lockstep trip once the ramp is done (it falls and settles).
LAND_S = 0.3
#: Real time: a re-arm is refused until every gap is this close to the plate's rest on its screws, m.
REST_TOLERANCE = 0.05e-3
#: Real time: a re-arm that lifts off is refused until the control side has answered the plate's blocks for this
#: long (wall s) without a gap longer than half the driver's timeout: a node that was just respawned or resumed
#: can pause for longer than the driver's timeout within its first second and trip the re-armed driver again; a
#: real bed arms its amplifiers on a steady heartbeat too.
REARM_STEADY_S = 1.0
#: Real time: blocks stepped at most in one tick when the timer fired late (the plate catches up with wall time).
MAX_CATCH_UP = 10
#: Lockstep: wall seconds the first block after a re-arm waits at most for every node to have the driver's status.
REARM_WAIT_S = 1.0
#: Lockstep: wall seconds the first block after a re-arm may go unanswered before its timeouts can trip the driver
#: again. A node respawned just before the re-arm may still be discovering its peers (seconds on a loaded 2-core
#: machine), and a plate that trips again before that lands for good.
REARM_GRACE_S = 10.0
#: Lockstep: wall seconds the plate waits at most for one recorder's acknowledgement before it lets it go (steps on
#: without waiting for it; its bag then misses blocks). A recorder SIGSTOPped, or starved on a loaded machine,
#: for less than this loses nothing.
HOLD_MAX_S = 120.0


class State(enum.StrEnum):
    """Where the stepping is (the ``state`` the plate_sim diagnostics show)."""

    IDLE = "idle"  #: waiting for the start service (autostart false)
    CONNECTING = "connecting"  #: waiting until every data-path topic has a publisher and a subscriber
    SETTLING = "settling"  #: the graph is complete; block 0 follows after SETTLE_S
    RUNNING = "running"  #: stepping
    FINISHED = "finished"  #: stop_at reached; a later stop_at resumes
    DISARMED = "disarmed"  #: lockstep peer lost: the plate has landed; rearm steps on
    REARMING = "rearming"  #: lockstep: re-armed; the next block follows once every node has heard of it


class Output(Protocol):
    """What a Stepper needs from its node."""

    def publish(self, stamp: int, raw: np.ndarray) -> None:
        """Publish the block `raw` (M, 4) of raw readings stamped `stamp` (ns)."""

    def republish(self) -> None:
        """Publish the last block again (a lockstep timeout)."""

    def report(self, level: str, message: str, publish: bool = False, log: bool = False) -> None:
        """Show a "warn" or "error" event on /diagnostics (and the log)."""

    def info(self, message: str) -> None:
        """Log a line."""

    def error(self, message: str) -> None:
        """Log an error."""

    def status_changed(self) -> None:
        """Publish the diagnostics now."""

    def driver_changed(self) -> None:
        """Publish the current driver's state now."""

    def driver_heard(self) -> bool:
        """True once every subscriber of the driver's state has its last message."""

    def recorders(self) -> set[str]:
        """Lockstep: the full names of the nodes that publish recorder acknowledgements (contract.RECORDER_ACK)."""

    def ticks(self, on: bool) -> None:
        """Real time: start (or reset) the tick timer of period M/f_s, or stop it."""


def format_stamp(ns: int) -> str:
    """A stamp (ns) as the plate's messages print it, in s."""
    return format_time(ns * 1e-9)


class RecorderHolds:
    """Lockstep back-pressure: the recorders that must not lose a block, and how far each has written.

    Parameters
    ----------
    window_ns : int
        How far (ns of stamps) a recorder may be behind the next block before the plate waits for it
        (HOLD_WINDOW_BLOCKS blocks).
    """

    def __init__(self, window_ns: int):
        self.window_ns = int(window_ns)
        self.written: dict[str, int] = {}  #: recorder -> newest stamp up to which it has written everything, ns
        self.held = 0  #: times the plate waited
        self.held_s = 0.0  #: wall s it waited in all
        self.released: list[str] = []  #: recorders let go after HOLD_MAX_S

    def acknowledge(self, recorder: str, stamp: int) -> None:
        """`recorder` has written every block up to `stamp` (ns)."""
        if recorder not in self.released:
            self.written[recorder] = max(int(stamp), self.written.get(recorder, -1))

    def behind(self, next_stamp: int) -> str | None:
        """The recorder the block stamped `next_stamp` (ns) must wait for, or None."""
        for recorder, stamp in self.written.items():
            if next_stamp - stamp > self.window_ns:
                return recorder
        return None

    def keep(self, present: set[str]) -> list[str]:
        """Forget the recorders not in `present` (gone); returns those forgotten."""
        gone = [r for r in self.written if r not in present]
        for r in gone:
            del self.written[r]
        return gone

    def release(self, recorder: str) -> None:
        """Stop waiting for `recorder` (it did not acknowledge for HOLD_MAX_S)."""
        self.written.pop(recorder, None)
        self.released.append(recorder)


class Stepper:
    """What both stepping protocols share (see the module docstring); :func:`make_stepper` builds one.

    Parameters
    ----------
    plate : Plate
        The plate stage.
    driver : CurrentDriver
        The current driver between the commands and the coils.
    fs : float
        Sample rate f_s, Hz.
    M : int
        Samples per block.
    out : Output
        The node's side: publishing, reports, timers.
    monotonic, wall_ns : callable
        Clocks: wall seconds (timeouts, rates) and wall time in ns (real-time stamps).
    """

    lockstep: bool = False  #: which protocol (the subclass's)

    def __init__(self, plate: Plate, driver: CurrentDriver, fs: float, M: int, out: Output,
                 monotonic: Callable[[], float] = time.monotonic, wall_ns: Callable[[], int] = time.time_ns):
        self.plate, self.driver, self.fs, self.M, self.out = plate, driver, fs, M, out
        self.monotonic, self.wall_ns = monotonic, wall_ns
        self.state = State.IDLE
        self.stop_at = 0.0  #: stop once the newest sample reaches this sim time, s; 0: never
        self.cmd = np.zeros(4)  #: currents for the next step_block (ClosedLoop starts with zeros), A
        self.steps = 0  #: blocks stepped
        self.last_stamp: int | None = None  #: stamp of the newest published block, ns
        self.last_sim_ns: int | None = None  #: its sim time, ns (= last_stamp in lockstep)
        self.late = self.future = 0  #: commands ignored: repeated or late; from the future
        self.timeouts = 0  #: blocks whose answer did not come in time (lockstep's timeouts; 0 in real time)
        self.misses = 0  #: deadline misses (real time's; 0 in lockstep)
        self.t_run0: float | None = None  #: wall time of block 0
        self._settle_until = 0.0
        self.missing = ""  #: what the graph still lacks while connecting
        self.stop_line = ""  #: why the plate stopped (disarmed)

    # ------------------------------------------------------------------ start
    def start(self, missing: list[str]) -> tuple[bool, str]:
        """The start request (service or autostart): (accepted, message). `missing`: what the graph lacks."""
        if self.state == State.IDLE:
            self.state = State.CONNECTING
            return True, ("starting: waiting for the graph (" + "; ".join(missing) + ")" if missing
                          else f"starting: graph connected, first block in about {SETTLE_S} s")
        if self.state in (State.CONNECTING, State.SETTLING):
            return True, "already starting (waiting for the graph)"
        if self.state == State.RUNNING:
            return False, f"already running (t={format_stamp(self.last_sim_ns or 0)} s)"
        return False, f"not restartable: {self.state} ({self.stop_line or 'stop_at reached'})"

    def poll_start(self, missing: list[str]) -> bool:
        """While starting: the graph lacks `missing`; True once stepping has begun."""
        if self.state == State.CONNECTING:
            self.missing = "; ".join(missing)
            if not missing:
                self.state = State.SETTLING
                self._settle_until = self.monotonic() + SETTLE_S
                self.out.info(f"graph connected; first block in {SETTLE_S} s")
        elif self.state == State.SETTLING and self.monotonic() >= self._settle_until:
            if missing:  # lost an endpoint while settling: wait again
                self.state = State.CONNECTING
                self.missing = "; ".join(missing)
                return False
            self.begin()
            return True
        return False

    def begin(self, resume: bool = False) -> None:
        """Step from now on (`resume`: after stop_at moved on)."""
        self.state = State.RUNNING
        if not resume:
            self.t_run0 = self.monotonic()
            self.out.info(f"stepping ({'lockstep' if self.lockstep else 'realtime'}) from t=0, M={self.M}, "
                          f"fs={self.fs:g} Hz")
        self._run()

    def _run(self) -> None:
        """The protocol's first step after :meth:`begin`."""
        raise NotImplementedError

    def set_stop_at(self, stop_at: float) -> None:
        """A new stop_at (s): stepping resumes if it had finished before it."""
        self.stop_at = float(stop_at)
        if self.state == State.FINISHED and not self.stop_reached():
            self.out.info(f"stop_at = {self.stop_at} s: resuming")
            self.begin(resume=True)

    # --------------------------------------------------------------- stepping
    def stop_reached(self) -> bool:
        """True once the newest sample is at stop_at or later."""
        return (self.stop_at > 0.0 and self.last_sim_ns is not None
                and self.last_sim_ns >= int(round(self.stop_at * NS_PER_S)) - 1)

    def _stamp(self, sim_ns: int) -> int:
        """The stamp of a block whose newest sample is at sim time `sim_ns`, ns."""
        return sim_ns

    def step(self) -> None:
        """Step one block with the driver's output and publish it."""
        plate = self.plate
        sim_ns = sample_ns(plate.n + self.M - 1, self.fs)  # the newest sample of the block to compute
        stamp = self._stamp(sim_ns)
        raw = plate.step_block(self.driver.output(plate.t), self.M)
        self.steps += 1
        self.last_stamp, self.last_sim_ns = stamp, sim_ns
        self.out.publish(stamp, raw)

    def _finish(self) -> None:
        self.state = State.FINISHED
        self.out.ticks(False)
        self.out.info(f"stop_at = {self.stop_at} s reached at t={format_stamp(self.last_sim_ns)} s "
                      f"after {self.steps} steps; stepping stopped")
        self.out.status_changed()

    def command(self, stamp: int, currents: np.ndarray) -> None:
        """The currents (4,) in A of the command stamped `stamp` (ns)."""
        raise NotImplementedError

    def watchdog(self) -> None:
        """Called often by the node (a wall timer): what the protocol watches between messages."""

    def tick(self) -> None:
        """One tick of the node's M/f_s wall timer (:meth:`Output.ticks`)."""

    # ---------------------------------------------------------------- re-arm
    def _gaps_mm(self) -> str:
        """The plate's four gaps for a message, mm."""
        return ", ".join(f"{g * 1e3:.2f}" for g in self.plate.gaps)

    def resting(self) -> bool:
        """The plate rests on its screws: every gap within REST_TOLERANCE of the static equilibrium."""
        return bool(np.all(np.abs(self.plate.gaps - self.plate.rest_gaps()) <= REST_TOLERANCE))

    def _flying(self) -> bool:
        """The driver is armed and commands some current."""
        return bool(self.driver.state == ARMED and np.any(np.abs(self.driver.last) > 0.0))

    def rearm(self) -> tuple[bool, str]:
        """Re-arm the driver: (success, message). The protocols add their own conditions and what follows."""
        if self.driver.state == ARMED and self.state != State.DISARMED:
            if self._flying() or self.last_stamp is None:
                return True, "driver already armed"
            # armed but commanding no current: the controller landed the plate by itself (liftoff.KeepUp).
            # A new status naming the last block tells the control side to lift off again from there.
            self.driver.note = driver_rearmed_note(self.last_stamp)
            self.out.driver_changed()
            return True, (f"driver already armed, no current commanded: the control side lifts off again after "
                          f"t={format_stamp(self.last_stamp)} s")
        # the status names the last block before the re-arm: the control side restarts after it (liftoff)
        message = self.driver.rearm(driver_rearmed_note(self.last_stamp or 0))
        self.stop_line = ""
        self.out.driver_changed()
        return True, message

    def message(self) -> str:
        """What the stepping is doing, in one line (the diagnostics' message when all is well)."""
        t = format_stamp(self.last_sim_ns or 0)
        if self.state == State.IDLE:
            return "waiting for the start service (autostart is false)"
        if self.state == State.CONNECTING:
            return f"waiting for the graph: {self.missing or 'checking'}"
        if self.state == State.SETTLING:
            return "graph connected; starting"
        if self.state == State.FINISHED:
            return f"finished: stop_at reached at t={t} s"
        if self.state == State.REARMING:
            return "re-armed: waiting until every node has the driver's status"
        return self._running_message(t)

    def _running_message(self, t: str) -> str:
        raise NotImplementedError


class LockstepStepper(Stepper):
    """The lockstep protocol: the plate is the only clock and waits for every block's answer (module docstring).

    Parameters
    ----------
    plate, driver, fs, M, out, monotonic, wall_ns
        As :class:`Stepper`.
    """

    lockstep = True

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.lockstep_timeout = 2.0  #: wall s to wait for the answer to a block
        self.pending: int | None = None  #: the stamp awaiting its answer
        self.sent_at = 0.0  #: wall time block `pending` was (re)published
        self.timeouts_in_row = 0
        self._rearm_until = 0.0
        self._grace_until = 0.0  #: the first block after a re-arm does not trip the driver before this
        self.holds = RecorderHolds(HOLD_WINDOW_BLOCKS * sample_ns(self.M, self.fs))  #: back-pressure
        self.held_since: float | None = None  #: wall s since the next block waits for a recorder

    def _run(self) -> None:
        if self.pending is None:
            self.step()

    def step(self) -> None:
        """Step one block with the driver's output, publish it and wait for its answer."""
        super().step()
        self.pending = self.last_stamp
        self.sent_at = self.monotonic()

    def command(self, stamp: int, cur: np.ndarray) -> None:
        """The currents (4,) in A answering block `stamp` (ns): the next block is stepped with them."""
        if self.state == State.DISARMED:  # answers to the landing blocks, or a peer that came back: not applied
            self.driver.ignored += 1
            return
        pending, last = self.pending, self.last_stamp
        if pending is not None and stamp == pending:
            pass  # the answer to the pending block
        elif (pending is not None and stamp > pending) or (pending is None and (last is None or stamp > last)):
            self.future += 1
            wait = f"waiting for t={format_stamp(pending)} s" if pending is not None else (
                "no block published yet" if last is None else f"newest block t={format_stamp(last)} s")
            self.out.report("warn", f"command from the future: t={format_stamp(stamp)} s ({wait}); ignored")
            return
        else:
            self.late += 1
            wait = f"waiting for t={format_stamp(pending)} s" if pending is not None else \
                f"{self.state}; newest block t={format_stamp(last)} s already answered"
            self.out.report("warn", f"repeated or late command for t={format_stamp(stamp)} s ({wait}); ignored")
            return
        self.pending = None
        self.timeouts_in_row = 0
        self._grace_until = 0.0
        self.cmd = cur
        self.driver.command(cur, self.plate.t)
        if self.state != State.RUNNING:
            return
        if self.stop_reached():
            self._finish()
            return
        self._step_unless_held()

    # ---------------------------------------------------------- back-pressure
    def _next_stamp(self) -> int:
        return sample_ns(self.plate.n + self.M - 1, self.fs)

    def _step_unless_held(self) -> None:
        """Step the next block, unless a recorder of the run is too far behind (then wait for it)."""
        if self.holds.written and self.holds.behind(self._next_stamp()) is not None:
            if self.held_since is None:
                self.held_since = self.monotonic()
                self.holds.held += 1
            return
        self.step()

    def acknowledged(self, recorder: str, stamp: int) -> None:
        """`recorder` has written every block up to `stamp` (ns); step on if it held the plate."""
        self.holds.acknowledge(recorder, stamp)
        if self.held_since is not None and self.holds.behind(self._next_stamp()) is None:
            self._unhold()

    def _unhold(self) -> None:
        self.holds.held_s += self.monotonic() - self.held_since
        self.held_since = None
        if self.state == State.RUNNING and self.pending is None:
            self.step()

    def _watch_holds(self) -> None:
        """While held: let go of recorders that are gone, or silent for HOLD_MAX_S."""
        gone = self.holds.keep(self.out.recorders())
        if gone:
            self.out.report("warn", f"recorder {', '.join(gone)} went away: no longer waiting for it", log=True)
        waiting = self.holds.behind(self._next_stamp())
        if waiting is not None and self.monotonic() - self.held_since > HOLD_MAX_S:
            self.holds.release(waiting)
            self.out.report("error", f"recorder {waiting} has not written block t="
                            f"{format_stamp(self._next_stamp() - self.holds.window_ns)} s for {HOLD_MAX_S:g} s: "
                            "stepping on without waiting for it (its bag misses blocks)", publish=True, log=True)
            waiting = self.holds.behind(self._next_stamp())
        if waiting is None:
            self._unhold()

    def watchdog(self) -> None:
        """Republish a block whose answer is late; land after MAX_TIMEOUTS; step on after a re-arm once
        every node has heard of it; while a recorder holds the plate, watch it instead."""
        if self.state == State.REARMING:
            self._resume()
            return
        if self.held_since is not None:
            self._watch_holds()
            return
        if self.state != State.RUNNING or self.pending is None:
            return
        timeout = self.lockstep_timeout
        if self.monotonic() - self.sent_at < timeout:
            return
        self.timeouts += 1
        self.timeouts_in_row += 1
        t = format_stamp(self.pending)
        if self.timeouts_in_row >= MAX_TIMEOUTS and self.monotonic() >= self._grace_until:
            self.land(f"no current command for block t={t} s after {MAX_TIMEOUTS} timeouts of {timeout} s "
                      "in a row")
            return
        of = f"of {MAX_TIMEOUTS} in a row" if self.monotonic() >= self._grace_until else \
            f"in a row; the first block after the re-arm waits up to {REARM_GRACE_S:g} s"
        self.out.report("error", f"no current command for block t={t} s after {timeout} s; republishing "
                        f"(timeout {self.timeouts_in_row} {of})", publish=True, log=True)
        self.out.republish()
        self.sent_at = self.monotonic()

    def land(self, why: str) -> None:
        """Dead peer: trip the driver and step on without waiting (sim time) while the currents ramp to
        zero and the plate falls onto its screws; then wait for :meth:`rearm`."""
        self.driver.trip(self.plate.t, why)
        self.pending = None
        t_end = self.plate.t + self.driver.config.ramp_time + LAND_S
        while self.plate.t < t_end:
            self.step()
        self.pending = None
        self.state = State.DISARMED
        self.stop_line = (f"{why}: current driver tripped, plate landed at t={format_stamp(self.last_sim_ns)} s "
                          f"(gaps {self._gaps_mm()} mm); call {REARM} to step on")
        self.out.error(self.stop_line)
        self.out.report("error", self.stop_line, publish=True)
        self.out.driver_changed()

    def rearm(self) -> tuple[bool, str]:
        """Re-arm the driver and, after a landing, step on: (success, message).

        The plate has landed in sim time before a re-arm can step on, and every block waits for its answer,
        so a re-arm is always taken; the next block follows once every node has heard of it.
        """
        disarmed = self.state == State.DISARMED
        ok, message = super().rearm()
        if disarmed:  # step on, waiting for each command again
            self.timeouts_in_row = 0
            self.state = State.REARMING
            self._rearm_until = self.monotonic() + REARM_WAIT_S
            message += (f"; stepping in lockstep from t={format_stamp(self.last_sim_ns + sample_ns(self.M, self.fs))}"
                        " s once every node has heard of it")
            self._resume()
        return ok, message

    def _resume(self) -> None:
        """Re-armed: step the next block once every node has the driver's status (or after REARM_WAIT_S,
        saying which did not answer in time)."""
        heard = self.out.driver_heard()
        if not heard and self.monotonic() < self._rearm_until:
            return
        if not heard:
            self.out.report("warn", f"re-armed: not every node had the driver's status after {REARM_WAIT_S} s; "
                            "stepping on", log=True)
        self.state = State.RUNNING
        self._grace_until = self.monotonic() + REARM_GRACE_S
        self.step()

    def _running_message(self, t: str) -> str:
        if self.held_since is not None:
            return (f"held at t={t} s: waiting for recorder {self.holds.behind(self._next_stamp())} to write "
                    f"its backlog ({self.monotonic() - self.held_since:.1f} s)")
        return f"stepping in lockstep, t={t} s"


class RealtimeStepper(Stepper):
    """The real-time protocol: a wall timer steps the blocks, the plant never waits (module docstring).

    Parameters
    ----------
    plate, driver, fs, M, out, monotonic, wall_ns
        As :class:`Stepper`.
    """

    lockstep = False

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.caught_up = 0  #: blocks stepped on top of a tick's own (its timer fired late)
        self.skipped = 0  #: blocks the time line moved on by (more than MAX_CATCH_UP were due)
        self.answered = True  #: the last block was answered before this tick
        self.last_applied: int | None = None  #: stamp of the last applied command
        self._answered_at: float | None = None  #: wall s of the last answer (applied or, disarmed, not)
        self._steady_since = 0.0  #: wall s since which the answers came without a long gap
        self.start_wall_ns = 0
        self.tick_late_max = self.lag = self.lag_max = 0.0  #: timer lateness, stamp lag, s
        self._tick_prev: float | None = None

    def _run(self) -> None:
        # stamps are wall time of the newest sample; the block published now ends now
        n_next = self.plate.n + self.M - 1
        self.start_wall_ns = self.wall_ns() - sample_ns(n_next, self.fs)
        self._tick_prev = None
        self.answered = True
        self.out.ticks(True)
        self.tick()

    def _stamp(self, sim_ns: int) -> int:
        return self.start_wall_ns + sim_ns

    def command(self, stamp: int, cur: np.ndarray) -> None:
        """The currents (4,) in A of the command stamped `stamp` (ns): held from the next block on."""
        if self.last_stamp is None or stamp > self.last_stamp:
            self.future += 1
            self.out.report("warn", f"command from the future: t={format_stamp(stamp)} s (newest block "
                            f"t={format_stamp(self.last_stamp or 0)} s); ignored")
            return
        if self.last_applied is not None and stamp <= self.last_applied:
            self.late += 1
            self.out.report("warn", f"repeated or late command for t={format_stamp(stamp)} s (already applied "
                            f"t={format_stamp(self.last_applied)} s); ignored")
            return
        now = self.monotonic()
        if self._answered_at is None or now - self._answered_at > self._steady_gap():
            self._steady_since = now
        self._answered_at = now
        self.cmd = cur
        self.driver.command(cur, self.plate.t)
        self.last_applied = stamp
        if stamp == self.last_stamp:
            self.answered = True

    def _steady_gap(self) -> float:
        """The longest gap between answers that still counts as steady, wall s (half the timeout)."""
        return 0.5 * self.driver.config.timeout

    def _unsteady(self) -> str:
        """Why the control side's answers are not yet steady enough to re-arm ("" when they are)."""
        now, need = self.monotonic(), f"re-arm once it answers steadily for {REARM_STEADY_S:g} s"
        if self._answered_at is None or now - self._answered_at > self._steady_gap():
            last = "none yet" if self._answered_at is None else f"the last {now - self._answered_at:.2f} s ago"
            return f"the control side does not answer the plate's blocks (answers: {last}): {need}"
        if now - self._steady_since < REARM_STEADY_S:
            return (f"the control side has answered steadily for {now - self._steady_since:.2f} s only (a node "
                    f"that just started or resumed): {need}")
        return ""

    def rearm(self) -> tuple[bool, str]:
        """Re-arm the driver: (success, message).

        A re-arm that lifts off is refused, with one line ending "re-arm once ...", while
        - the plate is still landing (not :meth:`resting`): the lift-off starts from the gaps of the first block
          after it, at rest (a plate re-armed on its way down lifts off tilted, from uneven gaps, into
          saturation);
        - the control side has not answered the plate's blocks steadily for REARM_STEADY_S (a node that was
          just respawned or resumed): its first pause would trip the re-armed driver again.
        """
        if not self._flying():
            if not self.resting():
                return False, (f"the plate is still landing (gaps {self._gaps_mm()} mm; at rest on its screws at "
                               f"{self.plate.rest_gaps().mean() * 1e3:.2f} mm): re-arm once it rests")
            unsteady = self._unsteady()
            if unsteady:
                return False, unsteady
        return super().rearm()

    def tick(self) -> None:
        """One tick of the M/f_s timer: step every block due by now (at most MAX_CATCH_UP)."""
        if self.state != State.RUNNING:
            return
        now = self.monotonic()
        period = self.M / self.fs
        if self._tick_prev is not None:
            self.tick_late_max = max(self.tick_late_max, now - self._tick_prev - period)
            if not self.answered and self.driver.state == ARMED:
                self.misses += 1
        self._tick_prev = now
        if self.stop_reached():
            self._finish()
            return
        # the blocks due by now: more than one when the timer fired late. The plant does not wait for the
        # computer; stepping them keeps the stamps wall time (at most MAX_CATCH_UP per tick).
        wall = self.wall_ns()
        due = (wall - self.start_wall_ns - sample_ns(self.plate.n + self.M - 1, self.fs)) // sample_ns(self.M, self.fs)
        if due + 1 > MAX_CATCH_UP:  # the plate itself was stopped: step MAX_CATCH_UP, skip the rest of the time
            skip = int(due + 1 - MAX_CATCH_UP)
            self.start_wall_ns += sample_ns(skip * self.M, self.fs)
            self.skipped += skip
        n = int(min(max(1, due + 1), MAX_CATCH_UP))
        if n > 1 and self.driver.state == ARMED:
            self.misses += n - 1  # stepped without their answers
        self.caught_up += n - 1
        for _ in range(n):
            self.answered = False
            self.step()
            if self.stop_reached():
                break
        self.lag = (self.wall_ns() - self.last_stamp) * 1e-9
        self.lag_max = max(self.lag_max, self.lag)

    def _running_message(self, t: str) -> str:
        return f"stepping in real time, t={t} s, {self.misses} deadline misses"


def make_stepper(plate: Plate, driver: CurrentDriver, fs: float, M: int, lockstep: bool, out: Output,
                 monotonic: Callable[[], float] = time.monotonic,
                 wall_ns: Callable[[], int] = time.time_ns) -> Stepper:
    """The stepper of a protocol: :class:`LockstepStepper` or :class:`RealtimeStepper`.

    Parameters
    ----------
    plate, driver, fs, M, out, monotonic, wall_ns
        As :class:`Stepper`.
    lockstep : bool
        The lockstep protocol (else real time).

    Returns
    -------
    Stepper
    """
    cls = LockstepStepper if lockstep else RealtimeStepper
    return cls(plate, driver, fs, M, out, monotonic=monotonic, wall_ns=wall_ns)

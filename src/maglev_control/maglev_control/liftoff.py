"""The lift-off: the controller's default reference, and what the control side does when the current driver re-arms.

The plate rests on its screws at :data:`~maglev_common.model.REST_GAP` with no current. Until a
reference arrives, the controller lifts it to ``hover_gap`` in ``liftoff_time``: a rest-to-rest
quintic per channel from t = 0 (:class:`LiftOff`, built by ``stages.make_controller`` for the
graph and for the in-process simulator alike).

When the current driver trips (a lockstep peer died, or commands stopped in real time), the
currents ramp to zero and the plate falls onto its screws. After ``~/rearm`` the driver
(:data:`maglev_msgs_py.contract.DRIVER`) says ``armed`` again (:class:`DriverWatch` tells), and

- the blocks from before the re-arm still queued anywhere are dropped (``DriverWatch.gate``;
  they are obsolete, see :mod:`maglev_control.stream`);
- at the first block after it, the controller lifts off again with the same LiftOff, from the
  gaps measured in that block at its time;
- at the same block the estimators restart as at their first block (``EstimatorStage.restart``,
  ``InputPairing.restart``): the inputs applied while disarmed were not the commanded ones.

Two watches of the controller act without a re-arm: :class:`KeepUp` lands the plate gently when the graph
cannot keep up (real time), and :class:`Regain` takes the plate back after a stretch without control
(invalid or stale estimates) that left it far from its reference: no current until it rests on its
screws, then the same LiftOff from there.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from maglev_msgs_py.contract import DRIVER_ARMED, driver_rearmed_after, driver_state

from maglev_common.model import REST_GAP
from .trajectory import Trajectory

__all__ = ["LiftOff", "KeepUp", "Regain", "DriverWatch", "REST_GAP", "BEFORE_REARM", "RESTART", "REARM_GRACE_WINDOWS",
           "REGAIN_WINDOW_S", "LATE_PERIODS", "KEEP_UP_WINDOW_S", "KEEP_UP_GRACE_S"]


@dataclass(frozen=True)
class LiftOff:
    """A lift-off reference: rest-to-rest quintics of every channel to one gap.

    Parameters
    ----------
    hover_gap : float
        Gap y_r at the end of the lift-off, m.
    duration : float
        Duration of the transition, s.
    """

    hover_gap: float = 2.0e-3
    duration: float = 2.0

    @classmethod
    def from_params(cls, params: dict) -> "LiftOff":
        """The lift-off of the controller's parameters ``hover_gap`` (m) and ``liftoff_time`` (s)."""
        return cls(float(params.get("hover_gap", cls.hover_gap)), float(params.get("liftoff_time", cls.duration)))

    def reference(self, y0=None, t0: float = 0.0) -> Trajectory:
        """The reference of the lift-off.

        Parameters
        ----------
        y0 : array_like of shape (3,), optional
            Gaps y_1..y_3 where it starts, m (default: the plate at rest, REST_GAP).
        t0 : float
            Time it starts, s.

        Returns
        -------
        Trajectory
            y_r from y0 at t0 to hover_gap at t0 + duration, held afterwards.
        """
        y0 = np.full(3, REST_GAP) if y0 is None else np.asarray(y0, dtype=float)
        return Trajectory.from_segments(list(y0), [[(t0, self.duration, self.hover_gap)]] * 3)  # (start, duration, gap)


#: At the start and after a re-arm, KeepUp leaves at most this many windows of late steps uncounted while the
#: backlog drains.
REARM_GRACE_WINDOWS = 5

#: Default of the controller's ``late_periods``: a step is late when its estimates are older than one control
#: period M/f_s (stages.keep_up). In real time its command then reaches the plate after the plate's next
#: block at the earliest, and the plate steps that block on the command before (a deadline miss). A graph
#: that falls behind its period by a block or two does so on most steps without ever being 10 ms late (a
#: process per node at M = 64 on a slow machine: median age 3-4 ms, most steps older than 2 ms, most of the
#: plate's deadlines missed, the plate in a tilt at the magnets).
LATE_PERIODS = 1.0

#: The graph's KeepUp window, s (stages.keep_up: this many seconds of control steps, at least 100). With one
#: period as the late age, a window of 100 steps (0.2 s at M = 64) is noisy: a burst of late blocks (the
#: real-time soak has them after a resumed or respawned node) would land a plate that survives it (20 % of
#: one-block-late steps at M = 64, bench/bench_late_blocks.py); a graph a block behind on most steps still
#: lands within about 0.6 s.
KEEP_UP_WINDOW_S = 1.0

#: The graph's KeepUp grace at the start and after a re-arm, s of steps (stages.keep_up; five windows of 100
#: steps at M = 64 before the window grew to KEEP_UP_WINDOW_S).
KEEP_UP_GRACE_S = 1.0

#: Regain gives up at its `give_up`-th drop within this many seconds (a drop and its lift-off take about
#: drop_time + liftoff_time = 2.5 s, so three within 20 s never held the plate for long).
REGAIN_WINDOW_S = 20.0


class KeepUp:
    """Whether the graph keeps up with the control period, and the gentle landing when it does not.

    A control step is *late* when its estimates are older than `late_age` when it is taken (the
    controller's clock: wall time in real time; in lockstep the plate waits, and the age is 0); the
    graph's is one control period (:data:`LATE_PERIODS`, stages.keep_up). A loop
    whose steps act on late data has lost its timing: its laws were designed for M / f_s, and acting on
    older data tilts the plate into saturation. When more than `late_fraction` of the last `window`
    steps were late, the controller lands the plate gently instead of cutting the currents:

    1. descending: the reference becomes a rest-to-rest quintic from the gaps measured at that step to
       :data:`REST_GAP` in `landing_time` (:class:`LiftOff`), tracked by the active law, so the plate
       comes down level and arrives at the screws at rest;
    2. landed: after `landing_time` the plate rests on its screws and the command is the landing (no
       current), held until :meth:`clear` (a re-arm: ``~/rearm`` lifts off again).

    At the start and after a re-arm (:meth:`clear`) blocks that queued while the graph was starting, or
    while a node or the machine stalled, still drain through the graph on late estimates. They are not
    counted: the window starts at the first step on estimates no older than `late_age`, or after
    :attr:`grace` steps, whichever comes first (a graph that cannot keep up at all
    still lands). Without this, a graph stalled for seconds and re-armed lands again on its backlog, and a
    process-per-node graph lands on its start-up backlog (every step late, by up to 0.4 s) before its
    first lift-off.

    Estimates older than the controller's ``max_age`` still give the landing command in the step itself
    (laws.ControllerStage): data that old cannot be acted on at all, not even for a descent.

    Parameters
    ----------
    late_age : float
        Age beyond which a step is late, s; 0: no watch.
    landing_time : float
        Duration of the descent, s.
    window : int
        Steps the late fraction is taken over.
    late_fraction : float
        Fraction of late steps in the window that starts the landing.
    grace : int, optional
        Late steps at most left uncounted at the start and after a re-arm; default
        :data:`REARM_GRACE_WINDOWS` windows (the graph's: :data:`KEEP_UP_GRACE_S` of steps).

    Attributes
    ----------
    state : str
        "flying", "descending" or "landed".
    reason : str
        Why it lands ("" while flying).
    """

    FLYING, DESCENDING, LANDED = "flying", "descending", "landed"

    def __init__(self, late_age: float = 0.01, landing_time: float = 1.0, window: int = 100,
                 late_fraction: float = 0.5, grace: int | None = None):
        self.late_age, self.landing_time = float(late_age), float(landing_time)
        self.window, self.late_fraction = int(window), float(late_fraction)
        self.grace = REARM_GRACE_WINDOWS * self.window if grace is None else int(grace)
        self._late: deque = deque(maxlen=self.window)
        self._n_late = 0  #: late steps in the window
        self._oldest = 0.0
        self.state, self.reason = self.FLYING, ""
        self.t_end = 0.0
        #: steps still to pass uncounted unless a fresh one comes first (at the start and after a re-arm)
        self._grace = self.grace

    def observe(self, t: float, age: float, y) -> Trajectory | None:
        """One control step at `t` (s) on estimates `age` s old with the measured gaps `y` (3,), m.

        Returns
        -------
        Trajectory or None
            The descent when the landing starts at this step (the controller's reference from now on).
        """
        if self.late_age <= 0 or self.state != self.FLYING:
            return None
        late = age > self.late_age
        if self._grace > 0:  # after a re-arm: the stall's backlog drains first
            self._grace = 0 if not late else self._grace - 1
            if late:
                return None
        if len(self._late) == self.window:  # the oldest step leaves the window
            self._n_late -= self._late[0]
        self._late.append(late)
        self._n_late += late
        self._oldest = max(self._oldest, age) if late else self._oldest
        n_late = self._n_late
        if n_late <= self.late_fraction * self.window:  # (a window not yet full can already hold enough)
            return None
        self.state, self.t_end = self.DESCENDING, t + self.landing_time
        self.reason = (f"the graph cannot keep up: {n_late} of the last {self.window} steps acted on estimates older "
                       f"than {self.late_age * 1e3:g} ms (up to {self._oldest * 1e3:.0f} ms); landing in "
                       f"{self.landing_time:g} s")
        return LiftOff(REST_GAP, self.landing_time).reference(np.asarray(y, dtype=float), t)

    def landed(self, t: float) -> bool:
        """True once the descent is over at `t` (s): the command is then the landing (no current)."""
        if self.state == self.DESCENDING and t >= self.t_end:
            self.state = self.LANDED
            self.reason = "landed: " + self.reason.split(": ", 1)[1].rsplit("; landing in", 1)[0] + \
                "; call ~/rearm of plate_sim to lift off again"
        return self.state == self.LANDED

    def clear(self) -> None:
        """Fly again (a re-arm): forget the late steps and the landing; count again from the first step on
        fresh estimates (at most :attr:`grace` steps later)."""
        self._late.clear()
        self._n_late = 0
        self._oldest = 0.0
        self.state, self.reason = self.FLYING, ""
        self._grace = self.grace


class Regain:
    """Taking the plate back after a stretch without control: drop it onto its screws, then lift off again.

    While the estimates are invalid or stale the controller commands the landing (no current,
    laws.ControllerStage), and the plate falls, or stays at a magnet that a tilt brought it to (a sensor
    outboard of the magnets then reads out of range, and the sensor node switches or invalidates). When
    the estimates come back with the plate more than `error` from its reference, the active law would
    take it from wherever it is. Near the magnets, where the force law is steepest, and with a late
    block now and then (real time), that bounced between the stops for seconds: in-process at M = 64,
    from a plate at the magnets with 2 % of the steps on the command before, 10-17 s to hover again or
    not within 20 s in 4 of 6 seeds, while from the screws the lift-off takes 2 s (the real-time
    recovery soak's cycles that did not recover, docs/reliability.md). Instead:

    1. dropping: the landing command (no current) for `drop_time`, so the plate falls onto its screws
       and comes to rest there;
    2. then a lift-off (:class:`LiftOff`) from the gaps measured at that step, as after a re-arm.

    A stretch without control counts only after the law has acted once: the first estimates of a run
    (or after a re-arm, :meth:`clear`) start from the reference the run or the re-arm gave.

    A loop that cannot hold the plate at all (a real-time graph far behind its period: its lift-offs end
    at the magnets again) would drop and lift off for ever, saturating in a tilt between the drops (a
    process per node at M = 64 on a slow machine: a drop every few seconds). So the `give_up`-th drop
    within :data:`REGAIN_WINDOW_S` is the last: it holds the landing command (no current) until a re-arm
    (:meth:`clear`), and says why.

    Parameters
    ----------
    error : float
        Distance of a gap from its reference beyond which the plate is taken back, m; 0: off.
    drop_time : float
        Duration of the drop, s.
    liftoff : LiftOff, optional
        The lift-off after it; default ``LiftOff()``.
    give_up : int
        Drops within REGAIN_WINDOW_S at which the plate stays on its screws; 0: never.

    Attributes
    ----------
    state : str
        "watching", "lost" (a stretch without control), "dropping" or "given up".
    reason : str
        Why the last drop began ("" before the first).
    count : int
        Drops begun (the one that gave up included).
    """

    WATCHING, LOST, DROPPING, GIVEN_UP = "watching", "lost", "dropping", "given up"

    def __init__(self, error: float = 1.0e-3, drop_time: float = 0.5, liftoff: LiftOff | None = None,
                 give_up: int = 3):
        self.error, self.drop_time, self.give_up = float(error), float(drop_time), int(give_up)
        self.liftoff = liftoff or LiftOff()
        self.state, self.reason, self.count = self.WATCHING, "", 0
        self.t_end = 0.0
        self.acted = False  #: the law has acted since the start or the last clear()
        self._drops: deque = deque()  #: start times of the drops within REGAIN_WINDOW_S, s

    def step(self, t: float, y, ref, acting: bool) -> tuple[bool, Trajectory | None]:
        """One control step at `t` (s) with the measured gaps `y` and the reference `ref` (3,), m.

        Parameters
        ----------
        acting : bool
            Whether the law would act at this step (valid, fresh estimates; not landed by KeepUp).

        Returns
        -------
        hold : bool
            Give the landing command at this step (the drop).
        reference : Trajectory or None
            The lift-off when it starts at this step (the controller's reference from now on).
        """
        if self.error <= 0:
            return False, None
        if self.state == self.GIVEN_UP:
            return True, None
        if self.state == self.DROPPING:
            if t < self.t_end:
                return True, None
            self.state = self.WATCHING
            return False, self.liftoff.reference(np.asarray(y, dtype=float), t)
        if not acting:
            self.lose()
            return False, None
        self.acted = True
        if self.state != self.LOST:
            return False, None
        self.state = self.WATCHING
        err = float(np.max(np.abs(np.asarray(y, dtype=float) - np.asarray(ref, dtype=float))))
        if err <= self.error:
            return False, None
        self.state, self.t_end, self.count = self.DROPPING, t + self.drop_time, self.count + 1
        self._drops.append(t)
        while self._drops and self._drops[0] <= t - REGAIN_WINDOW_S:
            self._drops.popleft()
        if 0 < self.give_up <= len(self._drops):
            self.state = self.GIVEN_UP
            self.reason = (f"gave up taking the plate back: {len(self._drops)} drops within {REGAIN_WINDOW_S:g} s "
                           f"(a gap {err * 1e3:.2f} mm from its reference now), the loop cannot hold it; no current "
                           "until a re-arm (~/rearm of plate_sim)")
            return True, None
        self.reason = (f"taking the plate back: a gap was {err * 1e3:.2f} mm from its reference when the estimates "
                       f"came back; no current for {self.drop_time:g} s, then a lift-off from the screws")
        return True, None

    def lose(self) -> None:
        """A step without control: what :meth:`step` does when the law does not act (the compiled closed loop
        hands over to the stages here, maglev_bringup.offline.simulation)."""
        if self.acted and self.state == self.WATCHING:
            self.state = self.LOST

    def clear(self) -> None:
        """Start over (a re-arm: the control side lifts off from the measured gaps by itself)."""
        self.state, self.acted = self.WATCHING, False
        self._drops.clear()


#: What :meth:`DriverWatch.gate` says of a block.
BEFORE_REARM, RESTART = "before re-arm", "restart"


class DriverWatch:
    """Tells, from the current driver's status messages, when it re-arms after a trip, and which block
    the control side restarts from.

    The driver's message after a re-arm names the newest block published before it
    (:func:`maglev_msgs_py.contract.driver_rearmed_status`); the blocks stamped up to it are from before
    the re-arm (obsolete: the plate landed on them), and the first block stamped after it is where the
    stages restart from the measured state (:meth:`gate`). A re-arm is a message that says "armed" and
    differs from the one before: a node that was stalled while the driver tripped sees only the last
    message of the latched topic, and still tells. The first message a node gets is its baseline (a
    node started or respawned after a re-arm does not restart again).

    Attributes
    ----------
    state : str
        The driver's state in the last message (contract.DRIVER_ARMED before the first).
    restart_after : int or None
        While a restart is pending: blocks stamped up to this (ns) are from before the re-arm.
    """

    def __init__(self):
        self.state = DRIVER_ARMED
        self.restart_after: int | None = None
        self._text: str | None = None
        self._restarted = -1  # the last block a restart happened at, ns

    def rearmed(self, status: str, newest: int = -1) -> bool:
        """Take one status message (contract.DRIVER); True if it tells of a re-arm.

        Parameters
        ----------
        status : str
            The message's text.
        newest : int
            The node's clock when the message arrives, ns: the blocks up to it are taken as from before
            the re-arm when the message does not name the block (-1: the next block restarts).

        Returns
        -------
        bool
            True on a re-arm: a restart is then pending (:meth:`gate`).
        """
        state = driver_state(status)
        again = state == DRIVER_ARMED and self._text is not None and status != self._text and (
            self.state != DRIVER_ARMED or driver_rearmed_after(status) is not None)
        self.state, self._text = state, status
        if again:
            after = driver_rearmed_after(status)
            self.restart_after = int(newest) if after is None else after
            if self._restarted > self.restart_after:  # heard late: the stage restarted after it already
                self.restart_after = None
        return again

    def restarted(self, stamp: int) -> None:
        """The stage restarted at block `stamp` (ns) for another reason (a gap in the stream, see
        maglev_control.stream): a re-arm named before it needs no restart of its own."""
        self._restarted = int(stamp)
        if self.restart_after is not None and self._restarted > self.restart_after:
            self.restart_after = None

    def gate(self, stamp: int) -> str:
        """What a block stamped `stamp` (ns) is to a pending restart.

        Returns
        -------
        str
            :data:`BEFORE_REARM` (from before the re-arm: drop it), :data:`RESTART` (the first block
            after it: restart the stage here; said once) or "" (no restart pending).
        """
        if self.restart_after is None:
            return ""
        if stamp <= self.restart_after:
            return BEFORE_REARM
        self.restart_after = None
        self._restarted = int(stamp)
        return RESTART

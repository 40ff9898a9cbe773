"""The current driver's watchdog: when commands stop, ramp the currents to zero and land the plate.

A real test bed's amplifiers do not hold the last current forever when the
controller dies: the plate would stay lifted without control and, with an
unstable plant, fly into a magnet. The driver here holds the last command
while commands are merely late (up to ``timeout``), then ramps the currents
linearly from their last value to zero over ``ramp_time``, so the plate lands
on its screws after at most ``timeout + ramp_time`` plus the fall. After a
ramp the driver stays disarmed (commands are ignored and counted) until
:meth:`CurrentDriver.rearm`: a controller that comes back must not snap the
plate up by surprise.

Times are in seconds of whatever clock the caller passes (wall time in
real-time mode, sim time in lockstep); currents in A.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ARMED, RAMPING, DISARMED = "armed", "ramping", "disarmed"


@dataclass(frozen=True)
class DriverConfig:
    """The watchdog's times.

    Parameters
    ----------
    timeout : float
        Time without a command before the ramp starts, s, > 0 (this machine stalls for tens of ms).
    ramp_time : float
        Time of the ramp from the last current to zero, s, > 0.

    Raises
    ------
    ValueError
        Unless both are positive.
    """

    timeout: float = 0.25  #: s without a command before the ramp starts (this machine stalls for tens of ms)
    ramp_time: float = 0.2  #: s from the last current to zero

    def __post_init__(self):
        if not (self.timeout > 0.0 and self.ramp_time > 0.0):
            raise ValueError(f"driver timeout and ramp_time must be > 0 s, got {self.timeout}, {self.ramp_time}")


class CurrentDriver:
    """Watchdog between the commands and the coils (see the module docstring).

    Before the first command the watchdog does not run: the output stays zero without a timeout.

    Parameters
    ----------
    config : DriverConfig, optional
        The times; default ``DriverConfig()``.

    Attributes
    ----------
    state : str
        ARMED, RAMPING or DISARMED.
    reason : str
        Why the ramp started ("" while armed).
    last : ndarray, shape (4,)
        Last commanded currents, A.
    t_command : float or None
        Time of the last accepted command (or of the re-arm), s.
    t_ramp : float or None
        Time the ramp started, s.
    ignored : int
        Commands refused while ramping or disarmed.
    trips : int
        Ramps started.
    """

    def __init__(self, config: DriverConfig | None = None):
        self.config = config or DriverConfig()
        self.state = ARMED
        self.reason = ""
        self.last = np.zeros(4)  #: last commanded currents, A
        self.t_command = None  #: time of the last accepted command
        self.t_ramp = None  #: time the ramp started
        self.ignored = 0  #: commands refused while disarmed
        self.trips = 0  #: ramps started
        self.note = ""  #: said after "armed" in the status (the stepper: after which block it re-armed)

    def command(self, currents, t: float) -> bool:
        """Accept a new command; refused (and counted) while ramping or disarmed.

        Parameters
        ----------
        currents : array_like, shape (4,) or (M, 4)
            Commanded currents, A: held, or one row per sample of the coming block (per-sample commands).
        t : float
            Time, s.

        Returns
        -------
        bool
            True if accepted.
        """
        if self.state != ARMED:
            self.ignored += 1
            return False
        self.last = np.asarray(currents, dtype=float).copy()
        self.t_command = t
        return True

    def trip(self, t: float, reason: str) -> None:
        """Start the ramp at time t (also what a timeout does, at the timeout's time); only while armed.

        Parameters
        ----------
        t : float
            Start of the ramp, s.
        reason : str
            Why (shown by :meth:`status`).
        """
        if self.state == ARMED:
            self.state, self.t_ramp, self.reason = RAMPING, t, reason
            self.trips += 1

    def output(self, t: float) -> np.ndarray:
        """The currents to apply at a time; advances the watchdog.

        A command older than the timeout starts the ramp (at the time the timeout expired); the
        end of the ramp disarms the driver.

        Parameters
        ----------
        t : float
            Time, s (not earlier than the last command).

        Returns
        -------
        ndarray, shape (4,) or (M, 4)
            Currents, A: the last command while armed, its ramp-down while ramping, zero when disarmed. A
            per-sample command (M, 4) comes out once, as it came; after it the driver holds its last sample.
        """
        cfg = self.config
        cur = self.last
        if cur.ndim == 2:  # a per-sample command (M, 4) is applied once; a block without a new one holds its last
            self.last = cur[-1].copy()
        if self.state == ARMED:
            if self.t_command is not None and t - self.t_command > cfg.timeout:
                self.trip(self.t_command + cfg.timeout,
                          f"no current command for {t - self.t_command:.3f} s (timeout {cfg.timeout} s)")
            else:
                return cur
        if self.state == RAMPING:
            k = 1.0 - (t - self.t_ramp) / cfg.ramp_time
            if k > 0.0:
                return self.last * k
            self.state = DISARMED
        return np.zeros_like(self.last)

    def rearm(self, note: str = "") -> str:
        """Accept commands again, from zero current; the timeout counts from the first command after it.

        As at the start, the watchdog waits for that first command: until it comes the output is zero
        current, and there is nothing to watch. (Counting from the re-arm, a respawned allocator that
        answers a second after it started trips the re-armed driver again before its first command.)

        Parameters
        ----------
        note : str, optional
            Said after "armed" in the status (the stepper: after which block it re-armed).

        Returns
        -------
        str
            What changed, e.g. "driver re-armed (was disarmed)".
        """
        before = self.state
        self.state, self.reason, self.note = ARMED, "", note
        self.last = np.zeros_like(self.last)
        self.t_command = None
        return f"driver re-armed (was {before})"

    def status(self) -> str:
        """The state as the plate's DRIVER message carries it.

        Returns
        -------
        str
            'armed' (or 'armed: <note>'), or 'ramping: <reason>', or 'disarmed: <reason>'.
        """
        if self.state == ARMED:
            return f"{ARMED}: {self.note}" if self.note else ARMED
        return f"{self.state}: {self.reason}"

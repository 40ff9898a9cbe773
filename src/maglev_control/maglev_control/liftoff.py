"""The lift-off: the controller's default reference, and what the control side does when the current driver re-arms.

The plate rests on its screws at :data:`~maglev_control.model.REST_GAP` with no current. Until a
reference arrives, the controller lifts it to ``hover_gap`` in ``liftoff_time``: a rest-to-rest
quintic per channel from t = 0 (:class:`LiftOff`, built by ``stages.make_controller`` for the
graph and for the in-process simulator alike).

When the current driver trips (a lockstep peer died, or commands stopped in real time), the
currents ramp to zero and the plate falls onto its screws. After ``~/rearm`` the driver
(:data:`maglev_msgs_py.contract.DRIVER`) says ``armed`` again (:class:`DriverWatch` tells), and

- the controller lifts off again with the same LiftOff, from the last measured gaps at the
  last control instant;
- the estimators restart as at their first block (``EstimatorStage.restart``): the inputs
  applied while disarmed were not the commanded ones.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maglev_msgs_py.contract import DRIVER_ARMED, driver_state

from .model import REST_GAP
from .trajectory import Trajectory

__all__ = ["LiftOff", "DriverWatch", "REST_GAP"]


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


class DriverWatch:
    """Tells, from the current driver's status messages, when it re-arms after a trip.

    Attributes
    ----------
    state : str
        The driver's state in the last message (contract.DRIVER_ARMED before the first).
    """

    def __init__(self):
        self.state = DRIVER_ARMED

    def rearmed(self, status: str) -> bool:
        """Take one status message (contract.DRIVER); True if the driver was not armed and now is."""
        state = driver_state(status)
        again = state == DRIVER_ARMED and self.state != DRIVER_ARMED
        self.state = state
        return again

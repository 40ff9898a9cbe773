"""Reference trajectories: degree-5 polynomials between waypoints (Sec. 4.1).

A waypoint carries position, velocity and acceleration of the three controlled
outputs y_1, y_2, y_3 (m, m/s, m/s^2), exactly like a
trajectory_msgs/JointTrajectoryPoint. Between two waypoints the reference is
the unique quintic that matches both ends (quintic Hermite interpolation); a
rest-to-rest transition (zero velocity and acceleration at both ends) is the
classic 10 s^3 - 15 s^4 + 6 s^5 polynomial. Before the first waypoint the
reference holds the first position, after the last it holds the last.

Per-channel transitions with different times (the tilt experiment, Fig. 12)
are turned into shared waypoints exactly: a quintic restricted to a
sub-interval is again the quintic of its end values, so sampling each
channel's polynomial (with its derivatives) at the union of all breakpoints
loses nothing.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maglev_common.jit import kernel


def _quintic_coefficients(dt, p0, v0, a0, p1, v1, a1):
    """Coefficients c0..c5 (arrays over channels) of p(s) = sum c_k s^k, s in [0, dt]."""
    c0, c1, c2 = p0, v0, a0 / 2.0
    # Solve the 3x3 system for c3, c4, c5 from the end conditions (closed form).
    d0 = p1 - (c0 + c1 * dt + c2 * dt**2)
    d1 = v1 - (c1 + 2 * c2 * dt)
    d2 = a1 - 2 * c2
    c3 = (10 * d0 - 4 * d1 * dt + 0.5 * d2 * dt**2) / dt**3
    c4 = (-15 * d0 + 7 * d1 * dt - d2 * dt**2) / dt**4
    c5 = (6 * d0 - 3 * d1 * dt + 0.5 * d2 * dt**2) / dt**5
    return np.stack([c0, c1, c2, c3, c4, c5])


@kernel
def reference_at(t_knots, coef, pos, vel, acc, t, out):
    """The reference and its first two derivatives at one time (the quintic of the segment holding t).

    The quintic is evaluated in Horner form; before the first waypoint the reference is that
    waypoint's values, after the last one the last one's.

    Parameters
    ----------
    t_knots : ndarray, shape (n,)
        Waypoint times, s, strictly increasing.
    coef : ndarray, shape (6, n - 1, channels)
        Coefficients c_0..c_5 of each segment's quintic in s = t - t_knots[k] (SI units).
    pos, vel, acc : ndarray, shape (n, channels)
        Waypoint positions (m), velocities (m/s) and accelerations (m/s^2).
    t : float
        Time, s.
    out : ndarray, shape (3, channels)
        Filled with (y_r, y_r', y_r''), m, m/s, m/s^2.
    """
    n = t_knots.shape[0]
    if t <= t_knots[0]:
        out[0], out[1], out[2] = pos[0], vel[0], acc[0]
        return
    if t >= t_knots[n - 1]:
        out[0], out[1], out[2] = pos[n - 1], vel[n - 1], acc[n - 1]
        return
    k = np.searchsorted(t_knots, t, side="right") - 1
    s = t - t_knots[k]
    for ch in range(out.shape[1]):
        c0, c1, c2, c3, c4, c5 = coef[0, k, ch], coef[1, k, ch], coef[2, k, ch], coef[3, k, ch], \
            coef[4, k, ch], coef[5, k, ch]
        out[0, ch] = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
        out[1, ch] = c1 + s * (2 * c2 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))
        out[2, ch] = 2 * c2 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))


@kernel
def reference_series(t_knots, coef, pos, vel, acc, times, out):
    """:func:`reference_at` at every time of a series.

    Parameters
    ----------
    t_knots, coef, pos, vel, acc : ndarray
        As :func:`reference_at`.
    times : ndarray, shape (n_t,)
        Times, s.
    out : ndarray, shape (n_t, 3, channels)
        Filled with (y_r, y_r', y_r'') at each time.
    """
    for i in range(times.shape[0]):
        reference_at(t_knots, coef, pos, vel, acc, times[i], out[i])


@dataclass(frozen=True)
class Waypoints:
    """The waypoints of a :class:`Trajectory`.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Times, s, strictly increasing.
    pos, vel, acc : ndarray, shape (n, channels)
        Positions (m), velocities (m/s) and accelerations (m/s^2) of the channels (3 for the plate).
    """

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray


class Trajectory:
    """Piecewise quintic reference y_r(t) with its first two derivatives.

    Parameters
    ----------
    t : array_like, shape (n,)
        Waypoint times, s, strictly increasing, n >= 1.
    pos : array_like, shape (n, channels)
        Waypoint positions, m.
    vel, acc : array_like, shape (n, channels), optional
        Waypoint velocities (m/s) and accelerations (m/s^2); default zero.

    Attributes
    ----------
    waypoints : Waypoints

    Raises
    ------
    ValueError
        For no waypoint, mismatched shapes, non-finite values or times that do not increase.
    """

    def __init__(self, t, pos, vel=None, acc=None):
        t = np.asarray(t, dtype=float).reshape(-1)
        pos = np.atleast_2d(np.asarray(pos, dtype=float))
        if pos.shape[0] != t.size:
            raise ValueError(f"trajectory: {t.size} times but {pos.shape[0]} positions")
        vel = np.zeros_like(pos) if vel is None else np.atleast_2d(np.asarray(vel, dtype=float))
        acc = np.zeros_like(pos) if acc is None else np.atleast_2d(np.asarray(acc, dtype=float))
        if vel.shape != pos.shape or acc.shape != pos.shape:
            raise ValueError("trajectory: velocities and accelerations must have the shape of positions")
        if t.size == 0:
            raise ValueError("trajectory: needs at least one waypoint")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(pos))
                and np.all(np.isfinite(vel)) and np.all(np.isfinite(acc))):
            raise ValueError("trajectory: waypoints must be finite")
        if np.any(np.diff(t) <= 0):
            raise ValueError("trajectory: waypoint times must be strictly increasing")
        pos, vel, acc = (np.ascontiguousarray(a) for a in (pos, vel, acc))
        self.waypoints = Waypoints(t, pos, vel, acc)
        dt = np.diff(t)[:, None]
        self._coef = np.ascontiguousarray(
            _quintic_coefficients(dt, pos[:-1], vel[:-1], acc[:-1], pos[1:], vel[1:], acc[1:])
            if t.size > 1 else np.zeros((6, 0, pos.shape[1])))

    @property
    def channels(self) -> int:
        """Number of channels (3 for the plate)."""
        return self.waypoints.pos.shape[1]

    @property
    def t_end(self) -> float:
        """Time of the last waypoint, s (the reference holds from there on)."""
        return float(self.waypoints.t[-1])

    def kernel_args(self) -> tuple:
        """The arrays :func:`reference_at` takes before t.

        Returns
        -------
        tuple
            ``(t_knots, coef, pos, vel, acc)``.
        """
        wp = self.waypoints
        return wp.t, self._coef, wp.pos, wp.vel, wp.acc

    def __call__(self, t):
        """(y_r, y_r', y_r'') at time(s) t (kernels :func:`reference_at`, :func:`reference_series`).

        Parameters
        ----------
        t : float or array_like
            Time(s), s.

        Returns
        -------
        tuple of 3 ndarray
            Position (m), velocity (m/s), acceleration (m/s^2); each (channels,) for a scalar t,
            else (len(t), channels).
        """
        if np.ndim(t) == 0:
            out = np.empty((3, self.channels))
            reference_at(*self.kernel_args(), float(t), out)
            return out[0], out[1], out[2]
        times = np.ascontiguousarray(np.atleast_1d(t), dtype=float)
        out = np.empty((times.size, 3, self.channels))
        reference_series(*self.kernel_args(), times, out)
        return out[:, 0], out[:, 1], out[:, 2]

    def delayed(self, delay: float) -> "Trajectory":
        """The same reference shifted later (Fig. 11's delay compensation).

        Parameters
        ----------
        delay : float
            The shift, s.

        Returns
        -------
        Trajectory
        """
        wp = self.waypoints
        return Trajectory(wp.t + delay, wp.pos, wp.vel, wp.acc)

    @classmethod
    def hold(cls, position) -> "Trajectory":
        """A constant reference.

        Parameters
        ----------
        position : array_like, shape (channels,)
            The held position, m.

        Returns
        -------
        Trajectory
        """
        return cls([0.0], [np.asarray(position, dtype=float)])

    @classmethod
    def from_segments(cls, initial, segments) -> "Trajectory":
        """Rest-to-rest quintic transitions per channel (e.g. the tilt of Fig. 12).

        The result has waypoints at the union of all breakpoints (and t = 0).

        Parameters
        ----------
        initial : array_like, shape (channels,)
            Start positions, m.
        segments : sequence of sequences
            For each channel a list of transitions (t_start, duration, target) in s, s, m; the
            transitions of one channel must not overlap.

        Returns
        -------
        Trajectory

        Raises
        ------
        ValueError
            For a segment list per channel missing, a duration that is not positive, or overlapping
            transitions.
        """
        initial = np.asarray(initial, dtype=float)
        nch = initial.size
        if len(segments) != nch:
            raise ValueError(f"trajectory: {len(segments)} segment lists for {nch} channels")
        plans = []
        for ch, segs in enumerate(segments):
            pieces, p, t_prev = [], initial[ch], -np.inf
            for seg in sorted(segs, key=lambda s: s[0]):
                t0, dur, target = (float(x) for x in seg)
                if dur <= 0 or not np.isfinite(dur):
                    raise ValueError(f"trajectory: channel {ch + 1} has a transition of duration {dur} s")
                if t0 < t_prev:
                    raise ValueError(f"trajectory: channel {ch + 1} transitions overlap at t = {t0} s")
                pieces.append((t0, t0 + dur, p, target))
                p, t_prev = target, t0 + dur
            plans.append(pieces)
        times = sorted({0.0} | {x for pieces in plans for (a, b, _, _) in pieces for x in (a, b)})
        pos = np.empty((len(times), nch))
        vel = np.zeros_like(pos)
        acc = np.zeros_like(pos)
        for ch, pieces in enumerate(plans):
            for i, t in enumerate(times):
                pos[i, ch], vel[i, ch], acc[i, ch] = _rest_to_rest_at(pieces, initial[ch], t)
        return cls(times, pos, vel, acc)


def _rest_to_rest_at(pieces, initial, t):
    """Position, velocity, acceleration of one channel's rest-to-rest plan at t."""
    p = initial
    for (t0, t1, p0, p1) in pieces:
        if t < t0:
            return p, 0.0, 0.0
        if t <= t1:
            dt = t1 - t0
            s = (t - t0) / dt
            d = p1 - p0
            return (p0 + d * (10 * s**3 - 15 * s**4 + 6 * s**5),
                    d * (30 * s**2 - 60 * s**3 + 30 * s**4) / dt,
                    d * (60 * s - 180 * s**2 + 120 * s**3) / dt**2)
        p = p1
    return p, 0.0, 0.0

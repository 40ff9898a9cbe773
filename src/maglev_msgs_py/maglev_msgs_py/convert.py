"""Converters between common_interfaces messages and numpy (see contract.py for layouts).

Every converter checks what it reads and raises ValueError with a reason, so
a malformed message becomes a clear diagnostic instead of a wrong number.
"""
from __future__ import annotations

import array
import math
from typing import Iterable, Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from .contract import CURRENT_NAMES, NS_PER_S, flat_names, stamp_ns, unpack

__all__ = ["time_msg", "stamp_ns", "block_to_msg", "msg_to_block", "flat_names", "values_to_msg", "msg_to_values",
           "msg_to_currents", "trajectory_to_msg", "msg_to_trajectory", "diagnostic_status"]


def time_msg(ns: int) -> Time:
    """A builtin_interfaces/Time of `ns` nanoseconds."""
    ns = int(ns)
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def _doubles(values: np.ndarray) -> array.array:
    """A float64[] field value: rclpy takes array.array('d') as it is, but checks a numpy array element by element."""
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def block_to_msg(stamp: int, names: Sequence[str], block: np.ndarray, frame_id: str = "") -> JointState:
    """A block (M, C) of samples as a JointState (position sample-major)."""
    block = np.ascontiguousarray(block, dtype=float)
    if block.ndim != 2 or block.shape[1] != len(names):
        raise ValueError(f"block of shape {block.shape} does not fit {len(names)} channels")
    msg = JointState()
    msg.header.stamp = time_msg(stamp)
    msg.header.frame_id = frame_id
    msg.name = list(names)
    msg.position = _doubles(block.reshape(-1))
    return msg


def msg_to_block(msg: JointState, names: Sequence[str], samples: int | None = None) -> tuple[int, np.ndarray]:
    """(stamp ns, block (M, C)); ValueError if the channels or the size (M = `samples`, if given) do not match."""
    if list(msg.name) != list(names):
        raise ValueError(f"expected channels {list(names)}, got {list(msg.name)}")
    data = np.asarray(msg.position, dtype=float)
    if data.size == 0 or data.size % len(names):
        raise ValueError(f"{data.size} values are not a whole block of {len(names)} channels")
    block = data.reshape(-1, len(names))
    if samples is not None and block.shape[0] != samples:
        raise ValueError(f"block of {block.shape[0]} samples, expected {samples}: the nodes disagree on the graph-wide "
                         f"block_size M (set it once, in the parameters file's /** section)")
    return stamp_ns(msg), block


def values_to_msg(stamp: int, values: Mapping[str, object], frame_id: str = "") -> JointState:
    """Named values (scalars or arrays) as one JointState, each element its own name."""
    data = [np.asarray(v, dtype=float).reshape(-1) for v in values.values()]
    spec = {key: 1 if np.ndim(v) == 0 else arr.size for (key, v), arr in zip(values.items(), data)}
    msg = JointState()
    msg.header.stamp = time_msg(stamp)
    msg.header.frame_id = frame_id
    msg.name = flat_names(spec)
    msg.position = _doubles(np.concatenate(data) if data else np.zeros(0))
    return msg


def msg_to_values(msg: JointState, spec: Mapping[str, int]) -> dict[str, np.ndarray]:
    """Inverse of values_to_msg for a known spec {key: length}; ValueError on a mismatch (contract.unpack)."""
    return unpack(spec, msg.name, msg.position)


def msg_to_currents(msg: JointState) -> np.ndarray:
    """The four currents named i1..i4 (A), in any position among other names; ValueError with a reason."""
    names = list(msg.name)
    pos = msg.position
    missing = [n for n in CURRENT_NAMES if n not in names]
    if missing:
        raise ValueError(f"currents message lacks {', '.join(missing)} (names: {names[:8]})")
    out = []
    for n in CURRENT_NAMES:
        j = names.index(n)
        if j >= len(pos):
            raise ValueError(f"currents message names {len(names)} values but has {len(pos)} positions")
        out.append(float(pos[j]))
    if not all(math.isfinite(x) for x in out):
        raise ValueError(f"non-finite currents {out}")
    return np.array(out)


def trajectory_to_msg(t: Iterable[float], pos, vel=None, acc=None, names=("y1", "y2", "y3")) -> JointTrajectory:
    """Waypoints (times s, (n, 3) arrays in m, m/s, m/s^2) as a JointTrajectory."""
    pos = np.atleast_2d(pos)
    vel = np.zeros_like(pos) if vel is None else np.atleast_2d(vel)
    acc = np.zeros_like(pos) if acc is None else np.atleast_2d(acc)
    msg = JointTrajectory()
    msg.joint_names = list(names)
    for k, tk in enumerate(t):
        p = JointTrajectoryPoint()
        p.positions = [float(x) for x in pos[k]]
        p.velocities = [float(x) for x in vel[k]]
        p.accelerations = [float(x) for x in acc[k]]
        ns = int(round(float(tk) * NS_PER_S))
        p.time_from_start.sec, p.time_from_start.nanosec = ns // NS_PER_S, ns % NS_PER_S
        msg.points.append(p)
    return msg


def msg_to_trajectory(msg: JointTrajectory, names=("y1", "y2", "y3")):
    """(t (n,), pos, vel, acc (n, 3)) from a JointTrajectory; times relative to header.stamp.

    Missing velocities/accelerations mean zero; joints may come in any order.
    """
    if sorted(msg.joint_names) != sorted(names):
        raise ValueError(f"reference must name joints {list(names)}, got {list(msg.joint_names)}")
    if not msg.points:
        raise ValueError("reference has no points")
    order = [list(msg.joint_names).index(n) for n in names]
    t, P, V, A = [], [], [], []
    for k, p in enumerate(msg.points):
        if len(p.positions) != len(names):
            raise ValueError(f"point {k} has {len(p.positions)} positions, expected {len(names)}")
        for field, arr in (("velocities", p.velocities), ("accelerations", p.accelerations)):
            if len(arr) not in (0, len(names)):
                raise ValueError(f"point {k}: {field} must be empty or have {len(names)} values")
        t.append(p.time_from_start.sec + p.time_from_start.nanosec * 1e-9)
        P.append([p.positions[i] for i in order])
        V.append([p.velocities[i] for i in order] if len(p.velocities) else [0.0] * len(names))
        A.append([p.accelerations[i] for i in order] if len(p.accelerations) else [0.0] * len(names))
    return np.array(t), np.array(P, float), np.array(V, float), np.array(A, float)


LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR,
          "stale": DiagnosticStatus.STALE}


def diagnostic_status(name: str, level: str, message: str, values: Mapping[str, object] = (),
                      hardware_id: str = "maglev") -> DiagnosticStatus:
    """A DiagnosticStatus; level is one of :data:`LEVELS` ("ok", "warn", "error", "stale")."""
    st = DiagnosticStatus()
    st.level = LEVELS[level]
    st.name = name
    st.message = message
    st.hardware_id = hardware_id
    st.values = [KeyValue(key=str(k), value=str(v)) for k, v in dict(values).items()]
    return st

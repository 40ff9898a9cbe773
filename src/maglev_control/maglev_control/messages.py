"""The stages' data in the contract's message layouts (no rclpy).

Each single-sample message of the graph is a flat float64 array in the order
of its layout in :mod:`maglev_msgs_py.contract` (``ESTIMATES_SPEC``,
``command_spec(kind)``, ``CURRENTS_SPEC``). The functions here turn a stage's
output into that array and back, so the nodes, the experiment runner and the
analysis of bags agree on one order. The law on the command topic travels as
its index into :data:`maglev_control.laws.LAWS` (:func:`law_code`), -1 for the
landing.
"""
from __future__ import annotations

import numpy as np

from maglev_msgs_py import contract

from .allocation import Allocation
from .estimation import Estimates
from .laws import LAWS, LawCommand

__all__ = ["LANDING", "law_code", "law_name", "estimates_values", "estimates_from_values", "command_values",
           "command_sample_values", "currents_values", "currents_sample_values", "sample_currents", "sample_applied",
           "applied_inputs", "commanded_currents"]

#: The controller's "law" when no law is in charge (the landing command: no current).
LANDING = "land"
_CURRENTS = contract.layout(contract.CURRENTS_SPEC)
_APPLIED = slice(_CURRENTS["applied_v"].start, _CURRENTS["applied_i"].stop)  # applied_v, _F, _u, _i: (4, 3)


def law_code(law: str) -> float:
    """The number that stands for `law` in a command message.

    Parameters
    ----------
    law : str
        One of LAWS, or :data:`LANDING`.

    Returns
    -------
    float
        Its index into LAWS; -1.0 for anything else (the landing).
    """
    return float(LAWS.index(law)) if law in LAWS else -1.0


def law_name(code: float) -> str:
    """The law of a command message's number, the inverse of :func:`law_code`.

    Parameters
    ----------
    code : float
        The ``law`` value of a command message.

    Returns
    -------
    str
        One of LAWS, or :data:`LANDING` for a negative code.
    """
    return LAWS[int(code)] if code >= 0 else LANDING


def estimates_values(est: Estimates, h) -> np.ndarray:
    """The estimates message (contract.ESTIMATES_SPEC) of `est` and the gaps `h` (4,), m."""
    return np.concatenate([est.y, h, est.mfc_y, est.mfc_yd, est.mfc_ydd, est.g_s.reshape(-1), est.mbc_y,
                           est.mbc_yd, est.mbc_eta, (est.delay, float(est.valid))])


def estimates_from_values(t: float, v: dict) -> Estimates:
    """Estimates at time `t` (s) from the values {key: array} of an estimates message.

    ``valid`` above 0.5 is valid; otherwise the reason is "estimator reported invalid estimates".
    """
    ok = bool(v["valid"] > 0.5)
    return Estimates(t=t, y=v["y"], mfc_y=v["mfc_y"], mfc_yd=v["mfc_yd"], mfc_ydd=v["mfc_ydd"],
                     g_s=np.stack([v["g_s_v"], v["g_s_F"], v["g_s_u"], v["g_s_i"]]), mbc_y=v["mbc_y"],
                     mbc_yd=v["mbc_yd"], mbc_eta=v["mbc_eta"], delay=float(v["delay"]), valid=ok,
                     reason="" if ok else "estimator reported invalid estimates")


def command_values(cmd: LawCommand, h) -> np.ndarray:
    """The command message (contract.command_spec(cmd.kind)) of `cmd` and the gaps `h` (4,), m."""
    return np.concatenate([cmd.values, h, cmd.y_r, cmd.y_hat, cmd.e_hat, cmd.f_hat,
                           (law_code(cmd.law), float(cmd.fallback))])


def command_sample_values(cmd: LawCommand) -> np.ndarray:
    """The per-sample block of a command message's velocity (contract.COMMAND_SAMPLE_WIDTH): cmd.samples (M, 3)
    sample-major, or no values for one input held over the block."""
    return np.zeros(0) if cmd.samples is None else np.ascontiguousarray(cmd.samples, dtype=float).reshape(-1)


def currents_sample_values(alloc: Allocation) -> np.ndarray:
    """The per-sample block of a currents message's velocity (contract.CURRENTS_SAMPLE_FIELDS): per sample i1..i4
    and the applied inputs (4 x 3), sample-major; no values for one command held over the block."""
    if alloc.currents_samples is None:
        return np.zeros(0)
    M = alloc.currents_samples.shape[0]
    return np.concatenate([alloc.currents_samples, alloc.applied_samples.reshape(M, -1)], axis=1).reshape(-1)


def sample_currents(rows: np.ndarray) -> np.ndarray:
    """The commanded currents (M, 4), A, of a currents message's per-sample rows (contract.sample_rows)."""
    return rows[:, :4].copy()


def sample_applied(rows: np.ndarray) -> np.ndarray:
    """The applied inputs (M, 4, 3) of a currents message's per-sample rows (contract.sample_rows)."""
    return rows[:, 4:].reshape(-1, 4, 3).copy()


def currents_values(alloc: Allocation) -> np.ndarray:
    """The currents message (contract.CURRENTS_SPEC) of an allocation: i, saturated, applied inputs."""
    return np.concatenate([alloc.currents, alloc.saturated.astype(float), alloc.applied.reshape(-1)])


def commanded_currents(x: np.ndarray) -> np.ndarray:
    """The commanded currents i_1..i_4 (A) of a currents message's values `x`."""
    return x[_CURRENTS["i"]]


def applied_inputs(x: np.ndarray) -> np.ndarray:
    """The applied inputs (4, 3) (rows v, F, u, i as allocation.INPUT_KINDS) of a currents message's values `x`."""
    return x[_APPLIED].reshape(4, 3)

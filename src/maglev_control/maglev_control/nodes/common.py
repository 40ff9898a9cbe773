"""Parameters, inputs and stream bookkeeping shared by the four control-side nodes.

The stream bookkeeping and the backlog rule are the core's (maglev_control.stream.StreamCheck); here is
what a node gives it: its clock (:func:`newest`, a :class:`~maglev_msgs_py.node_tools.BlockClock` in
``node.time``) and the rule's horizon (:func:`backlog_horizon`).
"""
from __future__ import annotations

from maglev_msgs_py.node_tools import BlockClock, Inbox, Throttled
from maglev_msgs_py.parameters import Param, graph_wide_params

from ..stream import StreamCheck

__all__ = ["StreamCheck", "BlockClock", "sampling_params", "inbox", "lockstep", "backlog_horizon", "newest"]


def sampling_params() -> list[Param]:
    """fs and block_size: the graph-wide values (parameters.graph_wide_params), fixed for the life of the graph."""
    return graph_wide_params()


def inbox(node, what: str, fast, slow, deliver) -> Inbox:
    """An Inbox (node_tools) whose rejected messages are logged (at most once a second) and kept as
    ``node.last_error`` for the diagnostics."""
    log = Throttled(node.get_logger(), "error")

    def report(text: str) -> None:
        node.last_error = text
        log(text)
    return Inbox(what, fast, slow, deliver, report)


def lockstep(node) -> bool:
    """True if the node runs in lockstep (the launcher sets use_sim_time there: the plate's /clock)."""
    return bool(node.get_parameter("use_sim_time").value)


def backlog_horizon(lockstep_mode: bool) -> float | None:
    """The horizon of the backlog rule (maglev_control.stream): 0 s in lockstep; None in real time, where a
    node's queue keeps the newest blocks only (qos.DATA_REALTIME) and the controller's max_age marks stale
    estimates (the stamps there also carry the simulated plate's own lag when its timer falls behind, so a node
    cannot tell the age of its queue from them)."""
    return 0.0 if lockstep_mode else None


def newest(node) -> int:
    """The stamp of the newest block this node knows the plate has published, ns: its clock ``node.time`` (a
    BlockClock: in lockstep the newest stamp the node has received, its sim time; wall time in real time)."""
    return node.time.now_ns()

"""QoS profiles of the maglev graph, built from the plain table contract.QOS_PROFILES (one place)."""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .contract import QOS_PROFILES


def profile(kind: str) -> QoSProfile:
    """The rclpy QoSProfile of one kind of contract.QOS_PROFILES."""
    history, depth, reliability, durability = QOS_PROFILES[kind]
    return QoSProfile(history=HistoryPolicy[history.upper()], depth=depth,
                      reliability=ReliabilityPolicy[reliability.upper()],
                      durability=DurabilityPolicy[durability.upper()])


#: Data path (blocks, estimates, commands): reliable, deep.
DATA = profile("data")
#: The data path's subscriptions of the nodes in real time: reliable, latest wins beyond 100 blocks.
DATA_REALTIME = profile("data_realtime")


def data_path(lockstep: bool) -> QoSProfile:
    """The QoS of a node's data-path subscription: every block in lockstep (DATA), latest wins in real time
    (DATA_REALTIME: a backlog older than that can no longer matter, see maglev_control.stream)."""
    return DATA if lockstep else DATA_REALTIME
#: The decimated copies of the data topics for live views (contract.DECIMATED): best effort.
DECIMATED = profile("decimated")
#: Status topics (active law, faults): the last value is delivered to late joiners.
LATCHED = profile("latched")
#: /clock
CLOCK = profile("clock")
#: /diagnostics (as diagnostic_updater publishes it)
DIAGNOSTICS = profile("diagnostics")
#: The readers of contract.RECORDER_ACK: latched and deep (several holders write one topic).
ACKS = profile("acks")
#: References: latched, so a reference published before the controller starts still arrives.
REFERENCE = LATCHED

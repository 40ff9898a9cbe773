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
#: Status topics (active law, faults): the last value is delivered to late joiners.
LATCHED = profile("latched")
#: /clock
CLOCK = profile("clock")
#: /diagnostics (as diagnostic_updater publishes it)
DIAGNOSTICS = profile("diagnostics")
#: References: latched, so a reference published before the controller starts still arrives.
REFERENCE = LATCHED

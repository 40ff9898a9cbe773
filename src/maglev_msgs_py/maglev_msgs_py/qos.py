"""QoS profiles of the maglev graph (one place)."""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Data path (blocks, estimates, commands): reliable and deep, so no sample is dropped
#: while a Python subscriber catches up (see shared notes: KEEP_LAST queues drop past ~5k msg/s).
DATA = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200, reliability=ReliabilityPolicy.RELIABLE,
                  durability=DurabilityPolicy.VOLATILE)
#: Status topics (active law, faults): the last value is delivered to late joiners.
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: /clock
CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.VOLATILE)
#: /diagnostics (as diagnostic_updater publishes it)
DIAGNOSTICS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
#: References: latched, so a reference published before the controller starts still arrives.
REFERENCE = LATCHED

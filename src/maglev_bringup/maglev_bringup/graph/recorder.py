"""The `recorder` node (/maglev/recorder): every topic of the graph into a rosbag2 bag (MCAP), without rosbag2.

    python -m maglev_bringup.graph.recorder --ros-args -r __ns:=/maglev -p bag:=bags/run1
    recorder --ros-args -r __ns:=/maglev -p bag:=bags/run1 -p compression:=zstd

Parameters (``topics`` may change while running; the others are read-only):

bag              output directory (default bags/maglev_<date-time>); an existing one is refused
topics           topics and namespaces to record (default [/maglev, /diagnostics, /clock]):
                 a topic is recorded when it equals an entry or lies under it
compression      none | zstd (zstd-compressed MCAP chunks)
depth            queue depth of every subscription (default 10000)
hold             lockstep back-pressure: acknowledge what is written (default false; true for the recorder
                 of an experiment, the suite and `maglev launch --bag`)
discovery_period wall seconds between looks for new topics
flush_period     wall seconds between flushes of complete MCAP chunks to the file

What it does:

- Subscribes at once to every topic of the contract that ``topics`` selects
  (with the contract's types and QoS, so nothing published right after the
  start is missed), and every ``discovery_period`` looks for other selected
  topics that have a publisher (type and QoS from the graph: reliable unless a
  publisher is best effort, transient_local when every publisher is). The
  decimated copies of the data topics (contract.DECIMATED, for live views) are
  left out unless ``topics`` names one: the bag has the originals.
- Subscriptions are raw (``raw=True``): the CDR bytes DDS delivered go into the
  bag unchanged (re-serialising with rclpy can produce bytes rosbags rejects),
  with the type's name, definition and hash (rosbags' Jazzy typestore) and the
  publishers' QoS as ``offered_qos_profiles`` (latched topics transient_local).
- Reliable subscriptions with deep queues (``depth``, default 10000 samples per
  topic, deeper than qos.DATA's 2000): a stall of the recorder's thread of a few
  seconds at 1 kHz per topic drops nothing.
- Timestamps: the receive time on the node's clock (sim time with
  use_sim_time, as the launcher passes it in lockstep mode; 0 before the first
  /clock message; wall time otherwise). While the recorder works off a
  backlog they lag (its clock has moved on when it takes the message); a
  sample's exact time is its header.stamp.
- SIGINT/SIGTERM (node_tools.run -> close()): takes what is still queued in
  the subscriptions (at least everything published before the signal, up to
  3 s), then writes the summary, footer and metadata.yaml. A hard kill loses
  at most the last ``flush_period``; ``maglev bag recover DIR``
  rebuilds a bag from the rest.
- Back-pressure (``hold``): every ACK_PERIOD wall seconds it publishes on
  contract.RECORDER_ACK how far it has written, when that moved (and again every
  contract.ACK_REPEAT_S; node_tools.Acknowledgements): the newest block stamp
  written on every data topic it records. plate_sim then steps block k only
  once it has written block k - contract.HOLD_WINDOW_BLOCKS, so a recorder
  stalled for any time (a loaded machine, SIGSTOP) loses no block: the run
  waits for it (maglev_plant_sim.stepper.RecorderHolds). Without ``hold`` it
  is an observer: it never holds the run back, and a gap says what it lost.
- A bag knows whether it is whole: at close metadata.yaml's custom_data
  ``maglev.blocks`` gets, per block topic, the messages written, the first and
  newest stamp and the samples DDS reported lost (BagWriter.blocks_summary);
  ``maglev bag check`` and ``maglev analyze`` compare the bag with it
  (maglev_bringup.results.completeness).
- /diagnostics: status "maglev/recorder" with the count per topic (and losses DDS
  reports, ERROR), once a second; the log at close: "recorded N messages on K
  topics to DIR".
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from maglev_msgs_py import contract, convert
from maglev_msgs_py.node_tools import Acknowledgements, Diagnostics, node_main, wall_timer
from maglev_msgs_py.parameters import Param, declare

from ..results import bag as bagmod

NODE_NAME = "recorder"
#: after SIGINT/SIGTERM: take queued messages for at least this long (in-flight samples), at most STOP_MAX
STOP_GRACE = 0.25
STOP_MAX = 3.0
#: Default queue depth of every subscription. A reader queue as shallow as qos.DATA's is not enough here: on 2
#: busy cores the recorder's Python thread was seen stalled for 0.1-0.6 s, and a keep-last reader queue overflows
#: (silently: DDS reports no lost message for a keep-last overwrite). The queue grows only while the
#: recorder is behind (no preallocation: same RSS at 200 and 10000).
DEPTH = 10000
#: hold: wall seconds between acknowledgements (about 40 blocks of a container's lockstep; far inside the window)
ACK_PERIOD = 0.02
#: The decimated copies of data topics (contract.DECIMATED): recorded only when `topics` names one.
DECIMATED_COPIES = frozenset(contract.DECIMATED.values())
#: The data topics whose progress an acknowledgement reports (one message per block each).
ACK_TOPICS = tuple(t for t, (_, kind) in bagmod.KNOWN_TOPICS.items() if kind == "data")


def params() -> list[Param]:
    """The recorder's parameters (see the module docstring)."""
    return [
        Param("bag", bagmod.default_bag_path(), "Output bag directory (relative to the working directory); "
              "refused if it exists.", read_only=True),
        Param("topics", list(bagmod.DEFAULT_TOPICS), "Topics and namespaces to record: a topic is recorded "
              "when it equals an entry or lies under it (absolute names)."),
        Param("compression", "none", "Compression of the MCAP chunks.", read_only=True,
              choices=bagmod.COMPRESSIONS),
        Param("depth", DEPTH, "Depth of each subscription's queue (reliable, keep last): samples the "
              "recorder can fall behind by per topic without losing one.", (1, 100000), read_only=True),
        Param("discovery_period", 0.5, "Wall seconds between looks for new topics to record.", (0.05, 60.0),
              read_only=True),
        Param("hold", False, "Lockstep back-pressure: acknowledge what is written (contract.RECORDER_ACK), so the "
              "plate waits for this recorder rather than let it lose a block; false: an observer that never holds "
              "the run back.", read_only=True),
        Param("flush_period", 1.0, "Wall seconds between flushes of complete MCAP chunks to the file (what a "
              "hard kill can lose).", (0.05, 60.0), read_only=True),
    ]


def _profile(q: dict) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=q["depth"],
                      reliability=ReliabilityPolicy.RELIABLE if q["reliability"] == "reliable"
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if q["durability"] == "transient_local"
                      else DurabilityPolicy.VOLATILE)


class RecorderNode(Node):
    def __init__(self):
        super().__init__(NODE_NAME)
        spec = params()
        self.params = declare(self, spec, validate=self._validate, apply=self._apply)
        self.patterns = list(self.params["topics"])
        self.path = Path(self.params["bag"])
        self.bag = bagmod.BagWriter(self.path, self.params["compression"])  # BagError is a ValueError: exit 2
        self.depth = self.params["depth"]
        self.subs: dict[str, object] = {}     # topic -> Subscription
        self.sub_types: dict[str, str] = {}   # topic -> type name
        self.skipped: dict[str, str] = {}     # topic -> why it is not recorded
        self.lost: dict[str, int] = {}        # topic -> messages DDS reports lost
        self.closed = False
        self.started = time.monotonic()
        for topic, (msgtype, kind) in bagmod.KNOWN_TOPICS.items():
            if bagmod.topic_selected(topic, self.patterns):
                h, depth, rel, dur = bagmod.PROFILES[kind]
                self._subscribe(topic, msgtype, {"history": h, "depth": self.depth, "reliability": rel,
                                                 "durability": dur})
        self.newest: dict[str, int] = {}     # data topic -> newest stamp written, ns
        self.acks = None
        if self.params["hold"]:
            self.acks = Acknowledgements(self)
            self.ack_timer = wall_timer(self, ACK_PERIOD, self._acknowledge)
        self.discovery = wall_timer(self, self.params["discovery_period"], self._discover)
        self.flusher = wall_timer(self, self.params["flush_period"], self._flush)
        self.diag = Diagnostics(self, self._status)
        self.get_logger().info(f"recording {', '.join(self.patterns)} to {self.path.resolve()} "
                               f"(compression {self.params['compression']})")

    # -- parameters

    @staticmethod
    def _validate(p: dict):
        return bagmod.check_topic_patterns(p["topics"])

    def _apply(self, p: dict, changed: set):
        if "topics" in changed:
            self.patterns = list(p["topics"])
            for topic in [t for t in self.subs if not bagmod.topic_selected(t, self.patterns)]:
                self.destroy_subscription(self.subs.pop(topic))
                self.get_logger().info(f"no longer recording {topic}")
            self.get_logger().info(f"topics: {', '.join(self.patterns)}")
            self._discover()

    # -- subscriptions

    def _subscribe(self, topic: str, msgtype: str, q: dict) -> None:
        try:
            cls = bagmod.message_class(msgtype)
            if not bagmod.known_type(msgtype):
                raise bagmod.BagError(f"type {msgtype} is not in the Jazzy typestore of rosbags")
        except bagmod.BagError as exc:
            self.skipped[topic] = str(exc)
            self.get_logger().warning(f"not recording {topic}: {exc}")
            return
        if topic in self.bag.types and self.bag.types[topic] != msgtype:
            self.skipped[topic] = f"type changed from {self.bag.types[topic]} to {msgtype}"
            return
        events = SubscriptionEventCallbacks(
            message_lost=lambda st, t=topic: self._on_lost(t, st.total_count_change),
            incompatible_qos=lambda st, t=topic: self._on_incompatible(t, st))
        self.subs[topic] = self.create_subscription(cls, topic, lambda data, t=topic: self._on_message(t, data),
                                                    _profile(q), raw=True, event_callbacks=events)
        self.sub_types[topic] = msgtype

    def _discover(self) -> None:
        if self.closed:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or topic in self.skipped or not bagmod.topic_selected(topic, self.patterns) \
                    or topic == contract.RECORDER_ACK:  # the recorders' own progress is not the run's
                continue
            if topic in DECIMATED_COPIES and topic not in self.patterns:  # copies of recorded data, for live views
                continue
            if len(types) != 1:
                self.skipped[topic] = f"several types on one topic: {', '.join(types)}"
                self.get_logger().warning(f"not recording {topic}: {self.skipped[topic]}")
                continue
            offered = self._offered(topic)
            if not offered:
                continue  # only subscribers so far: wait for a publisher (its QoS decides ours)
            self._subscribe(topic, types[0], bagmod.subscription_qos(offered, self.depth))
            if topic in self.subs:
                self.get_logger().info(f"recording {topic} ({types[0]})")

    def _offered(self, topic: str) -> list:
        out = []
        for info in self.get_publishers_info_by_topic(topic):
            try:
                out.append(bagmod.complete_offered(topic, bagmod.qos_from_profile(info.qos_profile)))
            except Exception:  # noqa: BLE001 - an odd profile: fall back below
                pass
        return out

    # -- data

    def _on_message(self, topic: str, data: bytes) -> None:
        if self.closed:
            return
        t_ns = self.get_clock().now().nanoseconds
        if not self.bag.connected(topic):
            offered = self._offered(topic)
            if not offered:
                known = bagmod.KNOWN_TOPICS.get(topic)
                offered = [bagmod.profile_qos(known[1])] if known else [bagmod.make_qos()]
            self.bag.connect(topic, self.sub_types[topic], offered)
        stamp = self.bag.write(topic, t_ns, data)
        if stamp is not None and topic in ACK_TOPICS and stamp > self.newest.get(topic, -1):
            self.newest[topic] = stamp

    def _acknowledge(self) -> None:
        """hold: publish how far every data topic is written (the oldest of their newest stamps), when it moved."""
        if self.closed or not self.newest:
            return
        self.acks.advance(min(self.newest.values()))

    def _on_lost(self, topic: str, n: int) -> None:
        self.lost[topic] = self.lost.get(topic, 0) + int(n)
        self.get_logger().error(f"{topic}: DDS reports {self.lost[topic]} message(s) lost so far (recorder too "
                                "slow?)", throttle_duration_sec=1.0)

    def _on_incompatible(self, topic: str, status) -> None:
        self.skipped[topic] = f"a publisher's QoS is incompatible (policy {status.last_policy_kind})"
        self.get_logger().warning(f"{topic}: {self.skipped[topic]}", throttle_duration_sec=5.0)

    def _flush(self) -> None:
        if not self.closed:
            self.bag.flush()

    def _drain(self, t_stop_ns: int) -> int:
        """Take what is queued in the subscriptions: for STOP_GRACE s, then while messages published
        before t_stop_ns still come, at most STOP_MAX s. Returns the number taken."""
        start = time.monotonic()
        taken = 0
        while True:
            got = before = 0
            for topic, sub in list(self.subs.items()):
                while True:
                    try:
                        with sub.handle:
                            result = sub.handle.take_message(sub.msg_type, True)
                    except Exception:  # noqa: BLE001 - destroyed or invalid: nothing more to take
                        result = None
                    if result is None:
                        break
                    data, info = result
                    self._on_message(topic, data)
                    got += 1
                    if (info or {}).get("source_timestamp", 0) <= t_stop_ns:
                        before += 1
            taken += got
            elapsed = time.monotonic() - start
            if elapsed > STOP_MAX or (elapsed > STOP_GRACE and not before):
                return taken
            if not got:
                time.sleep(0.002)

    def close(self) -> None:
        """Called by node_tools.run on SIGINT/SIGTERM: drain, then finalise the bag (idempotent)."""
        if self.closed:
            return
        if self.acks is not None:  # the plate stops waiting for us at once (it sees the publisher go)
            self.ack_timer.cancel()
            self.acks.close()
            self.acks = None
        drained = self._drain(time.time_ns())
        self.closed = True
        self.bag.set_custom(bagmod.BLOCKS_KEY, self.bag.blocks_summary(self.lost))
        self.bag.close()
        elapsed = time.monotonic() - self.started
        self.get_logger().info(
            f"recorded {self.bag.total} messages on {len(self.bag.counts)} topics to {self.path} "
            f"in {elapsed:.1f} s ({drained} taken after the stop signal): "
            + ", ".join(f"{t} {n}" for t, n in sorted(self.bag.counts.items())))

    # -- diagnostics

    def _status(self):
        values = {"bag": str(self.path), "messages": self.bag.total, "topics": len(self.bag.counts),
                  **{t: n for t, n in sorted(self.bag.counts.items())},
                  **{f"lost {t}": n for t, n in sorted(self.lost.items())},
                  **{f"skipped {t}": why for t, why in sorted(self.skipped.items())}}
        level = "error" if self.lost else "warn" if self.skipped else "ok"
        msg = f"recording: {self.bag.total} messages on {len(self.bag.counts)} topics to {self.path}"
        return [convert.diagnostic_status("maglev/recorder", level, msg, values)]


main = node_main(RecorderNode)


if __name__ == "__main__":
    sys.exit(main())

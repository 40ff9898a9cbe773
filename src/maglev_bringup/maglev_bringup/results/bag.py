"""rosbag2 bags of the maglev graph (MCAP storage, metadata version 9), through `rosbags`; no rclpy here.

The recorder (:mod:`maglev_bringup.graph.recorder`) writes with :class:`BagWriter`,
the analysis reads with :func:`read_bag`::

    from maglev_bringup.results.bag import read_bag
    for topic, t_ns, msg in read_bag("bags/maglev_20250101_120000", topics=["/maglev/allocator/currents"]):
        ...  # msg: a rosbags dataclass (msg.header.stamp.sec, msg.position: numpy array)

A bag is a directory ``DIR`` holding ``DIR.mcap`` and ``metadata.yaml``, as
``ros2 bag record -s mcap`` writes on Jazzy: ``ros2 bag info/play``, Foxglove
and PlotJuggler open it. Messages are stored as the CDR bytes received from
DDS, with their type name, message definition, type hash and the publishers'
QoS (``offered_qos_profiles``, latched topics transient_local) per topic.

Timestamps in the bag (MCAP log_time = publish_time) are receive times on the
recorder's clock: sim time when the recorder runs with use_sim_time (lockstep
mode; 0 before the first /clock message), wall time otherwise. The exact time a
sample belongs to is its header.stamp.

A recorder killed hard (SIGKILL, power loss) leaves an MCAP file without
summary and footer and no metadata.yaml; the recorder flushes complete chunks
to the file every ``flush_period`` seconds, so everything up to the last flush
can be rebuilt into a normal bag with :func:`recover_bag` (or
``maglev bag recover DIR``).
"""
from __future__ import annotations

import datetime
import importlib
import json
import struct
import sys
from dataclasses import dataclass
from io import StringIO
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml import YAML

from maglev_msgs_py import cdr, contract

from ..errors import BagError

if sys.version_info >= (3, 14):  # pragma: no cover
    from compression import zstd
else:
    from backports import zstd

#: parameter `topics` default: every topic under the namespace, plus /diagnostics and /clock
DEFAULT_TOPICS = (contract.NAMESPACE, contract.DIAGNOSTICS, contract.CLOCK)
COMPRESSIONS = ("none", "zstd")
#: depth of the recorder's subscriptions (qos.DATA's depth)
DEPTH = contract.QOS_PROFILES["data"][1]
_INFINITE_NS = 9_223_372_036_854_775_807  # RMW_DURATION_INFINITE, as rosbag2 writes it: sec 9223372036, nsec 854775807

# QoS kinds of the contract: name -> (history, depth, reliability, durability)
PROFILES = contract.QOS_PROFILES

#: Every topic of the contract: topic -> (type name, QoS kind of its publishers)
KNOWN_TOPICS: dict[str, tuple[str, str]] = {
    contract.CLOCK: ("rosgraph_msgs/msg/Clock", "clock"),
    contract.RAW: ("sensor_msgs/msg/JointState", "data"),
    contract.CONDITIONED: ("sensor_msgs/msg/JointState", "data"),
    contract.ESTIMATES: ("sensor_msgs/msg/JointState", "data"),
    contract.COMMAND: ("sensor_msgs/msg/JointState", "data"),
    contract.ACTIVE_LAW: ("std_msgs/msg/String", "latched"),
    contract.REFERENCE: ("trajectory_msgs/msg/JointTrajectory", "latched"),
    contract.CURRENTS: ("sensor_msgs/msg/JointState", "data"),
    contract.PLATE_STATE: ("sensor_msgs/msg/JointState", "data"),
    contract.FAULTS: ("std_msgs/msg/String", "latched"),
    contract.DRIVER: ("std_msgs/msg/String", "latched"),
    contract.EXPERIMENT: ("std_msgs/msg/String", "latched"),
    contract.DIAGNOSTICS: ("diagnostic_msgs/msg/DiagnosticArray", "diagnostics"),
}
#: The topics that carry one message per block (or per clock_every blocks: /clock), stamped with it: what a whole
#: bag has without a gap (maglev_bringup.results.completeness).
BLOCK_TOPICS = tuple(t for t, (_, kind) in KNOWN_TOPICS.items() if kind in ("data", "clock"))
#: custom_data key of metadata.yaml: the recorder's counts per block topic (BagWriter.blocks_summary)
BLOCKS_KEY = "maglev.blocks"


# ---------------------------------------------------------------- names and types


def default_bag_path(now: datetime.datetime | None = None) -> str:
    """bags/maglev_<date-time> (local time, to the second), relative to the working directory."""
    now = now or datetime.datetime.now()
    return f"bags/maglev_{now:%Y%m%d_%H%M%S}"


def check_topic_patterns(patterns: Sequence[str]) -> str | None:
    """None if `patterns` is a valid `topics` parameter, else the reason."""
    if not patterns:
        return "topics must list at least one topic or namespace"
    for p in patterns:
        if not p.startswith("/") or p != "/" and p.endswith("/") or "//" in p or " " in p:
            return f"topics: {p!r} is not an absolute topic name or namespace (like /maglev or /clock)"
    return None


def topic_selected(topic: str, patterns: Iterable[str]) -> bool:
    """True if `topic` is one of `patterns` or lies under one of them (a namespace such as /maglev)."""
    for p in patterns:
        if topic == p or p == "/" or topic.startswith(p + "/"):
            return True
    return False


def type_name(msg_class: Any) -> str:
    """'sensor_msgs/msg/JointState' for an rclpy message class (or instance)."""
    cls = msg_class if isinstance(msg_class, type) else type(msg_class)
    parts = cls.__module__.split(".")
    if len(parts) < 2 or parts[1] not in ("msg", "srv", "action"):
        raise BagError(f"{cls!r} is not a ROS message class")
    return f"{parts[0]}/{parts[1]}/{cls.__name__}"


def message_class(name: str):
    """The rclpy (rosidl Python) class of 'pkg/msg/Type' (also accepts 'pkg/Type')."""
    parts = name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3:
        raise BagError(f"{name!r} is not a message type name like pkg/msg/Type")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])
    except (ImportError, AttributeError):
        raise BagError(f"message type {name} is not installed") from None


_typestore = None


def typestore():
    """rosbags' typestore of ROS 2 Jazzy (common_interfaces and friends)."""
    global _typestore
    if _typestore is None:
        _typestore = get_typestore(Stores.ROS2_JAZZY)
    return _typestore


def known_type(name: str) -> bool:
    """True if rosbags knows the type's definition (needed to write its schema)."""
    return name in typestore().fielddefs


# ---------------------------------------------------------------- QoS


def _time(ns: int) -> "QosTime":
    ns = max(0, min(int(ns), _INFINITE_NS))
    return QosTime(*divmod(ns, contract.NS_PER_S))


def make_qos(history: str = "keep_last", depth: int = DEPTH, reliability: str = "reliable",
             durability: str = "volatile") -> "Qos":
    """A rosbags Qos (deadline, lifespan and lease infinite, liveliness automatic, as rosbag2 writes them)."""
    inf = _time(_INFINITE_NS)
    return Qos(QosHistory[history.upper()], int(depth), QosReliability[reliability.upper()],
               QosDurability[durability.upper()], inf, inf, QosLiveliness.AUTOMATIC, inf, False)


def profile_qos(kind: str) -> "Qos":
    """The contract's QoS kind ('data', 'latched', 'clock', 'diagnostics') as a rosbags Qos."""
    return make_qos(*PROFILES[kind])


def _duration_ns(value: Any) -> int:
    if value is None:
        return _INFINITE_NS
    ns = getattr(value, "nanoseconds", None)
    if ns is None:
        ns = value.sec * contract.NS_PER_S + value.nsec
    return _INFINITE_NS if ns <= 0 or ns >= _INFINITE_NS else int(ns)


def qos_from_profile(profile: Any) -> "Qos":
    """A rosbags Qos from an rclpy QoSProfile (e.g. TopicEndpointInfo.qos_profile of a publisher).

    Enum values are matched by name, so nothing of rclpy is imported. An unset
    (zero) duration is written as infinite and a system-default liveliness as
    automatic, as DDS applies them.
    """
    def enum(cls, value, default):
        name = getattr(value, "name", None)
        if name is not None and name.upper() in cls.__members__:
            return cls[name.upper()]
        try:
            return cls(int(value))  # rosbags' enums have rmw's values
        except (TypeError, ValueError):
            return cls[default]
    liveliness = enum(QosLiveliness, profile.liveliness, "AUTOMATIC")
    if liveliness == QosLiveliness.SYSTEM_DEFAULT:  # what a publisher with the default gets from DDS
        liveliness = QosLiveliness.AUTOMATIC
    return Qos(enum(QosHistory, profile.history, "KEEP_LAST"), int(profile.depth),
               enum(QosReliability, profile.reliability, "RELIABLE"),
               enum(QosDurability, profile.durability, "VOLATILE"),
               _time(_duration_ns(profile.deadline)), _time(_duration_ns(profile.lifespan)), liveliness,
               _time(_duration_ns(profile.liveliness_lease_duration)),
               bool(profile.avoid_ros_namespace_conventions))


def complete_offered(topic: str, offered: "Qos") -> "Qos":
    """Fill in history and depth, which DDS discovery does not carry (unknown, 0), from the contract.

    Only for a topic of the contract whose publisher matches the contract's
    reliability and durability; anything else is returned as discovered.
    """
    known = KNOWN_TOPICS.get(topic)
    if known is None or offered.depth or offered.history not in (QosHistory.UNKNOWN, QosHistory.SYSTEM_DEFAULT):
        return offered
    ref = profile_qos(known[1])
    if (offered.reliability, offered.durability) != (ref.reliability, ref.durability):
        return offered
    return offered._replace(history=ref.history, depth=ref.depth)


def subscription_qos(offered: Sequence["Qos"], depth: int = DEPTH) -> dict:
    """How the recorder subscribes to a topic whose publishers offer `offered` (rosbag2's adaptive rule).

    Reliable unless a publisher is best effort (a reliable reader does not match
    a best-effort writer); transient_local only if every publisher is (so a
    latched value reaches the recorder while volatile publishers still match).
    Returns {'history', 'depth', 'reliability', 'durability'} as lower-case names.
    """
    reliable = all(q.reliability != QosReliability.BEST_EFFORT for q in offered)
    latched = bool(offered) and all(q.durability == QosDurability.TRANSIENT_LOCAL for q in offered)
    return {"history": "keep_last", "depth": int(depth), "reliability": "reliable" if reliable else "best_effort",
            "durability": "transient_local" if latched else "volatile"}


def qos_yaml(profiles: Sequence["Qos"]) -> str:
    """offered_qos_profiles as rosbag2 (metadata version 9) writes them in MCAP channel metadata."""
    stream = StringIO()
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    yaml.dump(dump_qos_v9(list(profiles)), stream)
    return stream.getvalue().strip()


# ---------------------------------------------------------------- writing


class BagWriter:
    """A rosbag2 MCAP bag being written: connections made on demand, raw CDR in, per-topic counts.

    ``BagWriter(path, compression)`` refuses an existing `path` (BagError) and
    creates it. ``connect(topic, type, offered_qos)`` once per topic, then
    ``write(topic, t_ns, cdr_bytes)``; ``flush()`` puts every message written so
    far into the file as complete MCAP chunks (what survives a hard kill);
    ``close()`` writes the summary, footer and metadata.yaml (idempotent).
    """

    def __init__(self, path: str | Path, compression: str = "none"):
        self.path = Path(path)
        if compression not in COMPRESSIONS:
            raise BagError(f"compression must be one of {', '.join(COMPRESSIONS)}; got {compression!r}")
        if self.path.exists():
            raise BagError(f"bag {self.path} already exists: refusing to overwrite it (give another bag:=DIR)")
        self.compression = compression
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        if compression == "zstd":  # zstd-compressed MCAP chunks, as rosbag2's MCAP plugin writes them
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._writer.set_custom_data("maglev.recorder", "timestamps: receive time on the recorder's clock")
        self.blocks: dict[str, list] = {}  #: block topic -> [count, first stamp, newest stamp] as written, ns
        try:
            self._writer.open()
        except (WriterError, OSError) as exc:
            raise BagError(f"cannot create bag {self.path}: {exc}") from None
        self._connections: dict[str, Any] = {}
        self.types: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self.closed = False

    @property
    def mcap_path(self) -> Path:
        return self.path / f"{self.path.name}.mcap"

    def connected(self, topic: str) -> bool:
        return topic in self._connections

    def connect(self, topic: str, msgtype: str, offered: Sequence["Qos"]) -> None:
        """Add the topic's connection (type, definition, hash, publishers' QoS)."""
        if topic in self._connections:
            return
        if not known_type(msgtype):
            raise BagError(f"{topic}: type {msgtype} is not in the Jazzy typestore of rosbags")
        self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=typestore(),
                                                               offered_qos_profiles=list(offered))
        self.types[topic] = msgtype
        self.counts[topic] = 0

    def write(self, topic: str, t_ns: int, data: bytes) -> int | None:
        """Write one message (CDR bytes) at receive time `t_ns`; returns its stamp (ns) on a block topic
        (:data:`BLOCK_TOPICS`: counted for :meth:`blocks_summary`), else None."""
        self._writer.write(self._connections[topic], int(t_ns), data)
        self.counts[topic] += 1
        if topic not in BLOCK_TOPICS:
            return None
        stamp = cdr.leading_stamp(data)
        if stamp is None:
            return None
        seen = self.blocks.get(topic)
        if seen is None:
            self.blocks[topic] = [1, stamp, stamp]
        else:
            seen[0] += 1
            seen[2] = max(seen[2], stamp)
        return stamp

    def set_custom(self, key: str, value: str) -> None:
        """A custom_data entry of metadata.yaml (written at :meth:`close`)."""
        self._writer.set_custom_data(key, value)

    def blocks_summary(self, lost: dict | None = None) -> str:
        """What the recorder wrote of each block topic, as the JSON of custom_data ``maglev.blocks``:
        ``{topic: {"count", "first_ns", "last_ns", "lost"}}`` (lost: the samples DDS reported lost)."""
        lost = lost or {}
        return json.dumps({t: {"count": n, "first_ns": a, "last_ns": b, "lost": int(lost.get(t, 0))}
                           for t, (n, a, b) in sorted(self.blocks.items())}, sort_keys=True)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def flush(self) -> None:
        """Close the pending MCAP chunk (if any) and flush the file: messages so far survive a hard kill."""
        storage = self._writer.storage
        if storage is None:
            return
        chunk = getattr(storage, "chunk", None)
        if chunk is not None and chunk.bio.tell() and hasattr(storage, "close_chunk"):
            storage.close_chunk()
        bio = getattr(storage, "bio", None)
        if bio is not None:
            bio.flush()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._writer.close()


# ---------------------------------------------------------------- reading


def _check_bag_dir(path: Path) -> None:
    if not path.exists():
        raise BagError(f"no bag at {path}: the directory does not exist")
    if not path.is_dir():
        raise BagError(f"{path} is not a bag directory (a rosbag2 bag is a directory with metadata.yaml)")
    if not (path / "metadata.yaml").exists():
        if any(path.glob("*.mcap")):
            raise BagError(f"bag {path} was not closed (no metadata.yaml; recorder killed?): rebuild it with "
                           f"`maglev bag recover {path}`")
        raise BagError(f"no bag at {path}: metadata.yaml is missing")


def _open_reader(path: Path):
    _check_bag_dir(path)
    reader = Reader(path)
    try:
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises several kinds; one line says which bag
        text = " ".join(str(exc).split())
        raise BagError(f"cannot read bag {path}: {text}") from None
    return reader


def bag_info(path: str | Path) -> dict[str, tuple[str, int]]:
    """{topic: (type name, message count)} from the bag's metadata."""
    reader = _open_reader(Path(path))
    try:
        return {name: (t.msgtype, t.msgcount) for name, t in reader.topics.items()}
    finally:
        reader.close()


def bag_custom(path: str | Path) -> dict[str, str]:
    """The custom_data of the bag's metadata.yaml ({} when it has none)."""
    path = Path(path)
    _check_bag_dir(path)
    try:
        meta = YAML(typ="safe").load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    except Exception as exc:  # noqa: BLE001 - a damaged metadata.yaml: one line says which bag
        raise BagError(f"cannot read {path / 'metadata.yaml'}: {' '.join(str(exc).split())}") from None
    custom = meta.get("custom_data") if isinstance(meta, dict) else None
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}


def read_raw(path: str | Path, topics: Iterable[str]) -> Iterator[tuple[str, int, bytes]]:
    """(topic, timestamp_ns, CDR bytes) of every message of `topics` the bag has, in timestamp order (no
    deserialisation; topics the bag lacks are skipped)."""
    reader = _open_reader(Path(path))
    wanted = set(topics)

    def messages():
        try:
            connections = [c for c in reader.connections if c.topic in wanted]
            if connections:
                for conn, t_ns, data in reader.messages(connections=connections):
                    yield conn.topic, t_ns, bytes(data)
        finally:
            reader.close()
    return messages()


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, Any]]:
    """(topic, timestamp_ns, message) of every message of `topics` (default: all), in timestamp order.

    Messages are deserialised by rosbags with the Jazzy typestore (dataclasses
    whose arrays are numpy arrays). Raises BagError (one line) at once, not at
    the first iteration, for a missing or unfinished bag or absent topics.
    """
    path = Path(path)
    reader = _open_reader(path)
    try:
        wanted = None if topics is None else list(dict.fromkeys([topics] if isinstance(topics, str) else topics))
        if wanted is not None:
            missing = [t for t in wanted if t not in reader.topics]
            if missing:
                have = ", ".join(sorted(reader.topics)) or "none"
                raise BagError(f"bag {path} has no topic {', '.join(missing)} (it has: {have})")
        connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
        store = typestore()
        for c in connections:
            if c.msgtype not in store.fielddefs:
                raise BagError(f"bag {path}: type {c.msgtype} of {c.topic} is not in the Jazzy typestore")
    except BaseException:
        reader.close()
        raise

    def messages():
        try:
            for conn, t_ns, data in reader.messages(connections=connections):
                yield conn.topic, t_ns, store.deserialize_cdr(data, conn.msgtype)
        finally:
            reader.close()
    return messages()


# ---------------------------------------------------------------- recovery after a hard kill


@dataclass
class _Channel:
    topic: str
    schema_id: int
    encoding: str
    metadata: dict


def _mcap_records(data: bytes, start: int = 8) -> Iterator[tuple[int, memoryview]]:
    """(opcode, body) of each complete record from `start`; stops at the first truncated one."""
    view = memoryview(data)
    pos, end = start, len(data)
    while pos + 9 <= end:
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if pos + 9 + length > end:
            return
        yield op, view[pos + 9:pos + 9 + length]
        pos += 9 + length


def _string(body: memoryview, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", body, pos)
    return bytes(body[pos + 4:pos + 4 + n]).decode(), pos + 4 + n


def _string_map(body: memoryview, pos: int) -> tuple[dict, int]:
    (n,) = struct.unpack_from("<I", body, pos)
    pos += 4
    stop, out = pos + n, {}
    while pos < stop:
        k, pos = _string(body, pos)
        v, pos = _string(body, pos)
        out[k] = v
    return out, pos


def _scan_mcap(data: bytes, schemas: dict, channels: dict, messages: list) -> None:
    for op, body in _mcap_records(data):
        if op == 0x03:  # schema
            (sid,) = struct.unpack_from("<H", body, 0)
            name, pos = _string(body, 2)
            encoding, pos = _string(body, pos)
            (n,) = struct.unpack_from("<I", body, pos)
            schemas[sid] = (name, encoding, bytes(body[pos + 4:pos + 4 + n]).decode())
        elif op == 0x04:  # channel
            cid, sid = struct.unpack_from("<HH", body, 0)
            topic, pos = _string(body, 4)
            encoding, pos = _string(body, pos)
            meta, pos = _string_map(body, pos)
            channels[cid] = _Channel(topic, sid, encoding, meta)
        elif op == 0x05:  # message
            (cid,) = struct.unpack_from("<H", body, 0)
            (log_time,) = struct.unpack_from("<Q", body, 6)
            messages.append((cid, log_time, bytes(body[22:])))
        elif op == 0x06:  # chunk
            pos = 8 + 8 + 8 + 4
            compression, pos = _string(body, pos)
            (n,) = struct.unpack_from("<Q", body, pos)
            records = bytes(body[pos + 8:pos + 8 + n])
            if compression == "zstd":
                records = zstd.decompress(records)
            elif compression:
                raise BagError(f"unsupported MCAP chunk compression {compression!r}")
            _scan_mcap(b"\0" * 8 + records, schemas, channels, messages)
        elif op == 0x0F:  # data end: the rest is the summary
            return


def recover_bag(path: str | Path, out: str | Path | None = None) -> tuple[Path, int]:
    """Rebuild a closed bag from the MCAP file of a bag whose recorder was killed hard.

    Every message of a complete record (the recorder flushes complete chunks
    every flush_period) is kept; types, definitions and QoS come from the
    file's schema and channel records. Writes `out` (default ``<path>_recovered``)
    and returns (out, number of messages).
    """
    path = Path(path)
    files = sorted(path.glob("*.mcap")) if path.is_dir() else [path]
    if not files or not files[0].exists():
        raise BagError(f"no MCAP file in {path}")
    out = Path(out) if out is not None else path.with_name(path.name + "_recovered")
    if out.exists():
        raise BagError(f"{out} already exists: refusing to overwrite it")
    schemas: dict = {}
    channels: dict = {}
    messages: list = []
    for f in files:
        data = f.read_bytes()
        if data[:8] != b"\x89MCAP0\r\n":
            raise BagError(f"{f} is not an MCAP file")
        _scan_mcap(data, schemas, channels, messages)
    yaml = YAML(typ="safe")
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {}
        for cid, ch in sorted(channels.items()):
            name, encoding, text = schemas[ch.schema_id]
            qos_text = ch.metadata.get("offered_qos_profiles", "")
            offered = parse_qos(yaml.load(qos_text)) if qos_text.strip() else []
            store = typestore()
            conns[cid] = writer.add_connection(ch.topic, name, msgdef=text, rihs01=store.hash_rihs01(name)
                                               if name in store.fielddefs else "RIHS01_" + "0" * 64,
                                               serialization_format=ch.encoding, offered_qos_profiles=offered)
        for cid, t_ns, data in sorted(messages, key=lambda m: m[1]):
            if cid in conns:
                writer.write(conns[cid], t_ns, data)
    return out, len(messages)

"""sensor_msgs/JointState and rosgraph_msgs/Clock as CDR bytes, without rclpy message objects.

The data path publishes and takes serialized messages (``publish(bytes)``,
``create_subscription(..., raw=True)``): building a JointState in Python, and
rclpy converting it to C and serialising it (and the reverse on the other
side) costs more than the control law itself. A :class:`JointStateCodec`
knows the constant part of one message layout (the names, an empty frame_id,
the array sizes) and only packs the stamp and the doubles in between.

The bytes are what Fast DDS puts on the wire for the same message (XCDR1,
little endian, encapsulation CDR_LE), so every other subscriber (test nodes,
the recorder, Foxglove) receives ordinary JointState messages; padding bytes
are zero. Doubles are copied bit for bit. ``decode`` returns None for any
message that is not exactly the codec's layout (other names or order, a
frame_id, other sizes, foreign byte order): callers then deserialise the
message with rclpy and take their general (validating) path.
"""
from __future__ import annotations

import struct

import numpy as np

from .contract import NS_PER_S, flat_names, layout

_HEAD = b"\x00\x01\x00\x00"  # CDR_LE encapsulation, options 0
_STAMP = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_F64 = np.dtype("<f8")


def _pad(n: int, align: int) -> int:
    return -n % align


def _strings(values, offset: int) -> tuple[bytes, bytes]:
    """A sequence<string> at payload offset `offset` (4-aligned), with its padding to 4 after each string;
    and its mask (0xff where a byte is content, 0 where it is padding)."""
    out = bytearray(_U32.pack(len(values)))
    mask = bytearray(b"\xff" * 4)
    for s in values:
        b = s.encode("utf-8") + b"\x00"
        out += _U32.pack(len(b)) + b
        mask += b"\xff" * (4 + len(b))
        pad = _pad(offset + len(out), 4)
        out += b"\x00" * pad
        mask += b"\x00" * pad
    return bytes(out), bytes(mask)


class JointStateCodec:
    """CDR of a JointState with these `names`, frame_id "" and fixed array sizes.

    ``JointStateCodec.for_spec(spec)`` is the codec of a single-sample layout of the contract.
    """

    def __init__(self, names, n_position: int, n_velocity: int = 0, n_effort: int = 0):
        self.names = tuple(names)
        self.sizes = (int(n_position), int(n_velocity), int(n_effort))
        # payload (after the 4-byte encapsulation): stamp (8), frame_id "" (4 + 1 + 3 pad), names
        fixed = bytearray(_U32.pack(1) + b"\x00\x00\x00\x00")  # frame_id: length 1, NUL, padding
        mask = bytearray(b"\xff" * 5 + b"\x00" * 3)
        names_b, names_m = _strings(self.names, 8 + len(fixed))
        fixed += names_b
        mask += names_m
        p = 8 + len(fixed)
        # three sequences of doubles: count (4-aligned), then the doubles 8-aligned when there are any
        self._offsets = []  # payload offset of each sequence's doubles
        self._between = []  # (bytes, mask) from the end of one field to the doubles of the next
        for n in self.sizes:
            pad4 = _pad(p, 4)
            pre, pm = b"\x00" * pad4 + _U32.pack(n), b"\x00" * pad4 + b"\xff" * 4
            p += len(pre)
            if n:
                pad = _pad(p, 8)
                pre, pm = pre + b"\x00" * pad, pm + b"\x00" * pad
                p += pad
            self._between.append((pre, pm))
            self._offsets.append(p)
            p += 8 * n
        self.size = 4 + p  #: bytes of a message
        # everything after the stamp except the doubles: constant, compared under its mask
        self._p0 = bytes(fixed) + self._between[0][0]
        self._p1, self._p2 = self._between[1][0], self._between[2][0]
        spans = [(12, self._p0, bytes(mask) + self._between[0][1])]
        for k in (1, 2):
            start = 4 + self._offsets[k - 1] + 8 * self.sizes[k - 1]
            spans.append((start, *self._between[k]))
        # one integer compare per span: (bytes as int) & mask == expected; first the bytes as this codec writes
        # them (zero padding), compared in place (bytes.startswith at an offset: no slice)
        self._spans = [(a, a + len(b), int.from_bytes(m, "little"), int.from_bytes(b, "little"))
                       for a, b, m in spans]
        self._exact = tuple((bytes(b), a) for a, b, _ in spans)
        self._empty = np.zeros(0, dtype=_F64)
        self._empty.flags.writeable = False

    @classmethod
    def for_spec(cls, spec) -> "JointStateCodec":
        """The codec of the single-sample layout `spec` {key: length} (names: contract.flat_names)."""
        return cls(flat_names(spec), sum(spec.values()))

    def encode(self, stamp_ns: int, position: np.ndarray, velocity=None, effort=None) -> bytes:
        """The message's bytes; position (and velocity, effort) are float64 arrays of the codec's sizes."""
        stamp_ns = int(stamp_ns)
        parts = [_HEAD, _STAMP.pack(stamp_ns // NS_PER_S, stamp_ns % NS_PER_S), self._p0,
                 _f64_bytes(position, self.sizes[0])]
        if self.sizes[1] or self.sizes[2]:
            parts += [self._p1, _f64_bytes(velocity, self.sizes[1]), self._p2, _f64_bytes(effort, self.sizes[2])]
        else:
            parts += [self._p1, self._p2]
        return b"".join(parts)

    def decode(self, data: bytes):
        """(stamp ns, position, velocity, effort) as float64 arrays (read-only views of `data`), or
        None if the message is not exactly this layout (padding bytes may hold anything)."""
        if len(data) < self.size or not data.startswith(_HEAD):
            return None
        for want, a in self._exact:
            if not data.startswith(want, a):  # other padding bytes, or another layout: the masked compare says
                for a, b, mask, want in self._spans:
                    if int.from_bytes(data[a:b], "little") & mask != want:
                        return None
                break
        sec, nsec = _STAMP.unpack_from(data, 4)
        if nsec >= NS_PER_S:
            return None
        (n0, n1, n2), (o0, o1, o2) = self.sizes, self._offsets
        return (sec * NS_PER_S + nsec, np.frombuffer(data, _F64, n0, 4 + o0),
                np.frombuffer(data, _F64, n1, 4 + o1) if n1 else self._empty,
                np.frombuffer(data, _F64, n2, 4 + o2) if n2 else self._empty)


class ValuesCodec:
    """A JointState of named values laid out by a spec {key: length} (convert.values_to_msg's layout); with
    `n_velocity`, the same with that many doubles in velocity (read past: a per-sample block)."""

    def __init__(self, spec, n_velocity: int = 0):
        self.spec = dict(spec)
        self.codec = JointStateCodec(flat_names(self.spec), sum(self.spec.values()), n_velocity)
        self._slices = {k: (s.start if self.spec[k] == 1 else s) for k, s in layout(self.spec).items()}
        self._items = tuple((k, isinstance(s, int), s) for k, s in self._slices.items())

    def encode(self, stamp_ns: int, values) -> bytes:
        """The message's bytes; `values` is the flat float64 array in the layout's order."""
        return self.codec.encode(stamp_ns, values)

    def decode(self, data: bytes):
        """(stamp ns, {key: value or array}), or None if the message is not this layout. The arrays are views
        of one copy of the message's values (writable, shared with nothing else): one copy per message, not
        one per key."""
        fast = self.codec.decode(data)
        if fast is None:
            return None
        x = fast[1].copy()
        values = x.tolist()
        return fast[0], {k: (values[s] if scalar else x[s]) for k, scalar, s in self._items}


class SampledValuesCodec:
    """The values of a layout `spec` from its message held (an empty velocity) or with a per-sample block in
    velocity (contract.sample_rows: a multiple of `width` doubles, per-sample commands), whatever the block size.

    The velocity's length is read from the message (its count follows the position's doubles); the codec of each
    length met is made once.

    Parameters
    ----------
    spec : dict
        {key: length} of the single-sample layout.
    width : int
        Doubles per sample of the velocity block (contract.COMMAND_SAMPLE_WIDTH, CURRENTS_SAMPLE_WIDTH).
    """

    def __init__(self, spec, width: int):
        self.spec, self.width = dict(spec), int(width)
        self.held = ValuesCodec(self.spec)
        c = self.held.codec
        self._count_at = 4 + c._offsets[0] + 8 * c.sizes[0]  # the velocity's count (4-aligned after doubles)
        self._by_count: dict[int, ValuesCodec] = {}

    def decode(self, data: bytes):
        """(stamp ns, {key: value or array}) as :meth:`ValuesCodec.decode`, or None if the message is not this
        layout with an empty velocity or a whole number of samples in it."""
        out = self.held.decode(data)
        if out is not None or len(data) < self._count_at + 4:
            return out
        n = int.from_bytes(data[self._count_at:self._count_at + 4], "little")
        if n <= 0 or n % self.width or 8 * n > len(data):
            return None
        codec = self._by_count.get(n)
        if codec is None:
            codec = self._by_count[n] = ValuesCodec(self.spec, n_velocity=n)
        return codec.decode(data)


def _f64_bytes(values, n: int) -> bytes:
    a = np.ascontiguousarray(values, dtype=_F64)
    if a.size != n:
        raise ValueError(f"expected {n} values, got {a.size}")
    return a.tobytes()


def leading_stamp(data: bytes) -> int | None:
    """The stamp a message begins with, ns: header.stamp of a JointState or a Header, the time of a Clock.

    Parameters
    ----------
    data : bytes
        The message as CDR bytes (as a raw subscription delivers them).

    Returns
    -------
    int or None
        sec * 1e9 + nanosec of the first field, ns; None when the bytes are not little-endian CDR or too short.
    """
    if len(data) < 12 or data[:2] != _HEAD[:2]:
        return None
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return sec * NS_PER_S + nanosec


def clock_bytes(stamp_ns: int) -> bytes:
    """rosgraph_msgs/Clock at `stamp_ns` (sim time) as CDR."""
    stamp_ns = int(stamp_ns)
    return _HEAD + _STAMP.pack(stamp_ns // NS_PER_S, stamp_ns % NS_PER_S)


#: The label of a batch's one dimension (std_msgs/UInt8MultiArray): how its data is framed.
BATCH_LABEL = "messages: CDR, each after its uint32 LE length"
_BATCH_LABEL = BATCH_LABEL.encode("utf-8") + b"\x00"
# layout.dim: one MultiArrayDimension (label, then size = the messages, stride = the data's bytes), data_offset 0,
# the data's sequence<uint8> length: every field after the label's padding is 4-aligned
_BATCH_DIM = _U32.pack(1) + _U32.pack(len(_BATCH_LABEL)) + _BATCH_LABEL
_BATCH_DIM += b"\x00" * _pad(len(_BATCH_DIM), 4)
_BATCH_FIELDS = struct.Struct("<IIII")  # size, stride, data_offset, the data's length


def batch_bytes(messages) -> bytes:
    """Serialized messages as one std_msgs/UInt8MultiArray (CDR), each after its length (the decimated copies).

    Parameters
    ----------
    messages : sequence of bytes
        The messages, each as CDR bytes (as a raw publisher sends them).

    Returns
    -------
    bytes
        The batch: ``layout.dim`` one dimension labelled :data:`BATCH_LABEL` (size the number of messages, stride
        the data's length), ``data_offset`` 0, ``data`` every message after its uint32 little-endian length.
    """
    data = b"".join(_U32.pack(len(m)) + bytes(m) for m in messages)
    return _HEAD + _BATCH_DIM + _BATCH_FIELDS.pack(len(messages), len(data), 0, len(data)) + data


def split_batch(data: bytes) -> list[bytes] | None:
    """The messages of a :func:`batch_bytes` batch; None for bytes that are not such a batch.

    Parameters
    ----------
    data : bytes
        A std_msgs/UInt8MultiArray as CDR (a raw subscription's bytes).

    Returns
    -------
    list of bytes or None
        The messages in the order they were batched.
    """
    data = bytes(data)
    n0 = 4 + len(_BATCH_DIM)  # where the dimension's size starts
    named = 12 + len(_BATCH_LABEL)  # the label's padding is not compared (rclpy leaves it as it was)
    if len(data) < n0 + _BATCH_FIELDS.size or data[:4] != _HEAD or data[4:named] != _BATCH_DIM[:named - 4]:
        return None
    count, stride, offset, n = _BATCH_FIELDS.unpack_from(data, n0)
    body = memoryview(data)[n0 + _BATCH_FIELDS.size:]
    if offset or n != stride or not 0 <= len(body) - n < 4:  # at most a final padding after the data
        return None
    out, at = [], 0
    while at + 4 <= n:
        (k,) = _U32.unpack_from(body, at)
        if at + 4 + k > n:
            return None
        out.append(bytes(body[at + 4:at + 4 + k]))
        at += 4 + k
    return out if at == n and len(out) == count else None

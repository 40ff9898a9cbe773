"""The data path's CDR codec is JointState exactly as rclpy serialises it.

Nodes publish bytes built by maglev_msgs_py.cdr and take bytes with raw
subscriptions; every other subscriber (test nodes, the recorder, rosbags,
Foxglove) must see ordinary JointState messages, and any message that is not
the codec's exact layout must be refused (None) so the node takes its
general, validating path.
"""
import array

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from maglev_msgs_py import cdr, contract, convert

LAYOUTS = {
    "raw": (contract.RAW_NAMES, 32 * 4, 0, 0),
    "conditioned": (contract.CONDITIONED_NAMES, 32 * 7, 4, 1),
    "estimates": (tuple(convert.flat_names(contract.ESTIMATES_SPEC)), sum(contract.ESTIMATES_SPEC.values()), 0, 0),
    "currents": (tuple(convert.flat_names(contract.CURRENTS_SPEC)), sum(contract.CURRENTS_SPEC.values()), 0, 0),
    "odd names": (("a", "abcd", "e"), 3, 1, 2),
    "empty": ((), 0, 0, 0),
}


def rclpy_bytes(names, stamp, pos, vel, eff, frame_id=""):
    msg = JointState(name=list(names), position=array.array("d", pos), velocity=array.array("d", vel),
                     effort=array.array("d", eff))
    msg.header.stamp = convert.time_msg(stamp)
    msg.header.frame_id = frame_id
    return serialize_message(msg)


def arrays(rng, n0, n1, n2):
    return rng.standard_normal(n0), rng.standard_normal(n1), rng.standard_normal(n2)


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_encoded_bytes_are_a_joint_state_rclpy_reads_bit_for_bit(layout):
    names, *sizes = LAYOUTS[layout]
    codec = cdr.JointStateCodec(names, *sizes)
    pos, vel, eff = arrays(np.random.default_rng(1), *sizes)
    stamp = 1_234_567_890_123
    data = codec.encode(stamp, pos, vel, eff)
    assert len(data) == codec.size
    msg = deserialize_message(data, JointState)
    assert tuple(msg.name) == names and msg.header.frame_id == "" and convert.stamp_ns(msg) == stamp
    for got, want in ((msg.position, pos), (msg.velocity, vel), (msg.effort, eff)):
        assert bytes(memoryview(got)) == want.tobytes()


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_rclpy_serialised_messages_decode_to_the_same_values(layout):
    names, *sizes = LAYOUTS[layout]
    codec = cdr.JointStateCodec(names, *sizes)
    pos, vel, eff = arrays(np.random.default_rng(2), *sizes)
    stamp = 7 * 10**9 + 999_999_999
    decoded = codec.decode(rclpy_bytes(names, stamp, pos, vel, eff))
    assert decoded is not None
    assert decoded[0] == stamp
    for got, want in zip(decoded[1:], (pos, vel, eff)):
        assert got.tobytes() == want.tobytes()


@given(stamp=st.integers(0, 2**31 * 10**9 - 1),
       values=st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=20, max_size=20))
@settings(max_examples=200, deadline=None)
def test_any_stamp_and_any_doubles_round_trip(stamp, values):
    names, *sizes = LAYOUTS["currents"]
    codec = cdr.JointStateCodec(names, *sizes)
    pos = np.array(values)
    decoded = codec.decode(codec.encode(stamp, pos))
    assert decoded[0] == stamp and decoded[1].tobytes() == pos.tobytes()


@pytest.mark.parametrize("change", ["other names", "names reordered", "frame_id", "more positions",
                                    "fewer positions", "a velocity", "truncated", "big endian"])
def test_a_message_of_another_layout_is_refused(change):
    names, *sizes = LAYOUTS["conditioned"]
    codec = cdr.JointStateCodec(names, *sizes)
    pos, vel, eff = arrays(np.random.default_rng(3), *sizes)
    n2, frame = list(names), ""
    if change == "other names":
        n2[0] = "z1"
    elif change == "names reordered":
        n2 = n2[::-1]
    elif change == "frame_id":
        frame = "plate"
    elif change == "more positions":
        pos = np.append(pos, 1.0)
    elif change == "fewer positions":
        pos = pos[:-7]
    elif change == "a velocity":
        vel = np.append(vel, 0.0)
    data = rclpy_bytes(n2, 5, pos, vel, eff, frame)
    if change == "truncated":
        data = data[:-8]
    elif change == "big endian":
        data = b"\x00\x00" + data[2:]
    assert codec.decode(data) is None


def test_clock_bytes_are_a_rosgraph_clock():
    msg = deserialize_message(cdr.clock_bytes(5_000_000_123), Clock)
    assert (msg.clock.sec, msg.clock.nanosec) == (5, 123)


def test_a_block_of_another_block_size_is_refused_with_both_sizes():
    """The graph-wide M (contract.GRAPH_WIDE) is every node's: a block of another M is refused, with the reason."""
    msg = JointState()
    msg.name = list(contract.RAW_NAMES)
    msg.position = [0.002] * (16 * len(contract.RAW_NAMES))
    with pytest.raises(ValueError, match="block of 16 samples, expected 32: the nodes disagree on the graph-wide"):
        convert.msg_to_block(msg, contract.RAW_NAMES, 32)
    assert convert.msg_to_block(msg, contract.RAW_NAMES, 16)[1].shape == (16, len(contract.RAW_NAMES))


@pytest.mark.parametrize("spec,width", [(contract.command_spec("v"), contract.COMMAND_SAMPLE_WIDTH),
                                        (contract.CURRENTS_SPEC, contract.CURRENTS_SAMPLE_WIDTH)])
@pytest.mark.parametrize("M", [1, 7, 32, 96])
def test_the_values_of_a_per_sample_message_are_those_of_its_layout_at_any_block_size(spec, width, M):
    """SampledValuesCodec (the view's and the experiment runner's decoder): held or with M samples in velocity,
    the named values are rclpy's; a velocity that is not whole samples is not this layout."""
    n = sum(spec.values())
    values = np.linspace(-1.0, 1.0, n)
    codec = cdr.SampledValuesCodec(spec, width)
    names = convert.flat_names(spec)
    for n_vel in (0, width * M):  # rclpy's bytes of the message the nodes send
        got = codec.decode(rclpy_bytes(names, 10 ** 9 + 5, values, np.arange(float(n_vel)), []))
        assert got is not None and got[0] == 10 ** 9 + 5, n_vel
        for key, part in contract.layout(spec).items():
            np.testing.assert_array_equal(np.atleast_1d(got[1][key]), values[part], err_msg=key)
    assert codec.decode(rclpy_bytes(names, 10 ** 9, values, np.zeros(width * M + 1), [])) is None


def test_a_batch_is_a_uint8_multiarray_of_the_messages_and_splits_back():
    """The decimated copies' batch (cdr.batch_bytes) is an ordinary std_msgs/UInt8MultiArray: rclpy reads it, and
    what rclpy writes of the same message splits into the same messages; anything else is refused (None)."""
    from std_msgs.msg import MultiArrayDimension, UInt8MultiArray
    msgs = [rclpy_bytes(LAYOUTS["estimates"][0], 12_345 + k, np.arange(LAYOUTS["estimates"][1]) + k, [], [])
            for k in range(3)] + [cdr.clock_bytes(7)]
    batch = cdr.batch_bytes(msgs)
    got = deserialize_message(batch, UInt8MultiArray)
    assert [(d.label, d.size, d.stride) for d in got.layout.dim] == [(cdr.BATCH_LABEL, 4, len(got.data))]
    assert got.layout.data_offset == 0
    assert cdr.split_batch(batch) == msgs
    again = UInt8MultiArray(data=bytes(got.data))
    again.layout.dim = [MultiArrayDimension(label=cdr.BATCH_LABEL, size=4, stride=len(got.data))]
    assert cdr.split_batch(serialize_message(again)) == msgs  # rclpy's padding bytes are not compared
    assert cdr.split_batch(cdr.batch_bytes([])) == []
    for bad in (batch[:-1], batch + b"\x00" * 4, b"", msgs[0], serialize_message(UInt8MultiArray(data=b"abc"))):
        assert cdr.split_batch(bad) is None

"""The graph's contract for the command and currents messages with per-sample commands (controller.per_sample):
the single-sample layouts stay, and the block's M samples ride in JointState.velocity, sample-major, oldest first;
a block of another length is refused with the reason."""
import numpy as np
import pytest
from graph_harness import GraphProcess, TestNode, unique_domain_id
from sensor_msgs.msg import JointState

from maglev_control.allocation import Allocator
from maglev_control.laws import ControllerStage
from maglev_control.layout import EST_SIZE, MFC_Y, MFC_YD, MFC_YDD
from maglev_control.messages import (command_sample_values, command_values, currents_sample_values, currents_values,
                                     sample_applied, sample_currents)
from maglev_msgs_py import cdr, contract, convert, qos

M = 4


def _command(samples):
    est = np.zeros(EST_SIZE)
    est[MFC_Y:MFC_Y + 3] = 2.01e-3
    est[MFC_YD:MFC_YD + 3] = 1e-3
    est[MFC_YDD:MFC_YDD + 3] = 9.81
    stage = ControllerStage(law="mfc_v", predict_horizon=2e-3, predict_model=True, samples=samples)
    return stage.step_vector(1.0, np.full(3, 2e-3), est, 0.004, True)


def test_a_per_sample_command_carries_its_m_inputs_sample_major_in_velocity():
    cmd = _command(M)
    assert cmd.samples.shape == (M, 3)
    np.testing.assert_array_equal(cmd.values, cmd.samples[0])  # position's input is sample 0's
    spec = contract.command_spec("v")
    codec = cdr.JointStateCodec(contract.flat_names(spec), sum(spec.values()), contract.COMMAND_SAMPLE_WIDTH * M)
    flat = command_sample_values(cmd)
    data = codec.encode(123, command_values(cmd, np.full(4, 2e-3)), flat, flat[:0])
    stamp, position, velocity, _ = codec.decode(data)
    assert stamp == 123
    for n in range(M):  # ordering: velocity[n * 3 + c] is channel c's input for sample n, oldest first
        for c in range(3):
            assert velocity[n * 3 + c] == cmd.samples[n, c]
    # the single-sample layout is unchanged: every reader of the command message reads it as before
    assert contract.unpack(spec, contract.flat_names(spec), position)["v"].tolist() == cmd.values.tolist()
    np.testing.assert_array_equal(contract.sample_rows(velocity, contract.COMMAND_SAMPLE_WIDTH, M), cmd.samples)
    # the held command's codec does not take it (the nodes try the per-sample codec next)
    assert cdr.JointStateCodec.for_spec(spec).decode(data) is None


def test_a_held_command_has_no_samples():
    cmd = _command(1)
    assert cmd.samples is None and command_sample_values(cmd).size == 0
    assert contract.sample_rows([], contract.COMMAND_SAMPLE_WIDTH, M) is None


@pytest.mark.parametrize("n", [1, M - 1, M + 1])
def test_a_block_of_another_length_is_refused_with_the_reason(n):
    with pytest.raises(ValueError, match=f"command of {n:g} samples .* expected {M}"):
        contract.sample_rows(np.zeros(3 * n), contract.COMMAND_SAMPLE_WIDTH, M, "command")
    with pytest.raises(ValueError, match="values, 3 per sample"):
        contract.sample_rows(np.zeros(3 * M + 1), contract.COMMAND_SAMPLE_WIDTH, M, "command")
    with pytest.raises(ValueError, match="non-finite"):
        contract.sample_rows(np.full(3 * M, np.nan), contract.COMMAND_SAMPLE_WIDTH, M, "command")


def test_the_rclpy_message_carries_the_same_block():
    cmd = _command(M)
    msg = convert.values_to_msg(5, {"v": cmd.values, "h": np.full(4, 2e-3), "y_r": cmd.y_r, "y_hat": cmd.y_hat,
                                    "e_hat": cmd.e_hat, "f_hat": cmd.f_hat, "law": 1.0, "fallback": 0.0})
    msg.velocity = command_sample_values(cmd).tolist()
    np.testing.assert_array_equal(convert.msg_to_values(msg, contract.command_spec("v"))["v"], cmd.values)
    np.testing.assert_array_equal(contract.sample_rows(msg.velocity, contract.COMMAND_SAMPLE_WIDTH, M), cmd.samples)


def test_per_sample_currents_carry_each_samples_currents_and_applied_inputs():
    cmd = _command(M)
    alloc = Allocator().step("v", cmd.samples, np.full(4, 2e-3))
    assert alloc.currents_samples.shape == (M, 4) and alloc.applied_samples.shape == (M, 4, 3)
    np.testing.assert_array_equal(alloc.currents, alloc.currents_samples[-1])  # position's: the last sample's
    for n in range(M):  # each row is the allocation of its sample's input
        one = Allocator().step("v", cmd.samples[n], np.full(4, 2e-3))
        np.testing.assert_array_equal(alloc.currents_samples[n], one.currents)
        np.testing.assert_array_equal(alloc.applied_samples[n], one.applied)
    flat = currents_sample_values(alloc)
    codec = cdr.JointStateCodec(contract.flat_names(contract.CURRENTS_SPEC), sum(contract.CURRENTS_SPEC.values()),
                                contract.CURRENTS_SAMPLE_WIDTH * M)
    _, position, velocity, _ = codec.decode(codec.encode(7, currents_values(alloc), flat, flat[:0]))
    rows = contract.sample_rows(velocity, contract.CURRENTS_SAMPLE_WIDTH, M, "currents")
    np.testing.assert_array_equal(sample_currents(rows), alloc.currents_samples)
    np.testing.assert_array_equal(sample_applied(rows), alloc.applied_samples)
    np.testing.assert_array_equal(position[:4], alloc.currents)
    assert Allocator().step("v", cmd.values, np.full(4, 2e-3)).currents_samples is None
    with pytest.raises(ValueError, match="shape"):
        Allocator().step("v", np.zeros(4), np.full(4, 2e-3))


@pytest.mark.graph
def test_the_allocator_refuses_a_per_sample_command_of_another_length_in_one_line():
    """Through the graph: a command whose per-sample block is not the graph's M samples is refused by the allocator
    with one line that names both lengths; nothing is allocated from it."""
    dom = unique_domain_id()
    spec = contract.command_spec("v")
    with GraphProcess(mode="lockstep", overrides={"plate_sim.autostart": False, "controller.per_sample": True},
                      domain_id=dom) as graph, TestNode(dom) as t:
        graph.wait_ready(t, timeout=90)
        pub = t.publisher(contract.COMMAND, JointState, qos.DATA)
        msg = convert.values_to_msg(31_250, dict(zip(spec, [np.full(n, 2e-3) for n in spec.values()])))
        msg.velocity = [0.0] * (3 * 16)
        t.wait_for(lambda: pub.publish(msg) or "command of 16 samples" in "\n".join(graph.lines()), 60,
                   "the allocator's refusal")
        line = graph.wait_output("command of 16 samples (48 values, 3 per sample), expected 32", 5)
    assert "rejected command" in line and "block_size" in line, line

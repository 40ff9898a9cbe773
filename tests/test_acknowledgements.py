"""Lockstep back-pressure's acknowledgements (node_tools.Acknowledgements, contract.RECORDER_ACK, qos.ACKS).

Several holders (a recorder, the experiment's runner) write one topic. A reader of depth 1 keeps only the newest
of what arrived between two takes, so one holder's last acknowledgement could be lost under another's and the run
would wait for it for good (the suite's `the recorder had not written the run's last block` after 120 s). Each
holder therefore publishes again every contract.ACK_REPEAT_S, and the readers are deep.
"""
from __future__ import annotations

import pytest
from graph_harness import TestNode, unique_domain_id
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from maglev_msgs_py import contract, qos
from maglev_msgs_py.node_tools import Acknowledgements

pytestmark = pytest.mark.graph

TIMEOUT = 30.0  # generous: discovery on a busy machine


def _stamps(msgs, holder: str) -> list[int]:
    return [m.stamp.sec * contract.NS_PER_S + m.stamp.nanosec for m in list(msgs) if m.frame_id == holder]


def test_a_reader_that_missed_an_acknowledgement_has_it_again_and_a_deep_reader_has_every_holder():
    dom = unique_domain_id()
    with TestNode(dom, name="holder_a") as a, TestNode(dom, name="holder_b") as b, \
            TestNode(dom, name="reader") as r:
        acks_a, acks_b = Acknowledgements(a.node), Acknowledgements(b.node)
        deep = r.subscribe_collect(contract.RECORDER_ACK, Header, qos.ACKS)
        r.wait_for(lambda: r.node.count_publishers(contract.RECORDER_ACK) >= 2, TIMEOUT, "both holders matched")
        acks_b.advance(5 * contract.NS_PER_S)  # once
        for k in range(1, 301):  # a burst of the other holder's right after it
            acks_a.advance(k * 1_000_000)
        r.wait_for(lambda: 5 * contract.NS_PER_S in _stamps(deep, acks_b.name), TIMEOUT, "holder B's acknowledgement")
        r.wait_for(lambda: 300 * 1_000_000 in _stamps(deep, acks_a.name), TIMEOUT, "holder A's last acknowledgement")
        # a reader that was not there (volatile: nothing replayed) gets B's unchanged acknowledgement by its repeat
        late = r.subscribe_collect(contract.RECORDER_ACK, Header,
                                   QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                              reliability=ReliabilityPolicy.RELIABLE,
                                              durability=DurabilityPolicy.VOLATILE))
        r.wait_for(lambda: 5 * contract.NS_PER_S in _stamps(late, acks_b.name), TIMEOUT,
                   f"holder B's acknowledgement repeated (every {contract.ACK_REPEAT_S} s)")
        acks_a.advance(10)  # an older stamp is not sent
        assert acks_a.stamp == 300 * 1_000_000
        acks_a.close()
        acks_b.close()
        r.wait_for(lambda: r.node.count_publishers(contract.RECORDER_ACK) == 0, TIMEOUT, "the holders gone")

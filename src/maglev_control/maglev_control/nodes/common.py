"""Parameters, inputs and stream bookkeeping shared by the four control-side nodes."""
from __future__ import annotations

from maglev_msgs_py.contract import NS_PER_S
from maglev_msgs_py.node_tools import Inbox
from maglev_msgs_py.parameters import Param


def sampling_params() -> list[Param]:
    """fs and block_size: fixed for the life of the graph (a change would break the stream)."""
    return [Param("fs", 32000.0, "Sample rate f_s of the gap sensors, Hz.", (1000.0, 200000.0), read_only=True),
            Param("block_size", 32, "M: samples per message; the control period is M / f_s.", (1, 4096),
                  read_only=True)]


def inbox(node, what: str, fast, slow, deliver) -> Inbox:
    """An Inbox (node_tools) whose rejected messages are logged (at most once a second) and kept as
    ``node.last_error`` for the diagnostics."""
    def report(text: str) -> None:
        node.last_error = text
        node.get_logger().error(text, throttle_duration_sec=1.0)
    return Inbox(what, fast, slow, deliver, report)


class StreamCheck:
    """Detects lost, repeated and reordered blocks from their stamps (exactly M / f_s apart).

    It also keeps the node's answer to the newest block (`sent`): in lockstep the plate
    republishes a block whose command did not come back, and each node that has already
    answered that block sends its answer again (`resend`), so a message lost anywhere on
    the path is recovered by the first node that did not see it.
    """

    def __init__(self, fs: float, M: int):
        self.period = int(round(M * NS_PER_S / fs))
        self.last = None
        self.lost = self.repeated = self.reordered = self.resent = 0
        self.last_problem = ""
        self._answer = None  # (stamp, message) last published

    def publish(self, stamp: int, publisher, message) -> None:
        """Publish the answer to block `stamp` and remember it."""
        publisher.publish(message)
        self._answer = (stamp, message)

    def resend(self, stamp: int, publisher) -> bool:
        """A repeat of block `stamp`: publish its answer again if this node has one (True)."""
        if self._answer is None or self._answer[0] != stamp:
            return False
        publisher.publish(self._answer[1])
        self.resent += 1
        self.last_problem = f"repeated block t={stamp * 1e-9:.6f} s: answer sent again"
        return True

    def accept(self, stamp: int) -> bool:
        """True if the block is new and should be processed; counts what is wrong otherwise."""
        if self.last is None:
            self.last = stamp
            return True
        d = stamp - self.last
        if d == self.period:
            self.last = stamp
            return True
        if d == 0:
            self.repeated += 1
            self.last_problem = f"repeated block t={stamp * 1e-9:.6f} s ignored"
            return False
        if d < 0:
            self.reordered += 1
            self.last_problem = f"out-of-order block t={stamp * 1e-9:.6f} s ignored"
            return False
        self.lost += d // self.period - 1 if d % self.period == 0 else 1
        self.last_problem = f"{max(1, d // self.period - 1)} block(s) lost before t={stamp * 1e-9:.6f} s"
        self.last = stamp
        return True

    def values(self) -> dict:
        return {"lost_blocks": self.lost, "repeated_blocks": self.repeated, "reordered_blocks": self.reordered,
                "answers_resent": self.resent}

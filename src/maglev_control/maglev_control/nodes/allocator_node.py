"""The `allocator` node: the active law's input -> four current commands (maglev_control.allocation).

Obsolete commands (a backlog after a stall, maglev_control.stream) are dropped, not answered.
"""
from __future__ import annotations

import sys

import numpy as np
from sensor_msgs.msg import JointState

from maglev_msgs_py import cdr, contract, convert, qos
from maglev_msgs_py.node_tools import Diagnostics, decimated_copy, node_main
from maglev_msgs_py.parameters import Param, declare
from rclpy.node import Node

from maglev_common.params import config_from_params

from ..allocation import INPUT_KINDS, AllocatorConfig
from ..laws import LAWS
from ..messages import currents_sample_values, currents_values
from ..stages import make_allocator, sampling
from .common import BlockClock, StreamCheck, backlog_horizon, inbox, newest, sampling_params

_D = AllocatorConfig()
#: where a command's ``law`` sits among its values (contract.command_spec, the same for every input kind)
_LAW_AT = sum(n for key, n in list(contract.command_spec("v").items())[:list(contract.command_spec("v")).index("law")])
PARAMS = sampling_params() + [
    Param("h_min", _D.h_min, "Smallest air gap used for allocation, m (safety limit 0.8 mm).", (0.1e-3, 5.5e-3)),
    Param("h_max", _D.h_max, "Largest air gap used for allocation, m.", (0.5e-3, 10e-3)),
    Param("i_max", _D.i_max, "Largest coil current, A (hardware limit 8 A).", (0.0, 8.0)),
    Param("a", list(_D.a), "Weights a_1..a_3 of the F_d4 rule (18): three non-negative numbers summing to 1."),
    Param("w_mbc", list(_D.w_mbc), "Weights w_1..w_4 of the magnets in the allocation (11) of the MBC's input v: "
          "F = B^+ P v_0 + W B^T (B W B^T)^-1 P (v - v_0), W = diag(w), v_0 = -g (1, 1, 1) the hover's "
          "(m/s^2); four positive numbers, all equal: B^+ P (the paper's)."),
    Param("w_mfc_v", list(_D.w_mfc_v), "The same weights for MFC-v's input v (14); all equal: B^+ P."),
]


class AllocatorNode(Node):
    def __init__(self):
        super().__init__(contract.ALLOCATOR_NODE)
        self.params = declare(self, PARAMS, validate=self._validate, apply=self._apply)
        self.fs, self.M = sampling(self.params)
        self.stage = make_allocator(self.params)
        self.stage.warm()  # load the compiled kernels now, not at the first message
        self.time = BlockClock(self)  # sim time from the blocks' stamps in lockstep (no /clock wake-ups)
        self.lockstep = self.time.lockstep
        self.check = StreamCheck(self.fs, self.M, backlog_horizon(self.lockstep))
        self.saturated_steps = np.zeros(4, dtype=int)
        self.steps = 0
        self.last_error = ""
        # the data path travels as CDR bytes (maglev_msgs_py.cdr): no message objects on the way
        self.in_codecs = {k: cdr.JointStateCodec.for_spec(contract.command_spec(k)) for k in INPUT_KINDS}
        self.out_codec = cdr.JointStateCodec.for_spec(contract.CURRENTS_SPEC)
        # per-sample commands (the controller's per_sample): the same layouts, the block's samples in velocity
        self.sample_in_codecs = {k: cdr.JointStateCodec(contract.flat_names(contract.command_spec(k)),
                                                        sum(contract.command_spec(k).values()),
                                                        contract.COMMAND_SAMPLE_WIDTH * self.M) for k in INPUT_KINDS}
        self.sample_out_codec = cdr.JointStateCodec(contract.flat_names(contract.CURRENTS_SPEC),
                                                    sum(contract.CURRENTS_SPEC.values()),
                                                    contract.CURRENTS_SAMPLE_WIDTH * self.M)
        self._kind = INPUT_KINDS[0]  # the kind of the last command: tried first
        self.inbox = inbox(self, "command", self._fast, self._slow, self._command)
        self.pub = self.create_publisher(JointState, contract.CURRENTS, qos.DATA)
        self.check.copy = decimated_copy(self, contract.CURRENTS)
        self.create_subscription(JointState, contract.COMMAND, self.inbox, qos.data_path(self.lockstep), raw=True)
        self.diag = Diagnostics(self, self._status)

    @staticmethod
    def _validate(p: dict):
        config_from_params(AllocatorConfig, p)
        return None

    def _apply(self, p: dict, changed: set):
        self.params = p
        self.stage = make_allocator(p)
        self.get_logger().info("allocation limits: " + ", ".join(f"{k}={p[k]}" for k in sorted(changed)))

    def _fast(self, data: bytes):
        fast = self.in_codecs[self._kind].decode(data)  # the controller's exact layout, or None
        if fast is None:
            for kind, codec in (*self.in_codecs.items(), *self.sample_in_codecs.items()):
                fast = codec.decode(data)
                if fast is not None:
                    self._kind = kind
                    break
            else:
                return None
        x, samples = fast[1], fast[2]
        if samples.size:  # per-sample commands: the block's inputs (contract.COMMAND_SAMPLE_WIDTH)
            if not np.isfinite(samples).all():
                return None  # the general path says why
            return (fast[0], self._kind, samples.reshape(self.M, contract.COMMAND_SAMPLE_WIDTH).copy(), x[3:7].copy(),
                    x[_LAW_AT])
        return fast[0], self._kind, x[0:3].copy(), x[3:7].copy(), x[_LAW_AT]  # contract.command_spec order

    def _slow(self, msg: JointState):
        kind = msg.name[0][:-1] if msg.name else ""
        if kind not in INPUT_KINDS:
            raise ValueError(f"unknown input kind {kind!r}")
        v = convert.msg_to_values(msg, contract.command_spec(kind))
        samples = contract.sample_rows(msg.velocity, contract.COMMAND_SAMPLE_WIDTH, self.M, "command")
        return convert.stamp_ns(msg), kind, v[kind] if samples is None else samples, v["h"], v["law"][0]

    def _command(self, stamp: int, kind: str, values: np.ndarray, h: np.ndarray, law: float) -> None:
        self.time.advance(stamp)
        if not self.check.accept(stamp, newest(self)):
            self.check.resend(stamp, self.pub)
            return
        code = int(law) if np.isfinite(law) and 0 <= law < len(LAWS) else -1  # messages.law_code; -1: B^+ P
        alloc = self.stage.step(kind, values, h, code)
        if alloc.currents_samples is None:
            data = self.out_codec.encode(stamp, currents_values(alloc))
        else:  # per-sample commands: each sample's currents and applied inputs in velocity
            samples = currents_sample_values(alloc)
            data = self.sample_out_codec.encode(stamp, currents_values(alloc), samples, samples[:0])
        self.check.publish(stamp, self.pub, data)
        self.steps += 1
        self.saturated_steps += alloc.saturated

    def _status(self):
        values = {"steps": self.steps, "rejected_messages": self.inbox.rejected, **self.check.values(),
                  **{f"saturated_steps_i{j + 1}": int(n) for j, n in enumerate(self.saturated_steps)},
                  "i_max": self.params["i_max"], "a": list(self.params["a"]),
                  "w_mbc": list(self.params["w_mbc"]), "w_mfc_v": list(self.params["w_mfc_v"])}
        level = "warn" if self.inbox.rejected or self.check.dropped else "ok"
        msg = self.last_error or (self.check.last_problem if self.check.dropped else
                                  "saturating" if self.saturated_steps.any() else "allocating")
        return [convert.diagnostic_status("maglev/allocator", level, msg, values)]


main = node_main(AllocatorNode)


if __name__ == "__main__":
    sys.exit(main())

"""The `sensor` node: raw gap readings -> conditioned y and h (maglev_control.sensor).

Obsolete raw blocks (a backlog after a stall: maglev_control.stream) are dropped; the block after dropped
or missing ones restarts the conditioning from its own readings (``SensorConditioning.restart``).
"""
from __future__ import annotations

import sys

import numpy as np
from sensor_msgs.msg import JointState

from maglev_msgs_py import cdr, contract, convert, qos
from maglev_msgs_py.node_tools import Diagnostics, Throttled, node_main
from maglev_msgs_py.parameters import Param, declare
from rclpy.node import Node

from maglev_common.model import PlateModel
from maglev_common.params import config_from_params
from ..sensor import SensorConfig, plane_maps
from ..stages import make_sensor, sampling
from .common import BlockClock, StreamCheck, backlog_horizon, inbox, newest, sampling_params

_D = SensorConfig()
PARAMS = sampling_params() + [
    Param("notch_enabled", _D.notch_enabled, "Notch filter at the plate's bending mode on the raw readings."),
    Param("notch_frequency", _D.notch_frequency, "Notch centre frequency, rad/s (plate mode, Remark 9).",
          (10.0, 20000.0)),
    Param("notch_q", _D.notch_q, "Notch quality factor Q (bandwidth = frequency / Q).", (0.1, 100.0)),
    Param("sensors", list(_D.sensors), "The three sensors used for y and h (Remark 2), e.g. [1, 2, 3]."),
    Param("y_min", _D.y_min, "Smallest plausible raw reading, m; below it a sample is invalid.", (-0.01, 0.01)),
    Param("y_max", _D.y_max, "Largest plausible raw reading, m; above it a sample is invalid.", (0.0, 0.02)),
    Param("hold_limit", _D.hold_limit, "Consecutive invalid samples of a used sensor before it counts as failed "
          "(then the redundant sensor takes over, or the block is invalid).", (1, 100000)),
    Param("frozen_limit", _D.frozen_limit, "Samples a reading may stay bit-identical while another sensor's "
          "changes before it counts as frozen; 0: no frozen check.", (0, 10000000)),
    Param("redundancy", _D.redundancy, "Replace a failed used sensor by the fourth one (Remark 2)."),
]


class SensorNode(Node):
    def __init__(self):
        super().__init__(contract.SENSOR_NODE)
        self.params = declare(self, PARAMS, validate=self._validate, apply=self._apply)
        self.fs, self.M = sampling(self.params)
        self.stage = make_sensor(self.params)
        self.stage.warm(self.M)  # load the compiled kernels now, not at the first message
        self.time = BlockClock(self)  # sim time from the blocks' stamps in lockstep (no /clock wake-ups)
        self.lockstep = self.time.lockstep
        self.check = StreamCheck(self.fs, self.M, backlog_horizon(self.lockstep))
        self.invalid_total = np.zeros(4, dtype=int)
        self.last_error = ""
        self.last_raw = None
        # the data path travels as CDR bytes (maglev_msgs_py.cdr): no message objects on the way
        self.raw_codec = cdr.JointStateCodec(contract.RAW_NAMES, self.M * len(contract.RAW_NAMES))
        self.out_codec = cdr.JointStateCodec(contract.CONDITIONED_NAMES, self.M * len(contract.CONDITIONED_NAMES),
                                             len(contract.RAW_NAMES), 1)
        self.inbox = inbox(self, "raw message", self._fast, self._slow, self._process)
        self.pub = self.create_publisher(JointState, contract.CONDITIONED, qos.DATA)
        self.sub = self.create_subscription(JointState, contract.RAW, self.inbox, qos.data_path(self.lockstep),
                                            raw=True)
        self.diag = Diagnostics(self, self._status)
        self._warn_stream = Throttled(self.get_logger(), "warning")  # at every block while they last
        self._log_invalid = Throttled(self.get_logger(), "error")

    @staticmethod
    def _validate(p: dict):
        config_from_params(SensorConfig, p)
        plane_maps(PlateModel(), p["sensors"])
        if p["y_min"] >= p["y_max"]:
            return "y_min must be below y_max"
        return None

    def _apply(self, p: dict, changed: set):
        self.params = p
        stage = make_sensor(p)
        if self.last_raw is not None:
            stage.reset(self.last_raw)
        self.stage = stage
        self.get_logger().info(f"sensor conditioning rebuilt ({', '.join(sorted(changed))})")

    def _fast(self, data: bytes):
        got = self.raw_codec.decode(data)  # the plate's exact layout, or None
        return None if got is None else (got[0], got[1].reshape(self.M, len(contract.RAW_NAMES)))

    def _slow(self, msg: JointState):
        return convert.msg_to_block(msg, contract.RAW_NAMES, self.M)

    def _process(self, stamp: int, raw: np.ndarray):
        self.time.advance(stamp)
        if not self.check.accept(stamp, newest(self)):
            self.check.resend(stamp, self.pub)
            self._warn_stream(self.check.last_problem)
            return
        if self.check.gap:  # after dropped or missing blocks: the filters restart from this block's readings
            self.stage.restart()
        cond = self.stage.process_block(raw)
        out = self.out_codec.encode(stamp, np.hstack([cond.y, cond.h]), cond.invalid.astype(float),
                                    (1.0 if cond.valid else 0.0,))
        self.check.publish(stamp, self.pub, out)
        self.last_raw = raw[-1].copy()
        self.invalid_total += cond.invalid
        if cond.reason:
            self.last_error = cond.reason
            self._log_invalid(cond.reason)

    def _status(self):
        level = "ok"
        msg = "conditioning"
        if self.invalid_total.any() or self.inbox.rejected or self.check.lost or self.check.repeated or \
                self.check.dropped:
            level, msg = "warn", self.last_error or self.check.last_problem or "invalid samples"
        if self.stage.note:
            level, msg = "warn", self.stage.note
        values = {**self.check.values(), "rejected_messages": self.inbox.rejected,
                  **{f"invalid_samples_s{j + 1}": int(n) for j, n in enumerate(self.invalid_total)},
                  "sensors": list(self.stage.sensors), "notch": self.params["notch_enabled"]}
        return [convert.diagnostic_status("maglev/sensor", level, msg, values)]


main = node_main(SensorNode)


if __name__ == "__main__":
    sys.exit(main())

"""The `estimator` node: conditioned y + applied inputs -> estimates of every law (maglev_control.estimation).

Block k of conditioned samples saw the inputs the allocator computed at the
previous control instant (stamp t_k - M/f_s). In lockstep (use_sim_time) the
node pairs them by stamp, so it computes exactly what the in-process
simulator computes; in real-time mode it uses the latest applied inputs,
which is what the plate holds.
"""
from __future__ import annotations

import math
import sys
import time
from collections import deque

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from maglev_msgs_py import cdr, contract, convert, qos
from maglev_msgs_py.node_tools import Diagnostics, node_main, wall_timer
from maglev_msgs_py.parameters import Param, declare
from rclpy.node import Node

from ..estimation import EstimatorConfig
from ..params import config_from_params
from ..stages import make_estimator, sampling
from .common import StreamCheck, sampling_params

_D = EstimatorConfig()
PARAMS = sampling_params() + [
    Param("alpha", _D.alpha, "Differentiator alpha (weight exponent at the newest sample); min(alpha, beta) > 1.", (1.0001, 50.0)),
    Param("beta", _D.beta, "Differentiator beta (weight exponent at the oldest sample).", (1.0001, 50.0)),
    Param("N", _D.N, "Differentiator truncation order N of the Jacobi expansion.", (0, 10)),
    Param("wc", _D.wc, "Differentiator cutoff frequency, rad/s (used when T = 0).", (10.0, 20000.0)),
    Param("T", _D.T, "Differentiator window length, s (0: designed from wc).", (0.0, 1.0)),
    Param("theta_auto", True, "Use the toolbox default theta (0 for N = 0, largest Jacobi root otherwise)."),
    Param("theta", 0.0, "Differentiator theta in [-1, 1] (delay parameter), used when theta_auto is false.", (-1.0, 1.0)),
    Param("method", _D.method, "Discretisation rule of the differentiators.", choices=("midpoint", "trapezoidal", "simpson")),
    Param("observer_poles", list(_D.observer_poles), "MBC observer error-dynamics eigenvalues, 1/s (three, negative)."),
    Param("observer_lowpass_wc", _D.observer_lowpass_wc, "Cutoff of the observer's extra low-pass filters, rad/s.", (10.0, 20000.0)),
    Param("pair_timeout", 1.0, "Wall s to wait for the applied inputs of a block before using the latest ones.", (0.01, 60.0)),
]


def stage_params(p: dict) -> dict:
    q = dict(p)
    q["theta"] = float("nan") if p["theta_auto"] else p["theta"]
    q["observer_poles"] = tuple(p["observer_poles"])
    return q


class EstimatorNode(Node):
    def __init__(self):
        super().__init__(contract.ESTIMATOR_NODE)
        self.params = declare(self, PARAMS, validate=self._validate, apply=self._apply)
        self.fs, self.M = sampling(self.params)
        self.stage = make_estimator(stage_params(self.params))
        self.stage.warm(self.M)  # load the compiled kernels now, not at the first message
        self.lockstep = bool(self.get_parameter("use_sim_time").value)
        self.check = StreamCheck(self.fs, self.M)
        self.pending: deque = deque()
        self.applied: dict[int, np.ndarray] = {}
        self.latest_applied = np.zeros((4, 3))
        self.first = True
        self.waiting_since = None
        self.pair_timeouts = self.rejected = 0
        self.currents_lost = False  # pairing timed out and no currents since: do not wait per block
        self.last_error = ""
        # the data path travels as CDR bytes (maglev_msgs_py.cdr): no message objects on the way
        self.cond_codec = cdr.JointStateCodec(contract.CONDITIONED_NAMES, self.M * len(contract.CONDITIONED_NAMES),
                                              len(contract.RAW_NAMES), 1)
        self.currents_codec = cdr.JointStateCodec(convert.flat_names(contract.CURRENTS_SPEC),
                                                  sum(contract.CURRENTS_SPEC.values()))
        self.out_codec = cdr.JointStateCodec(convert.flat_names(contract.ESTIMATES_SPEC),
                                             sum(contract.ESTIMATES_SPEC.values()))
        self._applied_at = sum(n for k, n in contract.CURRENTS_SPEC.items() if not k.startswith("applied_"))
        self.pub = self.create_publisher(JointState, contract.ESTIMATES, qos.DATA)
        self.create_subscription(JointState, contract.CONDITIONED, self._on_conditioned_bytes, qos.DATA, raw=True)
        self.create_subscription(JointState, contract.CURRENTS, self._on_currents_bytes, qos.DATA, raw=True)
        self.driver_state = "armed"
        self.create_subscription(String, contract.DRIVER, self._on_driver, qos.LATCHED)
        self.timer = wall_timer(self, 0.05, self._check_wait)
        self.diag = Diagnostics(self, self._status)
        self.get_logger().info(self._design_text())

    def _design_text(self) -> str:
        d = self.stage.differentiator
        return (f"differentiator alpha={d.diff.alpha:g} beta={d.diff.beta:g} N={d.diff.N} n_s={d.n_samples} "
                f"T={d.diff.T * 1e3:.4f} ms wc={d.diff.cutoff_frequency:.1f} rad/s delay={d.delay * 1e3:.4f} ms "
                f"({d.method}); observer poles {list(self.stage.config.observer_poles)}")

    @staticmethod
    def _validate(p: dict):
        q = stage_params(p)
        if len(q["observer_poles"]) != 3 or any(x >= 0 for x in q["observer_poles"]):
            return "observer_poles must be three negative numbers, 1/s"
        config_from_params(EstimatorConfig, q).differentiator(float(p["fs"]))  # raises with the reason
        return None

    def _apply(self, p: dict, changed: set):
        self.params = p
        rebuilt = self.stage.reconfigure(config_from_params(EstimatorConfig, stage_params(p)))
        if rebuilt:
            self.get_logger().info("rebuilt " + " and ".join(rebuilt) + ": " + self._design_text())

    def _on_driver(self, msg: String):
        """The plate's current driver re-armed after a trip: the inputs applied meanwhile were not the commanded
        ones (the coils carried no current), so start again as at the first block (plate at rest, no input)."""
        state = msg.data.split(":")[0]
        if state == "armed" and self.driver_state != "armed":
            self.first = True
            self.stage.restart()
            self.get_logger().info("current driver re-armed: estimators restart from the next block")
        self.driver_state = state

    def _on_conditioned_bytes(self, data: bytes):
        fast = self.cond_codec.decode(data)
        if fast is None:  # not the sensor's exact layout: the general, validating path
            self._on_conditioned(cdr.joint_state(data))
            return
        stamp, pos, _, effort = fast
        self._conditioned(stamp, pos.reshape(self.M, len(contract.CONDITIONED_NAMES)).copy(), effort[0] > 0.5)

    def _on_conditioned(self, msg: JointState):
        try:
            stamp, block = convert.msg_to_block(msg, contract.CONDITIONED_NAMES, self.M)
        except ValueError as exc:
            self.rejected += 1
            self.last_error = f"rejected conditioned message: {exc}"
            self.get_logger().error(self.last_error, throttle_duration_sec=1.0)
            return
        self._conditioned(stamp, block, len(msg.effort) == 0 or msg.effort[0] > 0.5)

    def _conditioned(self, stamp: int, block: np.ndarray, valid) -> None:
        if not self.check.accept(stamp):
            self.check.resend(stamp, self.pub)
            self.get_logger().warn(self.check.last_problem, throttle_duration_sec=1.0)
            return
        self.pending.append((stamp, block[:, :3], block[-1, 3:], bool(valid)))
        self._drain()

    def _on_currents_bytes(self, data: bytes):
        fast = self.currents_codec.decode(data)
        if fast is None:
            self._on_currents(cdr.joint_state(data))
            return
        self._currents(fast[0], fast[1][self._applied_at:].reshape(4, 3).copy())

    def _on_currents(self, msg: JointState):
        try:
            v = convert.msg_to_values(msg, contract.CURRENTS_SPEC)
        except ValueError as exc:
            self.rejected += 1
            self.last_error = f"rejected currents message: {exc}"
            return
        applied = np.stack([v["applied_v"], v["applied_F"], v["applied_u"], v["applied_i"]])
        self._currents(convert.stamp_ns(msg), applied)

    def _currents(self, stamp: int, applied: np.ndarray) -> None:
        if not np.all(np.isfinite(applied)):
            self.rejected += 1
            self.last_error = "rejected currents message with non-finite applied inputs"
            return
        self.applied[stamp] = applied
        self.latest_applied = applied
        self.currents_lost = False
        self._drain()

    def _drain(self, force: bool = False):
        while self.pending:
            stamp, y, h, valid = self.pending[0]
            if self.first:
                applied = np.zeros((4, 3))
            elif self.lockstep:
                prev = stamp - self.check.period
                if prev in self.applied:
                    applied = self.applied.pop(prev)
                elif force or self.currents_lost:
                    # waited pair_timeout once: do not wait again for every queued block until currents return
                    applied = self.latest_applied
                    self.pair_timeouts += 1
                    self.currents_lost = True
                    self.last_error = f"applied inputs for t={prev * 1e-9:.6f} s never arrived; used the latest"
                    self.get_logger().error(self.last_error, throttle_duration_sec=1.0)
                else:
                    if self.waiting_since is None:
                        self.waiting_since = time.monotonic()
                    return
            else:
                applied = self.latest_applied
            self.pending.popleft()
            self.waiting_since = None
            force = False
            self.first = False
            est = self.stage.process_block(y, applied, stamp * 1e-9, valid, "" if valid else "sensor block invalid")
            # contract.ESTIMATES_SPEC order
            out = np.concatenate([est.y, h, est.mfc_y, est.mfc_yd, est.mfc_ydd, est.g_s.reshape(-1), est.mbc_y,
                                  est.mbc_yd, est.mbc_eta, (est.delay, float(est.valid))])
            self.check.publish(stamp, self.pub, self.out_codec.encode(stamp, out))
            if len(self.applied) > 4:
                for old in [s for s in self.applied if s < stamp - 4 * self.check.period]:
                    del self.applied[old]

    def _check_wait(self):
        if self.waiting_since is not None and time.monotonic() - self.waiting_since > self.params["pair_timeout"]:
            self._drain(force=True)

    def _status(self):
        d = self.stage.differentiator
        problems = self.pair_timeouts or self.rejected or self.check.lost or self.check.repeated
        values = {**self.check.values(), "pair_timeouts": self.pair_timeouts, "rejected_messages": self.rejected,
                  "n_samples": d.n_samples, "delay_ms": round(d.delay * 1e3, 6),
                  "wc_rad_s": round(d.diff.cutoff_frequency, 3), "method": d.method,
                  "mode": "lockstep" if self.lockstep else "realtime"}
        return [convert.diagnostic_status("maglev/estimator", "warn" if problems else "ok",
                                          self.last_error or self.check.last_problem or "estimating", values)]


main = node_main(EstimatorNode)


if __name__ == "__main__":
    sys.exit(main())

"""The `estimator` node: conditioned y + applied inputs -> estimates of every law (maglev_control.estimation).

Block k of conditioned samples saw the inputs the allocator computed at the
previous control instant; maglev_control.pairing pairs them (by stamp in
lockstep, use_sim_time: exactly what the in-process simulator computes; the
latest in real time). After the current driver re-arms the estimators restart
as at the first block after it (maglev_control.liftoff). Obsolete blocks (a backlog
after a stall, maglev_control.stream), also those that became obsolete while they
waited for their inputs, are dropped; the block after dropped or missing ones
restarts the estimators from its measurements.
"""
from __future__ import annotations

import sys
import time

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from maglev_msgs_py import cdr, contract, convert, qos
from maglev_msgs_py.node_tools import Diagnostics, Throttled, decimated_copy, node_main, wall_timer
from maglev_msgs_py.parameters import Param, declare
from rclpy.node import Node

from maglev_common.params import config_from_params

from ..estimation import EstimatorConfig
from ..liftoff import BEFORE_REARM, RESTART, DriverWatch
from ..messages import applied_inputs, estimates_values, sample_applied
from ..pairing import InputPairing
from ..stages import check_estimator, estimator_params, make_estimator, sampling
from .common import BlockClock, StreamCheck, backlog_horizon, inbox, newest, sampling_params

_D = EstimatorConfig()
PARAMS = sampling_params() + [
    Param("alpha", _D.alpha, "Differentiator alpha (weight exponent at the newest sample); min(alpha, beta) > 1.",
          (1.0001, 50.0)),
    Param("beta", _D.beta, "Differentiator beta (weight exponent at the oldest sample).", (1.0001, 50.0)),
    Param("N", _D.N, "Differentiator truncation order N of the Jacobi expansion.", (0, 10)),
    Param("wc", _D.wc, "Differentiator cutoff frequency, rad/s (used when T = 0).", (10.0, 20000.0)),
    Param("T", _D.T, "Differentiator window length, s (0: designed from wc).", (0.0, 1.0)),
    Param("theta_auto", True, "Use the toolbox default theta (0 for N = 0, largest Jacobi root otherwise)."),
    Param("theta", 0.0, "Differentiator theta in [-1, 1] (delay parameter), used when theta_auto is false.",
          (-1.0, 1.0)),
    Param("method", _D.method, "Discretisation rule of the differentiators.",
          choices=("midpoint", "trapezoidal", "simpson")),
    Param("observer_poles", list(_D.observer_poles), "MBC observer error-dynamics eigenvalues, 1/s (three, negative)."),
    Param("observer_lowpass_wc", _D.observer_lowpass_wc, "Cutoff of the observer's extra low-pass filters, rad/s.",
          (10.0, 20000.0)),
    Param("pair_timeout", 1.0, "Wall s to wait for the applied inputs of a block before using the latest ones.",
          (0.01, 60.0)),
]



class EstimatorNode(Node):
    def __init__(self):
        super().__init__(contract.ESTIMATOR_NODE)
        self.params = declare(self, PARAMS, validate=self._validate, apply=self._apply)
        self.fs, self.M = sampling(self.params)
        self.stage = make_estimator(self.params)
        self.stage.warm(self.M)  # load the compiled kernels now, not at the first message
        self.time = BlockClock(self)  # sim time from the blocks' stamps in lockstep (no /clock wake-ups)
        self.lockstep = self.time.lockstep
        self.check = StreamCheck(self.fs, self.M, backlog_horizon(self.lockstep))
        self.pairing = InputPairing(self.check.period, self.lockstep)
        self.driver = DriverWatch()
        self.waiting_since = None
        self.last_error = ""
        # the data path travels as CDR bytes (maglev_msgs_py.cdr): no message objects on the way
        self.cond_codec = cdr.JointStateCodec(contract.CONDITIONED_NAMES, self.M * len(contract.CONDITIONED_NAMES),
                                              len(contract.RAW_NAMES), 1)
        self.currents_codec = cdr.JointStateCodec.for_spec(contract.CURRENTS_SPEC)
        # per-sample commands (the controller's per_sample): each sample's applied inputs in velocity (contract)
        self.sample_currents_codec = cdr.JointStateCodec(contract.flat_names(contract.CURRENTS_SPEC),
                                                         sum(contract.CURRENTS_SPEC.values()),
                                                         contract.CURRENTS_SAMPLE_WIDTH * self.M)
        self.out_codec = cdr.JointStateCodec.for_spec(contract.ESTIMATES_SPEC)
        self.cond_in = inbox(self, "conditioned message", self._fast_conditioned, self._slow_conditioned,
                             self._conditioned)
        self.currents_in = inbox(self, "currents message", self._fast_currents, self._slow_currents,
                                 self._currents)
        self.pub = self.create_publisher(JointState, contract.ESTIMATES, qos.DATA)
        self.check.copy = decimated_copy(self, contract.ESTIMATES)
        data = qos.data_path(self.lockstep)
        self.create_subscription(JointState, contract.CONDITIONED, self.cond_in, data, raw=True)
        self.create_subscription(JointState, contract.CURRENTS, self.currents_in, data, raw=True)
        self.create_subscription(String, contract.DRIVER, self._on_driver, qos.LATCHED)
        self.timer = wall_timer(self, 0.05, self._check_wait)
        self.diag = Diagnostics(self, self._status)
        self._warn_stream = Throttled(self.get_logger(), "warning")  # at every block while they last
        self._log_problem = Throttled(self.get_logger(), "error")
        self.get_logger().info(self._design_text())

    def _design_text(self) -> str:
        d = self.stage.differentiator
        return (f"differentiator alpha={d.diff.alpha:g} beta={d.diff.beta:g} N={d.diff.N} n_s={d.n_samples} "
                f"T={d.diff.T * 1e3:.4f} ms wc={d.diff.cutoff_frequency:.1f} rad/s delay={d.delay * 1e3:.4f} ms "
                f"({d.method}); observer poles {list(self.stage.config.observer_poles)}")

    @staticmethod
    def _validate(p: dict):
        check_estimator(p)  # raises with the reason
        return None

    def _apply(self, p: dict, changed: set):
        self.params = p
        rebuilt = self.stage.reconfigure(config_from_params(EstimatorConfig, estimator_params(p)))
        if rebuilt:
            self.get_logger().info("rebuilt " + " and ".join(rebuilt) + ": " + self._design_text())

    def _on_driver(self, msg: String):
        if self.driver.rearmed(msg.data, newest(self)):
            after = self.driver.restart_after
            if after is None:  # heard late: they restarted at a block after it already
                self.get_logger().info("current driver re-armed; the estimators restarted after it already")
                return
            self._drop_queued(after + 1, "from before the re-arm")
            self.get_logger().info(f"current driver re-armed: estimators restart at the first block after "
                                   f"t={after * 1e-9:.6f} s")

    # -- conditioned blocks
    def _fast_conditioned(self, data: bytes):
        got = self.cond_codec.decode(data)  # the sensor's exact layout, or None
        if got is None:
            return None
        stamp, pos, _, effort = got
        return stamp, pos.reshape(self.M, len(contract.CONDITIONED_NAMES)).copy(), effort[0] > 0.5

    def _slow_conditioned(self, msg: JointState):
        stamp, block = convert.msg_to_block(msg, contract.CONDITIONED_NAMES, self.M)
        return stamp, block, len(msg.effort) == 0 or msg.effort[0] > 0.5

    def _conditioned(self, stamp: int, block: np.ndarray, valid) -> None:
        self.time.advance(stamp)
        if not self.check.accept(stamp, newest(self)):
            self.check.resend(stamp, self.pub)
            self._warn_stream(self.check.last_problem)
            return
        gate = self.driver.gate(stamp)
        if gate == BEFORE_REARM:
            self.check.drop(stamp, "from before the re-arm")
            return
        if gate == RESTART:  # the first block after a re-arm: it saw no input (maglev_control.liftoff)
            self.pairing.restart()
        self.pairing.add_block(stamp, (block[:, :3], block[-1, 3:], bool(valid), gate == RESTART or self.check.gap))
        self._drain()

    # -- applied inputs
    def _fast_currents(self, data: bytes):
        got = self.currents_codec.decode(data)  # the allocator's exact layout, or None
        if got is not None:
            applied = applied_inputs(got[1])
        else:  # per-sample commands: the applied inputs of each sample, (M, 4, 3)
            got = self.sample_currents_codec.decode(data)
            if got is None:
                return None
            applied = sample_applied(got[2].reshape(self.M, contract.CURRENTS_SAMPLE_WIDTH))
        return (got[0], applied.copy()) if np.isfinite(applied).all() else None  # the general path says why

    def _slow_currents(self, msg: JointState):
        v = convert.msg_to_values(msg, contract.CURRENTS_SPEC)
        applied = np.stack([v["applied_v"], v["applied_F"], v["applied_u"], v["applied_i"]])
        if not np.all(np.isfinite(applied)):
            raise ValueError("non-finite applied inputs")
        rows = contract.sample_rows(msg.velocity, contract.CURRENTS_SAMPLE_WIDTH, self.M, "currents")
        return convert.stamp_ns(msg), applied if rows is None else sample_applied(rows)

    def _currents(self, stamp: int, applied: np.ndarray) -> None:
        self.time.advance(stamp)
        if self.pairing.lost:
            self.get_logger().info(f"applied inputs arrive again (t={stamp * 1e-9:.6f} s)")
        self.pairing.add_applied(stamp, applied)
        self._drain()

    # -- estimates
    def _drop_queued(self, before: int, why: str) -> bool:
        """Drop the queued blocks stamped before `before` (ns); the block after them restarts the estimators."""
        dropped = self.pairing.drop(before)
        if not dropped:
            return False
        queued = self.pairing.blocks
        self.check.drop(dropped[-1], why, len(dropped), gap=not queued)
        if queued:
            stamp, (y, h, valid, _) = queued[0]
            queued[0] = (stamp, (y, h, valid, True))
        return True

    def _drain(self, force: bool = False):
        processed = False
        if self.check.horizon_ns is not None:  # blocks that became obsolete while they waited for their inputs
            processed = self._drop_queued(newest(self) - self.check.horizon_ns, "obsolete while waiting for its inputs")
        for stamp, (y, h, valid, restart), applied, problem in self.pairing.ready(force):
            processed = True
            if restart:  # after a re-arm or a gap: the estimators start from this block's measurements
                self.stage.restart()
                self.driver.restarted(stamp)
            if problem:
                self.last_error = problem
                self._log_problem(problem)
            est = self.stage.process_block(y, applied, stamp * 1e-9, valid, "" if valid else "sensor block invalid")
            self.check.publish(stamp, self.pub, self.out_codec.encode(stamp, estimates_values(est, h)))
        if not self.pairing.waiting:
            self.waiting_since = None
        elif processed or self.waiting_since is None:
            self.waiting_since = time.monotonic()

    def _check_wait(self):
        if self.waiting_since is not None and time.monotonic() - self.waiting_since > self.params["pair_timeout"]:
            self._drain(force=True)

    def _status(self):
        d = self.stage.differentiator
        rejected = self.cond_in.rejected + self.currents_in.rejected
        problems = self.pairing.timeouts or rejected or self.check.lost or self.check.repeated or self.check.dropped
        values = {**self.check.values(), "pair_timeouts": self.pairing.timeouts, "rejected_messages": rejected,
                  "n_samples": d.n_samples, "delay_ms": round(d.delay * 1e3, 6),
                  "wc_rad_s": round(d.diff.cutoff_frequency, 3), "method": d.method,
                  "mode": "lockstep" if self.lockstep else "realtime"}
        return [convert.diagnostic_status("maglev/estimator", "warn" if problems else "ok",
                                          self.last_error or self.check.last_problem or "estimating", values)]


main = node_main(EstimatorNode)


if __name__ == "__main__":
    sys.exit(main())

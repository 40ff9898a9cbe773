"""The `controller` node: controller selection (maglev_control.laws.ControllerStage).

`law` switches live: rclpy runs parameter and subscription callbacks one at a
time, so a switch lands between two control steps, atomically. Gains are
live-tunable; an integer literal for a double gain is accepted. The reference
is the default lift-off (maglev_control.liftoff) until one arrives, and a new
lift-off from the gaps measured in the first block after the current driver
re-arms, or (lockstep) after a gap in the stream: the plate stepped on without this
controller, so it landed. After a stretch of invalid or stale estimates that left the plate far from its
reference (at a magnet, or fallen), the stage takes it back: no current until it rests, then the lift-off
(liftoff.Regain; ``regain_error``, ``regain_drop_time``), and leaves it on its screws until a re-arm once that
fails ``regain_give_up`` times running. A graph that falls behind its control period lands the plate gently
(liftoff.KeepUp; ``late_periods``, ``landing_time``). Obsolete estimates (a backlog after a stall,
maglev_control.stream) and those from before a re-arm are dropped, not answered.
"""
from __future__ import annotations

import sys

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from maglev_msgs_py import cdr, contract, convert, qos
from maglev_msgs_py.node_tools import Diagnostics, Throttled, decimated_copy, node_main
from maglev_msgs_py.parameters import Param, declare
from rclpy.node import Node

from maglev_common.params import config_from_params

from ..allocation import INPUT_KINDS
from ..laws import LAW_SPECS, MAX_AGE, Gains, law_table, shadow_notes
from ..liftoff import (BEFORE_REARM, KEEP_UP_WINDOW_S, LATE_PERIODS, REGAIN_WINDOW_S, REST_GAP, RESTART,
                       DriverWatch, KeepUp, LiftOff, Regain)
from ..messages import command_sample_values, command_values, estimates_from_values, law_code
from ..stages import command_samples, keep_up, make_controller, predict_horizon, regain, sampling
from ..trajectory import Trajectory
from .common import BlockClock, StreamCheck, backlog_horizon, inbox, newest, sampling_params

_L = LiftOff()
_K = KeepUp()
_R = Regain()


def law_params(specs=LAW_SPECS) -> list[Param]:
    """The parameters a table of laws gives the node: ``law``, ``fallback`` and one per gain (laws.law_table).

    Parameters
    ----------
    specs : sequence of laws.LawSpec, optional
        The laws; default laws.LAW_SPECS.

    Returns
    -------
    list of Param
        ``law`` and ``fallback`` (choices: the laws' names), then kp, kd and each law's input gain (its
        default, "meaning, unit." as the description, its range).
    """
    table = law_table(specs)
    laws = ", ".join(f"{s.name} {s.equation}" for s in specs)
    return ([Param("law", table.names[0], f"Active control law: {laws}.", choices=table.names),
             Param("fallback", table.names[0], "Law that takes over in the same step when the active law's output "
                   "is not finite.", choices=table.names)]
            + [Param(g.name, g.default, f"{g.meaning}, {g.unit}.", (g.low, g.high)) for g in table.gains])


_LAW_PARAMS = law_params()
PARAMS = sampling_params() + _LAW_PARAMS[:2] + [
    Param("max_age", MAX_AGE, "Estimates older than this when they arrive (node clock: sim time in lockstep, wall "
          "time in real time) are stale: that step commands the landing (no current), as for invalid "
          "estimates; s, 0: no check.", (0.0, 10.0)),
] + _LAW_PARAMS[2:] + [
    Param("reference_delay", False, "Delay the reference by the differentiator delay (Fig. 11)."),
    Param("predict_horizon", 0.0, "Prediction horizon tau of the laws, s: each law acts on its error e and rate e' "
          "predicted tau ahead, to second order (e + e' tau + e'' tau^2/2 with the differentiators' y'' and the "
          "reference's y_r''); a time, the same at every block_size (the hold's mean delay is block_size/(2 fs)); "
          "0: the paper's laws (25).", (0.0, 0.02)),
    Param("predict_model", False, "Predict with each law's own ultra-local model y'' = f_hat + b u and the command "
          "already sent, held over the horizon (for the MBC: g + eta_hat + v), instead of the differentiators' "
          "delayed y''; false: the differentiators' y'' (with predict_horizon 0 no prediction at all)."),
    Param("per_sample", False, "Per-sample commands (option 2b of issue 22): each command carries block_size "
          "inputs, one per sample of the coming block, each on the state predicted for its sample with the law's "
          "own model (the samples' horizons centred on predict_horizon); the allocator and the plate apply them "
          "sample by sample. False: one input held over the block."),
    Param("hover_gap", _L.hover_gap, "Hover gap of the default lift-off reference (and of the lift-off after a "
          "re-arm), m.", (0.8e-3, REST_GAP)),
    Param("liftoff_time", _L.duration, "Duration of the default lift-off from the rest gap (and after a re-arm), s.",
          (0.1, 60.0)),
    Param("late_periods", LATE_PERIODS, f"A step whose estimates are older than this many control periods "
          f"block_size/fs (node clock) is late: in real time its command reaches the plate after the plate's next "
          f"block. When more than {_K.late_fraction:.0%} of the steps of the last {KEEP_UP_WINDOW_S:g} s (at least "
          f"{_K.window}) are late the graph cannot keep up and the plate lands gently (a descent to the screws in "
          "landing_time, then no current, until a re-arm); periods, 0: no watch. In lockstep the age is 0.",
          (0.0, 1000.0)),
    Param("landing_time", _K.landing_time, "Duration of that gentle landing's descent from the measured gaps to "
          "the screws, s.", (0.05, 60.0)),
    Param("regain_error", _R.error, "When the estimates come back after a stretch of invalid or stale ones with a "
          "gap farther than this from its reference, the plate is taken back: no current for regain_drop_time (it "
          "comes to rest on its screws), then the lift-off (hover_gap, liftoff_time) from there; m, 0: off.",
          (0.0, 0.01)),
    Param("regain_drop_time", _R.drop_time, "Duration of that drop before the lift-off, s.", (0.05, 10.0)),
    Param("regain_give_up", _R.give_up, f"At the regain_give_up-th drop within {REGAIN_WINDOW_S:g} s the plate is "
          "not taken back again: it stays on its screws (no current) until a re-arm, and the log and /diagnostics "
          "say why (a loop that cannot hold the plate would drop and lift off for ever); drops, 0: never.",
          (0, 1000)),
]
GAINS = tuple(p.name for p in _LAW_PARAMS[2:])  #: the gain parameters: the fields of laws.Gains


class ControllerNode(Node):
    def __init__(self):
        super().__init__(contract.CONTROLLER_NODE)
        self.params = declare(self, PARAMS, validate=self._validate, apply=self._apply)
        self.fs, self.M = sampling(self.params)
        self.stage = make_controller(self.params)
        self.stage.warm()  # load the compiled kernels now, not at the first message
        self.driver = DriverWatch()
        self.time = BlockClock(self)  # sim time from the blocks' stamps in lockstep (no /clock wake-ups)
        self.lockstep = self.time.lockstep
        self.check = StreamCheck(self.fs, self.M, backlog_horizon(self.lockstep))
        self.t_last, self.y_last = 0.0, None  # the last control instant (s) and its measurement (m)
        self.fallbacks = 0
        self.last_error = ""
        self.keep_up_reason = ""
        self.shown_law = None
        # the data path travels as CDR bytes (maglev_msgs_py.cdr): no message objects on the way
        self.in_codec = cdr.ValuesCodec(contract.ESTIMATES_SPEC)
        self.out_codecs = {k: cdr.JointStateCodec.for_spec(contract.command_spec(k)) for k in INPUT_KINDS}
        # per-sample commands (per_sample): the same layout and the block's M inputs in velocity (contract)
        self.sample_codecs = {k: cdr.JointStateCodec(contract.flat_names(contract.command_spec(k)),
                                                     sum(contract.command_spec(k).values()),
                                                     contract.COMMAND_SAMPLE_WIDTH * self.M) for k in INPUT_KINDS}
        self.inbox = inbox(self, "estimates", self.in_codec.decode, self._slow, self._estimates)
        self.pub = self.create_publisher(JointState, contract.COMMAND, qos.DATA)
        self.check.copy = decimated_copy(self, contract.COMMAND)
        self.law_pub = self.create_publisher(String, contract.ACTIVE_LAW, qos.LATCHED)
        self.create_subscription(JointState, contract.ESTIMATES, self.inbox, qos.data_path(self.lockstep), raw=True)
        self.create_subscription(JointTrajectory, contract.REFERENCE, self._on_reference, qos.REFERENCE)
        self.create_subscription(String, contract.DRIVER, self._on_driver, qos.LATCHED)
        self.diag = Diagnostics(self, self._status)
        self._warn_fallback = Throttled(self.get_logger(), "warning")  # at every step while it lasts
        self._show_law(self.stage.law)

    @property
    def liftoff(self) -> LiftOff:
        """The lift-off after a re-arm, and after a regain's drop: one object, the stage's."""
        return self.stage.regain.liftoff

    def _on_driver(self, msg: String):
        if self.driver.rearmed(msg.data, newest(self)):
            after = self.driver.restart_after
            self.get_logger().info(f"current driver re-armed: lift-off to {self.liftoff.hover_gap * 1e3:g} mm from "
                                   + ("the block it lifted off from already (heard late)" if after is None else
                                      f"the first block after t={after * 1e-9:.6f} s"))

    def _lift_off(self, y0: np.ndarray, t0: float) -> None:
        """The re-arm's lift-off, from the gaps y0 (3,) measured at t0 (s)."""
        self.stage.set_reference(self.liftoff.reference(y0, t0))
        self.get_logger().info(f"lift-off from {np.round(y0 * 1e3, 3)} mm at t={t0:.3f} s to "
                               f"{self.liftoff.hover_gap * 1e3:g} mm")

    @staticmethod
    def _validate(p: dict):
        config_from_params(Gains, p)
        return None

    def _apply(self, p: dict, changed: set):
        self.params = p
        if "law" in changed:
            old = self.stage.law
            self.stage.set_law(p["law"])
            self.get_logger().info(f"law switched {old} -> {p['law']} at t={self.t_last:.4f} s")
            self._show_law(p["law"])
        if changed & set(GAINS):
            self.stage.set_gains(**{k: p[k] for k in GAINS})
            self.get_logger().info("gains: " + ", ".join(f"{k}={p[k]:g}" for k in sorted(changed & set(GAINS))))
            for line in shadow_notes(p, changed):
                self.get_logger().info(line)
        if "reference_delay" in changed:
            self.stage.reference_delay = bool(p["reference_delay"])
        if "predict_horizon" in changed:
            self.stage.predict_horizon = predict_horizon(p)
        if "predict_model" in changed:
            self.stage.predict_model = bool(p["predict_model"])
        if "per_sample" in changed:
            self.stage.samples = command_samples(p)
        if "fallback" in changed:
            self.stage.set_fallback(p["fallback"])
        if "max_age" in changed:
            self.stage.max_age = float(p["max_age"])
        if changed & {"late_periods", "landing_time"}:  # a landing under way goes on until a re-arm
            new, keep = keep_up(p), self.stage.keep_up
            keep.late_age, keep.landing_time = new.late_age, new.landing_time
        if changed & {"regain_error", "regain_drop_time", "regain_give_up"}:  # a drop under way goes on
            new, back = regain(p), self.stage.regain
            back.error, back.drop_time, back.give_up = new.error, new.drop_time, new.give_up
        if changed & {"hover_gap", "liftoff_time"}:
            self.stage.regain.liftoff = LiftOff.from_params(p)
            self.get_logger().info("lift-off changed: it applies at the next re-arm or regain (the reference in use "
                                   "stays)")

    def _show_law(self, text: str):
        if text != self.shown_law:
            self.shown_law = text
            self.law_pub.publish(String(data=text))

    def _on_reference(self, msg: JointTrajectory):
        try:
            t, pos, vel, acc = convert.msg_to_trajectory(msg)
            t0 = convert.stamp_ns(msg) * 1e-9
            if t0 == 0.0:  # ROS convention: a zero stamp means "start now"
                t0 = self.t_last
            self.stage.set_reference(Trajectory(t + t0, pos, vel, acc))
        except ValueError as exc:
            self.inbox.rejected += 1
            self.last_error = f"rejected reference: {exc}"
            self.get_logger().error(self.last_error)
            return
        self.get_logger().info(f"new reference: {len(t)} waypoints from t={t0 + t[0]:.3f} s to {t0 + t[-1]:.3f} s")

    @staticmethod
    def _slow(msg: JointState):
        return convert.stamp_ns(msg), convert.msg_to_values(msg, contract.ESTIMATES_SPEC)

    def _estimates(self, stamp: int, v: dict) -> None:
        self.time.advance(stamp)
        now = newest(self)
        if not self.check.accept(stamp, now):
            self.check.resend(stamp, self.pub)
            return
        gate = self.driver.gate(stamp)
        if gate == BEFORE_REARM:
            self.check.drop(stamp, "from before the re-arm")
            return
        t = stamp * 1e-9
        if gate == RESTART or (self.check.gap and self.lockstep):
            # the first block after a re-arm, or (lockstep) after blocks the plate stepped without this
            # controller (it landed meanwhile): lift off from what this block measured
            if gate != RESTART:
                self.driver.restarted(stamp)
            self.stage.keep_up.clear()
            self.stage.regain.clear()
            self._lift_off(np.array(v["y"], dtype=float), t)
        landing, drops = self.stage.keep_up.state, self.stage.regain.count
        self.t_last, self.y_last = t, v["y"]
        cmd = self.stage.step(estimates_from_values(t, v), now * 1e-9)
        samples = command_sample_values(cmd)
        try:  # contract.command_spec order; per-sample commands: the block's inputs in velocity
            if samples.size:
                data = self.sample_codecs[cmd.kind].encode(stamp, command_values(cmd, v["h"]), samples, samples[:0])
            else:
                data = self.out_codecs[cmd.kind].encode(stamp, command_values(cmd, v["h"]))
        except (KeyError, ValueError):  # an unexpected kind or size: the general path names what it got
            data = convert.values_to_msg(stamp, {cmd.kind: cmd.values, "h": v["h"], "y_r": cmd.y_r,
                                                 "y_hat": cmd.y_hat, "e_hat": cmd.e_hat, "f_hat": cmd.f_hat,
                                                 "law": law_code(cmd.law), "fallback": float(cmd.fallback)})
            data.velocity = samples.tolist()
        self.check.publish(stamp, self.pub, data)
        if self.stage.keep_up.state != landing:  # the gentle landing began or ended here
            self.keep_up_reason = self.last_error = self.stage.keep_up.reason
            self.get_logger().error(self.keep_up_reason)
        if self.stage.regain.count != drops:  # a drop began here: the plate is taken back
            self.last_error = self.stage.regain.reason
            self.get_logger().error(self.last_error)
        if self.stage.keep_up.state == KeepUp.DESCENDING:
            self._show_law(f"{self.stage.law} (landing: the graph cannot keep up)")
            return
        if cmd.fallback:
            self.fallbacks += 1
            self.last_error = cmd.reason
            self._warn_fallback(f"{cmd.law} took over from {self.stage.law}: {cmd.reason}", key=cmd.causes)
        self._show_law(self.stage.law if not cmd.fallback else f"{cmd.law} (fallback from {self.stage.law})")

    def _status(self):
        keep = self.stage.keep_up
        values = {"law": self.stage.law, "fallback_law": self.params["fallback"], "fallback_steps": self.fallbacks,
                  "stale_steps": self.stage.stale_steps,
                  "rejected_messages": self.inbox.rejected, "t": round(self.t_last, 6), **self.check.values(),
                  "keep_up": keep.state, "regain": self.stage.regain.state, "regains": self.stage.regain.count,
                  **{k: self.params[k] for k in GAINS}}
        level = "warn" if self.fallbacks or self.inbox.rejected else "ok"
        message = self.last_error or f"law {self.stage.law} active"
        if keep.state != KeepUp.FLYING:  # the gentle landing: why, as long as it lasts
            level, message = ("error" if keep.state == KeepUp.LANDED else "warn"), keep.reason
        elif self.stage.regain.state == Regain.GIVEN_UP:  # on the screws until a re-arm: why
            level, message = "error", self.stage.regain.reason
        return [convert.diagnostic_status("maglev/controller", level, message, values)]


main = node_main(ControllerNode)


if __name__ == "__main__":
    sys.exit(main())

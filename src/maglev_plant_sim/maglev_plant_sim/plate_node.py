"""The `plate_sim` node (/maglev/plate_sim): one simulated plate stage (maglev_plant_sim.plate).

Data path::

    /maglev/plate/raw            <- block of M raw readings s1..s4 (m), stamp = newest sample
    /clock (lockstep)            <- that stamp, after the block (every clock_every-th block; default 1),
                                    published only while it has a subscriber (the tools: the graph's
                                    nodes take sim time from the blocks' stamps, node_tools.BlockClock)
    /maglev/plate/state          <- truth after the block: coil1..4 (A), gap1..4 (m), same stamp,
                                    published only while it has a subscriber
    /maglev/allocator/currents   -> i1..i4 (A) answering a block (its stamp copied)
    /maglev/recorder/written     -> lockstep: how far a recorder of the run has written (back-pressure)
    /maglev/plate/faults         <- JSON list of active and scheduled faults (latched)
    /diagnostics                 <- one status "maglev/plate_sim"

The plate is built with :func:`maglev_plant_sim.factory.make_plate` from the
node's parameters, exactly as the in-process simulator builds it, and block k
is ``plate.step_block(currents answering block k-1, M)`` starting with zeros,
as :class:`maglev_bringup.offline.simulation.ClosedLoop` calls it. The state message
carries what ClosedLoop logs after a step (``plate.currents``, ``plate.gaps``):
the state at the end of the block, i.e. at the next sample instant.

When it steps (the start, the lockstep and real-time protocols, the landing
after a lost peer and ``~/rearm``) is a :class:`maglev_plant_sim.stepper.Stepper` (lockstep or real time);
/clock follows a block in lockstep (every ``clock_every``-th). The start waits,
on wall timers, until every data-path topic has a publisher and a subscriber.

Faults: parameters ``faults.<kind>.{channel,value,at,delay,duration}`` hold the
settings; the service ``inject_<kind>`` schedules one fault from them
(:func:`maglev_plant_sim.faults.from_settings`); ``clear_faults`` removes all
of them. Times are sim time (s since sample 0) in both modes.
"""
from __future__ import annotations

import json
import sys
import time

import numpy as np
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger

from maglev_common.params import sampling
from maglev_msgs_py import cdr, contract, convert, qos
from maglev_msgs_py.node_tools import BlockClock, Diagnostics, Inbox, Throttled, decimated_copy, node_main, wall_timer
from maglev_msgs_py.parameters import Param, declare, graph_wide_params

from .driver import ARMED, CurrentDriver, DriverConfig
from .factory import make_plate, truth_parameters
from .faults import KIND_SPEC, NO_VALUE, format_time, from_settings
from .stepper import MAX_TIMEOUTS, State, format_stamp, make_stepper
from .truth import TruthParameters

MODES = ("lockstep", "realtime")
#: Topics that must have a publisher and a subscriber before block 0 is published.
DATA_PATH = (contract.RAW, contract.CONDITIONED, contract.ESTIMATES, contract.COMMAND, contract.CURRENTS)
#: Wall seconds a WARN/ERROR event stays visible on /diagnostics.
HOLD_S = 2.5


def _truth_params() -> list[Param]:
    return [Param(f"truth.{name}", default, TruthParameters.doc(name) + " Fixed for the life of the node.",
                  read_only=True) for name, default in TruthParameters().to_dict().items()]


def _fault_params() -> list[Param]:
    out = []
    for kind in contract.FAULT_KINDS:
        spec = KIND_SPEC[kind]
        p = f"faults.{kind}."
        out += [
            Param(p + "channel", 1, f"{spec.target.capitalize()} number 1..4 the {kind} fault acts on.", (1, 4)),
            Param(p + "value", spec.default, spec.doc, spec.range),
            Param(p + "at", -1.0, "Sim time the fault starts, s; < 0: not used (start = now + delay).",
                  (-1.0, 1e6)),
            Param(p + "delay", 0.0, "Delay from the injection to the start when at < 0, sim s.", (0.0, 1e6)),
            Param(p + "duration", 0.0, "Duration of the fault, sim s; 0: until cleared.", (0.0, 1e6)),
        ]
    return out


PARAMS = graph_wide_params() + [
    Param("seed", 0, "Seed of the sensor noise generator. Fixed (the run must be reproducible).",
          (0, 2 ** 62), read_only=True),
    Param("substeps", 1, "RK4 integration sub-steps per sample period. Fixed.", (1, 1000), read_only=True),
    Param("mode", "lockstep", "lockstep: the plate is the clock and waits for every command; realtime: "
          "a wall timer steps one block per M/f_s. Fixed.", read_only=True, choices=MODES),
    Param("autostart", True, "Start stepping by itself once the graph is connected; false: wait for "
          "the ~/start service."),
    Param("stop_at", 0.0, "Stop stepping once the newest sample reaches this sim time, s; 0: never.",
          (0.0, 1e9)),
    Param("clock_every", 1, "Lockstep: /clock carries the stamp of every clock_every-th block (blocks 0, N, 2N, "
          "...), right after the block, while /clock has a subscriber (the tools: a recorder, ros2 topic echo, rqt; "
          "the graph's nodes take sim time from the blocks' stamps). 1: every block. N > 1 wakes those "
          "subscribers less often, but their sim time then advances in steps of N M / f_s: a tool's now(), "
          "and a recorder's receive times, may lag a block's stamp by up to N blocks.", (1, 1000)),
    Param("lockstep_timeout", 2.0, "Wall seconds to wait for the command answering a block before it is "
          "republished (lockstep).", (0.01, 3600.0)),
    Param("driver.timeout", DriverConfig.timeout, "Current driver watchdog: sim seconds without a current "
          "command (real-time mode) before the currents ramp to zero, s. In lockstep the driver trips after "
          f"{MAX_TIMEOUTS} lockstep timeouts instead.", (0.001, 10.0)),
    Param("driver.ramp_time", DriverConfig.ramp_time, "Current driver: time of the linear ramp from the last "
          "command to zero current once it trips, sim s. Re-arm with the ~/rearm service.", (0.001, 10.0)),
] + _truth_params() + _fault_params()


class PlateSimNode(Node):
    def __init__(self):
        super().__init__(contract.PLATE_NODE, namespace=contract.NAMESPACE)
        self._warn = Throttled(self.get_logger(), "warning")  # a late or bad command may come at every block
        self.params = p = declare(self, PARAMS, validate=self._validate, apply=self._apply)
        self.fs, self.M = sampling(p)
        self.mode = p["mode"]
        self.time = BlockClock(self)  # its own sim time from the blocks it steps, not from its own /clock
        self.plate = make_plate(p)
        self.plate.warm(self.M)  # load the compiled kernels now, not at the first block
        self.driver = CurrentDriver(DriverConfig(p["driver.timeout"], p["driver.ramp_time"]))
        self.stepper = st = make_stepper(self.plate, self.driver, self.fs, self.M, self.mode == "lockstep", self)
        st.stop_at, st.lockstep_timeout = p["stop_at"], p["lockstep_timeout"]
        self._driver_shown = None
        self._win = (time.monotonic(), 0)  # window of the rate estimate
        self._rate = (0.0, 0.0)
        self._events: dict[str, tuple[float, str]] = {}
        self._diag_at = 0.0
        self._misses_prev = 0
        self._last_msgs = None  # (clock, raw, state) of the last block, for republishing
        self._faults_key = None

        self.raw_pub = self.create_publisher(JointState, contract.RAW, qos.DATA)
        self.state_pub = self.create_publisher(JointState, contract.PLATE_STATE, qos.DATA)
        self.state_copy = decimated_copy(self, contract.PLATE_STATE)
        self.faults_pub = self.create_publisher(String, contract.FAULTS, qos.LATCHED)
        self.clock_pub = (self.create_publisher(Clock, contract.CLOCK, qos.CLOCK)
                          if self.mode == "lockstep" else None)
        # the data path travels as CDR bytes (maglev_msgs_py.cdr): no message objects on the way
        self.raw_codec = cdr.JointStateCodec(contract.RAW_NAMES, self.M * len(contract.RAW_NAMES))
        self.state_codec = cdr.JointStateCodec.for_spec(contract.PLATE_STATE_SPEC)
        self.currents_codec = cdr.JointStateCodec.for_spec(contract.CURRENTS_SPEC)
        # per-sample commands (the controller's per_sample): each sample's currents in velocity (contract)
        self.sample_currents_codec = cdr.JointStateCodec(contract.flat_names(contract.CURRENTS_SPEC),
                                                         sum(contract.CURRENTS_SPEC.values()),
                                                         contract.CURRENTS_SAMPLE_WIDTH * self.M)
        self.inbox = Inbox("command", self._fast_currents, self._slow_currents, st.command,
                           lambda text: self.report("warn", text))
        self.create_subscription(JointState, contract.CURRENTS, self.inbox, qos.data_path(self.mode == "lockstep"),
                                 raw=True)
        if self.mode == "lockstep":  # back-pressure: a recorder of the run holds the plate rather than lose a block
            self.create_subscription(Header, contract.RECORDER_ACK, self._on_recorder_ack, qos.ACKS)
        for kind in contract.FAULT_KINDS:
            self.create_service(Trigger, contract.INJECT_SERVICE[kind],
                                lambda req, res, k=kind: self._inject(k, res))
        self.create_service(Trigger, contract.CLEAR_FAULTS, self._clear)
        self.create_service(Trigger, "~/start", self._start_srv)
        self.create_service(Trigger, contract.REARM, self._rearm_srv)
        self.driver_pub = self.create_publisher(String, contract.DRIVER, qos.LATCHED)
        self.driver_changed()
        self.diag = Diagnostics(self, self._status)
        self.start_timer = wall_timer(self, 0.05, self._start_tick)
        self.watchdog = None
        self.rt_timer = None
        if self.mode == "lockstep":
            self._make_watchdog()
        self._publish_faults(force=True)
        if p["autostart"]:
            st.start([])
        self.get_logger().info(f"plate_sim ready: mode={self.mode}, fs={self.fs:g} Hz, M={self.M}, "
                               f"seed={p['seed']}, autostart={p['autostart']}")

    # ------------------------------------------------------------ parameters
    @staticmethod
    def _validate(p: dict):
        sampling(p)
        DriverConfig(p["driver.timeout"], p["driver.ramp_time"])
        truth_parameters(p)
        return None

    def _apply(self, p: dict, changed: set):
        self.params = p
        st = self.stepper
        if changed & {"driver.timeout", "driver.ramp_time"}:
            self.driver.config = DriverConfig(p["driver.timeout"], p["driver.ramp_time"])
        if "lockstep_timeout" in changed:
            st.lockstep_timeout = p["lockstep_timeout"]
            if self.mode == "lockstep":
                self._make_watchdog()
        if "autostart" in changed and p["autostart"] and st.state == State.IDLE:
            st.start([])
            self.get_logger().info("autostart set: waiting for the graph")
        if "stop_at" in changed:
            st.set_stop_at(p["stop_at"])
        others = sorted(n for n in changed if not n.startswith("faults."))
        if others:
            self.get_logger().info("parameters: " + ", ".join(f"{k}={p[k]}" for k in others))

    def _make_watchdog(self) -> None:
        if self.watchdog is not None:
            self.watchdog.cancel()
            self.destroy_timer(self.watchdog)
        period = min(0.05, max(0.005, self.params["lockstep_timeout"] / 20.0))
        self.watchdog = wall_timer(self, period, self.stepper.watchdog)

    # ------------------------------------------------------------------ start
    def _graph_missing(self) -> list[str]:
        out = []
        for t in DATA_PATH:
            if self.count_publishers(t) < 1:
                out.append(f"no publisher on {t}")
            if self.count_subscribers(t) < 1:
                out.append(f"no subscriber on {t}")
        return out

    def _start_tick(self) -> None:
        if self.stepper.state in (State.CONNECTING, State.SETTLING) and self.stepper.poll_start(self._graph_missing()):
            self.start_timer.cancel()

    def _start_srv(self, request, response):
        response.success, response.message = self.stepper.start(self._graph_missing())
        self.get_logger().info(f"start service: {response.message}")
        return response

    def _rearm_srv(self, request, response):
        self._events.clear()
        response.success, response.message = self.stepper.rearm()
        # two call sites: rclpy ties one to one severity and raises for another (a refused re-arm logged from
        # the line of the taken one would kill plate_sim)
        if response.success:
            self.get_logger().info(f"rearm service: {response.message}")
        else:
            self.get_logger().warning(f"rearm service: {response.message}")
        return response

    # ---------------------------------------------- the stepper's Output
    def publish(self, stamp: int, raw: np.ndarray) -> None:
        """The block first: it is what the next node waits for; /clock and the truth follow."""
        plate, st = self.plate, self.stepper
        raw_msg = self.raw_codec.encode(stamp, raw)
        self.raw_pub.publish(raw_msg)
        self.time.advance(stamp)
        clock = None
        if self.clock_pub is not None and (st.steps - 1) % self.params["clock_every"] == 0 \
                and self.clock_pub.get_subscription_count() > 0:  # for the tools: only when one listens
            clock = cdr.clock_bytes(stamp)
            self.clock_pub.publish(clock)
        state_msg = None
        recorded = self.state_pub.get_subscription_count() > 0  # the truth is for recorders: only when one listens
        viewed = self.state_copy.due(stamp)  # and for live views, decimated (contract.DECIMATED)
        if recorded or viewed:
            msg = self.state_codec.encode(stamp, np.concatenate([plate.currents, plate.gaps]))
            if recorded:
                self.state_pub.publish(msg)
                state_msg = msg
            if viewed:
                self.state_copy.send(msg)
        self._last_msgs = (clock, raw_msg, state_msg)
        if len(plate.faults) or self._faults_key:
            self._publish_faults()
        if self.driver.state != self._driver_shown:
            self.driver_changed()

    def republish(self) -> None:
        clock, raw_msg, state_msg = self._last_msgs
        self.raw_pub.publish(raw_msg)
        if clock is not None:
            self.clock_pub.publish(clock)
        if state_msg is not None:
            self.state_pub.publish(state_msg)

    def info(self, message: str) -> None:
        self.get_logger().info(message)

    def error(self, message: str) -> None:
        self.get_logger().error(message)

    def status_changed(self) -> None:
        self.diag.publish()

    def driver_changed(self) -> None:
        self._driver_shown = self.driver.state
        self.driver_pub.publish(String(data=self.driver.status()))
        if self.driver.state != ARMED:
            self.get_logger().error(f"current driver {self.driver.status()}")

    def driver_heard(self) -> bool:
        return self.driver_pub.wait_for_all_acked(Duration(seconds=0))

    def recorders(self) -> set[str]:
        return {f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                for i in self.get_publishers_info_by_topic(contract.RECORDER_ACK)}

    def _on_recorder_ack(self, msg: Header) -> None:
        self.stepper.acknowledged(msg.frame_id, msg.stamp.sec * contract.NS_PER_S + msg.stamp.nanosec)

    def ticks(self, on: bool) -> None:
        if not on:
            if self.rt_timer is not None:
                self.rt_timer.cancel()
        elif self.rt_timer is None:
            self.rt_timer = wall_timer(self, self.M / self.fs, self.stepper.tick)
        else:
            self.rt_timer.reset()

    def report(self, level: str, message: str, publish: bool = False, log: bool = False) -> None:
        """Record a WARN/ERROR for /diagnostics (visible for HOLD_S) and the log.

        A new message is published at once (at most every 0.2 s, so a flood of bad
        commands does not flood /diagnostics); `publish` forces it."""
        now = time.monotonic()
        prev = self._events.get(level)
        self._events[level] = (now, message)
        if level == "error":
            if log:
                self.get_logger().error(message)
        else:
            self._warn(message)
        if publish or ((prev is None or prev[1] != message) and now - self._diag_at >= 0.2):
            self.diag.publish()

    # --------------------------------------------------------------- commands
    def _fast_currents(self, data: bytes):
        got = self.currents_codec.decode(data)
        if got is None:
            got = self.sample_currents_codec.decode(data)
            if got is None:
                return None
            # per-sample commands: the currents of each sample, (M, 4) (contract.CURRENTS_SAMPLE_FIELDS)
            cur = got[2].reshape(self.M, contract.CURRENTS_SAMPLE_WIDTH)[:, :4]
        else:
            cur = got[1][:4]  # i1..i4 come first (contract.CURRENTS_SPEC)
        return (got[0], cur.copy()) if np.isfinite(cur).all() else None  # non-finite: the general path says so

    def _slow_currents(self, msg: JointState):
        stamp = convert.stamp_ns(msg)
        try:
            rows = contract.sample_rows(msg.velocity, contract.CURRENTS_SAMPLE_WIDTH, self.M, "currents")
            return stamp, convert.msg_to_currents(msg) if rows is None else rows[:, :4]
        except ValueError as exc:
            raise ValueError(f"t={format_stamp(stamp)} s: {exc}") from None

    # ------------------------------------------------------------------ faults
    def _inject(self, kind: str, response):
        p = self.params
        pre = f"faults.{kind}."
        channel, value = p[pre + "channel"], p[pre + "value"]
        now = self.plate.t  # sim time of the next sample
        spec = KIND_SPEC[kind]
        try:
            fault = from_settings(kind, channel, value, p[pre + "at"], p[pre + "delay"], p[pre + "duration"], now)
        except ValueError as exc:
            response.success = False
            response.message = f"inject_{kind} refused: {exc}"
            self.get_logger().warn(response.message)
            return response
        fid = self.plate.faults.add(fault)
        n_first = fault.first_sample(self.fs)
        what_s = spec.doc.lower().rstrip(".") if kind in NO_VALUE else f"value {value:g} {spec.unit}"
        until = f" until t={format_time(fault.t_end)} s (exclusive)" if fault.t_end is not None else " until cleared"
        response.success = True
        response.message = (f"scheduled fault #{fid}: {kind} on {spec.target} {channel} ({what_s}) from t="
                            f"{format_time(fault.t_start)} s (first affected sample n={n_first}, t="
                            f"{format_stamp(contract.sample_ns(n_first, self.fs))} s){until}; next sample now at t="
                            f"{format_time(now)} s")
        self.get_logger().info(response.message)
        self._publish_faults(force=True)
        return response

    def _clear(self, request, response):
        n = self.plate.faults.clear()
        response.success = True
        response.message = f"cleared {n} fault{'s' if n != 1 else ''}"
        self.get_logger().info(response.message)
        self._publish_faults(force=True)
        return response

    def _fault_list(self) -> list[dict]:
        """Active and scheduled faults at the newest published sample (expired ones are dropped)."""
        last = self.stepper.last_sim_ns
        return self.plate.faults.listing(None if last is None else last / contract.NS_PER_S, self.fs)

    def _publish_faults(self, force: bool = False) -> None:
        lst = self._fault_list()
        key = tuple((d["id"], d["state"]) for d in lst)
        if not force and key == self._faults_key:
            return
        self._faults_key = key
        self.faults_pub.publish(String(data=json.dumps(lst)))

    # ------------------------------------------------------------- diagnostics
    def _rates(self) -> tuple[float, float]:
        now = time.monotonic()
        t0, s0 = self._win
        if now - t0 >= 0.5:
            sps = (self.stepper.steps - s0) / (now - t0)
            self._rate = (sps, sps * self.M / self.fs)
            self._win = (now, self.stepper.steps)
        return self._rate

    def _status(self):
        now = time.monotonic()
        self._diag_at = now
        st = self.stepper
        if not st.lockstep and st.misses > self._misses_prev:
            n, self._misses_prev = st.misses - self._misses_prev, st.misses
            self._events["warn"] = (now, f"{n} deadline misses since the last report ({st.misses} of "
                                         f"{st.steps} blocks in all)")
        sps, spw = self._rates()
        plate = self.plate
        sim_time = (st.last_sim_ns or 0) * 1e-9
        lst = self._fault_list()
        active = sum(1 for d in lst if d["state"] == "active")
        rejected = self.inbox.rejected + st.late + st.future
        total = now - st.t_run0 if st.t_run0 is not None else 0.0
        values = {"mode": self.mode, "state": str(st.state), "sim_time": f"{sim_time:.6f}", "steps": st.steps,
                  "steps_per_s": f"{sps:.1f}", "sim_per_wall": f"{spw:.4f}",
                  "steps_per_s_total": f"{st.steps / total:.1f}" if total > 0 else "0.0",
                  "deadline_misses": st.misses,
                  "miss_ratio": f"{st.misses / max(1, st.steps - 1):.4f}" if not st.lockstep else "0",
                  "lockstep_timeouts": st.timeouts, "rejected_commands": rejected,
                  "invalid_commands": self.inbox.rejected, "late_commands": st.late, "future_commands": st.future,
                  "active_faults": active, "scheduled_faults": len(lst) - active,
                  "driver": self.driver.state, "driver_trips": self.driver.trips,
                  "commands_ignored_disarmed": self.driver.ignored}
        if st.lockstep:
            held_s = st.holds.held_s + (now - st.held_since if st.held_since is not None else 0.0)
            values.update({"recorders_holding": len(st.holds.written), "held_by_recorders": st.holds.held,
                           "held_by_recorders_s": f"{held_s:.3f}",
                           "recorders_let_go": ", ".join(st.holds.released)})
        if not st.lockstep:
            values.update({"timer_late_max_ms": f"{st.tick_late_max * 1e3:.3f}", "blocks_caught_up": st.caught_up,
                           "blocks_skipped": st.skipped,
                           "lag_ms": f"{st.lag * 1e3:.3f}", "lag_max_ms": f"{st.lag_max * 1e3:.3f}"})
            st.tick_late_max = 0.0
            st.lag_max = st.lag
        for j, v in enumerate(plate.currents):
            values[f"coil{j + 1}"] = f"{v:.6g}"
        for j, v in enumerate(plate.gaps):
            values[f"gap{j + 1}"] = f"{v:.6g}"
        level, message = "ok", st.message()
        for lv in ("warn", "error"):
            ev = self._events.get(lv)
            if ev is not None and now - ev[0] <= HOLD_S:
                level, message = lv, ev[1]
        if st.state == State.DISARMED:
            level, message = "error", st.stop_line
        elif self.driver.state != ARMED:
            level, message = "error", f"current driver {self.driver.status()}"
        return [convert.diagnostic_status("maglev/plate_sim", level, message, values)]

    def close(self) -> None:
        for tm in (self.start_timer, self.watchdog, self.rt_timer):
            if tm is not None:
                tm.cancel()


main = node_main(PlateSimNode)


if __name__ == "__main__":
    sys.exit(main())

"""The `plate_sim` node (/maglev/plate_sim): one simulated plate stage (maglev_plant_sim.plate).

Data path::

    /maglev/plate/raw            <- block of M raw readings s1..s4 (m), stamp = newest sample
    /clock (lockstep)            <- that stamp, after the block (every clock_every-th block; default 1)
    /maglev/plate/state          <- truth after the block: coil1..4 (A), gap1..4 (m), same stamp,
                                    published only while it has a subscriber
    /maglev/allocator/currents   -> i1..i4 (A) answering a block (its stamp copied)
    /maglev/plate/faults         <- JSON list of active and scheduled faults (latched)
    /diagnostics                 <- one status "maglev/plate_sim"

The plate is built with :func:`maglev_plant_sim.factory.make_plate` from the
node's parameters, exactly as the in-process simulator builds it, and block k
is ``plate.step_block(currents answering block k-1, M)`` starting with zeros,
as :class:`maglev_bringup.simulation.ClosedLoop` calls it. The state message
carries what ClosedLoop logs after a step (``plate.currents``, ``plate.gaps``):
the state at the end of the block, i.e. at the next sample instant.

Modes
-----
lockstep (default)
    The plate is the only clock. It publishes block k, then /clock (see
    ``clock_every``), then waits for the CURRENTS message with block k's
    stamp and steps block k+1 inside that callback. Messages with other
    stamps are reported and ignored. If no matching command arrives within
    ``lockstep_timeout`` wall seconds the block is republished (ERROR on
    /diagnostics); after 10 timeouts in a row the node stops stepping (and
    stays alive).
realtime
    A wall timer with period M/f_s steps one block per tick with the most
    recent command (the last one is held when the answer is late); stamps are
    wall time, start_wall_ns + sample_ns(n, f_s). A tick at which the answer
    to the previous block has not arrived is a deadline miss.

Start: when ``autostart`` is true (or the ``~/start`` service was called) the
node waits, on wall timers, until every data-path topic has a publisher and a
subscriber, then 0.5 s more, then publishes block 0.

Faults: parameters ``faults.<kind>.{channel,value,at,delay,duration}`` hold the
settings; the service ``inject_<kind>`` schedules one fault from them
(t_start = ``at`` if ``at`` >= 0, else the next sample's sim time + ``delay``;
t_end = t_start + ``duration`` if ``duration`` > 0); ``clear_faults`` removes
all of them. Times are sim time (s since sample 0) in both modes.
"""
from __future__ import annotations

import json
import math
import sys
import time

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from maglev_control.stages import sample_ns, sampling
from maglev_msgs_py import cdr, contract, convert, qos
from maglev_msgs_py.node_tools import Diagnostics, node_main, wall_timer
from maglev_msgs_py.parameters import Param, declare

from .driver import ARMED, CurrentDriver, DriverConfig
from .factory import make_plate
from .faults import T_EPS, Fault
from .truth import TruthParameters

NS_PER_S = 1_000_000_000
MODES = ("lockstep", "realtime")
#: Topics that must have a publisher and a subscriber before block 0 is published.
DATA_PATH = (contract.RAW, contract.CONDITIONED, contract.ESTIMATES, contract.COMMAND, contract.CURRENTS)
#: Wall seconds between "graph connected" and block 0 (discovery of the matching endpoints).
SETTLE_S = 0.5
#: Lockstep timeouts in a row after which the driver trips and the plate lands.
MAX_TIMEOUTS = 10
#: Sim seconds the plate keeps stepping after a lockstep trip once the ramp is done (it falls and settles).
LAND_S = 0.3
#: Wall seconds a WARN/ERROR event stays visible on /diagnostics.
HOLD_S = 2.5

#: Descriptions (with units) of the truth.* parameters (TruthParameters fields).
TRUTH_DOC = {
    "m": "Nominal plate mass (Table 2), kg.",
    "m_err": "Relative error of the true mass against m, - (true = m (1 + m_err)).",
    "Jx": "Nominal moment of inertia about x_b, kg m^2.",
    "Jx_err": "Relative error of the true J_x, -.",
    "Jy": "Nominal moment of inertia about y_b, kg m^2.",
    "Jy_err": "Relative error of the true J_y, -.",
    "ldx": "Sensor offset along x, m.",
    "ldy": "Sensor offset along y, m.",
    "lfx": "Magnet (force) offset along x, m.",
    "lfy": "Magnet (force) offset along y, m.",
    "g": "Gravitational acceleration, m/s^2.",
    "d0": "Offsets d0_1..d0_4 of the force law d_j(h) = d0_j + d1_j h, A/sqrt(N).",
    "d1": "Slopes d1_1..d1_4 of the force law d_j(h), A/(sqrt(N) m).",
    "d_err": "Relative errors e_1..e_4 of d_j per magnet, - (true d = d (1 + e)).",
    "f_sat": "Iron saturation force, N (F = F0 / (1 + F0/f_sat); 0 disables it).",
    "tau_i": "Time constant of the first-order current loop, s.",
    "i_min": "Lower coil current limit, A.",
    "i_max": "Upper coil current limit, A.",
    "bend_enabled": "Include the lightly damped plate bending (twist) mode.",
    "bend_omega": "Structural frequency of the bending mode, rad/s.",
    "bend_zeta": "Damping ratio of the bending mode, -.",
    "bend_mass": "Modal mass of the bending mode, kg.",
    "bend_shape_f": "Mode shape at the magnet corners 1..4, -.",
    "bend_shape_d": "Mode shape at the sensor corners 1..4, -.",
    "noise_std": "Standard deviation of the white sensor noise, m.",
    "quant": "Quantisation step of the sensor readings, m (0: none).",
    "h_rest": "Gap at which the plate rests on the screws, m.",
    "k_stop": "Screw contact stiffness per corner, N/m.",
    "c_stop": "Screw contact damping per corner, N s/m.",
    "k_face": "Magnet-face contact stiffness (h < 0), N/m.",
    "c_face": "Magnet-face contact damping, N s/m.",
}

#: Per fault kind: (default value, unit, range of value, what the channel is).
FAULT_SPEC = {
    "current_additive": (0.4, "A", (-8.0, 8.0), "magnet"),
    "current_multiplicative": (0.4, "-", (-1.0, 10.0), "magnet"),
    "sensor_step": (0.2e-3, "m", (-0.01, 0.01), "sensor"),
    "magnet_loss": (0.0, "-", (-1e9, 1e9), "magnet"),
    "sensor_nan": (0.0, "-", (-1e9, 1e9), "sensor"),
    "sensor_inf": (0.0, "-", (-1e9, 1e9), "sensor"),
    "sensor_frozen": (0.0, "-", (-1e9, 1e9), "sensor"),
    "sensor_value": (20e-3, "m", (-1.0, 1.0), "sensor"),
}
#: Kinds whose value is ignored.
NO_VALUE = ("magnet_loss", "sensor_nan", "sensor_inf", "sensor_frozen")
_VALUE_DOC = {
    "current_additive": "Current offset K_i added to the actual coil current, A (paper: 0.4 A).",
    "current_multiplicative": "Relative current gain error K-bar_i, - (i -> (1 + value) i; paper: 0.4).",
    "sensor_step": "Step K_y added to the raw reading, m (paper: 0.2e-3 m).",
    "magnet_loss": "Ignored (the coil is open, its current is 0).",
    "sensor_nan": "Ignored (the reading is NaN).",
    "sensor_inf": "Ignored (the reading is +Inf).",
    "sensor_frozen": "Ignored (the reading holds its value at the fault's first sample).",
    "sensor_value": "The reading while the fault is active, m (default 20 mm: out of range).",
}


def _truth_params() -> list[Param]:
    out = []
    for name, default in TruthParameters().to_dict().items():
        doc = TRUTH_DOC.get(name, f"Truth parameter {name} (SI units), see maglev_plant_sim.truth.")
        out.append(Param(f"truth.{name}", default, doc + " Fixed for the life of the node.", read_only=True))
    return out


def _fault_params() -> list[Param]:
    out = []
    for kind in contract.FAULT_KINDS:
        value, _, rng, what = FAULT_SPEC[kind]
        p = f"faults.{kind}."
        out += [
            Param(p + "channel", 1, f"{what.capitalize()} number 1..4 the {kind} fault acts on.", (1, 4)),
            Param(p + "value", value, _VALUE_DOC[kind], rng),
            Param(p + "at", -1.0, "Sim time the fault starts, s; < 0: not used (start = now + delay).",
                  (-1.0, 1e6)),
            Param(p + "delay", 0.0, "Delay from the injection to the start when at < 0, sim s.", (0.0, 1e6)),
            Param(p + "duration", 0.0, "Duration of the fault, sim s; 0: until cleared.", (0.0, 1e6)),
        ]
    return out


PARAMS = [
    Param("fs", 32000.0, "Sample rate f_s of the gap sensors, Hz. Fixed for the life of the graph.",
          (1000.0, 200000.0), read_only=True),
    Param("block_size", 32, "M: samples per message; the control period is M / f_s. Fixed.", (1, 4096),
          read_only=True),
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
          "...), right after the block. 1: every block. N > 1 makes the lockstep graph faster (each /clock "
          "message wakes every node) but sim time then advances in steps of N M / f_s: a node's now(), and "
          "a recorder's receive times, may lag a block's stamp by up to N blocks.", (1, 1000)),
    Param("lockstep_timeout", 2.0, "Wall seconds to wait for the command answering a block before it is "
          "republished (lockstep).", (0.01, 3600.0)),
    Param("driver.timeout", DriverConfig.timeout, "Current driver watchdog: sim seconds without a current "
          "command (real-time mode) before the currents ramp to zero, s. In lockstep the driver trips after "
          "10 lockstep timeouts instead.", (0.001, 10.0)),
    Param("driver.ramp_time", DriverConfig.ramp_time, "Current driver: time of the linear ramp from the last "
          "command to zero current once it trips, sim s. Re-arm with the ~/rearm service.", (0.001, 10.0)),
] + _truth_params() + _fault_params()

_DOUBLE_NAMES = {p.name for p in PARAMS if p.type == Parameter.Type.DOUBLE.value}
_DOUBLE_ARRAY_NAMES = {p.name for p in PARAMS if p.type == Parameter.Type.DOUBLE_ARRAY.value}


def parse_currents(msg: JointState) -> np.ndarray:
    """The four currents named i1..i4 (in any position among other names); ValueError with a reason."""
    names = list(msg.name)
    pos = msg.position
    out = []
    missing = [n for n in contract.CURRENT_NAMES if n not in names]
    if missing:
        raise ValueError(f"currents message lacks {', '.join(missing)} (names: {names[:8]})")
    for n in contract.CURRENT_NAMES:
        j = names.index(n)
        if j >= len(pos):
            raise ValueError(f"currents message names {len(names)} values but has {len(pos)} positions")
        out.append(float(pos[j]))
    if not all(math.isfinite(x) for x in out):
        raise ValueError(f"non-finite currents {out}")
    return np.array(out)


def _fmt_t(ns_or_s, ns: bool = True) -> str:
    s = ns_or_s * 1e-9 if ns else float(ns_or_s)
    return f"{s:.6f}" if abs(s * 1e6 - round(s * 1e6)) < 1e-6 else f"{s:.9f}"


class PlateSimNode(Node):
    def __init__(self):
        super().__init__(contract.PLATE_NODE, namespace=contract.NAMESPACE)
        self._coerce_overrides()
        self.params = declare(self, PARAMS, validate=self._validate, apply=self._apply)
        p = self.params
        self.fs, self.M = sampling(p)
        self.mode = p["mode"]
        self.plate = make_plate(p)
        self.plate.warm(self.M)  # load the compiled kernels now, not at the first block
        self.driver = CurrentDriver(DriverConfig(p["driver.timeout"], p["driver.ramp_time"]))
        self._driver_shown = None
        self.period_ns = sample_ns(self.M, self.fs)
        log = self.get_logger()

        # stepping state
        self.state = "idle"  # idle | connecting | settling | running | finished | stopped
        self.cmd = np.zeros(4)  # currents for the next step_block (ClosedLoop starts with zeros)
        self.steps = 0
        self.last_stamp = None  # stamp of the newest published block (ns)
        self.last_sim_ns = None  # its sim time (= last_stamp in lockstep)
        self.pending = None  # lockstep: stamp awaiting its command
        self.sent_at = 0.0  # lockstep: wall time block `pending` was (re)published
        self.timeouts = self.timeouts_in_row = 0
        self.invalid = self.late = self.future = 0
        self.misses = 0
        self.answered = True  # realtime: the last block was answered before this tick
        self.last_applied = None  # realtime: stamp of the last applied command
        self.start_wall_ns = 0
        self.t_run0 = None  # wall time of block 0
        self._win = (time.monotonic(), 0)  # window of the rate estimate
        self._rate = (0.0, 0.0)
        self._tick_prev = None
        self._late_max = self._lag_max = self._lag = 0.0
        self._events: dict[str, tuple[float, str]] = {}
        self._diag_at = 0.0
        self._misses_prev = 0
        self._settle_until = 0.0
        self._missing = ""
        self._stop_line = ""
        self._last_msgs = None  # (clock, raw, state) of the last block, for republishing
        self._faults_key = None

        self.raw_pub = self.create_publisher(JointState, contract.RAW, qos.DATA)
        self.state_pub = self.create_publisher(JointState, contract.PLATE_STATE, qos.DATA)
        self.faults_pub = self.create_publisher(String, contract.FAULTS, qos.LATCHED)
        self.clock_pub = (self.create_publisher(Clock, contract.CLOCK, qos.CLOCK)
                          if self.mode == "lockstep" else None)
        # the data path travels as CDR bytes (maglev_msgs_py.cdr): no message objects on the way
        self.raw_codec = cdr.JointStateCodec(contract.RAW_NAMES, self.M * len(contract.RAW_NAMES))
        self.state_codec = cdr.JointStateCodec(convert.flat_names(contract.PLATE_STATE_SPEC),
                                               sum(contract.PLATE_STATE_SPEC.values()))
        self.currents_codec = cdr.JointStateCodec(convert.flat_names(contract.CURRENTS_SPEC),
                                                  sum(contract.CURRENTS_SPEC.values()))
        self.create_subscription(JointState, contract.CURRENTS, self._on_currents_bytes, qos.DATA, raw=True)
        for kind in contract.FAULT_KINDS:
            self.create_service(Trigger, contract.INJECT_SERVICE[kind],
                                lambda req, res, k=kind: self._inject(k, res))
        self.create_service(Trigger, contract.CLEAR_FAULTS, self._clear)
        self.create_service(Trigger, "~/start", self._start_srv)
        self.create_service(Trigger, contract.REARM, self._rearm_srv)
        self.driver_pub = self.create_publisher(String, contract.DRIVER, qos.LATCHED)
        self._show_driver()
        self.diag = Diagnostics(self, self._status)
        self.start_timer = wall_timer(self, 0.05, self._start_tick)
        self.watchdog = None
        self.rt_timer = None
        if self.mode == "lockstep":
            self._make_watchdog()
        self._publish_faults(force=True)
        if p["autostart"]:
            self.state = "connecting"
        log.info(f"plate_sim ready: mode={self.mode}, fs={self.fs:g} Hz, M={self.M}, seed={p['seed']}, "
                 f"autostart={p['autostart']}")

    # ------------------------------------------------------------ parameters
    def _coerce_overrides(self) -> None:
        """An integer literal in the parameter file or on the command line (`-p x:=1`) for a
        double parameter: make it a double before declaring (rclpy would refuse the type)."""
        over = getattr(self, "_parameter_overrides", None)
        if not over:
            return
        for name, prm in list(over.items()):
            if name in _DOUBLE_NAMES and prm.type_ == Parameter.Type.INTEGER:
                over[name] = Parameter(name, Parameter.Type.DOUBLE, float(prm.value))
            elif name in _DOUBLE_ARRAY_NAMES and prm.type_ == Parameter.Type.INTEGER_ARRAY:
                over[name] = Parameter(name, Parameter.Type.DOUBLE_ARRAY, [float(x) for x in prm.value])

    @staticmethod
    def _validate(p: dict):
        sampling(p)
        DriverConfig(p["driver.timeout"], p["driver.ramp_time"])
        TruthParameters.from_dict({k[len("truth."):]: v for k, v in p.items() if k.startswith("truth.")})
        return None

    def _apply(self, p: dict, changed: set):
        self.params = p
        if changed & {"driver.timeout", "driver.ramp_time"}:
            self.driver.config = DriverConfig(p["driver.timeout"], p["driver.ramp_time"])
        if "lockstep_timeout" in changed and self.mode == "lockstep":
            self._make_watchdog()
        if "autostart" in changed and p["autostart"] and self.state == "idle":
            self.state = "connecting"
            self.get_logger().info("autostart set: waiting for the graph")
        if "stop_at" in changed and self.state == "finished" and not self._stop_reached():
            self.get_logger().info(f"stop_at = {p['stop_at']} s: resuming")
            self._begin_running(resume=True)
        others = sorted(n for n in changed if not n.startswith("faults."))
        if others:
            self.get_logger().info("parameters: " + ", ".join(f"{k}={p[k]}" for k in others))

    def _make_watchdog(self) -> None:
        if self.watchdog is not None:
            self.watchdog.cancel()
            self.destroy_timer(self.watchdog)
        period = min(0.05, max(0.005, self.params["lockstep_timeout"] / 20.0))
        self.watchdog = wall_timer(self, period, self._watchdog_tick)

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
        if self.state == "connecting":
            missing = self._graph_missing()
            self._missing = "; ".join(missing)
            if not missing:
                self.state = "settling"
                self._settle_until = time.monotonic() + SETTLE_S
                self.get_logger().info(f"graph connected; first block in {SETTLE_S} s")
        elif self.state == "settling" and time.monotonic() >= self._settle_until:
            missing = self._graph_missing()
            if missing:  # lost an endpoint while settling: wait again
                self.state = "connecting"
                self._missing = "; ".join(missing)
                return
            self.start_timer.cancel()
            self._begin_running()

    def _start_srv(self, request, response):
        if self.state == "idle":
            self.state = "connecting"
            response.success = True
            missing = self._graph_missing()
            response.message = ("starting: waiting for the graph (" + "; ".join(missing) + ")" if missing
                                else f"starting: graph connected, first block in about {SETTLE_S} s")
        elif self.state in ("connecting", "settling"):
            response.success = True
            response.message = "already starting (waiting for the graph)"
        elif self.state == "running":
            response.success = False
            response.message = f"already running (t={_fmt_t(self.last_sim_ns or 0)} s)"
        else:
            response.success = False
            response.message = f"not restartable: {self.state} ({self._stop_line or 'stop_at reached'})"
        self.get_logger().info(f"start service: {response.message}")
        return response

    def _begin_running(self, resume: bool = False) -> None:
        self.state = "running"
        now = time.monotonic()
        if not resume:
            self.t_run0 = now
            self._win = (now, self.steps)
            self.get_logger().info(f"stepping ({self.mode}) from t=0, M={self.M}, fs={self.fs:g} Hz")
        if self.mode == "lockstep":
            if self.pending is None:
                self._step_and_publish()
        else:
            # stamps are wall time of the newest sample; the block published now ends now
            n_next = self.plate.n + self.M - 1
            self.start_wall_ns = time.time_ns() - sample_ns(n_next, self.fs)
            self._tick_prev = None
            self.answered = True
            if self.rt_timer is None:
                self.rt_timer = wall_timer(self, self.M / self.fs, self._rt_tick)
            else:
                self.rt_timer.reset()
            self._rt_tick()

    # --------------------------------------------------------------- stepping
    def _stop_reached(self) -> bool:
        stop = self.params["stop_at"]
        return stop > 0.0 and self.last_sim_ns is not None and self.last_sim_ns >= int(round(stop * NS_PER_S)) - 1

    def _step_and_publish(self) -> None:
        plate = self.plate
        sim_ns = sample_ns(plate.n + self.M - 1, self.fs)  # the newest sample of the block to compute
        stamp = sim_ns if self.mode == "lockstep" else self.start_wall_ns + sim_ns
        raw = plate.step_block(self.driver.output(plate.t), self.M)
        self.steps += 1
        # the block first: it is what the next node waits for; /clock and the truth follow
        raw_msg = self.raw_codec.encode(stamp, raw)
        self.raw_pub.publish(raw_msg)
        clock = None
        if self.clock_pub is not None and (self.steps - 1) % self.params["clock_every"] == 0:
            clock = cdr.clock_bytes(stamp)
            self.clock_pub.publish(clock)
        state_msg = None
        if self.state_pub.get_subscription_count() > 0:  # the truth is for recorders: only when one listens
            state_msg = self.state_codec.encode(stamp, np.concatenate([plate.currents, plate.gaps]))
            self.state_pub.publish(state_msg)
        self.last_stamp, self.last_sim_ns = stamp, sim_ns
        self._last_msgs = (clock, raw_msg, state_msg)
        if self.mode == "lockstep":
            self.pending = stamp
            self.sent_at = time.monotonic()
        if len(plate.faults) or self._faults_key:
            self._publish_faults()
        if self.driver.state != self._driver_shown:
            self._show_driver()

    def _republish(self) -> None:
        clock, raw_msg, state_msg = self._last_msgs
        self.raw_pub.publish(raw_msg)
        if clock is not None:
            self.clock_pub.publish(clock)
        if state_msg is not None:
            self.state_pub.publish(state_msg)
        self.sent_at = time.monotonic()

    def _on_currents_bytes(self, data: bytes) -> None:
        fast = self.currents_codec.decode(data)
        if fast is None:  # not the allocator's exact layout: the general, validating path
            self._on_currents(cdr.joint_state(data))
            return
        stamp, x = fast[0], fast[1]
        cur = [float(v) for v in x[:4]]  # i1..i4 come first (contract.CURRENTS_SPEC)
        if not all(math.isfinite(v) for v in cur):
            self.invalid += 1
            self._report("warn", f"rejected command for t={_fmt_t(stamp)} s: non-finite currents {cur}")
            return
        if self.mode == "lockstep":
            self._lockstep_command(stamp, np.array(cur))
        else:
            self._realtime_command(stamp, np.array(cur))

    def _on_currents(self, msg: JointState) -> None:
        stamp = convert.stamp_ns(msg)
        try:
            cur = parse_currents(msg)
        except ValueError as exc:
            self.invalid += 1
            self._report("warn", f"rejected command for t={_fmt_t(stamp)} s: {exc}")
            return
        if self.mode == "lockstep":
            self._lockstep_command(stamp, cur)
        else:
            self._realtime_command(stamp, cur)

    def _lockstep_command(self, stamp: int, cur: np.ndarray) -> None:
        if self.state == "disarmed":  # answers to the landing blocks, or a peer that came back: not applied
            self.driver.ignored += 1
            return
        pending, last = self.pending, self.last_stamp
        if pending is not None and stamp == pending:
            pass  # the answer to the pending block
        elif (pending is not None and stamp > pending) or (pending is None and (last is None or stamp > last)):
            self.future += 1
            wait = f"waiting for t={_fmt_t(pending)} s" if pending is not None else (
                "no block published yet" if last is None else f"newest block t={_fmt_t(last)} s")
            self._report("warn", f"command from the future: t={_fmt_t(stamp)} s ({wait}); ignored")
            return
        else:
            self.late += 1
            wait = f"waiting for t={_fmt_t(pending)} s" if pending is not None else \
                f"{self.state}; newest block t={_fmt_t(last)} s already answered"
            self._report("warn", f"repeated or late command for t={_fmt_t(stamp)} s ({wait}); ignored")
            return
        # the answer to the pending block
        self.pending = None
        self.timeouts_in_row = 0
        self.cmd = cur
        self.driver.command(cur, self.plate.t)
        if self.state != "running":
            return
        if self._stop_reached():
            self._finish()
            return
        self._step_and_publish()

    def _finish(self) -> None:
        self.state = "finished"
        if self.rt_timer is not None:
            self.rt_timer.cancel()
        self.get_logger().info(f"stop_at = {self.params['stop_at']} s reached at t={_fmt_t(self.last_sim_ns)} s "
                               f"after {self.steps} steps; stepping stopped")
        self.diag.publish()

    def _watchdog_tick(self) -> None:
        if self.state != "running" or self.pending is None:
            return
        timeout = self.params["lockstep_timeout"]
        if time.monotonic() - self.sent_at < timeout:
            return
        self.timeouts += 1
        self.timeouts_in_row += 1
        t = _fmt_t(self.pending)
        if self.timeouts_in_row >= MAX_TIMEOUTS:
            self._land(f"no current command for block t={t} s after {MAX_TIMEOUTS} timeouts of {timeout} s "
                       "in a row")
            return
        self._report("error", f"no current command for block t={t} s after {timeout} s; republishing "
                     f"(timeout {self.timeouts_in_row} of {MAX_TIMEOUTS} in a row)", publish=True, log=True)
        self._republish()

    def _land(self, why: str) -> None:
        """Lockstep, dead peer: trip the driver and step on without waiting (sim time) while the
        currents ramp to zero and the plate falls onto its screws; then wait for ~/rearm."""
        self.driver.trip(self.plate.t, why)
        self.pending = None
        t_end = self.plate.t + self.driver.config.ramp_time + LAND_S
        while self.plate.t < t_end:
            self._step_and_publish()
        self.pending = None
        self.state = "disarmed"
        self._stop_line = (f"{why}: current driver tripped, plate landed at t={_fmt_t(self.last_sim_ns)} s "
                           f"(gaps {', '.join(f'{g * 1e3:.2f}' for g in self.plate.gaps)} mm); call "
                           f"{contract.REARM} to step on")
        self.get_logger().error(self._stop_line)
        self._report("error", self._stop_line, publish=True)
        self._show_driver()

    def _show_driver(self) -> None:
        self._driver_shown = self.driver.state
        self.driver_pub.publish(String(data=self.driver.status()))
        if self.driver.state != ARMED:
            self.get_logger().error(f"current driver {self.driver.status()}")

    def _rearm_srv(self, request, response):
        was = self.driver.state
        if was == ARMED and self.state != "disarmed":
            response.success, response.message = True, "driver already armed"
            return response
        response.message = self.driver.rearm(self.plate.t)
        response.success = True
        self._stop_line = ""
        self._events.clear()
        self._show_driver()
        if self.state == "disarmed":  # lockstep: step on, waiting for each command again
            self.timeouts_in_row = 0
            self.state = "running"
            self._step_and_publish()
            response.message += f"; stepping in lockstep from t={_fmt_t(self.last_sim_ns)} s"
        self.get_logger().info(f"rearm service: {response.message}")
        return response

    # -------------------------------------------------------------- realtime
    def _rt_tick(self) -> None:
        if self.state != "running":
            return
        now = time.monotonic()
        period = self.M / self.fs
        if self._tick_prev is not None:
            late = now - self._tick_prev - period
            self._late_max = max(self._late_max, late)
            if not self.answered and self.driver.state == ARMED:
                self.misses += 1
        self._tick_prev = now
        if self._stop_reached():
            self._finish()
            return
        self.answered = False
        self._step_and_publish()
        self._lag = (time.time_ns() - self.last_stamp) * 1e-9
        self._lag_max = max(self._lag_max, self._lag)

    def _realtime_command(self, stamp: int, cur: np.ndarray) -> None:
        if self.last_stamp is None or stamp > self.last_stamp:
            self.future += 1
            self._report("warn", f"command from the future: t={_fmt_t(stamp)} s (newest block "
                         f"t={_fmt_t(self.last_stamp or 0)} s); ignored")
            return
        if self.last_applied is not None and stamp <= self.last_applied:
            self.late += 1
            self._report("warn", f"repeated or late command for t={_fmt_t(stamp)} s (already applied "
                         f"t={_fmt_t(self.last_applied)} s); ignored")
            return
        self.cmd = cur
        self.driver.command(cur, self.plate.t)
        self.last_applied = stamp
        if stamp == self.last_stamp:
            self.answered = True

    # ------------------------------------------------------------------ faults
    def _inject(self, kind: str, response):
        p = self.params
        pre = f"faults.{kind}."
        channel, value = p[pre + "channel"], p[pre + "value"]
        at, delay, duration = p[pre + "at"], p[pre + "delay"], p[pre + "duration"]
        now = self.plate.t  # sim time of the next sample
        _, unit, _, what = FAULT_SPEC[kind]
        try:
            if at >= 0.0 and delay > 0.0:
                raise ValueError(f"{pre}at = {at} and {pre}delay = {delay} are both set; use one "
                                 "(at >= 0: absolute sim time; at < 0: now + delay)")
            t_start = at if at >= 0.0 else now + delay
            if at >= 0.0 and t_start < now - T_EPS:
                raise ValueError(f"{pre}at = {at} s is in the past (next sample at t={_fmt_t(now, False)} s)")
            t_end = t_start + duration if duration > 0.0 else None
            fault = Fault(kind=kind, channel=channel, value=value, t_start=t_start, t_end=t_end)
        except ValueError as exc:
            response.success = False
            response.message = f"inject_{kind} refused: {exc}"
            self.get_logger().warn(response.message)
            return response
        fid = self.plate.faults.add(fault)
        n_first = self._first_sample(t_start)
        what_s = _VALUE_DOC[kind].lower().rstrip(".") if kind in NO_VALUE else f"value {value:g} {unit}"
        until = f" until t={_fmt_t(t_end, False)} s (exclusive)" if t_end is not None else " until cleared"
        response.success = True
        response.message = (f"scheduled fault #{fid}: {kind} on {what} {channel} ({what_s}) from t="
                            f"{_fmt_t(t_start, False)} s (first affected sample n={n_first}, t="
                            f"{_fmt_t(sample_ns(n_first, self.fs))} s){until}; next sample now at t="
                            f"{_fmt_t(now, False)} s")
        self.get_logger().info(response.message)
        self._publish_faults(force=True)
        return response

    def _first_sample(self, t_start: float) -> int:
        """The first sample n with n/fs >= t_start - T_EPS (as Fault.mask evaluates it)."""
        n = max(0, math.ceil((t_start - T_EPS) * self.fs))
        while n / self.fs < t_start - T_EPS:
            n += 1
        while n > 0 and (n - 1) / self.fs >= t_start - T_EPS:
            n -= 1
        return n

    def _clear(self, request, response):
        n = self.plate.faults.clear()
        response.success = True
        response.message = f"cleared {n} fault{'s' if n != 1 else ''}"
        self.get_logger().info(response.message)
        self._publish_faults(force=True)
        return response

    def _fault_list(self) -> list[dict]:
        """Active and scheduled faults at the newest published sample (expired ones are dropped)."""
        t = None if self.last_sim_ns is None else self.last_sim_ns / NS_PER_S
        sched = self.plate.faults
        out = []
        for fid, f in sched.items():
            if t is not None and f.t_end is not None and t >= f.t_end - T_EPS:
                sched.remove(fid)  # no later sample can see it
                continue
            active = t is not None and f.mask(t)
            out.append({"id": fid, "kind": f.kind, "channel": f.channel, "value": f.value,
                        "unit": FAULT_SPEC[f.kind][1], "t_start": f.t_start, "t_end": f.t_end,
                        "first_sample": self._first_sample(f.t_start),
                        "state": "active" if active else "scheduled"})
        return out

    def _publish_faults(self, force: bool = False) -> None:
        lst = self._fault_list()
        key = tuple((d["id"], d["state"]) for d in lst)
        if not force and key == self._faults_key:
            return
        self._faults_key = key
        self.faults_pub.publish(String(data=json.dumps(lst)))

    # ------------------------------------------------------------- diagnostics
    def _report(self, level: str, message: str, publish: bool = False, log: bool = False) -> None:
        """Record a WARN/ERROR for /diagnostics (visible for HOLD_S) and the log.

        A new message is published at once (at most every 0.2 s, so a flood of bad
        commands does not flood /diagnostics); `publish` forces it."""
        now = time.monotonic()
        prev = self._events.get(level)
        self._events[level] = (now, message)
        logger = self.get_logger()
        if level == "error":
            if log:
                logger.error(message)
        else:
            logger.warn(message, throttle_duration_sec=1.0)
        if publish or ((prev is None or prev[1] != message) and now - self._diag_at >= 0.2):
            self.diag.publish()

    def _rates(self) -> tuple[float, float]:
        now = time.monotonic()
        t0, s0 = self._win
        if now - t0 >= 0.5:
            sps = (self.steps - s0) / (now - t0)
            self._rate = (sps, sps * self.M / self.fs)
            self._win = (now, self.steps)
        return self._rate

    def _status(self):
        now = time.monotonic()
        self._diag_at = now
        if self.mode == "realtime" and self.misses > self._misses_prev:
            n, self._misses_prev = self.misses - self._misses_prev, self.misses
            self._events["warn"] = (now, f"{n} deadline misses since the last report ({self.misses} of "
                                         f"{self.steps} blocks in all)")
        sps, spw = self._rates()
        plate = self.plate
        sim_time = (self.last_sim_ns or 0) * 1e-9
        lst = self._fault_list()
        active = sum(1 for d in lst if d["state"] == "active")
        rejected = self.invalid + self.late + self.future
        total = now - self.t_run0 if self.t_run0 is not None else 0.0
        values = {"mode": self.mode, "state": self.state, "sim_time": f"{sim_time:.6f}", "steps": self.steps,
                  "steps_per_s": f"{sps:.1f}", "sim_per_wall": f"{spw:.4f}",
                  "steps_per_s_total": f"{self.steps / total:.1f}" if total > 0 else "0.0",
                  "deadline_misses": self.misses,
                  "miss_ratio": f"{self.misses / max(1, self.steps - 1):.4f}" if self.mode == "realtime" else "0",
                  "lockstep_timeouts": self.timeouts, "rejected_commands": rejected,
                  "invalid_commands": self.invalid, "late_commands": self.late, "future_commands": self.future,
                  "active_faults": active, "scheduled_faults": len(lst) - active,
                  "driver": self.driver.state, "driver_trips": self.driver.trips,
                  "commands_ignored_disarmed": self.driver.ignored}
        if self.mode == "realtime":
            values.update({"timer_late_max_ms": f"{self._late_max * 1e3:.3f}",
                           "lag_ms": f"{self._lag * 1e3:.3f}", "lag_max_ms": f"{self._lag_max * 1e3:.3f}"})
            self._late_max = 0.0
            self._lag_max = self._lag
        for j, v in enumerate(plate.currents):
            values[f"coil{j + 1}"] = f"{v:.6g}"
        for j, v in enumerate(plate.gaps):
            values[f"gap{j + 1}"] = f"{v:.6g}"
        level, message = "ok", self._state_message()
        for lv in ("warn", "error"):
            ev = self._events.get(lv)
            if ev is not None and now - ev[0] <= HOLD_S:
                level, message = lv, ev[1]
        if self.state in ("stopped", "disarmed"):
            level, message = "error", self._stop_line
        elif self.driver.state != ARMED:
            level, message = "error", f"current driver {self.driver.status()}"
        return [convert.diagnostic_status("maglev/plate_sim", level, message, values)]

    def _state_message(self) -> str:
        t = _fmt_t(self.last_sim_ns or 0)
        if self.state == "idle":
            return "waiting for the start service (autostart is false)"
        if self.state == "connecting":
            return f"waiting for the graph: {self._missing or 'checking'}"
        if self.state == "settling":
            return "graph connected; starting"
        if self.state == "finished":
            return f"finished: stop_at reached at t={t} s"
        if self.mode == "realtime":
            return f"stepping in real time, t={t} s, {self.misses} deadline misses"
        return f"stepping in lockstep, t={t} s"

    def close(self) -> None:
        for tm in (self.start_timer, self.watchdog, self.rt_timer):
            if tm is not None:
                tm.cancel()


main = node_main(PlateSimNode)


if __name__ == "__main__":
    sys.exit(main())

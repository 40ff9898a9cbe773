"""`maglev monitor`: a live terminal view of the running graph.

    maglev monitor [--rate HZ] [--once] [--timeout S]

One rclpy node on its own context subscribes to the truth (plate/state), the
estimates (measured y), the commanded currents, the latched status topics
(active law, driver, faults) and /diagnostics. The ~1 kHz data topics are
taken as raw bytes by a callback that only keeps the newest message and counts
them (for the rates); they are deserialised once per refresh.

:func:`render` turns a plain snapshot dict into the text (no rclpy), so it is
unit-testable. On a terminal the screen is cleared and redrawn at --rate; when
stdout is not a terminal one snapshot is printed per refresh, separated by a
blank line. --once waits for the plate's diagnostics (at most --timeout s),
prints one snapshot and exits 0, or exits 1 with one line on stderr when
nothing of the graph arrives. Ctrl-C (or SIGTERM) exits with status 0.

Snapshot layout (every entry may be missing or None)::

    {"domain_id": "0", "elapsed": s since start, "rate_hz": refresh rate,
     "plate_state": {"coil": [A]*4, "gap": [m]*4, "stamp": s, "age": s},
     "estimates": {"y": [m]*3, "valid": 1.0, "age": s},
     "currents": {"i": [A]*4, "saturated": [0/1]*4, "age": s},
     "rates": {"plate_state": Hz, "estimates": Hz, "currents": Hz},
     "active_law": str, "driver": str, "faults": [fault dicts of plate/faults] or str,
     "diagnostics": {"plate_sim": {"level": "ok|warn|error|stale", "message": str,
                                   "values": {key: str}, "age": s}, ...}}
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time

from maglev_msgs_py import contract

#: A node whose last diagnostics are older than this is shown as stale, s.
STALE_S = 3.0
#: Data older than this is marked as old, s.
DATA_OLD_S = 3.0
CLEAR = "\x1b[H\x1b[2J"
_LEVEL_NAMES = {0: "ok", 1: "warn", 2: "error", 3: "stale"}
#: --once: after the plate's diagnostics arrived, wait at most this long for the rest of the graph, s.
ONCE_GRACE_S = 2.5
_DATA_TOPICS = {"plate_state": contract.PLATE_STATE, "estimates": contract.ESTIMATES, "currents": contract.CURRENTS}
_DATA_SPECS = {"plate_state": contract.PLATE_STATE_SPEC, "estimates": contract.ESTIMATES_SPEC,
               "currents": contract.CURRENTS_SPEC}


# ---------------------------------------------------------------- formatting (no rclpy)


def _num(v, default=None):
    try:
        return float(v)
    except (TypeError, ValueError):
        return default


def _row(values, scale: float = 1.0, marks=None) -> str:
    """8 characters a value: 7 for the number (3 decimals), then '*' where the mark is set."""
    out = []
    for k, v in enumerate(values):
        x = _num(v)
        cell = "nan" if x is None or math.isnan(x) else f"{x * scale:.3f}"
        mark = marks is not None and k < len(marks) and _num(marks[k], 0.0)
        out.append(f"{cell:>7s}" + ("*" if mark else " "))
    return "".join(out)


def _age_note(entry: dict | None, limit: float = DATA_OLD_S) -> str:
    age = _num((entry or {}).get("age"))
    return f"  (old: {age:.0f} s ago)" if age is not None and age > limit else ""


def _rate(snapshot: dict, key: str) -> str:
    r = _num((snapshot.get("rates") or {}).get(key))
    return f" [{r:.0f}/s]" if r is not None else ""


def _fault_text(f: dict) -> str:
    kind = str(f.get("kind", "?"))
    what = "sensor" if kind.startswith("sensor") else "magnet"
    text = f"{kind} {what} {f.get('channel', '?')}"
    value, unit = _num(f.get("value")), f.get("unit", "")
    if value is not None and kind not in ("magnet_loss", "sensor_nan", "sensor_inf", "sensor_frozen"):
        if unit == "m":
            text += f" {value * 1e3:+.3g} mm"
        elif unit == "A":
            text += f" {value:+.3g} A"
        else:
            text += f" x{value:+.3g}"
    t0, t1 = _num(f.get("t_start")), _num(f.get("t_end"))
    if t0 is not None:
        text += f" from t={t0:.3f} s"
    text += f" to t={t1:.3f} s" if t1 is not None else " until cleared"
    return text


def _node_order(diags: dict) -> list[str]:
    return list(contract.NODES) + sorted(k for k in diags if k not in contract.NODES)


def render(snapshot: dict) -> str:
    """The monitor's text for one snapshot (see the module docstring for its layout)."""
    s = snapshot
    diags = s.get("diagnostics") or {}
    plate = (diags.get(contract.PLATE_NODE) or {}).get("values") or {}
    ctrl = (diags.get(contract.CONTROLLER_NODE) or {}).get("values") or {}
    lines = [f"maglev monitor  ROS_DOMAIN_ID={s.get('domain_id', '?')}  "
             f"{time.strftime('%H:%M:%S')}  (Ctrl-C to quit)"]

    # sim time and pace
    mode = plate.get("mode", "?")
    sim_t = _num(plate.get("sim_time"))
    ps = s.get("plate_state")
    if mode == "lockstep" and ps and _num(ps.get("stamp")) is not None:
        sim_t = max(sim_t or 0.0, _num(ps.get("stamp")))  # lockstep stamps are sim time: fresher than 1 Hz diagnostics
    sim = f"{sim_t:.3f} s" if sim_t is not None else "-"
    sps, spw = _num(plate.get("steps_per_s")), _num(plate.get("sim_per_wall"))
    lines.append(f"sim     t = {sim}   mode {mode}   state {plate.get('state', '-')}   "
                 f"steps/s {f'{sps:.0f}' if sps is not None else '-'}   "
                 f"sim-s/wall-s {f'{spw:.3f}' if spw is not None else '-'}")

    # gaps and measurements
    lines.append(f"{'':22s}" + "".join(f"{j:>7d} " for j in range(1, 5)))
    if ps and ps.get("gap") is not None:
        lines.append(f"{'gaps h (truth)    mm':22s}{_row(ps['gap'], 1e3)}{_rate(s, 'plate_state')}{_age_note(ps)}")
    elif all(f"gap{j}" in plate for j in range(1, 5)):
        gaps = [plate[f"gap{j}"] for j in range(1, 5)]
        lines.append(f"{'gaps h (truth)    mm':22s}{_row(gaps, 1e3)}  (from diagnostics)")
    else:
        lines.append(f"{'gaps h (truth)    mm':22s}  -")
    est = s.get("estimates")
    if est and est.get("y") is not None:
        bad = "" if _num(est.get("valid"), 1.0) else "  INVALID"
        lines.append(f"{'measured y        mm':22s}{_row(est['y'], 1e3)}{'':8s}{_rate(s, 'estimates')}{bad}"
                     f"{_age_note(est)}")
    else:
        lines.append(f"{'measured y        mm':22s}  -")

    # currents
    if ps and ps.get("coil") is not None:
        lines.append(f"{'coil i (truth)     A':22s}{_row(ps['coil'])}")
    elif all(f"coil{j}" in plate for j in range(1, 5)):
        lines.append(f"{'coil i (truth)     A':22s}{_row([plate[f'coil{j}'] for j in range(1, 5)])}"
                     "  (from diagnostics)")
    else:
        lines.append(f"{'coil i (truth)     A':22s}  -")
    cur = s.get("currents")
    if cur and cur.get("i") is not None:
        sat = cur.get("saturated") or [0, 0, 0, 0]
        n_sat = sum(1 for v in sat if _num(v, 0.0))
        lines.append(f"{'commanded i        A':22s}{_row(cur['i'], marks=sat)}{_rate(s, 'currents')}"
                     f"{' * saturated' if n_sat else ''}{_age_note(cur)}")
    else:
        lines.append(f"{'commanded i        A':22s}  -")

    # law, driver, faults
    law = s.get("active_law")
    extra = []
    if ctrl.get("fallback_law") and ctrl["fallback_law"] != (law or "").split(" ")[0]:
        extra.append(f"fallback law {ctrl['fallback_law']}")
    if _num(ctrl.get("fallback_steps"), 0.0):
        extra.append(f"{int(_num(ctrl['fallback_steps']))} fallback steps")
    lines.append(f"law     {law if law else '- (no active_law yet)'}"
                 + (f"   ({', '.join(extra)})" if extra else ""))
    driver = s.get("driver") or plate.get("driver")
    trips = _num(plate.get("driver_trips"), 0.0)
    lines.append(f"driver  {driver if driver else '-'}" + (f"   ({int(trips)} trips)" if trips else ""))
    faults = s.get("faults")
    if faults is None:
        lines.append("faults  -")
    elif isinstance(faults, str):
        lines.append(f"faults  (unreadable: {faults})")
    elif not faults:
        lines.append("faults  none")
    else:
        for k, f in enumerate(faults):
            head = "faults  " if k == 0 else "        "
            state = str(f.get("state", "?"))
            lines.append(f"{head}{state.upper():9s} {_fault_text(f)}")

    # timing
    lines.append(f"timing  deadline misses {plate.get('deadline_misses', '-')}   miss ratio "
                 f"{plate.get('miss_ratio', '-')}   lockstep timeouts {plate.get('lockstep_timeouts', '-')}   "
                 f"rejected commands {plate.get('rejected_commands', '-')}")

    # nodes
    lines.append("nodes")
    for name in _node_order(diags):
        d = diags.get(name)
        if d is None:
            lines.append(f"  {name:12s}{'-':7s}no diagnostics yet")
            continue
        age = _num(d.get("age"), 0.0)
        level = str(d.get("level", "?")).upper()
        msg = " ".join(str(d.get("message", "")).split())
        if age > STALE_S:
            lines.append(f"  {name:12s}{'STALE':7s}no diagnostics for {age:.0f} s (last: {level} {msg})")
        else:
            lines.append(f"  {name:12s}{level:7s}{msg}")
    return "\n".join(lines)


# ---------------------------------------------------------------- the ROS side


class _Counter:
    """The newest raw message of a topic, the number received and a rate over a window of >= 1 s."""

    def __init__(self):
        self.data = None
        self.t = None
        self.n = 0
        self._win = None  # (t, n)
        self.rate = None

    def __call__(self, data) -> None:
        self.data = data
        self.t = time.monotonic()
        self.n += 1
        if self._win is None:
            self._win = (self.t, self.n)

    def update_rate(self, now: float):
        if self._win is None:
            return None
        t0, n0 = self._win
        if now - t0 >= 0.5 and self.n > n0:
            self.rate = (self.n - n0) / (now - t0)
        if now - t0 >= 1.0:
            self._win = (now, self.n)
        return self.rate


class Monitor:
    """The subscriptions of `maglev monitor` on their own context and node."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        from maglev_msgs_py import qos

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f"maglev_monitor_{os.getpid()}", context=self.context,
                                      start_parameter_services=False)
        try:
            from rclpy.experimental import EventsExecutor
            self.executor = EventsExecutor(context=self.context)
        except ImportError:  # pragma: no cover - older rclpy
            from rclpy.executors import SingleThreadedExecutor
            self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.t0 = time.monotonic()
        self.data = {key: _Counter() for key in _DATA_TOPICS}
        for key, topic in _DATA_TOPICS.items():
            self.node.create_subscription(JointState, topic, self.data[key], qos.DATA, raw=True)
        self.latched: dict = {}
        for key, topic in (("active_law", contract.ACTIVE_LAW), ("driver", contract.DRIVER),
                           ("faults", contract.FAULTS)):
            self.node.create_subscription(String, topic, lambda msg, k=key: self.latched.__setitem__(k, msg.data),
                                          qos.LATCHED)
        self.diags: dict = {}
        self.node.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, self._on_diagnostics, qos.DIAGNOSTICS)
        self._decoded: dict = {}
        self._JointState = JointState

    def _on_diagnostics(self, msg) -> None:
        now = time.monotonic()
        for st in msg.status:
            name = st.name[len("maglev/"):] if st.name.startswith("maglev/") else st.name
            level = st.level
            level = level[0] if isinstance(level, (bytes, bytearray)) else int(level)
            self.diags[name] = {"level": _LEVEL_NAMES.get(level, str(level)), "message": st.message,
                                "values": {kv.key: kv.value for kv in st.values}, "t": now}

    def spin(self, seconds: float, stop) -> None:
        end = time.monotonic() + seconds
        while not stop() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def anything(self) -> bool:
        return bool(self.diags or self.latched or any(c.n for c in self.data.values()))

    def complete(self) -> bool:
        """Everything a full snapshot shows has arrived once."""
        return (all(n in self.diags for n in contract.NODES) and all(c.n for c in self.data.values())
                and {"active_law", "driver", "faults"} <= set(self.latched))

    def _decode(self, key: str):
        from rclpy.serialization import deserialize_message

        from maglev_msgs_py import convert
        c = self.data[key]
        if c.data is None:
            return None
        cached = self._decoded.get(key)
        if cached is not None and cached[0] is c.data:
            out = dict(cached[1])
        else:
            try:
                msg = deserialize_message(bytes(c.data), self._JointState)
                out = {k: (v.tolist() if hasattr(v, "tolist") else v)
                       for k, v in convert.msg_to_values(msg, _DATA_SPECS[key]).items()}
                out["stamp"] = convert.stamp_ns(msg) * 1e-9
            except Exception as exc:  # noqa: BLE001 - a foreign or malformed message: show why
                out = {"error": str(exc)}
            self._decoded[key] = (c.data, out)
            out = dict(out)
        out["age"] = time.monotonic() - c.t
        return out

    def snapshot(self) -> dict:
        now = time.monotonic()
        faults = self.latched.get("faults")
        if faults is not None:
            try:
                faults = json.loads(faults)
                if not isinstance(faults, list):
                    faults = str(faults)
            except ValueError:
                pass  # shown as unreadable text
        return {"domain_id": os.environ.get("ROS_DOMAIN_ID") or "0", "elapsed": now - self.t0,
                **{key: self._decode(key) for key in self.data},
                "rates": {key: c.update_rate(now) for key, c in self.data.items()},
                "active_law": self.latched.get("active_law"), "driver": self.latched.get("driver"),
                "faults": faults,
                "diagnostics": {name: {**{k: v for k, v in d.items() if k != "t"}, "age": now - d["t"]}
                                for name, d in self.diags.items()}}

    def close(self) -> None:
        try:
            self.executor.shutdown()
        finally:
            self.node.destroy_node()
            self.rclpy.try_shutdown(context=self.context)


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not v > 0 or math.isinf(v):
        raise argparse.ArgumentTypeError(f"{text} must be a positive number")
    return v


def add_arguments(sub) -> None:
    m = sub.add_parser("monitor", help="live terminal view of the running graph (gaps, currents, law, faults, health)",
                       description="A live view of the maglev graph on ROS_DOMAIN_ID: gaps, currents, active law, "
                                   "driver, faults, deadline misses and every node's diagnostics.")
    m.add_argument("--rate", type=_positive, default=4.0, metavar="HZ", help="refresh rate, Hz (default 4)")
    m.add_argument("--once", action="store_true",
                   help="wait for the graph (the plate's diagnostics), print one snapshot and exit")
    m.add_argument("--timeout", type=_positive, default=10.0, metavar="S",
                   help="--once: how long to wait for the graph, s (default 10)")
    m.set_defaults(func=run)


def _loop(mon: Monitor, args, out, stop) -> int:
    domain = os.environ.get("ROS_DOMAIN_ID") or "0"
    if args.once:
        deadline = time.monotonic() + args.timeout
        while not stop() and time.monotonic() < deadline and contract.PLATE_NODE not in mon.diags:
            mon.spin(0.1, stop)
        if stop():
            return 0
        if contract.PLATE_NODE in mon.diags:  # the rest of the graph follows within about a second
            grace = min(deadline, time.monotonic() + ONCE_GRACE_S)
            while not stop() and time.monotonic() < grace and not mon.complete():
                mon.spin(0.1, stop)
            mon.spin(0.3, stop)  # a window for the message rates
        if not mon.anything():
            print(f"maglev: error: no maglev graph on ROS_DOMAIN_ID={domain} (nothing on /diagnostics or "
                  f"{contract.NAMESPACE} within {args.timeout:g} s; is `maglev launch` running on this domain?)",
                  file=sys.stderr)
            return 1
        if contract.PLATE_NODE not in mon.diags:
            print(f"maglev: warning: no diagnostics from {contract.NAMESPACE}/{contract.PLATE_NODE} within "
                  f"{args.timeout:g} s", file=sys.stderr)
        out.write(render(mon.snapshot()) + "\n")
        out.flush()
        return 0
    tty = os.isatty(out.fileno())
    period = 1.0 / args.rate
    first = True
    while not stop():
        mon.spin(period, stop)
        if stop():
            break
        text = render(mon.snapshot())
        if tty:
            out.write(CLEAR + text + "\n")
        else:
            out.write(("" if first else "\n") + text + "\n")
        out.flush()
        first = False
    return 0


def run(args) -> int:
    """The middleware may log to stdout at any time: only the view reaches the real stdout (stdout.answers_only)."""
    from .stdout import answers_only, start_ros
    stopped: list = []
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, lambda *_: stopped.append(True))
    mon = None
    try:
        with answers_only() as out:
            mon = start_ros(Monitor)
            if mon is None:
                return 2
            try:
                return _loop(mon, args, out, lambda: bool(stopped))
            finally:
                mon.close()
    except KeyboardInterrupt:
        return 0
    except BrokenPipeError:  # `maglev monitor | head`
        return 0
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)

"""A live terminal view of the running graph (what `maglev monitor [--rate HZ] [--once] [--timeout S]` shows).

One rclpy node on its own context (:class:`Monitor`, a graph Client) subscribes to the truth (plate/state), the
estimates (measured y), the commanded currents, the latched status topics
(active law, driver, faults) and /diagnostics. The ~1 kHz data topics are
taken as raw bytes by a callback that only keeps the newest message and counts
them (for the rates); they are deserialised once per refresh. The monitor is an
observer: it never holds the run back (it does not acknowledge, unlike a
recorder of the run), so when it falls behind it skips blocks, and it counts
them from the stamps (the line "observer").

:func:`render` turns a plain snapshot dict into the text (no rclpy), so it is
unit-testable. :func:`watch`: on a terminal the screen is cleared and redrawn
at the rate; when the output is not a terminal one snapshot is written per
refresh, separated by a blank line. :func:`once` waits for the plate's
diagnostics (at most the timeout), then returns one snapshot, or raises
GraphError when nothing of the graph arrives.

Snapshot layout (every entry may be missing or None)::

    {"domain_id": "0", "elapsed": s since start, "rate_hz": refresh rate,
     "plate_state": {"coil": [A]*4, "gap": [m]*4, "stamp": s, "age": s},
     "estimates": {"y": [m]*3, "valid": 1.0, "age": s},
     "currents": {"i": [A]*4, "saturated": [0/1]*4, "age": s},
     "rates": {"plate_state": Hz, "estimates": Hz, "currents": Hz},
     "skipped": {"plate_state": blocks, "estimates": blocks, "currents": blocks},
     "active_law": str, "driver": str, "faults": [fault dicts of plate/faults] or str,
     "diagnostics": {"plate_sim": {"level": "ok|warn|error|stale", "message": str,
                                   "values": {key: str}, "age": s}, ...}}
"""
from __future__ import annotations

import json
import math
import os
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from maglev_msgs_py import cdr, contract, convert, qos

from ..errors import GraphError
from .client import Client

try:
    from rclpy.experimental import EventsExecutor as _Executor
except ImportError:  # pragma: no cover - older rclpy
    from rclpy.executors import SingleThreadedExecutor as _Executor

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

    skipped = s.get("skipped") or {}
    if skipped:
        lines.append("observer skipped " + ", ".join(f"{k} {int(v)}" for k, v in skipped.items())
                     + " blocks (a monitor never holds the run back)")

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
    """The newest raw message of a topic, the number received, a rate over a window of >= 1 s, and the blocks
    skipped: missing between consecutive stamps, in units of the smallest stamp spacing seen (the block period)."""

    def __init__(self):
        self.data = None
        self.t = None
        self.n = 0
        self._win = None  # (t, n)
        self.rate = None
        self.skipped = 0
        self._stamp = None
        self._period = None

    def __call__(self, data) -> None:
        self.data = data
        self.t = time.monotonic()
        self.n += 1
        stamp = cdr.leading_stamp(data)
        if stamp is not None:
            if self._stamp is not None and stamp > self._stamp:
                d = stamp - self._stamp
                if self._period is None or d < self._period:
                    self._period = d
                self.skipped += round(d / self._period) - 1
            if self._stamp is None or stamp > self._stamp:
                self._stamp = stamp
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


class Monitor(Client):
    """The subscriptions of `maglev monitor` on their own context and node."""

    def __init__(self):
        super().__init__(f"maglev_monitor_{os.getpid()}", parameter_services=False, signals=False,
                         executor=_Executor)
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

    def _on_diagnostics(self, msg) -> None:
        now = time.monotonic()
        for st in msg.status:
            name = st.name[len("maglev/"):] if st.name.startswith("maglev/") else st.name
            level = st.level
            level = level[0] if isinstance(level, (bytes, bytearray)) else int(level)
            self.diags[name] = {"level": _LEVEL_NAMES.get(level, str(level)), "message": st.message,
                                "values": {kv.key: kv.value for kv in st.values}, "t": now}

    def anything(self) -> bool:
        return bool(self.diags or self.latched or any(c.n for c in self.data.values()))

    def complete(self) -> bool:
        """Everything a full snapshot shows has arrived once."""
        return (all(n in self.diags for n in contract.NODES) and all(c.n for c in self.data.values())
                and {"active_law", "driver", "faults"} <= set(self.latched))

    def _decode(self, key: str):
        c = self.data[key]
        if c.data is None:
            return None
        cached = self._decoded.get(key)
        if cached is not None and cached[0] is c.data:
            out = dict(cached[1])
        else:
            try:
                msg = deserialize_message(bytes(c.data), JointState)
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
                "skipped": {key: c.skipped for key, c in self.data.items()},
                "active_law": self.latched.get("active_law"), "driver": self.latched.get("driver"),
                "faults": faults,
                "diagnostics": {name: {**{k: v for k, v in d.items() if k != "t"}, "age": now - d["t"]}
                                for name, d in self.diags.items()}}

def once(mon: Monitor, timeout: float, stop) -> tuple[dict, str]:
    """Wait (at most `timeout` s) for the plate's diagnostics and the rest of the graph: (snapshot, warning).

    warning: "" or what did not arrive. GraphError when nothing of the graph arrived at all.
    """
    deadline = time.monotonic() + timeout
    while not stop() and time.monotonic() < deadline and contract.PLATE_NODE not in mon.diags:
        mon.spin(0.1, stop)
    if contract.PLATE_NODE in mon.diags:  # the rest of the graph follows within about a second
        grace = min(deadline, time.monotonic() + ONCE_GRACE_S)
        while not stop() and time.monotonic() < grace and not mon.complete():
            mon.spin(0.1, stop)
        mon.spin(0.3, stop)  # a window for the message rates
    if not mon.anything() and not stop():
        domain = os.environ.get("ROS_DOMAIN_ID") or "0"
        raise GraphError(f"no maglev graph on ROS_DOMAIN_ID={domain} (nothing on /diagnostics or "
                         f"{contract.NAMESPACE} within {timeout:g} s; is `maglev launch` running on this domain?)")
    warning = "" if contract.PLATE_NODE in mon.diags else \
        f"no diagnostics from {contract.NAMESPACE}/{contract.PLATE_NODE} within {timeout:g} s"
    return mon.snapshot(), warning


def watch(mon: Monitor, rate: float, out, stop) -> None:
    """Write a snapshot `rate` times a second to `out` until ``stop()``: redrawn on a terminal, else one after
    the other, separated by a blank line."""
    tty = os.isatty(out.fileno())
    period = 1.0 / rate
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

"""The channels of the live view: one JSON-schema channel per thing a control engineer plots.

Every channel is JSON with a JSON schema, which Foxglove's Plot, State Transitions, Indicator
and Raw Messages panels read. Values are SI (m, A, m/s^2), as on the graph's topics; ``t`` is the
message's stamp in s (sim time in lockstep), which is also the message's log time.

===========================  ===============================  ==========================================
channel                      from (maglev_msgs_py.contract)   fields
===========================  ===============================  ==========================================
/maglev/view/sensor1..3      COMMAND + ESTIMATES (y)          y, y_hat, y_r, e_hat, f_hat, input, law
/maglev/view/currents        CURRENTS                         i[4] commanded, saturated[4], any_saturated
/maglev/view/plate           PLATE_STATE                      coil[4] currents in the coils, gap[4]
/maglev/view/status          ACTIVE_LAW, DRIVER, FAULTS       active_law, driver, driver_state, faults
/diagnostics                 DIAGNOSTICS                      diagnostic_msgs/DiagnosticArray as JSON
===========================  ===============================  ==========================================

The data channels (sensor, currents, plate) come from the ~1 kHz control-step topics and are
decimated by their stamps to ``rate`` Hz (:class:`maglev_msgs_py.decimate.Decimator`; 0: every
message); at the default rate they come from the graph's decimated copies (contract.DECIMATED). The status
channel is sent on every change and again every :data:`STATUS_PERIOD_S` (so a late client and
the State Transitions panel have it); /diagnostics at the graph's own 1 Hz.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass

from maglev_msgs_py import contract
from maglev_msgs_py.cdr import SampledValuesCodec, ValuesCodec

from maglev_control.laws import LAWS

#: The default rate of the data channels, Hz (`maglev view --rate`).
DEFAULT_RATE_HZ = contract.DECIMATED_RATE_HZ
#: The status channel is sent again after this long without a change, s (wall clock).
STATUS_PERIOD_S = 0.5
#: The input kinds a command can carry (contract.command_spec).
COMMAND_KINDS = ("v", "F", "u", "i")
#: The sensors (controlled coordinates y_1..y_3) that get a channel of their own.
SENSORS = (1, 2, 3)

_NUM = {"type": "number"}


def _vector(n: int, what: str) -> dict:
    return {"type": "array", "items": _NUM, "minItems": n, "maxItems": n, "description": what}


def _schema(title: str, properties: dict) -> dict:
    return {"title": title, "type": "object", "properties": {"t": {"type": "number", "description": "stamp, s"},
                                                             **properties}}


@dataclass(frozen=True)
class ChannelSpec:
    """One channel of the view.

    Parameters
    ----------
    topic : str
        The Foxglove channel's topic.
    sources : tuple of str
        The ROS topics it is made from (names of maglev_msgs_py.contract).
    schema : dict
        Its JSON schema.
    decimated : bool
        Whether it follows ``--rate`` (the ~1 kHz data topics) or is sent as it comes.
    schema_name : str
        The schema's name (the ROS type for /diagnostics, which Foxglove's Diagnostics panel looks for).
    """

    topic: str
    sources: tuple
    schema: dict
    decimated: bool
    schema_name: str = ""


SENSOR_SCHEMA = _schema("maglev sensor channel", {
    "y": {"type": "number", "description": "measured y_k (conditioned), m"},
    "y_hat": {"type": "number", "description": "filtered measurement y_hat_k of the active law, m"},
    "y_r": {"type": "number", "description": "reference y_r,k, m"},
    "e_hat": {"type": "number", "description": "tracking error e_hat_k = y_hat_k - y_r,k, m"},
    "f_hat": {"type": "number", "description": "disturbance estimate f_hat_k, m/s^2"},
    "input": {"type": "number", "description": "the active law's input on channel k (kind in input_kind)"},
    "input_kind": {"type": "string", "description": "v (m/s^2), F (N), u ((i/h)^2, A^2/m^2) or i (A)"},
    "law": {"type": "string", "description": "the law that produced this step (land: the gentle landing)"},
    "fallback": {"type": "boolean", "description": "the fallback law took over"}})
CURRENTS_SCHEMA = _schema("maglev commanded currents", {
    "i": _vector(4, "commanded currents i_1..i_4, A"),
    "saturated": {"type": "array", "items": {"type": "boolean"}, "description": "magnet j at its current limit"},
    "any_saturated": {"type": "boolean", "description": "some magnet at its limit"}})
PLATE_SCHEMA = _schema("maglev plate truth", {
    "coil": _vector(4, "currents in the coils i_1..i_4 (the driver's output), A"),
    "gap": _vector(4, "air gaps h_1..h_4 at the magnets, m")})
STATUS_SCHEMA = {"title": "maglev status", "type": "object", "properties": {
    "active_law": {"type": "string", "description": "law in charge, or '<fallback> (fallback)'"},
    "driver": {"type": "string", "description": "the current driver's status text"},
    "driver_state": {"type": "string", "description": "armed, ramping or disarmed"},
    "faults": {"type": "array", "items": {"type": "object"}, "description": "active and scheduled faults"},
    "active_faults": {"type": "integer", "description": "number of active faults"},
    "fault_text": {"type": "string", "description": "the faults in one line ('none' when there are none)"}}}
DIAGNOSTICS_SCHEMA = {"title": "diagnostic_msgs/msg/DiagnosticArray", "type": "object", "properties": {
    "header": {"type": "object", "properties": {
        "stamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "frame_id": {"type": "string"}}},
    "status": {"type": "array", "items": {"type": "object", "properties": {
        "level": {"type": "integer"}, "name": {"type": "string"}, "message": {"type": "string"},
        "hardware_id": {"type": "string"},
        "values": {"type": "array", "items": {"type": "object", "properties": {
            "key": {"type": "string"}, "value": {"type": "string"}}}}}}}}}

SENSOR_TOPIC = "/maglev/view/sensor{k}"
CURRENTS_TOPIC = "/maglev/view/currents"
PLATE_TOPIC = "/maglev/view/plate"
STATUS_TOPIC = "/maglev/view/status"

#: Every channel of the view, in the order it is advertised.
CHANNELS = tuple(
    [ChannelSpec(SENSOR_TOPIC.format(k=k), (contract.COMMAND, contract.ESTIMATES), SENSOR_SCHEMA, True)
     for k in SENSORS]
    + [ChannelSpec(CURRENTS_TOPIC, (contract.CURRENTS,), CURRENTS_SCHEMA, True),
       ChannelSpec(PLATE_TOPIC, (contract.PLATE_STATE,), PLATE_SCHEMA, True),
       ChannelSpec(STATUS_TOPIC, (contract.ACTIVE_LAW, contract.DRIVER, contract.FAULTS), STATUS_SCHEMA, False),
       ChannelSpec(contract.DIAGNOSTICS, (contract.DIAGNOSTICS,), DIAGNOSTICS_SCHEMA, False,
                   "diagnostic_msgs/msg/DiagnosticArray")])


def stamp_of(data: bytes) -> int | None:
    """The header stamp of a serialized (CDR) message with a header, ns; None if the bytes are too short.

    Parameters
    ----------
    data : bytes
        The message as it came from the middleware (4-byte encapsulation, then sec and nanosec).

    Returns
    -------
    int or None
        The stamp, read without deserialising the message (the decimator's cost per message).
    """
    if len(data) < 12:
        return None
    sec = int.from_bytes(data[4:8], "little", signed=True)
    nsec = int.from_bytes(data[8:12], "little")
    return sec * contract.NS_PER_S + nsec


class Decoders:
    """Codecs of the data topics' layouts (maglev_msgs_py.cdr), and their messages as the channels' dicts."""

    def __init__(self):
        # commands and currents held or with per-sample blocks (the controller's per_sample): the same values
        self.commands = {kind: SampledValuesCodec(contract.command_spec(kind), contract.COMMAND_SAMPLE_WIDTH)
                         for kind in COMMAND_KINDS}
        self._kind = COMMAND_KINDS[0]
        self.estimates = ValuesCodec(contract.ESTIMATES_SPEC)
        self.currents = SampledValuesCodec(contract.CURRENTS_SPEC, contract.CURRENTS_SAMPLE_WIDTH)
        self.plate = ValuesCodec(contract.PLATE_STATE_SPEC)

    def command(self, data: bytes):
        """(stamp ns, input kind, values) of a command, or None if it is none of the layouts (the last kind
        that matched is tried first: the law changes seldom)."""
        for kind in sorted(self.commands, key=lambda k: k != self._kind):
            out = self.commands[kind].decode(data)
            if out is not None:
                self._kind = kind
                return out[0], kind, out[1]
        return None

    def sensors(self, command: bytes, estimates: bytes | None) -> tuple[int, list[dict]] | None:
        """The three sensor messages of one control step.

        Parameters
        ----------
        command : bytes
            The step's command (CDR).
        estimates : bytes or None
            The newest estimates (CDR), for the measured y; None or another layout leaves y as NaN.

        Returns
        -------
        (int, list of dict) or None
            The stamp (ns) and one dict per sensor in :data:`SENSOR_SCHEMA`; None when `command` is not a
            command of the contract.
        """
        got = self.command(command)
        if got is None:
            return None
        stamp, kind, v = got
        est = self.estimates.decode(estimates) if estimates is not None else None
        y = est[1]["y"] if est is not None else [math.nan] * 3
        code = int(v["law"]) if math.isfinite(v["law"]) else -1
        law = LAWS[code] if 0 <= code < len(LAWS) else "land"
        t = stamp / contract.NS_PER_S
        return stamp, [{"t": t, "y": _f(y[k]), "y_hat": _f(v["y_hat"][k]), "y_r": _f(v["y_r"][k]),
                        "e_hat": _f(v["e_hat"][k]), "f_hat": _f(v["f_hat"][k]), "input": _f(v[kind][k]),
                        "input_kind": kind, "law": law, "fallback": bool(v["fallback"] > 0.5)}
                       for k in range(len(SENSORS))]

    def currents_msg(self, data: bytes) -> tuple[int, dict] | None:
        """(stamp ns, dict in :data:`CURRENTS_SCHEMA`) of a CURRENTS message, None for another layout."""
        out = self.currents.decode(data)
        if out is None:
            return None
        stamp, v = out
        sat = [bool(x > 0.5) for x in v["saturated"]]
        return stamp, {"t": stamp / contract.NS_PER_S, "i": [_f(x) for x in v["i"]], "saturated": sat,
                       "any_saturated": any(sat)}

    def plate_msg(self, data: bytes) -> tuple[int, dict] | None:
        """(stamp ns, dict in :data:`PLATE_SCHEMA`) of a PLATE_STATE message, None for another layout."""
        out = self.plate.decode(data)
        if out is None:
            return None
        stamp, v = out
        return stamp, {"t": stamp / contract.NS_PER_S, "coil": [_f(x) for x in v["coil"]],
                       "gap": [_f(x) for x in v["gap"]]}


def _f(x) -> float | None:
    """A float for JSON: NaN and infinities (which JSON has not) become None."""
    x = float(x)
    return x if math.isfinite(x) else None


def status_msg(active_law: str | None, driver: str | None, faults: str | None) -> dict:
    """The status channel's message from the three latched strings (None: not received yet).

    Parameters
    ----------
    active_law, driver : str or None
        The texts of ACTIVE_LAW and DRIVER.
    faults : str or None
        The JSON text of FAULTS (a list of fault dicts); text that is not such a list is shown as it is.

    Returns
    -------
    dict
        In :data:`STATUS_SCHEMA`.
    """
    listed: list = []
    text = "-" if faults is None else "none"
    if faults is not None:
        try:
            parsed = json.loads(faults)
            listed = [f for f in parsed if isinstance(f, dict)] if isinstance(parsed, list) else []
            if not isinstance(parsed, list):
                text = f"unreadable: {faults}"
        except ValueError:
            text = f"unreadable: {faults}"
    active = [f for f in listed if str(f.get("state", "")) == "active"]
    if listed:
        text = "; ".join(f"{f.get('state', '?')} {f.get('kind', '?')}"
                         + (f" ch {f['channel']}" if f.get("channel") is not None else "") for f in listed)
    return {"active_law": active_law or "-", "driver": driver or "-",
            "driver_state": contract.driver_state(driver) if driver else "-",
            "faults": listed, "active_faults": len(active), "fault_text": text}


def diagnostics_msg(msg) -> dict:
    """A diagnostic_msgs/DiagnosticArray (an rclpy or a rosbags message) as the JSON of :data:`DIAGNOSTICS_SCHEMA`.

    Parameters
    ----------
    msg : DiagnosticArray
        The message (``header.stamp``, ``status[]`` with level, name, message, hardware_id, values).

    Returns
    -------
    dict
        The same fields; the level as an integer (0 OK, 1 WARN, 2 ERROR, 3 STALE).
    """
    def level(v) -> int:
        return v[0] if isinstance(v, (bytes, bytearray)) else int(v)
    s = msg.header.stamp
    return {"header": {"stamp": {"sec": int(s.sec), "nsec": int(s.nanosec)}, "frame_id": msg.header.frame_id},
            "status": [{"level": level(st.level), "name": st.name, "message": st.message,
                        "hardware_id": st.hardware_id,
                        "values": [{"key": kv.key, "value": kv.value} for kv in st.values]} for st in msg.status]}

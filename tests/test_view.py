"""`maglev view` (through `maglev launch --view`) against a real lockstep graph, with a real Foxglove client.

One graph and one server for every check (a module-scoped fixture); the client is
tests/foxglove_client.py on the `websockets` package, speaking foxglove-sdk's protocol. The pure
part (channel table, decimation, parameter names and the checks of a client's input) is tested
without a graph at the top.
"""
from __future__ import annotations

import json
import math
import socket

import pytest

from maglev_bringup.view import channels as ch
from maglev_bringup.view import params as vp
from maglev_msgs_py import contract

# ---------------------------------------------------------------- the pure part


def test_stamp_and_layouts_read_from_the_bytes():
    from maglev_msgs_py.cdr import ValuesCodec
    import numpy as np
    spec = contract.command_spec("v")
    values = np.arange(sum(spec.values()), dtype=float)
    data = ValuesCodec(spec).encode(1_234_000_000, values)
    assert ch.stamp_of(data) == 1_234_000_000
    stamp, msgs = ch.Decoders().sensors(data, None)
    assert stamp == 1_234_000_000 and len(msgs) == 3
    assert msgs[0]["input_kind"] == "v" and msgs[0]["input"] == 0.0 and msgs[1]["y_r"] == values[8]
    assert msgs[0]["y"] is None  # no estimates yet: JSON null, not NaN
    assert ch.Decoders().currents_msg(data) is None  # another layout: not decoded
    assert ch.stamp_of(b"\x00\x01") is None
    # a per-sample command (the controller's per_sample: 32 samples in velocity) shows the same values
    from maglev_msgs_py.cdr import JointStateCodec
    block = JointStateCodec(contract.flat_names(spec), values.size, contract.COMMAND_SAMPLE_WIDTH * 32)
    sampled = block.encode(1_234_000_000, values, np.ones(contract.COMMAND_SAMPLE_WIDTH * 32), np.zeros(0))
    assert ch.Decoders().sensors(sampled, None) == (stamp, msgs)


def test_status_and_diagnostics_messages():
    s = ch.status_msg("mfc_u", "armed", json.dumps([{"kind": "sensor_step", "channel": 1, "state": "active"}]))
    assert s["active_faults"] == 1 and s["driver_state"] == "armed" and "sensor_step" in s["fault_text"]
    assert ch.status_msg(None, None, "not json")["fault_text"].startswith("unreadable")
    assert ch.status_msg("mbc", "armed", "[]")["fault_text"] == "none"


def test_parameter_names_and_client_values():
    assert vp.full_name("controller", "kp") == "/maglev/controller.kp"
    assert vp.split("/maglev/plate_sim.faults.sensor_step.value") == ("plate_sim", "faults.sensor_step.value")
    for bad, why in (("/maglev/nobody.kp", "no node /maglev/nobody"), ("kp", "is not /maglev/<node>.<parameter>"),
                     ("/maglev/controller", "is not"), ("", "is not")):
        with pytest.raises(ValueError, match=why):
            vp.split(bad)
    assert vp.from_client([1, 2.5]) == [1.0, 2.5]
    for bad in (None, {"a": 1}, [1, "x"], [[1]]):
        with pytest.raises(ValueError):
            vp.from_client(bad)
    per_node, refused = vp.plan_set([("/maglev/controller.kp", 5), ("/maglev/x.y", 1), ("/maglev/controller.kd", None)])
    assert per_node == {"controller": {"kp": 5}} and [r[0] for r in refused] == ["/maglev/x.y", "/maglev/controller.kd"]
    assert vp.to_view(float("nan")) == "nan" and vp.to_view((1, 2)) == [1, 2]
    assert "has no such parameter" in vp.reason("controller", "nope", "Invalid access to undeclared parameter(s): []")


def test_the_shipped_layout_names_only_channels_fields_and_services_the_view_has():
    from maglev_bringup.cli.view import LAYOUT
    from maglev_bringup.graph.view import SERVICES
    layout = json.loads(LAYOUT.read_text())
    topics = {spec.topic: spec for spec in ch.CHANNELS}

    def panels(node):
        return [node] if isinstance(node, str) else panels(node["first"]) + panels(node["second"])
    used = panels(layout["layout"])
    assert sorted(used) == sorted(layout["configById"])
    kinds = {p.split("!")[0] for p in used}
    assert {"Plot", "StateTransitions", "Indicator", "DiagnosticSummary", "Parameters", "CallService"} <= kinds
    paths = [p["value"] for c in layout["configById"].values() for p in c.get("paths", [])]
    paths += [c["path"] for c in layout["configById"].values() if "path" in c]
    for path in paths:
        topic, _, field = path.partition(".")
        field = field.split("[")[0]
        assert topic in topics and field in topics[topic].schema["properties"], path
    assert {c["serviceName"] for k, c in layout["configById"].items() if k.startswith("CallService")} <= set(SERVICES)
    assert "/maglev/view/sensor3.e_hat" in paths and "/maglev/view/currents.i[3]" in paths


def test_view_command_line():
    from maglev_bringup import cli
    for argv in (["view", "--rate", "-1"], ["view", "--rate", "inf"], ["view", "--port", "70000"]):
        with pytest.raises(SystemExit) as exc:
            cli.build_parser().parse_args(argv)
        assert exc.value.code == 2
    assert cli.build_parser().parse_args(["view", "--full-rate"]).rate == 0.0
    assert cli.build_parser().parse_args(["view"]).rate == ch.DEFAULT_RATE_HZ


@pytest.mark.graph
def test_a_port_in_use_is_one_error_line():
    import subprocess
    import sys

    from graph_harness import ros_env, unique_domain_id
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        r = subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "view", "--port", str(busy.getsockname()[1])],
                           env=ros_env(unique_domain_id()), capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("maglev: error: cannot start the Foxglove server on "), r.stderr


# ---------------------------------------------------------------- against a graph

DATA_CHANNELS = [ch.SENSOR_TOPIC.format(k=k) for k in ch.SENSORS] + [ch.CURRENTS_TOPIC, ch.PLATE_TOPIC]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def viewed():
    """(graph, test node, client, url): a lockstep graph with `--view`, and a Foxglove client connected to it."""
    from foxglove_client import FoxgloveClient
    from graph_harness import GraphProcess, TestNode, unique_domain_id
    dom = unique_domain_id()
    port = _free_port()
    with GraphProcess(mode="lockstep", domain_id=dom, args=["--container", "--view", "--view-port", str(port)]) \
            as graph, TestNode(dom) as t:
        graph.wait_ready(t, timeout=90)
        client = FoxgloveClient(f"ws://127.0.0.1:{port}", timeout=90)
        try:
            yield graph, t, client, f"ws://127.0.0.1:{port}"
        finally:
            client.close()


def _latest(client, topic):
    msgs = client.messages.get(topic) or []
    return msgs[-1] if msgs else None


@pytest.mark.graph
def test_channels_advertised_and_the_plate_hovers_at_2_mm(viewed):
    graph, t, client, _ = viewed
    want = {spec.topic for spec in ch.CHANNELS}
    t.wait_for(lambda: want <= client.topics(), 30, "every channel advertised")
    diag = next(c for c in client.channels.values() if c["topic"] == contract.DIAGNOSTICS)
    assert diag["schemaName"] == "diagnostic_msgs/msg/DiagnosticArray" and diag["encoding"] == "json"
    services = set(contract.INJECT_SERVICE.values()) | {contract.CLEAR_FAULTS, contract.REARM}
    t.wait_for(lambda: set(client.services) == services, 30, "the fault services advertised",
               detail=lambda: f"advertised: {sorted(client.services)}")

    def hovering():
        p = _latest(client, ch.PLATE_TOPIC)
        return p is not None and p["t"] > 2.5 and all(1.8e-3 < g < 2.2e-3 for g in p["gap"])
    t.wait_for(hovering, 120, "the plate at about 2 mm after the lift-off, on the view's plate channel",
               detail=lambda: f"latest plate message: {_latest(client, ch.PLATE_TOPIC)}")
    t.wait_for(lambda: all(len(client.messages[c]) >= 50 for c in DATA_CHANNELS), 60, "50 messages per data channel",
               detail=lambda: str({c: len(client.messages[c]) for c in DATA_CHANNELS}))
    s1 = _latest(client, ch.SENSOR_TOPIC.format(k=1))
    assert abs(s1["y"] - 2e-3) < 2e-4 and abs(s1["y_r"] - 2e-3) < 1e-6 and abs(s1["e_hat"]) < 1e-4
    cur = _latest(client, ch.CURRENTS_TOPIC)
    assert len(cur["i"]) == 4 and all(math.isfinite(i) for i in cur["i"]) and len(cur["saturated"]) == 4
    stamps = [m["t"] for m in client.messages[ch.PLATE_TOPIC][-50:]]
    steps = {round((b - a) * 1e3, 6) for a, b in zip(stamps, stamps[1:])}
    assert min(steps) >= 4.0 - 1e-6  # 250 Hz of stamps: a message per 4 ms of sim time at most
    t.wait_for(lambda: client.messages[contract.DIAGNOSTICS], 30, "diagnostics on the view")
    assert {"status", "header"} <= set(client.messages[contract.DIAGNOSTICS][-1])


@pytest.mark.graph
def test_law_switch_from_the_client_and_a_refused_value(viewed):
    graph, t, client, _ = viewed
    client.send_json({"op": "getParameters", "parameterNames": [], "id": "all"})
    got = t.wait_for(lambda: next((m for m in client.ops["parameterValues"] if m.get("id") == "all"), None), 60,
                     "every node's parameters")
    names = {p["name"] for p in got["parameters"]}
    assert {"/maglev/controller.law", "/maglev/controller.kp", "/maglev/plate_sim.faults.sensor_step.value"} <= names
    assert {n.split(".")[0] for n in names} == {f"{contract.NAMESPACE}/{n}" for n in contract.NODES}

    client.send_json({"op": "setParameters", "parameters": [{"name": "/maglev/controller.law", "value": "mfc_u"}],
                      "id": "law"})
    t.wait_for(lambda: t.get_param("controller", "law") == "mfc_u", 30, "law mfc_u (the node's own get_parameters)")
    t.wait_for(lambda: (_latest(client, ch.STATUS_TOPIC) or {}).get("active_law") == "mfc_u", 30,
               "active law mfc_u on the status channel")
    t.wait_for(lambda: (_latest(client, ch.SENSOR_TOPIC.format(k=2)) or {}).get("law") == "mfc_u", 30,
               "sensor messages from mfc_u")

    kp = t.get_param("controller", "kp")
    client.send_json({"op": "setParameters", "parameters": [{"name": "/maglev/controller.kp", "value": -5.0}],
                      "id": "bad"})
    status = client.wait_status("/maglev/controller.kp: refused")
    assert "out of range" in status["message"] and status["level"] == 1
    answer = t.wait_for(lambda: next((m for m in client.ops["parameterValues"] if m.get("id") == "bad"), None), 30,
                        "the answer to the refused set")
    assert answer["parameters"] == [{"name": "/maglev/controller.kp", "type": "float64", "value": kp}]
    assert t.get_param("controller", "kp") == kp

    client.send_json({"op": "setParameters", "parameters": [{"name": "/maglev/controller.kp", "value": "fast"}]})
    client.wait_status("expected 'Type.DOUBLE'")
    client.send_json({"op": "setParameters", "parameters": [{"name": "/maglev/controller.nope", "value": 1.0}]})
    client.wait_status("unknown parameter nope: /maglev/controller has no such parameter")
    client.send_json({"op": "setParameters", "parameters": [{"name": "/maglev/nobody.kp", "value": 1.0}]})
    client.wait_status("no node /maglev/nobody")


@pytest.mark.graph
def test_fault_service_shows_in_the_plates_fault_status(viewed):
    from std_msgs.msg import String

    from maglev_msgs_py import qos
    graph, t, client, _ = viewed
    faults = t.subscribe_collect(contract.FAULTS, String, qos.LATCHED)
    call = client.call_service(contract.INJECT_SERVICE["sensor_step"])
    answer = t.wait_for(lambda: client.responses.get(call), 30, "the inject_sensor_step answer")
    assert answer["payload"]["success"] is True, answer
    t.wait_for(lambda: any("sensor_step" in m.data for m in faults), 30, "sensor_step in /maglev/plate/faults")
    t.wait_for(lambda: "sensor_step" in (_latest(client, ch.STATUS_TOPIC) or {}).get("fault_text", ""), 30,
               "sensor_step on the view's status channel")
    call = client.call_service(contract.CLEAR_FAULTS)
    assert t.wait_for(lambda: client.responses.get(call), 30, "the clear_faults answer")["payload"]["success"]
    t.wait_for(lambda: (_latest(client, ch.STATUS_TOPIC) or {}).get("fault_text") == "none", 30, "no faults")
    # a request that is not JSON, and a service that does not exist: a failure to this client, with the reason
    bad = client.call_service(contract.REARM, b"not json")
    t.wait_for(lambda: any(f["callId"] == bad and "must be a JSON object" in f["message"]
                           for f in client.ops["serviceCallFailure"]), 30, "a failure for a garbage request")
    unknown = client.call_service("", service_id=9999)
    t.wait_for(lambda: any(f["callId"] == unknown for f in client.ops["serviceCallFailure"]), 30,
               "a failure for an unknown service")


@pytest.mark.graph
def test_garbage_gets_a_status_and_the_graph_keeps_stepping(viewed):
    from foxglove_client import FoxgloveClient
    from sensor_msgs.msg import JointState

    from maglev_msgs_py import qos
    graph, t, client, url = viewed
    other = FoxgloveClient(url)
    try:
        t.wait_for(lambda: len(other.messages[ch.PLATE_TOPIC]) >= 5, 60, "the second client's data")
        before = len(other.statuses())
        client.send_text("{this is not json")
        client.wait_status("Invalid message")
        client.ws.send(b"\x09garbage")
        t.wait_for(lambda: len([s for s in client.statuses() if "Invalid message" in s["message"]]) >= 2, 30,
                   "a status for a garbage binary frame")
        # a client that goes away mid-stream
        third = FoxgloveClient(url)
        t.wait_for(lambda: third.messages[ch.PLATE_TOPIC], 60, "the third client's data")
        third.ws.socket.close()
        states = t.subscribe_collect(contract.PLATE_STATE, JointState, qos.DATA, raw=True)
        t.wait_for(lambda: len(states) >= 200, 60, "the graph still stepping (200 plate states)")
        n = len(other.messages[ch.PLATE_TOPIC])
        t.wait_for(lambda: len(other.messages[ch.PLATE_TOPIC]) >= n + 50, 60, "the other client still served")
        assert not [s for s in other.statuses()[before:] if "Invalid message" in s["message"]]
        n = len(client.messages[ch.PLATE_TOPIC])
        t.wait_for(lambda: len(client.messages[ch.PLATE_TOPIC]) >= n + 50, 60, "the garbage client still served")
        assert graph.alive()
    finally:
        other.close()


@pytest.mark.graph
def test_full_rate_takes_the_originals_every_control_step(viewed):
    """A second view, `maglev view --full-rate`, on the same graph: every control step (the originals, not the
    decimated copies the first view takes), 1 ms of stamps apart at M = 32; the first view's client goes on."""
    import subprocess
    import sys

    from foxglove_client import FoxgloveClient
    from graph_harness import ros_env
    graph, t, first, _ = viewed
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "maglev_bringup.cli", "view", "--full-rate", "--port", str(port)],
                            env=ros_env(graph.domain_id), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        client = FoxgloveClient(f"ws://127.0.0.1:{port}", timeout=90)
        try:
            topic = ch.PLATE_TOPIC
            t.wait_for(lambda: len(client.messages[topic]) >= 50, 90, "50 plate messages at full rate",
                       detail=lambda: f"{len(client.messages[topic])} so far")
            stamps = [m["t"] for m in client.messages[topic][-50:]]
            steps = sorted(round((b - a) * 1e3, 6) for a, b in zip(stamps, stamps[1:]))
            assert steps[len(steps) // 2] == pytest.approx(1.0), steps  # M / f_s = 1 ms: every step
            n = len(first.messages[topic])
            t.wait_for(lambda: len(first.messages[topic]) > n, 30, "the first view's client still served")
        finally:
            client.close()
    finally:
        proc.send_signal(2)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, proc.stderr.read()[-2000:]

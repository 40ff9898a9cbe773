"""The live view: a Foxglove WebSocket server on the running graph (what `maglev view` serves).

One rclpy node on its own context (:class:`View`, a graph :class:`~.client.Client`) subscribes to
the graph's topics (names from maglev_msgs_py.contract) and logs them to the channels of
:mod:`maglev_bringup.view.channels` through foxglove-sdk's server (``foxglove.start_server``).

- **Never holds the graph back.** At a rate up to contract.DECIMATED_RATE_HZ (the default) the view
  subscribes to the graph's decimated copies of the data topics (contract.DECIMATED: one message per
  1/250 s of stamps, sent in batches of 40 ms of stamps and only while someone listens), not to the
  ~1 kHz originals: each message to another process costs the node that publishes it a send. The
  data topics are taken as raw bytes with the observer QoS :data:`OBSERVER_QOS` (best effort): the
  graph's writers never wait for the view, and a view that falls behind loses its own samples, not
  the graph's. Their subscriptions belong to a second node that no executor waits on, so a message
  does not wake the view's Python: the middleware queues it and a timer drains the queues every
  :data:`DRAIN_PERIOD_S` (a woken observer at every message competes with the graph's nodes for the
  cores exactly when a step is due). Draining reads each stamp from the bytes and keeps one message
  per 1/rate s of stamps (:class:`maglev_msgs_py.decimate.Decimator`); only the kept ones are
  decoded and logged, with the measured y of the estimates of the same stamp. While no client has
  subscribed to a data channel nothing is taken or decoded.
- **Parameters** (``Capability.Parameters``): every node's parameters as ``/maglev/<node>.<name>``
  (:mod:`maglev_bringup.view.params`), read and set through the nodes' own parameter services
  (rclpy's AsyncParameterClient, as `maglev param`), so the nodes validate. A refused value is
  answered with the node's value as it stands and a status message (warning) that names the
  parameter and the node's reason; foxglove-sdk's Python API sends a status to every client,
  so the note is for all viewers (its id is ``param:<name>``, removed when a later set of the
  parameter succeeds).
- **Services** (``Capability.Services``): plate_sim's std_srvs/Trigger services (inject_<kind>,
  clear_faults, rearm), JSON request ``{}``, response ``{"success": bool, "message": str}``. A
  request that is not a JSON object, or a plate that does not answer, is a service-call failure
  with the reason, to that client.
- **Bad input**: a frame the protocol does not know, an unknown channel or service is answered
  by the SDK with a status (or a service-call failure) to that client alone; nothing reaches the graph.

The server's callbacks run on foxglove-sdk's threads while the executor spins in
:meth:`View.run`; they wait for the services' futures with a timeout (:data:`CALL_TIMEOUT_S`).
"""
from __future__ import annotations

import json
import os
import threading
import time

import foxglove
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from foxglove import Capability, MessageSchema, Parameter, ParameterType, Schema, Service, ServiceSchema, StatusLevel
from rcl_interfaces.msg import ParameterType as RosType
from rclpy.parameter import Parameter as RosParameter
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String, UInt8MultiArray
from std_srvs.srv import Trigger

from maglev_msgs_py import cdr, contract, qos
from maglev_msgs_py.decimate import Decimator
from maglev_msgs_py.node_tools import Throttled

from ..errors import GraphError
from ..view import channels as ch
from ..view import params as vp
from .client import Client

try:
    from rclpy.experimental import EventsExecutor as _Executor
except ImportError:  # pragma: no cover - older rclpy
    from rclpy.executors import SingleThreadedExecutor as _Executor

#: How often the data topics' queues are drained, s (wall clock).
DRAIN_PERIOD_S = 0.05
#: The data topics' QoS for the view: best effort, so the graph never waits for it; deep enough for
#: DRAIN_PERIOD_S of 1 kHz control steps several times over.
OBSERVER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=500, reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE)
#: How long a server callback waits for a node's parameter service or plate_sim's Trigger, s.
CALL_TIMEOUT_S = 5.0
#: The services bridged: name -> what it does.
SERVICES = {**{s: f"inject the fault {k} (settings: /maglev/plate_sim.faults.{k}.*)"
               for k, s in contract.INJECT_SERVICE.items()},
            contract.CLEAR_FAULTS: "clear every fault", contract.REARM: "re-arm the current driver"}
_TRIGGER_REQUEST = json.dumps({"title": "std_srvs/srv/Trigger_Request", "type": "object", "properties": {}})
_TRIGGER_RESPONSE = json.dumps({"title": "std_srvs/srv/Trigger_Response", "type": "object", "properties": {
    "success": {"type": "boolean"}, "message": {"type": "string"}}})
_DOUBLE_TYPES = (RosType.PARAMETER_DOUBLE, RosType.PARAMETER_DOUBLE_ARRAY)


def _wait(future, timeout: float, what: str):
    """The result of an rclpy future completed by the executor's thread; GraphError after `timeout` s."""
    done = threading.Event()
    future.add_done_callback(lambda _f: done.set())
    if not done.wait(timeout) and not future.done():
        future.cancel()
        raise GraphError(f"no answer from {what} within {timeout:g} s")
    return future.result()


class _Listener(foxglove.ServerListener):
    """foxglove-sdk's callbacks, handed to the :class:`View`."""

    def __init__(self, view: "View"):
        self.view = view

    def on_get_parameters(self, client, param_names, request_id=None):
        return self.view.get_parameters(list(param_names))

    def on_set_parameters(self, client, parameters, request_id=None):
        return self.view.set_parameters([(p.name, p.get_value()) for p in parameters])


class View(Client):
    """The live view's node and its Foxglove server.

    Parameters
    ----------
    host : str
        The address the server listens on (127.0.0.1: this machine only).
    port : int
        Its TCP port (0: any free port, see :attr:`port`).
    rate : float
        The data channels' rate, Hz of stamps; 0: every message.

    Raises
    ------
    GraphError
        If rclpy or the server cannot start (a port in use, say).
    ValueError
        For a negative or infinite rate.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, rate: float = ch.DEFAULT_RATE_HZ):
        self.dec = {"command": Decimator(rate), "currents": Decimator(rate), "plate": Decimator(rate)}
        super().__init__(f"maglev_view_{os.getpid()}", parameter_services=False, signals=False, executor=_Executor)
        self.rate = rate
        self.decoders = ch.Decoders()
        self.counts = {"command": 0, "currents": 0, "plate": 0, "sent": 0, "undecodable": 0}
        self.latest_ns = 0  #: newest data stamp seen (the log time of status and diagnostics)
        self._estimates: dict[int, bytes] = {}  #: stamp -> estimates of the steps drained last
        #: commands newer than every estimate of their drain (both published while it ran): sent at the next one
        self._later: list[bytes] = []
        self._latched = {"active_law": None, "driver": None, "faults": None}
        self._status_sent = None
        self._status_t = 0.0
        self._warn = Throttled(self.node.get_logger(), "warning")
        self.channels = {spec.topic: self._channel(spec) for spec in ch.CHANNELS}
        self._sensor_channels = [self.channels[ch.SENSOR_TOPIC.format(k=k)] for k in ch.SENSORS]
        self._data_channels = [self.channels[spec.topic] for spec in ch.CHANNELS if spec.decimated]
        n = self.node
        # the data topics on a node no executor waits on: drained by a timer (module docstring)
        self.data_node = rclpy.create_node(f"maglev_view_data_{os.getpid()}", context=self.context,
                                           start_parameter_services=False)
        # at rates up to the graph's decimated copies', their batches (contract.DECIMATED: one send per 40 ms of
        # stamps for the nodes that publish them); above it, or at every step, the originals
        self._batched = 0 < rate <= contract.DECIMATED_RATE_HZ
        source = (lambda t: contract.DECIMATED[t]) if self._batched else (lambda t: t)
        kind = UInt8MultiArray if self._batched else JointState
        self._data = [(self.data_node.create_subscription(kind, source(topic), lambda _m: None, OBSERVER_QOS,
                                                          raw=True), handler)
                      for topic, handler in ((contract.ESTIMATES, self._on_estimates),
                                             (contract.COMMAND, self._on_command),
                                             (contract.CURRENTS, self._on_currents),
                                             (contract.PLATE_STATE, self._on_plate))]
        n.create_timer(DRAIN_PERIOD_S, self._drain)
        for key, topic in (("active_law", contract.ACTIVE_LAW), ("driver", contract.DRIVER),
                           ("faults", contract.FAULTS)):
            n.create_subscription(String, topic, lambda msg, k=key: self._on_latched(k, msg.data), qos.LATCHED)
        n.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, self._on_diagnostics, qos.DIAGNOSTICS)
        n.create_timer(ch.STATUS_PERIOD_S, self._send_status)
        # clients made up front, on this thread: the server's threads only call them
        self._param_clients = {node: AsyncParameterClient(n, vp.node_path(node)) for node in contract.NODES}
        self._triggers = {name: n.create_client(Trigger, name) for name in SERVICES}
        self._lock = threading.Lock()
        try:
            self.server = foxglove.start_server(
                name="maglev", host=host, port=port,
                capabilities=[Capability.Parameters, Capability.Services, Capability.Time],
                server_listener=_Listener(self), supported_encodings=["json"], services=self._services())
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own kinds (address in use): one line
            self.close()
            raise GraphError(f"cannot start the Foxglove server on {host}:{port}: {' '.join(str(exc).split())}") \
                from None
        self.host = host
        self.port = self.server.port

    # ------------------------------------------------------------ channels
    @staticmethod
    def _channel(spec: ch.ChannelSpec) -> foxglove.Channel:
        if spec.schema_name:
            schema = Schema(name=spec.schema_name, encoding="jsonschema", data=json.dumps(spec.schema).encode())
            return foxglove.Channel(spec.topic, message_encoding="json", schema=schema)
        return foxglove.Channel(spec.topic, schema=spec.schema)

    def _drain(self) -> None:
        """Take what the data topics' queues hold (estimates first, for the commands of the same steps); nothing
        while no client has subscribed to a data channel (the queues keep only their newest messages)."""
        if not any(c.has_sinks() for c in self._data_channels):
            return
        estimates = {}
        later, self._later = self._later, []
        for sub, handler in self._data:
            for _ in range(OBSERVER_QOS.depth):
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, True)
                if got is None:
                    break
                for data in self._messages(got[0], sub.topic_name):
                    handler(data, estimates)
            if handler == self._on_estimates:  # the commands of the last drain whose estimates came in this one
                for data in later:
                    self._send_command(data, estimates, defer=False)
        self._estimates = estimates

    def _messages(self, data: bytes, topic: str) -> list[bytes]:
        """The data topics' messages in what a subscription took: a batch of the decimated copies, or one original."""
        if not self._batched:
            return [data]
        got = cdr.split_batch(data)
        if got is None:
            self._undecodable(topic)
            return []
        return got

    def _on_estimates(self, data: bytes, estimates: dict) -> None:
        stamp = ch.stamp_of(data)
        if stamp is not None:
            estimates[stamp] = data

    def _on_command(self, data: bytes, estimates: dict) -> None:
        self.counts["command"] += 1
        stamp = ch.stamp_of(data)
        if stamp is None or not self.dec["command"].keep(stamp):
            return
        self._send_command(data, estimates, defer=True)

    def _send_command(self, data: bytes, estimates: dict, defer: bool) -> None:
        """The sensor channels' messages of one kept command, with the measured y of the estimates of its stamp;
        a command newer than every estimate drained (`defer`) waits for the next drain, where they arrive."""
        stamp = ch.stamp_of(data)
        est = estimates.get(stamp) or self._estimates.get(stamp)
        if est is None and defer and (not estimates or stamp > max(estimates)):
            self._later.append(data)
            return
        got = self.decoders.sensors(data, est)
        if got is None:
            return self._undecodable(contract.COMMAND)
        stamp, msgs = got
        self.latest_ns = max(self.latest_ns, stamp)
        for channel, msg in zip(self._sensor_channels, msgs):
            channel.log(msg, log_time=stamp)
        self.counts["sent"] += len(msgs)

    def _on_currents(self, data: bytes, _estimates=None) -> None:
        self._forward("currents", data, self.decoders.currents_msg, contract.CURRENTS, ch.CURRENTS_TOPIC)

    def _on_plate(self, data: bytes, _estimates=None) -> None:
        self._forward("plate", data, self.decoders.plate_msg, contract.PLATE_STATE, ch.PLATE_TOPIC)

    def _forward(self, key: str, data: bytes, decode, topic: str, channel: str) -> None:
        """One message of a data topic, kept by its decimator and decoded, to its channel (stamp as log time)."""
        self.counts[key] += 1
        stamp = ch.stamp_of(data)
        if stamp is None or not self.dec[key].keep(stamp):
            return
        got = decode(data)
        if got is None:
            return self._undecodable(topic)
        self.latest_ns = max(self.latest_ns, got[0])
        self.channels[channel].log(got[1], log_time=got[0])
        self.counts["sent"] += 1

    def _undecodable(self, topic: str) -> None:
        self.counts["undecodable"] += 1
        self._warn(f"a message on {topic} is not in the contract's layout; not shown "
                   f"({self.counts['undecodable']} so far)", key=topic)

    def _on_latched(self, key: str, text: str) -> None:
        self._latched[key] = text
        self._send_status()

    def _log_time(self) -> int:
        return self.latest_ns or time.time_ns()

    def _send_status(self) -> None:
        msg = ch.status_msg(**self._latched)
        now = time.monotonic()
        if msg == self._status_sent and now - self._status_t < ch.STATUS_PERIOD_S * 0.9:
            return
        self._status_sent, self._status_t = msg, now
        self.channels[ch.STATUS_TOPIC].log({"t": self._log_time() / contract.NS_PER_S, **msg},
                                           log_time=self._log_time())
        if self.latest_ns:
            self.server.broadcast_time(self.latest_ns)

    def _on_diagnostics(self, msg) -> None:
        self.channels[contract.DIAGNOSTICS].log(ch.diagnostics_msg(msg), log_time=self._log_time())

    # ------------------------------------------------------------ parameters
    def _call(self, node: str, method: str, *args):
        """Start `method` of `node`'s parameter client; None if its services are not there."""
        client = self._param_clients[node]
        if not client.services_are_ready():
            return None
        return getattr(client, method)(*args)

    def _values(self, wanted: dict[str, list[str]]) -> list[Parameter]:
        """The values of {node: [parameter, ...]} (every node asked at once) as Foxglove parameters."""
        futures = {node: self._call(node, "get_parameters", names) for node, names in wanted.items() if names}
        out = []
        for node, fut in futures.items():
            if fut is None:
                self._status(f"parameters of {vp.node_path(node)}: the node is not running", f"node:{node}")
                continue
            try:
                res = _wait(fut, CALL_TIMEOUT_S, f"{vp.node_path(node)}/get_parameters")
            except GraphError as exc:
                self._status(str(exc), f"node:{node}")
                continue
            for name, value in zip(wanted[node], res.values):
                if value.type == RosType.PARAMETER_NOT_SET:
                    continue
                v = vp.to_view(parameter_value_to_python(value))
                hint = ParameterType.Float64Array if value.type == RosType.PARAMETER_DOUBLE_ARRAY else \
                    ParameterType.Float64 if value.type == RosType.PARAMETER_DOUBLE and isinstance(v, float) else None
                out.append(Parameter(vp.full_name(node, name), value=v, type=hint))
        return out

    def get_parameters(self, names: list[str]) -> list[Parameter]:
        """What the server answers a ``getParameters``: every node's parameters for an empty list.

        Parameters
        ----------
        names : list of str
            View names (``/maglev/controller.kp``); empty: all.

        Returns
        -------
        list of foxglove.Parameter
            The values that could be read; a name outside the graph, or a node that does not
            answer, gets a status message instead.
        """
        with self._lock:
            wanted: dict[str, list[str]] = {}
            if not names:
                futures = {node: self._call(node, "list_parameters", [], 0) for node in contract.NODES}
                for node, fut in futures.items():
                    if fut is None:
                        continue  # a node that is not (yet) up: listed once it is
                    try:
                        wanted[node] = sorted(_wait(fut, CALL_TIMEOUT_S, f"{node}/list_parameters").result.names)
                    except GraphError as exc:
                        self._status(str(exc), f"node:{node}")
            for full in names:
                try:
                    node, name = vp.split(full)
                except ValueError as exc:
                    self._status(str(exc), f"param:{full}")
                    continue
                wanted.setdefault(node, []).append(name)
            return self._values(wanted)

    def set_parameters(self, items: list[tuple[str, object]]) -> list[Parameter]:
        """What the server answers a ``setParameters``: set through each node's service, then the values.

        Parameters
        ----------
        items : list of (str, object)
            (view name, value) as the client sent them.

        Returns
        -------
        list of foxglove.Parameter
            The named parameters' values after the request (a refused one unchanged). Each refusal
            is a status message (warning) ``<name>: refused: <reason>``.
        """
        with self._lock:
            per_node, refused = vp.plan_set(items)
            for full, reason in refused:
                self._status(f"{full}: refused: {reason}", f"param:{full}")
            futures = {}
            for node, values in per_node.items():
                fut = self._call(node, "set_parameters", [RosParameter(k, value=v) for k, v in values.items()])
                if fut is None:
                    for name in values:
                        self._status(f"{vp.full_name(node, name)}: refused: node {vp.node_path(node)} is not "
                                     "running", f"param:{vp.full_name(node, name)}")
                    continue
                futures[node] = fut
            for node, fut in futures.items():
                try:
                    res = _wait(fut, CALL_TIMEOUT_S, f"{vp.node_path(node)}/set_parameters")
                except GraphError as exc:
                    self._status(str(exc), f"node:{node}")
                    continue
                for name, r in zip(per_node[node], res.results):
                    full = vp.full_name(node, name)
                    if r.successful:
                        self.server.remove_status([f"param:{full}"])
                    else:
                        self._status(f"{full}: refused: {vp.reason(node, name, r.reason)}", f"param:{full}")
            return self._values({node: list(values) for node, values in per_node.items()})

    def _status(self, text: str, key: str) -> None:
        self.server.publish_status(text, StatusLevel.Warning, id=key)
        self._warn(f"view: {text}", key=key)

    # ------------------------------------------------------------ services
    def _services(self) -> list[Service]:
        schema = ServiceSchema(
            "std_srvs/srv/Trigger",
            request=MessageSchema(encoding="json", schema=Schema(name="std_srvs/srv/Trigger_Request",
                                                                 encoding="jsonschema",
                                                                 data=_TRIGGER_REQUEST.encode())),
            response=MessageSchema(encoding="json", schema=Schema(name="std_srvs/srv/Trigger_Response",
                                                                  encoding="jsonschema",
                                                                  data=_TRIGGER_RESPONSE.encode())))
        return [Service(name, schema=schema, handler=self._trigger) for name in SERVICES]

    def _trigger(self, request) -> bytes:
        """A Trigger call from a client: plate_sim's answer as JSON (an exception: a service-call failure)."""
        name = request.service_name
        body = bytes(request.payload).strip()
        if body:
            try:
                parsed = json.loads(body)
            except ValueError:
                raise ValueError(f"{name}: the request must be a JSON object ({{}}: std_srvs/Trigger has no "
                                 f"fields), not {body[:40]!r}") from None
            if not isinstance(parsed, dict):
                raise ValueError(f"{name}: the request must be a JSON object ({{}}), not {type(parsed).__name__}")
        client = self._triggers[name]
        if not client.service_is_ready():
            raise GraphError(f"{name} is not available (is plate_sim running?)")
        res = _wait(client.call_async(Trigger.Request()), CALL_TIMEOUT_S, name)
        return json.dumps({"success": bool(res.success), "message": res.message}).encode()

    # ------------------------------------------------------------ running
    def url(self) -> str:
        """The server's address for Foxglove's "Open connection"."""
        return f"ws://{self.host}:{self.port}"

    def run(self, stop) -> None:
        """Spin the subscriptions until ``stop()`` is true."""
        while not stop():
            self.executor.spin_once(timeout_sec=0.1)

    def close(self) -> None:
        """Stop the server, then the executor (no callback of either node runs after), then the nodes."""
        server = getattr(self, "server", None)
        if server is not None:
            server.stop()
            self.server = None
        try:
            self.executor.shutdown()
        finally:
            data_node = getattr(self, "data_node", None)
            if data_node is not None:
                data_node.destroy_node()
            super().close()

"""A Foxglove WebSocket client for tests (a plain module, not a test file), on the `websockets` package.

It speaks the protocol foxglove-sdk's server speaks (subprotocol ``foxglove.sdk.v1``, also
offering the older ``foxglove.websocket.v1``): it reads ``serverInfo``, ``advertise`` and
``advertiseServices``, subscribes to every advertised channel, and keeps what arrives:

- ``messages[topic]``: the JSON payloads of message-data frames (opcode 1: uint32 subscription
  id, uint64 log time, payload), in order;
- ``ops[op]``: every JSON message of the server by its ``op`` (``status``, ``parameterValues``,
  ``serviceCallFailure``, ...);
- ``responses[call_id]``: service-call responses (opcode 3).

A background thread receives; the test thread sends (``send_json``, ``send_text``,
``call_service``) and waits with :func:`graph_harness.wait_for`.
"""
from __future__ import annotations

import json
import struct
import threading
import time
from collections import defaultdict

from graph_harness import wait_for
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


class FoxgloveClient:
    """One connection to ``ws://host:port``; retries the connection for up to `timeout` s."""

    __test__ = False

    def __init__(self, url: str, timeout: float = 60.0, subscribe: bool = True):
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.ws = connect(url, subprotocols=SUBPROTOCOLS, max_size=None, open_timeout=5, legacy=True)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.3)
        self.subscribe = subscribe
        self.channels: dict[int, dict] = {}
        self.services: dict[str, int] = {}
        self.messages: dict[str, list] = defaultdict(list)
        self.ops: dict[str, list] = defaultdict(list)
        self.responses: dict[int, dict] = {}
        self._lock = threading.Lock()
        self._next_call = 1
        self.closed = False
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            for frame in self.ws:
                if isinstance(frame, str):
                    self._on_json(json.loads(frame))
                elif frame[0] == 1:
                    sid, _t = struct.unpack_from("<IQ", frame, 1)
                    ch = self.channels.get(sid)
                    if ch is not None:
                        self.messages[ch["topic"]].append(json.loads(frame[13:]))
                elif frame[0] == 3:
                    service_id, call_id, n = struct.unpack_from("<III", frame, 1)
                    self.responses[call_id] = {"service_id": service_id, "encoding": frame[13:13 + n].decode(),
                                               "payload": json.loads(frame[13 + n:])}
        except ConnectionClosed:
            pass
        finally:
            self.closed = True

    def _on_json(self, msg: dict) -> None:
        op = msg.get("op")
        self.ops[op].append(msg)
        if op == "advertise":
            subs = []
            for c in msg["channels"]:
                self.channels[c["id"]] = c
                subs.append({"id": c["id"], "channelId": c["id"]})
            if self.subscribe:
                self.send_json({"op": "subscribe", "subscriptions": subs})
        elif op == "advertiseServices":
            for s in msg["services"]:
                self.services[s["name"]] = s["id"]

    # -- sending
    def send_json(self, msg: dict) -> None:
        with self._lock:
            self.ws.send(json.dumps(msg))

    def send_text(self, text: str) -> None:
        with self._lock:
            self.ws.send(text)

    def call_service(self, name: str, request: bytes = b"{}", service_id: int | None = None) -> int:
        """Send a service call (opcode 2); returns its call id (answer in responses or a serviceCallFailure)."""
        sid = self.services[name] if service_id is None else service_id
        call_id, self._next_call = self._next_call, self._next_call + 1
        with self._lock:
            self.ws.send(struct.pack("<BIII", 2, sid, call_id, 4) + b"json" + request)
        return call_id

    # -- reading
    def topics(self) -> set[str]:
        return {c["topic"] for c in self.channels.values()}

    def statuses(self) -> list[dict]:
        return list(self.ops["status"])

    def wait_status(self, text: str, timeout: float = 30.0) -> dict:
        return wait_for(lambda: next((s for s in self.statuses() if text in s.get("message", "")), None), timeout,
                        f"a status message containing {text!r}",
                        detail=lambda: f"statuses: {[s.get('message') for s in self.statuses()]}")

    def close(self) -> None:
        self.ws.close()
        self._thread.join(5)

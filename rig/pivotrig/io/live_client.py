"""A small Foxglove WebSocket protocol client (subprotocol foxglove.sdk.v1), for the
suite and the benchmarks: what a viewer does, minus the drawing.

Needs the ``websockets`` package (in the ``live`` extra).
"""

from __future__ import annotations

import json
import socket
import struct
import threading
import time
from typing import Any

HOST = "127.0.0.1"
SUBPROTOCOL = "foxglove.sdk.v1"


class LiveClient:
    """A Foxglove WebSocket client on a thread: subscribes to every channel it is told of.

    messages: [(topic, log_time_ns, payload)], times: [ns], server_info: the first JSON;
    on_message(topic, log_time_ns, payload), if given, is called with each as it comes
    (on the client's thread: what a viewer does with it, e.g. decode).
    """

    def __init__(self, port: int, connect_timeout: float = 30.0, subscribe: bool = True,
                 host: str = HOST, on_message: Any = None) -> None:
        # the 'live' extra: optional, loaded only by a client
        from websockets.exceptions import ConnectionClosed
        from websockets.sync import client as websockets

        self._websockets, self._closed = websockets, ConnectionClosed
        self.host = host
        self.port = port
        self.subscribe = subscribe
        self.on_message = on_message
        self.messages: list[tuple[str, int, bytes]] = []
        self.times: list[int] = []
        self.server_info: dict = {}
        self.channels: dict[int, dict] = {}
        self.texts: list[dict] = []
        self._subs: dict[int, str] = {}
        self._stalled = threading.Event()
        self.services: dict[str, int] = {}  # name -> id
        self.responses: dict[int, bytes] = {}  # call id -> payload
        self.ws = self._connect(connect_timeout)
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _connect(self, timeout: float) -> Any:
        deadline = time.monotonic() + timeout
        while True:
            try:
                # a refused TCP connect costs microseconds, a refused websockets.connect
                # ~1.5 ms of CPU: a client waiting for a run to serve polls with the former
                sock = socket.create_connection((self.host, self.port), timeout=2)
                ws = self._websockets.connect(f"ws://{self.host}:{self.port}", sock=sock,
                                              subprotocols=[SUBPROTOCOL], open_timeout=2,
                                              max_size=None)
                return ws.__enter__()  # what `with connect(...)` does; closed in close()
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.02)

    def send(self, obj: dict) -> None:
        self.ws.send(json.dumps(obj))

    def _read(self) -> None:
        try:
            while True:
                if self._stalled.is_set():
                    time.sleep(0.05)
                    continue
                frame = self.ws.recv()
                if isinstance(frame, str):
                    self._on_text(json.loads(frame))
                elif frame[0] == 0x01:  # message data: sub id u32, logTime u64, payload
                    sub, t_ns = struct.unpack_from("<IQ", frame, 1)
                    msg = (self._subs[sub], t_ns, bytes(frame[13:]))
                    self.messages.append(msg)
                    if self.on_message is not None:
                        self.on_message(*msg)
                elif frame[0] == 0x02:  # time: u64
                    self.times.append(struct.unpack_from("<Q", frame, 1)[0])
                elif frame[0] == 0x03:  # service call response
                    service, call, n = struct.unpack_from("<III", frame, 1)
                    self.responses[call] = bytes(frame[13 + n:])
        except (self._closed, OSError):
            return  # the server went away: the run ended

    def _on_text(self, msg: dict) -> None:
        op = msg.get("op")
        if op == "serverInfo":
            self.server_info = msg
        elif op == "advertise":
            subs = []
            for ch in msg["channels"]:
                self.channels[ch["id"]] = ch
                if self.subscribe:
                    sub_id = len(self._subs) + 1
                    self._subs[sub_id] = ch["topic"]
                    subs.append({"id": sub_id, "channelId": ch["id"]})
            if subs:
                self.send({"op": "subscribe", "subscriptions": subs})
        elif op == "advertiseServices":
            self.services.update({sv["name"]: sv["id"] for sv in msg["services"]})
        else:
            self.texts.append(msg)

    def wait_closed(self, timeout: float) -> None:
        self._thread.join(timeout)
        self.close()

    def close(self) -> None:
        self.ws.__exit__(None, None, None)

    def stall(self) -> None:
        """Stop reading (a slow viewer): the socket's buffers fill, the server must not wait."""
        self.ws.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        self._stalled.set()

    def vanish(self) -> None:
        """Drop the TCP connection without a close handshake."""
        self.ws.socket.shutdown(socket.SHUT_RDWR)
        self.ws.socket.close()

    # -- client publish and parameters -------------------------------------
    def advertise(self, chan_id: int, topic: str, encoding: str, schema_name: str) -> None:
        self.send({"op": "advertise", "channels": [
            {"id": chan_id, "topic": topic, "encoding": encoding, "schemaName": schema_name}]})

    def publish(self, chan_id: int, payload: bytes) -> None:
        self.ws.send(struct.pack("<BI", 0x01, chan_id) + payload)

    def request(self, msg: dict[str, Any], timeout: float = 5.0) -> dict[str, Any] | None:
        """Send an op carrying an "id" and wait for the answer with that id."""
        rid = msg["id"]
        self.send(msg)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for m in list(self.texts):
                if m.get("id") == rid:
                    self.texts.remove(m)
                    return m
            time.sleep(0.01)
        return None

    def get_parameters(self, names: list[str], timeout: float = 5.0) -> dict[str, Any] | None:
        m = self.request({"op": "getParameters", "parameterNames": names,
                          "id": f"get{time.monotonic_ns()}"}, timeout)
        return None if m is None else {p["name"]: p.get("value") for p in m["parameters"]}

    def set_parameters(self, values: dict[str, Any], timeout: float = 5.0
                       ) -> dict[str, Any] | None:
        m = self.request({"op": "setParameters", "id": f"set{time.monotonic_ns()}",
                          "parameters": [{"name": k, "value": v} for k, v in values.items()]},
                         timeout)
        return None if m is None else {p["name"]: p.get("value") for p in m["parameters"]}

    def call_service(self, name: str, payload: bytes = b"{}", encoding: str = "json",
                     timeout: float = 5.0) -> bytes | str | None:
        """The response payload, a serviceCallFailure's message (str), or None."""
        call = len(self.responses) + 1000 + int(time.monotonic_ns() % 1000)
        enc = encoding.encode()
        self.ws.send(struct.pack("<BIII", 0x02, self.services[name], call, len(enc)) + enc
                     + payload)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if call in self.responses:
                return self.responses.pop(call)
            for m in list(self.texts):
                if m.get("op") == "serviceCallFailure" and m.get("callId") == call:
                    return str(m.get("message"))
            time.sleep(0.01)
        return None

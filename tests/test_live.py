"""Live view (issue 15): a real Foxglove WebSocket client against `pivotrig ... --live`.

The client speaks the protocol itself (websockets, subprotocol foxglove.sdk.v1): it
subscribes to every advertised channel, keeps each message (logTime, CDR bytes) and the
time broadcasts, and the test compares what it got with the bag the run wrote.
"""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pivotrig.bag import TOPICS, TYPESTORE
from rosbags.highlevel import AnyReader
from websockets.exceptions import ConnectionClosed
from websockets.sync import client as websockets

pytest.importorskip("foxglove", reason="the 'live' extra (foxglove-sdk)")

REPO = Path(__file__).resolve().parent.parent
SCENARIO = REPO / "scenarios" / "mode_switch.yaml"  # 4 s, mode changes: every topic moves
PIVOTRIG = [sys.executable, "-m", "pivotrig.cli"]
SUBPROTOCOL = "foxglove.sdk.v1"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LiveClient:
    """A Foxglove WebSocket client on a thread: subscribes to every channel it is told of.

    messages: [(topic, log_time_ns, payload)], times: [ns], server_info: the first JSON.
    """

    def __init__(self, port: int, connect_timeout: float = 30.0, subscribe: bool = True) -> None:
        self.port = port
        self.subscribe = subscribe
        self.messages: list[tuple[str, int, bytes]] = []
        self.times: list[int] = []
        self.server_info: dict = {}
        self.channels: dict[int, dict] = {}
        self.texts: list[dict] = []
        self._subs: dict[int, str] = {}
        self.ws = self._connect(connect_timeout)
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _connect(self, timeout: float):
        deadline = time.monotonic() + timeout
        while True:
            try:
                ws = websockets.connect(f"ws://127.0.0.1:{self.port}",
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
                frame = self.ws.recv()
                if isinstance(frame, str):
                    self._on_text(json.loads(frame))
                elif frame[0] == 0x01:  # message data: sub id u32, logTime u64, payload
                    sub, t_ns = struct.unpack_from("<IQ", frame, 1)
                    self.messages.append((self._subs[sub], t_ns, bytes(frame[13:])))
                elif frame[0] == 0x02:  # time: u64
                    self.times.append(struct.unpack_from("<Q", frame, 1)[0])
        except (ConnectionClosed, OSError):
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
        else:
            self.texts.append(msg)

    def wait_closed(self, timeout: float) -> None:
        self._thread.join(timeout)
        self.close()

    def close(self) -> None:
        self.ws.__exit__(None, None, None)

    def vanish(self) -> None:
        """Drop the TCP connection without a close handshake."""
        self.ws.socket.shutdown(socket.SHUT_RDWR)
        self.ws.socket.close()


def bag_messages(bag: Path) -> dict[tuple[str, int], list[bytes]]:
    out: dict[tuple[str, int], list[bytes]] = {}
    with AnyReader([bag]) as reader:
        for conn, t_ns, raw in reader.messages():
            out.setdefault((conn.topic, t_ns), []).append(bytes(raw))
    return out


def start_run(out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(PIVOTRIG + ["run", str(SCENARIO), "--out", str(out),
                                        "--no-progress", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(proc: subprocess.Popen, timeout: float = 120) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


@pytest.mark.sitl
def test_live_messages_equal_the_bag_and_time_follows_the_run(tmp_path):
    port = free_port()
    proc = start_run(tmp_path / "out", "--live", str(port), "--live-pace", "4")
    try:
        client = LiveClient(port)
        client.wait_closed(120)
    finally:
        _out, err = finish(proc)
    assert proc.returncode in (0, 1), err
    info = client.server_info
    assert {"time"} <= set(info.get("capabilities", [])), info
    advertised = {ch["topic"]: ch for ch in client.channels.values()}
    assert set(advertised) == set(TOPICS)
    for topic, ch in advertised.items():
        assert (ch["encoding"], ch["schemaEncoding"], ch["schemaName"]) == \
            ("cdr", "ros2msg", TOPICS[topic]), ch
    bag = bag_messages(tmp_path / "out" / "bag")
    got_topics = {topic for topic, _, _ in client.messages}
    assert got_topics >= set(TOPICS) - {"/diagnostics"}, got_topics
    for topic, t_ns, data in client.messages:
        assert data in bag.get((topic, t_ns), []), \
            f"{topic} at {t_ns} ns: not the bag's message of that stamp"
        msg = TYPESTORE.deserialize_cdr(data, TOPICS[topic])
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == t_ns
    # time broadcasts: run time (firmware time, from 0), never going back
    assert len(client.times) > 10
    assert client.times == sorted(client.times)
    assert 0 <= client.times[0] and client.times[-1] <= 4.0e9 + 1e6
    assert max(t for _, t, _ in client.messages) >= client.times[-1] - 20e6


@pytest.mark.sitl
def test_a_client_that_vanishes_mid_run_changes_nothing(tmp_path):
    plain = start_run(tmp_path / "plain")
    finish(plain)
    port = free_port()
    proc = start_run(tmp_path / "live", "--live", str(port))
    try:
        steady = LiveClient(port)
        gone = LiveClient(port)
        deadline = time.monotonic() + 60
        while not gone.messages and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.005)
        gone.vanish()
        steady.wait_closed(120)
    finally:
        finish(proc)
    assert plain.returncode == proc.returncode
    a, b = bag_messages(tmp_path / "plain" / "bag"), bag_messages(tmp_path / "live" / "bag")
    assert a == b
    assert steady.messages, "the client that stayed received nothing"
    ra = json.loads((tmp_path / "plain" / "report.json").read_text())
    rb = json.loads((tmp_path / "live" / "report.json").read_text())
    assert ra["expectations"] == rb["expectations"] and ra["metrics"] == rb["metrics"]


def test_port_in_use_is_one_line_exit_2(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run(PIVOTRIG + ["run", str(SCENARIO), "--out", str(tmp_path / "o"),
                                       "--live", str(port)],
                           capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and f"--live {port}" in lines[0], r.stderr
    assert not (tmp_path / "o").exists()


def test_without_the_sdk_live_names_the_extra(tmp_path):
    code = ("import sys; sys.modules['foxglove'] = None\n"
            "from pivotrig.cli import main\n"
            f"sys.exit(main(['run', {str(SCENARIO)!r}, '--out', {str(tmp_path / 'o')!r}, "
            "'--live']))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=60, check=False)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "'live' extra" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr

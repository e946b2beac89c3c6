"""Live view (issue 15): a real Foxglove WebSocket client against `pivotrig ... --live`.

The client (pivotrig.io.live_client) speaks the protocol itself (websockets, subprotocol
foxglove.sdk.v1): it subscribes to every advertised channel, keeps each message (logTime,
CDR bytes) and the time broadcasts; the test compares what it got with the bag the run wrote.
"""

from __future__ import annotations

import json
import math
import os
import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from pivotrig.io.bag import TOPICS, _run_messages
from pivotrig.io.cdr import TYPESTORE, encode_joy
from pivotrig.io.live import CHECK_US, MIN_GAP_S, LiveFeed, LiveServer
from pivotrig.io.live_client import LiveClient
from pivotrig.io.record import RunRecord, tapped
from pivotrig.run.rtsched import NO_RT
from pivotrig.run.sitl import SitlProcess

pytest.importorskip("foxglove", reason="the 'live' extra (foxglove-sdk)")

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "scenarios" / "mode_switch.yaml"  # 4 s, mode changes: every topic moves
PIVOTRIG = [sys.executable, "-m", "pivotrig.cli"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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
@pytest.mark.parametrize("target", ["sitl", pytest.param("qemu", marks=pytest.mark.qemu)])
def test_live_messages_equal_the_bag_and_time_follows_the_run(tmp_path, target, request):
    """The same feed whatever runs the firmware: pivot-sitl, or the STM32F405 image under
    QEMU (the feed reads the run record, which every target fills)."""
    where = []
    if target == "qemu":
        where = ["--target", "qemu", "--firmware", str(request.getfixturevalue("qemu_target")
                                                          .binary)]
    port = free_port()
    proc = start_run(tmp_path / "out", "--live", str(port), "--live-pace", "4", *where)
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
    assert client.times[0] >= 0 and client.times[-1] <= 4.0e9 + 1e6
    assert max(t for _, t, _ in client.messages) >= client.times[-1] - 20e6


@pytest.mark.sitl
def test_a_client_that_vanishes_or_stalls_mid_run_changes_nothing(tmp_path):
    plain = start_run(tmp_path / "plain")
    finish(plain)
    port = free_port()
    proc = start_run(tmp_path / "live", "--live", str(port))
    try:
        steady = LiveClient(port)
        gone = LiveClient(port)
        slow = LiveClient(port)
        deadline = time.monotonic() + 60
        while not (gone.messages and slow.messages) and time.monotonic() < deadline \
                and proc.poll() is None:
            time.sleep(0.005)
        gone.vanish()
        slow.stall()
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


@pytest.mark.parametrize("command", ["run", *(pytest.param(c, marks=pytest.mark.sitl)
                                              for c in ("sitl", "record", "board"))])
def test_port_in_use_is_one_line_exit_2(tmp_path, command):
    args = {"run": ["run", str(SCENARIO), "--out", str(tmp_path / "o")],
            "sitl": ["sitl", "--mavlink-port", "0", "--duration", "5", "--no-rt"],
            "record": ["record", "--out", str(tmp_path / "o"), "--mavlink-port", "0",
                       "--duration", "5", "--no-rt"],
            "board": ["sitl", "--target", "board", "--duration", "5", "--no-rt", "--yes"]}
    with socket.socket() as s, ExitStack() as stack:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        if command == "board":  # a real-time pivot-sitl standing in for the board
            board = stack.enter_context(SitlProcess(lockstep=False, rt=NO_RT))
            args["board"] += ["--mavlink", board.mavlink_url,
                              "--can", f"pivot_tcp:{board.can_channel}"]
        r = subprocess.run(PIVOTRIG + args[command] + ["--live", str(port)],
                           capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and f"--live {port}" in lines[0] and "in use" in lines[0], r.stderr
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


class _Server:
    """What LiveFeed needs of a LiveServer: which topics clients want, what it sent."""

    cpus: set[int] = set()  # the server's threads' CPUs: unknown, so never moved

    def __init__(self, wanted: set[str] | None = None) -> None:
        self.topics = set(TOPICS) if wanted is None else wanted
        self.sent: list[tuple[str, int, bytes]] = []
        self.times: list[int] = []

    def wanted(self, topic: str) -> bool:
        return topic in self.topics

    def publish(self, topic: str, t_us: int, data: bytes) -> None:
        self.sent.append((topic, t_us, data))

    def broadcast_time(self, t_us: int) -> None:
        self.times.append(t_us)

    def keep_off(self, cpus: set[int]) -> None:
        self.kept_off = cpus


class _Clock:
    def __init__(self, step_s: float) -> None:
        self.t, self.step_s = 0.0, step_s

    def __call__(self) -> float:
        self.t += self.step_s
        return self.t


def _a_run(feed: LiveFeed, seconds: float = 2.0) -> RunRecord:
    """A lockstep run's rows as the tick loop appends them (truth every 5 ms tick, then
    telemetry, odom and joy at 50 Hz), flags changing, a STATUSTEXT and an ack."""
    with tapped(feed):
        rec = RunRecord()
    for n in range(round(seconds * 200) + 1):
        t = n * 5000
        a = [math.sin(n * 1e-2 + k) for k in range(4)]
        rec.add_truth(t, a, [0.1 * v for v in a])
        if n % 4 == 0:
            rec.add_telemetry(t, a, [v + 0.01 for v in a], [n, n, n, n], a, [0.5, -0.5, 0, 1],
                              (n // 60) % 3, 1, 1, [0, 0, 0, 0])
            rec.add_odom(t, 0.01 * n, 0.0, 0.1, 0.2, 0.0, 0.0)
            rec.add_joy(t, 0.0, a[0], 0.0)
        if n == 77:
            rec.add_statustext(t, 4, "a warning")
            rec.add_ack(t, 176, 0)
    return rec


def _bag_of(rec: RunRecord) -> list[tuple[str, int, bytes]]:
    return [(topic, t, data) for t, topic, data in _run_messages(rec, None)]


def test_an_unthinned_feed_sends_every_message_of_the_bag():
    """Paced, or a real-time run: per topic exactly the bag's messages in the bag's order,
    the diagnostics among them; the record is read at every truth row."""
    for feed_args in ({"pace": 1000.0}, {"thin": False}):
        server = _Server()
        feed = LiveFeed(server, **feed_args)
        rec = _a_run(feed)
        assert rec.tap_due_us == rec.truth[-1][0] + 1, feed_args
        feed.flush()  # the rows after the last truth row (serving() does it at the end)
        bag = _bag_of(rec)
        for topic in TOPICS:
            assert [m for m in server.sent if m[0] == topic] == \
                [m for m in bag if m[0] == topic], (feed_args, topic)
        assert server.times == sorted(set(server.times)) and server.times[-1] == 2_000_000


def test_a_thinned_feed_sends_the_latest_rows_at_most_rate_hz_and_every_diagnostic():
    """Unpaced: one look per CHECK_US of run time; a wall clock that moves 1/(3 RATE_HZ)
    per look lets every third look send. What goes out is the bag's messages, the latest
    of each topic at a send, and all of /diagnostics."""
    server = _Server()
    rec = _a_run(LiveFeed(server, clock=_Clock(MIN_GAP_S / 3 + 1e-12)))
    bag = _bag_of(rec)
    looks = range(0, 2_000_000 // CHECK_US + 1, 3)  # the looks that send
    for topic in set(TOPICS) - {"/diagnostics"}:
        got = [m for m in server.sent if m[0] == topic]
        assert set(got) <= set(bag), topic
        # at look k the truth row of k * CHECK_US is in (the latest the bag keeps: stride
        # 4, every 20 ms); the other tables' rows of that tick come after it
        want = [k * CHECK_US for k in looks] if topic == "/pivot/truth" else \
            [(k - 1) * CHECK_US for k in looks if k]
        assert [t for _, t, _ in got] == want, topic
    assert [m for m in server.sent if m[0] == "/diagnostics"] == \
        [m for m in bag if m[0] == "/diagnostics"]
    # a frozen wall clock: only the first look sends; at the end flush() sends the latest
    # row of each topic and every diagnostic since
    server = _Server()
    feed = LiveFeed(server, clock=lambda: 5.0)
    frozen = _a_run(feed)
    assert {t for _, t, _ in server.sent} == {0}
    feed.flush()
    assert {t for topic, t, _ in server.sent if topic != "/diagnostics"} == {0, 2_000_000}
    assert [m for m in server.sent if m[0] == "/diagnostics"] == \
        [m for m in _bag_of(frozen) if m[0] == "/diagnostics"]


def test_a_feed_without_subscribers_encodes_nothing_and_flush_sends_the_rest():
    server = _Server(wanted=set())
    feed = LiveFeed(server, clock=lambda: 5.0)
    _a_run(feed)
    assert server.sent == []
    server.topics = {"/joy", "/pivot/truth"}  # a client subscribes after the last look
    feed.flush()  # thinned: the latest row of each
    assert [(topic, t) for topic, t, _ in server.sent] == \
        [("/pivot/truth", 2_000_000), ("/joy", 2_000_000)]


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")
def test_the_servers_threads_leave_the_cpu_a_lockstep_run_pins():
    """The tick thread and the firmware share one CPU (run/host.CpuPin): at its first
    look from a pinned thread the feed moves the SDK's threads to the others."""
    server = LiveServer(0)
    try:
        assert server.threads and server.cpus == set(os.sched_getaffinity(0))
        cpu = min(server.cpus)
        fake = _Server()
        fake.cpus = server.cpus

        def pinned_run() -> None:
            os.sched_setaffinity(0, {cpu})
            _a_run(LiveFeed(fake), seconds=0.1)

        t = threading.Thread(target=pinned_run)
        t.start()
        t.join()
        assert fake.kept_off == {cpu}
        server.keep_off({cpu})
        assert all(os.sched_getaffinity(tid) == server.cpus - {cpu} for tid in server.threads)
        server.keep_off(server.cpus)  # nothing would be left: they stay where they are
        assert all(os.sched_getaffinity(tid) == server.cpus - {cpu} for tid in server.threads)
    finally:
        server.stop()


# --------------------------------------------------------------------------- sitl --live


@contextmanager
def live_sitl(target: str = "sitl", key: str | None = None, params: Path | None = None
              ) -> Iterator[tuple[str, LiveClient]]:
    """`pivotrig sitl --live` (real time, free ports), or with target "board" `pivotrig
    sitl --target board --live` against a real-time pivot-sitl standing in for a board
    on its own links (as the board runs of tests/run/test_realtime.py); key: the
    firmware's signing key, given to the rig too; params: the firmware's storage file.
    Yields (the firmware's MAVLink URL, a client subscribed to everything); all stopped."""
    port = free_port()
    sign = ["--signing-key", key] if key else []
    with ExitStack() as stack:
        if target == "board":
            board = stack.enter_context(SitlProcess(lockstep=False, params_file=params,
                                                    extra_args=sign, rt=NO_RT))
            cmd = ["--target", "board", "--mavlink", board.mavlink_url, "--can",
                   f"pivot_tcp:{board.can_channel}", "--yes"]
        else:
            cmd = ["--mavlink-port", "0", *(["--params", str(params)] if params else [])]
        p = subprocess.Popen(PIVOTRIG + ["sitl", *cmd, "--duration", "60", "--no-rt",
                                         "--live", str(port), *sign],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        client = None
        try:
            assert p.stdout is not None
            url = board.mavlink_url if target == "board" else ""
            for _ in range(20):
                line = p.stdout.readline()
                m = re.search(r"firmware on (tcp:127\.0\.0\.1:\d+)", line)
                url = m[1] if m else url
                if not line or "live view on" in line:
                    break
            assert url and "live view on" in line, \
                f"pivotrig sitl did not start: {p.stderr.read() if p.poll() else ''}"
            client = LiveClient(port)
            deadline = time.monotonic() + 10
            while not client.server_info and time.monotonic() < deadline:
                time.sleep(0.01)
            yield url, client
        finally:
            if client is not None:
                client.close()
            p.terminate()
            try:
                p.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.communicate()


def _pivots(client: LiveClient, topic: str, since_ns: int = 0) -> list[tuple[int, list[float]]]:
    out = []
    for t, t_ns, data in list(client.messages):
        if t == topic and t_ns >= since_ns:
            out.append((t_ns, list(TYPESTORE.deserialize_cdr(data, TOPICS[topic]).position)))
    return out


def _joy_json(x: float, y: float, r: float) -> bytes:
    return json.dumps({"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""},
                       "axes": [x, y, r], "buttons": []}).encode()


def _twist(encoding: str, vx: float, vy: float, wz: float) -> bytes:
    """A geometry_msgs/Twist as Foxglove's Teleop panel sends it (CDR made by rosbags)."""
    if encoding == "json":
        return json.dumps({"linear": {"x": vx, "y": vy, "z": 0.0},
                           "angular": {"x": 0.0, "y": 0.0, "z": wz}}).encode()
    vec = TYPESTORE.types["geometry_msgs/msg/Vector3"]
    msg = TYPESTORE.types["geometry_msgs/msg/Twist"](linear=vec(x=vx, y=vy, z=0.0),
                                                      angular=vec(x=0.0, y=0.0, z=wz))
    return bytes(TYPESTORE.serialize_cdr(msg, "geometry_msgs/msg/Twist"))


@pytest.mark.sitl
@pytest.mark.realtime
@pytest.mark.parametrize("signing", [False, True], ids=["unsigned", "signed"])
def test_a_client_publishing_joy_turns_the_pivots_and_the_failsafe_stops_it(signing):
    # signed: the firmware drops unsigned MANUAL_CONTROL, so the pivots turn only if the
    # rig signs what it forwards
    with live_sitl(key="5a" * 32 if signing else None) as (_url, client):
        _drive_and_let_go(client, "json")


def _drive_and_let_go(client: LiveClient, encoding: str) -> None:
    """A client publishes a full-right /joy for 2 s, then stops: the pivots turn, and the
    firmware's link-loss failsafe stops the drive."""
    caps = set(client.server_info.get("capabilities", []))
    assert {"clientPublish", "parameters", "time"} <= caps, client.server_info
    assert {"cdr", "json"} <= set(client.server_info.get("supportedEncodings", []))
    time.sleep(0.5)
    assert client.times, "no time broadcast"
    t_start = client.times[-1]
    still = _pivots(client, "/pivot/truth")
    assert still and max(abs(a) for _, pos in still for a in pos) < 0.05
    client.advertise(1, "/joy", encoding, "sensor_msgs/msg/Joy")
    time.sleep(0.2)
    full_right = _joy_json(1.0, 0.0, 0.0) if encoding == "json" else \
        encode_joy(0, (1.0, 0.0, 0.0))
    client.publish(1, _joy_json(0.0, 0.0, 0.0) if encoding == "json" else
                   encode_joy(0, (0.0, 0.0, 0.0)))  # the sticks at rest: the boot wait ends
    time.sleep(0.1)
    for _ in range(40):  # 2 s of full-right stick at 20 Hz: crab turns every pivot
        client.publish(1, full_right)
        time.sleep(0.05)
    t_stop = client.times[-1]
    time.sleep(1.0)  # no more /joy: FS_LINK_MS (250 ms) later the failsafe holds
    turned = _pivots(client, "/pivot/truth", t_start)
    assert max(abs(a) for _, pos in turned for a in pos) > 0.5, turned[-3:]
    sent = [TYPESTORE.deserialize_cdr(d, TOPICS["/joy"]).axes
            for t, _, d in list(client.messages) if t == "/joy"]
    assert sent and list(sent[-1]) == [1.0, 0.0, 0.0]
    after = _diag_messages(client, t_stop)
    assert any("link_loss" in m for m in after), after
    drive = [TYPESTORE.deserialize_cdr(d, TOPICS["/drive/command"]).velocity
             for t, t_ns, d in list(client.messages)
             if t == "/drive/command" and t_ns > t_stop + 500_000_000]
    assert drive and all(abs(v) < 1e-6 for cmd in drive for v in cmd), drive[-3:]


@pytest.mark.sitl
@pytest.mark.realtime
def test_a_board_is_driven_tuned_and_serviced_from_the_viewer(tmp_path):
    """`pivotrig sitl --target board --live`, signed, over the board's one link: /joy
    (cdr) drives and letting go trips the failsafe; a parameter set reaches the board and
    an out-of-range one is refused; the services answer with the board's ack."""
    with live_sitl("board", "5a" * 32, params=tmp_path / "params.bin") as (url, client):
        _drive_and_let_go(client, "cdr")
        _tune(url, client)
        _call_services(client)


def _diag_messages(client: LiveClient, since_ns: int, until_ns: float = math.inf
                   ) -> list[str]:
    return [s.message for t, t_ns, d in list(client.messages)
            if t == "/diagnostics" and since_ns < t_ns < until_ns
            for s in TYPESTORE.deserialize_cdr(d, TOPICS["/diagnostics"]).status]


@pytest.mark.sitl
@pytest.mark.realtime
def test_the_teleop_pad_drives_its_stop_holds_the_sticks_and_a_vanished_pad_trips_link_loss():
    """Foxglove's Teleop pad publishes only while a button is held, then its stop once:
    the rig holds that stop, so a second press after a pause drives at once (a link loss
    would have left the firmware waiting for centred sticks); a pad that vanishes
    trips the firmware's link-loss failsafe. Both encodings, both schema names (the
    panel says geometry_msgs/msg/Twist to a ROS 2 source, geometry_msgs/Twist else)."""
    with live_sitl() as (_url, watch):
        pad = LiveClient(watch.port, subscribe=False)
        pad.advertise(1, "/cmd_vel", "cdr", "geometry_msgs/msg/Twist")
        pad.advertise(2, "/teleop", "json", "geometry_msgs/Twist")
        time.sleep(0.3)
        pad.publish(1, _twist("cdr", 0.0, 0.0, 0.0))  # at rest first: the boot wait ends
        time.sleep(0.1)

        def press(chan: int, vx: float, vy: float, seconds: float) -> None:
            encoding = "cdr" if chan == 1 else "json"
            for _ in range(round(seconds * 20)):  # held: 20 Hz (the layout's rate)
                pad.publish(chan, _twist(encoding, vx, vy, 0.0))
                time.sleep(0.05)
            pad.publish(chan, _twist(encoding, 0.0, 0.0, 0.0))  # released: the stop, once

        try:
            t_start = watch.times[-1]
            press(1, 0.0, -1.0, 1.5)  # right: crab turns every pivot
            time.sleep(1.0)  # released four times longer than FS_LINK_MS
            t_second = watch.times[-1]
            press(2, 1.0, 0.0, 1.0)  # up: forward
            time.sleep(0.5)
            t_gone = watch.times[-1]
        finally:
            pad.vanish()
        time.sleep(1.0)
        turned = _pivots(watch, "/pivot/truth", t_start)
        assert max(abs(a) for _, pos in turned for a in pos) > 0.5, turned[-3:]
        held = _diag_messages(watch, t_start + 300_000_000, t_gone)
        assert not [m for m in held if "link_loss" in m or "throttle" in m.lower()], held
        drive = [TYPESTORE.deserialize_cdr(d, TOPICS["/drive/command"]).velocity
                 for t, t_ns, d in list(watch.messages)
                 if t == "/drive/command" and t_second < t_ns < t_gone]
        assert max(abs(v) for cmd in drive for v in cmd) > 0.5, drive[-3:]
        after = _diag_messages(watch, t_gone)
        assert any("link_loss" in m for m in after), after


@pytest.mark.sitl
@pytest.mark.realtime
def test_a_parameter_set_reaches_the_firmware_and_out_of_range_is_refused(tmp_path):
    with live_sitl(params=tmp_path / "params.bin") as (url, client):
        _tune(url, client)


def _tune(url: str, client: LiveClient) -> None:
    """The Parameters panel: the firmware's values; a set reaches the firmware (read back
    on a link of the test's own), an out-of-range one is refused with a warning."""
    from pivotrig.io.mavlink import MavLink, read_param

    values = client.get_parameters([])
    assert values is not None and values["STEER_KP"] == pytest.approx(6.0)
    assert values["DRV_MODE"] == 1 and {"ARC_LIM_DEG", "FS_LINK_MS"} <= set(values)
    assert client.set_parameters({"STEER_KP": 7.5}) == {"STEER_KP": pytest.approx(7.5)}
    link = MavLink(url)
    try:
        assert read_param(link, "STEER_KP") == pytest.approx(7.5)
        refused = client.set_parameters({"ARC_LIM_DEG": 200.0})
        assert refused == {"ARC_LIM_DEG": pytest.approx(130.0)}
        assert read_param(link, "ARC_LIM_DEG") == pytest.approx(130.0)
    finally:
        link.close()
    deadline = time.monotonic() + 2
    while time.monotonic() < deadline and not any(
            m.get("op") == "status" and "ARC_LIM_DEG" in m.get("message", "")
            for m in client.texts):
        time.sleep(0.02)
    status = [m for m in client.texts if m.get("op") == "status"]
    assert any("ARC_LIM_DEG = 200: refused by the firmware (kept 130)" in m["message"]
               for m in status), status


def test_joy_axes_from_cdr_and_json():
    from pivotrig.io.live import joy_axes

    assert joy_axes("cdr", encode_joy(0, (0.25, -0.5, 1.0))) == (0.25, -0.5, 1.0)
    assert joy_axes("json", _joy_json(0.1, 0.2, 0.3)) == (0.1, 0.2, 0.3)
    assert joy_axes("json", b'{"axes": [2.0]}') == (1.0, 0.0, 0.0)  # clamped, missing = 0
    assert joy_axes("json", b'{"axes": [NaN, 0, 0]}') is None
    assert joy_axes("json", b"not json") is None
    assert joy_axes("cdr", b"\x00\x01") is None
    assert joy_axes("protobuf", b"") is None


def test_twist_axes_map_the_teleop_panel_to_the_sticks():
    from pivotrig.io.live import TWIST_FULL_MPS, TWIST_FULL_RADS, twist_axes

    assert (TWIST_FULL_MPS, TWIST_FULL_RADS) == (1.0, 1.0)  # the panel's default +-1: full
    # forward (linear.x) is the stick's y, left (linear.y) its -x, counter-clockwise
    # (angular.z) its r
    assert twist_axes("cdr", _twist("cdr", 1.0, 0.0, 0.0)) == (0.0, 1.0, 0.0)
    assert twist_axes("json", _twist("json", 0.0, 0.5, -1.0)) == (-0.5, 0.0, -1.0)
    assert twist_axes("cdr", _twist("cdr", -3.0, -2.0, 5.0)) == (1.0, -1.0, 1.0)  # clamped
    assert twist_axes("json", b'{"angular": {"z": 0.25}}') == (0.0, 0.0, 0.25)  # missing: 0
    assert twist_axes("json", b'{"linear": {"x": NaN}}') is None
    assert twist_axes("json", b'{"linear": {"x": "fast"}}') is None
    assert twist_axes("json", b"[1, 2]") is None
    assert twist_axes("cdr", b"\x00\x01\x00\x00" + bytes(40)) is None  # truncated
    assert twist_axes("cdr", b"\x00\x00\x00\x00" + bytes(48)) is None  # big-endian
    assert twist_axes("protobuf", b"") is None


def test_the_foxglove_layout_is_current_and_plots_the_bag_topics():
    r = subprocess.run([sys.executable, str(REPO / "docs" / "foxglove_layout.py"), "--check"],
                       capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 0, r.stderr
    text = (REPO / "docs" / "foxglove-layout.json").read_text()
    doc = json.loads(text)
    plotted = set(re.findall(r'"(/[a-z_/]+)\.', text))
    scripts = set(re.findall(r'export const output = \\"(/[a-z_/]+)\\"', text))
    assert scripts == {"/foxglove_script/arc_ends"}
    assert plotted - scripts <= set(TOPICS), plotted - scripts - set(TOPICS)
    assert {"/pivot/setpoint", "/pivot/estimate", "/pivot/truth", "/robot/odom",
            "/drive/command"} <= plotted
    assert '"topicToRender": "/diagnostics"' in text
    assert [t["title"] for t in doc["content"]["tabs"]][:4] == \
        ["pivots", "path", "drive", "diagnostics"]
    assert "2.356194" in text  # the +-135 deg arc ends, in rad
    # the Teleop pad publishes Twist on /cmd_vel faster than FS_LINK_MS (250 ms) runs out,
    # so a held button never trips link loss; up is forward, right is x = +1 (twist_axes)
    def panels(node: object) -> Iterator[dict]:
        if isinstance(node, dict):
            if "panelType" in node:
                yield node
            for v in node.values():
                yield from panels(v)
        elif isinstance(node, list):
            for v in node:
                yield from panels(v)

    teleop = [pn["config"] for pn in panels(doc) if pn["panelType"] == "Teleop"]
    assert len(teleop) == 1, "no Teleop panel"
    cfg = teleop[0]
    assert cfg["topic"] == "/cmd_vel" and cfg["publishRate"] * 0.250 > 2
    from pivotrig.io.live import twist_axes

    def stick(button: str) -> tuple[float, float, float] | None:
        field, value = cfg[button]["field"], cfg[button]["value"]
        kind, axis = field.split("-")
        return twist_axes("json", json.dumps({kind: {axis: value}}).encode())

    assert (stick("upButton"), stick("rightButton"), stick("stopButton")) == \
        ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@pytest.mark.sitl
@pytest.mark.realtime
def test_services_clear_faults_and_calibrate_answer_with_the_firmwares_ack():
    with live_sitl() as (_url, client):
        _call_services(client)


def _call_services(client: LiveClient) -> None:
    assert "services" in client.server_info.get("capabilities", [])
    deadline = time.monotonic() + 5
    while len(client.services) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert set(client.services) == {"clear_faults", "calibrate"}
    got = client.call_service("clear_faults")
    assert isinstance(got, bytes), got
    assert json.loads(got) == {"command": 31100, "result": 0, "accepted": True}
    got = client.call_service("calibrate")
    assert isinstance(got, bytes), got
    answer = json.loads(got)
    assert answer["command"] == 241 and isinstance(answer["result"], int)
    deadline = time.monotonic() + 2
    while True:  # the ack on /diagnostics, on the data queue, may trail the response
        acks = [s.message for t, _, d in list(client.messages) if t == "/diagnostics"
                for s in TYPESTORE.deserialize_cdr(d, TOPICS["/diagnostics"]).status]
        if "command 31100 result 0" in acks or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    assert "command 31100 result 0" in acks, acks


@pytest.mark.parametrize("flags,says", [
    (["--live-pace", "2"], "--live-pace needs --live"),
    (["--live", "8765", "--live-pace", "0"], "--live-pace 0: expected a factor > 0"),
    (["--live", "70000"], "--live 70000: expected a TCP port 0..65535"),
    (["--realtime", "--live", "8765", "--live-pace", "1"],
     "--live-pace: a real-time run already goes at 1 x real time (the pace is for lockstep "
     "runs)"),
])
def test_bad_live_flags_are_one_line_exit_2(tmp_path, flags, says):
    r = subprocess.run(PIVOTRIG + ["run", str(SCENARIO), "--out", str(tmp_path / "o"), *flags],
                       capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 2 and r.stderr.strip() == f"pivotrig: error: {says}", r.stderr

"""A bench secured and reached as a team reaches it (issue 14): `pivotrig sitl
--signing-key` with MAVProxy's signing module, `pivotrig calibrate --signing-key`,
board links over UDP (udpin/udpout, through a loopback relay standing in for a robot
radio), URLs that are wrong, and progress output that fits a log file."""

from __future__ import annotations

import hashlib
import re
import select
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from test_params_sitl import _expect, mavproxy  # the MAVProxy driver of the params tests

from pivotrig.io.mavlink import MavLink, read_param
from pivotrig.protocol import FLAGS, mav
from pivotrig.run.sitl import SitlProcess

pytestmark = [pytest.mark.sitl, pytest.mark.realtime]
REPO = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "pivotrig.cli"]
PASSPHRASE = "pit-crew-2026"
KEY = hashlib.sha256(PASSPHRASE.encode()).digest()  # what MAVProxy's `signing key` uses


@contextmanager
def pivotrig_sitl(*flags: str) -> Iterator[tuple[subprocess.Popen, str]]:
    """`pivotrig sitl` on a free port; yields (process, MAVLink URL); always stopped."""
    p = subprocess.Popen([*CLI, "sitl", "--mavlink-port", "0", "--duration", "90", *flags],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert p.stdout is not None
        url = ""
        lines: list[str] = []
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and "sched:" not in "".join(lines[-1:]):
            line = p.stdout.readline()
            if not line:
                break
            lines.append(line)
            m = re.search(r"firmware on (tcp:127\.0\.0\.1:\d+)", line)
            if m:
                url = m[1]
        assert url, f"pivotrig sitl did not start: {lines} {p.stderr.read() if p.poll() else ''}"
        yield p, url
    finally:
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def _unsigned_count(link: MavLink) -> int:
    link.command_long(mav.MAV_CMD_REQUEST_MESSAGE, float(mav.MAVLINK_MSG_ID_PIVOT_COUNTERS))
    m = link.recv_match("PIVOT_COUNTERS", 3.0)
    assert m is not None, "no PIVOT_COUNTERS"
    return int(m.mav_unsigned)


def test_mavproxy_signing_against_pivotrig_sitl(tmp_path):
    """Unsigned, MAVProxy's param set is ignored (and counted); after `signing key`,
    the same set goes through, as a signed ground station of ours reads back."""
    with pivotrig_sitl("--signing-key", KEY.hex()) as (_p, url):
        gcs = MavLink(url, signing_key=KEY)
        gcs.heartbeat()
        try:
            before = read_param(gcs, "STEER_KP")
            seen: list[str] = []
            with mavproxy(url, tmp_path, modules="param,signing") as (mp, lines):
                _expect(lines, r"Received (\d+) parameters", seen, 40.0)

                def say(cmd: str) -> None:
                    assert mp.stdin is not None
                    mp.stdin.write(cmd + "\n")
                    mp.stdin.flush()

                say(f"param set STEER_KP {before + 1.5:g}")
                deadline = time.monotonic() + 10
                while _unsigned_count(gcs) < 1 and time.monotonic() < deadline:
                    time.sleep(0.1)
                assert _unsigned_count(gcs) >= 1, "the unsigned set was not counted"
                assert read_param(gcs, "STEER_KP") == pytest.approx(before)
                say(f"signing key {PASSPHRASE}")
                _expect(lines, r"(?i)setup signing key|signing", seen, 10.0)
                say(f"param set STEER_KP {before + 2.0:g}")
                deadline = time.monotonic() + 10
                got = before
                while time.monotonic() < deadline and got != pytest.approx(before + 2.0):
                    time.sleep(0.1)
                    got = read_param(gcs, "STEER_KP")
            assert got == pytest.approx(before + 2.0), f"signed MAVProxy set failed: {seen}"
        finally:
            gcs.close()


def test_calibrate_with_signing_key_and_progress_in_a_log(tmp_path):
    """`pivotrig calibrate --signing-key` against `pivotrig sitl --jig --signing-key`:
    stored, and its progress (stdout to a file, not a terminal) is one line per phase,
    no carriage returns."""
    with pivotrig_sitl("--jig", "--signing-key", KEY.hex()) as (_p, url):
        log = tmp_path / "cal.log"
        with log.open("w") as f:
            r = subprocess.run([*CLI, "calibrate", "--url", url, "--yes", "--signing-key",
                                f"@{_keyfile(tmp_path)}", "--cal-time-ms", "500"],
                               stdout=f, stderr=subprocess.PIPE, text=True, timeout=120,
                               check=False)
        text = log.read_text()
        assert r.returncode == 0, (text, r.stderr)
        assert "\r" not in text
        phases = [ln for ln in text.splitlines() if re.match(r"\s+\d+%", ln)]
        assert 2 <= len(phases) <= 30, text
        assert len({ln.split("%", 1)[1] for ln in phases}) == len(phases), "a phase repeated"
        assert "stored" in text.lower(), text


def _keyfile(tmp_path: Path) -> Path:
    f = tmp_path / "key.hex"
    f.write_text(KEY.hex() + "\n")
    return f


class UdpRelay:
    """A robot radio on loopback: UDP on one side, pivot-sitl's MAVLink TCP on the other.
    `udpin` mode sends to the rig's listening port; `udpout` mode listens for the rig."""

    def __init__(self, tcp_url: str, rig_port: int | None = None) -> None:
        host, port = tcp_url.split(":")[1:]
        self.tcp = socket.create_connection((host, int(port)))
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp.bind(("127.0.0.1", 0))
        self.port = self.udp.getsockname()[1]
        self.peer = ("127.0.0.1", rig_port) if rig_port else None
        self.to_rig = self.from_rig = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self.tcp, self.udp], [], [], 0.05)
            if self.tcp in r:
                data = self.tcp.recv(65536)
                if not data:
                    return
                if self.peer is not None:
                    self.udp.sendto(data, self.peer)
                    self.to_rig += 1
            if self.udp in r:
                data, self.peer = self.udp.recvfrom(65536)
                self.tcp.sendall(data)
                self.from_rig += 1

    def close(self) -> None:
        self._stop.set()
        self._t.join(2)
        self.tcp.close()
        self.udp.close()


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


SHORT = """name: radio
duration_s: 2
firmware: {mode: crab}
joystick:
  - {t_s: 0, x: 0, y: 0, r: 0}
  - {t_s: 0.5, x: -1.0, y: 0, r: 0}
expect:
  max_abs_angle_deg: 135
"""


@pytest.mark.parametrize("kind", ["udpout", "udpin"])
def test_board_over_udp_through_a_radio(kind, tmp_path, sitl_binary):
    scn = tmp_path / "radio.yaml"
    scn.write_text(SHORT)
    with SitlProcess(binary=sitl_binary, lockstep=False) as fw:
        rig_port = _free_udp_port() if kind == "udpin" else None
        relay = UdpRelay(fw.mavlink_url, rig_port)
        try:
            url = f"udpout:127.0.0.1:{relay.port}" if kind == "udpout" else \
                f"udpin:127.0.0.1:{rig_port}"
            r = subprocess.run([*CLI, "run", str(scn), "--target", "board", "--mavlink", url,
                                "--can", f"pivot_tcp:{fw.can_channel}", "--yes", "--no-progress",
                                "--out", str(tmp_path / "o")], capture_output=True, text=True,
                               timeout=120, check=False)
        finally:
            relay.close()
    # the link is what is tested here: a verdict, or "timing invalid" (exit 3) when the host
    # itself stalls this machine's vCPUs (the rig's timing guard doing its job)
    assert r.returncode in (0, 1, 3), r.stdout + r.stderr
    assert relay.to_rig > 50 and relay.from_rig > 50, (relay.to_rig, relay.from_rig)
    assert "max_abs_angle_deg" in r.stdout
    # the stick went full left: the pivots were commanded to +90 deg over the radio
    assert re.search(r"max \|true angle\| (8\d|9\d)\.\d", r.stdout), r.stdout


def test_sitl_and_qemu_links_stay_on_loopback():
    """Only a board the user names may be off loopback: the link refuses before it
    sends anything (no connection is tried)."""
    with pytest.raises(Exception, match="only loopback"):
        MavLink("tcp:10.11.12.2:5760")
    with pytest.raises(Exception, match="only loopback"):
        MavLink("udpout:10.11.12.2:14550")


def test_inject_failure_from_a_ground_station_stages_the_fault_live():
    """A pymavlink ground station on a running `pivotrig sitl`: MAV_CMD_INJECT_FAILURE
    (pot of wheel 2 STUCK) is acked and said, and the pivot then stalls under a steering
    stick; a malformed one (instance 7) is refused with its reason. (Real time: the
    running `pivotrig sitl` is the point; the lockstep path is tests/sim/test_inject.py.)"""
    with pivotrig_sitl("--no-rt") as (_p, url):
        gcs = MavLink(url)
        try:
            def drive(x: float, y: float, seconds: float, until=None):
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    gcs.heartbeat()
                    gcs.manual_control(x, y, 0.0)
                    for m in gcs.poll(0.05):
                        if until is not None and until(m):
                            return m
                return None

            def command(*params: float):
                gcs.command_long(mav.MAV_CMD_INJECT_FAILURE, *params)
                keep: list = []
                ack = gcs.recv_match("COMMAND_ACK", 3.0, keep=keep,
                                     cond=lambda m: m.command == mav.MAV_CMD_INJECT_FAILURE)
                assert ack is not None, "no COMMAND_ACK"
                texts = [m.text for m in keep if m.get_type() == "STATUSTEXT"]
                texts += [m.text for m in gcs.poll(0.3) if m.get_type() == "STATUSTEXT"]
                return ack.result, texts

            drive(0.0, 0.0, 0.5)  # the sticks at rest: the boot wait ends
            result, texts = command(float(mav.FAILURE_UNIT_SENSOR_MAG),
                                    float(mav.FAILURE_TYPE_STUCK), 7.0)
            assert result == mav.MAV_RESULT_DENIED
            assert "INJECT_FAILURE refused: instance not 0 (all) .. 4" in texts, texts
            result, texts = command(float(mav.FAILURE_UNIT_SENSOR_MAG),
                                    float(mav.FAILURE_TYPE_STUCK), 2.0)
            assert result == mav.MAV_RESULT_ACCEPTED
            assert "INJECT_FAILURE: pot_stuck, wheel 2" in texts, texts
            stall = FLAGS["stall_2"]
            got = drive(-0.5, 0.3, 5.0, until=lambda m: m.get_type() == "PIVOT_STATUS"
                        and m.flags & stall)
            assert got is not None, "pivot 2 never stalled with its pot stuck"
        finally:
            gcs.close()

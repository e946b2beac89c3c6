"""No silent drops (issue 14): a CAN frame the firmware cannot send is counted.

pivot-sitl runs in real time, where a CAN peer that cannot take a frame costs
the frame rather than stalling the control loop. The peer here connects with a
small receive buffer and never reads, so the socket fills and the port's sends
start to fail; PIVOT_COUNTERS.can_tx_dropped, read over MAVLink, must then
count them (and read 0 while the peer still takes every frame).
"""

from __future__ import annotations

import socket
import subprocess
import time
from collections.abc import Iterator

import pytest

from pivotrig.protocol import mav

pytestmark = [pytest.mark.sitl, pytest.mark.realtime]

RATE_HZ = 1000  # 2 CAN frames a step: a stuck peer fills the socket within seconds
GIVE_UP_S = 60.0  # a failure, not a timing figure: the drop never came


class _Sitl:
    """pivot-sitl --realtime on free loopback ports, always stopped."""

    def __init__(self, binary: str) -> None:
        self.proc = subprocess.Popen(
            [binary, "--mavlink-port", "0", "--can", "tcp:127.0.0.1:0", "--realtime",
             "--rate-hz", str(RATE_HZ)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
        self.mav_port = self.can_port = 0
        assert self.proc.stdout is not None
        for raw in iter(self.proc.stdout.readline, b""):
            line = raw.decode().strip()
            if line.startswith("pivot-sitl: mavlink tcp:"):
                self.mav_port = int(line.rsplit(":", 1)[1])
            elif line.startswith("pivot-sitl: can tcp:"):
                self.can_port = int(line.rsplit(":", 1)[1])
            elif line == "pivot-sitl: ready":
                break
        if not (self.mav_port and self.can_port):
            err = self.proc.stderr.read().decode() if self.proc.stderr else ""
            self.stop()
            pytest.fail(f"pivot-sitl did not start: {err}")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for s in (self.proc.stdout, self.proc.stderr):
            if s is not None:
                s.close()


@pytest.fixture
def sitl(sitl_binary) -> Iterator[_Sitl]:
    s = _Sitl(str(sitl_binary))
    try:
        yield s
    finally:
        s.stop()


def _counters(link: socket.socket, parser) -> Iterator[object]:
    """Every PIVOT_COUNTERS the firmware sends (1 Hz), as it comes."""
    deadline = time.monotonic() + GIVE_UP_S
    while time.monotonic() < deadline:
        try:
            data = link.recv(65536)
        except TimeoutError:
            continue
        if not data:
            raise AssertionError("pivot-sitl closed the MAVLink link")
        for m in parser.parse_buffer(data) or []:
            if m.get_type() == "PIVOT_COUNTERS":
                yield m
    raise AssertionError(f"no PIVOT_COUNTERS within {GIVE_UP_S:.0f} s")


def _drain(sock: socket.socket) -> int:
    n = 0
    while True:
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            return n
        if not data:
            return n
        n += len(data)


def test_can_frames_a_full_socket_refuses_are_counted(sitl):
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    with socket.create_connection(("127.0.0.1", sitl.mav_port)) as link:
        link.settimeout(1.0)
        counters = _counters(link, parser)

        # a peer that takes every frame: nothing dropped
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as reader:
            reader.connect(("127.0.0.1", sitl.can_port))
            reader.setblocking(False)
            got = 0
            for _ in range(3):
                c = next(counters)
                got += _drain(reader)
            assert got > 0, "no CAN frames reached a reading peer"
            assert c.can_tx_dropped == 0, f"dropped {c.can_tx_dropped} frames to a reading peer"

        # a peer that never reads, with a small buffer: the socket fills
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as stuck:
            stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            stuck.connect(("127.0.0.1", sitl.can_port))
            c = next(c for c in counters if c.can_tx_dropped > 0)
            assert sitl.proc.poll() is None, "pivot-sitl died"
            # the count only grows: the next report holds at least as many
            later = next(counters)
        assert later.can_tx_dropped >= c.can_tx_dropped > 0

"""io/can.py: the lockstep runner's PivotTcpLink needs no python-can; the python-can bus
(PivotTcpBus, the `pivot_tcp` interface) is the same link with python-can's API."""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import can
import pytest

from pivotrig.io.can import PivotTcpLink, crc8, encode_frame, frame_encoder
from pivotrig.io.can import _crc8_py as crc8_py


def test_a_lockstep_run_s_modules_do_not_load_python_can():
    """The lockstep path (its runner, targets, the CLI) imports without python-can (~0.1 s
    of a run's start-up); the python-can bus loads it when asked for, and is a BusABC."""
    code = ("import sys\n"
            "import pivotrig.cli, pivotrig.run.lockstep, pivotrig.run.targets, pivotrig.replay\n"
            "print('can' in sys.modules)\n"
            "from pivotrig.io.can import PivotTcpBus\n"
            "import can\n"
            "print(issubclass(PivotTcpBus, can.BusABC), 'can' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})
    assert out.stdout.split() == ["False", "True", "True"]


def test_the_tick_frames_are_encode_frame_s():
    """frame_encoder (header made once) and the C CRC-8 give encode_frame's bytes."""
    enc = frame_encoder(0x123, 8)
    for _ in range(200):
        data = os.urandom(8)
        assert enc(data) == encode_frame(0x123, data)
        assert crc8(data) == crc8_py(data)
    assert enc(b"\x01\x02") == encode_frame(0x123, b"\x01\x02")  # another length


def test_link_and_bus_carry_the_same_frames():
    """A PivotTcpLink and a PivotTcpBus (python-can's Bus(interface='pivot_tcp')) on a
    loopback server: frames both ways, and a closed peer is python-can's CanOperationError."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(2)
    chan = f"127.0.0.1:{srv.getsockname()[1]}"
    link = PivotTcpLink(channel=chan)
    peer_l, _ = srv.accept()
    bus = can.Bus(interface="pivot_tcp", channel=chan)
    peer_b, _ = srv.accept()
    srv.close()
    try:
        wire = encode_frame(0x10, b"\x01\x02\x03") + encode_frame(0x11, b"")
        peer_l.sendall(wire)
        peer_b.sendall(wire)
        assert link.recv_raw(2.0) == (0x10, b"\x01\x02\x03")
        assert link.recv_raw(2.0) == (0x11, b"")
        m = bus.recv(2.0)
        assert (m.arbitration_id, bytes(m.data)) == (0x10, b"\x01\x02\x03")
        link.send_many(wire)
        bus.send(can.Message(arbitration_id=0x10, data=b"\x01\x02\x03", is_extended_id=False))
        peer_l.settimeout(2.0)
        peer_b.settimeout(2.0)
        assert peer_l.recv(100) == wire
        assert peer_b.recv(100) == encode_frame(0x10, b"\x01\x02\x03")
        peer_l.close()
        with pytest.raises(can.CanOperationError, match="closed by peer"):
            link.recv_raw(2.0)
    finally:
        link.shutdown()
        bus.shutdown()
        peer_b.close()

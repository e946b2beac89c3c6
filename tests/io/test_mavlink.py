"""io/mavlink.py's own framing of the tick path: the frames it packs and the messages it
decodes are pymavlink's, byte for byte and field for field."""

from __future__ import annotations

import random
import socket
from collections.abc import Iterator

import pytest

from pivotrig.io.mavlink import MavLink
from pivotrig.protocol import mav


@pytest.fixture
def pair() -> Iterator[tuple[MavLink, socket.socket]]:
    """A MavLink connected to a loopback socket standing in for the firmware."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    link = MavLink(f"tcp:127.0.0.1:{srv.getsockname()[1]}")
    peer, _ = srv.accept()
    srv.close()
    try:
        yield link, peer
    finally:
        link.close()
        peer.close()


def _status(rnd: random.Random) -> object:
    return mav.MAVLink_pivot_status_message(
        rnd.randrange(1 << 40), [rnd.uniform(-3, 3) for _ in range(4)],
        [rnd.uniform(-3, 3) for _ in range(4)], [rnd.randrange(1024) for _ in range(4)],
        [rnd.uniform(-1, 1) for _ in range(4)], [0.0, 0.0, 0.0, rnd.uniform(-1, 1)],
        rnd.randrange(1, 6), 1, rnd.randrange(256), rnd.choice((1, -1)), 0,
        [0, 0, 0, rnd.randrange(3)], rnd.randrange(1 << 32))


def _firmware_stream(rnd: random.Random, n: int) -> list[bytes]:
    """n frames as the firmware sends them: telemetry, texts, params, acks, heartbeats."""
    fw = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = []
    for _ in range(n):
        k = rnd.randrange(5)
        if k == 0:
            m = _status(rnd)
        elif k == 1:
            m = mav.MAVLink_statustext_message(4, b"pivot 3 stalled"[:rnd.randrange(16)])
        elif k == 2:
            m = mav.MAVLink_param_value_message(b"STEER_KP", rnd.uniform(0, 5), 9, 40, 3)
        elif k == 3:
            m = mav.MAVLink_heartbeat_message(1, 2, 0, 0, 4, 3)
        else:
            m = mav.MAVLink_command_ack_message(176, rnd.randrange(5))
        frames.append(m.pack(fw))
        fw.seq = (fw.seq + 1) % 256
    return frames


def _same(got: list, want: list) -> None:
    assert [m.get_type() for m in got] == [m.get_type() for m in want]
    for a, b in zip(got, want, strict=True):
        assert type(a) is type(b)
        assert {k: v for k, v in vars(a).items() if k != "_header"} == \
            {k: v for k, v in vars(b).items() if k != "_header"}
        assert vars(a.get_header()) == vars(b.get_header())


def _poll_all(link: MavLink, peer: socket.socket, chunks: list[bytes]) -> list:
    got = []
    for c in chunks:
        peer.sendall(c)
        got += link.poll(1.0)
    got += link.poll(0.2)
    return got


def test_polled_messages_are_pymavlinks(pair) -> None:
    """Frames in arbitrary chunks (a frame cut in two, several in one read), a bad CRC,
    garbage and a MAVLink 1 frame in between: the same messages, in the same order, as
    pymavlink's parser gives for the same bytes, and the bad data counted."""
    link, peer = pair
    rnd = random.Random(7)
    frames = _firmware_stream(rnd, 200)
    bad = bytearray(frames[5])
    bad[-1] ^= 0xFF  # CRC
    v1 = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    v1_frame = mav.MAVLink_heartbeat_message(1, 2, 0, 0, 4, 3).pack(v1, force_mavlink1=True)
    wire = b"".join(frames[:40]) + bytes(bad) + b"\x00\x17junk" + v1_frame + b"".join(frames[40:])
    cuts = sorted(rnd.sample(range(1, len(wire)), 60))
    chunks = [wire[a:b] for a, b in zip([0, *cuts], [*cuts, len(wire)], strict=True)]
    ref = mav.MAVLink(None)
    ref.robust_parsing = True
    parsed = ref.parse_buffer(wire)
    want = [m for m in parsed if m.get_type() != "BAD_DATA"]
    got = _poll_all(link, peer, chunks)
    _same(got, want)
    assert "HEARTBEAT" in [m.get_type() for m in want[40:42]]  # the MAVLink 1 frame
    assert link.rx_bad == len(parsed) - len(want) >= 2
    assert link.rx_msgs == len(want) > 190


def test_manual_control_frames_are_pymavlinks(pair) -> None:
    """MANUAL_CONTROL as packed here (no signing) is pymavlink's frame, byte for byte, at
    every sequence number; the tlog and the firmware see the same bytes."""
    link, peer = pair
    ref = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    rnd = random.Random(3)
    want = []
    for i in range(300):
        x, y, r = (0.0, 0.0, 0.0) if i % 9 == 0 else (rnd.uniform(-1.2, 1.2) for _ in "xyr")
        buttons = rnd.choice((0, 1, 0x8000))
        mx, my, mr = link.manual_control(x, y, r, buttons)
        assert (mx, my, mr) == (max(-1000, min(1000, round(y * 1000))),
                                max(-1000, min(1000, round(x * 1000))),
                                max(-1000, min(1000, round(r * 1000))))
        want.append(mav.MAVLink_manual_control_message(1, mx, my, 0, mr, buttons).pack(ref))
        ref.seq = (ref.seq + 1) % 256
    wire = b"".join(want)
    got = b""
    peer.settimeout(2.0)
    while len(got) < len(wire):
        got += peer.recv(65536)
    assert got == wire


def test_a_signing_link_signs_manual_control(pair) -> None:
    """With a signing key the frames go through pymavlink (signed), not the fast packer."""
    link, peer = pair
    link.setup_signing(bytes(range(32)))
    link.manual_control(0.5, 0.0, 0.0)
    peer.settimeout(2.0)
    frame = peer.recv(65536)
    assert frame[0] == 0xFD and frame[2] & 0x01  # MAVLINK_IFLAG_SIGNED
    assert len(frame) == 12 + frame[1] + 13

"""The MAVLink link to the firmware (pymavlink, the generated pivot dialect).

A link is one URL, as with pymavlink's ``mavlink_connection()``:
``tcp:127.0.0.1:5760`` (SITL, QEMU), ``serial:/dev/ttyACM0:115200`` (bench), and for
a board behind a robot radio ``tcp:HOST:PORT``, ``udpin:HOST:PORT`` (listen there; the
board's packets name the peer) or ``udpout:HOST:PORT`` (send there). Only loopback
addresses are accepted unless the caller says the user named a board
(``remote_ok=True``, ``--target board`` and ``calibrate --url``).
"""

from __future__ import annotations

import select
import socket
import struct
import time
from collections.abc import Callable
from typing import Any

from pivotrig.errors import LinkError
from pivotrig.protocol import mav

INT16_MAX = 32767
RIG_SYSID = 255
RIG_COMPID = 190  # MAV_COMP_ID_MISSIONPLANNER
FW_SYSID = 1
FW_COMPID = 1
LOOPBACK = ("127.0.0.1", "localhost", "::1")


def _axis(v: float) -> int:
    return max(-1000, min(1000, round(v * 1000.0)))


_V2 = 0xFD  # MAVLink 2 start byte
_V2_HEADER = struct.Struct("<BBBBBBBHB")


def _v2_frame(seq: int, sysid: int, compid: int, msg_id: int, crc_extra: bytes,
              payload: bytes, crc16: Callable[[bytes, int], int]) -> bytes:
    """An unsigned MAVLink 2 frame, byte for byte as pymavlink's MAVLink_message._pack makes
    it: trailing zero bytes of the payload cut (one kept), CRC-16/MCRF4XX over the header
    after the start byte, the payload and the message's CRC extra."""
    body = payload.rstrip(b"\x00") or payload[:1]
    head = _V2_HEADER.pack(_V2, len(body), 0, 0, seq, sysid, compid, msg_id & 0xFFFF,
                           msg_id >> 16)
    crc = crc16(crc_extra, crc16(head[1:] + body, 0xFFFF))
    return head + body + bytes((crc & 0xFF, crc >> 8))


class _FastRx:
    """pymavlink's decode of unsigned MAVLink 2 frames without its byte-by-byte parser:
    the same message objects (class, fields, header, msgbuf, payload, crc), each frame's
    layout read once from the generated dialect's class (struct, field order, arrays).
    ``parse`` takes whole, valid frames from the front of a buffer and stops at anything
    else (a part frame, MAVLink 1, a signature, a bad CRC, an unknown id), where pymavlink
    takes the rest over as before."""

    def __init__(self, module: Any) -> None:
        self._map = module.mavlink_map
        self._header = module.MAVLink_header
        self._crc16 = module.mcrf4xx
        self._specs: dict[int, Any] = {}

    def _spec(self, msg_id: int) -> Any:
        spec = self._specs.get(msg_id)
        if spec is None and msg_id in self._map:
            cls = self._map[msg_id]
            lengths = cls.lengths
            fields = [(sum(lengths[:order]), lengths[order]) for order in cls.orders]
            strings = any("char" in t for t in cls.fieldtypes)
            spec = self._specs[msg_id] = (cls, cls.unpacker, cls.unpacker.size, fields,
                                          bytes((cls.crc_extra,)), strings)
        return spec

    def parse(self, data: bytes) -> tuple[list[Any], int]:
        """(messages, bytes used) from the front of data."""
        out: list[Any] = []
        crc16, header = self._crc16, self._header
        i, n = 0, len(data)
        while n - i >= 12 and data[i] == _V2 and data[i + 2] == 0:
            mlen = data[i + 1]
            end = i + 12 + mlen
            if end > n:
                break
            msg_id = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            spec = self._spec(msg_id)
            if spec is None:
                break
            cls, unpacker, size, fields, extra, strings = spec
            crc = data[end - 2] | (data[end - 1] << 8)
            if crc16(extra, crc16(data[i + 1:end - 2], 0xFFFF)) != crc:
                break
            payload = data[i + 10:end - 2]
            if len(payload) < size:
                payload += bytes(size - len(payload))
            t = unpacker.unpack(payload[:size])
            values = [t[tip] if length == 1 or isinstance(t[tip], bytes)
                      else list(t[tip:tip + length]) for tip, length in fields]
            if strings:
                values = [v.rstrip(b"\x00") if isinstance(v, bytes) else v for v in values]
            m = cls(*values)
            msgbuf = bytearray(data[i:end])
            m._signed = False
            m._msgbuf = msgbuf
            m._payload = msgbuf[6:-2]
            m._crc = crc
            m._header = header(msg_id, 0, data[i + 3], mlen, data[i + 4], data[i + 5],
                               data[i + 6])
            out.append(m)
            i = end
        return out, i


def _host_port(url: str, rest: str, remote_ok: bool) -> tuple[str, int]:
    """HOST:PORT of a network URL, checked: a port in 1..65535, a host, and loopback
    unless remote_ok. LinkError naming the URL otherwise."""
    host, sep, port_s = rest.rpartition(":")
    host = host.strip("[]")
    if not sep or not host:
        raise LinkError(f"{url}: expected HOST:PORT after {url.split(':', 1)[0]}:")
    try:
        port = int(port_s)
    except ValueError:
        raise LinkError(f"{url}: bad port {port_s!r}") from None
    if not 1 <= port <= 65535:
        raise LinkError(f"{url}: bad port {port}: expected 1..65535")
    if not remote_ok and host not in LOOPBACK:
        raise LinkError(f"{url}: only loopback addresses (127.0.0.1, ::1) are allowed here; "
                        "a board on a robot network is reached with --target board")
    return host, port


def _resolve(url: str, host: str, port: int, kind: int) -> tuple[int, Any]:
    """(family, sockaddr) of host:port; LinkError naming the URL when it does not resolve."""
    if host == "localhost":
        host = "127.0.0.1"
    try:
        info = socket.getaddrinfo(host, port, type=kind)
    except (socket.gaierror, UnicodeError) as e:
        raise LinkError(f"{url}: cannot resolve host {host!r}: {e}") from None
    return info[0][0], info[0][4]


class MavLink:
    """MAVLink 2 over TCP, UDP (udpin/udpout) or a serial port."""

    def __init__(self, url: str, connect_timeout: float = 5.0, signing_key: bytes | None = None,
                 sysid: int = RIG_SYSID, compid: int = RIG_COMPID,
                 remote_ok: bool = False) -> None:
        self.url = url
        self.tap: Callable[[bytes], list[bytes]] | None = None  # outgoing filter (faults)
        self._sock: socket.socket | None = None
        self._udp_peer: Any = None  # UDP: where sends go (udpin: learned from the board)
        self._udp = False
        self._stash = b""  # udpin: the first packet, read while waiting for the board
        self._serial: Any = None
        kind, _, rest = url.partition(":")
        if kind == "tcp":
            host, port = _host_port(url, rest, remote_ok)
            self._sock = self._connect(url, host, port, connect_timeout)
        elif kind in ("udpin", "udpout"):
            host, port = _host_port(url, rest, remote_ok)
            family, addr = _resolve(url, host, port, socket.SOCK_DGRAM)
            self._udp = True
            self._sock = socket.socket(family, socket.SOCK_DGRAM)
            try:
                if kind == "udpin":
                    self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                    self._sock.bind(addr)
                else:
                    self._udp_peer = addr
            except OSError as e:
                self._sock.close()
                raise LinkError(f"{url}: cannot listen there: {e.strerror or e}") from None
            if kind == "udpin":
                self._udp_wait_peer(connect_timeout)
        elif kind == "serial":
            dev, _, baud_s = rest.rpartition(":")
            if not dev:
                dev, baud_s = rest, "115200"
            try:
                import serial  # pyserial, a python-can dependency

                self._serial = serial.Serial(dev, int(baud_s), timeout=0)
            except (OSError, ValueError) as e:
                raise LinkError(f"{url}: cannot open serial port: {e}") from e
        else:
            raise LinkError(f"{url}: expected tcp:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT "
                            "or serial:DEVICE:BAUD")
        self._look: Callable[[int], list[Any]] = lambda _ms: [True]  # see _read_bytes
        if self._sock is not None and not self._udp and hasattr(select, "poll"):
            poller = select.poll()
            poller.register(self._sock, select.POLLIN | select.POLLERR | select.POLLHUP)
            self._look = poller.poll
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        # without signing, the frames of the tick path are packed and decoded here
        # (_v2_frame, _FastRx: the same bytes and messages, a fraction of pymavlink's time)
        fast = mav.mcrf4xx is not None and float(mav.WIRE_PROTOCOL_VERSION) == 2.0
        self._fast_rx = _FastRx(mav) if fast else None
        self._crc16 = mav.mcrf4xx
        manual = self._manual = mav.MAVLink_manual_control_message
        self._fast_tx = fast and not any(manual.array_lengths)
        self._manual_extra = bytes((manual.crc_extra,))
        if signing_key is not None:
            self.setup_signing(signing_key)
        self._pending: list[Any] = []  # parsed but not yet handed out (recv_match)
        self.rx_msgs = 0
        self.rx_bad = 0
        self.seq_gaps = 0
        self._last_rx_seq: int | None = None
        self._frames: list[tuple[int, bytes]] | None = None  # the run's tlog (log_frames)
        self._clock_us: Callable[[], int] = lambda: 0

    def log_frames(self, frames: list[tuple[int, bytes]], clock_us: Callable[[], int]) -> None:
        """From now on every frame sent and every good frame received is appended to
        frames as (clock_us(), the frame's bytes): a tlog both ways, as MAVProxy logs."""
        self._frames, self._clock_us = frames, clock_us

    @staticmethod
    def _connect(url: str, host: str, port: int, timeout: float) -> socket.socket:
        deadline = time.monotonic() + timeout
        family, addr = _resolve(url, host, port, socket.SOCK_STREAM)
        while True:
            s = socket.socket(family, socket.SOCK_STREAM)
            try:
                s.settimeout(max(0.1, deadline - time.monotonic()))
                s.connect(addr)
                s.settimeout(None)
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                return s
            except OSError as e:
                s.close()
                if time.monotonic() > deadline:
                    raise LinkError(f"{url}: cannot connect: {e.strerror or e}") from None
                time.sleep(0.01)

    def _udp_wait_peer(self, timeout: float) -> None:
        """udpin: the board's first packet names where to answer (until then a send
        would go nowhere), so "connected" means heard from."""
        assert self._sock is not None
        r, _, _ = select.select([self._sock], [], [], timeout)
        if not r:
            self._sock.close()
            raise LinkError(f"{self.url}: nothing heard from the board within {timeout:.0f} s "
                            "(is it sending to this address and port?)")
        data, self._udp_peer = self._sock.recvfrom(65536)
        self._stash = data

    def setup_signing(self, key: bytes, link_id: int = 0) -> None:
        if len(key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(key)}")
        self.mav.signing.secret_key = key
        self.mav.signing.link_id = link_id
        self.mav.signing.timestamp = int((time.time() - 1420070400) * 100000)
        self.mav.signing.sign_outgoing = True
        # telemetry from the firmware may come unsigned; commands to it may not
        self.mav.signing.allow_unsigned_callback = lambda _mav, _msg_id: True

    # -- sending ------------------------------------------------------------
    @property
    def last_seq(self) -> int:
        """Sequence number of the last message sent."""
        return (self.mav.seq - 1) & 0xFF

    def send(self, msg: Any) -> int:
        return self._sent(msg.pack(self.mav))

    def _sent(self, buf: bytes) -> int:
        """Write a frame packed with the current seq; the next gets the next seq."""
        self.mav.seq = (self.mav.seq + 1) % 256
        self.write(buf)
        if self._frames is not None:
            self._frames.append((self._clock_us(), bytes(buf)))
        return self.last_seq

    def write(self, buf: bytes) -> None:
        if self.tap is not None:  # staged link faults (link_faults.LinkFaults.outgoing)
            for b in self.tap(buf):
                self._write(b)
        else:
            self._write(buf)

    def _write(self, buf: bytes) -> None:
        try:
            if self._udp:
                if self._udp_peer is not None:  # udpin: nothing heard yet, nobody to send to
                    self._sock.sendto(buf, self._udp_peer)
            elif self._sock is not None:
                self._sock.sendall(buf)
            else:
                self._serial.write(buf)
        except OSError as e:
            raise LinkError(f"{self.url}: send failed: {e}") from e

    def heartbeat(self) -> int:
        return self.send(mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3))

    def manual_control(self, x: float, y: float, r: float,
                       buttons: int = 0) -> tuple[int, int, int]:
        """Send the note's (x, y, r); returns the axes as sent (MAVLink x, y, r)."""
        mx, my, mr = _axis(y), _axis(x), _axis(r)
        link = self.mav
        if self._fast_tx and not link.signing.sign_outgoing:
            cls = self._manual
            kw = {"target": FW_SYSID, "x": mx, "y": my, "z": 0, "r": mr, "buttons": buttons}
            payload = cls.unpacker.pack(*[kw.get(f, 0) for f in cls.ordered_fieldnames])
            self._sent(_v2_frame(link.seq, link.srcSystem, link.srcComponent, cls.id,
                                 self._manual_extra, payload, self._crc16))
        else:
            self.send(self._manual(FW_SYSID, mx, my, 0, mr, buttons))
        return mx, my, mr

    def command_long(self, command: int, *params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        return self.send(mav.MAVLink_command_long_message(FW_SYSID, FW_COMPID, command, 0, *p))

    def set_mode(self, mode: int, orientation: int = 0) -> int:
        return self.command_long(mav.MAV_CMD_DO_SET_MODE, 1.0, float(mode), float(orientation))

    def param_set(self, name: str, value: float) -> int:
        return self.send(mav.MAVLink_param_set_message(
            FW_SYSID, FW_COMPID, name.encode("ascii"), float(value), mav.MAV_PARAM_TYPE_REAL32))

    def param_request(self, name: str) -> int:
        """PARAM_REQUEST_READ by name (the answer is a PARAM_VALUE)."""
        return self.send(mav.MAVLink_param_request_read_message(
            FW_SYSID, FW_COMPID, name.encode("ascii"), -1))

    def set_message_interval(self, msg_id: int, interval_us: float) -> int:
        return self.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id),
                                 float(interval_us))

    # -- receiving ----------------------------------------------------------
    def _read_bytes(self, timeout: float) -> bytes:
        if self._stash:
            data, self._stash = self._stash, b""
            return data
        if self._sock is not None:
            # a look without waiting (once per lockstep tick, most of them with nothing to
            # read) is a poll(0) on a registered poller: one system call and no exception
            # (a recv that does not block raises BlockingIOError: ~1.5 us more)
            wait = timeout > 0.0 or self._udp
            if wait:
                r, _, _ = select.select([self._sock], [], [], max(0.0, timeout))
                if not r:
                    return b""
            elif not self._look(0):
                return b""
            try:
                if self._udp:
                    data, peer = self._sock.recvfrom(65536)
                    if self.url.startswith("udpin:"):
                        self._udp_peer = peer  # answer the board where it sends from
                    return data
                data = self._sock.recv(262144) if wait else self._sock.recv(
                    262144, socket.MSG_DONTWAIT)
            except BlockingIOError:
                return b""
            except OSError as e:
                raise LinkError(f"{self.url}: receive failed: {e}") from e
            if not data:
                raise LinkError(f"{self.url}: connection closed by the firmware")
            return data
        data = self._serial.read(65536)
        if not data and timeout > 0:
            time.sleep(min(timeout, 0.001))
        return data

    def poll(self, timeout: float = 0.0) -> list[Any]:
        """Messages that have arrived, waiting up to timeout for the first bytes."""
        if self._pending:
            out, self._pending = self._pending, []
            return out
        data = self._read_bytes(timeout)
        if not data:
            return []
        try:
            link = self.mav
            if self._fast_rx is not None and link.signing.secret_key is None \
                    and link.buf_len() == 0:
                msgs, used = self._fast_rx.parse(data)
                link.total_bytes_received += used
                link.total_packets_received += len(msgs)
                if used < len(data):
                    msgs += link.parse_buffer(data[used:]) or []
            else:
                msgs = link.parse_buffer(data) or []
        except Exception as e:  # pymavlink raises its own MAVError types
            self.rx_bad += 1
            raise LinkError(f"{self.url}: bad MAVLink data: {e}") from e
        out = []
        frames = self._frames
        t_us = self._clock_us() if frames is not None else 0
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.rx_bad += 1
                continue
            if frames is not None:
                frames.append((t_us, bytes(m.get_msgbuf())))
            self.rx_msgs += 1
            seq = m.get_seq()
            if self._last_rx_seq is not None and seq != (self._last_rx_seq + 1) & 0xFF:
                self.seq_gaps += 1
            self._last_rx_seq = seq
            out.append(m)
        return out

    def clock(self) -> float:
        """Seconds on the link's clock: the wall clock (time.monotonic). Whatever waits on
        a link reads this, so a link that steps a lockstep firmware as it waits
        (run/stepper.py SteppedLink) gives it the firmware's time instead."""
        return time.monotonic()

    def recv_match(self, type_: str | tuple[str, ...], timeout: float,
                   cond: Any = None, keep: list[Any] | None = None) -> Any:
        """First message of type(s) within timeout (others go to keep), else None."""
        types = (type_,) if isinstance(type_, str) else type_
        deadline = self.clock() + timeout
        while True:
            remaining = deadline - self.clock()
            if remaining < 0:
                return None
            msgs = self.poll(min(remaining, 0.05))
            for i, m in enumerate(msgs):
                if m.get_type() in types and (cond is None or cond(m)):
                    self._pending = msgs[i + 1:] + self._pending
                    return m
                if keep is not None:
                    keep.append(m)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self._serial is not None:
            self._serial.close()
            self._serial = None


def _param_value(link: MavLink, name: str, timeout: float) -> float | None:
    m = link.recv_match("PARAM_VALUE", timeout, cond=lambda m: m.param_id.rstrip("\x00") == name)
    return None if m is None else float(m.param_value)


def read_param(link: MavLink, name: str, timeout: float = 2.0, tries: int = 3) -> float:
    """PARAM_REQUEST_READ by name; the value the firmware answers. LinkError after tries
    requests without an answer."""
    for _ in range(tries):
        link.param_request(name)
        value = _param_value(link, name, timeout)
        if value is not None:
            return value
    raise LinkError(f"param {name}: no PARAM_VALUE from {link.url} after {tries} requests")


def set_param(link: MavLink, name: str, value: float, timeout: float = 2.0) -> float:
    """PARAM_SET and the value the firmware answers (unchanged if it refused)."""
    link.param_set(name, value)
    got = _param_value(link, name, timeout)
    if got is None:
        raise LinkError(f"param {name}: no PARAM_VALUE answer from {link.url}")
    return got

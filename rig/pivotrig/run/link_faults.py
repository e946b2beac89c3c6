"""Faults of the rig's links (io/fault_catalogue.py), applied by the lockstep runner in
simulated time: CAN loss, corruption, latency and bus-off; MAVLink latency, duplicates
and reordering of the joystick stream.

CAN: each tick the rig hands ``pot_frames`` the POT_FEEDBACK payload it would send and
``commands`` the STEER_CMD / DRIVE_CMD payloads the firmware answered; they return what
reaches the other side this tick. SIM_TICK is the lockstep clock, not a bus frame: it
always goes. MAVLink: ``outgoing`` filters each buffer the rig writes (only
MANUAL_CONTROL is touched) and ``wire_seq`` is the sequence number of the last message
actually written, which SIM_TICK carries so the firmware's lockstep sync still holds.

Random draws come from generators seeded by (seed, fault index): same seed, same run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

CAN_KINDS = ("can_bus_off", "can_loss_pct", "can_corrupt", "can_latency")
MAV_KINDS = ("mavlink_latency", "mavlink_duplicate", "mavlink_reorder")
KINDS = CAN_KINDS + MAV_KINDS
POT_SIGNAL_MAX = 1023  # pivot.dbc: POT_1..4 are 16-bit little-endian, range 0..1023
MANUAL_CONTROL_ID = 69


@dataclass
class _Fault:
    kind: str
    t0_us: int
    t1_us: int
    p: dict[str, float]
    rng: Any

    def active(self, t_us: int) -> bool:
        return self.t0_us <= t_us < self.t1_us


@dataclass
class _Delayed:
    """Frames in flight: (due time, order sent, payload)."""

    queue: list[tuple[int, int, Any]] = field(default_factory=list)
    n: int = 0

    def put(self, due_us: int, item: Any) -> None:
        self.queue.append((due_us, self.n, item))
        self.n += 1

    def due(self, t_us: int) -> list[Any]:
        ready = sorted(q for q in self.queue if q[0] <= t_us)
        self.queue = [q for q in self.queue if q[0] > t_us]
        return [q[2] for q in ready]


def pot_payload_in_range(data: bytes) -> bool:
    """Would a DBC decode of this POT_FEEDBACK payload find every signal in range?"""
    return all(int.from_bytes(data[i:i + 2], "little") <= POT_SIGNAL_MAX for i in range(0, 8, 2))


class LinkFaults:
    """The link faults of one run; ``stats`` counts what they did (report run.link_stats)."""

    def __init__(self, seed: int) -> None:
        self._seed = seed
        self._n = 0
        self.faults: list[_Fault] = []
        self.now_us = 0
        self._pots_in_flight = _Delayed()
        self._cmds_in_flight = _Delayed()
        self._held: bytes | None = None
        self._wire_seq: int | None = None
        self.stats = {"can_frames_lost": 0, "can_pot_frames_lost": 0, "can_frames_corrupted": 0,
                      "can_frames_out_of_range": 0, "mav_duplicated": 0, "mav_reordered": 0}

    def add(self, kind: str, t0_us: int, t1_us: int, params: dict[str, float]) -> None:
        if kind not in KINDS:
            raise ValueError(f"link fault must be one of {', '.join(KINDS)}, got {kind!r}")
        self.faults.append(_Fault(kind, t0_us, t1_us, dict(params),
                                  np.random.default_rng([self._seed, 1000 + self._n])))
        self._n += 1

    def _active(self, t_us: int, kinds: tuple[str, ...]) -> list[_Fault]:
        return [f for f in self.faults if f.kind in kinds and f.active(t_us)]

    # ---------------------------------------------------------------- CAN

    def _lost(self, t_us: int) -> bool:
        """One frame crossing the bus at t_us: is it lost? (one draw per loss fault)"""
        lost = False
        for f in self._active(t_us, ("can_bus_off", "can_loss_pct")):
            if f.kind == "can_bus_off" or float(f.rng.random()) * 100.0 < f.p["pct"]:
                lost = True
        if lost:
            self.stats["can_frames_lost"] += 1
        return lost

    def _latency_us(self, t_us: int) -> int:
        us = 0
        for f in self._active(t_us, ("can_latency",)):
            us += round((f.p["ms"] + f.p["jitter_ms"] * float(f.rng.random())) * 1000.0)
        return us

    def _corrupt(self, t_us: int, data: bytes) -> bytes:
        for f in self._active(t_us, ("can_corrupt",)):
            if float(f.rng.random()) * 100.0 >= f.p["pct"]:
                continue
            bits = f.rng.choice(8 * len(data), size=int(f.p["bits"]), replace=False)
            b = bytearray(data)
            for i in bits:
                b[int(i) // 8] ^= 1 << (int(i) % 8)
            data = bytes(b)
            self.stats["can_frames_corrupted"] += 1
            if not pot_payload_in_range(data):
                self.stats["can_frames_out_of_range"] += 1
        return data

    def pot_frames(self, t_us: int, data: bytes) -> list[bytes]:
        """The POT_FEEDBACK payloads that reach the firmware at t_us (0, 1 or more)."""
        if self._lost(t_us):
            self.stats["can_pot_frames_lost"] += 1
            data = b""
        else:
            data = self._corrupt(t_us, data)
        self._pots_in_flight.put(t_us + self._latency_us(t_us), data)
        return [d for d in self._pots_in_flight.due(t_us) if d]

    def commands(self, t_us: int, steer: bytes, drive: bytes
                 ) -> tuple[bytes | None, bytes | None]:
        """The newest STEER_CMD and DRIVE_CMD payloads that reach the plant at t_us."""
        late = self._latency_us(t_us)
        for fid, data in (("s", steer), ("d", drive)):
            if not self._lost(t_us):
                self._cmds_in_flight.put(t_us + late, (fid, data))
        got_s = got_d = None
        for fid, data in self._cmds_in_flight.due(t_us):
            if fid == "s":
                got_s = data
            else:
                got_d = data
        return got_s, got_d

    # ---------------------------------------------------------------- MAVLink

    def joy_time_us(self, t_us: int) -> int:
        """The time whose stick the joystick message sent at t_us carries (latency)."""
        late = sum(round(f.p["ms"] * 1000.0) for f in self._active(t_us, ("mavlink_latency",)))
        return max(0, t_us - late)

    def outgoing(self, buf: bytes) -> list[bytes]:
        """What goes on the wire instead of buf (a MAVLink frame the rig sends now)."""
        out = [buf]
        if _msg_id(buf) == MANUAL_CONTROL_ID:
            t = self.now_us
            for f in self._active(t, ("mavlink_duplicate",)):
                if float(f.rng.random()) * 100.0 < f.p["pct"]:
                    out.append(buf)
                    self.stats["mav_duplicated"] += 1
            held, self._held = self._held, None
            if held is not None:
                out.append(held)  # the older one after the newer one
            else:
                for f in self._active(t, ("mavlink_reorder",)):
                    if float(f.rng.random()) * 100.0 < f.p["pct"]:
                        self._held, out = buf, out[1:]
                        self.stats["mav_reordered"] += 1
                        break
        if out:
            self._wire_seq = _seq(out[-1])
        return out

    def wire_seq(self, sent_seq: int) -> int:
        """Sequence number of the last message on the wire (sent_seq: the link's last)."""
        return sent_seq if self._wire_seq is None else self._wire_seq


def _msg_id(buf: bytes) -> int:
    if len(buf) >= 10 and buf[0] == 0xFD:
        return buf[7] | (buf[8] << 8) | (buf[9] << 16)
    if len(buf) >= 6 and buf[0] == 0xFE:
        return buf[5]
    return -1


def _seq(buf: bytes) -> int:
    return buf[4] if buf[0] == 0xFD else buf[2]

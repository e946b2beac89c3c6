"""The plant in real time on any python-can bus (SITL --realtime, QEMU, a board).

The firmware keeps its own clock; the plant integrates at its physics rate
against the wall clock, sends POT_FEEDBACK every millisecond and latches the
motor commands as they arrive. Tick lateness is measured and reported.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import can

from .canbus import PivotTcpBus
from .plant import Plant
from .protocol import codec

POT_ID = 0x110
STEER_ID = 0x120
DRIVE_ID = 0x121


@dataclass
class Lateness:
    samples_us: list[int] = field(default_factory=list)
    missed: int = 0

    def summary(self) -> dict[str, float]:
        s = sorted(self.samples_us)
        if not s:
            return {"p50_us": 0.0, "p99_us": 0.0, "max_us": 0.0, "missed": self.missed}
        pick = lambda q: float(s[min(len(s) - 1, int(q * len(s)))])  # noqa: E731
        return {"p50_us": pick(0.5), "p99_us": pick(0.99), "max_us": float(s[-1]),
                "missed": self.missed, "ticks": len(s)}


class RealtimePlant:
    """Drive a Plant from the wall clock on a CAN bus until stop() or duration."""

    def __init__(self, plant: Plant, bus: can.BusABC, physics_hz: int = 1000) -> None:
        self.plant = plant
        self.bus = bus
        self.period_s = 1.0 / physics_hz
        self.lateness = Lateness()
        self.frames_rx = 0
        self._stop = threading.Event()
        self._pot = codec("POT_FEEDBACK")
        self._steer = codec("STEER_CMD")
        self._drive = codec("DRIVE_CMD")

    def stop(self) -> None:
        self._stop.set()

    def _send_pots(self) -> None:
        data = self._pot.encode_raw(self.plant.pot_counts())
        if isinstance(self.bus, PivotTcpBus):
            self.bus.send_raw(POT_ID, data)
        else:
            self.bus.send(can.Message(arbitration_id=POT_ID, data=data, is_extended_id=False))

    def _recv(self) -> None:
        inv = 1.0 / 32767.0
        while True:
            if isinstance(self.bus, PivotTcpBus):
                fr = self.bus.recv_raw(0.0)
            else:
                m = self.bus.recv(0.0)
                fr = None if m is None else (m.arbitration_id, bytes(m.data))
            if fr is None:
                return
            fid, data = fr
            self.frames_rx += 1
            if fid == STEER_ID and len(data) == 8:
                self.plant.set_commands([v * inv for v in self._steer.decode_raw(data)], None)
            elif fid == DRIVE_ID and len(data) == 8:
                self.plant.set_commands(None, [v * inv for v in self._drive.decode_raw(data)])

    def run(self, duration_s: float | None = None, on_tick=None) -> None:  # noqa: ANN001
        t0 = time.monotonic()
        n = 0
        while not self._stop.is_set():
            due = t0 + n * self.period_s
            now = time.monotonic()
            if now < due:
                time.sleep(due - now)
                now = time.monotonic()
            late_us = int((now - due) * 1e6)
            if late_us > int(self.period_s * 1e6):
                self.lateness.missed += 1
            self.lateness.samples_us.append(late_us)
            self._recv()
            self.plant.step(None, None, self.period_s)
            self._send_pots()
            if on_tick is not None:
                on_tick(n, now - t0)
            n += 1
            if duration_s is not None and n * self.period_s >= duration_s:
                break

"""Step a lockstep firmware by hand: no plant, pots and ticks as the caller says.

For tests and tools that need exact control over what reaches the firmware
between two ticks (hostile input, signing, protocol checks)::

    with Stepper() as st:
        st.link.manual_control(0.0, 1.0, 0.0)
        st.tick()                       # one control step at the next sim time
        status = st.status()            # the last PIVOT_STATUS

With a plant (``Stepper(plant=...)``) the loop is closed as in a lockstep run: each
tick sends the plant's pots, and the plant integrates the tick with the commands the
firmware answered. The link is then a ``SteppedLink``: waiting on it (``poll(timeout)``,
and so ``recv_match``, ``read_param`` and everything built on them) runs ticks for that
long, and its ``clock()`` is the firmware's time. Code written for a firmware on the wall
clock (``pivotrig calibrate``: run/calibrate.py, calguide.py, calverify.py) then runs
unchanged against the lockstep firmware, deterministic and as fast as the machine
allows::

    with Stepper(plant=JigPlant(cfg, 1), params_file=path) as st:
        res = calibrate(st.link, cal_time_ms=1500)
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from pivotrig.errors import FirmwareError
from pivotrig.io.can import PivotTcpBus, encode_frame
from pivotrig.io.mavlink import MavLink
from pivotrig.protocol import DRIVE_ID, POT_ID, STEER_ID, TICK_ID, codec, mav
from pivotrig.run.sitl import SitlProcess

if TYPE_CHECKING:
    import os
    from collections.abc import Callable

    from typing_extensions import Self

    from pivotrig.sim.plant import Plant


class SteppedLink(MavLink):
    """A MavLink to a lockstep firmware on which time passes only while the rig waits.

    ``poll(timeout)`` with timeout > 0 runs one tick (``step()``), then hands out what
    the firmware sent up to that tick's answer, and goes on tick by tick until something
    came or timeout of firmware time has passed; ``poll(0)`` runs none. A wait always
    runs at least one tick before it looks, so what it returns never depends on how fast
    the firmware answered (the firmware writes a tick's MAVLink before its CAN answer).
    ``clock()`` is the firmware's time in seconds."""

    def __init__(self, url: str, step: Callable[[], None], now_s: Callable[[], float],
                 period_s: float, **kw: Any) -> None:
        super().__init__(url, **kw)
        self._step, self._now_s, self._period_s = step, now_s, period_s

    def clock(self) -> float:
        return self._now_s()

    def poll(self, timeout: float = 0.0) -> list[Any]:
        if timeout <= 0.0:
            return super().poll(0.0)
        ticks = max(1, math.ceil(timeout / self._period_s - 1e-9))
        out: list[Any] = []
        while ticks > 0 and not out:
            self._step()
            ticks -= 1
            out = super().poll(0.0)
        return out


class Stepper:
    def __init__(self, binary: str | os.PathLike[str] | None = None, rate_hz: int = 200,
                 signing_key: bytes | None = None, extra_args: list[str] | None = None,
                 neutral_at_start: bool = True, plant: Plant | None = None,
                 params_file: str | os.PathLike[str] | None = None) -> None:
        """plant: close the loop through it, the link a SteppedLink (see the module);
        params_file: the firmware's params file (default: a fresh one of its own)."""
        extra = list(extra_args or [])
        if signing_key is not None:
            extra += ["--signing-key", signing_key.hex()]
        self.proc = SitlProcess(binary=binary, rate_hz=rate_hz, lockstep=True, extra_args=extra,
                                params_file=params_file)
        self.plant = plant
        self.signing_key = signing_key
        self.neutral_at_start = neutral_at_start  # sticks at rest once: ends the boot wait
        self.period_us = 1_000_000 // rate_hz
        self.n = 0
        self.pots = [512, 512, 512, 512]
        self.msgs: list[Any] = []
        self.steer: list[float] = [0.0] * 4
        self.drive: list[float] = [0.0] * 4

    def __enter__(self) -> Self:
        self.proc.start()
        try:
            if self.plant is None:
                self.link = MavLink(self.proc.mavlink_url, signing_key=self.signing_key)
            else:
                self.link = SteppedLink(self.proc.mavlink_url, self.step,
                                        lambda: self.n * self.period_us * 1e-6,
                                        self.period_us * 1e-6, signing_key=self.signing_key)
            self.bus = PivotTcpBus(channel=self.proc.can_channel)
            self.link.heartbeat()
            if self.neutral_at_start:
                self.link.manual_control(0.0, 0.0, 0.0)
        except BaseException:
            self.proc.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.bus.shutdown()
            self.link.close()
        finally:
            self.proc.stop()

    def step(self, pots: list[int] | None = None, send_pots: bool = True) -> None:
        """One control step: POT_FEEDBACK (the plant's, else pots or self.pots) and
        SIM_TICK, the firmware's STEER_CMD and DRIVE_CMD; the plant, if any, integrates
        the tick with them. MAVLink sent before is handled before it; what the firmware
        sends on MAVLink stays on the link."""
        pc, tc = codec("POT_FEEDBACK"), codec("SIM_TICK")
        plant = self.plant
        t_us = self.n * self.period_us
        wire = encode_frame(TICK_ID, tc.encode_raw((self.n & 0xFFFFFF, self.link.last_seq,
                                                    t_us & 0xFFFFFFFF)))
        if send_pots:
            counts = plant.pot_counts() if plant is not None else (pots or self.pots)
            wire = encode_frame(POT_ID, pc.encode_raw(counts)) + wire
        self.bus.send_many(wire)
        got = {}
        while len(got) < 2:
            fr = self.bus.recv_raw(5.0)
            if fr is None:
                raise FirmwareError(f"no answer to tick {self.n} "
                                    f"({self.proc.describe_exit()})")
            if fr[0] in (STEER_ID, DRIVE_ID):
                got[fr[0]] = fr[1]
        inv = 1.0 / 32767.0
        self.steer = [v * inv for v in codec("STEER_CMD").decode_raw(got[STEER_ID])]
        self.drive = [v * inv for v in codec("DRIVE_CMD").decode_raw(got[DRIVE_ID])]
        self.n += 1
        if plant is not None:
            plant.step(self.steer, self.drive, self.period_us * 1e-6)

    def tick(self, count: int = 1, pots: list[int] | None = None, send_pots: bool = True) -> None:
        """Run count control steps, gathering what the firmware sent into self.msgs."""
        for _ in range(count):
            self.step(pots, send_pots)
            self.msgs += self.link.poll(0.0)

    def collect(self, timeout: float = 0.2) -> list[Any]:
        """Read what the firmware has sent (after the last tick)."""
        end_msgs = self.link.poll(timeout)
        while end_msgs:
            self.msgs += end_msgs
            end_msgs = self.link.poll(0.02)
        return self.msgs

    def last(self, type_: str) -> Any:
        self.collect(0.05)
        for m in reversed(self.msgs):
            if m.get_type() == type_:
                return m
        return None

    def status(self) -> Any:
        """The firmware's PIVOT_STATUS now (requested, so it is current)."""
        self.link.command_long(mav.MAV_CMD_REQUEST_MESSAGE, 55000.0)
        self.tick()
        return self.last("PIVOT_STATUS")

    def counters(self) -> Any:
        self.link.command_long(mav.MAV_CMD_REQUEST_MESSAGE, 55001.0)
        self.tick()
        return self.last("PIVOT_COUNTERS")

    def param(self, name: str) -> float | None:
        self.link.param_request(name)
        self.tick()
        self.collect(0.1)
        for m in reversed(self.msgs):
            if m.get_type() == "PARAM_VALUE" and m.param_id.rstrip("\x00") == name:
                return float(m.param_value)
        return None

    def texts(self) -> list[str]:
        self.collect(0.05)
        return [m.text for m in self.msgs if m.get_type() == "STATUSTEXT"]

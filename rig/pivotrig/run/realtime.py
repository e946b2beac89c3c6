"""The plant in real time on any python-can bus (SITL --realtime, QEMU, a board).

The firmware keeps its own clock; the plant integrates at its physics rate
against the wall clock, sends POT_FEEDBACK every millisecond and latches the
motor commands as they arrive. Tick lateness is measured and reported.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import can

from pivotrig.errors import RigError
from pivotrig.io.record import RunResult
from pivotrig.io.scenario import DriveInput
from pivotrig.protocol import DRIVE_ID, POT_ID, SIM_FAULT_ID, STEER_ID, codec, load_dialect
from pivotrig.report import evaluate
from pivotrig.report.outputs import write_outputs
from pivotrig.run.host import gc_paused
from pivotrig.run.lockstep import LockstepRun
from pivotrig.run.rtsched import Obtained, Pacer, RtConfig, firmware_sched, realtime
from pivotrig.sim.inject import stage_request
from pivotrig.sim.plant import Plant


@dataclass
class Lateness:
    samples_us: list[int] = field(default_factory=list)
    missed: int = 0

    def summary(self) -> dict[str, float]:
        s = sorted(self.samples_us)
        if not s:
            return {"p50_us": 0.0, "p99_us": 0.0, "max_us": 0.0, "missed": self.missed}
        def pick(q):
            return float(s[min(len(s) - 1, int(q * len(s)))])
        return {"p50_us": pick(0.5), "p99_us": pick(0.99), "max_us": float(s[-1]),
                "missed": self.missed, "ticks": len(s)}


class RealtimePlant:
    """Drive a Plant from the wall clock on a CAN bus until stop() or duration."""

    def __init__(self, plant: Plant, bus: can.BusABC, physics_hz: int = 1000,
                 rt: RtConfig | None = None, can_log: Any = None) -> None:
        self.plant = plant
        self.bus = bus
        self.can_log = can_log  # an io.canlog.CanLog: every frame both ways (--can-log)
        self.t_us = 0  # the plant's time since its start: what can_log stamps
        self.period_s = 1.0 / physics_hz
        self.rt = rt if rt is not None else RtConfig()
        self.sched = Obtained()  # what the tick loop got (set by run)
        self.lateness = Lateness()
        self.frames_rx = 0
        self.injected: list[str] = []  # what each SIM_FAULT_REQ staged (INJECT_FAILURE)
        self._stop = threading.Event()
        self.started = threading.Event()  # set once the first pots have gone out
        self._pot = codec("POT_FEEDBACK")
        self._steer = codec("STEER_CMD")
        self._drive = codec("DRIVE_CMD")
        # the MAVLink dialect (6,000 lines) may still load lazily: load it now, before the
        # tick loop runs, so no thread of this process holds the GIL for that import
        load_dialect()

    def stop(self) -> None:
        self._stop.set()

    def send_pots(self) -> None:
        """POT_FEEDBACK of the plant now."""
        data = self._pot.encode_raw(self.plant.pot_counts())
        self.bus.send(can.Message(arbitration_id=POT_ID, data=data, is_extended_id=False))
        if self.can_log is not None:
            self.can_log.sent(self.t_us, POT_ID, data)

    def drain(self) -> None:
        """Read and drop what arrived (CAN 'lost' on the way to the plant)."""
        while (m := self.bus.recv(0.0)) is not None:
            if self.can_log is not None:
                self.can_log.received(self.t_us, m.arbitration_id, bytes(m.data))

    def poll_commands(self) -> None:
        """Latch every STEER_CMD and DRIVE_CMD that arrived into the plant."""
        inv = 1.0 / 32767.0
        while True:
            m = self.bus.recv(0.0)
            if m is None:
                return
            fid, data = m.arbitration_id, bytes(m.data)
            self.frames_rx += 1
            if self.can_log is not None:
                self.can_log.received(self.t_us, fid, data)
            if fid == STEER_ID and len(data) == 8:
                self.plant.set_commands([v * inv for v in self._steer.decode_raw(data)], None)
            elif fid == DRIVE_ID and len(data) == 8:
                self.plant.set_commands(None, [v * inv for v in self._drive.decode_raw(data)])
            elif fid == SIM_FAULT_ID and len(data) == 8:  # an INJECT_FAILURE it accepted
                self.injected.append(stage_request(self.plant, data))

    def run(self, duration_s: float | None = None, on_tick=None, on_start=None) -> None:
        """The tick loop, under SCHED_FIFO where permitted (``self.rt``), in the calling
        thread; ``self.sched`` says what it got (``on_start(sched)`` once it is known)."""
        with realtime(self.rt) as self.sched:
            if on_start is not None:
                on_start(self.sched)
            self.sched.warn_refused()
            # the plant comes alive now: what the firmware sent before went to no motor
            # (a backlog of boot-time zero commands would look like a limp steering)
            self.drain()
            pacer = Pacer(self.period_s)
            n = 0
            while not self._stop.is_set():
                now, late_us = pacer.wait(n)
                self.t_us = round(n * self.period_s * 1e6)
                if late_us > int(self.period_s * 1e6):
                    self.lateness.missed += 1
                self.lateness.samples_us.append(late_us)
                self.poll_commands()
                self.plant.step(None, None, self.period_s)
                self.send_pots()
                if n == 0:
                    self.started.set()
                if on_tick is not None:
                    on_tick(n, now - pacer.t0)
                n += 1
                if duration_s is not None and n * self.period_s >= duration_s:
                    break


# --------------------------------------------------------------------------- a real-time run

TIMING_P99_BOUND_US = 1000.0  # at 1 kHz physics: a run later than this is "timing invalid"


class RealtimeRun(LockstepRun):
    """The same scenario against a firmware on its own clock: the plant in real
    time at 1 kHz on CAN, the joystick over MAVLink, the deadlines monitored."""

    pin_cpu = False  # two clocks, not a ping-pong: let the scheduler spread them
    drain_to_last_tick = False  # the firmware's clock goes on: take what has arrived
    neutral_on_exit = True  # a real robot: neutral sticks on the way out
    link_faults = False  # its tick loop does not pass frames through run/link_faults.py
    python_can_bus = True  # RealtimePlant uses the bus's send and recv

    def __init__(self, *args: Any, lateness_bound_us: float = TIMING_P99_BOUND_US,
                 rt: RtConfig | None = None, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.rt = rt if rt is not None else RtConfig()
        self.sched = Obtained()
        self.lateness_bound_us = lateness_bound_us
        self.lateness = Lateness()
        self.physics_hz = self.plant.cfg.physics_hz
        self._stop = threading.Event()
        self.interrupted = False
        self.clock_shift_us = 0
        self._status_at: tuple[int, float] = (0, 0.0)  # (firmware us, monotonic s) of it
        self._pot_every = 1

    def stop(self) -> None:
        """Ask the loop to end (Ctrl-C): the robot is left stopped."""
        self._stop.set()

    def _wait_first_status(self, timeout: float = 3.0) -> None:
        """Firmware time at the scenario's t_s = 0: from the first PIVOT_STATUS."""
        assert self.link is not None
        m = self.link.recv_match("PIVOT_STATUS", timeout, keep=[])
        if m is None:
            raise RigError(f"{self.link.url}: no PIVOT_STATUS within {timeout:.0f} s: is the "
                           "firmware running and is this its MAVLink link?")
        self._status_at = (m.time_usec, time.monotonic())

    def _loop(self) -> None:
        plant, rec = self.plant, self.record
        assert self.link is not None and self.bus is not None
        self._check_configured()
        self._wait_first_status()
        rec.telemetry.clear()
        rt = RealtimePlant(plant, self.bus, self.physics_hz, rt=self.rt, can_log=self.can_log)
        period_s = 1.0 / self.physics_hz
        joy_every = max(1, round(self.physics_hz / self.drive.joy_hz))
        truth_every = max(1, round(self.physics_hz / self.fw.rate_hz))
        odom_every = max(1, round(self.physics_hz / self.telemetry_hz))
        pot_hz = min(self.physics_hz, self.target.pot_hz_max or self.physics_hz)
        self._pot_every = max(1, round(self.physics_hz / pot_hz))
        hb_every = self.physics_hz
        n_ticks = round(self.drive.duration_s * self.physics_hz) + 1
        # a collection in the loop is a late tick; SCHED_FIFO keeps a busy machine out
        with gc_paused(), realtime(self.rt) as self.sched:
            firmware_sched(self.sched, self.target.sched(), self.rt,
                           f"the firmware ({self.target.name})")
            self.sched.warn_refused()
            self._run_ticks(rt, n_ticks, period_s, joy_every, truth_every, odom_every,
                            hb_every)
        self._restamp()

    def _restamp(self) -> None:
        """Map firmware time to the scenario's clock by the best offset seen in the
        whole run: firmware time minus receive time is the true offset less that
        message's latency, so its maximum over the run is the tightest estimate. The
        first PIVOT_STATUS alone can be stale (buffered by a slow link, as QEMU's)."""
        best = self._offset_watch[1] if self._offset_watch is not None else -math.inf
        if best == -math.inf:
            return
        shift = int(self._fw_offset_us - best)
        if shift:
            tel = self.record.telemetry
            tel[:] = [(r[0] + shift, *r[1:]) for r in tel if r[0] + shift >= 0]
            self._fw_offset_us -= shift
        self.clock_shift_us = shift

    def _run_ticks(self, rt: RealtimePlant, n_ticks: int, period_s: float, joy_every: int,
                   truth_every: int, odom_every: int, hb_every: int) -> None:
        link, plant, rec = self.link, self.plant, self.record
        assert link is not None
        schedule = self.drive.schedule()
        pacer = Pacer(period_s)
        t0 = pacer.t0
        fw_us, seen_at = self._status_at
        self._fw_offset_us = fw_us + int((t0 - seen_at) * 1e6)
        self._offset_watch = [t0, -math.inf]
        last = t0
        for n in range(n_ticks):
            if self._stop.is_set():
                self.interrupted = True
                break
            now, late_us = pacer.wait(n)
            self.lateness.samples_us.append(late_us)
            if late_us > period_s * 1e6:
                self.lateness.missed += 1
            t_us = n * 1000000 // self.physics_hz
            self._t_us = rt.t_us = t_us
            can_up = not self._can_down(t_us)
            if can_up:
                rt.poll_commands()
            else:
                rt.drain()
            plant.step(None, None, now - last)
            last = now
            events, jumped = schedule.due(t_us)
            for ev in events:
                self._apply_event(ev)
            mav_up = t_us >= self._mav_muted_until_us
            if mav_up and (n % joy_every == 0 or jumped):
                self._send_joy(t_us)
            if mav_up and n % hb_every == 0:
                link.heartbeat()
            if can_up and n % self._pot_every == 0:
                rt.send_pots()
            if n % truth_every == 0:
                rec.add_truth(t_us, plant.angle_rad, plant.rate_rads)
            if n % odom_every == 0:
                rec.add_odom(t_us, plant.x_m, plant.y_m, plant.yaw_rad, plant.vx_mps,
                             plant.vy_mps, plant.wz_rads)
            self._poll()

    def timing(self) -> dict[str, Any]:
        s = self.lateness.summary()
        s["bound_p99_us"] = self.lateness_bound_us
        s["valid"] = bool(s["p99_us"] <= self.lateness_bound_us)
        s["sched"] = self.sched.as_dict()
        return s


def run_scenario_realtime(scn: Any, out_dir: Any, target: Any, progress: bool = True,
                          signing_key: bytes | None = None,
                          stop_event: threading.Event | None = None,
                          rt: RtConfig | None = None,
                          can_log: Any = None) -> tuple[RunResult, dict]:
    """A scenario in real time against target (SITL --realtime, QEMU, a board); a bench
    profile is the target's (it checks the firmware before anything moves); rt is what
    the tick loop asks for (default SCHED_FIFO 20, ``NO_RT`` for ``--no-rt``); every CAN
    frame to can_log (an io.canlog.CanLog) if given, stamped in the run's time."""
    run = RealtimeRun(scn.firmware, scn.plant, DriveInput.from_scenario(scn), target,
                      progress=progress, label=scn.name, signing_key=signing_key,
                      on_firmware_loss="abort", rt=rt, can_log=can_log)
    if stop_event is not None:
        threading.Thread(target=lambda: (stop_event.wait(), run.stop()), daemon=True).start()

    def judge(arrays: Any) -> dict:
        timing = run.timing()
        # widen time tolerances by what real time adds: the measured lateness, one
        # firmware control period and the link's transport delay (~1 ms)
        guard_s = timing["p99_us"] * 1e-6 + 1.0 / scn.firmware.rate_hz + 0.001
        timing["guard_s"] = round(guard_s, 6)
        rep = evaluate.evaluate(scn, arrays, guard_s=guard_s)
        rep["timing"] = timing
        rep["interrupted"] = run.interrupted
        rep["preflight"] = run.preflight_checked
        timing["clock_shift_us"] = run.clock_shift_us
        if run.interrupted:
            rep["verdict"] = "interrupted"
            rep["passed"] = False
        elif not timing["valid"]:
            rep["verdict"] = "timing invalid"
            rep["passed"] = False
        else:
            rep["verdict"] = "pass" if rep["passed"] else "fail"
        return rep

    with gc_paused():  # the run and its outputs
        result = run.run()
        rep = write_outputs(out_dir, result, judge,
                            f"{scn.name} (real time, {target.name})")
    return result, rep

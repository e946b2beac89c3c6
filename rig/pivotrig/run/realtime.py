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

from .canbus import PivotTcpBus
from .errors import LinkError, RigError
from .link import MavLink
from .plant import Plant
from .protocol import codec
from .runner import LockstepRun, RunResult, gc_paused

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
        pick = lambda q: float(s[min(len(s) - 1, int(q * len(s)))])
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

    def drain(self) -> None:
        """Read and drop what arrived (CAN 'lost' on the way to the plant)."""
        while True:
            if isinstance(self.bus, PivotTcpBus):
                if self.bus.recv_raw(0.0) is None:
                    return
            elif self.bus.recv(0.0) is None:
                return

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

    def run(self, duration_s: float | None = None, on_tick=None) -> None:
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


# --------------------------------------------------------------------------- a real-time run

TIMING_P99_BOUND_US = 1000.0  # at 1 kHz physics: a run later than this is "timing invalid"


class BoardTarget:
    """A real board: MAVLink on a serial port (or any link URL), CAN on a python-can
    interface. Nothing to start or stop; the firmware keeps its own clock."""

    name = "board"
    telemetry_hz_max = 200

    def __init__(self, mavlink_url: str, can_spec: str) -> None:
        self.mavlink_url = mavlink_url
        self.can_spec = can_spec

    def start(self) -> tuple[str, str]:
        return self.mavlink_url, self.can_spec

    def open_bus(self, channel: str) -> can.BusABC:
        return open_can(channel)

    def alive(self) -> bool:
        return True

    def wait_exit(self, timeout: float) -> bool:
        return False

    def describe_exit(self) -> str:
        return "board"

    def kill(self) -> None:
        raise RigError("firmware_kill needs a firmware process (sitl or qemu), not a board")

    def stop(self) -> None:
        pass


def open_can(spec: str) -> can.BusABC:
    """``INTERFACE:CHANNEL[@BITRATE]`` -> a python-can bus, e.g. ``socketcan:can0@500000``,
    ``pcan:PCAN_USBBUS1``, ``slcan:/dev/ttyACM1@500000``, ``pivot_tcp:127.0.0.1:5761``."""
    iface, sep, rest = spec.partition(":")
    if not sep or not rest:
        raise RigError(f"--can {spec!r}: expected INTERFACE:CHANNEL[@BITRATE]")
    channel, _, bitrate_s = rest.partition("@")
    kw: dict[str, Any] = {}
    if bitrate_s:
        try:
            kw["bitrate"] = int(bitrate_s)
        except ValueError:
            raise RigError(f"--can {spec!r}: bad bitrate {bitrate_s!r}") from None
    try:
        return can.Bus(interface=iface, channel=channel, **kw)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as e:
        raise RigError(f"--can {spec}: cannot open CAN: {e}") from e


class RealtimeRun(LockstepRun):
    """The same scenario against a firmware on its own clock: the plant in real
    time at 1 kHz on CAN, the joystick over MAVLink, the deadlines monitored."""

    pin_cpu = False  # two clocks, not a ping-pong: let the scheduler spread them

    def __init__(self, *args: Any, lateness_bound_us: float = TIMING_P99_BOUND_US,
                 profile: dict[str, Any] | None = None, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.profile = profile or {}
        self.preflight_checked: list[str] = []
        self.lateness_bound_us = lateness_bound_us
        self.lateness = Lateness()
        self.physics_hz = self.plant.cfg.physics_hz
        self._stop = threading.Event()
        self.interrupted = False
        self.clock_shift_us = 0
        self._offset_best = -math.inf

    def stop(self) -> None:
        """Ask the loop to end (Ctrl-C): the robot is left stopped."""
        self._stop.set()

    def _connect(self, mav_url: str, can_channel: str) -> None:
        opener = getattr(self.target, "open_bus", None)
        if opener is None:
            super()._connect(mav_url, can_channel)  # SITL, QEMU: pivot_tcp (+ QEMU's boot wait)
            return
        self.link = MavLink(mav_url, signing_key=self.signing_key)
        self.bus = opener(can_channel)

    def _configure(self) -> None:
        assert self.link is not None
        self.link.heartbeat()
        if self.profile:
            self.preflight_checked = preflight(self.link, self.profile)
        super()._configure()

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
        rt = RealtimePlant(plant, self.bus, self.physics_hz)
        period_s = 1.0 / self.physics_hz
        joy_every = max(1, round(self.physics_hz / self.drive.joy_hz))
        truth_every = max(1, round(self.physics_hz / self.fw.rate_hz))
        odom_every = max(1, round(self.physics_hz / self.telemetry_hz))
        pot_hz = min(self.physics_hz, getattr(self.target, "pot_hz_max", self.physics_hz))
        self._pot_every = max(1, round(self.physics_hz / pot_hz))
        hb_every = self.physics_hz
        events = sorted(self.drive.events, key=lambda e: e.t_s)
        jumps = list(self.drive.jump_times_s)
        n_ticks = round(self.drive.duration_s * self.physics_hz) + 1
        with gc_paused():  # a collection in the loop is a late tick
            self._run_ticks(rt, n_ticks, period_s, joy_every, truth_every, odom_every,
                            hb_every, events, jumps)
        self._restamp()

    def _handle(self, msgs: Any) -> None:
        """Also: the clock offset bound of every PIVOT_STATUS (see _restamp)."""
        t0 = getattr(self, "_t0", None)
        if t0 is not None:
            now_us = (time.monotonic() - t0) * 1e6
            for m in msgs:
                if m.get_type() == "PIVOT_STATUS":
                    bound = m.time_usec - now_us  # firmware minus rig clock, minus latency
                    self._offset_best = max(self._offset_best, bound)
        super()._handle(msgs)

    def _restamp(self) -> None:
        """Map firmware time to the scenario's clock by the best offset seen in the
        whole run: firmware time minus receive time is the true offset less that
        message's latency, so its maximum over the run is the tightest estimate. The
        first PIVOT_STATUS alone can be stale (buffered by a slow link, as QEMU's)."""
        if self._offset_best == -math.inf:
            return
        shift = int(self._fw_offset_us - self._offset_best)
        if shift:
            tel = self.record.telemetry
            tel[:] = [(r[0] + shift, *r[1:]) for r in tel if r[0] + shift >= 0]
            self._fw_offset_us -= shift
        self.clock_shift_us = shift

    def _run_ticks(self, rt: RealtimePlant, n_ticks: int, period_s: float, joy_every: int,
                   truth_every: int, odom_every: int, hb_every: int, events: list[Any],
                   jumps: list[float]) -> None:
        link, plant, rec = self.link, self.plant, self.record
        assert link is not None
        ei = ji = 0
        t0 = time.monotonic()
        fw_us, seen_at = self._status_at
        self._fw_offset_us = fw_us + int((t0 - seen_at) * 1e6)
        self._t0 = t0
        self._offset_best = -math.inf
        last = t0
        for n in range(n_ticks):
            if self._stop.is_set():
                self.interrupted = True
                break
            due = t0 + n * period_s
            now = time.monotonic()
            if now < due:
                time.sleep(due - now)
                now = time.monotonic()
            late_us = int((now - due) * 1e6)
            self.lateness.samples_us.append(late_us)
            if late_us > period_s * 1e6:
                self.lateness.missed += 1
            t_us = n * 1000000 // self.physics_hz
            self._t_us = t_us
            can_up = not self._can_down(t_us)
            if can_up:
                rt._recv()
            else:
                rt.drain()
            plant.step(None, None, now - last)
            last = now
            while ei < len(events) and events[ei].t_s * 1e6 <= t_us + 1e-3:
                self._apply_event(events[ei])
                ei += 1
            jumped = False
            while ji < len(jumps) and jumps[ji] * 1e6 <= t_us + 1e-3:
                jumped, ji = True, ji + 1
            mav_up = t_us >= self._mav_muted_until_us
            if mav_up and (n % joy_every == 0 or jumped):
                self._send_joy(t_us)
            if mav_up and n % hb_every == 0:
                link.heartbeat()
            if can_up and n % self._pot_every == 0:
                rt._send_pots()
            if n % truth_every == 0:
                rec.add_truth(t_us, plant.angle_rad, plant.rate_rads)
            if n % odom_every == 0:
                rec.add_odom(t_us, plant.x_m, plant.y_m, plant.yaw_rad, plant.vx_mps,
                             plant.vy_mps, plant.wz_rads)
            self._poll()

    def _drain(self) -> None:
        self._handle(self.link.poll(0.05) if self.link else [])

    def _safe_stop(self) -> None:
        """Neutral sticks (pivots hold, drive zero) on the way out, where the link allows;
        the firmware's link-loss failsafe covers the rest."""
        if self.link is None:
            return
        for _ in range(3):
            try:
                self.link.manual_control(0.0, 0.0, 0.0)
            except (LinkError, OSError):
                return
            time.sleep(0.01)

    def _disconnect(self) -> None:
        self._safe_stop()
        super()._disconnect()

    def timing(self) -> dict[str, Any]:
        s = self.lateness.summary()
        s["bound_p99_us"] = self.lateness_bound_us
        s["valid"] = bool(s["p99_us"] <= self.lateness_bound_us)
        return s


def run_scenario_realtime(scn: Any, out_dir: Any, target: Any, progress: bool = True,
                          signing_key: bytes | None = None,
                          stop_event: threading.Event | None = None,
                          profile: dict[str, Any] | None = None) -> tuple[RunResult, dict]:
    """A scenario in real time against target (SITL --realtime, QEMU, a board)."""
    from . import report
    from .runner import DriveInput, write_outputs

    run = RealtimeRun(scn.firmware, scn.plant, DriveInput.from_scenario(scn), target,
                      progress=progress, label=scn.name, signing_key=signing_key,
                      on_firmware_loss="abort", profile=profile)
    if stop_event is not None:
        threading.Thread(target=lambda: (stop_event.wait(), run.stop()), daemon=True).start()

    def evaluate(arrays: Any) -> dict:
        timing = run.timing()
        # widen time tolerances by what real time adds: the measured lateness, one
        # firmware control period and the link's transport delay (~1 ms)
        guard_s = timing["p99_us"] * 1e-6 + 1.0 / scn.firmware.rate_hz + 0.001
        timing["guard_s"] = round(guard_s, 6)
        rep = report.evaluate(scn, arrays, guard_s=guard_s)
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
        rep = write_outputs(out_dir, result, evaluate,
                            f"{scn.name} (real time, {target.name})")
    return result, rep


# --------------------------------------------------------------------------- bench profile

PROFILE_KEYS = {"mavlink", "can", "firmware_version", "geometry", "signing_key"}
GEOMETRY_PARAMS = {"wheel_base_in": "GEO_BASE_IN", "track_in": "GEO_TRACK_IN"}


def load_profile(path: str) -> dict[str, Any]:
    """A bench profile (YAML): links, bitrate (in `can`), geometry, firmware version."""
    import yaml

    try:
        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f) or {}
    except (OSError, yaml.YAMLError) as e:
        raise RigError(f"{path}: cannot read the bench profile: {e}") from e
    if not isinstance(data, dict):
        raise RigError(f"{path}: a bench profile is a mapping of {', '.join(sorted(PROFILE_KEYS))}")
    unknown = set(data) - PROFILE_KEYS
    if unknown:
        raise RigError(f"{path}: {', '.join(sorted(unknown))}: unknown key(s); "
                       f"expected {', '.join(sorted(PROFILE_KEYS))}")
    geo = data.get("geometry") or {}
    if not isinstance(geo, dict) or set(geo) - set(GEOMETRY_PARAMS):
        raise RigError(f"{path}: geometry: expected {{wheel_base_in, track_in}} in inches")
    for k, v in geo.items():
        if not isinstance(v, (int, float)) or isinstance(v, bool) or v <= 0:
            raise RigError(f"{path}: geometry.{k}: must be a positive number of inches, got {v!r}")
    return data


def firmware_version(link: MavLink, timeout: float = 2.0) -> str:
    """major.minor.patch from AUTOPILOT_VERSION."""
    from .protocol import mav

    link.command_long(mav.MAV_CMD_REQUEST_MESSAGE, 148.0)
    m = link.recv_match("AUTOPILOT_VERSION", timeout)
    if m is None:
        raise RigError(f"{link.url}: the firmware did not answer AUTOPILOT_VERSION")
    v = m.flight_sw_version
    return f"{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}"


def read_param(link: MavLink, name: str, timeout: float = 2.0) -> float:
    from .protocol import mav

    link.send(mav.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
    m = link.recv_match("PARAM_VALUE", timeout, cond=lambda m: m.param_id.rstrip("\x00") == name)
    if m is None:
        raise RigError(f"{link.url}: the firmware did not answer PARAM_REQUEST_READ {name}")
    return float(m.param_value)


def preflight(link: MavLink, profile: dict[str, Any]) -> list[str]:
    """Check what the board reports against the profile; RigError on a mismatch, before
    any motor can move. Returns what was checked, for the operator."""
    checked = []
    want = profile.get("firmware_version")
    if want is not None:
        got = firmware_version(link)
        if str(want) != got:
            raise RigError(f"firmware version mismatch: the board reports {got}, the profile "
                           f"expects {want}; nothing was moved")
        checked.append(f"firmware {got}")
    for key, pname in GEOMETRY_PARAMS.items():
        if key in (profile.get("geometry") or {}):
            got_v = read_param(link, pname)
            want_v = float(profile["geometry"][key])
            if abs(got_v - want_v) > 1e-3:
                raise RigError(f"geometry mismatch: {pname} is {got_v:g} in on the board, the "
                               f"profile says {key} {want_v:g} in; nothing was moved")
            checked.append(f"{pname} {got_v:g} in")
    return checked

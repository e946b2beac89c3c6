"""The lockstep runner: plant as time master, firmware over CAN and MAVLink.

One tick (docs/internals.md): the rig sends the MAVLink messages due, then
POT_FEEDBACK and SIM_TICK in one write; the firmware answers STEER_CMD and
DRIVE_CMD; the plant integrates one control period at 1 kHz.

The same loop serves scripted scenarios and recorded sessions: both are a
joystick source ``at(t_s) -> (x, y, r)``, the times where it jumps, and events.
"""

from __future__ import annotations

import gc
import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from can import CanError

from .canbus import PivotTcpBus, encode_frame
from .errors import FirmwareError, LinkError, RigError
from .fault_catalogue import KINDS
from .link import MavLink
from .link_faults import KINDS as LINK_FAULT_KINDS
from .link_faults import MAV_KINDS as MAV_FAULT_KINDS
from .link_faults import LinkFaults
from .plant import Plant
from .protocol import MODES, codec, mav
from .qemu import QemuProcess
from .record import RunRecord
from .rtsched import RtConfig
from .scenario import Event, Joystick, Scenario
from .sitl import SitlProcess

STEER_ID = 0x120
DRIVE_ID = 0x121
POT_ID = 0x110
TICK_ID = 0x100
REPLY_TIMEOUT_S = 5.0
SPIN_S = float(os.environ.get("PIVOTRIG_SPIN_US", "0")) * 1e-6  # busy-wait for the tick answer
STEERING_IDS = {"table": 0, "continuous": 1}


@dataclass
class DriveInput:
    """What drives a run: a joystick source and scripted events."""

    at: Callable[[float], tuple[float, float, float]]
    duration_s: float
    jump_times_s: Sequence[float] = ()
    events: Sequence[Event] = ()
    joy_hz: int = 50  # MANUAL_CONTROL rate, plus one at every jump

    @classmethod
    def from_scenario(cls, scn: Scenario) -> DriveInput:
        js = Joystick(scn.joystick)
        return cls(js.at, scn.duration_s, sorted({k.t_s for k in scn.joystick}), scn.events,
                   scn.joy_hz)


@dataclass
class RunResult:
    record: RunRecord
    params: dict[str, float] = field(default_factory=dict)
    counters: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    link_stats: dict[str, int] = field(default_factory=dict)


class ProcessTarget:
    """A firmware in a local process (pivot-sitl, QEMU): start, restart after a
    crash, watch and stop it. Subclasses say how to make the process."""

    name = "process"
    telemetry_hz_max = 1000
    proc: Any

    def _new_proc(self) -> Any:
        raise NotImplementedError

    def start(self) -> tuple[str, str]:
        self.proc.start()
        return self.proc.mavlink_url, self.proc.can_channel

    def restart(self) -> tuple[str, str]:
        self.proc.stop()
        self.proc = self._new_proc()
        return self.start()

    def alive(self) -> bool:
        return self.proc.alive()

    def kill(self) -> None:
        self.proc.kill()

    def wait_exit(self, timeout: float) -> bool:
        """True when the firmware has exited (waiting up to timeout for it)."""
        return self.proc.wait_exit(timeout)

    def describe_exit(self) -> str:
        return self.proc.describe_exit()

    def stop(self) -> None:
        self.proc.stop()

    def sched(self) -> dict[str, Any]:
        """The firmware process's scheduling policy, as the kernel reports it."""
        return self.proc.sched()


class FirmwareTarget(ProcessTarget):
    """Where the firmware runs: a pivot-sitl process (lockstep).

    Its parameter storage is a file that outlives the process, as flash
    outlives a reset: a restart after a crash finds the params it had.
    """

    name = "sitl"
    telemetry_hz_max = 1000

    def __init__(self, rate_hz: int, binary: str | None = None,
                 params_file: str | os.PathLike[str] | None = None,
                 signing_key: bytes | None = None, lockstep: bool = True,
                 rt: RtConfig | None = None) -> None:
        self.rate_hz = rate_hz
        self.binary = binary
        self.lockstep = lockstep
        self.rt = rt
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        if params_file is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="pivot-params-")
            params_file = Path(self._tmp.name) / "params.bin"
        self.params_file = params_file
        self.extra = ["--signing-key", signing_key.hex()] if signing_key else []
        self.proc = self._new_proc()

    def _new_proc(self) -> SitlProcess:
        return SitlProcess(binary=self.binary, rate_hz=self.rate_hz, lockstep=self.lockstep,
                           params_file=self.params_file, extra_args=self.extra, rt=self.rt)

    def stop(self) -> None:
        self.proc.stop()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


class QemuTarget(ProcessTarget):
    """Where the firmware runs: the Cortex-M4 image under QEMU netduinoplus2 (lockstep).

    Same interface as FirmwareTarget. QEMU's UARTs take ~10 kB/s towards the
    firmware (one byte per main-loop pass): a 200 Hz tick (24 CAN bytes) costs
    ~2.5 ms, so lockstep runs at ~2x real time. Bytes from the firmware are not
    held back (one write per byte): telemetry at 10 or 50 Hz makes no measurable
    difference, and a rate below 50 Hz puts setpoint steps between telemetry samples
    (report artifacts), so the cap is the default rate. Parameters live in RAM
    under QEMU (ports/stm32f4/storage.c): they do not survive a restart.
    """

    name = "qemu"
    telemetry_hz_max = 50
    pot_hz_max = 200  # real time: POT_FEEDBACK at 1 kHz would fill the ~10 kB/s UART

    def __init__(self, rate_hz: int, image: str | None = None, lockstep: bool = True,
                 rt: RtConfig | None = None) -> None:
        self.rate_hz = rate_hz
        self.image = image
        self.lockstep = lockstep
        self.rt = rt
        self.proc = self._new_proc()

    def _new_proc(self) -> QemuProcess:
        return QemuProcess(image=self.image, rate_hz=self.rate_hz, lockstep=self.lockstep,
                           rt=self.rt)

    def wait_ready(self, link: MavLink) -> list[Any]:
        """After both links are connected: the boot messages (see qemu.py)."""
        return self.proc.wait_ready(link)


TARGETS = ("sitl", "qemu")


def make_target(kind: str, rate_hz: int, binary: str | None = None,
                params_file: str | os.PathLike[str] | None = None,
                signing_key: bytes | None = None) -> FirmwareTarget | QemuTarget:
    """A target by name: sitl (binary = pivot-sitl) or qemu (binary = the M4 ELF)."""
    if kind == "sitl":
        return FirmwareTarget(rate_hz, binary=binary, params_file=params_file,
                              signing_key=signing_key)
    if kind == "qemu":
        if signing_key is not None or params_file is not None:
            raise RigError("target qemu: signing keys and params files are SITL options")
        return QemuTarget(rate_hz, image=binary)
    raise RigError(f"target must be one of {', '.join(TARGETS)}, got {kind!r}")


def _lockstep_cpus() -> list[int]:
    """The CPUs a lockstep pair may run on, the preferred one first. The rig's loop
    and the firmware strictly alternate, so on one CPU each hand-over is a local
    context switch (~27 us per tick round trip measured here) instead of a cross-CPU
    wake-up (100-700 us in a VM). An xdist worker gwN prefers CPU N (mod the count),
    any other process the CPU it is on now. Empty: do not pin (PIVOTRIG_PIN=0, or
    fewer than two CPUs)."""
    if os.environ.get("PIVOTRIG_PIN", "1") == "0" or not hasattr(os, "sched_setaffinity"):
        return []
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return []
    first = cpus[0]
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    if worker.startswith("gw") and worker[2:].isdigit():
        first = cpus[int(worker[2:]) % len(cpus)]
    else:
        try:  # the CPU this process is on now ("processor", field 39 of /proc/self/stat)
            here = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[36])
            first = here if here in cpus else first
        except (OSError, ValueError, IndexError):
            pass
    return [first] + [c for c in cpus if c != first]


def _claim_cpu(cpus: list[int]) -> tuple[int, Any]:
    """Take the first of cpus that no other lockstep run holds (an flock on a file per
    CPU, freed when the run ends or its process dies), so two rigs started side by
    side (two terminals, a CI matrix, xdist beside a bench) do not share one CPU while
    the other idles. All taken: the preferred one, shared, with no lock."""
    import fcntl

    folder = Path(os.environ.get("PIVOTRIG_CPU_LOCKS") or
                  Path(tempfile.gettempdir()) / f"pivotrig-cpus-{os.getuid()}")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return cpus[0], None
    for cpu in cpus:
        try:
            f = open(folder / f"cpu{cpu}.lock", "a")  # noqa: SIM115 - held for the run
        except OSError:
            return cpus[0], None
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return cpu, f
        except OSError:
            f.close()
    return cpus[0], None


class CpuPin:
    """Pin this thread and the firmware process to one CPU for a lockstep run (one no
    other run holds, see _claim_cpu); restore this thread's affinity afterwards."""

    def __init__(self) -> None:
        cpus = _lockstep_cpus()
        self.cpu: int | None = None
        self._lock: Any = None
        self._saved = os.sched_getaffinity(0) if cpus else None
        if cpus:
            self.cpu, self._lock = _claim_cpu(cpus)

    def pin(self, pid: int | None) -> None:
        if self.cpu is None:
            return
        from . import reportworker

        try:
            os.sched_setaffinity(0, {self.cpu})
            if pid is not None:
                os.sched_setaffinity(pid, {self.cpu})
            others = set(self._saved or ()) - {self.cpu}
            wpid = reportworker.pid()
            if wpid is not None and others:
                os.sched_setaffinity(wpid, others)  # the report worker: out of the way
        except OSError:
            self.cpu = None  # not allowed here: run unpinned

    def release(self) -> None:
        if self._lock is not None:
            self._lock.close()  # closing the file drops the flock
            self._lock = None
        if self._saved is not None:
            try:
                os.sched_setaffinity(0, self._saved)
            except OSError:
                pass


@contextmanager
def gc_paused() -> Iterator[None]:
    """Collect now, then no garbage collection until the block ends; the collector's
    earlier state is restored. Around a tick loop a collection would be a pause; around
    a whole run and its outputs it saves the rest: the bag, plot and comparison of a
    150 s session would otherwise trigger ~400 collections (~0.15 s, most of it full
    passes over every object the process holds) for garbage that is nearly all freed
    by reference counting anyway. Inside an outer block (or with the collector already
    off) it does nothing: the outer pause holds, with no second collection."""
    if not gc.isenabled():
        yield
        return
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


class FirmwareLost(Exception):
    """The firmware went away in the middle of a tick."""


class LockstepRun:
    """Run a DriveInput against a firmware target in lockstep."""

    def __init__(self, firmware_cfg: Any, plant_cfg: Any, drive: DriveInput,
                 target: FirmwareTarget, progress: bool = True, label: str = "",
                 on_firmware_loss: str = "abort", signing_key: bytes | None = None,
                 telemetry_hz: int | None = None) -> None:
        if on_firmware_loss not in ("abort", "restart"):
            raise ValueError(f"on_firmware_loss must be abort or restart, got {on_firmware_loss!r}")
        self.on_firmware_loss = on_firmware_loss
        self.signing_key = signing_key
        self.telemetry_hz = min(telemetry_hz or firmware_cfg.telemetry_hz,
                                getattr(target, "telemetry_hz_max", 1000))
        self.fw = firmware_cfg
        self.drive = drive
        self.target = target
        self.progress = progress
        self.label = label
        lft = plant_cfg.lft if plant_cfg.lft is not None else firmware_cfg.lft
        self.plant = Plant(plant_cfg, lft)
        self.period_us = 1_000_000 // firmware_cfg.rate_hz
        self.record = RunRecord({"firmware_params": dict(firmware_cfg.params),
                                 "rate_hz": firmware_cfg.rate_hz,
                                 "telemetry_hz": self.telemetry_hz,
                                 "plant_lft": lft, "target": getattr(target, "name", "sitl")})
        from .session import run_config  # the set-up a rig bag needs to replay this run

        self.record.metadata.update(run_config(firmware_cfg, plant_cfg, drive))
        self.params: dict[str, float] = {}
        self.counters: dict[str, int] = {}
        self.last_statustext = ""
        self._acks: list[Any] = []
        self.link: MavLink | None = None
        self.bus: PivotTcpBus | None = None
        self._t_us = 0
        self._mav_muted_until_us = -1
        self._can_dropped: list[tuple[int, int]] = []
        self.links = LinkFaults(plant_cfg.seed)  # the catalogue's CAN and MAVLink faults
        self._last_fw_tick = -1
        self._fw_offset_us = 0  # firmware clock at the scenario's t_s = 0 (0 in lockstep)
        self._mode_sent: tuple[int, int] | None = None  # (t_us, mode) of the last mode event
        self.firmware_restarts: list[dict[str, Any]] = []
        self._pot_c, self._tick_c = codec("POT_FEEDBACK"), codec("SIM_TICK")

    # -- messages from the firmware --------------------------------------------
    def _handle(self, msgs: Iterable[Any]) -> None:
        rec = self.record
        for m in msgs:
            t = m.get_type()
            if t == "PIVOT_STATUS":
                if m.tick < self._last_fw_tick:
                    rec.add_statustext(self._t_us, 4, f"rig: firmware rebooted (step counter "
                                       f"{self._last_fw_tick} -> {m.tick})")
                self._last_fw_tick = m.tick
                t_fw = m.time_usec - self._fw_offset_us
                if t_fw < 0:
                    continue  # real time: sent before the scenario's t_s = 0
                rec.add_telemetry(t_fw, tuple(m.setpoint_rad),
                                  tuple(m.estimate_rad),
                                  tuple(m.pot_counts), tuple(m.steer_cmd), tuple(m.drive_cmd),
                                  m.flags, m.mode, m.orientation, tuple(m.reject_count),
                                  m.lft, m.steering)
            elif t == "STATUSTEXT":
                text = m.text if isinstance(m.text, str) else m.text.decode("utf-8", "replace")
                text = text.rstrip("\x00")
                self.last_statustext = text
                rec.add_statustext(self._t_us, m.severity, text)
            elif t == "COMMAND_ACK":
                rec.add_ack(self._t_us, m.command, m.result)
                self._acks.append(m)
            elif t == "PARAM_VALUE":
                pid = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
                self.params[pid.rstrip("\x00")] = m.param_value
            elif t == "PIVOT_COUNTERS":
                self.counters = {k: getattr(m, k) for k in m.get_fieldnames()}

    def _poll(self) -> None:
        assert self.link is not None
        msgs = self.link.poll(0.0)
        if msgs:
            self._handle(msgs)

    def _firmware_failed(self, what: str) -> FirmwareError:
        status = self.target.describe_exit()
        last = f"; last STATUSTEXT: {self.last_statustext!r}" if self.last_statustext else ""
        return FirmwareError(f"firmware {what} at t={self._t_us / 1e6:.3f} s ({status}){last}")

    # -- events -------------------------------------------------------------------
    def _apply_event(self, ev: Event) -> None:
        link = self.link
        assert link is not None
        k, d = ev.kind, ev.data
        if k == "mode":
            value = MODES[d["mode"]] if "mode" in d else int(d["value"])
            self._mode_sent = (self._t_us, value)
            link.set_mode(value, 0)
        elif k == "orientation":
            link.set_mode(self._current_mode(), int(d["value"]))
        elif k == "lft":
            link.param_set("DRV_LFT", float(d["value"]))
        elif k == "steering":
            link.param_set("STEER_TABLE", float(d["value"]))
        elif k == "param":
            link.param_set(d["name"], float(d["value"]))
        elif k == "fault":
            self._apply_fault(ev)
        elif k == "command":
            if d["command"] == "clear_faults":
                link.command_long(mav.MAV_CMD_PIVOT_CLEAR_FAULTS)
        else:
            raise RigError(f"event kind {k!r} at t={ev.t_s} s is not supported")

    def _current_mode(self) -> int:
        """The firmware's mode: telemetry's, unless the rig commanded one since the last
        telemetry sample (a mode and an orientation event at the same time)."""
        tel = self.record.telemetry
        if self._mode_sent is not None and (not tel or tel[-1][0] < self._mode_sent[0]):
            return self._mode_sent[1]
        return int(tel[-1][7]) if tel else MODES[self.fw.mode]

    def _apply_fault(self, ev: Event) -> None:
        d = ev.data
        kind = d["fault"]
        dur = d.get("duration_s")
        t0 = round(ev.t_s * 1e6)
        t1 = (1 << 62) if dur is None else t0 + round(dur * 1e6)
        if KINDS[kind].where == "plant":
            wheel = d.get("wheel")
            self.plant.inject_fault(kind, None if wheel is None else int(wheel), ev.t_s, dur,
                                    d.get("params"))
        elif kind in LINK_FAULT_KINDS:
            self.links.add(kind, t0, t1, d.get("params") or {})
            if kind in MAV_FAULT_KINDS and self.link is not None:
                self.link.tap = self.links.outgoing
        elif kind == "mavlink_drop":
            self._mav_muted_until_us = t1
        elif kind == "can_drop":
            self._can_dropped.append((t0, t1))
        elif kind == "firmware_kill":
            self.target.kill()
        else:
            raise RigError(f"fault {kind!r} at t={ev.t_s} s is not supported by the lockstep runner")

    def _can_down(self, t_us: int) -> bool:
        return any(a <= t_us < b for a, b in self._can_dropped)

    # -- the run ------------------------------------------------------------------
    def _configure(self) -> None:
        """Initial firmware state: applied before tick 0 (lockstep sync)."""
        link = self.link
        assert link is not None
        fw = self.fw
        link.heartbeat()
        link.param_set("DRV_LFT", float(fw.lft))
        link.param_set("STEER_TABLE", float(STEERING_IDS[fw.steering]))
        for name, value in fw.params.items():
            link.param_set(name, float(value))
        link.set_mode(MODES[fw.mode], int(fw.orientation))
        link.set_message_interval(mav.MAVLINK_MSG_ID_PIVOT_STATUS, 1e6 / self.telemetry_hz)

    def _check_configured(self) -> None:
        fw = self.fw
        wanted = {"DRV_LFT": float(fw.lft), "STEER_TABLE": float(STEERING_IDS[fw.steering])}
        wanted.update({k: float(v) for k, v in fw.params.items()})
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            if all(k in self.params for k in wanted) and len(self._acks) >= 2:
                break
            self._handle(self.link.poll(0.02))  # type: ignore[union-attr]
        for k, v in wanted.items():
            got = self.params.get(k)
            if got is None:
                raise self._firmware_failed(f"did not answer PARAM_SET {k}")
            if abs(got - v) > 1e-6 * max(1.0, abs(v)):
                raise RigError(f"firmware rejected {k}={v:g} (it kept {got:g}): "
                               f"{self.last_statustext}")
        for a in self._acks:
            if a.command == mav.MAV_CMD_DO_SET_MODE and a.result != mav.MAV_RESULT_ACCEPTED:
                raise RigError(f"firmware denied mode {fw.mode} orientation {fw.orientation}: "
                               f"{self.last_statustext}")

    def run(self) -> RunResult:
        from . import reportworker

        reportworker.start()  # its imports overlap this run
        wall0 = time.perf_counter()
        self._pin = CpuPin() if self.pin_cpu else None
        try:
            self._connect(*self.target.start())
            self._pin_firmware()
            self._configure()
            with gc_paused():  # the loop makes many small tuples: no collection pauses
                self._loop()
            self._drain()
        except (LinkError, OSError, CanError) as e:
            if self.target.wait_exit(1.0):
                raise self._firmware_failed("died") from e
            raise
        finally:
            self._disconnect()
            self.target.stop()
            if self._pin is not None:
                self._pin.release()
        stats = {"mav_rx": self.link.rx_msgs, "mav_rx_bad": self.link.rx_bad,
                 "mav_seq_gaps": self.link.seq_gaps,
                 "can_bad_frames": self.bus.bad_frames if self.bus else 0,
                 "can_frames_rx": self.bus.frames_rx if self.bus else 0,
                 "firmware_restarts": len(self.firmware_restarts), **self.links.stats}
        return RunResult(self.record, dict(self.params), dict(self.counters),
                         time.perf_counter() - wall0, stats)

    pin_cpu = True  # lockstep: rig loop and firmware on one CPU (see CpuPin)

    def _pin_firmware(self) -> None:
        proc = getattr(getattr(self.target, "proc", None), "proc", None)
        if self._pin is not None and getattr(self.target, "name", "") == "sitl" and proc:
            self._pin.pin(proc.pid)

    def _connect(self, mav_url: str, can_channel: str) -> None:
        self.link = MavLink(mav_url, signing_key=self.signing_key)
        if any(f.kind in MAV_FAULT_KINDS for f in self.links.faults):
            self.link.tap = self.links.outgoing
        self.bus = PivotTcpBus(channel=can_channel)
        wait_ready = getattr(self.target, "wait_ready", None)
        if wait_ready is not None:  # QEMU: the firmware boots once both links are up
            self._handle(wait_ready(self.link))

    def _disconnect(self) -> None:
        if self.bus is not None:
            self.bus.shutdown()
        if self.link is not None:
            self.link.close()

    def _recover(self, err: BaseException) -> None:
        """The firmware died mid-run: report it, then restart it or abort."""
        if not self.target.wait_exit(1.0):
            raise err
        what = self.target.describe_exit()
        t = self._t_us / 1e6
        self.record.add_statustext(self._t_us, 2, f"rig: firmware lost at t={t:.3f} s ({what})")
        if self.on_firmware_loss == "abort":
            raise self._firmware_failed("lost (on_firmware_loss=abort)") from err
        self._disconnect()
        mode = self._current_mode()
        orient = int(self.record.telemetry[-1][8]) if self.record.telemetry else self.fw.orientation
        self._connect(*self.target.restart())
        self._pin_firmware()
        link = self.link
        assert link is not None
        link.heartbeat()
        link.set_mode(mode, orient)
        link.set_message_interval(mav.MAVLINK_MSG_ID_PIVOT_STATUS, 1e6 / self.telemetry_hz)
        self.params.clear()  # what the restarted firmware holds comes back in PARAM_VALUEs
        link.send(mav.MAVLink_param_request_list_message(1, 1))
        self.firmware_restarts.append({"t_s": t, "cause": what})
        self.record.add_statustext(self._t_us, 4, f"rig: firmware restarted at t={t:.3f} s")

    def _send_joy(self, t_us: int) -> None:
        assert self.link is not None
        x, y, r = self.drive.at(self.links.joy_time_us(t_us) * 1e-6)
        mx, my, mr = self.link.manual_control(x, y, r)
        self.record.add_joy(t_us, my / 1000.0, mx / 1000.0, mr / 1000.0)

    def _tick_wire(self, n: int, t_us: int, can_up: bool) -> bytes:
        """This tick's frames to the firmware: POT_FEEDBACK (unless lost), then SIM_TICK."""
        link = self.link
        assert link is not None
        seq = self.links.wire_seq(link.last_seq) if link.tap is not None else link.last_seq
        wire = encode_frame(TICK_ID, self._tick_c.encode_raw((n & 0xFFFFFF, seq,
                                                              t_us & 0xFFFFFFFF)))
        if not can_up:
            return wire
        pots = self._pot_c.encode_raw(self.plant.pot_counts())
        if not self.links.faults:
            return encode_frame(POT_ID, pots) + wire
        return b"".join(encode_frame(POT_ID, d) for d in self.links.pot_frames(t_us, pots)) + wire

    def _exchange(self, wire: bytes) -> tuple[bytes, bytes]:
        """One tick on CAN: send, then the firmware's STEER_CMD and DRIVE_CMD."""
        bus = self.bus
        assert bus is not None
        try:
            bus.send_many(wire)
            got_s = got_d = None
            while got_s is None or got_d is None:
                fr = bus.recv_raw(REPLY_TIMEOUT_S, SPIN_S)
                if fr is None:
                    self.target.wait_exit(0.5)
                    raise FirmwareLost("no answer to the tick")
                fid, data = fr
                if fid == STEER_ID:
                    got_s = data
                elif fid == DRIVE_ID:
                    got_d = data
            return got_s, got_d
        except (CanError, OSError) as e:
            raise FirmwareLost(str(e)) from e

    def _loop(self) -> None:
        link, bus, plant, rec = self.link, self.bus, self.plant, self.record
        assert link is not None and bus is not None
        period = self.period_us
        dt_s = period * 1e-6
        n_ticks = round(self.drive.duration_s * 1e6 / period) + 1
        rate = self.fw.rate_hz
        joy_every = max(1, round(rate / self.drive.joy_hz))
        tel_every = max(1, round(rate / self.fw.telemetry_hz))
        hb_every = rate
        jumps = list(self.drive.jump_times_s)
        ji = 0
        events = sorted(self.drive.events, key=lambda e: e.t_s)
        ei = 0
        steer_c, drive_c = codec("STEER_CMD"), codec("DRIVE_CMD")
        inv = 1.0 / 32767.0
        steer = drive = None
        bar = self._progress(n_ticks)
        configured = False
        for n in range(n_ticks):
            t_us = n * period
            self._t_us = self.links.now_us = t_us
            try:
                while ei < len(events) and events[ei].t_s * 1e6 <= t_us + 1e-3:
                    self._apply_event(events[ei])
                    ei += 1
                jumped = False
                while ji < len(jumps) and jumps[ji] * 1e6 <= t_us + 1e-3:
                    jumped = True
                    ji += 1
                mav_up = t_us >= self._mav_muted_until_us
                if mav_up and (n % joy_every == 0 or jumped):
                    self._send_joy(t_us)
                if mav_up and n % hb_every == 0:
                    link.heartbeat()
            except LinkError:
                if not self.target.wait_exit(0.5):
                    raise
                # the firmware is gone: the CAN exchange below detects and handles it
            can_up = not self._can_down(t_us)
            try:
                got_s, got_d = self._exchange(self._tick_wire(n, t_us, can_up))
            except FirmwareLost as e:
                if not self.target.wait_exit(1.0):
                    raise self._firmware_failed(f"did not answer the tick: {e}") from e
                self._recover(e)
                link, bus = self.link, self.bus
                assert link is not None and bus is not None
                self._send_joy(t_us)
                got_s, got_d = self._exchange(self._tick_wire(n, t_us, can_up))
            if not can_up:
                got_s = got_d = None  # frames lost on the way: motors time out
            elif self.links.faults:
                got_s, got_d = self.links.commands(t_us, got_s, got_d)
            steer = None if got_s is None else [v * inv for v in steer_c.decode_raw(got_s)]
            drive = None if got_d is None else [v * inv for v in drive_c.decode_raw(got_d)]
            rec.add_truth(t_us, plant.angle_rad, plant.rate_rads)
            if n % tel_every == 0:
                rec.add_odom(t_us, plant.x_m, plant.y_m, plant.yaw_rad, plant.vx_mps,
                             plant.vy_mps, plant.wz_rads)
            try:
                self._poll()
            except LinkError:
                if not self.target.wait_exit(0.2):
                    raise
            if not configured:
                self._check_configured()
                configured = True
            plant.step(steer, drive, dt_s)
            if bar is not None and n % rate == 0:
                bar.update(min(rate, n_ticks - bar.n))
        if bar is not None:
            bar.close()

    def _drain(self) -> None:
        """Telemetry of the last tick was written before its CAN answer; read it all."""
        assert self.link is not None
        last_tel_us = self._t_us - (self._t_us % (1_000_000 // self.telemetry_hz))
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            tel = self.record.telemetry
            if tel and tel[-1][0] >= last_tel_us:
                break
            self._handle(self.link.poll(0.02))
        self._handle(self.link.poll(0.0))

    def _progress(self, n_ticks: int) -> Any:
        if not self.progress or not sys.stderr.isatty():
            return None
        from tqdm import tqdm

        return tqdm(total=n_ticks, delay=2.0, unit="tick", desc=self.label or "run",
                    leave=False, file=sys.stderr)


def write_outputs(out_dir: str | os.PathLike[str], result: RunResult, evaluate: Callable[[Any],
                  dict[str, Any]], title: str) -> dict[str, Any]:
    """Bag, report.json and report.png into a temporary folder, moved into place
    only when complete (a failed run never leaves a result that looks whole)."""
    import json

    from . import bag, reportworker

    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        arrays = result.record.arrays()
        # the rig estimate and the plot run in the report worker, the bag is written here
        from .estimator import ideal_pots
        from .session import run_metadata

        meta = result.record.metadata
        job = reportworker.estimate_and_plot(meta.get("firmware_params", {}), arrays,
                                             not ideal_pots(meta.get("plant")),
                                             tmp / "report.png", title)
        bag.write_run(tmp / "bag", result.record, metadata=run_metadata(result.record))
        arrays["estimator"] = job.result()
        rep = evaluate(arrays)
        rep.setdefault("run", {}).update({"wall_s": round(result.wall_s, 3),
                                          "firmware_counters": result.counters,
                                          "link": result.link_stats})
        (tmp / "report.json").write_text(json.dumps(rep, indent=2, default=_json_default) + "\n")
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return rep


def _json_default(o: Any) -> Any:
    try:
        import numpy as np

        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:
        pass
    if isinstance(o, float) and not math.isfinite(o):
        return None
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def run_scenario(scn: Scenario, out_dir: str | os.PathLike[str] | None, progress: bool = True,
                 binary: str | None = None, on_firmware_loss: str | None = None,
                 signing_key: bytes | None = None, params_file: str | None = None,
                 target: FirmwareTarget | QemuTarget | str | None = None
                 ) -> tuple[RunResult, dict[str, Any] | None]:
    """Run a scenario in lockstep against a target (an object, or "sitl" / "qemu";
    default pivot-sitl); write outputs if out_dir."""
    from . import report

    if target is None or isinstance(target, str):
        target = make_target(target or "sitl", scn.firmware.rate_hz, binary=binary,
                             params_file=params_file, signing_key=signing_key)
    run = LockstepRun(scn.firmware, scn.plant, DriveInput.from_scenario(scn), target,
                      progress=progress, label=scn.name,
                      on_firmware_loss=on_firmware_loss or scn.on_firmware_loss,
                      signing_key=signing_key)
    with gc_paused():  # the run and its outputs
        result = run.run()
        result.record.metadata["scenario"] = {"name": scn.name, "path": str(scn.path),
                                              "expect": scn.expect}
        rep = None
        if out_dir is not None:
            rep = write_outputs(out_dir, result, lambda arrays: report.evaluate(scn, arrays),
                                scn.name)
    return result, rep

"""The lockstep runner: plant as time master, firmware over CAN and MAVLink.

One tick (docs/internals.md): the rig sends the MAVLink messages due, then
POT_FEEDBACK and SIM_TICK in one write; the firmware answers STEER_CMD and
DRIVE_CMD; the plant integrates one control period at 1 kHz.

The same loop serves scripted scenarios and recorded sessions: both are a
joystick source ``at(t_s) -> (x, y, r)``, the times where it jumps, and events.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable
from typing import Any

from pivotrig import timing
from pivotrig.errors import FirmwareError, LinkError, RigError
from pivotrig.io.bag import run_config
from pivotrig.io.can import PivotTcpLink, can_error, frame_encoder
from pivotrig.io.fault_catalogue import KINDS
from pivotrig.io.mavlink import MavLink
from pivotrig.io.record import RunRecord, RunResult
from pivotrig.io.scenario import DriveInput, Event, Scenario
from pivotrig.protocol import (
    DRIVE_ID,
    MODES,
    POT_ID,
    SIM_FAULT_ID,
    STEER_ID,
    STEERING,
    TICK_ID,
    codec,
    mav,
)
from pivotrig.report import evaluate, worker
from pivotrig.report.outputs import write_outputs
from pivotrig.run.host import CpuPin, gc_paused
from pivotrig.run.link_faults import KINDS as LINK_FAULT_KINDS
from pivotrig.run.link_faults import MAV_KINDS as MAV_FAULT_KINDS
from pivotrig.run.link_faults import LinkFaults
from pivotrig.run.targets import FirmwareTarget, QemuTarget, Target, make_target
from pivotrig.sim.estimator import ideal_pots
from pivotrig.sim.inject import stage_request
from pivotrig.sim.plant import Plant

REPLY_TIMEOUT_S = 5.0
SPIN_S = float(os.environ.get("PIVOTRIG_SPIN_US", "0")) * 1e-6  # busy-wait for the tick answer


class FirmwareLost(Exception):
    """The firmware went away in the middle of a tick."""


# PIVOT_COUNTERS fields that count a send the firmware had to drop, and what was dropped
DROP_COUNTERS = {"can_tx_dropped": "CAN frame(s)", "mav_tx_dropped": "MAVLink message(s)"}


class LockstepRun:
    """Run a DriveInput against a firmware target in lockstep."""

    def __init__(self, firmware_cfg: Any, plant_cfg: Any, drive: DriveInput,
                 target: Target, progress: bool = True, label: str = "",
                 on_firmware_loss: str = "abort", signing_key: bytes | None = None,
                 telemetry_hz: int | None = None, can_log: Any = None,
                 neutral_at_start: bool = True) -> None:
        if on_firmware_loss not in ("abort", "restart"):
            raise ValueError(f"on_firmware_loss must be abort or restart, got {on_firmware_loss!r}")
        self.on_firmware_loss = on_firmware_loss
        # before t = 0 the sticks are shown at rest once (a driver station enabling the
        # robot), which ends the firmware's boot wait; restarts and brown-outs get none
        self.neutral_at_start = neutral_at_start
        self.signing_key = signing_key
        self.telemetry_hz = min(telemetry_hz or firmware_cfg.telemetry_hz,
                                target.telemetry_hz_max)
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
                                 "plant_lft": lft, "target": target.name})
        # the set-up a rig bag needs to replay this run
        self.record.metadata.update(run_config(firmware_cfg, plant_cfg, drive))
        self.params: dict[str, float] = {}
        self.counters: dict[str, int] = {}
        self.last_statustext = ""
        self._acks: list[Any] = []
        self.link: MavLink | None = None
        self.bus: PivotTcpLink | None = None
        self._t_us = 0
        self._mav_muted_until_us = -1
        self._can_dropped: list[tuple[int, int]] = []
        self.links = LinkFaults(plant_cfg.seed)  # the catalogue's CAN and MAVLink faults
        self._last_fw_tick = -1
        self._fw_offset_us = 0  # firmware clock at the scenario's t_s = 0 (0 in lockstep)
        self._mode_sent: tuple[int, int] | None = None  # (t_us, mode) of the last mode event
        self.firmware_restarts: list[dict[str, Any]] = []
        self.can_log = can_log  # an io.canlog.CanLog: every frame both ways (--can-log)
        self.preflight_checked: list[str] = []
        # real time: (monotonic time of tick 0, best offset so far) for the clock offset
        # bound each PIVOT_STATUS gives (see realtime.py _restamp); None in lockstep
        self._offset_watch: list[float] | None = None
        self._pot_c, self._tick_c = codec("POT_FEEDBACK"), codec("SIM_TICK")
        self._pot_frame = frame_encoder(POT_ID, self._pot_c.length)
        self._tick_frame = frame_encoder(TICK_ID, self._tick_c.length)
        self._pin: CpuPin | None = None
        self._stream: worker.EstimateStream | None = None  # the rig estimate, fed as we go
        self._fed = 0  # telemetry rows fed to it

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
                watch = self._offset_watch
                if watch is not None:  # firmware minus rig clock, minus the latency
                    bound = m.time_usec - (time.monotonic() - watch[0]) * 1e6
                    watch[1] = max(watch[1], bound)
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
                counters = {k: getattr(m, k) for k in m.get_fieldnames()}
                self._note_drops(counters)
                self.counters = counters

    def _note_drops(self, counters: dict[str, int]) -> None:
        """A send the firmware could not make is never silent: each rise of a drop
        counter is a warning on /diagnostics (and the totals are in report.json)."""
        for key, what in DROP_COUNTERS.items():
            now, before = counters.get(key, 0), self.counters.get(key, 0)
            if now > before:  # (after a firmware restart the count starts again at 0)
                self.record.add_statustext(self._t_us, 4, f"firmware: {now - before} {what} "
                                           f"could not be sent ({key} {now})")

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
            elif d["command"] == "inject_failure":
                link.command_long(mav.MAV_CMD_INJECT_FAILURE, float(d["unit"]),
                                  float(d["type"]), float(d["instance"]))
        else:
            raise RigError(f"event kind {k!r} at t={ev.t_s} s is not supported")

    def _apply_events(self, events: Iterable[Event]) -> None:
        """The events due now, in order; a firmware gone meanwhile is the tick's to find."""
        try:
            for ev in events:
                self._apply_event(ev)
        except LinkError:
            if not self.target.wait_exit(0.5):
                raise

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
            if not self.link_faults:
                raise RigError(f"fault {kind!r} at t={ev.t_s} s is staged by the lockstep "
                               "runner only (run without --realtime)")
            self.links.add(kind, t0, t1, d.get("params") or {})
            if kind in MAV_FAULT_KINDS and self.link is not None:
                self.link.tap = self.links.outgoing
        elif kind == "mavlink_drop":
            self._mav_muted_until_us = t1
        elif kind == "can_drop":
            self._can_dropped.append((t0, t1))
        elif kind == "firmware_kill":
            self.target.kill()
        elif kind == "brownout":
            self.target.kill()  # storage (the params file) stays; the firmware boots again
            self.target.wait_exit(1.0)
            self.record.add_statustext(self._t_us, 4, f"rig: brownout at t={ev.t_s:.3f} s: "
                                       "firmware reset, storage kept")
            self._restart("brownout")
        else:
            raise RigError(f"fault {kind!r} at t={ev.t_s} s is not supported by the lockstep "
                           "runner")

    def _can_down(self, t_us: int) -> bool:
        return any(a <= t_us < b for a, b in self._can_dropped)

    # -- the run ------------------------------------------------------------------
    def _configure(self) -> None:
        """Initial firmware state: applied before tick 0 (lockstep sync)."""
        link = self.link
        assert link is not None
        fw = self.fw
        link.heartbeat()
        if self.neutral_at_start:
            link.manual_control(0.0, 0.0, 0.0)
        self.preflight_checked = self.target.preflight(link)  # a bench profile, if any
        link.param_set("DRV_LFT", float(fw.lft))
        link.param_set("STEER_TABLE", float(STEERING[fw.steering]))
        for name, value in fw.params.items():
            link.param_set(name, float(value))
        link.set_mode(MODES[fw.mode], int(fw.orientation))
        link.set_message_interval(mav.MAVLINK_MSG_ID_PIVOT_STATUS, 1e6 / self.telemetry_hz)

    def _check_configured(self) -> None:
        fw = self.fw
        wanted = {"DRV_LFT": float(fw.lft), "STEER_TABLE": float(STEERING[fw.steering])}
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
        worker.start()  # its imports overlap this run
        worker.prepare_report()  # and so does building report.png's figure
        wall0 = time.perf_counter()
        meta = self.record.metadata
        self._stream = worker.estimate_stream(meta.get("firmware_params", {}),
                                              not ideal_pots(meta.get("plant")))
        self._pin = CpuPin() if self.pin_cpu else None
        try:
            with timing.phase("connect"):
                self._connect(*self.target.start())
                self._pin_firmware()
                self._configure()
            with timing.phase("loop"), gc_paused():  # many small tuples: no collections
                self._loop()
            with timing.phase("drain"):
                self._drain()
                self._feed_estimate()
        except (LinkError, OSError, can_error()) as e:  # (python-can loads on an error only)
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
                         time.perf_counter() - wall0, stats,
                         None if self._stream is None else self._stream.sid)

    def _feed_estimate(self) -> None:
        """The telemetry rows since the last feed to the report worker's estimate."""
        tel = self.record.telemetry
        lo, hi = self._fed, len(tel)
        if self._stream is not None and hi > lo:
            self._stream.feed(tel.raw(0, lo, hi), tel.raw(3, lo, hi), tel.raw(4, lo, hi))
            self._fed = hi

    # What differs between the lockstep and the real-time run, besides the tick loop:
    pin_cpu = True  # rig loop and firmware on one CPU (see CpuPin)
    drain_to_last_tick = True  # after the loop: wait for the last tick's telemetry
    neutral_on_exit = False  # before disconnecting: neutral sticks (a real robot)
    link_faults = True  # the catalogue's CAN and MAVLink faults (run/link_faults.py)
    python_can_bus = False  # the tick path's own link to the target's CAN (Target.open_bus)

    def _pin_firmware(self) -> None:
        pid = self.target.firmware_pid()
        if self._pin is not None and pid is not None:
            self._pin.pin(pid)

    def _connect(self, mav_url: str, can_channel: str) -> None:
        # a board the user named may be on a robot network; what the rig starts is loopback
        self.link = MavLink(mav_url, signing_key=self.signing_key,
                            remote_ok=self.target.remote_ok)
        # run.tlog: every frame both ways, in the run's (firmware) time (as the rig sent
        # them: staged MAVLink faults act on the wire after it)
        self.link.log_frames(self.record.mavlink, lambda: self._t_us)
        if any(f.kind in MAV_FAULT_KINDS for f in self.links.faults):
            self.link.tap = self.links.outgoing
        # lockstep targets: a PivotTcpLink (send_many, recv_raw); real time: a python-can bus
        self.bus = self.target.open_bus(can_channel, python_can=self.python_can_bus)
        self._handle(self.target.wait_ready(self.link))  # QEMU boots once both links are up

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
        if self.neutral_on_exit:
            self._safe_stop()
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
        self._restart(what)

    def _restart(self, what: str) -> None:
        """Start the firmware again (its storage kept) and bring it back to the run's mode."""
        t = self._t_us / 1e6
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

    def _exchange(self, wire: bytes) -> tuple[bytes, bytes]:
        """One tick on CAN: send, then the firmware's STEER_CMD and DRIVE_CMD."""
        bus, log = self.bus, self.can_log
        assert bus is not None
        try:
            bus.send_many(wire)
            if log is not None:
                log.sent_wire(self._t_us, wire)
            got_s = got_d = None
            while got_s is None or got_d is None:
                fr = bus.recv_raw(REPLY_TIMEOUT_S, SPIN_S)
                if fr is None:
                    self.target.wait_exit(0.5)
                    raise FirmwareLost("no answer to the tick")
                fid, data = fr
                if log is not None:
                    log.received(self._t_us, fid, data)
                if fid == STEER_ID:
                    got_s = data
                elif fid == DRIVE_ID:
                    got_d = data
                elif fid == SIM_FAULT_ID:  # an INJECT_FAILURE the firmware accepted
                    self.record.add_statustext(self._t_us, 5, stage_request(self.plant, data))
            return got_s, got_d
        except (OSError, can_error()) as e:
            raise FirmwareLost(str(e)) from e

    def _send_due(self, n: int, t_us: int, jumped: bool, joy_every: int,
                  hb_every: int) -> None:
        """MANUAL_CONTROL and HEARTBEAT when due (unless a fault mutes MAVLink)."""
        link = self.link
        assert link is not None
        try:
            mav_up = t_us >= self._mav_muted_until_us
            if mav_up and (n % joy_every == 0 or jumped):
                self._send_joy(t_us)
            if mav_up and n % hb_every == 0:
                link.heartbeat()
        except LinkError:
            if not self.target.wait_exit(0.5):
                raise
            # the firmware is gone: the CAN exchange that follows detects and handles it

    def _tick_wire(self, n: int, t_us: int, can_up: bool) -> bytes:
        """POT_FEEDBACK (unless CAN is down, or as link faults deliver it) and SIM_TICK of
        tick n, in one write. SIM_TICK carries the seq of the last MAVLink message on the
        wire (a reordering fault may hold the newest one back)."""
        link = self.link
        assert link is not None
        seq = self.links.wire_seq(link.last_seq) if link.tap is not None else link.last_seq
        wire = self._tick_frame(self._tick_c.encode_raw((n & 0xFFFFFF, seq, t_us & 0xFFFFFFFF)))
        if not can_up:
            return wire
        pots = self._pot_c.encode_raw(self.plant.pot_counts())
        if not self.links.faults:
            return self._pot_frame(pots) + wire
        return b"".join(self._pot_frame(d) for d in self.links.pot_frames(t_us, pots)) + wire

    def _tick(self, n: int, t_us: int, can_up: bool) -> tuple[bytes, bytes]:
        """The CAN exchange of tick n; a firmware lost on the way is handled (abort, or
        restart and the same tick again) by on_firmware_loss."""
        try:
            return self._exchange(self._tick_wire(n, t_us, can_up))
        except FirmwareLost as e:
            if not self.target.wait_exit(1.0):
                raise self._firmware_failed(f"did not answer the tick: {e}") from e
            self._recover(e)
            self._send_joy(t_us)
            return self._exchange(self._tick_wire(n, t_us, can_up))

    def _loop(self) -> None:
        plant, rec = self.plant, self.record
        assert self.link is not None and self.bus is not None
        period = self.period_us
        dt_s = period * 1e-6
        n_ticks = round(self.drive.duration_s * 1e6 / period) + 1
        rate = self.fw.rate_hz
        joy_every = max(1, round(rate / self.drive.joy_hz))
        tel_every = max(1, round(rate / self.fw.telemetry_hz))
        hb_every = rate
        schedule = self.drive.schedule()
        inv = 1.0 / 32767.0
        steer_of, drive_of = (codec("STEER_CMD").scaled_decoder(inv),
                              codec("DRIVE_CMD").scaled_decoder(inv))
        steer = drive = None
        bar = self._progress(n_ticks)
        timing.count("exchanges", n_ticks)
        configured = False
        for n in range(n_ticks):
            t_us = n * period
            self._t_us = self.links.now_us = t_us
            events, jumped = schedule.due(t_us)
            if events:
                self._apply_events(events)
            if jumped or n % joy_every == 0 or n % hb_every == 0:
                self._send_due(n, t_us, jumped, joy_every, hb_every)
            can_up = not self._can_dropped or not self._can_down(t_us)
            got_s, got_d = self._tick(n, t_us, can_up)
            if not can_up:
                got_s = got_d = None  # frames lost on the way: motors time out
            elif self.links.faults:
                got_s, got_d = self.links.commands(t_us, got_s, got_d)
            steer = None if got_s is None else steer_of(got_s)
            drive = None if got_d is None else drive_of(got_d)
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
            if n % rate == 0:
                self._feed_estimate()  # once a simulated second
                if bar is not None:
                    bar.update(min(rate, n_ticks - bar.n))
        if bar is not None:
            bar.close()

    def _drain(self) -> None:
        """Telemetry of the last tick was written before its CAN answer; read it all (in
        real time: what arrived meanwhile)."""
        assert self.link is not None
        if not self.drain_to_last_tick:
            self._handle(self.link.poll(0.05))
            return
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
        from tqdm import tqdm  # only with a terminal to draw on

        return tqdm(total=n_ticks, delay=2.0, unit="tick", desc=self.label or "run",
                    leave=False, file=sys.stderr)


def run_scenario(scn: Scenario, out_dir: str | os.PathLike[str] | None, progress: bool = True,
                 binary: str | None = None, on_firmware_loss: str | None = None,
                 signing_key: bytes | None = None, params_file: str | None = None,
                 target: FirmwareTarget | QemuTarget | str | None = None,
                 can_log: Any = None, neutral_at_start: bool = True
                 ) -> tuple[RunResult, dict[str, Any] | None]:
    """Run a scenario in lockstep against a target (an object, or "sitl" / "qemu";
    default pivot-sitl); write outputs if out_dir; every CAN frame to can_log (an
    io.canlog.CanLog) if given."""
    if target is None or isinstance(target, str):
        target = make_target(target or "sitl", scn.firmware.rate_hz, binary=binary,
                             params_file=params_file, signing_key=signing_key)
    run = LockstepRun(scn.firmware, scn.plant, DriveInput.from_scenario(scn), target,
                      progress=progress, label=scn.name,
                      on_firmware_loss=on_firmware_loss or scn.on_firmware_loss,
                      signing_key=signing_key, can_log=can_log,
                      neutral_at_start=neutral_at_start)
    with gc_paused():  # the run and its outputs
        result = run.run()
        result.record.metadata["scenario"] = {"name": scn.name, "path": str(scn.path),
                                              "expect": scn.expect}
        rep = None
        if out_dir is not None:
            rep = write_outputs(out_dir, result, lambda arrays: evaluate.evaluate(scn, arrays),
                                scn.name)
    return result, rep

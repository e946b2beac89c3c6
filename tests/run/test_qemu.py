"""The Cortex-M4 build (firmware/ports/stm32f4) under QEMU netduinoplus2 (issue 8).

The same scenarios as SITL run against build-m4/pivot-m4.elf: crab (steps through the
arc rules, reversal), snake (the note's table) and the arc limit (automobile, y-bias,
hardest turn). A lockstep run on QEMU must pass the scenario's expectations, match the
SITL run of the same scenario (the same core, compiled for another CPU and libm), and
repeat bit for bit. The real-time mode (SysTick stepping) and the parameter storage are
checked on a free-running QEMU. Everything skips when qemu-system-arm or the image is
missing (`make firmware-m4`).
"""

from __future__ import annotations

import dataclasses
import os
import resource
import time
from pathlib import Path

import numpy as np
import pytest

from pivotrig.errors import RigError
from pivotrig.io.can import PivotTcpBus
from pivotrig.io.mavlink import MavLink
from pivotrig.io.scenario import FLAGS, load_scenario
from pivotrig.protocol import mav
from pivotrig.run.lockstep import run_scenario
from pivotrig.run.qemu import QemuProcess
from pivotrig.run.rtsched import RtConfig, can_lock_memory, fifo_permitted

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
SOFT_LIMIT_DEG = 130.0  # ARC_LIM_DEG default

pytestmark = pytest.mark.qemu

# crab_steps.yaml: (t_s of the step, setpoint deg, drive sign before wiring)
CRAB_STEPS = [(0.0, 0.0, 1), (2.0, 90.0, 1), (4.0, -90.0, 1), (6.0, -45.0, -1), (8.0, 0.0, -1),
              (10.0, 0.0, 1)]
WIRING = np.array([1.0, -1.0, -1.0, 1.0])


def _failed(rep: dict) -> str:
    return "; ".join(f"{e['name']}: {e['detail']}" for e in rep["expectations"] if not e["passed"])


def _run(scn, out: Path, target):
    try:
        return run_scenario(scn, out, progress=False, **target.run_kwargs())
    except RigError as e:
        if "denied mode" in str(e):
            pytest.skip(f"{scn.name}: this M4 build rejects mode {scn.firmware.mode}: {e}")
        raise


def _at(t_us: np.ndarray, values: np.ndarray, t_s: float) -> np.ndarray:
    i = np.searchsorted(t_us, t_s * 1e6, side="right") - 1
    return values[max(i, 0)]


@pytest.fixture(scope="module")
def crab_qemu(tmp_path_factory, qemu_target):
    scn = load_scenario(SCENARIOS / "crab_steps.yaml")
    out = tmp_path_factory.mktemp("crab_qemu") / "run"
    result, rep = _run(scn, out, qemu_target)
    return scn, result, rep, out


def test_crab_steps_pass_on_qemu(crab_qemu):
    _, result, rep, out = crab_qemu
    assert rep["passed"], f"crab_steps on QEMU: {_failed(rep)} (outputs in {out})"
    assert result.record.metadata["target"] == "qemu"
    texts = [s[2] for s in result.record.statustext]
    assert any(t.startswith("pivot-fw") and "stm32f4 lockstep 200 Hz" in t for t in texts), (
        f"no boot banner of the M4 image in lockstep at 200 Hz among {texts[:5]}")
    tel = result.record.arrays()["telemetry"]
    for t_step, want_deg, sign in CRAB_STEPS:
        t = t_step + 0.3
        sp = np.degrees(_at(tel["time_us"], tel["setpoint"], t))
        assert sp == pytest.approx([want_deg] * 4, abs=0.05), (
            f"setpoints {np.round(sp, 2)} deg at t={t:.1f} s, expected {want_deg}")
        drive = _at(tel["time_us"], tel["drive"], t_step + 0.45)
        assert np.all(np.sign(drive * WIRING) == sign), (
            f"drive {np.round(drive, 3)} at t={t_step + 0.45:.2f} s: expected rolling sign {sign}")
    assert np.abs(np.degrees(tel["setpoint"])).max() <= SOFT_LIMIT_DEG + 1e-3


def test_qemu_matches_sitl(crab_qemu, tmp_path, sitl_binary):
    """Same scenario, same core: the M4 build (newlib, single-precision FPU) and SITL
    (glibc, x86-64) agree to float rounding on every common telemetry sample."""
    scn, result, _, _ = crab_qemu
    sitl, _ = run_scenario(scn, None, progress=False, target="sitl", binary=str(sitl_binary))
    q, s = result.record.arrays(), sitl.record.arrays()
    common, iq, is_ = np.intersect1d(q["telemetry"]["time_us"], s["telemetry"]["time_us"],
                                     return_indices=True)
    assert len(common) >= 0.9 * scn.duration_s * min(
        result.record.metadata["telemetry_hz"], sitl.record.metadata["telemetry_hz"])
    for col, tol in (("setpoint", 1e-4), ("estimate", 1e-3), ("drive", 1e-3), ("steer", 5e-3)):
        dq, ds = q["telemetry"][col][iq], s["telemetry"][col][is_]
        worst = np.abs(dq - ds).max()
        assert worst <= tol, f"{col}: QEMU and SITL differ by {worst:.2e} (> {tol:g})"
    assert (q["telemetry"]["flags"][iq] == s["telemetry"]["flags"][is_]).all()
    dtruth = np.abs(q["truth"]["angle"] - s["truth"]["angle"]).max()
    assert dtruth <= 1e-3, f"plant pivot angles differ by {dtruth:.2e} rad between targets"


def test_snake_passes_on_qemu(tmp_path, qemu_target):
    scn = load_scenario(SCENARIOS / "snake_x.yaml")
    result, rep = _run(scn, tmp_path / "snake_x", qemu_target)
    assert rep["passed"], f"snake_x on QEMU: {_failed(rep)} (outputs in {tmp_path})"
    tel = result.record.arrays()["telemetry"]
    assert (tel["mode"] == scn.firmware.mode_id).all()
    assert np.abs(np.degrees(tel["setpoint"])).max() <= SOFT_LIMIT_DEG + 1e-3


def test_arc_limit_on_qemu(tmp_path, qemu_target):
    """auto_y: the hardest y-bias turn is limited, outside-front pivot (wheel 2) held at
    the soft limit and arc_limit flagged while it limits; never past the limit."""
    scn = load_scenario(SCENARIOS / "auto_y.yaml")
    result, rep = _run(scn, tmp_path / "auto_y", qemu_target)
    assert rep["passed"], f"auto_y on QEMU: {_failed(rep)} (outputs in {tmp_path})"
    a = result.record.arrays()
    tel = a["telemetry"]
    sp = np.degrees(tel["setpoint"])
    turning = tel["time_us"] >= 2.0e6
    assert (tel["flags"][turning] & FLAGS["arc_limit"]).all(), "arc_limit not held in the turn"
    assert np.abs(sp[turning, 1]).min() == pytest.approx(SOFT_LIMIT_DEG, abs=0.01)
    assert not (tel["flags"][tel["time_us"] < 1.5e6] & FLAGS["arc_limit"]).any()
    assert np.abs(sp).max() <= SOFT_LIMIT_DEG + 1e-3
    assert np.abs(np.degrees(a["truth"]["angle"])).max() < 135.0


def test_lockstep_on_qemu_repeats_bit_for_bit(tmp_path, qemu_target):
    scn = dataclasses.replace(load_scenario(SCENARIOS / "crab_steps.yaml"), duration_s=2.5)
    runs = [_run(scn, None, qemu_target)[0].record.arrays() for _ in range(2)]
    for table in ("telemetry", "truth"):
        for col, v in runs[0][table].items():
            other = runs[1][table][col]
            assert v.dtype == other.dtype and np.array_equal(v, other), (
                f"{table}.{col} differs between two identical QEMU runs")


def _request_status(link: MavLink):
    link.command_long(mav.MAV_CMD_REQUEST_MESSAGE, 55000.0)
    st = link.recv_match("PIVOT_STATUS", 3.0)
    assert st is not None, "no PIVOT_STATUS after MAV_CMD_REQUEST_MESSAGE"
    return st


def test_realtime_mode_and_param_storage_on_qemu(qemu_target):
    """Without the rig's boot configuration the image runs as on a board: it steps on
    SysTick at 200 Hz on its own. A PARAM_SET is saved (QEMU: RAM-backed slots) and a
    reload from storage gives it back."""
    with QemuProcess(image=qemu_target.binary, lockstep=False) as q:
        link = MavLink(q.mavlink_url)
        try:
            from pivotrig.io.can import PivotTcpBus

            bus = PivotTcpBus(channel=q.can_channel)
            try:
                boot = q.wait_ready(link)
                assert any(m.get_type() == "STATUSTEXT" and "realtime 200 Hz" in m.text
                           for m in boot), "no real-time boot banner"
                link.heartbeat()
                link.set_message_interval(mav.MAVLINK_MSG_ID_PIVOT_STATUS, -1)  # stream off
                ack = link.recv_match("COMMAND_ACK", 3.0, cond=lambda m: m.command ==
                                      mav.MAV_CMD_SET_MESSAGE_INTERVAL)
                assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
                end = time.monotonic() + 0.3
                while time.monotonic() < end:
                    link.poll(0.05)  # what was already on its way
                st0 = _request_status(link)
                w0 = time.monotonic()
                time.sleep(1.0)
                link.heartbeat()
                st1 = _request_status(link)
                wall = time.monotonic() - w0
                assert st1.tick > st0.tick
                dt_us = st1.time_usec - st0.time_usec
                # QEMU's virtual clock follows the host clock without -icount
                assert 0.5 * wall * 1e6 <= dt_us <= 1.5 * wall * 1e6 + 1e5, (
                    f"firmware clock advanced {dt_us} us in {wall:.2f} s of wall time")
                rate = (st1.tick - st0.tick) / (dt_us * 1e-6)
                assert rate == pytest.approx(200.0, rel=0.05), f"stepping at {rate:.1f} Hz"
                assert st1.flags & FLAGS["can_loss"], "no CAN frames, yet no can_loss flag"

                link.param_set("STEER_KP", 2.5)
                pv = link.recv_match("PARAM_VALUE", 3.0,
                                     cond=lambda m: m.param_id.rstrip("\x00") == "STEER_KP")
                assert pv is not None and pv.param_value == pytest.approx(2.5)
                link.command_long(mav.MAV_CMD_PREFLIGHT_STORAGE, 0.0)  # reload the stored set
                ack = link.recv_match("COMMAND_ACK", 3.0,
                                      cond=lambda m: m.command == mav.MAV_CMD_PREFLIGHT_STORAGE)
                assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, (
                    f"reload after a save: {ack and ack.result}")
                link.send(mav.MAVLink_param_request_read_message(1, 1, b"STEER_KP", -1))
                pv = link.recv_match("PARAM_VALUE", 3.0,
                                     cond=lambda m: m.param_id.rstrip("\x00") == "STEER_KP")
                assert pv is not None and pv.param_value == pytest.approx(2.5)
                st2 = _request_status(link)
                assert not st2.flags & FLAGS["param_fault"], "param_fault after a good save"
            finally:
                bus.shutdown()
        finally:
            link.close()


@pytest.mark.skipif(not fifo_permitted(), reason="SCHED_FIFO not permitted here")
def test_realtime_qemu_runs_every_thread_fifo_with_its_memory_locked(qemu_target):
    """QEMU in real time: every thread it has once the firmware runs (its vCPU thread
    among them, started after the rig connected) is SCHED_FIFO at the rig's priority,
    with the RLIMIT_RTTIME guard; its memory is locked where permitted, and not as a
    whole GiB of translation cache. A lockstep QEMU gets none of it."""
    with QemuProcess(image=qemu_target.binary, lockstep=False,
                     rt=RtConfig(priority=23)) as q:
        link = MavLink(q.mavlink_url)
        bus = PivotTcpBus(channel=q.can_channel)
        try:
            q.wait_ready(link)
            pid = q.proc.pid
            tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
            assert len(tids) >= 2, tids  # main loop + vCPU at least
            got = {t: (os.sched_getscheduler(t), os.sched_getparam(t).sched_priority)
                   for t in tids}
            assert set(got.values()) == {(os.SCHED_FIFO, 23)}, got
            soft, hard = resource.prlimit(pid, resource.RLIMIT_RTTIME)
            assert 0 < soft <= hard <= 1_000_000, (soft, hard)
            if can_lock_memory():
                status = Path(f"/proc/{pid}/status").read_text().splitlines()
                locked_kb = int(next(ln.split()[1] for ln in status if ln.startswith("VmLck:")))
                assert 0 < locked_kb < 512 * 1024, locked_kb
        finally:
            bus.shutdown()
            link.close()
    with QemuProcess(image=qemu_target.binary, lockstep=True) as q:
        assert os.sched_getscheduler(q.proc.pid) == os.SCHED_OTHER

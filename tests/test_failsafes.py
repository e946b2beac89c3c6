"""Failsafes in sim time (issue 7): when each engages (within its param plus one
control period), what every motor does meanwhile, and the recovery."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from pivotrig.errors import FirmwareError
from pivotrig.io.scenario import load_scenario
from pivotrig.protocol import FLAGS
from pivotrig.run.lockstep import run_scenario

pytestmark = pytest.mark.sitl
FAULTS = Path(__file__).resolve().parent.parent / "scenarios" / "faults"
PERIOD_S = 0.005


def _run(name: str, sitl_binary, tmp_path, **kw):
    scn = load_scenario(FAULTS / f"{name}.yaml")
    result, rep = run_scenario(scn, tmp_path / name, progress=False, binary=str(sitl_binary), **kw)
    return result, rep, result.record.arrays()


def _first(tel: dict, flag: str, after_s: float = 0.0) -> float:
    t = tel["time_us"] * 1e-6
    on = ((tel["flags"] & FLAGS[flag]) != 0) & (t >= after_s)
    assert on.any(), f"flag {flag} never raised after t={after_s} s"
    return float(t[np.argmax(on)])


def _engage_time_exact(a: dict, flag: str, after_s: float) -> float:
    """The fault scenarios send telemetry at the control rate (200 Hz): every
    step's flags are seen, so engagement is exact to one control period."""
    tel = a["telemetry"]
    assert np.all(np.diff(tel["time_us"]) == PERIOD_S * 1e6), "telemetry not at 200 Hz"
    return _first(tel, flag, after_s)


def test_link_loss_stops_drive_then_waits_for_throttle_zero(sitl_binary, tmp_path):
    _, rep, a = _run("link_loss", sitl_binary, tmp_path)
    tel, joy = a["telemetry"], a["joy"]
    t = tel["time_us"] * 1e-6
    last_sent = float(joy["time_us"][joy["time_us"] < 2.0e6][-1]) * 1e-6
    engaged = _engage_time_exact(a, "link_loss", 2.0)
    # FS_LINK_MS = 250 ms after the last MANUAL_CONTROL, plus at most one control period
    assert 0.250 <= engaged - last_sent <= 0.250 + PERIOD_S + 1e-9, (
        f"link loss engaged {engaged - last_sent:.3f} s after the last MANUAL_CONTROL")
    lost = (t >= engaged) & (t < 3.0)
    assert np.all(tel["drive"][lost] == 0.0), "drive must be zero while the link is lost"
    sp = tel["setpoint"][lost]
    assert np.ptp(sp, axis=0).max() < 1e-6, "pivots must hold their setpoints"
    # link back at 3.0 s with the stick still at 0.6: throttle wait, drive still zero
    waiting = (t > 3.05) & (t < 3.5)
    assert np.all(tel["flags"][waiting] & FLAGS["throttle_wait"])
    assert not np.any(tel["flags"][waiting] & FLAGS["link_loss"])
    assert np.all(tel["drive"][waiting] == 0.0)
    # sticks at zero from 3.5 s, forward again from 4.0 s: drive resumes
    resumed = t > 4.5
    assert not np.any(tel["flags"][resumed] & FLAGS["throttle_wait"])
    assert np.all(np.abs(tel["drive"][resumed]) > 0.5)
    assert rep["passed"], rep["expectations"]


def test_can_loss_zeroes_every_motor_and_recovers(sitl_binary, tmp_path):
    _, _, a = _run("can_loss", sitl_binary, tmp_path)
    tel, tr = a["telemetry"], a["truth"]
    t = tel["time_us"] * 1e-6
    engaged = _engage_time_exact(a, "can_loss", 1.0)
    # last pot frame at 1.995 s; FS_CAN_MS = 50 ms, plus at most one control period
    assert 1.995 + 0.050 <= engaged <= 1.995 + 0.050 + PERIOD_S + 1e-9, engaged
    lost = (t >= engaged) & (t < 2.5)
    assert np.all(tel["drive"][lost] == 0.0) and np.all(tel["steer"][lost] == 0.0)
    # the plant's motor controllers stop by themselves 100 ms after the last command
    od = a["odom"]
    ot = od["time_us"] * 1e-6
    v_late = np.abs(od["vx"][(ot > 2.3) & (ot < 2.5)])
    assert v_late.max() < 0.3, f"robot still at {v_late.max():.2f} m/s during CAN loss"
    assert not np.any(tel["flags"][t > 2.6] & FLAGS["can_loss"]), "CAN loss must clear"
    assert np.all(np.abs(tel["drive"][t > 3.0]) > 0.5), "drive must resume after CAN is back"
    assert np.abs(tr["angle"]).max() < np.radians(1.0)


def test_pot_fault_stops_that_pivot_and_drive_holds_others(sitl_binary, tmp_path):
    _, rep, a = _run("pot_open", sitl_binary, tmp_path)
    tel = a["telemetry"]
    t = tel["time_us"] * 1e-6
    engaged = _engage_time_exact(a, "pot_fault_2", 1.0)
    assert 2.0 <= engaged <= 2.0 + PERIOD_S + 1e-9, engaged
    faulted = (t >= engaged) & (t < 2.5)
    assert np.all(tel["drive"][faulted] == 0.0)
    assert np.all(tel["steer"][faulted][:, 1] == 0.0), "the faulted pivot must stop"
    # the stick turned left at 2.2 s: the other pivots hold straight ahead meanwhile
    assert np.abs(np.degrees(tel["setpoint"][faulted])).max() < 0.5
    # recovered: all follow the stick to +90 deg
    late = t > 3.3
    assert np.all(np.abs(np.degrees(tel["setpoint"][late]) - 90.0) < 0.1)
    assert np.all(np.abs(np.degrees(a["truth"]["angle"][a["truth"]["time_us"] > 3.3e6]) - 90) < 2)
    assert rep["passed"], rep["expectations"]


def test_pivot_stall_turns_that_motor_off_until_cleared(sitl_binary, tmp_path):
    _, _, a = _run("pivot_stall", sitl_binary, tmp_path)
    tel, st = a["telemetry"], a["statustext"]
    t = tel["time_us"] * 1e-6
    engaged = _engage_time_exact(a, "stall_3", 2.0)
    # jammed at 0 deg and pushed full (12 rad/s, KF_U_RATE): the commanded travel reaches
    # ARC_LIM_DEG + 3 = 133 deg = 2.321 rad after 38.7 steps, counted with the command
    # going out, so at step 38 (0.19 s), flagged from the next step: before STALL_MS 0.5 s
    assert 2.0 + 0.185 <= engaged <= 2.0 + 0.195 + PERIOD_S + 1e-9, engaged
    stalled = (t >= engaged) & (t < 4.5)
    assert np.all(tel["steer"][stalled][:, 2] == 0.0), "the stalled pivot's motor must be off"
    assert np.all(tel["drive"][stalled] == 0.0)
    assert any("pivot stall: wheel 3" in s for s in st["text"]), list(st["text"])
    cleared = t > 4.6
    assert not np.any(tel["flags"][cleared] & FLAGS["stall_3"])
    tr = a["truth"]
    end = tr["time_us"] > 5.5e6
    assert np.all(np.abs(np.degrees(tr["angle"][end][:, 2]) - 90.0) < 2.0), "pivot 3 resumes"


def test_firmware_kill_aborts_when_asked(sitl_binary, tmp_path):
    scn = load_scenario(FAULTS / "firmware_kill.yaml")
    with pytest.raises(FirmwareError, match=r"lost .*t=3\.000 s .*killed by signal 9"):
        run_scenario(scn, tmp_path / "o", progress=False, binary=str(sitl_binary),
                     on_firmware_loss="abort")
    assert not (tmp_path / "o").exists()


def test_firmware_kill_restart_goes_on_and_params_survive(sitl_binary, tmp_path):
    result, _, a = _run("firmware_kill", sitl_binary, tmp_path)  # the scenario says restart
    texts = list(a["statustext"]["text"])
    assert any("firmware lost at t=3.000 s" in s for s in texts), texts
    assert any("firmware rebooted" in s for s in texts), "step counter reset not detected"
    assert result.link_stats["firmware_restarts"] == 1
    tel = a["telemetry"]
    assert tel["time_us"][-1] == 5_000_000, "the run must go on to its end"
    assert result.params.get("STEER_KP") == pytest.approx(2.5), (
        f"STEER_KP after the restart: {result.params.get('STEER_KP')}")
    _no_motor_until_neutral(a, 3.0, 3.5, 3.8)


def _no_motor_until_neutral(a: dict, reset_s: float, neutral_s: float, held_s: float) -> None:
    """No lurch: after the reset at reset_s with the stick held, every steer and drive
    command is 0 and boot_wait is up until the stick comes back to neutral at
    neutral_s; held again from held_s, it drives."""
    tel, tr = a["telemetry"], a["truth"]
    t = tel["time_us"] * 1e-6
    back = np.flatnonzero(t > reset_s)[0]  # the restarted firmware's first telemetry
    waiting = (t >= t[back]) & (t < neutral_s)
    assert waiting.sum() > 10
    assert np.all(tel["flags"][waiting] & FLAGS["boot_wait"]), "boot_wait while the stick held"
    assert np.all(tel["drive"][waiting] == 0.0), "drive commanded before the stick was neutral"
    assert np.all(tel["steer"][waiting] == 0.0), "steer commanded before the stick was neutral"
    tt = tr["time_us"] * 1e-6
    still = (tt > reset_s + 0.15) & (tt < neutral_s)  # the motors' own 100 ms timeout first
    assert np.ptp(tr["angle"][still], axis=0).max() < np.radians(0.5), "a pivot moved"
    cleared = t > neutral_s + 0.02
    assert not np.any(tel["flags"][cleared] & FLAGS["boot_wait"])
    texts = list(a["statustext"]["text"])
    assert sum("sticks seen at neutral" in s for s in texts) == 2, texts  # boot, reset
    late = t > held_s + 0.4
    assert np.all(np.abs(tel["drive"][late]).max(axis=1) > 0.4), "driving again after neutral"


def test_boot_with_the_stick_held_moves_no_motor_until_neutral(sitl_binary, tmp_path):
    """Without the rig's neutral pre-roll the firmware sees the stick at 0.7 from its
    first MANUAL_CONTROL: nothing moves until it is neutral (3.5 s)."""
    scn = load_scenario(FAULTS / "firmware_kill.yaml")
    scn = dataclasses.replace(scn, events=[e for e in scn.events if e.kind != "fault"])
    result, _ = run_scenario(scn, None, progress=False, binary=str(sitl_binary),
                             neutral_at_start=False)
    tel = result.record.arrays()["telemetry"]
    t = tel["time_us"] * 1e-6
    waiting = t < 3.5
    assert np.all(tel["flags"][waiting] & FLAGS["boot_wait"])
    assert np.all(tel["drive"][waiting] == 0.0) and np.all(tel["steer"][waiting] == 0.0)
    assert np.all(np.abs(tel["drive"][t > 4.2]) > 0.4)


@pytest.mark.parametrize("name, reset_s, neutral_s, held_s", [
    ("brownout_crab", 2.0, 2.5, 2.8), ("brownout_tank", 1.5, 2.0, 2.2)])
def test_brownout_reloads_params_and_moves_no_motor_until_neutral(
        sitl_binary, tmp_path, name, reset_s, neutral_s, held_s):
    result, rep, a = _run(name, sitl_binary, tmp_path)  # no on_firmware_loss: goes on anyway
    assert result.link_stats["firmware_restarts"] == 1
    texts = list(a["statustext"]["text"])
    assert any(f"brownout at t={reset_s:.3f} s" in s for s in texts), texts
    assert a["telemetry"]["time_us"][-1] == round(scn_duration(name) * 1e6)
    assert result.params.get("STEER_KP") == pytest.approx(2.5), (
        f"STEER_KP after the brownout: {result.params.get('STEER_KP')} (not reloaded)")
    _no_motor_until_neutral(a, reset_s, neutral_s, held_s)
    ev = rep["metrics"]["faults"]["events"][0]
    assert ev["fault"] == "brownout" and ev["detected"], ev
    assert ev["latency_s"] <= 0.01 + 1e-9, ev
    assert rep["passed"], rep["expectations"]


def scn_duration(name: str) -> float:
    return load_scenario(FAULTS / f"{name}.yaml").duration_s

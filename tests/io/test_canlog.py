"""--can-log FILE: every CAN frame of a run, replay or real-time SITL, both ways, in firmware
time, through python-can's Logger; read back with python-can's LogReader and decoded with
cantools and protocol/pivot.dbc, the pot counts and motor commands are the run's (its bag)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from pivotrig.io.bag_read import read_run_topics
from pivotrig.io.session import write_tlog
from pivotrig.protocol import K_C, mav

REPO = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.sitl


Frames = dict[tuple[str, bool], dict[int, dict[str, float]]]
DB = cantools.database.load_file(str(REPO / "protocol" / "pivot.dbc"))


def _read_log(log: Path) -> Frames:
    """{(message name, is_rx): {t_us: decoded signals}} of a CAN log, by LogReader."""
    frames: Frames = {}
    for msg in can.LogReader(str(log)):
        name = DB.get_message_by_frame_id(msg.arbitration_id).name
        t_us = round(msg.timestamp * 1e6)
        # python-can's CSV format has no direction column: there, judge by the id
        rx = msg.is_rx if log.suffix != ".csv" else name in ("STEER_CMD", "DRIVE_CMD")
        frames.setdefault((name, rx), {})[t_us] = DB.decode_message(
            msg.arbitration_id, bytes(msg.data))
    return frames


def _check_log_is_the_run(frames: Frames, out: Path, duration_s: float) -> None:
    """A lockstep log: every tick's frames both ways at the tick's firmware time; the pots
    sent are the plant's truth in the bag, the drive commands the bag's /drive/command."""
    # the rig sends pots and ticks (Tx), the firmware answers with commands (Rx), every tick
    ticks = frames[("SIM_TICK", False)]
    assert set(frames) == {("SIM_TICK", False), ("POT_FEEDBACK", False),
                           ("STEER_CMD", True), ("DRIVE_CMD", True)}, set(frames)
    assert all(ticks[t]["SIM_TIME_US"] == t for t in ticks), "stamps are not firmware time"
    period = min(b - a for a, b in zip(sorted(ticks), sorted(ticks)[1:], strict=False))
    assert len(ticks) == round(duration_s * 1e6 / period) + 1
    for key in (("POT_FEEDBACK", False), ("STEER_CMD", True), ("DRIVE_CMD", True)):
        assert set(frames[key]) == set(ticks), key

    topics = read_run_topics(out)
    t_truth, truth_rad = topics["/pivot/truth"]
    pots = frames[("POT_FEEDBACK", False)]
    for t_s, angles in zip(t_truth, truth_rad, strict=True):
        sent = pots[round(t_s * 1e6)]
        for k in range(4):  # c = 512 - K_C * angle, no noise or offset in this plant
            assert abs(sent[f"POT_{k + 1}"] - (512 - K_C * angles[k])) <= 0.5 + 1e-6
    t_cmd, drive = topics["/drive/command"]
    drives = frames[("DRIVE_CMD", True)]
    assert len(t_cmd) > 50 and np.abs(drive).max() > 0.1
    for t_s, row in zip(t_cmd, drive, strict=True):
        got = drives[round(t_s * 1e6)]
        for k in range(4):  # the frame carries int16 / 32767, telemetry the float
            assert abs(got[f"DRIVE_{k + 1}"] - row[k]) <= 1.0 / 32767 + 1e-9, (t_s, k)


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log", ".csv"])
def test_can_log_reads_back_as_the_run(tmp_path: Path, sitl_binary: Path, suffix: str,
                                       step_scenario) -> None:
    scn = step_scenario("canlog", 2.0, 100)
    log, out = tmp_path / f"run{suffix}", tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "pivotrig.cli", "run", str(scn), "--out",
                        str(out), "--firmware", str(sitl_binary), "--no-progress",
                        "--can-log", str(log)], capture_output=True, text=True, timeout=120,
                       check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    _check_log_is_the_run(_read_log(log), out, 2.0)


def test_can_log_of_a_replay_reads_back_as_the_replay(tmp_path: Path, sitl_binary: Path) -> None:
    session = tmp_path / "drive.tlog"  # a ground station's 1.5 s: ahead, then hard left
    write_tlog(session, [(1_000_000 + i * 40_000, mav.MAVLink_manual_control_message(
        1, 600 if i < 12 else 0, 0 if i < 12 else -600, 0, 0, 0)) for i in range(38)])
    log, out = tmp_path / "replay.asc", tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "pivotrig.cli", "replay", str(session), "--out",
                        str(out), "--firmware", str(sitl_binary), "--no-progress",
                        "--can-log", str(log)], capture_output=True, text=True, timeout=120,
                       check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    _check_log_is_the_run(_read_log(log), out, 37 * 0.04)


def test_can_log_of_realtime_sitl_has_both_ways_in_plant_time(tmp_path: Path,
                                                              sitl_binary: Path) -> None:
    """`pivotrig sitl --can-log` (the plant of sitl and record): pots out at the physics
    rate, the firmware's commands in, stamped from 0 in the plant's time."""
    log = tmp_path / "sitl.log"
    r = subprocess.run([sys.executable, "-m", "pivotrig.cli", "sitl", "--mavlink-port", "0",
                        "--duration", "1", "--no-rt", "--firmware", str(sitl_binary),
                        "--can-log", str(log)], capture_output=True, text=True, timeout=60,
                       check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    frames = _read_log(log)
    assert set(frames) == {("POT_FEEDBACK", False), ("STEER_CMD", True), ("DRIVE_CMD", True)}
    pots = sorted(frames[("POT_FEEDBACK", False)])
    assert pots[0] == 0 and len(pots) == 1000, (pots[:3], len(pots))
    assert all(b - a == 1000 for a, b in zip(pots, pots[1:], strict=False))
    assert all(v[f"POT_{k}"] == 512 for v in frames[("POT_FEEDBACK", False)].values()
               for k in range(1, 5)), "a plant at rest sends the centre count"
    for key in (("STEER_CMD", True), ("DRIVE_CMD", True)):
        stamps = sorted(frames[key])
        assert len(stamps) > 50 and stamps[0] >= 0 and stamps[-1] <= pots[-1], key


def test_unknown_suffix_is_a_clear_error(tmp_path: Path, step_scenario) -> None:
    scn = step_scenario("canlog", 2.0, 100)
    r = subprocess.run([sys.executable, "-m", "pivotrig.cli", "run", str(scn), "--out",
                        str(tmp_path / "out"), "--can-log", str(tmp_path / "x.nope")],
                       capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 2 and "--can-log" in r.stderr and "x.nope" in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()

"""--can-log FILE: every CAN frame of a lockstep run, both ways, in firmware time, through
python-can's Logger; read back with python-can's LogReader and decoded with cantools and
protocol/pivot.dbc, the pot counts and motor commands are the run's (its bag)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from pivotrig.io.bag_read import read_run_topics
from pivotrig.protocol import K_C

REPO = Path(__file__).resolve().parents[2]


SCENARIO = """\
name: canlog
duration_s: 2.0
firmware: {mode: crab, orientation: 1, lft: 1, steering: table, telemetry_hz: 100}
plant: {seed: 1, pot_noise_counts: 0.0}
joystick:
  - {t_s: 0.0, x: 0.0, y: 0.6}
  - {t_s: 0.5, x: 0.0, y: 0.6}
  - {t_s: 0.5, x: -0.6, y: 0.0}
"""

pytestmark = pytest.mark.sitl


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log", ".csv"])
def test_can_log_reads_back_as_the_run(tmp_path: Path, sitl_binary: Path, suffix: str) -> None:
    scn = tmp_path / "canlog.yaml"
    scn.write_text(SCENARIO)
    log, out = tmp_path / f"run{suffix}", tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "pivotrig.cli", "run", str(scn), "--out",
                        str(out), "--firmware", str(sitl_binary), "--no-progress",
                        "--can-log", str(log)], capture_output=True, text=True, timeout=120,
                       check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    db = cantools.database.load_file(str(REPO / "protocol" / "pivot.dbc"))
    frames: dict[tuple[str, bool], dict[int, dict[str, float]]] = {}
    for msg in can.LogReader(str(log)):
        name = db.get_message_by_frame_id(msg.arbitration_id).name
        t_us = round(msg.timestamp * 1e6)
        # python-can's CSV format has no direction column: there, judge by the id
        rx = msg.is_rx if suffix != ".csv" else name in ("STEER_CMD", "DRIVE_CMD")
        frames.setdefault((name, rx), {})[t_us] = db.decode_message(
            msg.arbitration_id, bytes(msg.data))
    # the rig sends pots and ticks (Tx), the firmware answers with commands (Rx), every tick
    ticks = frames[("SIM_TICK", False)]
    assert set(frames) == {("SIM_TICK", False), ("POT_FEEDBACK", False),
                           ("STEER_CMD", True), ("DRIVE_CMD", True)}, set(frames)
    assert all(ticks[t]["SIM_TIME_US"] == t for t in ticks), "stamps are not firmware time"
    period = min(b - a for a, b in zip(sorted(ticks), sorted(ticks)[1:], strict=False))
    assert len(ticks) == round(2.0 * 1e6 / period) + 1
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
    assert len(t_cmd) > 100 and np.abs(drive).max() > 0.1
    for t_s, row in zip(t_cmd, drive, strict=True):
        got = drives[round(t_s * 1e6)]
        for k in range(4):  # the frame carries int16 / 32767, telemetry the float
            assert abs(got[f"DRIVE_{k + 1}"] - row[k]) <= 1.0 / 32767 + 1e-9, (t_s, k)


def test_unknown_suffix_is_a_clear_error(tmp_path: Path) -> None:
    scn = tmp_path / "canlog.yaml"
    scn.write_text(SCENARIO)
    r = subprocess.run([sys.executable, "-m", "pivotrig.cli", "run", str(scn), "--out",
                        str(tmp_path / "out"), "--can-log", str(tmp_path / "x.nope")],
                       capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 2 and "--can-log" in r.stderr and "x.nope" in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()

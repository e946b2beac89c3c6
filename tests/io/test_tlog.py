"""run.tlog: every MAVLink frame of a run, both ways, as MAVProxy writes a tlog; pymavlink's
own mavlogdump.py decodes it with ``--dialect pivot`` (the dialect the build installs into
the venv's pymavlink), and what it prints is the run's bag."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from pivotrig.io.bag_read import read_bag
from pivotrig.io.session import load_session
from pivotrig.io.tlog import tlog_frame, write_frames

MAVLOGDUMP = Path(sys.executable).parent / "mavlogdump.py"


def _dump(tlog: Path, types: str) -> list[str]:
    r = subprocess.run([sys.executable, str(MAVLOGDUMP), "--dialect", "pivot", "--types", types,
                        str(tlog)], capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    return [ln for ln in r.stdout.splitlines() if ln.strip()]


def test_tlog_frame_is_a_big_endian_microsecond_stamp_and_the_packet(tmp_path: Path) -> None:
    assert tlog_frame(0x0102030405060708, b"\xfd\x01") == bytes(range(1, 9)) + b"\xfd\x01"
    assert write_frames(tmp_path / "x.tlog", [(5, b"a"), (6, b"bc")]) == 2
    assert (tmp_path / "x.tlog").read_bytes() == (b"\0" * 7 + b"\x05a" + b"\0" * 7 + b"\x06bc")


@pytest.mark.sitl
def test_run_tlog_opens_in_mavlogdump_with_the_pivot_dialect(tmp_path: Path, sitl_binary: Path,
                                                             step_scenario) -> None:
    scn = step_scenario("tlog", 1.5, 50)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "pivotrig.cli", "run", str(scn), "--out", str(out),
                        "--firmware", str(sitl_binary), "--no-progress"],
                       capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    tlog = out / "run.tlog"
    bag = read_bag(out / "bag")

    # the firmware's side: one PIVOT_STATUS per telemetry sample in the bag, same times
    status = _dump(tlog, "PIVOT_STATUS")
    assert status and all("PIVOT_STATUS {" in ln for ln in status), status[:3]
    got_us = [int(re.search(r"time_usec : (\d+)", ln).group(1)) for ln in status]  # type: ignore[union-attr]
    bag_us = [t // 1000 for t, _ in bag["/pivot/setpoint"]]
    assert got_us == bag_us
    # the rig's side: every MANUAL_CONTROL it sent: first the neutral one before t = 0 (the
    # driver station enabling the robot: the firmware's boot wait), then /joy's samples
    joy = _dump(tlog, "MANUAL_CONTROL")
    assert len(joy) == len(bag["/joy"]) + 1 > 11
    axes = [re.search(r"x : (-?\d+), y : (-?\d+)", ln) for ln in joy[:2]]
    assert all(axes), joy[:2]
    assert [(int(m.group(1)), int(m.group(2))) for m in axes] == [(0, 0), (600, 0)], joy[:2]
    # stamped in firmware time: the rig's own session reader replays it as the run's /joy
    session = load_session(tlog)
    assert len(session.t_us) == len(bag["/joy"]) + 1 and session.t_us[0] == 0
    assert list(session.t_us[1:]) == [t // 1000 - bag["/joy"][0][0] // 1000 for t, _ in bag["/joy"]]

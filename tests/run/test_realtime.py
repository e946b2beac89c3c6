"""Bench mode without a bench (issue 9): the real-time path against pivot-sitl
--realtime. The same scenarios pass the same tracking and arc checks as in
lockstep, with time tolerances widened only by the measured lateness; an
interrupted run leaves the robot stopped and no process behind; bad links are
one-line errors naming the URL; a profile mismatch stops before anything moves."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from pivotrig.io.mavlink import MavLink
from pivotrig.io.scenario import load_scenario
from pivotrig.protocol import FLAGS
from pivotrig.run.realtime import run_scenario_realtime
from pivotrig.run.sitl import SitlProcess
from pivotrig.run.targets import FirmwareTarget

pytestmark = [pytest.mark.sitl, pytest.mark.realtime]
REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / "scenarios"
CLI = [sys.executable, "-m", "pivotrig.cli"]


@pytest.mark.parametrize("name", ["crab_steps", "snake_x"])
def test_realtime_sitl_passes_the_lockstep_checks(name, tmp_path, sitl_binary):
    scn = load_scenario(SCENARIOS / f"{name}.yaml")
    # A shared machine can stall the plant now and then: the rig then marks the run
    # "timing invalid" (that is its job, tested below). The checks are judged on a run
    # with valid timing; up to two re-runs get one, and the invalid ones are reported.
    invalid = []
    for attempt in range(3):
        target = FirmwareTarget(scn.firmware.rate_hz, binary=str(sitl_binary), lockstep=False)
        out = tmp_path / f"{name}-{attempt}"
        _, rep = run_scenario_realtime(scn, out, target, progress=False)
        timing = rep["timing"]
        assert timing["ticks"] >= scn.duration_s * 1000
        if timing["valid"]:
            break
        assert rep["verdict"] == "timing invalid", rep["verdict"]
        invalid.append(timing)
    if invalid:
        print(f"{name}: {len(invalid)} run(s) timing invalid before a valid one: {invalid}")
    assert timing["valid"], f"timing invalid on this machine, 3 runs: {invalid}"
    failed = [e for e in rep["expectations"] if not e["passed"]]
    assert not failed, failed
    assert rep["verdict"] == "pass"
    assert (out / "bag").is_dir() and (out / "report.png").exists()


def test_interrupted_run_leaves_robot_stopped_and_firmware_reports_link_loss(tmp_path,
                                                                             sitl_binary):
    """Stop the rig mid-run: it sends neutral sticks, the firmware's link-loss
    failsafe then engages (watched by a second ground station)."""
    scn = load_scenario(SCENARIOS / "crab_steps.yaml")
    target = FirmwareTarget(scn.firmware.rate_hz, binary=str(sitl_binary), lockstep=False)
    real_stop = target.stop
    target.stop = lambda: None  # keep the firmware up after the run to watch it
    stop = threading.Event()
    threading.Timer(1.5, stop.set).start()
    try:
        _, rep = run_scenario_realtime(scn, tmp_path / "o", target, progress=False,
                                       stop_event=stop)
        assert rep["verdict"] == "interrupted"
        watcher = MavLink(target.proc.mavlink_url)
        try:
            watcher.heartbeat()
            deadline = time.monotonic() + 3.0
            lost = None
            while time.monotonic() < deadline and lost is None:
                for m in watcher.poll(0.05):
                    if m.get_type() == "PIVOT_STATUS" and m.flags & FLAGS["link_loss"]:
                        lost = m
            assert lost is not None, "the firmware never reported link loss"
            assert all(d == 0.0 for d in lost.drive_cmd), lost.drive_cmd
        finally:
            watcher.close()
    finally:
        real_stop()
    assert target.proc.exit_status() is not None, "pivot-sitl left running"


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(c) for c in text.split()]


def test_ctrl_c_on_the_cli_stops_everything(tmp_path, sitl_binary):
    p = subprocess.Popen(CLI + ["run", str(SCENARIOS / "crab_steps.yaml"), "--realtime",
                                "--out", str(tmp_path / "o"), "--firmware", str(sitl_binary),
                                "--no-progress"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        kids: list[int] = []
        deadline = time.monotonic() + 10
        while not kids and time.monotonic() < deadline:
            time.sleep(0.2)
            kids = _children(p.pid)
        assert kids, "pivot-sitl did not start"
        time.sleep(1.5)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, (p.returncode, out, err)
    assert "interrupted" in out
    for k in kids:
        assert not Path(f"/proc/{k}").exists() or \
            Path(f"/proc/{k}/status").read_text().find("State:\tZ") >= 0, f"process {k} left"


def test_unreachable_mavlink_is_one_line_naming_the_url(tmp_path):
    r = subprocess.run(CLI + ["run", str(SCENARIOS / "crab_steps.yaml"), "--target", "board",
                              "--mavlink", "tcp:127.0.0.1:1", "--can", "pivot_tcp:127.0.0.1:1",
                              "--yes", "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "tcp:127.0.0.1:1" in lines[0], r.stderr


def test_missing_can_adapter_is_one_line_naming_it(tmp_path, sitl_binary):
    with SitlProcess(binary=sitl_binary, lockstep=False) as s:
        r = subprocess.run(CLI + ["run", str(SCENARIOS / "crab_steps.yaml"), "--target",
                                  "board", "--mavlink", s.mavlink_url, "--can",
                                  "socketcan:pivotrig_nope0@500000", "--yes",
                                  "--out", str(tmp_path / "o")],
                           capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "socketcan:pivotrig_nope0" in lines[0], r.stderr


@pytest.mark.parametrize("profile,why", [
    ("firmware_version: '9.9.9'\n", "firmware version mismatch: the board reports 0.1.0"),
    ("geometry: {wheel_base_in: 20.0}\n", "geometry mismatch: GEO_BASE_IN is 14"),
])
def test_profile_mismatch_stops_before_anything_moves(tmp_path, sitl_binary, profile, why):
    with SitlProcess(binary=sitl_binary, lockstep=False) as s:
        watcher = MavLink(s.mavlink_url)
        prof = tmp_path / "bench.yaml"
        prof.write_text(f"mavlink: {s.mavlink_url}\ncan: pivot_tcp:{s.can_channel}\n" + profile)
        try:
            r = subprocess.run(CLI + ["run", str(SCENARIOS / "crab_steps.yaml"), "--target",
                                      "board", "--profile", str(prof), "--yes",
                                      "--out", str(tmp_path / "o")],
                               capture_output=True, text=True, timeout=60, check=False)
            assert r.returncode == 2 and why in r.stderr, r.stderr
            assert "nothing was moved" in r.stderr
            # nothing moved: drive zero and pivots held straight the whole time (the rig
            # only sent neutral sticks, on its way out)
            seen = [m for m in watcher.poll(0.3) + watcher.poll(0.1)
                    if m.get_type() == "PIVOT_STATUS"]
            assert seen
            assert all(max(map(abs, m.drive_cmd)) == 0.0 for m in seen)
            assert all(max(map(abs, m.setpoint_rad)) == 0.0 for m in seen)
        finally:
            watcher.close()
    assert not (tmp_path / "o").exists()


def test_matching_profile_runs(tmp_path, sitl_binary):
    with SitlProcess(binary=sitl_binary, lockstep=False) as s:
        prof = tmp_path / "bench.yaml"
        prof.write_text(f"mavlink: {s.mavlink_url}\ncan: pivot_tcp:{s.can_channel}\n"
                        "firmware_version: '0.1.0'\ngeometry: {wheel_base_in: 14, track_in: 10}\n")
        scn = tmp_path / "short.yaml"
        scn.write_text("name: short\nduration_s: 1.5\nfirmware: {mode: crab}\n"
                       "joystick: [{t_s: 0, x: 0, y: 0.5}]\n")
        r = subprocess.run(CLI + ["run", str(scn), "--target", "board", "--profile", str(prof),
                                  "--yes", "--out", str(tmp_path / "o"), "--no-progress"],
                           capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode in (0, 3), r.stdout + r.stderr  # 3: timing invalid on a busy machine
    import json

    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["preflight"] == ["firmware 0.1.0", "GEO_BASE_IN 14 in", "GEO_TRACK_IN 10 in"]


def test_board_run_asks_first_without_yes(tmp_path):
    r = subprocess.run(CLI + ["run", str(SCENARIOS / "crab_steps.yaml"), "--target", "board",
                              "--mavlink", "tcp:127.0.0.1:1", "--can", "pivot_tcp:127.0.0.1:1",
                              "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL,
                       check=False)
    assert r.returncode == 2
    assert "WILL move" in r.stdout and "--yes" in r.stderr


if os.environ.get("PIVOTRIG_NO_REALTIME"):
    pytestmark.append(pytest.mark.skip(reason="PIVOTRIG_NO_REALTIME set"))

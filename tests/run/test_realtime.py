"""Bench mode without a bench (issue 9): the real-time path against pivot-sitl
--realtime. The same scenarios pass the same tracking and arc checks as in
lockstep, with time tolerances widened only by the measured lateness; an
interrupted run leaves the robot stopped and no process behind; bad links are
one-line errors naming the URL; a profile mismatch stops before anything moves."""

from __future__ import annotations

import json
import os
import resource
import shutil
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
from pivotrig.run import rtsched
from pivotrig.run.realtime import run_scenario_realtime
from pivotrig.run.rtsched import DEFAULT_PRIORITY, busy_load, fifo_permitted
from pivotrig.run.sitl import SitlProcess
from pivotrig.run.targets import FirmwareTarget

pytestmark = [pytest.mark.sitl, pytest.mark.realtime]
REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / "scenarios"
CLI = [sys.executable, "-m", "pivotrig.cli"]


needs_rt = pytest.mark.skipif(not fifo_permitted(), reason="SCHED_FIFO not permitted here: "
                              "grant it as `pivotrig run --realtime` says (setcap/limits.d)")


@needs_rt
@pytest.mark.parametrize("name", ["crab_steps", "snake_x"])
def test_realtime_sitl_passes_the_lockstep_checks_on_a_busy_machine(name, tmp_path, sitl_binary):
    """Every core kept busy by ordinary (normal-priority) loops, as on a bench laptop or a
    shared CI runner: the rig's own SCHED_FIFO keeps the ticks on time, so the run is
    valid (p99 lateness <= 1 ms) and passes the same checks as in lockstep, first time."""
    scn = load_scenario(SCENARIOS / f"{name}.yaml")
    target = FirmwareTarget(scn.firmware.rate_hz, binary=str(sitl_binary), lockstep=False)
    out = tmp_path / name
    with busy_load(max_s=120) as pids:
        assert all(os.sched_getscheduler(p) == os.SCHED_OTHER for p in pids)
        _, rep = run_scenario_realtime(scn, out, target, progress=False)
    timing = rep["timing"]
    assert timing["ticks"] >= scn.duration_s * 1000
    sched = timing["sched"]
    assert sched["policy"] == "SCHED_FIFO" and sched["priority"] == DEFAULT_PRIORITY, sched
    assert sched["firmware"] == {"policy": "SCHED_FIFO", "priority": DEFAULT_PRIORITY,
                                 "memory_locked": True}, sched
    assert sched["refused"] == [] and sched["memory_locked"] is True, sched
    assert timing["valid"] and timing["p99_us"] <= 1000, timing
    failed = [e for e in rep["expectations"] if not e["passed"]]
    assert not failed, failed
    assert rep["verdict"] == "pass"
    assert (out / "bag").is_dir() and (out / "report.png").exists()
    # the rig's thread is back at normal priority, its memory unlocked
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert "VmLck:\t       0 kB" in Path("/proc/self/status").read_text()


SHORT = """name: short
duration_s: 1.5
firmware: {mode: crab}
joystick:
  - {t_s: 0, x: 0, y: 0, r: 0}
  - {t_s: 0.5, x: 0.5, y: 0, r: 0}
"""


def _short_run(tmp_path: Path, *flags: str, prefix: tuple[str, ...] = ()) -> tuple:
    scn = tmp_path / "short.yaml"
    scn.write_text(SHORT)
    out = tmp_path / "o"
    r = subprocess.run([*prefix, *CLI, "run", str(scn), "--realtime", "--no-progress",
                        "--out", str(out), *flags], capture_output=True, text=True,
                       timeout=120, check=False)
    rep = json.loads((out / "report.json").read_text()) if (out / "report.json").exists() else {}
    return r, rep


@needs_rt
def test_realtime_run_reports_what_it_was_granted(tmp_path, sitl_binary):
    r, rep = _short_run(tmp_path, "--firmware", str(sitl_binary), "--rt-priority", "31")
    assert r.returncode in (0, 1, 3), r.stderr
    sched = rep["timing"]["sched"]
    assert (sched["policy"], sched["priority"], sched["memory_locked"]) == ("SCHED_FIFO", 31,
                                                                             True), sched
    assert sched["firmware"] == {"policy": "SCHED_FIFO", "priority": 31, "memory_locked": True}
    assert ("sched: SCHED_FIFO 31, memory locked; firmware SCHED_FIFO 31, memory locked"
            in r.stdout), r.stdout
    assert "refused" not in r.stderr


@pytest.mark.skipif(os.geteuid() != 0 or not shutil.which("setpriv"),
                    reason="drops CAP_SYS_NICE and CAP_IPC_LOCK with setpriv (root)")
def test_refused_real_time_goes_on_and_says_how_to_grant_it(tmp_path, sitl_binary):
    r, rep = _short_run(tmp_path, "--firmware", str(sitl_binary),
                        prefix=("setpriv", "--bounding-set=-sys_nice,-ipc_lock"))
    assert r.returncode in (0, 1, 3), r.stderr  # the run went on to a report
    sched = rep["timing"]["sched"]
    assert sched["policy"] == "SCHED_OTHER" and sched["memory_locked"] is False, sched
    assert sched["requested"] is True and sched["firmware"]["policy"] == "SCHED_OTHER"
    said = [ln for ln in r.stderr.splitlines() if "real time" in ln]
    assert len(said) == 1, r.stderr
    for what in ("SCHED_FIFO 20", "mlockall", "the firmware", "setcap", "limits.d", "--no-rt"):
        assert what in said[0], (what, said[0])
    assert "normal priority (SCHED_FIFO refused)" in r.stdout


def test_no_rt_asks_for_nothing(tmp_path, sitl_binary):
    r, rep = _short_run(tmp_path, "--firmware", str(sitl_binary), "--no-rt")
    assert r.returncode in (0, 1, 3), r.stderr
    sched = rep["timing"]["sched"]
    assert sched["requested"] is False and sched["policy"] == "SCHED_OTHER", sched
    assert sched["firmware"]["policy"] == "SCHED_OTHER"
    assert "refused" not in r.stderr and "sched: normal priority (--no-rt)" in r.stdout


@needs_rt
def test_firmware_runs_fifo_with_the_rttime_guard(sitl_binary):
    """pivot-sitl --realtime gets SCHED_FIFO and RLIMIT_RTTIME (a runaway gets SIGXCPU,
    then SIGKILL, instead of freezing the machine); a lockstep one gets neither."""
    with SitlProcess(binary=sitl_binary, lockstep=False) as s:
        assert os.sched_getscheduler(s.proc.pid) == os.SCHED_FIFO
        soft, hard = resource.prlimit(s.proc.pid, resource.RLIMIT_RTTIME)
        assert 0 < soft <= hard <= 1_000_000, (soft, hard)
    with SitlProcess(binary=sitl_binary, lockstep=True) as s:
        assert os.sched_getscheduler(s.proc.pid) == os.SCHED_OTHER


def test_a_loop_far_behind_still_sleeps_before_every_tick(monkeypatch):
    """The other guard: a SCHED_FIFO loop that can no longer keep up never spins; one a
    few ticks behind catches up without giving the CPU (and the GIL) away."""
    slept: list[float] = []
    monkeypatch.setattr(rtsched.time, "sleep", slept.append)
    pacer = rtsched.Pacer(0.001)
    pacer.t0 -= 0.003  # three ticks behind: catch up
    assert [pacer.wait(n)[1] >= 1000 for n in range(2)] == [True, True] and slept == []
    pacer.t0 -= 1.0  # a second behind: a runaway
    lateness = [pacer.wait(n)[1] for n in range(5)]
    assert slept == [rtsched.MIN_YIELD_S] * 5 and rtsched.MIN_YIELD_S > 0
    assert all(late >= 990_000 for late in lateness), lateness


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


def _comm(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return ""


def test_ctrl_c_on_the_cli_stops_everything(tmp_path, sitl_binary):
    p = subprocess.Popen(CLI + ["run", str(SCENARIOS / "crab_steps.yaml"), "--realtime",
                                "--out", str(tmp_path / "o"), "--firmware", str(sitl_binary),
                                "--no-progress"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        kids: list[int] = []
        deadline = time.monotonic() + 10
        # the report worker (a child too) starts first: wait for pivot-sitl itself
        while not any(_comm(k) == "pivot-sitl" for k in kids) and time.monotonic() < deadline:
            time.sleep(0.2)
            kids = _children(p.pid)
        assert any(_comm(k) == "pivot-sitl" for k in kids), "pivot-sitl did not start"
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

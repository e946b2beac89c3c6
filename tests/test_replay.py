"""Replay in lockstep: bit for bit for a rig bag, regressions against a baseline, the CLI,
no half-written output, recording a ground station's session, the pytest plugin."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pivotrig import cli
from pivotrig.driver_model import Sample, write_session_tlog
from pivotrig.errors import BagError, FirmwareError
from pivotrig.io.scenario import parse_scenario
from pivotrig.replay import ReplayOptions, replay
from pivotrig.report.compare import compare_runs
from pivotrig.run.lockstep import run_scenario

pytestmark = pytest.mark.sitl

SCENARIO = {
    "name": "replay_src",
    "duration_s": 4.0,
    "firmware": {"mode": "crab", "orientation": 1, "lft": 1, "steering": "table"},
    "plant": {"seed": 3, "pot_noise_counts": 1.0},
    "joystick": [{"t_s": 0.0, "x": 0.0, "y": 0.6}, {"t_s": 1.0, "x": 0.0, "y": 0.6},
                 {"t_s": 1.0, "x": -0.6, "y": 0.0}, {"t_s": 2.5, "x": 0.4, "y": 0.4, "r": 0.5}],
    "events": [{"t_s": 2.0, "mode": "swerve"}],
}


def _messages(bag_dir: Path) -> list[tuple[str, int, bytes]]:
    from rosbags.rosbag2 import Reader

    with Reader(bag_dir) as r:
        return [(c.topic, t, bytes(raw)) for c, t, raw in r.messages()]


@pytest.fixture(scope="module")
def original(tmp_path_factory: pytest.TempPathFactory, sitl_binary: Path) -> Path:
    out = tmp_path_factory.mktemp("orig") / "run"
    scn = parse_scenario(SCENARIO, "replay_src.yaml")
    run_scenario(scn, out, progress=False, binary=str(sitl_binary))
    return out


def test_rig_bag_replays_bit_for_bit(original: Path, tmp_path: Path, sitl_binary: Path) -> None:
    res = replay(original, tmp_path / "r",
                 ReplayOptions(baseline=original, binary=str(sitl_binary)))
    a, b = _messages(original / "bag"), _messages(tmp_path / "r" / "bag")
    assert len(a) > 1000
    assert a == b  # every topic, stamp and byte
    assert res.comparison["verdict"] == "PASS" and not res.comparison["failures"]
    assert res.report["replay"]["start_mode"] == "crab"
    for f in ("bag", "report.json", "report.png", "report.html", "compare.json"):
        assert (tmp_path / "r" / f).exists(), f
    assert not (tmp_path / "r" / "compare.png").exists()  # nothing differs: nothing to show


def test_changed_param_is_a_regression_naming_wheel_and_time(original: Path, tmp_path: Path,
                                                             sitl_binary: Path) -> None:
    res = replay(original, tmp_path / "r", ReplayOptions(baseline=original, binary=str(sitl_binary),
                                                       params={"STEER_KP": 0.5}))
    cmp = res.comparison
    assert res.regression and cmp["verdict"] == "REGRESSION"
    truth = [f for f in cmp["failures"] if f["topic"] == "/pivot/truth"]
    assert truth, cmp["failures"]
    f = truth[0]
    assert f["channel"] in "1234" and 0.0 < f["t_s"] < 4.0
    assert abs(f["measured"] - f["expected"]) > 0.5
    assert f"wheel {f['channel']} /pivot/truth: diverges at t={f['t_s']:.3f} s" in f["detail"]
    # crab setpoints do not depend on the pivot PID gain (swerve's arc choice from t=2 s may)
    assert not [x for x in cmp["failures"] if x["topic"] == "/pivot/setpoint" and x["t_s"] < 2.0]
    assert (tmp_path / "r" / "compare.png").stat().st_size > 10_000
    html = (tmp_path / "r" / "report.html").read_text()
    assert "REGRESSION" in html and "compare.png" in html
    again = compare_runs(original, tmp_path / "r")
    assert again["failures"][0]["detail"] == cmp["failures"][0]["detail"]


def test_different_mode_is_a_regression(tmp_path: Path, sitl_binary: Path) -> None:
    samples = [Sample(i * 20_000, 0.3, 0.5, 0.6 if i > 50 else 0.0) for i in range(150)]
    write_session_tlog(tmp_path / "s.tlog", samples)  # no DO_SET_MODE: --mode decides
    base = replay(tmp_path / "s.tlog", tmp_path / "base",
                  ReplayOptions(mode="crab", binary=str(sitl_binary)))
    assert base.report["replay"]["start_mode"] == "crab"
    same = replay(tmp_path / "s.tlog", tmp_path / "same", ReplayOptions(
        baseline=tmp_path / "base", mode="crab", binary=str(sitl_binary)))
    assert same.comparison["passed"]
    other = replay(tmp_path / "s.tlog", tmp_path / "other", ReplayOptions(
        baseline=tmp_path / "base", mode="swerve", binary=str(sitl_binary)))
    assert not other.comparison["passed"]
    first = other.comparison["failures"][0]
    assert first["t_s"] >= 1.0  # identical until the rotate axis moves at t = 1.02 s
    assert first["channel"] in "1234"


def test_cli_exit_codes(original: Path, tmp_path: Path, sitl_binary: Path,
                        capsys: pytest.CaptureFixture[str]) -> None:
    # the baseline made with a weaker pivot gain: the replay (default gain) regresses
    weak = tmp_path / "weak"
    replay(original, weak, ReplayOptions(binary=str(sitl_binary), params={"STEER_KP": 0.5}))
    rc = cli.main(["replay", str(original), "--out", str(tmp_path / "c"), "--baseline",
                   str(weak), "--firmware", str(sitl_binary), "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 1
    assert "REGRESSION" in out and "diverges at t=" in out and "compare.png" in out
    rc = cli.main(["replay", str(tmp_path / "missing.tlog"), "--out", str(tmp_path / "d")])
    assert rc == 2 and "no such session" in capsys.readouterr().err
    rc = cli.main(["replay", str(original), "--out", str(tmp_path / "d"), "--joy-map", "x=q"])
    assert rc == 2 and "--joy-map" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_failed_replay_leaves_no_half_written_out(original: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "previous.txt").write_text("an earlier complete result")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "metadata.yaml").write_text("not: a bag\n")
    with pytest.raises(BagError):
        replay(bad, out)
    with pytest.raises(FirmwareError):
        replay(original, out, ReplayOptions(binary=str(tmp_path / "no-such-firmware")))
    assert sorted(p.name for p in out.iterdir()) == ["previous.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad", "out"]  # no temp leftovers


@pytest.mark.realtime  # a ground station paced by the wall clock: with the real-time group
def test_record_a_ground_station_session(tmp_path: Path, sitl_binary: Path) -> None:
    from pivotrig.io.mavlink import MavLink
    from pivotrig.io.session import load_session
    from pivotrig.protocol import mav

    out = tmp_path / "rec"
    env = dict(os.environ, PIVOT_SITL=str(sitl_binary))
    proc = subprocess.Popen([sys.executable, "-m", "pivotrig.cli", "record", "--out", str(out),
                             "--mavlink-port", "0", "--duration", "4"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()
        assert "ground station on tcp:127.0.0.1:" in line, line + proc.stderr.read()
        port = int(line.split("tcp:127.0.0.1:")[1].split()[0])
        link = MavLink(f"tcp:127.0.0.1:{port}")
        try:
            link.heartbeat()
            link.set_mode(5, 0)
            for i in range(40):
                link.manual_control(0.5 if i < 20 else -0.5, 0.25, 0.0)
                if i == 30:
                    link.set_mode(1, 0)
                time.sleep(0.02)
            got = link.recv_match("HEARTBEAT", timeout=3.0)  # the firmware answers through it
            assert got is not None
        finally:
            link.close()
        rest, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "recorded 40 MANUAL_CONTROL" in rest
    s = load_session(out / "session.tlog")
    assert len(s.t_us) == 40 and s.axes[0] == (0.5, 0.25, 0.0) and s.axes[-1][0] == -0.5
    assert s.mode == "swerve"
    assert [e.data["mode"] for e in s.events if e.kind == "mode"] == ["crab"]
    assert 0.5 < s.duration_s < 3.0
    assert mav.MAV_CMD_DO_SET_MODE  # the dialect the tlog was read with


def test_plugin_collects_and_explains_failures(tmp_path: Path, original: Path,
                                               sitl_binary: Path) -> None:
    """A scenario and a session with a baseline under scenarios/ are test items; a
    regression names wheel, time, values, bag and plot."""
    import shutil

    import yaml

    root = tmp_path / "proj"
    sessions = root / "scenarios" / "sessions"
    sessions.mkdir(parents=True)
    (root / "scenarios" / "quick.yaml").write_text(yaml.safe_dump(
        {**SCENARIO, "name": "quick", "duration_s": 2.5, "expect": {"max_abs_angle_deg": 1.0}}))
    shutil.copytree(original / "bag", sessions / "drive")  # a rig bag as the session
    replay(original, sessions / "drive.baseline",
           ReplayOptions(binary=str(sitl_binary), params={"STEER_KP": 0.5}))
    (root / "pytest.ini").write_text("[pytest]\n")
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        "--rootdir", str(root), "--pivotrig-firmware", str(sitl_binary),
                        "--pivotrig-out", str(tmp_path / "o"), "scenarios"],
                       cwd=root, capture_output=True, text=True, timeout=300,
                       check=False)
    text = r.stdout + r.stderr
    assert r.returncode == 1, text
    assert "2 failed" in text, text
    assert "FAIL max_abs_angle_deg" in text and str(tmp_path / "o" / "quick" / "bag") in text
    assert "session drive" in text and "REGRESSION" in text and "/pivot/truth: diverges at t=" \
        in text
    assert str(tmp_path / "o" / "drive" / "compare.png") in text
    assert json.loads((tmp_path / "o" / "drive" / "compare.json").read_text())["verdict"] == \
        "REGRESSION"


def test_plugin_hands_out_the_longest_items_first(tmp_path: Path, original: Path) -> None:
    """Under pytest-xdist the items are ordered by simulated length, longest first (a
    scenario's duration_s, a baseline bag's duration), so the workers finish together;
    a file whose length cannot be read keeps its place after them. Without xdist: file
    order."""
    import shutil

    import yaml

    root = tmp_path / "proj"
    sessions = root / "scenarios" / "sessions"
    sessions.mkdir(parents=True)
    for name, dur in (("a_short", 1.0), ("b_long", 9.0), ("c_mid", 3.0)):
        (root / "scenarios" / f"{name}.yaml").write_text(yaml.safe_dump(
            {**SCENARIO, "name": name, "duration_s": dur}))
    (root / "scenarios" / "d_broken.yaml").write_text("duration_s: [\n")
    shutil.copytree(original / "bag", sessions / "drive")  # 4 s, baseline = the same run
    shutil.copytree(original, sessions / "drive.baseline")
    (root / "pytest.ini").write_text("[pytest]\n")

    def order(xdist_worker: bool) -> list[str]:
        env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_XDIST")}
        if xdist_worker:
            env["PYTEST_XDIST_WORKER"] = "gw0"
        r = subprocess.run([sys.executable, "-m", "pytest", "-q", "--collect-only",
                            "-p", "no:cacheprovider", "--rootdir", str(root), "scenarios"],
                           cwd=root, capture_output=True, text=True, timeout=120, check=False,
                           env=env)
        return [ln.rsplit("::", 1)[1] for ln in r.stdout.splitlines() if "::" in ln]

    assert order(True) == ["b_long", "drive", "c_mid", "a_short", "d_broken"]
    assert order(False) == ["a_short", "b_long", "c_mid", "d_broken", "drive"]

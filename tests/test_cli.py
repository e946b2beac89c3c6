"""Bad input and failures explain themselves (issue 2): scenario errors, firmware
missing, port in use, firmware crash. No process is left behind."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from pivotrig.errors import FirmwareError
from pivotrig.io.scenario import load_scenario
from pivotrig.run.lockstep import LockstepRun, run_scenario
from pivotrig.run.sitl import SitlProcess
from pivotrig.run.targets import FirmwareTarget

REPO = Path(__file__).resolve().parent.parent
PIVOTRIG = [sys.executable, "-m", "pivotrig.cli"]


def _cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(PIVOTRIG + list(args), capture_output=True, text=True, env=env,
                          timeout=120, check=False)


def test_unknown_scenario_key_names_file_and_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nduration_s: 1\nfirmware: {mode: crab, orientatoin: 2}\n")
    r = _cli("run", str(bad), "--out", str(tmp_path / "out"))
    assert r.returncode == 2
    assert str(bad) in r.stderr and "firmware.orientatoin" in r.stderr, r.stderr
    assert not (tmp_path / "out").exists(), "a failed run must not leave an output folder"


def test_bad_value_names_key_and_reason(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nduration_s: 1\nfirmware: {mode: hover}\n")
    r = _cli("run", str(bad), "--out", str(tmp_path / "out"))
    assert r.returncode == 2
    assert "firmware.mode" in r.stderr and "hover" in r.stderr, r.stderr


def test_firmware_not_built_says_how_to_build(tmp_path):
    scn = REPO / "scenarios" / "crab_steps.yaml"
    r = _cli("run", str(scn), "--out", str(tmp_path / "o"), "--firmware", str(tmp_path / "nope"))
    assert r.returncode == 2
    assert "not built" in r.stderr and "make" in r.stderr, r.stderr


def test_port_in_use_says_which(sitl_binary):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        with pytest.raises(FirmwareError, match=rf"port {port} .*in use"):
            SitlProcess(binary=sitl_binary, mavlink_port=port).start()


def test_firmware_crash_is_reported_and_nothing_is_left(tmp_path, sitl_binary, monkeypatch):
    """SIGKILL once the run is 1 s in (sim time, so it does not depend on how fast the
    machine starts the run): the error names the signal and the last STATUSTEXT."""
    procs = []
    real_start = FirmwareTarget.start
    real_send_joy = LockstepRun._send_joy

    def start_and_note(self):
        urls = real_start(self)
        procs.append(self.proc.proc)
        return urls

    def send_joy_then_crash(self, t_us):
        if t_us >= 1_000_000 and self.target.alive():
            self.target.kill()
        return real_send_joy(self, t_us)

    monkeypatch.setattr(LockstepRun, "_send_joy", send_joy_then_crash)
    monkeypatch.setattr(FirmwareTarget, "start", start_and_note)
    scn = load_scenario(REPO / "scenarios" / "crab_sweep_60s.yaml")
    with pytest.raises(FirmwareError) as e:
        run_scenario(scn, tmp_path / "out", progress=False, binary=str(sitl_binary))
    msg = str(e.value)
    assert "killed by signal 9" in msg, msg
    assert "last STATUSTEXT: 'sticks seen at neutral" in msg, (
        f"the last STATUSTEXT should be named: {msg}")
    assert procs and procs[0].poll() is not None, "pivot-sitl still running"
    assert not (tmp_path / "out").exists()


def test_pivot_sitl_rejects_bad_arguments(sitl_binary):
    r = subprocess.run([str(sitl_binary), "--can", "tcp:10.0.0.1:5000"], capture_output=True,
                       text=True, timeout=10, check=False)
    assert r.returncode == 2 and "loopback only" in r.stderr
    r = subprocess.run([str(sitl_binary), "--rate-hz", "5"], capture_output=True, text=True,
                       timeout=10, check=False)
    assert r.returncode == 2 and "--rate-hz" in r.stderr


@pytest.mark.parametrize("url,what", [
    ("tcp:127.0.0.1:99999", "bad port 99999"),
    ("udpin:127.0.0.1:abc", "bad port 'abc'"),
    ("udpout::5760", "expected HOST:PORT"),
    ("tcp:127.0.0.1:1", "cannot connect"),
    ("bogus:thing", "expected tcp:HOST:PORT"),
])
def test_bad_board_url_is_one_line_naming_it(url, what, tmp_path):
    """`pivotrig run --target board` with a board URL that is malformed or does not answer:
    one line naming the URL and what is wrong (no real time needed: it waits on a refused
    connection for the connect timeout)."""
    r = _cli("run", str(REPO / "scenarios" / "crab_steps.yaml"), "--target", "board",
             "--mavlink", url, "--can", "pivot_tcp:127.0.0.1:1", "--yes",
             "--out", str(tmp_path / "o"))
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert url in lines[0] and what in lines[0], lines[0]


@pytest.mark.parametrize("flags,says", [
    ([], "--target board needs --mavlink URL and --can INTERFACE:CHANNEL"),
    (["--mavlink", "tcp:127.0.0.1:1", "--can", "pivot_tcp:127.0.0.1:1", "--params", "p.bin"],
     "--target board: the board keeps its own firmware and parameter storage"),
    (["--mavlink", "tcp:127.0.0.1:1", "--can", "pivot_tcp:127.0.0.1:1"], "tcp:127.0.0.1:1"),
])
def test_bad_board_bench_is_one_line_exit_2(flags, says):
    """`pivotrig sitl --target board`: missing links, flags a board has no use for, and a
    board that does not answer are one line naming what was wrong."""
    r = _cli("sitl", "--target", "board", "--yes", "--no-rt", *flags)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and says in lines[0], r.stderr

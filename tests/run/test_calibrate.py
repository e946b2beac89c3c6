"""Pot-offset calibration end to end in real time (issues 5 and 20): `pivotrig calibrate`
as a separate process, as a pit crew runs it on the bench, against `pivot-sitl --realtime`
with the plant in RealtimePlant in a thread (as `pivotrig sitl --jig` runs it).

The calibration's logic (accuracy over ten seeds, reversed and swapped pots, per-wheel
recalibration, CAL_WARN_DELTA, history, the alignment wait, the refusal while driving,
the check drive's verdicts) is proven in lockstep, the same code on a stepped link, in
test_calibrate_lockstep.py. This one run proves the real-time path: the wall-clock
waits, the firmware on its own clock, the plant at 1 kHz, the CLI's own process.
"""

from __future__ import annotations

import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import yaml
from _calrig import jig_plant

from pivotrig.io.can import PivotTcpBus
from pivotrig.io.mavlink import MavLink, read_param, set_param
from pivotrig.run.calibrate import JigPlant
from pivotrig.run.realtime import RealtimePlant
from pivotrig.run.sitl import SitlProcess

# a real-time plant: run alone (make test-realtime)
pytestmark = [pytest.mark.sitl, pytest.mark.realtime]

# 200 samples at 200 Hz: sigma/sqrt(n) = 0.21 counts, +-1 count = 4.7 sigma (the accuracy
# over seeds at the default 1.5 s is test_calibrate_lockstep.py's)
CAL_TIME_MS = 1000
# The Python real-time plant shares 2 loaded cores: it was measured stalling up to ~46 ms,
# near the firmware's 50 ms CAN failsafe (which aborts a calibration, as it should). The
# rig runs with FS_CAN_MS = 250 so a scheduler hiccup is not taken for a CAN fault.
FS_CAN_MS = 250


@contextmanager
def realtime_rig(binary: Path, params_file: Path, plant: JigPlant
                 ) -> Iterator[tuple[SitlProcess, RealtimePlant]]:
    proc = SitlProcess(binary=binary, lockstep=False, params_file=params_file)
    with proc:
        bus = PivotTcpBus(channel=proc.can_channel)
        rt = RealtimePlant(plant, bus)
        th = threading.Thread(target=rt.run, daemon=True)
        th.start()
        try:
            # as a bench waits for the robot to power up: the plant is on the bus
            assert rt.started.wait(10.0), "the real-time plant did not start"
            link = MavLink(proc.mavlink_url)
            try:
                assert set_param(link, "FS_CAN_MS", FS_CAN_MS) == FS_CAN_MS
            finally:
                link.close()
            yield proc, rt
        finally:
            rt.stop()
            th.join(timeout=5.0)
            bus.shutdown()
    assert not th.is_alive(), "the real-time plant thread did not stop"


def read_offsets(url: str) -> list[float]:
    link = MavLink(url)
    try:
        return [read_param(link, f"POT{k}_OFS") for k in range(1, 5)]
    finally:
        link.close()


def run_cli(*args: str, timeout: float = 120.0) -> tuple[int, str]:
    """`pivotrig ARGS` as a separate process; (exit code, stdout + stderr)."""
    r = subprocess.run([sys.executable, "-m", "pivotrig.cli", *args], check=False,
                       capture_output=True, text=True, timeout=timeout)
    return r.returncode, r.stdout + r.stderr


def test_calibrate_save_verify_then_load_after_restart(sitl_binary, tmp_path):
    """A wheel recalibrated after a repair, as on the bench: `pivotrig calibrate --wheel 2
    --verify --save` (the firmware measures all four, the rig keeps the others' offsets,
    the check drive turns wheel 2), then the file loaded into a fresh firmware."""
    truth = (-22.0, 8.0, 17.0, -35.0)
    saved = tmp_path / "offsets.yaml"
    with realtime_rig(sitl_binary, tmp_path / "p.bin", jig_plant(truth, jig=True)) as (
            proc, rt):
        rc, out = run_cli("calibrate", "--yes", "--wheel", "2", "--verify", "--url",
                          proc.mavlink_url, "--cal-time-ms", str(CAL_TIME_MS), "--save",
                          str(saved), "--history-file", str(tmp_path / "history.csv"),
                          "--robot", "test-bot")
        assert rc == 0, out
        assert not rt.plant.jig, f"the firmware never went limp\n{out}"
        stored = read_offsets(proc.mavlink_url)
    assert "stored: yes (POT2_OFS = " in out and f"saved: {saved}" in out, out
    assert abs(stored[1] - truth[1]) <= 1.0, (
        f"POT2_OFS {stored[1]:.2f}, true offset {truth[1]:.2f} counts (limit +-1)\n{out}")
    assert [stored[k] for k in (0, 2, 3)] == [0.0] * 3, f"the others changed: {stored}"
    # the live readout and the progress, off a terminal; the check drive of wheel 2
    assert any(ln.startswith("w1 ") for ln in out.splitlines()), out
    assert "verify wheel 2: wiring" in out, out
    assert "verify: ok, every pivot went where it was sent" in out, out
    doc = yaml.safe_load(saved.read_text())
    assert doc["robot"] == "test-bot" and doc["firmware_version"].count(".") == 2
    assert [doc["offsets"][f"POT{k}_OFS"] for k in range(1, 5)] == pytest.approx(stored,
                                                                                 abs=1e-4)
    (w,) = doc["wheels"]
    assert w["wheel"] == 2 and abs(w["offset_counts"] - truth[1]) <= 1.0, doc
    assert 0.12 < w["sigma_counts"] < 0.3 and 2.0 < w["noise_counts"] < 4.0, doc

    # a fresh firmware (defaults), the file loaded, then the firmware restarted
    fresh = tmp_path / "fresh.bin"
    with SitlProcess(binary=sitl_binary, lockstep=False, params_file=fresh) as proc:
        assert read_offsets(proc.mavlink_url) == [0.0] * 4
        rc, out = run_cli("params", "load", str(saved), "--url", proc.mavlink_url)
        assert rc == 0, out
        assert "read back" in out, out
        assert read_offsets(proc.mavlink_url) == pytest.approx(stored, abs=1e-4)
    with SitlProcess(binary=sitl_binary, lockstep=False, params_file=fresh) as again:
        assert read_offsets(again.mavlink_url) == pytest.approx(stored, abs=1e-4)

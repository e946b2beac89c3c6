"""Pot-offset calibration acceptance (issue 5), SITL in real time.

The firmware runs as `pivot-sitl --realtime`, the plant is RealtimePlant in a thread
(as `pivotrig sitl` runs it). Plant: true offsets drawn uniformly within +-40 counts,
pot noise sigma = 3 counts. An alignment jig holds the pivots at true 0 until the
firmware goes limp for the calibration (the operator's "align all four wheels straight"),
then lets go, so the polarity move turns them for real.

- `pivotrig calibrate --yes` over 10 seeds: every POTk_OFS within +-1 count of the truth,
  stored, and still there after a restart.
- crab at 30 deg: the true angle misses the setpoint by > 5 deg before calibration (some
  wheel) and by < 0.5 deg after, on every wheel.
- a reversed pot is rejected by name and nothing is stored.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import yaml

from pivotrig.cli import main as cli_main
from pivotrig.io.can import PivotTcpBus
from pivotrig.io.mavlink import MavLink, read_param, set_param
from pivotrig.io.scenario import PlantConfig
from pivotrig.protocol import K_C
from pivotrig.run.calibrate import JigPlant
from pivotrig.run.realtime import RealtimePlant
from pivotrig.run.sitl import SitlProcess

# a real-time plant: run alone (make test-realtime)
pytestmark = [pytest.mark.sitl, pytest.mark.realtime]

SEEDS = range(10)
NOISE = 3.0
CAL_TIME_MS = 1500  # 300 samples at 200 Hz: sigma/sqrt(n) = 0.17 counts, +-1 count = 5.8 sigma
# The Python real-time plant shares 2 loaded cores: it was measured stalling up to ~46 ms,
# near the firmware's 50 ms CAN failsafe (which aborts a calibration, as it should). The
# rig runs with FS_CAN_MS = 250 so a scheduler hiccup is not taken for a CAN fault.
FS_CAN_MS = 250
CRAB_DEG = 30.0


def true_offsets(seed: int) -> tuple[float, ...]:
    rng = np.random.default_rng(1000 + seed)
    return tuple(float(v) for v in rng.uniform(-40.0, 40.0, 4))


@contextmanager
def realtime_rig(binary: Path, params_file: Path, offsets, jig: bool, seed: int = 0,
                 reversed_wheel: int | None = None, plant_cls: type[JigPlant] = JigPlant,
                 faults: tuple[tuple[str, int, int | None], ...] = (),
                 ) -> Iterator[tuple[SitlProcess, RealtimePlant]]:
    """faults: plant faults (kind, wheel, other) active from the start."""
    gain = [0.0] * 4
    if reversed_wheel is not None:
        gain[reversed_wheel - 1] = -2.0  # K_C * (1 + g): a pot mounted the other way round
    cfg = PlantConfig(seed=seed, pot_noise_counts=NOISE, pot_offset_counts=tuple(offsets),
                      pot_gain_error=tuple(gain))
    proc = SitlProcess(binary=binary, lockstep=False, params_file=params_file)
    with proc:
        bus = PivotTcpBus(channel=proc.can_channel)
        plant = plant_cls(cfg, 1, jig=jig)
        for kind, wheel, other in faults:
            plant.inject_fault(kind, wheel, 0.0, other=other)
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


def crab_error_deg(url: str, rt: RealtimePlant, hold_s: float = 2.5,
                   window_s: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Hold the stick at CRAB_DEG; per wheel mean and RMS of (truth - setpoint) over the
    last window_s, truth sampled as each PIVOT_STATUS arrives."""
    link = MavLink(url)
    a = math.radians(CRAB_DEG)
    x, y = -math.sin(a), math.cos(a)  # alpha = atan2(-x, y)
    errs: list[list[float]] = []
    try:
        t0 = time.monotonic()
        next_js = 0.0
        while (now := time.monotonic() - t0) < hold_s:
            if now >= next_js:
                link.heartbeat()
                link.manual_control(x, y, 0.0)
                next_js = now + 0.02
            for m in link.poll(0.005):
                if m.get_type() == "PIVOT_STATUS" and now > hold_s - window_s:
                    truth = list(rt.plant.angle_rad)
                    errs.append([math.degrees(truth[k] - m.setpoint_rad[k]) for k in range(4)])
                    sp = [math.degrees(v) for v in m.setpoint_rad]
                    assert all(abs(s - CRAB_DEG) < 0.01 for s in sp), f"setpoints {sp}"
    finally:
        link.close()
    e = np.array(errs)
    assert len(e) > 20, f"only {len(e)} PIVOT_STATUS samples in the window"
    return e.mean(axis=0), np.sqrt((e ** 2).mean(axis=0))


def run_cli_calibrate(url: str) -> tuple[int, str]:
    """`pivotrig calibrate --yes` as a separate process (the real entry point)."""
    r = subprocess.run([sys.executable, "-m", "pivotrig.cli", "calibrate", "--yes", "--url", url,
                        "--cal-time-ms", str(CAL_TIME_MS), "--no-progress"],
                       check=False, capture_output=True, text=True, timeout=60)
    return r.returncode, r.stdout + r.stderr


def test_offsets_within_one_count_over_ten_seeds(sitl_binary, tmp_path, capsys):
    worst = 0.0
    rows = []
    for seed in SEEDS:
        truth = true_offsets(seed)
        params = tmp_path / f"params_{seed}.bin"
        with realtime_rig(sitl_binary, params, truth, jig=True, seed=seed) as (proc, rt):
            rc = cli_main(["calibrate", "--yes", "--url", proc.mavlink_url,
                           "--cal-time-ms", str(CAL_TIME_MS), "--no-progress"])
            cap = capsys.readouterr()
            out = cap.out + cap.err
            assert rc == 0, f"seed {seed}: pivotrig calibrate exit {rc}:\n{out}"
            assert "stored: yes" in out, out
            assert not rt.plant.jig, f"seed {seed}: the firmware never went limp"
            got = read_offsets(proc.mavlink_url)
            lat = rt.lateness.summary()
        table = {int(m[1]): (float(m[2]), float(m[3]))
                 for m in re.finditer(r"^\s+(\d)\s+([+-]\d+\.\d+) ± (\d+\.\d+)", out, re.MULTILINE)}
        assert sorted(table) == [1, 2, 3, 4], f"no per-wheel results printed:\n{out}"
        for k in range(4):
            err = got[k] - truth[k]
            worst = max(worst, abs(err))
            assert abs(err) <= 1.0, (
                f"seed {seed} wheel {k + 1}: POT{k + 1}_OFS {got[k]:.2f}, true offset "
                f"{truth[k]:.2f} counts (error {err:+.2f}, limit +-1)\n{out}")
            ofs, sigma = table[k + 1]
            assert ofs == pytest.approx(got[k], abs=0.006), "printed offset != stored"
            # the stated uncertainty is the real one: sigma/sqrt(n) of sigma 3 counts
            assert 0.12 < sigma < 0.3, f"seed {seed} wheel {k + 1}: stated sigma {sigma}"
            assert abs(err) < 5.0 * sigma, (
                f"seed {seed} wheel {k + 1}: error {err:+.2f} is beyond 5x the stated "
                f"uncertainty {sigma}")
        rows.append((seed, [round(g - t, 2) for g, t in zip(got, truth, strict=True)],
                     f"plant late max {lat['max_us'] / 1000:.1f} ms"))
        if seed == SEEDS[0]:
            # stored: a restart on the same file loads the calibrated offsets
            with SitlProcess(binary=sitl_binary, lockstep=False, params_file=params) as again:
                assert read_offsets(again.mavlink_url) == pytest.approx(got, abs=1e-6)
    with capsys.disabled():
        print(f"\ncalibration error (POTk_OFS - truth, counts) per seed: {rows}")
        print(f"worst |error| over {len(SEEDS)} seeds x 4 wheels: {worst:.3f} counts")


def _crab_seeds(n: int = 2) -> list[int]:
    """Seeds whose largest true offset is >= 25 counts (6.6 deg): a visible error."""
    return [s for s in range(100) if max(abs(v) for v in true_offsets(s)) >= 25.0][:n]


@pytest.mark.parametrize("seed", _crab_seeds())
def test_crab_tracks_true_angle_after_calibration(sitl_binary, tmp_path, seed, capsys):
    truth = true_offsets(seed)
    with realtime_rig(sitl_binary, tmp_path / "before.bin", truth, jig=False, seed=seed) as (
            proc, rt):
        before_mean, _ = crab_error_deg(proc.mavlink_url, rt)
    params = tmp_path / "after.bin"
    with realtime_rig(sitl_binary, params, truth, jig=True, seed=seed) as (proc, rt):
        rc, out = run_cli_calibrate(proc.mavlink_url)
        assert rc == 0 and "stored: yes" in out, f"pivotrig calibrate exit {rc}:\n{out}"
        after_mean, after_rms = crab_error_deg(proc.mavlink_url, rt)
    # before: the error is the offset itself (counts / K_C), on the worst wheel > 5 deg
    expected = np.degrees(np.array(truth) / K_C)
    assert np.abs(before_mean).max() > 5.0, (
        f"before calibration: mean |truth - setpoint| {np.abs(before_mean).round(2)} deg, "
        f"offsets {np.round(truth, 1)} counts")
    assert before_mean == pytest.approx(expected, abs=0.6)
    for k in range(4):
        assert abs(after_mean[k]) < 0.5, (
            f"seed {seed} wheel {k + 1}: after calibration the true angle is "
            f"{after_mean[k]:+.3f} deg off the {CRAB_DEG} deg setpoint (RMS {after_rms[k]:.3f})"
            f"\n{out}")
    with capsys.disabled():
        print(f"\nseed {seed} crab {CRAB_DEG} deg: truth - setpoint mean before "
              f"{before_mean.round(2)} deg, after {after_mean.round(3)} deg "
              f"(RMS after {after_rms.round(3)})")


def test_reversed_pot_is_rejected_by_name(sitl_binary, tmp_path):
    truth = (10.0, -5.0, 20.0, 0.0)
    with realtime_rig(sitl_binary, tmp_path / "p.bin", truth, jig=True, reversed_wheel=3) as (
            proc, _):
        rc, out = run_cli_calibrate(proc.mavlink_url)
        assert rc == 1, f"a failed calibration must exit 1, got {rc}:\n{out}"
        lines = [ln for ln in out.splitlines() if ln.strip().startswith("3 ")]
        assert lines and "reversed pot" in lines[0], out
        assert "stored: no" in out and "wheel 3 reversed pot" in out, out
        for k in (1, 2, 4):
            assert any(ln.strip().startswith(f"{k} ") and ln.rstrip().endswith("ok")
                       for ln in out.splitlines()), f"wheel {k} should be ok:\n{out}"
        assert read_offsets(proc.mavlink_url) == [0.0, 0.0, 0.0, 0.0]  # nothing stored


# ---------------------------------------------------------------- issue 20: as pit crews do it


def run_cli(*args: str, timeout: float = 120.0) -> tuple[int, str]:
    """`pivotrig ARGS` as a separate process; (exit code, stdout + stderr)."""
    r = subprocess.run([sys.executable, "-m", "pivotrig.cli", *args], check=False,
                       capture_output=True, text=True, timeout=timeout)
    return r.returncode, r.stdout + r.stderr


def cal_args(url: str, tmp_path: Path, *extra: str) -> list[str]:
    return ["calibrate", "--yes", "--no-verify", "--url", url, "--cal-time-ms", str(CAL_TIME_MS),
            "--history-file", str(tmp_path / "history.csv"), "--robot", "test-bot", *extra]


def set_params(url: str, values: dict[str, float]) -> None:
    link = MavLink(url)
    try:
        for name, v in values.items():
            assert set_param(link, name, v) == pytest.approx(v, abs=1e-4), name
    finally:
        link.close()


def test_per_wheel_recalibration_keeps_the_other_offsets(sitl_binary, tmp_path):
    truth = (14.0, -27.0, 33.0, -9.0)
    kept = {"POT1_OFS": 5.5, "POT3_OFS": 7.25, "POT4_OFS": -3.0}  # an earlier calibration's
    with realtime_rig(sitl_binary, tmp_path / "p.bin", truth, jig=True) as (proc, rt):
        set_params(proc.mavlink_url, kept)
        rc, out = run_cli(*cal_args(proc.mavlink_url, tmp_path, "--wheel", "2"))
        assert rc == 0, out
        assert not rt.plant.jig, "the firmware never went limp"
        got = read_offsets(proc.mavlink_url)
    assert got[0] == kept["POT1_OFS"] and got[2] == kept["POT3_OFS"] and got[3] == kept[
        "POT4_OFS"], f"untouched wheels changed: {got}\n{out}"
    assert abs(got[1] - truth[1]) <= 1.0, f"POT2_OFS {got[1]:.2f}, truth {truth[1]}\n{out}"
    assert "stored: yes (POT2_OFS = " in out and "(not named: kept +7.25)" in out, out
    rows = (tmp_path / "history.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[1].split(",")[3] == "2", rows  # header + wheel 2 only


def test_save_load_and_read_back_after_restart(sitl_binary, tmp_path):
    truth = (-22.0, 8.0, 17.0, -35.0)
    saved = tmp_path / "offsets.yaml"
    with realtime_rig(sitl_binary, tmp_path / "p.bin", truth, jig=True) as (proc, _):
        rc, out = run_cli(*cal_args(proc.mavlink_url, tmp_path, "--save", str(saved)))
        assert rc == 0, out
        stored = read_offsets(proc.mavlink_url)
    doc = yaml.safe_load(saved.read_text())
    assert doc["robot"] == "test-bot" and doc["firmware_version"].count(".") == 2
    assert [doc["offsets"][f"POT{k}_OFS"] for k in range(1, 5)] == pytest.approx(stored,
                                                                                 abs=1e-4)
    for w in doc["wheels"]:
        assert abs(w["offset_counts"] - truth[w["wheel"] - 1]) <= 1.0, doc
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

        # truncated and foreign files: a clear error each, nothing written to the firmware
        set_params(again.mavlink_url, {"POT1_OFS": 1.0, "POT2_OFS": 2.0, "POT3_OFS": 3.0,
                                        "POT4_OFS": 4.0})
        text = saved.read_text()
        cut = tmp_path / "cut.yaml"
        cut.write_text(text[: text.index("wheels:")])  # cut after the offsets
        foreign = SCENARIO_FOREIGN
        bad_value = tmp_path / "bad.yaml"
        bad_value.write_text(text.replace(f"POT3_OFS: {doc['offsets']['POT3_OFS']}",
                                          "POT3_OFS: 900"))
        for path, why in ((cut, "cut short"), (foreign, "not a pivotrig offsets file"),
                          (bad_value, "offsets.POT3_OFS: 900 is outside")):
            rc, out = run_cli("params", "load", str(path), "--url", again.mavlink_url)
            assert rc == 2, f"{path.name}: exit {rc}\n{out}"
            assert f"{path}: " in out and why in out, out
            assert read_offsets(again.mavlink_url) == [1.0, 2.0, 3.0, 4.0], path.name


SCENARIO_FOREIGN = Path(__file__).resolve().parents[2] / "scenarios" / "kf_noise.yaml"


def test_history_appends_and_plots(sitl_binary, tmp_path):
    truth = (10.0, -12.0, 6.0, 25.0)
    with realtime_rig(sitl_binary, tmp_path / "p.bin", truth, jig=True) as (proc, _):
        for extra in ((), ("--wheel", "4")):
            rc, out = run_cli(*cal_args(proc.mavlink_url, tmp_path, *extra))
            assert rc == 0, out
    png = tmp_path / "h.png"
    rc, out = run_cli("calibrate", "--history", "--history-file", str(tmp_path / "history.csv"),
                      "--plot", str(png))
    assert rc == 0, out
    rows = [ln for ln in out.splitlines() if "test-bot" in ln]
    assert [int(ln.split()[3]) for ln in rows] == [1, 2, 3, 4, 4], out
    assert "(5 stored offsets)" in out, out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_offset_moved_beyond_cal_warn_delta_is_flagged(sitl_binary, tmp_path):
    truth = (10.0, -12.0, 6.0, 25.0)
    hist = tmp_path / "history.csv"
    hist.write_text("time,robot,firmware_version,wheel,offset_counts,sigma_counts,noise_counts,"
                    "verdict,stored\n2026-03-01T10:00:00+00:00,test-bot,0.1.0,4,-6.0,0.2,3.0,"
                    "ok,1\n")
    with realtime_rig(sitl_binary, tmp_path / "p.bin", truth, jig=True) as (proc, rt):
        set_params(proc.mavlink_url, {"POT4_OFS": -6.0})
        # no --yes: the operator is asked and (stdin closed) does not confirm
        r = subprocess.run([sys.executable, "-m", "pivotrig.cli", *[
            a for a in cal_args(proc.mavlink_url, tmp_path, "--wheel", "4") if a != "--yes"]],
            input="\n", capture_output=True, text=True, timeout=120, check=False)
        out = r.stdout + r.stderr
        assert r.returncode == 1, out
        assert re.search(r"wheel 4 moved 3[0-2] counts since 2026-03-01T10:00:00\+00:00", out), out
        assert "check the pot coupling" in out and "stored: no" in out, out
        assert read_offsets(proc.mavlink_url)[3] == -6.0, "a declined offset was stored"
        plant = rt.plant
        plant.jig, plant._zeros = True, 0  # the operator aligns the wheels again
        rc, out = run_cli(*cal_args(proc.mavlink_url, tmp_path, "--wheel", "4"))  # --yes
        assert rc == 0 and "wheel 4 moved" in out and "stored: yes" in out, out
        assert abs(read_offsets(proc.mavlink_url)[3] - truth[3]) <= 1.0


class AligningJig(JigPlant):
    """The operator still turning wheel 3 straight: it sweeps from 30 deg to 0 over
    ALIGN_S of plant time (the rig starts within it, seconds early on a loaded machine),
    then the jig holds it at 0 like the others."""

    ALIGN_S = 6.0

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        self.released_t_s: float | None = None

    def set_commands(self, steer, drive, t_s=None) -> None:
        was = self.jig
        super().set_commands(steer, drive, t_s)
        if was and not self.jig:
            self.released_t_s = self.t_s

    def step(self, steer_cmd, drive_cmd, dt_s) -> None:
        super().step(steer_cmd, drive_cmd, dt_s)
        if self.jig:
            left = max(0.0, 1.0 - self.t_s / self.ALIGN_S)
            self.angle_rad[2] = math.radians(30.0) * left


def test_sampling_waits_until_the_pots_are_still(sitl_binary, tmp_path):
    truth = (10.0, -12.0, 6.0, 25.0)
    with realtime_rig(sitl_binary, tmp_path / "p.bin", truth, jig=True,
                      plant_cls=AligningJig) as (proc, rt):
        t_start = rt.plant.t_s
        args = [a for a in cal_args(proc.mavlink_url, tmp_path) if a != "--no-progress"]
        rc, out = run_cli(*args)
        assert rc == 0, out
        released = rt.plant.released_t_s
    assert released is not None, "the firmware never went limp"
    assert t_start < 1.0, "the plant started late"
    # the firmware's calibration (it goes limp at its start) began after the wheel stopped
    assert released > AligningJig.ALIGN_S, (
        f"sampling started at plant t = {released:.2f} s, wheel 3 moved until "
        f"{AligningJig.ALIGN_S} s\n{out}")
    # the readout, off a terminal: lines of four wheels' counts and estimates
    lines = [ln for ln in out.splitlines() if ln.startswith("w1 ")]
    assert len(lines) >= 2, out
    assert all(re.search(r"w4 +\d+ +[+-]\d+\.\d°", ln) for ln in lines), lines
    first_w3 = float(re.search(r"w3 +\d+ +([+-]\d+\.\d)°", lines[0])[1])
    assert first_w3 > 3.0, f"wheel 3 should read its misalignment first: {lines[0]}"


def test_refuses_while_driving(sitl_binary, tmp_path):
    truth = (10.0, -12.0, 6.0, 25.0)
    with realtime_rig(sitl_binary, tmp_path / "p.bin", truth, jig=True) as (proc, rt):
        # a driver thread starved past FS_LINK_MS (it shares the GIL with the plant loop)
        # would trip the link-loss failsafe, whose throttle wait then holds the drive at 0;
        # and the jig holds wheel 4 (6.8 deg off in the firmware's eyes, steered at ~0.7):
        # STALL_MS (500) after the drive starts its stall failsafe would set the drive to 0,
        # before a calibrate started on a loaded machine has read its first status
        set_params(proc.mavlink_url, {"FS_LINK_MS": 5000.0, "STALL_MS": 10000.0})
        stop = threading.Event()
        driving = threading.Event()
        driver = MavLink(proc.mavlink_url)

        def drive() -> None:
            while not stop.is_set():
                driver.heartbeat()
                driver.manual_control(0.0, 0.5, 0.0)
                for m in driver.poll(0.02):
                    if m.get_type() == "PIVOT_STATUS" and any(m.drive_cmd):
                        driving.set()

        th = threading.Thread(target=drive, daemon=True)
        th.start()
        try:
            assert driving.wait(5.0), "the robot never drove"
            rc, out = run_cli(*cal_args(proc.mavlink_url, tmp_path))
        finally:
            stop.set()
            th.join(timeout=5.0)
            driver.close()
        assert rc == 2, out
        assert "refused: the robot is driving (drive command" in out, out
        assert rt.plant.jig, "a calibration started while driving"
        assert read_offsets(proc.mavlink_url) == [0.0] * 4
    assert not (tmp_path / "history.csv").exists()


def test_verify_drive_catches_a_swapped_pot_pair(sitl_binary, tmp_path):
    """Pots of wheels 2 and 3 wired to each other's inputs: the calibration passes (all
    four move together), the check drive names both wheels and says swapped."""
    truth = (10.0, -12.0, 6.0, 25.0)
    with realtime_rig(sitl_binary, tmp_path / "p.bin", truth, jig=True,
                      faults=(("pot_swap", 2, 3),)) as (proc, _):
        args = [a if a != "--no-verify" else "--verify"
                for a in cal_args(proc.mavlink_url, tmp_path)]
        rc, out = run_cli(*args)
    assert "stored: yes" in out, out
    assert rc == 1, f"a failed check drive must exit 1, got {rc}:\n{out}"
    assert "pots of wheels 2 and 3 swapped" in out, out
    assert re.search(r"^\s+2\s+FAIL: wheel 2 ", out, re.MULTILINE), out
    assert re.search(r"^\s+3\s+FAIL: wheel 3 ", out, re.MULTILINE), out
    for k in (1, 4):
        assert re.search(rf"^\s+{k}\s+(\S+\s+){{6}}\s*ok", out, re.MULTILINE), out
    assert "verify: FAILED (wheel 2, wheel 3)" in out, out


def test_verify_drive_reports_errors_and_catches_a_reversed_pot(sitl_binary, tmp_path):
    """A healthy robot passes the check drive, each pivot settling at its targets (the
    truth too); a pot then remounted the other way round on wheel 4 fails it by name."""
    from pivotrig.run.calverify import ANGLES_DEG, verify_drive

    truth = (-18.0, 22.0, 9.0, -30.0)
    with realtime_rig(sitl_binary, tmp_path / "p.bin", truth, jig=True) as (proc, rt):
        rc, out = run_cli(*cal_args(proc.mavlink_url, tmp_path))
        assert rc == 0, out
        link = MavLink(proc.mavlink_url)
        try:
            truth_at: list[list[float]] = []
            rep = verify_drive(link, wheels=(2,), progress=None,
                               on_settled=lambda: truth_at.append(
                                   [math.degrees(a) for a in rt.plant.angle_rad]))
            assert rep.ok, rep
            (chk,) = rep.wheels
            assert [s.target_deg for s in chk.steps] == list(ANGLES_DEG)
            for s, t in zip(chk.steps, truth_at, strict=True):
                assert abs(s.error_deg) <= 2.0 and s.direction_ok, chk
                # calibrated: the true angle is where the firmware believes it is
                assert abs(t[1] - s.target_deg) < 1.0, (s, t)
                assert all(abs(t[j]) < 1.0 for j in (0, 2, 3)), t  # the others stayed
            # the nudges turn wheel 2's own estimate; the limp ones only wobble by their
            # filtered pot noise (two differences of ~0.3 deg each)
            assert chk.response_deg[1] > 3.0 and all(
                abs(chk.response_deg[j]) < 2.0 for j in (0, 2, 3)), chk.response_deg
            rt.plant.inject_fault("pot_reversed", 4, rt.plant.t_s)
            rep = verify_drive(link, wheels=(1, 4), progress=None)
        finally:
            link.close()
    one, four = rep.wheels
    assert one.ok, one
    assert not rep.ok and not four.ok
    assert "reversed pot" in four.problem and four.steps == [], four

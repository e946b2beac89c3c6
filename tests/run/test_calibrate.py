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
                 reversed_wheel: int | None = None) -> Iterator[tuple[SitlProcess, RealtimePlant]]:
    gain = [0.0] * 4
    if reversed_wheel is not None:
        gain[reversed_wheel - 1] = -2.0  # K_C * (1 + g): a pot mounted the other way round
    cfg = PlantConfig(seed=seed, pot_noise_counts=NOISE, pot_offset_counts=tuple(offsets),
                      pot_gain_error=tuple(gain))
    proc = SitlProcess(binary=binary, lockstep=False, params_file=params_file)
    with proc:
        bus = PivotTcpBus(channel=proc.can_channel)
        rt = RealtimePlant(JigPlant(cfg, 1, jig=jig), bus)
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

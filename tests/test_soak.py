"""Load (issue 7): ten minutes of sim time with telemetry at 200 Hz,
MANUAL_CONTROL at 100 Hz and param traffic every second. On loopback nothing
may be lost (MAVLink sequence gaps, CAN frames) and the firmware's memory must
not grow."""

from __future__ import annotations

import contextlib
import math
import threading
from pathlib import Path

import pytest

from pivotrig.io.scenario import DriveInput, Event, FirmwareConfig, PlantConfig
from pivotrig.run.lockstep import LockstepRun
from pivotrig.run.targets import FirmwareTarget

pytestmark = [pytest.mark.sitl, pytest.mark.slow]
SOAK_S = 600.0


def _anon_kb(pid: int) -> int:
    """The process's own resident memory (RssAnon: heap, stack, data), in kB. Not VmRSS:
    that also counts file-backed pages (the binary's and libc's code), which the kernel
    maps in 64 kB and more at a time the first time a code path runs. One soak run read
    VmRSS 2208 kB for ten minutes, then 2296 kB in its last sample; sampled every 10 ms
    over whole soak runs, RssAnon stayed at 136-140 kB while RssFile moved by 40-56 kB
    as code paged in. That is not memory growing; a leak grows RssAnon."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("RssAnon:"):
            return int(line.split()[1])
    raise AssertionError("no RssAnon")


def test_ten_minute_soak_loses_nothing_and_does_not_grow(sitl_binary):
    fw = FirmwareConfig(mode="swerve", telemetry_hz=200)

    def stick(t: float) -> tuple[float, float, float]:
        return (0.6 * math.sin(0.7 * t), 0.6 * math.cos(0.31 * t), 0.3 * math.sin(0.13 * t))

    # param traffic: STEER_KD toggled every second
    events = [Event(float(i), "param", {"name": "STEER_KD", "value": 0.05 + 0.01 * (i % 2)})
              for i in range(1, int(SOAK_S))]
    drive = DriveInput(stick, SOAK_S, (), events, joy_hz=100)
    target = FirmwareTarget(fw.rate_hz, binary=str(sitl_binary))
    run = LockstepRun(fw, PlantConfig(pot_noise_counts=2.0), drive, target, progress=False)
    rss: list[int] = []
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(0.25):
            proc = target.proc.proc
            if proc is not None and proc.poll() is None:
                with contextlib.suppress(OSError, AssertionError):
                    rss.append(_anon_kb(proc.pid))

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    try:
        result = run.run()
    finally:
        stop.set()
        sampler.join()
    tel = result.record.telemetry
    ticks = int(SOAK_S * fw.rate_hz) + 1
    assert len(tel) == int(SOAK_S * 200) + 1, "a PIVOT_STATUS is missing"
    assert result.link_stats["mav_seq_gaps"] == 0, "MAVLink sequence gaps firmware -> rig"
    assert result.link_stats["mav_rx_bad"] == 0
    assert result.counters["mav_seq_gaps"] == 0, "MAVLink sequence gaps rig -> firmware"
    assert result.counters["mav_bad_crc"] == 0
    # every tick: POT_FEEDBACK + SIM_TICK in, STEER_CMD + DRIVE_CMD out
    assert result.counters["can_frames_rx"] >= 2 * (ticks - 1), result.counters
    assert result.counters["can_bad_frame"] == 0
    assert result.link_stats["can_frames_rx"] == 2 * ticks
    assert result.link_stats["can_bad_frames"] == 0
    assert result.params.get("STEER_KD") == pytest.approx(0.05 + 0.01 * ((int(SOAK_S) - 1) % 2))
    assert len(rss) >= 8, f"too few memory samples: {rss}"
    early = max(rss[1:len(rss) // 4 + 1])
    late = max(rss[-len(rss) // 4:])
    assert late <= early + 64, f"firmware memory (RssAnon) grew from {early} kB to {late} kB: {rss}"

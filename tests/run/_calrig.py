"""The calibration jig of the calibration tests: the plant, the firmware in lockstep around
it (run/stepper.py with a plant: the link's waits step both), and what the tests read
back. The real-time set-up (the same plant in RealtimePlant) is in test_calibrate.py."""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from pivotrig.cli import EXIT_ERROR, build_parser, calibrate_on
from pivotrig.errors import RigError
from pivotrig.io.mavlink import MavLink, read_param, set_param
from pivotrig.io.scenario import PlantConfig
from pivotrig.run.calibrate import JigPlant
from pivotrig.run.stepper import Stepper

NOISE = 3.0  # pot noise sigma, counts
CAL_TIME_MS = 1500  # 300 samples at 200 Hz: sigma/sqrt(n) = 0.17 counts, +-1 count = 5.8 sigma
CRAB_DEG = 30.0
SCENARIO_FOREIGN = Path(__file__).resolve().parents[2] / "scenarios" / "kf_noise.yaml"


def true_offsets(seed: int) -> tuple[float, ...]:
    """Offsets drawn uniformly within +-40 counts."""
    rng = np.random.default_rng(1000 + seed)
    return tuple(float(v) for v in rng.uniform(-40.0, 40.0, 4))


def crab_seeds(n: int = 2) -> list[int]:
    """Seeds whose largest true offset is >= 25 counts (6.6 deg): a visible error."""
    return [s for s in range(100) if max(abs(v) for v in true_offsets(s)) >= 25.0][:n]


def jig_plant(offsets, jig: bool, seed: int = 0, reversed_wheel: int | None = None,
              plant_cls: type[JigPlant] = JigPlant,
              faults: tuple[tuple[str, int, int | None], ...] = ()) -> JigPlant:
    """The plant on the jig: noise sigma NOISE, the given true offsets; reversed_wheel's
    pot mounted the other way round; faults (kind, wheel, other) active from the start."""
    gain = [0.0] * 4
    if reversed_wheel is not None:
        gain[reversed_wheel - 1] = -2.0  # K_C * (1 + g): a pot mounted the other way round
    cfg = PlantConfig(seed=seed, pot_noise_counts=NOISE, pot_offset_counts=tuple(offsets),
                      pot_gain_error=tuple(gain))
    plant = plant_cls(cfg, 1, jig=jig)
    for kind, wheel, other in faults:
        plant.inject_fault(kind, wheel, 0.0, other=other)
    return plant


@contextmanager
def lockstep_rig(binary: Path, params_file: Path, plant: JigPlant) -> Iterator[Stepper]:
    """pivot-sitl in lockstep closed through the plant; its link (st.link) runs the
    firmware and the plant whenever the rig waits on it. No sticks are sent: as a
    ground station that only calibrates (`pivotrig sitl --jig` and `pivotrig calibrate`)."""
    with Stepper(binary=str(binary), plant=plant, params_file=params_file,
                 neutral_at_start=False) as st:
        yield st


def read_offsets(link: MavLink) -> list[float]:
    return [read_param(link, f"POT{k}_OFS") for k in range(1, 5)]


def set_params(link: MavLink, values: dict[str, float]) -> None:
    for name, v in values.items():
        assert set_param(link, name, v) == pytest.approx(v, abs=1e-4), name


def cal_args(tmp_path: Path, *extra: str, url: str = "tcp:127.0.0.1:5760") -> list[str]:
    """`pivotrig calibrate` as the pit-crew tests run it (no check drive unless asked)."""
    return ["calibrate", "--yes", "--no-verify", "--url", url, "--cal-time-ms",
            str(CAL_TIME_MS), "--history-file", str(tmp_path / "history.csv"), "--robot",
            "test-bot", *extra]


def run_calibrate(st: Stepper, argv: list[str], capsys) -> tuple[int, str]:
    """`pivotrig calibrate ARGV` (the CLI's own code after the link is open) on the
    lockstep rig's link; (exit code, what it printed). A RigError is one line and exit 2,
    as the CLI's main has it."""
    args = build_parser().parse_args(argv)
    capsys.readouterr()
    try:
        rc = calibrate_on(st.link, args)
    except RigError as e:
        print(f"pivotrig: error: {e}", file=sys.stderr)
        rc = EXIT_ERROR
    cap = capsys.readouterr()
    return rc, cap.out + cap.err


def crab_error_deg(st: Stepper, hold_s: float = 2.5,
                   window_s: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Hold the stick at CRAB_DEG; per wheel mean and RMS of (truth - setpoint) over the
    last window_s, truth sampled as each PIVOT_STATUS arrives."""
    link, plant = st.link, st.plant
    assert plant is not None
    a = math.radians(CRAB_DEG)
    x, y = -math.sin(a), math.cos(a)  # alpha = atan2(-x, y)
    errs: list[list[float]] = []
    link.manual_control(0.0, 0.0, 0.0)  # the sticks at rest first: the boot wait ends
    t0 = link.clock()
    next_js = 0.0
    while (now := link.clock() - t0) < hold_s:
        if now >= next_js:
            link.heartbeat()
            link.manual_control(x, y, 0.0)
            next_js = now + 0.02
        for m in link.poll(0.005):
            if m.get_type() == "PIVOT_STATUS" and now > hold_s - window_s:
                truth = list(plant.angle_rad)
                errs.append([math.degrees(truth[k] - m.setpoint_rad[k]) for k in range(4)])
                sp = [math.degrees(v) for v in m.setpoint_rad]
                assert all(abs(s - CRAB_DEG) < 0.01 for s in sp), f"setpoints {sp}"
    e = np.array(errs)
    assert len(e) > 20, f"only {len(e)} PIVOT_STATUS samples in the window"
    return e.mean(axis=0), np.sqrt((e ** 2).mean(axis=0))


class AligningJig(JigPlant):
    """The operator still turning wheel 3 straight: it sweeps from 30 deg to 0 over
    ALIGN_S of plant time, then the jig holds it at 0 like the others."""

    ALIGN_S = 3.0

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

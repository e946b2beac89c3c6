"""Fixtures of the io tests: a short scripted drive for the log formats' runs."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

STEP = """\
name: {name}
duration_s: {duration_s}
firmware: {{mode: crab, orientation: 1, lft: 1, steering: table, telemetry_hz: {telemetry_hz}}}
plant: {{seed: 1, pot_noise_counts: 0.0}}
joystick:
  - {{t_s: 0.0, x: 0.0, y: 0.6}}
  - {{t_s: 0.5, x: 0.0, y: 0.6}}
  - {{t_s: 0.5, x: -0.6, y: 0.0}}
"""


@pytest.fixture
def step_scenario(tmp_path: Path) -> Callable[[str, float, int], Path]:
    """make(name, duration_s, telemetry_hz) -> a scenario file: ahead at 0.6, then a step
    to full left at 0.5 s, in crab mode, on a noiseless plant."""

    def make(name: str, duration_s: float, telemetry_hz: int) -> Path:
        path = tmp_path / f"{name}.yaml"
        path.write_text(STEP.format(name=name, duration_s=duration_s,
                                    telemetry_hz=telemetry_hz))
        return path
    return make

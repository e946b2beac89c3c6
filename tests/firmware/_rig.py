"""Every name the firmware-behaviour tests take from the rig, in one place.

The rig package is being reorganised into sub-packages; when its module paths move, only
these imports change. The tests use the rig's public surface where it is cheap: the
``pivotrig run`` command line (in-process), its ``report.json`` and the run's arrays.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml

from pivotrig.cli import main as cli_main
from pivotrig.io.scenario import load_scenario
from pivotrig.protocol import FLAGS as FLAG_BITS
from pivotrig.protocol import K_C
from pivotrig.run.lockstep import run_scenario
from pivotrig.run.stepper import Stepper

__all__ = ["FLAG_BITS", "K_C", "Stepper", "lockstep", "pivotrig_run"]


def _write(tmp_path: Path, scenario: dict[str, Any]) -> Path:
    path = tmp_path / f"{scenario['name']}.yaml"
    path.write_text(yaml.safe_dump(scenario, sort_keys=False))
    return path


def pivotrig_run(scenario: dict[str, Any], tmp_path: Path, binary: Path) -> dict[str, Any]:
    """``pivotrig run`` on a scenario written into tmp_path (lockstep SITL); its
    report.json. Exit codes 0 and 1 (an expectation failed) both give the report."""
    path = _write(tmp_path, scenario)
    out = tmp_path / f"{scenario['name']}.out"
    rc = cli_main(["run", str(path), "--out", str(out), "--firmware", str(binary),
                  "--no-progress"])
    assert rc in (0, 1), f"pivotrig run {path} exited {rc} (bad input or rig error)"
    return json.loads((out / "report.json").read_text())


def lockstep(scenario: dict[str, Any], tmp_path: Path, binary: Path) -> dict[str, Any]:
    """A lockstep SITL run of a scenario written into tmp_path; the run's arrays
    (telemetry at the telemetry rate, plant truth, odometry...) as the bag holds them."""
    path = _write(tmp_path, scenario)
    result, _ = run_scenario(load_scenario(path), tmp_path / f"{scenario['name']}.out",
                             progress=False, binary=str(binary))
    return result.record.arrays()

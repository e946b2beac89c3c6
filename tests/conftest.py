"""Shared fixtures: the firmware under test, free ports, output folders."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = REPO / "scenarios"


@pytest.fixture(scope="session")
def sitl_binary() -> Path:
    path = Path(os.environ.get("PIVOT_SITL", REPO / "build" / "bin" / "pivot-sitl"))
    if not path.exists():
        pytest.fail(f"{path} is missing: build the firmware with `make` first")
    return path


@pytest.fixture(scope="session")
def host_lib() -> Path:
    path = Path(os.environ.get("PIVOT_HOST_LIB", REPO / "build" / "lib" / "libpivot_host.so"))
    if not path.exists():
        pytest.fail(f"{path} is missing: build the firmware with `make` first")
    return path

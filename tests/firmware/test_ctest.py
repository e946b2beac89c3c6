"""The firmware's C unit tests (CTest, `make test-c`), one pytest item per test program,
so that they shard and land in the JUnit XML with the rest of the suite. The programs
are the ones CMake builds from firmware/tests/test_*.c."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BUILD = Path(os.environ.get("PIVOT_BUILD", REPO / "build"))
PROGRAMS = sorted(p.stem for p in (REPO / "firmware" / "tests").glob("test_*.c"))


def test_programs_found() -> None:
    assert PROGRAMS, "no firmware/tests/test_*.c"


@pytest.mark.parametrize("program", PROGRAMS)
def test_ctest(program: str) -> None:
    if not (BUILD / "CTestTestfile.cmake").is_file():
        pytest.fail(f"{BUILD} has no CTest build: build the firmware with `make` first")
    ctest = shutil.which("ctest")
    assert ctest, "ctest is not installed (`make deps`)"
    proc = subprocess.run([ctest, "--output-on-failure", "--no-tests=error",
                           "-R", f"^{program}$"], cwd=BUILD, capture_output=True, text=True,
                          timeout=600, check=False)
    assert proc.returncode == 0, f"ctest {program} failed:\n{proc.stdout}\n{proc.stderr}"

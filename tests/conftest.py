"""Shared fixtures: the firmware under test, free ports, output folders."""

from __future__ import annotations

import ctypes
import os
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import settings

# Property tests draw the same examples on every run (derandomize): the suite is
# deterministic, as every other test here. HYPOTHESIS_PROFILE=explore draws new
# random examples instead, to hunt for new counterexamples by hand.
settings.register_profile("repeatable", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = REPO / "scenarios"


def _built(env: str, default: Path) -> Path:
    """A build product ($env overrides the default); the test fails if it is missing."""
    path = Path(os.environ.get(env, default))
    if not path.exists():
        pytest.fail(f"{path} is missing: build the firmware with `make` first")
    return path


@pytest.fixture(scope="session")
def sitl_binary() -> Path:
    return _built("PIVOT_SITL", REPO / "build" / "bin" / "pivot-sitl")


@pytest.fixture(scope="session")
def host_lib() -> Path:
    return _built("PIVOT_HOST_LIB", REPO / "build" / "lib" / "libpivot_host.so")


@pytest.fixture(scope="session")
def host_so(host_lib: Path) -> ctypes.CDLL:
    """The host library (the firmware core built for this machine) with its reset and
    param calls declared; a test module declares the other calls it uses."""
    so = ctypes.CDLL(str(host_lib))
    so.host_reset.argtypes = [ctypes.c_uint32]
    so.host_param_set.argtypes = [ctypes.c_char_p, ctypes.c_float]
    so.host_param_set.restype = ctypes.c_int
    so.host_param_get.argtypes = [ctypes.c_char_p]
    so.host_param_get.restype = ctypes.c_float
    return so


@pytest.fixture(scope="session")
def param_default(host_so: ctypes.CDLL) -> Callable[[str], float]:
    """``param_default(NAME)``: the firmware's default for a param, as the built firmware
    has it (the host library after a reset), so no test restates a default."""
    so = host_so

    def get(name: str) -> float:
        so.host_reset(200)
        value = so.host_param_get(name.encode())
        if so.host_param_set(name.encode(), value) == -1:  # -1: no such name
            raise KeyError(f"{name}: not a firmware param")
        return value

    return get


# --- firmware targets (issue 8): pytest --target sitl|qemu --------------------------

M4_IMAGE = Path(os.environ.get("PIVOT_M4_ELF", REPO / "build-m4" / "pivot-m4.elf"))


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--target", choices=("sitl", "qemu"), default="sitl",
                     help="where integration tests run the firmware: sitl (pivot-sitl, "
                     "default) or qemu (build-m4/pivot-m4.elf under qemu-system-arm)")


def qemu_missing() -> str | None:
    """Why the QEMU target cannot run here, or None."""
    import shutil

    qemu = os.environ.get("PIVOT_QEMU", "qemu-system-arm")
    if shutil.which(qemu) is None:
        return f"{qemu} is not installed (apt-get install qemu-system-arm, or `make deps`)"
    if not M4_IMAGE.exists():
        return f"{M4_IMAGE} is missing: build it with `make firmware-m4`"
    return None


class Target:
    """The firmware target of a test: ``run_scenario(scn, out, **target.run_kwargs())``."""

    def __init__(self, name: str, binary: Path) -> None:
        self.name = name
        self.binary = binary

    def run_kwargs(self) -> dict[str, str]:
        return {"target": self.name, "binary": str(self.binary)}

    def __repr__(self) -> str:
        return f"Target({self.name!r}, {str(self.binary)!r})"


@pytest.fixture(scope="session")
def target(request: pytest.FixtureRequest) -> Target:
    """The target chosen with --target; a QEMU target that cannot run here skips."""
    name = request.config.getoption("--target")
    if name == "qemu":
        why = qemu_missing()
        if why is not None:
            pytest.skip(f"--target qemu: {why}")
        return Target("qemu", M4_IMAGE)
    return Target("sitl", request.getfixturevalue("sitl_binary"))


@pytest.fixture(scope="session")
def qemu_target() -> Target:
    """The QEMU target whatever --target says (tests/test_qemu.py); skips when absent."""
    why = qemu_missing()
    if why is not None:
        pytest.skip(why)
    return Target("qemu", M4_IMAGE)

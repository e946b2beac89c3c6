"""Fixtures of the firmware-behaviour tests (helpers in _core.py, rig imports in _rig.py)."""

from __future__ import annotations

import ctypes

import pytest
from _core import Core, declare


@pytest.fixture(scope="session")
def core(host_so: ctypes.CDLL) -> Core:
    """The control step of the host library, one step at a time (``_core.Core``)."""
    return declare(host_so)

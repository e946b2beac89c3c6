"""The control step of the C core (the host library, ``host_so``) driven one step at a
time from Python, with pots placed at given angles: the firmware-behaviour tests' helper."""

from __future__ import annotations

import ctypes
import math
from collections.abc import Sequence
from dataclasses import dataclass

from _rig import K_C

F4 = ctypes.c_float * 4
U4 = ctypes.c_uint16 * 4
RATE_HZ = 200
DT_US = 1_000_000 // RATE_HZ


def counts_at(angle_rad: float, offset_counts: float = 0.0) -> int:
    """The pot reading of a pivot at angle_rad with that offset (c = 512 - K_c a + ofs)."""
    return round(512.0 - K_C * angle_rad + offset_counts)


@dataclass
class Step:
    setpoint: list[float]
    estimate: list[float]
    steer: list[float]
    drive: list[float]
    flags: int


class Core:
    """One controller (the host library's app instance): params by name, and control
    steps at 200 Hz from t = 0 with given pot counts and failsafe flags."""

    def __init__(self, so: ctypes.CDLL) -> None:
        self.so = so
        self.now_us = 0

    def reset(self, **params: float) -> Core:
        self.so.host_reset(RATE_HZ)
        self.now_us = 0
        self.set(**params)
        return self

    def set(self, **params: float) -> None:
        for name, value in params.items():
            rc = self.so.host_param_set(name.encode(), float(value))
            assert rc == 0, f"host_param_set({name}, {value}) returned {rc}"

    def get(self, name: str) -> float:
        return float(self.so.host_param_get(name.encode()))

    def step(self, x: float = 0.0, y: float = 0.0, r: float = 0.0, *,
             counts: Sequence[int] | None = None, angles: Sequence[float] | None = None,
             inhibit: int = 0) -> Step:
        if counts is None:
            counts = [counts_at(a) for a in (angles if angles is not None else [0.0] * 4)]
        sp, est, steer, drive = F4(), F4(), F4(), F4()
        flags = ctypes.c_uint32()
        self.so.host_control_step_inhibit(x, y, r, U4(*counts), inhibit, self.now_us, sp, est,
                                          steer, drive, ctypes.byref(flags))
        self.now_us += DT_US
        return Step(list(sp), list(est), list(steer), list(drive), flags.value)


MODES = {"crab": 1, "snake": 2, "auto": 3, "tank": 4, "swerve": 5}
DEG = math.pi / 180.0


def declare(so: ctypes.CDLL) -> Core:
    """Declare the control-step call of the host library; a Core over it."""
    so.host_control_step_inhibit.argtypes = [
        ctypes.c_float, ctypes.c_float, ctypes.c_float, U4, ctypes.c_uint32, ctypes.c_uint64,
        F4, F4, F4, F4, ctypes.POINTER(ctypes.c_uint32)]
    so.host_control_step_inhibit.restype = None
    return Core(so)

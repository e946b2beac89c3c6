"""Property tests of the drive modes on the C core (issue 3), through ctypes on the host
build (libpivot_host.so): any joystick input (including +-1, out of range, NaN, inf), any
mode, orientation, LFT, steering and soft limit, any history of changes in between.

Invariants, every step: no pivot setpoint outside the soft limit (ARC_LIM_DEG), nothing
NaN, drive and steer commands in [-1, 1]. The pivots follow the steer commands through a
crude rate-limited model so that the history (arc choices, held angles, interlock) is the
firmware's own.
"""

from __future__ import annotations

import ctypes
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

K_C = 1024.0 / (1.5 * math.pi)
RATE_HZ = 200
DT_US = 1_000_000 // RATE_HZ
PIVOT_RATE_RADS = 8.0  # model: full steer command turns the pivot at this rate

F4 = ctypes.c_float * 4
U4 = ctypes.c_uint16 * 4


@pytest.fixture(scope="module")
def lib(host_so):
    so = host_so
    so.host_control_step.argtypes = [ctypes.c_float, ctypes.c_float, ctypes.c_float, U4,
                                     ctypes.c_uint64, F4, F4, F4, F4,
                                     ctypes.POINTER(ctypes.c_uint32)]
    so.host_drive.argtypes = [ctypes.c_float, ctypes.c_float, ctypes.c_float, F4, F4, F4,
                              ctypes.POINTER(ctypes.c_uint32)]
    return so


# Stick axes: anything a float32 can hold, with the edges drawn often.
EDGES = [0.0, 1.0, -1.0, 0.05, -0.05, 0.95, -0.95, 1.0000001, -1.5, 7.0, 1e30, -1e30,
         math.nan, math.inf, -math.inf]
AXIS = st.one_of(st.sampled_from(EDGES), st.floats(-1.0, 1.0, width=32),
                 st.floats(allow_nan=True, allow_infinity=True, width=32))

CHANGE = st.one_of(
    st.tuples(st.just("DRV_MODE"), st.integers(1, 5)),
    st.tuples(st.just("DRV_ORIENT"), st.integers(1, 4)),
    st.tuples(st.just("DRV_LFT"), st.sampled_from([-1, 1])),
    st.tuples(st.just("STEER_TABLE"), st.integers(0, 1)),
    st.tuples(st.just("ARC_LIM_DEG"), st.floats(90.0, 135.0, width=32)),
)

STEP = st.tuples(AXIS, AXIS, AXIS, st.integers(1, 40), st.one_of(st.none(), CHANGE))

START = st.fixed_dictionaries({
    "DRV_MODE": st.integers(1, 5),
    "DRV_ORIENT": st.integers(1, 4),
    "DRV_LFT": st.sampled_from([-1, 1]),
    "STEER_TABLE": st.integers(0, 1),
    "ARC_LIM_DEG": st.floats(90.0, 135.0, width=32),
})


def _set(lib, name: str, value: float) -> None:
    rc = lib.host_param_set(name.encode(), float(value))
    assert rc == 0, f"host_param_set({name}, {value}) returned {rc}"


def _counts(angle: float) -> int:
    return max(0, min(1023, round(512.0 - K_C * angle)))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(start=START, initial=st.lists(st.floats(-2.3, 2.3), min_size=4, max_size=4),
       steps=st.lists(STEP, min_size=1, max_size=12))
def test_no_setpoint_outside_the_soft_limit_and_no_nan(lib, start, initial, steps):
    lib.host_reset(RATE_HZ)
    for name, value in start.items():
        _set(lib, name, value)
    angle = list(initial)
    sp, est, steer, drive = F4(), F4(), F4(), F4()
    flags = ctypes.c_uint32()
    now = 0
    for n_step, (x, y, r, repeat, change) in enumerate(steps):
        if change is not None:
            _set(lib, *change)
        lim = math.radians(lib.host_param_get(b"ARC_LIM_DEG"))
        where = (f"step {n_step} (x={x!r}, y={y!r}, r={r!r}, mode "
                 f"{lib.host_param_get(b'DRV_MODE'):g}, orientation "
                 f"{lib.host_param_get(b'DRV_ORIENT'):g}, steering "
                 f"{lib.host_param_get(b'STEER_TABLE'):g}, lim {math.degrees(lim):.2f} deg)")
        for _ in range(repeat):
            lib.host_control_step(x, y, r, U4(*(_counts(a) for a in angle)), now, sp, est,
                                  steer, drive, ctypes.byref(flags))
            now += DT_US
            for k in range(4):
                assert math.isfinite(sp[k]), f"wheel {k + 1}: setpoint {sp[k]} at {where}"
                assert abs(sp[k]) <= lim + 1e-6, (
                    f"wheel {k + 1}: setpoint {math.degrees(sp[k]):.3f} deg outside "
                    f"±{math.degrees(lim):.3f} at {where}")
                assert math.isfinite(drive[k]) and -1.0 <= drive[k] <= 1.0, (
                    f"wheel {k + 1}: drive {drive[k]} at {where}")
                assert math.isfinite(steer[k]) and -1.0 <= steer[k] <= 1.0, (
                    f"wheel {k + 1}: steer {steer[k]} at {where}")
                angle[k] += steer[k] * PIVOT_RATE_RADS * DT_US * 1e-6
                angle[k] = max(-2.356, min(2.356, angle[k]))


@settings(max_examples=300, deadline=None)
@given(start=START, sticks=st.lists(st.tuples(AXIS, AXIS, AXIS), min_size=1, max_size=20),
       estimate=st.lists(st.floats(-2.375, 2.375, width=32), min_size=4, max_size=4))
def test_drive_module_outputs_stay_in_bounds(lib, start, sticks, estimate):
    """The drive module alone (module states before the control step)."""
    lib.host_reset(RATE_HZ)
    for name, value in start.items():
        _set(lib, name, value)
    lim = math.radians(lib.host_param_get(b"ARC_LIM_DEG"))
    ang, spd = F4(), F4()
    limited = ctypes.c_uint32()
    for x, y, r in sticks:
        lib.host_drive(x, y, r, F4(*estimate), ang, spd, ctypes.byref(limited))
        for k in range(4):
            assert math.isfinite(ang[k]) and abs(ang[k]) <= lim + 1e-6, (
                f"wheel {k + 1}: angle {ang[k]} for stick ({x}, {y}, {r}), {start}")
            assert math.isfinite(spd[k]) and -1.0 <= spd[k] <= 1.0, (
                f"wheel {k + 1}: speed {spd[k]} for stick ({x}, {y}, {r}), {start}")

"""The params whose bounds and defaults other documents state (issue 21: the table's
own parser, as tests/test_params_sitl.py reads it, agrees with any change to the table,
so these values are pinned against their documents here, on the core).

- docs/internals.md, Failsafes: FS_LINK_MS 250 (20..10000), FS_CAN_MS 50 (5..10000),
  FS_GCS_MS 3000 (100..60000), STALL_MS 500 (50..10000), STALL_CMD 0.5 (0.05..1); the
  pot band POT_MIN 4 .. POT_MAX 1019 (tests/firmware/test_pot_band).
- docs/internals.md, Calibration: CAL_NOISE_MAX 10 counts (0.1..50); POT1..4_OFS
  within ±200 counts, the bound `pivotrig params load` checks a file against
  (io/calrecord.OFFSET_LIMIT): every offset the rig sends the firmware takes, and the
  firmware takes none the rig refuses.
- docs/internals.md, Parameters: DRV_MODE 1..5, DRV_ORIENT 1..4, DRV_LFT ±1,
  STEER_TABLE 0..1, KF_ENABLE 0..1.
- firmware/core/arc.h: the soft limit must be in [pi/2, 3pi/4]: ARC_LIM_DEG 90..135,
  default 130 (architecture: "no pivot ever leaves its 270° arc").
- firmware/core/filter.h: KF_GATE 0 turns the innovation gate off.
- docs/internals.md, Parameters: a rejected PARAM_SET is answered with a STATUSTEXT
  saying why and the bounds (SITL, stepped): "NAME range MIN..MAX", reals with 3
  decimals, whole-number params with none.
"""

from __future__ import annotations

import ctypes

import pytest
from _core import counts_at
from _rig import Stepper

from pivotrig.io.calrecord import OFFSET_LIMIT, POT_PARAMS

DEFAULTS = {"FS_LINK_MS": 250.0, "FS_CAN_MS": 50.0, "FS_GCS_MS": 3000.0, "STALL_MS": 500.0,
            "STALL_CMD": 0.5, "POT_MIN": 4.0, "POT_MAX": 1019.0, "ARC_LIM_DEG": 130.0,
            "KF_ENABLE": 1.0, "CAL_NOISE_MAX": 10.0}
RANGES = {"DRV_MODE": (1.0, 5.0), "DRV_ORIENT": (1.0, 4.0), "DRV_LFT": (-1.0, 1.0),
          "STEER_TABLE": (0.0, 1.0), "KF_ENABLE": (0.0, 1.0), "ARC_LIM_DEG": (90.0, 135.0),
          "FS_LINK_MS": (20.0, 10000.0), "FS_CAN_MS": (5.0, 10000.0),
          "FS_GCS_MS": (100.0, 60000.0), "STALL_MS": (50.0, 10000.0),
          "STALL_CMD": (0.05, 1.0), "CAL_NOISE_MAX": (0.1, 50.0),
          **{name: (-OFFSET_LIMIT, OFFSET_LIMIT) for name in POT_PARAMS}}
REAL = {"ARC_LIM_DEG", "STALL_CMD", "CAL_NOISE_MAX", *POT_PARAMS}  # the others: whole numbers
PARAMS_ERANGE = -3  # params_set: outside [min, max] (params.h)


@pytest.mark.parametrize("name", list(DEFAULTS))
def test_documented_default(param_default, name):
    assert param_default(name) == pytest.approx(DEFAULTS[name]), name


@pytest.mark.parametrize("name", list(RANGES))
def test_documented_range_is_accepted_and_nothing_beyond(core, name):
    lo, hi = RANGES[name]
    step = 0.01 if name in REAL else 1.0  # whole-number params: the next value
    for value in (lo, hi):
        core.reset()
        assert core.so.host_param_set(name.encode(), value) == 0, f"{name} = {value}"
        assert core.get(name) == pytest.approx(value, rel=1e-6)  # float32 of 0.05, 0.1
    for value in (lo - step, hi + step):
        core.reset()
        before = core.get(name)
        rc = core.so.host_param_set(name.encode(), value)
        assert rc == PARAMS_ERANGE, f"{name} = {value}: params_set returned {rc}"
        assert core.get(name) == before, f"{name} changed by a rejected set"


def test_kf_gate_zero_turns_the_gate_off(core, host_so):
    """A 100-count jump (0.46 rad, ~30 sigma of the settled filter) is rejected with the
    default gate (5 sigma) and taken with KF_GATE = 0."""
    host_so.host_filter_rejects.argtypes = [ctypes.c_int]
    host_so.host_filter_rejects.restype = ctypes.c_uint32
    for gate, rejected in ((5.0, True), (0.0, False)):
        core.reset(KF_GATE=gate)
        for _ in range(100):
            core.step(counts=[counts_at(0.0)] * 4)
        core.step(counts=[counts_at(0.0) + 100] * 4)
        n = host_so.host_filter_rejects(0)
        assert (n > 0) == rejected, f"KF_GATE = {gate}: {n} rejects after the jump"


@pytest.mark.sitl
def test_rejected_set_names_the_bounds(sitl_binary):
    with Stepper(binary=str(sitl_binary)) as st:
        st.tick(2)
        for name, value, bounds in (("STEER_KP", 60.0, "0.000..50.000"),
                                    ("ARC_LIM_DEG", 80.0, "90.000..135.000"),
                                    ("FS_CAN_MS", 1.0, "5..10000")):
            st.link.param_set(name, value)
            st.tick()
            texts = st.texts()
            assert any(t.startswith(name) and "out of range" in t for t in texts), texts
            assert f"{name} range {bounds}" in texts, (
                f"{name} = {value} rejected: no STATUSTEXT '{name} range {bounds}' in {texts}")


def _table(so: ctypes.CDLL) -> list[tuple[str, int, float, float, float]]:
    so.host_param_def.argtypes = [ctypes.c_uint16, ctypes.c_char_p,
                                  ctypes.POINTER(ctypes.c_uint8)] + [
                                      ctypes.POINTER(ctypes.c_float)] * 3
    so.host_param_def.restype = ctypes.c_int
    out, i = [], 0
    while True:
        name = ctypes.create_string_buffer(17)
        kind, lo, hi, d = ctypes.c_uint8(), ctypes.c_float(), ctypes.c_float(), ctypes.c_float()
        if so.host_param_def(i, name, *(ctypes.byref(v) for v in (kind, lo, hi, d))) != 0:
            return out
        out.append((name.value.decode(), kind.value, lo.value, hi.value, d.value))
        i += 1


def test_every_params_bounds_hold_its_default_and_whole_ones_are_whole(core, host_so):
    """The table's own consistency, as the firmware holds it: min <= default <= max; a
    whole-number param has whole bounds and default (a fractional bound would make its
    edge value unsettable); both bounds are accepted, and beyond them nothing."""
    table = _table(host_so)
    assert len(table) >= 30 and len({t[0] for t in table}) == len(table)
    for name, kind, lo, hi, d in table:
        assert lo <= d <= hi, f"{name}: default {d} outside [{lo}, {hi}]"
        if kind == 1:
            assert all(float(v).is_integer() for v in (lo, hi, d)), f"{name}: {lo} {hi} {d}"
        for value in (lo, hi):
            core.reset()
            assert host_so.host_param_set(name.encode(), value) == 0, f"{name} = {value}"
        span = max(hi - lo, 1.0) * 1e-3 if kind == 0 else 1.0
        for value in (lo - span, hi + span):
            assert host_so.host_param_set(name.encode(), value) == PARAMS_ERANGE, (
                f"{name} = {value} beyond [{lo}, {hi}] accepted")


SIGNED = {*POT_PARAMS, "DRV_LFT"}  # offsets in counts either way; DRV_LFT is a sign


def test_only_the_offsets_and_drv_lft_take_a_negative_value(core, host_so):
    """A deadband, gain, time, variance, rate, count or mode below 0 means nothing, and
    a negative JOY_DEADBAND (a slip for 0.05) would be no deadband at all: the stick's
    rest noise would drive. So params_set refuses a value just below 0 for every param
    but the signed ones and leaves the param as it was; the signed ones take -1."""
    table = _table(host_so)
    assert SIGNED.issubset(t[0] for t in table), "a signed param is not in the table"
    for name, kind, *_ in table:
        value = -1.0 if kind == 1 or name in SIGNED else -1e-3
        core.reset()
        before = core.get(name)
        rc = host_so.host_param_set(name.encode(), value)
        if name in SIGNED:
            assert rc == 0, f"{name} = {value}: params_set returned {rc}"
            continue
        assert rc == PARAMS_ERANGE, f"{name} = {value}: params_set returned {rc}"
        assert core.get(name) == before, f"{name} changed by a rejected set"

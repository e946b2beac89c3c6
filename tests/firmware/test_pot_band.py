"""The pot's valid band (issue 21, behaviour 4), on the C core's control step.

A reading in [POT_MIN, POT_MAX] counts is a pot: exactly POT_MIN or POT_MAX is still
valid (no flag, the estimate follows it). One count beyond either edge is a broken wire
or a short: that wheel's POT_FAULT flag, its steering motor off, drive off, and the
estimate left where it was. Checked at the defaults (4 and 1019) and at a narrowed band
(POT_MIN = 50, POT_MAX = 900), so the edges are the params', not constants.
"""

from __future__ import annotations

import pytest
from _core import counts_at
from _rig import FLAG_BITS, K_C

POT_FAULT = [FLAG_BITS[f"pot_fault_{k + 1}"] for k in range(4)]
ANY_POT_FAULT = sum(POT_FAULT)
# a stick forward (y = 0.6): crab drives every wheel at 0.6 straight ahead
FORWARD = {"x": 0.0, "y": 0.6}
STRAIGHT = counts_at(0.0)  # 512 counts


def _settle(core, counts):
    """Steps at the given readings until the filters sit on them (0.5 s)."""
    for _ in range(100):
        s = core.step(**FORWARD, counts=counts)
    return s


@pytest.mark.parametrize("band", [None, (50, 900)], ids=["default", "narrowed"])
@pytest.mark.parametrize("wheel", range(4))
def test_reading_at_either_edge_is_valid(core, band, wheel):
    core.reset(**({} if band is None else {"POT_MIN": band[0], "POT_MAX": band[1]}))
    lo, hi = int(core.get("POT_MIN")), int(core.get("POT_MAX"))
    assert (lo, hi) == (band or (4, 1019))
    for edge in (lo, hi):
        core.reset(**({} if band is None else {"POT_MIN": band[0], "POT_MAX": band[1]}))
        counts = [STRAIGHT] * 4
        counts[wheel] = edge
        first = core.step(**FORWARD, counts=counts)
        # the first valid reading starts the filter: the estimate is (512 - c) / K_c
        assert first.estimate[wheel] == pytest.approx((512 - edge) / K_C, abs=1e-4), (
            f"wheel {wheel + 1} at {edge} counts")
        for _ in range(100):  # 0.5 s at the edge: never a fault
            s = core.step(**FORWARD, counts=counts)
            assert s.flags & ANY_POT_FAULT == 0, (
                f"wheel {wheel + 1} reading {edge} (band [{lo}, {hi}]): flags {s.flags:#x}")


@pytest.mark.parametrize("band", [None, (50, 900)], ids=["default", "narrowed"])
@pytest.mark.parametrize("wheel", range(4))
def test_one_count_beyond_either_edge_is_a_pot_fault(core, band, wheel):
    core.reset(**({} if band is None else {"POT_MIN": band[0], "POT_MAX": band[1]}))
    lo, hi = int(core.get("POT_MIN")), int(core.get("POT_MAX"))
    for beyond in (lo - 1, hi + 1):
        core.reset(**({} if band is None else {"POT_MIN": band[0], "POT_MAX": band[1]}))
        ok = _settle(core, [STRAIGHT] * 4)
        assert ok.flags & ANY_POT_FAULT == 0 and min(abs(d) for d in ok.drive) > 0.5
        counts = [STRAIGHT] * 4
        counts[wheel] = beyond
        s = core.step(**FORWARD, counts=counts)
        where = f"wheel {wheel + 1} reading {beyond} (band [{lo}, {hi}])"
        assert s.flags & ANY_POT_FAULT == POT_FAULT[wheel], f"{where}: flags {s.flags:#x}"
        assert s.steer[wheel] == 0.0, f"{where}: steering {s.steer[wheel]}"
        assert s.drive == [0.0] * 4, f"{where}: drive {s.drive}"
        # the estimate is held (straight ahead), not taken from the bad reading
        assert abs(s.estimate[wheel]) < 0.5 / K_C, f"{where}: estimate {s.estimate[wheel]}"

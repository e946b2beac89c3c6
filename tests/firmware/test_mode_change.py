"""A mode change starts the new mode's arc choices fresh (issue 21, behaviour 3), on the
C core's control step, for every pair (from-mode, to-mode).

History in the old mode: the stick straight back for 0.1 s with the pivots straight
ahead, so crab and swerve reverse every wheel (setpoint 0°, rolling backwards: checked);
then the pivots sit at +80° with the stick centred for 0.1 s. Then the mode changes and
the stick points at 100° (left of straight ahead, past 90°). A fresh choice from
pivots at 80° takes 100° directly (20° away) rather than reversed -80° (160° away); a
carried-over reversal would give -80°. The first setpoints and drive commands after the
switch must equal those of a controller started in the new mode with the pivots at 80°
and the same stick, so nothing else is carried over either. The filter is bypassed
(KF_ENABLE = 0: the estimate is the reading), so both controllers see the same angles.
"""

from __future__ import annotations

import itertools
import math

import pytest
from _core import DEG, MODES

PAIRS = [(a, b) for a, b in itertools.permutations(MODES, 2)]
BACK = (0.0, -0.8)
PROBE = (-0.8 * math.sin(100.0 * DEG), 0.8 * math.cos(100.0 * DEG))  # direction 100°
AT_80 = [80.0 * DEG] * 4
WIRING = [1, -1, -1, 1]


def _fresh(core, mode):
    core.reset(DRV_MODE=MODES[mode], KF_ENABLE=0)
    core.step(angles=AT_80)
    return core.step(*PROBE, angles=AT_80)


@pytest.mark.parametrize("pair", PAIRS, ids=[f"{a}-to-{b}" for a, b in PAIRS])
def test_first_setpoints_after_a_mode_change_are_chosen_fresh(core, pair):
    old, new = pair
    core.reset(DRV_MODE=MODES[old], KF_ENABLE=0)
    for _ in range(20):
        s = core.step(*BACK, angles=[0.0] * 4)
    if old in ("crab", "swerve"):  # the precondition: every wheel reversed
        assert s.setpoint == pytest.approx([0.0] * 4, abs=1e-6)
        assert all(d * w < 0 for d, w in zip(s.drive, WIRING, strict=True)), \
            f"{old}: not reversed {s.drive}"
    for _ in range(20):
        core.step(angles=AT_80)
    core.set(DRV_MODE=MODES[new])
    first = core.step(*PROBE, angles=AT_80)
    ref = _fresh(core, new)
    where = f"{old} -> {new}: first step after the change"
    assert first.setpoint == pytest.approx(ref.setpoint, abs=1e-6), (
        f"{where}: setpoints {[round(a / DEG, 2) for a in first.setpoint]}°, a fresh "
        f"{new} controller gives {[round(a / DEG, 2) for a in ref.setpoint]}°")
    assert first.drive == pytest.approx(ref.drive, abs=1e-6), where
    if new in ("crab", "swerve"):
        assert first.setpoint == pytest.approx([100.0 * DEG] * 4, abs=1e-3), where


@pytest.mark.parametrize("o", [2, 3, 4])
def test_first_setpoints_after_an_orientation_change_are_chosen_fresh(core, o):
    """An orientation change is a change of travel too: crab reversed in orientation 1,
    then a stick that points the body-frame direction 100° in orientation o (the
    orientation turns the stick by 0, -90, 180, +90°) gives 100°, as a controller started
    in orientation o does."""
    core.reset(KF_ENABLE=0)
    for _ in range(20):
        core.step(*BACK, angles=[0.0] * 4)
    for _ in range(20):
        core.step(angles=AT_80)
    core.set(DRV_ORIENT=o)
    phi = (100.0 - {2: -90.0, 3: 180.0, 4: 90.0}[o]) * DEG
    probe = (-0.8 * math.sin(phi), 0.8 * math.cos(phi))
    first = core.step(*probe, angles=AT_80)
    core.reset(KF_ENABLE=0, DRV_ORIENT=o)
    core.step(angles=AT_80)
    ref = core.step(*probe, angles=AT_80)
    assert first.setpoint == pytest.approx(ref.setpoint, abs=1e-6), f"orientation 1 -> {o}"
    assert first.setpoint == pytest.approx([100.0 * DEG] * 4, abs=1e-3), f"orientation {o}"

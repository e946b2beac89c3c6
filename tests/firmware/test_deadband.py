"""The stick's deadband in the modes that hold at centre (crab, swerve), on the core.

JOY_DEADBAND (default 0.05): with every axis inside it (|x|, |y| < 0.05, and for swerve
|r| < 0.05 too) the pivots hold their last setpoints and nothing drives; a rotate
stick just outside it (r = 0.06) in swerve turns the wheels tangential at once
(±atan2(l, w) from the body axes: 54.46° for the 14 x 10 in robot) to spin."""

from __future__ import annotations

import math

import pytest
from _core import DEG, MODES

INSIDE = [(0.04, 0.0, 0.0), (0.0, -0.049, 0.0), (0.03, 0.03, 0.0), (0.0, 0.0, 0.049),
          (-0.04, 0.04, -0.04)]
DIRECTION_40 = (-0.8 * math.sin(40 * DEG), 0.8 * math.cos(40 * DEG))  # crab/swerve: 40°


@pytest.mark.parametrize("mode", ["crab", "swerve"])
@pytest.mark.parametrize("stick", INSIDE)
def test_inside_the_deadband_the_pivots_hold_and_nothing_drives(core, mode, stick):
    core.reset(DRV_MODE=MODES[mode])
    for _ in range(3):
        s = core.step(*DIRECTION_40, angles=[40 * DEG] * 4)
    assert s.setpoint == pytest.approx([40 * DEG] * 4, abs=1e-4)
    s = core.step(*stick, angles=[40 * DEG] * 4)
    assert s.setpoint == pytest.approx([40 * DEG] * 4, abs=1e-6), (
        f"{mode}, stick {stick} inside the 0.05 deadband: setpoints "
        f"{[round(a / DEG, 2) for a in s.setpoint]}°")
    assert s.drive == [0.0] * 4, f"{mode}, stick {stick}: drive {s.drive}"


def test_swerve_spins_just_outside_the_deadband(core):
    core.reset(DRV_MODE=MODES["swerve"])
    s = core.step(0.0, 0.0, 0.06)
    spin = math.degrees(math.atan2(14.0, 10.0))  # 54.46°: the wheel's tangent
    # tangent of a CCW spin: wheel k at (sx l/2, sy w/2) moves along (-sy w, sx l)
    want = [math.degrees(math.atan2(sx * 14.0, -sy * 10.0))
            for sx, sy in ((-1, -1), (-1, 1), (1, 1), (1, -1))]
    got = [a / DEG for a in s.setpoint]
    # each wheel takes the tangent directly or reversed (the arc rule), whichever is nearer
    for k in range(4):
        assert min(abs(got[k] - want[k]), abs(abs(got[k] - want[k]) - 180.0)) < 0.05, (
            f"wheel {k + 1}: {got[k]:.2f}°, tangent {want[k]:.2f}° (±180°)")
        assert abs(abs(got[k]) - spin) < 0.05 or abs(abs(got[k]) - (180 - spin)) < 0.05

"""Both ends of the soft limit (issue 21, behaviour 2), on the C core's control step.

The soft limit ARC_LIM_DEG (default 130°, range 90-135°) bounds every pivot setpoint to
[-lim, +lim] in every mode and state; the arc-limit flag (PIVOT_STATUS bit 4) is raised
on each step where a setpoint is held at the limit (a clamped setpoint or a limited
turn), and only then. The cases the issue names:

- pivots sitting at ±131° (1° beyond the default limit; pot 1010 / 14 counts, inside
  the pot band) when ARC_LIM_DEG is lowered to 90, 100 or 120°: from the next step every
  setpoint is inside the new limit, and crab and swerve, which hold at stick centre,
  hold at exactly ∓lim with the flag; also while the setpoints are frozen (CAN loss);
- both signs of every hard turn (x = ±1) in snake and automobile, table and continuous,
  every orientation: the outside pivots reach the limit, never beyond;
- crab's arc rule at both ends: where both reach, the closer wins; 1° beyond a reach
  the other is taken (phi ∓ 180°, the wheel rolling backwards);
- end to end (lockstep SITL): the plant's pivots start at -131°, ARC_LIM_DEG = 100 comes
  in over MAVLink, the setpoints and then the true pivots go to -100°, flagged.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from _core import DEG, MODES
from _rig import FLAG_BITS, lockstep

ARC_LIMIT = FLAG_BITS["arc_limit"]
CAN_LOSS = FLAG_BITS["can_loss"]
TOL_RAD = 1e-4 * DEG  # float32 rounding of a clamped setpoint (130° = 2.2689 rad)
STATES = list(itertools.product(MODES.values(), (1, 2, 3, 4), (0, 1), (1, -1)))
# stick inputs visited from the limit: centre, forward, hard turns both ways, back,
# diagonals, spins both ways (x, y, r)
STICKS = [(0, 0, 0), (0, 0.6, 0), (1, 0.6, 0), (-1, 0.6, 0), (1, 1, 0), (-1, -1, 0),
          (0, -1, 0), (1, 0, 0), (-1, 0, 0), (0, 0, 1), (0, 0, -1), (0.7, -0.7, 0.5)]


def _state_id(s):
    mode, o, steering, lft = s
    name = next(n for n, v in MODES.items() if v == mode)
    return f"{name}-o{o}-{'continuous' if steering else 'table'}-lft{lft:+d}"


def _at_limit(sp, lim):
    return [abs(abs(a) - lim) <= TOL_RAD for a in sp]


@pytest.mark.parametrize("state", STATES, ids=_state_id)
@pytest.mark.parametrize("side", [-1, 1], ids=["minus", "plus"])
def test_pivots_beyond_a_just_lowered_limit_get_setpoints_inside_it(core, state, side):
    mode, o, steering, lft = state
    beyond = side * 131.0 * DEG
    for lowered in (90.0, 100.0, 120.0):
        core.reset(DRV_MODE=mode, DRV_ORIENT=o, STEER_TABLE=steering, DRV_LFT=lft)
        angles = [beyond] * 4
        for _ in range(5):
            s = core.step(angles=angles)  # at rest at ±131°, default limit 130°
        core.set(ARC_LIM_DEG=lowered)
        lim = lowered * DEG
        s = core.step(angles=angles)
        where = f"{_state_id(state)}, pivots at {side * 131}°, ARC_LIM_DEG 130 -> {lowered}"
        assert all(abs(a) <= lim + TOL_RAD for a in s.setpoint), f"{where}: {s.setpoint}"
        if mode in (MODES["crab"], MODES["swerve"]):  # they hold at centre: clamped
            assert s.setpoint == pytest.approx([side * lim] * 4, abs=TOL_RAD), where
            assert s.flags & ARC_LIMIT, f"{where}: arc-limit flag not raised"
        for x, y, r in STICKS:
            for _ in range(3):
                s = core.step(x, y, r, angles=angles)
                assert all(abs(a) <= lim + TOL_RAD for a in s.setpoint), (
                    f"{where}, stick ({x}, {y}, {r}): setpoints "
                    f"{[round(a / DEG, 3) for a in s.setpoint]}°")


@pytest.mark.parametrize("side", [-1, 1], ids=["minus", "plus"])
def test_frozen_setpoints_are_clamped_into_a_lowered_limit(core, side):
    """CAN loss freezes the setpoints where they are; lowering the limit meanwhile still
    brings them inside it, flagged."""
    core.reset()
    angles = [side * 131.0 * DEG] * 4
    for _ in range(5):
        core.step(angles=angles)
    for _ in range(5):
        s = core.step(-0.6 * side, 0.0, angles=angles, inhibit=CAN_LOSS)
    assert s.setpoint == pytest.approx([side * 130.0 * DEG] * 4, abs=TOL_RAD)
    core.set(ARC_LIM_DEG=100.0)
    s = core.step(-0.6 * side, 0.0, angles=angles, inhibit=CAN_LOSS)
    assert s.setpoint == pytest.approx([side * 100.0 * DEG] * 4, abs=TOL_RAD)
    assert s.flags & ARC_LIMIT and s.flags & CAN_LOSS
    assert s.steer == [0.0] * 4 and s.drive == [0.0] * 4


@pytest.mark.parametrize("mode", ["snake", "auto"])
@pytest.mark.parametrize("steering", [0, 1], ids=["table", "continuous"])
@pytest.mark.parametrize("o", [1, 2, 3, 4])
@pytest.mark.parametrize("lim_deg", [90.0, 130.0])
def test_hard_turns_both_ways_reach_the_limit_never_beyond(core, mode, steering, o, lim_deg):
    lim = lim_deg * DEG
    held = {}
    for x in (1.0, -1.0):
        core.reset(DRV_MODE=MODES[mode], DRV_ORIENT=o, STEER_TABLE=steering,
                   ARC_LIM_DEG=lim_deg)
        s = core.step(x, 0.6)
        where = f"{mode} o{o} steering {steering} lim {lim_deg}°, x = {x:+g}"
        assert all(abs(a) <= lim + TOL_RAD for a in s.setpoint), f"{where}: {s.setpoint}"
        at = _at_limit(s.setpoint, lim)
        # the flag says a setpoint is held at the limit, and only then
        assert bool(s.flags & ARC_LIMIT) == any(at), (
            f"{where}: setpoints {[round(a / DEG, 3) for a in s.setpoint]}°, "
            f"flags {s.flags:#x}")
        held[x] = {round(math.copysign(1.0, a)) for a, hit in zip(s.setpoint, at, strict=True)
                    if hit}
    # both signs of the turn: the limit is reached at +lim and at -lim
    if held[1.0] or held[-1.0]:
        assert held[1.0] | held[-1.0] == {-1, 1}, f"limit reached on one side only: {held}"
    # at 90° every x-bias hard turn is limited (its outside pivots would go beyond 90°)
    if lim_deg == 90.0:
        assert held[1.0] and held[-1.0]


@pytest.mark.parametrize("lim_deg", [100.0, 130.0])
@pytest.mark.parametrize("sign", [1, -1])
def test_crab_arc_rule_at_both_ends_of_each_reach(core, lim_deg, sign):
    """Direct reaches |phi| <= lim, reversed |phi -/+ 180°| <= lim; where both reach, the
    first choice is the one closer to where the pivot is. 1° either side of each end."""
    lim = lim_deg
    cases = [  # (direction, pivots at, setpoint, rolls forward?)
        (lim - 1.0, lim - 5.0, lim - 1.0, 1.0),             # both reach: direct is closer
        (lim + 1.0, lim - 5.0, lim + 1.0 - 180.0, None),     # direct out of reach: reversed
        (181.0 - lim, 5.0 - lim, 1.0 - lim, -1.0),           # both reach: reversed is closer
        (179.0 - lim, 5.0 - lim, 179.0 - lim, None),         # reversed out of reach: direct
    ]
    wiring = [1, -1, -1, 1]
    for phi_deg, at_deg, want_deg, rolls in cases:
        core.reset(ARC_LIM_DEG=lim_deg)
        phi = sign * phi_deg * DEG
        # crab, orientation 1: direction atan2(-x, y) in the body frame (x right +)
        x, y = -0.8 * math.sin(phi), 0.8 * math.cos(phi)
        s = core.step(x, y, angles=[sign * at_deg * DEG] * 4)
        where = f"crab, lim {lim_deg}°, direction {sign * phi_deg}°, pivots at {sign * at_deg}°"
        assert s.setpoint == pytest.approx([sign * want_deg * DEG] * 4, abs=1e-3), where
        assert not s.flags & ARC_LIMIT, f"{where}: nothing is limited"
        if rolls is not None:  # 4° to turn (< DRV_HOLD_DEG 30°): drive on, crab's speed
            speed = max(abs(x), abs(y)) * math.cos(4.0 * DEG)  # max(|x|, |y|) cos(error)
            assert s.drive == pytest.approx([speed * w * rolls for w in wiring], abs=2e-3), where


@pytest.mark.sitl
def test_lowering_the_limit_end_to_end_brings_pivots_inside_it(tmp_path, sitl_binary):
    """Lockstep SITL: the pivots start at -131° (beyond the default 130°), ARC_LIM_DEG
    is set to 100° over MAVLink at 0.5 s while they sit there, then the stick turns full
    left and full right. No setpoint leaves ±130° before or ±100° after the param has
    come in (one telemetry period after the event); held at the limit, flagged; the
    true pivots follow to -100° within 2° by 1.5 s."""
    scn = {
        "name": "arc_lowered", "duration_s": 3.0,
        "firmware": {"mode": "crab", "telemetry_hz": 200},
        "plant": {"seed": 2, "pot_noise_counts": 0.0, "initial_angle_deg": [-131.0] * 4},
        "joystick": [{"t_s": 0.0, "x": 0.0, "y": 0.0}, {"t_s": 1.5, "x": 0.0, "y": 0.0},
                     {"t_s": 1.5, "x": -0.6, "y": 0.0}, {"t_s": 2.2, "x": -0.6, "y": 0.0},
                     {"t_s": 2.2, "x": 0.6, "y": 0.0}],
        "events": [{"t_s": 0.5, "param": {"ARC_LIM_DEG": 100.0}}],
    }
    a = lockstep(scn, tmp_path, sitl_binary)
    tel = a["telemetry"]
    t = tel["time_us"] * 1e-6
    sp = np.degrees(tel["setpoint"])
    lowered = t >= 0.5 + 0.005 + 1e-9
    assert np.abs(sp[~lowered]).max() <= 130.0 + 1e-3
    assert np.abs(sp[lowered]).max() <= 100.0 + 1e-3, (
        f"setpoint {np.abs(sp[lowered]).max():.3f}° beyond the lowered 100° limit")
    held = lowered & (t < 1.5)
    assert np.allclose(sp[held], -100.0, atol=1e-3)
    assert np.all(tel["flags"][held] & ARC_LIMIT), "arc-limit flag not raised while held"
    tr = a["truth"]
    settled = (tr["time_us"] * 1e-6 > 1.2) & (tr["time_us"] * 1e-6 < 1.5)
    assert np.allclose(np.degrees(tr["angle"][settled]), -100.0, atol=2.0)
    # full left then full right: +90° and -90°, inside the limit, not flagged
    late = t > 2.1
    assert np.all(np.abs(sp[late]) <= 100.0 + 1e-3)
    assert not np.any(tel["flags"][(t > 1.6) & (t < 2.2)] & ARC_LIMIT)

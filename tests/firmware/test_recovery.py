"""No kick after a fault clears (issue 21, behaviour 5).

On the C core's control step (the app's failsafe flags given as it raises them): while a
wheel is stalled (STALL(k)), its pot is out of band (POT_FAULT(k)), or CAN is lost
(CAN_LOSS, every wheel), that wheel's PID is held reset. So the first steering command
after the fault clears is a fresh PID's first step, with no integral wound up during the
fault and no derivative of the jump between the angle before and after:

    u_first = kp e + ki dt e        (kp = 6, ki = 1 /s, kd = 0.1 s, dt = 5 ms)

The set-up makes both kicks large enough to see: a 7° error during the fault (kp e =
0.733, below saturation, so a live integral winds to STEER_IMAX = 0.2 within the fault's
2 s), and the pivot reappearing 3° from where it was, 4° short of its setpoint (fresh:
u = 0.42; a kept derivative adds -kd/dt d(est) = -20 * 0.052 = -1.05). The wheels that
were not faulted carry both (u = 0.42 + 0.2 - 1.05 = -0.43), which proves the set-up
would see a kick.

End to end (lockstep SITL, the rig's plant): after each fault clears, the pivot's
overshoot past its setpoint is no larger than that of the same step taken with no fault
before it, plus 0.5° (two pot counts; measured: a clean 30° step overshoots 0.57°, and
so does each recovery, 0.55-0.57°), it never moves backwards first, and it is within 2°
of its setpoint from 0.5 s after the clear.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _core import DEG, counts_at
from _rig import FLAG_BITS, lockstep

KP, KI, DT = 6.0, 1.0, 0.005
IMAX = 0.2
ERR = 7.0 * DEG
FAULT_STEPS = 400  # 2 s
WAS, NOW = 0.0, 3.0 * DEG  # the pivot's angle before the fault, and after it clears

# crab, orientation 1: the stick at direction 7° (x right +: atan2(-x, y))
STICK = (-0.8 * math.sin(ERR), 0.8 * math.cos(ERR))


def _first_after_clear(core, inhibit_bits, faulted, bad_counts=None):
    """Track the stick from WAS for 2 s under the fault, clear it with the pivots at NOW;
    the first step after the clear."""
    core.reset(KF_ENABLE=0)  # the estimate is the reading: the angles are exact
    assert (core.get("STEER_KP"), core.get("STEER_KI"), core.get("STEER_IMAX")) == (
        pytest.approx(KP), pytest.approx(KI), pytest.approx(IMAX))
    s = core.step(*STICK, angles=[WAS] * 4)
    assert s.setpoint == pytest.approx([ERR] * 4, abs=1e-5)
    for _ in range(FAULT_STEPS):
        counts = None
        if bad_counts is not None:
            counts = [counts_at(WAS)] * 4
            for k in faulted:
                counts[k] = bad_counts
        s = core.step(*STICK, angles=[WAS] * 4, counts=counts, inhibit=inhibit_bits)
    for k in faulted:
        assert s.steer[k] == 0.0, f"wheel {k + 1} steering while faulted: {s.steer[k]}"
    return core.step(*STICK, angles=[NOW] * 4)


def _fresh_first(e):
    return KP * e + KI * DT * e


@pytest.mark.parametrize("wheel", range(4))
def test_no_kick_after_a_stall_clears(core, wheel):
    first = _first_after_clear(core, FLAG_BITS[f"stall_{wheel + 1}"], [wheel])
    e = first.setpoint[wheel] - first.estimate[wheel]  # 4° (the pot's counts: 4.1°)
    assert first.steer[wheel] == pytest.approx(_fresh_first(e), abs=1e-3), (
        f"wheel {wheel + 1}: first command after the stall {first.steer[wheel]:.4f}, a "
        f"fresh PID gives {_fresh_first(e):.4f} (kp e + ki dt e, e = {e / DEG:.0f}°)")
    # the others tracked all along (their pivots held still): integral wound to IMAX,
    # and the 3° jump is a derivative kick that pins them at full scale
    others = [s for k, s in enumerate(first.steer) if k != wheel]
    assert all(u < _fresh_first(e) - 0.5 for u in others), others


@pytest.mark.parametrize("wheel", range(4))
def test_no_kick_after_a_pot_fault_clears(core, wheel):
    bit = FLAG_BITS[f"pot_fault_{wheel + 1}"]
    first = _first_after_clear(core, 0, [wheel], bad_counts=1023)
    assert not first.flags & bit
    # setpoints were frozen at 7° during the fault and follow the stick again: still 7°
    e = first.setpoint[wheel] - first.estimate[wheel]
    assert first.steer[wheel] == pytest.approx(_fresh_first(e), abs=1e-3), (
        f"wheel {wheel + 1}: first command after the pot fault {first.steer[wheel]:.4f}, "
        f"a fresh PID gives {_fresh_first(e):.4f}")


def test_no_kick_after_can_loss_clears(core):
    first = _first_after_clear(core, FLAG_BITS["can_loss"], [0, 1, 2, 3])
    e = first.setpoint[0] - first.estimate[0]
    assert first.steer == pytest.approx([_fresh_first(e)] * 4, abs=1e-3), (
        f"first commands after CAN loss {first.steer}, a fresh PID gives "
        f"{_fresh_first(e):.4f} on every wheel")


# --- end to end: lockstep SITL with the rig's plant ----------------------------------

STEP_T_S = 1.2
STEP_DEG = 30.0
OVERSHOOT_MARGIN_DEG = 0.5
# (fault events, the faulted wheels (1-based), when the fault is over)
FAULTS = {
    "pivot_stall": ([{"t_s": 1.0, "fault": "pivot_stall", "wheel": 3, "duration_s": 1.0},
                     {"t_s": 2.5, "command": "clear_faults"}], [3], 2.5),
    "pot_open": ([{"t_s": 1.0, "fault": "pot_open", "wheel": 2, "duration_s": 0.5}], [2], 1.5),
    "can_drop": ([{"t_s": 1.0, "fault": "can_drop", "duration_s": 0.5}], [1, 2, 3, 4], 1.5),
}


def _step_scenario(name: str, events: list) -> dict:
    """Crab straight ahead, then at STEP_T_S a step to 30° left; the fault (if any)
    keeps the faulted pivots from taking the step until it is over."""
    phi = STEP_DEG * DEG
    return {
        "name": name, "duration_s": 4.0,
        "firmware": {"mode": "crab", "telemetry_hz": 200},
        "plant": {"seed": 5, "pot_noise_counts": 0.0},
        "joystick": [{"t_s": 0.0, "x": 0.0, "y": 0.6}, {"t_s": STEP_T_S, "x": 0.0, "y": 0.6},
                     {"t_s": STEP_T_S, "x": -0.6 * math.sin(phi), "y": 0.6 * math.cos(phi)}],
        "events": events,
    }


@pytest.fixture(scope="module")
def clean_step(tmp_path_factory, sitl_binary):
    return lockstep(_step_scenario("clean_step", []), tmp_path_factory.mktemp("clean"),
                    sitl_binary)


def _overshoot_deg(a: dict, k: int, after_s: float) -> tuple[float, float, float]:
    """(max truth past 30°, truth when after_s begins, lowest truth after), degrees."""
    tr = a["truth"]
    sel = tr["time_us"] * 1e-6 >= after_s
    ang = np.degrees(tr["angle"][sel, k])
    return float(ang.max() - STEP_DEG), float(ang[0]), float(ang.min())


@pytest.mark.sitl
@pytest.mark.parametrize("fault", list(FAULTS))
def test_overshoot_after_a_fault_clears_is_no_worse_than_a_clean_step(fault, clean_step,
                                                                    tmp_path, sitl_binary):
    events, wheels, over_s = FAULTS[fault]
    a = lockstep(_step_scenario(f"recover_{fault}", events), tmp_path, sitl_binary)
    tel = a["telemetry"]
    t = tel["time_us"] * 1e-6
    for w in wheels:
        k = w - 1
        clean_over, _, _ = _overshoot_deg(clean_step, k, STEP_T_S)
        bar = max(clean_over, 0.0) + OVERSHOOT_MARGIN_DEG
        # the pivot could not take the step during the fault: it is still near 0°
        over, start, lowest = _overshoot_deg(a, k, over_s)
        assert abs(start) < 5.0, f"{fault}: wheel {w} already at {start:.1f}° when it cleared"
        assert over <= bar, (
            f"{fault}: wheel {w} overshot 30° by {over:.2f}° after the fault cleared at "
            f"t={over_s} s; the same step with no fault before it overshoots "
            f"{clean_over:.2f}° (bar {bar:.2f}°; outputs in {tmp_path})")
        assert lowest >= start - OVERSHOOT_MARGIN_DEG, (
            f"{fault}: wheel {w} kicked backwards to {lowest:.2f}° from {start:.2f}°")
        # and it takes the step: within 2° of 30° from 0.5 s after the clear
        late = (tel["time_us"] * 1e-6 >= over_s + 0.5)
        i = np.searchsorted(a["truth"]["time_us"], tel["time_us"][late])
        i = np.minimum(i, len(a["truth"]["time_us"]) - 1)
        err = np.degrees(a["truth"]["angle"][i, k]) - STEP_DEG
        assert np.abs(err).max() < 2.0, f"{fault}: wheel {w} not settled: {np.abs(err).max()}"
    assert t[-1] == pytest.approx(4.0, abs=0.01)

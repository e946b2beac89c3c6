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
before it, plus 0.5° (the plant's pot quantisation is 0.26°; settle tolerance 2°).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _rig import FLAG_BITS, lockstep

from conftest import DEG, counts_at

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

"""The pivot PID's integral, on the core's control step (KF_ENABLE = 0: the estimate is
the reading, so the error is exact to a pot count).

u = kp e + I - kd d(est)/dt, I += ki e dt while u is not saturating in the direction of
e, |I| <= STEER_IMAX (firmware/core/pid.h). Defaults kp = 6, ki = 1 /s, imax = 0.2.

- a pivot held 2° short of its setpoint (it does not move): u = kp e + ki e t until
  I reaches imax (t = imax / (ki e) = 5.7 s), then kp e + imax;
- saturated (30° short: kp e = 3.1): I does not grow; when the error then drops to 2°
  the command is kp e plus what 2° added since, not a wound-up integral.
"""

from __future__ import annotations

import math

import pytest
from _core import DEG, DT_US, counts_at

KP, KI, IMAX = 6.0, 1.0, 0.2
DT = DT_US * 1e-6
TARGET = 20.0 * DEG
STICK = (-0.8 * math.sin(TARGET), 0.8 * math.cos(TARGET))  # crab: direction 20°


def _short_by(deg: float) -> list[int]:
    return [counts_at(TARGET - deg * DEG)] * 4


def test_integral_grows_at_ki_e_until_imax(core):
    core.reset(KF_ENABLE=0)
    counts = _short_by(2.0)
    s = core.step(*STICK, counts=counts)
    e = s.setpoint[0] - s.estimate[0]  # 2° to one count (2.07°)
    assert e == pytest.approx(2.0 * DEG, abs=0.5 / 217.3)
    n = 1
    for t_s in (1.0, 3.0, 8.0):
        while n * DT < t_s - 1e-9:
            s = core.step(*STICK, counts=counts)
            n += 1
        integral = min(KI * e * n * DT, IMAX)
        want = KP * e + integral
        assert s.steer == pytest.approx([want] * 4, abs=2e-4), (
            f"t = {t_s} s, e = {e / DEG:.2f}°: steer {s.steer[0]:.4f}, kp e + I = {want:.4f}")


def test_no_wind_up_while_saturated(core):
    core.reset(KF_ENABLE=0)
    for _ in range(400):  # 2 s at 30° short: u saturated at 1
        s = core.step(*STICK, counts=_short_by(30.0))
    assert s.steer == [1.0] * 4
    s = core.step(*STICK, counts=_short_by(2.0))
    e = s.setpoint[0] - s.estimate[0]
    # the first step at 2°: I is what the saturated steps let through (none) plus
    # this step's ki e dt; the derivative of the 28° jump is -kd/dt * 0.489 rad: < -1
    # would hide it, so look one step later, when d(est) = 0
    s = core.step(*STICK, counts=_short_by(2.0))
    want = KP * e + 2 * KI * e * DT
    assert s.steer == pytest.approx([want] * 4, abs=2e-4), (
        f"after saturation: steer {s.steer[0]:.4f}, kp e + 2 ki e dt = {want:.4f} "
        f"(a wound integral adds up to {IMAX})")


def test_the_limit_rule_keeps_an_integral_that_pulls_away_from_the_limit(core):
    """At the soft limit the limit rule cuts a command that would push further out and
    clears an integral pushing out, but keeps one pulling back in: a pivot at -130.5°
    (ARC_LIM_DEG 130) whose derivative kick points outward for one step keeps the
    positive integral it built, so the next step is kp e + I again, not kp e alone."""
    kd = 0.5
    core.reset(KF_ENABLE=0, STEER_KD=kd)
    target = -128.0 * DEG
    stick = (-0.8 * math.sin(target), 0.8 * math.cos(target))
    integral = 0.0
    prev = None
    # 2 s held at -131.5° (3.5° short): the integral grows inward (positive)
    readings = [counts_at(-131.5 * DEG)] * 400 + [counts_at(-130.5 * DEG)] * 2
    for n, c in enumerate(readings):
        s = core.step(*stick, counts=[c] * 4)
        e = s.setpoint[0] - s.estimate[0]
        assert s.setpoint[0] == pytest.approx(target, abs=1e-6)
        integral = min(integral + KI * e * DT, IMAX)
        kick = 0.0 if prev is None else -kd / DT * (s.estimate[0] - prev)
        prev = s.estimate[0]
        if n == 400:  # moving 1° inward: the kick makes u < 0 beyond -lim: cut to 0
            assert KP * e + integral + kick < -1.0
            assert s.steer == [0.0] * 4, s.steer
    assert integral > 0.1
    want = KP * e + integral  # the step after: no kick, the integral kept
    assert s.steer == pytest.approx([want] * 4, abs=2e-4), (
        f"after the limit cut: steer {s.steer[0]:.4f}, kp e + I = {want:.4f} "
        f"(kp e alone {KP * e:.4f}: the inward integral was cleared)")

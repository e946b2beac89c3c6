"""The alignment's stillness rule and the refusal while driving (run/calguide.py), on
hand-made PIVOT_STATUS readings; the same against SITL is in test_calibrate_lockstep.py."""

from __future__ import annotations

import pytest

from pivotrig.run.calguide import Reading, refuse_if_driving, still_for
from pivotrig.run.calibrate import CalibrationError


def series(counts_at, seconds=2.0, hz=50.0, drive=(0.0,) * 4):
    n = int(seconds * hz)
    return [Reading(i / hz, tuple(counts_at(i / hz)), (0.0,) * 4, drive) for i in range(n)]


def test_still_pots_are_still_for_the_settle_time():
    noise = [0, 2, -3, 1, 3, -2, 0, -1]  # +-3 counts, as the plant's sigma 3
    buf = series(lambda t: [512 + noise[int(t * 50) % 8]] * 4)
    assert still_for(buf, 1.0) == pytest.approx(1.0)


def test_a_turning_wheel_is_not_still_until_it_stops():
    # wheel 3 turns 20 counts a second until t = 1.5 s, then rests
    def counts(t):
        return [512, 512, 512 + 20 * min(t, 1.5), 512]
    buf = series(counts)
    assert still_for(buf[: int(1.4 * 50)], 1.0) < 0.5  # still moving
    assert still_for(buf, 1.0) == pytest.approx(0.4, abs=0.21)  # resting ~0.5 s
    assert still_for(series(counts, seconds=3.0), 1.0) == pytest.approx(1.0)


def test_a_drive_command_refuses_naming_the_wheel():
    r = Reading(0.0, (512,) * 4, (0.0,) * 4, (0.0, 0.0, -0.25, 0.0))
    with pytest.raises(CalibrationError, match=r"driving \(drive command -0.25 on wheel 3\)"):
        refuse_if_driving(r)
    refuse_if_driving(Reading(0.0, (512,) * 4, (0.0,) * 4, (0.0,) * 4))  # at rest: no error

"""The plant's staged faults (sim/faults.py), against hand-computed values, no firmware."""

from __future__ import annotations

import math

import pytest

from pivotrig.io.scenario import PlantConfig
from pivotrig.protocol import K_C
from pivotrig.sim.plant import Plant

DT = 0.005


def plant(**cfg: object) -> Plant:
    return Plant(PlantConfig(**cfg), 1)


def tick(p: Plant, steer=None, drive=None, n: int = 1) -> None:
    for _ in range(n):
        p.step(steer, drive, DT)


def test_pot_stuck_freezes_the_reading_for_its_window():
    p = plant()
    p.inject_fault("pot_stuck", 2, 0.01, 0.02)
    tick(p, n=2)
    assert p.pot_counts()[1] == 512  # the first sample in the window (t = 10 ms)
    p.angle_rad[1] = 1.0
    assert p.pot_counts()[1] == 512  # frozen at it
    tick(p, n=4)  # t = 30 ms: the window is over
    assert p.pot_counts()[1] == round(512 - K_C * 1.0)


def test_pot_drift_ramps_and_keeps_the_offset_reached():
    p = plant()
    p.inject_fault("pot_drift", 1, 1.0, 2.0, {"counts_per_s": 3.0})
    tick(p, n=200)  # t = 1 s: onset
    assert p.pot_counts()[0] == 512
    tick(p, n=100)  # 0.5 s of drift at 3 counts/s: +1.5 -> 513.5, rounds to 514
    assert p.pot_counts()[0] == 514
    tick(p, n=400)  # t = 3.5 s, the fault ended at 3 s: 6 counts reached, kept
    assert p.pot_counts()[0] == 518


def test_pot_gain_scales_about_the_centre():
    p = plant()
    p.inject_fault("pot_gain", 4, 0.0, None, {"gain": 1.1})
    p.angle_rad[3] = 1.0  # 512 - 217.29 = 294.71 ideal; 512 - 1.1 * 217.29 = 272.98
    assert p.pot_counts()[3] == 273


def test_pot_noise_is_seeded_and_left_alone_after_the_window():
    def samples(seed: int) -> list[int]:
        p = plant(seed=seed)
        p.inject_fault("pot_noise", 3, 0.0, 0.5, {"sigma_counts": 20.0})
        out = []
        for _ in range(100):
            out.append(p.pot_counts()[2])
            tick(p)
        return out

    a, b, c = samples(1), samples(1), samples(2)
    assert a == b and a != c
    sd = math.sqrt(sum((x - 512) ** 2 for x in a) / len(a))
    assert 14.0 < sd < 26.0  # sigma 20 counts over 100 samples
    p = plant(seed=1)
    p.inject_fault("pot_noise", 3, 0.0, 0.5, {"sigma_counts": 20.0})
    tick(p, n=100)
    assert p.pot_counts()[2] == 512


def test_pot_delay_gives_the_reading_of_ms_ago():
    p = plant()
    p.inject_fault("pot_delay", 1, 0.0, None, {"ms": 20.0})
    seen = []
    for n in range(10):
        p.angle_rad[0] = 0.01 * n  # a new angle every 5 ms tick
        seen.append(p.pot_counts()[0])
        tick(p)
    ideal = [round(512 - K_C * 0.01 * n) for n in range(10)]
    # held at the first reading until 20 ms of history exist, then 4 ticks behind
    assert seen[:5] == [ideal[0]] * 5
    assert seen[5:] == ideal[1:6]


def test_pot_intermittent_opens_for_seeded_windows_of_window_ms():
    def trace(seed: int) -> list[int]:
        p = plant(seed=seed)
        p.inject_fault("pot_intermittent", 2, 0.0, 2.0, {"rate_hz": 5.0, "window_ms": 20.0})
        out = []
        for _ in range(round(2.0 / 0.001)):
            out.append(p.pot_counts()[1])
            p.step(None, None, 0.001)
        return out

    a = trace(7)
    assert a == trace(7) and a != trace(8)
    assert set(a) == {0, 512}
    runs, n = [], 0
    for c in a + [512]:
        if c == 0:
            n += 1
        elif n:
            runs.append(n)
            n = 0
    assert 3 <= len(runs) <= 20  # ~10 windows in 2 s at 5 per second
    assert all(r <= 20 for r in runs) and max(runs) == 20  # 20 ms at 1 ms steps


def test_steer_weak_scales_the_rate_and_drive_fail_stops_that_wheel():
    p = plant(pivot_max_rate_rads=10.0, pivot_deadband=0.0, pivot_tau_s=0.01, drive_tau_s=0.01)
    p.inject_fault("steer_weak", 1, 0.0, None, {"scale": 0.3})
    p.inject_fault("drive_fail", 2, 0.0, None)
    tick(p, (1.0, 1.0, 0, 0), (0.5, 0.5, 0.5, 0.5), n=40)  # 0.2 s: lags settled, no stop
    assert p.rate_rads[0] == pytest.approx(3.0, rel=1e-6)
    assert p.rate_rads[1] == pytest.approx(10.0, rel=1e-6)
    assert p.wheel_mps[1] == pytest.approx(0.0, abs=1e-9)
    assert abs(p.wheel_mps[0]) == pytest.approx(1.5, rel=1e-6)


def test_pivot_bind_eats_friction_from_the_command():
    p = plant(pivot_max_rate_rads=10.0, pivot_deadband=0.02)
    p.inject_fault("pivot_bind", 3, 0.0, None, {"friction": 0.3})
    tick(p, (0, 0, 0.25, 0), None, n=40)
    assert p.rate_rads[2] == 0.0 and p.angle_rad[2] == 0.0  # below the friction: no motion
    tick(p, (0, 0, 0.8, 0), None, n=100)
    assert p.rate_rads[2] == pytest.approx(5.0, rel=1e-6)  # (0.8 - 0.3) * 10 rad/s


def test_backlash_takes_up_the_play_before_the_pivot_turns():
    p = plant(pivot_max_rate_rads=1.0, pivot_deadband=0.0)
    p.inject_fault("backlash", 4, 0.0, None, {"deg": 4.0})
    # 1 rad/s: 5 mm rad per tick; the slack starts centred, 2 deg = 34.9 mrad to take up
    tick(p, (0, 0, 0, 1.0), None, n=7)  # 6 ticks of travel (the first has dt 0): 30 mrad
    assert p.angle_rad[3] == 0.0
    tick(p, (0, 0, 0, 1.0), None, n=200)
    turned = p.angle_rad[3]
    assert turned > 0.9  # through the play, it follows
    tick(p, (0, 0, 0, -1.0), None, n=14)  # reversing: 4 deg = 69.8 mrad of play first
    assert p.angle_rad[3] == pytest.approx(turned + 0.03, abs=0.005)  # only the lag's coast
    tick(p, (0, 0, 0, -1.0), None, n=100)
    assert p.angle_rad[3] < turned - 0.3


def test_shove_kicks_a_pivot_once_or_pushes_the_chassis():
    p = plant(pivot_tau_s=0.03, hard_stop_deg=140.0)
    p.inject_fault("shove", 2, 0.01, None, {"rate_rads": 5.0, "dx_m": 0.0, "dy_m": 0.0,
                                            "dyaw_deg": 0.0})
    tick(p, n=2)
    assert p.angle_rad[1] == 0.0
    tick(p, (0, 0, 0, 0), None, n=100)  # no steering: the kick decays, 5 * 0.03 = 0.15 rad
    assert p.angle_rad[1] == pytest.approx(0.15, rel=0.01)
    q = plant()
    q.yaw_rad = math.pi / 2
    q.inject_fault("shove", None, 0.0, None, {"rate_rads": 0.0, "dx_m": 0.1, "dy_m": 0.0,
                                              "dyaw_deg": 10.0})
    tick(q)
    assert (q.x_m, q.y_m) == pytest.approx((0.0, 0.1), abs=1e-12)  # body x is world y
    assert q.yaw_rad == pytest.approx(math.pi / 2 + math.radians(10.0))
    tick(q, n=10)
    assert q.y_m == pytest.approx(0.1, abs=1e-12)  # once


def test_bad_faults_are_refused_by_name():
    p = plant()
    with pytest.raises(ValueError, match="plant fault must be one of"):
        p.inject_fault("pot_melt", 1, 0.0)
    with pytest.raises(ValueError, match="pot_stuck: wheel must be 1..4, got None"):
        p.inject_fault("pot_stuck", None, 0.0)

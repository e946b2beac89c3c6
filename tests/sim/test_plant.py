"""The virtual robot, against hand-computed values (docs/internals.md conventions)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pivotrig.io.scenario import PlantConfig, PotDropout
from pivotrig.protocol import K_C, WIRING
from pivotrig.sim.plant import Plant, to_chassis_matrix, wheel_positions_m

DT = 0.005  # one 200 Hz control tick
VMAX = 3.0  # drive_max_mps
HALF_L, HALF_W = 7 * 0.0254, 5 * 0.0254  # 14 in x 10 in


def plant(lft: int = 1, **cfg: object) -> Plant:
    """The numbers below are hand-computed for these motor figures, not the defaults."""
    motors = {"pivot_max_rate_rads": 8.0, "pivot_tau_s": 0.04, "drive_max_mps": VMAX,
              "drive_tau_s": 0.08, "motor_timeout_s": 0.1, "physics_hz": 1000}
    return Plant(PlantConfig(**{**motors, **cfg}), lft)


def hold(p: Plant, steer: tuple | None, drive: tuple | None, seconds: float) -> None:
    p.step(steer, drive, DT)
    for _ in range(round(seconds / DT) - 1):
        p.step(steer, drive, DT)  # keep sending, like the firmware does


def set_angles(p: Plant, deg: tuple[float, ...]) -> None:
    p.angle_rad[:] = [math.radians(a) for a in deg]


# --------------------------------------------------------------------------- pots


def test_pot_counts_ideal() -> None:
    assert 1024 / (3 * math.pi / 2) == K_C
    p = plant()
    assert p.pot_counts() == [512, 512, 512, 512]
    set_angles(p, (90, -90, 135, -135))
    # 512 -/+ 217.29 * pi/2 = 512 -/+ 341.33; +-3pi/4 reaches 0 and 1024 (clamped to 1023)
    assert p.pot_counts() == [171, 853, 0, 1023]


def test_pot_offset_gain_and_drift() -> None:
    p = plant(pot_offset_counts=(10, -10, 0, 0), pot_gain_error=(0.1, 0, 0, 0),
              pot_drift_counts_per_s=(0, 0, 2.0, -4.0))
    p.angle_rad[:] = [1.0, 1.0, 0.0, 0.0]
    hold(p, None, None, 1.0)
    # 512 - 217.29 * 1.1 + 10 = 282.98; 512 - 217.29 - 10 = 284.71; 512 + 2; 512 - 4
    assert p.pot_counts() == [283, 285, 514, 508]


def test_pot_noise_is_seeded_and_has_the_configured_sigma() -> None:
    a, b, c = (plant(seed=s, pot_noise_counts=5.0) for s in (3, 3, 4))
    sa = np.array([a.pot_counts() for _ in range(5000)])
    sb = np.array([b.pot_counts() for _ in range(5000)])
    sc = np.array([c.pot_counts() for _ in range(5000)])
    assert (sa == sb).all() and not (sa == sc).all()
    assert abs(sa.mean() - 512) < 0.3
    assert sa.std() == pytest.approx(5.0, rel=0.1)  # quantisation adds only 1/12 count^2


def test_pot_spikes() -> None:
    p = plant(pot_spike_prob=0.02, pot_spike_counts=100)
    d = np.array([p.pot_counts() for _ in range(5000)]) - 512
    assert set(np.unique(d)) == {-100, 0, 100}
    assert (d != 0).mean() == pytest.approx(0.02, rel=0.2)
    assert (d > 0).sum() == pytest.approx((d < 0).sum(), rel=0.3)


def test_pot_dropouts_and_wire_faults() -> None:
    p = plant(pot_dropouts=(PotDropout(wheel=2, t_s=0.1, duration_s=0.05, rail="low"),))
    p.inject_fault("pot_short", 4, 0.1, 0.1)
    p.inject_fault("pot_open", 1, 0.2)  # no duration: for the rest of the run
    seen = {}
    for _ in range(80):
        seen[round(p.t_s, 3)] = p.pot_counts()
        p.step(None, None, DT)
    assert seen[0.095] == [512, 512, 512, 512]
    assert seen[0.1] == [512, 0, 512, 1023]
    assert seen[0.145] == [512, 0, 512, 1023]
    assert seen[0.15] == [512, 512, 512, 1023]
    assert seen[0.2] == [0, 512, 512, 512]
    assert seen[0.395] == [0, 512, 512, 512]
    with pytest.raises(ValueError, match="plant fault must be one of"):
        p.inject_fault("can_drop", 1, 0.0)
    with pytest.raises(ValueError, match="wheel must be 1..4"):
        p.inject_fault("pot_open", 5, 0.0)


# --------------------------------------------------------------------------- pivots


def test_pivot_step_response_rate_and_time_constant() -> None:
    p = plant()
    u, tau, target = 0.5, 0.04, 0.5 * 8.0
    rates = []
    for _ in range(300):
        p.step((u, -u, u, -u), None, 0.001)
        rates.append(p.rate_rads[0])
    rates_arr = np.array(rates)
    t = np.arange(1, 301) * 0.001
    final = target * (1 - math.exp(-0.3 / tau))  # 7.5 tau: 99.94 % of the commanded rate
    assert rates_arr[-1] == pytest.approx(final, rel=1e-9)
    assert p.rate_rads == pytest.approx([final, -final, final, -final], rel=1e-9)
    t63 = np.interp(target * (1 - math.exp(-1)), rates_arr, t)
    assert t63 == pytest.approx(tau, rel=0.05)
    # angle = target * (t - tau * (1 - exp(-t / tau)))
    assert p.angle_rad[0] == pytest.approx(target * (0.3 - tau * (1 - math.exp(-0.3 / tau))))


def test_pivot_deadband_is_static_friction() -> None:
    p = plant()
    hold(p, (0.019, -0.019, 0.0, 0.021), None, 0.5)
    assert p.angle_rad[:3] == [0.0, 0.0, 0.0] and p.angle_rad[3] > 0.0


def test_hard_stop_is_never_exceeded_and_released() -> None:
    p = plant(initial_angle_deg=(130, -130, 0, 0))
    lim = math.radians(140.0)
    for _ in range(400):
        p.step((1.0, -1.0, 0.0, 0.0), None, 0.001)
        assert abs(p.angle_rad[0]) <= lim and abs(p.angle_rad[1]) <= lim
    assert p.angle_rad[:2] == [lim, -lim] and p.rate_rads[:2] == [0.0, 0.0]
    p.step((-1.0, 1.0, 0.0, 0.0), None, 0.02)
    assert p.angle_rad[0] < lim and p.angle_rad[1] > -lim


def test_pivot_stall_freezes_one_pivot_for_its_interval() -> None:
    p = plant()
    p.inject_fault("pivot_stall", 3, 0.1, 0.2)
    hold(p, (0.5,) * 4, None, 0.1)
    a3 = p.angle_rad[2]
    hold(p, (0.5,) * 4, None, 0.2)
    assert p.angle_rad[2] == a3 and p.rate_rads[2] == 0.0
    assert p.angle_rad[0] > a3 + 0.5  # the others kept turning
    hold(p, (0.5,) * 4, None, 0.05)
    assert p.angle_rad[2] > a3


# --------------------------------------------------------------------------- drive and chassis


def test_straight_drive_x_bias_moves_plus_x_at_drive_max() -> None:
    p = plant()
    cmd = (1.0, -1.0, -1.0, 1.0)  # x-bias: right side +, left side -
    hold(p, (0.0,) * 4, cmd, 1.0)
    tau = 0.08
    assert p.wheel_mps == pytest.approx([VMAX] * 4, rel=1e-4)
    vx, vy, wz = p.twist
    assert vx == pytest.approx(VMAX, rel=1e-4) and abs(vy) < 1e-12 and abs(wz) < 1e-12
    assert p.x_m == pytest.approx(VMAX * (1.0 - tau * (1 - math.exp(-1.0 / tau))), rel=1e-6)
    assert abs(p.y_m) < 1e-12 and abs(p.yaw_rad) < 1e-12


def test_firmware_lft_mismatch_drives_backwards() -> None:
    p = plant(lft=-1)  # robot wired the other way
    hold(p, None, (1.0, -1.0, -1.0, 1.0), 1.0)
    assert p.vx_mps == pytest.approx(-VMAX, rel=1e-4) and p.x_m < -2.0


def test_y_bias_pivots_outboard_drive_toward_east() -> None:
    # y-bias centre positions (drive-logic.md): alpha = +pi/2 for wheels 1, 3, -pi/2 for 2, 4.
    # Orientation 2 (front = E): right side = wheels 1, 2 get -, left side 3, 4 get +.
    p = plant()
    set_angles(p, (90, -90, 90, -90))
    hold(p, (0.0,) * 4, (-1.0, -1.0, 1.0, 1.0), 1.0)
    vx, vy, wz = p.twist
    assert vy == pytest.approx(-VMAX, rel=1e-4)  # -y is east: forward for orientation 2
    assert abs(vx) < 1e-9 and abs(wz) < 1e-9
    assert p.y_m < -2.0 and abs(p.x_m) < 1e-9


def test_spin_with_tangential_wheels_is_pure_rotation() -> None:
    p = plant()
    pos = wheel_positions_m(14.0, 10.0)
    assert np.allclose(pos, [(-HALF_L, -HALF_W), (-HALF_L, HALF_W), (HALF_L, HALF_W),
                             (HALF_L, -HALF_W)])
    set_angles(p, tuple(math.degrees(math.atan2(x, -y)) for x, y in pos))  # CCW tangent
    cmd = tuple(float(w) for w in WIRING)  # every wheel rolling forward
    hold(p, (0.0,) * 4, cmd, 2.0)  # 25 drive time constants: at full speed
    radius = math.hypot(HALF_L, HALF_W)  # 0.2185 m
    vx, vy, wz = p.twist
    assert wz == pytest.approx(VMAX / radius, rel=1e-4)  # 13.73 rad/s
    assert abs(vx) < 1e-9 and abs(vy) < 1e-9
    assert math.hypot(p.x_m, p.y_m) < 1e-9
    # yaw = integral of (V / r)(1 - exp(-t / tau)) over 2 s
    assert p.yaw_rad == pytest.approx(VMAX / radius * (2.0 - 0.08 * (1 - math.exp(-25))))
    assert p.kinematics_residual_mps() < 1e-12


def test_forward_kinematics_is_the_least_squares_solution() -> None:
    pos = wheel_positions_m(14.0, 10.0)
    rows = []
    for x, y in pos:
        rows += [[1.0, 0.0, -y], [0.0, 1.0, x]]
    m = np.array(rows)
    assert np.allclose(to_chassis_matrix(pos), np.linalg.pinv(m))
    # inconsistent wheels (wheel 4 turned 90 deg): twist = lstsq, residual = its RMS
    p = plant()
    set_angles(p, (0, 0, 0, 90))
    hold(p, (0.0,) * 4, (1.0, -1.0, -1.0, 1.0), 2.0)
    v = []
    for k in range(4):
        v += [p.wheel_mps[k] * math.cos(p.angle_rad[k]), p.wheel_mps[k] * math.sin(p.angle_rad[k])]
    best, residual, *_ = np.linalg.lstsq(m, np.array(v), rcond=None)
    assert p.twist == pytest.approx(tuple(best), abs=1e-9)
    # wheel 4 (front right) pushing +y turns the chassis CCW; the others roll +x
    assert p.vx_mps == pytest.approx(0.75 * VMAX, rel=1e-4)
    assert p.vy_mps == pytest.approx(0.25 * VMAX, rel=1e-4) and p.wz_rads > 0.0
    assert p.kinematics_residual_mps() == pytest.approx(math.sqrt(residual[0] / 8), rel=1e-6)
    assert p.kinematics_residual_mps() > 0.5


def test_crab_diagonal_moves_along_the_wheel_angle() -> None:
    p = plant()
    set_angles(p, (45, 45, 45, 45))
    hold(p, (0.0,) * 4, (0.5, -0.5, -0.5, 0.5), 2.0)
    assert p.vx_mps == pytest.approx(1.5 * math.cos(math.pi / 4), rel=1e-4)
    assert p.vy_mps == pytest.approx(1.5 * math.sin(math.pi / 4), rel=1e-4)
    assert p.x_m == pytest.approx(p.y_m, rel=1e-9)


def test_pose_is_integrated_in_the_world_frame() -> None:
    # driving forward while spinning: body speed constant, heading turns, path is a circle
    p = plant()
    set_angles(p, (0, 0, 0, 0))
    p.yaw_rad = 0.0
    hold(p, (0.0,) * 4, (1.0, -1.0, -1.0, 1.0), 1.0)
    x_straight = p.x_m
    p2 = plant()
    p2.yaw_rad = math.pi / 2  # facing world +y
    hold(p2, (0.0,) * 4, (1.0, -1.0, -1.0, 1.0), 1.0)
    assert p2.y_m == pytest.approx(x_straight, rel=1e-9) and abs(p2.x_m) < 1e-9


# --------------------------------------------------------------------------- commands


def test_motor_timeout_stops_motors_100ms_after_the_last_command() -> None:
    q = plant()  # one command at t = 0, then nothing
    q.step((0.5,) * 4, (1.0, -1.0, -1.0, 1.0), 0.099)
    r_held, v_held = q.rate_rads[0], q.wheel_mps[0]
    q.step(None, None, 0.401)
    assert r_held > 3.5 and v_held > 2.0
    assert abs(q.rate_rads[0]) < 1e-3 and abs(q.wheel_mps[0]) < 0.05
    assert q.angle_rad[0] == pytest.approx(  # moved while held, then coasted to rest
        4.0 * (0.1 - 0.04 * (1 - math.exp(-0.1 / 0.04))) + 0.04 * 4.0 * (1 - math.exp(-0.1 / 0.04)),
        rel=1e-3)


def test_commands_refresh_the_timeout() -> None:
    p = plant()
    hold(p, (0.5,) * 4, (1.0, -1.0, -1.0, 1.0), 0.5)
    assert p.rate_rads[0] == pytest.approx(4.0, rel=1e-3)
    assert p.wheel_mps[0] == pytest.approx(VMAX * (1 - math.exp(-0.5 / 0.08)), rel=1e-3)


def test_commands_are_clamped_and_counted() -> None:
    p = plant()
    p.set_commands((2.0, -3.0, float("nan"), 0.5), (1.5, 0.0, 0.0, 0.0))
    assert p.steer_cmd == [1.0, -1.0, 0.0, 0.5] and p.drive_cmd == [1.0, 0.0, 0.0, 0.0]
    assert p.bad_cmd_count == 4


def test_partial_substeps_and_determinism() -> None:
    a, b = plant(pot_noise_counts=2.0), plant(pot_noise_counts=2.0)
    for p in (a, b):
        for n in range(200):
            p.pot_counts()
            p.step((0.3, -0.2, 0.1, 0.0), (0.4, -0.4, -0.4, 0.4), 0.0025 if n % 2 else 0.0035)
    assert a.t_us == 600_000 and a.t_s == pytest.approx(0.6)
    assert a.angle_rad == b.angle_rad and a.pose == b.pose and a.pot_counts() == b.pot_counts()
    c = plant()  # same motion in 1 ms steps: the lags are integrated exactly, so close
    for _ in range(600):
        c.step((0.3, -0.2, 0.1, 0.0), (0.4, -0.4, -0.4, 0.4), 0.001)
    assert c.angle_rad == pytest.approx(a.angle_rad, rel=1e-9)
    assert c.x_m == pytest.approx(a.x_m, rel=1e-3)


def test_plant_rejects_bad_lft() -> None:
    with pytest.raises(ValueError, match="lft must be"):
        Plant(PlantConfig(), 0)


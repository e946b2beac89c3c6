"""Tracking with non-zero stored pot offsets (issue 21, behaviour 1).

A pot reads c = 512 - K_c a + o (K_c = 1024 / (1.5 pi) = 217.3 counts/rad, o the
mounting offset in counts); the firmware takes a = (512 + POTk_OFS - c) / K_c. With
POTk_OFS = o the estimate is the true angle; with POTk_OFS = 0 it is a - o / K_c, so a
pivot held on its setpoint by the PID sits at setpoint + o / K_c: the error is offset /
K_c (30 counts = 7.91°), which shows that the offset path is really taken.

Offsets used: 30, -40, 25, -35 counts (within POT_OFS_MAX = 60), different on each wheel
and of both signs, so a swapped wheel or a flipped sign shows.

- on the core: the estimate from a reading, both ways (one count = 0.26°);
- end to end, lockstep SITL, every mode: the *true* angles track the setpoints within
  the usual bar (0.5° once settled, as scenarios/crab_steps.yaml), and with the offsets
  left at 0 the settled error of wheel k is |o_k| / K_c within 0.3° (the PID's integral
  removes the steady error of the estimate, not of the truth).
"""

from __future__ import annotations

import math

import pytest
from _core import DEG, counts_at
from _rig import K_C, pivotrig_run

OFFSETS = [30.0, -40.0, 25.0, -35.0]
OFS_PARAMS = {f"POT{k + 1}_OFS": o for k, o in enumerate(OFFSETS)}
STEADY_BAR_DEG = 0.5
ZERO_OFS_TOL_DEG = 0.3


@pytest.mark.parametrize("angle_deg", [-120.0, -45.0, 0.0, 30.0, 110.0])
def test_estimate_uses_each_wheels_stored_offset(core, angle_deg):
    a = angle_deg * DEG
    counts = [counts_at(a, o) for o in OFFSETS]
    core.reset(KF_ENABLE=0, **OFS_PARAMS)
    s = core.step(counts=counts)
    # rounding the reading to a count: 0.5 / K_c = 0.13°
    assert s.estimate == pytest.approx([a] * 4, abs=0.5 / K_C + 1e-6), (
        f"pivots at {angle_deg}°, offsets {OFFSETS}: estimates "
        f"{[round(e / DEG, 3) for e in s.estimate]}°")
    core.reset(KF_ENABLE=0)
    s = core.step(counts=counts)
    assert s.estimate == pytest.approx([a - o / K_C for o in OFFSETS], abs=0.5 / K_C + 1e-6)


def _js(x, y, r=0.0):
    return {"x": x, "y": y, "r": r}


# every mode's scenario: a few setpoint steps, each held 1.5 s (settle within 0.5 s)
JOYSTICK = {
    "crab": [(0.0, 0.6), (-0.42, 0.42), (0.52, 0.3), (0.0, -0.6)],  # 0°, 45°, -60°, back
    "snake": [(0.0, 0.6), (0.5, 0.6), (-0.5, 0.6), (0.0, 0.6)],
    "auto": [(0.0, 0.6), (0.6, 0.6), (-0.6, 0.6), (0.0, 0.6)],
    "tank": [(0.0, 0.6), (0.5, 0.3), (-0.5, 0.3), (0.0, -0.6)],
    "swerve": [(0.0, 0.5, 0.0), (0.0, 0.4, 0.4), (0.4, 0.0, -0.4), (-0.3, -0.3, 0.2)],
}


def _scenario(mode: str, params: dict[str, float], name: str) -> dict:
    """Steps of the stick (a step: two keyframes at the same time), each held 1.5 s."""
    keys, t = [], 0.0
    for i, stick in enumerate(JOYSTICK[mode]):
        if i:
            keys.append({"t_s": t, **_js(*JOYSTICK[mode][i - 1])})
        keys.append({"t_s": t, **_js(*stick)})
        t += 1.5
    return {
        "name": name,
        "duration_s": t,
        "firmware": {"mode": mode, "params": params},
        "plant": {"seed": 3, "pot_noise_counts": 0.0, "pot_offset_counts": OFFSETS},
        "joystick": keys,
        "expect": {"settle": {"tol_deg": 2.0, "within_s": 0.5}},
    }


@pytest.mark.sitl
@pytest.mark.parametrize("mode", list(JOYSTICK))
def test_true_angles_track_with_stored_offsets_in_every_mode(mode, tmp_path, sitl_binary):
    rep = pivotrig_run(_scenario(mode, OFS_PARAMS, f"ofs_{mode}"), tmp_path, sitl_binary)
    for w in rep["metrics"]["wheels"]:
        assert w["steady_samples"] > 100, f"{mode}: wheel {w['wheel']} has no settled part"
        assert w["steady_max_error_deg"] <= STEADY_BAR_DEG, (
            f"{mode}, offsets {OFFSETS} stored: wheel {w['wheel']} true angle "
            f"{w['steady_max_error_deg']}° off its setpoint once settled "
            f"(bar {STEADY_BAR_DEG}°; outputs in {tmp_path})")
    assert rep["passed"], rep["expectations"]


@pytest.mark.sitl
@pytest.mark.parametrize("mode", list(JOYSTICK))
def test_offsets_left_at_zero_miss_by_offset_over_k_c(mode, tmp_path, sitl_binary):
    rep = pivotrig_run(_scenario(mode, {}, f"noofs_{mode}"), tmp_path, sitl_binary)
    for k, w in enumerate(rep["metrics"]["wheels"]):
        want = math.degrees(abs(OFFSETS[k]) / K_C)  # 7.91, 10.55, 6.59, 9.23°
        assert w["steady_rms_error_deg"] == pytest.approx(want, abs=ZERO_OFS_TOL_DEG), (
            f"{mode}, POT{k + 1}_OFS = 0 with a {OFFSETS[k]:g}-count offset: settled error "
            f"{w['steady_rms_error_deg']}°, offset / K_c = {want:.2f}° (outputs in {tmp_path})")

"""Scenario loading and validation, and the joystick keyframe player."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from pivotrig.errors import ScenarioError
from pivotrig.io.scenario import (
    EXPECT,
    FAULTS,
    FLAGS,
    MODES,
    STEERING,
    Joystick,
    Keyframe,
    PlantConfig,
    load_scenario,
    parse_scenario,
)

FULL = """\
name: crab square
duration_s: 10
joy_hz: 25
firmware:
  mode: crab
  orientation: 2
  lft: -1
  steering: continuous
  rate_hz: 250
  telemetry_hz: 25
  params: {STEER_KP: 2.5, ARC_LIM_DEG: 128}
plant:
  seed: 7
  pot_noise_counts: 1.5
  pot_offset_counts: [1, -2, 3, 0]
  pot_dropouts:
    - {wheel: 3, t_s: 2.0, duration_s: 0.5, rail: high}
  lft: 1
  initial_angle_deg: [10, 0, 0, -10]
joystick:
  - {t_s: 0, x: 0, y: 0}
  - {t_s: 1, x: 0, y: 1, r: 0.5}
  - {t_s: 1, x: 1, y: 0}
events:
  - {t_s: 5, fault: pivot_stall, wheel: 2, duration_s: 1.0}
  - {t_s: 3, orientation: 1, mode: snake}
  - {t_s: 4, param: {STEER_KP: 3, STEER_KD: 0.1}}
  - {t_s: 6, fault: can_drop, duration_s: 0.3}
  - {t_s: 7, steering: table, lft: 1}
expect:
  settle: {tol_deg: 3}
  steady_error_deg: 1.5
  drive_crab:
  odom_final: {x_m: [-1, 1]}
  flags_never: [link_loss]
  flags_seen: [stall_2]
"""


def write(tmp_path: Path, text: str, name: str = "s.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def errors_of(data: dict, source: str = "x.yaml") -> list[str]:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, source)
    return str(info.value).splitlines()


def minimal(**extra: object) -> dict:
    return {"name": "m", "duration_s": 5.0, **extra}


def test_full_file_parses_with_every_section(tmp_path: Path) -> None:
    scn = load_scenario(write(tmp_path, FULL))
    assert scn.name == "crab square" and scn.duration_s == 10.0
    assert scn.path == str(tmp_path / "s.yaml") and scn.joy_hz == 25
    fw = scn.firmware
    assert (fw.mode, fw.mode_id, fw.orientation, fw.lft) == ("crab", 1, 2, -1)
    assert (fw.steering, fw.steering_id, fw.rate_hz, fw.telemetry_hz) == ("continuous", 1, 250, 25)
    assert fw.params == {"STEER_KP": 2.5, "ARC_LIM_DEG": 128.0} and fw.period_us == 4000
    pl = scn.plant
    assert pl.seed == 7 and pl.pot_noise_counts == 1.5 and pl.lft == 1
    assert pl.pot_offset_counts == (1.0, -2.0, 3.0, 0.0)
    assert pl.pot_dropouts[0].wheel == 3 and pl.pot_dropouts[0].counts == 1023
    assert pl.initial_angle_deg == (10.0, 0.0, 0.0, -10.0)
    assert pl.drive_max_mps == PlantConfig().drive_max_mps  # untouched default
    assert scn.joystick == (Keyframe(0, 0, 0, 0), Keyframe(1, 0, 1, 0.5), Keyframe(1, 1, 0, 0))
    # events: sorted by time (stable), one per action in file order, params split
    got = [(e.t_s, e.kind, e.data) for e in scn.events]
    assert got == [
        (3.0, "orientation", {"value": 1}),
        (3.0, "mode", {"mode": "snake", "value": 2}),
        (4.0, "param", {"name": "STEER_KP", "value": 3.0}),
        (4.0, "param", {"name": "STEER_KD", "value": 0.1}),
        (5.0, "fault", {"fault": "pivot_stall", "wheel": 2, "duration_s": 1.0, "params": {}}),
        (6.0, "fault", {"fault": "can_drop", "wheel": None, "duration_s": 0.3, "params": {}}),
        (7.0, "steering", {"steering": "table", "value": 0}),
        (7.0, "lft", {"value": 1}),
    ]
    assert scn.expect == {
        "max_abs_angle_deg": 135.0,  # always checked
        "settle": {"tol_deg": 3.0, "within_s": 0.5},
        "steady_error_deg": 1.5,
        "drive_crab": {"tol": 0.02},
        "odom_final": {"x_m": (-1.0, 1.0)},
        "flags_never": ("link_loss",),
        "flags_seen": ("stall_2",),
    }


def test_defaults_of_a_minimal_scenario() -> None:
    scn = parse_scenario(minimal(), "m.yaml")
    fw = scn.firmware
    assert (fw.mode, fw.orientation, fw.lft, fw.steering) == ("crab", 1, 1, "table")
    assert (fw.rate_hz, fw.telemetry_hz, fw.params, scn.joy_hz) == (200, 50, {}, 50)
    assert scn.plant == PlantConfig() and scn.plant.lft is None
    assert scn.joystick == () and scn.events == ()
    assert scn.expect == {"max_abs_angle_deg": 135.0}


def test_tables() -> None:
    assert MODES == {"crab": 1, "snake": 2, "auto": 3, "tank": 4, "swerve": 5}
    assert STEERING == {"table": 0, "continuous": 1}
    assert sorted(FLAGS.values()) == [1 << i for i in range(18)]
    assert FLAGS["steer_test"] == 1 << 16  # the check drive after a calibration


def test_error_names_file_key_and_reason(tmp_path: Path) -> None:
    path = write(tmp_path, "name: a\nduration_s: 1\nfirmware: {orientation: 7}\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: firmware.orientation: must be an integer 1..4, got 7"


def test_all_errors_reported_together() -> None:
    errs = errors_of({
        "name": "", "duration_s": -1, "colour": "red",
        "firmware": {"mode": "drift", "lft": 0, "steering": True, "params": {"kp": 1}},
        "plant": {"pot_offset_counts": [1, 2, 3], "seed": 1.5, "pivot_tau_s": 0,
                  "pot_dropouts": [{"wheel": 5, "t_s": 0, "duration_s": 1, "rail": "mid"}],
                  "wobble": 1},
        "expect": {"settle": {"tol": 1}, "odom_final": {"z_m": [0, 1]}, "flags_seen": ["x"],
                   "max_abs_angle_deg": 200, "speed": 1},
    })
    expected = [
        "x.yaml: colour: unknown key",
        "x.yaml: name: must be a non-empty string, got ''",
        "x.yaml: duration_s: must be a number > 0, got -1",
        "x.yaml: firmware.mode: must be one of crab, snake, auto, tank, swerve, got 'drift'",
        "x.yaml: firmware.lft: must be one of 1, -1, got 0",
        "x.yaml: firmware.steering: must be one of table, continuous, got true",
        "x.yaml: firmware.params.kp: parameter names are 1-16 characters",
        "x.yaml: plant.wobble: unknown key",
        "x.yaml: plant.seed: must be an integer >= 0, got 1.5",
        "x.yaml: plant.pot_offset_counts: must be a list of 4, got a list of 3",
        "x.yaml: plant.pot_dropouts[0].wheel: must be an integer 1..4, got 5",
        "x.yaml: plant.pot_dropouts[0].rail: must be one of low, high, got 'mid'",
        "x.yaml: plant.pivot_tau_s: must be a number > 0, got 0",
        "x.yaml: expect.speed: unknown key",
        "x.yaml: expect.max_abs_angle_deg: must be a number in (0, 180], got 200",
        "x.yaml: expect.settle.tol: unknown key",
        "x.yaml: expect.odom_final.z_m: unknown key",
        "x.yaml: expect.flags_seen[0]: must be one of pot_fault_1",
    ]
    for want in expected:
        assert any(e.startswith(want) for e in errs), (want, errs)
    assert len(errs) == len(expected) + 1  # + "odom_final needs at least one axis"


def test_required_and_type_errors() -> None:
    assert errors_of({}) == ["x.yaml: name: missing (required)",
                             "x.yaml: duration_s: missing (required)"]
    assert errors_of(["a"]) == ["x.yaml: (top level): must be a mapping, got a list of 1"]
    assert errors_of(minimal(firmware=[1])) == [
        "x.yaml: firmware: must be a mapping, got a list of 1"]
    assert errors_of(minimal(joystick={"t_s": 0})) == [
        "x.yaml: joystick: must be a list of keyframes {t_s, x, y, r}, got a mapping"]
    assert errors_of(minimal(duration_s=float("nan")))[0].startswith(
        "x.yaml: duration_s: must be a number > 0, got nan")


def test_cross_field_checks() -> None:
    errs = errors_of(minimal(firmware={"rate_hz": 300, "telemetry_hz": 400}, joy_hz=500,
                             plant={"initial_angle_deg": [0, 141, 0, 0]}))
    assert errs == [
        "x.yaml: firmware.rate_hz: must divide 1000000 (whole-microsecond tick), got 300",
        "x.yaml: firmware.telemetry_hz: must be <= rate_hz 300, got 400",
        "x.yaml: joy_hz: must be <= firmware.rate_hz 300, got 500",
        "x.yaml: plant.initial_angle_deg[1]: must be within hard_stop_deg ±140, got 141",
    ]


def test_keyframe_rules() -> None:
    errs = errors_of(minimal(joystick=[
        {"t_s": 1, "x": 0, "y": 0}, {"t_s": 0.5, "x": 0, "y": 0},
        {"t_s": 2, "x": 0, "y": 0}, {"t_s": 2, "x": 0, "y": 0}, {"t_s": 2, "x": 0, "y": 0},
        {"t_s": 3, "x": 1.5, "y": 0}, {"t_s": 4, "y": 0}, {"t_s": 5, "x": 0, "y": 0, "z": 1},
    ]))
    assert errs == [
        "x.yaml: joystick[1].t_s: keyframes must be in non-decreasing time, got 0.5 after 1",
        "x.yaml: joystick[4].t_s: at most two keyframes (a step) may share t_s 2",
        "x.yaml: joystick[5].x: must be a number in [-1, 1], got 1.5",
        "x.yaml: joystick[6].x: missing (required)",
        "x.yaml: joystick[7].z: unknown key (expected one of: t_s, x, y, r)",
    ]


def test_event_rules() -> None:
    errs = errors_of(minimal(events=[
        {"t_s": 6, "mode": "crab"},
        {"t_s": 1},
        {"t_s": 1, "wheel": 2, "mode": "tank"},
        {"t_s": 1, "fault": "pot_open"},
        {"t_s": 1, "fault": "firmware_kill", "wheel": 1},
        {"t_s": 1, "fault": "meteor"},
        {"t_s": 1, "param": {"TOO_LONG_PARAMETER_NAME": 1}},
        {"mode": "crab"},
        "crab",
    ]))
    assert errs == [
        "x.yaml: events[0].t_s: must be within duration_s 5, got 6",
        "x.yaml: events[1]: needs at least one of: mode, orientation, lft, steering, param, "
        "fault, command",
        "x.yaml: events[2].wheel: only allowed with a fault",
        "x.yaml: events[3].wheel: missing (required for fault pot_open)",
        ("x.yaml: events[4].wheel: not allowed for fault firmware_kill (a fault of the "
         "firmware process, not of a wheel)"),
        f"x.yaml: events[5].fault: must be one of {', '.join(FAULTS)}, got 'meteor'",
        ("x.yaml: events[6].param.TOO_LONG_PARAMETER_NAME: parameter names are 1-16 "
         "characters A-Z, 0-9, _ starting with a letter"),
        "x.yaml: events[7].t_s: missing (required)",
        "x.yaml: events[8]: must be a mapping, got 'crab'",
    ]


def test_fault_without_duration_lasts_for_the_run() -> None:
    scn = parse_scenario(minimal(events=[{"t_s": 1, "fault": "firmware_kill"}]), "x")
    assert scn.events[0].data == {"fault": "firmware_kill", "wheel": None, "duration_s": None,
                                  "params": {}}


def test_inject_failure_command_takes_unit_type_and_instance() -> None:
    scn = parse_scenario(minimal(events=[
        {"t_s": 1, "command": "inject_failure", "unit": 2, "type": 2, "instance": 3},
        {"t_s": 2, "command": "inject_failure", "unit": 101, "type": 1}]), "x")
    assert [e.data for e in scn.events] == [
        {"command": "inject_failure", "unit": 2, "type": 2, "instance": 3},
        {"command": "inject_failure", "unit": 101, "type": 1, "instance": 0}]  # 0: all
    errs = errors_of(minimal(events=[
        {"t_s": 1, "command": "clear_faults", "unit": 2},
        {"t_s": 1, "command": "inject_failure", "type": 2},
        {"t_s": 1, "command": "inject_failure", "unit": 2.5, "type": 2}]))
    assert errs == [
        "x.yaml: events[0].unit: only allowed with command: inject_failure",
        "x.yaml: events[1].unit: missing (required for command inject_failure)",
        "x.yaml: events[2].unit: must be an integer 0..255, got 2.5",
    ]


def test_yaml_syntax_error_names_file_and_line(tmp_path: Path) -> None:
    path = write(tmp_path, "name: a\nduration_s: 1\nfirmware: {mode: crab\n", "bad.yaml")
    with pytest.raises(ScenarioError, match=rf"^{path}: line 4, column 1: YAML syntax error"):
        load_scenario(path)


def test_duplicate_key_is_an_error(tmp_path: Path) -> None:
    path = write(tmp_path, "name: a\nduration_s: 1\nname: b\n", "dup.yaml")
    with pytest.raises(ScenarioError, match=rf"^{path}: line 3, column 1: .*duplicate key "
                                            r"'name' \(first on line 1\)"):
        load_scenario(path)


def test_missing_and_empty_files(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"nope\.yaml: cannot read scenario"):
        load_scenario(tmp_path / "nope.yaml")
    with pytest.raises(ScenarioError, match=r"empty\.yaml: \(top level\): empty file"):
        load_scenario(write(tmp_path, "", "empty.yaml"))


def test_expect_keys_match_the_report_checkers() -> None:
    from pivotrig.report.evaluate import CHECKS

    assert set(CHECKS) == set(EXPECT)


# --------------------------------------------------------------------------- joystick


def test_joystick_zero_before_linear_step_and_hold() -> None:
    js = Joystick([Keyframe(1.0, 0.0, 0.0), Keyframe(2.0, 1.0, -0.5, 0.25),
                   Keyframe(3.0, 1.0, -0.5), Keyframe(3.0, -1.0, 1.0, 1.0),
                   Keyframe(4.0, 0.0, 0.0)])
    assert js.at(0.0) == (0.0, 0.0, 0.0)
    assert js.at(0.999) == (0.0, 0.0, 0.0)
    assert js.at(1.0) == (0.0, 0.0, 0.0)
    assert js.at(1.5) == pytest.approx((0.5, -0.25, 0.125))
    assert js.at(2.5) == pytest.approx((1.0, -0.5, 0.125))
    assert js.at(2.999999) == pytest.approx((1.0, -0.5, 0.0), abs=1e-5)
    assert js.at(3.0) == (-1.0, 1.0, 1.0)  # the second of a step holds at its time
    assert js.at(3.5) == pytest.approx((-0.5, 0.5, 0.5))
    assert js.at(4.0) == (0.0, 0.0, 0.0)
    assert js.at(100.0) == (0.0, 0.0, 0.0)


def test_joystick_first_keyframe_jumps_from_zero_and_empty_is_zero() -> None:
    js = Joystick([Keyframe(0.5, 0.2, 0.4, -0.6)])
    assert js.at(0.49) == (0.0, 0.0, 0.0) and js.at(0.5) == (0.2, 0.4, -0.6)
    assert Joystick([]).at(3.0) == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        Joystick([Keyframe(1.0, 0, 0), Keyframe(0.5, 0, 0)])


def _reference(frames: list[Keyframe], t: float) -> tuple[float, float, float]:
    """Plain reading of the contract, for comparison."""
    before = [f for f in frames if f.t_s <= t]
    if not before:
        return (0.0, 0.0, 0.0)
    a = before[-1]
    after = [f for f in frames if f.t_s > t]
    if not after:
        return (a.x, a.y, a.r)
    b = after[0]
    u = (t - a.t_s) / (b.t_s - a.t_s)
    return (a.x + u * (b.x - a.x), a.y + u * (b.y - a.y), a.r + u * (b.r - a.r))


unit = st.floats(-1.0, 1.0)


@given(st.lists(st.tuples(st.integers(0, 20), unit, unit, unit), max_size=8),
       st.floats(-1.0, 25.0))
def test_joystick_matches_the_contract(raw: list, t: float) -> None:
    times = sorted(r[0] * 0.5 for r in raw)
    frames, seen = [], {}
    for ts, (_, x, y, r) in zip(times, raw, strict=True):
        if seen.get(ts, 0) < 2:  # at most two per time, as validation enforces
            seen[ts] = seen.get(ts, 0) + 1
            frames.append(Keyframe(ts, x, y, r))
    assert Joystick(frames).at(t) == pytest.approx(_reference(frames, t), abs=1e-12)


def test_fault_params_are_the_kinds_own_with_defaults_and_ranges() -> None:
    scn = parse_scenario(minimal(events=[
        {"t_s": 1, "fault": "can_corrupt", "duration_s": 1},
        {"t_s": 1, "fault": "pot_drift", "wheel": 3, "counts_per_s": -2},
        {"t_s": 1, "fault": "shove", "dyaw_deg": 5},
    ]), "x")
    assert [e.data["params"] for e in scn.events] == [
        {"bits": 1, "pct": 100.0},
        {"counts_per_s": -2.0},
        {"rate_rads": 0.0, "dx_m": 0.0, "dy_m": 0.0, "dyaw_deg": 5.0},
    ]
    errs = errors_of(minimal(events=[
        {"t_s": 1, "fault": "pot_drift", "wheel": 1},
        {"t_s": 1, "fault": "pot_noise", "wheel": 1, "sigma_counts": 0},
        {"t_s": 1, "fault": "can_corrupt", "bits": 1.5},
        {"t_s": 1, "fault": "pot_gain", "wheel": 1, "gain": 1.1, "ms": 3},
        {"t_s": 1, "fault": "shove"},
        {"t_s": 1, "fault": "shove", "wheel": 2, "dx_m": 1},
        {"t_s": 1, "fault": "shove", "rate_rads": 1},
        {"t_s": 1, "fault": "can_latency", "ms": 10, "wheel": 1},
    ]))
    assert errs[:3] == [
        "x.yaml: events[0].counts_per_s: missing (required)",
        "x.yaml: events[1].sigma_counts: must be a number in (0, 200], got 0",
        "x.yaml: events[2].bits: must be an integer 1..64, got 1.5",
    ]
    assert errs[3].startswith("x.yaml: events[3].ms: unknown key (expected one of: t_s, ")
    assert errs[3].endswith(", wheel, duration_s, unit, type, instance, gain)")
    assert errs[4:] == [
        "x.yaml: events[4]: shove without wheel needs one of dx_m, dy_m, dyaw_deg (non-zero)",
        "x.yaml: events[5].dx_m: only for a chassis push (shove without wheel)",
        "x.yaml: events[6].rate_rads: only with a wheel (a pivot shove)",
        ("x.yaml: events[7].wheel: not allowed for fault can_latency (a fault of the CAN bus, "
         "not of a wheel)"),
    ]

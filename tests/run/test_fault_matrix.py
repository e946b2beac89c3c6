"""The firmware's answer to each fault of the catalogue (issue 17, docs/internals.md "Fault
catalogue"), one test per kind, in lockstep against pivot-sitl; and the fault matrix.

pot_open, pivot_stall, can_drop, mavlink_drop and firmware_kill have theirs in
tests/test_failsafes.py. Every run here also keeps the two rules every fault must keep:
no pivot past 135 deg, no drive command while a wheel is known to point the wrong way.
The scenarios (scenarios/faults/KIND_MODE.yaml) send telemetry at the control rate
(200 Hz), so flag times are exact to one control period.
"""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from pivotrig import cli
from pivotrig.io import bag_read
from pivotrig.io.fault_catalogue import KINDS
from pivotrig.io.scenario import Scenario, load_scenario, parse_scenario
from pivotrig.protocol import FLAGS, K_C
from pivotrig.run.lockstep import run_scenario

pytestmark = pytest.mark.sitl
FAULTS = Path(__file__).resolve().parents[2] / "scenarios" / "faults"
PERIOD_S = 0.005


class Run:
    def __init__(self, scn: Scenario, result, rep: dict) -> None:
        self.scn, self.result, self.rep = scn, result, rep
        a = result.record.arrays()
        self.tel, self.truth, self.odom = a["telemetry"], a["truth"], a["odom"]
        self.t = self.tel["time_us"] * 1e-6
        self.fm = rep["metrics"].get("faults")  # None for a run without faults
        self.ev = self.fm["events"][0] if self.fm else None

    def flag(self, name: str) -> np.ndarray:
        return (self.tel["flags"] & FLAGS[name]) != 0

    def truth_deg(self, k: int) -> np.ndarray:
        return np.degrees(self.truth["angle"][:, k])


def _run(name: str, sitl_binary, tmp_path: Path, scn: Scenario | None = None) -> Run:
    scn = scn or load_scenario(FAULTS / f"{name}.yaml")
    result, rep = run_scenario(scn, tmp_path / name, progress=False, binary=str(sitl_binary))
    run = Run(scn, result, rep)
    if run.fm is not None:  # the rules every fault keeps
        assert run.fm["max_abs_angle_deg"] <= 135.0, run.fm
        assert run.fm["drive_while_wrong"] == 0, run.fm
    assert np.abs(run.tel["setpoint"]).max() <= np.radians(130.0) + 1e-6, "soft limit"
    return run


def _clean(name: str) -> Scenario:
    """The same scenario without its fault events."""
    path = FAULTS / f"{name}.yaml"
    data = yaml.safe_load(path.read_text())
    data = copy.deepcopy(data)
    data["events"] = [e for e in data.get("events", []) if "fault" not in e]
    return parse_scenario(data, str(path))


def _detected_in_time(run: Run) -> float:
    ev = run.ev
    assert ev["detected"], f"{ev['detect']} never raised: {ev}"
    within = KINDS[ev["fault"]].within_s
    assert within is None or ev["latency_s"] <= within + 1e-9, ev
    return ev["detected_at_s"]


# ------------------------------------------------------------------ pots


def test_pot_stuck_under_a_steering_command_is_a_stall_before_the_soft_limit(
        sitl_binary, tmp_path):
    run = _run("pot_stuck_crab", sitl_binary, tmp_path)
    at = _detected_in_time(run)
    # stuck at 0 deg, pushed full (12 rad/s, KF_U_RATE): the commanded travel reaches
    # ARC_LIM_DEG 130 deg = 2.27 rad after 0.19 s, well before STALL_MS (0.5 s)
    assert 1.15 <= at <= 1.25, at
    after = run.t > at + PERIOD_S
    assert np.all(run.tel["steer"][after & run.flag("stall_2")][:, 1] == 0.0)
    assert np.all(run.tel["drive"][run.flag("stall_2")] == 0.0)
    assert np.abs(run.truth_deg(1)).max() <= 131.0  # coasts to where the model put it


def test_pot_short_is_a_pot_fault_at_once(sitl_binary, tmp_path):
    run = _run("pot_short_crab", sitl_binary, tmp_path)
    assert _detected_in_time(run) == pytest.approx(1.0)
    on = run.flag("pot_fault_1")
    assert np.all(run.tel["drive"][on] == 0.0) and np.all(run.tel["steer"][on][:, 0] == 0.0)


def test_pot_intermittent_is_a_pot_fault_in_each_window(sitl_binary, tmp_path):
    run = _run("pot_intermittent_crab", sitl_binary, tmp_path)
    _detected_in_time(run)
    on = run.flag("pot_fault_2").astype(int)
    starts, ends = np.flatnonzero(np.diff(on) == 1) + 1, np.flatnonzero(np.diff(on) == -1) + 1
    assert len(starts) >= 2, "several windows in 1.2 s at 4 per second"
    lengths = (ends[:len(starts)] - starts[:len(ends)]) * PERIOD_S
    assert np.all(lengths <= 0.030 + 1e-9), lengths  # window_ms 30
    assert np.all(run.t[starts] >= 1.0) and np.all(run.t[starts] < 2.2)
    assert np.all(run.tel["drive"][on == 1] == 0.0)


def test_pot_noise_is_filtered_and_measured(sitl_binary, tmp_path):
    run = _run("pot_noise_crab", sitl_binary, tmp_path)
    assert not run.flag("pot_fault_1").any() and not run.flag("stall_1").any()
    assert run.ev["steady_error_max_deg"] is not None
    assert run.ev["steady_error_max_deg"] < 3.0, run.ev  # sigma 6 counts = 1.6 deg


def test_pot_drift_grows_the_error_as_predicted(sitl_binary, tmp_path):
    run = _run("pot_drift_crab", sitl_binary, tmp_path)
    assert not run.flag("pot_fault_3").any()
    tr = run.truth["time_us"] * 1e-6
    for t_s in (3.0, 5.0, 7.0):
        win = (tr > t_s - 0.2) & (tr <= t_s)
        i = np.searchsorted(run.t, tr[win], side="right") - 1
        err = np.degrees(run.truth["angle"][win, 2] - run.tel["setpoint"][i, 2]).mean()
        # the firmware reads (truth + drift): it settles the pivot drift / K_C past the
        # setpoint: (t - 1 s) x 1 count/s / K_C; one count of quantisation either way
        want = np.degrees((t_s - 1.0) / K_C)
        assert abs(err - want) <= np.degrees(1.0 / K_C) + 0.05, (t_s, err, want)


def test_pot_gain_settles_the_pivot_at_setpoint_over_gain(sitl_binary, tmp_path):
    run = _run("pot_gain_crab", sitl_binary, tmp_path)
    tr = run.truth["time_us"] * 1e-6
    win = (tr > 1.7) & (tr < 2.0)  # settled after the step at 1.0 s
    i = np.searchsorted(run.t, tr[win], side="right") - 1
    sp = np.degrees(run.tel["setpoint"][i, 3])
    got = np.degrees(run.truth["angle"][win, 3])
    assert np.abs(got - sp / 1.1).max() < 0.5, (got[-1], sp[-1])
    assert np.abs(sp).min() > 20.0  # a real angle, so 10 % shows


def test_pot_delay_is_not_detected_and_stays_bounded(sitl_binary, tmp_path):
    run = _run("pot_delay_crab", sitl_binary, tmp_path)
    assert not run.flag("pot_fault_1").any() and not run.flag("stall_1").any()
    assert run.ev["steady_error_max_deg"] < 2.0, run.ev


# ------------------------------------------------------------------ CAN


def test_can_bus_off_is_a_can_loss(sitl_binary, tmp_path):
    run = _run("can_bus_off_crab", sitl_binary, tmp_path)
    at = _detected_in_time(run)
    # the last pot frame at 0.995 s; FS_CAN_MS 50 ms, plus at most one control period
    assert 0.995 + 0.050 <= at <= 0.995 + 0.050 + PERIOD_S + 1e-9, at
    lost = run.flag("can_loss") & (run.t >= at)
    assert np.all(run.tel["steer"][lost] == 0.0) and np.all(run.tel["drive"][lost] == 0.0)
    assert not run.flag("can_loss")[run.t > 2.3].any(), "clears once the bus is back"


def test_can_corrupt_frames_are_rejected_and_counted(sitl_binary, tmp_path):
    run = _run("can_corrupt_crab", sitl_binary, tmp_path)
    stats, counters = run.result.link_stats, run.result.counters
    assert stats["can_frames_corrupted"] > stats["can_frames_out_of_range"] > 0, stats
    assert counters["can_bad_frame"] == stats["can_frames_out_of_range"], (counters, stats)
    assert not run.flag("can_loss").any()


def test_can_loss_pct_loses_frames_without_a_can_loss(sitl_binary, tmp_path):
    run = _run("can_loss_pct_crab", sitl_binary, tmp_path)
    stats, counters = run.result.link_stats, run.result.counters
    assert stats["can_pot_frames_lost"] > 20, stats  # 20 % of 240 pot frames
    # the firmware counts every SIM_TICK and every pot frame that reached it
    ticks = round(run.scn.duration_s / PERIOD_S) + 1
    assert counters["can_frames_rx"] <= 2 * ticks - stats["can_pot_frames_lost"]
    assert counters["can_frames_rx"] >= 2 * ticks - stats["can_pot_frames_lost"] - 2 * 200
    assert not run.flag("can_loss").any(), "FS_CAN_MS (10 frames in a row) never passes"


def test_can_latency_is_not_detected_and_stays_bounded(sitl_binary, tmp_path):
    run = _run("can_latency_crab", sitl_binary, tmp_path)
    assert not run.flag("can_loss").any()
    assert run.ev["steady_error_max_deg"] < 2.0, run.ev


# ------------------------------------------------------------------ motors and mechanics


def test_steer_weak_is_slower_but_no_stall(sitl_binary, tmp_path):
    run = _run("steer_weak_crab", sitl_binary, tmp_path)
    assert not run.flag("stall_3").any()
    assert run.ev["steady_error_max_deg"] < 3.0, run.ev


def test_drive_fail_is_measured_as_heading_drift_and_path_error(sitl_binary, tmp_path):
    run = _run("drive_fail_crab", sitl_binary, tmp_path)
    clean = _run("drive_fail_crab", sitl_binary, tmp_path / "clean", _clean("drive_fail_crab"))
    # the firmware cannot tell: it keeps commanding wheel 1, the robot turns off its path
    assert (np.abs(run.tel["drive"][run.t > 1.1][:, 0]) > 0.1).mean() > 0.5
    assert run.ev["heading_drift_max_deg"] > 5.0, run.ev
    assert run.ev["path_error_max_m"] > 0.2, run.ev
    yaw_off = np.degrees(run.odom["yaw"][-1] - clean.odom["yaw"][-1])
    assert abs(yaw_off) > 5.0, yaw_off


def test_pivot_bind_is_no_stall(sitl_binary, tmp_path):
    run = _run("pivot_bind_crab", sitl_binary, tmp_path)
    assert not run.flag("stall_2").any()
    assert run.ev["steady_error_max_deg"] < 4.0, run.ev


def test_backlash_keeps_the_pivot_within_the_play(sitl_binary, tmp_path):
    run = _run("backlash_crab", sitl_binary, tmp_path)
    assert run.ev["steady_error_max_deg"] <= 2.0 + 2.0, run.ev  # half the 4 deg play + tol


def test_shove_on_a_pivot_is_steered_back(sitl_binary, tmp_path):
    run = _run("shove_crab", sitl_binary, tmp_path)
    tr = run.truth["time_us"] * 1e-6
    i = np.searchsorted(run.t, tr, side="right") - 1
    err = np.degrees(run.truth["angle"][:, 2] - run.tel["setpoint"][np.maximum(i, 0), 2])
    clean = _run("shove_crab", sitl_binary, tmp_path / "clean", _clean("shove_crab"))
    ci = np.searchsorted(clean.t, tr, side="right") - 1
    cerr = np.degrees(clean.truth["angle"][:, 2] - clean.tel["setpoint"][np.maximum(ci, 0), 2])
    kick = (tr >= 1.0) & (tr < 1.1)
    assert np.abs(err[kick] - cerr[kick]).max() > 3.0, "the kick moved the pivot"
    back = (tr > 1.6) & (tr < 2.0)
    assert np.abs(err[back]).max() < 2.0, "steered back within 0.6 s"


# ------------------------------------------------------------------ MAVLink


def test_mavlink_latency_delays_the_answer_by_ms(sitl_binary, tmp_path):
    run = _run("mavlink_latency_crab", sitl_binary, tmp_path)
    assert not run.flag("link_loss").any()
    sp = run.tel["setpoint"][:, 0]
    moved = run.t[np.abs(sp - sp[0]) > np.radians(2.0)]
    assert 1.1 - 1e-9 <= moved[0] <= 1.1 + 0.02 + PERIOD_S, moved[0]  # 100 ms + a joy period


def test_mavlink_duplicate_changes_nothing(sitl_binary, tmp_path):
    run = _run("mavlink_duplicate_crab", sitl_binary, tmp_path)
    clean = _run("mavlink_duplicate_crab", sitl_binary, tmp_path / "c",
                 _clean("mavlink_duplicate_crab"))
    assert run.result.link_stats["mav_duplicated"] > 10
    np.testing.assert_array_equal(run.tel["setpoint"], clean.tel["setpoint"])
    np.testing.assert_array_equal(run.tel["drive"], clean.tel["drive"])


def test_mavlink_reorder_is_at_most_one_joystick_period_stale(sitl_binary, tmp_path):
    run = _run("mavlink_reorder_crab", sitl_binary, tmp_path)
    clean = _run("mavlink_reorder_crab", sitl_binary, tmp_path / "c",
                 _clean("mavlink_reorder_crab"))
    assert run.result.link_stats["mav_reordered"] > 5
    assert not run.flag("link_loss").any()
    differ = np.flatnonzero(np.any(run.tel["setpoint"] != clean.tel["setpoint"], axis=1))
    steps = np.array([1.0, 2.0])  # stick steps: a stale stick shows only there
    near = np.abs(run.t[differ][:, None] - steps[None, :]).min(axis=1)
    assert np.all(near <= 0.04 + 1e-9), run.t[differ][near > 0.04]


# ------------------------------------------------------------------ determinism, matrix


def test_same_seed_same_bag_other_seed_other_bag(sitl_binary, tmp_path):
    scn = load_scenario(FAULTS / "can_loss_pct_crab.yaml")
    data = yaml.safe_load((FAULTS / "can_loss_pct_crab.yaml").read_text())
    data["plant"] = {"seed": 9}
    other = parse_scenario(data, "seed9")
    outs = []
    for i, s in enumerate((scn, scn, other)):
        run_scenario(s, tmp_path / f"r{i}", progress=False, binary=str(sitl_binary))
        outs.append(bag_read.read_bag(tmp_path / f"r{i}" / "bag"))
    topics = ("/pivot/setpoint", "/pivot/estimate", "/pivot/truth", "/drive/command")
    for topic in topics:
        a, b = outs[0][topic], outs[1][topic]
        assert len(a) == len(b) > 0
        assert [(t, repr(m)) for t, m in a] == [(t, repr(m)) for t, m in b], topic
    assert any([repr(m) for _, m in outs[0][t]] != [repr(m) for _, m in outs[2][t]]
               for t in topics), "another seed loses other frames"


def test_faults_command_writes_the_matrix(sitl_binary, tmp_path, capsys):
    folder = tmp_path / "scn"
    folder.mkdir()
    for name in ("pot_short_crab", "drive_fail_crab"):
        shutil.copy(FAULTS / f"{name}.yaml", folder)
    rc = cli.main(["faults", "--out", str(tmp_path / "m"), "--scenarios", str(folder),
                   "--firmware", str(sitl_binary), "--no-progress"])
    assert rc == 0, capsys.readouterr().out
    rows = json.loads((tmp_path / "m" / "faults.json").read_text())["rows"]
    by = {r["fault"]: r for r in rows}
    assert set(by) == {"pot_short", "drive_fail"}
    assert by["pot_short"]["detected"] == "yes" and by["pot_short"]["detected_at_s"] == 1.0
    assert by["drive_fail"]["detected"] == "-" and by["drive_fail"]["path_error_max_m"] > 0
    assert all(r["verdict"] == "pass" and r["mode"] == "crab" for r in rows)
    md = (tmp_path / "m" / "faults.md").read_text()
    assert md.startswith("# Fault matrix: 2 of 2 pass")
    assert "| fault_pot_short_crab | pot_short | crab | 1 | yes | 1 |" in md


def test_faults_command_names_a_missing_folder(tmp_path, capsys):
    rc = cli.main(["faults", "--out", str(tmp_path / "m"), "--scenarios", str(tmp_path / "x")])
    assert rc != 0
    assert f"faults: {tmp_path / 'x'}: no such folder" in capsys.readouterr().err


def test_every_kind_has_a_scenario_in_crab_and_in_another_mode():
    seen: dict[str, set[str]] = {}
    for p in FAULTS.glob("*.yaml"):
        scn = load_scenario(p)
        for e in scn.events:
            if e.kind == "fault":
                seen.setdefault(e.data["fault"], set()).add(scn.firmware.mode)
    missing = {k: sorted(seen.get(k, ())) for k in KINDS
               if "crab" not in seen.get(k, ()) or len(seen.get(k, ())) < 2}
    assert not missing, missing

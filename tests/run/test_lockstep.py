"""Crab mode end to end in SITL lockstep (issue 2): firmware + CAN plant + MAVLink rig.

The scenario steps the stick from straight ahead to full left (alpha = +90),
full right (-90), rear-left (135: reversed to -45) and straight back
(reversed to 0). Everything is asserted on what the run recorded.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pivotrig.io import bag_read
from pivotrig.io.scenario import DriveInput, load_scenario
from pivotrig.protocol import WIRING
from pivotrig.run.lockstep import LockstepRun, run_scenario
from pivotrig.run.targets import FirmwareTarget

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"

pytestmark = pytest.mark.sitl

# (t_s of the step, expected setpoint deg, drive sign before wiring (+1 direct, -1 reversed),
#  max(|x|, |y|) of the stick)
STEPS = [(0.0, 0.0, 1, 0.6), (2.0, 90.0, 1, 0.6), (4.0, -90.0, 1, 0.6), (6.0, -45.0, -1, 0.5),
         (8.0, 0.0, -1, 0.6), (10.0, 0.0, 1, 0.6)]


@pytest.fixture(scope="module")
def crab_run(tmp_path_factory, sitl_binary):
    scn = load_scenario(SCENARIOS / "crab_steps.yaml")
    out = tmp_path_factory.mktemp("crab") / "run"
    result, rep = run_scenario(scn, out, progress=False, binary=str(sitl_binary))
    return scn, result.record.arrays(), rep, out


def _at(t_us: np.ndarray, values: np.ndarray, t_s: float) -> np.ndarray:
    """Zero-order hold of a telemetry column at t_s."""
    i = np.searchsorted(t_us, t_s * 1e6, side="right") - 1
    return values[max(i, 0)]


def test_setpoints_follow_the_arc_rules(crab_run):
    _, a, _, _ = crab_run
    tel = a["telemetry"]
    for t_step, want_deg, _, _ in STEPS:
        sp = np.degrees(_at(tel["time_us"], tel["setpoint"], t_step + 0.3))
        for k in range(4):
            assert sp[k] == pytest.approx(want_deg, abs=0.05), (
                f"wheel {k + 1}: setpoint {sp[k]:.2f} deg at t={t_step + 0.3:.1f} s, "
                f"expected {want_deg} deg")


def test_each_pivot_settles_within_2deg_in_half_a_second_and_stays(crab_run):
    _, a, _, _ = crab_run
    tel, tr = a["telemetry"], a["truth"]
    t = tr["time_us"] * 1e-6
    bounds = [s[0] for s in STEPS] + [t[-1] + 1e-9]
    for (t_step, want_deg, _, _), t_next in zip(STEPS, bounds[1:], strict=True):
        window = (t >= t_step + 0.5) & (t < t_next)
        err = np.degrees(tr["angle"][window]) - want_deg
        worst = np.abs(err).max(axis=0)
        for k in range(4):
            assert worst[k] < 2.0, (
                f"wheel {k + 1}: |truth - setpoint| up to {worst[k]:.2f} deg between "
                f"t={t_step + 0.5:.2f} and {t_next:.2f} s (setpoint {want_deg} deg)")
    assert tel["time_us"][0] == 0, "telemetry must start at firmware time zero"


def test_steady_state_error_below_half_a_degree(crab_run):
    _, a, _, _ = crab_run
    tr = a["truth"]
    t = tr["time_us"] * 1e-6
    bounds = [s[0] for s in STEPS] + [t[-1] + 1e-9]
    for (t_step, want_deg, _, _), t_next in zip(STEPS, bounds[1:], strict=True):
        window = (t >= t_step + 1.0) & (t < t_next)
        worst = np.abs(np.degrees(tr["angle"][window]) - want_deg).max()
        assert worst < 0.5, f"steady-state error {worst:.3f} deg after the step at {t_step} s"


def test_no_true_angle_beyond_the_arc(crab_run):
    _, a, _, _ = crab_run
    worst = np.degrees(np.abs(a["truth"]["angle"])).max()
    assert worst <= 135.0, f"a pivot reached {worst:.2f} deg"


def test_drive_commands_once_settled(crab_run):
    _, a, _, _ = crab_run
    tel = a["telemetry"]
    t = tel["time_us"] * 1e-6
    for t_step, _, sign, mag in STEPS:
        row = np.searchsorted(t, t_step + 0.8)
        drive = tel["drive"][row]
        for k in range(4):
            want = mag * sign * WIRING[k]
            assert drive[k] == pytest.approx(want, abs=0.01), (
                f"wheel {k + 1}: drive {drive[k]:+.3f} at t={t[row]:.2f} s, expected {want:+.3f}")


def test_drive_held_while_pivots_travel(crab_run):
    """Just after the 180 deg reversal at 4 s the interlock holds the drive at zero."""
    _, a, _, _ = crab_run
    tel = a["telemetry"]
    t = tel["time_us"] * 1e-6
    row = np.searchsorted(t, 4.05)
    assert np.all(tel["drive"][row] == 0.0), f"drive {tel['drive'][row]} during the reversal"
    assert tel["flags"][row] & (1 << 5), "drive interlock flag not set during the reversal"


def test_robot_moves_where_the_stick_points(crab_run):
    """Forward stick for 2 s at 0.6 of 3 m/s (minus the spin-up): the robot goes +x."""
    _, a, _, _ = crab_run
    od = a["odom"]
    i = np.searchsorted(od["time_us"], 2.0e6)
    assert od["x"][i] > 2.5, f"x = {od['x'][i]:.2f} m after 2 s forward"
    assert abs(od["y"][i]) < 0.05
    j = np.searchsorted(od["time_us"], 4.0e6)
    assert od["y"][j] - od["y"][i] > 2.0, "full left must move +y (REP 103: y to the left)"


def test_report_and_outputs(crab_run):
    _, _, rep, out = crab_run
    assert rep["passed"], [e for e in rep["expectations"] if not e["passed"]]
    assert (out / "report.png").stat().st_size > 10_000
    msgs = bag_read.read_bag(out / "bag")
    for topic in ("/joy", "/pivot/setpoint", "/pivot/estimate", "/pivot/truth", "/drive/command",
                  "/robot/odom", "/diagnostics"):
        assert msgs.get(topic), f"topic {topic} missing or empty in the bag"
    first_joy = msgs["/joy"][0][1]
    assert list(first_joy.axes) == pytest.approx([0.0, 0.6, 0.0])
    sp = msgs["/pivot/setpoint"][0][1]
    assert list(sp.name) == ["pivot_1", "pivot_2", "pivot_3", "pivot_4"]
    assert sp.header.stamp.sec == 0 and sp.header.stamp.nanosec == 0


def test_lockstep_is_deterministic(tmp_path, sitl_binary):
    scn = load_scenario(SCENARIOS / "crab_steps.yaml")
    outs = []
    for i in range(2):
        run_scenario(scn, tmp_path / f"r{i}", progress=False, binary=str(sitl_binary))
        outs.append(bag_read.read_bag(tmp_path / f"r{i}" / "bag"))
    for topic in ("/pivot/setpoint", "/pivot/truth", "/drive/command", "/joy", "/robot/odom"):
        a, b = outs
        assert len(a[topic]) == len(b[topic]) > 0, topic
        for (ta, ma), (tb, mb) in zip(a[topic], b[topic], strict=True):
            assert ta == tb, f"{topic}: stamps differ ({ta} vs {tb})"
            assert repr(ma) == repr(mb), f"{topic} at {ta} ns differs between two runs"
    assert math.isfinite(outs[0]["/pivot/truth"][-1][1].position[0])


def _collections() -> tuple[list[int], object]:
    """A list that gets the generation of every garbage collection from now on."""
    import gc

    seen: list[int] = []

    def count(phase: str, info: dict) -> None:
        if phase == "start":
            seen.append(info["generation"])
    gc.callbacks.append(count)
    return seen, count


def test_gc_paused_nests_and_restores():
    """No collection when the outermost block starts (what exists is frozen instead) and
    none inside (a nested block adds none); the collector on again after it, with nothing
    left frozen, also when the block raises."""
    import gc

    from pivotrig.run.host import gc_paused

    assert gc.isenabled() and gc.get_freeze_count() == 0
    seen, cb = _collections()
    try:
        with gc_paused():
            assert not gc.isenabled() and seen == [] and gc.get_freeze_count() > 0
            with gc_paused():
                assert not gc.isenabled()
            assert not gc.isenabled()
            _ = [[i] for i in range(100_000)]  # would trigger collections
            inside = list(seen)
        assert inside == []
        assert gc.isenabled() and gc.get_freeze_count() == 0
        with pytest.raises(ValueError), gc_paused():
            raise ValueError("inside")
        assert gc.isenabled() and gc.get_freeze_count() == 0
    finally:
        gc.callbacks.remove(cb)


def test_a_run_and_its_outputs_make_no_collection(tmp_path, sitl_binary, monkeypatch):
    """run_scenario pauses the collector over the run, the bag, the report and the plot
    (no collection before it or in it: what exists is frozen) and turns it back on
    afterwards, with nothing left frozen."""
    import gc

    from pivotrig.run import lockstep as runner

    scn = load_scenario(SCENARIOS / "crab_steps.yaml")
    seen, cb = _collections()
    during: list[tuple[bool, int, int]] = []
    write_outputs = runner.write_outputs

    def watched(*args, **kw):
        before = len(seen)
        try:
            return write_outputs(*args, **kw)
        finally:
            during.append((gc.isenabled(), before, len(seen)))
    monkeypatch.setattr(runner, "write_outputs", watched)
    try:
        run_scenario(scn, tmp_path / "r", progress=False, binary=str(sitl_binary))
    finally:
        gc.callbacks.remove(cb)
    [(enabled, before, after)] = during
    assert not enabled and before == after, "a collection while the outputs were written"
    assert 2 not in seen, f"collections (generations): {seen}"
    assert gc.isenabled() and gc.get_freeze_count() == 0
    assert (tmp_path / "r" / "report.png").exists()


def test_side_by_side_lockstep_runs_take_different_cpus(tmp_path, monkeypatch):
    """A lockstep run pins itself and its firmware to one CPU, one that no other run
    holds: two rigs started side by side must not share a CPU while another idles.
    With every CPU held, a run shares its preferred one; a released CPU is free again."""
    import os

    from pivotrig.run.host import CpuPin

    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        pytest.skip("one CPU: lockstep runs are not pinned")
    monkeypatch.setenv("PIVOTRIG_CPU_LOCKS", str(tmp_path))  # this test's own claims
    monkeypatch.setenv("PYTEST_XDIST_WORKER", "gw0")  # prefers the first CPU
    pins = [CpuPin() for _ in cpus]
    try:
        assert [p.cpu for p in pins] == cpus
        extra = CpuPin()  # all held: shares the preferred CPU, holds no claim
        assert extra.cpu == cpus[0]
        extra.release()
        pins[1].release()
        again = CpuPin()
        assert again.cpu == cpus[1]
        again.release()
    finally:
        for p in pins:
            p.release()
    monkeypatch.setenv("PIVOTRIG_PIN", "0")
    assert CpuPin().cpu is None


class _Counters:
    """A PIVOT_COUNTERS as pymavlink hands it over (the fields the rig reads)."""

    def __init__(self, **fields: int) -> None:
        self.__dict__.update(fields)
        self._names = list(fields)

    def get_type(self) -> str:
        return "PIVOT_COUNTERS"

    def get_fieldnames(self) -> list[str]:
        return self._names


def test_a_drop_counter_that_rises_is_a_warning_on_diagnostics(sitl_binary):
    """No silent drops: each rise of can_tx_dropped / mav_tx_dropped becomes a warning
    STATUSTEXT (written to /diagnostics); no rise, no message; a restart (the count back
    at 0) is not a rise."""
    scn = load_scenario(SCENARIOS / "crab_steps.yaml")
    target = FirmwareTarget(scn.firmware.rate_hz, binary=str(sitl_binary))
    try:
        run = LockstepRun(scn.firmware, scn.plant, DriveInput.from_scenario(scn), target,
                          progress=False)
        run._handle([_Counters(can_tx_dropped=0, mav_tx_dropped=0, can_bad_frame=3)])
        run._t_us = 2_000_000
        run._handle([_Counters(can_tx_dropped=5, mav_tx_dropped=0, can_bad_frame=3)])
        run._handle([_Counters(can_tx_dropped=5, mav_tx_dropped=2, can_bad_frame=9)])
        run._handle([_Counters(can_tx_dropped=0, mav_tx_dropped=0, can_bad_frame=0)])
    finally:
        target.stop()
    texts = [(t, sev, text) for t, sev, text in run.record.statustext]
    assert texts == [
        (2_000_000, 4, "firmware: 5 CAN frame(s) could not be sent (can_tx_dropped 5)"),
        (2_000_000, 4, "firmware: 2 MAVLink message(s) could not be sent (mav_tx_dropped 2)"),
    ], texts
    assert run.counters["can_tx_dropped"] == 0  # the last report, as report.json gets it

"""Metrics and expectation checkers on synthetic runs with known answers."""

from __future__ import annotations

import json
import math
import weakref
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from pivotrig.io.record import RunRecord
from pivotrig.io.scenario import FLAGS, Scenario, parse_scenario
from pivotrig.protocol import WIRING
from pivotrig.report.evaluate import CHECKS, estimator_arrays_for, evaluate
from pivotrig.report.faults import fault_metrics
from pivotrig.report.plot import plot

TICK_US, TEL_US = 5000, 20000  # 200 Hz truth, 50 Hz telemetry

Vec = tuple[float, float, float, float]


def scenario(expect: dict | None = None, **extra: object) -> Scenario:
    return parse_scenario({"name": "synthetic", "duration_s": 4.0, "expect": expect or {},
                           **extra}, "synthetic.yaml")


def synth(setpoint: Callable[[float], Vec], tau_s: Vec = (0.05,) * 4, duration_s: float = 4.0,
          offset_deg: Vec = (0.0,) * 4, flags: Callable[[float], int] = lambda t: 0,
          joy: Callable[[float], tuple[float, float]] = lambda t: (0.0, 0.0),
          drive: Callable[[float, Vec], Vec] | None = None, orientation: int = 1,
          lft: int = 1, mode: int = 1, frozen: Callable[[float, int], bool] = lambda t, k: False,
          odom_final: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> dict:
    """Telemetry setpoints in degrees at 50 Hz; truth follows each held setpoint as a
    first-order lag with tau_s[k] (plus offset_deg[k]) at 200 Hz, unless frozen(t, k)."""
    rec = RunRecord()
    truth = [0.0, 0.0, 0.0, 0.0]
    sp: Vec = setpoint(0.0)
    n_ticks = round(duration_s * 1e6 / TICK_US) + 1
    for n in range(n_ticks):
        t_us = n * TICK_US
        t = t_us * 1e-6
        if t_us % TEL_US == 0:
            sp = setpoint(t)
            x, y = joy(t)
            rec.add_joy(t_us, x, y, 0.0)
            d = drive(t, sp) if drive else (0.0,) * 4
            rec.add_telemetry(t_us, tuple(math.radians(a) for a in sp),
                              tuple(math.radians(a) for a in truth), (512,) * 4, (0.0,) * 4,
                              d, flags(t), mode, orientation, (0,) * 4, lft, 0)
            frac = n / (n_ticks - 1)
            rec.add_odom(t_us, frac * odom_final[0], frac * odom_final[1],
                         frac * odom_final[2], 0.0, 0.0, 0.0)
        rec.add_truth(t_us, [math.radians(a) for a in truth], [0.0] * 4)
        for k in range(4):
            if not frozen(t, k):
                goal = sp[k] + offset_deg[k]
                truth[k] = goal + (truth[k] - goal) * math.exp(-TICK_US * 1e-6 / tau_s[k])
    return rec.arrays()


def steps(t: float) -> Vec:
    """0 deg, then 45 deg at t = 1 s, then -30 deg at t = 2.5 s, on every wheel."""
    a = 0.0 if t < 1.0 else 45.0 if t < 2.5 else -30.0
    return (a, a, a, a)


def verdicts(rep: dict, prefix: str) -> list[dict]:
    return [e for e in rep["expectations"] if e["name"].startswith(prefix)]


def one(rep: dict, name: str) -> dict:
    (v,) = verdicts(rep, name)
    return v


def test_checkers_cover_every_expectation_key() -> None:
    from pivotrig.io.scenario import EXPECT

    assert set(CHECKS) == set(EXPECT)


def test_metrics_of_a_known_response() -> None:
    rep = evaluate(scenario({"settle": {}}), synth(steps, tau_s=(0.05, 0.05, 0.05, 0.1),
                                                   offset_deg=(0.0, 1.5, 0.0, 0.0)))
    json.dumps(rep)  # plain JSON, no numpy types
    w1, w2, _, w4 = rep["metrics"]["wheels"]
    assert w1["max_abs_angle_deg"] == pytest.approx(45.0, abs=1e-3)
    assert 1.0 < w1["t_max_abs_angle_s"] <= 2.5
    assert w1["max_abs_error_deg"] == pytest.approx(75.0)  # the 45 -> -30 step
    assert w1["t_max_abs_error_s"] == pytest.approx(2.5)
    # 45 deg step, tau 50 ms, tol 2 deg: 45 exp(-t / tau) = 2 at t = tau ln 22.5 = 0.156 s
    assert [s["t_s"] for s in w1["steps"]] == [0.0, 1.0, 2.5]
    assert w1["steps"][1]["to_deg"] == pytest.approx(45.0)
    assert w1["steps"][1]["settle_s"] == pytest.approx(0.05 * math.log(22.5), abs=0.006)
    assert w1["steps"][2]["settle_s"] == pytest.approx(0.05 * math.log(75 / 2), abs=0.006)
    assert w4["steps"][1]["settle_s"] == pytest.approx(0.1 * math.log(22.5), abs=0.006)
    # steady = from 0.5 s after a step: the 75 deg step has decayed to 75 exp(-10)
    assert w1["steady_max_error_deg"] == pytest.approx(75 * math.exp(-10), rel=1e-3)
    assert w1["steady_rms_error_deg"] < 1e-3
    # a constant 1.5 deg offset: steady max and RMS are both 1.5 deg
    assert w2["steady_max_error_deg"] == pytest.approx(1.5 + 75 * math.exp(-10), abs=1e-4)
    assert w2["steady_rms_error_deg"] == pytest.approx(1.5, abs=1e-3)
    assert rep["metrics"]["telemetry_samples"] == 201 and rep["metrics"]["truth_samples"] == 801
    assert rep["passed"] is True  # max angle (default 135) and settle


def test_max_abs_angle_default_is_always_checked_and_can_fail() -> None:
    rep = evaluate(scenario(), synth(lambda t: (0.0, 0.0, 137.0 if t >= 1 else 0.0, 90.0)))
    (v,) = rep["expectations"]
    assert v["name"] == "max_abs_angle_deg" and not v["passed"] and not rep["passed"]
    assert v["detail"].startswith("wheel 3: true angle 135.")
    # from 0 toward 137 with tau 50 ms: passes 135 at 1 + 0.05 ln(137 / 2) = 1.211 s
    assert "beyond ±135° at t=1.215 s" in v["detail"] and "max 137.0°" in v["detail"]
    ok = evaluate(scenario({"max_abs_angle_deg": 140}), synth(lambda t: (0, 0, 137.0, 0)))
    assert ok["passed"] and "137.0° (wheel 3" in ok["expectations"][0]["detail"]


def test_settle_passes_fast_and_fails_slow_wheels() -> None:
    spec = {"settle": {"tol_deg": 2.0, "within_s": 0.5}}
    assert one(evaluate(scenario(spec), synth(steps)), "settle")["passed"]
    # tau 0.3 s: the 45 deg step settles after 0.3 ln 22.5 = 0.93 s > 0.5 s
    v = one(evaluate(scenario(spec), synth(steps, tau_s=(0.05, 0.3, 0.05, 0.05))), "settle")
    assert not v["passed"]
    assert v["detail"].startswith("wheel 2: step to 45.0° at t=1.000 s not within ±2° after "
                                  "0.5 s (settled after 0.9")
    assert "wheel 1" not in v["detail"]
    # a setpoint that truth never reaches: stays 3 deg off
    v = one(evaluate(scenario(spec), synth(steps, offset_deg=(0, 0, 0, 3.0))), "settle")
    assert not v["passed"] and "wheel 4" in v["detail"] and "never settled; error 3.0°" in v[
        "detail"]


def test_small_setpoint_changes_are_not_steps_and_close_changes_merge() -> None:
    # ramps of 1 deg per telemetry sample: changes > 2 deg merge into one step ending
    # at the ramp's end; the lag during the ramp is not judged
    def ramp(t: float) -> Vec:
        a = min(max(t - 1.0, 0.0), 0.5) * 90.0
        return (a, a, a, a)

    rep = evaluate(scenario({"settle": {}}), synth(ramp))
    steps_w1 = rep["metrics"]["wheels"][0]["steps"]
    assert [s["t_s"] for s in steps_w1][:1] == [0.0] and len(steps_w1) == 2
    assert steps_w1[1]["t_s"] == pytest.approx(1.5, abs=0.021)
    assert one(rep, "settle")["passed"]


def test_steady_error() -> None:
    data = synth(steps, offset_deg=(0.0, 0.0, 1.5, 0.0))
    v = one(evaluate(scenario({"steady_error_deg": 1.0}), data), "steady_error_deg")
    assert not v["passed"]
    assert v["detail"].startswith("wheel 3: |truth - setpoint| 1.50° > 1° once settled, at t=")
    assert "(setpoint -30.0°, truth -28.5°)" in v["detail"]
    assert one(evaluate(scenario({"steady_error_deg": 2.0}), data), "steady_error_deg")["passed"]


def test_faulted_wheel_is_not_judged_while_its_flag_is_set() -> None:
    # wheel 2's pivot is frozen from 0.9 s to 2.0 s with pot_fault_2 set; after the
    # fault clears it must re-acquire the setpoint like after a step
    def fault(t):
        return FLAGS["pot_fault_2"] if 0.9 <= t < 2.0 else 0
    def frozen(t, k):
        return k == 1 and 0.9 <= t < 2.0
    data = synth(steps, flags=fault, frozen=frozen)
    rep = evaluate(scenario({"settle": {}, "steady_error_deg": 0.5}), data)
    assert rep["passed"], rep["expectations"]
    assert [s["t_s"] for s in rep["metrics"]["wheels"][1]["steps"]] == [0.0, 2.0, 2.5]
    # without the flag the frozen pivot is a failure
    rep = evaluate(scenario({"settle": {}}), synth(steps, frozen=frozen))
    assert not rep["passed"] and "wheel 2: step to 45.0° at t=1.000 s" in rep[
        "expectations"][1]["detail"]


def crab_drive(stick: Callable[[float], tuple[float, float]], lft: int = 1,
               flip_wheel: int | None = None) -> Callable[[float, Vec], Vec]:
    def drive(t: float, sp: Vec) -> Vec:
        x, y = stick(t)
        mag = max(abs(x), abs(y))
        direction = math.degrees(math.atan2(-x, y))
        out = []
        for k in range(4):
            diff = (sp[k] - direction + 180.0) % 360.0 - 180.0
            sign = 1.0 if abs(diff) < 90.0 else -1.0
            v = sign * WIRING[k] * lft * mag
            out.append(-v if flip_wheel == k + 1 and t > 2.0 else v)
        return (out[0], out[1], out[2], out[3])

    return drive


def test_drive_crab_direct_and_reversed() -> None:
    # forward 0.6 until 2 s (setpoint 0, direct), then straight back 0.6 (reversed: still 0)
    def stick(t):
        return (0.0, 0.6) if t < 2.0 else (0.0, -0.6)
    spec = {"drive_crab": {"tol": 0.02}}
    for lft in (1, -1):
        data = synth(lambda t: (0.0,) * 4, joy=stick, drive=crab_drive(stick, lft), lft=lft)
        v = one(evaluate(scenario(spec), data), "drive_crab")
        assert v["passed"], v
        # one step (t = 0; the setpoint never moves): settled from 0.5 s to 4.0 s
        assert v["detail"].startswith("175 settled crab samples")
    data = synth(lambda t: (0.0,) * 4, joy=stick, drive=crab_drive(stick, 1, flip_wheel=3))
    v = one(evaluate(scenario(spec), data), "drive_crab")
    assert not v["passed"]
    # wheel 3 is left-front (WIRING -1): reversed, its command is -1 * -1 * 0.6 = +0.6
    assert v["detail"] == ("wheel 3 at t=2.020 s: drive -0.600, expected +0.600 ±0.02 (stick "
                           "x=+0.00 y=-0.60, setpoint 0.0° reversed, lft +1; 99 samples off)")


def test_drive_crab_orientation_and_magnitude() -> None:
    # orientation 2 (front E): stick forward = body direction -90 deg
    def stick(t):
        return (0.3, 0.5)
    phi = math.degrees(math.atan2(-0.3, 0.5)) - 90.0
    expected = tuple(0.5 * w for w in WIRING)
    data = synth(lambda t: (phi,) * 4, joy=stick, drive=lambda t, sp: expected, orientation=2)
    assert one(evaluate(scenario({"drive_crab": {}}), data), "drive_crab")["passed"]
    short = tuple(0.45 * w for w in WIRING)
    data = synth(lambda t: (phi,) * 4, joy=stick, drive=lambda t, sp: short, orientation=2)
    v = one(evaluate(scenario({"drive_crab": {}}), data), "drive_crab")
    assert not v["passed"] and "drive +0.450, expected +0.500" in v["detail"]


def test_drive_crab_with_nothing_to_judge_fails() -> None:
    data = synth(lambda t: (0.0,) * 4, mode=4)  # tank mode, stick centred
    v = one(evaluate(scenario({"drive_crab": {}}), data), "drive_crab")
    assert not v["passed"] and v["detail"].startswith("no settled crab-mode samples")


def test_odom_final() -> None:
    data = synth(lambda t: (0.0,) * 4, odom_final=(1.0, -0.5, math.radians(30)))
    rep = evaluate(scenario({"odom_final": {"x_m": [0.9, 1.1], "y_m": [0.0, 1.0],
                                            "yaw_deg": [25, 35]}}), data)
    x, y, yaw = verdicts(rep, "odom_final")
    assert x == {"name": "odom_final.x_m", "passed": True,
                 "detail": "final x_m 1.000 m at t=4.000 s within [0.9, 1.1]"}
    assert not y["passed"] and y["detail"] == "final y_m -0.500 m at t=4.000 s outside [0, 1]"
    assert yaw["passed"] and "30.000 °" in yaw["detail"]
    assert rep["metrics"]["odom_final"] == {"t_s": 4.0, "x_m": 1.0, "y_m": -0.5,
                                            "yaw_deg": pytest.approx(30.0)}


def test_flags_never_and_seen() -> None:
    def flags(t):
        return FLAGS["link_loss"] if 2.0 <= t < 2.5 else 0
    rep = evaluate(scenario({"flags_never": ["link_loss", "can_loss"],
                             "flags_seen": ["link_loss", "pot_fault_3"]}),
                   synth(lambda t: (0.0,) * 4, flags=flags))
    got = {v["name"]: (v["passed"], v["detail"]) for v in rep["expectations"]}
    assert got["flags_never.link_loss"] == (False, ("link_loss set in 25 telemetry samples, "
                                                    "first at t=2.000 s, last at t=2.480 s"))
    assert got["flags_never.can_loss"] == (True, "can_loss never set in 201 telemetry samples")
    assert got["flags_seen.link_loss"] == (True, "link_loss first set at t=2.000 s (25 samples)")
    assert got["flags_seen.pot_fault_3"] == (False, ("pot_fault_3 never set in 201 telemetry "
                                                     "samples"))
    assert rep["metrics"]["flags_seen"] == ["link_loss"]


def test_a_run_without_plant_truth_gets_verdicts_not_a_crash() -> None:
    """A board run has telemetry but no plant truth: every expectation gets a verdict
    (the truth ones fail, saying so); drive_crab read the guard that only a run with
    truth had set, and raised AttributeError."""
    data = synth(lambda t: (0.0,) * 4, joy=lambda t: (0.0, 0.6), drive=lambda t, sp: (0.6,) * 4)
    data["truth"] = RunRecord().arrays()["truth"]  # no plant truth
    rep = evaluate(scenario({"drive_crab": {}, "settle": {}}), data)
    assert one(rep, "drive_crab")["detail"].startswith("no settled crab-mode samples")
    assert one(rep, "settle")["detail"] == "no telemetry or no plant truth recorded"
    assert one(rep, "max_abs_angle_deg")["detail"] == "no plant truth recorded"


def test_empty_run_fails_every_expectation() -> None:
    rep = evaluate(scenario({"settle": {}, "steady_error_deg": 1, "drive_crab": {},
                             "odom_final": {"x_m": [0, 1]}, "flags_never": ["link_loss"],
                             "flags_seen": ["arc_limit"]}), RunRecord().arrays())
    assert not rep["passed"]
    assert all(not v["passed"] for v in rep["expectations"]), rep["expectations"]
    assert len(rep["expectations"]) == 7
    json.dumps(rep)


def test_plot_writes_a_png(tmp_path: Path) -> None:
    data = synth(steps, duration_s=20.0, odom_final=(2.0, 1.0, 0.5))
    plot(data, tmp_path / "report.png", "synthetic: steps")
    png = (tmp_path / "report.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    plot(RunRecord().arrays(), tmp_path / "empty.png", "empty")  # no data: still a figure
    assert (tmp_path / "empty.png").exists()


def test_arrays_shapes() -> None:
    arrays = RunRecord().arrays()
    assert arrays["telemetry"]["setpoint"].shape == (0, 4)
    assert arrays["truth"]["angle"].shape == (0, 4)
    data = synth(steps, duration_s=1.0)
    assert data["telemetry"]["setpoint"].shape == (51, 4)
    assert data["truth"]["angle"].shape == (201, 4)
    assert data["telemetry"]["flags"].dtype == np.int64
    assert data["joy"]["t_s"][-1] == pytest.approx(1.0)



class _Lent(np.ndarray):
    """An array a LazyTruth lent out (an ndarray subclass: it can be weakly referenced, so
    the column knows when it is freed)."""


class LazyTruth:
    """A stand-in for io/record's lazy truth column (a spilled record's): it lends only
    what that column promises (len, shape, dtype; rows by slice or 1-D int array, all
    wheels or one; one wheel whole; one element), each as a fresh array as if read from
    disk, refuses anything else (numpy on the whole column, arithmetic, iteration) and
    records the shapes lent and the most numbers out at once."""

    def __init__(self, a: np.ndarray) -> None:
        self._a, self.shape, self.dtype = a, a.shape, a.dtype
        self.out = self.peak = 0
        self.lent: list[tuple[int, ...]] = []

    def __len__(self) -> int:
        return len(self._a)

    def __array__(self, *args: object, **kwargs: object) -> np.ndarray:
        raise AssertionError("the whole truth column read at once")

    def __iter__(self) -> None:
        raise AssertionError("the truth column iterated row by row")

    def __getitem__(self, key: object) -> object:
        rows, k = key if isinstance(key, tuple) and len(key) == 2 else (key, None)
        whole_rows = isinstance(rows, slice) and rows.step is None
        index = isinstance(rows, np.ndarray) and rows.ndim == 1 and rows.dtype.kind in "iu"
        element = isinstance(rows, int | np.integer) and k is not None
        wheel = k is None or isinstance(k, int | np.integer)
        if not ((whole_rows or index or element) and wheel):
            raise AssertionError(f"the truth column indexed with {key!r}")
        got = np.array(self._a[key])
        if got.ndim == 0:
            return got[()]
        lent = got.view(_Lent)
        self.out += got.size
        self.peak = max(self.peak, self.out)
        self.lent.append(got.shape)
        weakref.finalize(lent, self._returned, got.size)
        return lent

    def _returned(self, n: int) -> None:
        self.out -= n


def _with_lazy_truth(data: dict) -> tuple[dict, dict, LazyTruth]:
    """Two copies of a run's arrays: plain, and with the truth angles and rates lazy."""
    plain = {name: dict(table) for name, table in data.items()}
    lazy = {name: dict(table) for name, table in data.items()}
    col = LazyTruth(data["truth"]["angle"])
    lazy["truth"]["angle"], lazy["truth"]["rate"] = col, LazyTruth(data["truth"]["rate"])
    return plain, lazy, col


@pytest.mark.parametrize("max_points", [None, 300])
def test_the_report_reads_the_truth_one_wheel_at_a_time(tmp_path: Path, monkeypatch,
                                                        max_points: int | None) -> None:
    """evaluate (metrics, every truth checker failing and passing, a fault's metrics) and
    plot give the same from a lazy truth column as from the plain array, and never have
    more of it out at once than one wheel at the truth rate or every wheel at the
    telemetry rate; max_points=300: the plot's lines are envelopes."""
    import pivotrig.report.plot as plot_mod

    if max_points is not None:
        monkeypatch.setattr(plot_mod, "MAX_LINE_POINTS", max_points)
    # wheel 3 beyond 135 deg, wheel 4 off its setpoint for good, wheel 2's pot stuck
    data = synth(lambda t: (0.0, 30.0 if t >= 1.5 else 0.0, 137.0 if t >= 1 else 0.0, 20.0),
                 offset_deg=(0.0, 0.0, 0.0, 3.0), frozen=lambda t, k: k == 1 and t >= 1.2,
                 flags=lambda t: FLAGS["stall_2"] if t >= 1.6 else 0)
    scn = scenario({"settle": {}, "steady_error_deg": 1.0, "max_abs_angle_deg": 135.0},
                   events=[{"t_s": 1.2, "fault": "pot_stuck", "wheel": 2, "duration_s": 2.0}])
    plain, lazy, col = _with_lazy_truth(data)
    want, got = evaluate(scn, plain), evaluate(scn, lazy)
    assert got == want
    assert {e["name"]: e["passed"] for e in got["expectations"]} == {
        "max_abs_angle_deg": False, "settle": False, "steady_error_deg": False,
        "faults.drive_while_wrong": True}
    assert got["metrics"]["faults"]["events"][0]["steady_error_max_deg"] is not None
    plot(plain, tmp_path / "plain.png", "a run")
    plot(lazy, tmp_path / "lazy.png", "a run")
    assert (tmp_path / "lazy.png").read_bytes() == (tmp_path / "plain.png").read_bytes()
    assert fault_metrics(scn, lazy) == fault_metrics(scn, plain)  # without a _Run
    n, n_tel = len(col), len(data["telemetry"]["t_s"])
    assert (n, 4) not in col.lent and col.lent, col.lent
    assert all(s == (n,) or s[0] <= n_tel for s in col.lent), col.lent
    assert col.peak <= max(n, 4 * n_tel), (col.peak, n, n_tel)
    assert col.out == 0  # every array lent is freed


def _long_run(minutes: int) -> dict:
    """A run's arrays at 200 Hz truth, 50 Hz telemetry, built whole in numpy: every wheel
    steps between +-30 deg every 2 s, the truth follows one telemetry period late."""
    n, m = minutes * 60 * 200, minutes * 60 * 50
    t = np.arange(n) * 0.005
    tt = t[::4]
    sp = np.radians(np.where((tt // 2) % 2 == 0, 30.0, -30.0))[:, None] * np.ones(4)
    zeros, ones = np.zeros((m, 4)), np.ones(m, dtype=np.int64)
    tel = {"t_s": tt, "setpoint": sp, "estimate": sp, "pot_counts": np.full((m, 4), 512),
           "steer": zeros, "drive": zeros, "flags": 0 * ones, "mode": ones,
           "orientation": ones, "reject_count": zeros.astype(np.int64), "lft": ones,
           "steering": 0 * ones}
    angle = np.repeat(np.roll(sp, 1, axis=0), 4, axis=0)
    odom = {k: np.zeros(m) for k in ("t_s", "x", "y", "yaw", "vx", "vy", "wz")}
    joy = {k: np.zeros(m) for k in ("t_s", "x", "y", "r")}
    return {"telemetry": tel, "truth": {"t_s": t, "angle": angle, "rate": 0 * angle},
            "odom": odom, "joy": joy}


def test_the_reports_memory_per_simulated_minute_is_bounded() -> None:
    """evaluate's own allocations (tracemalloc peak) grow by at most 0.75 MB per simulated
    minute (0.56 measured). At 200 Hz a minute of one wheel's float64 is 0.09 MB, of all
    four 0.37 MB; what grows is the telemetry-rate arrays (setpoints and estimates in
    degrees, the truth at the telemetry times), the held-sample index and one wheel's
    errors and their magnitudes at a time. At 76361f5 (the truth in degrees and the
    errors as whole (N, 4) arrays, and their temporaries) this measured 1.39 MB."""
    import tracemalloc

    scn = scenario({"settle": {}, "steady_error_deg": 1.0})
    peaks = []
    for minutes in (4, 16):
        data = _long_run(minutes)
        # the pot filter's estimate is the report worker's (no truth in it): not measured
        data["estimator"] = estimator_arrays_for({}, data["telemetry"], run_filter=False)
        tracemalloc.start()
        try:
            rep = evaluate(scn, data)
            peaks.append(tracemalloc.get_traced_memory()[1])
        finally:
            tracemalloc.stop()
        assert rep["passed"], rep["expectations"]
        assert rep["metrics"]["wheels"][0]["steady_samples"] > 0
    per_minute = (peaks[1] - peaks[0]) / 12
    print(f"{peaks[0] / 2**20:.2f} MB, {peaks[1] / 2**20:.2f} MB: "
          f"{per_minute / 2**20:.2f} MB/min")
    assert per_minute <= 0.75 * 2**20, f"{per_minute / 2**20:.2f} MB per simulated minute"


def test_lazy_truth_refuses_a_whole_column_read() -> None:
    """The stand-in above catches what would read a lazy column whole."""
    col = LazyTruth(np.zeros((10, 4)))
    for whole in (np.abs, np.degrees, np.max):
        with pytest.raises(AssertionError, match="whole truth column"):
            whole(col)
    with pytest.raises(AssertionError, match="indexed with"):
        col[::2]
    assert col[2:5].shape == (3, 4) and col[:, 1].shape == (10,)
    assert col[np.array([1, 2]), 0].shape == (2,) and col[3, 1] == 0.0
    assert col.out == 0

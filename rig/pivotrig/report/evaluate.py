"""Metrics, expectation verdicts (report.json) and the plot (report.png) of a run.

Inputs are ``RunRecord.arrays()``. Pivot setpoints come from telemetry (telemetry rate)
and are held (zero-order hold) at the truth times (tick rate); errors are truth - setpoint
in degrees, per wheel.

Settling, as every checker uses it (per wheel, tol = settle.tol_deg, W = settle.within_s):
- a *setpoint change* is a telemetry sample more than tol from the setpoint of the previous
  change (the first sample, and the first sample after a pot fault or stall of that wheel
  clears, count as changes too);
- changes less than W apart form one *step*; its window runs from its last change to the
  next step's first change (or the end of telemetry);
- the step *settled* at the first time after which truth stays within tol to the end of the
  window; it passes if that is at most W after its last change;
- the last *guard* of a window (one telemetry period, plus the measured lateness and
  transport delay in real time) is not judged: the truth already moves for the next step
  before telemetry shows its change;
- the *steady* part of the window starts W after the last change. Samples while the wheel's
  pot_fault/stall flag is set, or while telemetry is stale (no PIVOT_STATUS for 2.5
  periods), are left out.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pivotrig.io.record import Arrays
from pivotrig.io.scenario import SETTLE_DEFAULTS, Joystick, Scenario
from pivotrig.protocol import FLAGS, MODE_NAMES, MODES, WIRING
from pivotrig.report.faults import drive_while_wrong_verdict, fault_metrics
from pivotrig.sim import estimator, steering

STICK_DEADBAND = 0.05  # drive_crab ignores sticks nearer centre than this (architecture.md)
ORIENTATION_RAD = {1: 0.0, 2: -0.5 * math.pi, 3: math.pi, 4: 0.5 * math.pi}  # internals.md
_MAX_LISTED = 5  # failures listed in one detail string


def _wheel_fault_bits(k: int) -> int:
    return FLAGS[f"pot_fault_{k + 1}"] | FLAGS[f"stall_{k + 1}"]


_DRIVE_OFF_BITS = sum(FLAGS[n] for n in ("link_loss", "can_loss", "throttle_wait",
                                                   "boot_wait")) | sum(
    _wheel_fault_bits(k) for k in range(4))


@dataclass
class Step:
    """One setpoint step of one wheel (times in s, angles in degrees)."""

    wheel: int
    t_change: float  # last change of the step: settle time counts from here
    t_end: float
    to_deg: float
    settle_s: float | None  # None: not settled by t_end
    judged: bool  # window long enough (>= within_s) or settled
    max_err_deg: float  # after settling time W, in the window (nan if no samples)
    t_max_err: float


@dataclass
class _Steady:
    """The steady samples of one wheel (settled: steady_mask; usable): how many, their
    RMS and largest |truth - setpoint| (deg), and where that largest one is."""

    n: int
    rms_err_deg: float
    max_err_deg: float  # nan if n == 0
    j: int  # truth sample of max_err_deg (0 if n == 0)


class _Run:
    """Arrays of one run, prepared once for all checkers.

    The truth angles (``truth["angle"]``: an ndarray or io/record's lazy column of a
    spilled record) are read one wheel at a time, and each wheel's truth-rate quantities
    (its angles in degrees, its errors) are reduced while that wheel is worked through:
    what the checkers and metrics need is kept per wheel (the largest angle and error and
    where, the steps, the steady samples' statistics), never a truth-rate (N, 4) array.
    Only the truth times and what derives from them stay whole (t, idx, valid)."""

    def __init__(self, scenario: Scenario, arrays: Arrays, guard_s: float = 0.0) -> None:
        """guard_s: time before each setpoint change not judged as steady, beyond one
        telemetry period (a change shows at the next PIVOT_STATUS, the truth moves at
        once); real-time runs add their measured lateness and transport delay."""
        self.scenario = scenario
        settle = scenario.expect.get("settle") or SETTLE_DEFAULTS
        self.tol = float(settle["tol_deg"])
        self.within = float(settle["within_s"])
        tel, truth = arrays["telemetry"], arrays["truth"]
        self.tel_t = tel["t_s"]
        self.sp = np.degrees(tel["setpoint"])
        self.est = np.degrees(tel["estimate"])
        self.drive = tel["drive"]
        self.flags = tel["flags"].astype(np.int64)
        self.mode = tel["mode"]
        self.orientation = tel["orientation"]
        self.tel_lft = tel["lft"]
        self.tel_steering = tel.get("steering")
        self.t = truth["t_s"]
        self.angle = truth["angle"]  # rad: read by wheel (angle[:, k]) or by rows only
        self.odom = arrays["odom"]
        self.joy = arrays["joy"]
        self.has_tel = len(self.tel_t) > 0
        self.has_truth = len(self.t) > 0
        self.steps: list[list[Step]] = [[] for _ in range(4)]
        self.steady: list[list[tuple[float, float]]] = [[] for _ in range(4)]
        # per wheel: (truth sample, |true angle| deg) of the largest |true angle|
        self.max_angle: list[tuple[int, float]] = []
        # per wheel: (truth sample, |error| deg) of the largest |truth - setpoint| where
        # telemetry is fresh (None: nowhere fresh); the steady samples' statistics
        self.max_err: list[tuple[int, float] | None] = []
        self.steady_err: list[_Steady] = []
        self.guard_s = guard_s  # (a run without plant truth, a board's, has no steps)
        if self.has_tel and self.has_truth:
            # in place: one truth-rate array at a time besides idx
            idx = np.searchsorted(self.tel_t, self.t, side="right")
            idx -= 1
            self.valid = idx >= 0
            np.maximum(idx, 0, out=idx)
            period = float(np.median(np.diff(self.tel_t))) if len(self.tel_t) > 1 else math.inf
            age = np.subtract(self.t, self.tel_t[idx])
            self.valid &= age <= 2.5 * period
            del age
            self.idx = idx  # per truth sample: the telemetry sample held there
            self.t_end = float(self.tel_t[-1] + (period if math.isfinite(period) else 0.0))
            self.guard = guard_s + (period if math.isfinite(period) else 0.0)
        for k in range(4 if self.has_truth else 0):  # the next wheel once this one is freed
            deg = self.truth_deg(k)
            i = int(np.argmax(np.abs(deg)))
            self.max_angle.append((i, float(abs(deg[i]))))
            if self.has_tel:
                self._reduce_errors(k, deg)
            del deg

    def truth_deg(self, k: int) -> np.ndarray:
        """Wheel k's true angle (deg) at every truth sample: one wheel read at a time."""
        return np.degrees(self.angle[:, k])

    def err_at(self, k: int, rows: np.ndarray) -> np.ndarray:
        """truth - setpoint held (deg) of wheel k at the truth samples rows (int array)."""
        return np.degrees(self.angle[rows, k]) - self.sp[self.idx[rows], k]

    def _reduce_errors(self, k: int, deg: np.ndarray) -> None:
        """Wheel k's steps, largest error and steady statistics from its true angles
        (deg; turned into its errors in place). Its truth-rate arrays: the errors, their
        magnitudes (cut to the samples judged, the others -1, as each result is read
        off), the steady errors."""
        err = np.subtract(deg, self.sp[self.idx, k], out=deg)  # truth - setpoint held
        mag = np.abs(err)
        usable = self.usable(k)  # within valid
        self.steps[k] = self._steps(k, mag, usable)
        self.steady[k] = [(s.t_change + self.within, s.t_end - self.guard)
                          for s in self.steps[k]]
        mag[~self.valid] = -1.0  # the largest error where telemetry is fresh
        i = int(np.argmax(mag))
        self.max_err.append((i, float(mag[i])) if self.valid.any() else None)
        steady = usable & self.steady_mask(k, self.t)
        e = err[steady]
        if len(e):
            mag[~steady] = -1.0  # the largest steady error
            j = int(np.argmax(mag))
            rms = float(np.sqrt(np.mean(np.multiply(e, e, out=e))))
            self.steady_err.append(_Steady(len(e), rms, float(mag[j]), j))
        else:
            self.steady_err.append(_Steady(0, math.nan, math.nan, 0))

    def steady_err_max(self, k: int, lo: float, hi: float) -> float | None:
        """Largest |truth - setpoint| (deg) of wheel k over its steady samples with
        lo <= t < hi (None: there are none); reads only those samples."""
        rows = np.flatnonzero((self.t >= lo) & (self.t < hi) & self.usable(k)
                              & self.steady_mask(k, self.t))
        return float(np.abs(self.err_at(k, rows)).max()) if len(rows) else None

    def usable(self, k: int) -> np.ndarray:
        """Truth samples of wheel k that can be judged against the setpoint."""
        return self.valid & ((self.flags & _wheel_fault_bits(k)) == 0)[self.idx]

    def _steps(self, k: int, mag: np.ndarray, usable: np.ndarray) -> list[Step]:
        """mag: wheel k's |truth - setpoint held| (deg) at every truth sample."""
        sp, t, bits = self.sp[:, k], self.tel_t, _wheel_fault_bits(k)
        faulted = (self.flags & bits) != 0
        changes: list[tuple[float, float]] = []  # (t, setpoint)
        anchor, was_faulted = math.nan, True
        for i in range(len(t)):
            if faulted[i]:
                was_faulted = True
            elif was_faulted or abs(sp[i] - anchor) > self.tol:
                anchor, was_faulted = float(sp[i]), False
                changes.append((float(t[i]), anchor))
        groups: list[list[tuple[float, float]]] = []
        for change in changes:
            if groups and change[0] - groups[-1][-1][0] < self.within:
                groups[-1].append(change)
            else:
                groups.append([change])
        steps = []
        for j, group in enumerate(groups):
            t_change, to_deg = group[-1]
            t_end = groups[j + 1][0][0] if j + 1 < len(groups) else self.t_end
            steps.append(self._judge(k, t_change, t_end, to_deg, mag, usable))
        return steps

    def _judge(self, k: int, t_change: float, t_end: float, to_deg: float,
               mag: np.ndarray, usable: np.ndarray) -> Step:
        # The truth starts for the next step before its telemetry shows the change: the
        # guard before t_end is not judged (as for the steady part).
        sel = usable & (self.t >= t_change) & (self.t < t_end - self.guard)
        t, err = self.t[sel], mag[sel]
        settle_s: float | None = None
        if len(t):
            bad = np.flatnonzero(err > self.tol)
            if not len(bad):
                settle_s = 0.0
            elif bad[-1] + 1 < len(t):
                settle_s = float(t[bad[-1] + 1] - t_change)
        late = t >= t_change + self.within
        max_err, t_max = math.nan, math.nan
        if late.any():
            i = int(np.argmax(np.where(late, err, -1.0)))
            max_err, t_max = float(err[i]), float(t[i])
        judged = len(t) > 0 and (settle_s is not None or t_end - t_change >= self.within)
        return Step(k + 1, t_change, t_end, to_deg, settle_s, judged, max_err, t_max)

    def steady_mask(self, k: int, times: np.ndarray) -> np.ndarray:
        mask = np.zeros(len(times), dtype=bool)
        for lo, hi in self.steady[k]:
            mask |= (times >= lo) & (times < hi)
        return mask


# --------------------------------------------------------------------------- metrics


def _f(v: float) -> float | None:
    """JSON-safe float."""
    return None if v is None or not math.isfinite(v) else round(float(v), 6)


def _metrics(run: _Run) -> dict[str, Any]:
    wheels = []
    for k in range(4):
        m: dict[str, Any] = {"wheel": k + 1}
        if run.has_truth:
            i, a = run.max_angle[k]
            m["max_abs_angle_deg"] = _f(a)
            m["t_max_abs_angle_s"] = _f(run.t[i])
        if run.has_truth and run.has_tel:
            worst = run.max_err[k]
            m["max_abs_error_deg"] = _f(worst[1]) if worst else None
            m["t_max_abs_error_s"] = _f(run.t[worst[0]]) if worst else None
            st = run.steady_err[k]
            m["steady_max_error_deg"] = _f(st.max_err_deg) if st.n else None
            m["steady_rms_error_deg"] = _f(st.rms_err_deg) if st.n else None
            m["steady_samples"] = st.n
            m["steps"] = [{"t_s": _f(s.t_change), "to_deg": _f(s.to_deg),
                           "settle_s": _f(s.settle_s) if s.settle_s is not None else None}
                          for s in run.steps[k]]
        wheels.append(m)
    out: dict[str, Any] = {
        "wheels": wheels,
        "telemetry_samples": len(run.tel_t),
        "truth_samples": len(run.t),
        "flags_seen": [n for n, bit in FLAGS.items() if run.has_tel and (run.flags & bit).any()],
    }
    if len(run.odom["t_s"]):
        o = run.odom
        out["odom_final"] = {"t_s": _f(o["t_s"][-1]), "x_m": _f(o["x"][-1]),
                             "y_m": _f(o["y"][-1]), "yaw_deg": _f(math.degrees(o["yaw"][-1]))}
    return out


# --------------------------------------------------------------------------- checkers

Verdict = dict[str, Any]
Checker = Callable[[_Run, Any], list[Verdict]]


def _verdict(name: str, passed: bool, detail: str) -> Verdict:
    return {"name": name, "passed": bool(passed), "detail": detail}


def _listed(failures: list[str]) -> str:
    more = len(failures) - _MAX_LISTED
    return "; ".join(failures[:_MAX_LISTED]) + (f"; and {more} more" if more > 0 else "")


def check_max_abs_angle(run: _Run, limit: float) -> list[Verdict]:
    name = "max_abs_angle_deg"
    if not run.has_truth:
        return [_verdict(name, False, "no plant truth recorded")]
    failures, worst = [], (-1.0, 0, 0.0)
    for k in range(4):
        i, a = run.max_angle[k]
        t = float(run.t[i])
        worst = max(worst, (a, k + 1, t))
        if a > limit:  # where it first went beyond: the wheel read again (a failure only)
            deg = run.truth_deg(k)
            first = int(np.argmax(np.abs(deg) > limit))
            failures.append(f"wheel {k + 1}: true angle {deg[first]:.1f}° beyond "
                            f"±{limit:g}° at t={run.t[first]:.3f} s (max {a:.1f}° at "
                            f"t={t:.3f} s)")
    if failures:
        return [_verdict(name, False, _listed(failures))]
    a, wheel, t = worst
    return [_verdict(name, True, f"max |true angle| {a:.1f}° (wheel {wheel}, t={t:.3f} s) "
                                 f"within ±{limit:g}°")]


def check_settle(run: _Run, spec: dict[str, float]) -> list[Verdict]:
    name = "settle"
    if not (run.has_truth and run.has_tel):
        return [_verdict(name, False, "no telemetry or no plant truth recorded")]
    tol, within = spec["tol_deg"], spec["within_s"]
    failures, judged, slowest = [], 0, (-1.0, 0, 0.0)
    for steps in run.steps:
        for s in steps:
            if not s.judged:
                continue
            judged += 1
            head = (f"wheel {s.wheel}: step to {s.to_deg:.1f}° at t={s.t_change:.3f} s "
                    f"not within ±{tol:g}° after {within:g} s")
            if s.settle_s is None:
                failures.append(f"{head} (never settled; error {s.max_err_deg:.1f}° at "
                                f"t={s.t_max_err:.3f} s)")
            elif s.settle_s > within + 1e-9:
                failures.append(f"{head} (settled after {s.settle_s:.3f} s)")
            else:
                slowest = max(slowest, (s.settle_s, s.wheel, s.t_change))
    if failures:
        return [_verdict(name, False, _listed(failures))]
    if not judged:
        return [_verdict(name, False, "no setpoint step long enough to judge")]
    t_set, wheel, t = slowest
    return [_verdict(name, True, f"{judged} steps settled within ±{tol:g}° in {within:g} s "
                                 f"(slowest: wheel {wheel}, {t_set:.3f} s after t={t:.3f} s)")]


def check_steady_error(run: _Run, limit: float) -> list[Verdict]:
    name = "steady_error_deg"
    if not (run.has_truth and run.has_tel):
        return [_verdict(name, False, "no telemetry or no plant truth recorded")]
    failures, worst, samples = [], (-1.0, 0, 0.0), 0
    for k in range(4):
        st = run.steady_err[k]
        samples += st.n
        if not st.n:
            continue
        j, err = st.j, st.max_err_deg
        t = float(run.t[j])
        worst = max(worst, (err, k + 1, t))
        if err > limit:
            failures.append(f"wheel {k + 1}: |truth - setpoint| {err:.2f}° > {limit:g}° once "
                            f"settled, at t={t:.3f} s (setpoint {run.sp[run.idx[j], k]:.1f}°, "
                            f"truth {np.degrees(run.angle[j, k]):.1f}°)")
    if failures:
        return [_verdict(name, False, _listed(failures))]
    if not samples:
        return [_verdict(name, False, "no settled samples to judge")]
    err, wheel, t = worst
    return [_verdict(name, True, f"max settled error {err:.2f}° (wheel {wheel}, t={t:.3f} s) "
                                 f"<= {limit:g}°")]


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (a + 180.0) % 360.0 - 180.0


def _lft_at(run: _Run) -> np.ndarray:
    """Firmware lft per telemetry sample: telemetry's own, else the scenario's script."""
    scripted = np.full(len(run.tel_t), run.scenario.firmware.lft, dtype=np.int64)
    for e in run.scenario.events:
        if e.kind == "lft":
            scripted[run.tel_t >= e.t_s] = e.data["value"]
    return np.where(run.tel_lft != 0, run.tel_lft, scripted)


def _sticks_at(run: _Run) -> tuple[np.ndarray, np.ndarray]:
    """Joystick x, y as sent (zero-order hold) at the telemetry times."""
    if len(run.joy["t_s"]):
        i = np.searchsorted(run.joy["t_s"], run.tel_t, side="right") - 1
        sent = i >= 0
        i = np.maximum(i, 0)
        return np.where(sent, run.joy["x"][i], 0.0), np.where(sent, run.joy["y"][i], 0.0)
    player = Joystick(run.scenario.joystick)
    xy = np.array([player.at(float(t))[:2] for t in run.tel_t]).reshape(-1, 2)
    return xy[:, 0], xy[:, 1]


def check_drive_crab(run: _Run, spec: dict[str, float]) -> list[Verdict]:
    name = "drive_crab"
    if not run.has_tel:
        return [_verdict(name, False, "no telemetry recorded")]
    tol = spec["tol"]
    x, y = _sticks_at(run)
    mag = np.maximum(np.abs(x), np.abs(y))
    theta = np.array([ORIENTATION_RAD.get(int(o), math.nan) for o in run.orientation])
    stick_deg = np.degrees(np.arctan2(-x, y) + theta)  # travel direction, body frame
    lft = _lft_at(run)
    judged = ((run.mode == MODES["crab"]) & (mag >= STICK_DEADBAND)
              & ((run.flags & _DRIVE_OFF_BITS) == 0))
    for k in range(4):
        judged &= run.steady_mask(k, run.tel_t)
    guard = run.guard_s
    if guard > 0.0 and len(run.joy["t_s"]):
        # real time: firmware and rig clocks agree only to within the guard, so a
        # sample that close after a stick change may show either side of it
        i_then = np.maximum(np.searchsorted(run.joy["t_s"], run.tel_t - guard, side="right") - 1, 0)
        i_now = np.maximum(np.searchsorted(run.joy["t_s"], run.tel_t, side="right") - 1, 0)
        same = ((run.joy["x"][i_then] == run.joy["x"][i_now])
                & (run.joy["y"][i_then] == run.joy["y"][i_now]))
        judged &= same
    failures, n = [], int(judged.sum())
    for k in range(4):
        direct = np.abs(_wrap_deg(run.sp[:, k] - stick_deg)) < 90.0
        expected = np.where(direct, 1.0, -1.0) * WIRING[k] * lft * mag
        bad = np.flatnonzero(judged & (np.abs(run.drive[:, k] - expected) > tol))
        if len(bad):
            i = bad[0]
            failures.append(
                f"wheel {k + 1} at t={run.tel_t[i]:.3f} s: drive {run.drive[i, k]:+.3f}, "
                f"expected {expected[i]:+.3f} ±{tol:g} (stick x={x[i]:+.2f} y={y[i]:+.2f}, "
                f"setpoint {run.sp[i, k]:.1f}° {'direct' if direct[i] else 'reversed'}, "
                f"lft {lft[i]:+d}; {len(bad)} samples off)")
    if failures:
        return [_verdict(name, False, _listed(failures))]
    if not n:
        return [_verdict(name, False, "no settled crab-mode samples with the stick off "
                                      "centre to judge")]
    return [_verdict(name, True, f"{n} settled crab samples: every drive command matches "
                                 f"max(|x|, |y|) within ±{tol:g} with the wiring sign")]


def check_odom_final(run: _Run, spec: dict[str, list[float]]) -> list[Verdict]:
    o = run.odom
    if not len(o["t_s"]):
        return [_verdict(f"odom_final.{axis}", False, "no odometry recorded") for axis in spec]
    final = {"x_m": float(o["x"][-1]), "y_m": float(o["y"][-1]),
             "yaw_deg": math.degrees(float(o["yaw"][-1]))}
    unit = {"x_m": "m", "y_m": "m", "yaw_deg": "°"}
    out = []
    for axis, (lo, hi) in spec.items():
        v = final[axis]
        ok = lo <= v <= hi
        out.append(_verdict(f"odom_final.{axis}", ok,
                            f"final {axis} {v:.3f} {unit[axis]} at t={o['t_s'][-1]:.3f} s "
                            f"{'within' if ok else 'outside'} [{lo:g}, {hi:g}]"))
    return out


def _flag_times(run: _Run, flag: str) -> np.ndarray:
    return run.tel_t[(run.flags & FLAGS[flag]) != 0] if run.has_tel else np.empty(0)


def check_flags_never(run: _Run, names: list[str]) -> list[Verdict]:
    out = []
    for flag in names:
        name = f"flags_never.{flag}"
        if not run.has_tel:
            out.append(_verdict(name, False, "no telemetry recorded"))
            continue
        times = _flag_times(run, flag)
        out.append(_verdict(name, not len(times), (
            f"{flag} set in {len(times)} telemetry samples, first at t={times[0]:.3f} s, "
            f"last at t={times[-1]:.3f} s") if len(times) else (
            f"{flag} never set in {len(run.tel_t)} telemetry samples")))
    return out


def check_flags_seen(run: _Run, names: list[str]) -> list[Verdict]:
    out = []
    for flag in names:
        times = _flag_times(run, flag)
        out.append(_verdict(f"flags_seen.{flag}", bool(len(times)), (
            f"{flag} first set at t={times[0]:.3f} s ({len(times)} samples)") if len(times)
            else f"{flag} never set in {len(run.tel_t)} telemetry samples"))
    return out


def check_turn_radius(run: _Run, spec: dict[str, Any]) -> list[Verdict]:
    """Steady-state turn of snake / automobile: the radius of the centre's path from
    odometry (|v| / |yaw rate|, median over the window) against the steering law's for
    that stick x, mode, bias and steering (steering.py); the yaw sign (x > 0 turns right
    going forward) and the travel direction (toward the front the orientation picks).
    Window: window_s if given, else the last stretch with stick x at spec x, |y| >= the
    deadband, drive on, from settle_s after its start."""
    name = "turn_radius"
    o = run.odom
    if not run.has_tel or not len(o["t_s"]):
        return [_verdict(name, False, "no telemetry or no odometry recorded")]
    x_want, tol = float(spec["x"]), float(spec["tol_frac"])
    x, y = _sticks_at(run)
    turning = {MODES["snake"], MODES["auto"]}
    off = _DRIVE_OFF_BITS | FLAGS["drive_interlock"]
    on = ((np.abs(x - x_want) < 1e-3) & (np.abs(y) >= STICK_DEADBAND)
          & np.isin(run.mode, list(turning)) & ((run.flags & off) == 0))
    idx = np.flatnonzero(on)
    if not len(idx):
        return [_verdict(name, False, f"no telemetry sample in snake/auto mode with stick "
                                      f"x={x_want:g}, |y| >= {STICK_DEADBAND} and drive on")]
    if spec.get("window_s") is not None:
        lo, hi = (float(v) for v in spec["window_s"])
    else:
        breaks = np.flatnonzero(np.diff(idx) > 1)
        first = idx[breaks[-1] + 1] if len(breaks) else idx[0]
        lo, hi = float(run.tel_t[first]) + float(spec["settle_s"]), float(run.tel_t[idx[-1]])
    sel_tel = on & (run.tel_t >= lo) & (run.tel_t <= hi)
    sel = (o["t_s"] >= lo) & (o["t_s"] <= hi)
    if hi <= lo or not sel_tel.any() or not sel.any():
        return [_verdict(name, False, f"steady window [{lo:.3f}, {hi:.3f}] s is empty "
                                      f"(shorten settle_s or hold the stick longer)")]
    modes = set(run.mode[sel_tel].tolist())
    orients = set(run.orientation[sel_tel].tolist())
    steers = set(run.tel_steering[sel_tel].tolist()) if run.tel_steering is not None else {
        0 if run.scenario.firmware.steering == "table" else 1}
    signs = set(np.sign(y[sel_tel]).tolist())
    if len(modes) > 1 or len(orients) > 1 or len(steers) > 1 or len(signs) > 1:
        return [_verdict(name, False, f"mode, orientation, steering or throttle sign changed "
                                      f"within [{lo:.3f}, {hi:.3f}] s")]
    mode_name = MODE_NAMES[modes.pop()]
    orient, table, y_sign = int(orients.pop()), steers.pop() == 0, float(signs.pop())
    params = run.scenario.firmware.params
    want, limited = steering.centre_radius_m(
        mode_name, orient, x_want, table, params.get("GEO_BASE_IN", 14.0),
        params.get("GEO_TRACK_IN", 10.0), params.get("ARC_LIM_DEG", 130.0))
    speed = np.hypot(o["vx"][sel], o["vy"][sel])
    wz = o["wz"][sel]
    with np.errstate(divide="ignore"):
        radius = np.where(np.abs(wz) > 1e-6, speed / np.abs(wz), np.inf)
    got = float(np.median(radius))
    where = (f"{mode_name} orientation {orient} ({steering.bias_of(orient)}-bias, "
             f"{'table' if table else 'continuous'}) x={x_want:g}, t=[{lo:.2f}, {hi:.2f}] s")
    if math.isinf(want):
        ok = math.isinf(got) or got > 50.0
        out = [_verdict(name, ok, f"{where}: straight expected, measured radius {got:.3f} m")]
    else:
        err = abs(got - want) / want
        out = [_verdict(name, err <= tol, (
            f"{where}: centre path radius {got:.4f} m, steering law {want:.4f} m"
            f"{' (arc-limited turn)' if limited else ''}, error {100 * err:.2f}% "
            f"(tol {100 * tol:g}%)"))]
    if x_want != 0.0:
        w = float(np.median(wz))
        expect_sign = -math.copysign(1.0, x_want) * y_sign
        out.append(_verdict(f"{name}.yaw_sign", w * expect_sign > 0, (
            f"{where}: median yaw rate {w:+.3f} rad/s, expected "
            f"{'clockwise (turns right)' if expect_sign < 0 else 'counter-clockwise (left)'}")))
    th = ORIENTATION_RAD[orient]
    along = float(np.median(o["vx"][sel] * math.cos(th) + o["vy"][sel] * math.sin(th)))
    out.append(_verdict(f"{name}.front", along * y_sign > 0, (
        f"{where}: median body velocity along the orientation's front {along:+.3f} m/s "
        f"with throttle {'+' if y_sign > 0 else '-'}")))
    return out


CHECKS: dict[str, Checker] = {
    "max_abs_angle_deg": check_max_abs_angle,
    "settle": check_settle,
    "steady_error_deg": check_steady_error,
    "drive_crab": check_drive_crab,
    "odom_final": check_odom_final,
    "flags_never": check_flags_never,
    "flags_seen": check_flags_seen,
    "turn_radius": check_turn_radius,
}


def evaluate(scenario: Scenario, arrays: Arrays, guard_s: float = 0.0) -> dict[str, Any]:
    """report.json content: {scenario, passed, metrics, expectations: [{name, passed, detail}]}.

    guard_s widens the time tolerance around setpoint changes (real-time runs)."""
    run = _Run(scenario, arrays, guard_s)
    expectations: list[Verdict] = []
    for key, checker in CHECKS.items():
        if key in scenario.expect:
            expectations += checker(run, scenario.expect[key])
    metrics = _metrics(run)
    est = arrays.get("estimator") or estimator_arrays(scenario, arrays)
    arrays["estimator"] = est  # for plot(): the same arrays go to it (runner.write_outputs)
    metrics["filter"] = filter_metrics(run, arrays, est)
    if run.has_tel and any(e.kind == "fault" for e in scenario.events):
        metrics["faults"] = fault_metrics(scenario, arrays, run)
        expectations.append(drive_while_wrong_verdict(metrics["faults"]))
    return {
        "scenario": scenario.name,
        "passed": all(e["passed"] for e in expectations),
        "metrics": metrics,
        "expectations": expectations,
    }


# --------------------------------------------------------------------------- pot filter


def estimator_arrays(scenario: Scenario | None, arrays: Arrays) -> dict[str, np.ndarray]:
    """At the telemetry times: the raw pot angle ("raw", rad, (N, 4), converted as the
    firmware does) and the rig's own filterpy estimate over the raw pot telemetry ("rig"),
    with the firmware params of the scenario (params.h defaults without one)."""
    return estimator_arrays_for(scenario.firmware.params if scenario else {},
                                arrays["telemetry"])


def estimator_arrays_for(params: Mapping[str, float], tel: Mapping[str, np.ndarray],
                         run_filter: bool = True,
                         rig_estimate: tuple[np.ndarray, np.ndarray] | None = None
                         ) -> dict[str, np.ndarray]:
    """estimator_arrays from the firmware params and the telemetry table alone.
    run_filter=False (ideal pots): raw only, "rig" all NaN and "rig_skipped" set.
    rig_estimate: (estimate, rejects) already worked out from this telemetry (the report
    worker's EstimateStream), used as it is."""
    cfg = estimator.KfConfig.from_params(params)
    n = len(tel["t_s"])
    if run_filter and rig_estimate is not None:
        rig, rejects = rig_estimate
    elif run_filter:
        rig, rejects = estimator.estimate(tel["t_s"], tel["pot_counts"].reshape(-1, 4),
                                          tel["steer"].reshape(-1, 4), cfg)
    else:
        rig, rejects = np.full((n, 4), math.nan), np.zeros(4, dtype=np.int64)
    raw = estimator.pot_to_rad(tel["pot_counts"].reshape(-1, 4), cfg.pot_ofs)
    valid = (tel["pot_counts"] >= cfg.pot_min) & (tel["pot_counts"] <= cfg.pot_max)
    return {"t_s": tel["t_s"], "raw": raw, "raw_valid": valid.reshape(-1, 4), "rig": rig,
            "rig_rejects": rejects, "rig_skipped": np.array(not run_filter)}


def _rms_deg(e: np.ndarray) -> float | None:
    return _f(math.degrees(math.sqrt(float(np.mean(e * e))))) if len(e) else None


def filter_metrics(run: _Run, arrays: Arrays, est: dict[str, np.ndarray]) -> dict[str, Any]:
    """Per wheel, over the steady samples at the telemetry rate (settled, pot valid, no
    fault of that wheel): RMS (deg) of raw pot - truth, firmware estimate - truth, rig
    estimate - truth, truth - setpoint (tracking); steering chatter = sum |du| per second
    between consecutive steady telemetry samples; the firmware's and the rig's reject
    counts at the end."""
    tel = arrays["telemetry"]
    truth = arrays["truth"]
    wheels: list[dict[str, Any]] = []
    n = len(run.tel_t)
    if not (n and run.has_truth):
        return {"wheels": wheels, "samples_per_s": None}
    i = np.maximum(np.searchsorted(truth["t_s"], run.tel_t, side="right") - 1, 0)
    true_rad = truth["angle"][i]
    period = float(np.median(np.diff(run.tel_t))) if n > 1 else math.nan
    for k in range(4):
        sel = (run.steady_mask(k, run.tel_t) & est["raw_valid"][:, k]
               & ((run.flags & _wheel_fault_bits(k)) == 0))
        tr = true_rad[sel, k]
        pairs = sel[1:] & sel[:-1]
        du = np.abs(np.diff(tel["steer"][:, k]))[pairs]
        wheels.append({
            "wheel": k + 1,
            "samples": int(sel.sum()),
            "raw_pot_error_rms_deg": _rms_deg(est["raw"][sel, k] - tr),
            "fw_estimate_error_rms_deg": _rms_deg(tel["estimate"][sel, k] - tr),
            "rig_estimate_error_rms_deg": _rms_deg(est["rig"][sel, k] - tr),
            "tracking_rms_deg": _rms_deg(tr - tel["setpoint"][sel, k]),
            "chatter_per_s": _f(float(du.sum()) / (len(du) * period)) if len(du) else None,
            "fw_rejects": int(tel["reject_count"][-1, k]),
            "rig_rejects": int(est["rig_rejects"][k]),
        })
    out: dict[str, Any] = {"wheels": wheels, "samples_per_s": _f(1.0 / period)}
    if bool(est.get("rig_skipped", False)):
        out["rig_estimate"] = "skipped: ideal pots (no noise model), nothing to filter"
    return out

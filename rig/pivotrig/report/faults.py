"""What each staged fault did (report.json ``metrics.faults``): detection, the harm the
firmware could not prevent, and the safety rules every fault must keep.

Per fault event, over its window [t_s, end + SETTLE_S) (end = t_s + duration_s, or the
end of the run):
- ``detected``: the flag of the kind's catalogue entry (``detect``) raised in the window,
  ``detected_at_s`` when, ``latency_s`` after onset, ``within_s`` the time allowed;
- ``tracking_error_max_deg``: worst |truth - setpoint| of the fault's wheel (every wheel
  for a fault without one), where telemetry is fresh; ``steady_error_max_deg`` the same
  over the steady samples only (report.py: settled after a setpoint change, no fault flag
  of that wheel), the error the fault leaves once the step transients are over;
- ``path_error_max_m`` and ``heading_drift_max_deg``: the chassis against the path the
  firmware commanded (each module at its setpoint angle, rolling at its drive command,
  combined by the plant's least-squares kinematics and integrated from the fault's onset
  pose): the harm a wrong wheel, a dead motor or a push does to where the robot goes.

And over the whole run: ``max_abs_angle_deg`` (truth; no pivot may pass 135 deg) and
``drive_while_wrong``: telemetry samples with a drive command while a wheel is known to
point the wrong way (its own estimate more than DRV_HOLD_DEG off its setpoint, or a pot
fault or stall of any wheel). Times in s, angles in degrees.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from pivotrig.io.fault_catalogue import KINDS
from pivotrig.io.scenario import Scenario
from pivotrig.protocol import FLAGS, WIRING
from pivotrig.sim.plant import to_chassis_matrix, wheel_positions_m

SETTLE_S = 0.5  # after a fault ends, its harm is still counted this long
HOLD_DEG_DEFAULT = 30.0  # params.h DRV_HOLD_DEG
_KNOWN_BAD = sum(FLAGS[f"pot_fault_{k}"] | FLAGS[f"stall_{k}"] for k in range(1, 5))


def _f(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else round(float(v), 6)


def max_abs_deg(angle: Any) -> float:
    """Largest |angle| (deg) of a truth angle column (rad, (N, 4), N > 0), read one wheel
    at a time (an ndarray or io/record's lazy column)."""
    return float(np.degrees(np.max([np.abs(angle[:, k]).max() for k in range(angle.shape[1])])))


def _commanded_path(scn: Scenario, tel: dict[str, np.ndarray], lft: np.ndarray,
                    sel: np.ndarray, pose0: tuple[float, float, float]) -> np.ndarray:
    """(n, 3) x, y, yaw of the path the firmware commanded over the telemetry samples sel."""
    cfg = scn.plant
    fk = np.array(to_chassis_matrix(wheel_positions_m(cfg.wheel_base_in, cfg.track_in)))
    t = tel["t_s"][sel]
    a = tel["setpoint"][sel]
    v = tel["drive"][sel] * np.array(WIRING, dtype=float) * lft[sel, None] * cfg.drive_max_mps
    wheel_v = np.stack([v * np.cos(a), v * np.sin(a)], axis=2).reshape(len(t), 8)
    twist = wheel_v @ fk.T  # body frame vx, vy, wz per sample
    out = np.empty((len(t), 3))
    x, y, yaw = pose0
    for i in range(len(t)):
        out[i] = x, y, yaw
        if i + 1 < len(t):
            dt = t[i + 1] - t[i]
            vx, vy, wz = twist[i]
            mid = yaw + 0.5 * wz * dt
            x += (vx * math.cos(mid) - vy * math.sin(mid)) * dt
            y += (vx * math.sin(mid) + vy * math.cos(mid)) * dt
            yaw += wz * dt
    return out


def fault_metrics(scn: Scenario, arrays: dict[str, Any], run: Any = None) -> dict[str, Any]:
    """metrics.faults of report.json; run: report._Run of the same arrays (steady masks)."""
    tel, truth, odom = arrays["telemetry"], arrays["truth"], arrays["odom"]
    t = tel["t_s"]
    flags = tel["flags"].astype(np.int64)
    end_run = float(t[-1]) if len(t) else scn.duration_s
    lft = tel["lft"].astype(float) if len(t) else np.zeros(0)
    sp_deg, est_deg = np.degrees(tel["setpoint"]), np.degrees(tel["estimate"])
    hold = float(scn.firmware.params.get("DRV_HOLD_DEG", HOLD_DEG_DEFAULT))
    wrong = (np.abs(sp_deg - est_deg) > hold).any(axis=1) | ((flags & _KNOWN_BAD) != 0)
    driving = (np.abs(tel["drive"]) > 0.0).any(axis=1)
    bad = wrong & driving
    out: dict[str, Any] = {
        "max_abs_angle_deg": _f(max_abs_deg(truth["angle"])) if len(truth["t_s"]) else None,
        "drive_while_wrong": int(bad.sum()),
        "t_drive_while_wrong_s": _f(float(t[bad][0])) if bad.any() else None,
        "events": [],
    }
    # truth at telemetry times (zero-order hold)
    ti = np.maximum(np.searchsorted(truth["t_s"], t, side="right") - 1, 0)
    tr_deg = np.degrees(truth["angle"][ti]) if len(truth["t_s"]) else np.zeros_like(sp_deg)
    oi = np.maximum(np.searchsorted(odom["t_s"], t, side="right") - 1, 0)
    for ev in scn.events:
        if ev.kind != "fault":
            continue
        d = ev.data
        kind = KINDS[d["fault"]]
        t0 = ev.t_s
        t1 = min(end_run, t0 + d["duration_s"]) if d.get("duration_s") else end_run
        sel = (t >= t0) & (t < t1 + SETTLE_S)
        wheel = d.get("wheel")
        m: dict[str, Any] = {"fault": d["fault"], "wheel": wheel, "t_s": _f(t0),
                             "end_s": _f(t1), "params": d.get("params") or {}}
        if kind.detect and not kind.detect.startswith("counter:"):
            name = kind.detect.format(k=wheel)
            on = sel & ((flags & FLAGS[name]) != 0)
            at = float(t[on][0]) if on.any() else None
            m.update({"detect": name, "detected": at is not None, "detected_at_s": _f(at),
                      "latency_s": _f(at - t0) if at is not None else None,
                      "within_s": kind.within_s})
        ks = [wheel - 1] if wheel else list(range(4))
        if run is not None and run.has_truth:
            steady = (run.steady_err_max(k, t0, t1 + SETTLE_S) for k in ks)
            worst = max((e for e in steady if e is not None), default=None)
            m["steady_error_max_deg"] = _f(worst)
        if sel.any():
            err = np.abs(tr_deg[sel][:, ks] - sp_deg[sel][:, ks])
            m["tracking_error_max_deg"] = _f(float(err.max()))
        if sel.any() and len(odom["t_s"]):
            j = oi[sel]
            pose0 = (float(odom["x"][j[0]]), float(odom["y"][j[0]]), float(odom["yaw"][j[0]]))
            ref = _commanded_path(scn, tel, lft, sel, pose0)
            dx, dy = odom["x"][j] - ref[:, 0], odom["y"][j] - ref[:, 1]
            m["path_error_max_m"] = _f(float(np.hypot(dx, dy).max()))
            m["heading_drift_max_deg"] = _f(float(np.degrees(
                np.abs(odom["yaw"][j] - ref[:, 2]).max())))
        out["events"].append(m)
    return out


def drive_while_wrong_verdict(fm: dict[str, Any]) -> dict[str, Any]:
    """The expectation every run with a fault gets: no drive while a wheel points wrong."""
    n = fm["drive_while_wrong"]
    detail = ("drive was never commanded while a wheel was known to point the wrong way"
              if n == 0 else f"drive commanded while a wheel was known to point the wrong way "
              f"in {n} telemetry samples, first at t={fm['t_drive_while_wrong_s']:.3f} s")
    return {"name": "faults.drive_while_wrong", "passed": n == 0, "detail": detail}

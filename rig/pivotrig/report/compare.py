"""Compare a run with a baseline run, topic by topic.

Per topic and wheel: the baseline is held (zero-order) at the replay's stamps over the
common time span; the maximum deviation and its time, the first time the deviation
exceeds the tolerance, and the baseline (expected) and replay (measured) values there. A
topic whose time span differs from the baseline's by more than one sample period is a
regression too. /diagnostics differences are listed but do not decide the verdict.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pivotrig.errors import RigError
from pivotrig.io.bag import COMPARED
from pivotrig.io.bag_read import read_run_topics

ODOM_YAW_TOL_DEG = 2.0



def tolerances_with(overrides: dict[str, float] | None) -> dict[str, float]:
    tol = {t: spec[3] for t, spec in COMPARED.items()}
    for k, v in (overrides or {}).items():
        if k not in tol:
            raise RigError(f"tolerance for unknown topic {k!r}; expected one of "
                           f"{', '.join(tol)}")
        tol[k] = float(v)
    return tol


def compare_runs(baseline_dir: str | Path, run_dir: str | Path,
                 tolerances: dict[str, float] | None = None) -> dict[str, Any]:
    """Compare a run folder with a baseline run folder (see the module docstring)."""
    return compare(read_run_topics(baseline_dir), read_run_topics(run_dir), tolerances,
                    baseline_dir, run_dir)


def compare(base: dict[str, Any], new: dict[str, Any], tolerances: dict[str, float] | None,
             baseline_dir: str | Path, run_dir: str | Path) -> dict[str, Any]:
    tol = tolerances_with(tolerances)
    topics: list[dict[str, Any]] = []
    failures: list[dict[str, Any]] = []
    for topic, (fld, unit, scale, _default, labels) in COMPARED.items():
        tb, vb = base[topic]
        tn, vn = new[topic]
        entry: dict[str, Any] = {"topic": topic, "field": fld, "tolerance": tol[topic],
                                 "unit": unit, "baseline_messages": len(tb),
                                 "replay_messages": len(tn), "channels": []}
        topics.append(entry)
        if not len(tb) and not len(tn):
            continue
        if not len(tb) or not len(tn):
            f = {"topic": topic, "channel": None, "t_s": 0.0,
                 "detail": f"{topic}: baseline has {len(tb)} messages, replay {len(tn)}"}
            failures.append(f)
            entry["span_mismatch"] = f["detail"]
            continue
        period = float(np.median(np.diff(tn))) if len(tn) > 1 else 0.0
        span_b, span_n = (float(tb[0]), float(tb[-1])), (float(tn[0]), float(tn[-1]))
        if abs(span_b[0] - span_n[0]) > period + 1e-9 or abs(span_b[1] - span_n[1]) > period + 1e-9:
            f = {"topic": topic, "channel": None, "t_s": min(span_b[1], span_n[1]),
                 "detail": f"{topic}: replay covers {span_n[0]:.3f}..{span_n[1]:.3f} s, "
                           f"baseline {span_b[0]:.3f}..{span_b[1]:.3f} s"}
            failures.append(f)
            entry["span_mismatch"] = f["detail"]
        sel = (tn >= tb[0]) & (tn <= tb[-1])
        t = tn[sel]
        idx = np.searchsorted(tb, t, side="right") - 1
        b = vb[idx] * scale
        m = vn[sel] * scale
        for k, label in enumerate(labels):
            limit = tol[topic]
            ch_unit = unit
            if topic == "/robot/odom":
                ch_unit = "deg" if label == "yaw" else "m"
                if label == "yaw":
                    limit = ODOM_YAW_TOL_DEG if tolerances is None or topic not in tolerances \
                        else tol[topic]
            d = m[:, k] - b[:, k]
            if topic == "/robot/odom" and label == "yaw":
                d = (d + 180.0) % 360.0 - 180.0
            ad = np.abs(d)
            ch: dict[str, Any] = {"channel": label, "unit": ch_unit, "tolerance": limit,
                                  "max_dev": 0.0, "t_max_s": None, "first_diverge_s": None}
            entry["channels"].append(ch)
            if not len(ad):
                continue
            i = int(np.argmax(ad))
            ch.update(max_dev=float(ad[i]), t_max_s=float(t[i]),
                      expected_at_max=float(b[i, k]), measured_at_max=float(m[i, k]))
            over = np.nonzero(ad > limit)[0]
            if len(over):
                j = int(over[0])
                ch.update(first_diverge_s=float(t[j]), expected=float(b[j, k]),
                          measured=float(m[j, k]))
                what = "wheel " + label if topic.startswith(("/pivot", "/drive")) else label
                u = f"{ch_unit}" if ch_unit != "deg" else "°"
                failures.append({
                    "topic": topic, "channel": label, "t_s": float(t[j]),
                    "expected": float(b[j, k]), "measured": float(m[j, k]),
                    "detail": (f"{what} {topic}: diverges at t={t[j]:.3f} s: expected "
                               f"(baseline) {b[j, k]:.3f}{u}, measured (replay) "
                               f"{m[j, k]:.3f}{u}, |Δ| {ad[j]:.3f}{u} > {limit:g}{u}; max |Δ| "
                               f"{ad[i]:.3f}{u} at t={t[i]:.3f} s")})
    failures.sort(key=lambda f: (f["t_s"], f["topic"]))
    diag = _diff_diagnostics(base["/diagnostics"], new["/diagnostics"])
    return {"baseline": str(baseline_dir), "run": str(run_dir), "passed": not failures,
            "verdict": "PASS" if not failures else "REGRESSION", "failures": failures,
            "topics": topics, "diagnostics": diag}


def _diff_diagnostics(base: list[tuple[float, str, str]], new: list[tuple[float, str, str]]
                      ) -> dict[str, Any]:
    """/diagnostics as (name, message) sequences: equal, or the first difference."""
    a = [(n, msg) for _t, n, msg in base if n != "pivot_firmware/command_ack"]
    b = [(n, msg) for _t, n, msg in new if n != "pivot_firmware/command_ack"]
    ta = [t for t, n, _ in base if n != "pivot_firmware/command_ack"]
    tb = [t for t, n, _ in new if n != "pivot_firmware/command_ack"]
    out: dict[str, Any] = {"baseline_statuses": len(a), "replay_statuses": len(b),
                           "equal": a == b}
    if a != b:
        i = next((i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y),
                 min(len(a), len(b)))
        out["first_difference"] = {
            "index": i,
            "baseline": {"t_s": ta[i], "name": a[i][0], "message": a[i][1]} if i < len(a) else None,
            "replay": {"t_s": tb[i], "name": b[i][0], "message": b[i][1]} if i < len(b) else None,
        }
    return out

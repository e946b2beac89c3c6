"""``pivotrig faults --out DIR``: run every fault scenario (scenarios/faults/ by default)
and write one table of the firmware's answers: DIR/faults.json and DIR/faults.md, and
each run's outputs under DIR/runs/NAME/.

One row per fault event: fault, mode, wheel, detected (yes / no / "-" for a fault the
firmware cannot detect) and when, the reaction the catalogue expects, worst tracking error,
path error, heading drift, the largest pivot angle, and the verdict. A row passes when the
scenario's own expectations pass, no pivot passed 135 deg, drive was never commanded while
a wheel was known to point the wrong way, and a detectable fault was detected in time
(can_corrupt: every frame the rig corrupted out of the DBC range was rejected and counted).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pivotrig.io.fault_catalogue import KINDS
from pivotrig.io.scenario import Scenario, load_scenario
from pivotrig.run.lockstep import run_scenario

ARC_MAX_DEG = 135.0
COLUMNS = ("scenario", "fault", "mode", "wheel", "detected", "detected_at_s", "reaction",
           "tracking_error_max_deg", "steady_error_max_deg", "path_error_max_m",
           "heading_drift_max_deg", "max_abs_angle_deg", "verdict", "why")


def fault_scenarios(folder: Path) -> list[Path]:
    return sorted(p for p in folder.glob("*.yaml")
                  if any(e.kind == "fault" for e in load_scenario(p).events))


def judge(scn: Scenario, rep: dict[str, Any]) -> list[dict[str, Any]]:
    """The rows of one run from its report.json content."""
    fm = rep["metrics"].get("faults") or {"events": []}
    run = rep.get("run", {})
    counters, link = run.get("firmware_counters") or {}, run.get("link") or {}
    rows = []
    for ev in fm["events"]:
        kind = KINDS[ev["fault"]]
        why: list[str] = []
        if not rep["passed"]:
            why += [f"{e['name']}: {e['detail']}" for e in rep["expectations"] if not e["passed"]]
        max_deg = fm.get("max_abs_angle_deg")
        if max_deg is not None and max_deg > ARC_MAX_DEG:
            why.append(f"a pivot reached {max_deg:.1f} deg (> {ARC_MAX_DEG:g})")
        if fm.get("drive_while_wrong"):
            why.append(f"drive commanded while a wheel pointed wrong, "
                       f"{fm['drive_while_wrong']} samples from t={fm['t_drive_while_wrong_s']} s")
        detected: str = "-"
        at = ev.get("detected_at_s")
        if "detected" in ev:
            detected = "yes" if ev["detected"] else "no"
            if not ev["detected"]:
                why.append(f"{ev['detect']} never raised")
            elif kind.within_s is not None and ev["latency_s"] > kind.within_s + 1e-9:
                why.append(f"{ev['detect']} after {ev['latency_s']:.3f} s "
                           f"(allowed {kind.within_s:g} s)")
        elif kind.detect == "counter:can_bad_frame":
            out_of_range = int(link.get("can_frames_out_of_range", 0))
            rejected = int(counters.get("can_bad_frame", 0))
            detected = "yes" if rejected else "no"
            if rejected != out_of_range:
                why.append(f"{out_of_range} frames corrupted out of range, firmware rejected "
                           f"{rejected}")
        elif ev["fault"] == "firmware_kill" and not run.get("link", {}).get("firmware_restarts"):
            why.append("the firmware was not restarted")
        rows.append({
            "scenario": scn.name, "fault": ev["fault"], "mode": scn.firmware.mode,
            "wheel": ev["wheel"], "detected": detected, "detected_at_s": at,
            "reaction": kind.answer,
            "tracking_error_max_deg": ev.get("tracking_error_max_deg"),
            "steady_error_max_deg": ev.get("steady_error_max_deg"),
            "path_error_max_m": ev.get("path_error_max_m"),
            "heading_drift_max_deg": ev.get("heading_drift_max_deg"),
            "max_abs_angle_deg": max_deg,
            "verdict": "pass" if not why else "fail", "why": "; ".join(why)})
    return rows


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v).replace("|", "/")


def write_tables(out: Path, rows: Sequence[dict[str, Any]]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "faults.json").write_text(json.dumps({"rows": list(rows)}, indent=2) + "\n")
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(_cell(r[c]) for c in COLUMNS) + " |" for r in rows]
    passed = sum(r["verdict"] == "pass" for r in rows)
    (out / "faults.md").write_text(f"# Fault matrix: {passed} of {len(rows)} pass\n\n"
                                   + "\n".join(lines) + "\n")


def run_matrix(folder: Path, out: Path, binary: str | None = None,
               progress: bool = False) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for path in fault_scenarios(folder):
        scn = load_scenario(path)
        _, rep = run_scenario(scn, out / "runs" / path.stem, progress=progress, binary=binary)
        assert rep is not None
        rows += judge(scn, rep)
    write_tables(out, rows)
    return rows

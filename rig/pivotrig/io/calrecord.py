"""Calibrations kept on record: the offsets file (`--save offsets.yaml`, restored by
`pivotrig params load`) and the history file every calibration appends to.

Offsets file (YAML, written by `save_offsets`, checked whole by `load_offsets` before
anything is sent to a firmware)::

    pivotrig_offsets: 1            # format and version; a file without it is foreign
    robot: practice-bot
    time: '2026-12-15T11:20:00+00:00'
    firmware_version: 1.4.0
    offsets: {POT1_OFS: 12.31, POT2_OFS: -3.02, POT3_OFS: 20.5, POT4_OFS: 0.0}
    wheels:                        # the wheels this calibration measured
    - {wheel: 1, offset_counts: 12.31, sigma_counts: 0.17, noise_counts: 3.0}
    end: pivotrig_offsets          # last key: a file cut short has none

History file (CSV, one row per measured wheel, appended): time, robot, firmware_version,
wheel, offset_counts, sigma_counts, noise_counts, verdict, stored. Its plot is
report/plot.py's plot_calibration_history.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import yaml

from pivotrig.errors import RigError

FORMAT_KEY = "pivotrig_offsets"
FORMAT_VERSION = 1
END = {"end": FORMAT_KEY}
POT_PARAMS = ("POT1_OFS", "POT2_OFS", "POT3_OFS", "POT4_OFS")
OFFSET_LIMIT = 200.0  # POTk_OFS bounds in the firmware's PARAM_LIST
HISTORY_FIELDS = ("time", "robot", "firmware_version", "wheel", "offset_counts",
                  "sigma_counts", "noise_counts", "verdict", "stored")
_KEYS = {FORMAT_KEY, "robot", "time", "firmware_version", "offsets", "wheels", "end"}
_WHEEL_KEYS = {"wheel", "offset_counts", "sigma_counts", "noise_counts"}


class OffsetsFileError(RigError):
    """An offsets or history file that is not what it should be (names file and key)."""


def default_history_file() -> Path:
    """$XDG_DATA_HOME/pivotrig/calibration_history.csv (~/.local/share by default)."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "pivotrig" / "calibration_history.csv"


def now_iso() -> str:
    return datetime.now(timezone.utc).replace(microsecond=0).isoformat()


@dataclass
class Measured:
    """One wheel of one calibration, as kept on record."""

    wheel: int
    offset_counts: float
    sigma_counts: float
    noise_counts: float
    verdict: str = "ok"
    stored: bool = True


@dataclass
class OffsetsRecord:
    robot: str
    time: str
    firmware_version: str
    offsets: dict[str, float]  # POT1_OFS..POT4_OFS as stored
    wheels: list[Measured]


def save_offsets(path: Path, rec: OffsetsRecord) -> None:
    """Write the offsets file atomically (a temp file renamed over path)."""
    doc: dict[str, Any] = {
        FORMAT_KEY: FORMAT_VERSION, "robot": rec.robot, "time": rec.time,
        "firmware_version": rec.firmware_version,
        "offsets": {k: round(float(rec.offsets[k]), 4) for k in POT_PARAMS},
        "wheels": [{"wheel": w.wheel, "offset_counts": round(w.offset_counts, 4),
                    "sigma_counts": round(w.sigma_counts, 4),
                    "noise_counts": round(w.noise_counts, 4)} for w in rec.wheels],
        **END,
    }
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
        os.replace(tmp, path)
    except OSError as e:
        raise OffsetsFileError(f"{path}: cannot write the offsets file: {e}") from None


def _number(path: Path, key: str, v: Any, limit: float | None = None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise OffsetsFileError(f"{path}: {key}: expected a number, got {v!r}")
    if limit is not None and abs(v) > limit:
        raise OffsetsFileError(f"{path}: {key}: {v} is outside +-{limit:g} counts")
    return float(v)


def load_offsets(path: Path) -> OffsetsRecord:
    """Read and check an offsets file whole; OffsetsFileError names the file, the key and
    what was wrong (foreign file, cut short, bad value)."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeError) as e:
        raise OffsetsFileError(f"{path}: cannot read the offsets file: {e}") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise OffsetsFileError(f"{path}: not valid YAML (cut short?): "
                               f"{str(e).splitlines()[0]}") from None
    if not isinstance(doc, dict) or FORMAT_KEY not in doc:
        raise OffsetsFileError(f"{path}: not a pivotrig offsets file (no '{FORMAT_KEY}' key; "
                               "write one with `pivotrig calibrate --save FILE`)")
    if doc[FORMAT_KEY] != FORMAT_VERSION:
        raise OffsetsFileError(f"{path}: {FORMAT_KEY}: version {doc[FORMAT_KEY]!r}, this rig "
                               f"reads version {FORMAT_VERSION}")
    if list(doc)[-1] != "end" or doc.get("end") != FORMAT_KEY:
        raise OffsetsFileError(f"{path}: the file is cut short (its last key must be "
                               f"'end: {FORMAT_KEY}')")
    unknown = sorted(set(doc) - _KEYS)
    if unknown:
        raise OffsetsFileError(f"{path}: unknown key(s) {', '.join(map(str, unknown))}")
    missing = sorted(_KEYS - set(doc))
    if missing:
        raise OffsetsFileError(f"{path}: missing key(s) {', '.join(missing)}")
    offs = doc["offsets"]
    if not isinstance(offs, dict) or sorted(offs) != sorted(POT_PARAMS):
        got = sorted(offs) if isinstance(offs, dict) else offs
        raise OffsetsFileError(f"{path}: offsets: expected {', '.join(POT_PARAMS)}, got {got!r}")
    offsets = {k: _number(path, f"offsets.{k}", offs[k], OFFSET_LIMIT) for k in POT_PARAMS}
    wheels = []
    if not isinstance(doc["wheels"], list):
        raise OffsetsFileError(f"{path}: wheels: expected a list, got {doc['wheels']!r}")
    for i, w in enumerate(doc["wheels"]):
        where = f"wheels[{i}]"
        if not isinstance(w, dict) or set(w) != _WHEEL_KEYS:
            raise OffsetsFileError(f"{path}: {where}: expected keys "
                                   f"{', '.join(sorted(_WHEEL_KEYS))}, got {w!r}")
        if w["wheel"] not in (1, 2, 3, 4) or isinstance(w["wheel"], bool):
            raise OffsetsFileError(f"{path}: {where}.wheel: must be 1..4, got {w['wheel']!r}")
        wheels.append(Measured(int(w["wheel"]),
                               _number(path, f"{where}.offset_counts", w["offset_counts"],
                                       OFFSET_LIMIT),
                               _number(path, f"{where}.sigma_counts", w["sigma_counts"]),
                               _number(path, f"{where}.noise_counts", w["noise_counts"])))
    for key in ("robot", "time", "firmware_version"):
        if not isinstance(doc[key], str):
            raise OffsetsFileError(f"{path}: {key}: expected a string, got {doc[key]!r}")
    return OffsetsRecord(doc["robot"], doc["time"], doc["firmware_version"], offsets, wheels)


# ------------------------------------------------------------------ history


def append_history(path: Path, robot: str, time: str, firmware_version: str,
                   wheels: list[Measured]) -> None:
    """Append one row per measured wheel (the header first if the file is new)."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        new = not path.exists() or path.stat().st_size == 0
        with path.open("a", newline="") as f:
            wr = csv.writer(f)
            if new:
                wr.writerow(HISTORY_FIELDS)
            for w in wheels:
                wr.writerow([time, robot, firmware_version, w.wheel, f"{w.offset_counts:.4f}",
                             f"{w.sigma_counts:.4f}", f"{w.noise_counts:.4f}", w.verdict,
                             int(w.stored)])
    except OSError as e:
        raise OffsetsFileError(f"{path}: cannot append to the calibration history: {e}") from None


@dataclass
class HistoryRow:
    time: str
    robot: str
    firmware_version: str
    m: Measured


def read_history(path: Path, robot: str | None = None) -> list[HistoryRow]:
    """Rows of the history file in file order (of one robot if named)."""
    path = Path(path)
    if not path.exists():
        return []
    rows: list[HistoryRow] = []
    try:
        with path.open(newline="") as f:
            rd = csv.DictReader(f)
            if tuple(rd.fieldnames or ()) != HISTORY_FIELDS:
                raise OffsetsFileError(f"{path}: not a pivotrig calibration history (header "
                                       f"{rd.fieldnames!r}, expected {','.join(HISTORY_FIELDS)})")
            for n, r in enumerate(rd, start=2):
                try:
                    m = Measured(int(r["wheel"]), float(r["offset_counts"]),
                                 float(r["sigma_counts"]), float(r["noise_counts"]),
                                 r["verdict"], r["stored"] == "1")
                except (TypeError, ValueError):
                    raise OffsetsFileError(f"{path}: line {n}: bad row {r!r}") from None
                if robot is None or r["robot"] == robot:
                    rows.append(HistoryRow(r["time"], r["robot"], r["firmware_version"], m))
    except OSError as e:
        raise OffsetsFileError(f"{path}: cannot read the calibration history: {e}") from None
    return rows


def last_stored(rows: list[HistoryRow]) -> dict[int, HistoryRow]:
    """The last stored row of each wheel."""
    out: dict[int, HistoryRow] = {}
    for r in rows:
        if r.m.stored:
            out[r.m.wheel] = r
    return out


def format_history(rows: list[HistoryRow]) -> str:
    head = "time                       robot            fw       wheel  offset   sigma  noise"
    lines = [head + "  verdict       stored"]
    for r in rows:
        m = r.m
        lines.append(f"{r.time:<26} {r.robot[:16]:<16} {r.firmware_version[:8]:<8} {m.wheel:>3}  "
                     f"{m.offset_counts:+7.2f}  {m.sigma_counts:5.2f}  {m.noise_counts:5.2f}  "
                     f"{m.verdict[:12]:<12}  {'yes' if m.stored else 'no'}")
    if not rows:
        lines.append("(no calibrations on record)")
    return "\n".join(lines)

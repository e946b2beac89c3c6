"""What CI needs from the suite: shards of it, and one table of its JUnit results.

**Shards.** ``pytest --pivotrig-shard K/N`` (``make test SHARD=K/N``) runs the K-th of N
shards. The split is pytest-split's ``least_duration`` algorithm (longest first, each to
the least loaded shard) over the durations pytest-split stored (``make durations``:
``--store-durations`` into the committed ``.test_durations``). One thing is added: the
items marked ``realtime`` are one unit, whose duration is the sum of theirs, so the whole
real-time group lands on one shard (real-time items must not share a host with other
real-time items; there they run alone, one at a time, after the xdist part). That unit
must stay below the 1.25 x total/N bound for N up to 4 (31 % of the suite): what needs
no wall clock is proven in lockstep (the calibration: tests/run/test_calibrate_lockstep.py),
keeping the real-time group near 26 % of the suite. Every other item, the C unit
tests and the fuzzers included (``tests/firmware``), is a unit of its own. Items without
a stored duration count the mean of the stored ones, as in pytest-split. The plan is made
over every collected item before ``-m`` filters them, so the xdist run (``-m "not
realtime"``) and the real-time run of one shard agree on it.

**Summary.** ``python -m pivotrig.ci summary FILE.xml… [--merged OUT.xml]`` merges the
shards' JUnit files with junitparser and prints a Markdown table (item, verdict, key
figures) for a CI job summary; the figures are the properties the pivotrig items record
(:func:`item_figures`).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

REALTIME_GROUP = "pivotrig::realtime-group"  # the id of the real-time unit in a plan


class _HasNodeid(Protocol):
    nodeid: str


@dataclass(frozen=True)
class Unit:
    """What a plan places on one shard: one item, or the whole real-time group."""

    nodeid: str
    members: tuple[str, ...]

    def __repr__(self) -> str:  # pytest-split orders ties by str(): keep it the id
        return self.nodeid


def parse_shard(text: str) -> tuple[int, int]:
    """'K/N' -> (K, N), 1 <= K <= N; ValueError naming the text otherwise."""
    k_s, sep, n_s = text.partition("/")
    try:
        k, n = int(k_s), int(n_s)
    except ValueError:
        k = n = 0
    if not sep or n < 1 or not 1 <= k <= n:
        raise ValueError(f"shard {text!r}: expected K/N with 1 <= K <= N (e.g. 2/3)")
    return k, n


def load_durations(path: Path) -> dict[str, float]:
    """The durations file pytest-split writes (nodeid -> seconds); {} when absent.
    ValueError (not JSON) or TypeError (not an object of numbers) name the file."""
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return {}
    except ValueError as e:
        raise ValueError(f"{path}: not a pytest-split durations file: {e}") from None
    if isinstance(data, list):  # pytest-split's older list-of-pairs form
        data = dict(data)
    if not isinstance(data, dict):
        raise TypeError(f"{path}: expected a JSON object of nodeid -> seconds")
    try:
        return {str(k): float(v) for k, v in data.items()}
    except (TypeError, ValueError):
        raise TypeError(f"{path}: a duration that is not a number of seconds") from None


def units_of(items: Iterable[tuple[str, bool]]) -> list[Unit]:
    """(nodeid, is_realtime) pairs in collection order -> units: each non-real-time item
    alone, all the real-time items together at the place of the first."""
    units: list[Unit] = []
    group: list[str] = []
    at = -1  # where the real-time unit goes
    for nodeid, realtime in items:
        if realtime:
            if not group:
                at = len(units)
            group.append(nodeid)
        else:
            units.append(Unit(nodeid, (nodeid,)))
    if group:
        units.insert(at, Unit(REALTIME_GROUP, tuple(group)))
    return units


def unit_durations(units: Sequence[Unit], durations: Mapping[str, float]) -> dict[str, float]:
    """Seconds per unit: an item's stored duration, else the mean of the stored ones
    among these items (pytest-split's rule); the group's is the sum of its items'."""
    ids = [m for u in units for m in u.members]
    known = [durations[i] for i in ids if i in durations]
    mean = sum(known) / len(known) if known else 1.0
    return {u.nodeid: sum(durations.get(m, mean) for m in u.members) for u in units}


def plan(units: Sequence[Unit], durations: Mapping[str, float], n: int
         ) -> list[tuple[list[Unit], float]]:
    """N shards of the units (each once), with their estimated seconds, by pytest-split's
    least_duration algorithm."""
    from pytest_split.algorithms import Algorithms  # a test-only package: when planning

    groups = Algorithms.least_duration.value(n, list(units), unit_durations(units, durations))
    return [(list(g.selected), float(g.duration)) for g in groups]


def shard_items(items: Sequence[_HasNodeid], realtime: Sequence[bool],
                durations: Mapping[str, float], k: int, n: int) -> set[str]:
    """The nodeids of the items that shard K of N runs."""
    units = units_of(zip((it.nodeid for it in items), realtime, strict=True))
    chosen, _secs = plan(units, durations, n)[k - 1]
    return {m for u in chosen for m in u.members}


# --------------------------------------------------------------------------- figures

FIGURES = ("tracking_rms_deg", "settle_s", "max_abs_angle_deg", "filter_rms_deg",
           "first_divergence_s", "worst_deviation")
"""The properties a scenario or session item records in the JUnit XML (with the paths
``bag``, ``plot``, ``report``); a figure the run did not produce is left out."""


def _worst(values: Iterable[Any]) -> float | None:
    vals = [float(v) for v in values if isinstance(v, (int, float)) and math.isfinite(v)]
    return max(vals) if vals else None


def item_figures(out: Path) -> dict[str, float]:
    """The key figures of a run folder (its report.json, and compare.json after a replay
    with a baseline), worst wheel of each: tracking RMS (truth - setpoint, steady
    samples), slowest settle, max |true angle|, firmware filter RMS (estimate - truth);
    for a comparison the first divergence (s; absent when none) and the worst deviation
    as a multiple of its tolerance."""
    figs: dict[str, float | None] = {}
    try:
        metrics = json.loads((out / "report.json").read_text()).get("metrics", {})
    except (OSError, ValueError):
        metrics = {}
    wheels = metrics.get("wheels", [])
    filt = metrics.get("filter", {}).get("wheels", [])
    figs["tracking_rms_deg"] = _worst(w.get("tracking_rms_deg") for w in filt)
    figs["settle_s"] = _worst(s.get("settle_s") for w in wheels for s in w.get("steps", []))
    figs["max_abs_angle_deg"] = _worst(w.get("max_abs_angle_deg") for w in wheels)
    figs["filter_rms_deg"] = _worst(w.get("fw_estimate_error_rms_deg") for w in filt)
    try:
        cmp = json.loads((out / "compare.json").read_text())
    except (OSError, ValueError):
        cmp = None
    if cmp is not None:
        figs["first_divergence_s"] = min((f["t_s"] for f in cmp.get("failures", [])
                                          if f.get("t_s") is not None), default=None)
        figs["worst_deviation"] = _worst(
            ch["max_dev"] / ch["tolerance"] for t in cmp.get("topics", [])
            for ch in t.get("channels", []) if ch.get("tolerance"))
    return {k: round(v, 6) for k, v in figs.items() if v is not None}


# --------------------------------------------------------------------------- summary


@dataclass
class Row:
    item: str
    verdict: str
    properties: dict[str, str]
    message: str


def merge_junit(files: Sequence[Path], merged: Path | None = None) -> list[Row]:
    """The shards' JUnit files merged (junitparser), one row per test case."""
    # a test-only package (CI's summary job installs it alone): when merging
    from junitparser import Error, Failure, JUnitXml, Properties, Property, Skipped

    if not files:
        raise ValueError("no JUnit files given")
    xml = JUnitXml()
    for f in files:
        try:
            xml += JUnitXml.fromfile(str(f))
        except (OSError, ValueError, SyntaxError) as e:  # lxml/etree parse errors
            raise ValueError(f"{f}: not a JUnit XML file: {e}") from None
    if merged is not None:
        merged.parent.mkdir(parents=True, exist_ok=True)
        xml.write(str(merged))
    rows: list[Row] = []
    for suite in xml:
        for case in suite:
            verdict, message = "passed", ""
            for r in case.result:
                if isinstance(r, (Failure, Error)):
                    verdict = "failed" if isinstance(r, Failure) else "error"
                    message = r.text or r.message or ""  # text: the whole report
                    break
                if isinstance(r, Skipped):
                    verdict = "skipped"
            props = {p.name: p.value for ps in case.iterchildren(Properties)
                     for p in ps.iterchildren(Property)}
            name = f"{case.classname}::{case.name}" if case.classname else case.name
            rows.append(Row(name, verdict, props, message))
    return rows


_MARK = {"passed": "✅ pass", "failed": "❌ FAIL", "error": "💥 error", "skipped": "⏭ skip"}
_HEAD = {"tracking_rms_deg": "tracking RMS °", "settle_s": "settle s",
         "max_abs_angle_deg": "max \\|angle\\| °", "filter_rms_deg": "filter RMS °",
         "first_divergence_s": "first divergence s", "worst_deviation": "worst dev ×tol"}


def summary_markdown(rows: Sequence[Row], all_items: bool = False) -> str:
    """A job-summary table: every pivotrig item (those with figures) and every item that
    did not pass; all_items lists the rest too. Counts first."""
    counts: dict[str, int] = {}
    for r in rows:
        counts[r.verdict] = counts.get(r.verdict, 0) + 1
    lines = ["## pivotrig suite", "",
             ", ".join(f"{counts[v]} {v}" for v in ("passed", "failed", "error", "skipped")
                       if v in counts), ""]
    shown = [r for r in rows
             if all_items or r.verdict in ("failed", "error") or any(k in r.properties
                                                                     for k in FIGURES)]
    shown.sort(key=lambda r: (r.verdict == "passed", r.item))
    lines.append("| item | verdict | " + " | ".join(_HEAD[k] for k in FIGURES) + " |")
    lines.append("|---|---|" + "---:|" * len(FIGURES))
    for r in shown:
        cells = [r.properties.get(k, "") for k in FIGURES]
        lines.append(f"| `{r.item}` | {_MARK.get(r.verdict, r.verdict)} | "
                     + " | ".join(cells) + " |")
    bad = [r for r in rows if r.verdict in ("failed", "error")]
    if bad:
        lines += ["", "### Failures", ""]
        for r in bad:
            lines.append(f"**`{r.item}`**")
            lines.append("```")
            lines.append(r.message.strip()[:4000])
            lines.append("```")
    return "\n".join(lines) + "\n"


def failed_outputs(rows: Sequence[Row]) -> dict[str, Path]:
    """item -> its output folder (the parent of its recorded bag), for the items that
    failed and recorded one."""
    return {r.item: Path(r.properties["bag"]).parent for r in rows
            if r.verdict in ("failed", "error") and r.properties.get("bag")}


def _copy_outputs(found: Mapping[str, Path], dest: Path) -> None:
    for item, folder in found.items():
        if not folder.is_dir():
            print(f"pivotrig.ci: {item}: {folder} is missing", file=sys.stderr)
            continue
        target = dest / re.sub(r"[^A-Za-z0-9_.-]+", "_", item)
        shutil.copytree(folder, target, dirs_exist_ok=True)
        print(f"{item}: {folder} -> {target}")


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pivotrig.ci", description=__doc__.split(
        "\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("summary", help="merge JUnit files, print a Markdown summary table")
    s.add_argument("files", nargs="+", type=Path)
    s.add_argument("--merged", type=Path, help="write the merged JUnit XML here")
    s.add_argument("--all", action="store_true", help="list every item, not only the "
                   "pivotrig items and the failures")
    s.add_argument("--output", type=Path, help="append the table here (e.g. "
                   "$GITHUB_STEP_SUMMARY) instead of printing it")
    f = sub.add_parser("failed-outputs", help="the output folders (bag, report.png, "
                       "report.html) of the failed items named in JUnit files")
    f.add_argument("files", nargs="+", type=Path)
    f.add_argument("--copy-to", type=Path, help="copy each folder into DIR/ITEM/")
    args = p.parse_args(argv)
    try:
        rows = merge_junit(args.files, getattr(args, "merged", None))
    except ValueError as e:
        print(f"pivotrig.ci: {e}", file=sys.stderr)
        return 2
    if args.cmd == "failed-outputs":
        found = failed_outputs(rows)
        if args.copy_to:
            _copy_outputs(found, args.copy_to)
        else:
            for item, folder in found.items():
                print(f"{item}\t{folder}")
        return 0
    text = summary_markdown(rows, args.all)
    if args.output:
        with args.output.open("a") as f:
            f.write(text)
    else:
        sys.stdout.write(text)
    return 0  # the shards' own jobs fail on a failed item; this one reports


if __name__ == "__main__":
    sys.exit(main())

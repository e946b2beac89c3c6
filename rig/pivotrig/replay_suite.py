"""A session library at scale: ``pivotrig replay-suite`` replays every session with a baseline.

``pivotrig replay-suite SESSIONS_DIR --baselines DIR --out OUT [-n auto] [--shard K/N]``:

- **Sessions** are the entries of SESSIONS_DIR that ``pivotrig replay`` reads: a rosbag2
  folder, a rig run folder, a ROS 1 ``.bag``, a MAVLink ``.tlog`` (hidden entries and
  ``*.baseline`` folders are not sessions). A session NAME's baseline is the run folder
  ``DIR/NAME.baseline/`` (the shipped layout, scenarios/sessions/) or ``DIR/NAME/``; a
  session without one is listed as skipped.
- **Each** is replayed with :func:`pivotrig.replay.replay` against its baseline into
  ``OUT/sessions/NAME/`` (what ``pivotrig replay --baseline`` writes), plus a thumbnail
  ``thumb.png`` of its comparison figure (or of its report figure when the comparison
  drew none). A session's verdict is ``pass`` (no regression from the baseline and its
  expectations hold), ``fail``, or ``error`` (the replay could not run; the message says
  why). One broken session does not stop the others.
- **OUT/summary.json**: one row per session, by name (verdict, the comparison's verdict,
  worst deviation as a multiple of its tolerance, first divergence, the first failures,
  paths relative to OUT), the skipped sessions, counts, wall time and sessions per minute.
  **OUT/index.html**: the same as one table, sortable by any column (click its head), a
  thumbnail linking to each session's report.html (its comparison).
- ``-n N|auto``: N worker processes (auto: one per CPU this process may use); the rows
  do not depend on it (lockstep replays are deterministic, rows are sorted by name).
- ``--shard K/N``: only the K-th of N shards. The split is deterministic and balanced by
  the baselines' durations: longest first, each to the least loaded shard (ties: the
  lower shard; equal durations: by name), so the N shards together hold every session
  once, whichever machine computes the plan.
- ``pivotrig replay-suite --merge OUT1 OUT2 ... --out OUT``: one summary and index of the
  shards' outputs; their session folders are copied (hard-linked where possible) into
  OUT/sessions/, so the merged folder is what an unsharded run writes (the shard, wall
  time and speed aside). A session in two shards' outputs is an error naming both.

Exit status (the CLI): 0 when every session passes, 1 when any fails or errs.
"""

from __future__ import annotations

import html
import json
import os
import shutil
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import yaml

from pivotrig.ci import item_figures, parse_shard
from pivotrig.errors import RigError
from pivotrig.report.outputs import atomic_dir, write_json

SUMMARY = "summary.json"
INDEX = "index.html"
SESSIONS = "sessions"  # OUT/sessions/NAME: one replay's folder
THUMB = "thumb.png"
THUMB_WIDTH = 240  # px, the longer side
FAILURES_KEPT = 3  # per row in summary.json (compare.json has them all)
_SESSION_SUFFIXES = (".tlog", ".bag")


@dataclass(frozen=True)
class Entry:
    """One session of the library and the baseline it replays against."""

    name: str
    session: Path
    baseline: Path
    duration_s: float  # the baseline bag's: what the shard plan weighs


def _is_run_dir(d: Path) -> bool:
    return (d / "bag" / "metadata.yaml").is_file()


def _session_name(p: Path) -> str | None:
    """NAME of a session entry, None when p is not one."""
    if p.name.startswith(".") or p.name.endswith(".baseline"):
        return None
    if p.is_file():
        return p.stem if p.suffix in _SESSION_SUFFIXES else None
    if p.is_dir() and ((p / "metadata.yaml").is_file() or _is_run_dir(p)):
        return p.name
    return None


def _baseline_seconds(base: Path) -> float:
    try:
        info = yaml.safe_load((base / "bag" / "metadata.yaml").read_text())
        return float(info["rosbag2_bagfile_information"]["duration"]["nanoseconds"]) * 1e-9
    except (OSError, ValueError, TypeError, KeyError, yaml.YAMLError) as e:
        raise RigError(f"{base / 'bag' / 'metadata.yaml'}: baseline bag without a duration: "
                       f"{e}") from None


def find_sessions(sessions_dir: str | Path, baselines_dir: str | Path
                  ) -> tuple[list[Entry], list[dict[str, str]]]:
    """(sessions with a baseline, by name; skipped sessions {name, session, reason})."""
    sdir, bdir = Path(sessions_dir), Path(baselines_dir)
    for what, d in (("SESSIONS_DIR", sdir), ("--baselines", bdir)):
        if not d.is_dir():
            raise RigError(f"replay-suite: {what} {d}: no such folder")
    entries: list[Entry] = []
    skipped: list[dict[str, str]] = []
    seen: dict[str, Path] = {}
    for p in sorted(sdir.iterdir()):
        name = _session_name(p)
        if name is None:
            continue
        if name in seen:
            raise RigError(f"replay-suite: two sessions named {name!r}: {seen[name]} and {p}")
        seen[name] = p
        cands = [bdir / f"{name}.baseline"] + ([bdir / name] if bdir.resolve() !=
                                                sdir.resolve() else [])
        base = next((c for c in cands if _is_run_dir(c)), None)
        if base is None:
            skipped.append({"name": name, "session": str(p),
                            "reason": f"no baseline run folder ({' or '.join(map(str, cands))})"})
            continue
        entries.append(Entry(name, p, base, round(_baseline_seconds(base), 3)))
    return entries, skipped


def plan_shards(entries: Sequence[Entry], n: int) -> list[list[Entry]]:
    """N shards of the entries, each once: longest first to the least loaded shard."""
    loads = [0.0] * n
    shards: list[list[Entry]] = [[] for _ in range(n)]
    for e in sorted(entries, key=lambda e: (-e.duration_s, e.name)):
        i = min(range(n), key=lambda j: (loads[j], j))
        shards[i].append(e)
        loads[i] += e.duration_s
    return [sorted(s, key=lambda e: e.name) for s in shards]


def workers_arg(text: str | int | None) -> int:
    """-n: a count >= 1, or auto (the CPUs this process may run on)."""
    if text is None:
        return 1
    if text == "auto":
        return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                   else os.cpu_count() or 1)
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise RigError(f"-n {text}: expected a number of processes >= 1 or auto")
    return n


# --------------------------------------------------------------------------- one session


def _thumbnail(folder: Path) -> str | None:
    """thumb.png of compare.png (else report.png); its name, None when neither exists."""
    src = next((folder / f for f in ("compare.png", "report.png") if (folder / f).is_file()),
               None)
    if src is None:
        return None
    from PIL import Image  # Pillow, a matplotlib dependency: only when there is a figure

    with Image.open(src) as im:
        im.thumbnail((THUMB_WIDTH, THUMB_WIDTH))
        im.save(folder / THUMB, optimize=True)
    return THUMB


def replay_entry(entry: Entry, out_dir: str | Path, binary: str | None = None
                 ) -> dict[str, Any]:
    """Replay one session against its baseline into out_dir/sessions/NAME; its row."""
    from pivotrig.replay import ReplayOptions, replay  # in the worker process

    rel = f"{SESSIONS}/{entry.name}"
    folder = Path(out_dir) / rel
    row: dict[str, Any] = {"name": entry.name, "session": str(entry.session),
                           "baseline": str(entry.baseline), "duration_s": entry.duration_s,
                           "dir": rel}
    t0 = time.perf_counter()
    try:
        res = replay(entry.session, folder, ReplayOptions(baseline=entry.baseline, binary=binary))
    except Exception as e:
        kind = "" if isinstance(e, RigError) else f"{type(e).__name__}: "
        row.update(verdict="error", error=f"{kind}{e}",
                   wall_s=round(time.perf_counter() - t0, 3))
        return row
    cmp = res.comparison or {}
    figs = item_figures(folder)
    regression = res.regression
    expectations = bool(res.report.get("passed"))
    row.update(
        verdict="pass" if expectations and not regression else "fail",
        comparison=cmp.get("verdict"), expectations_passed=expectations,
        worst_deviation=figs.get("worst_deviation"),
        first_divergence_s=figs.get("first_divergence_s"),
        failures=[f["detail"] for f in cmp.get("failures", [])[:FAILURES_KEPT]],
        failed_expectations=[x.get("name") for x in res.report.get("expectations", [])
                             if not x.get("passed")],
        report=f"{rel}/report.html", thumb=None, wall_s=round(time.perf_counter() - t0, 3))
    thumb = _thumbnail(folder)
    row["thumb"] = f"{rel}/{thumb}" if thumb else None
    return row


def _replay_job(job: tuple[Entry, str, str | None]) -> dict[str, Any]:
    return replay_entry(*job)


# --------------------------------------------------------------------------- the suite


def _counts(rows: Sequence[dict[str, Any]]) -> dict[str, int]:
    return {v: sum(1 for r in rows if r["verdict"] == v) for v in ("pass", "fail", "error")}


def _summary(rows: list[dict[str, Any]], skipped: list[dict[str, str]], wall_s: float,
             **extra: Any) -> dict[str, Any]:
    rows = sorted(rows, key=lambda r: r["name"])
    counts = _counts(rows)
    return {"passed": counts["fail"] == 0 and counts["error"] == 0, "counts": counts,
            "sessions": rows, "skipped": sorted(skipped, key=lambda s: s["name"]),
            "wall_s": round(wall_s, 3),
            "sessions_per_min": round(60.0 * len(rows) / wall_s, 2) if wall_s > 0 else None,
            **extra}


def run_suite(sessions_dir: str | Path, baselines_dir: str | Path, out_dir: str | Path,
              workers: int = 1, shard: str | None = None,
              binary: str | None = None) -> dict[str, Any]:
    """Replay the library (or its shard) into out_dir; the summary (also summary.json)."""
    t0 = time.perf_counter()
    entries, skipped = find_sessions(sessions_dir, baselines_dir)
    shard_info: dict[str, Any] = {"shard": None}
    if shard is not None:
        try:
            k, n = parse_shard(shard)
        except ValueError as e:
            raise RigError(f"--shard: {e}") from None
        names = {e.name for e in entries}
        entries = plan_shards(entries, n)[k - 1]
        mine = {e.name for e in entries}
        # a skipped session is listed by the shard a baseline would put it on: the first
        skipped = skipped if k == 1 else []
        shard_info = {"shard": f"{k}/{n}", "shard_of": len(names), "shard_sessions": len(mine)}
    out = Path(out_dir)
    with atomic_dir(out, "suite") as stage:
        (stage / SESSIONS).mkdir()
        jobs = [(e, str(stage), binary) for e in entries]
        if workers > 1 and len(jobs) > 1:
            # spawn: a fresh interpreter per worker, no inherited threads or sockets
            with ProcessPoolExecutor(min(workers, len(jobs)),
                                     mp_context=get_context("spawn")) as pool:
                rows = list(pool.map(_replay_job, jobs))
        else:
            rows = [_replay_job(j) for j in jobs]
        summary = _summary(rows, skipped, time.perf_counter() - t0, workers=workers,
                           sessions_dir=str(sessions_dir), baselines_dir=str(baselines_dir),
                           **shard_info)
        _write(stage, summary)
    return summary


def _write(folder: Path, summary: dict[str, Any]) -> None:
    write_json(folder / SUMMARY, summary)
    (folder / INDEX).write_text(index_html(summary), encoding="utf-8")


def _load_summary(d: Path) -> dict[str, Any]:
    try:
        s = json.loads((d / SUMMARY).read_text())
    except FileNotFoundError:
        raise RigError(f"--merge {d}: no {SUMMARY} (not a replay-suite output)") from None
    except ValueError as e:
        raise RigError(f"--merge {d / SUMMARY}: not JSON: {e}") from None
    if not isinstance(s, dict) or not isinstance(s.get("sessions"), list):
        raise RigError(f"--merge {d / SUMMARY}: no sessions list (not a replay-suite summary)")
    return s


def _link_tree(src: Path, dst: Path) -> None:
    def link(a: str, b: str) -> None:
        try:
            os.link(a, b)
        except OSError:
            shutil.copy2(a, b)

    shutil.copytree(src, dst, copy_function=link)


def merge(dirs: Sequence[str | Path], out_dir: str | Path) -> dict[str, Any]:
    """One summary and index of several shards' outputs in out_dir (see the docstring)."""
    if not dirs:
        raise RigError("--merge: name the shards' output folders")
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    skipped: list[dict[str, str]] = []
    where: dict[str, Path] = {}
    wall = 0.0
    summaries = [(Path(d), _load_summary(Path(d))) for d in dirs]
    keys = {"sessions_dir", "baselines_dir"}
    first = summaries[0][1]
    extra = {k: first.get(k) for k in keys}
    with atomic_dir(out_dir, "merge") as stage:
        (stage / SESSIONS).mkdir()
        for d, s in summaries:
            for k in keys:
                if s.get(k) != extra[k]:
                    raise RigError(f"--merge {d}: {k} {s.get(k)!r} differs from "
                                   f"{summaries[0][0]}'s {extra[k]!r}")
            for r in s["sessions"]:
                name = r["name"]
                if name in where:
                    raise RigError(f"--merge: session {name!r} is in both {where[name]} and {d}")
                where[name] = d
                src = d / r["dir"]
                if src.is_dir():
                    _link_tree(src, stage / r["dir"])
                rows.append(r)
            skipped += [x for x in s.get("skipped", []) if x not in skipped]
            wall = max(wall, float(s.get("wall_s") or 0.0))
        shards = [s.get("shard") for _d, s in summaries]
        summary = _summary(rows, skipped, wall, workers=first.get("workers"), **extra,
                           shard=None, merged=[str(d) for d, _s in summaries],
                           merged_shards=shards, merge_s=round(time.perf_counter() - t0, 3))
        _write(stage, summary)
    return summary


# --------------------------------------------------------------------------- index.html

_STYLE = ("body{font-family:sans-serif;margin:1.5em}table{border-collapse:collapse}"
          "td,th{border:1px solid #bbb;padding:3px 8px;text-align:right;vertical-align:middle}"
          "th{cursor:pointer;background:#eee}th:after{content:' \\2195';color:#999}"
          "td.l,th.l{text-align:left}.pass{background:#dfd}.fail{background:#fdd}"
          ".error{background:#fc9}img{display:block}")
# click a head: sort by its column (numbers by data-v), click again: the other way
_SCRIPT = """
document.querySelectorAll('th').forEach(function (th, col) {
  th.addEventListener('click', function () {
    var body = th.closest('table').tBodies[0], rows = Array.from(body.rows);
    var dir = th.dataset.dir === 'asc' ? -1 : 1;
    th.dataset.dir = dir === 1 ? 'asc' : 'desc';
    rows.sort(function (a, b) {
      var x = a.cells[col].dataset.v, y = b.cells[col].dataset.v;
      var nx = parseFloat(x), ny = parseFloat(y);
      if (!isNaN(nx) && !isNaN(ny)) return dir * (nx - ny);
      return dir * x.localeCompare(y);
    });
    rows.forEach(function (r) { body.appendChild(r); });
  });
});
"""


def _num(v: Any, fmt: str) -> tuple[str, str]:
    """(sort key, text) of a figure; none sorts last going up."""
    if v is None:
        return "1e308", "—"
    return repr(float(v)), format(float(v), fmt)


def index_html(summary: dict[str, Any]) -> str:
    """The sortable table of a suite's sessions (see the module docstring)."""
    e = html.escape
    c = summary["counts"]
    title = (f"replay-suite: {c['pass']} pass, {c['fail']} fail, {c['error']} error"
             + (f" (shard {summary['shard']})" if summary.get("shard") else ""))
    head = ("<tr><th class='l'>session</th><th class='l'>verdict</th>"
            "<th>worst deviation (× tol)</th><th>first divergence (s)</th><th>length (s)</th>"
            "<th class='l'>first failure</th><th class='l'>comparison</th></tr>")
    body = []
    for r in summary["sessions"]:
        verdict = r["verdict"]
        wdev_k, wdev = _num(r.get("worst_deviation"), ".3g")
        div_k, div = _num(r.get("first_divergence_s"), ".3f")
        len_k, length = _num(r.get("duration_s"), ".1f")
        first = r.get("error") or next(iter(r.get("failures") or []), "") or ", ".join(
            f"expectation {x}" for x in r.get("failed_expectations") or [])
        report = r.get("report")
        name = (f"<a href='{e(report)}'>{e(r['name'])}</a>" if report else e(r["name"]))
        thumb = (f"<a href='{e(report or r['thumb'])}'><img src='{e(r['thumb'])}' "
                 f"alt='{e(r['name'])}: comparison'></a>" if r.get("thumb") else "")
        body.append(
            f"<tr><td class='l' data-v='{e(r['name'])}'>{name}</td>"
            f"<td class='l {verdict}' data-v='{e(verdict)}'>{e(verdict)}</td>"
            f"<td data-v='{wdev_k}'>{wdev}</td><td data-v='{div_k}'>{div}</td>"
            f"<td data-v='{len_k}'>{length}</td>"
            f"<td class='l' data-v='{e(first)}'>{e(first)}</td>"
            f"<td class='l' data-v='{e(r['name'])}'>{thumb}</td></tr>")
    skipped = "".join(f"<li>{e(s['name'])}: {e(s['reason'])}</li>"
                      for s in summary.get("skipped", []))
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>{e(title)}</title>"
            f"<style>{_STYLE}</style></head><body><h1>{e(title)}</h1>"
            f"<p>{len(summary['sessions'])} sessions in {summary['wall_s']:.1f} s"
            + (f" ({summary['sessions_per_min']:g} per minute)"
               if summary.get("sessions_per_min") else "")
            + "; click a column's head to sort by it.</p>"
            f"<table><thead>{head}</thead><tbody>{''.join(body)}</tbody></table>"
            + (f"<h2>Skipped (no baseline)</h2><ul>{skipped}</ul>" if skipped else "")
            + f"<script>{_SCRIPT}</script></body></html>\n")

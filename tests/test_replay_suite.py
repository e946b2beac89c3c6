"""pivotrig replay-suite: every session with a baseline replayed, one index.html and one
summary.json; shards that are a deterministic split of the whole, and a merge of the
shards' outputs that is the unsharded suite's."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from pivotrig.errors import RigError
from pivotrig.io.session import write_tlog
from pivotrig.protocol import mav
from pivotrig.replay import ReplayOptions, replay
from pivotrig.replay_suite import Entry, find_sessions, merge, plan_shards, run_suite

# name: (seconds, ticks of stick ahead before the turn)
SESSIONS = {"ahead": (1.2, 30), "left": (1.6, 10), "late": (2.0, 40), "turn": (1.0, 5)}
DIVERGENT = "left"  # its baseline was made with another steering gain: a regression


def _session(path: Path, seconds: float, ahead: int) -> None:
    n = round(seconds / 0.04) + 1
    write_tlog(path, [(5_000_000 + i * 40_000, mav.MAVLink_manual_control_message(
        1, 600 if i < ahead else 0, 0 if i < ahead else -600, 0, 0, 0)) for i in range(n)])


def _stable(summary: dict) -> dict:
    """What does not depend on the machine's speed or on sharding."""
    rows = [{k: v for k, v in r.items() if k != "wall_s"} for r in summary["sessions"]]
    return {"sessions": rows, "skipped": summary["skipped"], "counts": summary["counts"],
            "passed": summary["passed"]}


@pytest.fixture(scope="module")
def library(tmp_path_factory, sitl_binary) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("library")
    sessions, baselines = root / "sessions", root / "baselines"
    sessions.mkdir()
    for name, (seconds, ahead) in SESSIONS.items():
        _session(sessions / f"{name}.tlog", seconds, ahead)
        params = {"STEER_KP": 2.0} if name == DIVERGENT else None
        replay(sessions / f"{name}.tlog", baselines / f"{name}.baseline",
               ReplayOptions(binary=str(sitl_binary), params=params))
    _session(sessions / "orphan.tlog", 1.0, 5)  # no baseline: listed as skipped
    (sessions / "README.md").write_text("not a session\n")
    return sessions, baselines


pytestmark = pytest.mark.sitl


def test_the_suite_flags_the_divergent_baseline(library, tmp_path, sitl_binary) -> None:
    sessions, baselines = library
    out = tmp_path / "all"
    r = subprocess.run([sys.executable, "-m", "pivotrig.cli", "replay-suite", str(sessions),
                        "--baselines", str(baselines), "--out", str(out), "-n", "2",
                        "--firmware", str(sitl_binary)],
                       capture_output=True, text=True, timeout=300, check=False)
    assert r.returncode == 1, r.stdout + r.stderr  # one regression
    assert f"FAIL  {DIVERGENT}:" in r.stdout and "diverges at t=" in r.stdout, r.stdout
    summary = json.loads((out / "summary.json").read_text())
    rows = {row["name"]: row for row in summary["sessions"]}
    assert sorted(rows) == sorted(SESSIONS)
    assert summary["counts"] == {"pass": 3, "fail": 1, "error": 0} and not summary["passed"]
    assert [s["name"] for s in summary["skipped"]] == ["orphan"]
    bad = rows[DIVERGENT]
    assert bad["verdict"] == "fail" and bad["comparison"] == "REGRESSION"
    assert bad["worst_deviation"] > 1.0 and 0.0 <= bad["first_divergence_s"] < 1.6
    assert "diverges at t=" in bad["failures"][0]
    for name, row in rows.items():
        if name != DIVERGENT:
            assert row["verdict"] == "pass" and row["worst_deviation"] == 0.0, row
            assert row["first_divergence_s"] is None
        assert (out / row["report"]).is_file() and (out / row["thumb"]).is_file(), row
        assert row["duration_s"] == pytest.approx(SESSIONS[name][0], abs=0.05)
    page = (out / "index.html").read_text()
    for name in SESSIONS:
        assert f"href='sessions/{name}/report.html'" in page
        assert f"src='sessions/{name}/thumb.png'" in page
    assert "data-v='fail'>fail</td>" in page and page.count("data-v='pass'>pass</td>") == 3
    assert "orphan" in page and "<script>" in page  # skipped listed; the sort script


def test_shards_are_the_whole_and_merge_to_the_unsharded_suite(library, tmp_path,
                                                               sitl_binary) -> None:
    sessions, baselines = library
    whole = run_suite(sessions, baselines, tmp_path / "all", binary=str(sitl_binary))
    parts = [run_suite(sessions, baselines, tmp_path / f"s{k}", shard=f"{k}/2",
                       binary=str(sitl_binary)) for k in (1, 2)]
    names = [[r["name"] for r in p["sessions"]] for p in parts]
    assert all(names) and not set(names[0]) & set(names[1])
    assert sorted(names[0] + names[1]) == sorted(SESSIONS)
    merged = merge([tmp_path / "s1", tmp_path / "s2"], tmp_path / "merged")
    assert _stable(merged) == _stable(whole)
    assert json.loads((tmp_path / "merged" / "summary.json").read_text())["counts"] == \
        whole["counts"]
    for r in merged["sessions"]:  # the merged folder holds every session's outputs
        assert (tmp_path / "merged" / r["report"]).is_file()
        assert (tmp_path / "merged" / r["thumb"]).is_file()
    with pytest.raises(RigError, match="in both"):
        merge([tmp_path / "s1", tmp_path / "s1"], tmp_path / "twice")
    with pytest.raises(RigError, match="no summary.json"):
        merge([tmp_path], tmp_path / "bad")


def test_shard_plan_is_deterministic_complete_and_balanced() -> None:
    entries = [Entry(f"s{i:02d}", Path(f"s{i:02d}.tlog"), Path("b"), float(30 + (i * 37) % 120))
               for i in range(23)]
    total = sum(e.duration_s for e in entries)
    for n in (1, 2, 3, 4, 7):
        shards = plan_shards(entries, n)
        assert shards == plan_shards(list(reversed(entries)), n)  # order-independent
        flat = [e.name for s in shards for e in s]
        assert sorted(flat) == sorted(e.name for e in entries) and len(set(flat)) == len(flat)
        longest = max(e.duration_s for e in entries)
        for s in shards:
            assert sum(e.duration_s for e in s) <= total / n + longest


def test_find_sessions_pairs_names_and_names_what_is_missing(tmp_path) -> None:
    with pytest.raises(RigError, match="nope: no such folder"):
        find_sessions(tmp_path / "nope", tmp_path)
    (tmp_path / "a.tlog").write_bytes(b"")
    (tmp_path / "notes.txt").write_text("x")
    entries, skipped = find_sessions(tmp_path, tmp_path)
    assert entries == [] and skipped[0]["name"] == "a" and "a.baseline" in skipped[0]["reason"]

"""pivotrig.ci: the shards of the suite (pytest-split over the committed durations, the
real-time group on one shard) and the JUnit XML a real run writes (figures, paths, a
failure that names wheel, time, expected and measured), merged into a summary."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from pivotrig import ci

REPO = Path(__file__).resolve().parent.parent
DURATIONS = REPO / ".test_durations"


def _pytest(*args: str, cwd: Path = REPO, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_XDIST")}
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *args],
                          cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env,
                          check=False)


COLLECT = """
import json, sys
import pytest

class Dump:
    def __init__(self):
        self.items = []
    def pytest_collection_finish(self, session):
        self.items = [(i.nodeid, i.get_closest_marker("realtime") is not None)
                      for i in session.items]

out = {}
for name, args in json.loads(sys.argv[1]).items():
    dump = Dump()
    code = pytest.main(["--collect-only", "-q", "-p", "no:cacheprovider", *args], plugins=[dump])
    out[name] = {"code": int(code), "items": dump.items}
print("RESULT " + json.dumps(out))
"""


def _collect_runs(runs: dict[str, list[str]]) -> dict[str, list[tuple[str, bool]]]:
    """Collect (only) the suite once per entry of runs (name -> pytest arguments), all in
    one subprocess: (nodeid, marked realtime) of the items each selects."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_XDIST")}
    r = subprocess.run([sys.executable, "-c", COLLECT, json.dumps(runs)], cwd=REPO,
                       capture_output=True, text=True, timeout=600, env=env, check=False)
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")), None)
    assert line, r.stdout[-3000:] + r.stderr[-3000:]
    out = json.loads(line.removeprefix("RESULT "))
    for name, res in out.items():
        assert res["code"] in (0, 5), (name, r.stdout[-3000:])
    return {name: [tuple(i) for i in res["items"]] for name, res in out.items()}


@pytest.fixture(scope="module")
def collected() -> dict[str, list[tuple[str, bool]]]:
    shard = ["--durations-path", str(DURATIONS)]
    return _collect_runs({"all": [], **{f"{k}/3": ["--pivotrig-shard", f"{k}/3", *shard]
                                        for k in (1, 2, 3)}})


@pytest.fixture(scope="module")
def suite(collected) -> tuple[list[str], set[str]]:
    """Every item of the suite in collection order, and the real-time ones."""
    items = [i for i, _rt in collected["all"]]
    realtime = {i for i, rt in collected["all"] if rt}
    assert len(items) > 50 and realtime and realtime < set(items)
    return items, realtime


def test_parse_shard() -> None:
    assert ci.parse_shard("2/3") == (2, 3)
    for bad in ("0/3", "4/3", "3", "a/b", "1/0", ""):
        with pytest.raises(ValueError, match="K/N"):
            ci.parse_shard(bad)


def test_durations_file_is_committed_and_covers_the_suite(suite) -> None:
    """Most items have a measured duration. New ones count the mean until the next `make
    durations` (pytest-split's rule), so adding a test does not break the suite; a file
    that has fallen far behind does."""
    items, _rt = suite
    durations = ci.load_durations(DURATIONS)
    missing = [i for i in items if i not in durations]
    assert len(missing) <= 0.1 * len(items), (
        f"{len(missing)} of {len(items)} items have no duration in {DURATIONS.name}: run "
        f"`make durations` and commit it (e.g. {missing[:3]})")


@pytest.mark.parametrize("n", [2, 3, 4])
def test_split_covers_everything_once_and_balances(suite, n: int) -> None:
    items, realtime = suite
    durations = ci.load_durations(DURATIONS)
    units = ci.units_of((i, i in realtime) for i in items)
    shards = ci.plan(units, durations, n)
    assert len(shards) == n
    ran = [m for chosen, _s in shards for u in chosen for m in u.members]
    assert sorted(ran) == sorted(items), "the union of the shards is not the suite, once"
    # the whole real-time group on one shard (it runs there one item at a time)
    holding_rt = [k for k, (chosen, _s) in enumerate(shards)
                  if any(m in realtime for u in chosen for m in u.members)]
    assert len(holding_rt) == 1, f"real-time items on shards {holding_rt}"
    total = sum(ci.unit_durations(units, durations).values())
    longest = max(s for _c, s in shards)
    assert longest <= 1.25 * total / n, (f"N={n}: longest shard {longest:.0f} s > 1.25 x "
                                         f"{total / n:.0f} s")


def test_plugin_selects_the_planned_shards(suite, collected) -> None:
    """--pivotrig-shard K/N through pytest itself: the three shards of N=3 are disjoint,
    together the suite, and one of them holds the whole real-time group."""
    items, realtime = suite
    shards = [[i for i, _rt in collected[f"{k}/3"]] for k in (1, 2, 3)]
    assert sorted(i for s in shards for i in s) == sorted(items)
    assert sorted(len(realtime & set(s)) for s in shards) == [0, 0, len(realtime)]


def test_the_real_time_items_are_one_unit() -> None:
    units = ci.units_of([("a.py::x", False), ("b.py::y", True), ("c.py::z", False),
                         ("d.py::w", True)])
    assert [(u.nodeid, u.members) for u in units] == [
        ("a.py::x", ("a.py::x",)), (ci.REALTIME_GROUP, ("b.py::y", "d.py::w")),
        ("c.py::z", ("c.py::z",))]
    durations = {"a.py::x": 1.0, "b.py::y": 2.0, "d.py::w": 3.0}  # c: the mean, 2 s
    assert ci.unit_durations(units, durations) == {"a.py::x": 1.0, ci.REALTIME_GROUP: 5.0,
                                                   "c.py::z": 2.0}


def test_bad_shard_is_a_usage_error() -> None:
    r = _pytest("--collect-only", "-q", "--pivotrig-shard", "5/4", "tests/test_ci.py")
    assert r.returncode == 4 and "--pivotrig-shard" in r.stderr and "5/4" in r.stderr, r.stderr


SCENARIO = """\
name: {name}
duration_s: 3.0
firmware: {{mode: crab, orientation: 1, lft: 1, steering: table}}
plant: {{seed: 1, pot_noise_counts: 0.0}}
joystick:
  - {{t_s: 0.0, x: 0.0, y: 0.6}}
  - {{t_s: 1.0, x: 0.0, y: 0.6}}
  - {{t_s: 1.0, x: -0.6, y: 0.0}}
expect:
  max_abs_angle_deg: {limit}
  settle: {{tol_deg: 2.0, within_s: 0.5}}
"""


@pytest.mark.sitl
def test_junit_of_a_real_run(tmp_path: Path, sitl_binary: Path) -> None:
    scn = tmp_path / "scenarios"
    scn.mkdir()
    (scn / "turn_ok.yaml").write_text(SCENARIO.format(name="turn_ok", limit=135))
    (scn / "turn_bad.yaml").write_text(SCENARIO.format(name="turn_bad", limit=45))
    xml, out = tmp_path / "junit.xml", tmp_path / "out"
    r = _pytest(str(scn), f"--junitxml={xml}", f"--pivotrig-out={out}",
                f"--pivotrig-firmware={sitl_binary}", "--rootdir", str(tmp_path),
                cwd=tmp_path)
    assert r.returncode == 1, r.stdout[-3000:] + r.stderr[-3000:]
    cases = {c.get("name"): c for c in ET.parse(xml).getroot().iter("testcase")}
    assert set(cases) == {"turn_ok", "turn_bad"}
    for name, case in cases.items():
        props = {p.get("name"): p.get("value") for p in case.iter("property")}
        for key in ("tracking_rms_deg", "settle_s", "max_abs_angle_deg", "filter_rms_deg"):
            assert float(props[key]) >= 0.0, (name, key, props)
        assert 80.0 < float(props["max_abs_angle_deg"]) < 100.0, props  # a 90° turn
        assert props["bag"] == str(out / name / "bag") and Path(props["bag"]).is_dir()
        assert props["plot"] == str(out / name / "report.png") and Path(props["plot"]).is_file()
    assert cases["turn_ok"].find("failure") is None
    failure = cases["turn_bad"].find("failure")
    assert failure is not None
    msg = failure.get("message")
    # names the wheel, the time, the limit and the measured angle, as the terminal does
    assert "max_abs_angle_deg" in msg and "wheel " in msg and "t=" in msg, msg
    assert "±45°" in msg and "°" in msg.split("beyond")[0], msg
    assert msg in r.stdout.replace("\r", "") or msg.splitlines()[1] in r.stdout

    rows = ci.merge_junit([xml, xml], tmp_path / "merged.xml")
    assert len(rows) == 4 and sum(r.verdict == "failed" for r in rows) == 2
    table = ci.summary_markdown(rows)
    assert "turn_bad" in table and "❌ FAIL" in table and "✅ pass" in table, table
    row = next(r for r in rows if r.item.endswith("turn_ok"))
    assert f"| {row.properties['max_abs_angle_deg']} |" in table
    assert ci.failed_outputs(rows) == {next(r.item for r in rows if "turn_bad" in r.item):
                                       out / "turn_bad"}
    ci.main(["failed-outputs", str(xml), "--copy-to", str(tmp_path / "failed")])
    copied = next((tmp_path / "failed").iterdir())
    assert (copied / "report.png").is_file() and (copied / "bag").is_dir()


def test_summary_names_a_bad_file(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "x.xml"
    bad.write_text("not xml")
    assert ci.main(["summary", str(bad)]) == 2
    assert str(bad) in capsys.readouterr().err


def test_figures_of_a_comparison(tmp_path: Path) -> None:
    (tmp_path / "report.json").write_text(json.dumps({"metrics": {
        "wheels": [{"max_abs_angle_deg": 10.0, "steps": [{"settle_s": 0.2}]},
                   {"max_abs_angle_deg": 30.0, "steps": [{"settle_s": None}]}],
        "filter": {"wheels": [{"tracking_rms_deg": 0.5, "fw_estimate_error_rms_deg": 0.1}]}}}))
    (tmp_path / "compare.json").write_text(json.dumps({
        "failures": [{"t_s": 4.5}, {"t_s": 2.25}],
        "topics": [{"channels": [{"max_dev": 3.0, "tolerance": 2.0},
                                 {"max_dev": 1.0, "tolerance": 0.5}]}]}))
    assert ci.item_figures(tmp_path) == {
        "tracking_rms_deg": 0.5, "settle_s": 0.2, "max_abs_angle_deg": 30.0,
        "filter_rms_deg": 0.1, "first_divergence_s": 2.25, "worst_deviation": 2.0}

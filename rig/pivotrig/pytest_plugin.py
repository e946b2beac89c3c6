"""pytest plugin: scenarios and recorded sessions as test items.

Registered under the ``pytest11`` entry point, so any pytest run in the rig's
environment collects, below a folder named ``scenarios``:

- every scenario YAML (``*.yaml``, ``*.yml``; a rosbag2 bag's own metadata.yaml is
  not one) as an item named after its file: it runs in lockstep (``pivotrig run``)
  and fails when an expectation fails;
- every recorded session with a baseline (``NAME.tlog``, ``NAME.bag`` or a rosbag2
  folder ``NAME/``, next to a run folder ``NAME.baseline/``) as an item named after
  the session: it is replayed (``pivotrig replay --baseline``) with the options the
  baseline was made with (its report.json ``replay`` entry) and fails on a
  regression.

A failure names the wheel, the time, the expected and measured values, and the bag
and plot to open. Each item starts its own firmware on OS-assigned ports, so the
suite runs in parallel with pytest-xdist (``-n auto``); there the items run longest
first (a scenario's ``duration_s``, a baseline bag's duration), so no worker is left
with a long item after the others have run out. Outputs go to pytest's
temporary folder, or to ``--pivotrig-out DIR``. Items carry the markers
``scenario`` and ``sitl`` (``-m "not scenario"`` leaves them out).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import pytest

BAG_FILES = ("*.mcap", "*.mcap.zstd", "*.db3", "*.db3.zstd")


def pytest_addoption(parser: pytest.Parser) -> None:
    g = parser.getgroup("pivotrig", "pivotrig scenarios and recorded sessions")
    g.addoption("--pivotrig-out", metavar="DIR",
                help="output folder of scenario and session items (default: pytest's tmp)")
    g.addoption("--pivotrig-firmware", metavar="BIN",
                help="pivot-sitl binary (default: $PIVOT_SITL, else build/bin/pivot-sitl)")
    g.addoption("--pivotrig-shard", metavar="K/N",
                help="run only the K-th of N shards, split by pytest-split's stored durations "
                     "(--durations-path); the realtime items stay together (pivotrig.ci)")


def pytest_configure(config: pytest.Config) -> None:
    if os.environ.get("PYTEST_XDIST_WORKER"):
        # pytest-split's --store-durations writes the file at the end of every session;
        # an xdist worker's holds only its own items and may land after the controller's
        # (the whole run). Only the controller writes it.
        split_cache = config.pluginmanager.get_plugin("pytestsplitcacheplugin")
        if split_cache is not None:
            config.pluginmanager.unregister(split_cache)
    config.addinivalue_line("markers", "scenario: a scenario YAML or recorded session "
                            "collected by the pivotrig plugin")
    config.addinivalue_line("markers", "sitl: needs the built pivot-sitl firmware")


def _sim_seconds(item: pytest.Item) -> float | None:
    """How much simulated time the item runs, from its file (None: not known)."""
    # start-up: pytest loads this plugin in every session; the rig on first use
    import yaml

    target = getattr(item, "target", None)
    if not isinstance(item, _Item) or target is None:
        return None
    try:
        if isinstance(item, SessionItem):
            base = _baseline_of(target)
            info = yaml.safe_load((base / "bag" / "metadata.yaml").read_text()) if base else None
            ns = info["rosbag2_bagfile_information"]["duration"]["nanoseconds"]
            seconds = float(ns) * 1e-9
        else:
            seconds = float(yaml.safe_load(Path(target).read_text())["duration_s"])
    except (OSError, ValueError, TypeError, KeyError, yaml.YAMLError):
        return None  # a malformed file: its item says so when it runs
    return seconds if math.isfinite(seconds) else None


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """--pivotrig-shard first (see _select_shard). Then, under pytest-xdist, hand out the
    pivotrig items longest first (then the rest in their order): the classic
    longest-processing-time rule, so the workers finish together instead of one running
    a 150 s session while the other idles."""
    _select_shard(config, items)
    if not os.environ.get("PYTEST_XDIST_WORKER"):  # only xdist workers collect there
        return
    known = [(s, i) for i, s in enumerate(_sim_seconds(it) for it in items) if s is not None]
    if len(known) < 2:
        return
    first = [items[i] for _s, i in sorted(known, key=lambda k: (-k[0], k[1]))]
    chosen = {i for _s, i in known}
    items[:] = first + [it for i, it in enumerate(items) if i not in chosen]


def _select_shard(config: pytest.Config, items: list[pytest.Item]) -> None:
    """--pivotrig-shard K/N: keep the K-th shard's items. Before -m deselects any (the
    hook runs first), so that every run of a shard (the xdist part, the real-time part)
    plans over the same items."""
    text = config.getoption("--pivotrig-shard")
    if not text:
        return
    from . import ci  # only with --pivotrig-shard (pytest_split loads with it)

    try:
        k, n = ci.parse_shard(text)
        durations = ci.load_durations(Path(config.getoption("durations_path")))
    except (ValueError, TypeError) as e:
        raise pytest.UsageError(f"--pivotrig-shard: {e}") from None
    keep = ci.shard_items(items, [it.get_closest_marker("realtime") is not None
                                  for it in items], durations, k, n)
    config.hook.pytest_deselected(items=[it for it in items if it.nodeid not in keep])
    items[:] = [it for it in items if it.nodeid in keep]


def _record_figures(item: pytest.Item, out: Path, plot: Path) -> None:
    """The run's key figures and where to look, as JUnit properties of the item."""
    from .ci import item_figures  # as the rig's other imports here: when an item runs

    for key, value in item_figures(out).items():
        item.user_properties.append((key, value))
    item.user_properties += [("bag", str(out / "bag")), ("plot", str(plot)),
                             ("report", str(out / "report.json"))]


def _under_scenarios(path: Path) -> bool:
    return any(p.name == "scenarios" for p in path.parents)


def _is_bag_dir(d: Path) -> bool:
    return (d / "metadata.yaml").is_file() and any(any(d.glob(g)) for g in BAG_FILES)


def _baseline_of(session: Path) -> Path | None:
    name = session.name.removesuffix(".tlog").removesuffix(".bag")
    base = session.parent / f"{name}.baseline"
    return base if (base / "bag" / "metadata.yaml").is_file() else None


def pytest_collect_file(file_path: Path, parent: pytest.Collector) -> pytest.Collector | None:
    if not _under_scenarios(file_path):
        return None
    if file_path.suffix in (".yaml", ".yml"):
        if file_path.name == "metadata.yaml" and _is_bag_dir(file_path.parent):
            session = file_path.parent
            if _baseline_of(session) is not None:
                return SessionFile.from_parent(parent, path=file_path, session_path=session)
            return None  # a bag (a baseline's own bag/, or a session without baseline)
        return ScenarioFile.from_parent(parent, path=file_path)
    if file_path.suffix in (".tlog", ".bag") and _baseline_of(file_path) is not None:
        return SessionFile.from_parent(parent, path=file_path, session_path=file_path)
    return None


class PivotrigFailure(Exception):
    """A scenario or session item failed; the message says what and where to look."""


def _firmware(config: pytest.Config) -> str:
    # start-up: pytest loads this plugin in every session; the rig on first use
    from pivotrig.protocol import REPO_DIR

    opt = config.getoption("--pivotrig-firmware")
    path = Path(opt or os.environ.get("PIVOT_SITL", REPO_DIR / "build" / "bin" / "pivot-sitl"))
    if not path.exists():
        raise PivotrigFailure(f"{path} is missing: build the firmware with `make` first "
                              "(or set PIVOT_SITL / --pivotrig-firmware)")
    return str(path)


def _out_dir(item: pytest.Item, name: str) -> Path:
    opt = item.config.getoption("--pivotrig-out")
    if opt:
        out = Path(opt) / name
        out.parent.mkdir(parents=True, exist_ok=True)
        return out
    factory = item.config._tmp_path_factory  # type: ignore[attr-defined]
    return factory.mktemp(f"pivotrig-{name}", numbered=True) / "out"


class _Item(pytest.Item):
    kind = "scenario"

    def __init__(self, *, target: Path, **kw: Any) -> None:
        super().__init__(**kw)
        self.target = target
        self.add_marker("scenario")
        self.add_marker("sitl")

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException],
                     style: Any = None) -> str | Any:
        # start-up: pytest loads this plugin in every session; the rig on first use
        from pivotrig.errors import RigError

        if isinstance(excinfo.value, PivotrigFailure):
            return str(excinfo.value)
        if isinstance(excinfo.value, RigError):
            return f"{self.target}: {type(excinfo.value).__name__}: {excinfo.value}"
        return super().repr_failure(excinfo)

    def reportinfo(self) -> tuple[Path, int | None, str]:
        return self.path, None, f"{self.kind} {self.name}"


class ScenarioItem(_Item):
    def runtest(self) -> None:
        # start-up: pytest loads this plugin in every session; the rig on first use
        from pivotrig.io.scenario import load_scenario
        from pivotrig.run.lockstep import run_scenario

        scn = load_scenario(self.target)
        out = _out_dir(self, self.name)
        _result, rep = run_scenario(scn, out, progress=False, binary=_firmware(self.config))
        assert rep is not None
        _record_figures(self, out, out / "report.png")
        if not rep.get("passed"):
            lines = [f"scenario {scn.name} ({self.target}): FAIL"]
            for e in rep.get("expectations", []):
                if not e.get("passed"):
                    lines.append(f"  FAIL {e.get('name')}: {e.get('detail', '')}")
            lines += [f"  bag:    {out / 'bag'}", f"  plot:   {out / 'report.png'}",
                      f"  report: {out / 'report.json'}"]
            raise PivotrigFailure("\n".join(lines))


class SessionItem(_Item):
    kind = "session"

    def runtest(self) -> None:
        # start-up: pytest loads this plugin in every session; the rig on first use
        from pivotrig.replay import ReplayOptions, replay

        baseline = _baseline_of(self.target)
        assert baseline is not None
        opts: dict[str, Any] = {}
        try:
            made = json.loads((baseline / "report.json").read_text()).get("replay", {})
            opts = {"joy_map": made.get("joy_map_option"), "mode": made.get("mode_option"),
                    "topic": made.get("topic") if made.get("kind") != "tlog" else "/joy"}
        except (OSError, ValueError):
            pass  # a baseline without report.json: the defaults
        out = _out_dir(self, self.name)
        res = replay(self.target, out, ReplayOptions(
            baseline=baseline, binary=_firmware(self.config),
            **{k: v for k, v in opts.items() if v is not None}))
        cmp = res.comparison
        assert cmp is not None
        _record_figures(self, out, out / "compare.png")
        if not cmp["passed"]:
            lines = [(f"session {self.name} ({self.target}) vs baseline {baseline}: "
                      f"{cmp['verdict']}")]
            lines += [f"  {f['detail']}" for f in cmp["failures"][:10]]
            if len(cmp["failures"]) > 10:
                lines.append(f"  ... {len(cmp['failures']) - 10} more in {out / 'compare.json'}")
            lines += [f"  bag:    {out / 'bag'} (baseline {baseline / 'bag'})",
                      f"  plot:   {out / 'compare.png'}",
                      f"  report: {out / 'report.html'}"]
            raise PivotrigFailure("\n".join(lines))


class ScenarioFile(pytest.File):
    def collect(self) -> list[pytest.Item]:
        return [ScenarioItem.from_parent(self, name=self.path.stem, target=self.path)]


class SessionFile(pytest.File):
    def __init__(self, *, session_path: Path, **kw: Any) -> None:
        super().__init__(**kw)
        self.session_path = session_path

    def collect(self) -> list[pytest.Item]:
        name = self.session_path.name.removesuffix(".tlog").removesuffix(".bag")
        return [SessionItem.from_parent(self, name=name, target=self.session_path)]

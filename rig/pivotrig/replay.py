"""Replay a recorded session in lockstep: session -> run -> outputs -> comparison.

``replay()`` runs a session (io/session.py) through the same LockstepRun as a
scenario, with the session's own timing, and writes what ``pivotrig run`` writes
(bag/, report.json, report.png) plus report.html; with a baseline run folder it
compares the two bags topic by topic (report/compare.py) and adds compare.json and
compare.png (both runs overlaid where they differ). The output folder is built in
a temporary folder next to it and moved into place only when complete.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pivotrig.errors import RigError
from pivotrig.io.bag_read import read_run_topics
from pivotrig.io.scenario import PlantConfig, Scenario
from pivotrig.io.session import load_session
from pivotrig.protocol import MODES
from pivotrig.report import evaluate, worker
from pivotrig.report.compare import compare, tolerances_with
from pivotrig.report.html import write_html
from pivotrig.report.outputs import write_json, write_outputs
from pivotrig.report.plot import plot_comparison
from pivotrig.run.host import gc_paused
from pivotrig.run.lockstep import LockstepRun
from pivotrig.run.targets import FirmwareTarget


@dataclass
class ReplayOptions:
    """How to replay a session (``pivotrig replay`` and the pytest plugin build one).

    ``mode``: the start mode when the session records none (default crab). ``params``:
    firmware parameters set before the run on top of the session's (what-if runs, tests).
    ``tolerances``: per compared topic, over the defaults (io/bag.py COMPARED).
    """

    baseline: str | Path | None = None
    mode: str | None = None
    joy_map: str | None = None
    topic: str = "/joy"
    binary: str | None = None
    progress: bool = False
    params: dict[str, float] | None = None
    tolerances: dict[str, float] | None = None
    can_log: Any = None  # an io.canlog.CanLog: every CAN frame both ways (--can-log)


@dataclass
class ReplayResult:
    out_dir: Path
    report: dict[str, Any]
    comparison: dict[str, Any] | None = None
    wall_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def regression(self) -> bool:
        return self.comparison is not None and not self.comparison["passed"]


def _check(opts: ReplayOptions) -> None:
    if opts.mode is not None and opts.mode not in MODES:
        raise RigError(f"--mode: expected one of {', '.join(MODES)}, got {opts.mode!r}")
    if opts.baseline is not None:
        bdir = Path(opts.baseline)
        if not ((bdir / "bag" / "metadata.yaml").exists() or (bdir / "metadata.yaml").exists()):
            raise RigError(f"{bdir}: baseline is not a run folder (no bag/metadata.yaml)")


def replay(session_path: str | Path, out_dir: str | Path,
           opts: ReplayOptions | None = None) -> ReplayResult:
    """Replay a session in lockstep into out_dir; compare with opts.baseline when given."""
    opts = opts or ReplayOptions()
    wall0 = time.perf_counter()
    _check(opts)
    tolerances = tolerances_with(opts.tolerances) if opts.tolerances else None
    with gc_paused():  # reading the session, the run, its outputs, the comparison
        session = load_session(session_path, opts.joy_map, opts.topic)
        fw = session.firmware_config(opts.mode)
        if opts.params:
            fw = type(fw)(**{**fw.__dict__, "params": {**fw.params, **opts.params}})
        plant = session.plant or PlantConfig()
        drive = session.drive_input()
        expect = session.expect if session.expect is not None else {"max_abs_angle_deg": 135.0}
        scn = Scenario(name=session.name, duration_s=session.duration_s, path=str(session.path),
                       firmware=fw, plant=plant, joystick=(), events=tuple(drive.events),
                       expect=expect, joy_hz=drive.joy_hz)
        target = FirmwareTarget(fw.rate_hz, binary=opts.binary)
        # the baseline's topics: read by the report worker while the run goes on
        base_job = worker.run_topics(opts.baseline) if opts.baseline is not None else None
        result = LockstepRun(fw, plant, drive, target, progress=opts.progress,
                             label=scn.name, can_log=opts.can_log).run()
        info = {"session": str(session.path), "kind": session.kind, "topic": session.topic,
                "joy_map": session.joy_map, "mode_option": opts.mode, "start_mode": fw.mode,
                "joy_map_option": opts.joy_map, "params": dict(opts.params or {}),
                "joystick_messages": len(session.t_us), "mode_events": sum(
                    1 for ev in session.events if ev.kind == "mode")}
        result.record.metadata["scenario"] = {"name": scn.name, "path": scn.path, "expect": expect}
        result.record.metadata["replay"] = info
        out = Path(out_dir)
        cmp: dict[str, Any] | None = None

        def finish(stage: Path, rep: dict[str, Any]) -> None:
            """Before report.json is written: the comparison, its figure and report.html."""
            nonlocal cmp
            rep["replay"] = info
            has_png = False
            if base_job is not None:
                base_t, new_t = base_job.result(), read_run_topics(stage)
                cmp = compare(base_t, new_t, tolerances, opts.baseline, out)
                write_json(stage / "compare.json", cmp)
                has_png = plot_comparison(base_t, new_t, cmp, stage / "compare.png")
                rep["baseline"] = {"dir": str(opts.baseline), "verdict": cmp["verdict"],
                                   "failures": [f["detail"] for f in cmp["failures"]]}
            write_html(stage, rep, cmp, has_png)

        rep = write_outputs(out, result, lambda arrays: evaluate.evaluate(scn, arrays),
                            f"{scn.name} (replay)", finish=finish)
    return ReplayResult(out, rep, cmp, time.perf_counter() - wall0)

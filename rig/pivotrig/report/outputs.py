"""A run's outputs on disk: written into a temporary folder and moved into place only when
complete (:func:`atomic_dir`), so a failed run never leaves a result that looks whole."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from pivotrig import timing
from pivotrig.io import bag
from pivotrig.io.bag import run_metadata
from pivotrig.io.record import RunResult, json_default
from pivotrig.io.tlog import write_frames
from pivotrig.report import worker
from pivotrig.sim.estimator import ideal_pots


@contextmanager
def atomic_dir(out_dir: str | os.PathLike[str], kind: str = "tmp") -> Iterator[Path]:
    """A fresh folder next to out_dir to fill; when the block ends without an error it
    replaces out_dir (an existing one is removed first), otherwise it is removed."""
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.{kind}-", dir=out.parent))
    try:
        yield tmp
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_json(path: Path, obj: Any) -> None:
    path.write_text(json.dumps(obj, indent=2, default=json_default) + "\n")


def write_outputs(out_dir: str | os.PathLike[str], result: RunResult,
                  evaluate: Callable[[Any], dict[str, Any]], title: str,
                  finish: Callable[[Path, dict[str, Any]], None] | None = None
                  ) -> dict[str, Any]:
    """Bag, run.tlog, report.json and report.png of a run into out_dir, atomically. finish(folder,
    report) adds to the folder and the report before report.json is written (once)."""
    with atomic_dir(out_dir) as tmp:
        with timing.phase("report"):
            arrays = result.record.arrays(lazy=True)
        # the rig estimate and the plot run in the report worker, the bag is written here
        meta = result.record.metadata
        with timing.phase("plot"):  # without a worker: the whole estimate and plot
            job = worker.estimate_and_plot(meta.get("firmware_params", {}), arrays,
                                               not ideal_pots(meta.get("plant")),
                                               tmp / "report.png", title,
                                               result.estimate_stream)
        with timing.phase("bag"):
            bag.write_run(tmp / "bag", result.record, metadata=run_metadata(result.record))
            write_frames(tmp / "run.tlog", result.record.mavlink)
        with timing.phase("plot"):  # what is left of the worker's estimate and plot
            arrays["estimator"] = job.result()
        with timing.phase("report"):
            rep = evaluate(arrays)
        rep.setdefault("run", {}).update({"wall_s": round(result.wall_s, 3),
                                          "firmware_counters": result.counters,
                                          "link": result.link_stats})
        if finish is not None:
            finish(tmp, rep)
        with timing.phase("report"):
            write_json(tmp / "report.json", rep)
    return rep

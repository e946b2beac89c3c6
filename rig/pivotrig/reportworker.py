"""The report's heavy half in a second process, started before a run.

filterpy pulls in scipy.stats (~1 s to import) and matplotlib another ~0.5 s;
the rig estimate and the plot take a few hundred milliseconds more. A lockstep
run spends most of its time waiting for the firmware, so this work overlaps it
on the other core: :func:`start` spawns the worker (which imports both while
the run goes on); :func:`estimate` and :func:`plot` then run there. One worker
per rig process, reused by every run in it (the pytest suite, bench loops).

PIVOTRIG_REPORT_WORKER=0 keeps everything in-process (same results).
"""

from __future__ import annotations

import atexit
import multiprocessing
import os
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any

_POOL: ProcessPoolExecutor | None = None


def _warm() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import filterpy.kalman  # noqa: F401
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: F401
    from matplotlib.figure import Figure  # noqa: F401

    from . import estimator, report  # noqa: F401


def _ready() -> bool:
    return True


def enabled() -> bool:
    return os.environ.get("PIVOTRIG_REPORT_WORKER", "1") != "0"


def start() -> None:
    """Spawn the worker (once per process) so its imports overlap the run."""
    global _POOL
    if _POOL is not None or not enabled():
        return
    ctx = multiprocessing.get_context("spawn")  # the rig has threads: no fork
    _POOL = ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=_warm)
    _POOL.submit(_ready)
    atexit.register(_POOL.shutdown, wait=False, cancel_futures=True)


def _run(fn: Any, *args: Any) -> Future:
    if _POOL is None:
        start()
    if _POOL is None:  # disabled: run here
        f: Future = Future()
        f.set_result(fn(*args))
        return f
    return _POOL.submit(fn, *args)


def _estimate(params: dict[str, float], telemetry: dict[str, Any]) -> dict[str, Any]:
    from .report import estimator_arrays_for

    return estimator_arrays_for(params, telemetry)


def _plot(arrays: dict[str, Any], path: str, title: str) -> None:
    from .report import plot

    plot(arrays, path, title)


def estimate(params: dict[str, float], telemetry: dict[str, Any]) -> Future:
    """The rig's filterpy estimate over the raw pot telemetry (report.estimator_arrays)."""
    return _run(_estimate, params, telemetry)


def plot(arrays: dict[str, Any], path: str, title: str) -> Future:
    return _run(_plot, arrays, str(path), title)

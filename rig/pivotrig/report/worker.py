"""The report's heavy half in a second process, started before a run.

filterpy pulls in scipy.stats (~1.4 s to import) and matplotlib another ~0.9 s;
the rig estimate and the plot take a few hundred milliseconds more. A lockstep
run spends most of its time waiting for the firmware, so this work overlaps it
on the other core: :func:`start` launches ``python -m pivotrig.report.worker``
(which imports both while the run goes on); :func:`estimate_and_plot` then runs
there. One worker per rig process, reused by every run in it (the
pytest suite, bench loops). Requests and answers are pickles on the worker's
stdin and stdout, one at a time, in order.

If the worker cannot start or dies, the work runs in this process instead
(same results). PIVOTRIG_REPORT_WORKER=0 always keeps it here, and so does a
pytest-xdist worker (see :func:`enabled`).
"""

from __future__ import annotations

import atexit
import os
import pickle
import subprocess
import sys
import threading
from concurrent.futures import Future
from typing import Any


def _warm() -> None:
    # in the worker process only (the point of the worker: not in the run's)
    import matplotlib

    matplotlib.use("Agg")
    import filterpy.kalman  # noqa: F401
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: F401
    from matplotlib.figure import Figure  # noqa: F401

    from pivotrig.report import evaluate, plot  # noqa: F401
    from pivotrig.sim import estimator  # noqa: F401


def _estimate_and_plot(params: dict[str, float], arrays: dict[str, Any], run_filter: bool,
                       path: str, title: str) -> dict[str, Any]:
    # in the worker process only (the point of the worker: not in the run's)
    from pivotrig.report.evaluate import estimator_arrays_for
    from pivotrig.report.plot import plot

    est = estimator_arrays_for(params, arrays["telemetry"], run_filter)
    plot({**arrays, "estimator": est}, path, title)
    return est


_JOBS = {"estimate_and_plot": _estimate_and_plot}


class _Worker:
    def __init__(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "pivotrig.report.worker"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL)
        self.lock = threading.Lock()  # one request at a time, answers in order

    def call(self, job: str, args: tuple[Any, ...]) -> Any:
        with self.lock:
            assert self.proc.stdin is not None and self.proc.stdout is not None
            pickle.dump((job, args), self.proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self.proc.stdin.flush()
            ok, value = pickle.load(self.proc.stdout)
        if not ok:
            raise value
        return value

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                assert self.proc.stdin is not None
                self.proc.stdin.close()
                self.proc.wait(2.0)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()


_WORKER: _Worker | None = None
_FAILED = False


def pid() -> int | None:
    """The worker's process id, while it runs."""
    return _WORKER.proc.pid if _WORKER is not None and _WORKER.proc.poll() is None else None


def enabled() -> bool:
    """On unless PIVOTRIG_REPORT_WORKER=0, or under pytest-xdist: there every worker
    already has a core of its own to fill, and one more process each would only
    oversubscribe them (the suite scales with workers, not with this)."""
    if _FAILED or os.environ.get("PIVOTRIG_REPORT_WORKER", "1") == "0":
        return False
    return "PYTEST_XDIST_WORKER" not in os.environ


def start() -> None:
    """Launch the worker (once per process) so its imports overlap the run."""
    global _WORKER, _FAILED
    if _WORKER is not None or not enabled():
        return
    try:
        _WORKER = _Worker()
    except OSError:
        _FAILED = True
        return
    atexit.register(_WORKER.close)


def _submit(job: str, *args: Any) -> Future:
    """Run a job in the worker (in a thread, so the caller goes on), or here."""
    fut: Future = Future()
    start()
    worker = _WORKER if enabled() else None

    def run() -> None:
        global _FAILED
        try:
            if worker is not None:
                try:
                    fut.set_result(worker.call(job, args))
                    return
                except (OSError, EOFError, pickle.UnpicklingError):
                    _FAILED = True  # the worker died: do it here from now on
            fut.set_result(_JOBS[job](*args))
        except BaseException as e:
            fut.set_exception(e)

    if worker is None:
        run()
    else:
        threading.Thread(target=run, daemon=True).start()
    return fut


def estimate_and_plot(params: dict[str, float], arrays: dict[str, Any], run_filter: bool,
                      path: Any, title: str) -> Future:
    """One job: the estimate, then report.png with it; the future gives the estimate."""
    return _submit("estimate_and_plot", params, arrays, run_filter, str(path), title)


def _serve() -> None:
    """The worker: warm up, then answer (job, args) pickles until stdin closes."""
    _warm()
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    while True:
        try:
            job, args = pickle.load(stdin)
        except EOFError:
            # The rig is done: every answer is flushed, no file is open. Skip the
            # interpreter's teardown of matplotlib, scipy and the rest (~0.3 s here),
            # which the rig would otherwise wait for at its exit (_Worker.close).
            os._exit(0)
        try:
            answer = (True, _JOBS[job](*args))
        except Exception as e:
            answer = (False, e)
        pickle.dump(answer, stdout, protocol=pickle.HIGHEST_PROTOCOL)
        stdout.flush()


if __name__ == "__main__":
    _serve()

"""The report's heavy half in a second process, started before a run.

filterpy pulls in scipy.stats (~1.4 s to import) and matplotlib another ~0.9 s;
the rig estimate and the plot take a few hundred milliseconds more. The worker imports
matplotlib as it starts, filterpy only for a run that has a filter to run. A lockstep
run spends most of its time waiting for the firmware, so this work overlaps it
on the other core: :func:`start` launches ``python -m pivotrig.report.worker``
(which imports both while the run goes on); :func:`estimate_and_plot` then runs
there. A lockstep run also feeds its telemetry to an :class:`EstimateStream` as it goes,
so the rig estimate is done by the time the run ends, and only the plot is left. One
worker per rig process, reused by every run in it (the
pytest suite, bench loops). Requests and answers are pickles on the worker's
stdin and stdout, one at a time, in order.

If the worker cannot start or dies, the work runs in this process instead
(same results). PIVOTRIG_REPORT_WORKER=0 always keeps it here, and so does a
pytest-xdist worker (see :func:`enabled`).
"""

from __future__ import annotations

import atexit
import itertools
import os
import pickle
import queue
import subprocess
import sys
import threading
from concurrent.futures import Future
from typing import Any


def _warm() -> None:
    # in the worker process only (the point of the worker: not in the run's)
    import matplotlib

    matplotlib.use("Agg")
    # not filterpy (scipy.stats, ~1.4 s): a run with a filter to run imports it when it
    # opens its EstimateStream, at its start; a run with ideal pots never needs it
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: F401
    from matplotlib.figure import Figure  # noqa: F401

    from pivotrig.report import evaluate, plot  # noqa: F401
    from pivotrig.sim import estimator  # noqa: F401


# In the worker: the rig estimates fed during runs, by stream id: [params, run_filter,
# Estimator, [(time_us, pot_counts, steer) fed], error]. A run's stream is used by its
# estimate_and_plot when what was fed is exactly the run's telemetry; else (a feed
# failed, a real-time run cleared its warm-up, ...) the estimate is worked out again.
_STREAMS: dict[int, list[Any]] = {}
_KEEP_STREAMS = 4  # a run that failed never asks for its stream: keep only the newest


def _estimate_begin(sid: int, params: dict[str, float], run_filter: bool) -> None:
    # in the worker process only (the point of the worker: not in the run's)
    from pivotrig.sim.estimator import Estimator, KfConfig

    while len(_STREAMS) >= _KEEP_STREAMS:
        del _STREAMS[min(_STREAMS)]
    try:
        est = Estimator(KfConfig.from_params(params)) if run_filter else None
        _STREAMS[sid] = [params, run_filter, est, [], None]
    except Exception as e:  # bad params: estimate_and_plot reports it as before
        _STREAMS[sid] = [params, run_filter, None, [], e]


def _estimate_feed(sid: int, time_us: Any, pot_counts: Any, steer: Any) -> None:
    # in the worker process only (the point of the worker: not in the run's)
    import numpy as np

    st = _STREAMS.get(sid)
    if st is None or st[4] is not None or st[2] is None:
        return
    try:
        t = np.frombuffer(time_us, dtype=np.int64)
        pots = np.frombuffer(pot_counts, dtype=np.int64).reshape(-1, 4)
        cmd = np.frombuffer(steer, dtype=np.float64).reshape(-1, 4)
        st[2].feed(t * 1e-6, pots, cmd)
        st[3].append((t, pots, cmd))
    except Exception as e:
        st[4] = e


def _streamed(sid: int | None, params: dict[str, float], run_filter: bool,
              tel: dict[str, Any]) -> Any:
    """The stream's (estimate, rejects) if it saw exactly this telemetry, else None."""
    import numpy as np  # in the worker (or a run's own process): this module loads light

    st = _STREAMS.pop(sid, None) if sid is not None else None
    if st is None or st[4] is not None or st[2] is None or st[0] != params or not st[1] \
            or not run_filter:
        return None
    fed = st[3]
    got = [np.concatenate([f[i] for f in fed]) if fed else np.zeros((0,) if i == 0 else (0, 4))
           for i in range(3)]
    want = (tel["time_us"], tel["pot_counts"].reshape(-1, 4), tel["steer"].reshape(-1, 4))
    if not all(np.array_equal(a, b) for a, b in zip(got, want, strict=True)):
        return None
    return st[2].result()


# In the worker: report.png's figure built ahead of its data (plot.report_figure: the
# panels, and their tick objects, ~a quarter of the plot's time) while a run goes on, for
# the next estimate_and_plot. None: it makes its own.
_FIGURE: list[Any] = [None]


def _report_figure() -> None:
    # in the worker process only (the point of the worker: not in the run's)
    from pivotrig.report.plot import report_figure

    try:
        _FIGURE[0] = report_figure()
    except Exception:  # the plot makes its own figure (and reports what fails there)
        _FIGURE[0] = None


def _estimate_and_plot(params: dict[str, float], arrays: dict[str, Any], run_filter: bool,
                       path: str, title: str, stream: int | None = None) -> dict[str, Any]:
    # in the worker process only (the point of the worker: not in the run's)
    from pivotrig.report.evaluate import estimator_arrays_for
    from pivotrig.report.plot import plot, report_figure

    tel = arrays["telemetry"]
    est = estimator_arrays_for(params, tel, run_filter,
                               rig_estimate=_streamed(stream, params, run_filter, tel))
    fig, _FIGURE[0] = _FIGURE[0], None  # a figure is drawn once
    if fig is None:  # none built ahead (a feed failed, a run without one)
        fig = report_figure()
    # released (plot.release, ~0.03 s) when the next request comes, not before the
    # answer: the rig waits for that, and at its exit the worker leaves without it
    plot({**arrays, "estimator": est}, path, title, fig, keep=_SERVING[0])
    if _SERVING[0]:
        _LATER.append(fig)
    return est


_LATER: list[Any] = []  # figures drawn and answered, to release before the next job
_SERVING = [False]  # in the worker process (_serve); here a figure is released at once


def _release_later() -> None:
    from pivotrig.report.plot import release  # loaded by the plot that left them

    while _LATER:
        release(_LATER.pop())


def _read_run_topics(path: str) -> dict[str, Any]:
    # in the worker process, while a replay runs (or here, without a worker)
    from pivotrig.io.bag_read import read_run_topics

    return read_run_topics(path)


_JOBS = {"estimate_and_plot": _estimate_and_plot, "estimate_begin": _estimate_begin,
         "estimate_feed": _estimate_feed, "report_figure": _report_figure,
         "read_run_topics": _read_run_topics}
# no answer: the rig does not wait for them
_ONE_WAY = {"estimate_begin", "estimate_feed", "report_figure"}


class _Worker:
    def __init__(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "pivotrig.report.worker"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL)
        self.lock = threading.Lock()  # one request at a time, answers in order
        # one-way requests (the estimate's feed) go out from a thread of their own, so a
        # worker still importing (its pipe full) never holds up the run
        self.posts: queue.Queue[tuple[str, tuple[Any, ...]]] = queue.Queue()
        self.broken = False
        threading.Thread(target=self._post_loop, daemon=True).start()

    def post(self, job: str, args: tuple[Any, ...]) -> None:
        """Send a one-way request; requests go out in order, before any later call."""
        if not self.broken:
            self.posts.put((job, args))

    def _post_loop(self) -> None:
        while True:
            job, args = self.posts.get()
            try:
                if not self.broken:
                    with self.lock:
                        assert self.proc.stdin is not None
                        pickle.dump((job, args), self.proc.stdin,
                                    protocol=pickle.HIGHEST_PROTOCOL)
                        self.proc.stdin.flush()
            except (OSError, ValueError):
                self.broken = True  # the worker died: the call that follows finds out
            finally:
                self.posts.task_done()

    def call(self, job: str, args: tuple[Any, ...]) -> Any:
        self.posts.join()  # what was posted before goes first
        with self.lock:
            assert self.proc.stdin is not None and self.proc.stdout is not None
            pickle.dump((job, args), self.proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self.proc.stdin.flush()
            ok, value = pickle.load(self.proc.stdout)
        if not ok:
            raise value
        return value

    def close(self) -> None:
        self.broken = True  # nothing more goes out from the post thread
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
                      path: Any, title: str, stream: int | None = None) -> Future:
    """One job: the estimate (the stream's, if one was fed, see EstimateStream), then
    report.png with it; the future gives the estimate."""
    return _submit("estimate_and_plot", params, arrays, run_filter, str(path), title, stream)


def run_topics(path: Any) -> Future:
    """A run folder's compared topics (io/bag_read.read_run_topics): read by the worker
    while this process goes on (a replay's baseline, during its run), or here at once;
    the future gives them, or raises what reading raised (a BagError naming the bag)."""
    return _submit("read_run_topics", str(path))


_SIDS = itertools.count(1)


class EstimateStream:
    """The rig estimate of one run, worked out by the worker while the run goes on:
    ``feed`` the telemetry columns as they grow; ``sid`` goes to estimate_and_plot."""

    def __init__(self, worker: _Worker, params: dict[str, float], run_filter: bool) -> None:
        self._worker = worker
        self.sid = next(_SIDS)
        worker.post("estimate_begin", (self.sid, dict(params), run_filter))

    def feed(self, time_us: Any, pot_counts: Any, steer: Any) -> None:
        """Telemetry rows in order: time_us (int64 buffer), pot_counts and steer (int64 and
        float64 buffers, 4 a row)."""
        self._worker.post("estimate_feed", (self.sid, time_us, pot_counts, steer))


def prepare_report() -> None:
    """Have the worker build report.png's figure now (a run has begun), so that the plot
    after the run only draws its data. Nothing without a worker."""
    start()
    if _WORKER is not None and enabled():
        _WORKER.post("report_figure", ())


def estimate_stream(params: dict[str, float], run_filter: bool) -> EstimateStream | None:
    """A stream for a run's estimate, or None where the work stays in this process (no
    worker, or no filter to run)."""
    start()
    if not run_filter or _WORKER is None or not enabled() or _WORKER.broken:
        return None
    return EstimateStream(_WORKER, params, run_filter)


def _serve() -> None:
    """The worker: warm up, then answer (job, args) pickles until stdin closes."""
    _SERVING[0] = True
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
        _release_later()
        if job in _ONE_WAY:
            _JOBS[job](*args)  # catches its own errors: there is no one to answer
            continue
        try:
            answer = (True, _JOBS[job](*args))
        except Exception as e:
            answer = (False, e)
        pickle.dump(answer, stdout, protocol=pickle.HIGHEST_PROTOCOL)
        stdout.flush()


if __name__ == "__main__":
    _serve()

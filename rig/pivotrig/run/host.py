"""What a run asks of the host: a CPU of its own (pinning with per-CPU claims) and no
garbage collection while it runs."""

from __future__ import annotations

import fcntl
import gc
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

from pivotrig.report import worker


def _lockstep_cpus() -> list[int]:
    """The CPUs a lockstep pair may run on, the preferred one first. The rig's loop
    and the firmware strictly alternate, so on one CPU each hand-over is a local
    context switch (~27 us per tick round trip measured here) instead of a cross-CPU
    wake-up (100-700 us in a VM). An xdist worker gwN prefers CPU N (mod the count),
    any other process the CPU it is on now. Empty: do not pin (PIVOTRIG_PIN=0, or
    fewer than two CPUs)."""
    if os.environ.get("PIVOTRIG_PIN", "1") == "0" or not hasattr(os, "sched_setaffinity"):
        return []
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return []
    first = cpus[0]
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    if worker.startswith("gw") and worker[2:].isdigit():
        first = cpus[int(worker[2:]) % len(cpus)]
    else:
        try:  # the CPU this process is on now ("processor", field 39 of /proc/self/stat)
            here = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[36])
            first = here if here in cpus else first
        except (OSError, ValueError, IndexError):
            pass
    return [first] + [c for c in cpus if c != first]


def _claim_cpu(cpus: list[int]) -> tuple[int, Any]:
    """Take the first of cpus that no other lockstep run holds (an flock on a file per
    CPU, freed when the run ends or its process dies), so two rigs started side by
    side (two terminals, a CI matrix, xdist beside a bench) do not share one CPU while
    the other idles. All taken: the preferred one, shared, with no lock."""
    folder = Path(os.environ.get("PIVOTRIG_CPU_LOCKS") or
                  Path(tempfile.gettempdir()) / f"pivotrig-cpus-{os.getuid()}")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return cpus[0], None
    for cpu in cpus:
        try:
            f = open(folder / f"cpu{cpu}.lock", "a")  # noqa: SIM115 - held for the run
        except OSError:
            return cpus[0], None
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return cpu, f
        except OSError:
            f.close()
    return cpus[0], None


class CpuPin:
    """Pin this thread and the firmware process to one CPU for a lockstep run (one no
    other run holds, see _claim_cpu); restore this thread's affinity afterwards."""

    def __init__(self) -> None:
        cpus = _lockstep_cpus()
        self.cpu: int | None = None
        self._lock: Any = None
        self._saved = os.sched_getaffinity(0) if cpus else None
        if cpus:
            self.cpu, self._lock = _claim_cpu(cpus)

    def pin(self, pid: int | None) -> None:
        if self.cpu is None:
            return
        try:
            os.sched_setaffinity(0, {self.cpu})
            if pid is not None:
                os.sched_setaffinity(pid, {self.cpu})
            others = set(self._saved or ()) - {self.cpu}
            wpid = worker.pid()
            if wpid is not None and others:
                os.sched_setaffinity(wpid, others)  # the report worker: out of the way
        except OSError:
            self.cpu = None  # not allowed here: run unpinned

    def release(self) -> None:
        if self._lock is not None:
            self._lock.close()  # closing the file drops the flock
            self._lock = None
        if self._saved is not None:
            with suppress(OSError):
                os.sched_setaffinity(0, self._saved)


@contextmanager
def gc_paused() -> Iterator[None]:
    """No garbage collection until the block ends (what exists before is frozen, not
    collected: a full pass over every object the process holds took ~40 ms); the collector's
    earlier state is restored. Around a tick loop a collection would be a pause; around
    a whole run and its outputs it saves the rest: the bag, plot and comparison of a
    150 s session would otherwise trigger ~400 collections (~0.15 s, most of it full
    passes over every object the process holds) for garbage that is nearly all freed
    by reference counting anyway. Inside an outer block (or with the collector already
    off) it does nothing: the outer pause holds, with no second collection."""
    if not gc.isenabled():
        yield
        return
    gc.freeze()  # what exists now is never scanned meanwhile: no pass over it to start with
    gc.disable()
    try:
        yield
    finally:
        gc.enable()
        gc.unfreeze()

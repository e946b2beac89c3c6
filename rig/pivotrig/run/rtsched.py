"""Real-time scheduling for the real-time paths: SCHED_FIFO, locked memory, a guard.

A real-time run (``--realtime``, QEMU without icount, a board, ``pivotrig sitl``,
``pivotrig record``) asks the kernel for ``SCHED_FIFO`` for the plant's tick loop
and for the firmware process it starts (pivot-sitl, QEMU), and locks the rig's
memory (``mlockall``) where that is permitted. A busy laptop or CI runner then
cannot push a tick late: normal-priority work waits until the loop sleeps.

The guard against a runaway real-time thread freezing the machine is twofold:
every loop sleeps to each tick's deadline (``Pacer``; a loop that has fallen more
than 50 ms behind yields before every tick), and ``RLIMIT_RTTIME`` bounds the CPU
time a real-time thread may use without blocking (SIGXCPU at the soft limit, SIGKILL
at the hard one); the kernel's own RT throttling (``sched_rt_runtime_us``) stays.

Where it is not permitted (no root, no ``CAP_SYS_NICE``, no ``rtprio`` limit) the
run goes on at normal priority and one line says what was refused and how to grant
it. Lockstep runs never ask: the rig and firmware strictly alternate there.
"""

from __future__ import annotations

import ctypes
import gc
import os
import resource
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from typing import Any

DEFAULT_PRIORITY = 20  # as `chrt -f 20`: above every normal task, below the kernel's own
RTTIME_SOFT_US = 500_000  # a real-time thread that runs 0.5 s without sleeping is a runaway
RTTIME_HARD_US = 1_000_000
SWITCH_INTERVAL_S = 0.0002  # GIL hand-over in a real-time block (CPython's default: 5 ms)
MIN_YIELD_S = 20e-6  # a loop far behind still blocks this long before each tick
_MCL_CURRENT, _MCL_FUTURE, _MCL_ONFAULT = 1, 2, 4

GRANT_HINT = ("grant it with `sudo setcap cap_sys_nice,cap_ipc_lock+ep "
              "$(readlink -f .venv/bin/python)` (cap_ipc_lock also on qemu-system-arm and "
              "build/bin/pivot-sitl for their memory), or give your user an rtprio and memlock "
              "limit in /etc/security/limits.d/pivotrig.conf (`USER - rtprio 50` and "
              "`USER - memlock unlimited`) and log in again; --no-rt runs without asking")


@dataclass(frozen=True)
class RtConfig:
    """What a real-time path asks for: ``enabled=False`` is ``--no-rt``."""

    enabled: bool = True
    priority: int = DEFAULT_PRIORITY

    def __post_init__(self) -> None:
        lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        if not lo <= self.priority <= hi:
            raise ValueError(f"--rt-priority: {self.priority} is outside SCHED_FIFO's "
                             f"{lo}..{hi}")


NO_RT = RtConfig(enabled=False)


@dataclass
class Obtained:
    """What the kernel granted, for ``report.json`` (``timing.sched``) and the summary."""

    policy: str = "SCHED_OTHER"
    priority: int = 0
    memory_locked: bool = False
    requested: bool = False
    refused: list[str] = field(default_factory=list)
    firmware: dict[str, Any] = field(default_factory=dict)
    _warned: bool = field(default=False, repr=False)

    def as_dict(self) -> dict[str, Any]:
        return {"policy": self.policy, "priority": self.priority,
                "memory_locked": self.memory_locked, "requested": self.requested,
                "refused": list(self.refused), "firmware": dict(self.firmware)}

    def warn_refused(self) -> None:
        """One line on stderr naming everything refused and how to grant it (once)."""
        if self.refused and not self._warned:
            self._warned = True
            print(f"pivotrig: real time: refused: {'; '.join(self.refused)}; the run goes on "
                  f"at normal priority; {GRANT_HINT}", file=sys.stderr, flush=True)

    def summary(self) -> str:
        """One line for the run's summary."""
        if not self.requested:
            return "sched: normal priority (--no-rt)"
        if self.policy != "SCHED_FIFO":
            return (f"sched: normal priority (SCHED_FIFO refused), memory "
                    f"{'locked' if self.memory_locked else 'not locked'}")
        mem = "memory locked" if self.memory_locked else "memory not locked"
        fw = ""
        if self.firmware:
            fw = f"; firmware {self.firmware.get('policy')} {self.firmware.get('priority')}"
            if self.firmware.get("memory_locked"):
                fw += ", memory locked"
        return f"sched: {self.policy} {self.priority}, {mem}{fw}"


_LIBC: list[Any] = []


def _libc() -> Any:
    """This process's C library (its own symbols: no ldconfig subprocess to find it)."""
    if not _LIBC:
        _LIBC.append(ctypes.CDLL(None, use_errno=True))
    return _LIBC[0]


def _errtext(err: int) -> str:
    return os.strerror(err) if err else "refused"


def _lock_memory() -> str | None:
    """mlockall(current | future, on fault where the kernel has it); None or why not."""
    libc = _libc()
    for flags in (_MCL_CURRENT | _MCL_FUTURE | _MCL_ONFAULT, _MCL_CURRENT | _MCL_FUTURE):
        if libc.mlockall(flags) == 0:
            return None
        err = ctypes.get_errno()
        if err != 22:  # EINVAL: no MCL_ONFAULT on this kernel, try without
            return _errtext(err)
    return _errtext(ctypes.get_errno())


def _unlock_memory() -> None:
    _libc().munlockall()


_locks = [0]  # real-time blocks in this process holding the memory lock
_freezes = [0]  # ... and the collector's freeze


def can_lock_memory() -> bool:
    """Whether mlockall of a whole process is permitted: CAP_IPC_LOCK, or no memlock limit."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            caps = next(int(ln.split()[1], 16) for ln in f if ln.startswith("CapEff:"))
        if caps & (1 << 14):  # CAP_IPC_LOCK
            return True
    except (OSError, StopIteration, ValueError):
        pass
    return resource.getrlimit(resource.RLIMIT_MEMLOCK)[0] == resource.RLIM_INFINITY


def set_rttime_limit(pid: int = 0, lower_hard: bool = False) -> str | None:
    """Bound a real-time thread's CPU time between blocking calls: SIGXCPU (which ends
    the process) after RTTIME_SOFT_US. pid 0 is this process. ``lower_hard`` also sets the
    SIGKILL limit, for a firmware process the rig started (this process keeps its own hard
    limit: unprivileged, it could not raise it back). None, or why it was refused."""
    try:
        _soft, hard = resource.prlimit(pid, resource.RLIMIT_RTTIME)
        if lower_hard:
            hard = RTTIME_HARD_US if hard == resource.RLIM_INFINITY else min(hard, RTTIME_HARD_US)
        soft = RTTIME_SOFT_US if hard == resource.RLIM_INFINITY else min(RTTIME_SOFT_US, hard)
        resource.prlimit(pid, resource.RLIMIT_RTTIME, (soft, hard))
        return None
    except (ValueError, OSError) as e:
        return str(e)


def fifo_permitted() -> bool:
    """Whether this process may use SCHED_FIFO at all (tried at priority 1, undone)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


def policy_of(pid: int) -> dict[str, Any]:
    """The scheduling policy and priority the kernel reports for pid (0: this thread)."""
    try:
        pol = os.sched_getscheduler(pid)
        prio = os.sched_getparam(pid).sched_priority
    except OSError:
        return {}
    names = {os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR", os.SCHED_OTHER: "SCHED_OTHER"}
    got: dict[str, Any] = {"policy": names.get(pol, str(pol)), "priority": prio}
    if pid:
        got["memory_locked"] = _locked_kb(pid) > 0
    return got


def _locked_kb(pid: int) -> int:
    """VmLck of a process, in kB (0 when unreadable)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            return next((int(ln.split()[1]) for ln in f if ln.startswith("VmLck:")), 0)
    except (OSError, ValueError):
        return 0


@contextmanager
def realtime(cfg: RtConfig, lock_memory: bool = True) -> Iterator[Obtained]:
    """SCHED_FIFO for the calling thread (and locked memory) for the block; restored after.

    Nothing is asked for when ``cfg.enabled`` is false. What was refused is in
    ``refused`` (the caller adds the firmware's, then ``warn_refused()`` says it in one
    line) and the block runs at normal priority."""
    got = Obtained(requested=cfg.enabled)
    if not cfg.enabled:
        yield got
        return
    # a full collection walks every object the process holds, GIL held (~0.1-0.3 s in a
    # pytest worker): move what exists now out of the collector's way for the block
    _freezes[0] += 1
    if _freezes[0] == 1:
        gc.freeze()
    before_switch = sys.getswitchinterval()
    # another thread of this process holding the GIL keeps a woken real-time loop
    # waiting a whole switch interval (5 ms by default): ask it to hand over sooner
    sys.setswitchinterval(min(before_switch, SWITCH_INTERVAL_S))
    before_pol = os.sched_getscheduler(0)
    before_param = os.sched_getparam(0)
    before_rt = resource.getrlimit(resource.RLIMIT_RTTIME)
    locked = False
    why = set_rttime_limit()
    if why is not None:
        got.refused.append(f"RLIMIT_RTTIME: {why}")
    if lock_memory:  # first, at normal priority: it can take a while on a large process
        why = _lock_memory()
        if why is None:
            locked = got.memory_locked = True
            _locks[0] += 1
        else:
            got.refused.append(f"mlockall: {why}")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(cfg.priority))
        got.policy, got.priority = "SCHED_FIFO", cfg.priority
    except OSError as e:
        got.refused.append(f"SCHED_FIFO {cfg.priority}: {e.strerror or e}")
    try:
        yield got
    finally:
        _freezes[0] -= 1
        if _freezes[0] == 0:
            gc.unfreeze()
        sys.setswitchinterval(before_switch)
        if got.policy == "SCHED_FIFO":
            os.sched_setscheduler(0, before_pol, before_param)
        if locked:
            _locks[0] -= 1
            if _locks[0] == 0:
                _unlock_memory()
        with suppress(ValueError, OSError):  # an unprivileged hard limit stays lowered
            resource.setrlimit(resource.RLIMIT_RTTIME, before_rt)


def apply_to_process(pid: int, cfg: RtConfig) -> str | None:
    """SCHED_FIFO at cfg.priority for every thread of process pid (threads it starts
    later inherit it) and the RLIMIT_RTTIME guard; None, or why it was refused.

    Done from outside after the start (no ``preexec_fn``, which is unsafe in a process
    with threads): pivot-sitl is single-threaded, and QEMU is still waiting for the rig
    to connect when it is called, before it has started its vCPU threads."""
    if not cfg.enabled:
        return None
    set_rttime_limit(pid, lower_hard=True)  # refused: each loop still sleeps every tick
    try:
        tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        tids = [pid]
    try:
        for tid in tids:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(cfg.priority))
    except ProcessLookupError:
        return None  # exited meanwhile: its exit is reported elsewhere
    except OSError as e:
        return e.strerror or str(e)
    return None


def firmware_sched(got: Obtained, fw: dict[str, Any], cfg: RtConfig, what: str) -> None:
    """Note what the firmware process got (``policy_of`` its pid; {} for a board, which
    schedules itself) in ``got.firmware``, and a refusal in ``got.refused``."""
    got.firmware = dict(fw)
    if cfg.enabled and fw and fw.get("policy") != "SCHED_FIFO":
        got.refused.append(f"SCHED_FIFO {cfg.priority} for {what}: Operation not permitted")
    if cfg.enabled and fw and fw.get("memory_locked") is False:
        got.refused.append(f"mlockall for {what}")


class Pacer:
    """Wall-clock deadlines t0 + n·period for a real-time loop that cannot run away.

    ``wait(n)`` sleeps to tick n's deadline. A loop a little behind catches up without
    sleeping (a sleep there hands the GIL to another thread of the process for a whole
    switch interval, 5 ms, and the plant would fall further behind); one more than
    ``RUNAWAY_S`` behind (its timing already invalid) yields ``MIN_YIELD_S`` before every
    tick, so a SCHED_FIFO loop that can no longer keep up never holds its CPU. Returns
    (the time it was released, the tick's lateness in microseconds)."""

    RUNAWAY_S = 0.05

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.t0 = time.monotonic()

    def wait(self, n: int) -> tuple[float, int]:
        due = self.t0 + n * self.period_s
        now = time.monotonic()
        if now < due:
            time.sleep(due - now)
            now = time.monotonic()
        elif now - due > self.RUNAWAY_S:
            time.sleep(MIN_YIELD_S)
            now = time.monotonic()
        return now, max(0, int((now - due) * 1e6))


_BUSY = ("import sys, time\n"
         "end = time.monotonic() + float(sys.argv[1])\n"
         "while time.monotonic() < end:\n"
         "    sum(range(1000))\n")


@contextmanager
def busy_load(n: int | None = None, max_s: float = 300.0) -> Iterator[list[int]]:
    """n ordinary busy loops (normal priority; default one per CPU), each bounded to
    max_s by itself and always stopped on leaving the block: the load of a bench laptop
    compiling, or of a shared CI runner. Yields their pids."""
    import subprocess  # start-up: only a load test needs it

    n = n if n is not None else (os.cpu_count() or 1)
    procs = [subprocess.Popen([sys.executable, "-c", _BUSY, str(max_s)],
                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL) for _ in range(n)]
    try:
        yield [p.pid for p in procs]
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()

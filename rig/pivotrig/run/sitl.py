"""Start and stop pivot-sitl, the firmware as a native process."""

from __future__ import annotations

import os
import subprocess
import threading
import time
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING

from pivotrig.errors import FirmwareError
from pivotrig.protocol import REPO_DIR
from pivotrig.run.rtsched import NO_RT, RtConfig, apply_to_process, policy_of

if TYPE_CHECKING:
    from typing_extensions import Self

DEFAULT_BINARY = REPO_DIR / "build" / "bin" / "pivot-sitl"


def find_binary(explicit: str | os.PathLike[str] | None = None) -> Path:
    cand = Path(explicit) if explicit else Path(os.environ.get("PIVOT_SITL", DEFAULT_BINARY))
    if not cand.exists():
        raise FirmwareError(
            f"firmware not built: {cand} does not exist. Build it with `make` in {REPO_DIR} "
            "(or point PIVOT_SITL at a pivot-sitl binary)")
    return cand


class ManagedProcess:
    """The life cycle both firmware processes share (pivot-sitl, QEMU): Popen in
    ``self.proc``, output pump threads in ``self._threads``, and stopping that
    always reaps. ``exit_label`` prefixes exit descriptions ("" or "QEMU ")."""

    exit_label = ""
    proc: subprocess.Popen[bytes] | None
    _threads: list[threading.Thread]
    rt: RtConfig = NO_RT  # real time: SCHED_FIFO for the process (lockstep never)
    rt_refused: str | None = None  # why SCHED_FIFO was refused, if it was

    def sched(self) -> dict[str, object]:
        """The scheduling policy the kernel reports for the process ({} when not running)."""
        return policy_of(self.proc.pid) if self.alive() and self.proc is not None else {}

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wait_exit(self, timeout: float) -> bool:
        """True when the process has exited (waiting up to timeout for it)."""
        if self.proc is None:
            return True
        try:
            self.proc.wait(timeout)
            return True
        except subprocess.TimeoutExpired:
            return False

    def exit_status(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def describe_exit(self) -> str:
        rc = self.exit_status()
        if rc is None:
            return "running" if self.proc is not None else "not started"
        if rc < 0:
            return f"{self.exit_label}killed by signal {-rc}"
        return f"{self.exit_label}exit status {rc}"

    def stop(self, timeout: float = 3.0) -> None:
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for t in self._threads:
            t.join(timeout=1.0)

    def kill(self) -> None:
        """SIGKILL, as a crash or a power cut would."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


class SitlProcess(ManagedProcess):
    """pivot-sitl on free loopback ports; a context manager that always stops it."""

    def __init__(self, binary: str | os.PathLike[str] | None = None, rate_hz: int = 200,
                 lockstep: bool = True, params_file: str | os.PathLike[str] | None = None,
                 mavlink_port: int = 0, can_port: int = 0, extra_args: list[str] | None = None,
                 rt: RtConfig | None = None):
        self.binary = find_binary(binary)
        # real time asks for SCHED_FIFO unless told not to; lockstep never does
        self.rt = NO_RT if lockstep else (rt if rt is not None else RtConfig())
        self.args = [str(self.binary), "--mavlink-port", str(mavlink_port),
                     "--can", f"tcp:127.0.0.1:{can_port}",
                     "--lockstep" if lockstep else "--realtime", "--rate-hz", str(rate_hz)]
        if params_file is not None:
            self.args += ["--params", str(params_file)]
        self.args += extra_args or []
        if self.rt.enabled:
            self.args.append("--mlock")  # its memory locked too, where permitted
        self.proc: subprocess.Popen[bytes] | None = None
        self.mavlink_url = ""
        self.can_channel = ""
        self.stderr_tail: deque[str] = deque(maxlen=50)
        self.stdout_tail: deque[str] = deque(maxlen=50)
        self._threads: list[threading.Thread] = []

    def _pump(self, stream, sink: deque[str]) -> None:
        for raw in iter(stream.readline, b""):
            sink.append(raw.decode("utf-8", "replace").rstrip())
        stream.close()

    def start(self, timeout: float = 10.0) -> Self:
        self.proc = subprocess.Popen(self.args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     stdin=subprocess.DEVNULL)
        t = threading.Thread(target=self._pump, args=(self.proc.stderr, self.stderr_tail),
                             daemon=True)
        t.start()
        self._threads.append(t)
        deadline = time.monotonic() + timeout
        assert self.proc.stdout is not None
        while True:
            line = self.proc.stdout.readline().decode("utf-8", "replace").strip()
            if line:
                self.stdout_tail.append(line)
            if line.startswith("pivot-sitl: mavlink "):
                self.mavlink_url = line.split(" ", 2)[2]
            elif line.startswith("pivot-sitl: can tcp:"):
                self.can_channel = line.split("tcp:", 1)[1]
            elif line == "pivot-sitl: ready":
                break
            if not line and self.proc.poll() is not None:
                self._fail_start("exited before it was ready")
            if time.monotonic() > deadline:
                self.stop()
                raise FirmwareError(f"{self.binary}: not ready after {timeout:.0f} s")
        t = threading.Thread(target=self._pump, args=(self.proc.stdout, self.stdout_tail),
                             daemon=True)
        t.start()
        self._threads.append(t)
        self.rt_refused = apply_to_process(self.proc.pid, self.rt)
        return self

    def _fail_start(self, what: str) -> None:
        assert self.proc is not None
        rc = self.proc.wait()
        for t in self._threads:
            t.join(timeout=1.0)
        err = "; ".join(self.stderr_tail) or "no output"
        raise FirmwareError(f"{self.binary} {what} (exit status {rc}): {err}")

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

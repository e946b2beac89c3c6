"""Run the Cortex-M4 image (firmware/ports/stm32f4) under QEMU's netduinoplus2.

QEMU's ``-serial`` options map in order onto the STM32F405's USARTs: the first
is USART1 (MAVLink), the second USART2 (the CAN link, PCF framing as in SITL).
Both are TCP servers on loopback with ``wait=on``: QEMU holds the CPU until the
rig has connected to both, in that order (MAVLink first), so nothing is lost.
The firmware's first bytes are a boot STATUSTEXT; :meth:`QemuProcess.wait_ready`
waits for it before the rig sends anything (a UART drops what arrives before
the firmware has enabled it).

Lockstep or real time, and the control rate, reach the firmware as an 8-byte
boot configuration that QEMU's generic loader writes to the start of SRAM
(``firmware/ports/stm32f4/boot.h``).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

from pivotrig.errors import FirmwareError
from pivotrig.protocol import REPO_DIR
from pivotrig.run.rtsched import NO_RT, RtConfig, apply_to_process, can_lock_memory
from pivotrig.run.sitl import ManagedProcess

DEFAULT_IMAGE = REPO_DIR / "build-m4" / "pivot-m4.elf"
DEFAULT_BENCH_IMAGE = REPO_DIR / "build-m4" / "pivot-m4-bench.elf"
BOOT_CFG_ADDR = 0x20000000
BOOT_MAGIC_LOCKSTEP = 0x4B434F4C  # "LOCK", firmware/ports/stm32f4/boot.h
BOOT_BANNER = "pivot-fw"
MACHINE = "netduinoplus2"


def find_qemu(explicit: str | None = None) -> str:
    """The qemu-system-arm executable (PIVOT_QEMU overrides), or FirmwareError."""
    name = explicit or os.environ.get("PIVOT_QEMU", "qemu-system-arm")
    path = shutil.which(name)
    if path is None:
        raise FirmwareError(f"{name} not found: install the Debian package qemu-system-arm "
                            "(`make deps`) or point PIVOT_QEMU at it")
    return path


def find_image(explicit: str | os.PathLike[str] | None = None,
               default: Path = DEFAULT_IMAGE, env: str = "PIVOT_M4_ELF") -> Path:
    cand = Path(explicit) if explicit else Path(os.environ.get(env, default))
    if not cand.exists():
        raise FirmwareError(
            f"M4 image not built: {cand} does not exist. Build it with `make firmware-m4` in "
            f"{REPO_DIR} (or point {env} at an image)")
    return cand


def free_port() -> int:
    """A port the OS had free on 127.0.0.1 a moment ago (QEMU binds it next)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def boot_loader_arg(lockstep: bool, rate_hz: int) -> str:
    magic = BOOT_MAGIC_LOCKSTEP if lockstep else 0
    return (f"loader,addr=0x{BOOT_CFG_ADDR:08X},"
            f"data=0x{(rate_hz & 0xFFFFFFFF) << 32 | magic:016X},data-len=8")


class QemuProcess(ManagedProcess):
    """qemu-system-arm running pivot-m4.elf with both UARTs on free loopback ports.

    A context manager that always stops QEMU. ``mavlink_url`` and ``can_channel``
    are valid after :meth:`start`; connect MAVLink first, then CAN.
    """

    START_TRIES = 3  # a port picked free can be taken before QEMU binds it
    exit_label = "QEMU "

    def __init__(self, image: str | os.PathLike[str] | None = None, rate_hz: int = 200,
                 lockstep: bool = True, qemu: str | None = None,
                 extra_args: list[str] | None = None, rt: RtConfig | None = None) -> None:
        if not 10 <= rate_hz <= 2000:
            raise ValueError(f"rate_hz {rate_hz}: the M4 firmware runs at 10..2000 Hz")
        self.image = find_image(image)
        self.qemu = find_qemu(qemu)
        self.rate_hz = rate_hz
        self.lockstep = lockstep
        # real time: SCHED_FIFO for QEMU's threads, its memory locked where permitted
        self.rt = NO_RT if lockstep else (rt if rt is not None else RtConfig())
        self.extra_args = list(extra_args or [])
        self.proc: subprocess.Popen[bytes] | None = None
        self.args: list[str] = []
        self.mavlink_url = ""
        self.can_channel = ""
        self.stderr_tail: deque[str] = deque(maxlen=50)
        self._listening = threading.Event()
        self._threads: list[threading.Thread] = []

    def _command(self, p_mav: int, p_can: int) -> list[str]:
        return [self.qemu, "-M", MACHINE, "-nographic", "-monitor", "none",
                "-serial", f"tcp:127.0.0.1:{p_mav},server=on,wait=on,nodelay=on",
                "-serial", f"tcp:127.0.0.1:{p_can},server=on,wait=on,nodelay=on",
                "-device", boot_loader_arg(self.lockstep, self.rate_hz),
                "-kernel", str(self.image), *self._mem_lock(), *self.extra_args]

    def _mem_lock(self) -> list[str]:
        """QEMU's own mlockall (it exits when refused, so only where permitted), with a
        32 MB translation cache: the 1 GiB default would be locked (resident) whole."""
        if not (self.rt.enabled and can_lock_memory()):
            return []
        return ["-overcommit", "mem-lock=on", "-accel", "tcg,tb-size=32"]

    def _pump(self, stream: Any, sink: deque[str]) -> None:
        for raw in iter(stream.readline, b""):
            line = raw.decode("utf-8", "replace").rstrip()
            sink.append(line)
            if "waiting for connection" in line:
                self._listening.set()
        stream.close()

    def start(self, timeout: float = 10.0) -> QemuProcess:
        for attempt in range(self.START_TRIES):
            p_mav, p_can = free_port(), free_port()
            while p_can == p_mav:
                p_can = free_port()
            self.args = self._command(p_mav, p_can)
            self._listening.clear()
            self.stderr_tail.clear()
            self.proc = subprocess.Popen(self.args, stdin=subprocess.DEVNULL,
                                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            t = threading.Thread(target=self._pump, args=(self.proc.stderr, self.stderr_tail),
                                 daemon=True)
            t.start()
            self._threads.append(t)
            deadline = time.monotonic() + timeout
            while not self._listening.is_set() and self.proc.poll() is None:
                if time.monotonic() > deadline:
                    self.stop()
                    raise FirmwareError(f"{self.qemu}: not listening on 127.0.0.1:{p_mav} "
                                        f"after {timeout:.0f} s: {self._err()}")
                self._listening.wait(0.01)
            if self._listening.is_set():
                # QEMU waits for the rig now, before its vCPU thread exists: they inherit it
                self.rt_refused = apply_to_process(self.proc.pid, self.rt)
                self.mavlink_url = f"tcp:127.0.0.1:{p_mav}"
                self.can_channel = f"127.0.0.1:{p_can}"
                return self
            rc = self.proc.wait()
            t.join(timeout=1.0)
            if "in use" in self._err() and attempt + 1 < self.START_TRIES:
                continue
            raise FirmwareError(f"{self.qemu} exited before it was ready (exit status {rc}): "
                                f"{self._err()}; command: {' '.join(self.args)}")
        raise FirmwareError("unreachable")  # pragma: no cover

    def _err(self) -> str:
        return "; ".join(line for line in self.stderr_tail
                         if "waiting for connection" not in line) or "no output"

    def wait_ready(self, link: Any, timeout: float = 10.0) -> list[Any]:
        """Wait for the boot STATUSTEXT on the MAVLink link (both links connected).
        Returns the messages seen on the way; FirmwareError if none came."""
        seen: list[Any] = []
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if not self.alive():
                raise FirmwareError(f"QEMU stopped during boot ({self.describe_exit()}): "
                                    f"{self._err()}")
            for m in link.poll(0.05):
                seen.append(m)
                if m.get_type() == "STATUSTEXT":
                    text = m.text if isinstance(m.text, str) else m.text.decode("ascii", "replace")
                    if text.startswith(BOOT_BANNER):
                        return seen
        raise FirmwareError(f"{self.image.name} under QEMU sent no boot message within "
                            f"{timeout:.0f} s on {self.mavlink_url}")

    def __enter__(self) -> QemuProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def run_bench_image(image: str | os.PathLike[str] | None = None, timeout: float = 600.0,
                    qemu: str | None = None) -> str:
    """Run the bench image with -icount shift=0 and semihosting; its output text."""
    elf = find_image(image, DEFAULT_BENCH_IMAGE, "PIVOT_M4_BENCH_ELF")
    args = [find_qemu(qemu), "-M", MACHINE, "-nographic", "-monitor", "none",
            "-serial", "null", "-serial", "null", "-icount", "shift=0",
            "-semihosting-config", "enable=on,target=native", "-kernel", str(elf)]
    try:
        done = subprocess.run(args, stdin=subprocess.DEVNULL, capture_output=True,
                              timeout=timeout, check=False)
    except subprocess.TimeoutExpired as e:
        raise FirmwareError(f"{elf.name}: no result within {timeout:.0f} s under QEMU") from e
    out = done.stdout.decode("utf-8", "replace") + done.stderr.decode("utf-8", "replace")
    if done.returncode != 0:
        raise FirmwareError(f"{elf.name} under QEMU: exit status {done.returncode}: {out.strip()}")
    return out

"""Where the firmware runs, behind one declared interface (:class:`Target`).

The runners (lockstep.py, realtime.py) talk to a target only through :class:`Target`;
:class:`ProcessTarget` gives the defaults, so a target says only what differs.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from pivotrig.errors import RigError
from pivotrig.io.can import PivotTcpLink
from pivotrig.io.mavlink import MavLink
from pivotrig.run.board import preflight
from pivotrig.run.qemu import QemuProcess
from pivotrig.run.rtsched import RtConfig
from pivotrig.run.sitl import SitlProcess

if TYPE_CHECKING:
    from can import BusABC


class Target(Protocol):
    """What a runner needs of the place the firmware runs."""

    name: str
    telemetry_hz_max: int  # the most PIVOT_STATUS per second its link carries
    pot_hz_max: int | None  # real time: the most POT_FEEDBACK per second (None: any)

    def start(self) -> tuple[str, str]:
        """Start the firmware; (MAVLink URL, CAN channel)."""
        ...

    def restart(self) -> tuple[str, str]:
        """After a crash: start it again; (MAVLink URL, CAN channel)."""
        ...

    def alive(self) -> bool: ...

    def kill(self) -> None: ...

    def wait_exit(self, timeout: float) -> bool:
        """True when the firmware has exited (waiting up to timeout for it)."""
        ...

    def describe_exit(self) -> str: ...

    def stop(self) -> None: ...

    def open_bus(self, channel: str, python_can: bool = True) -> BusABC | PivotTcpLink:
        """The CAN bus on the channel start() named: a python-can bus, or where the target
        has one and python_can is False, its PivotTcpLink (the lockstep tick path)."""
        ...

    def wait_ready(self, link: MavLink) -> list[Any]:
        """After both links are up: the messages the firmware sent while booting."""
        ...

    def firmware_pid(self) -> int | None:
        """The process to pin beside the rig's loop in lockstep (None: do not pin)."""
        ...

    def preflight(self, link: MavLink) -> list[str]:
        """Before anything moves: check the firmware against the bench profile (RigError
        on a mismatch); what was checked, for the operator."""
        ...

    def sched(self) -> dict[str, Any]:
        """Real time: the firmware process's scheduling policy as the kernel reports it
        ({} where the rig does not run the firmware)."""
        ...

    remote_ok: bool  # its MAVLink URL was named by the user (a board): any address


class ProcessTarget:
    """A firmware in a local process (pivot-sitl, QEMU): start, restart after a
    crash, watch and stop it; the defaults of :class:`Target`. Subclasses say how
    to make the process."""

    name = "process"
    telemetry_hz_max = 1000
    pot_hz_max: int | None = None
    profile: dict[str, Any] | None = None  # a bench profile to check the firmware against
    remote_ok = False  # the rig starts it on loopback
    proc: Any

    def _new_proc(self) -> Any:
        raise NotImplementedError

    def start(self) -> tuple[str, str]:
        self.proc.start()
        return self.proc.mavlink_url, self.proc.can_channel

    def restart(self) -> tuple[str, str]:
        self.proc.stop()
        self.proc = self._new_proc()
        return self.start()

    def alive(self) -> bool:
        return self.proc.alive()

    def kill(self) -> None:
        self.proc.kill()

    def wait_exit(self, timeout: float) -> bool:
        """True when the firmware has exited (waiting up to timeout for it)."""
        return self.proc.wait_exit(timeout)

    def describe_exit(self) -> str:
        return self.proc.describe_exit()

    def stop(self) -> None:
        self.proc.stop()

    def open_bus(self, channel: str, python_can: bool = True) -> BusABC | PivotTcpLink:
        if not python_can:
            return PivotTcpLink(channel=channel)
        from pivotrig.io.can import PivotTcpBus  # python-can loads here

        return PivotTcpBus(channel=channel)

    def wait_ready(self, link: MavLink) -> list[Any]:
        return []

    def firmware_pid(self) -> int | None:
        return None

    def preflight(self, link: MavLink) -> list[str]:
        return preflight(link, self.profile) if self.profile else []

    def sched(self) -> dict[str, Any]:
        return self.proc.sched()


class FirmwareTarget(ProcessTarget):
    """Where the firmware runs: a pivot-sitl process (lockstep).

    Its parameter storage is a file that outlives the process, as flash
    outlives a reset: a restart after a crash finds the params it had.
    """

    name = "sitl"
    telemetry_hz_max = 1000

    def __init__(self, rate_hz: int, binary: str | None = None,
                 params_file: str | os.PathLike[str] | None = None,
                 signing_key: bytes | None = None, lockstep: bool = True,
                 rt: RtConfig | None = None) -> None:
        self.rate_hz = rate_hz
        self.binary = binary
        self.lockstep = lockstep
        self.rt = rt
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        if params_file is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="pivot-params-")
            params_file = Path(self._tmp.name) / "params.bin"
        self.params_file = params_file
        self.extra = ["--signing-key", signing_key.hex()] if signing_key else []
        self.proc = self._new_proc()

    def _new_proc(self) -> SitlProcess:
        return SitlProcess(binary=self.binary, rate_hz=self.rate_hz, lockstep=self.lockstep,
                           params_file=self.params_file, extra_args=self.extra, rt=self.rt)

    def firmware_pid(self) -> int | None:
        popen = self.proc.proc
        return popen.pid if popen is not None else None

    def stop(self) -> None:
        self.proc.stop()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


class QemuTarget(ProcessTarget):
    """Where the firmware runs: the Cortex-M4 image under QEMU netduinoplus2 (lockstep).

    Same interface as FirmwareTarget. QEMU's UARTs take ~10 kB/s towards the
    firmware (one byte per main-loop pass): a 200 Hz tick (24 CAN bytes) costs
    ~2.5 ms, so lockstep runs at ~2x real time. Bytes from the firmware are not
    held back (one write per byte): telemetry at 10 or 50 Hz makes no measurable
    difference, and a rate below 50 Hz puts setpoint steps between telemetry samples
    (report artifacts), so the cap is the default rate. Parameters live in RAM
    under QEMU (ports/stm32f4/storage.c): they do not survive a restart.
    """

    name = "qemu"
    telemetry_hz_max = 50
    pot_hz_max = 200  # real time: POT_FEEDBACK at 1 kHz would fill the ~10 kB/s UART

    def __init__(self, rate_hz: int, image: str | None = None, lockstep: bool = True,
                 rt: RtConfig | None = None) -> None:
        self.rate_hz = rate_hz
        self.image = image
        self.lockstep = lockstep
        self.rt = rt
        self.proc = self._new_proc()

    def _new_proc(self) -> QemuProcess:
        return QemuProcess(image=self.image, rate_hz=self.rate_hz, lockstep=self.lockstep,
                           rt=self.rt)

    def wait_ready(self, link: MavLink) -> list[Any]:
        """After both links are connected: the boot messages (see qemu.py)."""
        return self.proc.wait_ready(link)


TARGETS = ("sitl", "qemu")


def make_target(kind: str, rate_hz: int, binary: str | None = None,
                params_file: str | os.PathLike[str] | None = None,
                signing_key: bytes | None = None) -> FirmwareTarget | QemuTarget:
    """A target by name: sitl (binary = pivot-sitl) or qemu (binary = the M4 ELF)."""
    if kind == "sitl":
        return FirmwareTarget(rate_hz, binary=binary, params_file=params_file,
                              signing_key=signing_key)
    if kind == "qemu":
        if signing_key is not None or params_file is not None:
            raise RigError("target qemu: signing keys and params files are SITL options")
        return QemuTarget(rate_hz, image=binary)
    raise RigError(f"target must be one of {', '.join(TARGETS)}, got {kind!r}")

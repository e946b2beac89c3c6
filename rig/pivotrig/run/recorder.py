"""Record what a ground station sends to a real-time SITL as a session (``pivotrig record``).

:class:`TlogRecorder` is a loopback proxy that logs every MAVLink frame both ways as a
tlog; :func:`record` runs SITL and the plant in real time behind it.
"""

from __future__ import annotations

import select
import signal
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pivotrig.errors import RigError
from pivotrig.io.can import PivotTcpBus, open_can
from pivotrig.io.scenario import FirmwareConfig, PlantConfig, load_scenario
from pivotrig.io.session import load_session
from pivotrig.protocol import mav
from pivotrig.report.outputs import atomic_dir, write_json
from pivotrig.run.calibrate import JigPlant
from pivotrig.run.realtime import RealtimePlant
from pivotrig.run.rtsched import RtConfig
from pivotrig.run.sitl import SitlProcess
from pivotrig.sim.plant import Plant

if TYPE_CHECKING:
    from typing_extensions import Self


class TlogRecorder:
    """A loopback TCP proxy between a ground station and the firmware's MAVLink port that
    logs every complete MAVLink frame, both ways, as a tlog (wall-clock stamps): what a
    driver sent (MANUAL_CONTROL, DO_SET_MODE) replays later with ``pivotrig replay``.

    The ground station connects to ``tcp:127.0.0.1:<port>`` (port 0: OS-assigned, see
    ``port`` after start()); one client at a time, bytes forwarded unchanged."""

    def __init__(self, upstream_url: str, tlog_path: str | Path, listen_port: int = 0) -> None:
        kind, _, rest = upstream_url.partition(":")
        host, _, port = rest.rpartition(":")
        if kind != "tcp" or host not in ("127.0.0.1", "localhost"):
            raise RigError(f"{upstream_url}: the recorder proxies loopback tcp:127.0.0.1:PORT only")
        self.upstream = (host, int(port))
        self.path = Path(tlog_path)
        self.listen_port = listen_port
        self.port = 0
        self.frames = {"gcs": 0, "firmware": 0}
        self.manual_control = 0
        self._stop = False
        self._threads: list[Any] = []
        self._srv: Any = None
        self._file: Any = None
        self._lock = threading.Lock()

    def start(self) -> Self:
        self._file = open(self.path, "wb")  # noqa: SIM115 (closed in stop())
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            srv.bind(("127.0.0.1", self.listen_port))
        except OSError as e:
            srv.close()
            raise RigError(f"tcp:127.0.0.1:{self.listen_port}: cannot listen for the ground "
                           f"station: {e.strerror or e}") from e
        srv.listen(1)
        srv.settimeout(0.2)
        self._srv = srv
        self.port = srv.getsockname()[1]
        t = threading.Thread(target=self._serve, daemon=True)
        t.start()
        self._threads.append(t)
        return self

    def _log(self, who: str, parser: Any, data: bytes) -> None:
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:
            return
        now_us = int(time.time() * 1e6)
        with self._lock:
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    continue
                self._file.write(struct.pack(">Q", now_us) + bytes(m.get_msgbuf()))
                self.frames[who] += 1
                if who == "gcs" and m.get_type() == "MANUAL_CONTROL":
                    self.manual_control += 1

    def _serve(self) -> None:
        while not self._stop:
            try:
                cli, _ = self._srv.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            try:
                up = socket.create_connection(self.upstream, timeout=5.0)
            except OSError:
                cli.close()
                continue
            for s in (cli, up):
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            parsers = {"gcs": mav.MAVLink(None), "firmware": mav.MAVLink(None)}
            for p in parsers.values():
                p.robust_parsing = True
            peer = {cli: (up, "gcs"), up: (cli, "firmware")}
            try:
                while not self._stop:
                    ready, _, _ = select.select([cli, up], [], [], 0.2)
                    done = False
                    for s in ready:
                        data = s.recv(65536)
                        if not data:
                            done = True
                            break
                        other, who = peer[s]
                        other.sendall(data)
                        self._log(who, parsers[who], data)
                    if done:
                        break
            except OSError:
                pass
            finally:
                cli.close()
                up.close()

    def stop(self) -> None:
        self._stop = True
        if self._srv is not None:
            self._srv.close()
        for t in self._threads:
            t.join(timeout=2.0)
        if self._file is not None:
            with self._lock:
                self._file.close()
            self._file = None

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


@dataclass
class Recording:
    out_dir: Path
    duration_s: float
    frames: dict[str, int]
    manual_control: int


def sitl_settings(scenario: str | None) -> tuple[FirmwareConfig, PlantConfig, int]:
    """(firmware, plant, lft) for a real-time SITL: a scenario's, else the defaults."""
    fw, plant_cfg = FirmwareConfig(), PlantConfig()
    if scenario:
        scn = load_scenario(scenario)
        fw, plant_cfg = scn.firmware, scn.plant
    return fw, plant_cfg, plant_cfg.lft if plant_cfg.lft is not None else fw.lft


@contextmanager
def realtime_sitl(scenario: str | None, firmware: str | None, params: str | None,
                  mavlink_port: int = 0, jig: bool = False, rt: RtConfig | None = None,
                  signing_key: bytes | None = None
                  ) -> Iterator[tuple[SitlProcess, RealtimePlant, FirmwareConfig]]:
    """pivot-sitl against the wall clock with the plant on its CAN link (``pivotrig sitl``
    and ``pivotrig record``); jig: an alignment jig holds the pivots (calibrate.py); rt:
    the real-time scheduling both ask for; signing_key: the firmware signs and checks."""
    fw, plant_cfg, lft = sitl_settings(scenario)
    extra = ["--signing-key", signing_key.hex()] if signing_key else None
    with SitlProcess(binary=firmware, rate_hz=fw.rate_hz, lockstep=False,
                     mavlink_port=mavlink_port, params_file=params, rt=rt,
                     extra_args=extra) as proc, \
            _realtime_plant(PivotTcpBus(channel=proc.can_channel), plant_cfg, lft, jig,
                            rt) as plant_rt:
        yield proc, plant_rt, fw


@contextmanager
def realtime_board(can_spec: str, scenario: str | None, jig: bool = False,
                   rt: RtConfig | None = None) -> Iterator[RealtimePlant]:
    """The plant in real time on a board's CAN bus (``pivotrig sitl --target board``):
    the board runs its own firmware, parameters and clock; the scenario gives only the
    plant's settings."""
    _fw, plant_cfg, lft = sitl_settings(scenario)
    with _realtime_plant(open_can(can_spec), plant_cfg, lft, jig, rt) as plant_rt:
        yield plant_rt


@contextmanager
def _realtime_plant(bus: Any, plant_cfg: PlantConfig, lft: int, jig: bool,
                    rt: RtConfig | None) -> Iterator[RealtimePlant]:
    """A RealtimePlant on bus (shut down after it); jig: an alignment jig holds it."""
    try:
        plant = JigPlant(plant_cfg, lft) if jig else Plant(plant_cfg, lft)
        yield RealtimePlant(plant, bus, rt=rt)
    finally:
        bus.shutdown()


def run_until_stopped(rt: RealtimePlant, duration_s: float | None,
                      on_start: Callable[[Any], None] | None = None) -> None:
    """Run the plant until duration_s, SIGINT or SIGTERM; the old handlers come back;
    on_start(what the loop's scheduling got) once it runs."""

    def _stop(*_: object) -> None:
        rt.stop()

    old = [signal.signal(signal.SIGINT, _stop), signal.signal(signal.SIGTERM, _stop)]
    try:
        rt.run(duration_s=duration_s, on_start=on_start)
    finally:
        signal.signal(signal.SIGINT, old[0])
        signal.signal(signal.SIGTERM, old[1])


def record(out_dir: str | Path, mavlink_port: int = 5760, scenario: str | None = None,
           params: str | None = None, firmware: str | None = None,
           duration_s: float | None = None,
           on_ready: Callable[[SitlProcess, TlogRecorder, FirmwareConfig], None] | None = None,
           rt: RtConfig | None = None, signing_key: bytes | None = None,
           on_start: Callable[[Any], None] | None = None,
           around: Callable[[SitlProcess, RealtimePlant], AbstractContextManager[Any]]
           | None = None) -> Recording:
    """Real-time SITL + plant, with a recording proxy where the ground station connects;
    DIR/session.tlog and DIR/session.json, in place only when the recording reads back.
    around(proc, plant): a context held while the plant runs (a live view)."""
    out = Path(out_dir)
    with atomic_dir(out, "record") as staging:
        tlog = staging / "session.tlog"
        with realtime_sitl(scenario, firmware, params, rt=rt, signing_key=signing_key) as (
                proc, plant_rt, fw), \
                TlogRecorder(proc.mavlink_url, tlog, mavlink_port) as rec:
            if on_ready is not None:
                on_ready(proc, rec, fw)
            with around(proc, plant_rt) if around is not None else nullcontext():
                run_until_stopped(plant_rt, duration_s, on_start)
        session = load_session(tlog)  # an empty or unreadable recording is an error
        write_json(staging / "session.json", {
            "frames": rec.frames, "manual_control": rec.manual_control,
            "duration_s": session.duration_s, "start_mode": session.mode,
            "mode_events": len(session.events), "firmware": fw.__dict__ | {"params": fw.params},
        })
    return Recording(out, session.duration_s, rec.frames, rec.manual_control)

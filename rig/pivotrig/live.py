"""Live view: a run's topics on a Foxglove WebSocket server while it goes (issue 15).

``pivotrig run|replay|sitl|record ... --live [PORT]`` serves the bag's topics (same names,
types and CDR bytes as ``bag.py`` writes, ``ros2msg`` schemas) on a ``foxglove-sdk``
server on loopback. Message ``logTime`` = header stamp = firmware time, and the server
broadcasts that time (the ``time`` capability), so a viewer's clock follows the run.

The feed is a ``record.tapped`` callback: every row a RunRecord appends goes through
``LiveFeed``, so the tick loops do not know about the view. With no clients subscribed
nothing is encoded. Without ``--live-pace`` each topic is thinned to at most one message
per ``MIN_INTERVAL_S`` of wall time (diagnostics are never thinned), so a lockstep run
keeps its speed. The SDK queues per client and drops the oldest data for a slow client:
``log()`` never blocks the run.

``foxglove-sdk`` is the ``live`` extra; without it ``--live`` is a one-line RigError.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from .bag import (
    DRIVE_NAMES,
    PIVOT_NAMES,
    TOPICS,
    TYPESTORE,
    _stride,
    ack_status,
    encode_diagnostics,
    encode_joint_state,
    encode_joy,
    encode_odometry,
    flags_status,
    statustext_status,
)
from .errors import RigError
from .record import RunRecord, tapped

DEFAULT_PORT = 8765
HOST = "127.0.0.1"  # loopback only
MIN_INTERVAL_S = 0.01  # unpaced: at most 100 messages/s of each topic reach a viewer
EXTRA = "live"
MISSING_SDK = (f"--live needs the foxglove-sdk package: install the rig's '{EXTRA}' extra "
               f"(pip install -e '.[{EXTRA}]')")


def sdk() -> Any:
    """The foxglove module, or a RigError naming the extra."""
    try:
        import foxglove
    except ImportError:
        raise RigError(MISSING_SDK) from None
    return foxglove


def add_live_args(p: argparse.ArgumentParser, pace: bool = True) -> None:
    """--live [PORT] (and --live-pace F on lockstep commands)."""
    p.add_argument("--live", nargs="?", type=int, const=DEFAULT_PORT, default=None,
                   metavar="PORT", help=f"serve the run on a Foxglove WebSocket on {HOST} "
                   f"(default port {DEFAULT_PORT}); needs the '{EXTRA}' extra")
    if pace:
        p.add_argument("--live-pace", type=float, default=None, metavar="F",
                       help="with --live: run the lockstep run at F x real time for watching "
                       "(default: full speed, feed thinned)")


def check_live_args(args: argparse.Namespace) -> None:
    pace = getattr(args, "live_pace", None)
    if pace is not None:
        if args.live is None:
            raise RigError("--live-pace needs --live")
        if not pace > 0:
            raise RigError(f"--live-pace {pace:g}: expected a factor > 0")
    if args.live is not None and not 0 <= args.live <= 65535:
        raise RigError(f"--live {args.live}: expected a TCP port 0..65535")


def _schema_text(msgtype: str) -> bytes:
    text, _ = TYPESTORE.generate_msgdef(msgtype, ros_version=2)
    return text.encode()


class LiveServer:
    """A Foxglove WebSocket server with one ``cdr`` channel per bag topic.

    ``listener`` (a foxglove ServerListener) adds the clientPublish and parameters
    capabilities. Port in use, or any other bind failure: RigError.
    """

    def __init__(self, port: int = DEFAULT_PORT, listener: Any = None) -> None:
        fg = sdk()
        from foxglove.websocket import Capability

        self.context = fg.Context()
        caps = [Capability.Time]
        kw: dict[str, Any] = {}
        if listener is not None:
            caps += [Capability.ClientPublish, Capability.Parameters]
            kw = {"server_listener": listener, "supported_encodings": ["cdr", "json"]}
        try:
            self.server = fg.start_server(name="pivotrig", host=HOST, port=port,
                                          capabilities=caps, context=self.context, **kw)
        except RuntimeError as e:  # the SDK's FoxgloveError (bind failed, port in use)
            raise RigError(f"--live {port}: cannot serve on {HOST}:{port}: {e}") from None
        self.port = self.server.port
        self.channels = {
            topic: fg.Channel(topic, message_encoding="cdr", context=self.context,
                              schema=fg.Schema(name=msgtype, encoding="ros2msg",
                                               data=_schema_text(msgtype)))
            for topic, msgtype in TOPICS.items()}

    def wanted(self, topic: str) -> bool:
        """Has any client subscribed to the topic?"""
        return bool(self.channels[topic].has_sinks())

    def publish(self, topic: str, t_us: int, data: bytes) -> None:
        self.channels[topic].log(data, log_time=t_us * 1000)

    def broadcast_time(self, t_us: int) -> None:
        self.server.broadcast_time(t_us * 1000)

    def stop(self) -> None:
        self.server.stop()


class LiveFeed:
    """record.Tap: each recorded row -> the server, thinned, paced with ``pace``."""

    def __init__(self, server: LiveServer, pace: float | None = None) -> None:
        self.server = server
        self.pace = pace
        self.min_interval_s = 0.0 if pace else MIN_INTERVAL_S
        self._last: dict[str, float] = dict.fromkeys((*TOPICS, "time"), float("-inf"))
        self._flags: int | None = None
        self._t0_wall: float | None = None
        self._time_us = -1

    def __call__(self, record: RunRecord, table: str, row: tuple[Any, ...]) -> None:
        getattr(self, "_" + table)(record, row)

    def _due(self, topic: str, now: float) -> bool:
        if now - self._last[topic] < self.min_interval_s or not self.server.wanted(topic):
            return False
        self._last[topic] = now
        return True

    def _time(self, t_us: int) -> None:
        if t_us > self._time_us:
            self._time_us = t_us
            self.server.broadcast_time(t_us)

    def _diag(self, t_us: int, status: Any) -> None:
        if self.server.wanted("/diagnostics"):
            self.server.publish("/diagnostics", t_us, encode_diagnostics(t_us, [status]))

    def _telemetry(self, record: RunRecord, row: tuple[Any, ...]) -> None:
        t = row[0]
        if len(record.telemetry) == 1:
            self._flags = None  # a fresh record (a real-time run clears its warm-up)
        if row[6] != self._flags:
            self._flags = row[6]
            self._diag(t, flags_status(row[6]))
        now = time.monotonic()
        pub = self.server.publish
        if self._due("/pivot/setpoint", now):
            pub("/pivot/setpoint", t, encode_joint_state(t, PIVOT_NAMES, row[1]))
        if self._due("/pivot/estimate", now):
            pub("/pivot/estimate", t, encode_joint_state(t, PIVOT_NAMES, row[2]))
        if self._due("/drive/command", now):
            pub("/drive/command", t, encode_joint_state(t, DRIVE_NAMES, (), row[5]))
        if now - self._last["time"] >= self.min_interval_s:
            self._last["time"] = now
            self._time(t)

    def _truth(self, record: RunRecord, row: tuple[Any, ...]) -> None:
        t = row[0]
        if self.pace:
            self._wait(t)
        # the bag keeps truth[::stride], stride from the telemetry rate: serve the same rows
        i = len(record.truth) - 1
        if i and (len(record.telemetry) < 2 or i % _stride(record.telemetry, record.truth)):
            return
        if self._due("/pivot/truth", time.monotonic()):
            self.server.publish("/pivot/truth", t, encode_joint_state(t, PIVOT_NAMES, row[1]))

    def _wait(self, t_us: int) -> None:
        """Hold the run at pace x real time (sim time t_us is due at t0 + t/pace)."""
        now = time.monotonic()
        if self._t0_wall is None:
            self._t0_wall = now - t_us * 1e-6 / self.pace  # type: ignore[operator]
        ahead = self._t0_wall + t_us * 1e-6 / self.pace - now  # type: ignore[operator]
        if ahead > 0:
            time.sleep(ahead)

    def _odom(self, record: RunRecord, row: tuple[Any, ...]) -> None:
        if self._due("/robot/odom", time.monotonic()):
            self.server.publish("/robot/odom", row[0], encode_odometry(*row))

    def _joy(self, record: RunRecord, row: tuple[Any, ...]) -> None:
        if self._due("/joy", time.monotonic()):
            self.server.publish("/joy", row[0], encode_joy(row[0], row[1:]))

    def _statustext(self, record: RunRecord, row: tuple[Any, ...]) -> None:
        self._diag(row[0], statustext_status(row[1], row[2]))

    def _acks(self, record: RunRecord, row: tuple[Any, ...]) -> None:
        self._diag(row[0], ack_status(row[1], row[2]))


@contextmanager
def serving(args: argparse.Namespace) -> Iterator[LiveServer | None]:
    """For a command's whole run: a LiveServer fed from every RunRecord (args.live set),
    else nothing at all."""
    if getattr(args, "live", None) is None:
        yield None
        return
    check_live_args(args)
    server = LiveServer(args.live)
    print(f"pivotrig: live view on ws://{HOST}:{server.port} (Foxglove: Open connection, "
          "Foxglove WebSocket; layout docs/foxglove-layout.json)", flush=True)
    try:
        with tapped(LiveFeed(server, getattr(args, "live_pace", None))):
            yield server
    finally:
        server.stop()

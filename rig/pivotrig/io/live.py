"""Live view: a run's topics on a Foxglove WebSocket server while it goes (issue 15).

``pivotrig run|replay|sitl|record ... --live [PORT]`` serves the bag's topics (same names,
types and CDR bytes as ``io/bag.py`` writes, ``ros2msg`` schemas) on a ``foxglove-sdk``
server on loopback. Message ``logTime`` = header stamp = firmware time, and the server
broadcasts that time (the ``time`` capability), so a viewer's clock follows the run.

The feed is a ``io.record.tapped`` callback (``LiveFeed``): a RunRecord calls it when a
truth row reaches the time it asked for, and it reads what is new in the record's
tables, so the tick loops do not know about the view and a tick costs one comparison.
Without ``--live-pace`` a lockstep run keeps its speed: the feed looks once per 20 ms of
run time and sends the latest row of each topic at most ~60 times a wall second
(diagnostics are never thinned); with no clients subscribed nothing is encoded. The SDK
queues per client and drops the oldest data for a slow client: ``log()`` never blocks
the run.

``foxglove-sdk`` is the ``live`` extra; without it ``--live`` is a one-line RigError.
"""

from __future__ import annotations

import json
import math
import os
import struct
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from typing import TYPE_CHECKING, Any

from pivotrig import timing
from pivotrig.errors import LinkError, RigError
from pivotrig.io.bag import TOPICS, ack_status, flags_status, statustext_status, time_stride
from pivotrig.io.cdr import (
    DRIVE_NAMES,
    PIVOT_NAMES,
    TYPESTORE,
    decode_joy,
    decode_twist,
    encode_diagnostics,
    encode_joint_state,
    encode_joy,
    encode_odometry,
)
from pivotrig.io.mavlink import MavLink
from pivotrig.io.record import RunRecord, tapped
from pivotrig.protocol import CAL_PARAM5, mav

if TYPE_CHECKING:
    from typing_extensions import Self

HOST = "127.0.0.1"  # loopback only
RATE_HZ = 60.0  # unpaced: at most ~60 messages/s of each topic reach a viewer
CHECK_US = 20_000  # unpaced: the feed looks once per 20 ms of run time (a telemetry period)
MIN_GAP_S = 1.0 / RATE_HZ
EXTRA = "live"
MISSING_SDK = (f"--live needs the foxglove-sdk package: install the rig's '{EXTRA}' extra "
               f"(pip install -e '.[{EXTRA}]')")


def sdk() -> Any:
    """The foxglove module, or a RigError naming the extra."""
    try:
        import foxglove  # the 'live' extra: optional, loaded only for --live
    except ImportError:
        raise RigError(MISSING_SDK) from None
    return foxglove


def _threads() -> set[int]:
    """This process's thread ids (Linux); empty elsewhere."""
    try:
        return {int(t) for t in os.listdir("/proc/self/task")}
    except OSError:
        return set()


def _affinity(tid: int) -> set[int]:
    try:
        return set(os.sched_getaffinity(tid))
    except (OSError, AttributeError):
        return set()


def _schema_text(msgtype: str) -> bytes:
    text, _ = TYPESTORE.generate_msgdef(msgtype, ros_version=2)
    return text.encode()


class LiveServer:
    """A Foxglove WebSocket server with one ``cdr`` channel per bag topic.

    ``listener`` (a foxglove ServerListener) adds the clientPublish and parameters
    capabilities, ``services`` (foxglove Services) the services one. Port in use, or any
    other bind failure: RigError.
    """

    def __init__(self, port: int, listener: Any = None, services: list[Any] | None = None
                 ) -> None:
        fg = sdk()
        from foxglove.websocket import Capability  # the 'live' extra (sdk() checked it)

        self.context = fg.Context()
        caps = [Capability.Time]
        kw: dict[str, Any] = {}
        if listener is not None:
            caps += [Capability.ClientPublish, Capability.Parameters]
            kw = {"server_listener": listener, "supported_encodings": ["cdr", "json"]}
        if services:
            caps.append(Capability.Services)
            kw |= {"services": services, "supported_encodings": ["cdr", "json"]}
        before = _threads()
        self.cpus = _affinity(0)  # what the server's threads may use (none pinned yet)
        try:
            self.server = fg.start_server(name="pivotrig", host=HOST, port=port,
                                          capabilities=caps, context=self.context, **kw)
        except RuntimeError as e:  # the SDK's FoxgloveError (bind failed, port in use)
            raise RigError(f"--live {port}: cannot serve on {HOST}:{port}: {e}") from None
        self.threads = _threads() - before  # the SDK's runtime (tokio) threads
        self.port = self.server.port
        self.channels = {
            topic: fg.Channel(topic, message_encoding="cdr", context=self.context,
                              schema=fg.Schema(name=msgtype, encoding="ros2msg",
                                               data=_schema_text(msgtype)))
            for topic, msgtype in TOPICS.items()}

    def keep_off(self, cpus: set[int]) -> None:
        """Move the server's threads off these CPUs (a lockstep run's tick thread and
        firmware share one, see run/host.CpuPin, which moves the report worker the same
        way): a message they send then never preempts the exchange. No-op where not
        allowed, or when nothing would be left."""
        others = self.cpus - cpus
        if not others or not cpus:
            return
        for tid in self.threads:
            with suppress(OSError):
                os.sched_setaffinity(tid, others)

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
    """record.Tap: what is new in a record -> the server.

    The record calls it at a truth row (once a tick) when due, with that row's time; it
    reads the tables from where it last stopped. Unpaced (``thin``, a lockstep run at
    full speed) it is due every ``CHECK_US`` of run time, and it sends the latest row of
    each topic only if ``MIN_GAP_S`` (1 / RATE_HZ) of wall time has passed since it last
    sent: a viewer gets at most ~RATE_HZ messages a second of each, however fast the run,
    and the run pays one comparison a tick and a clock reading per check. Paced (``pace``
    F) it is due at every truth row, holds the run at F x real time, and sends every new
    row; so does a feed with ``thin=False`` (a real-time run), without holding.
    /diagnostics (flag changes, STATUSTEXT, acks, in stamp order as the bag has them) is
    never thinned: each send carries all of it since the last. Nothing is encoded for a
    topic no client has subscribed to. Truth goes out only on the rows the bag keeps
    (``truth[::stride]``, the stride from the telemetry rate as the writer computes it).
    """

    def __init__(self, server: LiveServer, pace: float | None = None, thin: bool = True,
                 clock: Any = time.monotonic) -> None:
        self.server = server
        self.pace = pace
        self.thin = thin and not pace
        self.clock = clock
        self._last_sent = float("-inf")  # wall time of the last thinned send
        self._t0_wall: float | None = None
        self._time_us = -1
        self._record: RunRecord | None = None
        self._at: dict[str, int] = {}  # table -> rows read so far
        self._flags: int | None = None

    def __call__(self, record: RunRecord, t_us: int) -> int:
        if self.pace:
            self._wait(t_us)
        if not self.thin:
            self._send(record, every=True)
            return t_us + 1
        now = self.clock()
        if now - self._last_sent >= MIN_GAP_S:  # (the diagnostics since the last send too)
            self._last_sent = now
            self._send(record, every=False)
        return t_us + CHECK_US

    def flush(self) -> None:
        """What the last record holds that has not gone out (the run's end): the rest of
        its rows, or thinned the latest of each."""
        if self._record is not None:
            self._send(self._record, every=not self.thin)

    def _new(self, record: RunRecord, table: str, key: str = "") -> range:
        """Rows of the table added since the last look under key (default: the table's
        name). A table cleared or rewritten meanwhile (a real-time run's telemetry) is
        read on from its end."""
        key = key or table
        hi = len(getattr(record, table))
        lo = min(self._at.get(key, 0), hi)
        self._at[key] = hi
        return range(lo, hi)

    def _send(self, record: RunRecord, every: bool) -> None:
        """The new rows of every topic (every), or the latest of each."""
        self._diagnostics(record)
        wanted, pub = self.server.wanted, self.server.publish
        tel = record.telemetry
        new = self._new(record, "telemetry")
        rows = [tel[i] for i in (new if every else new[-1:])]
        for topic, k in (("/pivot/setpoint", 1), ("/pivot/estimate", 2)):
            if wanted(topic):
                for row in rows:
                    pub(topic, row[0], encode_joint_state(row[0], PIVOT_NAMES, row[k]))
        if wanted("/drive/command"):
            for row in rows:
                pub("/drive/command", row[0],
                    encode_joint_state(row[0], DRIVE_NAMES, (), row[5]))
        if rows:
            self._time(rows[-1][0])
        # the bag keeps truth[::stride], stride from the telemetry rate: serve the same rows
        new = self._new(record, "truth")
        if len(tel) >= 2:
            stride = time_stride(tel.times(), record.truth.times())
        else:  # no rate yet: only the first row is known to be kept, the rest stay new
            new = range(new.start, min(new.stop, 1))
            self._at["truth"], stride = new.stop, 1
        if every:
            kept = [i for i in new if i % stride == 0]
        else:  # the latest kept row, if it is new
            last = new.stop - 1 - (new.stop - 1) % stride
            kept = [last] if new and last >= new.start else []
        if kept and wanted("/pivot/truth"):
            for i in kept:
                t, angle, _rate = record.truth[i]
                pub("/pivot/truth", t, encode_joint_state(t, PIVOT_NAMES, angle))
        for table, topic, encode in (("odom", "/robot/odom", _odom_cdr),
                                     ("joy", "/joy", _joy_cdr)):
            new = self._new(record, table)
            if new and wanted(topic):
                rows_of = getattr(record, table)
                for i in (new if every else new[-1:]):
                    row = rows_of[i]
                    pub(topic, row[0], encode(row))

    def _diagnostics(self, record: RunRecord) -> None:
        """Flag changes in the telemetry since the last look, STATUSTEXT and acks: never
        thinned, in stamp order (flags first at one stamp, as the bag has them)."""
        if record is not self._record:  # a fresh record: everything in it is new
            self._record, self._at, self._flags = record, {}, None
            # called from the run's tick thread: if the run pinned it, the server's
            # threads go to the other CPUs
            pinned = _affinity(0)
            if pinned and pinned != self.server.cpus:
                self.server.keep_off(pinned)
        items: list[tuple[int, Any]] = []
        tel = record.telemetry
        new = self._new(record, "telemetry", "flags")
        if new:
            times, flags = tel.raw(0, new.start, new.stop), tel.raw(6, new.start, new.stop)
            for t, f in zip(times, flags, strict=True):
                if f != self._flags:
                    self._flags = f
                    items.append((t, flags_status(f)))
        for i in self._new(record, "statustext"):
            t, severity, text = record.statustext[i]
            items.append((t, statustext_status(severity, text)))
        for i in self._new(record, "acks"):
            t, command, result = record.acks[i]
            items.append((t, ack_status(command, result)))
        if items and self.server.wanted("/diagnostics"):
            items.sort(key=lambda item: item[0])
            for t, status in items:
                self.server.publish("/diagnostics", t, encode_diagnostics(t, [status]))

    def _time(self, t_us: int) -> None:
        if t_us > self._time_us:
            self._time_us = t_us
            self.server.broadcast_time(t_us)

    def _wait(self, t_us: int) -> None:
        """Hold the run at pace x real time (sim time t_us is due at t0 + t/pace)."""
        now = self.clock()
        if self._t0_wall is None:
            self._t0_wall = now - t_us * 1e-6 / self.pace  # type: ignore[operator]
        ahead = self._t0_wall + t_us * 1e-6 / self.pace - now  # type: ignore[operator]
        if ahead > 0:
            time.sleep(ahead)


def _odom_cdr(row: tuple[Any, ...]) -> bytes:
    return encode_odometry(*row)


def _joy_cdr(row: tuple[Any, ...]) -> bytes:
    return encode_joy(row[0], row[1:])


@contextmanager
def serving(port: int, pace: float | None = None, realtime: bool = False
            ) -> Iterator[LiveServer]:
    """For a command's whole run (run, replay): a LiveServer fed from every RunRecord;
    thinned unless paced or realtime (a real-time run: every row, never held)."""
    with timing.phase("live"):
        server = LiveServer(port)
    print(f"pivotrig: live view on ws://{HOST}:{server.port} (Foxglove: Open connection, "
          "Foxglove WebSocket; layout docs/foxglove-layout.json)", flush=True)
    feed = LiveFeed(server, pace, thin=not realtime)
    try:
        with tapped(feed):
            yield server
        feed.flush()
    finally:
        server.stop()


# --------------------------------------------------------------------------- sitl / record


class FirmwareView:
    """``pivotrig sitl|record --live``: the view of a real-time firmware (pivot-sitl, or a
    board with ``sitl --target board``) over ``link``, plus the plant's truth and odom.
    ``link`` is the caller's (a connection of its own to pivot-sitl, which serves
    several; a board's one link): the view uses it from its thread and never closes it.

    With ``drive`` (sitl) clients are the driver station and the tuning panel:
    - clientPublish: a client channel ``/joy`` (sensor_msgs/Joy, axes [x, y, r] in the
      rig's convention) or any channel of schema geometry_msgs/Twist (Foxglove's Teleop
      panel, :func:`twist_axes`), ``cdr`` or ``json``, is forwarded as MANUAL_CONTROL,
      signed if the link signs; the firmware's deadband and link-loss failsafe apply as
      to any ground station (the client stops publishing: the robot stops);
    - parameters: the firmware's MAVLink parameters; a set goes through PARAM_SET and the
      firmware's own validation, the answer is the value the firmware then holds, and a
      refused value is also reported as a warning status.
    """

    PARAM_TIMEOUT_S = 2.0

    def __init__(self, port: int, link: MavLink, plant: Any, drive: bool = True) -> None:
        self.plant = plant
        self.link = link
        self._send_lock = threading.Lock()
        self._params: dict[str, tuple[float, int]] = {}  # name -> (value, MAV_PARAM_TYPE)
        self._param_seen: dict[str, int] = {}  # name -> PARAM_VALUE answers so far
        self._param_count = -1
        self._cv = threading.Condition()
        # (client, channel) -> (its stick_axes() decoder, encoding, schema for a warning)
        self._stick_channels: dict[tuple[int, int], tuple[Any, str, str]] = {}
        # the channel whose Teleop stop (an all-zero Twist) is held, and when sticks last went
        self._held: tuple[int, int] | None = None
        self._stick_sent = 0.0
        self._t_us = 0  # the firmware's time, from its last PIVOT_STATUS
        self._stop = threading.Event()
        self.drives = drive
        self._acks: dict[int, tuple[int, int]] = {}  # command -> (answers so far, result)
        self.server = LiveServer(port, listener=self if drive else None,
                                 services=self._services() if drive else None)
        self.feed = LiveFeed(self.server, thin=False)  # real time: every row
        self.record = self._fresh_record()
        self._thread = threading.Thread(target=self._loop, name="live-firmware", daemon=True)

    def _fresh_record(self) -> RunRecord:
        with tapped(self.feed):
            return RunRecord()

    def __enter__(self) -> Self:
        self._thread.start()
        print(f"  live view on ws://{HOST}:{self.server.port}" + (
            " (clients drive on /joy and tune parameters)" if self.drives else ""), flush=True)
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.feed.flush()
        self.server.stop()

    def _send(self, fn: Any, *args: Any) -> Any:
        with self._send_lock:
            return fn(*args)

    # -- the firmware's side ------------------------------------------------
    def _loop(self) -> None:
        self._send(self.link.send, mav.MAVLink_param_request_list_message(1, 1))
        next_hb = 0.0
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if now >= next_hb:
                    self._send(self.link.heartbeat)
                    next_hb = now + 1.0
                for m in self.link.poll(0.02):
                    self._handle(m)
                self._hold_stop(time.monotonic())
                if len(self.record.telemetry) > 30000:  # ~10 min at 50 Hz: bound the memory
                    self.record = self._fresh_record()
        except LinkError as e:
            if not self._stop.is_set():
                self.server.server.publish_status(f"firmware link lost: {e}",
                                                  sdk().StatusLevel.Error)

    def _handle(self, m: Any) -> None:
        t = m.get_type()
        rec, plant = self.record, self.plant
        if t == "PIVOT_STATUS":
            self._t_us = t_us = int(m.time_usec)
            rec.add_telemetry(t_us, tuple(m.setpoint_rad), tuple(m.estimate_rad),
                              tuple(m.pot_counts), tuple(m.steer_cmd), tuple(m.drive_cmd),
                              m.flags, m.mode, m.orientation, tuple(m.reject_count), m.lft,
                              m.steering)
            rec.add_truth(t_us, plant.angle_rad, plant.rate_rads)
            rec.add_odom(t_us, plant.x_m, plant.y_m, plant.yaw_rad, plant.vx_mps, plant.vy_mps,
                         plant.wz_rads)
        elif t == "STATUSTEXT":
            text = m.text if isinstance(m.text, str) else m.text.decode("utf-8", "replace")
            rec.add_statustext(self._t_us, m.severity, text.rstrip("\x00"))
        elif t == "COMMAND_ACK":
            rec.add_ack(self._t_us, m.command, m.result)
            with self._cv:
                n = self._acks.get(m.command, (0, 0))[0]
                self._acks[m.command] = (n + 1, int(m.result))
                self._cv.notify_all()
        elif t == "PARAM_VALUE":
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            name = name.rstrip("\x00")
            with self._cv:
                self._params[name] = (float(m.param_value), int(m.param_type))
                self._param_seen[name] = self._param_seen.get(name, 0) + 1
                self._param_count = int(m.param_count)
                self._cv.notify_all()

    # -- ServerListener: client publish ---------------------------------------
    def on_client_advertise(self, client: Any, channel: Any) -> None:
        if channel.topic == "/joy":
            stick = (joy_axes, channel.encoding, "sensor_msgs/Joy with finite axes [x, y, r]")
        elif channel.schema_name in TWIST_SCHEMAS:
            stick = (twist_axes, channel.encoding,
                     "geometry_msgs/Twist with finite linear and angular")
        else:
            return
        self._stick_channels[(client.id, channel.id)] = stick

    def on_client_unadvertise(self, client: Any, client_channel_id: int) -> None:
        # also called for each channel of a client that disconnects (or vanishes)
        key = (client.id, client_channel_id)
        with self._send_lock:
            self._stick_channels.pop(key, None)
            if self._held == key:
                self._held = None

    def on_message_data(self, client: Any, client_channel_id: int, data: bytes) -> None:
        key = (client.id, client_channel_id)
        stick = self._stick_channels.get(key)
        if stick is None:
            return
        decode, encoding, expected = stick
        axes = decode(encoding, data)
        if axes is None:
            self.server.server.publish_status(
                f"client {client.id}, channel {client_channel_id}: expected {expected} "
                f"({encoding}); message ignored", sdk().StatusLevel.Warning, "joy")
            return
        with self._send_lock:
            if key not in self._stick_channels:  # unadvertised meanwhile
                return
            self._held = key if decode is twist_axes and not any(axes) else None
            self._forward(axes)

    def _forward(self, axes: Sticks) -> None:
        """MANUAL_CONTROL of the sticks, and /joy as sent (under the send lock)."""
        self.link.manual_control(*axes)
        self._stick_sent = time.monotonic()
        self.record.add_joy(self._t_us, *axes)

    def _hold_stop(self, now: float) -> None:
        """Foxglove's Teleop pad publishes only while a button is held and sends its stop
        (an all-zero Twist) once on release. Held at HOLD_S while the last stick message
        of any client is that stop and its channel stays advertised, the release leaves
        the sticks centred, not the link lost, so the next press drives at once (after a
        link loss the firmware waits for centred sticks). A moving stick is never
        repeated: a client that stops mid-press, or vanishes, trips link loss."""
        with self._send_lock:
            if self._held is not None and now - self._stick_sent >= HOLD_S:
                self._forward((0.0, 0.0, 0.0))

    # -- ServerListener: parameters --------------------------------------------
    def _wait_params(self) -> None:
        with self._cv:
            self._cv.wait_for(lambda: 0 <= self._param_count <= len(self._params),
                              self.PARAM_TIMEOUT_S)

    def _parameter(self, name: str) -> Any:
        value, ptype = self._params[name]
        if ptype == mav.MAV_PARAM_TYPE_REAL32:
            return sdk().Parameter(name, value=value, type=sdk().ParameterType.Float64)
        return sdk().Parameter(name, value=round(value))

    def on_get_parameters(self, client: Any, param_names: list[str],
                          request_id: str | None = None) -> list[Any]:
        self._wait_params()
        with self._cv:
            names = param_names or sorted(self._params)
            return [self._parameter(n) for n in names if n in self._params]

    def on_set_parameters(self, client: Any, parameters: list[Any],
                          request_id: str | None = None) -> list[Any]:
        self._wait_params()
        out = []
        for p in parameters:
            want = p.get_value()
            if p.name not in self._params:
                self._refused(f"{p.name}: no such firmware parameter")
                continue
            if isinstance(want, bool) or not isinstance(want, (int, float)):
                self._refused(f"{p.name} = {want!r}: expected a number")
            else:
                got = self._param_set(p.name, float(want))
                if got is None:
                    self._refused(f"{p.name} = {want:g}: the firmware did not answer")
                elif abs(got - want) > 1e-6 * max(1.0, abs(want)):
                    self._refused(f"{p.name} = {want:g}: refused by the firmware (kept {got:g})")
            with self._cv:
                out.append(self._parameter(p.name))
        return out

    def _param_set(self, name: str, value: float) -> float | None:
        with self._cv:
            seen = self._param_seen.get(name, 0)
        self._send(self.link.param_set, name, value)
        with self._cv:
            if not self._cv.wait_for(lambda: self._param_seen.get(name, 0) > seen,
                                     self.PARAM_TIMEOUT_S):
                return None
            return self._params[name][0]

    # -- services ------------------------------------------------------------
    def _services(self) -> list[Any]:
        """clear_faults and calibrate: COMMAND_LONG, answered with the COMMAND_ACK
        ({"command", "result", "accepted"}; a calibration's verdict follows on
        /diagnostics as the firmware's STATUSTEXT)."""
        sdk()  # a RigError naming the extra when it is missing
        from foxglove.websocket import Service, ServiceSchema  # the 'live' extra

        def call(command: int, *params: float) -> Any:
            return lambda _request: self._command(command, *params)

        schema = ServiceSchema(name="pivotrig/command")
        return [Service(name="clear_faults", schema=schema,
                        handler=call(mav.MAV_CMD_PIVOT_CLEAR_FAULTS)),
                Service(name="calibrate", schema=schema,
                        handler=call(mav.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 0, 0, 0, CAL_PARAM5))]

    def _command(self, command: int, *params: float) -> bytes:
        with self._cv:
            seen = self._acks.get(command, (0, 0))[0]
        self._send(self.link.command_long, command, *params)
        with self._cv:
            if not self._cv.wait_for(lambda: self._acks.get(command, (0, 0))[0] > seen,
                                     self.PARAM_TIMEOUT_S):
                raise RigError(f"command {command}: no COMMAND_ACK from the firmware")
            result = self._acks[command][1]
        return json.dumps({"command": command, "result": result,
                           "accepted": result == mav.MAV_RESULT_ACCEPTED}).encode()

    def _refused(self, text: str) -> None:
        self.server.server.publish_status(f"parameter {text}", sdk().StatusLevel.Warning)
        self.record.add_statustext(self._t_us, 4, f"rig: live parameter {text}")


Sticks = tuple[float, float, float]
DECODE_ERRORS = (ValueError, TypeError, KeyError, IndexError, struct.error)


def _sticks(x: Any, y: Any, r: Any) -> Sticks | None:
    """The rig's (x, y, r), each clamped into [-1, 1]; None if one is not a finite number."""
    try:
        axes = tuple(float(a) for a in (x, y, r))
    except DECODE_ERRORS:
        return None
    if not all(math.isfinite(a) for a in axes):
        return None
    return tuple(max(-1.0, min(1.0, a)) for a in axes)  # type: ignore[return-value]


def joy_axes(encoding: str, data: bytes) -> Sticks | None:
    """(x, y, r) of a client's sensor_msgs/Joy in cdr or json; missing axes are 0, each
    axis within [-1, 1]; None if it does not decode or an axis is not finite."""
    try:
        if encoding == "json":
            axes = list(json.loads(data)["axes"])
        elif encoding == "cdr":
            axes = list(decode_joy(bytes(data))[1])
        else:
            return None
        return _sticks(*(axes + [0.0, 0.0, 0.0])[:3])
    except DECODE_ERRORS:
        return None


HOLD_S = 0.05  # a held Teleop stop goes out at 20 Hz, well inside FS_LINK_MS (250 ms)
TWIST_SCHEMAS = ("geometry_msgs/Twist", "geometry_msgs/msg/Twist")  # ROS 1, ROS 2 names
TWIST_FULL_MPS = 1.0  # |linear.x|, |linear.y| giving a full stick (the Teleop panel's +-1)
TWIST_FULL_RADS = 1.0  # |angular.z| giving a full rotate stick


def twist_axes(encoding: str, data: bytes) -> Sticks | None:
    """(x, y, r) of a client's geometry_msgs/Twist (Foxglove's Teleop panel; REP 103 body
    frame: linear.x forward, linear.y left, angular.z counter-clockwise) in cdr or json:
    y = linear.x / TWIST_FULL_MPS, x = -linear.y / TWIST_FULL_MPS (the stick's x is
    right +), r = angular.z / TWIST_FULL_RADS, each clamped into [-1, 1]; a missing field
    is 0. None if it does not decode or a value is not finite."""
    try:
        if encoding == "json":
            msg = json.loads(data)
            lin, ang = msg.get("linear") or {}, msg.get("angular") or {}
            vx, vy, wz = lin.get("x", 0.0), lin.get("y", 0.0), ang.get("z", 0.0)
        elif encoding == "cdr":
            vx, vy, _vz, _wx, _wy, wz = decode_twist(bytes(data))
        else:
            return None
        return _sticks(-float(vy) / TWIST_FULL_MPS, float(vx) / TWIST_FULL_MPS,
                       float(wz) / TWIST_FULL_RADS)
    except (*DECODE_ERRORS, AttributeError):
        return None

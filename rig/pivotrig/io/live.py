"""Live view: a run's topics on a Foxglove WebSocket server while it goes (issue 15).

``pivotrig run|replay|sitl|record ... --live [PORT]`` serves the bag's topics (same names,
types and CDR bytes as ``io/bag.py`` writes, ``ros2msg`` schemas) on a ``foxglove-sdk``
server on loopback. Message ``logTime`` = header stamp = firmware time, and the server
broadcasts that time (the ``time`` capability), so a viewer's clock follows the run.

The feed is a ``io.record.tapped`` callback: every row a RunRecord appends goes through
``LiveFeed``, so the tick loops do not know about the view. With no clients subscribed
nothing is encoded. Without ``--live-pace`` each topic is thinned to at most one message
per ``MIN_INTERVAL_S`` of wall time (diagnostics are never thinned), so a lockstep run
keeps its speed. The SDK queues per client and drops the oldest data for a slow client:
``log()`` never blocks the run.

``foxglove-sdk`` is the ``live`` extra; without it ``--live`` is a one-line RigError.
"""

from __future__ import annotations

import json
import math
import struct
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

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
MIN_INTERVAL_S = 0.01  # unpaced: at most 100 messages/s of each topic reach a viewer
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
        if i and (len(record.telemetry) < 2
                  or i % time_stride(record.telemetry.times(), record.truth.times())):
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
def serving(port: int, pace: float | None = None) -> Iterator[LiveServer]:
    """For a command's whole run (run, replay): a LiveServer fed from every RunRecord."""
    server = LiveServer(port)
    print(f"pivotrig: live view on ws://{HOST}:{server.port} (Foxglove: Open connection, "
          "Foxglove WebSocket; layout docs/foxglove-layout.json)", flush=True)
    try:
        with tapped(LiveFeed(server, pace)):
            yield server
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
        self.feed = LiveFeed(self.server)
        self.record = self._fresh_record()
        self._thread = threading.Thread(target=self._loop, name="live-firmware", daemon=True)

    def _fresh_record(self) -> RunRecord:
        rec = RunRecord()
        rec.tap = self.feed
        return rec

    def __enter__(self) -> Self:
        self._thread.start()
        print(f"  live view on ws://{HOST}:{self.server.port}" + (
            " (clients drive on /joy and tune parameters)" if self.drives else ""), flush=True)
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2.0)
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

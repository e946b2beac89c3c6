"""Recorded driver sessions as a joystick source (and mode events) for the lockstep runner.

A session is what a driver did: joystick samples and mode changes, with their own
timing. Readers (``load_session``):

- rosbag2 (sqlite3 or mcap) and ROS 1 bags with ``sensor_msgs/Joy`` on a topic
  (default ``/joy``). Axes are read through a :class:`JoyMap`: by default the rig's
  own convention (axes [x, y, r], note convention, architecture.md); gamepad layouts
  are presets (``xbox``, ``ps4``, ``sdl``) or an explicit mapping
  ``x=0,y=1,r=3,invert=x`` (see :func:`parse_joy_map`). Buttons map to drive modes:
  a press (rising edge) is a mode change.
- MAVLink ``.tlog`` (8-byte big-endian microsecond stamp before each frame, as
  MAVProxy and QGroundControl write them) with MANUAL_CONTROL (note-x = y/1000,
  note-y = x/1000, r = r/1000, INT16_MAX = absent = 0; drive-logic.md) and
  COMMAND_LONG DO_SET_MODE (param2 mode, param3 orientation, 0 = keep).
- the rig's own output bags (a run folder or its ``bag/``): ``/joy`` in the rig's
  convention at the bag's own stamps, and, when the bag's metadata carries it
  (``pivotrig.run``, written by the runner), the firmware and plant configuration
  and every event of the original run, so that a replay is the same run bit for bit.

Timing: the session's own; time zero is the first joystick message (the bag's own
stamps for rig bags). A mode change at or before time zero is the initial mode.
Every bad input raises BagError (bags) or RigError naming the file and the topic.
"""

from __future__ import annotations

import json
import math
import struct
from array import array
from bisect import bisect_right
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from pivotrig.errors import BagError, RigError
from pivotrig.io.bag import MODE_KEY, RUN_KEY
from pivotrig.io.bag_read import bag_custom_data, open_topics
from pivotrig.io.cdr import TYPESTORE, decode_joy_buttons
from pivotrig.io.scenario import DriveInput, Event, FirmwareConfig, PlantConfig, PotDropout
from pivotrig.io.tlog import write_frames
from pivotrig.protocol import MODE_NAMES, MODES, mav

if TYPE_CHECKING:
    pass

JOY_TYPE = "sensor_msgs/msg/Joy"
JOY_MAP_KEY = "pivotrig.joy_map"  # custom_data key of a session bag: its Joy layout
INT16_MAX = 32767
KEEPALIVE_HZ = 10  # MANUAL_CONTROL keep-alive between a session's own messages


# --------------------------------------------------------------------------- joystick maps


@dataclass(frozen=True)
class JoyMap:
    """Which sensor_msgs/Joy axis is x (right +), y (forward +), r (CCW +), which are
    inverted, and which button selects which drive mode. r = None: no rotate axis."""

    name: str = "rig"
    x: int = 0
    y: int = 1
    r: int | None = 2
    invert: frozenset[str] = frozenset()
    buttons: tuple[tuple[int, str], ...] = ()

    def describe(self) -> str:
        inv = "+".join(sorted(self.invert))
        parts = [f"x={self.x}", f"y={self.y}", f"r={'none' if self.r is None else self.r}"]
        if inv:
            parts.append(f"invert={inv}")
        parts += [f"btn{b}={m}" for b, m in self.buttons]
        return f"{self.name} ({','.join(parts)})"


_GENERIC_BUTTONS = ((0, "crab"), (1, "snake"), (2, "auto"), (3, "tank"), (4, "swerve"))

PRESETS: dict[str, JoyMap] = {
    # the rig's own /joy: axes [x, y, r] in the note's convention
    "rig": JoyMap("rig", 0, 1, 2, frozenset(), _GENERIC_BUTTONS),
    # ROS joy_node (Linux joystick API) with an Xbox pad (xpad): axes 0 left-X (left +),
    # 1 left-Y (up +), 2 LT, 3 right-X (left +), 4 right-Y, 5 RT; buttons A B X Y LB RB
    "xbox": JoyMap("xbox", 0, 1, 3, frozenset({"x"}),
                   ((0, "crab"), (1, "snake"), (2, "tank"), (3, "swerve"), (4, "auto"))),
    # ROS joy_node with a DualShock 4 (hid-sony): axes as the Xbox pad (0 LX, 1 LY, 2 L2,
    # 3 RX, 4 RY, 5 R2); buttons cross, circle, triangle, square, L1
    "ps4": JoyMap("ps4", 0, 1, 3, frozenset({"x"}),
                  ((0, "crab"), (1, "snake"), (2, "swerve"), (3, "tank"), (4, "auto"))),
    # ROS 2 joy game_controller_node (SDL game controller layout): axes 0 LX, 1 LY,
    # 2 RX, 3 RY, 4 LT, 5 RT (left/up +); buttons A B X Y
    "sdl": JoyMap("sdl", 0, 1, 2, frozenset({"x"}),
                  ((0, "crab"), (1, "snake"), (2, "tank"), (3, "swerve"), (9, "auto"))),
}


def _joy_map_item(key: str, value: str, kw: dict[str, Any], buttons: dict[int, str]) -> None:
    """One key=value of a --joy-map into the JoyMap fields (kw) and the button table."""
    if key in ("x", "y", "r"):
        if key == "r" and value.lower() == "none":
            kw["r"] = None
            return
        try:
            idx = int(value)
        except ValueError:
            idx = -1
        if idx < 0:
            raise RigError(f"--joy-map: {key}: expected an axis index >= 0, got {value!r}")
        kw[key] = idx
    elif key == "invert":
        axes = {a for a in value.replace(":", "+").split("+") if a}
        if axes - {"x", "y", "r"}:
            raise RigError(f"--joy-map: invert: expected axes x, y, r joined by +, got "
                           f"{value!r}")
        kw["invert"] = frozenset(axes)
    elif key.startswith("btn") and key[3:].isdigit():
        if value.lower() == "none":
            buttons.pop(int(key[3:]), None)
        elif value in MODES:
            buttons[int(key[3:])] = value
        else:
            raise RigError(f"--joy-map: {key}: expected a mode ({', '.join(MODES)}) or "
                           f"none, got {value!r}")
    else:
        raise RigError(f"--joy-map: unknown key {key!r}; expected x, y, r, invert or btnN")


def parse_joy_map(text: str | JoyMap | None) -> JoyMap:
    """A preset name, or ``[PRESET,]key=value,...`` with keys x, y, r (axis index; r=none
    for no rotate axis), invert (axes joined by + or :), btnN (a mode name, or none).

    Examples: ``xbox``, ``x=0,y=1,r=3,invert=x``, ``xbox,r=4``, ``rig,btn5=swerve``.
    """
    if text is None:
        return PRESETS["rig"]
    if isinstance(text, JoyMap):
        return text
    items = [p.strip() for p in str(text).split(",") if p.strip()]
    if not items:
        raise RigError(f"--joy-map: empty mapping; expected a preset ({', '.join(PRESETS)}) "
                       "or x=N,y=N,r=N[,invert=x+y]")
    base = PRESETS["rig"]
    if "=" not in items[0]:
        name = items.pop(0)
        if name not in PRESETS:
            raise RigError(f"--joy-map: unknown preset {name!r}; expected one of "
                           f"{', '.join(PRESETS)} or x=N,y=N,r=N[,invert=x+y]")
        base = PRESETS[name]
    elif items:
        base = replace(base, name="custom")
    kw: dict[str, Any] = {}
    buttons = dict(base.buttons)
    for item in items:
        key, _, value = item.partition("=")
        _joy_map_item(key.strip(), value.strip(), kw, buttons)
    if base.name != "custom" and kw:
        kw["name"] = f"{base.name}+custom"
    return replace(base, buttons=tuple(sorted(buttons.items())), **kw)


# --------------------------------------------------------------------------- the session


class Axes(Sequence[tuple[float, float, float]]):
    """The (x, y, r) of each sample, over one flat float64 array (x, y, r interleaved):
    24 bytes a sample, where a tuple of three floats and its list slot take 144."""

    __slots__ = ("flat",)

    def __init__(self, flat: array) -> None:
        self.flat = flat

    def __len__(self) -> int:
        return len(self.flat) // 3

    def __getitem__(self, i: Any) -> Any:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        n = len(self.flat) // 3
        if not -n <= i < n:
            raise IndexError("sample index out of range")
        j = 3 * (i % n)
        v = self.flat
        return v[j], v[j + 1], v[j + 2]


class SampleHold:
    """Joystick samples held until the next one (what a receiver of them would see).

    ``at(t_s)`` looks the time up in integer microseconds, so the sample sent at a
    tick is exactly the one recorded at or before it. A run asks in time order: the
    sample held last, or the next, is checked before a binary search."""

    __slots__ = ("_t", "_v", "_i", "_hold")

    def __init__(self, t_us: array, axes: Axes) -> None:
        self._t = t_us  # int64 microseconds, shared with the session (not copied)
        self._v = axes.flat
        self._i = -1
        self._hold = (0.0, 0.0, 0.0)

    def at(self, t_s: float) -> tuple[float, float, float]:
        key = round(t_s * 1e6)
        t, i = self._t, self._i
        n = len(t)
        if i < 0 or t[i] > key or (i + 1 < n and t[i + 1] <= key):  # not the one held
            if i >= 0 and i + 1 < n and t[i + 1] <= key and (i + 2 == n or key < t[i + 2]):
                i += 1
            else:
                i = bisect_right(t, key) - 1
            if i != self._i:
                v, j = self._v, 3 * i
                self._i = i
                self._hold = (v[j], v[j + 1], v[j + 2]) if i >= 0 else (0.0, 0.0, 0.0)
        return self._hold


@dataclass
class Session:
    """One recorded session, ready to drive a lockstep run.

    The samples are held compactly: ``t_us`` an int64 array, ``axes`` a view of (x, y, r)
    over one float64 array, 32 bytes a message (a 2-hour session at 50 Hz: 11.5 MB)."""

    path: Path
    kind: str  # rosbag2 | ros1 | tlog | rig
    topic: str
    t_us: array  # typecode "q"
    axes: Axes
    events: list[Event] = field(default_factory=list)
    mode: str | None = None  # the mode the session records at time zero
    orientation: int | None = None
    duration_s: float = 0.0
    joy_map: str = "rig"
    # rig bags with pivotrig.run metadata: the original run's configuration
    firmware: FirmwareConfig | None = None
    plant: PlantConfig | None = None
    joy_hz: int | None = None
    expect: dict[str, Any] | None = None
    name: str = ""

    def joystick(self) -> SampleHold:
        return SampleHold(self.t_us, self.axes)

    def drive_input(self, keepalive_hz: int | None = None) -> Any:
        """A DriveInput: one MANUAL_CONTROL at each of the session's messages and a
        keep-alive at keepalive_hz (rig bags: the original joy_hz, which sends exactly the
        messages the original run sent)."""
        hz = keepalive_hz or self.joy_hz or KEEPALIVE_HZ
        jumps = array("d")  # the message times in s, as t * 1e-6 gives them, 8 bytes each
        jumps.frombytes((np.frombuffer(self.t_us, np.int64) * 1e-6).tobytes())
        return DriveInput(self.joystick().at, self.duration_s, jumps, list(self.events),
                          int(hz))

    def firmware_config(self, mode: str | None = None) -> FirmwareConfig:
        """The firmware set-up: the recorded one (rig bags), in the recorded mode, else
        ``mode`` (default crab)."""
        fw = self.firmware or FirmwareConfig()
        start = self.mode or mode or fw.mode or "crab"
        kw: dict[str, Any] = {"mode": start}
        if self.orientation is not None:
            kw["orientation"] = self.orientation
        return replace(fw, **kw)


def _finish(s: Session) -> Session:
    if not s.t_us:
        raise BagError(f"{s.path}: topic {s.topic}: empty session (no joystick messages)")
    bad = np.flatnonzero(~np.isfinite(np.frombuffer(s.axes.flat)))
    if len(bad):
        i = int(bad[0]) // 3
        x, y, r = s.axes[i]
        raise BagError(f"{s.path}: topic {s.topic}: non-finite axis at t={s.t_us[i] / 1e6:.6f} "
                       f"s: ({x}, {y}, {r})")
    if not s.duration_s:
        s.duration_s = max(s.t_us[-1] * 1e-6, 1e-3)
    s.name = s.name or _stem(s.path)
    return s


def _stem(path: Path) -> str:
    name = path.name
    if path.is_dir() and name == "bag":
        name = path.parent.name
    for suffix in (".tlog", ".bag", ".mcap", ".db3"):
        name = name.removesuffix(suffix)
    return name


def _clamp(v: float) -> float:
    return -1.0 if v < -1.0 else min(v, 1.0)


def _mode_event(t_s: float, mode: str) -> Event:
    return Event(t_s, "mode", {"mode": mode, "value": MODES[mode]})


# --------------------------------------------------------------------------- dispatch


def session_kind(path: str | Path) -> str:
    """rig | rosbag2 | ros1 | tlog, from what is at path (RigError when none fits)."""
    p = Path(path)
    if not p.exists():
        raise RigError(f"{p}: no such session file or folder")
    if p.is_dir():
        bag = p / "bag" if (p / "bag" / "metadata.yaml").exists() else p
        if not (bag / "metadata.yaml").exists():
            raise BagError(f"{p}: not a rosbag2 bag (no metadata.yaml) nor a run folder "
                           "(no bag/metadata.yaml)")
        return "rig" if _is_rig_bag(bag) else "rosbag2"
    if p.suffix == ".tlog":
        return "tlog"
    if p.suffix == ".bag":
        return "ros1"
    if p.suffix in (".mcap", ".db3") and (p.parent / "metadata.yaml").exists():
        return session_kind(p.parent)
    raise RigError(f"{p}: unknown session format; expected a rosbag2 folder, a run folder, "
                   "a ROS 1 .bag or a MAVLink .tlog")


def _bag_dir(path: Path) -> Path:
    if path.is_dir() and (path / "bag" / "metadata.yaml").exists():
        return path / "bag"
    if path.is_file() and path.suffix in (".mcap", ".db3"):
        return path.parent
    return path


def _is_rig_bag(bag_dir: Path) -> bool:
    if RUN_KEY in bag_custom_data(bag_dir):
        return True
    try:
        meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text(encoding="utf-8"))
        topics = {t["topic_metadata"]["name"]
                  for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]}
    except Exception:
        return False
    return "/pivot/setpoint" in topics and "/joy" in topics


def load_session(path: str | Path, joy_map: str | JoyMap | None = None, topic: str = "/joy",
                 kind: str | None = None) -> Session:
    """Read a recorded session (see the module docstring)."""
    p = Path(path)
    kind = kind or session_kind(p)
    if kind == "tlog":
        return read_tlog(p)
    if kind == "rig":
        return read_rig_bag(p, joy_map, topic)
    if kind in ("rosbag2", "ros1"):
        return read_joy_bag(p, joy_map, topic, kind)
    raise RigError(f"{p}: unknown session kind {kind!r}")


# --------------------------------------------------------------------------- ROS bags


def _joy_hint(conns: list[Any]) -> str:
    joys = sorted({c.topic for c in conns if c.msgtype == JOY_TYPE})
    return (f"; sensor_msgs/Joy topics: {', '.join(joys)}" if joys else
            "; the bag has no sensor_msgs/Joy topic")


def _read_joy(path: Path, topic: str, jm: JoyMap
              ) -> tuple[array, array, array | None, list[tuple[int, int]], list[tuple[int, int]]]:
    """The messages of topic reduced to typed arrays as they are read, a chunk at a time, in
    the order read: (t_ns, the raw x, y, r axes interleaved, each message's connection rank
    (None: all 0), (message, bits) where the mapped buttons held change (bit k:
    jm.buttons[k]; 0 before the first), (message, axes) of those with too few axes).
    Every failure of the bag is named by file and topic."""
    src = _bag_dir(path)
    rosbag2 = src.is_dir()

    def decode(conn: Any, raw: bytes) -> tuple[Any, Any]:
        if rosbag2:
            try:
                return decode_joy_buttons(raw)
            except (ValueError, struct.error):
                m = TYPESTORE.deserialize_cdr(raw, conn.msgtype)
                return m.axes, m.buttons
        m = bag.deserialize(raw, conn.msgtype)  # ROS 1: rosbags' AnyReader
        return m.axes, m.buttons

    t_ns, raw_axes, ranks = array("q"), array("d"), None
    changes: list[tuple[int, int]] = []
    short: list[tuple[int, int]] = []
    ix, iy, ir = jm.x, jm.y, jm.r
    need = max(ix, iy, -1 if ir is None else ir)
    idxs = [idx for idx, _ in jm.buttons]
    last_conn: Any = None
    rank = bits = 0
    last_b: Any = ()
    with open_topics(src, [topic], {topic: JOY_TYPE}, required=True, hint=_joy_hint,
                     name=path) as bag:
        for conn, t, (a, b) in bag.messages(decode, ordered=False):
            t_ns.append(t)
            if conn is not last_conn:
                last_conn, rank = conn, getattr(conn, "rank", 0)
                if rank and ranks is None:
                    ranks = array("H", bytes(2 * (len(t_ns) - 1)))
            if ranks is not None:
                ranks.append(rank)
            if len(a) > need:
                raw_axes.extend((a[ix], a[iy], 0.0 if ir is None else a[ir]))
            else:
                short.append((len(t_ns) - 1, len(a)))
                raw_axes.extend((0.0, 0.0, 0.0))
            if idxs and b is not last_b and not (isinstance(b, tuple) and b == last_b):
                last_b, held, nb = b, 0, len(b)  # other buttons than before: their bits
                for k, idx in enumerate(idxs):
                    if idx < nb and b[idx]:
                        held |= 1 << k
                if held != bits:
                    bits = held
                    changes.append((len(t_ns) - 1, bits))
    return t_ns, raw_axes, ranks, changes, short


def _joy_samples(path: Path, topic: str, jm: JoyMap, from_first: bool = True
                 ) -> tuple[array, Axes, list[tuple[int, str]]]:
    """(t_us, axes, button presses as (t_us, mode)) of topic through jm, in time order (a
    stable sort: messages of one time in the order the bag gives them, or by their
    channel's first message); time zero is the first message (from_first) or the bag's
    own zero. 32 bytes a message are kept (the time and three axes), a few more while
    reading (the rank and buttons), and nothing of the bag whole."""
    t_ns, raw_axes, ranks, changes, short = _read_joy(path, topic, jm)
    ir, need = jm.r, max(jm.x, jm.y, -1 if jm.r is None else jm.r)
    n = len(t_ns)
    if not n:
        raise BagError(f"{path}: topic {topic}: empty session (no joystick messages)")
    # in place, over the arrays read: no copy of the session is made to sort or map it
    t = np.frombuffer(t_ns, np.int64)
    v = np.frombuffer(raw_axes).reshape(n, 3)
    order = None
    if ranks is not None:
        order = np.lexsort((np.frombuffer(ranks, np.uint16), t))
    elif n > 1 and (t[1:] < t[:-1]).any():
        order = np.argsort(t, kind="stable")
    if order is not None:
        t[:], v[:] = t[order], v[order]
        if changes:  # the buttons held at each message, in the new order, where they change
            held = [0] * changes[0][0]
            for (i, bits), end in zip(changes, [c[0] for c in changes[1:]] + [n], strict=True):
                held += [bits] * (end - i)
            held = [held[k] for k in order.tolist()]
            changes = [(i, b) for i, b in enumerate(held) if b != (held[i - 1] if i else 0)]
    t0 = int(t[0]) if from_first else 0
    if short:
        place = np.empty(n, np.int64)
        place[np.arange(n) if order is None else order] = np.arange(n)
        i, count = min((int(place[k]), c) for k, c in short)
        raise BagError(f"{path}: topic {topic}: message {i} (t={(int(t[i]) - t0) / 1e9:.6f} s)"
                       f" has {count} axes, joystick map {jm.describe()} needs axis {need}")
    t -= t0
    t //= 1000  # floor division, as Python's on the ns
    v *= [-1.0 if a in jm.invert and (a != "r" or ir is not None) else 1.0 for a in "xyr"]
    np.clip(v, -1.0, 1.0, out=v)  # as _clamp: NaN stays NaN
    del t, v  # the arrays' buffers are free to be held by the session alone
    t_us = t_ns
    presses: list[tuple[int, str]] = []
    prev = 0
    for i, bits in changes:
        rise = bits & ~prev
        if rise:
            presses += [(t_us[i], mode) for k, (_, mode) in enumerate(jm.buttons)
                        if rise >> k & 1]
        prev = bits
    return t_us, Axes(raw_axes), presses


def read_joy_bag(path: str | Path, joy_map: str | JoyMap | None = None, topic: str = "/joy",
                 kind: str = "rosbag2") -> Session:
    """A rosbag2 or ROS 1 bag with sensor_msgs/Joy on topic."""
    p = Path(path)
    if joy_map is None and kind == "rosbag2":
        joy_map = bag_custom_data(_bag_dir(p)).get(JOY_MAP_KEY)  # the layout the bag names
    jm = parse_joy_map(joy_map)
    t_us, axes, presses = _joy_samples(p, topic, jm)
    s = Session(p, kind, topic, t_us, axes, joy_map=jm.describe())
    for t, mode in presses:
        if t <= 0:
            s.mode = mode
        else:
            s.events.append(_mode_event(t * 1e-6, mode))
    return _finish(s)


def _firmware_from(d: dict[str, Any]) -> FirmwareConfig:
    names = {f.name for f in fields(FirmwareConfig)}
    kw = {k: v for k, v in d.items() if k in names}
    kw["params"] = dict(kw.get("params") or {})
    return FirmwareConfig(**kw)


def _plant_from(d: dict[str, Any]) -> PlantConfig:
    names = {f.name for f in fields(PlantConfig)}
    kw: dict[str, Any] = {}
    for k, v in d.items():
        if k not in names:
            continue
        if k == "pot_dropouts":
            v = tuple(PotDropout(**x) for x in v)
        elif isinstance(v, list):
            v = tuple(v)
        kw[k] = v
    return PlantConfig(**kw)


def read_rig_bag(path: str | Path, joy_map: str | JoyMap | None = None,
                 topic: str = "/joy") -> Session:
    """The rig's own output bag (or run folder): /joy at its own stamps plus the run's
    configuration and events from the bag metadata when present."""
    p = Path(path)
    bag_dir = _bag_dir(p)
    jm = parse_joy_map(joy_map)
    t_us, axes, _ = _joy_samples(p, topic, replace(jm, buttons=()), from_first=False)
    s = Session(p, "rig", topic, t_us, axes, joy_map=jm.describe())
    custom = bag_custom_data(bag_dir)
    if RUN_KEY in custom:
        try:
            run = json.loads(custom[RUN_KEY])
            if "firmware" in run:
                s.firmware = _firmware_from(run["firmware"])
                s.mode = s.firmware.mode
                s.orientation = s.firmware.orientation
            if "plant" in run:
                s.plant = _plant_from(run["plant"])
            s.events = [Event(float(e["t_s"]), str(e["kind"]), dict(e["data"]))
                        for e in run.get("events", [])]
            s.duration_s = float(run.get("duration_s") or 0.0)
            s.joy_hz = int(run["joy_hz"]) if run.get("joy_hz") else None
            scn = run.get("scenario") or {}
            s.expect = scn.get("expect")
            s.name = scn.get("name") or ""
        except (ValueError, KeyError, TypeError) as e:
            raise BagError(f"{bag_dir / 'metadata.yaml'}: custom_data {RUN_KEY}: not a rig run "
                           f"configuration: {e}") from e
    elif custom.get(MODE_KEY) in MODES:
        s.mode = custom[MODE_KEY]
    return _finish(s)


# --------------------------------------------------------------------------- tlog


def _tlog_messages(p: Path, counts: list[int]) -> Iterator[tuple[int, str, Any]]:
    """(t_us, type, message) of the MANUAL_CONTROL and COMMAND_LONG of a tlog, as they are
    read; counts: [messages seen, bad bytes/frames], kept up to date."""
    from pymavlink import mavutil  # pymavlink's mavutil loads only for a tlog

    try:
        conn = mavutil.mavlink_connection(str(p), notimestamps=False, robust_parsing=True)
    except Exception as e:
        raise RigError(f"{p}: MANUAL_CONTROL: cannot open the tlog (corrupt?): {e}") from e
    conn.mav = mav.MAVLink(conn, srcSystem=255, srcComponent=0)  # the pivot dialect
    conn.mav.robust_parsing = True
    try:
        while True:
            m = conn.recv_msg()
            if m is None:
                break
            kind = m.get_type()
            if kind == "BAD_DATA":
                counts[1] += 1
                continue
            counts[0] += 1
            if kind in ("MANUAL_CONTROL", "COMMAND_LONG"):
                yield round(m._timestamp * 1e6), kind, m
    except Exception as e:
        raise RigError(f"{p}: MANUAL_CONTROL: cannot read the tlog (corrupt?): {e}") from e
    finally:
        conn.close()
        # freed now, with pymavlink's index of every message in the log (~40 bytes each):
        # the connection and its parser hold each other (a collection would free them, and
        # a replay pauses the collector), and mavutil holds the last one opened
        conn.mav = None
        if mavutil.mavfile_global is conn:
            mavutil.mavfile_global = None


def _tlog_mode(s: Session, t: int, m: Any) -> None:
    """A COMMAND_LONG DO_SET_MODE at t (us from the first MANUAL_CONTROL): the start mode
    (t <= 0) or mode and orientation events."""
    mode = MODE_NAMES.get(round(m.param2)) if math.isfinite(m.param2) else None
    orient = round(m.param3) if math.isfinite(m.param3) else 0
    if mode is None:
        return  # the firmware denies it too
    if t <= 0:
        s.mode = mode
        if 1 <= orient <= 4:
            s.orientation = orient
    else:
        if 1 <= orient <= 4:
            s.events.append(Event(t * 1e-6, "orientation", {"value": orient}))
        s.events.append(_mode_event(t * 1e-6, mode))


def read_tlog(path: str | Path) -> Session:
    """A MAVLink telemetry log: MANUAL_CONTROL and COMMAND_LONG DO_SET_MODE."""
    p = Path(path)
    if not p.is_file():
        raise RigError(f"{p}: no such tlog")
    counts = [0, 0]
    t_us, flat = array("q"), array("d")
    commands: list[tuple[int, Any]] = []  # DO_SET_MODE (t_us absolute): a few a session
    t0 = last_t = -1

    def axis(v: int) -> float:
        return 0.0 if v == INT16_MAX else _clamp(v / 1000.0)

    for t_abs, kind, m in _tlog_messages(p, counts):
        if kind == "MANUAL_CONTROL":
            if not t_us:
                t0 = t_abs
            t = max(t_abs - t0, last_t)  # a stamp going back (clock step): keep the order
            last_t = t
            t_us.append(t)
            flat.extend((axis(m.y), axis(m.x), axis(m.r)))
        elif m.command == mav.MAV_CMD_DO_SET_MODE:
            commands.append((t_abs, m))
    if not t_us:
        raise RigError(f"{p}: MANUAL_CONTROL: empty session (no MANUAL_CONTROL messages; "
                       f"{counts[0]} other MAVLink messages, {counts[1]} bad bytes/frames)")
    s = Session(p, "tlog", "MANUAL_CONTROL", t_us, Axes(flat))
    for t_abs, m in commands:
        _tlog_mode(s, t_abs - t0, m)
    return _finish(s)


def write_tlog(path: str | Path, messages: Iterable[tuple[int, Any]],
               sysid: int = 255, compid: int = 190) -> None:
    """Write (unix_time_us, MAVLink message) pairs as a tlog (tests, the driver model)."""
    enc = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)

    def packets() -> Iterator[tuple[int, bytes]]:
        for t_us, msg in messages:
            buf = msg.pack(enc)
            enc.seq = (enc.seq + 1) % 256
            yield int(t_us), buf

    write_frames(path, packets())

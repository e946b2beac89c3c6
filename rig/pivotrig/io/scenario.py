"""Scenario files: loading, validation, and the joystick keyframe player.

A scenario is a YAML mapping (contract in shared/architecture.md). Every error
names the file, the dotted key path and the reason, e.g.
``scenarios/x.yaml: firmware.orientation: must be an integer 1..4, got 7``;
all errors of a file are collected and raised together in one ScenarioError.
"""

from __future__ import annotations

import math
import re
from array import array
from bisect import bisect_right
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from pivotrig.errors import ScenarioError
from pivotrig.io.fault_catalogue import KINDS, LINK_FAULTS, REQUIRED, WHEEL_FAULTS, WHERE
from pivotrig.protocol import FLAGS, MODES, STEERING

FAULTS = tuple(KINDS)  # the catalogue (io/fault_catalogue.py); WHEEL_FAULTS need a wheel

PARAM_NAME = re.compile(r"[A-Z][A-Z0-9_]{0,15}")


@dataclass(frozen=True)
class Keyframe:
    """Joystick axes at t_s, note convention: x right +, y forward +, r CCW +."""

    t_s: float
    x: float
    y: float
    r: float = 0.0


@dataclass(frozen=True)
class Event:
    """One scripted action at t_s; a YAML event with several keys gives several Events.

    kind and data:
    - ``mode``: {"mode": "snake", "value": 2}
    - ``steering``: {"steering": "continuous", "value": 1}
    - ``orientation``: {"value": 1..4};  ``lft``: {"value": +1 | -1}
    - ``param``: {"name": "STEER_KP", "value": 0.5} (one Event per parameter)
    - ``fault``: {"fault": kind, "wheel": 1..4 | None, "duration_s": float | None,
      "params": {name: value}} (duration None = until the end of the run; wheel as the
      kind's catalogue entry says; params: the kind's own, defaults filled in)
    """

    t_s: float
    kind: str
    data: dict[str, Any]


@dataclass(frozen=True)
class FirmwareConfig:
    mode: str = "crab"
    orientation: int = 1
    lft: int = 1
    steering: str = "table"
    rate_hz: int = 200
    telemetry_hz: int = 50
    params: dict[str, float] = field(default_factory=dict)

    @property
    def mode_id(self) -> int:
        return MODES[self.mode]

    @property
    def steering_id(self) -> int:
        return STEERING[self.steering]

    @property
    def period_us(self) -> int:
        return 1_000_000 // self.rate_hz


@dataclass(frozen=True)
class PotDropout:
    """A pot reading a rail (wire fault) for duration_s from t_s."""

    wheel: int
    t_s: float
    duration_s: float
    rail: str  # "low" (0) or "high" (1023)

    @property
    def counts(self) -> int:
        return 0 if self.rail == "low" else 1023


@dataclass(frozen=True)
class PlantConfig:
    """The virtual robot; every field optional in YAML. Lists are in wheel order 1..4."""

    seed: int = 0
    pot_noise_counts: float = 0.0
    pot_offset_counts: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    pot_gain_error: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    pot_spike_prob: float = 0.0
    pot_spike_counts: float = 100.0
    pot_drift_counts_per_s: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    pot_dropouts: tuple[PotDropout, ...] = ()
    lft: int | None = None  # robot wiring; None = same as the firmware's lft
    wheel_base_in: float = 14.0
    track_in: float = 10.0
    initial_angle_deg: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    pivot_max_rate_rads: float = 12.0
    pivot_tau_s: float = 0.03
    pivot_deadband: float = 0.02
    hard_stop_deg: float = 140.0
    drive_max_mps: float = 3.0
    drive_tau_s: float = 0.08
    motor_timeout_s: float = 0.1
    physics_hz: int = 1000


@dataclass(frozen=True)
class Scenario:
    name: str
    duration_s: float
    path: str
    firmware: FirmwareConfig
    plant: PlantConfig
    joystick: tuple[Keyframe, ...]
    events: tuple[Event, ...]
    expect: dict[str, Any]
    joy_hz: int = 50
    on_firmware_loss: str = "abort"  # or "restart": what the rig does when the firmware dies


class Joystick:
    """Piecewise-linear keyframe player: zero before the first keyframe, held after the last.

    Two keyframes at the same t_s make a step; at exactly that time the second one holds.
    ``at`` costs one bisect and a few float operations.
    """

    __slots__ = ("_dr", "_dx", "_dy", "_last", "_n", "_r", "_t", "_x", "_y")

    def __init__(self, keyframes: Sequence[Keyframe]) -> None:
        self._t = [float(k.t_s) for k in keyframes]
        self._x = [float(k.x) for k in keyframes]
        self._y = [float(k.y) for k in keyframes]
        self._r = [float(k.r) for k in keyframes]
        if any(b < a for a, b in zip(self._t, self._t[1:], strict=False)):
            raise ValueError("keyframes must be in non-decreasing t_s")
        self._n = len(self._t)
        self._dx = self._slopes(self._x)
        self._dy = self._slopes(self._y)
        self._dr = self._slopes(self._r)
        self._last = (self._x[-1], self._y[-1], self._r[-1]) if self._n else (0.0, 0.0, 0.0)

    def _slopes(self, v: list[float]) -> list[float]:
        t = self._t
        out = []
        for i in range(self._n - 1):
            span = t[i + 1] - t[i]
            out.append((v[i + 1] - v[i]) / span if span > 0.0 else 0.0)
        return out

    def at(self, t_s: float) -> tuple[float, float, float]:
        i = bisect_right(self._t, t_s)
        if i == 0:
            return (0.0, 0.0, 0.0)
        if i == self._n:
            return self._last
        a = i - 1
        d = t_s - self._t[a]
        return (self._x[a] + d * self._dx[a], self._y[a] + d * self._dy[a],
                self._r[a] + d * self._dr[a])


# --------------------------------------------------------------------------- validation

_BAD: Any = object()  # a value that failed validation (its error is already recorded)

Parser = Callable[["_Check", Any, str], Any]


class _Check:
    """Collects errors as "{source}: {path}: {reason}"."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.errors: list[str] = []

    def fail(self, path: str, reason: str) -> Any:
        self.errors.append(f"{self.source}: {path or '(top level)'}: {reason}")
        return _BAD


def _got(v: Any) -> str:
    if v is None:
        return "nothing (null)"
    if isinstance(v, dict):
        return "a mapping"
    if isinstance(v, list):
        return f"a list of {len(v)}"
    if isinstance(v, bool):
        return "true" if v else "false"
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def _join(path: str, key: object) -> str:
    return f"{path}.{key}" if path else str(key)


def _fmt(v: float) -> str:
    return f"{v:g}"


def _number(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
            integer: bool = False) -> Parser:
    """A finite number (or integer) in a range; bools are not numbers."""
    what = "an integer" if integer else "a number"
    if lo is not None and hi is not None:
        rng = (f" {_fmt(lo)}..{_fmt(hi)}" if integer and not lo_open
               else f" in {'(' if lo_open else '['}{_fmt(lo)}, {_fmt(hi)}]")
    elif lo is not None:
        rng = f" {'>' if lo_open else '>='} {_fmt(lo)}"
    else:
        rng = ""
    reason = f"must be {what}{rng}"

    def parse(chk: _Check, v: Any, path: str) -> Any:
        types = (int,) if integer else (int, float)
        if isinstance(v, bool) or not isinstance(v, types) or not math.isfinite(v):
            return chk.fail(path, f"{reason}, got {_got(v)}")
        if (lo is not None and (v <= lo if lo_open else v < lo)) or (hi is not None and v > hi):
            return chk.fail(path, f"{reason}, got {_got(v)}")
        return int(v) if integer else float(v)

    return parse


def _choice(options: Sequence[Any]) -> Parser:
    def parse(chk: _Check, v: Any, path: str) -> Any:
        if isinstance(v, bool) or v not in options:
            names = ", ".join(str(o) for o in options)
            return chk.fail(path, f"must be one of {names}, got {_got(v)}")
        return v

    return parse


def _text(chk: _Check, v: Any, path: str) -> Any:
    if not isinstance(v, str) or not v.strip():
        return chk.fail(path, f"must be a non-empty string, got {_got(v)}")
    return v


def _list_of(item: Parser, length: int | None = None) -> Parser:
    def parse(chk: _Check, v: Any, path: str) -> Any:
        if not isinstance(v, list) or (length is not None and len(v) != length):
            want = f"a list of {length}" if length is not None else "a list"
            return chk.fail(path, f"must be {want}, got {_got(v)}")
        out = [item(chk, x, f"{path}[{i}]") for i, x in enumerate(v)]
        return _BAD if any(x is _BAD for x in out) else tuple(out)

    return parse


def _optional(inner: Parser) -> Parser:
    def parse(chk: _Check, v: Any, path: str) -> Any:
        return None if v is None else inner(chk, v, path)

    return parse


def _range(chk: _Check, v: Any, path: str) -> Any:
    pair = _list_of(_number(), 2)(chk, v, path)
    if pair is not _BAD and pair[0] > pair[1]:
        return chk.fail(path, f"must be [lo, hi] with lo <= hi, got {v}")
    return pair


Spec = dict[str, tuple[Parser, Any]]


def _fields(chk: _Check, data: Any, path: str, spec: Spec,
            required: Sequence[str] = ()) -> dict[str, Any] | None:
    """Parse a mapping against spec {key: (parser, default)}; None if data is no mapping."""
    if not isinstance(data, dict):
        chk.fail(path, f"must be a mapping, got {_got(data)}")
        return None
    out: dict[str, Any] = {}
    for key in data:
        if key not in spec:
            chk.fail(_join(path, key), f"unknown key (expected one of: {', '.join(spec)})")
    for key, (parser, default) in spec.items():
        if key in data:
            out[key] = parser(chk, data[key], _join(path, key))
        elif key in required:
            out[key] = chk.fail(_join(path, key), "missing (required)")
        else:
            out[key] = default
    return out


def _section(spec: Spec) -> Parser:
    """A nested mapping; null (``settle:`` with nothing after it) means all defaults."""

    def parse(chk: _Check, v: Any, path: str) -> Any:
        out = _fields(chk, {} if v is None else v, path, spec)
        return _BAD if out is None or _BAD in out.values() else out

    return parse


def _params(chk: _Check, v: Any, path: str) -> Any:
    if not isinstance(v, dict):
        return chk.fail(path, f"must be a mapping NAME: number, got {_got(v)}")
    out: dict[str, float] = {}
    num = _number()
    for name, value in v.items():
        p = _join(path, name)
        if not isinstance(name, str) or not PARAM_NAME.fullmatch(name):
            chk.fail(p, "parameter names are 1-16 characters A-Z, 0-9, _ starting with a letter")
            continue
        parsed = num(chk, value, p)
        if parsed is not _BAD:
            out[name] = parsed
    return out


_WHEEL = _number(1, 4, integer=True)
_UNIT = _number(-1.0, 1.0)
_NONNEG = _number(0.0)
_POS = _number(0.0, lo_open=True)
_LFT = _choice([1, -1])

_FIRMWARE: Spec = {
    "mode": (_choice(list(MODES)), "crab"),
    "orientation": (_number(1, 4, integer=True), 1),
    "lft": (_LFT, 1),
    "steering": (_choice(list(STEERING)), "table"),
    "rate_hz": (_number(1, None, integer=True), 200),
    "telemetry_hz": (_number(1, None, integer=True), 50),
    "params": (_params, {}),
}

_DROPOUT: Spec = {
    "wheel": (_WHEEL, None),
    "t_s": (_NONNEG, None),
    "duration_s": (_POS, None),
    "rail": (_choice(["low", "high"]), None),
}


def _dropout(chk: _Check, v: Any, path: str) -> Any:
    out = _fields(chk, v, path, _DROPOUT, required=list(_DROPOUT))
    if out is None or _BAD in out.values():
        return _BAD
    return PotDropout(**out)


_D = PlantConfig()
_PLANT: Spec = {
    "seed": (_number(0, None, integer=True), _D.seed),
    "pot_noise_counts": (_NONNEG, _D.pot_noise_counts),
    "pot_offset_counts": (_list_of(_number(), 4), _D.pot_offset_counts),
    "pot_gain_error": (_list_of(_number(-1.0, None, lo_open=True), 4), _D.pot_gain_error),
    "pot_spike_prob": (_number(0.0, 1.0), _D.pot_spike_prob),
    "pot_spike_counts": (_NONNEG, _D.pot_spike_counts),
    "pot_drift_counts_per_s": (_list_of(_number(), 4), _D.pot_drift_counts_per_s),
    "pot_dropouts": (_list_of(_dropout), _D.pot_dropouts),
    "lft": (_optional(_LFT), _D.lft),
    "wheel_base_in": (_POS, _D.wheel_base_in),
    "track_in": (_POS, _D.track_in),
    "initial_angle_deg": (_list_of(_number(-180.0, 180.0), 4), _D.initial_angle_deg),
    "pivot_max_rate_rads": (_POS, _D.pivot_max_rate_rads),
    "pivot_tau_s": (_POS, _D.pivot_tau_s),
    "pivot_deadband": (_number(0.0, 1.0), _D.pivot_deadband),
    "hard_stop_deg": (_number(0.0, 180.0, lo_open=True), _D.hard_stop_deg),
    "drive_max_mps": (_POS, _D.drive_max_mps),
    "drive_tau_s": (_POS, _D.drive_tau_s),
    "motor_timeout_s": (_POS, _D.motor_timeout_s),
    "physics_hz": (_number(1, None, integer=True), _D.physics_hz),
}

_KEYFRAME: Spec = {
    "t_s": (_NONNEG, None),
    "x": (_UNIT, None),
    "y": (_UNIT, None),
    "r": (_UNIT, 0.0),
}

_FLAG_LIST = _list_of(_choice(list(FLAGS)))

# Expectation keys; report.CHECKS has one checker per key (a test keeps them in step).
EXPECT: Spec = {
    "max_abs_angle_deg": (_number(0.0, 180.0, lo_open=True), 135.0),
    "settle": (_section({"tol_deg": (_POS, 2.0), "within_s": (_POS, 0.5)}), None),
    "steady_error_deg": (_POS, None),
    "drive_crab": (_section({"tol": (_POS, 0.02)}), None),
    "odom_final": (_section({"x_m": (_range, None), "y_m": (_range, None),
                             "yaw_deg": (_range, None)}), None),
    "flags_never": (_FLAG_LIST, None),
    "flags_seen": (_FLAG_LIST, None),
    "turn_radius": (_section({"x": (_UNIT, None), "tol_frac": (_POS, 0.03),
                              "settle_s": (_NONNEG, 1.5), "window_s": (_range, None)}), None),
}
SETTLE_DEFAULTS = {"tol_deg": 2.0, "within_s": 0.5}

_EVENT_ACTIONS = ("mode", "orientation", "lft", "steering", "param", "fault", "command")
# scenario event `command:` -> firmware command; inject_failure (MAV_CMD_INJECT_FAILURE)
# takes unit, type and instance (0: every wheel), passed on as they are: the firmware judges
COMMANDS = ("clear_faults", "inject_failure")
_INJECT_KEYS = ("unit", "type", "instance")
_EVENT: Spec = {
    "t_s": (_NONNEG, None),
    "mode": (_choice(list(MODES)), None),
    "orientation": (_number(1, 4, integer=True), None),
    "lft": (_LFT, None),
    "steering": (_choice(list(STEERING)), None),
    "param": (_params, None),
    "fault": (_choice(list(FAULTS)), None),
    "command": (_choice(list(COMMANDS)), None),
    "wheel": (_WHEEL, None),
    "duration_s": (_POS, None),
    "unit": (_number(0, 255, integer=True), None),
    "type": (_number(0, 255, integer=True), None),
    "instance": (_number(0, 255, integer=True), None),
}

def _raw(chk: _Check, v: Any, path: str) -> Any:
    return v  # a section parsed on its own below


_TOP: Spec = {
    "name": (_text, None),
    "duration_s": (_POS, None),
    "firmware": (_raw, None),
    "plant": (_raw, None),
    "joystick": (_raw, None),
    "events": (_raw, None),
    "expect": (_raw, None),
    "joy_hz": (_number(1, None, integer=True), 50),
    "on_firmware_loss": (_choice(["abort", "restart"]), "abort"),
}


def _parse_joystick(chk: _Check, v: Any) -> tuple[Keyframe, ...]:
    if v is None:
        return ()
    if not isinstance(v, list):
        chk.fail("joystick", f"must be a list of keyframes {{t_s, x, y, r}}, got {_got(v)}")
        return ()
    frames: list[Keyframe] = []
    for i, item in enumerate(v):
        path = f"joystick[{i}]"
        out = _fields(chk, item, path, _KEYFRAME, required=("t_s", "x", "y"))
        if out is None or _BAD in out.values():
            continue
        frame = Keyframe(**out)
        if frames and frame.t_s < frames[-1].t_s:
            chk.fail(f"{path}.t_s", f"keyframes must be in non-decreasing time, got "
                     f"{_fmt(frame.t_s)} after {_fmt(frames[-1].t_s)}")
            continue
        if len(frames) >= 2 and frames[-2].t_s == frames[-1].t_s == frame.t_s:
            chk.fail(f"{path}.t_s", f"at most two keyframes (a step) may share t_s "
                     f"{_fmt(frame.t_s)}")
            continue
        frames.append(frame)
    return tuple(frames)


def _fault_spec(item: Any) -> tuple[Spec, tuple[str, ...]]:
    """_EVENT plus the parameters of the event's fault kind (if it names a known one)."""
    kind = KINDS.get(item.get("fault")) if isinstance(item, dict) else None
    if kind is None:
        return _EVENT, ()
    spec = dict(_EVENT)
    for name, p in kind.params.items():
        spec[name] = (_number(p.lo, p.hi, lo_open=p.lo_open, integer=p.integer),
                      None if p.default is REQUIRED else p.default)
    return spec, tuple(n for n, p in kind.params.items() if p.default is REQUIRED)


def _shove_ok(chk: _Check, item: dict[str, Any], out: dict[str, Any], path: str) -> bool:
    """shove: with a wheel a pivot kick (rate_rads), without one a chassis push."""
    push = ("dx_m", "dy_m", "dyaw_deg")
    if out["wheel"] is not None:
        extra = [k for k in push if k in item]
        if extra:
            chk.fail(_join(path, extra[0]), "only for a chassis push (shove without wheel)")
            return False
        if out["rate_rads"] == 0.0:
            chk.fail(_join(path, "rate_rads"), "missing or 0 (a pivot shove needs a rate kick)")
            return False
    elif "rate_rads" in item:
        chk.fail(_join(path, "rate_rads"), "only with a wheel (a pivot shove)")
        return False
    elif all(out[k] == 0.0 for k in push):
        chk.fail(path, "shove without wheel needs one of dx_m, dy_m, dyaw_deg (non-zero)")
        return False
    return True


def _inject_keys_ok(chk: _Check, item: dict[str, Any], out: dict[str, Any], path: str) -> bool:
    """unit and type with command: inject_failure (instance optional), never without."""
    inject = out["command"] == "inject_failure"
    for key in _INJECT_KEYS:
        if key in item and not inject:
            chk.fail(_join(path, key), "only allowed with command: inject_failure")
            return False
        if inject and key != "instance" and out[key] is None:
            chk.fail(_join(path, key), "missing (required for command inject_failure)")
            return False
    return True


def _command_data(out: dict[str, Any]) -> dict[str, Any]:
    if out["command"] != "inject_failure":
        return {"command": out["command"]}
    return {"command": out["command"], "unit": out["unit"], "type": out["type"],
            "instance": out["instance"] or 0}  # PX4: instance 0 is every one


def _parse_event(chk: _Check, item: Any, path: str, duration_s: float) -> list[Event]:
    spec, required = _fault_spec(item)
    out = _fields(chk, item, path, spec, required=("t_s",) + required)
    if out is None or _BAD in out.values() or not _inject_keys_ok(chk, item, out, path):
        return []
    t = out["t_s"]
    if isinstance(duration_s, float) and t > duration_s:
        chk.fail(f"{path}.t_s", f"must be within duration_s {_fmt(duration_s)}, got {_fmt(t)}")
        return []
    actions = [k for k in item if k in _EVENT_ACTIONS]  # file order = order of application
    if not actions:
        chk.fail(path, f"needs at least one of: {', '.join(_EVENT_ACTIONS)}")
        return []
    fault = out["fault"]
    if fault is None:
        for key in ("wheel", "duration_s"):
            if key in item:
                chk.fail(_join(path, key), "only allowed with a fault")
                return []
    elif fault in WHEEL_FAULTS and out["wheel"] is None:
        chk.fail(_join(path, "wheel"), f"missing (required for fault {fault})")
        return []
    elif fault in LINK_FAULTS and out["wheel"] is not None:
        chk.fail(_join(path, "wheel"), f"not allowed for fault {fault} "
                 f"(a fault of the {WHERE[KINDS[fault].where]}, not of a wheel)")
        return []
    elif fault == "shove" and not _shove_ok(chk, item, out, path):
        return []
    events = []
    for kind in actions:
        if kind in ("mode", "steering"):
            table = MODES if kind == "mode" else STEERING
            events.append(Event(t, kind, {kind: out[kind], "value": table[out[kind]]}))
        elif kind in ("orientation", "lft"):
            events.append(Event(t, kind, {"value": out[kind]}))
        elif kind == "param":
            events += [Event(t, "param", {"name": n, "value": val})
                       for n, val in out["param"].items()]
        elif kind == "command":
            events.append(Event(t, "command", _command_data(out)))
        else:
            params = {n: out[n] for n in KINDS[fault].params}
            events.append(Event(t, "fault", {"fault": fault, "wheel": out["wheel"],
                                             "duration_s": out["duration_s"],
                                             "params": params}))
    return events


def _parse_expect(chk: _Check, v: Any) -> dict[str, Any]:
    out = _fields(chk, {} if v is None else v, "expect", EXPECT) or {}
    expect = {k: val for k, val in out.items() if val is not None and val is not _BAD}
    odom = expect.get("odom_final")
    if odom is not None:
        expect["odom_final"] = {k: val for k, val in odom.items() if val is not None}
        if not expect["odom_final"]:
            chk.fail("expect.odom_final", "needs at least one of x_m, y_m, yaw_deg")
    turn = expect.get("turn_radius")
    if turn is not None and turn["x"] is None:
        chk.fail("expect.turn_radius.x", "missing (required: the stick x of the steady turn)")
    return expect


def parse_scenario(data: Any, source: str) -> Scenario:
    """Validate a decoded scenario mapping; raise ScenarioError listing every problem."""
    chk = _Check(source)
    top = _fields(chk, data, "", _TOP, required=("name", "duration_s"))
    if top is None:
        raise ScenarioError("\n".join(chk.errors))

    fw = _fields(chk, {} if top["firmware"] is None else top["firmware"], "firmware", _FIRMWARE)
    pl = _fields(chk, {} if top["plant"] is None else top["plant"], "plant", _PLANT)
    joystick = _parse_joystick(chk, top["joystick"])
    events: list[Event] = []
    raw_events = top["events"] or []
    if not isinstance(raw_events, list):
        chk.fail("events", f"must be a list, got {_got(raw_events)}")
        raw_events = []
    for i, item in enumerate(raw_events):
        events += _parse_event(chk, item, f"events[{i}]", top["duration_s"])
    events.sort(key=lambda e: e.t_s)  # stable: same-time events keep their file order
    expect = _parse_expect(chk, top["expect"])

    if fw is not None and _BAD not in (fw["rate_hz"], fw["telemetry_hz"]):
        rate = fw["rate_hz"]
        if 1_000_000 % rate:
            chk.fail("firmware.rate_hz", f"must divide 1000000 (whole-microsecond tick), "
                     f"got {rate}")
        if fw["telemetry_hz"] > rate:
            chk.fail("firmware.telemetry_hz", f"must be <= rate_hz {rate}, "
                     f"got {fw['telemetry_hz']}")
        if top["joy_hz"] is not _BAD and top["joy_hz"] > rate:
            chk.fail("joy_hz", f"must be <= firmware.rate_hz {rate}, got {top['joy_hz']}")
    if pl is not None and _BAD not in (pl["initial_angle_deg"], pl["hard_stop_deg"]):
        for k, a in enumerate(pl["initial_angle_deg"]):
            if abs(a) > pl["hard_stop_deg"]:
                chk.fail(f"plant.initial_angle_deg[{k}]", f"must be within hard_stop_deg "
                         f"±{_fmt(pl['hard_stop_deg'])}, got {_fmt(a)}")

    if chk.errors:
        raise ScenarioError("\n".join(chk.errors))
    assert fw is not None and pl is not None
    return Scenario(
        name=top["name"], duration_s=top["duration_s"], path=source,
        firmware=FirmwareConfig(**fw), plant=PlantConfig(**pl), joystick=joystick,
        events=tuple(events), expect=expect, joy_hz=top["joy_hz"],
        on_firmware_loss=top["on_firmware_loss"],
    )


class _Loader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys (PyYAML silently keeps the last)."""


def _mapping_no_duplicates(loader: _Loader, node: yaml.MappingNode) -> dict[Any, Any]:
    loader.flatten_mapping(node)
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node)
        try:
            first = seen.get(key)
        except TypeError:
            continue  # unhashable key: construct_mapping reports it
        if first is not None:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (first on line {first + 1})",
                key_node.start_mark)
        seen[key] = key_node.start_mark.line
    return loader.construct_mapping(node)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_no_duplicates)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioError(f"{source}: cannot read scenario: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise ScenarioError(f"{source}: not UTF-8 text: {e.reason}") from None
    try:
        data = yaml.load(text, Loader=_Loader)  # a SafeLoader subclass
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "YAML"
        problem = getattr(e, "problem", None) or str(e)
        context = getattr(e, "context", None)
        detail = f"{problem} ({context})" if context else problem
        raise ScenarioError(f"{source}: {where}: YAML syntax error: {detail}") from None
    if data is None:
        raise ScenarioError(f"{source}: (top level): empty file, expected a scenario mapping")
    return parse_scenario(data, source)


@dataclass
class DriveInput:
    """What drives a run: a joystick source and scripted events."""

    at: Callable[[float], tuple[float, float, float]]
    duration_s: float
    jump_times_s: Sequence[float] = ()
    events: Sequence[Event] = ()
    joy_hz: int = 50  # MANUAL_CONTROL rate, plus one at every jump

    @classmethod
    def from_scenario(cls, scn: Scenario) -> DriveInput:
        js = Joystick(scn.joystick)
        return cls(js.at, scn.duration_s, sorted({k.t_s for k in scn.joystick}), scn.events,
                   scn.joy_hz)

    def schedule(self) -> Schedule:
        """A fresh walk through the events and joystick jumps, tick by tick."""
        return Schedule(self.events, self.jump_times_s)


class Schedule:
    """What falls due up to each tick of a run: ``due(t_us) -> (events, jumped)``, with t_us
    non-decreasing from call to call; a time within 1 ns of the tick counts as due."""

    def __init__(self, events: Sequence[Event], jump_times_s: Sequence[float]) -> None:
        self._events = sorted(events, key=lambda e: e.t_s)
        # a session's times come as a typed array (8 bytes each): held, not copied to floats
        self._jumps = jump_times_s if isinstance(jump_times_s, array) else list(jump_times_s)
        self._ei = self._ji = 0
        self._next_jump_us = self._jumps[0] * 1e6 if self._jumps else math.inf

    def due(self, t_us: int) -> tuple[list[Event], bool]:
        events, ei = self._events, self._ei
        got: list[Event] = []
        while ei < len(events) and events[ei].t_s * 1e6 <= t_us + 1e-3:
            got.append(events[ei])
            ei += 1
        self._ei = ei
        if not self._next_jump_us <= t_us + 1e-3:  # the tick's usual answer, no look-up
            return got, False
        jumps, ji = self._jumps, self._ji
        while ji < len(jumps) and jumps[ji] * 1e6 <= t_us + 1e-3:
            ji += 1
        self._ji = ji
        self._next_jump_us = jumps[ji] * 1e6 if ji < len(jumps) else math.inf
        return got, True

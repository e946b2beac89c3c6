"""The protocol sources, as the rig sees them.

- every wire constant: drive modes, steering laws and flag bits from the generated
  dialect, CAN ids from the DBC, and the robot's wiring (``K_C``, ``WIRING``);
- the CAN database (the package's copy of ``protocol/pivot.dbc``) loaded with
  cantools; for the tick path each message also gets a :class:`FastCodec` derived from the same
  database (shift-and-mask on one integer), checked against cantools in tests;
- the MAVLink dialect module generated from ``protocol/pivot.xml`` by the
  build (``make``), imported as :data:`mav`.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import math
import struct
from functools import cache, lru_cache
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import cantools

from pivotrig.errors import RigError

PACKAGE_DIR = Path(__file__).resolve().parent
REPO_DIR = PACKAGE_DIR.parent.parent  # a source checkout: firmware builds, scenarios
GENERATED_DIR = PACKAGE_DIR / "_generated"  # built by `make gen`, shipped in the wheel
DBC_PATH = GENERATED_DIR / "pivot.dbc"  # a copy of protocol/pivot.dbc, made by `make gen`


@lru_cache(maxsize=1)
def _mav_module() -> ModuleType:
    try:
        return importlib.import_module("pivotrig._generated.pivot_mavlink")
    except ImportError as e:
        raise RigError(
            "the MAVLink dialect module is not generated: run `make` in the repository "
            f"(protocol/gen.py python rig/pivotrig/_generated) [{e}]") from e


class _LazyMav:
    def __getattr__(self, name: str) -> Any:
        return getattr(_mav_module(), name)


mav = _LazyMav()


def load_dialect() -> None:
    """Load the dialect now (it loads on first use otherwise): before a real-time loop."""
    _mav_module()


def _enum(name: str, prefix: str) -> dict[str, int]:
    """{short lower-case name: value} of a dialect enum, in value order (no ENUM_END)."""
    entries = _mav_module().enums[name]
    return {e.name.removeprefix(prefix).lower(): int(v) for v, e in sorted(entries.items())
            if not e.name.endswith("_ENUM_END")}


# --------------------------------------------------------------------------- wire constants
# From protocol/pivot.xml (the generated dialect): drive modes, steering laws, flag bits.
MODES = _enum("PIVOT_DRIVE_MODE", "PIVOT_DRIVE_MODE_")  # crab 1 .. swerve 5
MODE_NAMES = {v: k for k, v in MODES.items()}
STEERING = _enum("PIVOT_STEERING", "PIVOT_STEERING_")  # table 0, continuous 1
FLAGS = _enum("PIVOT_STATUS_FLAG", "PIVOT_FLAG_")  # PIVOT_STATUS.flags bits by name
SIM_FAULTS = _enum("PIVOT_SIM_FAULT", "PIVOT_SIM_FAULT_")  # SIM_FAULT_REQ.FAULT: kind names
CAL_PARAM5 = 4.0  # MAV_CMD_PREFLIGHT_CALIBRATION param5 of the pot-offset calibration

# The robot's wiring, which no protocol file states (docs/drive-logic.md):
WHEELS = 4
K_C = 1024.0 / (1.5 * math.pi)  # pot counts per rad, exact (the note's 217 is rounded)
POT_CENTRE = 512.0  # pot counts at a pivot angle of 0
WIRING = (1, -1, -1, 1)  # drive motor k rolls its wheel at cmd_k * WIRING[k] * lft

# CAN ids from protocol/pivot.dbc, by message name (loaded on first use: cantools is slow
# to import, and a CLI that never touches CAN need not pay for it).
_CAN_IDS = {"POT_ID": "POT_FEEDBACK", "TICK_ID": "SIM_TICK", "STEER_ID": "STEER_CMD",
            "DRIVE_ID": "DRIVE_CMD", "SIM_FAULT_ID": "SIM_FAULT_REQ"}


def __getattr__(name: str) -> int:
    if name in _CAN_IDS:
        return int(_can_layouts()[_CAN_IDS[name]].frame_id)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# The layouts the FastCodecs need, cached as JSON by `make gen` beside the DBC copy, with
# the DBC's SHA-256: a run reads them in a millisecond where cantools' import and the
# DBC parse took ~0.1-0.4 s. A cache that does not match the DBC is ignored (cantools).
LAYOUTS_PATH = GENERATED_DIR / "pivot_can.json"


class _Layout:
    """What FastCodec reads of a cantools Message (and of a signal), from the cache."""

    def __init__(self, **kw: Any) -> None:
        self.__dict__.update(kw)


def _layouts_from_dbc() -> dict[str, dict[str, Any]]:
    return {m.name: {"name": m.name, "frame_id": int(m.frame_id), "length": int(m.length),
                     "signals": [{"name": s.name, "start": int(s.start), "length": int(s.length),
                                  "is_signed": bool(s.is_signed), "scale": float(s.scale),
                                  "offset": float(s.offset), "byte_order": s.byte_order}
                                 for s in m.signals]}
            for m in dbc().messages}


def _dbc_sha256() -> str:
    try:
        return hashlib.sha256(DBC_PATH.read_bytes()).hexdigest()
    except OSError as e:
        raise RigError(f"{DBC_PATH}: cannot load the CAN database (run `make gen`): {e}") from e


def write_can_layouts(path: Path = LAYOUTS_PATH) -> None:
    """The cache of the DBC's message layouts (`make gen`)."""
    doc = {"dbc_sha256": _dbc_sha256(), "messages": _layouts_from_dbc()}
    path.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")


@lru_cache(maxsize=1)
def _can_layouts() -> dict[str, Any]:
    """Message layouts by name: the cache when it matches the DBC, else from cantools."""
    try:
        doc = json.loads(LAYOUTS_PATH.read_text())
        fresh = doc.get("dbc_sha256") == _dbc_sha256()
    except (OSError, ValueError, AttributeError):
        fresh = False
    msgs = doc["messages"] if fresh else _layouts_from_dbc()
    return {name: _Layout(**{**m, "signals": [_Layout(**sg) for sg in m["signals"]]})
            for name, m in msgs.items()}


class FastCodec:
    """Encode/decode one DBC message with plain integer arithmetic.

    Supports little-endian (Intel) signals, which is all pivot.dbc uses; any
    other layout raises at construction so a DBC edit cannot go unnoticed.
    """

    def __init__(self, message: cantools.database.Message | _Layout) -> None:
        self.name = message.name
        self.frame_id = message.frame_id
        self.length = message.length
        self.signals: list[tuple[str, int, int, bool, float, float]] = []
        for s in message.signals:
            if s.byte_order != "little_endian":
                raise RigError(f"{DBC_PATH}: {message.name}.{s.name}: fast codec needs Intel order")
            self.signals.append((s.name, s.start, s.length, s.is_signed, float(s.scale),
                                 float(s.offset)))
        self.names = [s[0] for s in self.signals]
        # byte-aligned 8/16/32-bit signals filling the frame: one struct call
        fmt = {(8, False): "B", (8, True): "b", (16, False): "H", (16, True): "h",
               (32, False): "I", (32, True): "i"}
        pos, codes = 0, []
        for _, start, length, signed, _, _ in self.signals:
            code = fmt.get((length, signed))
            if code is None or start != pos:
                codes = []
                break
            codes.append(code)
            pos += length
        self._struct = (struct.Struct("<" + "".join(codes))
                        if codes and pos == 8 * self.length else None)

    def encode_raw(self, raws: list[int] | tuple[int, ...]) -> bytes:
        """Raw (unscaled) integer per signal, in DBC order."""
        if self._struct is not None:
            try:
                return self._struct.pack(*raws)
            except struct.error:
                pass  # out of the signal's range: masked below, as the generic path does
        acc = 0
        for (_, start, length, _, _, _), raw in zip(self.signals, raws, strict=True):
            acc |= (int(raw) & ((1 << length) - 1)) << start
        return acc.to_bytes(self.length, "little")

    def encode(self, values: list[float] | tuple[float, ...]) -> bytes:
        """Physical values per signal, rounded to the nearest raw step and
        saturated into the signal's raw range."""
        raws = []
        for (_, _, length, signed, scale, offset), v in zip(self.signals, values, strict=True):
            raw = round((v - offset) / scale)
            lo, hi = ((-(1 << (length - 1)) + 1, (1 << (length - 1)) - 1) if signed
                      else (0, (1 << length) - 1))
            raws.append(lo if raw < lo else min(raw, hi))
        return self.encode_raw(raws)

    def decode_raw(self, data: bytes) -> list[int]:
        if len(data) != self.length:
            raise RigError(f"CAN {self.name} (0x{self.frame_id:X}): {len(data)} data bytes, "
                           f"the DBC says {self.length}")
        if self._struct is not None:
            return list(self._struct.unpack(data))
        acc = int.from_bytes(data, "little")
        out = []
        for _, start, length, signed, _, _ in self.signals:
            v = (acc >> start) & ((1 << length) - 1)
            if signed and v >> (length - 1):
                v -= 1 << length
            out.append(v)
        return out

    def scaled_decoder(self, k: float) -> Any:
        """data -> [raw * k per signal], as ``[v * k for v in decode_raw(data)]`` (the tick
        path's STEER_CMD and DRIVE_CMD: one struct call for a frame of 4 int16)."""
        unpack, length, decode_raw = (self._struct.unpack if self._struct is not None
                                      else None), self.length, self.decode_raw
        if unpack is None or len(self.signals) != 4:
            return lambda data: [v * k for v in decode_raw(data)]

        def decode(data: bytes) -> list[float]:
            if len(data) != length:
                decode_raw(data)  # raises, naming the message
            a, b, c, d = unpack(data)
            return [a * k, b * k, c * k, d * k]

        return decode

    def decode(self, data: bytes) -> list[float]:
        raws = self.decode_raw(data)
        return [raw * s[4] + s[5] for raw, s in zip(raws, self.signals, strict=True)]


@lru_cache(maxsize=1)
def dbc() -> cantools.database.Database:
    import cantools  # ~0.4 s to import: only when CAN is used

    try:
        return cantools.database.load_file(str(DBC_PATH))
    except (OSError, cantools.database.UnsupportedDatabaseFormatError) as e:
        raise RigError(f"{DBC_PATH}: cannot load the CAN database (run `make gen`): {e}") from e


@cache
def codec(name: str) -> FastCodec:
    try:
        return FastCodec(_can_layouts()[name])
    except KeyError:
        raise RigError(f"{DBC_PATH}: no CAN message {name!r}") from None

"""A real board as a target: its links, its bench profile and the preflight checks.

MAVLink on a serial port (or any link URL), CAN on any python-can interface. The
profile (YAML) stands in for the flags and says what the board must report before
anything moves (:func:`preflight`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import yaml

from pivotrig.errors import RigError
from pivotrig.io.can import open_can
from pivotrig.io.mavlink import MavLink, read_param
from pivotrig.protocol import mav

if TYPE_CHECKING:
    import can


class BoardTarget:
    """A real board: MAVLink on a serial port (or any link URL), CAN on a python-can
    interface. Nothing to start or stop; the firmware keeps its own clock."""

    name = "board"
    telemetry_hz_max = 200
    pot_hz_max: int | None = None
    remote_ok = True  # the user named its URL: a robot radio's address is fine (only here)

    def __init__(self, mavlink_url: str, can_spec: str,
                 profile: dict[str, Any] | None = None) -> None:
        self.mavlink_url = mavlink_url
        self.can_spec = can_spec
        self.profile = profile or {}

    def start(self) -> tuple[str, str]:
        return self.mavlink_url, self.can_spec

    def open_bus(self, channel: str, python_can: bool = True) -> can.BusABC:
        return open_can(channel)  # any python-can interface

    def restart(self) -> tuple[str, str]:
        raise RigError("a board cannot be restarted by the rig (on_firmware_loss: abort)")

    def alive(self) -> bool:
        return True

    def wait_ready(self, link: MavLink) -> list[Any]:
        return []

    def firmware_pid(self) -> int | None:
        return None

    def preflight(self, link: MavLink) -> list[str]:
        return preflight(link, self.profile) if self.profile else []

    def wait_exit(self, timeout: float) -> bool:
        return False

    def describe_exit(self) -> str:
        return "board"

    def sched(self) -> dict[str, Any]:
        return {}  # the board schedules itself

    def kill(self) -> None:
        raise RigError("firmware_kill needs a firmware process (sitl or qemu), not a board")

    def stop(self) -> None:
        pass


# --------------------------------------------------------------------------- bench profile

PROFILE_KEYS = {"mavlink", "can", "firmware_version", "geometry", "signing_key"}
GEOMETRY_PARAMS = {"wheel_base_in": "GEO_BASE_IN", "track_in": "GEO_TRACK_IN"}


def load_profile(path: str) -> dict[str, Any]:
    """A bench profile (YAML): links, bitrate (in `can`), geometry, firmware version."""
    try:
        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f) or {}
    except (OSError, yaml.YAMLError) as e:
        raise RigError(f"{path}: cannot read the bench profile: {e}") from e
    if not isinstance(data, dict):
        raise RigError(f"{path}: a bench profile is a mapping of {', '.join(sorted(PROFILE_KEYS))}")
    unknown = set(data) - PROFILE_KEYS
    if unknown:
        raise RigError(f"{path}: {', '.join(sorted(unknown))}: unknown key(s); "
                       f"expected {', '.join(sorted(PROFILE_KEYS))}")
    geo = data.get("geometry") or {}
    if not isinstance(geo, dict) or set(geo) - set(GEOMETRY_PARAMS):
        raise RigError(f"{path}: geometry: expected {{wheel_base_in, track_in}} in inches")
    for k, v in geo.items():
        if not isinstance(v, (int, float)) or isinstance(v, bool) or v <= 0:
            raise RigError(f"{path}: geometry.{k}: must be a positive number of inches, got {v!r}")
    return data


def firmware_version(link: MavLink, timeout: float = 2.0) -> str:
    """major.minor.patch from AUTOPILOT_VERSION."""
    link.command_long(mav.MAV_CMD_REQUEST_MESSAGE, 148.0)
    m = link.recv_match("AUTOPILOT_VERSION", timeout)
    if m is None:
        raise RigError(f"{link.url}: the firmware did not answer AUTOPILOT_VERSION")
    v = m.flight_sw_version
    return f"{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}"


def preflight(link: MavLink, profile: dict[str, Any]) -> list[str]:
    """Check what the board reports against the profile; RigError on a mismatch, before
    any motor can move. Returns what was checked, for the operator."""
    checked = []
    want = profile.get("firmware_version")
    if want is not None:
        got = firmware_version(link)
        if str(want) != got:
            raise RigError(f"firmware version mismatch: the board reports {got}, the profile "
                           f"expects {want}; nothing was moved")
        checked.append(f"firmware {got}")
    for key, pname in GEOMETRY_PARAMS.items():
        if key in (profile.get("geometry") or {}):
            got_v = read_param(link, pname)
            want_v = float(profile["geometry"][key])
            if abs(got_v - want_v) > 1e-3:
                raise RigError(f"geometry mismatch: {pname} is {got_v:g} in on the board, the "
                               f"profile says {key} {want_v:g} in; nothing was moved")
            checked.append(f"{pname} {got_v:g} in")
    return checked

"""The steering law of snake and automobile modes (drive-logic.md), on the rig side.

An independent Python statement of what the firmware's drive_tables.c computes, used by
the report's ``turn_radius`` check: the virtual front-centre wheel is steered to
theta = sign(x)(pi/2)x^2; snake turns about a point on the crosswise line through the
centre at R = (L/2) cot|theta|, automobile about a point on the rear-axle line at
R_a = L cot|theta| from the long axis. L is the wheel base along the drive direction
(x-bias: the long axis), T the track across it. A turn that would put a pivot past the
soft limit is limited to the tightest reachable one, as the firmware does.
"""

from __future__ import annotations

import math

IN_TO_M = 0.0254
TABLE_N = 20
# CP of each relative wheel (rear-right, rear-left, front-left, front-right), y-bias:
# motors outboard (internals.md, drive.h).
_CP_Y = (-0.5 * math.pi, 0.5 * math.pi, -0.5 * math.pi, 0.5 * math.pi)


def bias_of(orientation: int) -> str:
    return "y" if orientation in (2, 4) else "x"


def _sizes(bias: str, wheel_base_in: float, track_in: float) -> tuple[float, float]:
    """(L, T): wheel base along the drive direction and track across it, inches."""
    return (wheel_base_in, track_in) if bias == "x" else (track_in, wheel_base_in)


def _left_turn_psi(mode: str, theta: float, length: float, track: float) -> list[float]:
    a, b = track / 2.0, length / 2.0
    lb = b if mode == "snake" else length
    c, s = math.cos(theta), math.sin(theta)
    h, p, q = lb * s, lb * c + a * s, lb * c - a * s
    out, inside = math.atan2(h, p), math.atan2(h, q)
    if mode == "snake":
        return [-out, -inside, inside, out]
    return [0.0, 0.0, inside, out]


def theta_max(mode: str, bias: str, wheel_base_in: float, track_in: float,
              lim_deg: float) -> float:
    """Largest theta keeping every pivot of the turn within +-lim_deg (both directions)."""
    length, track = _sizes(bias, wheel_base_in, track_in)
    cp = _CP_Y if bias == "y" else (0.0,) * 4
    lim = math.radians(lim_deg)

    def ok(theta: float) -> bool:
        psi = _left_turn_psi(mode, theta, length, track)
        right = [-psi[1], -psi[0], -psi[3], -psi[2]]
        return all(abs(c + p) <= lim for turn in (psi, right)
                   for c, p in zip(cp, turn, strict=True))

    lo, hi = 0.0, 0.5 * math.pi
    if ok(hi):
        return hi
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def table_x(x: float) -> float:
    """Representative x of the note's range that x falls in (steering = table)."""
    half = TABLE_N // 2
    return max(-half, min(half, math.floor(x * half + 0.5))) / half


def centre_radius_m(mode: str, orientation: int, x: float, table: bool,
                    wheel_base_in: float = 14.0, track_in: float = 10.0,
                    lim_deg: float = 130.0) -> tuple[float, bool]:
    """Radius of the path of the robot's centre for stick x, metres (inf: straight), and
    whether the arc limit shortened the turn. Snake: R. Automobile: sqrt(R_a^2 + (L/2)^2),
    the centre being L/2 ahead of the rear axle the ICR lies on."""
    if mode not in ("snake", "auto"):
        raise ValueError(f"turn radius is defined for snake and auto modes, got {mode!r}")
    bias = bias_of(orientation)
    xe = table_x(x) if table else x
    theta = 0.5 * math.pi * xe * xe
    tmax = theta_max(mode, bias, wheel_base_in, track_in, lim_deg)
    limited = theta > tmax
    theta = min(theta, tmax)
    length, _ = _sizes(bias, wheel_base_in, track_in)
    if theta <= 0.0:
        return math.inf, limited
    cot = math.cos(theta) / math.sin(theta)
    r_in = 0.5 * length * cot if mode == "snake" else math.hypot(length * cot, 0.5 * length)
    return r_in * IN_TO_M, limited

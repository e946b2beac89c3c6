"""The check drive after a calibration (`pivotrig calibrate --verify`), wheels off the
ground, through the firmware's MAV_CMD_PIVOT_STEER_TEST (one pivot at a time, the other
steering motors off, every drive motor held at 0).

Per wheel:
1. wiring: an open-loop nudge each way (STEER_TEST open loop); the pot that moves must be
   the wheel's own and move the right way (a positive command turns the pivot
   counter-clockwise, its angle estimate rises). Another wheel's pot moving = the two
   wheels' pots swapped; its own the wrong way = a reversed pot (or motor);
2. angles: closed loop to 0, +45, -45, +90, -90 and back to 0 deg; the settled error
   (mean of estimate - target once settled) and the direction of each move.
A wheel failing 1 skips 2 (closed loop on a miswired pot runs away).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from math import degrees

from pivotrig.errors import RigError
from pivotrig.io.mavlink import MavLink
from pivotrig.protocol import mav

ANGLES_DEG = (0.0, 45.0, -45.0, 90.0, -90.0, 0.0)
NUDGE_CMD = 0.25  # open-loop steering command of the wiring check
NUDGE_S = 0.2  # ...held this long each way
MOVE_MIN_DEG = 3.0  # a nudge must move a pot at least this much
SETTLE_TOL_DEG = 2.0  # |settled error| allowed
SETTLE_WINDOW_S = 0.3  # settled = within 0.5 deg of its mean over this window
STEP_TIMEOUT_S = 3.0
CROSS_TOL_DEG = 3.0  # a limp pivot may drift this much while another moves


class VerifyError(RigError):
    """The firmware did not answer the steer test."""


class SteerTestRefused(VerifyError):
    """The firmware refused a steer test (the reason is its STATUSTEXT)."""


@dataclass
class Step:
    target_deg: float
    settled_deg: float  # mean estimate once settled (nan: never settled)
    error_deg: float
    direction_ok: bool
    settled: bool

    @property
    def ok(self) -> bool:
        return self.settled and self.direction_ok and abs(self.error_deg) <= SETTLE_TOL_DEG


@dataclass
class WheelCheck:
    wheel: int
    problem: str = ""  # empty: wiring ok
    response_deg: list[float] = field(default_factory=list)  # per wheel, to the nudges
    steps: list[Step] = field(default_factory=list)
    cross_deg: float = 0.0  # largest drift of a limp pivot during the steps

    @property
    def ok(self) -> bool:
        return (not self.problem and len(self.steps) == len(ANGLES_DEG)
                and all(s.ok for s in self.steps) and self.cross_deg <= CROSS_TOL_DEG)


@dataclass
class VerifyReport:
    wheels: list[WheelCheck]

    @property
    def ok(self) -> bool:
        return all(w.ok for w in self.wheels)


class _Tel:
    """PIVOT_STATUS estimates (deg) as they come, with heartbeats kept going."""

    def __init__(self, link: MavLink) -> None:
        self.link = link
        self.last: tuple[float, ...] | None = None
        self.flags = 0
        self._hb = 0.0

    def pump(self, timeout: float = 0.02) -> list[tuple[float, tuple[float, ...]]]:
        now = self.link.clock()
        if now - self._hb > 0.5:
            self.link.heartbeat()
            self._hb = now
        out = []
        for m in self.link.poll(timeout):
            if m.get_type() == "PIVOT_STATUS":
                self.last = tuple(degrees(v) for v in m.estimate_rad)
                self.flags = int(m.flags)
                out.append((self.link.clock(), self.last))
        return out

    def collect(self, seconds: float) -> list[tuple[float, tuple[float, ...]]]:
        out: list[tuple[float, tuple[float, ...]]] = []
        t_end = self.link.clock() + seconds
        while self.link.clock() < t_end:
            out += self.pump()
        return out

    def current(self) -> tuple[float, ...]:
        t_end = self.link.clock() + 2.0
        got = self.pump()
        while not got and self.link.clock() < t_end:
            got = self.pump()
        if not got:
            raise VerifyError(f"{self.link.url}: no PIVOT_STATUS within 2 s")
        return got[-1][1]


def _steer_test(link: MavLink, wheel: int, mode: int, value: float, hold_ms: float) -> None:
    link.command_long(mav.MAV_CMD_PIVOT_STEER_TEST, float(wheel), float(mode), float(value),
                      float(hold_ms))
    texts: list[str] = []
    t_end = link.clock() + 2.0
    while link.clock() < t_end:
        for m in link.poll(0.05):
            if m.get_type() == "STATUSTEXT":
                t = m.text
                texts.append((t.decode("ascii", "replace") if isinstance(t, bytes) else
                              str(t)).rstrip("\x00"))
            elif m.get_type() == "COMMAND_ACK" and m.command == mav.MAV_CMD_PIVOT_STEER_TEST:
                if m.result != mav.MAV_RESULT_ACCEPTED:
                    raise SteerTestRefused(texts[-1] if texts else "no reason given")
                return
    raise VerifyError(f"{link.url}: no COMMAND_ACK to MAV_CMD_PIVOT_STEER_TEST within 2 s")


def _wiring(link: MavLink, tel: _Tel, k: int) -> WheelCheck:
    """Nudge wheel k open loop each way; which estimate moved, which way."""
    chk = WheelCheck(k)
    response = [0.0] * 4
    for sign in (1.0, -1.0):
        before = tel.current()
        _steer_test(link, k, 1, sign * NUDGE_CMD, NUDGE_S * 1000.0)
        tel.collect(NUDGE_S)
        _steer_test(link, k, 1, 0.0, 1000.0)  # limp, still under test, while it coasts
        tel.collect(0.15)
        after = tel.current()
        for j in range(4):
            response[j] += sign * (after[j] - before[j])
    chk.response_deg = [round(r, 2) for r in response]
    j = max(range(4), key=lambda i: abs(response[i]))
    if abs(response[j]) < MOVE_MIN_DEG:
        chk.problem = (f"did not move on an open-loop command (moved {response[k - 1]:+.1f} "
                       "deg): jammed, stalled or motor unplugged")
    elif j != k - 1:
        chk.problem = (f"its pivot moved wheel {j + 1}'s pot ({response[j]:+.1f} deg, its own "
                       f"{response[k - 1]:+.1f}): pots of wheels {k} and {j + 1} swapped")
    elif response[j] < 0:
        chk.problem = (f"turned the wrong way ({response[j]:+.1f} deg on a positive "
                       "command): reversed pot (or steering motor wired the other way)")
    return chk


def _angles(link: MavLink, tel: _Tel, chk: WheelCheck,
            on_settled: Callable[[], None] | None) -> None:
    k = chk.wheel
    rest = tel.current()
    prev = rest[k - 1]
    for target in ANGLES_DEG:
        _steer_test(link, k, 0, target, (STEP_TIMEOUT_S + 1.0) * 1000.0)
        t0 = link.clock()
        samples: list[tuple[float, tuple[float, ...]]] = []
        settled = False
        while link.clock() - t0 < STEP_TIMEOUT_S:
            samples += tel.pump()
            win = [e for t, e in samples if t >= link.clock() - SETTLE_WINDOW_S]
            if (link.clock() - t0 > SETTLE_WINDOW_S + 0.1 and len(win) >= 5
                    and max(e[k - 1] for e in win) - min(e[k - 1] for e in win) < 0.5):
                settled = True
                break
        for _, e in samples:
            chk.cross_deg = max(chk.cross_deg, *(abs(e[j] - rest[j]) for j in range(4)
                                                  if j != k - 1))
        win = [e[k - 1] for t, e in samples if t >= link.clock() - SETTLE_WINDOW_S] or [
            float("nan")]
        mean = sum(win) / len(win)
        if on_settled is not None:
            on_settled()
        want = target - prev
        moved = mean - prev
        direction_ok = abs(want) < 1.0 or (moved * want > 0)
        chk.steps.append(Step(target, round(mean, 2), round(mean - target, 2), direction_ok,
                              settled))
        prev = mean


def verify_drive(link: MavLink, wheels: Sequence[int] = (1, 2, 3, 4),
                 progress: Callable[[str], None] | None = None,
                 on_settled: Callable[[], None] | None = None) -> VerifyReport:
    """Run the check drive; the firmware ends each test by itself if the rig goes away.
    on_settled() is called as each angle step is measured (a test looks at the truth)."""
    tel = _Tel(link)
    link.heartbeat()
    link.command_long(mav.MAV_CMD_PIVOT_CLEAR_FAULTS)
    tel.collect(0.2)
    checks = []
    try:
        for k in wheels:
            if progress is not None:
                progress(f"  verify wheel {k}: wiring, then 0, +-45, +-90 deg")
            try:
                chk = _wiring(link, tel, k)
                if not chk.problem:
                    _angles(link, tel, chk, on_settled)
            except SteerTestRefused as e:
                chk = WheelCheck(k, problem=f"the firmware refused its steer test: {e}")
            checks.append(chk)
    finally:
        link.command_long(mav.MAV_CMD_PIVOT_STEER_TEST, 0.0, 0.0, 0.0, 0.0)
    return VerifyReport(checks)


def format_verify(rep: VerifyReport) -> str:
    lines = ["verify (wheels off the ground, drive held at 0): settled error per target, deg"]
    head = "  ".join(f"{a:+4.0f}" for a in ANGLES_DEG)
    lines.append(f"wheel  {head}   verdict")
    for w in rep.wheels:
        if w.problem:
            lines.append(f"  {w.wheel}    FAIL: wheel {w.wheel} {w.problem}")
            continue
        cells = "  ".join(("  ? " if not s.settled else f"{s.error_deg:+4.1f}")
                          + ("" if s.direction_ok else "!") for s in w.steps)
        why = []
        if any(not s.settled for s in w.steps):
            why.append("did not settle")
        if any(not s.direction_ok for s in w.steps):
            why.append("moved the wrong way (!)")
        if any(s.settled and abs(s.error_deg) > SETTLE_TOL_DEG for s in w.steps):
            why.append(f"error beyond {SETTLE_TOL_DEG:g} deg")
        if w.cross_deg > CROSS_TOL_DEG:
            why.append(f"another pivot moved {w.cross_deg:.1f} deg with it")
        verdict = "ok, every move the right way" if w.ok else (
            f"FAIL: wheel {w.wheel} " + "; ".join(why))
        lines.append(f"  {w.wheel}    {cells}   {verdict}")
    lines.append("verify: " + ("ok, every pivot went where it was sent" if rep.ok else
                               "FAILED (" + ", ".join(f"wheel {w.wheel}" for w in rep.wheels
                                                      if not w.ok) + ")"))
    return "\n".join(lines)

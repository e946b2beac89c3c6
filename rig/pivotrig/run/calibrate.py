"""Pot-offset calibration from the rig, against any firmware (SITL or a board).

The firmware does the work (firmware/core/calibrate.h): the rig sends
MAV_CMD_PREFLIGHT_CALIBRATION with param5 = 4, watches PIVOT_STATUS (flag
CALIBRATING) and STATUSTEXT for progress, collects one PIVOT_CAL_RESULT per
wheel, then reads POT1_OFS..POT4_OFS back to show what was stored.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pivotrig.errors import RigError
from pivotrig.io.mavlink import MavLink, read_param, set_param
from pivotrig.io.scenario import PlantConfig
from pivotrig.protocol import CAL_PARAM5, mav
from pivotrig.sim.plant import Plant

# Fixed phases of the firmware's run besides CAL_TIME_MS (calibrate.h): settle 0.5 s,
# move out 0.12 s, pause 0.1 s, measure 0.1 s, move back 0.12 s, rest 0.2 s.
FIXED_PHASES_S = 1.14
FLAG_CALIBRATING = 1 << 15
VERDICTS = {0: "ok", 1: "too noisy", 2: "offset beyond POT_OFS_MAX", 3: "reversed pot",
            4: "pot fault", 5: "did not move"}
POT_PARAMS = ("POT1_OFS", "POT2_OFS", "POT3_OFS", "POT4_OFS")


class JigPlant(Plant):
    """A plant with an alignment jig: the pivots are held at true 0 until the firmware's
    steering goes limp for a calibration, then the jig comes off (the operator's "align
    all four wheels straight"), so the polarity move turns them for real.

    Limp = LIMP_FRAMES consecutive steering commands of exactly 0 (100 ms at 200 Hz):
    the firmware sends that only while a calibration settles (calibrate.h, 500 ms).
    """

    LIMP_FRAMES = 20

    def __init__(self, cfg: PlantConfig, lft: int, jig: bool = True) -> None:
        super().__init__(cfg, lft)
        self.jig = jig
        self._zeros = 0

    def set_commands(self, steer: Any, drive: Any, t_s: float | None = None) -> None:
        super().set_commands(steer, drive, t_s)
        if steer is not None and self.jig:
            self._zeros = self._zeros + 1 if all(u == 0.0 for u in steer) else 0
            if self._zeros >= self.LIMP_FRAMES:
                self.jig = False

    def step(self, steer_cmd: Any, drive_cmd: Any, dt_s: float) -> None:
        super().step(steer_cmd, drive_cmd, dt_s)
        if self.jig:
            self.angle_rad[:] = [0.0] * 4
            self.rate_rads[:] = [0.0] * 4


class CalibrationError(RigError):
    """The firmware refused, aborted or did not finish a calibration."""


@dataclass
class WheelResult:
    wheel: int
    offset_counts: float
    sigma_counts: float
    noise_counts: float
    verdict: int
    stored: bool

    @property
    def verdict_text(self) -> str:
        return VERDICTS.get(self.verdict, f"unknown verdict {self.verdict}")

    @property
    def ok(self) -> bool:
        return self.verdict == 0


@dataclass
class CalibrationResult:
    wheels: list[WheelResult]
    stored: bool
    params: dict[str, float] = field(default_factory=dict)  # POTk_OFS read back afterwards
    messages: list[str] = field(default_factory=list)  # STATUSTEXT seen during the run
    duration_s: float = 0.0


def _text(m: Any) -> str:
    t = m.text
    if isinstance(t, (bytes, bytearray)):
        t = t.decode("ascii", "replace")
    return str(t).rstrip("\x00")


def calibrate(link: MavLink, cal_time_ms: int | None = None,
              progress: Callable[[float, str], None] | None = None,
              timeout_s: float | None = None) -> CalibrationResult:
    """Run the firmware's pot-offset calibration; the wheels must already be straight.
    Stall faults are cleared first (see below); a jammed pivot fails the polarity check.

    cal_time_ms: set CAL_TIME_MS first (else the firmware's value is used).
    progress(fraction, last_message) is called a few times a second.
    Raises CalibrationError when the firmware refuses, aborts or does not finish.
    """
    link.heartbeat()
    if cal_time_ms is not None:
        got = set_param(link, "CAL_TIME_MS", float(cal_time_ms))
        if abs(got - cal_time_ms) > 0.5:
            raise CalibrationError(f"CAL_TIME_MS {cal_time_ms}: the firmware kept {got:g}")
    sample_s = read_param(link, "CAL_TIME_MS") / 1000.0
    expected_s = sample_s + FIXED_PHASES_S
    deadline_s = timeout_s if timeout_s is not None else expected_s + 10.0

    messages: list[str] = []
    t0 = _start(link, messages)
    results, final = _collect(link, t0, expected_s, deadline_s, messages, progress)
    wheels = [results[k] for k in sorted(results)]
    if sorted(results) != [1, 2, 3, 4]:
        raise CalibrationError(f"wheel results for {sorted(results)}, expected wheels 1..4")
    stored = all(w.stored for w in wheels)
    params = {name: read_param(link, name) for name in POT_PARAMS}
    return CalibrationResult(wheels, stored, params, messages, link.clock() - t0)


def _start(link: MavLink, messages: list[str]) -> float:
    """Ask for the calibration; the monotonic time it was asked. CalibrationError when the
    firmware does not accept it within 3 s (its STATUSTEXT says why)."""
    # wheels held straight by hand or a jig while the firmware steered may have been
    # judged stalled (that steering motor off until cleared); the calibration's own
    # polarity move then proves each pivot turns, so start from cleared faults
    link.command_long(mav.MAV_CMD_PIVOT_CLEAR_FAULTS)
    link.command_long(mav.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 0, 0, 0, CAL_PARAM5, 0, 0)
    t0 = link.clock()
    ack = None
    while ack is None and link.clock() - t0 < 3.0:
        for m in link.poll(0.05):
            if m.get_type() == "COMMAND_ACK" and m.command == mav.MAV_CMD_PREFLIGHT_CALIBRATION:
                ack = m
            elif m.get_type() == "STATUSTEXT":
                messages.append(_text(m))
    if ack is None:
        raise CalibrationError(f"{link.url}: no COMMAND_ACK to MAV_CMD_PREFLIGHT_CALIBRATION "
                               "within 3 s")
    if ack.result != mav.MAV_RESULT_ACCEPTED:
        why = messages[-1] if messages else "no reason given"
        name = mav.enums["MAV_RESULT"][ack.result].name if ack.result in mav.enums[
            "MAV_RESULT"] else str(ack.result)
        raise CalibrationError(f"firmware refused the calibration ({name}): {why}")
    return t0


def _collect(link: MavLink, t0: float, expected_s: float, deadline_s: float,
             messages: list[str], progress: Callable[[float, str], None] | None
             ) -> tuple[dict[int, WheelResult], str]:
    """The four wheel results and the final message, keeping the link alive meanwhile."""
    results: dict[int, WheelResult] = {}
    final = ""
    last_hb = 0.0
    while not (len(results) == 4 and final):
        now = link.clock()
        elapsed = now - t0
        if elapsed > deadline_s:
            raise CalibrationError(
                f"calibration did not finish within {deadline_s:.1f} s (expected "
                f"{expected_s:.1f} s); got {len(results)} of 4 wheel results; last message: "
                f"{messages[-1] if messages else 'none'}")
        if now - last_hb > 0.5:
            link.heartbeat()  # stay a ground station the firmware sees
            last_hb = now
        for m in link.poll(0.05):
            t = m.get_type()
            if t == "STATUSTEXT":
                txt = _text(m)
                messages.append(txt)
                if txt.startswith(("calibration aborted", "calibration cancelled")):
                    raise CalibrationError(f"firmware: {txt}")
                if txt.startswith(("calibration done", "calibration failed")):
                    final = txt
            elif t == "PIVOT_CAL_RESULT":
                results[m.wheel] = WheelResult(m.wheel, m.offset_counts, m.sigma_counts,
                                               m.noise_counts, m.verdict, bool(m.stored))
        if progress is not None:
            progress(min(1.0, elapsed / expected_s), messages[-1] if messages else "")
    return results, final


def format_result(res: CalibrationResult) -> str:
    lines = ["wheel  offset (counts)    noise  verdict"]
    for w in res.wheels:
        lines.append(f"  {w.wheel}    {w.offset_counts:+7.2f} ± {w.sigma_counts:4.2f}   "
                     f"{w.noise_counts:5.2f}  {w.verdict_text}")
    if res.stored:
        lines.append("stored: yes (" + ", ".join(f"{k} = {v:+.2f}" for k, v in res.params.items())
                     + ")")
    else:
        bad = [f"wheel {w.wheel} {w.verdict_text}" for w in res.wheels if not w.ok]
        lines.append("stored: no" + (f" ({'; '.join(bad)})" if bad else " (save failed)"))
    return "\n".join(lines)

"""Pot-offset calibration through the firmware's MAVLink command, in lockstep
(docs/internals.md, Calibration; firmware/core/calibrate.h).

The real-time tests (tests/run/test_calibrate.py) run `pivotrig calibrate` against
`pivotrig sitl --jig`; these step pivot-sitl by hand with a small plant of their own (the
pivot turns at KF_U_RATE times the steering command, a positive command lowers the
counts of a correct pot), so each verdict and what is stored can be set up exactly:

- all four wheels good: every PIVOT_CAL_RESULT is ok and stored, POTk_OFS become the
  offsets the plant has, drive is 0 (with the stick pushed forward) and
  PIVOT_FLAG_CALIBRATING is raised throughout, the
  polarity move commands +CAL_MOVE_CMD and then -CAL_MOVE_CMD on every wheel;
- a reversed, noisy, mis-mounted, stuck or faulty pot: that wheel's verdict and its
  STATUSTEXT, nothing stored;
- cancel (all params 0), CAN loss: aborted, nothing stored; a wrong param5: unsupported.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable

import pytest
from _rig import FLAG_BITS, K_C, Stepper

from pivotrig.protocol import mav

pytestmark = pytest.mark.sitl

OFFSETS = [12, -8, 20, -15]  # counts, each wheel's pot as mounted
RATE_RADS = 12.0  # KF_U_RATE default: rad/s at full command
DT_S = 0.005  # 200 Hz
CAL_MOVE_CMD = 0.15
CALIBRATING = FLAG_BITS["calibrating"]
OK, NOISY, OFFSET_RANGE, REVERSED, POT_FAULT, NO_MOVE = 0, 1, 2, 3, 4, 5
WHEELS = range(4)


class Bench:
    """pivot-sitl stepped by hand with the four pivots and pots as this module's plant."""

    def __init__(self, st: Stepper, offsets: list[int], sign: dict[int, float] | None = None,
                 noise: dict[int, int] | None = None, fixed: dict[int, int] | None = None
                 ) -> None:
        self.st, self.offsets = st, offsets
        self.sign = sign or {}  # counts per rad / K_C: -1 a correct pot, +1 reversed, 0 stuck
        self.noise = noise or {}
        self.fixed = fixed or {}  # a pot that reads this whatever the pivot does
        self.angle = [0.0] * 4
        self.steer_seen: list[list[float]] = []
        self.drive_seen: list[list[float]] = []
        self.stick = (0.0, 0.0, 0.0)

    def pots(self) -> list[int]:
        n = self.st.n
        out = []
        for k in WHEELS:
            sign = self.sign.get(k, -1.0)
            wiggle = (0, 1, 0, -1)[n % 4] * self.noise.get(k, 1)  # sigma ~0.7 by default
            counts = round(512 + self.offsets[k] + sign * self.angle[k] * K_C + wiggle)
            out.append(self.fixed.get(k, counts))
        return out

    def tick(self, count: int = 1, send_pots: bool = True) -> None:
        for _ in range(count):
            if self.st.n % 10 == 0:
                self.st.link.manual_control(*self.stick)  # a driver station
            self.st.tick(pots=self.pots(), send_pots=send_pots)
            self.steer_seen.append(list(self.st.steer))
            self.drive_seen.append(list(self.st.drive))
            for k in WHEELS:
                self.angle[k] += self.st.steer[k] * RATE_RADS * DT_S

    def calibrate(self, *params: float) -> int:
        self.st.link.command_long(mav.MAV_CMD_PREFLIGHT_CALIBRATION, *params)
        self.tick()
        ack = [m for m in self.st.collect(0.1) if m.get_type() == "COMMAND_ACK"
               and m.command == mav.MAV_CMD_PREFLIGHT_CALIBRATION]
        assert ack, "no COMMAND_ACK for MAV_CMD_PREFLIGHT_CALIBRATION"
        return int(ack[-1].result)

    def results(self) -> list:
        return [m for m in self.st.msgs if m.get_type() == "PIVOT_CAL_RESULT"]

    def run_to_end(self, max_ticks: int = 800) -> list:
        for _ in range(max_ticks):
            self.tick()
            if len(self.results()) >= 4:
                self.st.collect(0.1)
                return sorted(self.results(), key=lambda m: m.wheel)
        pytest.fail(f"no four PIVOT_CAL_RESULT within {max_ticks} ticks: {self.st.texts()}")

    def flags(self) -> list[int]:
        return [m.flags for m in self.st.msgs if m.get_type() == "PIVOT_STATUS"]


def bench(sitl_binary, body: Callable[[Bench], None], **kw) -> None:
    with Stepper(binary=str(sitl_binary)) as st:
        st.link.param_set("CAL_TIME_MS", 200.0)  # the shortest sampling worth a mean
        st.tick(2)
        b = Bench(st, kw.pop("offsets", OFFSETS), **kw)
        body(b)


def offsets_stored(b: Bench) -> list[float]:
    return [b.st.param(f"POT{k + 1}_OFS") for k in WHEELS]


def test_good_pots_are_measured_and_stored(sitl_binary):
    def body(b: Bench) -> None:
        assert b.calibrate(0, 0, 0, 0, 4) == mav.MAV_RESULT_ACCEPTED
        start, tick0 = len(b.st.msgs), len(b.drive_seen)
        b.stick = (0.0, 0.6, 0.0)  # a driver pushing forward meanwhile: still no drive
        res = b.run_to_end()
        b.stick = (0.0, 0.0, 0.0)
        drive = b.drive_seen[tick0:]
        for k, m in zip(WHEELS, res, strict=True):
            assert m.wheel == k + 1
            assert (m.verdict, m.stored) == (OK, 1), f"wheel {k + 1}: {m}"
            assert m.offset_counts == pytest.approx(OFFSETS[k], abs=0.3), f"wheel {k + 1}"
            assert 0.0 < m.noise_counts < 1.5, f"wheel {k + 1}: {m.noise_counts}"
        texts = b.st.texts()
        assert "calibration done: offsets stored" in texts, texts
        # each figure with its 2 decimals, nothing more
        ok1 = r"cal wheel 1 ok: ofs 12\.\d\d\+-\d+\.\d\d, noise \d+\.\d\d"
        assert any(re.fullmatch(ok1, t) for t in texts), texts
        # while it ran: calibrating raised, drive 0, the polarity move both ways
        during = b.flags()[start:-1]
        assert during and all(f & CALIBRATING for f in during), during
        assert all(d == [0.0] * 4 for d in drive), "drive moved during calibration"
        for k in WHEELS:
            cmds = [round(s[k], 3) for s in b.steer_seen]
            assert CAL_MOVE_CMD in cmds and -CAL_MOVE_CMD in cmds, f"wheel {k + 1}: {set(cmds)}"
            assert cmds.index(CAL_MOVE_CMD) < cmds.index(-CAL_MOVE_CMD), f"wheel {k + 1}"
        stored = offsets_stored(b)
        assert stored == pytest.approx(OFFSETS, abs=0.3), stored
        b.tick(20)
        assert not b.flags()[-1] & CALIBRATING
        # the control restarts from the new offsets: the pivots are held straight
        assert all(abs(a) < 2.0 * math.pi / 180.0 for a in b.angle), b.angle

    bench(sitl_binary, body)


BAD = {  # wheel 3's pot: the bench, the verdict, the STATUSTEXT that says it (regex)
    "reversed": ({"sign": {2: 1.0}}, REVERSED, r"cal wheel 3 reversed pot: counts rose 4\d\.\d$"),
    "noisy": ({"noise": {2: 15}}, NOISY, r"cal wheel 3 too noisy: 10\.\d\d > CAL_NOISE_MAX 10\.0$"),
    "offset": ({"offsets": [12, -8, 75, -15]}, OFFSET_RANGE,  # POT_OFS_MAX 60
               r"cal wheel 3 offset beyond POT_OFS_MAX: 75\.0$"),
    "stuck": ({"sign": {2: 0.0}}, NO_MOVE, r"cal wheel 3 did not move: change -?0\.\d$"),
    "fault": ({"fixed": {2: 1023}}, POT_FAULT,
              r"cal wheel 3 pot fault: reads outside POT_MIN\.\.MAX$"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_pot_fails_its_wheel_and_nothing_is_stored(sitl_binary, case):
    bad = 2  # wheel 3
    kw, want, text = BAD[case]

    def body(b: Bench) -> None:
        assert b.calibrate(0, 0, 0, 0, 4) == mav.MAV_RESULT_ACCEPTED
        res = b.run_to_end()
        assert [m.verdict for m in res] == [want if k == bad else OK for k in WHEELS], res
        assert all(m.stored == 0 for m in res), res
        texts = b.st.texts()
        assert "calibration failed: nothing stored" in texts
        assert any(re.match(text, t) for t in texts), (text, [t for t in texts if "wheel 3" in t])
        assert offsets_stored(b) == [0.0] * 4

    bench(sitl_binary, body, **dict(kw))


@pytest.mark.parametrize("how", ["cancel", "can_loss"])
def test_an_interrupted_calibration_stores_nothing(sitl_binary, how):
    def body(b: Bench) -> None:
        assert b.calibrate(0, 0, 0, 0, 4) == mav.MAV_RESULT_ACCEPTED
        b.tick(60)  # settling
        assert b.flags()[-1] & CALIBRATING
        if how == "cancel":
            assert b.calibrate(0, 0, 0, 0, 0) == mav.MAV_RESULT_ACCEPTED
            want = "calibration cancelled: nothing stored"
        else:
            b.tick(30, send_pots=False)  # FS_CAN_MS 50: no pot frames for 150 ms
            want = "calibration aborted: CAN lost, nothing stored"
        b.tick(400)  # longer than the whole calibration would have taken
        assert want in b.st.texts(), b.st.texts()
        assert not b.results(), "an interrupted calibration sent results"
        assert not b.flags()[-1] & CALIBRATING
        assert offsets_stored(b) == [0.0] * 4

    bench(sitl_binary, body)


def test_only_param5_4_starts_one_and_a_second_waits(sitl_binary):
    def body(b: Bench) -> None:
        assert b.calibrate(0, 0, 0, 0, 3) == mav.MAV_RESULT_UNSUPPORTED
        assert b.calibrate(1, 0, 0, 0, 4) == mav.MAV_RESULT_UNSUPPORTED
        assert "calibration: only param5=4 (pot offsets)" in b.st.texts()
        assert not b.flags() or not b.flags()[-1] & CALIBRATING
        assert b.calibrate(0, 0, 0, 0, 4) == mav.MAV_RESULT_ACCEPTED
        assert b.calibrate(0, 0, 0, 0, 4) == mav.MAV_RESULT_TEMPORARILY_REJECTED

    bench(sitl_binary, body)

"""Calibration as pit crews do it, around the firmware's calibration (run/calibrate.py):
guided alignment with a live readout, per-wheel recalibration, the CAL_WARN_DELTA
sanity check and restoring offsets with read-back.

Per-wheel recalibration is rig-side: the firmware measures all four wheels and stores
all four when every one is ok; the rig reads the offsets first and afterwards writes the
untouched wheels' old values back with PARAM_SET (saved at once by the firmware) and
reads them back. A named wheel that is ok is stored even when an untouched wheel failed.
"""

from __future__ import annotations

import select
import sys
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from math import degrees
from typing import Any, TextIO

from pivotrig.io.calrecord import HistoryRow, last_stored
from pivotrig.io.mavlink import MavLink, read_param, set_param
from pivotrig.run.calibrate import POT_PARAMS, CalibrationError, CalibrationResult

SETTLE_S = 1.0  # the readings must be still this long before sampling starts
STILL_COUNTS = 4.0  # ...: range of their 0.2 s means within this many counts (~1 deg)
BLOCK_S = 0.2
CAL_WARN_DELTA = 20.0  # counts an offset may move since the last stored one unflagged
SET_TOL = 1e-3  # a PARAM_SET read back this close is the value sent


@dataclass
class Reading:
    t: float
    pots: tuple[int, ...]
    estimate_deg: tuple[float, ...]
    drive: tuple[float, ...]


def _status(m: Any, t: float) -> Reading:
    return Reading(t, tuple(m.pot_counts), tuple(degrees(v) for v in m.estimate_rad),
                   tuple(m.drive_cmd))


def refuse_if_driving(r: Reading) -> None:
    moving = [(k + 1, u) for k, u in enumerate(r.drive) if u != 0.0]
    if moving:
        k, u = moving[0]
        raise CalibrationError(
            f"refused: the robot is driving (drive command {u:+.2f} on wheel {k}); stop it "
            "and centre the sticks before calibrating (nothing was started)")


def still_for(buf: Sequence[Reading], settle_s: float, still_counts: float = STILL_COUNTS,
              block_s: float = BLOCK_S) -> float:
    """How long (s, up to the buffer's span) every pot's block means have stayed within
    still_counts of each other, counted back from the newest reading."""
    if not buf:
        return 0.0
    t_end = buf[-1].t
    blocks: list[list[float]] = []  # newest first: per block the mean per wheel
    cur: list[Reading] = []
    edge = t_end - block_s
    for r in reversed(buf):
        if r.t <= edge and cur:
            blocks.append([sum(x.pots[k] for x in cur) / len(cur) for k in range(4)])
            cur = []
            edge -= block_s
        cur.append(r)
    if cur:
        blocks.append([sum(x.pots[k] for x in cur) / len(cur) for k in range(4)])
    n_ok = 0
    lo, hi = list(blocks[0]), list(blocks[0])
    for b in blocks:
        lo = [min(a, v) for a, v in zip(lo, b, strict=True)]
        hi = [max(a, v) for a, v in zip(hi, b, strict=True)]
        if any(h - low > still_counts for h, low in zip(hi, lo, strict=True)):
            break
        n_ok += 1
    return min(n_ok * block_s, t_end - buf[0].t, settle_s)


class Readout:
    """The live alignment readout: redrawn in place on a terminal, one line per second
    elsewhere."""

    def __init__(self, stream: TextIO, settle_s: float) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self.settle_s = settle_s
        self._last = -1e9
        self._drawn = False

    def __call__(self, r: Reading, still_s: float, note: str = "") -> None:
        period = 0.1 if self.tty else 1.0
        if r.t - self._last < period:
            return
        self._last = r.t
        cells = "  ".join(f"w{k + 1} {r.pots[k]:4d} {r.estimate_deg[k]:+6.1f}°" for k in range(4))
        line = f"{cells}  still {still_s:.1f}/{self.settle_s:.1f} s{note}"
        if self.tty:
            self.stream.write("\r\x1b[2K" + line)
            self._drawn = True
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False


def _stdin_line_ready() -> bool:
    try:
        r, _, _ = select.select([sys.stdin], [], [], 0)
    except (OSError, ValueError):
        return False
    return bool(r)


def align(link: MavLink, readout: Readout | None, wait_enter: bool,
          settle_s: float = SETTLE_S, still_counts: float = STILL_COUNTS,
          timeout_s: float = 300.0) -> Reading:
    """Show the live readout until the operator presses Enter (wait_enter), then until the
    readings have been still for settle_s. Refuses (CalibrationError) while driving.
    Returns the last reading."""
    buf: deque[Reading] = deque()
    t0 = link.clock()
    last_hb = 0.0
    entered = not wait_enter
    last: Reading | None = None
    while True:
        now = link.clock()
        if now - t0 > timeout_s:
            raise CalibrationError(f"alignment: the pots were not still ({still_counts:g} "
                                   f"counts) for {settle_s:g} s within {timeout_s:g} s")
        if now - last_hb > 0.5:
            link.heartbeat()
            last_hb = now
        for m in link.poll(0.05):
            if m.get_type() != "PIVOT_STATUS":
                continue
            r = _status(m, link.clock())
            refuse_if_driving(r)
            last = r
            buf.append(r)
            while buf and r.t - buf[0].t > settle_s + BLOCK_S:
                buf.popleft()
        if last is None:
            if now - t0 > 3.0:
                raise CalibrationError(f"{link.url}: no PIVOT_STATUS within 3 s")
            continue
        if not entered and _stdin_line_ready():
            if not sys.stdin.readline():
                raise CalibrationError("calibrate: no operator input (stdin closed): use --yes "
                                       "to skip the prompt")
            entered = True
            buf.clear()  # still from now on, not from before the hands came off
            buf.append(last)
        still = still_for(buf, settle_s, still_counts) if entered else 0.0
        if readout is not None:
            readout(last, still, "" if entered else "  (Enter when aligned)")
        if entered and still >= settle_s - 1e-9:
            return last


# ------------------------------------------------------------------ per wheel


@dataclass
class Stored:
    """What the rig made of a firmware calibration for the named wheels."""

    wheels: list[int]
    old: dict[str, float]
    final: dict[str, float] = field(default_factory=dict)  # POTk_OFS read back at the end
    stored: dict[int, bool] = field(default_factory=dict)  # per named wheel
    warnings: list[str] = field(default_factory=list)

    @property
    def all_stored(self) -> bool:
        return all(self.stored.get(k, False) for k in self.wheels)


def read_offsets(link: MavLink) -> dict[str, float]:
    return {p: read_param(link, p) for p in POT_PARAMS}


def write_offsets(link: MavLink, values: dict[str, float]) -> dict[str, float]:
    """PARAM_SET each value and read it back; CalibrationError naming the param when the
    firmware kept something else."""
    got = {}
    for name, v in values.items():
        set_param(link, name, v)
        back = read_param(link, name)
        if abs(back - v) > SET_TOL:
            raise CalibrationError(f"{name}: sent {v:+.4f}, the firmware reads back {back:+.4f}")
        got[name] = back
    return got


def apply_wheels(link: MavLink, res: CalibrationResult, wheels: Sequence[int],
                 old: dict[str, float]) -> Stored:
    """Leave the firmware holding the new offsets of the named wheels (if all of them are
    ok) and the old ones of every other wheel; read everything back."""
    out = Stored(sorted(set(wheels)), dict(old))
    by = {w.wheel: w for w in res.wheels}
    ok = all(by[k].ok for k in out.wheels)
    want = dict(old)
    if ok:
        for k in out.wheels:
            want[POT_PARAMS[k - 1]] = by[k].offset_counts
    have = res.params
    fix = {p: v for p, v in want.items() if abs(have.get(p, float("nan")) - v) > SET_TOL
           or have.get(p) is None}
    write_offsets(link, fix)
    out.final = read_offsets(link)
    for k in out.wheels:
        out.stored[k] = ok and abs(out.final[POT_PARAMS[k - 1]] - by[k].offset_counts) <= SET_TOL
    return out


def check_deltas(st: Stored, res: CalibrationResult, history: list[HistoryRow],
                 warn_delta: float) -> list[int]:
    """Named, stored wheels whose offset moved more than warn_delta counts since the last
    stored one (history, else the value the firmware held before, unless still 0, the
    default); the messages go to st.warnings."""
    last = last_stored(history)
    by = {w.wheel: w for w in res.wheels}
    flagged = []
    for k in st.wheels:
        if not st.stored.get(k):
            continue
        new = by[k].offset_counts
        if k in last:
            ref, since = last[k].m.offset_counts, last[k].time
        elif st.old[POT_PARAMS[k - 1]] != 0.0:
            ref, since = st.old[POT_PARAMS[k - 1]], "the value the firmware held"
        else:
            continue
        if abs(new - ref) > warn_delta:
            st.warnings.append(f"wheel {k} moved {abs(new - ref):.0f} counts since {since} "
                               f"({ref:+.2f} -> {new:+.2f}, CAL_WARN_DELTA {warn_delta:g}): "
                               "check the pot coupling")
            flagged.append(k)
    return flagged


def revert(link: MavLink, st: Stored, wheels: Sequence[int]) -> None:
    """Put the old offsets of these wheels back (the operator declined to store them)."""
    write_offsets(link, {POT_PARAMS[k - 1]: st.old[POT_PARAMS[k - 1]] for k in wheels})
    st.final = read_offsets(link)
    for k in wheels:
        st.stored[k] = False


def format_wheels(res: CalibrationResult, st: Stored) -> str:
    lines = ["wheel  offset (counts)    noise  verdict"]
    for w in res.wheels:
        row = (f"  {w.wheel}    {w.offset_counts:+7.2f} ± {w.sigma_counts:4.2f}   "
               f"{w.noise_counts:5.2f}  {w.verdict_text}")
        if w.wheel not in st.wheels:
            row += f"  (not named: kept {st.final[POT_PARAMS[w.wheel - 1]]:+.2f})"
        lines.append(row)
    if st.all_stored:
        lines.append("stored: yes (" + ", ".join(
            f"{p} = {st.final[p]:+.2f}" for p in (POT_PARAMS[k - 1] for k in st.wheels)) + ")")
    else:
        by = {w.wheel: w for w in res.wheels}
        bad = [f"wheel {k} {by[k].verdict_text}" for k in st.wheels if not by[k].ok]
        declined = [f"wheel {k} not confirmed" for k in st.wheels
                    if by[k].ok and not st.stored.get(k)]
        why = bad + declined
        lines.append("stored: no" + (f" ({'; '.join(why)})" if why else " (save failed)"))
    return "\n".join(lines)


def ask_yes(question: str, ask: Callable[[str], str] = input) -> bool:
    try:
        return ask(question).strip().lower() in ("y", "yes")
    except EOFError:
        return False

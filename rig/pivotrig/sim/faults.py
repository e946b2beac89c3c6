"""Faults the virtual robot stages (io/fault_catalogue.py): worn or loose pots, a weak or dead
motor, a binding pivot, backlash and shoves, all in simulated time.

Every random draw comes from a generator seeded by (plant seed, fault index), so a run
is the same bit for bit whatever else the plant draws. Windows are [t0_us, t1_us).
``Plant`` holds one ``PlantFaults`` and calls it on the tick path only while a fault of
the matching group was injected (``pot_faults``, ``mech_faults``, ``kicks``).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pivotrig.protocol import POT_CENTRE

POT_MAX = 1023
POT_KINDS = ("pot_stuck", "pot_noise", "pot_drift", "pot_gain", "pot_intermittent",
             "pot_delay")
MECH_KINDS = ("steer_weak", "drive_fail", "pivot_bind", "backlash")
KICK_KINDS = ("shove",)
KINDS = POT_KINDS + MECH_KINDS + KICK_KINDS


@dataclass
class _Fault:
    kind: str
    k: int  # wheel index 0..3, -1 for the chassis
    t0_us: int
    t1_us: int
    p: dict[str, float]
    rng: Any = None
    state: dict[str, Any] = field(default_factory=dict)

    def active(self, t_us: int) -> bool:
        return self.t0_us <= t_us < self.t1_us


class PlantFaults:
    """The plant's staged faults; see fault_catalogue.KINDS for what each one does."""

    def __init__(self, seed: int) -> None:
        self._seed = seed
        self.pot_faults: list[_Fault] = []
        self.mech_faults: list[_Fault] = []
        self.kicks: list[_Fault] = []
        self._n = 0
        self._last_cmd_us: int | None = None

    def add(self, kind: str, wheel: int | None, t0_us: int, t1_us: int,
            params: dict[str, float]) -> None:
        if kind not in KINDS:
            raise ValueError(f"plant fault must be one of {', '.join(KINDS)}, got {kind!r}")
        k = -1 if wheel is None else wheel - 1
        if wheel is None and kind != "shove":
            raise ValueError(f"fault {kind}: wheel must be 1..4, got None")
        f = _Fault(kind, k, t0_us, t1_us, dict(params),
                   np.random.default_rng([self._seed, self._n]))
        self._n += 1
        if kind == "pot_intermittent":
            f.state["next"] = t0_us + self._gap_us(f)
        if kind in POT_KINDS:
            self.pot_faults.append(f)
        elif kind in MECH_KINDS:
            self.mech_faults.append(f)
        else:
            self.kicks.append(f)

    def end(self, kinds: Sequence[str], k: int, t_us: int) -> int:
        """End, at t_us, the active faults of these kinds on wheel index k; how many."""
        n = 0
        for f in (*self.pot_faults, *self.mech_faults):
            if f.kind in kinds and f.k == k and f.active(t_us):
                f.t1_us = t_us
                n += 1
        return n

    @staticmethod
    def _gap_us(f: _Fault) -> int:
        return max(1, round(f.rng.exponential(1e6 / f.p["rate_hz"])))

    # ---------------------------------------------------------------- pots

    def pots(self, t_us: int, counts: list[int]) -> list[int]:
        """The readings the pots give at t_us, from the ideal ones (counts, changed here)."""
        for f in self.pot_faults:
            if t_us < f.t0_us:
                continue
            k, kind = f.k, f.kind
            c = counts[k]
            on = t_us < f.t1_us
            if kind == "pot_drift":  # a worn track keeps the offset it reached
                c += f.p["counts_per_s"] * (min(t_us, f.t1_us) - f.t0_us) * 1e-6
            elif not on:
                continue
            elif kind == "pot_stuck":
                c = f.state.setdefault("value", c)
            elif kind == "pot_noise":
                c += f.p["sigma_counts"] * float(f.rng.standard_normal())
            elif kind == "pot_gain":
                c = POT_CENTRE + f.p["gain"] * (c - POT_CENTRE)
            elif kind == "pot_delay":
                c = self._delayed(f, t_us, c)
            elif kind == "pot_intermittent":
                c = self._intermittent(f, t_us, c)
            counts[k] = 0 if c < 0.5 else POT_MAX if c >= POT_MAX else int(c + 0.5)
        return counts

    @staticmethod
    def _delayed(f: _Fault, t_us: int, c: float) -> float:
        hist: deque[tuple[int, float]] = f.state.setdefault("hist", deque())
        hist.append((t_us, c))
        due = t_us - round(f.p["ms"] * 1000.0)
        while len(hist) > 1 and hist[1][0] <= due:
            hist.popleft()
        return hist[0][1]  # the newest reading at least ms old (the first one until then)

    def _intermittent(self, f: _Fault, t_us: int, c: float) -> float:
        st = f.state
        while t_us >= st["next"] + round(f.p["window_ms"] * 1000.0):
            st["next"] += round(f.p["window_ms"] * 1000.0) + self._gap_us(f)
        return 0.0 if t_us >= st["next"] else c

    # ---------------------------------------------------------------- motors

    def steer_targets(self, t_us: int, steer: list[float], w_target: list[float],
                      max_rate_rads: float, deadband: float) -> None:
        """Change the pivot rate targets of a steering command latched at t_us."""
        dt = 0.0 if self._last_cmd_us is None else (t_us - self._last_cmd_us) * 1e-6
        self._last_cmd_us = t_us
        for f in self.mech_faults:
            if not f.active(t_us):
                continue
            k = f.k
            if f.kind == "steer_weak":
                w_target[k] *= f.p["scale"]
            elif f.kind == "pivot_bind":
                u = steer[k]
                left = abs(u) - f.p["friction"]
                w_target[k] = (math.copysign(max_rate_rads * left, u)
                               if left >= deadband else 0.0)
            elif f.kind == "backlash":
                w_target[k] = self._through_play(f, w_target[k], dt)

    def drive_targets(self, t_us: int, v_target: list[float]) -> None:
        """Change the rolling speed targets of a drive command latched at t_us."""
        for f in self.mech_faults:
            if f.kind == "drive_fail" and f.active(t_us):
                v_target[f.k] = 0.0

    @staticmethod
    def _through_play(f: _Fault, w: float, dt: float) -> float:
        """Motor-side travel first takes up the play (slack in [-b/2, b/2]); the pivot
        turns only with what is left of this tick's travel."""
        half = 0.5 * math.radians(f.p["deg"])
        s = f.state.get("slack", 0.0)
        travel = w * dt
        room = half - s if travel > 0.0 else -half - s
        if travel == 0.0 or abs(travel) <= abs(room):
            f.state["slack"] = s + travel
            return 0.0
        f.state["slack"] = half if travel > 0.0 else -half
        return w * (1.0 - room / travel)

    def due_kicks(self, t_us: int) -> list[_Fault]:
        """The shoves whose time has come (each returned once)."""
        out = [f for f in self.kicks if f.t0_us <= t_us and not f.state.get("done")]
        for f in out:
            f.state["done"] = True
        return out

"""The virtual robot: pivot and drive motors, pots, chassis motion (physics at 1 kHz).

Conventions (docs/internals.md): wheels k = 1..4 are right-rear, left-rear, left-front,
right-front, stored at list index k - 1; body frame x toward N, y left, yaw CCW;
pivot angle alpha CCW positive, 0 rolling along +x; pot counts c = 512 - K_C * alpha;
drive motor k rolls its wheel at cmd_k * WIRING[k] * lft.

The tick path (``step``, ``pot_counts``) is plain float arithmetic on preallocated lists.
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Sequence

import numpy as np

from pivotrig.io.scenario import PlantConfig
from pivotrig.protocol import K_C, POT_CENTRE
from pivotrig.sim.faults import KINDS as PLANT_FAULT_KINDS
from pivotrig.sim.faults import PlantFaults

POT_MAX = 1023
IN_TO_M = 0.0254
PLANT_FAULTS = {"pot_open": 0, "pot_short": POT_MAX, "pivot_stall": None}  # rail read
WIRING_FAULTS = ("pot_reversed", "pot_swap")  # a pot mounted the other way; two pots' wires crossed

_FOREVER_US = 1 << 62
_NOISE_BLOCK = 2048  # pot samples generated per block (x4 wheels)


def wheel_positions_m(wheel_base_in: float, track_in: float) -> tuple[tuple[float, float], ...]:
    """Wheel positions (x, y) in metres, body frame, wheel order 1..4."""
    hl = 0.5 * wheel_base_in * IN_TO_M
    hw = 0.5 * track_in * IN_TO_M
    return ((-hl, -hw), (-hl, hw), (hl, hw), (hl, -hw))


def to_chassis_matrix(positions: Sequence[tuple[float, float]]) -> list[list[float]]:
    """3x8 least-squares inverse (pseudo-inverse) of the module-state matrix.

    Inverse kinematics: wheel k velocity = (vx - wz * y_k, vy + wz * x_k); stacked as
    [vx_1, vy_1, ..., vx_4, vy_4] = M @ [vx, vy, wz]. Returns pinv(M) as plain floats.
    """
    rows = []
    for x, y in positions:
        rows += [[1.0, 0.0, -y], [0.0, 1.0, x]]
    return [[float(v) for v in row] for row in np.linalg.pinv(np.array(rows))]


def _complex_form(fk: list[list[float]]) -> tuple[float, tuple[complex, ...]]:
    """The pseudo-inverse of a centred layout as (c, q_1..q_4) for complex wheel vectors.

    For wheels placed symmetrically about the centre, rows 0 and 1 of the pseudo-inverse
    average the wheel vectors (c = 1/4) and row 2 is wz = sum(p2[2k] ex_k + p2[2k+1] ey_k)
    = Im(sum(q_k e_k)) with q_k = p2[2k+1] + i p2[2k].
    """
    c = fk[0][0]
    lin = [c, 0.0] * 4
    if not (np.allclose(fk[0], lin, atol=1e-12) and np.allclose(fk[1], [0.0, c] * 4, atol=1e-12)):
        raise ValueError("wheel layout is not centred: the complex fast path does not apply")
    return c, tuple(complex(fk[2][2 * k + 1], fk[2][2 * k]) for k in range(4))


class Plant:
    """Four pivot modules and a rigid chassis, integrated at cfg.physics_hz.

    State (read freely, do not assign): ``t_us``, ``angle_rad``, ``rate_rads``,
    ``wheel_mps`` (rolling speeds), ``x_m``, ``y_m``, ``yaw_rad`` (world frame, yaw
    continuous, not wrapped), ``vx_mps``, ``vy_mps``, ``wz_rads`` (body frame).
    ``bad_cmd_count`` counts commands clamped into [-1, 1] or NaN replaced by 0;
    ``spike_count[k]`` the wiper spikes in the samples ``pot_counts`` returned for wheel k+1.
    """

    def __init__(self, cfg: PlantConfig, lft: int) -> None:
        if lft not in (1, -1):
            raise ValueError(f"plant lft must be +1 or -1, got {lft!r}")
        self.cfg = cfg
        self.lft = lft
        self.t_us = 0
        self.angle_rad = [math.radians(a) for a in cfg.initial_angle_deg]
        self.rate_rads = [0.0] * 4
        self.wheel_mps = [0.0] * 4
        self.x_m = self.y_m = self.yaw_rad = 0.0
        self.vx_mps = self.vy_mps = self.wz_rads = 0.0
        self.bad_cmd_count = 0

        self.positions_m = wheel_positions_m(cfg.wheel_base_in, cfg.track_in)
        self._fk = to_chassis_matrix(self.positions_m)
        self._fk_lin, self._fk_rot = _complex_form(self._fk)
        self._h_us = max(1, round(1e6 / cfg.physics_hz))
        self._decay = self._decay_for(self._h_us)
        self._lim = math.radians(cfg.hard_stop_deg)
        self._timeout_us = round(cfg.motor_timeout_s * 1e6)

        self.steer_cmd = [0.0] * 4
        self.drive_cmd = [0.0] * 4
        self._w_target = [0.0] * 4  # pivot rate targets of the live steer command
        self._v_target = [0.0] * 4  # rolling speed targets of the live drive command
        self._zero = (0.0, 0.0, 0.0, 0.0)
        self._steer_until_us = 0  # commands hold until then (motor controller timeout)
        self._drive_until_us = 0

        self._gain = [K_C * (1.0 + g) for g in cfg.pot_gain_error]
        self._offset = [POT_CENTRE + o for o in cfg.pot_offset_counts]
        self._drift = [d * 1e-6 for d in cfg.pot_drift_counts_per_s]  # counts per us
        self._rails: list[tuple[int, int, int, int]] = [
            (d.wheel - 1, round(d.t_s * 1e6), round((d.t_s + d.duration_s) * 1e6), d.counts)
            for d in cfg.pot_dropouts]
        self._stalls: list[tuple[int, int, int]] = []
        self._wiring: list[tuple[str, int, int, int, int]] = []  # kind, k, other, t0, t1
        self._rng = np.random.default_rng(cfg.seed)
        self._noisy = cfg.pot_noise_counts > 0.0 or cfg.pot_spike_prob > 0.0
        self._noise: list[float] = []
        self._noise_i = 0
        self._spikes: list[int] = []  # per noise sample: 1 where a wiper spike was added
        self.spike_count = [0, 0, 0, 0]  # spikes in the samples pot_counts returned
        self.faults = PlantFaults(cfg.seed)  # the catalogue's plant faults (sim/faults.py)

    # ---------------------------------------------------------------- views

    @property
    def t_s(self) -> float:
        return self.t_us * 1e-6

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x_m, self.y_m, self.yaw_rad)

    @property
    def twist(self) -> tuple[float, float, float]:
        return (self.vx_mps, self.vy_mps, self.wz_rads)

    # ---------------------------------------------------------------- commands

    def _clamped(self, cmd: Sequence[float]) -> tuple[float, float, float, float]:
        u1, u2, u3, u4 = cmd
        if -1.0 <= u1 <= 1.0 and -1.0 <= u2 <= 1.0 and -1.0 <= u3 <= 1.0 and -1.0 <= u4 <= 1.0:
            return u1, u2, u3, u4
        out = []
        for u in (u1, u2, u3, u4):
            if not -1.0 <= u <= 1.0:  # also NaN
                self.bad_cmd_count += 1
                u = 0.0 if math.isnan(u) else (1.0 if u > 0.0 else -1.0)
            out.append(u)
        return out[0], out[1], out[2], out[3]

    def set_commands(self, steer: Sequence[float] | None, drive: Sequence[float] | None,
                     t_s: float | None = None) -> None:
        """Latch new motor commands (None = no new command) received at t_s (default now).

        Commands are clamped into [-1, 1] (NaN -> 0), counted in bad_cmd_count. Each
        motor controller holds its command for motor_timeout_s, then stops by itself.
        """
        t_us = self.t_us if t_s is None else round(t_s * 1e6)
        if steer is not None:
            u = self.steer_cmd[:] = self._clamped(steer)
            rate, band = self.cfg.pivot_max_rate_rads, self.cfg.pivot_deadband
            self._w_target[:] = (rate * u[0] if abs(u[0]) >= band else 0.0,
                                 rate * u[1] if abs(u[1]) >= band else 0.0,
                                 rate * u[2] if abs(u[2]) >= band else 0.0,
                                 rate * u[3] if abs(u[3]) >= band else 0.0)
            self._steer_until_us = t_us + self._timeout_us
            if self.faults.mech_faults:
                self.faults.steer_targets(t_us, u, self._w_target, rate, band)
        if drive is not None:
            u = self.drive_cmd[:] = self._clamped(drive)
            vmax = self.cfg.drive_max_mps * self.lft  # WIRING = (+1, -1, -1, +1)
            self._v_target[:] = vmax * u[0], -vmax * u[1], -vmax * u[2], vmax * u[3]
            self._drive_until_us = t_us + self._timeout_us
            if self.faults.mech_faults:
                self.faults.drive_targets(t_us, self._v_target)

    # ---------------------------------------------------------------- faults

    def inject_fault(self, kind: str, wheel: int | None, t_s: float,
                     duration_s: float | None = None,
                     params: dict[str, float] | None = None, other: int | None = None) -> None:
        """pot_open (pot reads 0), pot_short (reads 1023), pivot_stall (pivot frozen),
        pot_reversed (the pot turns the other way round its centre: 512 + offset), pot_swap
        (wheel's and other's pot wires crossed: each input reads the other pivot's pot), and
        the catalogue's other plant faults (sim/faults.KINDS) with their params.

        Active on [t_s, t_s + duration_s); duration None = for the rest of the run.
        """
        known = (*PLANT_FAULTS, *WIRING_FAULTS, *PLANT_FAULT_KINDS)
        if kind not in known:
            raise ValueError(f"plant fault must be one of {', '.join(known)}, got {kind!r}")
        if wheel not in (1, 2, 3, 4) and not (kind == "shove" and wheel is None):
            raise ValueError(f"fault {kind}: wheel must be 1..4, got {wheel!r}")
        if kind == "pot_swap" and (other not in (1, 2, 3, 4) or other == wheel):
            raise ValueError(f"fault pot_swap: other must be a wheel 1..4 besides {wheel}, "
                             f"got {other!r}")
        t0 = round(t_s * 1e6)
        t1 = _FOREVER_US if duration_s is None else round((t_s + duration_s) * 1e6)
        if kind in PLANT_FAULT_KINDS:
            self.faults.add(kind, wheel, t0, t1, params or {})
            return
        assert wheel is not None
        if kind in WIRING_FAULTS:
            self._wiring.append((kind, wheel - 1, (other or wheel) - 1, t0, t1))
            return
        rail = PLANT_FAULTS[kind]
        if rail is None:
            self._stalls.append((wheel - 1, t0, t1))
        else:
            self._rails.append((wheel - 1, t0, t1, rail))

    def end_faults(self, kinds: Sequence[str], wheel: int, t_us: int) -> int:
        """End, at t_us, the faults of these kinds active on wheel (1..4); how many."""
        k = wheel - 1
        n = 0

        def cut(t0: int, t1: int) -> int:
            nonlocal n
            if t0 <= t_us < t1:
                n += 1
                return t_us
            return t1

        if "pivot_stall" in kinds:
            self._stalls = [(w, t0, cut(t0, t1) if w == k else t1) for w, t0, t1 in self._stalls]
        rails = {r for name, r in PLANT_FAULTS.items() if name in kinds and r is not None}
        self._rails = [(w, t0, cut(t0, t1) if w == k and r in rails else t1, r)
                       for w, t0, t1, r in self._rails]
        n += self.faults.end(kinds, k, t_us)
        return n

    def _rewire(self, t: int, c: list[float]) -> list[float]:
        """The wiring faults active at t applied to the pot readings c (in place)."""
        for kind, k, j, start, end in self._wiring:
            if start <= t < end:
                if kind == "pot_reversed":
                    c[k] = 2.0 * self._offset[k] - c[k]
                else:
                    c[k], c[j] = c[j], c[k]
        return c

    # ---------------------------------------------------------------- physics

    def _decay_for(self, h_us: int) -> tuple[float, float, float, float, float]:
        """Exact zero-order-hold discretisation of the first-order lags over h_us.

        Over a step h with target T held, x' = (T - x)/tau gives x(h) = T + (x0 - T) a and
        mean(x) = T + (x0 - T) b / h with a = exp(-h/tau), b = tau (1 - a).
        """
        h = h_us * 1e-6
        tp, td = self.cfg.pivot_tau_s, self.cfg.drive_tau_s
        ap, ad = math.exp(-h / tp), math.exp(-h / td)
        return h, ap, tp * (1.0 - ap), ad, td * (1.0 - ad) / h

    def step(self, steer_cmd: Sequence[float] | None, drive_cmd: Sequence[float] | None,
             dt_s: float) -> None:
        """Latch commands (None = none received) and integrate dt_s in physics substeps."""
        if steer_cmd is not None or drive_cmd is not None:
            self.set_commands(steer_cmd, drive_cmd)
        if self.faults.kicks:
            self._shove()
        n_us = round(dt_s * 1e6)
        full, rest = divmod(n_us, self._h_us)
        if full:
            self._integrate(full, self._h_us, self._decay)
        if rest:
            self._integrate(1, rest, self._decay_for(rest))

    def _shove(self) -> None:
        """Shoves due now: a pivot's rate kicked, or the chassis displaced (wheels slip)."""
        for f in self.faults.due_kicks(self.t_us):
            p = f.p
            if f.k >= 0:
                self.rate_rads[f.k] += p["rate_rads"]
                continue
            c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
            self.x_m += c * p["dx_m"] - s * p["dy_m"]
            self.y_m += s * p["dx_m"] + c * p["dy_m"]
            self.yaw_rad += math.radians(p["dyaw_deg"])

    def _stalled(self, k: int, t_us: int) -> bool:
        return any(w == k and s <= t_us < e for w, s, e in self._stalls)

    def _integrate(self, n: int, h_us: int,
                   decay: tuple[float, float, float, float, float]) -> None:
        """n substeps of h_us, the four modules unrolled, the state held in locals.

        Pivot angles and rates, and wheel speeds, follow their exact solutions. The chassis
        uses each wheel's mean rolling speed over the substep at its midpoint angle, as
        complex vectors e_k = rect(v_k, alpha_k): the least-squares twist of the centred
        rectangle is vx + i vy = c * sum(e_k), wz = Im(sum(q_k * e_k)) with c and q_k read
        off the 3x8 pseudo-inverse (_complex_form); the pose advances with the midpoint
        heading. The twist exposed is that mean over the last substep.
        """
        h, ap, bp, ad, md = decay
        t = self.t_us
        lim = self._lim
        nlim = -lim
        rect = cmath.rect
        c = self._fk_lin
        q1, q2, q3, q4 = self._fk_rot
        a1, a2, a3, a4 = self.angle_rad
        w1, w2, w3, w4 = self.rate_rads
        v1, v2, v3, v4 = self.wheel_mps
        z = complex(self.x_m, self.y_m)
        yaw = self.yaw_rad
        vxy = complex(self.vx_mps, self.vy_mps)
        wz = self.wz_rads
        steer_until, drive_until = self._steer_until_us, self._drive_until_us
        T1, T2, T3, T4 = self._w_target if t < steer_until else self._zero
        V1, V2, V3, V4 = self._v_target if t < drive_until else self._zero
        s1 = s2 = s3 = s4 = False
        stalls = self._stalls
        for _ in range(n):
            if t >= steer_until:
                T1 = T2 = T3 = T4 = 0.0
            if t >= drive_until:
                V1 = V2 = V3 = V4 = 0.0
            if stalls:
                s1, s2, s3, s4 = (self._stalled(k, t) for k in range(4))
            # pivots: exact first-order velocity lag; hard stop clamps angle, zeroes rate
            m1, m2, m3, m4 = a1, a2, a3, a4
            if s1:
                w1 = 0.0
            else:
                d = w1 - T1
                a1 += T1 * h + d * bp
                w1 = T1 + d * ap
                if not nlim <= a1 <= lim:
                    a1, w1 = (lim if a1 > 0.0 else nlim), 0.0
            if s2:
                w2 = 0.0
            else:
                d = w2 - T2
                a2 += T2 * h + d * bp
                w2 = T2 + d * ap
                if not nlim <= a2 <= lim:
                    a2, w2 = (lim if a2 > 0.0 else nlim), 0.0
            if s3:
                w3 = 0.0
            else:
                d = w3 - T3
                a3 += T3 * h + d * bp
                w3 = T3 + d * ap
                if not nlim <= a3 <= lim:
                    a3, w3 = (lim if a3 > 0.0 else nlim), 0.0
            if s4:
                w4 = 0.0
            else:
                d = w4 - T4
                a4 += T4 * h + d * bp
                w4 = T4 + d * ap
                if not nlim <= a4 <= lim:
                    a4, w4 = (lim if a4 > 0.0 else nlim), 0.0
            # drive wheels: exact first-order speed lag; d* = mean speed over the substep
            d1, d2, d3, d4 = v1 - V1, v2 - V2, v3 - V3, v4 - V4
            v1, v2, v3, v4 = V1 + d1 * ad, V2 + d2 * ad, V3 + d3 * ad, V4 + d4 * ad
            # chassis twist (body frame), then pose with the midpoint heading
            e1 = rect(V1 + d1 * md, 0.5 * (m1 + a1))
            e2 = rect(V2 + d2 * md, 0.5 * (m2 + a2))
            e3 = rect(V3 + d3 * md, 0.5 * (m3 + a3))
            e4 = rect(V4 + d4 * md, 0.5 * (m4 + a4))
            vxy = c * (e1 + e2 + e3 + e4)
            wz = (q1 * e1 + q2 * e2 + q3 * e3 + q4 * e4).imag
            z += vxy * rect(h, yaw + 0.5 * wz * h)
            yaw += wz * h
            t += h_us
        self.angle_rad[:] = a1, a2, a3, a4
        self.rate_rads[:] = w1, w2, w3, w4
        self.wheel_mps[:] = v1, v2, v3, v4
        self.x_m, self.y_m, self.yaw_rad = z.real, z.imag, yaw
        self.vx_mps, self.vy_mps, self.wz_rads = vxy.real, vxy.imag, wz
        self.t_us = t

    def kinematics_residual_mps(self) -> float:
        """RMS (m/s) of the wheel velocities the rigid-body twist does not explain (slip)."""
        sq = 0.0
        for k, (px, py) in enumerate(self.positions_m):
            v, a = self.wheel_mps[k], self.angle_rad[k]
            sq += (v * math.cos(a) - (self.vx_mps - self.wz_rads * py)) ** 2
            sq += (v * math.sin(a) - (self.vy_mps + self.wz_rads * px)) ** 2
        return math.sqrt(sq / 8.0)

    # ---------------------------------------------------------------- pots

    def _refill_noise(self) -> None:
        cfg = self.cfg
        block = self._rng.normal(0.0, cfg.pot_noise_counts, (_NOISE_BLOCK, 4))
        if cfg.pot_spike_prob > 0.0:
            hit = self._rng.random((_NOISE_BLOCK, 4)) < cfg.pot_spike_prob
            sign = np.where(self._rng.random((_NOISE_BLOCK, 4)) < 0.5, -1.0, 1.0)
            block += hit * sign * cfg.pot_spike_counts
            self._spikes = hit.ravel().astype(int).tolist()
        self._noise = block.ravel().tolist()
        self._noise_i = 0

    def pot_counts(self) -> list[int]:
        """One 10-bit sample per pot at the current time (noise, spikes, faults applied)."""
        t = self.t_us
        a1, a2, a3, a4 = self.angle_rad
        g1, g2, g3, g4 = self._gain
        o1, o2, o3, o4 = self._offset
        d1, d2, d3, d4 = self._drift
        c1 = o1 - g1 * a1 + d1 * t
        c2 = o2 - g2 * a2 + d2 * t
        c3 = o3 - g3 * a3 + d3 * t
        c4 = o4 - g4 * a4 + d4 * t
        if self._noisy:
            i = self._noise_i
            if i >= len(self._noise):
                self._refill_noise()
                i = 0
            n = self._noise
            c1 += n[i]
            c2 += n[i + 1]
            c3 += n[i + 2]
            c4 += n[i + 3]
            self._noise_i = i + 4
            if self._spikes:
                sp, cnt = self._spikes, self.spike_count
                cnt[0] += sp[i]
                cnt[1] += sp[i + 1]
                cnt[2] += sp[i + 2]
                cnt[3] += sp[i + 3]
        cs = (c1, c2, c3, c4) if not self._wiring else self._rewire(t, [c1, c2, c3, c4])
        counts = [0 if c < 0.5 else POT_MAX if c >= POT_MAX else int(c + 0.5) for c in cs]
        if self.faults.pot_faults:
            counts = self.faults.pots(t, counts)
        railed = False
        for k, start, end, rail in self._rails:
            if start <= t < end:
                counts[k] = rail
                railed = True
        if railed and self._spikes:  # a spike on a railed sample never reached the pot
            i = self._noise_i - 4
            for k, start, end, _ in self._rails:
                if start <= t < end and self._spikes[i + k]:
                    self.spike_count[k] -= 1
                    self._spikes[i + k] = 0
        return counts

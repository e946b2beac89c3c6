"""The rig's own pivot estimate: filterpy's KalmanFilter over the raw pot telemetry.

Same model as the firmware (firmware/core/filter.h): x = [angle_rad, rate_rads],
F = [[1, dt], [0, 1]], B = [[dt], [0]] with the control input u = the mean pivot rate the
steering command is expected to give (first-order motor lag KF_U_TAU toward
KF_U_RATE * cmd, 0 inside KF_U_DB), H = [[1, 0]], R = KF_R,
Q = [[KF_Q_ANG dt + KF_Q_RATE dt^3/3, KF_Q_RATE dt^2/2], [KF_Q_RATE dt^2/2, KF_Q_RATE dt]];
innovation gate KF_GATE sigmas, re-initialised on the reading after more than REJECT_RUN
rejects in a row; readings outside POT_MIN..POT_MAX are pot faults: skipped, and the filter
re-initialises on the next valid one. It runs at the telemetry rate on PIVOT_STATUS's
pot_counts and steer_cmd, so it is an independent check of the firmware's estimate.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pivotrig.protocol import K_C, POT_CENTRE

REJECT_RUN = 10  # FILTER_REJECT_RUN in filter.h
RATE_VAR0 = 1.0  # FILTER_RATE_VAR0 in filter.h


@dataclass(frozen=True)
class KfConfig:
    """Filter and pot params; defaults are params.h's."""

    q_angle: float = 1e-6
    q_rate: float = 0.02
    r: float = 1.9e-4
    gate: float = 5.0
    u_rate: float = 12.0
    u_tau: float = 0.03
    u_db: float = 0.02
    pot_min: float = 4.0
    pot_max: float = 1019.0
    pot_ofs: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    @classmethod
    def from_params(cls, params: Mapping[str, float]) -> KfConfig:
        """Defaults overridden by firmware params (KF_*, POT_MIN, POT_MAX, POTk_OFS)."""
        d = cls()
        names = {"KF_Q_ANG": "q_angle", "KF_Q_RATE": "q_rate", "KF_R": "r", "KF_GATE": "gate",
                 "KF_U_RATE": "u_rate", "KF_U_TAU": "u_tau", "KF_U_DB": "u_db",
                 "POT_MIN": "pot_min", "POT_MAX": "pot_max"}
        kw = {field: float(params[name]) for name, field in names.items() if name in params}
        ofs = tuple(float(params.get(f"POT{k + 1}_OFS", d.pot_ofs[k])) for k in range(4))
        if kw.get("r", d.r) <= 0.0:
            raise ValueError(f"KF_R must be > 0 rad^2, got {kw['r']!r}")
        return cls(**kw, pot_ofs=ofs)  # type: ignore[arg-type]


def _kalman_filter():  # -> filterpy's KalmanFilter
    """filterpy imported on first use: it pulls in scipy.stats (~1.4 s)."""
    # filterpy pulls in scipy.stats (~1.4 s): only when the rig estimate runs
    from filterpy.kalman import KalmanFilter

    return KalmanFilter(dim_x=2, dim_z=1, dim_u=1)


def ideal_pots(plant: Mapping[str, Any] | None) -> bool:
    """True for a plant whose pots have no noise model (no noise, spikes, dropouts,
    drift or gain error): their readings are the quantised truth, and a filter over
    them has nothing to show. An unknown plant (None) is not ideal."""
    if not plant:
        return False
    def zero(key):
        return all(float(v) == 0.0 for v in (plant.get(key) or (0.0,)))
    return (float(plant.get("pot_noise_counts", 0.0)) == 0.0
            and float(plant.get("pot_spike_prob", 0.0)) == 0.0
            and not plant.get("pot_dropouts") and zero("pot_drift_counts_per_s")
            and zero("pot_gain_error"))


def pot_to_rad(counts: np.ndarray, pot_ofs: tuple[float, ...]) -> np.ndarray:
    """Raw pot counts (N, 4) to angles (rad) as the firmware converts them."""
    return (POT_CENTRE + np.asarray(pot_ofs, dtype=float) - np.asarray(counts, float)) / K_C


def _command_rate(cfg: KfConfig, w0: float, cmd: float, dt: float) -> tuple[float, float]:
    """(mean rate over dt, rate at its end) of the modelled steering motor."""
    if not (cfg.u_rate > 0.0 and dt > 0.0 and math.isfinite(cmd)):
        return 0.0, 0.0
    target = 0.0 if abs(cmd) < cfg.u_db else cfg.u_rate * cmd
    if cfg.u_tau <= 0.0:
        return target, target
    a = math.exp(-dt / cfg.u_tau)
    return target + (w0 - target) * cfg.u_tau * (1.0 - a) / dt, target + (w0 - target) * a


class Estimator:
    """The rig estimate fed as telemetry arrives (the report worker runs it during a run):
    ``feed`` rows in time order, any number at a time, then ``result()``. Fed in one go
    or in pieces, the arithmetic is the same, operation for operation: each wheel's
    filter sees the same samples in the same order, and the control input of a sample
    is worked out when the next sample's time is known."""

    def __init__(self, cfg: KfConfig) -> None:
        self.cfg = cfg
        self._H = np.array([[1.0, 0.0]])
        self._cache: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._u_arr = np.zeros((1, 1))
        self._z_arr = np.zeros((1, 1))
        self._kf = []
        for _ in range(4):
            kf = _kalman_filter()
            kf.H = self._H
            kf.R = np.array([[cfg.r]])
            self._kf.append(kf)
        # per wheel: primed, reject run, control input u, modelled rate w, last estimate
        self._primed = [False] * 4
        self._run = [0] * 4
        self._u = [0.0] * 4
        self._w = [0.0] * 4
        self._last = [math.nan] * 4
        self.rejects = np.zeros(4, dtype=np.int64)
        self._out: list[np.ndarray] = []
        self._t_prev: float | None = None
        self._steer_prev: np.ndarray | None = None  # the last sample's steering command
        self.n = 0

    def feed(self, t_s: np.ndarray, pot_counts: np.ndarray, steer: np.ndarray | None) -> None:
        """The next samples: t_s (n,), pot_counts (n, 4), steer (n, 4) or None."""
        cfg = self.cfg
        t_s = np.asarray(t_s, dtype=float)
        counts = np.asarray(pot_counts)
        n = len(t_s)
        if counts.shape != (n, 4):
            raise ValueError(f"pot_counts must be (N, 4) with N = len(t_s) = {n}, "
                             f"got shape {counts.shape}")
        if steer is not None and np.shape(steer) != (n, 4):
            raise ValueError(f"steer must be (N, 4) like pot_counts, got shape "
                             f"{np.shape(steer)}")
        meas = pot_to_rad(counts, cfg.pot_ofs)
        valid = (counts >= cfg.pot_min) & (counts <= cfg.pot_max)
        out = np.full((n, 4), math.nan)
        kfs, primed, runs, us, ws, lasts = (self._kf, self._primed, self._run, self._u,
                                            self._w, self._last)
        cache, u_arr, z_arr = self._cache, self._u_arr, self._z_arr
        for i in range(n):
            t_i = t_s[i]
            for k in range(4):
                kf = kfs[k]
                if self._t_prev is not None and self._steer_prev is not None:
                    us[k], ws[k] = _command_rate(cfg, ws[k], float(self._steer_prev[k]),
                                                 float(t_i - self._t_prev))
                z = float(meas[i, k])
                if not valid[i, k]:
                    primed[k] = False
                elif not primed[k]:
                    kf.x = np.array([[z], [0.0]])
                    kf.P = np.diag([cfg.r, RATE_VAR0])
                    primed[k], runs[k] = True, 0
                else:
                    dt = max(0.0, float(t_i - self._t_prev))  # type: ignore[operator]
                    mats = cache.get(dt)
                    if mats is None:  # telemetry has one period: build F, B, Q once
                        mats = cache[dt] = (
                            np.array([[dt], [0.0]]), np.array([[1.0, dt], [0.0, 1.0]]),
                            np.array([[cfg.q_angle * dt + cfg.q_rate * dt ** 3 / 3.0,
                                       cfg.q_rate * dt ** 2 / 2.0],
                                      [cfg.q_rate * dt ** 2 / 2.0, cfg.q_rate * dt]]))
                    u_arr[0, 0] = us[k]
                    kf.predict(u=u_arr, B=mats[0], F=mats[1], Q=mats[2])
                    y = z - float(kf.x[0, 0])
                    sv = float(kf.P[0, 0]) + cfg.r
                    if cfg.gate > 0.0 and y * y > cfg.gate * cfg.gate * sv:
                        if runs[k] >= REJECT_RUN:
                            kf.x = np.array([[z], [0.0]])
                            kf.P = np.diag([cfg.r, RATE_VAR0])
                            runs[k] = 0
                        else:
                            runs[k] += 1
                            self.rejects[k] += 1
                    else:
                        z_arr[0, 0] = z
                        kf.update(z_arr)
                        runs[k] = 0
                if primed[k]:
                    lasts[k] = float(kf.x[0, 0])
                out[i, k] = lasts[k]
            self._t_prev = t_i
            self._steer_prev = None if steer is None else steer[i]
        self._out.append(out)
        self.n += n

    def result(self) -> tuple[np.ndarray, np.ndarray]:
        """(angle_rad (N, 4), rejects (4,)) of everything fed so far."""
        out = np.concatenate(self._out) if self._out else np.full((0, 4), math.nan)
        return out, self.rejects.copy()


def estimate(t_s: np.ndarray, pot_counts: np.ndarray, steer: np.ndarray | None,
             cfg: KfConfig) -> tuple[np.ndarray, np.ndarray]:
    """Run one filter per wheel: (angle_rad (N, 4), rejects (4,)).

    t_s (N,) increasing sample times, pot_counts (N, 4), steer (N, 4) the steering command
    sent at each sample (applied until the next), or None for no control input. Samples of
    a faulted pot hold the last estimate (NaN before the first valid reading).
    """
    est = Estimator(cfg)
    est.feed(t_s, pot_counts, steer)
    return est.result()

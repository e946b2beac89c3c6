"""Generate tests/kalman/vectors.json: the pivot Kalman filter run by filterpy.

The reference is filterpy.kalman.KalmanFilter with the model of firmware/core/filter.h:
x = [angle_rad, rate_rads], F = [[1, dt], [0, 1]], B = [[dt], [0]] (control input u, rad/s),
H = [[1, 0]], R = r, Q = [[q_angle dt + q_rate dt^3/3, q_rate dt^2/2],
[q_rate dt^2/2, q_rate dt]]. The innovation gate and the re-initialisation after a run of
rejects are written around filterpy's predict/update exactly as filter.c does them:

- first reading: x = [z, 0], P = diag(r, RATE_VAR0), result 0 (used);
- predict (x = F x + B u, P = F P F' + Q); y = z - H x, S = H P H' + R;
- gate > 0 and y^2 > gate^2 S: if REJECT_RUN rejects came just before, re-initialise on z
  (result 2), else keep the prediction and count a reject (result 1);
- otherwise filterpy's update (result 0).

Run: .venv/bin/python tests/kalman/gen_vectors.py  (rewrites vectors.json next to it).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from filterpy.kalman import KalmanFilter

REJECT_RUN = 10  # FILTER_REJECT_RUN in filter.h
RATE_VAR0 = 1.0  # FILTER_RATE_VAR0 in filter.h
K_C = 1024.0 / (1.5 * math.pi)  # pot counts per rad
USED, REJECTED, REINIT = 0, 1, 2


def q_matrix(q_angle: float, q_rate: float, dt: float) -> np.ndarray:
    return np.array([[q_angle * dt + q_rate * dt ** 3 / 3.0, q_rate * dt ** 2 / 2.0],
                     [q_rate * dt ** 2 / 2.0, q_rate * dt]])


def reference(cfg: dict[str, float], dt_s: list[float], u_rads: list[float],
              meas_rad: list[float]) -> dict[str, list[float] | list[int]]:
    """filterpy's answer, step by step: angle, rate, P[0][0] and the result code."""
    r, gate = cfg["r"], cfg["gate"]
    kf = KalmanFilter(dim_x=2, dim_z=1, dim_u=1)
    kf.H = np.array([[1.0, 0.0]])
    kf.R = np.array([[r]])
    primed, run = False, 0
    out: dict[str, list] = {"angle_rad": [], "rate_rads": [], "var_rad2": [], "result": []}

    def init(z: float) -> None:
        kf.x = np.array([[z], [0.0]])
        kf.P = np.diag([r, RATE_VAR0])

    for dt, u, z in zip(dt_s, u_rads, meas_rad, strict=True):
        if not primed:
            init(z)
            primed, run, res = True, 0, USED
        else:
            dt = max(0.0, dt)
            kf.predict(u=np.array([[u]]), B=np.array([[dt], [0.0]]),
                       F=np.array([[1.0, dt], [0.0, 1.0]]),
                       Q=q_matrix(cfg["q_angle"], cfg["q_rate"], dt))
            y = z - float((kf.H @ kf.x)[0, 0])
            s = float((kf.H @ kf.P @ kf.H.T)[0, 0]) + r
            if gate > 0.0 and y * y > gate * gate * s:
                if run >= REJECT_RUN:
                    init(z)
                    run, res = 0, REINIT
                else:
                    run, res = run + 1, REJECTED
            else:
                kf.update(np.array([[z]]))
                run, res = 0, USED
        out["angle_rad"].append(round(float(kf.x[0, 0]), 9))
        out["rate_rads"].append(round(float(kf.x[1, 0]), 7))
        out["var_rad2"].append(float(f"{kf.P[0, 0]:.7g}"))
        out["result"].append(res)
    return out


def _f32(v: np.ndarray) -> list[float]:
    """Inputs as the C filter sees them (float), so both sides start from the same values."""
    return [float(f"{x:.9g}") for x in np.asarray(v, dtype=np.float32)]


def make_cases() -> list[dict]:
    rng = np.random.default_rng(20261213)
    sigma = 3.0 / K_C
    default = {"q_angle": 1e-6, "q_rate": 0.02, "r": 1.9e-4, "gate": 5.0}
    cases = []

    def add(name: str, cfg: dict[str, float], dt: np.ndarray, u: np.ndarray,
            truth: np.ndarray, spikes: np.ndarray | None = None) -> None:
        z = np.round((truth + rng.normal(0.0, sigma, len(truth))) * K_C) / K_C
        if spikes is not None:
            z = z + spikes
        case = {"name": name, "cfg": cfg, "dt_s": _f32(dt), "u_rads": _f32(u),
                "meas_rad": _f32(z)}
        case.update(reference(cfg, case["dt_s"], case["u_rads"], case["meas_rad"]))
        cases.append(case)

    n = 240
    dt = np.full(n, 0.005)
    # holding still at 0.3 rad, sigma 3 counts
    add("hold", default, dt, np.zeros(n), np.full(n, 0.3))
    # a slew driven by the control input: 2 rad/s for 0.3 s, then hold
    w = np.where(np.arange(n) < 60, 2.0, 0.0)
    add("commanded_slew", default, dt, w, np.cumsum(w * dt) - 0.5)
    # unmodelled motion (no control input), larger Q, jittering dt
    jit = 0.005 + rng.uniform(-0.001, 0.001, n)
    add("unmodelled_sine", {"q_angle": 1e-5, "q_rate": 5.0, "r": 1.9e-4, "gate": 5.0}, jit,
        np.zeros(n), 0.4 * np.sin(2.0 * np.cumsum(jit)))
    # 2 % wiper spikes of +-100 counts while holding: gated
    spk = np.where(rng.random(n) < 0.02, np.where(rng.random(n) < 0.5, -1.0, 1.0) * 100 / K_C,
                   0.0)
    spk[[50, 51, 52]] = 100 / K_C  # a short burst
    add("spikes", default, dt, np.zeros(n), np.full(n, -0.2), spk)
    # a real jump (slipped pot, 0.5 rad): rejected REJECT_RUN times, then re-initialised
    add("jump", default, dt, np.zeros(n), np.where(np.arange(n) < 100, 0.1, 0.6))
    # gate off: the spikes go through
    add("gate_off", {**default, "gate": 0.0}, dt[:80], np.zeros(80), np.zeros(80),
        np.where(np.arange(80) == 40, 100 / K_C, 0.0))
    return cases


def main() -> None:
    path = Path(__file__).with_name("vectors.json")
    doc = {"generator": "tests/kalman/gen_vectors.py (filterpy.kalman.KalmanFilter)",
           "reject_run": REJECT_RUN, "rate_var0": RATE_VAR0, "cases": make_cases()}
    path.write_text(json.dumps(doc, separators=(",", ":")) + "\n")
    for c in doc["cases"]:
        res = c["result"]
        print(f"{c['name']}: {len(res)} steps, {res.count(REJECTED)} rejected, "
              f"{res.count(REINIT)} re-initialised")


if __name__ == "__main__":
    main()

"""The firmware's pivot Kalman filter (firmware/core/filter.c) against filterpy.

tests/kalman/vectors.json holds filterpy's answer (tests/kalman/gen_vectors.py) for the
same F, B, H, Q, R and the same inputs, gated samples and a re-initialisation included;
the C filter runs through ctypes on libpivot_host.so and must match at every step.
"""

from __future__ import annotations

import ctypes
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
VECTORS = ROOT / "tests" / "kalman" / "vectors.json"
ANGLE_TOL_RAD = 1e-4


@pytest.fixture(scope="module")
def lib(host_so: ctypes.CDLL) -> ctypes.CDLL:
    so = host_so
    fp = ctypes.POINTER(ctypes.c_float)
    so.host_filter_run.argtypes = [ctypes.c_float] * 4 + [ctypes.c_uint32] + [fp] * 6 + [
        ctypes.POINTER(ctypes.c_int32)]
    so.host_filter_run.restype = ctypes.c_uint32
    return so


def _cases() -> list[dict]:
    return json.loads(VECTORS.read_text())["cases"]


def run_c(lib: ctypes.CDLL, case: dict) -> dict[str, np.ndarray]:
    n = len(case["meas_rad"])
    arr = ctypes.c_float * n
    dt, u, z = arr(*case["dt_s"]), arr(*case["u_rads"]), arr(*case["meas_rad"])
    angle, rate, var = arr(), arr(), arr()
    result = (ctypes.c_int32 * n)()
    c = case["cfg"]
    rejects = lib.host_filter_run(c["q_angle"], c["q_rate"], c["r"], c["gate"], n, dt, u, z,
                                  angle, rate, var, result)
    return {"angle_rad": np.array(angle[:]), "rate_rads": np.array(rate[:]),
            "var_rad2": np.array(var[:]), "result": np.array(result[:]), "rejects": rejects}


@pytest.mark.parametrize("case", _cases(), ids=lambda c: c["name"])
def test_c_filter_matches_filterpy(lib: ctypes.CDLL, case: dict) -> None:
    got = run_c(lib, case)
    want = np.array(case["angle_rad"])
    err = np.abs(got["angle_rad"] - want)
    i = int(np.argmax(err))
    assert err[i] <= ANGLE_TOL_RAD, (
        f"{case['name']}: step {i}: C angle {got['angle_rad'][i]:.6f} rad, filterpy "
        f"{want[i]:.6f} rad (|diff| {err[i]:.2e} > {ANGLE_TOL_RAD:g})")
    bad = np.flatnonzero(got["result"] != np.array(case["result"]))
    assert not len(bad), (f"{case['name']}: gate decisions differ first at step {bad[0]}: "
                          f"C {got['result'][bad[0]]}, filterpy {case['result'][bad[0]]}")
    assert got["rejects"] == case["result"].count(1)
    np.testing.assert_allclose(got["rate_rads"], case["rate_rads"], atol=5e-3, rtol=1e-3,
                               err_msg=f"{case['name']}: rate estimate")
    np.testing.assert_allclose(got["var_rad2"], case["var_rad2"], rtol=1e-3, atol=1e-9,
                               err_msg=f"{case['name']}: P[0][0]")


def test_vectors_exercise_the_gate() -> None:
    """The vectors must contain gated samples and a re-initialisation to prove anything."""
    results = [r for c in _cases() for r in c["result"]]
    assert results.count(1) >= 10 and results.count(2) >= 1


def test_vectors_are_reproducible() -> None:
    """The committed vectors are what the generator makes (filterpy + seeded inputs)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("gen_vectors", VECTORS.with_name(
        "gen_vectors.py"))
    assert spec is not None and spec.loader is not None
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    fresh = gen.make_cases()
    for old, new in zip(_cases(), fresh, strict=True):
        assert old["name"] == new["name"]
        assert old["result"] == new["result"], old["name"]
        np.testing.assert_allclose(old["angle_rad"], new["angle_rad"], atol=1e-8,
                                   err_msg=old["name"])


def test_filter_smooths_sigma3(lib: ctypes.CDLL) -> None:
    """Holding still at sigma = 3 counts the estimate error is well below the raw error."""
    case = next(c for c in _cases() if c["name"] == "hold")
    got = run_c(lib, case)
    truth = 0.3
    raw = np.sqrt(np.mean((np.array(case["meas_rad"][40:]) - truth) ** 2))
    est = np.sqrt(np.mean((got["angle_rad"][40:] - truth) ** 2))
    assert est < 0.4 * raw, f"estimate RMS {est:.2e} rad vs raw {raw:.2e} rad"


def test_rig_estimator_defaults_are_the_firmwares(param_default):
    """The rig's filterpy estimator restates the firmware's filter and pot defaults
    (it also runs on bags of a board, with no host library): they must not drift."""
    from pivotrig.sim.estimator import KfConfig

    names = ["KF_Q_ANG", "KF_Q_RATE", "KF_R", "KF_GATE", "KF_U_RATE", "KF_U_TAU", "KF_U_DB",
             "POT_MIN", "POT_MAX", "POT1_OFS", "POT2_OFS", "POT3_OFS", "POT4_OFS"]
    firmware = KfConfig.from_params({n: param_default(n) for n in names})

    def values(c: KfConfig) -> np.ndarray:  # float32, as the firmware holds them
        *scalars, ofs = dataclasses.astuple(c)
        return np.float32([*scalars, *ofs])

    np.testing.assert_array_equal(values(KfConfig()), values(firmware))

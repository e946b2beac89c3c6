"""Closed-loop acceptance of the pivot Kalman filter (issue 4), SITL lockstep, sim time.

- kf_noise (sigma = 3 counts): steady tracking RMS (truth - setpoint) < 0.5 deg and the
  firmware estimate's error RMS < 0.4x the raw pot's; steering chatter (sum |du| per s)
  at least 5x lower than the same run with the filter bypassed (KF_ENABLE = 0, the raw
  pot straight to the PID); the rig's filterpy estimate agrees.
- kf_spikes (1 % spikes of +-100 counts, holding 20 deg): the true angle never leaves the
  setpoint by more than 1 deg, and the reject counter counts the spikes the plant injected.
- kf_dropout (wheel 2 reads the low rail for 1 s): pot_fault_2, drive stopped, the other
  pivots held; recovery once the readings are valid again.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from pivotrig.io.scenario import FLAGS, Scenario, load_scenario
from pivotrig.run.lockstep import run_scenario
from pivotrig.sim.plant import Plant

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"

pytestmark = pytest.mark.sitl


def _run(scn: Scenario, out: Path, binary: Path) -> tuple[dict, dict]:
    result, rep = run_scenario(scn, out, progress=False, binary=str(binary))
    assert rep is not None
    return result.record.arrays(), rep


def _wheels(rep: dict) -> list[dict]:
    return rep["metrics"]["filter"]["wheels"]


@pytest.fixture(scope="module")
def noise_runs(tmp_path_factory, sitl_binary):
    scn = load_scenario(SCENARIOS / "kf_noise.yaml")
    base = tmp_path_factory.mktemp("kf_noise")
    kf = _run(scn, base / "kf", sitl_binary)
    fw = dataclasses.replace(scn.firmware, params={**scn.firmware.params, "KF_ENABLE": 0})
    raw = _run(dataclasses.replace(scn, firmware=fw, name="kf_noise_raw"), base / "raw",
               sitl_binary)
    return kf, raw, base


def test_sigma3_tracking_and_estimate(noise_runs):
    (arrays, rep), _, base = noise_runs
    assert rep["passed"], [e for e in rep["expectations"] if not e["passed"]]
    for w in _wheels(rep):
        k = w["wheel"]
        assert w["samples"] > 1000, f"wheel {k}: only {w['samples']} steady samples"
        assert w["tracking_rms_deg"] < 0.5, (
            f"wheel {k}: tracking RMS {w['tracking_rms_deg']:.3f} deg >= 0.5 "
            f"(report {base / 'kf' / 'report.png'})")
        assert w["fw_estimate_error_rms_deg"] < 0.4 * w["raw_pot_error_rms_deg"], (
            f"wheel {k}: estimate RMS {w['fw_estimate_error_rms_deg']:.3f} deg, raw pot "
            f"{w['raw_pot_error_rms_deg']:.3f} deg: not < 0.4x")
        # sigma = 3 counts is 0.79 deg: the raw figure proves the noise was there
        assert 0.7 < w["raw_pot_error_rms_deg"] < 0.9, w
        # the rig's filterpy estimate, same model over the raw pot telemetry
        assert w["rig_estimate_error_rms_deg"] < 0.4 * w["raw_pot_error_rms_deg"], w
        assert abs(w["rig_estimate_error_rms_deg"] - w["fw_estimate_error_rms_deg"]) < 0.02, w
    assert len(arrays["telemetry"]["t_s"]) == 1601  # every control step at 200 Hz
    assert (base / "kf" / "report.png").stat().st_size > 10_000


def test_chatter_five_times_lower_than_raw_pot(noise_runs):
    (_, rep), (_, raw_rep), _ = noise_runs
    for w, r in zip(_wheels(rep), _wheels(raw_rep), strict=True):
        assert r["fw_estimate_error_rms_deg"] == pytest.approx(r["raw_pot_error_rms_deg"],
                                                               abs=1e-3), (
            f"wheel {r['wheel']}: KF_ENABLE = 0 should put the raw pot on the PID")
        ratio = r["chatter_per_s"] / w["chatter_per_s"]
        assert ratio >= 5.0, (f"wheel {w['wheel']}: chatter {w['chatter_per_s']:.2f}/s "
                              f"with the filter, {r['chatter_per_s']:.2f}/s raw: "
                              f"ratio {ratio:.1f} < 5")


@pytest.fixture(scope="module")
def spike_run(tmp_path_factory, sitl_binary):
    scn = load_scenario(SCENARIOS / "kf_spikes.yaml")
    arrays, rep = _run(scn, tmp_path_factory.mktemp("kf_spikes") / "run", sitl_binary)
    return scn, arrays, rep


def _injected_spikes(scn: Scenario, n_samples: int) -> list[int]:
    """Spikes the plant put into the run's pot samples: the pot noise is seeded and drawn
    independently of the plant state, so a fresh plant with the same config gives the
    same samples in the same order (one per tick)."""
    plant = Plant(scn.plant, scn.firmware.lft)
    for _ in range(n_samples):
        plant.pot_counts()
    return plant.spike_count


def test_spikes_hold_setpoint(spike_run):
    _, arrays, rep = spike_run
    tel, truth = arrays["telemetry"], arrays["truth"]
    sp = np.degrees(tel["setpoint"])
    assert np.ptp(sp, axis=0).max() < 0.01, "the setpoint must be held for this test"
    held = sp[0]
    dev = np.abs(np.degrees(truth["angle"]) - held)
    k = int(np.argmax(dev.max(axis=0)))
    i = int(np.argmax(dev[:, k]))
    assert dev[i, k] <= 1.0, (f"wheel {k + 1}: true angle {np.degrees(truth['angle'][i, k]):.2f}"
                              f" deg at t={truth['t_s'][i]:.3f} s, setpoint {held[k]:.2f} deg")
    raw_err = max(w["raw_pot_error_rms_deg"] for w in _wheels(rep))
    assert raw_err > 1.5, "spikes must be in the raw pot signal"


def test_reject_counter_counts_spikes(spike_run):
    scn, arrays, rep = spike_run
    ticks = len(arrays["truth"]["t_s"])
    injected = _injected_spikes(scn, ticks)
    rejects = arrays["telemetry"]["reject_count"][-1]
    assert arrays["telemetry"]["time_us"][-1] == arrays["truth"]["time_us"][-1]
    assert sum(injected) >= 0.005 * 4 * ticks, injected
    for k in range(4):
        # a spike is always rejected (100 counts >> the 5-sigma gate of ~16 counts);
        # a noise sample beyond 5 sigma may add a false reject now and then
        assert injected[k] <= rejects[k] <= injected[k] + 2, (
            f"wheel {k + 1}: {rejects[k]} rejects for {injected[k]} spikes injected")
    assert [w["rig_rejects"] for w in _wheels(rep)] == list(rejects)


@pytest.fixture(scope="module")
def dropout_run(tmp_path_factory, sitl_binary):
    scn = load_scenario(SCENARIOS / "kf_dropout.yaml")
    arrays, rep = _run(scn, tmp_path_factory.mktemp("kf_dropout") / "run", sitl_binary)
    return scn, arrays, rep


def test_dropout_faults_stops_and_recovers(dropout_run):
    scn, arrays, rep = dropout_run
    assert rep["passed"], [e for e in rep["expectations"] if not e["passed"]]
    d = scn.plant.pot_dropouts[0]
    t0, t1 = d.t_s, d.t_s + d.duration_s
    tel, truth = arrays["telemetry"], arrays["truth"]
    t = tel["t_s"]
    fault = (tel["flags"] & FLAGS[f"pot_fault_{d.wheel}"]) != 0
    during = (t >= t0) & (t < t1)
    assert fault[during].all(), "pot_fault must be set for the whole dropout"
    assert not fault[~during].any(), f"pot_fault outside the dropout at t={t[fault & ~during]}"
    assert np.all(tel["drive"][during] == 0.0), "drive must stop while a pot is faulted"
    assert np.all(tel["steer"][during, d.wheel - 1] == 0.0), "the faulted pivot must stop"
    # the other pivots hold their angle (setpoints frozen, still controlled)
    tr = np.degrees(truth["angle"])
    in_drop = (truth["t_s"] >= t0) & (truth["t_s"] < t1)
    before = tr[np.searchsorted(truth["t_s"], t0) - 1]
    for k in range(4):
        moved = np.abs(tr[in_drop, k] - before[k]).max()
        assert moved < 1.0, f"wheel {k + 1} moved {moved:.2f} deg during the dropout"
    # recovery: flag clear, drive back, estimate of the faulted wheel tracks truth again
    after = t >= t1 + 0.1
    assert after.any()
    assert np.all(np.abs(tel["drive"][after]) > 0.3), "drive did not resume after the dropout"
    k = d.wheel - 1
    ti = np.searchsorted(truth["t_s"], t[after])
    err = np.abs(np.degrees(tel["estimate"][after, k]) - tr[ti, k])
    assert err.max() < 1.0, f"wheel {d.wheel} estimate off by {err.max():.2f} deg after recovery"
    # report figures leave out the faulted second and the 0.5 s re-settle after it
    rate = rep["metrics"]["filter"]["samples_per_s"]
    left_out = round((d.duration_s + 0.5) * rate)
    assert math.isclose(_wheels(rep)[k]["samples"], _wheels(rep)[0]["samples"] - left_out,
                        abs_tol=2)

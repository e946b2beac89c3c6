"""The rig estimate fed in pieces (as the report worker gets it during a run) is the
estimate of the whole telemetry at once, bit for bit."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from pivotrig.sim.estimator import Estimator, KfConfig, estimate


def _telemetry(seed: int, n: int = 600) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.choice([0.02, 0.02, 0.02, 0.04], n))  # a dropped sample now and then
    truth = np.cumsum(rng.normal(0, 0.01, (n, 4)), axis=0)
    counts = np.round(512 - truth * 1024 / (1.5 * math.pi) + rng.normal(0, 2, (n, 4)))
    counts = np.clip(counts, 0, 1023).astype(np.int64)
    counts[rng.random((n, 4)) < 0.02] = 1023  # pot faults: the filter starts again
    counts[rng.random((n, 4)) < 0.03] += 60  # spikes: the gate rejects them
    return t, counts, rng.uniform(-1, 1, (n, 4))


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("with_steer", [True, False])
def test_fed_in_pieces_is_the_estimate_at_once(seed: int, with_steer: bool) -> None:
    t, counts, steer = _telemetry(seed)
    cfg = KfConfig(pot_ofs=(1.0, -2.0, 0.0, 3.0))
    whole, rejects = estimate(t, counts, steer if with_steer else None, cfg)
    assert rejects.sum() > 0 and np.isfinite(whole).any()  # the gate and faults are exercised
    est = Estimator(cfg)
    cuts = [0, 1, 2, 50, 51, 300, 599, 600]
    for lo, hi in itertools.pairwise(cuts):
        est.feed(t[lo:hi], counts[lo:hi], steer[lo:hi] if with_steer else None)
    pieces, rejects_p = est.result()
    assert est.n == 600
    assert np.array_equal(whole, pieces, equal_nan=True)
    assert rejects.tolist() == rejects_p.tolist()


def test_bad_shapes_are_named() -> None:
    est = Estimator(KfConfig())
    with pytest.raises(ValueError, match=r"pot_counts must be \(N, 4\) with N = len\(t_s\) = 2"):
        est.feed(np.zeros(2), np.zeros((3, 4)), None)
    with pytest.raises(ValueError, match="steer must be"):
        est.feed(np.zeros(2), np.zeros((2, 4)), np.zeros((2, 3)))
    assert est.result()[0].shape == (0, 4)

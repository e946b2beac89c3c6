"""The report worker's estimate stream: what a run feeds is used only if it is exactly
the run's telemetry, and then it is the estimate of that telemetry, bit for bit."""

from __future__ import annotations

import itertools
from array import array

import numpy as np

from pivotrig.io.record import RunRecord
from pivotrig.report import worker
from pivotrig.report.evaluate import estimator_arrays_for


def _record(n: int = 300) -> RunRecord:
    rng = np.random.default_rng(5)
    rec = RunRecord()
    for i in range(n):
        pots = tuple(int(v) for v in rng.integers(400, 600, 4))
        if i % 97 == 3:
            pots = (1023, *pots[1:])  # a pot fault now and then
        rec.add_telemetry(i * 20_000, (0.0,) * 4, (0.0,) * 4, pots,
                          tuple(float(v) for v in rng.uniform(-1, 1, 4)), (0.0,) * 4,
                          0, 1, 1, (0, 0, 0, 0), 1, 0)
    return rec


def _feed(sid: int, rec: RunRecord, cuts: list[int]) -> None:
    tel = rec.telemetry
    for lo, hi in itertools.pairwise(cuts):
        worker._estimate_feed(sid, tel.raw(0, lo, hi), tel.raw(3, lo, hi), tel.raw(4, lo, hi))


def test_a_stream_fed_with_the_telemetry_is_its_estimate() -> None:
    rec = _record()
    tel = rec.arrays()["telemetry"]
    params = {"KF_R": 2e-4, "POT2_OFS": 3.0}
    worker._estimate_begin(901, params, True)
    _feed(901, rec, [0, 1, 77, 200, 300])
    got = worker._streamed(901, params, True, tel)
    assert got is not None
    want = estimator_arrays_for(params, tel, True)
    assert np.array_equal(got[0], want["rig"], equal_nan=True)
    assert got[1].tolist() == want["rig_rejects"].tolist()
    assert 901 not in worker._STREAMS  # used once


def test_a_stream_that_saw_other_data_is_not_used() -> None:
    rec = _record()
    tel = rec.arrays()["telemetry"]
    worker._estimate_begin(902, {}, True)
    _feed(902, rec, [0, 100, 299])  # the last row is missing
    assert worker._streamed(902, {}, True, tel) is None
    worker._estimate_begin(903, {}, True)
    _feed(903, rec, [0, 300])
    assert worker._streamed(903, {"KF_R": 1e-3}, True, tel) is None  # other params
    worker._estimate_begin(904, {}, True)
    worker._estimate_feed(904, array("q", [0, 1]), array("q", [1, 2, 3]), array("d"))
    assert worker._STREAMS[904][4] is not None  # a bad feed is kept as the stream's error
    assert worker._streamed(904, {}, True, tel) is None
    assert worker._streamed(None, {}, True, tel) is None

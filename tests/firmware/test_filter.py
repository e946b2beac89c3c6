"""The pot filter's re-initialisation rule on the core (firmware/core/filter.h; the
innovation gate itself: tests/firmware/test_params.py, the filter's maths: tests/test_kalman.py
and firmware/tests/test_filter.c).

filter.h: a reading rejected by the gate more than FILTER_REJECT_RUN (10) times in a row
re-initialises the filter on that reading, so a real jump is not ignored for long. Each run
counts from zero: a second jump right after a re-initialisation is rejected 10 times again.
"""

from __future__ import annotations

import ctypes

from _core import counts_at

REJECT_RUN = 10  # FILTER_REJECT_RUN


def test_a_jump_is_taken_after_ten_rejects_and_so_is_the_next(core, host_so):
    host_so.host_filter_rejects.argtypes = [ctypes.c_int]
    host_so.host_filter_rejects.restype = ctypes.c_uint32
    core.reset()
    for _ in range(100):
        core.step(counts=[counts_at(0.0)] * 4)
    base = counts_at(0.0)
    for jump in (1, 2):  # +100 counts (~30 sigma of the settled filter), then +100 more
        level = base + 100 * jump
        before = host_so.host_filter_rejects(0)
        est = []
        for _ in range(REJECT_RUN + 1):
            est.append(core.step(counts=[level] * 4).estimate[0])
        rejected = host_so.host_filter_rejects(0) - before
        assert rejected == REJECT_RUN, f"jump {jump}: {rejected} readings rejected"
        # taken on the 11th: the estimate re-initialised on the reading (no step between
        # the first jump's re-initialisation and the second jump)
        assert abs(est[-2] - est[-1]) > 0.3, f"jump {jump}: no re-initialisation at reading 11"
    taken = core.step(counts=[base + 200] * 4).estimate[0]
    assert abs(est[-1] - taken) < 0.05, (est[-3:], taken)

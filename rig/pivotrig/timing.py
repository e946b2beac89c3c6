"""Where a run's wall time goes: named phases, summed per process.

``with phase("loop"): ...`` adds the block's wall time to the phase; :func:`count` keeps
a count beside them (the exchanges of a loop). With ``PIVOTRIG_PHASES=FILE`` in the
environment, the command line writes them to FILE as JSON when it ends (bench/rtf reads
it), together with ``t0_epoch_s``, the wall clock when this module was first imported
(start-up before it is the interpreter's and the entry point's). Nothing else reads
them: they are figures, never outputs.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager

T0_EPOCH_S = time.time()
_PHASES: dict[str, float] = {}
_COUNTS: dict[str, int] = {}


@contextmanager
def phase(name: str) -> Iterator[None]:
    t0 = time.perf_counter()
    try:
        yield
    finally:
        _PHASES[name] = _PHASES.get(name, 0.0) + time.perf_counter() - t0


def count(name: str, n: int) -> None:
    _COUNTS[name] = _COUNTS.get(name, 0) + n


def dump() -> None:
    """Write the phases to $PIVOTRIG_PHASES, if set."""
    path = os.environ.get("PIVOTRIG_PHASES")
    if not path:
        return
    with open(path, "w", encoding="utf-8") as f:
        json.dump({"t0_epoch_s": T0_EPOCH_S, "t_end_epoch_s": time.time(),
                   "phases_s": _PHASES, "counts": _COUNTS}, f, indent=1)

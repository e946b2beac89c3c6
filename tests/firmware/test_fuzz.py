"""libFuzzer (clang, ASan + UBSan) on the MAVLink input path and the CAN handler
(`make fuzz`): FUZZ_SECONDS each (default 30) from the committed corpus, in a scratch
corpus folder; any finding (a crash, a leak, a sanitizer report) fails and leaves its
input in build-fuzz/. One item per target, so that they shard with the rest."""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
FUZZ_BUILD = Path(os.environ.get("PIVOT_FUZZ_BUILD", REPO / "build-fuzz"))
TARGETS = ("mavlink", "can")

pytestmark = pytest.mark.fuzz


@pytest.mark.parametrize("target", TARGETS)
def test_fuzz(target: str, tmp_path: Path) -> None:
    seconds = int(os.environ.get("FUZZ_SECONDS", "30"))
    binary = FUZZ_BUILD / f"fuzz_{target}"
    if not binary.exists():
        pytest.fail(f"{binary} is missing: build it with `make fuzz-build`")
    corpus = REPO / "firmware" / "tests" / "fuzz" / f"corpus_{target}"
    log = FUZZ_BUILD / f"fuzz_{target}.log"
    with log.open("w") as out:
        proc = subprocess.run([str(binary), f"-max_total_time={seconds}",
                               "-print_final_stats=1", f"-artifact_prefix={FUZZ_BUILD}/",
                               str(tmp_path), str(corpus)],
                              stdout=out, stderr=subprocess.STDOUT, timeout=seconds + 300,
                              check=False)
    text = log.read_text(errors="replace")
    assert proc.returncode == 0, (f"fuzz_{target}: exit {proc.returncode}, log {log}:\n"
                                  + "\n".join(text.splitlines()[-40:]))
    runs = re.search(r"stat::number_of_executed_units:\s*(\d+)", text)
    assert runs and int(runs.group(1)) > 0, f"fuzz_{target} ran no input; log {log}"

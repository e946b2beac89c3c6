"""Parameters over MAVLink and power-safe storage (issue 5), against pivot-sitl.

- the full parameter protocol: PARAM_REQUEST_LIST, PARAM_REQUEST_READ by name and by
  index, PARAM_SET; a set out of bounds, NaN, not whole (for an integer param) or of an
  unknown name changes nothing, answers with the current value and a STATUSTEXT says why;
- storage: a set is saved before it is answered and survives a restart; empty or corrupt
  storage -> defaults, PIVOT_FLAG_PARAM_FAULT and a STATUSTEXT; MAV_CMD_PREFLIGHT_STORAGE
  reloads (param1 0) and saves (param1 1);
- MAVProxy (the PyPI ground station), driven through its stdin: fetch all, show, set;
  what it prints is what the firmware answered;
- SIGKILL at random points while saves are being written, 50 times (seeded): after each
  restart the table is exactly one of the states the sets went through, never a mix, and
  never older than the last answered set.
"""

from __future__ import annotations

import math
import queue
import random
import re
import shutil
import signal
import struct
import subprocess
import sys
import threading
import time
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from pivotrig.errors import LinkError
from pivotrig.io.mavlink import MavLink
from pivotrig.protocol import mav
from pivotrig.run.sitl import SitlProcess

pytestmark = pytest.mark.sitl

REPO = Path(__file__).resolve().parent.parent
PARAMS_H = REPO / "firmware" / "core" / "params.h"
FLAG_PARAM_FAULT = 1 << 12
SLOT_SIZE = 1024
MAGIC = b"PVPM"


def f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def param_table() -> list[dict[str, Any]]:
    """The PARAM_LIST of params.h: name, kind, min, max, default, in table order."""
    text = PARAMS_H.read_text()
    rows = re.findall(r'X\(\s*\w+,\s*"(\w+)",\s*(PARAM_\w+),\s*([-\d.e]+)f?,\s*([-\d.e]+)f?,'
                      r'\s*([-\d.e]+)f?\s*\)', text)
    assert rows, f"no PARAM_LIST rows found in {PARAMS_H}"
    return [{"name": n, "int": k == "PARAM_INT", "min": f32(float(lo)), "max": f32(float(hi)),
             "def": f32(float(d))} for n, k, lo, hi, d in rows]


TABLE = param_table()
NAMES = [p["name"] for p in TABLE]


class Gcs:
    """A minimal ground station on pymavlink: keeps every message it receives."""

    def __init__(self, url: str) -> None:
        self.link = MavLink(url)
        self.inbox: list[Any] = []
        self.link.heartbeat()

    def close(self) -> None:
        self.link.close()

    def pump(self, timeout: float = 0.05) -> None:
        self.inbox.extend(self.link.poll(timeout))

    def take(self, type_: str, timeout: float, cond=None) -> Any:
        end = time.monotonic() + timeout
        while True:
            for i, m in enumerate(self.inbox):
                if m.get_type() == type_ and (cond is None or cond(m)):
                    return self.inbox.pop(i)
            if time.monotonic() > end:
                return None
            self.pump(0.02)

    def texts(self) -> list[str]:
        self.pump(0.1)
        return [m.text for m in self.inbox if m.get_type() == "STATUSTEXT"]

    def fetch_all(self, timeout: float = 5.0) -> dict[str, Any]:
        self.inbox.clear()
        self.link.send(mav.MAVLink_param_request_list_message(1, 1))
        got: dict[int, Any] = {}
        end = time.monotonic() + timeout
        while time.monotonic() < end and (
                not got or len(got) < next(iter(got.values())).param_count):
            m = self.take("PARAM_VALUE", 0.2)
            if m is not None:
                assert m.param_index not in got, f"index {m.param_index} sent twice"
                got[m.param_index] = m
        assert got, "no PARAM_VALUE answers to PARAM_REQUEST_LIST"
        return {m.param_id: m for _, m in sorted(got.items())}

    def read(self, name: str | None = None, index: int = -1) -> Any:
        pid = (name or "").encode("ascii")
        self.link.send(mav.MAVLink_param_request_read_message(1, 1, pid, index))
        return self.take("PARAM_VALUE", 2.0,
                         cond=(lambda m: m.param_id == name) if name else
                         (lambda m: m.param_index == index))

    def set(self, name: str, value: float) -> Any:
        self.link.param_set(name, value)
        return self.take("PARAM_VALUE", 2.0, cond=lambda m: m.param_id == name)

    def command(self, cmd: int, *params: float) -> Any:
        self.link.command_long(cmd, *params)
        return self.take("COMMAND_ACK", 2.0, cond=lambda m: m.command == cmd)

    def status(self) -> Any:
        self.link.heartbeat()
        m = None
        for _ in range(3):  # the newest one, after the heartbeat above
            m = self.take("PIVOT_STATUS", 2.0) or m
        return m


@contextmanager
def firmware(binary: Path, params: Path | None, lockstep: bool = False) -> Iterator[Gcs]:
    with SitlProcess(binary=binary, lockstep=lockstep, params_file=params) as proc:
        gcs = Gcs(proc.mavlink_url)
        try:
            yield gcs
        finally:
            gcs.close()


# ---------------------------------------------------------------- protocol

def test_list_read_by_name_and_index_and_set(sitl_binary, tmp_path):
    with firmware(sitl_binary, tmp_path / "p.bin", lockstep=True) as gcs:
        allp = gcs.fetch_all()
        assert list(allp) == NAMES, "PARAM_REQUEST_LIST must list params.h's table in order"
        for i, p in enumerate(TABLE):
            m = allp[p["name"]]
            assert (m.param_index, m.param_count) == (i, len(TABLE))
            assert m.param_type == mav.MAV_PARAM_TYPE_REAL32
            assert m.param_value == p["def"], f"{p['name']}: {m.param_value} != default"
            assert len(p["name"]) <= 16
        for i, p in enumerate(TABLE):
            by_name, by_index = gcs.read(p["name"]), gcs.read(index=i)
            assert by_name is not None and by_index is not None, p["name"]
            assert (by_name.param_index, by_index.param_id) == (i, p["name"])
            assert by_name.param_value == by_index.param_value == p["def"]
        assert gcs.set("STEER_KP", 2.5).param_value == 2.5
        assert gcs.read("STEER_KP").param_value == 2.5
        assert gcs.set("DRV_ORIENT", 3).param_value == 3.0
        assert gcs.fetch_all()["STEER_KP"].param_value == 2.5


def _bad_values(p: dict[str, Any]) -> list[tuple[float, str]]:
    span = p["max"] - p["min"]
    out = [(p["max"] + max(span, 1.0), "out of range"), (p["min"] - max(span, 1.0), "out of range"),
           (math.nan, "not a finite number"), (math.inf, "not a finite number")]
    if p["int"]:
        out.append((p["min"] + 0.5, "whole number"))
    return out


def test_bad_sets_change_nothing_and_say_why(sitl_binary, tmp_path):
    path = tmp_path / "p.bin"
    with firmware(sitl_binary, path, lockstep=True) as gcs:
        assert gcs.set("STEER_KP", 2.5).param_value == 2.5
        stored = path.read_bytes()
        before = {n: m.param_value for n, m in gcs.fetch_all().items()}
        for p in TABLE:
            for value, why in _bad_values(p):
                gcs.inbox.clear()
                m = gcs.set(p["name"], value)
                assert m is not None, f"{p['name']} = {value}: no PARAM_VALUE answer"
                assert m.param_value == before[p["name"]], (
                    f"{p['name']} = {value}: answered {m.param_value}, must stay "
                    f"{before[p['name']]}")
                texts = gcs.texts()
                assert any(p["name"] in t and why in t for t in texts), (
                    f"{p['name']} = {value}: no STATUSTEXT saying '{why}': {texts}")
        gcs.inbox.clear()
        gcs.link.param_set("NO_SUCH_PARAM", 1.0)
        texts = gcs.texts()
        assert any("NO_SUCH_PARAM" in t and "unknown parameter" in t for t in texts), texts
        assert not [m for m in gcs.inbox if m.get_type() == "PARAM_VALUE"]
        assert {n: m.param_value for n, m in gcs.fetch_all().items()} == before
        assert path.read_bytes() == stored, "a rejected set must not write storage"


# ---------------------------------------------------------------- storage

def test_storage_survives_restart_reload_save_and_faults(sitl_binary, tmp_path, param_default):
    path = tmp_path / "p.bin"
    with firmware(sitl_binary, path) as gcs:  # real time: telemetry flows
        assert gcs.status().flags & FLAG_PARAM_FAULT, "empty storage must raise PARAM_FAULT"
        assert any("storage empty or corrupt" in t for t in gcs.texts()), gcs.texts()
        assert gcs.set("STEER_KP", 2.5).param_value == 2.5  # saved -> fault cleared
        assert not gcs.status().flags & FLAG_PARAM_FAULT
    with firmware(sitl_binary, path) as gcs:
        assert gcs.read("STEER_KP").param_value == 2.5
        assert not gcs.status().flags & FLAG_PARAM_FAULT
        # DO_SET_MODE changes DRV_MODE in RAM only; reload brings the stored one back
        assert gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 5, 0).result == mav.MAV_RESULT_ACCEPTED
        assert gcs.read("DRV_MODE").param_value == 5.0
        ack = gcs.command(mav.MAV_CMD_PREFLIGHT_STORAGE, 0)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        assert gcs.read("DRV_MODE").param_value == 1.0
        assert gcs.read("STEER_KP").param_value == 2.5
        # ...and param1 = 1 saves it
        gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 5, 0)
        assert gcs.command(mav.MAV_CMD_PREFLIGHT_STORAGE, 1).result == mav.MAV_RESULT_ACCEPTED
        gcs.inbox.clear()
        assert gcs.command(mav.MAV_CMD_PREFLIGHT_STORAGE, 3).result == mav.MAV_RESULT_DENIED
        assert any("PREFLIGHT_STORAGE" in t for t in gcs.texts())
    with firmware(sitl_binary, path) as gcs:
        assert gcs.read("DRV_MODE").param_value == 5.0
    # corrupt both slots' values: defaults, fault, the text
    raw = bytearray(path.read_bytes())
    for slot in range(2):
        raw[slot * SLOT_SIZE + 20 + 28] ^= 0x40
    path.write_bytes(bytes(raw))
    with firmware(sitl_binary, path) as gcs:
        assert gcs.status().flags & FLAG_PARAM_FAULT
        assert any("storage empty or corrupt, using defaults" in t for t in gcs.texts())
        assert gcs.read("STEER_KP").param_value == f32(param_default("STEER_KP"))
        assert gcs.read("DRV_MODE").param_value == 1.0
        # reload of a corrupt store fails and keeps RAM
        gcs.set("STEER_KP", 4.0)  # saved to slot 0 (seq 1); slot 1 stays corrupt
        assert gcs.command(mav.MAV_CMD_PREFLIGHT_STORAGE, 0).result == mav.MAV_RESULT_ACCEPTED
        assert gcs.read("STEER_KP").param_value == 4.0


# ---------------------------------------------------------------- MAVProxy

@contextmanager
def mavproxy(url: str, cwd: Path, modules: str = "param") -> Iterator[tuple[subprocess.Popen,
                                                                         queue.Queue]]:
    exe = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent)) or shutil.which(
        "mavproxy.py")
    if exe is None:
        pytest.fail("mavproxy.py not found: install the test extras (pip install -e .[test])")
    port = url.rsplit(":", 1)[1]
    proc = subprocess.Popen([sys.executable, exe, "--master", f"tcp:127.0.0.1:{port}",
                             "--no-state", f"--default-modules={modules}", "--mav20"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, cwd=cwd, bufsize=1)
    lines: queue.Queue = queue.Queue()

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.put(line.rstrip("\n"))

    th = threading.Thread(target=pump, daemon=True)
    th.start()
    try:
        yield proc, lines
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        th.join(timeout=2)


def _expect(lines: queue.Queue, pattern: str, seen: list[str], timeout: float = 20.0) -> re.Match:
    end = time.monotonic() + timeout
    rx = re.compile(pattern)
    while time.monotonic() < end:
        try:
            line = lines.get(timeout=0.1)
        except queue.Empty:
            continue
        seen.append(line)
        m = rx.search(line)
        if m:
            return m
    raise AssertionError(f"MAVProxy never printed /{pattern}/; it printed:\n" + "\n".join(seen))


def test_mavproxy_fetch_show_set(sitl_binary, tmp_path, param_default):
    path = tmp_path / "p.bin"
    seen: list[str] = []
    with SitlProcess(binary=sitl_binary, lockstep=False, params_file=path) as proc:
        with mavproxy(proc.mavlink_url, tmp_path) as (mp, lines):
            n = int(_expect(lines, r"Received (\d+) parameters", seen, 40.0)[1])
            assert n == len(TABLE)

            def say(cmd: str) -> None:
                assert mp.stdin is not None
                mp.stdin.write(cmd + "\n")
                mp.stdin.flush()

            say("param show STEER_KP")
            shown = float(_expect(lines, r"STEER_KP\s+([-\d.]+)", seen)[1])
            say("param set STEER_KP 2.5")
            time.sleep(1.0)  # MAVProxy updates its cache when the PARAM_VALUE answer comes
            say("param show STEER_KP")
            after = float(_expect(lines, r"STEER_KP\s+([-\d.]+)", seen)[1])
            say("param set STEER_KP 99")
            _expect(lines, r"STEER_KP.*out of range", seen)
            time.sleep(1.0)
            say("param show STEER_KP")
            kept = float(_expect(lines, r"STEER_KP\s+([-\d.]+)", seen)[1])
        # what MAVProxy printed is what the firmware answers to our own ground station
        gcs = Gcs(proc.mavlink_url)
        try:
            fw = gcs.read("STEER_KP").param_value
            listed = gcs.fetch_all()
        finally:
            gcs.close()
    assert shown == pytest.approx(param_default("STEER_KP"))
    assert after == pytest.approx(2.5) and kept == pytest.approx(2.5)
    assert fw == pytest.approx(after) and len(listed) == n
    with firmware(sitl_binary, path, lockstep=True) as gcs:  # MAVProxy's set was saved
        assert gcs.read("STEER_KP").param_value == 2.5


# ---------------------------------------------------------------- SIGKILL

TRACKED = ["STEER_KP", "STEER_KI", "STEER_KD", "ARC_LIM_DEG", "JOY_DEADBAND", "STALL_CMD"]


def _slot_states(raw: bytes) -> list[str]:
    """'valid', 'erased' or 'torn' per slot, parsing storage.h's layout independently."""
    out = []
    for s in range(2):
        b = raw[s * SLOT_SIZE:(s + 1) * SLOT_SIZE]
        if b == b"\xff" * SLOT_SIZE:
            out.append("erased")
            continue
        count = struct.unpack_from("<H", b, 6)[0]
        crc = struct.unpack_from("<I", b, 16)[0]
        ok = (b[:4] == MAGIC and count <= 64 and
              zlib.crc32(b[4:16] + b[20:20 + 4 * count]) == crc)
        out.append("valid" if ok else "torn")
    return out


def test_sigkill_during_writes_leaves_old_or_new_set(sitl_binary, tmp_path):
    rng = random.Random(5)
    path = tmp_path / "p.bin"
    bounds = {p["name"]: p for p in TABLE}
    # Known start: one answered set
    with firmware(sitl_binary, path, lockstep=True) as gcs:
        assert gcs.set("STEER_KP", 2.0).param_value == 2.0
        table = {n: m.param_value for n, m in gcs.fetch_all().items()}
    states = [table]  # states the table may legally be in at the next start
    min_state = 0  # ...at least this one (the last answered set)
    outcomes = {"last answered": 0, "unanswered but committed": 0}
    torn_after_kill = 0
    answered_total = 0
    rtts: list[float] = []
    for it in range(50):
        proc = SitlProcess(binary=sitl_binary, lockstep=True, params_file=path).start()
        try:
            gcs = Gcs(proc.mavlink_url)
            loaded = {n: m.param_value for n, m in gcs.fetch_all().items()}
            match = [j for j, s in enumerate(states) if j >= min_state and s == loaded]
            assert match, (
                f"iteration {it}: the table after the restart is none of the states the sets "
                f"went through (a mix or a loss).\nloaded: "
                f"{ {k: loaded[k] for k in TRACKED} }\nallowed (from the last answered): "
                + "\n".join(str({k: s[k] for k in TRACKED}) for s in states[min_state:]))
            outcomes["last answered" if match[-1] == min_state else
                     "unanswered but committed"] += 1
            # a burst of sets, each a different tracked param, then a kill mid-burst
            states = [loaded]
            sets = []
            for i in range(12):
                name = TRACKED[(it + i) % len(TRACKED)]
                p = bounds[name]
                v = f32(rng.uniform(p["min"], p["max"]))
                while v == states[-1][name]:
                    v = f32(rng.uniform(p["min"], p["max"]))
                states.append({**states[-1], name: v})
                sets.append((name, v))
            # the first n sets one by one as a ground station does (each answered, so each
            # must survive), then one more, killed at a random point of its save: the delay
            # is drawn over the measured round trip of a set (a save is most of it)
            n = rng.randrange(len(sets))
            answers: list[Any] = []
            for name, v in sets[:n]:
                t0 = time.monotonic()
                gcs.link.param_set(name, v)
                m = gcs.take("PARAM_VALUE", 2.0, cond=lambda m, name=name: m.param_id == name)
                assert m is not None and m.param_value == v, f"{name} = {v}: answer {m}"
                rtts.append(time.monotonic() - t0)
                answers.append(m)
            gcs.link.param_set(*sets[n])
            rtt = sorted(rtts)[len(rtts) // 2] if rtts else 0.01
            time.sleep(rng.uniform(0.0, 1.2 * rtt))
            proc.kill()  # SIGKILL: no handler, no flush
            # answers the firmware sent before it died are still in our socket
            answered = 0
            end = time.monotonic() + 1.0
            try:
                while time.monotonic() < end:
                    gcs.pump(0.05)
            except LinkError:  # connection closed by the dead process: all read
                pass
            for m in answers + gcs.inbox:
                if m.get_type() == "PARAM_VALUE" and answered < len(sets) and \
                        m.param_id == sets[answered][0] and m.param_value == sets[answered][1]:
                    answered += 1
            gcs.close()
            min_state = answered
            answered_total += answered
            if "torn" in _slot_states(path.read_bytes()) or "erased" in _slot_states(
                    path.read_bytes()):
                torn_after_kill += 1
        finally:
            proc.stop()
    # the last kill's outcome is checked too
    with firmware(sitl_binary, path, lockstep=True) as gcs:
        loaded = {n: m.param_value for n, m in gcs.fetch_all().items()}
        assert any(s == loaded for s in states[min_state:]), "last restart: a mix or a loss"
    print(f"\n50 SIGKILLs: restarts found {outcomes}; {answered_total} sets answered in all; "
          f"{torn_after_kill} kills left a slot erased or half-written; set round trip median "
          f"{1000 * sorted(rtts)[len(rtts) // 2]:.1f} ms")
    assert torn_after_kill >= 5, (
        f"only {torn_after_kill} of 50 kills landed inside a save: the test did not exercise "
        "interrupted writes")

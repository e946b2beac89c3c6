"""Replay a recorded session in lockstep, and compare a run with a baseline run.

``replay()`` runs a session (see session.py) through the same LockstepRun as a
scenario, with the session's own timing, and writes what ``pivotrig run`` writes
(bag/, report.json, report.png) plus report.html; with a baseline run folder it
compares the two bags topic by topic (``compare_runs``) and adds compare.json and
compare.png (both runs overlaid where they differ). The output folder is built in
a temporary folder next to it and moved into place only when complete.

Comparison, per topic and wheel: the baseline is held (zero-order) at the replay's
stamps over the common time span; the maximum deviation and its time, the first
time the deviation exceeds the tolerance, and the baseline (expected) and replay
(measured) values there. A topic whose time span differs from the baseline's by
more than one sample period is a regression too. /diagnostics differences are
listed but do not decide the verdict.
"""

from __future__ import annotations

import html
import json
import math
import os
import shutil
import struct
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import BagError, RigError
from .scenario import MODES, PlantConfig, Scenario

# topic: (field, unit, scale to the unit, default tolerance in that unit, labels)
COMPARED: dict[str, tuple[str, str, float, float, tuple[str, ...]]] = {
    "/pivot/setpoint": ("position", "deg", 180.0 / math.pi, 0.5, ("1", "2", "3", "4")),
    "/pivot/truth": ("position", "deg", 180.0 / math.pi, 0.5, ("1", "2", "3", "4")),
    "/pivot/estimate": ("position", "deg", 180.0 / math.pi, 0.5, ("1", "2", "3", "4")),
    "/drive/command": ("velocity", "", 1.0, 0.02, ("1", "2", "3", "4")),
    "/joy": ("axes", "", 1.0, 1e-3, ("x", "y", "r")),
    "/robot/odom": ("pose", "m|deg", 1.0, 0.05, ("x", "y", "yaw")),
}
ODOM_YAW_TOL_DEG = 2.0


@dataclass
class ReplayResult:
    out_dir: Path
    report: dict[str, Any]
    comparison: dict[str, Any] | None = None
    wall_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def regression(self) -> bool:
        return self.comparison is not None and not self.comparison["passed"]


# --------------------------------------------------------------------------- fast CDR reading


def _align(o: int, a: int) -> int:
    return 4 + ((o - 4 + a - 1) // a) * a


_U32 = struct.Struct("<I")


def _skip_header(raw: bytes) -> tuple[int, int]:
    """(t_us of header stamp, offset after the header)."""
    sec, nsec = struct.unpack_from("<iI", raw, 4)
    n = _U32.unpack_from(raw, 12)[0]
    return sec * 1_000_000 + nsec // 1000, 16 + n


def _f64_seq(raw: bytes, o: int) -> tuple[tuple[float, ...], int]:
    o = _align(o, 4)
    n = _U32.unpack_from(raw, o)[0]
    o += 4
    if not n:
        return (), o
    o = _align(o, 8)
    return struct.unpack_from(f"<{n}d", raw, o), o + 8 * n


def _skip_names(raw: bytes, o: int) -> int:
    """Past a CDR string sequence (JointState.name) starting at offset o."""
    o = _align(o, 4)
    count = _U32.unpack_from(raw, o)[0]
    o += 4
    for _ in range(count):
        o = _align(o, 4)
        o += 4 + _U32.unpack_from(raw, o)[0]
    return o


def _joint_state_offsets(raw: bytes) -> tuple[tuple[int, int], tuple[int, int]]:
    """((count, offset) of position, (count, offset) of velocity) in a CDR JointState."""
    _t, o = _skip_header(raw)
    o = _skip_names(raw, o)
    out = []
    for _ in range(2):
        o = _align(o, 4)
        n = _U32.unpack_from(raw, o)[0]
        o += 4
        if n:
            o = _align(o, 8)
        out.append((n, o))
        o += 8 * n
    return out[0], out[1]


def decode_joint_state(raw: bytes) -> tuple[int, tuple[float, ...], tuple[float, ...]]:
    """(t_us, position, velocity) of a CDR sensor_msgs/msg/JointState."""
    t, o = _skip_header(raw)
    o = _skip_names(raw, o)
    pos, o = _f64_seq(raw, o)
    vel, o = _f64_seq(raw, o)
    return t, pos, vel


def decode_joy(raw: bytes) -> tuple[int, tuple[float, ...]]:
    t, o = _skip_header(raw)
    o = _align(o, 4)
    n = _U32.unpack_from(raw, o)[0]
    return t, struct.unpack_from(f"<{n}f", raw, o + 4)


def decode_odometry(raw: bytes) -> tuple[int, tuple[float, float, float]]:
    t, o = _skip_header(raw)
    o = _align(o, 4)
    o += 4 + _U32.unpack_from(raw, o)[0]  # child_frame_id
    o = _align(o, 8)
    x, y, _z, qx, qy, qz, qw = struct.unpack_from("<7d", raw, o)
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return t, (x, y, math.degrees(yaw))


_MCAP_MAGIC = b"\x89MCAP0\r\n"


def _mcap_messages(bag_dir: Path) -> dict[str, list[tuple[int, bytes]]] | None:
    """{topic: [(log time ns, CDR bytes)] in log-time order} of a one-file mcap bag (plain, or zstd file
    compression as the rig's baselines are), read with struct alone; None for anything
    else (rosbags reads it then). BagError for a truncated or corrupt file."""
    files = [f for f in bag_dir.iterdir() if f.name != "metadata.yaml"]
    if len(files) != 1 or not files[0].name.endswith((".mcap", ".mcap.zstd")):
        return None
    data = files[0].read_bytes()
    try:
        if files[0].name.endswith(".zstd"):
            from backports import zstd  # rosbags' own dependency

            data = zstd.decompress(data)
    except Exception as e:
        raise BagError(f"{files[0]}: cannot decompress: {e}") from e
    if not data.startswith(_MCAP_MAGIC):
        raise BagError(f"{files[0]}: not an MCAP file")
    unpack = struct.unpack_from
    topics: dict[int, str] = {}
    msgs: dict[int, list[tuple[int, bytes]]] = {}
    footer = False

    def records(buf: bytes, o: int, end: int) -> None:
        nonlocal footer
        while o < end:
            if o + 9 > end:
                raise BagError(f"{files[0]}: truncated record at byte {o}")
            op, n = buf[o], unpack("<Q", buf, o + 1)[0]
            o += 9
            if o + n > end:
                raise BagError(f"{files[0]}: truncated (record at byte {o - 9} needs {n} "
                               f"bytes, {end - o} left)")
            if op == 0x05:
                ch, = unpack("<H", buf, o)
                t, = unpack("<Q", buf, o + 6)
                msgs.setdefault(ch, []).append((t, buf[o + 22:o + n]))
            elif op == 0x04:
                ch, = unpack("<H", buf, o)
                ln, = unpack("<I", buf, o + 4)
                topics[ch] = buf[o + 8:o + 8 + ln].decode()
            elif op == 0x06:
                ln, = unpack("<I", buf, o + 28)
                comp = buf[o + 32:o + 32 + ln].decode()
                q = o + 32 + ln
                rlen, = unpack("<Q", buf, q)
                chunk = buf[q + 8:q + 8 + rlen]
                if comp == "zstd":
                    from backports import zstd

                    chunk = zstd.decompress(chunk)
                elif comp == "lz4":
                    from lz4.frame import decompress

                    chunk = decompress(chunk)
                elif comp:
                    raise BagError(f"{files[0]}: unsupported chunk compression {comp!r}")
                records(chunk, 0, len(chunk))
            elif op == 0x02:
                footer = True
                return
            o += n

    try:
        records(data, len(_MCAP_MAGIC), len(data))
    except (struct.error, UnicodeDecodeError, IndexError) as e:
        raise BagError(f"{files[0]}: corrupt MCAP: {e}") from e
    if not footer:
        raise BagError(f"{files[0]}: truncated MCAP (no footer)")
    out: dict[str, list[tuple[int, bytes]]] = {}
    for ch, rows in msgs.items():
        out.setdefault(topics.get(ch, f"?{ch}"), []).extend(rows)
    for rows in out.values():
        rows.sort(key=lambda r: r[0])
    return out


@dataclass
class _Conn:
    topic: str
    msgtype: str
    msgcount: int


class _MetadataReader:
    """The connections of a rosbag2 bag from its metadata.yaml alone (the fast path:
    rosbags' Reader would decompress a zstd file to disk just to open it)."""

    def __init__(self, bag_dir: Path) -> None:
        self.bag_dir = bag_dir
        self.connections: list[_Conn] = []

    def open(self) -> None:
        import yaml

        try:
            meta = yaml.load((self.bag_dir / "metadata.yaml").read_text(encoding="utf-8"),
                             Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
            for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]:
                md = t["topic_metadata"]
                self.connections.append(_Conn(md["name"], md["type"], int(t["message_count"])))
        except Exception as e:
            raise BagError(f"{self.bag_dir / 'metadata.yaml'}: not rosbag2 metadata: {e}") from e

    def close(self) -> None:
        pass


_BULK = ("/pivot/setpoint", "/pivot/truth", "/pivot/estimate", "/drive/command")


def _bulk_joint_state(raws: list[bytes], fld: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(t_s, values) of same-layout JointState messages in one numpy pass (the rig writes
    every message of a topic with one layout); None when the layouts differ."""
    size = len(raws[0])
    if any(len(r) != size for r in raws):
        return None
    offsets = _joint_state_offsets(raws[0])
    n, off = offsets[0] if fld == "position" else offsets[1]
    if n != 4:
        return None
    buf = np.frombuffer(b"".join(raws), dtype=np.uint8).reshape(len(raws), size)
    if not (buf[:, 12:16] == buf[0, 12:16]).all():  # same frame_id length everywhere
        return None
    sec = buf[:, 4:8].copy().view("<i4").astype(np.int64).ravel()
    nsec = buf[:, 8:12].copy().view("<u4").astype(np.int64).ravel()
    values = buf[:, off:off + 32].copy().view("<f8").reshape(len(raws), 4)
    return (sec * 1_000_000 + nsec // 1000) * 1e-6, values


def read_run_topics(run_dir: str | Path) -> dict[str, Any]:
    """{topic: (t_s array, values (N, k) array)} of the compared topics of a run's bag,
    plus "/diagnostics": [(t_s, name, message)]. BagError names the bag and topic."""
    from rosbags.rosbag2 import Reader

    from .bag import TOPICS, TYPESTORE

    run_dir = Path(run_dir)
    bag_dir = run_dir / "bag" if (run_dir / "bag").is_dir() else run_dir
    if not (bag_dir / "metadata.yaml").exists():
        raise BagError(f"{run_dir}: not a run folder (no bag/metadata.yaml)")
    fast = _mcap_messages(bag_dir)
    try:
        reader: Any = _MetadataReader(bag_dir) if fast is not None else Reader(bag_dir)
        reader.open()
    except BagError:
        raise
    except Exception as e:
        raise BagError(f"{bag_dir}: cannot open bag: {e}") from e
    rows: dict[str, list[Any]] = {t: [] for t in (*COMPARED, "/diagnostics")}
    try:
        conns = []
        for c in reader.connections:
            if c.topic in rows:
                if c.msgtype != TOPICS[c.topic]:
                    raise BagError(f"{bag_dir}: topic {c.topic}: expected type "
                                   f"{TOPICS[c.topic]}, found {c.msgtype}")
                conns.append(c)
        by_topic = {c.topic: c for c in conns}
        if fast is not None:
            for c in conns:  # what the metadata lists must all be there
                got = len(fast.get(c.topic, ()))
                if got < c.msgcount:
                    raise BagError(f"{bag_dir}: topic {c.topic}: metadata lists {c.msgcount} "
                                   f"messages, read {got} (truncated bag?)")
            stream: Any = ((by_topic[t], t_ns, raw) for t, rs in fast.items()
                           if t in by_topic for t_ns, raw in rs)
        else:
            stream = reader.messages(connections=conns)
        topic = "?"
        raws: dict[str, list[bytes]] = {t: [] for t in rows}
        try:
            for conn, _t_ns, raw in stream:
                topic = conn.topic
                if topic in _BULK:
                    raws[topic].append(raw)
                elif topic == "/joy":
                    t, axes = decode_joy(raw)
                    rows[topic].append((t, axes[:3]))
                elif topic == "/robot/odom":
                    rows[topic].append(decode_odometry(raw))
                elif topic == "/diagnostics":
                    m = TYPESTORE.deserialize_cdr(raw, conn.msgtype)
                    t = m.header.stamp.sec * 1_000_000 + m.header.stamp.nanosec // 1000
                    for st in m.status:
                        rows[topic].append((t * 1e-6, st.name, st.message))
            for topic, rs in raws.items():
                if rs:
                    bulk = _bulk_joint_state(rs, COMPARED[topic][0])
                    if bulk is not None:
                        rows[topic] = bulk  # type: ignore[assignment]
                        continue
                for raw in rs:
                    t, pos, vel = decode_joint_state(raw)
                    rows[topic].append((t, pos if COMPARED[topic][0] == "position" else vel))
        except BagError:
            raise
        except Exception as e:
            raise BagError(f"{bag_dir}: topic {topic}: cannot decode messages (corrupt or "
                           f"truncated bag?): {e}") from e
    finally:
        reader.close()
    out: dict[str, Any] = {"/diagnostics": rows.pop("/diagnostics")}
    for topic, r in rows.items():
        if isinstance(r, tuple):
            out[topic] = r
            continue
        width = len(COMPARED[topic][4])
        if not r:
            out[topic] = (np.zeros(0), np.zeros((0, width)))
            continue
        t = np.array([x[0] for x in r], dtype=np.int64) * 1e-6
        try:
            v = np.array([x[1] for x in r], dtype=np.float64).reshape(len(r), width)
        except ValueError as e:
            raise BagError(f"{bag_dir}: topic {topic}: expected {width} values per message: "
                           f"{e}") from e
        out[topic] = (t, v)
    return out


# --------------------------------------------------------------------------- comparison


def _tolerances(overrides: dict[str, float] | None) -> dict[str, float]:
    tol = {t: spec[3] for t, spec in COMPARED.items()}
    for k, v in (overrides or {}).items():
        if k not in tol:
            raise RigError(f"tolerance for unknown topic {k!r}; expected one of "
                           f"{', '.join(tol)}")
        tol[k] = float(v)
    return tol


def compare_runs(baseline_dir: str | Path, run_dir: str | Path,
                 tolerances: dict[str, float] | None = None) -> dict[str, Any]:
    """Compare a run with a baseline run, topic by topic (see the module docstring)."""
    return _compare(read_run_topics(baseline_dir), read_run_topics(run_dir), tolerances,
                    baseline_dir, run_dir)


def _compare(base: dict[str, Any], new: dict[str, Any], tolerances: dict[str, float] | None,
             baseline_dir: str | Path, run_dir: str | Path) -> dict[str, Any]:
    tol = _tolerances(tolerances)
    topics: list[dict[str, Any]] = []
    failures: list[dict[str, Any]] = []
    for topic, (fld, unit, scale, _default, labels) in COMPARED.items():
        tb, vb = base[topic]
        tn, vn = new[topic]
        entry: dict[str, Any] = {"topic": topic, "field": fld, "tolerance": tol[topic],
                                 "unit": unit, "baseline_messages": len(tb),
                                 "replay_messages": len(tn), "channels": []}
        topics.append(entry)
        if not len(tb) and not len(tn):
            continue
        if not len(tb) or not len(tn):
            f = {"topic": topic, "channel": None, "t_s": 0.0,
                 "detail": f"{topic}: baseline has {len(tb)} messages, replay {len(tn)}"}
            failures.append(f)
            entry["span_mismatch"] = f["detail"]
            continue
        period = float(np.median(np.diff(tn))) if len(tn) > 1 else 0.0
        span_b, span_n = (float(tb[0]), float(tb[-1])), (float(tn[0]), float(tn[-1]))
        if abs(span_b[0] - span_n[0]) > period + 1e-9 or abs(span_b[1] - span_n[1]) > period + 1e-9:
            f = {"topic": topic, "channel": None, "t_s": min(span_b[1], span_n[1]),
                 "detail": f"{topic}: replay covers {span_n[0]:.3f}..{span_n[1]:.3f} s, "
                           f"baseline {span_b[0]:.3f}..{span_b[1]:.3f} s"}
            failures.append(f)
            entry["span_mismatch"] = f["detail"]
        sel = (tn >= tb[0]) & (tn <= tb[-1])
        t = tn[sel]
        idx = np.searchsorted(tb, t, side="right") - 1
        b = vb[idx] * scale
        m = vn[sel] * scale
        for k, label in enumerate(labels):
            limit = tol[topic]
            ch_unit = unit
            if topic == "/robot/odom":
                ch_unit = "deg" if label == "yaw" else "m"
                if label == "yaw":
                    limit = ODOM_YAW_TOL_DEG if tolerances is None or topic not in tolerances \
                        else tol[topic]
            d = m[:, k] - b[:, k]
            if topic == "/robot/odom" and label == "yaw":
                d = (d + 180.0) % 360.0 - 180.0
            ad = np.abs(d)
            ch: dict[str, Any] = {"channel": label, "unit": ch_unit, "tolerance": limit,
                                  "max_dev": 0.0, "t_max_s": None, "first_diverge_s": None}
            entry["channels"].append(ch)
            if not len(ad):
                continue
            i = int(np.argmax(ad))
            ch.update(max_dev=float(ad[i]), t_max_s=float(t[i]),
                      expected_at_max=float(b[i, k]), measured_at_max=float(m[i, k]))
            over = np.nonzero(ad > limit)[0]
            if len(over):
                j = int(over[0])
                ch.update(first_diverge_s=float(t[j]), expected=float(b[j, k]),
                          measured=float(m[j, k]))
                what = "wheel " + label if topic.startswith(("/pivot", "/drive")) else label
                u = f"{ch_unit}" if ch_unit != "deg" else "°"
                failures.append({
                    "topic": topic, "channel": label, "t_s": float(t[j]),
                    "expected": float(b[j, k]), "measured": float(m[j, k]),
                    "detail": (f"{what} {topic}: diverges at t={t[j]:.3f} s: expected "
                               f"(baseline) {b[j, k]:.3f}{u}, measured (replay) "
                               f"{m[j, k]:.3f}{u}, |Δ| {ad[j]:.3f}{u} > {limit:g}{u}; max |Δ| "
                               f"{ad[i]:.3f}{u} at t={t[i]:.3f} s")})
    failures.sort(key=lambda f: (f["t_s"], f["topic"]))
    diag = _diff_diagnostics(base["/diagnostics"], new["/diagnostics"])
    return {"baseline": str(baseline_dir), "run": str(run_dir), "passed": not failures,
            "verdict": "PASS" if not failures else "REGRESSION", "failures": failures,
            "topics": topics, "diagnostics": diag}


def _diff_diagnostics(base: list[tuple[float, str, str]], new: list[tuple[float, str, str]]
                      ) -> dict[str, Any]:
    """/diagnostics as (name, message) sequences: equal, or the first difference."""
    a = [(n, msg) for _t, n, msg in base if n != "pivot_firmware/command_ack"]
    b = [(n, msg) for _t, n, msg in new if n != "pivot_firmware/command_ack"]
    ta = [t for t, n, _ in base if n != "pivot_firmware/command_ack"]
    tb = [t for t, n, _ in new if n != "pivot_firmware/command_ack"]
    out: dict[str, Any] = {"baseline_statuses": len(a), "replay_statuses": len(b),
                           "equal": a == b}
    if a != b:
        i = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
        out["first_difference"] = {
            "index": i,
            "baseline": {"t_s": ta[i], "name": a[i][0], "message": a[i][1]} if i < len(a) else None,
            "replay": {"t_s": tb[i], "name": b[i][0], "message": b[i][1]} if i < len(b) else None,
        }
    return out


# --------------------------------------------------------------------------- plot and html


def plot_comparison(baseline_dir: str | Path | dict[str, Any], run_dir: str | Path | dict[str, Any],
                    cmp: dict[str, Any], path_png: str | Path) -> bool:
    """Both runs overlaid for each wheel that differs (setpoint, truth, drive), around the
    first divergence; False (no file) when nothing differs."""
    wheels: dict[str, float] = {}
    for f in cmp["failures"]:
        if f["channel"] in ("1", "2", "3", "4"):
            wheels.setdefault(f["channel"], f["t_s"])
    other = [f for f in cmp["failures"] if f["channel"] not in ("1", "2", "3", "4")]
    if not wheels and not other:
        return False
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    base = baseline_dir if isinstance(baseline_dir, dict) else read_run_topics(baseline_dir)
    new = run_dir if isinstance(run_dir, dict) else read_run_topics(run_dir)
    rows = sorted(wheels) or []
    n_rows = len(rows) + (1 if other or not rows else 0)
    fig = Figure(figsize=(12, 2.8 * n_rows + 0.6), dpi=80)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(n_rows, 2, left=0.06, right=0.98, bottom=0.06, top=0.92,
                            hspace=0.5, wspace=0.15)
    deg = 180.0 / math.pi

    def window(t0: float, tmax: float) -> tuple[float, float]:
        return max(0.0, t0 - 1.0), min(tmax, t0 + 4.0)

    for r, wheel in enumerate(rows):
        k = int(wheel) - 1
        t0 = wheels[wheel]
        tb_end = float(base["/pivot/truth"][0][-1]) if len(base["/pivot/truth"][0]) else t0 + 4
        lo, hi = window(t0, max(tb_end, t0 + 1.0))
        ax = fig.add_subplot(grid[r, 0])
        for topic, style in (("/pivot/truth", "-"), ("/pivot/setpoint", ":")):
            for runs, name, color in ((base, "baseline", "0.45"), (new, "replay", "C3")):
                t, v = runs[topic]
                s = (t >= lo) & (t <= hi)
                ax.plot(t[s], v[s, k] * deg, ls=style, color=color, lw=1.0,
                        label=f"{name} {topic.rsplit('/', 1)[1]}")
        ax.axvline(t0, color="k", lw=0.5, ls="--")
        ax.set_title(f"pivot {wheel}: first divergence t={t0:.3f} s", fontsize=9)
        ax.set_ylabel("angle (deg)")
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7, loc="best")
        ax = fig.add_subplot(grid[r, 1])
        for runs, name, color in ((base, "baseline", "0.45"), (new, "replay", "C3")):
            t, v = runs["/drive/command"]
            s = (t >= lo) & (t <= hi)
            ax.plot(t[s], v[s, k], color=color, lw=1.0, label=f"{name} drive {wheel}")
        ax.axvline(t0, color="k", lw=0.5, ls="--")
        ax.set_title(f"drive {wheel}", fontsize=9)
        ax.set_ylim(-1.1, 1.1)
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7, loc="best")
    if other or not rows:
        ax = fig.add_subplot(grid[n_rows - 1, 0])
        for runs, name, color in ((base, "baseline", "0.45"), (new, "replay", "C3")):
            t, v = runs["/robot/odom"]
            ax.plot(v[:, 0], v[:, 1], color=color, lw=1.0, label=name)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title("path (odom)", fontsize=9)
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7)
        ax = fig.add_subplot(grid[n_rows - 1, 1])
        for runs, name, color in ((base, "baseline", "0.45"), (new, "replay", "C3")):
            t, v = runs["/joy"]
            for j, axis in enumerate("xyr"):
                ax.plot(t, v[:, j], color=color, lw=0.8, ls=("-", "--", ":")[j],
                        label=f"{name} {axis}")
        ax.set_title("joystick (/joy)", fontsize=9)
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7, ncol=2)
    fig.suptitle(f"{cmp['verdict']}: replay (red) vs baseline (grey)")
    fig.savefig(path_png)
    return True


def write_html(out: Path, rep: dict[str, Any], cmp: dict[str, Any] | None,
               has_compare_png: bool) -> None:
    e = html.escape
    head = (f"<!doctype html><html><head><meta charset='utf-8'><title>"
            f"{e(str(rep.get('scenario', '')))}</title><style>body{{font-family:sans-serif;"
            "margin:1.5em}table{border-collapse:collapse}td,th{border:1px solid #bbb;"
            "padding:2px 6px;text-align:right}.bad{background:#fdd}.ok{background:#dfd}"
            "</style></head><body>")
    parts = [head]
    replay = rep.get("replay", {})
    parts.append(f"<h1>{e(str(rep.get('scenario', '')))}: replay of {e(str(replay.get('session', '')))}</h1>")
    parts.append(f"<p>session kind {e(str(replay.get('kind')))}, joystick map "
                 f"{e(str(replay.get('joy_map')))}, start mode {e(str(replay.get('start_mode')))}"
                 f"; expectations: {'PASS' if rep.get('passed') else 'FAIL'}</p><ul>")
    for x in rep.get("expectations", []):
        parts.append(f"<li class='{'ok' if x.get('passed') else 'bad'}'>{e(x.get('name', ''))}: "
                     f"{e(x.get('detail', ''))}</li>")
    parts.append("</ul>")
    if cmp is not None:
        parts.append(f"<h2 class='{'ok' if cmp['passed'] else 'bad'}'>Baseline "
                     f"{e(cmp['baseline'])}: {cmp['verdict']}</h2>")
        if cmp["failures"]:
            parts.append("<ol>" + "".join(f"<li>{e(f['detail'])}</li>" for f in cmp["failures"])
                         + "</ol>")
        if has_compare_png:
            parts.append("<p><img src='compare.png' alt='replay vs baseline'></p>")
        parts.append("<table><tr><th>topic</th><th>channel</th><th>max |Δ|</th><th>at t (s)</th>"
                     "<th>tolerance</th><th>first divergence (s)</th><th>expected</th>"
                     "<th>measured</th></tr>")
        for tp in cmp["topics"]:
            for ch in tp["channels"]:
                bad = ch["first_diverge_s"] is not None
                fmt = lambda v: "" if v is None else f"{v:.4g}"
                parts.append(
                    f"<tr class='{'bad' if bad else ''}'><td>{e(tp['topic'])}</td>"
                    f"<td>{e(ch['channel'])} {e(ch['unit'])}</td><td>{fmt(ch['max_dev'])}</td>"
                    f"<td>{fmt(ch['t_max_s'])}</td><td>{fmt(ch['tolerance'])}</td>"
                    f"<td>{fmt(ch['first_diverge_s'])}</td><td>{fmt(ch.get('expected'))}</td>"
                    f"<td>{fmt(ch.get('measured'))}</td></tr>")
        parts.append("</table>")
        d = cmp["diagnostics"]
        parts.append(f"<p>/diagnostics: {'equal' if d['equal'] else 'differ'} "
                     f"({d['baseline_statuses']} baseline, {d['replay_statuses']} replay)")
        if not d["equal"]:
            parts.append(f"; first difference: {e(json.dumps(d['first_difference']))}")
        parts.append("</p>")
    parts.append("<h2>This run</h2><p><img src='report.png' alt='run'></p>"
                 "<p>bag: <code>bag/</code>, metrics: <code>report.json</code></p></body></html>")
    (out / "report.html").write_text("".join(parts), encoding="utf-8")


# --------------------------------------------------------------------------- replay


def replay(session_path: str | Path, out_dir: str | Path, baseline: str | Path | None = None,
           mode: str | None = None, joy_map: str | None = None, topic: str = "/joy",
           binary: str | None = None, progress: bool = False,
           params: dict[str, float] | None = None,
           tolerances: dict[str, float] | None = None) -> ReplayResult:
    """Replay a session in lockstep into out_dir; compare with baseline when given.

    ``mode``: the start mode when the session records none (default crab). ``params``:
    firmware parameters set before the run on top of the session's (what-if runs, tests).
    """
    import time

    from . import report
    from .runner import FirmwareTarget, LockstepRun, gc_paused, write_outputs
    from .session import load_session

    wall0 = time.perf_counter()
    if mode is not None and mode not in MODES:
        raise RigError(f"--mode: expected one of {', '.join(MODES)}, got {mode!r}")
    if baseline is not None:
        bdir = Path(baseline)
        if not ((bdir / "bag" / "metadata.yaml").exists() or (bdir / "metadata.yaml").exists()):
            raise RigError(f"{bdir}: baseline is not a run folder (no bag/metadata.yaml)")
    tolerances = _tolerances(tolerances) if tolerances else None
    with gc_paused():  # reading the session, the run, its outputs, the comparison
        session = load_session(session_path, joy_map, topic)
        fw = session.firmware_config(mode)
        if params:
            fw = type(fw)(**{**fw.__dict__, "params": {**fw.params, **params}})
        plant = session.plant or PlantConfig()
        drive = session.drive_input()
        expect = session.expect if session.expect is not None else {"max_abs_angle_deg": 135.0}
        scn = Scenario(name=session.name, duration_s=session.duration_s, path=str(session.path),
                       firmware=fw, plant=plant, joystick=(), events=tuple(drive.events),
                       expect=expect, joy_hz=drive.joy_hz)
        target = FirmwareTarget(fw.rate_hz, binary=binary)
        result = LockstepRun(fw, plant, drive, target, progress=progress, label=scn.name).run()
        info = {"session": str(session.path), "kind": session.kind, "topic": session.topic,
                "joy_map": session.joy_map, "mode_option": mode, "start_mode": fw.mode,
                "joy_map_option": joy_map, "params": dict(params or {}),
                "joystick_messages": len(session.t_us), "mode_events": sum(
                    1 for ev in session.events if ev.kind == "mode")}
        result.record.metadata["scenario"] = {"name": scn.name, "path": scn.path, "expect": expect}
        result.record.metadata["replay"] = info

        out = Path(out_dir)
        out.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.replay-", dir=out.parent))
        try:
            stage = staging / "out"
            rep = write_outputs(stage, result, lambda arrays: report.evaluate(scn, arrays),
                                f"{scn.name} (replay)")
            rep["replay"] = info
            cmp = None
            has_png = False
            if baseline is not None:
                base_t, new_t = read_run_topics(baseline), read_run_topics(stage)
                cmp = _compare(base_t, new_t, tolerances, baseline, out)
                (stage / "compare.json").write_text(json.dumps(cmp, indent=2) + "\n")
                has_png = plot_comparison(base_t, new_t, cmp, stage / "compare.png")
                rep["baseline"] = {"dir": str(baseline), "verdict": cmp["verdict"],
                                   "failures": [f["detail"] for f in cmp["failures"]]}
            (stage / "report.json").write_text(json.dumps(rep, indent=2, default=_json) + "\n")
            write_html(stage, rep, cmp, has_png)
            if out.exists():
                shutil.rmtree(out)
            os.replace(stage, out)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    return ReplayResult(out, rep, cmp, time.perf_counter() - wall0)


def _json(o: Any) -> Any:
    if hasattr(o, "item"):
        return o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


# --------------------------------------------------------------------------- command line


def _tolerance_args(items: list[str] | None) -> dict[str, float] | None:
    out: dict[str, float] = {}
    for item in items or []:
        topic, _, value = item.partition("=")
        try:
            out[topic] = float(value)
        except ValueError:
            raise RigError(f"--tol: expected TOPIC=VALUE (e.g. /pivot/truth=1.0), got "
                           f"{item!r}") from None
    return out or None


def cmd_replay(args: Any) -> int:
    res = replay(args.session, args.out, baseline=args.baseline, mode=args.mode,
                 joy_map=args.joy_map, topic=args.topic, binary=args.firmware,
                 progress=not args.no_progress, tolerances=_tolerance_args(args.tol))
    rep, out = res.report, res.out_dir
    info = rep["replay"]
    print(f"{rep.get('scenario')}: replay of {info['session']} ({info['kind']}, "
          f"{info['joystick_messages']} joystick messages, {info['mode_events']} mode changes, "
          f"start mode {info['start_mode']}): expectations "
          f"{'PASS' if rep.get('passed') else 'FAIL'}")
    for e in rep.get("expectations", []):
        print(f"  {'ok  ' if e.get('passed') else 'FAIL'} {e.get('name')}: {e.get('detail', '')}")
    if res.comparison is not None:
        cmp = res.comparison
        print(f"  baseline {cmp['baseline']}: {cmp['verdict']}")
        for f in cmp["failures"][:12]:
            print(f"    {f['detail']}")
        if len(cmp["failures"]) > 12:
            print(f"    ... {len(cmp['failures']) - 12} more in compare.json")
    print(f"  bag:    {out / 'bag'}")
    print(f"  report: {out / 'report.html'}")
    if (out / "compare.png").exists():
        print(f"  plot:   {out / 'compare.png'}")
    else:
        print(f"  plot:   {out / 'report.png'}")
    print(f"  wall {res.wall_s:.2f} s")
    return 1 if res.regression else 0


def cmd_record(args: Any) -> int:
    """Real-time SITL + plant, with a recording proxy where the ground station connects."""
    import signal
    import sys
    import threading

    from .canbus import PivotTcpBus
    from .cli import announce_sched, rt_config, signing_key_arg
    from .live import firmware_view
    from .plant import Plant
    from .realtime import RealtimePlant
    from .scenario import FirmwareConfig, load_scenario
    from .session import TlogRecorder, load_session
    from .sitl import SitlProcess

    fw, plant_cfg = FirmwareConfig(), PlantConfig()
    if args.scenario:
        scn = load_scenario(args.scenario)
        fw, plant_cfg = scn.firmware, scn.plant
    lft = plant_cfg.lft if plant_cfg.lft is not None else fw.lft
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.record-", dir=out.parent))
    try:
        tlog = staging / "session.tlog"
        rt_cfg = rt_config(args)
        key = signing_key_arg(args.signing_key)
        with SitlProcess(binary=args.firmware, rate_hz=fw.rate_hz, lockstep=False,
                         params_file=args.params, rt=rt_cfg,
                         extra_args=["--signing-key", key.hex()] if key else None) as proc, \
                TlogRecorder(proc.mavlink_url, tlog, args.mavlink_port) as rec:
            bus = PivotTcpBus(channel=proc.can_channel)
            rt = RealtimePlant(Plant(plant_cfg, lft), bus, rt=rt_cfg)
            print(f"pivotrig record: ground station on tcp:127.0.0.1:{rec.port} "
                  f"(firmware {proc.mavlink_url}, real time, {fw.rate_hz} Hz)")
            print(f"  connect a ground station: mavproxy.py --master tcp:127.0.0.1:{rec.port}")
            print(f"  recording to {out / 'session.tlog'}; Ctrl-C stops")
            sys.stdout.flush()
            stop = threading.Event()

            def _stop(*_: object) -> None:
                stop.set()
                rt.stop()

            old = [signal.signal(signal.SIGINT, _stop), signal.signal(signal.SIGTERM, _stop)]
            try:
                with firmware_view(args, proc.mavlink_url, rt.plant, key, drive=False):
                    rt.run(duration_s=args.duration,
                           on_start=lambda got: announce_sched(got, proc, rt_cfg))
            finally:
                signal.signal(signal.SIGINT, old[0])
                signal.signal(signal.SIGTERM, old[1])
                bus.shutdown()
        session = load_session(tlog)  # an empty or unreadable recording is an error
        (staging / "session.json").write_text(json.dumps({
            "frames": rec.frames, "manual_control": rec.manual_control,
            "duration_s": session.duration_s, "start_mode": session.mode,
            "mode_events": len(session.events), "firmware": fw.__dict__ | {"params": fw.params},
        }, indent=2, default=str) + "\n")
        if out.exists():
            shutil.rmtree(out)
        os.replace(staging, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    print(f"recorded {rec.manual_control} MANUAL_CONTROL over {session.duration_s:.1f} s "
          f"({rec.frames['gcs']} frames from the ground station, {rec.frames['firmware']} "
          f"from the firmware)")
    print(f"  session: {out / 'session.tlog'}")
    print(f"  replay:  pivotrig replay {out / 'session.tlog'} --out DIR")
    return 0


def add_subcommands(sub: Any) -> None:
    """`pivotrig replay` and `pivotrig record` (cli.build_parser calls this)."""
    from .session import PRESETS

    p = sub.add_parser("replay", help="replay a recorded session in lockstep, optionally "
                       "against a baseline run")
    p.add_argument("session", help="rosbag2 folder (mcap/sqlite3), ROS 1 .bag, MAVLink .tlog, "
                   "or a rig run folder / its bag/")
    p.add_argument("--out", required=True, help="output folder (bag/, report.json, report.png, "
                   "report.html; with --baseline compare.json, compare.png)")
    p.add_argument("--baseline", help="baseline run folder to compare with (exit 1 on a "
                   "regression)")
    p.add_argument("--mode", choices=list(MODES), help="start mode when the session records "
                   "none (default crab)")
    p.add_argument("--joy-map", help=f"sensor_msgs/Joy layout: a preset ({', '.join(PRESETS)}; "
                   "default rig = axes [x, y, r]) or x=N,y=N,r=N[,invert=x+r][,btnN=MODE]")
    p.add_argument("--topic", default="/joy", help="sensor_msgs/Joy topic (default /joy)")
    p.add_argument("--tol", action="append", metavar="TOPIC=VALUE",
                   help="comparison tolerance of a topic (deg for pivots, m for odom), "
                   "repeatable; defaults: " + ", ".join(f"{t}={v[3]:g}" for t, v in
                                                         COMPARED.items()))
    p.add_argument("--firmware", help="pivot-sitl binary (default: build/bin/pivot-sitl)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    from .live import add_live_args

    add_live_args(p)
    p.set_defaults(func=cmd_replay)

    r = sub.add_parser("record", help="real-time SITL for a ground station, recording what "
                       "it sends as a session (DIR/session.tlog)")
    r.add_argument("--out", required=True, help="output folder (session.tlog, session.json)")
    r.add_argument("--mavlink-port", type=int, default=5760,
                   help="port the ground station connects to (default 5760; 0 = any free)")
    r.add_argument("--scenario", help="take firmware and plant settings from this scenario")
    r.add_argument("--params", help="parameter storage file")
    r.add_argument("--firmware", help="pivot-sitl binary")
    r.add_argument("--duration", type=float, help="stop after this many seconds")
    r.add_argument("--signing-key", help="MAVLink 2 signing key (64 hex digits or @FILE) the "
                   "firmware is started with: the ground station must sign")
    from .cli import add_rt_args

    add_rt_args(r)
    add_live_args(r, pace=False)
    r.set_defaults(func=cmd_record, live_view=True)  # view only: the recording is the GCS's

"""The one bag reader: any rosbag2 (or ROS 1) bag, with the checks written once.

:func:`open_topics` opens a bag and yields an :class:`OpenBag` for the wanted topics. A
one-file mcap bag (plain or zstd file compression, as the rig's baselines are) is read
with struct alone, a record (a chunk) at a time (:class:`_McapScan`, with its
connections from metadata.yaml); anything else through rosbags. Wherever it comes from,
the same checks run:

- the bag opens (BagError "PATH: cannot open bag: ...");
- a required topic is there (BagError "PATH: topic T missing (bag has: ...)");
- each wanted topic has the type the rig expects ("topic T: expected type X, found Y");
- every message decodes ("topic T: cannot decode messages (corrupt or truncated bag?)");
- as many messages are read as the metadata lists ("... (truncated bag?)").

On top: :func:`read_bag` (deserialised messages of any topic), :func:`read_run_topics`
(the compared topics of a run, as numpy arrays) and :func:`bag_custom_data`.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Container, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pivotrig.errors import BagError
from pivotrig.io.bag import COMPARED, TOPICS
from pivotrig.io.cdr import (
    TYPESTORE,
    decode_joint_state,
    decode_joy,
    decode_odometry,
    joint_state_offsets,
)

_MCAP_MAGIC = b"\x89MCAP0\r\n"


def _decompress(file: Path, comp: str, data: bytes) -> bytes:
    """An MCAP chunk (or the whole file) as stored -> its bytes."""
    if comp == "zstd":
        from backports import zstd  # rosbags' own dependency: only for a compressed bag

        return zstd.decompress(data)
    if comp == "lz4":
        from lz4.frame import decompress  # rosbags' own dependency: only for lz4 chunks

        return decompress(data)
    if comp:
        raise BagError(f"{file}: unsupported chunk compression {comp!r}")
    return data


_PIECE = 1 << 20  # a record longer than this is read a MiB at a time (bounded on corruption)


class _McapScan:
    """The records of an MCAP file, read one record (a chunk) at a time from the file, or
    through a streaming zstd decompressor for a ``.mcap.zstd``: channel topics, and message
    payloads in file order. Neither the file nor its decompressed bytes are held whole."""

    def __init__(self, file: Path) -> None:
        self.file = file
        self.topics: dict[int, str] = {}
        self.footer = False
        self._zstd = file.name.endswith(".zstd")

    def _read(self, f: Any, n: int) -> bytes:
        """Up to n bytes of f (fewer only at its end); a failing decompression as BagError."""
        try:
            if n <= _PIECE:
                return f.read(n)
            parts, got = [], 0
            while got < n:
                part = f.read(min(_PIECE, n - got))
                if not part:
                    break
                parts.append(part)
                got += len(part)
            return b"".join(parts)
        except Exception as e:
            if not self._zstd:
                raise
            raise BagError(f"{self.file}: cannot decompress: {e}") from e

    def messages(self) -> Iterator[tuple[int, int, bytes]]:
        """(channel, log time ns, CDR payload) of every message, in file order; BagError for
        a truncated or corrupt file (when the reading gets there)."""
        if self._zstd:
            from backports import zstd  # rosbags' own dependency: only for a compressed bag

            f: Any = zstd.open(self.file, "rb")
        else:
            f = open(self.file, "rb")  # noqa: SIM115 (closed below, the generator may pause)
        try:
            if self._read(f, len(_MCAP_MAGIC)) != _MCAP_MAGIC:
                raise BagError(f"{self.file}: not an MCAP file")
            o = len(_MCAP_MAGIC)
            try:
                while not self.footer:
                    head = self._read(f, 9)
                    if not head:
                        break
                    if len(head) < 9:
                        raise BagError(f"{self.file}: truncated record at byte {o}")
                    op, n = head[0], struct.unpack_from("<Q", head, 1)[0]
                    body = self._read(f, n)
                    if len(body) < n:
                        raise BagError(f"{self.file}: truncated (record at byte {o} needs {n} "
                                       f"bytes, {len(body)} left)")
                    o += 9 + n
                    yield from self._record(op, body, 0, n)  # a chunk's messages at once
            except (struct.error, UnicodeDecodeError, IndexError) as e:
                raise BagError(f"{self.file}: corrupt MCAP: {e}") from e
        finally:
            f.close()
        if not self.footer:
            raise BagError(f"{self.file}: truncated MCAP (no footer)")

    def _record(self, op: int, buf: bytes, o: int, n: int) -> list[tuple[int, int, bytes]]:
        """The messages of one record (several for a chunk); channels and the footer noted."""
        if op == 0x05:  # Message
            ch, = struct.unpack_from("<H", buf, o)
            t, = struct.unpack_from("<Q", buf, o + 6)
            return [(ch, t, buf[o + 22:o + n])]
        if op == 0x06:  # Chunk
            return self._chunk(buf, o)
        self._meta(op, buf, o)
        return []

    def _meta(self, op: int, buf: bytes, o: int) -> None:
        if op == 0x04:  # Channel
            ch, = struct.unpack_from("<H", buf, o)
            ln, = struct.unpack_from("<I", buf, o + 4)
            self.topics[ch] = buf[o + 8:o + 8 + ln].decode()
        elif op == 0x02:  # Footer
            self.footer = True

    def _chunk(self, buf: bytes, o: int) -> list[tuple[int, int, bytes]]:
        """The messages of a chunk: decompressed whole (a chunk is small), read in place."""
        unpack = struct.unpack_from
        ln, = unpack("<I", buf, o + 28)
        comp = buf[o + 32:o + 32 + ln].decode()
        q = o + 32 + ln
        rlen, = unpack("<Q", buf, q)
        try:
            chunk = _decompress(self.file, comp, buf[q + 8:q + 8 + rlen])
        except BagError:
            raise
        except Exception as e:
            raise BagError(f"{self.file}: corrupt MCAP: cannot decompress a {comp} chunk: "
                           f"{e}") from e
        out: list[tuple[int, int, bytes]] = []
        o, end = 0, len(chunk)
        while o < end and not self.footer:
            if o + 9 > end:
                raise BagError(f"{self.file}: truncated record at byte {o}")
            op, n = chunk[o], unpack("<Q", chunk, o + 1)[0]
            o += 9
            if o + n > end:
                raise BagError(f"{self.file}: truncated (record at byte {o - 9} needs {n} "
                               f"bytes, {end - o} left)")
            if op == 0x05:  # Message (inline: the per-message path)
                ch, = unpack("<H", chunk, o)
                t, = unpack("<Q", chunk, o + 6)
                out.append((ch, t, chunk[o + 22:o + n]))
            else:
                out += self._record(op, chunk, o, n)
            o += n
        self.footer = False  # a chunk holds no footer; only the file's own ends it
        return out

    def by_topic(self, wanted: Container[str]) -> dict[str, list[tuple[int, bytes]]]:
        """{topic: [(log time ns, CDR bytes)] in log-time order} of the wanted topics (and of
        channels defined only after their messages, as '?N' until then)."""
        msgs: dict[int, list[tuple[int, bytes]]] = {}
        topics = self.topics
        for ch, t, raw in self.messages():
            if ch not in topics or topics[ch] in wanted:
                msgs.setdefault(ch, []).append((t, raw))
        out: dict[str, list[tuple[int, bytes]]] = {}
        for ch, rows in msgs.items():
            out.setdefault(topics.get(ch, f"?{ch}"), []).extend(rows)
        for rows in out.values():
            rows.sort(key=lambda r: r[0])
        return out


def _mcap_file(bag_dir: Path) -> _McapScan | None:
    """The reader of a one-file mcap bag (plain, or zstd file compression as the rig's
    baselines are), read with struct alone; None for anything else (rosbags reads it)."""
    files = [f for f in bag_dir.iterdir() if f.name != "metadata.yaml"]
    if len(files) != 1 or not files[0].name.endswith((".mcap", ".mcap.zstd")):
        return None
    return _McapScan(files[0])


@dataclass
class _Conn:
    topic: str
    msgtype: str
    msgcount: int
    rank: int = 0  # unordered mcap stream: the channel's place by its first message


class _MetadataReader:
    """The connections of a rosbag2 bag from its metadata.yaml alone (the fast path:
    rosbags' Reader would decompress a zstd file to disk just to open it)."""

    def __init__(self, bag_dir: Path) -> None:
        self.bag_dir = bag_dir
        self.connections: list[_Conn] = []

    def open(self) -> None:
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


class OpenBag:
    """The wanted connections of an open bag and their raw messages."""

    def __init__(self, path: Path, reader: Any, conns: list[Any],
                 fast: _McapScan | None) -> None:
        self.path = path
        self.reader = reader
        self.conns = conns
        self._fast = fast

    def _stream(self, ordered: bool) -> Iterator[tuple[Any, int, bytes]]:
        if self._fast is None:
            yield from self.reader.messages(connections=self.conns)
            return
        by_topic = {c.topic: c for c in self.conns}
        if ordered:
            for topic, rows in self._fast.by_topic(by_topic).items():
                if topic in by_topic:
                    for t_ns, raw in rows:
                        yield by_topic[topic], t_ns, raw
            return
        yield from self._unordered(by_topic)

    def _unordered(self, by_topic: dict[str, Any]) -> Iterator[tuple[Any, int, bytes]]:
        """The mcap's messages of the wanted topics as they are read, each with its channel's
        connection; its rank, the channel's place by its first message, orders one topic's
        messages of one time as the ordered stream does. A message read before its channel
        record (and the rest of that channel) waits for the end, when every channel is known."""
        scan = self._fast
        assert scan is not None
        conns: dict[int, Any] = {}  # channel -> connection, _SKIP, or None: waits for the end
        early: dict[int, list[tuple[int, bytes]]] = {}
        for ch, t_ns, raw in scan.messages():
            conn = conns.get(ch, _UNSEEN)
            if conn is _UNSEEN:
                topic = scan.topics.get(ch)
                conn = conns[ch] = None if topic is None else _ranked(by_topic.get(topic),
                                                                      len(conns))
            if conn is None:
                early.setdefault(ch, []).append((t_ns, raw))
            elif conn is not _SKIP:
                yield conn, t_ns, raw
        rank = {ch: i for i, ch in enumerate(conns)}
        for ch, rows in early.items():
            conn = _ranked(by_topic.get(scan.topics.get(ch, f"?{ch}")), rank[ch])
            if conn is not _SKIP:
                for t_ns, raw in rows:
                    yield conn, t_ns, raw

    def messages(self, decode: Callable[[Any, bytes], Any], ordered: bool = True
                 ) -> Iterator[tuple[Any, int, Any]]:
        """(connection, t_ns, decode(connection, raw)) of the wanted topics; then the
        truncation check. Any decoding failure is a BagError naming the topic.

        ordered=False: a one-file mcap is decoded as it is read, a chunk at a time, in file
        order (each connection's ``rank`` orders a topic's messages of one time); the
        caller sorts by time. Otherwise each topic's messages come in log-time order."""
        topic = "?"
        read: dict[str, int] = {}
        try:
            for conn, t_ns, raw in self._stream(ordered):
                topic = conn.topic
                value = decode(conn, raw)
                read[topic] = read.get(topic, 0) + 1
                yield conn, t_ns, value
        except BagError:
            raise
        except Exception as e:
            raise BagError(f"{self.path}: topic {topic}: cannot decode messages (corrupt or "
                           f"truncated bag?): {e}") from e
        listed: dict[str, int] = {}
        for c in self.conns:
            listed[c.topic] = listed.get(c.topic, 0) + c.msgcount
        for name, count in listed.items():
            if read.get(name, 0) < count:
                raise BagError(f"{self.path}: topic {name}: metadata lists {count} messages, "
                               f"read {read.get(name, 0)} (truncated bag?)")

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        if self._fast is None and hasattr(self.reader, "deserialize"):
            return self.reader.deserialize(raw, msgtype)
        return TYPESTORE.deserialize_cdr(raw, msgtype)


_SKIP = object()  # a channel of an unwanted topic
_UNSEEN = object()  # a channel with no message read yet


def _ranked(conn: Any, rank: int) -> Any:
    return _SKIP if conn is None else replace(conn, rank=rank)


def _open_reader(path: Path, name: Path, fast_path: bool, any_reader: bool
                 ) -> tuple[Any, _McapScan | None]:
    from rosbags.highlevel import AnyReader  # rosbags' readers load only when a bag is read
    from rosbags.rosbag2 import Reader

    fast = _mcap_file(path) if fast_path and path.is_dir() else None
    try:
        if fast is not None:
            reader: Any = _MetadataReader(path)
        elif any_reader or not path.is_dir():
            reader = AnyReader([path], default_typestore=TYPESTORE)
        else:
            reader = Reader(path)  # raw CDR, decoded with struct
        reader.open()
    except BagError:
        raise
    except Exception as e:  # AnyReaderError for bad/truncated files, and whatever else
        raise BagError(f"{name}: cannot open bag: {e}") from e
    return reader, fast


def _present(conns: Iterable[Any]) -> str:
    return ", ".join(sorted({c.topic for c in conns})) or "no topics"


@contextmanager
def open_topics(path: Path, topics: Iterable[str] | None, types: Mapping[str, str] = TOPICS, *,
                required: bool = False, fast: bool = True, any_reader: bool = False,
                hint: Callable[[list[Any]], str] | None = None,
                name: Path | None = None) -> Iterator[OpenBag]:
    """The bag at path (a rosbag2 folder or a ROS 1 file), for topics (None: every topic).

    types: the expected type of a topic (checked for the wanted ones); required: each
    wanted topic must be there (hint(connections) adds to the message); fast: read a
    one-file mcap bag with struct; any_reader: otherwise rosbags' AnyReader (it
    deserialises with the bag's own types) instead of the rosbag2 Reader; name: the path
    errors name (default path).
    """
    name = name or path
    reader, raw = _open_reader(path, name, fast, any_reader)
    try:
        wanted = None if topics is None else list(topics)
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if required and wanted is not None:
            missing = [t for t in wanted if t not in {c.topic for c in conns}]
            if missing:
                raise BagError(f"{name}: topic {', '.join(missing)} missing (bag has: "
                               f"{_present(reader.connections)})"
                               f"{hint(list(reader.connections)) if hint else ''}")
        for c in conns:
            expected = types.get(c.topic)
            if expected and c.msgtype != expected:
                raise BagError(f"{name}: topic {c.topic}: expected type {expected}, "
                               f"found {c.msgtype}")
        yield OpenBag(name, reader, conns, raw)
    finally:
        reader.close()


def bag_custom_data(bag_dir: Path) -> dict[str, str]:
    """custom_data of a rosbag2 metadata.yaml ({} when absent or unreadable)."""
    try:
        meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text(encoding="utf-8"))
        data = meta["rosbag2_bagfile_information"].get("custom_data") or {}
        return {str(k): str(v) for k, v in data.items()}
    except Exception:  # unreadable metadata: no custom data
        return {}


# --------------------------------------------------------------------------- readers


def read_bag(path: str | Path, topics: Iterable[str] | None = None
             ) -> dict[str, list[tuple[int, Any]]]:
    """{topic: [(t_ns, message), ...]} of a rosbag2 bag (any storage rosbags reads).

    ``topics``: only these, each required (BagError if absent); default every topic.
    Raises BagError naming the file (and topic) for a missing, unreadable, corrupt or
    truncated bag, a rig topic of the wrong type, or a message that cannot be decoded.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    with open_topics(path, topics, required=True, fast=False, any_reader=True) as bag:
        out: dict[str, list[tuple[int, Any]]] = {c.topic: [] for c in bag.conns}
        for conn, t_ns, msg in bag.messages(lambda c, raw: bag.deserialize(raw, c.msgtype)):
            out[conn.topic].append((t_ns, msg))
        return out


_BULK = ("/pivot/setpoint", "/pivot/truth", "/pivot/estimate", "/drive/command")

def _bulk_joint_state(raws: list[bytes], fld: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(t_s, values) of same-layout JointState messages in one numpy pass (the rig writes
    every message of a topic with one layout); None when the layouts differ."""
    size = len(raws[0])
    if any(len(r) != size for r in raws):
        return None
    offsets = joint_state_offsets(raws[0])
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



def _decode_compared(conn: Any, raw: bytes) -> Any:
    """One message of a compared topic: raw bytes for the JointState topics (decoded in
    bulk afterwards), (t_us, values) for /joy and /robot/odom, statuses for /diagnostics."""
    topic = conn.topic
    if topic in _BULK:
        return raw
    if topic == "/joy":
        t, axes = decode_joy(raw)
        return t, axes[:3]
    if topic == "/robot/odom":
        return decode_odometry(raw)
    m = TYPESTORE.deserialize_cdr(raw, conn.msgtype)
    t = m.header.stamp.sec * 1_000_000 + m.header.stamp.nanosec // 1000
    return [(t * 1e-6, st.name, st.message) for st in m.status]


def _joint_state_rows(topic: str, raws: list[bytes]) -> Any:
    fld = COMPARED[topic][0]
    if raws:
        bulk = _bulk_joint_state(raws, fld)
        if bulk is not None:
            return bulk
    rows = []
    for raw in raws:
        t, pos, vel = decode_joint_state(raw)
        rows.append((t, pos if fld == "position" else vel))
    return rows


def _as_arrays(bag_dir: Path, topic: str, r: Any) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(r, tuple):
        return r
    width = len(COMPARED[topic][4])
    if not r:
        return np.zeros(0), np.zeros((0, width))
    t = np.array([x[0] for x in r], dtype=np.int64) * 1e-6
    try:
        v = np.array([x[1] for x in r], dtype=np.float64).reshape(len(r), width)
    except ValueError as e:
        raise BagError(f"{bag_dir}: topic {topic}: expected {width} values per message: "
                       f"{e}") from e
    return t, v


def read_run_topics(run_dir: str | Path) -> dict[str, Any]:
    """{topic: (t_s array, values (N, k) array)} of the compared topics of a run's bag,
    plus "/diagnostics": [(t_s, name, message)]. BagError names the bag and topic."""
    run_dir = Path(run_dir)
    bag_dir = run_dir / "bag" if (run_dir / "bag").is_dir() else run_dir
    if not (bag_dir / "metadata.yaml").exists():
        raise BagError(f"{run_dir}: not a run folder (no bag/metadata.yaml)")
    rows: dict[str, list[Any]] = {t: [] for t in (*COMPARED, "/diagnostics")}
    with open_topics(bag_dir, rows) as bag:
        for conn, _t_ns, value in bag.messages(_decode_compared):
            if conn.topic == "/diagnostics":
                rows[conn.topic].extend(value)
            else:
                rows[conn.topic].append(value)
        try:
            for topic in _BULK:
                rows[topic] = _joint_state_rows(topic, rows[topic])
        except Exception as e:
            raise BagError(f"{bag_dir}: topic {topic}: cannot decode messages (corrupt or "
                           f"truncated bag?): {e}") from e
    out: dict[str, Any] = {"/diagnostics": rows.pop("/diagnostics")}
    for topic, r in rows.items():
        out[topic] = _as_arrays(bag_dir, topic, r)
    return out

"""Session readers: rosbag2 (mcap, sqlite3), ROS 1, tlog, rig bags; joystick maps; bad input."""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from pivotrig.driver_model import Sample, drive_session, write_joy_bag, write_session_tlog
from pivotrig.errors import BagError, RigError
from pivotrig.io.bag import BagWriter
from pivotrig.io.cdr import TYPESTORE
from pivotrig.io.session import PRESETS, load_session, parse_joy_map, session_kind, write_tlog

T0_NS = 1_700_000_000 * 10**9

SAMPLES = [
    Sample(0, 0.0, 0.5, 0.0, "swerve"),  # a press at time zero = the start mode
    Sample(20_000, 0.25, 0.5, -0.5),
    Sample(40_000, -0.75, 0.0, 0.125),
    Sample(1_000_000, -0.75, 0.0, 0.125, "crab"),
    Sample(1_500_000, 0.0, -1.0, 0.0),
]


def _check(s, *, rig_axes: bool = True) -> None:
    assert list(s.t_us) == [0, 20_000, 40_000, 1_000_000, 1_500_000]
    assert s.axes[1] == pytest.approx((0.25, 0.5, -0.5))
    assert s.axes[2] == pytest.approx((-0.75, 0.0, 0.125))
    assert s.axes[4] == pytest.approx((0.0, -1.0, 0.0))
    assert s.duration_s == pytest.approx(1.5)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_rosbag2_xbox_layout_named_in_the_bag(tmp_path: Path, storage: str) -> None:
    write_joy_bag(tmp_path / "s", SAMPLES, layout="xbox", storage=storage, compress=False)
    s = load_session(tmp_path / "s")
    assert s.kind == "rosbag2" and s.joy_map.startswith("xbox")
    _check(s)
    assert s.mode == "swerve"  # A/Y button at time zero
    assert [(e.t_s, e.data["mode"]) for e in s.events] == [(1.0, "crab")]
    js = s.joystick()
    assert js.at(0.03) == s.axes[1]  # held until the next sample
    assert js.at(0.04) == s.axes[2]
    assert js.at(10.0) == s.axes[4]


def test_rosbag2_explicit_map_overrides_and_compressed(tmp_path: Path) -> None:
    write_joy_bag(tmp_path / "s", SAMPLES, layout="xbox", compress=True)
    # same layout spelled out: x = -axis 0, y = axis 1, r = axis 3
    s = load_session(tmp_path / "s", joy_map="x=0,y=1,r=3,invert=x,btn0=crab,btn3=swerve")
    _check(s)
    # read as the rig's own convention instead: x is then +axis 0 and r the LT trigger
    s = load_session(tmp_path / "s", joy_map="rig")
    assert s.axes[1] == pytest.approx((-0.25, 0.5, 1.0))


def test_rosbag2_rig_layout_default(tmp_path: Path) -> None:
    write_joy_bag(tmp_path / "s", SAMPLES, layout="rig", compress=False)
    s = load_session(tmp_path / "s")
    _check(s)
    assert s.mode is None and s.events == []  # the rig layout has no buttons here
    assert s.firmware_config("tank").mode == "tank"  # --mode when the session records none
    assert s.firmware_config(None).mode == "crab"


def test_ros1_bag(tmp_path: Path) -> None:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    Joy, Header, Time = (ts.types[n] for n in ("sensor_msgs/msg/Joy", "std_msgs/msg/Header",
                                                "builtin_interfaces/msg/Time"))
    import numpy as np

    path = tmp_path / "s.bag"
    with Writer(path) as w:
        conn = w.add_connection("/joy", "sensor_msgs/msg/Joy", typestore=ts)
        for s in SAMPLES:
            buttons = [0] * 11
            if s.press:
                buttons[{"crab": 0, "swerve": 3}[s.press]] = 1
            msg = Joy(header=Header(seq=0, stamp=Time(sec=0, nanosec=0), frame_id=""),
                      axes=np.array([-s.x, s.y, 1.0, s.r, 0, 0, 0, 0], dtype=np.float32),
                      buttons=np.array(buttons, dtype=np.int32))
            w.write(conn, T0_NS + s.t_us * 1000, ts.serialize_ros1(msg, conn.msgtype))
    assert session_kind(path) == "ros1"
    s = load_session(path, joy_map="xbox")
    _check(s)
    assert s.mode == "swerve" and [e.data["mode"] for e in s.events] == ["crab"]


def test_tlog_manual_control_and_set_mode(tmp_path: Path) -> None:
    path = tmp_path / "s.tlog"
    write_session_tlog(path, SAMPLES)
    s = load_session(path)
    assert s.kind == "tlog"
    assert list(s.t_us) == [0, 20_000, 40_000, 1_000_000, 1_500_000]
    assert s.axes[1] == (0.25, 0.5, -0.5)  # note-x = y/1000, note-y = x/1000, r = r/1000
    assert s.mode == "swerve" and [(e.t_s, e.data["mode"]) for e in s.events] == [
        (pytest.approx(1.0, abs=1e-3), "crab")]


def test_tlog_int16_max_is_absent_and_orientation(tmp_path: Path) -> None:
    from pivotrig.protocol import mav

    t = 1_700_000_000 * 10**6
    msgs = [(t, mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1.0, 5.0,
                                                 3.0, 0, 0, 0, 0)),
            (t + 10, mav.MAVLink_manual_control_message(1, 32767, 400, 0, 32767, 0)),
            (t + 50_010, mav.MAVLink_manual_control_message(1, 700, 32767, 0, -200, 0)),
            (t + 60_000, mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_DO_SET_MODE, 0,
                                                          1.0, 1.0, 2.0, 0, 0, 0, 0))]
    write_tlog(tmp_path / "o.tlog", msgs)
    s = load_session(tmp_path / "o.tlog")
    assert list(s.axes) == [(0.4, 0.0, 0.0), (0.0, 0.7, -0.2)]
    assert list(s.t_us) == [0, 50_000]
    assert (s.mode, s.orientation) == ("swerve", 3)
    assert [(e.kind, e.data.get("value")) for e in s.events] == [("orientation", 2),
                                                                  ("mode", 1)]
    assert s.firmware_config().orientation == 3


def test_rig_bag_own_stamps_and_mode(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "bag", topics=["/joy", "/pivot/setpoint"]) as b:
        b.set_custom_data("pivotrig.mode", "swerve")
        for t, x in ((0, 0.1), (20_000, 0.2), (40_000, 0.3)):
            b.write_joy(t + 100_000, (x, 0.5, 0.0))
            b.write_joint_state("/pivot/setpoint", t, ["pivot_1"], [0.0])
    assert session_kind(tmp_path) == "rig"  # the run folder
    s = load_session(tmp_path)
    assert list(s.t_us) == [100_000, 120_000, 140_000]  # the bag's own stamps, not shifted
    assert s.axes[2] == pytest.approx((0.3, 0.5, 0.0))
    assert s.mode == "swerve"


def test_joy_map_parsing() -> None:
    assert parse_joy_map(None) == PRESETS["rig"]
    m = parse_joy_map("x=0,y=1,r=3,invert=x")
    assert (m.x, m.y, m.r, m.invert) == (0, 1, 3, frozenset({"x"}))
    m = parse_joy_map("xbox,r=4,invert=x+r,btn7=tank")
    assert (m.r, m.invert, dict(m.buttons)[7]) == (4, frozenset({"x", "r"}), "tank")
    assert parse_joy_map("rig,r=none").r is None
    for bad, word in (("gamecube", "unknown preset"), ("x=a", "axis index"),
                      ("invert=z", "invert"), ("btn1=fly", "btn1"), ("q=1", "unknown key")):
        with pytest.raises(RigError, match=word):
            parse_joy_map(bad)


# --------------------------------------------------------------------------- bad input


def test_missing_topic_names_file_and_topic(tmp_path: Path) -> None:
    write_joy_bag(tmp_path / "s", SAMPLES, layout="rig", compress=False)
    with pytest.raises(BagError, match=r"s: topic /teleop/joy missing .*/joy"):
        load_session(tmp_path / "s", topic="/teleop/joy")


def test_wrong_message_type(tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    from pivotrig.io.cdr import encode_joint_state

    w = Writer(tmp_path / "s", version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    c = w.add_connection("/joy", "sensor_msgs/msg/JointState", typestore=TYPESTORE)
    w.write(c, 0, encode_joint_state(0, ["a"], [0.0]))
    w.close()
    with pytest.raises(BagError, match=r"topic /joy: expected type sensor_msgs/msg/Joy, found "
                                       r"sensor_msgs/msg/JointState"):
        load_session(tmp_path / "s")


def test_empty_session(tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    w = Writer(tmp_path / "s", version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    w.add_connection("/joy", "sensor_msgs/msg/Joy", typestore=TYPESTORE)
    w.close()
    with pytest.raises(BagError, match=r"s: topic /joy: empty session"):
        load_session(tmp_path / "s")
    (tmp_path / "e.tlog").write_bytes(b"")
    with pytest.raises(RigError, match=r"e.tlog: MANUAL_CONTROL: empty session"):
        load_session(tmp_path / "e.tlog")


def test_truncated_and_corrupt_bags(tmp_path: Path) -> None:
    write_joy_bag(tmp_path / "s", drive_session(5.0), layout="rig", compress=False)
    mcap = next((tmp_path / "s").glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match=str(tmp_path / "s")):
        load_session(tmp_path / "s")
    rnd = random.Random(1)
    mcap.write_bytes(data[:64] + bytes(rnd.randrange(256) for _ in range(len(data) - 64)))
    with pytest.raises(BagError, match=str(tmp_path / "s")):
        load_session(tmp_path / "s")
    (tmp_path / "junk.tlog").write_bytes(bytes(rnd.randrange(256) for _ in range(5000)))
    with pytest.raises(RigError, match="junk.tlog: MANUAL_CONTROL"):
        load_session(tmp_path / "junk.tlog")
    (tmp_path / "x.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 100)
    with pytest.raises(BagError, match="x.bag: cannot open bag"):
        load_session(tmp_path / "x.bag")


def test_too_few_axes_and_unknown_files(tmp_path: Path) -> None:
    write_joy_bag(tmp_path / "s", SAMPLES, layout="rig", compress=False)
    with pytest.raises(BagError, match=r"topic /joy: message 0 .* has 3 axes.*needs axis 3"):
        load_session(tmp_path / "s", joy_map="xbox")
    with pytest.raises(RigError, match="no such session"):
        load_session(tmp_path / "nope.tlog")
    (tmp_path / "notes.txt").write_text("hi")
    with pytest.raises(RigError, match="unknown session format"):
        load_session(tmp_path / "notes.txt")


# --------------------------------------------------------------------------- held compactly


@pytest.mark.parametrize("kind", ["mcap.zstd", "sqlite3", "tlog"])
def test_session_is_held_in_typed_arrays(tmp_path: Path, kind: str) -> None:
    """32 bytes a message (an int64 time, three float64 axes) and 8 for the drive input's
    jump times, whatever the session's format: no Python object per message or axis."""
    samples = drive_session(60.0)
    if kind == "tlog":
        path = tmp_path / "s.tlog"
        write_session_tlog(path, samples)
    else:
        path = tmp_path / "s"
        write_joy_bag(path, samples, layout="xbox", storage=kind.split(".")[0],
                      compress=kind.endswith("zstd"))
    s = load_session(path)
    n = len(samples)
    assert len(s.t_us) == len(s.axes) == n
    assert (s.t_us.typecode, s.axes.flat.typecode) == ("q", "d")
    assert s.t_us.itemsize * len(s.t_us) + s.axes.flat.itemsize * len(s.axes.flat) == 32 * n
    drive = s.drive_input()
    assert drive.jump_times_s.itemsize * len(drive.jump_times_s) == 8 * n
    assert list(drive.jump_times_s) == [t * 1e-6 for t in s.t_us]
    for i in (0, 1, n // 2, n - 1, -1):
        want = samples[i]
        assert s.t_us[i] == want.t_us
        assert s.axes[i] == pytest.approx((want.x, want.y, want.r), abs=1e-3)
        assert drive.at(want.t_us * 1e-6) == s.axes[i]
    with pytest.raises(IndexError):
        s.axes[n]


def test_mcap_is_read_a_chunk_at_a_time(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                        ) -> None:
    """Each message is decoded as its chunk is read (a test double counts the bytes read at
    each decode): the first one before the first MiB chunk is all there is, and no read is
    longer than a chunk record."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    from pivotrig.io import bag_read, session
    from pivotrig.io.cdr import encode_joy

    w = Writer(tmp_path / "s", version=9, storage_plugin=StoragePlugin.MCAP)
    w.set_compression(CompressionMode.FILE, CompressionFormat.ZSTD)
    w.open()
    conn = w.add_connection("/joy", "sensor_msgs/msg/Joy", typestore=TYPESTORE)
    for i in range(400):  # 8 kB a message: 3 MB, four chunks of 1 MiB
        t_ns = T0_NS + i * 20_000_000
        w.write(conn, t_ns, encode_joy(t_ns // 1000, [i / 400, 0.5, 0.0], [], "j" * 8000))
    w.close()
    reads: list[int] = []
    read, decode = bag_read._McapScan._read, session.decode_joy_buttons
    monkeypatch.setattr(bag_read._McapScan, "_read",
                        lambda self, f, n: reads.append(len(data := read(self, f, n))) or data)
    read_by: list[int] = []  # bytes read when each message is decoded
    monkeypatch.setattr(session, "decode_joy_buttons",
                        lambda raw: read_by.append(sum(reads)) or decode(raw))
    s = load_session(tmp_path / "s")
    assert len(read_by) == len(s.t_us) == 400 and s.axes[399][0] == pytest.approx(399 / 400)
    assert read_by[0] < (1 << 20) + 4096 < 3 * (1 << 20) < sum(reads)
    assert len(set(read_by)) >= 3  # decoded between the chunks' reads, not after them all
    assert max(reads) < (1 << 20) + 16_384  # a chunk (1 MiB and the last message) at most


def test_messages_out_of_time_order_are_sorted(tmp_path: Path) -> None:
    """A bag written out of time order reads as the ordered one: samples, start mode and
    presses (the buttons held are put in time order before their rising edges are found)."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    write_joy_bag(tmp_path / "a", SAMPLES, layout="xbox", compress=False)
    with Reader(tmp_path / "a") as r:
        rows = [(t, raw) for _c, t, raw in r.messages()]
    w = Writer(tmp_path / "b", version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    conn = w.add_connection("/joy", "sensor_msgs/msg/Joy", typestore=TYPESTORE)
    w.set_custom_data("pivotrig.joy_map", "xbox")
    for t, raw in [rows[3], rows[0], rows[4], rows[2], rows[1]]:
        w.write(conn, t, raw)
    w.close()
    a, b = load_session(tmp_path / "a"), load_session(tmp_path / "b")
    _check(b)
    assert list(b.t_us) == list(a.t_us) and list(b.axes) == list(a.axes)
    assert b.mode == a.mode == "swerve"
    assert [(e.t_s, e.data) for e in b.events] == [(e.t_s, e.data) for e in a.events] == [
        (1.0, {"mode": "crab", "value": 1})]


def test_tlog_reader_frees_pymavlink_as_it_returns(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """pymavlink's log connection (with its index of every message) is gone once the
    session is read, with the collector off as in a replay: nothing holds it in a cycle."""
    import gc
    import weakref

    from pymavlink import mavutil

    write_session_tlog(tmp_path / "s.tlog", SAMPLES)
    refs: list[weakref.ref] = []
    real = mavutil.mavlink_connection

    def connection(*args, **kwargs):
        conn = real(*args, **kwargs)
        refs.append(weakref.ref(conn))
        return conn

    monkeypatch.setattr(mavutil, "mavlink_connection", connection)
    gc.disable()
    try:
        s = load_session(tmp_path / "s.tlog")
        assert len(refs) == 1 and refs[0]() is None
    finally:
        gc.enable()
    assert len(s.t_us) == len(SAMPLES)

"""rosbag2 (mcap) output: the hand-written CDR encoder, round trips, and bad bags."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from pivotrig.errors import BagError
from pivotrig.io.bag import TOPICS, BagWriter, write_run
from pivotrig.io.bag_read import read_bag
from pivotrig.io.cdr import (
    DIAGNOSTIC_ARRAY,
    DRIVE_NAMES,
    JOINT_STATE,
    JOY,
    ODOMETRY,
    PIVOT_NAMES,
    TYPESTORE,
    encode_diagnostics,
    encode_joint_state,
    encode_joy,
    encode_odometry,
)
from pivotrig.io.record import RunRecord

T = TYPESTORE.types


def header(t_us: int, frame_id: str = "") -> object:
    sec, rest = divmod(t_us, 1_000_000)
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
        sec=sec, nanosec=rest * 1000), frame_id=frame_id)


def reference(msg: object, typename: str) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(msg, typename))


# --------------------------------------------------------------------------- CDR bytes


@pytest.mark.parametrize(("t_us", "axes", "buttons", "frame_id"), [
    (0, (), (), ""),
    (1_234_567, (0.5, -0.25, 1.0), (), ""),
    (5, (1.0,), (1, 2, 3), "abc"),  # odd-length string before the arrays
    (7, (0.1, 0.2), (4,), "ab"),
    (2_000_000_000_123, (0.0, 0.0, 0.0), (0, 1), "joystick"),
])
def test_joy_bytes_equal_rosbags(t_us: int, axes: tuple, buttons: tuple, frame_id: str) -> None:
    msg = T[JOY](header=header(t_us, frame_id), axes=np.array(axes, dtype=np.float32),
                 buttons=np.array(buttons, dtype=np.int32))
    assert encode_joy(t_us, axes, buttons, frame_id) == reference(msg, JOY)


@pytest.mark.parametrize(("names", "position", "velocity", "effort", "frame_id"), [
    ((), (), (), (), ""),
    (PIVOT_NAMES, (0.1, -0.2, 0.3, -2.356), (), (), ""),
    (DRIVE_NAMES, (), (1.0, -1.0, -0.5, 0.25), (), ""),
    (("a", "bb", "ccc"), (), (1.0, 2.0, 3.0), (), "x"),  # strings ending off 4-alignment
    (("a",), (1.0,), (2.0,), (3.0,), "xyz"),
    (("abcd", "e"), (), (), (1.5,), "f"),
])
def test_joint_state_bytes_equal_rosbags(names: tuple, position: tuple, velocity: tuple,
                                         effort: tuple, frame_id: str) -> None:
    msg = T[JOINT_STATE](header=header(987_654_321, frame_id), name=list(names),
                         position=np.array(position, dtype=np.float64),
                         velocity=np.array(velocity, dtype=np.float64),
                         effort=np.array(effort, dtype=np.float64))
    got = encode_joint_state(987_654_321, names, position, velocity, effort, frame_id)
    assert got == reference(msg, JOINT_STATE)


def odometry(t_us: int, x: float, y: float, yaw: float, vx: float, vy: float, wz: float,
             frame_id: str, child: str) -> object:
    v3, pt = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Point"]
    q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    pose = T["geometry_msgs/msg/PoseWithCovariance"](
        pose=T["geometry_msgs/msg/Pose"](position=pt(x=x, y=y, z=0.0), orientation=q),
        covariance=np.zeros(36))
    twist = T["geometry_msgs/msg/TwistWithCovariance"](
        twist=T["geometry_msgs/msg/Twist"](linear=v3(x=vx, y=vy, z=0.0),
                                           angular=v3(x=0.0, y=0.0, z=wz)),
        covariance=np.zeros(36))
    return T[ODOMETRY](header=header(t_us, frame_id), child_frame_id=child, pose=pose,
                       twist=twist)


@pytest.mark.parametrize(("frame_id", "child"), [("odom", "base_link"), ("", "x"),
                                                 ("od", "ab"), ("odo", "")])
def test_odometry_bytes_equal_rosbags(frame_id: str, child: str) -> None:
    args = (12_345, 1.5, -2.25, 0.7, 3.0, -0.5, 1.25)
    got = encode_odometry(*args, frame_id=frame_id, child_frame_id=child)
    assert got == reference(odometry(*args, frame_id, child), ODOMETRY)


@pytest.mark.parametrize(("t_us", "statuses", "hardware_id"), [
    (0, [], "pivot_firmware"),
    (1_500_000, [(1, "pivot_firmware/statustext", "pot 2 fault", {"severity": "4"})],
     "pivot_firmware"),
    (7, [(0, "a", "", {}), (2, "bb", "ccc", {"k": "v", "key2": "value 2"}),
         (3, "flags", "stall, arc", {"flags": 17})], "x"),  # strings ending off alignment
    (2_000_000_000_123, [(0, "ünï", "cödé", {"ä": "ß"})], ""),  # UTF-8, bytes not chars
])
def test_diagnostics_bytes_equal_rosbags(t_us: int, statuses: list, hardware_id: str) -> None:
    kv, status = T["diagnostic_msgs/msg/KeyValue"], T["diagnostic_msgs/msg/DiagnosticStatus"]
    msg = T[DIAGNOSTIC_ARRAY](header=header(t_us), status=[
        status(level=level, name=name, message=message, hardware_id=hardware_id,
               values=[kv(key=str(k), value=str(v)) for k, v in values.items()])
        for level, name, message, values in statuses])
    got = encode_diagnostics(t_us, statuses, hardware_id)
    assert got == reference(msg, DIAGNOSTIC_ARRAY)


def test_a_diagnostic_level_outside_a_byte_is_refused() -> None:
    with pytest.raises(ValueError):
        encode_diagnostics(0, [(256, "a", "b", {})])


# --------------------------------------------------------------------------- round trip


def test_round_trip_every_topic(tmp_path: Path) -> None:
    path = tmp_path / "bag"
    with BagWriter(path) as bag:
        bag.write_joy(20_000, (0.25, -0.5, 1.0))
        bag.write_joint_state("/pivot/setpoint", 20_000, PIVOT_NAMES, (0.1, 0.2, 0.3, 0.4))
        bag.write_joint_state("/drive/command", 20_000, DRIVE_NAMES, (), (0.5, -0.5, -0.5, 0.5))
        bag.write_odom(1_500_000, 1.0, 2.0, math.pi / 2, 0.5, 0.0, 0.1)
        bag.write_diagnostics(1_500_000, [(1, "pivot_firmware/statustext", "pot 2 fault",
                                           {"severity": "4"})])
    msgs = read_bag(path)
    assert set(msgs) == set(TOPICS)
    assert msgs["/pivot/estimate"] == [] and msgs["/pivot/truth"] == []  # opened, unused
    (t, joy), = msgs["/joy"]
    assert t == 20_000_000 and (joy.header.stamp.sec, joy.header.stamp.nanosec) == (0, 20_000_000)
    assert list(joy.axes) == [0.25, -0.5, 1.0] and len(joy.buttons) == 0
    (_, sp), = msgs["/pivot/setpoint"]
    assert sp.name == list(PIVOT_NAMES) and list(sp.position) == [0.1, 0.2, 0.3, 0.4]
    (_, dc), = msgs["/drive/command"]
    assert dc.name == list(DRIVE_NAMES) and list(dc.velocity) == [0.5, -0.5, -0.5, 0.5]
    assert len(dc.position) == 0
    (t, od), = msgs["/robot/odom"]
    assert t == 1_500_000_000 and od.header.stamp.sec == 1 and od.header.stamp.nanosec == 5e8
    assert (od.header.frame_id, od.child_frame_id) == ("odom", "base_link")
    q = od.pose.pose.orientation
    assert (q.z, q.w) == pytest.approx((math.sqrt(0.5), math.sqrt(0.5)))
    assert (od.twist.twist.linear.x, od.twist.twist.angular.z) == (0.5, 0.1)
    (_, diag), = msgs["/diagnostics"]
    status = diag.status[0]
    assert (status.level, status.name, status.message) == (1, "pivot_firmware/statustext",
                                                           "pot 2 fault")
    assert [(kv.key, kv.value) for kv in status.values] == [("severity", "4")]


def test_topic_subset_and_unopened_topic(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown topic"):
        BagWriter(tmp_path / "x", topics=["/nope"])
    with (BagWriter(tmp_path / "bag", topics=["/joy"]) as bag,
          pytest.raises(BagError, match=r"bag: topic /robot/odom not open in this bag")):
        bag.write_odom(0, 0, 0, 0, 0, 0, 0)
    assert list(read_bag(tmp_path / "bag")) == ["/joy"]


def test_existing_path_is_refused(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    with pytest.raises(BagError, match=rf"^{tmp_path / 'bag'}: cannot create bag"):
        BagWriter(tmp_path / "bag").open()


def test_bag_stays_readable_after_an_exception(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), BagWriter(tmp_path / "bag") as bag:
        bag.write_joy(0, (0.0, 1.0, 0.0))
        raise RuntimeError("firmware died")
    assert len(read_bag(tmp_path / "bag", ["/joy"])["/joy"]) == 1


def test_write_many_writes_the_file_write_raw_writes(tmp_path: Path) -> None:
    """The bulk path packs records itself: the .mcap and metadata.yaml it leaves are those of
    rosbags' own per-record writes, byte for byte, across chunk boundaries (> 1 MiB) and
    with messages out of time order."""
    msgs = []
    for n in range(12_000):
        t = n * 5000
        msgs.append((t, "/pivot/truth", encode_joint_state(t, PIVOT_NAMES, (1e-3 * n, 2, 3, 4))))
        if n % 4 == 0:
            msgs.append((t + 20_000, "/joy", encode_joy(t + 20_000, (0.1, 0.2, n / 1e4))))
    msgs.append((7, "/robot/odom", encode_odometry(7, 1, 2, 3, 4, 5, 6)))
    one, bulk = tmp_path / "one" / "bag", tmp_path / "bulk" / "bag"
    with BagWriter(one) as bag:
        bag.set_custom_data("k", "v")
        for t, topic, data in msgs:
            bag.write_raw(topic, t, data)
    with BagWriter(bulk) as bag:
        assert bag._mcap is not None, "the bulk path is not in use with this rosbags"
        bag.set_custom_data("k", "v")
        bag.write_many(iter(msgs[:5000]))
        bag.write_raw(*msgs[5000][1::-1], msgs[5000][2])  # the two paths mixed
        bag.write_many(iter(msgs[5001:]))
    mcap = (one / "bag.mcap").read_bytes()
    assert mcap.count(b"\x89MCAP0\r\n") == 2 and len(mcap) > 2**21  # several chunks
    assert (bulk / "bag.mcap").read_bytes() == mcap
    assert (bulk / "metadata.yaml").read_text() == (one / "metadata.yaml").read_text()
    assert len(read_bag(bulk)["/pivot/truth"]) == 12_000


def test_write_many_names_an_unopened_topic(tmp_path: Path) -> None:
    with (BagWriter(tmp_path / "bag", topics=["/joy"]) as bag,
          pytest.raises(BagError, match=r"bag: topic /robot/odom not open in this bag")):
        bag.write_many([(0, "/joy", encode_joy(0, (0, 0, 0))),
                        (0, "/robot/odom", encode_odometry(0, 0, 0, 0, 0, 0, 0))])


def make_record() -> RunRecord:
    rec = RunRecord({"rate_hz": 200})
    for n in range(200):  # 1 s at 200 Hz
        t = n * 5000
        rec.add_truth(t, [0.01 * n, 0, 0, 0], [2.0, 0, 0, 0])
        if n % 4 == 0:  # 50 Hz telemetry
            flags = 64 if 100 <= n < 120 else 0
            rec.add_telemetry(t, (0.5, 0, 0, 0), (0.01 * n, 0, 0, 0), (400, 512, 512, 512),
                              (0.2, 0, 0, 0), (0.1, -0.1, -0.1, 0.1), flags, 1, 1, (0, 0, 0, 0),
                              1, 0)
            rec.add_odom(t, 0.001 * n, 0.0, 0.0, 0.2, 0.0, 0.0)
        if n % 4 == 0:
            rec.add_joy(t, 0.0, 0.1, 0.0)
    rec.add_statustext(300_000, 4, "pivot 1 slow")
    rec.add_ack(0, 176, 0)
    return rec


def test_write_run_writes_every_table_in_time_order(tmp_path: Path) -> None:
    rec = make_record()
    write_run(tmp_path / "bag", rec, metadata={"scenario": "unit"})
    msgs = read_bag(tmp_path / "bag")
    assert {k: len(v) for k, v in msgs.items()} == {
        "/pivot/setpoint": 50, "/pivot/estimate": 50, "/drive/command": 50,
        "/pivot/truth": 50,  # decimated from 200 to the telemetry rate
        "/robot/odom": 50, "/joy": 50,
        "/diagnostics": 1 + 3 + 1,  # ack, flag changes 0 -> 64 -> 0, statustext
    }
    truth = msgs["/pivot/truth"]
    assert [t for t, _ in truth[:3]] == [0, 20_000_000, 40_000_000]
    assert truth[1][1].position[0] == pytest.approx(0.04)
    est = msgs["/pivot/estimate"][2][1]
    assert est.position[0] == pytest.approx(0.08) and est.header.stamp.nanosec == 40_000_000
    diag = [(t, m.status[0].name, m.status[0].message, m.status[0].level)
            for t, m in msgs["/diagnostics"]]
    assert diag == [
        (0, "pivot_firmware/flags", "none", 0),
        (0, "pivot_firmware/command_ack", "command 176 result 0", 0),
        (300_000_000, "pivot_firmware/statustext", "pivot 1 slow", 1),
        (500_000_000, "pivot_firmware/flags", "link_loss", 1),
        (600_000_000, "pivot_firmware/flags", "none", 0),
    ]
    meta = (tmp_path / "bag" / "metadata.yaml").read_text()
    assert "scenario: unit" in meta and "mcap" in meta


def test_write_run_of_an_empty_record(tmp_path: Path) -> None:
    write_run(tmp_path / "bag", RunRecord())
    assert all(not v for v in read_bag(tmp_path / "bag").values())


# --------------------------------------------------------------------------- bad bags


@pytest.fixture
def good_bag(tmp_path: Path) -> Path:
    path = tmp_path / "good"
    write_run(path, make_record())
    return path


def test_missing_bag(tmp_path: Path) -> None:
    with pytest.raises(BagError, match=rf"^{tmp_path / 'none'}: no such bag$"):
        read_bag(tmp_path / "none")


@pytest.mark.parametrize("keep", [0.0, 0.5, 0.99])
def test_truncated_bag_names_the_file(good_bag: Path, keep: float) -> None:
    mcap = good_bag / "good.mcap"
    data = mcap.read_bytes()
    mcap.write_bytes(data[:int(len(data) * keep)])
    with pytest.raises(BagError, match=rf"^{good_bag}: cannot open bag"):
        read_bag(good_bag)


def test_garbage_and_missing_metadata(good_bag: Path, tmp_path: Path) -> None:
    other = tmp_path / "other"
    shutil.copytree(good_bag, other)
    (other / "good.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 8)
    with pytest.raises(BagError, match=rf"^{other}: cannot open bag"):
        read_bag(other)
    (good_bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [\n")
    with pytest.raises(BagError, match=rf"^{good_bag}: cannot open bag"):
        read_bag(good_bag)


def test_required_topic_missing(good_bag: Path) -> None:
    with pytest.raises(BagError, match=r"good: topic /nope missing \(bag has: /diagnostics, "):
        read_bag(good_bag, ["/joy", "/nope"])
    assert list(read_bag(good_bag, ["/joy"])) == ["/joy"]


def test_wrong_message_type_names_topic(tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    path = tmp_path / "wrong"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/joy", JOINT_STATE, typestore=TYPESTORE)
        w.write(conn, 0, encode_joint_state(0, PIVOT_NAMES, (0.0,) * 4))
    with pytest.raises(BagError, match=rf"^{path}: topic /joy: expected type {JOY}, "
                                       rf"found {JOINT_STATE}$"):
        read_bag(path)


def test_corrupt_message_names_topic(tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    path = tmp_path / "corrupt"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/diagnostics", DIAGNOSTIC_ARRAY, typestore=TYPESTORE)
        w.write(conn, 0, b"\x00\x01\x00\x00\x01\x00\x00\x00\x00\x00\x00\x00\xff\xff\xff\x7f")
    with pytest.raises(BagError, match=rf"^{path}: topic /diagnostics: cannot decode"):
        read_bag(path)


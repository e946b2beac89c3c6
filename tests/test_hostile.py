"""Hostile input (issue 7): each malformed message is rejected or clamped as
documented, counted, and nothing else changes; MAVLink 2 signing keeps
unsigned clients from driving or changing params."""

from __future__ import annotations

import math
import time

import pytest

from pivotrig.io.can import encode_frame
from pivotrig.io.mavlink import MavLink
from pivotrig.protocol import mav
from pivotrig.run.stepper import Stepper

pytestmark = pytest.mark.sitl
KEY = bytes(range(32))


@pytest.fixture
def st(sitl_binary):
    with Stepper(binary=str(sitl_binary)) as s:
        s.tick(2)
        yield s


def _deg(rad: float) -> float:
    return math.degrees(rad)


def test_manual_control_out_of_range_and_absent_axes(st):
    before = st.counters().axis_clamped
    # MAVLink x (forward) 3000 -> clamped to 1000; y absent (INT16_MAX) -> 0; r -5000 -> clamped
    st.link.send(mav.MAVLink_manual_control_message(1, 3000, 32767, 0, -5000, 0))
    st.tick(40)
    s = st.status()
    assert st.counters().axis_clamped - before == 2
    assert [round(_deg(a), 3) for a in s.setpoint_rad] == [0.0] * 4, "y absent must mean 0"
    assert [round(d, 3) for d in s.drive_cmd] == [1.0, -1.0, -1.0, 1.0], "forward, clamped to 1"


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, 1e9])
def test_param_set_bad_values_change_nothing(st, value, param_default):
    before = st.counters().mav_rejected
    st.link.param_set("STEER_KP", value)
    st.tick()
    assert st.param("STEER_KP") == pytest.approx(param_default("STEER_KP"))
    assert st.counters().mav_rejected == before + 1
    texts = st.texts()
    why = "out of range" if math.isfinite(value) else "not a finite number"
    assert any("STEER_KP" in t and why in t for t in texts), texts


def test_param_set_unknown_name(st):
    st.link.param_set("NO_SUCH_PARAM", 1.0)
    st.tick()
    assert any("NO_SUCH_PARAM" in t and "unknown parameter" in t for t in st.texts())


@pytest.mark.parametrize("mode,orientation", [(9, 1), (0, 1), (1, 7), (1.5, 1), (math.nan, 1)])
def test_set_mode_unknown_values_denied(st, mode, orientation):
    before = st.counters().mav_rejected
    st.link.command_long(mav.MAV_CMD_DO_SET_MODE, 1.0, mode, orientation)
    st.tick()
    acks = [m for m in st.collect() if m.get_type() == "COMMAND_ACK"
            and m.command == mav.MAV_CMD_DO_SET_MODE]
    assert acks and acks[-1].result == mav.MAV_RESULT_DENIED
    s = st.status()
    assert (s.mode, s.orientation) == (1, 1), "nothing may change"
    assert st.counters().mav_rejected == before + 1


def test_can_frames_of_wrong_length_or_id_are_counted_and_ignored(st):
    st.pots = [400, 400, 400, 400]
    st.tick(200)  # the estimate settles on the new reading
    est = st.status().estimate_rad
    before = st.counters().can_bad_frame
    # wrong length POT_FEEDBACK, unknown id, and bytes that are no frame at all
    st.bus.send_many(encode_frame(0x110, bytes(6)) + encode_frame(0x555, bytes(8))
                     + b"\xa5\x10\x41\x00garbage")
    st.tick(1, send_pots=False)
    c = st.counters()
    assert c.can_bad_frame - before >= 3, c
    s = st.status()
    assert s.pot_counts == [400] * 4 or list(s.pot_counts) == [400] * 4
    assert s.estimate_rad == pytest.approx(est, abs=1e-3), "estimate moved on a bad frame"


def test_mavlink_bad_crc_is_counted(st):
    msg = mav.MAVLink_manual_control_message(1, 1000, 0, 0, 0, 0).pack(st.link.mav)
    bad = msg[:-1] + bytes([msg[-1] ^ 0xFF])
    st.link.write(bad)
    time.sleep(0.05)
    st.link.heartbeat()
    st.tick(2)
    assert st.counters().mav_bad_crc >= 1
    assert max(abs(d) for d in st.status().drive_cmd) == 0.0


def test_signing_unsigned_client_cannot_drive_or_set_params(sitl_binary, param_default):
    with Stepper(binary=str(sitl_binary), signing_key=KEY) as st:
        st.link.manual_control(0.0, 0.0, 0.0)
        st.tick(5)
        intruders = [MavLink(st.proc.mavlink_url),
                     MavLink(st.proc.mavlink_url, signing_key=bytes(32))]  # wrong key
        try:
            for i, other in enumerate(intruders):
                other.manual_control(-1.0, 0.0, 0.0)  # full left
                other.param_set("STEER_KP", 1.0 + i)
            # not lockstep-synchronised: wait (a bounded time) until the firmware has
            # read and ignored all four, so the checks below come after them
            deadline = time.monotonic() + 5.0
            while st.counters().mav_unsigned < 4 and time.monotonic() < deadline:
                time.sleep(0.02)
            assert st.counters().mav_unsigned >= 4
            st.tick(20)
            s = st.status()
            assert max(abs(_deg(a)) for a in s.setpoint_rad) < 0.01, "an unsigned client drove"
            assert st.param("STEER_KP") == pytest.approx(param_default("STEER_KP")), \
                "an unsigned client set a param"
            # the signed rig can do both
            st.link.manual_control(-1.0, 0.0, 0.0)
            st.link.param_set("STEER_KP", 2.0)
            st.tick(20)
            s = st.status()
            assert [round(_deg(a), 2) for a in s.setpoint_rad] == [90.0] * 4
            assert st.param("STEER_KP") == pytest.approx(2.0)
        finally:
            for o in intruders:
                o.close()


def test_signing_replayed_signed_messages_never_move_a_motor(sitl_binary):
    """A signed MANUAL_CONTROL recorded off the wire and sent again, later, on the same
    or another connection, is rejected (its timestamp is not newer than the stream's)
    and counted; drive and pivots keep what the live, signed stick says."""
    with Stepper(binary=str(sitl_binary), signing_key=KEY) as st:
        st.link.manual_control(0.0, 0.0, 0.0)
        st.tick(5)
        # forward at 0.8: recorded as the bytes the rig put on the wire. Its signature
        # ends in 0xFD, MAVLink 2's start of frame (a 1-in-256 chance that once made this
        # test hang): refused, the frame must still end there and not swallow the next
        # one, the tick's sync message (each pack signs with a later timestamp)
        fwd = mav.MAVLink_manual_control_message(1, 800, 0, 0, 0, 0)
        recorded = fwd.pack(st.link.mav)
        while recorded[-1] != 0xFD:
            recorded = fwd.pack(st.link.mav)
        st.link.mav.seq = (st.link.mav.seq + 1) % 256
        st.link.write(recorded)
        st.tick(20)
        assert [round(d, 2) for d in st.status().drive_cmd] == [0.8, -0.8, -0.8, 0.8]
        st.link.manual_control(0.0, 0.0, 0.0)
        st.tick(20)
        assert max(abs(d) for d in st.status().drive_cmd) == 0.0
        before = st.counters().mav_unsigned
        other = MavLink(st.proc.mavlink_url)
        try:
            other.write(recorded)  # a replay from another connection ...
            st.link.write(recorded)  # ... and on the rig's own
            deadline = time.monotonic() + 5.0
            while st.counters().mav_unsigned < before + 2 and time.monotonic() < deadline:
                time.sleep(0.02)
            assert st.counters().mav_unsigned == before + 2, "both replays counted"
            st.tick(20)
            s = st.status()
            assert max(abs(d) for d in s.drive_cmd) == 0.0, f"a replay drove: {s.drive_cmd}"
            assert max(abs(_deg(a)) for a in s.setpoint_rad) < 0.01
        finally:
            other.close()

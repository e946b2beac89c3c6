"""The rig's fast CAN codec and framing against their references: cantools for
the DBC, the framing spec of docs/internals.md (CRC-8/SMBUS check value)."""

from __future__ import annotations

import random

import pytest

from pivotrig.errors import RigError
from pivotrig.io.can import FrameDecoder, crc8, encode_frame
from pivotrig.protocol import codec, dbc

MESSAGES = ("SIM_TICK", "POT_FEEDBACK", "STEER_CMD", "DRIVE_CMD")


@pytest.mark.parametrize("name", MESSAGES)
def test_fast_codec_matches_cantools(name):
    db = dbc()
    msg = db.get_message_by_name(name)
    fast = codec(name)
    rng = random.Random(name)
    for _ in range(500):
        raws = []
        for s in msg.signals:
            lo, hi = ((-(1 << (s.length - 1)) + 1, (1 << (s.length - 1)) - 1) if s.is_signed
                      else (0, (1 << s.length) - 1))
            if s.maximum is not None and s.scale == 1:
                hi = min(hi, int(s.maximum))
            raws.append(rng.randint(lo, hi))
        data = fast.encode_raw(raws)
        assert len(data) == msg.length
        ref = db.decode_message(name, data, scaling=False)
        assert [ref[s.name] for s in msg.signals] == raws
        assert fast.decode_raw(data) == raws
        by_name = dict(zip(fast.names, raws, strict=True))
        assert data == db.encode_message(name, by_name, scaling=False,
                                         strict=False)


def test_scaled_values_round_trip():
    st = codec("STEER_CMD")
    data = st.encode([1.0, -1.0, 0.5, 2.0])  # 2.0 saturates into range
    scale = dbc().get_message_by_name("STEER_CMD").signals[2].scale
    assert st.decode_raw(data) == [32767, -32767, round(0.5 / scale), 32767]
    assert dbc().decode_message("STEER_CMD", data)["STEER_3"] == pytest.approx(0.5, abs=1e-4)


def test_wrong_length_is_an_error_naming_the_message():
    with pytest.raises(RigError, match=r"POT_FEEDBACK \(0x110\): 6 data bytes, the DBC says 8"):
        codec("POT_FEEDBACK").decode_raw(bytes(6))


def test_framing_round_trip_resync_and_crc():
    assert crc8(b"123456789") == 0xF4  # CRC-8/SMBUS check value, as firmware/core/pcf.c
    frames = [(0x110, bytes(range(8))), (0x100, b"\xa5" * 8), (0x7FF, b""), (0x121, b"\x01")]
    wire = b"".join(encode_frame(i, d) for i, d in frames)
    bad = bytearray(encode_frame(0x120, bytes(8)))
    bad[5] ^= 0x40  # corrupted payload: its CRC fails
    dec = FrameDecoder()
    got = []
    stream = b"\x00\x13" + bytes(bad) + wire
    for i in range(0, len(stream), 5):  # arrives in pieces
        got += dec.feed(stream[i:i + 5])
    assert got == frames
    assert dec.bad_frames >= 3
    with pytest.raises(ValueError):
        encode_frame(0x800, b"")
    with pytest.raises(ValueError):
        encode_frame(0x100, bytes(9))


def test_the_package_copy_of_the_dbc_is_the_source():
    """make gen copies protocol/pivot.dbc into the package (package data for a wheel);
    a stale copy would put other CAN ids on the wire than the firmware's."""
    from pivotrig.protocol import DBC_PATH, REPO_DIR

    assert DBC_PATH.read_bytes() == (REPO_DIR / "protocol" / "pivot.dbc").read_bytes()


def test_wire_constants_follow_the_sources():
    """Modes, steering laws and flags as pivot.xml numbers them; CAN ids as pivot.dbc."""
    import xml.etree.ElementTree as ET

    from pivotrig import protocol

    root = ET.parse(protocol.REPO_DIR / "protocol" / "pivot.xml").getroot()
    entries = {e.get("name"): int(e.get("value")) for e in root.iter("entry")}
    assert protocol.MODES == {"crab": 1, "snake": 2, "auto": 3, "tank": 4, "swerve": 5}
    assert all(entries[f"PIVOT_DRIVE_MODE_{k.upper()}"] == v for k, v in protocol.MODES.items())
    assert all(entries[f"PIVOT_STEERING_{k.upper()}"] == v
               for k, v in protocol.STEERING.items())
    assert protocol.FLAGS and all(entries[f"PIVOT_FLAG_{k.upper()}"] == v
                                  for k, v in protocol.FLAGS.items())
    assert len(protocol.FLAGS) == sum(1 for n in entries if n.startswith("PIVOT_FLAG_"))
    ids = {m.name: m.frame_id for m in dbc().messages}
    got = (protocol.POT_ID, protocol.TICK_ID, protocol.STEER_ID, protocol.DRIVE_ID)
    assert got == (ids["POT_FEEDBACK"], ids["SIM_TICK"], ids["STEER_CMD"], ids["DRIVE_CMD"])
    with pytest.raises(AttributeError):
        _ = protocol.NO_SUCH_ID


def test_the_layout_cache_is_the_dbc_and_a_stale_one_is_ignored(tmp_path, monkeypatch):
    """`make gen` caches the codecs' layouts (a run then needs no cantools); the cache
    says what cantools reads from the DBC, and one written for another DBC is not used."""
    import json

    from pivotrig import protocol

    doc = json.loads(protocol.LAYOUTS_PATH.read_text())
    assert doc["messages"] == protocol._layouts_from_dbc()
    stale = tmp_path / "pivot_can.json"
    doc["dbc_sha256"] = "0" * 64
    doc["messages"]["STEER_CMD"]["frame_id"] = 0x7FF
    stale.write_text(json.dumps(doc))
    monkeypatch.setattr(protocol, "LAYOUTS_PATH", stale)
    protocol._can_layouts.cache_clear()
    try:
        assert protocol._can_layouts()["STEER_CMD"].frame_id == dbc().get_message_by_name(
            "STEER_CMD").frame_id
    finally:
        protocol._can_layouts.cache_clear()

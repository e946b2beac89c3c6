"""The rig's link faults (run/link_faults.py): what crosses CAN and MAVLink, no firmware."""

from __future__ import annotations

from pivotrig.protocol import codec, mav
from pivotrig.run.link_faults import LinkFaults, pot_payload_in_range

POTS = codec("POT_FEEDBACK").encode_raw((512, 512, 512, 512))
US = 5000  # one tick


def test_bus_off_stops_both_ways_then_frames_flow_again():
    lf = LinkFaults(0)
    lf.add("can_bus_off", 10_000, 20_000, {})
    assert lf.pot_frames(5_000, POTS) == [POTS]
    assert lf.pot_frames(10_000, POTS) == []
    assert lf.commands(15_000, b"s", b"d") == (None, None)
    assert lf.pot_frames(20_000, POTS) == [POTS]
    assert lf.commands(20_000, b"s", b"d") == (b"s", b"d")
    assert lf.stats["can_frames_lost"] == 3  # one pot frame, two command frames


def test_loss_pct_drops_about_pct_and_is_seeded():
    def lost(seed: int) -> list[bool]:
        lf = LinkFaults(seed)
        lf.add("can_loss_pct", 0, 1 << 62, {"pct": 20.0})
        return [not lf.pot_frames(n * US, POTS) for n in range(2000)]

    a = lost(3)
    assert a == lost(3) and a != lost(4)
    assert 300 < sum(a) < 500  # 20 % of 2000


def test_corrupt_flips_bits_and_counts_frames_out_of_the_dbc_range():
    lf = LinkFaults(0)
    lf.add("can_corrupt", 0, 1 << 62, {"bits": 2, "pct": 100.0})
    out, bad = [], 0
    for n in range(500):
        (got,) = lf.pot_frames(n * US, POTS)
        assert len(got) == 8 and got != POTS
        flipped = sum((a ^ b).bit_count() for a, b in zip(got, POTS, strict=True))
        assert flipped == 2
        bad += not pot_payload_in_range(got)
        out.append(got)
    assert lf.stats["can_frames_corrupted"] == 500
    assert lf.stats["can_frames_out_of_range"] == bad
    # 2 of 64 bits, 24 of them (bits 10..15 of each signal) leave the range: ~66 %
    assert 250 < bad < 400


def test_latency_delivers_late_in_order_and_jitter_is_bounded():
    lf = LinkFaults(0)
    lf.add("can_latency", 0, 1 << 62, {"ms": 10.0, "jitter_ms": 0.0})
    frames = [codec("POT_FEEDBACK").encode_raw((n, 0, 0, 0)) for n in range(10)]
    got = [lf.pot_frames(n * US, frames[n]) for n in range(10)]
    assert got[:2] == [[], []]
    assert got[2:] == [[f] for f in frames[:8]]  # two ticks (10 ms) late
    lf = LinkFaults(0)
    lf.add("can_latency", 0, 1 << 62, {"ms": 5.0, "jitter_ms": 10.0})
    seen = []
    for n in range(400):
        seen += [(n, d) for d in lf.pot_frames(n * US, n.to_bytes(2, "little") + bytes(6))]
    lags = [n - int.from_bytes(d[:2], "little") for n, d in seen]
    assert min(lags) >= 1 and max(lags) <= 3  # 5..15 ms at 5 ms ticks


def _manual_control(link_mav, x: int) -> bytes:
    return mav.MAVLink_manual_control_message(1, x, 0, 0, 0, 0).pack(link_mav)


def test_mavlink_duplicate_and_reorder_and_the_seq_on_the_wire():
    m = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    lf = LinkFaults(0)
    lf.add("mavlink_duplicate", 0, 1 << 62, {"pct": 100.0})
    a = _manual_control(m, 1)
    assert lf.outgoing(a) == [a, a]
    hb = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(m)
    assert lf.outgoing(hb) == [hb]  # only the joystick stream
    lf = LinkFaults(0)
    lf.add("mavlink_reorder", 0, 1 << 62, {"pct": 100.0})
    m.seq = 10
    b, c = _manual_control(m, 2), _manual_control(m, 3)
    assert lf.outgoing(b) == []  # held back
    assert lf.wire_seq(10) == 10  # nothing sent yet: the link's own
    assert lf.outgoing(c) == [c, b]  # the newer one overtakes it
    assert lf.wire_seq(11) == 10  # SIM_TICK must carry the last seq on the wire
    assert lf.stats["mav_reordered"] == 1


def test_mavlink_latency_sends_the_stick_of_ms_ago():
    lf = LinkFaults(0)
    lf.add("mavlink_latency", 1_000_000, 2_000_000, {"ms": 100.0})
    assert lf.joy_time_us(900_000) == 900_000
    assert lf.joy_time_us(1_050_000) == 950_000
    assert lf.joy_time_us(2_000_000) == 2_000_000

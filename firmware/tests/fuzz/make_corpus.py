#!/usr/bin/env python3
"""Seed corpora for the fuzz targets: valid messages and frames the firmware
handles (run from the repo: .venv/bin/python firmware/tests/fuzz/make_corpus.py)."""

import math
from pathlib import Path

from pivotrig.canbus import encode_frame
from pivotrig.protocol import codec, mav

HERE = Path(__file__).resolve().parent


def main() -> None:
    m = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    msgs = {
        "manual": [mav.MAVLink_manual_control_message(1, 500, -300, 0, 200, 0)],
        "manual_absent": [mav.MAVLink_manual_control_message(1, 32767, 32767, 0, -32768, 0)],
        "set_mode": [mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 5, 2,
                                                      0, 0, 0, 0)],
        "param_set": [mav.MAVLink_param_set_message(1, 1, b"STEER_KP", 2.0, 9),
                      mav.MAVLink_param_set_message(1, 1, b"ARC_LIM_DEG", math.nan, 9)],
        "param_list": [mav.MAVLink_param_request_list_message(1, 1),
                       mav.MAVLink_param_request_read_message(1, 1, b"", 3)],
        "interval": [mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                      55000, 1000, 0, 0, 0, 0, 0)],
        "heartbeat": [mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)],
    }
    out = HERE / "corpus_mavlink"
    out.mkdir(exist_ok=True)
    for name, ms in msgs.items():
        (out / name).write_bytes(b"\x00" + b"".join(x.pack(m) for x in ms))
    out = HERE / "corpus_can"
    out.mkdir(exist_ok=True)
    pot, tick = codec("POT_FEEDBACK"), codec("SIM_TICK")
    seq = b"".join(encode_frame(0x110, pot.encode_raw([512 + i, 400, 700, 3])) +
                   encode_frame(0x100, tick.encode_raw((i, 0, i * 5000))) for i in range(4))
    (out / "ticks").write_bytes(seq)
    (out / "rails").write_bytes(encode_frame(0x110, pot.encode_raw([0, 1023, 0, 1023])) +
                               encode_frame(0x100, tick.encode_raw((1, 0, 5000))))
    (out / "bad").write_bytes(encode_frame(0x110, bytes(6)) + b"\xa5\xff\xff" +
                             encode_frame(0x555, bytes(8)))


if __name__ == "__main__":
    main()

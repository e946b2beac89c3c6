"""A scripted driver model: match-like joystick sessions, and the shipped example sessions.

The driver (deterministic for a seed) alternates phases of 1.5-7 s: drive toward a
direction with a first-order hand lag (tau 0.15 s), fine adjustments, stops, quick
reversals and, in swerve, rotations on the right stick; a small tremor rides on top and
the pad's deadzone (0.05) snaps near-centre values to zero. Mode changes are button
presses (A = crab, Y = swerve on an Xbox pad). Messages come at the pad's rate with
+-2 ms jitter, stamped in the session's own time.

Outputs: a rosbag2 sensor_msgs/Joy bag in the ROS joy_node Xbox layout (8 axes: 0 left-X
left-positive, 1 left-Y up-positive, 3 right-X left-positive; 11 buttons), the layout
named in the bag's metadata (``pivotrig.joy_map: xbox``), or a MAVLink tlog of what a
ground station sends (MANUAL_CONTROL, DO_SET_MODE, HEARTBEAT).

``python -m pivotrig.driver_model --regenerate`` rewrites scenarios/sessions/: the 150 s
match session (rosbag2, mcap) and a 60 s tlog session, each with its baseline run folder
``NAME.baseline/`` (the replay's bag, zstd-compressed, and report.json), replayed with
the firmware of PIVOT_SITL / build/bin/pivot-sitl.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pivotrig.protocol import MODES, REPO_DIR

SESSIONS_DIR = REPO_DIR / "scenarios" / "sessions"
XBOX_BUTTON = {"crab": 0, "snake": 1, "tank": 2, "swerve": 3, "auto": 4}
DEADZONE = 0.05


@dataclass
class Sample:
    t_us: int
    x: float
    y: float
    r: float
    press: str | None = None  # a mode button pressed at this sample


def drive_session(duration_s: float = 150.0, seed: int = 2024, rate_hz: float = 50.0,
                  modes: tuple[tuple[float, str], ...] = ((0.0, "crab"), (45.0, "swerve"),
                                                           (105.0, "crab"))) -> list[Sample]:
    """The driver's stick (note convention) and mode presses, time-ordered."""
    rng = np.random.default_rng(seed)
    dt_mean = 1.0 / rate_hz
    t = 0.0
    x = y = r = 0.0
    tx = ty = tr = 0.0
    phase_end = 0.0
    mode_i = 0
    mode = modes[0][1]
    out: list[Sample] = []
    while t <= duration_s:
        press = None
        while mode_i < len(modes) and modes[mode_i][0] <= t + 1e-9:
            mode = modes[mode_i][1]
            press = mode
            mode_i += 1
        if t >= phase_end:
            kind = rng.choice(["drive", "drive", "fine", "stop", "reverse", "spin"],
                              p=[0.3, 0.2, 0.15, 0.15, 0.1, 0.1])
            phase_end = t + float(rng.uniform(1.5, 7.0))
            if kind == "stop":
                tx = ty = tr = 0.0
                phase_end = t + float(rng.uniform(0.5, 2.0))
            elif kind == "reverse":
                tx, ty = -x, -y
                tr = -r if mode == "swerve" else 0.0
            else:
                phi = float(rng.uniform(-math.pi, math.pi))
                mag = float(rng.uniform(0.2, 0.45)) if kind == "fine" else float(
                    rng.uniform(0.5, 1.0))
                tx, ty = -mag * math.sin(phi), mag * math.cos(phi)
                tr = float(rng.uniform(-0.8, 0.8)) if mode == "swerve" and kind == "spin" else \
                    (float(rng.uniform(-0.3, 0.3)) if mode == "swerve" else 0.0)
        dt = max(0.005, dt_mean + float(rng.uniform(-0.002, 0.002)))
        a = 1.0 - math.exp(-dt / 0.15)
        x += a * (tx - x)
        y += a * (ty - y)
        r += a * (tr - r)
        trem = rng.normal(0.0, 0.008, 3)

        def pad(v: float) -> float:
            v = max(-1.0, min(1.0, v))
            return 0.0 if abs(v) < DEADZONE else round(v, 4)

        out.append(Sample(round(t * 1e6), pad(x + trem[0]), pad(y + trem[1]),
                          pad(r + trem[2]), press))
        t += dt
    return out


def write_joy_bag(path: str | Path, samples: list[Sample], layout: str = "xbox",
                  storage: str = "mcap", compress: bool = True, t0_ns: int = 1_700_000_000 *
                  10**9) -> None:
    """sensor_msgs/Joy on /joy in the xbox (joy_node) or rig layout, bag time = header
    stamp = t0_ns + sample time (a recorded session has wall-clock stamps)."""
    # start-up: rosbags and the rig load only for the job that needs them
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    from pivotrig.io.cdr import TYPESTORE, encode_joy

    path = Path(path)
    if path.exists():
        shutil.rmtree(path)
    w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP if storage == "mcap"
               else StoragePlugin.SQLITE3)
    if compress:
        w.set_compression(CompressionMode.FILE, CompressionFormat.ZSTD)
    w.open()
    conn = w.add_connection("/joy", "sensor_msgs/msg/Joy", typestore=TYPESTORE)
    w.set_custom_data("pivotrig.joy_map", layout)
    held: dict[int, int] = {}
    for s in samples:
        t_ns = t0_ns + s.t_us * 1000
        if layout == "xbox":
            axes = [-s.x, s.y, 1.0, s.r, 0.0, 1.0, 0.0, 0.0]  # triggers rest at +1
            buttons = [0] * 11
            if s.press is not None:
                held = {XBOX_BUTTON[s.press]: 4}  # held for 4 messages
            for b in list(held):
                buttons[b] = 1
                held[b] -= 1
                if not held[b]:
                    del held[b]
        else:
            axes, buttons = [s.x, s.y, s.r], []
        w.write(conn, t_ns, encode_joy(t_ns // 1000, axes, buttons, frame_id="joy"))
    w.close()


def write_session_tlog(path: str | Path, samples: list[Sample],
                       t0_us: int = 1_700_000_000 * 10**6) -> None:
    """What a ground station sends: MANUAL_CONTROL per sample, DO_SET_MODE at presses, a
    HEARTBEAT every second."""
    # start-up: rosbags and the rig load only for the job that needs them
    from pivotrig.io.session import write_tlog
    from pivotrig.protocol import mav

    msgs: list[tuple[int, Any]] = []
    next_hb = 0
    for s in samples:
        while next_hb <= s.t_us:
            msgs.append((t0_us + next_hb, mav.MAVLink_heartbeat_message(
                mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3)))
            next_hb += 1_000_000
        if s.press is not None:
            msgs.append((t0_us + s.t_us, mav.MAVLink_command_long_message(
                1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1.0, float(MODES[s.press]), 0.0, 0, 0, 0,
                0)))
        msgs.append((t0_us + s.t_us + 100, mav.MAVLink_manual_control_message(
            1, round(s.y * 1000), round(s.x * 1000), 32767, round(s.r * 1000),
            0)))
    write_tlog(path, msgs)


def slim_copy(run_dir: str | Path, dest: str | Path) -> None:
    """A baseline run folder to commit: the bag (zstd file compression, same messages and
    metadata) and report.json; no plots."""
    # start-up: rosbags and the rig load only for the job that needs them
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    from pivotrig.io.bag_read import bag_custom_data
    from pivotrig.io.cdr import TYPESTORE

    run_dir, dest = Path(run_dir), Path(dest)
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    w = Writer(dest / "bag", version=9, storage_plugin=StoragePlugin.MCAP)
    w.set_compression(CompressionMode.FILE, CompressionFormat.ZSTD)
    w.open()
    for k, v in bag_custom_data(run_dir / "bag").items():
        w.set_custom_data(k, v)
    with Reader(run_dir / "bag") as r:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=TYPESTORE)
                 for c in r.connections}
        for c, t, raw in r.messages():
            w.write(conns[c.id], t, raw)
    w.close()
    shutil.copy(run_dir / "report.json", dest / "report.json")


def make_baseline(session: str | Path, dest: str | Path, joy_map: str | None = None,
                  mode: str | None = None, binary: str | None = None) -> dict[str, Any]:
    """Replay the session and keep a slim copy of the result as its baseline."""
    # start-up: rosbags and the rig load only for the job that needs them
    from pivotrig.replay import ReplayOptions, replay

    with tempfile.TemporaryDirectory(prefix="pivot-baseline-") as tmp:
        res = replay(session, Path(tmp) / "run",
                     ReplayOptions(joy_map=joy_map, mode=mode, binary=binary))
        slim_copy(res.out_dir, dest)
        return res.report


def regenerate(out_dir: Path = SESSIONS_DIR, binary: str | None = None) -> list[Path]:
    """The shipped sessions and their baselines."""
    out_dir.mkdir(parents=True, exist_ok=True)
    made = []
    match = out_dir / "match_150s"
    write_joy_bag(match, drive_session(150.0, seed=2024, rate_hz=50.0))
    made.append(match)
    tlog = out_dir / "gcs_60s.tlog"
    write_session_tlog(tlog, drive_session(60.0, seed=7, rate_hz=25.0,
                                           modes=((0.0, "crab"), (20.0, "swerve"),
                                                  (42.0, "crab"))))
    made.append(tlog)
    for s in made:
        rep = make_baseline(s, out_dir / f"{s.name.removesuffix('.tlog')}.baseline",
                            binary=binary)
        print(f"{s}: baseline {rep['scenario']}: expectations "
              f"{'PASS' if rep['passed'] else 'FAIL'}")
    return made


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pivotrig.driver_model", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--regenerate", action="store_true",
                   help="rewrite scenarios/sessions/ (sessions and baselines)")
    p.add_argument("--out", type=Path, default=SESSIONS_DIR, help="folder (default "
                   "scenarios/sessions)")
    p.add_argument("--firmware", help="pivot-sitl binary for the baselines")
    p.add_argument("--session", type=Path, help="write one session here instead "
                   "(.tlog, or a rosbag2 folder)")
    p.add_argument("--duration", type=float, default=150.0)
    p.add_argument("--seed", type=int, default=2024)
    p.add_argument("--layout", choices=("xbox", "rig"), default="xbox")
    args = p.parse_args(argv)
    if args.session:
        samples = drive_session(args.duration, seed=args.seed)
        if args.session.suffix == ".tlog":
            write_session_tlog(args.session, samples)
        else:
            write_joy_bag(args.session, samples, layout=args.layout)
        print(json.dumps({"session": str(args.session), "samples": len(samples)}))
        return 0
    if args.regenerate:
        regenerate(args.out, args.firmware)
        return 0
    p.print_help()
    return 2


if __name__ == "__main__":
    sys.exit(main())

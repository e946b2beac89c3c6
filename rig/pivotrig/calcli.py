"""`pivotrig calibrate` and `pivotrig params load`: flags and the command flow."""

from __future__ import annotations

import argparse
import socket
import sys
from pathlib import Path

from .errors import RigError

EXIT_FAIL = 1


def _wheel(text: str) -> int:
    try:
        k = int(text)
    except ValueError:
        k = 0
    if k not in (1, 2, 3, 4):
        raise argparse.ArgumentTypeError(f"a wheel is 1..4 (1 right-rear, 2 left-rear, "
                                         f"3 left-front, 4 right-front), got {text!r}")
    return k


def add_calibrate_args(c: argparse.ArgumentParser) -> None:
    from .calguide import CAL_WARN_DELTA, SETTLE_S

    c.add_argument("--url", default="tcp:127.0.0.1:5760",
                   help="MAVLink link to the firmware (default tcp:127.0.0.1:5760)")
    c.add_argument("--wheel", type=_wheel, action="append", metavar="K",
                   help="calibrate only wheel K (repeatable); the others keep their offsets")
    c.add_argument("--yes", action="store_true", help="no prompts (automation): do not wait for "
                   "Enter, store an offset that moved more than --warn-delta")
    v = c.add_mutually_exclusive_group()
    v.add_argument("--verify", dest="verify", action="store_true", default=None,
                   help="after storing, drive each pivot to 0, +-45, +-90 deg (wheels off the "
                   "ground, drive held at 0) and judge it (default on a terminal)")
    v.add_argument("--no-verify", dest="verify", action="store_false", help="skip the check drive")
    c.add_argument("--save", metavar="FILE", help="write the stored offsets with sigma, noise, "
                   "firmware version, time and robot name to this YAML file")
    c.add_argument("--robot", default=socket.gethostname(),
                   help="the robot's name for the records (default: this host's name)")
    c.add_argument("--history", action="store_true", help="print the calibration history and "
                   "plot each wheel's offset over time (--plot), then exit")
    c.add_argument("--history-file", metavar="CSV", help="the history every calibration "
                   "appends to (default $XDG_DATA_HOME/pivotrig/calibration_history.csv)")
    c.add_argument("--plot", metavar="PNG", default="calibration_history.png",
                   help="--history: the plot (default calibration_history.png)")
    c.add_argument("--warn-delta", type=float, default=CAL_WARN_DELTA, metavar="COUNTS",
                   help=f"CAL_WARN_DELTA: flag an offset that moved more than this since the "
                   f"last stored one (default {CAL_WARN_DELTA:g})")
    c.add_argument("--settle-s", type=float, default=SETTLE_S,
                   help=f"the pots must be still this long before sampling (default {SETTLE_S:g})")
    c.add_argument("--cal-time-ms", type=int, help="set CAL_TIME_MS (sampling time) first")
    c.add_argument("--no-progress", action="store_true", help="no progress bar")
    c.add_argument("--signing-key", help="MAVLink 2 signing key of the firmware (64 hex digits "
                   "or @FILE): the rig signs what it sends")


def add_params_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="offsets file written by `pivotrig calibrate --save`")
    p.add_argument("--url", default="tcp:127.0.0.1:5760",
                   help="MAVLink link to the firmware (default tcp:127.0.0.1:5760)")
    p.add_argument("--signing-key", help="MAVLink 2 signing key of the firmware")


def _history_file(args: argparse.Namespace) -> Path:
    from .calrecord import default_history_file

    return Path(args.history_file) if args.history_file else default_history_file()


def history_command(args: argparse.Namespace) -> int:
    from .calrecord import format_history, plot_history, read_history

    path = _history_file(args)
    rows = read_history(path, robot=None)
    print(f"calibration history {path}:")
    print(format_history(rows))
    n = plot_history(rows, Path(args.plot))
    print(f"plot: {args.plot} ({n} stored offsets)")
    return 0


def calibrate_command(args: argparse.Namespace) -> int:
    from .calguide import (
        Readout,
        align,
        apply_wheels,
        ask_yes,
        check_deltas,
        format_wheels,
        read_offsets,
        revert,
    )
    from .calibrate import calibrate
    from .calrecord import (
        Measured,
        OffsetsRecord,
        append_history,
        now_iso,
        read_history,
        save_offsets,
    )
    from .cli import Progress, signing_key_arg
    from .link import MavLink
    from .realtime import firmware_version

    if args.history:
        return history_command(args)
    wheels = sorted(set(args.wheel or (1, 2, 3, 4)))
    hist_path = _history_file(args)
    history = read_history(hist_path, robot=args.robot)  # a bad file fails before anything moves
    verify = sys.stdout.isatty() if args.verify is None else args.verify
    link = MavLink(args.url, signing_key=signing_key_arg(args.signing_key), remote_ok=True)
    try:
        version = firmware_version(link)
        old = read_offsets(link)
        named = ", ".join(map(str, wheels))
        print(f"pivotrig calibrate: firmware {version} on {args.url}, wheel(s) {named}")
        print(f"  align wheel(s) {named} straight; sampling starts once the pots are still "
              f"for {args.settle_s:g} s" + ("" if args.yes else " after you press Enter"))
        readout = None if args.no_progress else Readout(sys.stdout, args.settle_s)
        try:
            align(link, readout, wait_enter=not args.yes, settle_s=args.settle_s)
        finally:
            if readout is not None:
                readout.close()
        progress = None if args.no_progress else Progress(sys.stdout)
        try:
            res = calibrate(link, cal_time_ms=args.cal_time_ms, progress=progress)
        finally:
            if progress is not None:
                progress.close()
        st = apply_wheels(link, res, wheels, old)
        flagged = check_deltas(st, res, history, args.warn_delta)
        for w in st.warnings:
            print(f"WARNING: {w}")
        if flagged and not args.yes and not ask_yes("store anyway? [y/N] "):
            revert(link, st, flagged)
            print(f"  wheel(s) {', '.join(map(str, flagged))}: old offsets put back")
        print(format_wheels(res, st))
        when = now_iso()
        by = {w.wheel: w for w in res.wheels}
        measured = [Measured(k, by[k].offset_counts, by[k].sigma_counts, by[k].noise_counts,
                             by[k].verdict_text, st.stored.get(k, False)) for k in wheels]
        append_history(hist_path, args.robot, when, version, measured)
        print(f"  history: {hist_path}")
        if args.save and st.all_stored:
            save_offsets(Path(args.save), OffsetsRecord(args.robot, when, version, st.final,
                                                        measured))
            print(f"  saved: {args.save}")
        elif args.save:
            print(f"  not saved to {args.save}: nothing was stored")
        rc = 0 if st.all_stored else EXIT_FAIL
        if verify and st.all_stored:
            from .calverify import format_verify, verify_drive

            rep = verify_drive(link, progress=None if args.no_progress else print)
            print(format_verify(rep))
            if not rep.ok:
                rc = EXIT_FAIL
        return rc
    finally:
        link.close()


def params_load_command(args: argparse.Namespace) -> int:
    from .calguide import read_offsets, write_offsets
    from .calrecord import load_offsets
    from .cli import signing_key_arg
    from .link import MavLink

    rec = load_offsets(Path(args.file))  # checked whole before anything is sent
    link = MavLink(args.url, signing_key=signing_key_arg(args.signing_key), remote_ok=True)
    try:
        write_offsets(link, rec.offsets)
        back = read_offsets(link)
    finally:
        link.close()
    bad = [p for p in rec.offsets if abs(back[p] - rec.offsets[p]) > 1e-3]
    if bad:
        raise RigError(f"{args.file}: read back differs for {', '.join(bad)}")
    print(f"{args.file}: loaded offsets of {rec.robot} ({rec.time}, firmware "
          f"{rec.firmware_version}) into {args.url}; read back: "
          + ", ".join(f"{p} = {back[p]:+.2f}" for p in rec.offsets))
    return 0

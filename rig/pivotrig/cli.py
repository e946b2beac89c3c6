"""pivotrig command line: run, sitl, calibrate (and more as the rig grows)."""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import socket
import sys
import threading
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pivotrig import timing
from pivotrig.errors import RigError

if TYPE_CHECKING:
    from pivotrig.io.calrecord import HistoryRow
    from pivotrig.io.mavlink import MavLink

EXIT_FAIL = 1  # an expectation failed
EXIT_ERROR = 2  # bad input or a rig/firmware error
EXIT_TIMING = 3  # real time: the run's timing was not good enough for a verdict
LIVE_PORT = 8765  # --live: the Foxglove WebSocket default


def _print_report(rep: dict, out: Path) -> None:
    verdict = "PASS" if rep.get("passed") else "FAIL"
    print(f"{rep.get('scenario', '?')}: {verdict}")
    for e in rep.get("expectations", []):
        mark = "ok  " if e.get("passed") else "FAIL"
        print(f"  {mark} {e.get('name')}: {e.get('detail', '')}")
    m = rep.get("metrics", {})
    for key in ("max_abs_angle_deg", "steady_rms_deg", "max_steady_error_deg"):
        if key in m:
            print(f"  {key}: {m[key]}")
    print(f"  bag:    {out / 'bag'}")
    print(f"  report: {out / 'report.json'}")
    print(f"  plot:   {out / 'report.png'}")


def signing_key_arg(text: str | None) -> bytes | None:
    """A MAVLink 2 signing key: 64 hex digits, or @FILE holding them."""
    if not text:
        return None
    if text.startswith("@"):
        try:
            text = Path(text[1:]).read_text().strip()
        except (OSError, UnicodeError) as e:
            raise RigError(f"--signing-key {text}: cannot read the key file: {e}") from None
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != 32:
        raise RigError("--signing-key: expected 64 hex digits (a 32-byte key) or @FILE")
    return key


class Progress:
    """Progress that fits where it goes: a bar redrawn in place on a terminal; elsewhere
    (a log file, a pipe, CI) one line each time the phase (the message) changes."""

    def __init__(self, stream) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self._shown: tuple[int, str] | None = None
        self._drawn = False

    def __call__(self, frac: float, msg: str) -> None:
        now = (int(frac * 100), msg)
        if now == self._shown or (not self.tty and self._shown and self._shown[1] == msg):
            return
        self._shown = now
        if self.tty:
            bar = "#" * int(frac * 30)
            self.stream.write(f"\r  [{bar:<30}] {now[0]:3d}%  {msg[:50]:<50}")
            self._drawn = True
        else:
            self.stream.write(f"  {now[0]:3d}%  {msg}\n")
        self.stream.flush()

    def close(self) -> None:
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()


def add_rt_args(p: argparse.ArgumentParser) -> None:
    """--no-rt and --rt-priority, for every subcommand with a real-time loop."""
    p.add_argument("--no-rt", action="store_true",
                   help="real time: do not ask for SCHED_FIFO and locked memory")
    p.add_argument("--rt-priority", type=int, default=None, metavar="N",
                   help="real time: the SCHED_FIFO priority of the plant loop and the "
                   "firmware process (1..99, default 20)")


def add_live_args(p: argparse.ArgumentParser, pace: bool = True) -> None:
    """--live [PORT] (and --live-pace F on lockstep commands): io/live.py."""
    p.add_argument("--live", nargs="?", type=int, const=LIVE_PORT, default=None,
                   metavar="PORT", help="serve the run on a Foxglove WebSocket on 127.0.0.1 "
                   f"(default port {LIVE_PORT}); needs the 'live' extra")
    if pace:
        p.add_argument("--live-pace", type=float, default=None, metavar="F",
                       help="with --live: run the lockstep run at F x real time for watching "
                       "(default: full speed, feed thinned)")


def check_live_args(args: argparse.Namespace) -> None:
    live, pace = getattr(args, "live", None), getattr(args, "live_pace", None)
    if pace is not None and live is None:
        raise RigError("--live-pace needs --live")
    if pace is not None and not pace > 0:
        raise RigError(f"--live-pace {pace:g}: expected a factor > 0")
    if pace is not None and _is_realtime(args):
        raise RigError("--live-pace: a real-time run already goes at 1 x real time "
                       "(the pace is for lockstep runs)")
    if live is not None and not 0 <= live <= 65535:
        raise RigError(f"--live {live}: expected a TCP port 0..65535")


def live_view(args: argparse.Namespace) -> AbstractContextManager[Any]:
    """The live view run and replay hold while they run (the run's records); nothing
    without --live."""
    if getattr(args, "live", None) is None:
        return nullcontext()
    with timing.phase("live"):
        # start-up: only --live loads the view (and the SDK)
        from pivotrig.io.live import serving

    return serving(args.live, getattr(args, "live_pace", None), realtime=_is_realtime(args))


def _is_realtime(args: argparse.Namespace) -> bool:
    """A run that goes at the firmware's own pace (its live feed sends every row)."""
    return bool(getattr(args, "realtime", False)) or getattr(args, "target", None) == "board"


@contextlib.contextmanager
def firmware_view(args: argparse.Namespace, plant: Any, drive: bool, link: Any = None,
                  url: str = "", key: bytes | None = None) -> Any:
    """The live view sitl and record hold while the plant runs: a FirmwareView over
    ``link`` (a board's one MAVLink link, the caller's), or over a connection of its own
    to ``url`` (pivot-sitl serves several), signed with ``key``, closed after it; drive:
    clients drive and tune. Nothing without --live."""
    if args.live is None:
        yield None
        return
    # start-up: only --live loads the view (and the SDK)
    from pivotrig.io.live import FirmwareView
    from pivotrig.io.mavlink import MavLink

    own = MavLink(url, signing_key=key) if link is None else None
    try:
        with FirmwareView(args.live, link or own, plant, drive) as view:
            yield view
    finally:
        if own is not None:
            own.close()


def rt_config(args: argparse.Namespace):  # -> rtsched.RtConfig
    # start-up: only real-time subcommands need it
    from pivotrig.run.rtsched import DEFAULT_PRIORITY, NO_RT, RtConfig

    if args.no_rt:
        return NO_RT
    try:
        return RtConfig(priority=DEFAULT_PRIORITY if args.rt_priority is None
                        else args.rt_priority)
    except ValueError as e:
        raise RigError(str(e)) from None


def _confirm(what: str, yes: bool) -> None:
    print(what)
    if yes:
        return
    if not sys.stdin.isatty():
        raise RigError("a board run asks before it moves anything: answer at a terminal, or "
                       "pass --yes")
    if input("Go on? [y/N] ").strip().lower() not in ("y", "yes"):
        raise RigError("cancelled by the operator; nothing was moved")


def add_board_args(p: argparse.ArgumentParser) -> None:
    """--mavlink, --can, --profile and --yes of --target board (run, sitl)."""
    p.add_argument("--mavlink", help="--target board: the board's MAVLink URL, e.g. "
                   "serial:/dev/ttyACM0:115200")
    p.add_argument("--can", help="--target board: INTERFACE:CHANNEL[@BITRATE], e.g. "
                   "socketcan:can0@500000, pcan:PCAN_USBBUS1, slcan:/dev/ttyACM1")
    p.add_argument("--profile", help="bench profile YAML (mavlink, can, geometry, "
                   "firmware_version) standing in for the flags")
    p.add_argument("--yes", action="store_true", help="do not ask before a board run")


def board_target(args: argparse.Namespace, profile: dict, key: bytes | None):
    """(BoardTarget, signing key) of --target board: links from the flags, else the
    profile; the key from --signing-key, else the profile."""
    from pivotrig.run.board import BoardTarget  # start-up: only board runs need it

    mav_url = args.mavlink or profile.get("mavlink")
    can_spec = args.can or profile.get("can")
    if not mav_url or not can_spec:
        raise RigError("--target board needs --mavlink URL and --can INTERFACE:CHANNEL"
                       "[@BITRATE] (or a --profile with mavlink and can)")
    return (BoardTarget(mav_url, can_spec, profile),
            key or signing_key_arg(profile.get("signing_key")))


def cmd_run_realtime(args: argparse.Namespace, scn, out: Path, key: bytes | None) -> int:
    # start-up: a subcommand loads only what it runs
    from pivotrig.run.board import load_profile
    from pivotrig.run.realtime import run_scenario_realtime
    from pivotrig.run.targets import FirmwareTarget, QemuTarget, Target

    rt = rt_config(args)
    profile = load_profile(args.profile) if args.profile else {}
    if args.target == "board":
        target: Target
        target, key = board_target(args, profile, key)
        _confirm(f"About to drive the board on {target.mavlink_url} (CAN {target.can_spec}) "
                 f"in real time for {scn.duration_s:g} s with scenario {scn.name}: pivots and "
                 "wheels WILL move. Robot on blocks, area clear?", args.yes)
    elif args.target == "sitl":
        target = FirmwareTarget(scn.firmware.rate_hz, binary=args.firmware, signing_key=key,
                                lockstep=False, rt=rt)
        target.profile = profile
    else:
        target = QemuTarget(scn.firmware.rate_hz, image=args.firmware, lockstep=False, rt=rt)
        target.profile = profile
    stop = threading.Event()
    prev = signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        with can_log_arg(args.can_log) as can_log:
            _result, rep = run_scenario_realtime(scn, out, target,
                                                 progress=not args.no_progress, signing_key=key,
                                                 stop_event=stop, rt=rt, can_log=can_log)
    finally:
        signal.signal(signal.SIGINT, prev)
    _print_report(rep, out)
    t = rep["timing"]
    print(f"  timing: tick lateness p50 {t['p50_us']:.0f} us, p99 {t['p99_us']:.0f} us, "
          f"max {t['max_us']:.0f} us, missed {t['missed']} "
          f"({'valid' if t['valid'] else 'INVALID'})")
    print(f"  {sched_summary(t['sched'])}")
    if rep.get("verdict") == "timing invalid":
        print(f"{scn.name}: TIMING INVALID (p99 lateness above {t['bound_p99_us']:.0f} us): "
              "no verdict")
        return EXIT_TIMING
    if rep.get("verdict") == "interrupted":
        print(f"{scn.name}: interrupted; robot left with neutral sticks")
        return 130
    return 0 if rep.get("passed") else EXIT_FAIL


def sched_summary(sched: dict) -> str:
    from pivotrig.run.rtsched import Obtained  # start-up: only real-time runs need it

    return Obtained(**sched).summary()


def add_can_log_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--can-log", metavar="FILE", help="write every CAN frame, both ways, in "
                   "firmware time (python-can Logger: .asc, .blf, .log candump, .csv)")


def can_log_arg(path: str | None):  # -> a context manager giving a CanLog or None
    if not path:
        return contextlib.nullcontext()
    from .io.canlog import CanLog  # as every command's imports here: when it runs (python-can)

    return CanLog(path)


def cmd_run(args: argparse.Namespace) -> int:
    with timing.phase("imports"):
        # start-up: a subcommand loads only what it runs
        from pivotrig.io.scenario import load_scenario
        from pivotrig.run.lockstep import run_scenario

    with timing.phase("load"):
        scn = load_scenario(args.scenario)
    out = Path(args.out)
    key = signing_key_arg(args.signing_key)
    if args.realtime or args.target == "board":
        return cmd_run_realtime(args, scn, out, key)
    with can_log_arg(args.can_log) as can_log:
        result, rep = run_scenario(scn, out, progress=not args.no_progress,
                                   binary=args.firmware, on_firmware_loss=args.on_firmware_loss,
                                   signing_key=key, target=args.target, can_log=can_log)
    assert rep is not None
    sim_s = scn.duration_s
    rep_run = rep.get("run", {})
    _print_report(rep, out)
    print(f"  sim {sim_s:g} s in {rep_run.get('wall_s', result.wall_s):.2f} s wall")
    return 0 if rep.get("passed") else EXIT_FAIL


def cmd_sitl(args: argparse.Namespace) -> int:
    # start-up: a subcommand loads only what it runs
    from pivotrig.run.recorder import realtime_sitl, run_until_stopped

    if args.target == "board":
        return cmd_sitl_board(args)
    rt_cfg = rt_config(args)
    key = signing_key_arg(args.signing_key)
    with can_log_arg(args.can_log) as can_log, \
            realtime_sitl(args.scenario, args.firmware, args.params, args.mavlink_port,
                          jig=args.jig, rt=rt_cfg, signing_key=key, can_log=can_log) as (
                proc, rt, fw):
        print(f"pivotrig sitl: firmware on {proc.mavlink_url} (real time, {fw.rate_hz} Hz), "
              f"plant on CAN {proc.can_channel}")
        print(f"  connect a ground station: mavproxy.py --master {proc.mavlink_url}")
        if key:
            print("  MAVLink 2 signing on: MANUAL_CONTROL, COMMAND_LONG and PARAM_SET must be "
                  "signed with the key (MAVProxy: `signing key PASSPHRASE`, where the key is "
                  "sha256(PASSPHRASE))")
        print("  Ctrl-C stops")
        sys.stdout.flush()
        with firmware_view(args, rt.plant, True, url=proc.mavlink_url, key=key):
            run_until_stopped(rt, args.duration,
                              on_start=lambda got: announce_sched(got, proc, rt_cfg))
    return 0


def cmd_sitl_board(args: argparse.Namespace) -> int:
    """``pivotrig sitl --target board``: the plant in real time on a board's CAN bus, the
    board's own firmware; with --live the viewer drives and tunes over the board's
    MAVLink link (the rig's one connection to it)."""
    # start-up: a subcommand loads only what it runs
    from pivotrig.io.mavlink import MavLink
    from pivotrig.run.board import load_profile
    from pivotrig.run.recorder import realtime_board, run_until_stopped

    if args.params or args.firmware:
        raise RigError("--target board: the board keeps its own firmware and parameter "
                       "storage (no --params, --firmware)")
    rt_cfg = rt_config(args)
    board, key = board_target(args, load_profile(args.profile) if args.profile else {},
                              signing_key_arg(args.signing_key))
    link = MavLink(board.mavlink_url, signing_key=key, remote_ok=True)
    try:
        checked = board.preflight(link)
        _confirm(f"About to run the plant of the board on {board.mavlink_url} (CAN "
                 f"{board.can_spec}) in real time" + (
                     ", driven from the live view: pivots and wheels WILL move when a client "
                     "publishes" if args.live is not None else "") +
                 ". Robot on blocks, area clear?", args.yes)
        with can_log_arg(args.can_log) as can_log, \
                realtime_board(board.can_spec, args.scenario, jig=args.jig, rt=rt_cfg,
                               can_log=can_log) as rt:
            print(f"pivotrig sitl: board on {board.mavlink_url} (real time), plant on CAN "
                  f"{board.can_spec}" + (f"; preflight: {', '.join(checked)}" if checked else ""))
            print("  Ctrl-C stops" + ("" if args.live is not None else
                                       "; drive from a ground station on the board's link"))
            sys.stdout.flush()
            try:
                with firmware_view(args, rt.plant, True, link=link):
                    run_until_stopped(rt, args.duration,
                                      on_start=lambda got: announce_sched(got, board, rt_cfg))
            finally:
                if args.live is not None:  # the viewer drove: leave neutral sticks
                    with contextlib.suppress(RigError):
                        link.manual_control(0.0, 0.0, 0.0)
    finally:
        link.close()
    return 0


def announce_sched(got, proc, cfg) -> None:
    """The plant loop's and the firmware's scheduling, one line, once known."""
    from pivotrig.run.rtsched import firmware_sched  # start-up: only real-time runs need it

    firmware_sched(got, proc.sched(), cfg, "the firmware (pivot-sitl)")
    print(f"  {got.summary()}", flush=True)


def _wheel(text: str) -> int:
    try:
        k = int(text)
    except ValueError:
        k = 0
    if k not in (1, 2, 3, 4):
        raise argparse.ArgumentTypeError(f"a wheel is 1..4 (1 right-rear, 2 left-rear, "
                                         f"3 left-front, 4 right-front), got {text!r}")
    return k


def _add_calibrate_args(c: argparse.ArgumentParser) -> None:
    c.add_argument("--url", default="tcp:127.0.0.1:5760",
                   help="MAVLink link to the firmware (default tcp:127.0.0.1:5760)")
    c.add_argument("--wheel", type=_wheel, action="append", metavar="K",
                   help="calibrate only wheel K (repeatable); the others keep their offsets")
    c.add_argument("--yes", action="store_true", help="no prompts (automation): do not wait for "
                   "Enter, store an offset that moved more than --warn-delta")
    v = c.add_mutually_exclusive_group()
    v.add_argument("--verify", dest="verify", action="store_true", default=None,
                   help="after storing, drive each calibrated pivot (--wheel; all four by "
                   "default) to 0, +-45, +-90 deg (wheels off the ground, drive held at 0) "
                   "and judge it (default on a terminal)")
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
    c.add_argument("--warn-delta", type=float, metavar="COUNTS",
                   help="CAL_WARN_DELTA: flag an offset that moved more than this since the "
                   "last stored one (default: run/calguide.py CAL_WARN_DELTA, 20 counts)")
    c.add_argument("--settle-s", type=float, help="the pots must be still this long before "
                   "sampling (default: run/calguide.py SETTLE_S, 1 s)")
    c.add_argument("--cal-time-ms", type=int, help="set CAL_TIME_MS (sampling time) first")
    c.add_argument("--no-progress", action="store_true", help="no progress bar")
    c.add_argument("--signing-key", help="MAVLink 2 signing key of the firmware (64 hex digits "
                   "or @FILE): the rig signs what it sends")


def _add_params_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="offsets file written by `pivotrig calibrate --save`")
    p.add_argument("--url", default="tcp:127.0.0.1:5760",
                   help="MAVLink link to the firmware (default tcp:127.0.0.1:5760)")
    p.add_argument("--signing-key", help="MAVLink 2 signing key of the firmware")


def _history_file(args: argparse.Namespace) -> Path:
    # start-up: a subcommand loads only what it runs
    from pivotrig.io.calrecord import default_history_file

    return Path(args.history_file) if args.history_file else default_history_file()


def _calibration_history(args: argparse.Namespace) -> int:
    # start-up: a subcommand loads only what it runs
    from pivotrig.io.calrecord import format_history, read_history
    from pivotrig.report.plot import plot_calibration_history

    path = _history_file(args)
    rows = read_history(path, robot=None)
    print(f"calibration history {path}:")
    print(format_history(rows))
    n = plot_calibration_history(rows, Path(args.plot))
    print(f"plot: {args.plot} ({n} stored offsets)")
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    # start-up: a subcommand loads only what it runs
    from pivotrig.io import calrecord as rec
    from pivotrig.io.mavlink import MavLink

    if args.history:
        return _calibration_history(args)
    history = rec.read_history(_history_file(args), robot=args.robot)  # a bad file: first
    link = MavLink(args.url, signing_key=signing_key_arg(args.signing_key), remote_ok=True)
    try:
        return calibrate_on(link, args, history)
    finally:
        link.close()


def calibrate_on(link: MavLink, args: argparse.Namespace,
                 history: list[HistoryRow] | None = None) -> int:
    """`pivotrig calibrate` (parsed args) on an open link: the guided alignment, the
    firmware's run, the per-wheel write-back, the records and the check drive; the exit
    code. history: the robot's rows of the history file (default: read here). Whatever
    waits reads the link's clock, so on a run/stepper.py SteppedLink the whole command
    runs in lockstep (tests/run/test_calibrate_lockstep.py)."""
    # start-up: a subcommand loads only what it runs
    from pivotrig.io import calrecord as rec
    from pivotrig.run import calguide as guide
    from pivotrig.run.board import firmware_version
    from pivotrig.run.calibrate import calibrate

    settle_s = guide.SETTLE_S if args.settle_s is None else args.settle_s
    warn_delta = guide.CAL_WARN_DELTA if args.warn_delta is None else args.warn_delta
    wheels = sorted(set(args.wheel or (1, 2, 3, 4)))
    hist_path = _history_file(args)
    if history is None:
        history = rec.read_history(hist_path, robot=args.robot)
    verify = sys.stdout.isatty() if args.verify is None else args.verify
    version = firmware_version(link)
    old = guide.read_offsets(link)
    named = ", ".join(map(str, wheels))
    print(f"pivotrig calibrate: firmware {version} on {link.url}, wheel(s) {named}")
    print(f"  align wheel(s) {named} straight; sampling starts once the pots are still "
          f"for {settle_s:g} s" + ("" if args.yes else " after you press Enter"))
    readout = None if args.no_progress else guide.Readout(sys.stdout, settle_s)
    try:
        guide.align(link, readout, wait_enter=not args.yes, settle_s=settle_s)
    finally:
        if readout is not None:
            readout.close()
    progress = None if args.no_progress else Progress(sys.stdout)
    try:
        res = calibrate(link, cal_time_ms=args.cal_time_ms, progress=progress)
    finally:
        if progress is not None:
            progress.close()
    st = guide.apply_wheels(link, res, wheels, old)
    flagged = guide.check_deltas(st, res, history, warn_delta)
    for w in st.warnings:
        print(f"WARNING: {w}")
    if flagged and not args.yes and not guide.ask_yes("store anyway? [y/N] "):
        guide.revert(link, st, flagged)
        print(f"  wheel(s) {', '.join(map(str, flagged))}: old offsets put back")
    print(guide.format_wheels(res, st))
    when = rec.now_iso()
    by = {w.wheel: w for w in res.wheels}
    measured = [rec.Measured(k, by[k].offset_counts, by[k].sigma_counts,
                             by[k].noise_counts, by[k].verdict_text, st.stored.get(k, False))
                for k in wheels]
    rec.append_history(hist_path, args.robot, when, version, measured)
    print(f"  history: {hist_path}")
    if args.save and st.all_stored:
        rec.save_offsets(Path(args.save), rec.OffsetsRecord(args.robot, when, version,
                                                            st.final, measured))
        print(f"  saved: {args.save}")
    elif args.save:
        print(f"  not saved to {args.save}: nothing was stored")
    rc = 0 if st.all_stored else EXIT_FAIL
    if verify and st.all_stored and not args.yes and not guide.ask_yes(
            f"check drive next: wheel(s) {named} turn to +-90 deg, the drive held at 0. "
            "Wheels off the ground? [y/N] "):
        print("  check drive skipped (run it later with the robot on blocks)")
    elif verify and st.all_stored:
        # start-up: a subcommand loads only what it runs
        from pivotrig.run.calverify import format_verify, verify_drive

        rep = verify_drive(link, wheels, progress=None if args.no_progress else print)
        print(format_verify(rep))
        if not rep.ok:
            rc = EXIT_FAIL
    return rc


def cmd_params_load(args: argparse.Namespace) -> int:
    # start-up: a subcommand loads only what it runs
    from pivotrig.io.calrecord import load_offsets
    from pivotrig.io.mavlink import MavLink
    from pivotrig.run.calguide import read_offsets, write_offsets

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


def cmd_replay(args: argparse.Namespace) -> int:
    # start-up: a subcommand loads only what it runs
    from pivotrig.replay import ReplayOptions, replay

    with can_log_arg(args.can_log) as can_log:
        res = replay(args.session, args.out, ReplayOptions(
            baseline=args.baseline, mode=args.mode, joy_map=args.joy_map, topic=args.topic,
            binary=args.firmware, progress=not args.no_progress,
            tolerances=_tolerance_args(args.tol), can_log=can_log))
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

def cmd_record(args: argparse.Namespace) -> int:
    # start-up: a subcommand loads only what it runs
    from pivotrig.run.recorder import record

    rt_cfg = rt_config(args)
    key = signing_key_arg(args.signing_key)
    procs: list[Any] = []

    def ready(proc: Any, rec: Any, fw: Any) -> None:
        procs.append(proc)
        print(f"pivotrig record: ground station on tcp:127.0.0.1:{rec.port} "
              f"(firmware {proc.mavlink_url}, real time, {fw.rate_hz} Hz)")
        print(f"  connect a ground station: mavproxy.py --master tcp:127.0.0.1:{rec.port}")
        print(f"  recording to {Path(args.out) / 'session.tlog'}; Ctrl-C stops")
        sys.stdout.flush()

    with can_log_arg(args.can_log) as can_log:
        res = record(args.out, args.mavlink_port, args.scenario, args.params, args.firmware,
                     args.duration, on_ready=ready, rt=rt_cfg, signing_key=key,
                     on_start=lambda got: announce_sched(got, procs[0], rt_cfg),
                     around=lambda proc, rt: firmware_view(args, rt.plant, False,
                                                           url=proc.mavlink_url, key=key),
                     can_log=can_log)
    out = res.out_dir
    print(f"recorded {res.manual_control} MANUAL_CONTROL over {res.duration_s:.1f} s "
          f"({res.frames['gcs']} frames from the ground station, {res.frames['firmware']} "
          f"from the firmware)")
    print(f"  session: {out / 'session.tlog'}")
    print(f"  replay:  pivotrig replay {out / 'session.tlog'} --out DIR")
    return 0


def cmd_replay_suite(args: argparse.Namespace) -> int:
    # start-up: a subcommand loads only what it runs
    from pivotrig import replay_suite as suite

    if args.merge:
        if args.sessions_dir or args.baselines or args.shard:
            raise RigError("replay-suite --merge DIR... --out DIR takes no SESSIONS_DIR, "
                           "--baselines or --shard")
        summary = suite.merge(args.merge, args.out)
    else:
        if not args.sessions_dir or not args.baselines:
            raise RigError("replay-suite: expected SESSIONS_DIR --baselines DIR --out DIR "
                           "(or --merge DIR... --out DIR)")
        summary = suite.run_suite(args.sessions_dir, args.baselines, args.out,
                                  suite.workers_arg(args.n), args.shard, args.firmware)
    c = summary["counts"]
    for r in summary["sessions"]:
        if r["verdict"] != "pass":
            why = r.get("error") or next(iter(r.get("failures") or []), "") or ", ".join(
                r.get("failed_expectations") or [])
            print(f"  {r['verdict'].upper():5} {r['name']}: {why}")
    shard = f" (shard {summary['shard']})" if summary.get("shard") else ""
    print(f"replay-suite{shard}: {len(summary['sessions'])} sessions, {c['pass']} pass, "
          f"{c['fail']} fail, {c['error']} error, {len(summary['skipped'])} skipped (no "
          f"baseline) in {summary['wall_s']:.1f} s")
    print(f"  index:   {Path(args.out) / 'index.html'}")
    print(f"  summary: {Path(args.out) / 'summary.json'}")
    return 0 if summary["passed"] else EXIT_FAIL


def _add_replay_record(sub: Any) -> None:
    """`pivotrig replay` and `pivotrig record`."""
    # start-up: a subcommand loads only what it runs
    from pivotrig.io.bag import COMPARED
    from pivotrig.io.session import PRESETS
    from pivotrig.protocol import MODES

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
    add_can_log_arg(p)
    add_live_args(p)
    p.set_defaults(func=cmd_replay)

    q = sub.add_parser("replay-suite", help="replay every session that has a baseline: "
                       "index.html and summary.json (shardable, mergeable)")
    q.add_argument("sessions_dir", nargs="?", metavar="SESSIONS_DIR",
                   help="folder of sessions (rosbag2 folders, run folders, .bag, .tlog)")
    q.add_argument("--baselines", metavar="DIR", help="folder of baseline run folders "
                   "(NAME.baseline/ or NAME/ per session NAME)")
    q.add_argument("--out", required=True, help="output folder (index.html, summary.json, "
                   "sessions/NAME/)")
    q.add_argument("-n", metavar="N|auto", help="worker processes (auto: one per CPU; "
                   "default 1)")
    q.add_argument("--shard", metavar="K/N", help="only the K-th of N shards (a "
                   "deterministic split balanced by the baselines' durations)")
    q.add_argument("--merge", nargs="+", metavar="DIR", help="merge shards' output folders "
                   "into --out instead of replaying")
    q.add_argument("--firmware", help="pivot-sitl binary (default: build/bin/pivot-sitl)")
    q.set_defaults(func=cmd_replay_suite)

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
    add_rt_args(r)
    add_can_log_arg(r)
    add_live_args(r, pace=False)
    r.set_defaults(func=cmd_record, own_live_view=True)  # view only: the GCS records


def cmd_faults(args: argparse.Namespace) -> int:
    from pivotrig.run.fault_matrix import run_matrix  # start-up: loaded when it runs

    folder = Path(args.scenarios)
    if not folder.is_dir():
        raise RigError(f"faults: {folder}: no such folder of fault scenarios")
    rows = run_matrix(folder, Path(args.out), binary=args.firmware,
                      progress=not args.no_progress)
    failed = [r for r in rows if r["verdict"] != "pass"]
    print(f"{len(rows) - len(failed)} of {len(rows)} faults answered as expected; table in "
          f"{Path(args.out) / 'faults.md'}")
    for r in failed:
        print(f"  FAIL {r['scenario']}: {r['why']}")
    return EXIT_FAIL if failed else 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pivotrig",
                                description="HIL test rig for pivot-wheel drive firmware")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run a scenario against the firmware in lockstep")
    r.add_argument("scenario", help="scenario YAML file")
    r.add_argument("--out", required=True, help="output folder (bag/, report.json, report.png)")
    r.add_argument("--realtime", action="store_true",
                   help="real time instead of lockstep (the firmware keeps its own clock)")
    add_board_args(r)
    r.add_argument("--target", choices=("sitl", "qemu", "board"), default="sitl",
                   help="where the firmware runs: sitl (pivot-sitl, default) or qemu "
                   "(the STM32F405 image build-m4/pivot-m4.elf under qemu-system-arm)")
    r.add_argument("--firmware", help="pivot-sitl binary (default: build/bin/pivot-sitl), or "
                   "with --target qemu the M4 ELF (default: build-m4/pivot-m4.elf)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_can_log_arg(r)
    r.add_argument("--on-firmware-loss", choices=("abort", "restart"),
                   help="when the firmware dies mid-run: abort or restart it and go on "
                   "(default: the scenario's on_firmware_loss, else abort)")
    r.add_argument("--signing-key", help="MAVLink 2 signing key (64 hex digits or @FILE); "
                   "the firmware is started with it and the rig signs")
    add_rt_args(r)
    add_live_args(r)
    r.set_defaults(func=cmd_run)

    s = sub.add_parser("sitl", help="firmware + plant in real time for a ground station")
    s.add_argument("--scenario", help="take firmware and plant settings from this scenario")
    s.add_argument("--mavlink-port", type=int, default=5760)
    s.add_argument("--params", help="parameter storage file")
    s.add_argument("--firmware", help="pivot-sitl binary")
    s.add_argument("--duration", type=float, help="stop after this many seconds")
    s.add_argument("--jig", action="store_true",
                   help="an alignment jig holds the pivots at true 0 until the firmware goes "
                        "limp for a calibration (rehearse `pivotrig calibrate`)")
    s.add_argument("--signing-key", help="MAVLink 2 signing key (64 hex digits or @FILE): "
                   "the firmware accepts only signed MANUAL_CONTROL, COMMAND_LONG, PARAM_SET")
    s.add_argument("--target", choices=("sitl", "board"), default="sitl",
                   help="sitl: start pivot-sitl (default); board: the plant for a board on "
                   "--mavlink/--can (or --profile), which keeps its own firmware; with --live "
                   "the viewer drives and tunes it")
    add_board_args(s)
    add_rt_args(s)
    add_can_log_arg(s)
    add_live_args(s, pace=False)
    s.set_defaults(func=cmd_sitl, own_live_view=True)  # clients drive and tune

    _add_replay_record(sub)

    c = sub.add_parser("calibrate", help="calibrate the pot offsets (guided, per wheel, "
                       "verified, kept on record)")
    _add_calibrate_args(c)
    c.set_defaults(func=cmd_calibrate)

    f = sub.add_parser("faults", help="run the fault matrix: faults.md and faults.json")
    f.add_argument("--out", required=True, help="output folder (faults.md, faults.json, runs/)")
    f.add_argument("--scenarios", default="scenarios/faults",
                   help="folder of fault scenarios (default scenarios/faults)")
    f.add_argument("--firmware", help="pivot-sitl binary (default: build/bin/pivot-sitl)")
    f.add_argument("--no-progress", action="store_true", help="no progress bar")
    f.set_defaults(func=cmd_faults)

    pa = sub.add_parser("params", help="firmware parameters: load an offsets file")
    psub = pa.add_subparsers(dest="params_command", required=True)
    pl = psub.add_parser("load", help="restore offsets saved by `pivotrig calibrate --save` "
                         "(PARAM_SET, then read back)")
    _add_params_args(pl)
    pl.set_defaults(func=cmd_params_load)
    return p


# Commands whose process ends as soon as their outputs are written (see _exit_now).
_QUICK_EXIT = ("run", "replay")


def main(argv: list[str] | None = None) -> int:
    try:
        rc = _main(argv)
    finally:
        timing.dump()
    if argv is None and _COMMAND[0] in _QUICK_EXIT:
        _exit_now(rc)
    return rc


_COMMAND: list[str | None] = [None]  # the command this process's main() runs


def _exit_now(rc: int) -> None:
    """End the `pivotrig` process now: atexit's handlers (the report worker's close,
    logging) and the flush of stdout and stderr, but not the interpreter's teardown of
    every module and object (numpy, rosbags, the run's record: ~0.1-0.3 s after the last
    output of a run). Only for the command line itself (argv None: the console script,
    ``python -m pivotrig.cli``), whose outputs are all closed by then; a caller of main()
    in its own process keeps its interpreter."""
    import atexit  # only here: nothing else of the CLI calls its handlers itself

    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(rc)


def _main(argv: list[str] | None) -> int:
    words = [a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")]
    if words[:1] in (["run"], ["replay"], ["faults"]):
        # start-up: a subcommand loads only what it runs
        from pivotrig.report import worker

        # before the parser (whose choices import the bag and session modules, ~0.2 s):
        # the worker's imports run while this process loads and runs
        worker.start()
    with timing.phase("parse"):
        args = build_parser().parse_args(argv)
    _COMMAND[0] = args.command
    try:
        check_live_args(args)
        with nullcontext() if getattr(args, "own_live_view", False) else live_view(args):
            return int(args.func(args))
    except RigError as e:
        print(f"pivotrig: error: {e}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("pivotrig: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

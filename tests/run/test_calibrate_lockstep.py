"""Pot-offset calibration acceptance (issues 5 and 20) in lockstep: `pivotrig calibrate`'s
own code (cli.calibrate_on: alignment, the firmware's run, per-wheel write-back, records,
check drive) on a run/stepper.py SteppedLink, so the firmware and the jig plant advance
while the rig waits, deterministic and fast. What needs the wall clock (the CLI as a
separate process against `pivot-sitl --realtime` and a plant in real time, end to end)
is in test_calibrate.py.

Plant: true offsets drawn uniformly within +-40 counts, pot noise sigma = 3 counts; an
alignment jig holds the pivots at true 0 until the firmware goes limp for the
calibration (the operator's "align all four wheels straight"), then lets go, so the
polarity move turns them for real (run/calibrate.py JigPlant).
"""

from __future__ import annotations

import math
import os
import re
import sys

import numpy as np
import pytest
import yaml
from _calrig import (
    CRAB_DEG,
    SCENARIO_FOREIGN,
    AligningJig,
    cal_args,
    crab_error_deg,
    crab_seeds,
    jig_plant,
    lockstep_rig,
    read_offsets,
    run_calibrate,
    set_params,
    true_offsets,
)

from pivotrig.cli import main as cli_main
from pivotrig.io.mavlink import MavLink
from pivotrig.protocol import K_C
from pivotrig.run.sitl import SitlProcess

pytestmark = pytest.mark.sitl

SEEDS = range(10)


def test_offsets_within_one_count_over_ten_seeds(sitl_binary, tmp_path, capsys):
    worst = 0.0
    rows = []
    for seed in SEEDS:
        truth = true_offsets(seed)
        params = tmp_path / f"params_{seed}.bin"
        with lockstep_rig(sitl_binary, params, jig_plant(truth, jig=True, seed=seed)) as st:
            rc, out = run_calibrate(st, cal_args(tmp_path, "--no-progress"), capsys)
            assert rc == 0, f"seed {seed}: pivotrig calibrate exit {rc}:\n{out}"
            assert "stored: yes" in out, out
            assert not st.plant.jig, f"seed {seed}: the firmware never went limp"
            got = read_offsets(st.link)
        table = {int(m[1]): (float(m[2]), float(m[3]))
                 for m in re.finditer(r"^\s+(\d)\s+([+-]\d+\.\d+) ± (\d+\.\d+)", out, re.MULTILINE)}
        assert sorted(table) == [1, 2, 3, 4], f"no per-wheel results printed:\n{out}"
        for k in range(4):
            err = got[k] - truth[k]
            worst = max(worst, abs(err))
            assert abs(err) <= 1.0, (
                f"seed {seed} wheel {k + 1}: POT{k + 1}_OFS {got[k]:.2f}, true offset "
                f"{truth[k]:.2f} counts (error {err:+.2f}, limit +-1)\n{out}")
            ofs, sigma = table[k + 1]
            assert ofs == pytest.approx(got[k], abs=0.006), "printed offset != stored"
            # the stated uncertainty is the real one: sigma/sqrt(n) of sigma 3 counts
            assert 0.12 < sigma < 0.3, f"seed {seed} wheel {k + 1}: stated sigma {sigma}"
            assert abs(err) < 5.0 * sigma, (
                f"seed {seed} wheel {k + 1}: error {err:+.2f} is beyond 5x the stated "
                f"uncertainty {sigma}")
        rows.append((seed, [round(g - t, 2) for g, t in zip(got, truth, strict=True)]))
        if seed == SEEDS[0]:
            # stored: a restart on the same file loads the calibrated offsets
            with SitlProcess(binary=sitl_binary, params_file=params) as again:
                link = MavLink(again.mavlink_url)
                try:
                    assert read_offsets(link) == pytest.approx(got, abs=1e-6)
                finally:
                    link.close()
    with capsys.disabled():
        print(f"\ncalibration error (POTk_OFS - truth, counts) per seed: {rows}")
        print(f"worst |error| over {len(SEEDS)} seeds x 4 wheels: {worst:.3f} counts")


def test_a_calibration_in_lockstep_repeats_bit_for_bit(sitl_binary, tmp_path, capsys):
    """The same seed twice: the same offsets, sigmas and noise to the last bit."""
    got = []
    for i in (1, 2):
        truth = true_offsets(3)
        with lockstep_rig(sitl_binary, tmp_path / f"p{i}.bin",
                          jig_plant(truth, jig=True, seed=3)) as st:
            rc, out = run_calibrate(st, cal_args(tmp_path, "--no-progress", "--history-file",
                                                 str(tmp_path / f"h{i}.csv")), capsys)
            assert rc == 0, out
            got.append((read_offsets(st.link), st.n, re.findall(r"[+-]?\d+\.\d+", out)))
    assert got[0] == got[1]


@pytest.mark.parametrize("seed", crab_seeds())
def test_crab_tracks_true_angle_after_calibration(sitl_binary, tmp_path, seed, capsys):
    truth = true_offsets(seed)
    with lockstep_rig(sitl_binary, tmp_path / "before.bin",
                      jig_plant(truth, jig=False, seed=seed)) as st:
        before_mean, _ = crab_error_deg(st)
    with lockstep_rig(sitl_binary, tmp_path / "after.bin",
                      jig_plant(truth, jig=True, seed=seed)) as st:
        rc, out = run_calibrate(st, cal_args(tmp_path, "--no-progress"), capsys)
        assert rc == 0 and "stored: yes" in out, f"pivotrig calibrate exit {rc}:\n{out}"
        after_mean, after_rms = crab_error_deg(st)
    # before: the error is the offset itself (counts / K_C), on the worst wheel > 5 deg
    expected = np.degrees(np.array(truth) / K_C)
    assert np.abs(before_mean).max() > 5.0, (
        f"before calibration: mean |truth - setpoint| {np.abs(before_mean).round(2)} deg, "
        f"offsets {np.round(truth, 1)} counts")
    assert before_mean == pytest.approx(expected, abs=0.6)
    for k in range(4):
        assert abs(after_mean[k]) < 0.5, (
            f"seed {seed} wheel {k + 1}: after calibration the true angle is "
            f"{after_mean[k]:+.3f} deg off the {CRAB_DEG} deg setpoint (RMS {after_rms[k]:.3f})"
            f"\n{out}")
    with capsys.disabled():
        print(f"\nseed {seed} crab {CRAB_DEG} deg: truth - setpoint mean before "
              f"{before_mean.round(2)} deg, after {after_mean.round(3)} deg "
              f"(RMS after {after_rms.round(3)})")


def test_reversed_pot_is_rejected_by_name(sitl_binary, tmp_path, capsys):
    truth = (10.0, -5.0, 20.0, 0.0)
    with lockstep_rig(sitl_binary, tmp_path / "p.bin",
                      jig_plant(truth, jig=True, reversed_wheel=3)) as st:
        rc, out = run_calibrate(st, cal_args(tmp_path, "--no-progress"), capsys)
        assert rc == 1, f"a failed calibration must exit 1, got {rc}:\n{out}"
        lines = [ln for ln in out.splitlines() if ln.strip().startswith("3 ")]
        assert lines and "reversed pot" in lines[0], out
        assert "stored: no" in out and "wheel 3 reversed pot" in out, out
        for k in (1, 2, 4):
            assert any(ln.strip().startswith(f"{k} ") and ln.rstrip().endswith("ok")
                       for ln in out.splitlines()), f"wheel {k} should be ok:\n{out}"
        assert read_offsets(st.link) == [0.0, 0.0, 0.0, 0.0]  # nothing stored


# ---------------------------------------------------------------- issue 20: as pit crews do it


def test_per_wheel_recalibration_keeps_the_other_offsets(sitl_binary, tmp_path, capsys):
    truth = (14.0, -27.0, 33.0, -9.0)
    kept = {"POT1_OFS": 5.5, "POT3_OFS": 7.25, "POT4_OFS": -3.0}  # an earlier calibration's
    with lockstep_rig(sitl_binary, tmp_path / "p.bin", jig_plant(truth, jig=True)) as st:
        set_params(st.link, kept)
        rc, out = run_calibrate(st, cal_args(tmp_path, "--no-progress", "--wheel", "2"), capsys)
        assert rc == 0, out
        assert not st.plant.jig, "the firmware never went limp"
        got = read_offsets(st.link)
    assert got[0] == kept["POT1_OFS"] and got[2] == kept["POT3_OFS"] and got[3] == kept[
        "POT4_OFS"], f"untouched wheels changed: {got}\n{out}"
    assert abs(got[1] - truth[1]) <= 1.0, f"POT2_OFS {got[1]:.2f}, truth {truth[1]}\n{out}"
    assert "stored: yes (POT2_OFS = " in out and "(not named: kept +7.25)" in out, out
    rows = (tmp_path / "history.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[1].split(",")[3] == "2", rows  # header + wheel 2 only


def test_history_appends_and_plots(sitl_binary, tmp_path, capsys):
    truth = (10.0, -12.0, 6.0, 25.0)
    with lockstep_rig(sitl_binary, tmp_path / "p.bin", jig_plant(truth, jig=True)) as st:
        for extra in ((), ("--wheel", "4")):
            rc, out = run_calibrate(st, cal_args(tmp_path, "--no-progress", *extra), capsys)
            assert rc == 0, out
    png = tmp_path / "h.png"
    capsys.readouterr()
    rc = cli_main(["calibrate", "--history", "--history-file", str(tmp_path / "history.csv"),
                   "--plot", str(png)])
    out = capsys.readouterr().out
    assert rc == 0, out
    rows = [ln for ln in out.splitlines() if "test-bot" in ln]
    assert [int(ln.split()[3]) for ln in rows] == [1, 2, 3, 4, 4], out
    assert "(5 stored offsets)" in out, out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_offset_moved_beyond_cal_warn_delta_is_flagged(sitl_binary, tmp_path, capsys,
                                                        monkeypatch):
    truth = (10.0, -12.0, 6.0, 25.0)
    hist = tmp_path / "history.csv"
    hist.write_text("time,robot,firmware_version,wheel,offset_counts,sigma_counts,noise_counts,"
                    "verdict,stored\n2026-03-01T10:00:00+00:00,test-bot,0.1.0,4,-6.0,0.2,3.0,"
                    "ok,1\n")
    # the operator presses Enter once aligned, then closes the terminal (no answer): a
    # pipe, as the real-time version's subprocess had on its stdin
    r, w = os.pipe()
    os.write(w, b"\n")
    os.close(w)
    with open(r) as stdin, lockstep_rig(sitl_binary, tmp_path / "p.bin",
                                         jig_plant(truth, jig=True)) as st:
        monkeypatch.setattr(sys, "stdin", stdin)
        set_params(st.link, {"POT4_OFS": -6.0})
        # no --yes: the operator is asked and (stdin closed) does not confirm
        rc, out = run_calibrate(st, [a for a in cal_args(tmp_path, "--no-progress", "--wheel",
                                                         "4") if a != "--yes"], capsys)
        assert rc == 1, out
        assert re.search(r"wheel 4 moved 3[0-2] counts since 2026-03-01T10:00:00\+00:00", out), out
        assert "check the pot coupling" in out and "stored: no" in out, out
        assert read_offsets(st.link)[3] == -6.0, "a declined offset was stored"
        st.plant.jig, st.plant._zeros = True, 0  # the operator aligns the wheels again
        rc, out = run_calibrate(st, cal_args(tmp_path, "--no-progress", "--wheel", "4"), capsys)
        assert rc == 0 and "wheel 4 moved" in out and "stored: yes" in out, out
        assert abs(read_offsets(st.link)[3] - truth[3]) <= 1.0


def test_sampling_waits_until_the_pots_are_still(sitl_binary, tmp_path, capsys):
    truth = (10.0, -12.0, 6.0, 25.0)
    plant = jig_plant(truth, jig=True, plant_cls=AligningJig)
    with lockstep_rig(sitl_binary, tmp_path / "p.bin", plant) as st:
        st.tick(200)  # the robot has been on for a second when the operator starts
        rc, out = run_calibrate(st, cal_args(tmp_path), capsys)  # with the readout
        assert rc == 0, out
    released = plant.released_t_s
    assert released is not None, "the firmware never went limp"
    # the firmware's calibration (it goes limp at its start) began after the wheel stopped
    assert released > AligningJig.ALIGN_S, (
        f"sampling started at plant t = {released:.2f} s, wheel 3 moved until "
        f"{AligningJig.ALIGN_S} s\n{out}")
    # the readout, off a terminal: lines of four wheels' counts and estimates
    lines = [ln for ln in out.splitlines() if ln.startswith("w1 ")]
    assert len(lines) >= 2, out
    assert all(re.search(r"w4 +\d+ +[+-]\d+\.\d°", ln) for ln in lines), lines
    first_w3 = float(re.search(r"w3 +\d+ +([+-]\d+\.\d)°", lines[0])[1])
    assert first_w3 > 3.0, f"wheel 3 should read its misalignment first: {lines[0]}"


def test_refuses_while_driving(sitl_binary, tmp_path, capsys):
    truth = (10.0, -12.0, 6.0, 25.0)
    with lockstep_rig(sitl_binary, tmp_path / "p.bin", jig_plant(truth, jig=True)) as st:
        # the sticks held forward stay the firmware's input (FS_LINK_MS: no link loss while
        # the calibration looks); the jig holds wheel 4 (6.8 deg off in the firmware's
        # eyes): STALL_CMD 1 and STALL_MS keep the stall rules from setting the drive to 0
        set_params(st.link, {"FS_LINK_MS": 5000.0, "STALL_MS": 10000.0, "STALL_CMD": 1.0})
        st.link.manual_control(0.0, 0.0, 0.0)  # the sticks at rest first (boot wait)
        st.link.poll(0.05)
        st.link.manual_control(0.0, 0.5, 0.0)
        t_end = st.link.clock() + 1.0
        while not any(st.drive) and st.link.clock() < t_end:
            st.link.poll(0.02)
        assert any(st.drive), "the robot never drove"
        rc, out = run_calibrate(st, cal_args(tmp_path, "--no-progress"), capsys)
        assert rc == 2, out
        assert "refused: the robot is driving (drive command" in out, out
        assert st.plant.jig, "a calibration started while driving"
        assert read_offsets(st.link) == [0.0] * 4
    assert not (tmp_path / "history.csv").exists()


def test_verify_drive_catches_a_swapped_pot_pair(sitl_binary, tmp_path, capsys):
    """Pots of wheels 2 and 3 wired to each other's inputs: the calibration passes (all
    four move together), the check drive names both wheels and says swapped."""
    truth = (10.0, -12.0, 6.0, 25.0)
    with lockstep_rig(sitl_binary, tmp_path / "p.bin",
                      jig_plant(truth, jig=True, faults=(("pot_swap", 2, 3),))) as st:
        args = [a if a != "--no-verify" else "--verify"
                for a in cal_args(tmp_path, "--no-progress")]
        rc, out = run_calibrate(st, args, capsys)
    assert "stored: yes" in out, out
    assert rc == 1, f"a failed check drive must exit 1, got {rc}:\n{out}"
    assert "pots of wheels 2 and 3 swapped" in out, out
    assert re.search(r"^\s+2\s+FAIL: wheel 2 ", out, re.MULTILINE), out
    assert re.search(r"^\s+3\s+FAIL: wheel 3 ", out, re.MULTILINE), out
    for k in (1, 4):
        assert re.search(rf"^\s+{k}\s+(\S+\s+){{6}}\s*ok", out, re.MULTILINE), out
    assert "verify: FAILED (wheel 2, wheel 3)" in out, out


def test_the_check_drive_turns_the_named_wheels(sitl_binary, tmp_path, capsys):
    """Wheel 3 recalibrated after a repair: the check drive turns wheel 3 alone."""
    truth = (10.0, -12.0, 6.0, 25.0)
    with lockstep_rig(sitl_binary, tmp_path / "p.bin", jig_plant(truth, jig=True)) as st:
        rc, out = run_calibrate(st, [a if a != "--no-verify" else "--verify" for a in cal_args(
            tmp_path, "--wheel", "3")], capsys)
    assert rc == 0, out
    assert "stored: yes (POT3_OFS = " in out, out
    assert "verify wheel 3: wiring" in out and not re.search(r"verify wheel [124]", out), out
    rows = [ln.split()[0] for ln in out[out.index("verify (wheels"):].splitlines()[2:-1]]
    assert rows == ["3"], out
    assert "verify: ok, every pivot went where it was sent" in out, out


def test_verify_drive_reports_errors_and_catches_a_reversed_pot(sitl_binary, tmp_path,
                                                                capsys):
    """A healthy robot passes the check drive, each pivot settling at its targets (the
    truth too); a pot then remounted the other way round on wheel 4 fails it by name."""
    from pivotrig.run.calverify import ANGLES_DEG, verify_drive

    truth = (-18.0, 22.0, 9.0, -30.0)
    with lockstep_rig(sitl_binary, tmp_path / "p.bin", jig_plant(truth, jig=True)) as st:
        rc, out = run_calibrate(st, cal_args(tmp_path, "--no-progress"), capsys)
        assert rc == 0, out
        plant = st.plant
        truth_at: list[list[float]] = []
        rep = verify_drive(st.link, wheels=(2,), progress=None,
                           on_settled=lambda: truth_at.append(
                               [math.degrees(a) for a in plant.angle_rad]))
        assert rep.ok, rep
        (chk,) = rep.wheels
        assert [s.target_deg for s in chk.steps] == list(ANGLES_DEG)
        for s, t in zip(chk.steps, truth_at, strict=True):
            assert abs(s.error_deg) <= 2.0 and s.direction_ok, chk
            # calibrated: the true angle is where the firmware believes it is
            assert abs(t[1] - s.target_deg) < 1.0, (s, t)
            assert all(abs(t[j]) < 1.0 for j in (0, 2, 3)), t  # the others stayed
        # the nudges turn wheel 2's own estimate; the limp ones only wobble by their
        # filtered pot noise (two differences of ~0.3 deg each)
        assert chk.response_deg[1] > 3.0 and all(
            abs(chk.response_deg[j]) < 2.0 for j in (0, 2, 3)), chk.response_deg
        plant.inject_fault("pot_reversed", 4, plant.t_s)
        rep = verify_drive(st.link, wheels=(1, 4), progress=None)
    one, four = rep.wheels
    assert one.ok, one
    assert not rep.ok and not four.ok
    assert "reversed pot" in four.problem and four.steps == [], four


def test_params_load_refuses_cut_foreign_and_out_of_range_files(sitl_binary, tmp_path,
                                                                 capsys):
    """`pivotrig params load` checks the whole file first: a clear error naming the file
    for each bad one, and nothing is written to the firmware."""
    truth = (-22.0, 8.0, 17.0, -35.0)
    saved = tmp_path / "offsets.yaml"
    with lockstep_rig(sitl_binary, tmp_path / "p.bin", jig_plant(truth, jig=True)) as st:
        rc, out = run_calibrate(st, cal_args(tmp_path, "--no-progress", "--save", str(saved)),
                                capsys)
        assert rc == 0, out
    doc = yaml.safe_load(saved.read_text())
    text = saved.read_text()
    cut = tmp_path / "cut.yaml"
    cut.write_text(text[: text.index("wheels:")])  # cut after the offsets
    bad_value = tmp_path / "bad.yaml"
    bad_value.write_text(text.replace(f"POT3_OFS: {doc['offsets']['POT3_OFS']}",
                                      "POT3_OFS: 900"))
    assert bad_value.read_text() != text
    with SitlProcess(binary=sitl_binary, params_file=tmp_path / "fresh.bin") as proc:
        link = MavLink(proc.mavlink_url)
        try:
            set_params(link, {"POT1_OFS": 1.0, "POT2_OFS": 2.0, "POT3_OFS": 3.0,
                              "POT4_OFS": 4.0})
            for path, why in ((cut, "cut short"), (SCENARIO_FOREIGN, "not a pivotrig offsets "
                                                   "file"),
                              (bad_value, "offsets.POT3_OFS: 900 is outside")):
                capsys.readouterr()
                rc = cli_main(["params", "load", str(path), "--url", proc.mavlink_url])
                cap = capsys.readouterr()
                out = cap.out + cap.err
                assert rc == 2, f"{path.name}: exit {rc}\n{out}"
                assert f"{path}: " in out and why in out, out
                assert read_offsets(link) == [1.0, 2.0, 3.0, 4.0], path.name
        finally:
            link.close()

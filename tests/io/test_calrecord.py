"""The offsets file and the calibration history (io/calrecord.py), without a firmware."""

from __future__ import annotations

import pytest

from pivotrig.io.calrecord import (
    Measured,
    OffsetsFileError,
    OffsetsRecord,
    append_history,
    last_stored,
    load_offsets,
    read_history,
    save_offsets,
)

REC = OffsetsRecord("bot", "2026-12-15T11:00:00+00:00", "0.1.0",
                    {"POT1_OFS": 12.5, "POT2_OFS": -3.25, "POT3_OFS": 0.0, "POT4_OFS": 40.125},
                    [Measured(1, 12.5, 0.17, 3.0), Measured(4, 40.125, 0.2, 2.9)])


def test_round_trip(tmp_path):
    path = tmp_path / "o.yaml"
    save_offsets(path, REC)
    got = load_offsets(path)
    assert got.offsets == REC.offsets and got.robot == "bot" and got.time == REC.time
    assert [(w.wheel, w.offset_counts, w.sigma_counts) for w in got.wheels] == [
        (1, 12.5, 0.17), (4, 40.125, 0.2)]


def test_every_cut_is_caught(tmp_path):
    path = tmp_path / "o.yaml"
    save_offsets(path, REC)
    text = path.read_text()
    cut = tmp_path / "cut.yaml"
    for n in range(len(text.rstrip("\n"))):
        cut.write_text(text[:n])
        with pytest.raises(OffsetsFileError, match=str(cut)):
            load_offsets(cut)


@pytest.mark.parametrize("text,why", [
    ("name: kf_noise\nduration_s: 8.0\n", "not a pivotrig offsets file"),
    ("- 1\n- 2\n", "not a pivotrig offsets file"),
    ("pivotrig_offsets: 2\nend: pivotrig_offsets\n", "version 2"),
    ("pivotrig_offsets: 1\nrobot: x\nend: pivotrig_offsets\n", "missing key(s) firmware_version"),
    ("pivotrig_offsets: 1\ncolour: red\nend: pivotrig_offsets\n", "unknown key(s) colour"),
    ("pivotrig_offsets: [1\n", "not valid YAML"),
])
def test_foreign_or_broken_files_are_named(tmp_path, text, why):
    path = tmp_path / "x.yaml"
    path.write_text(text)
    with pytest.raises(OffsetsFileError, match=f"{path}: .*{why}".replace("(", r"\(").replace(
            ")", r"\)")):
        load_offsets(path)


def test_bad_values_name_their_key(tmp_path):
    path = tmp_path / "o.yaml"
    save_offsets(path, REC)
    text = path.read_text()
    for old, new, why in (("POT2_OFS: -3.25", "POT2_OFS: 250", "offsets.POT2_OFS: 250"),
                          ("POT2_OFS: -3.25", "POT2_OFS: .nan", "offsets.POT2_OFS: expected"),
                          ("{wheel: 4,", "{wheel: 5,", "wheels[1].wheel: must be 1..4")):
        path.write_text(text.replace(old, new))
        with pytest.raises(OffsetsFileError, match=why.replace("[", r"\[").replace("]", r"\]")):
            load_offsets(path)


def test_history_appends_and_keeps_the_last_stored(tmp_path):
    path = tmp_path / "h" / "history.csv"
    append_history(path, "bot", "2026-01-01T00:00:00+00:00", "0.1.0",
                   [Measured(1, 5.0, 0.2, 3.0), Measured(2, -4.0, 0.2, 3.0)])
    append_history(path, "bot", "2026-02-01T00:00:00+00:00", "0.1.0",
                   [Measured(1, 7.0, 0.2, 3.0, "ok", stored=False)])
    append_history(path, "other", "2026-03-01T00:00:00+00:00", "0.1.0", [Measured(1, 9.0, 0.2, 3)])
    rows = read_history(path, robot="bot")
    assert [(r.m.wheel, r.m.offset_counts, r.m.stored) for r in rows] == [
        (1, 5.0, True), (2, -4.0, True), (1, 7.0, False)]
    last = last_stored(rows)
    assert last[1].m.offset_counts == 5.0 and last[1].time.startswith("2026-01")
    assert len(read_history(path)) == 4
    path.write_text("a,b\n1,2\n")
    with pytest.raises(OffsetsFileError, match="not a pivotrig calibration history"):
        read_history(path)

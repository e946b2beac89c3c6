"""Every drive mode end to end in SITL lockstep (issue 3): one scenario per mode and bias
under scenarios/, each with its expectations (turn radius against the steering law,
direction, arc limit), plus DO_SET_MODE with a bad mode or orientation.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from pivotrig.errors import ScenarioError
from pivotrig.io.mavlink import MavLink
from pivotrig.io.scenario import FLAGS, load_scenario
from pivotrig.protocol import mav
from pivotrig.report import evaluate as report
from pivotrig.run.lockstep import run_scenario
from pivotrig.run.sitl import SitlProcess

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
MODE_SCENARIOS = ["snake_x", "snake_y", "auto_x", "auto_y", "tank_x", "tank_y", "swerve",
                  "crab_orient2", "mode_switch"]
SOFT_LIMIT_DEG = 130.0  # ARC_LIM_DEG default

pytestmark = pytest.mark.sitl


@pytest.mark.parametrize("name", MODE_SCENARIOS)
def test_mode_scenario_passes(name, tmp_path, sitl_binary):
    scn = load_scenario(SCENARIOS / f"{name}.yaml")
    result, rep = run_scenario(scn, tmp_path / name, progress=False, binary=str(sitl_binary))
    failed = [f"{e['name']}: {e['detail']}" for e in rep["expectations"] if not e["passed"]]
    assert rep["passed"], f"{name}: " + "; ".join(failed) + f" (outputs in {tmp_path / name})"
    tel = result.record.arrays()["telemetry"]
    sp = np.degrees(tel["setpoint"])
    assert np.abs(sp).max() <= SOFT_LIMIT_DEG + 1e-3, (
        f"{name}: setpoint {np.abs(sp).max():.3f} deg beyond the soft limit")
    if not scn.events:
        assert np.isin(tel["mode"], [scn.firmware.mode_id]).all(), f"{name}: mode changed"
    if name == "mode_switch":
        # drive held while the pivots travel 90 deg to the outboard centres, then resumed
        t = tel["time_us"] * 1e-6
        held = (t >= 1.0) & (t < 1.1)
        assert (tel["flags"][held] & FLAGS["drive_interlock"]).all()
        assert np.all(tel["drive"][held] == 0.0)
        later = t >= 2.0
        assert np.abs(tel["drive"][later]).min() > 0.25
        assert (tel["mode"][later] == 2).all() and (tel["orientation"][later] == 2).all()
    if "turn_radius" in scn.expect:
        # the radius check can fail: the same run judged for a robot 15% longer
        fw = dataclasses.replace(scn.firmware, params={"GEO_BASE_IN": 16.1, "GEO_TRACK_IN": 11.5})
        wrong = report.evaluate(dataclasses.replace(scn, firmware=fw), result.record.arrays())
        verdict = next(e for e in wrong["expectations"] if e["name"] == "turn_radius")
        assert not verdict["passed"], f"{name}: turn_radius passed for the wrong geometry"
    if name == "auto_y":
        # the hard turn is limited: outside-front pivot (relative front-left of a right
        # turn; orientation 4: wheel 2) held at the soft limit, flagged while it limits
        turning = tel["time_us"] >= 2.0e6
        assert (tel["flags"][turning] & FLAGS["arc_limit"]).all(), "arc_limit not held"
        assert np.abs(sp[turning, 1]).min() == pytest.approx(SOFT_LIMIT_DEG, abs=0.01)
        straight = tel["time_us"] < 1.5e6
        assert not (tel["flags"][straight] & FLAGS["arc_limit"]).any()
    if name.startswith("tank"):
        cp = [0.0] * 4 if name == "tank_x" else [90.0, -90.0, 90.0, -90.0]
        assert np.allclose(sp[5:], cp, atol=1e-3), f"{name}: pivots left their CP"


def test_bad_mode_in_a_scenario_names_file_and_key(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("name: bad\nduration_s: 1\nfirmware: {mode: snake, orientation: 5}\n"
                    "events:\n  - {t_s: 0.5, mode: drift}\n")
    with pytest.raises(ScenarioError) as e:
        load_scenario(path)
    text = str(e.value)
    assert str(path) in text
    assert "firmware.orientation" in text and "events[0].mode" in text
    path.write_text("name: bad\nduration_s: 1\nexpect:\n  turn_radius: {tol_frac: 0.03}\n")
    with pytest.raises(ScenarioError, match=r"expect\.turn_radius\.x: missing"):
        load_scenario(path)
    path.write_text("name: bad\nduration_s: 1\nexpect:\n  turn_radius: {x: 2}\n")
    with pytest.raises(ScenarioError, match=r"expect\.turn_radius\.x"):
        load_scenario(path)


def _status(link: MavLink):
    link.command_long(mav.MAV_CMD_REQUEST_MESSAGE, 55000.0)
    st = link.recv_match("PIVOT_STATUS", 3.0)
    assert st is not None, "no PIVOT_STATUS after MAV_CMD_REQUEST_MESSAGE"
    return st.mode, st.orientation


def _set_mode(link: MavLink, mode: float, orientation: float) -> int:
    link.command_long(mav.MAV_CMD_DO_SET_MODE, 1.0, float(mode), float(orientation))
    ack = link.recv_match("COMMAND_ACK", 3.0,
                          cond=lambda m: m.command == mav.MAV_CMD_DO_SET_MODE)
    assert ack is not None, f"no COMMAND_ACK for DO_SET_MODE({mode}, {orientation})"
    return ack.result


def test_do_set_mode_denies_bad_mode_or_orientation(sitl_binary):
    with SitlProcess(binary=sitl_binary, lockstep=False) as sitl:
        link = MavLink(sitl.mavlink_url)
        try:
            link.heartbeat()
            assert _status(link) == (1, 1)
            for mode in (1, 2, 3, 4, 5):  # every drive mode is accepted
                assert _set_mode(link, mode, 0) == mav.MAV_RESULT_ACCEPTED, f"mode {mode}"
                assert _status(link) == (mode, 1)
            assert _set_mode(link, 2, 3) == mav.MAV_RESULT_ACCEPTED
            assert _status(link) == (2, 3)
            for mode, orient in [(6, 1), (0, 1), (2.5, 1), (math.nan, 1), (-1, 2),
                                 (3, 5), (3, 1.5), (3, math.nan), (3, -2)]:
                assert _set_mode(link, mode, orient) == mav.MAV_RESULT_DENIED, (
                    f"DO_SET_MODE({mode}, {orient}) not denied")
                assert _status(link) == (2, 3), (
                    f"DO_SET_MODE({mode}, {orient}) changed mode/orientation")
        finally:
            link.close()

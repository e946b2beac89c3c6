"""MAV_CMD_INJECT_FAILURE (sim/inject.py and the firmware's table, app_mavlink.c): the
plant side of a SIM_FAULT_REQ, and end to end in lockstep: a scenario's
``command: inject_failure`` reaches the firmware, which stages the fault on the plant,
and the bag's /diagnostics holds the ack, the firmware's text and the rig's."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from pivotrig.io.bag_read import read_bag
from pivotrig.io.scenario import PlantConfig, parse_scenario
from pivotrig.protocol import FLAGS, SIM_FAULTS, codec, mav
from pivotrig.run.lockstep import run_scenario
from pivotrig.sim.inject import stage_request
from pivotrig.sim.plant import Plant

FAULTS = Path(__file__).resolve().parents[2] / "scenarios" / "faults"
MAG, MOTOR = mav.FAILURE_UNIT_SENSOR_MAG, mav.FAILURE_UNIT_SYSTEM_MOTOR


def _req(fault: str, wheel: int, unit: int, ftype: int) -> bytes:
    return codec("SIM_FAULT_REQ").encode_raw((SIM_FAULTS[fault], wheel, unit, ftype))


def _step(plant: Plant, n: int) -> list[list[int]]:
    out = []
    for _ in range(n):
        plant.step([0.0, 0.6, 0.0, 0.0], [0.0] * 4, 0.005)
        out.append(plant.pot_counts())
    return out


def test_a_request_stages_the_kind_now_and_ok_ends_it():
    plant = Plant(PlantConfig(pot_noise_counts=0.0), 1)
    _step(plant, 20)
    text = stage_request(plant, _req("pot_stuck", 2, MAG, mav.FAILURE_TYPE_STUCK))
    assert text == f"rig: INJECT_FAILURE unit 2 type 2: pot_stuck on wheel 2 at t={plant.t_s:.3f} s"
    stuck = _step(plant, 40)
    assert len({c[1] for c in stuck}) == 1, "pot 2 must freeze while its pivot turns"
    assert abs(plant.angle_rad[1]) > 0.2
    text = stage_request(plant, _req("clear", 2, MAG, mav.FAILURE_TYPE_OK))
    assert "1 fault(s) ended on wheel 2" in text, text
    moving = _step(plant, 10)
    assert len({c[1] for c in moving}) > 1, "after OK the pot reads the pivot again"


def test_instance_0_is_every_wheel_and_an_unknown_code_is_ignored_and_said():
    plant = Plant(PlantConfig(pot_noise_counts=0.0), 1)
    assert "drive_fail on every wheel" in stage_request(
        plant, _req("drive_fail", 0, MOTOR, mav.FAILURE_TYPE_OFF))
    assert len(plant.faults.mech_faults) == 4
    bad = codec("SIM_FAULT_REQ").encode_raw((11, 9, MAG, 1))
    assert "wheel 9 not known, ignored" in stage_request(plant, bad)
    assert "fault 99" in stage_request(plant, codec("SIM_FAULT_REQ").encode_raw((99, 1, 2, 1)))


@pytest.mark.sitl
def test_inject_failure_in_lockstep_stalls_and_is_logged_in_diagnostics(sitl_binary, tmp_path):
    """pot_stuck_crab without its scripted fault; instead the rig sends INJECT_FAILURE
    (unit SENSOR_MAG, type STUCK, instance 2) at 1.0 s, and a malformed one (unit 9) at
    0.5 s: the stall is declared as for the scripted fault, the bad one is refused."""
    path = FAULTS / "pot_stuck_crab.yaml"
    data = copy.deepcopy(yaml.safe_load(path.read_text()))
    data["events"] = [
        {"t_s": 0.5, "command": "inject_failure", "unit": 9, "type": 1, "instance": 1},
        {"t_s": 1.0, "command": "inject_failure", "unit": int(MAG),
         "type": int(mav.FAILURE_TYPE_STUCK), "instance": 2}]
    scn = parse_scenario(data, str(path))
    result, rep = run_scenario(scn, tmp_path / "o", progress=False, binary=str(sitl_binary))
    tel = result.record.arrays()["telemetry"]
    t = tel["time_us"] * 1e-6
    stall = (tel["flags"] & FLAGS["stall_2"]) != 0
    assert not stall[t < 1.0].any()
    at = float(t[stall][0])
    assert 1.15 <= at <= 1.25, at  # as the scripted pot_stuck (test_fault_matrix)
    assert np.all(tel["steer"][stall & (t > at + 0.005)][:, 1] == 0.0)
    msgs = read_bag(tmp_path / "o" / "bag")
    diag = [(t_ns / 1e9, m.status[0].name, m.status[0].message)
            for t_ns, m in msgs["/diagnostics"]]
    texts = {msg for _, name, msg in diag if name.endswith("statustext")}
    assert "INJECT_FAILURE: pot_stuck, wheel 2" in texts, texts
    assert "INJECT_FAILURE refused: unknown unit 9" in texts, texts
    assert any(m.startswith("rig: INJECT_FAILURE unit 2 type 2: pot_stuck on wheel 2 at t=1.0")
               for m in texts), texts
    acks = [msg for _, name, msg in diag if name.endswith("command_ack")
            and msg.startswith(f"command {mav.MAV_CMD_INJECT_FAILURE} ")]
    assert acks == [f"command 420 result {mav.MAV_RESULT_UNSUPPORTED}",
                    f"command 420 result {mav.MAV_RESULT_ACCEPTED}"], acks

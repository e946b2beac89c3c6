"""MAV_CMD_INJECT_FAILURE on the plant's side.

The SITL firmware accepts the command, maps its failure unit and type to a catalogue
kind (its table, app_mavlink.c; docs/internals.md) and sends the kind in a CAN
SIM_FAULT_REQ. ``stage_request`` stages it on the plant at the plant's time, for the
rest of the run, or (PIVOT_SIM_FAULT_CLEAR, FAILURE_TYPE_OK) ends that unit's faults.
The lockstep runner and the real-time plant both call it when the frame arrives.
"""

from __future__ import annotations

from pivotrig.io.fault_catalogue import INJECT_CLEARS, inject_params
from pivotrig.protocol import SIM_FAULTS, codec
from pivotrig.sim.plant import Plant

_NAMES = {v: k for k, v in SIM_FAULTS.items()}  # 2 -> "pot_stuck", 0 -> "clear"
_codec = None


def stage_request(plant: Plant, data: bytes) -> str:
    """Stage the SIM_FAULT_REQ payload data on plant now; what was done, for a log."""
    global _codec
    if _codec is None:
        _codec = codec("SIM_FAULT_REQ")
    fault, wheel, unit, ftype = _codec.decode_raw(data)
    at = f"at t={plant.t_s:.3f} s"
    name = _NAMES.get(fault)
    wheels = [wheel] if 1 <= wheel <= 4 else [1, 2, 3, 4]
    where = f"wheel {wheel}" if len(wheels) == 1 else "every wheel"
    if name is None or wheel > 4:
        return f"rig: SIM_FAULT_REQ fault {fault} wheel {wheel} not known, ignored {at}"
    if name == "clear":
        kinds = INJECT_CLEARS.get(unit, ())
        n = sum(plant.end_faults(kinds, w, plant.t_us) for w in wheels)
        return f"rig: INJECT_FAILURE unit {unit} OK: {n} fault(s) ended on {where} {at}"
    params = inject_params(name)
    for w in wheels:
        plant.inject_fault(name, w, plant.t_s, None, params)
    shown = ", ".join(f"{k}={v:g}" for k, v in params.items())
    return (f"rig: INJECT_FAILURE unit {unit} type {ftype}: {name} on {where} {at}"
            + (f" ({shown})" if shown else ""))

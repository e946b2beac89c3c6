"""The fault catalogue (issue 17): every fault kind a scenario event may stage, the
parameters it takes, where it is applied and what the firmware is expected to do.

A leaf module (data only): scenario validation builds its parsers from ``KINDS``, the
plant and the lockstep runner apply the kinds, ``pivotrig faults`` and the docs read the
expected answers. docs/internals.md ("Fault catalogue") is the prose form of this table.
"""

from __future__ import annotations

from dataclasses import dataclass, field

REQUIRED = object()  # a parameter without a default


@dataclass(frozen=True)
class Param:
    """One numeric parameter of a fault kind: a value in [lo, hi] (lo excluded if lo_open)."""

    lo: float | None
    hi: float | None
    default: object = REQUIRED
    lo_open: bool = False
    integer: bool = False
    doc: str = ""


@dataclass(frozen=True)
class Kind:
    """wheel: "required", "forbidden" or "optional" (shove: a pivot or the chassis).
    where: "plant" (the virtual robot), "can" / "mavlink" (the rig's links), "process".
    detect: the PIVOT_STATUS flag the firmware must raise ("{k}" = the wheel) or a counter
    ("counter:NAME"); None if the firmware cannot detect it (the harm is measured).
    within_s: the time the firmware has to detect it, from the fault's onset."""

    where: str
    wheel: str
    what: str
    answer: str
    params: dict[str, Param] = field(default_factory=dict)
    detect: str | None = None
    within_s: float | None = None


_POT_FAULT = "pot fault: that pivot and every drive motor stopped"
_CAN_LOSS = "CAN loss after FS_CAN_MS: every motor command zero"
_STALL = ("stall: a steering command that does not move the pot turns that steering motor "
          "off (the travel rule at once, else after STALL_MS)")
_BOOT_WAIT = ("from boot no motor command (steer and drive 0, boot_wait) until a "
              "MANUAL_CONTROL with the sticks near zero: no lurch")
_PCT = Param(0.0, 100.0, default=100.0, doc="percent of the messages or frames")

KINDS: dict[str, Kind] = {
    # ---------------------------------------------------------------- pots (the plant)
    "pot_open": Kind("plant", "required", "the pot reads 0 (wire open)",
                     _POT_FAULT, detect="pot_fault_{k}", within_s=0.01),
    "pot_short": Kind("plant", "required", "the pot reads 1023 (wiper shorted)",
                      _POT_FAULT, detect="pot_fault_{k}", within_s=0.01),
    "pot_stuck": Kind("plant", "required", "the reading freezes at its value at onset",
                      _STALL, detect="stall_{k}", within_s=0.6),
    "pot_noise": Kind("plant", "required", "extra Gaussian noise on the reading",
                      "not detected: the filter's gate rejects the outliers; tracking error "
                      "measured", {"sigma_counts": Param(0.0, 200.0, lo_open=True,
                                                        doc="standard deviation, counts")}),
    "pot_drift": Kind("plant", "required", "the offset ramps (a worn pot); it keeps the "
                      "offset reached when the fault ends",
                      "not detected: the pivot settles off by the drift (counts / K_C), the "
                      "setpoints stay inside the soft limits",
                      {"counts_per_s": Param(-100.0, 100.0, doc="counts per second")}),
    "pot_gain": Kind("plant", "required", "a scale error about the centre (512)",
                     "not detected: the pivot settles at setpoint / gain",
                     {"gain": Param(0.5, 2.0, doc="reading = 512 + gain (true - 512)")}),
    "pot_intermittent": Kind("plant", "required", "open (reads 0) for random short windows "
                             "(seeded from plant.seed)",
                             "pot fault in each window: that pivot and drive stopped",
                             {"rate_hz": Param(0.0, 50.0, default=4.0, lo_open=True,
                                               doc="windows per second (mean)"),
                              "window_ms": Param(1.0, 500.0, default=20.0,
                                                 doc="length of each window")},
                             detect="pot_fault_{k}", within_s=None),
    "pot_delay": Kind("plant", "required", "the reading arrives late",
                      "not detected: tracking error measured",
                      {"ms": Param(0.0, 1000.0, lo_open=True, doc="delay, milliseconds")}),
    # ---------------------------------------------------------------- CAN (the runner)
    "can_drop": Kind("can", "forbidden", "no frame in either direction",
                     _CAN_LOSS, detect="can_loss", within_s=0.06),
    "can_bus_off": Kind("can", "forbidden", "bus off: all traffic gone",
                        _CAN_LOSS, detect="can_loss", within_s=0.06),
    "can_loss_pct": Kind("can", "forbidden", "each frame (pots to the firmware, commands to "
                         "the plant) dropped with probability pct, seeded",
                         "not a CAN loss unless FS_CAN_MS passes without a pot frame; a lost "
                         "command frame is held by the motor controller",
                         {"pct": Param(0.0, 100.0, lo_open=True, doc="percent of frames")}),
    "can_corrupt": Kind("can", "forbidden", "bits flipped in POT_FEEDBACK payloads, the frame "
                        "still well formed (id, length)",
                        "a frame with a signal outside its DBC range (0..1023) is rejected "
                        "and counted in can_bad_frame; one inside it passes to the filter",
                        {"bits": Param(1, 64, default=1, integer=True,
                                       doc="bits flipped per corrupted frame"),
                         "pct": _PCT},
                        detect="counter:can_bad_frame", within_s=0.0),
    "can_latency": Kind("can", "forbidden", "every frame (both ways) late by ms + U(0, jitter)",
                        "not detected: tracking error measured",
                        {"ms": Param(0.0, 1000.0, lo_open=True, doc="latency, milliseconds"),
                         "jitter_ms": Param(0.0, 1000.0, default=0.0,
                                            doc="extra uniform latency, milliseconds")}),
    # ---------------------------------------------------------------- motors and mechanics
    "pivot_stall": Kind("plant", "required", "the pivot is jammed (cannot move)",
                        _STALL + ", until cleared", detect="stall_{k}", within_s=0.6),
    "steer_weak": Kind("plant", "required", "steering torque (so its top rate) scaled down",
                       "not detected unless too weak to move: tracking error measured",
                       {"scale": Param(0.0, 1.0, lo_open=True, doc="torque factor")}),
    "drive_fail": Kind("plant", "required", "the wheel's drive motor is dead (wheel rolls free)",
                       "not detected: heading drift and path error measured"),
    "pivot_bind": Kind("plant", "required", "friction raised: commands below it do not move "
                       "the pivot, larger ones move it slower; never a stall by itself",
                       "not detected: tracking error measured",
                       {"friction": Param(0.0, 0.9, lo_open=True,
                                          doc="command fraction friction eats")}),
    "backlash": Kind("plant", "required", "a dead zone between steering motor and pivot: on a "
                     "reversal the motor turns deg before the pivot follows",
                     "not detected: tracking error measured; the pivots stay within +-135 deg",
                     {"deg": Param(0.0, 20.0, lo_open=True, doc="total play, degrees")}),
    "shove": Kind("plant", "optional", "with wheel: a torque impulse on that pivot (a rate "
                  "kick); without: a push displacing the chassis",
                  "not detected: the pivot is steered back (tracking error measured) or the "
                  "path error is measured; the pivots stay within +-135 deg",
                  {"rate_rads": Param(-50.0, 50.0, default=0.0,
                                      doc="pivot rate kick, rad/s (with wheel)"),
                   "dx_m": Param(-2.0, 2.0, default=0.0, doc="chassis push, metres (body x)"),
                   "dy_m": Param(-2.0, 2.0, default=0.0, doc="chassis push, metres (body y)"),
                   "dyaw_deg": Param(-90.0, 90.0, default=0.0, doc="chassis push, degrees")}),
    # ---------------------------------------------------------------- MAVLink, process
    "mavlink_drop": Kind("mavlink", "forbidden", "nothing from the rig reaches the firmware",
                         "link loss after FS_LINK_MS: drive stopped, pivots hold; then a "
                         "throttle wait until the sticks are near zero",
                         detect="link_loss", within_s=0.26),
    "mavlink_latency": Kind("mavlink", "forbidden", "joystick messages late by ms",
                            "not detected below FS_LINK_MS: path error measured",
                            {"ms": Param(0.0, 1000.0, lo_open=True, doc="milliseconds")}),
    "mavlink_duplicate": Kind("mavlink", "forbidden", "joystick messages sent twice (same "
                              "bytes, same sequence number)", "harmless: nothing changes",
                              {"pct": _PCT}),
    "mavlink_reorder": Kind("mavlink", "forbidden", "a joystick message is held back and sent "
                            "after the next one", "harmless: at most one joystick period "
                            "stale", {"pct": _PCT}),
    "firmware_kill": Kind("process", "forbidden", "the firmware process is killed",
                          "the rig restarts it (on_firmware_loss: restart) and goes on; params "
                          "survive through storage; " + _BOOT_WAIT),
    "brownout": Kind("process", "forbidden", "the firmware resets (power dip): it boots again "
                     "at once with its storage kept, whatever on_firmware_loss says; the "
                     "plant and the rig go on",
                     "params reloaded from storage; " + _BOOT_WAIT,
                     detect="boot_wait", within_s=0.01),
}

# MAV_CMD_INJECT_FAILURE (a running SITL): the firmware maps failure unit and type to a
# kind (app_mavlink.c, k_inject; the table is in docs/internals.md) and sends the kind in a
# CAN SIM_FAULT_REQ; the plant stages it with these parameters, for the rest of the run
# or until FAILURE_TYPE_OK on the same unit ends the kinds listed for it below.
INJECT_PARAMS: dict[str, dict[str, float]] = {
    "pot_noise": {"sigma_counts": 30.0}, "pot_gain": {"gain": 1.2},
    "pot_drift": {"counts_per_s": 5.0}, "pot_delay": {"ms": 20.0},
    "steer_weak": {"scale": 0.3}, "backlash": {"deg": 10.0}}
INJECT_CLEARS: dict[int, tuple[str, ...]] = {  # FAILURE_UNIT_* -> the kinds OK ends
    2: ("pot_open", "pot_short", "pot_stuck", "pot_noise", "pot_drift", "pot_gain",
        "pot_intermittent", "pot_delay"),  # SENSOR_MAG: the pot
    102: ("pivot_stall", "steer_weak", "backlash", "pivot_bind"),  # SYSTEM_SERVO
    101: ("drive_fail",),  # SYSTEM_MOTOR
}


def inject_params(kind: str) -> dict[str, float]:
    """The parameters a kind staged by MAV_CMD_INJECT_FAILURE runs with."""
    out = {n: float(p.default) for n, p in KINDS[kind].params.items()  # type: ignore[arg-type]
           if p.default is not REQUIRED}
    out.update(INJECT_PARAMS.get(kind, {}))
    return out


WHERE = {"plant": "plant", "can": "CAN bus", "mavlink": "MAVLink link",
         "process": "firmware process"}
WHEEL_FAULTS = tuple(k for k, v in KINDS.items() if v.wheel == "required")
LINK_FAULTS = tuple(k for k, v in KINDS.items() if v.wheel == "forbidden")

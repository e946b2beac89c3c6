<?xml version="1.0"?>
<!-- pivotrig MAVLink 2 dialect: the single source for firmware (C) and rig (Python).
     Generated at build time with pymavlink's mavgen; never edit generated code. -->
<mavlink>
  <include>common.xml</include>
  <dialect>55</dialect>
  <enums>
    <enum name="PIVOT_DRIVE_MODE">
      <description>Drive mode, carried in COMMAND_LONG MAV_CMD_DO_SET_MODE param2 and in HEARTBEAT custom_mode bits 0-7.</description>
      <entry value="1" name="PIVOT_DRIVE_MODE_CRAB"><description>All pivots together, 2-D translation.</description></entry>
      <entry value="2" name="PIVOT_DRIVE_MODE_SNAKE"><description>Front and rear pivots turn opposite ways.</description></entry>
      <entry value="3" name="PIVOT_DRIVE_MODE_AUTO"><description>Automobile: front pivots steer, rear fixed.</description></entry>
      <entry value="4" name="PIVOT_DRIVE_MODE_TANK"><description>No steering, differential speeds.</description></entry>
      <entry value="5" name="PIVOT_DRIVE_MODE_SWERVE"><description>Translation and rotation at once.</description></entry>
    </enum>
    <enum name="PIVOT_STATUS_FLAG" bitmask="true">
      <description>Bits of PIVOT_STATUS.flags.</description>
      <entry value="1" name="PIVOT_FLAG_POT_FAULT_1"><description>Pot of wheel 1 outside its valid band.</description></entry>
      <entry value="2" name="PIVOT_FLAG_POT_FAULT_2"><description>Pot of wheel 2 outside its valid band.</description></entry>
      <entry value="4" name="PIVOT_FLAG_POT_FAULT_3"><description>Pot of wheel 3 outside its valid band.</description></entry>
      <entry value="8" name="PIVOT_FLAG_POT_FAULT_4"><description>Pot of wheel 4 outside its valid band.</description></entry>
      <entry value="16" name="PIVOT_FLAG_ARC_LIMIT"><description>A setpoint or the turn is being limited by the arc.</description></entry>
      <entry value="32" name="PIVOT_FLAG_DRIVE_INTERLOCK"><description>Drive held: a pivot is far from its setpoint.</description></entry>
      <entry value="64" name="PIVOT_FLAG_LINK_LOSS"><description>Joystick link-loss failsafe active.</description></entry>
      <entry value="128" name="PIVOT_FLAG_CAN_LOSS"><description>CAN-loss failsafe active.</description></entry>
      <entry value="256" name="PIVOT_FLAG_STALL_1"><description>Pivot 1 stalled, its steering motor is off.</description></entry>
      <entry value="512" name="PIVOT_FLAG_STALL_2"><description>Pivot 2 stalled.</description></entry>
      <entry value="1024" name="PIVOT_FLAG_STALL_3"><description>Pivot 3 stalled.</description></entry>
      <entry value="2048" name="PIVOT_FLAG_STALL_4"><description>Pivot 4 stalled.</description></entry>
      <entry value="4096" name="PIVOT_FLAG_PARAM_FAULT"><description>Parameter storage empty or corrupt: running on defaults.</description></entry>
      <entry value="8192" name="PIVOT_FLAG_GCS_LOST"><description>No ground-station heartbeat.</description></entry>
      <entry value="16384" name="PIVOT_FLAG_THROTTLE_WAIT"><description>Link back, waiting for the sticks near zero.</description></entry>
      <entry value="32768" name="PIVOT_FLAG_CALIBRATING"><description>Pot-offset calibration running.</description></entry>
      <entry value="65536" name="PIVOT_FLAG_STEER_TEST"><description>A steer test (MAV_CMD_PIVOT_STEER_TEST) is driving one pivot; the others are limp, the drive held at 0.</description></entry>
      <entry value="131072" name="PIVOT_FLAG_BOOT_WAIT"><description>From boot, no MANUAL_CONTROL with the sticks near zero yet: every motor command is zero (no lurch at boot or after a brown-out).</description></entry>
    </enum>
    <enum name="MAV_CMD">
      <entry value="31100" name="MAV_CMD_PIVOT_CLEAR_FAULTS" hasLocation="false" isDestination="false">
        <description>Clear latched drive faults (pivot stalls). Answered by COMMAND_ACK.</description>
        <param index="1">Reserved (0)</param>
      </entry>
      <entry value="31101" name="MAV_CMD_PIVOT_STEER_TEST" hasLocation="false" isDestination="false">
        <description>Steer test with the wheels off the ground (the check drive after a calibration): one pivot follows param3, the other three steering motors are off, every drive motor is held at 0. Rejected (TEMPORARILY_REJECTED) while calibrating, under a failsafe or pot fault, or with the sticks away from zero; ends when the hold time runs out, on param1 = 0, or when the sticks move. Answered by COMMAND_ACK.</description>
        <param index="1">Wheel 1..4 (0 ends the test)</param>
        <param index="2">0: param3 is the pivot angle in degrees (closed loop, within ARC_LIM_DEG); 1: param3 is an open-loop steering command in [-1, 1]</param>
        <param index="3">Angle (deg) or command</param>
        <param index="4">Hold time in ms (1..10000): the test ends by itself after it</param>
      </entry>
    </enum>
    <enum name="PIVOT_STEERING">
      <description>Steering law of snake and automobile modes (param STEER_TABLE).</description>
      <entry value="0" name="PIVOT_STEERING_TABLE"><description>The note's 21 discrete ranges.</description></entry>
      <entry value="1" name="PIVOT_STEERING_CONTINUOUS"><description>Smooth in joystick x.</description></entry>
    </enum>
    <enum name="PIVOT_SIM_FAULT">
      <description>A plant fault the SITL firmware asks the rig to stage (CAN SIM_FAULT_REQ), from MAV_CMD_INJECT_FAILURE; named as the fault catalogue's kinds. The table from failure unit and type is the firmware's (docs/internals.md).</description>
      <entry value="0" name="PIVOT_SIM_FAULT_CLEAR"><description>FAILURE_TYPE_OK: end the faults staged by command on that unit and wheel.</description></entry>
      <entry value="1" name="PIVOT_SIM_FAULT_POT_OPEN"><description>pot_open</description></entry>
      <entry value="2" name="PIVOT_SIM_FAULT_POT_STUCK"><description>pot_stuck</description></entry>
      <entry value="3" name="PIVOT_SIM_FAULT_POT_NOISE"><description>pot_noise</description></entry>
      <entry value="4" name="PIVOT_SIM_FAULT_POT_GAIN"><description>pot_gain</description></entry>
      <entry value="5" name="PIVOT_SIM_FAULT_POT_DRIFT"><description>pot_drift</description></entry>
      <entry value="6" name="PIVOT_SIM_FAULT_POT_DELAY"><description>pot_delay</description></entry>
      <entry value="7" name="PIVOT_SIM_FAULT_POT_INTERMITTENT"><description>pot_intermittent</description></entry>
      <entry value="8" name="PIVOT_SIM_FAULT_PIVOT_STALL"><description>pivot_stall</description></entry>
      <entry value="9" name="PIVOT_SIM_FAULT_STEER_WEAK"><description>steer_weak</description></entry>
      <entry value="10" name="PIVOT_SIM_FAULT_BACKLASH"><description>backlash</description></entry>
      <entry value="11" name="PIVOT_SIM_FAULT_DRIVE_FAIL"><description>drive_fail</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="55000" name="PIVOT_STATUS">
      <description>Drive state at the telemetry rate. Arrays in physical wheel order k = 1..4 (1 right-rear, 2 left-rear, 3 left-front, 4 right-front).</description>
      <field type="uint64_t" name="time_usec" units="us">Firmware clock (time zero = scenario t_s 0 in lockstep).</field>
      <field type="float[4]" name="setpoint_rad" units="rad">Pivot setpoints, after arc rules.</field>
      <field type="float[4]" name="estimate_rad" units="rad">Filtered pivot angle estimates.</field>
      <field type="uint16_t[4]" name="pot_counts">Raw potentiometer counts (0..1023).</field>
      <field type="float[4]" name="steer_cmd">Steering motor commands, [-1, 1], positive turns counter-clockwise.</field>
      <field type="float[4]" name="drive_cmd">Drive motor commands, [-1, 1], side sign and LFT applied.</field>
      <field type="uint8_t" name="mode" enum="PIVOT_DRIVE_MODE">Drive mode.</field>
      <field type="uint8_t" name="orientation">Orientation 1..4 (front N, E, S, W).</field>
      <field type="uint32_t" name="flags" enum="PIVOT_STATUS_FLAG" display="bitmask">Status flags.</field>
      <field type="int8_t" name="lft">Drive motor direction setting, +1 or -1.</field>
      <field type="uint8_t" name="steering" enum="PIVOT_STEERING">Steering law.</field>
      <field type="uint16_t[4]" name="reject_count">Per-wheel count of pot samples rejected by the filter's innovation gate (wraps).</field>
      <field type="uint32_t" name="tick">Control steps run since boot.</field>
    </message>
    <message id="55001" name="PIVOT_COUNTERS">
      <description>Error and rejection counters, sent at 1 Hz and on request.</description>
      <field type="uint64_t" name="time_usec" units="us">Firmware clock.</field>
      <field type="uint32_t" name="mav_bad_crc">MAVLink frames dropped for a bad CRC.</field>
      <field type="uint32_t" name="mav_rejected">MAVLink messages rejected for a bad field (out of range, NaN, unknown mode).</field>
      <field type="uint32_t" name="mav_unsigned">MAVLink messages ignored for a missing or bad signature.</field>
      <field type="uint32_t" name="can_bad_frame">CAN frames dropped: wrong length, unknown id, bad framing.</field>
      <field type="uint32_t" name="can_frames_rx">CAN frames received.</field>
      <field type="uint32_t" name="axis_clamped">MANUAL_CONTROL axes clamped into [-1000, 1000].</field>
      <field type="uint32_t" name="mav_msgs_rx">MAVLink messages received.</field>
      <field type="uint32_t" name="mav_seq_gaps">Gaps seen in the ground station's MAVLink sequence numbers.</field>
      <extensions/>
      <field type="uint32_t" name="can_tx_dropped">CAN frames the firmware could not send: the HAL refused them (HAL_EFULL, e.g. every bxCAN mailbox busy) or the port dropped them after queueing (pivot-sitl: the CAN socket would block).</field>
      <field type="uint32_t" name="mav_tx_dropped">MAVLink messages the firmware could not send (the HAL's transmit buffer was full).</field>
    </message>
    <message id="55002" name="PIVOT_CAL_RESULT">
      <description>Result of a pot-offset calibration, one message per wheel.</description>
      <field type="float" name="offset_counts">Estimated pot offset, counts.</field>
      <field type="float" name="sigma_counts">Standard uncertainty of the offset, counts.</field>
      <field type="float" name="noise_counts">Measured pot noise (standard deviation), counts.</field>
      <field type="uint8_t" name="wheel">Physical wheel 1..4.</field>
      <field type="uint8_t" name="verdict">0 ok, 1 too noisy, 2 offset beyond POT_OFS_MAX, 3 reversed pot, 4 pot fault, 5 did not move.</field>
      <field type="uint8_t" name="stored">1 if the offsets were stored.</field>
    </message>
  </messages>
</mavlink>

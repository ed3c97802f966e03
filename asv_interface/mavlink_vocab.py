"""The MAVLink vocabulary both sides speak, taken from pymavlink (never retyped).

- the ArduPilot Rover mode table: :data:`pymavlink.mavutil.mode_mapping_rover`, less the
  modes Rover 4.x no longer has (LEARNING, 2: removed in Rover 3.5; a boat reporting
  ``custom_mode`` 2 shows as ``MODE_2``);
- enum values (MAV_CMD_*, MAV_RESULT_*, MAV_FRAME_*, MAV_MODE_FLAG_*, MAV_TYPE_*,
  MAV_AUTOPILOT_*, MAV_STATE_*, MAV_SEVERITY_*, MAV_PARAM_TYPE_*, message ids) and the
  SET_POSITION_TARGET type-mask bits (POSITION_TARGET_TYPEMASK_*) from the
  ``ardupilotmega`` dialect (which includes common.xml).

>>> ROVER_MODE_NUMBERS["GUIDED"], ROVER_MODE_NAMES[4], 2 in ROVER_MODE_NAMES
(15, 'HOLD', False)
>>> MAV_CMD_DO_SET_MODE, MAV_CMD_COMPONENT_ARM_DISARM, MAV_RESULT_NAMES[4]
(176, 400, 'FAILED')
>>> TYPE_MASK_VELOCITY_ONLY, TYPE_MASK_VELOCITY_YAW, TYPE_MASK_VELOCITY_YAW_RATE
(3527, 2503, 1479)
"""

from __future__ import annotations

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as _m

# --- ArduPilot Rover custom_mode -------------------------------------------------------------
_NOT_IN_ROVER_4 = frozenset({"LEARNING"})
ROVER_MODE_NAMES: dict[int, str] = {
    int(number): name for number, name in mavutil.mode_mapping_rover.items()
    if name not in _NOT_IN_ROVER_4}
ROVER_MODE_NUMBERS: dict[str, int] = {name: number for number, name in ROVER_MODE_NAMES.items()}

# --- MAV_CMD -----------------------------------------------------------------------------
MAV_CMD_DO_SET_MODE: int = _m.MAV_CMD_DO_SET_MODE
MAV_CMD_DO_GRIPPER: int = _m.MAV_CMD_DO_GRIPPER
MAV_CMD_COMPONENT_ARM_DISARM: int = _m.MAV_CMD_COMPONENT_ARM_DISARM
MAV_CMD_GET_HOME_POSITION: int = _m.MAV_CMD_GET_HOME_POSITION
MAV_CMD_SET_MESSAGE_INTERVAL: int = _m.MAV_CMD_SET_MESSAGE_INTERVAL
MAV_CMD_REQUEST_MESSAGE: int = _m.MAV_CMD_REQUEST_MESSAGE
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: int = _m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: int = _m.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
#: COMPONENT_ARM_DISARM param2 that makes ArduPilot skip its arming checks (ArduPilot's own
#: magic number, not a MAVLink enum)
ARM_FORCE_MAGIC = 21196

# --- MAV_RESULT ----------------------------------------------------------------------------
MAV_RESULT_ACCEPTED: int = _m.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED: int = _m.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_DENIED: int = _m.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED: int = _m.MAV_RESULT_UNSUPPORTED
MAV_RESULT_FAILED: int = _m.MAV_RESULT_FAILED
MAV_RESULT_IN_PROGRESS: int = _m.MAV_RESULT_IN_PROGRESS
#: result value -> short name (``FAILED``); 6 (CANCELLED, the command-cancel protocol) is
#: in MAVLink's common.xml but not in every pymavlink release, so it is added if missing
_RESULTS = {int(value): entry.name.removeprefix("MAV_RESULT_")
            for value, entry in _m.enums["MAV_RESULT"].items()
            if not entry.name.endswith("_ENUM_END")}
_RESULTS.setdefault(6, "CANCELLED")
MAV_RESULT_NAMES: dict[int, str] = dict(sorted(_RESULTS.items()))

# --- MAV_FRAME, SET_POSITION_TARGET type masks -----------------------------------------------
MAV_FRAME_LOCAL_NED: int = _m.MAV_FRAME_LOCAL_NED
MAV_FRAME_LOCAL_OFFSET_NED: int = _m.MAV_FRAME_LOCAL_OFFSET_NED
MAV_FRAME_BODY_NED: int = _m.MAV_FRAME_BODY_NED
MAV_FRAME_BODY_OFFSET_NED: int = _m.MAV_FRAME_BODY_OFFSET_NED

TYPEMASK_POSITION_IGNORE: int = (_m.POSITION_TARGET_TYPEMASK_X_IGNORE
                                 | _m.POSITION_TARGET_TYPEMASK_Y_IGNORE
                                 | _m.POSITION_TARGET_TYPEMASK_Z_IGNORE)
TYPEMASK_VELOCITY_IGNORE: int = (_m.POSITION_TARGET_TYPEMASK_VX_IGNORE
                                 | _m.POSITION_TARGET_TYPEMASK_VY_IGNORE
                                 | _m.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
TYPEMASK_ACCELERATION_IGNORE: int = (_m.POSITION_TARGET_TYPEMASK_AX_IGNORE
                                     | _m.POSITION_TARGET_TYPEMASK_AY_IGNORE
                                     | _m.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
TYPEMASK_YAW_IGNORE: int = _m.POSITION_TARGET_TYPEMASK_YAW_IGNORE
TYPEMASK_YAW_RATE_IGNORE: int = _m.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
#: velocity only: Rover steers to atan2(vy, vx) at |v|
TYPE_MASK_VELOCITY_ONLY: int = (TYPEMASK_POSITION_IGNORE | TYPEMASK_ACCELERATION_IGNORE
                                | TYPEMASK_YAW_IGNORE | TYPEMASK_YAW_RATE_IGNORE)
#: velocity + yaw: Rover's heading + signed speed
TYPE_MASK_VELOCITY_YAW: int = (TYPEMASK_POSITION_IGNORE | TYPEMASK_ACCELERATION_IGNORE
                               | TYPEMASK_YAW_RATE_IGNORE)
#: velocity + yaw rate: Rover's turn rate + signed speed
TYPE_MASK_VELOCITY_YAW_RATE: int = (TYPEMASK_POSITION_IGNORE | TYPEMASK_ACCELERATION_IGNORE
                                    | TYPEMASK_YAW_IGNORE)

# --- HEARTBEAT: MAV_MODE_FLAG, MAV_TYPE, MAV_AUTOPILOT, MAV_STATE ------------------------------
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: int = _m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MAV_MODE_FLAG_GUIDED_ENABLED: int = _m.MAV_MODE_FLAG_GUIDED_ENABLED
MAV_MODE_FLAG_STABILIZE_ENABLED: int = _m.MAV_MODE_FLAG_STABILIZE_ENABLED
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED: int = _m.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
MAV_MODE_FLAG_SAFETY_ARMED: int = _m.MAV_MODE_FLAG_SAFETY_ARMED
MAV_TYPE_GENERIC: int = _m.MAV_TYPE_GENERIC
MAV_TYPE_GCS: int = _m.MAV_TYPE_GCS
MAV_TYPE_SURFACE_BOAT: int = _m.MAV_TYPE_SURFACE_BOAT
MAV_AUTOPILOT_ARDUPILOTMEGA: int = _m.MAV_AUTOPILOT_ARDUPILOTMEGA
MAV_AUTOPILOT_INVALID: int = _m.MAV_AUTOPILOT_INVALID
MAV_STATE_BOOT: int = _m.MAV_STATE_BOOT
MAV_STATE_STANDBY: int = _m.MAV_STATE_STANDBY
MAV_STATE_ACTIVE: int = _m.MAV_STATE_ACTIVE
MAV_STATE_CRITICAL: int = _m.MAV_STATE_CRITICAL

# --- STATUSTEXT, PARAM_VALUE -------------------------------------------------------------------
MAV_SEVERITY_CRITICAL: int = _m.MAV_SEVERITY_CRITICAL
MAV_SEVERITY_ERROR: int = _m.MAV_SEVERITY_ERROR
MAV_SEVERITY_WARNING: int = _m.MAV_SEVERITY_WARNING
MAV_SEVERITY_NOTICE: int = _m.MAV_SEVERITY_NOTICE
MAV_SEVERITY_INFO: int = _m.MAV_SEVERITY_INFO
MAV_PARAM_TYPE_REAL32: int = _m.MAV_PARAM_TYPE_REAL32

# --- REQUEST_DATA_STREAM stream ids ----------------------------------------------------------
MAV_DATA_STREAM_ALL: int = _m.MAV_DATA_STREAM_ALL
MAV_DATA_STREAM_EXTENDED_STATUS: int = _m.MAV_DATA_STREAM_EXTENDED_STATUS
MAV_DATA_STREAM_RC_CHANNELS: int = _m.MAV_DATA_STREAM_RC_CHANNELS
MAV_DATA_STREAM_POSITION: int = _m.MAV_DATA_STREAM_POSITION
MAV_DATA_STREAM_EXTRA1: int = _m.MAV_DATA_STREAM_EXTRA1
MAV_DATA_STREAM_EXTRA2: int = _m.MAV_DATA_STREAM_EXTRA2

# --- message ids ----------------------------------------------------------------------------
MSG_ID_HEARTBEAT: int = _m.MAVLINK_MSG_ID_HEARTBEAT
MSG_ID_ATTITUDE: int = _m.MAVLINK_MSG_ID_ATTITUDE
MSG_ID_LOCAL_POSITION_NED: int = _m.MAVLINK_MSG_ID_LOCAL_POSITION_NED
MSG_ID_GLOBAL_POSITION_INT: int = _m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
MSG_ID_GPS_GLOBAL_ORIGIN: int = _m.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN
MSG_ID_SERVO_OUTPUT_RAW: int = _m.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW

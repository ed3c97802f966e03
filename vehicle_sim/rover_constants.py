"""ArduPilot Rover's numbers the simulated autopilot uses: modes, MAVLink enums, RC values.

MAVLink enums and the mode table from pymavlink (:mod:`asv_interface.mavlink_vocab`); the
rest from ArduPilot Rover 4.5's documentation; data only.
"""

from __future__ import annotations

from asv_interface.mavlink_vocab import (  # noqa: F401 (re-exported: from pymavlink, not retyped)
    ARM_FORCE_MAGIC,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    MAV_SEVERITY_CRITICAL,
    MAV_SEVERITY_ERROR,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_NOTICE,
    MAV_SEVERITY_WARNING,
    MAV_STATE_ACTIVE,
    MAV_STATE_BOOT,
    MAV_STATE_CRITICAL,
    MAV_STATE_STANDBY,
    ROVER_MODE_NAMES,
    ROVER_MODE_NUMBERS,
)
from vehicle_sim.throttle_model import DEFAULT_TRIM_US

# --- ArduPilot Rover custom_mode numbers ---------------------------------------------------
MODE_MANUAL = ROVER_MODE_NUMBERS["MANUAL"]
MODE_ACRO = ROVER_MODE_NUMBERS["ACRO"]
MODE_STEERING = ROVER_MODE_NUMBERS["STEERING"]
MODE_HOLD = ROVER_MODE_NUMBERS["HOLD"]
MODE_LOITER = ROVER_MODE_NUMBERS["LOITER"]
MODE_FOLLOW = ROVER_MODE_NUMBERS["FOLLOW"]
MODE_SIMPLE = ROVER_MODE_NUMBERS["SIMPLE"]
MODE_DOCK = ROVER_MODE_NUMBERS["DOCK"]
MODE_CIRCLE = ROVER_MODE_NUMBERS["CIRCLE"]
MODE_AUTO = ROVER_MODE_NUMBERS["AUTO"]
MODE_RTL = ROVER_MODE_NUMBERS["RTL"]
MODE_SMART_RTL = ROVER_MODE_NUMBERS["SMART_RTL"]
MODE_GUIDED = ROVER_MODE_NUMBERS["GUIDED"]
MODE_INITIALISING = ROVER_MODE_NUMBERS["INITIALISING"]

MODE_NAMES: dict[int, str] = ROVER_MODE_NAMES
SUPPORTED_MODES = (MODE_MANUAL, MODE_HOLD, MODE_GUIDED)
SERVO_FUNCTION_GRIPPER = 28  # ArduPilot SERVOn_FUNCTION "Gripper"
GRIPPER_SERVO_CHANNEL = 9  # where the simulated boats have theirs (AUX 1 on a Pixhawk)

RC_TRIM_PWM = int(DEFAULT_TRIM_US)  # the RC trim of the throttle model, as a PWM integer
RC_NO_CHANGE = 65535  # RC_CHANNELS_OVERRIDE: leave this channel as it is
MANUAL_CONTROL_UNSET = 32767  # INT16_MAX: axis not provided -> override released

FAILSAFE_ACTION_NONE = 0  # FS_ACTION values (Rover)
FAILSAFE_ACTION_RTL = 1
FAILSAFE_ACTION_HOLD = 2

GUIDED_TARGET_TIMEOUT_S = 3.0
HOME_MOVE_THRESHOLD_M = 0.5  # Rover moves home to the boat while disarmed (DISTANCE_HOME_MINCHANGE)

"""What a simulated autopilot does with MAVLink's commands and GUIDED setpoints (no sockets).

The MAVLink server (:mod:`vehicle_sim.mavlink_server`) decodes COMMAND_LONG / COMMAND_INT
and SET_POSITION_TARGET_LOCAL_NED and calls these; the in-process ground-station transport
(:mod:`gcs.transport_inproc`) calls them with the very fields the MAVLink transport would
have sent. One implementation of "what the boat does with a command", so the in-process
world and the MAVLink world behave alike.
"""

from __future__ import annotations

import math

import numpy as np

from asv_interface.frames import ned_from_body_frd, yaw_ned_from_theta_enu
from asv_interface.mavlink_vocab import (  # from pymavlink, not retyped
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_GRIPPER,
    MAV_CMD_DO_SET_MODE,
    MAV_FRAME_BODY_NED,
    MAV_FRAME_BODY_OFFSET_NED,
    MAV_FRAME_LOCAL_NED,
    MAV_FRAME_LOCAL_OFFSET_NED,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    TYPEMASK_ACCELERATION_IGNORE,
    TYPEMASK_POSITION_IGNORE,
    TYPEMASK_VELOCITY_IGNORE,
    TYPEMASK_YAW_IGNORE,
    TYPEMASK_YAW_RATE_IGNORE,
)
from vehicle_sim.autopilot import (
    ARM_FORCE_MAGIC,
    MAV_RESULT_FAILED,
    MAV_RESULT_UNSUPPORTED,
    RoverAutopilot,
)

#: the commands :func:`autopilot_command` handles
AUTOPILOT_COMMANDS = (MAV_CMD_DO_SET_MODE, MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_GRIPPER)


SUPPORTED_SETPOINT_FRAMES = (
    MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_OFFSET_NED, MAV_FRAME_BODY_NED, MAV_FRAME_BODY_OFFSET_NED
)


def as_int(v: float) -> int:
    """A float command parameter as an int; NaN/inf become -1 (never a valid value here).

    >>> as_int(15.0), as_int(float("nan"))
    (15, -1)
    """
    return int(v) if math.isfinite(v) and abs(v) < 2**31 else -1


def autopilot_command(ap: RoverAutopilot, command: int, params: list[float],
                      now_s: float) -> int | None:
    """MAV_RESULT of DO_SET_MODE / COMPONENT_ARM_DISARM / DO_GRIPPER (``params`` 1..4 of the
    COMMAND_LONG); None for any other command (the caller handles it).

    >>> from asv_interface.config import load_config
    >>> from vehicle_sim.fleet import SimulatedFleet
    >>> ap = SimulatedFleet(load_config("configs/paper.toml")).autopilots[0]
    >>> autopilot_command(ap, MAV_CMD_DO_SET_MODE, [1.0, 15.0, 0.0, 0.0], 0.0), ap.mode_name
    (0, 'GUIDED')
    """
    p = list(params) + [0.0] * (4 - len(params))
    if command == MAV_CMD_DO_SET_MODE:
        if as_int(p[0]) > 0 and as_int(p[0]) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return ap.command_set_mode(as_int(p[1]), now_s)[0]
        return MAV_RESULT_FAILED
    if command == MAV_CMD_COMPONENT_ARM_DISARM:
        if p[0] in (0.0, 1.0):
            return ap.command_arm(p[0] == 1.0, as_int(p[1]) == ARM_FORCE_MAGIC, now_s)[0]
        return MAV_RESULT_UNSUPPORTED
    if command == MAV_CMD_DO_GRIPPER:
        if ap.params["GRIP_ENABLE"] <= 0 or p[1] not in (0.0, 1.0):
            return MAV_RESULT_FAILED
        return ap.command_gripper(p[1] == 1.0, now_s)[0]
    return None


def setpoint_local_ned(ap: RoverAutopilot, frame: int, type_mask: int, vx: float, vy: float,
                       yaw: float, yaw_rate: float, now_s: float) -> tuple[bool, str | None]:
    """SET_POSITION_TARGET_LOCAL_NED as Rover's handler reads it (velocity forms only):
    (accepted, why it was malformed: "bad_frame" / "bad_mask" / "bad_value", or None).

    >>> from asv_interface.config import load_config
    >>> from vehicle_sim.fleet import SimulatedFleet
    >>> ap = SimulatedFleet(load_config("configs/paper.toml")).autopilots[0]
    >>> setpoint_local_ned(ap, 1, 3527, 1.0, 0.0, 0.0, 0.0, 0.0)  # not in GUIDED: ignored
    (False, None)
    >>> setpoint_local_ned(ap, 1, 0, 1.0, 0.0, 0.0, 0.0, 0.0)  # a position target
    (False, 'bad_mask')
    """
    if frame not in SUPPORTED_SETPOINT_FRAMES:
        return False, "bad_frame"
    pos_ignore = bool(type_mask & TYPEMASK_POSITION_IGNORE)
    vel_ignore = bool(type_mask & TYPEMASK_VELOCITY_IGNORE)
    acc_ignore = bool(type_mask & TYPEMASK_ACCELERATION_IGNORE)
    yaw_ignore = bool(type_mask & TYPEMASK_YAW_IGNORE)
    rate_ignore = bool(type_mask & TYPEMASK_YAW_RATE_IGNORE)
    if not (pos_ignore and not vel_ignore and acc_ignore and (yaw_ignore or rate_ignore)):
        return False, "bad_mask"  # position / heading-only targets: not simulated
    if not all(math.isfinite(float(v)) for v in (vx, vy, yaw, yaw_rate)):
        return False, "bad_value"
    body = frame in (MAV_FRAME_BODY_NED, MAV_FRAME_BODY_OFFSET_NED)
    vehicle_yaw = yaw_ned_from_theta_enu(float(ap.world.vessel_pose(ap.index)[2]))
    v = np.array([float(vx), float(vy)])
    if body:
        v = ned_from_body_frd(v, vehicle_yaw)
    target_yaw: float | None = None
    rate: float | None = None
    if not yaw_ignore:
        target_yaw = float(yaw) + (vehicle_yaw if body else 0.0)
    elif not rate_ignore:
        rate = float(yaw_rate)
    reverse = float(vx) < 0 if (target_yaw is not None or rate is not None) else None
    ok = ap.guided_velocity_ned(float(v[0]), float(v[1]), now_s, yaw_ned_rad=target_yaw,
                                yaw_rate_radps=rate, reverse=reverse)
    return ok, None


__all__ = [
    "AUTOPILOT_COMMANDS",
    "as_int",
    "autopilot_command",
    "setpoint_local_ned",
]

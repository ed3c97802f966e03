"""ArduPilot Rover parameters both sides agree on: the names a simulated boat has, and
ArduPilot's documented ranges (Rover 4.5).

Both live in the neutral layer so the mission config can check ``[sim] params`` (name and
value) without importing the simulator; the simulator's own parameter table
(:func:`vehicle_sim.autopilot.known_param_names`) must list exactly
:data:`SIMULATED_PARAM_NAMES` (tests/test_sim_faults.py checks it).

The simulator's PARAM_SET handler refuses a value outside its parameter's range (it
answers with the unchanged PARAM_VALUE and a STATUSTEXT saying why), so a stray or forged
``RC3_DZ = -600`` cannot put the dead zone where no real boat has it. The ranges are the
``Range`` (and for enumerations the ``Values``) of ArduPilot's parameter documentation;
``SIM_*`` are this simulator's own. A parameter without an entry here is accepted as any
finite value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ParamLimit:
    lo: float
    hi: float
    integer: bool = False


_RC_PWM = ParamLimit(800, 2200, integer=True)

#: every parameter a simulated boat has (PARAM_REQUEST_LIST lists them all; docs/simulator.md):
#: the autopilot's own and the Rover speed/steering controllers' (vehicle_sim/rover_control.py)
SIMULATED_PARAM_NAMES: frozenset[str] = frozenset({
    "SYSID_THISMAV", "SYSID_MYGCS", "FRAME_CLASS", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT",
    "FS_ACTION", "RC_OVERRIDE_TIME", "CRUISE_SPEED", "WP_SPEED", "GRIP_ENABLE", "GRIP_TYPE",
    "RC1_MIN", "RC1_TRIM", "RC1_MAX", "RC1_DZ", "RC3_MIN", "RC3_TRIM", "RC3_MAX", "RC3_DZ",
    "MOT_SLEWRATE", "SIM_THR_FWD_N", "SIM_THR_REV_N", "CRUISE_THROTTLE",
    "GRIP_GRAB", "GRIP_RELEASE", "GRIP_NEUTRAL", "SERVO9_FUNCTION",
    # the Rover controllers' (ArduPilot Rover 4.5.5 boat defaults in rover_control)
    "SCHED_LOOP_RATE", "ATC_SPEED_P", "ATC_SPEED_I", "ATC_SPEED_D", "ATC_SPEED_FF",
    "ATC_SPEED_IMAX", "ATC_SPEED_FLTE", "ATC_ACCEL_MAX", "ATC_DECEL_MAX", "ATC_BRAKE",
    "ATC_STOP_SPEED", "ATC_STR_ANG_P", "ATC_STR_RAT_P", "ATC_STR_RAT_I", "ATC_STR_RAT_D",
    "ATC_STR_RAT_FF", "ATC_STR_RAT_IMAX", "ATC_STR_RAT_FLTE", "ATC_STR_RAT_MAX",
    "ATC_STR_ACC_MAX", "ATC_TURN_MAX_G", "MOT_SPD_SCA_BASE", "MOT_THR_MAX", "LOIT_TYPE",
    "LOIT_RADIUS", "LOIT_SPEED_GAIN",
})

LIMITS: dict[str, ParamLimit] = {
    "SYSID_THISMAV": ParamLimit(1, 255, integer=True),
    "SYSID_MYGCS": ParamLimit(1, 255, integer=True),
    "FRAME_CLASS": ParamLimit(0, 3, integer=True),  # undefined, rover, boat, balancebot
    "FS_GCS_ENABLE": ParamLimit(0, 2, integer=True),
    "FS_GCS_TIMEOUT": ParamLimit(2, 120),
    "FS_TIMEOUT": ParamLimit(1, 100),
    "FS_ACTION": ParamLimit(0, 6, integer=True),
    "FS_THR_ENABLE": ParamLimit(0, 2, integer=True),
    "RC_OVERRIDE_TIME": ParamLimit(-1, 120),
    "CRUISE_SPEED": ParamLimit(0, 100),
    "CRUISE_THROTTLE": ParamLimit(0, 100, integer=True),
    "WP_SPEED": ParamLimit(0, 100),
    "GRIP_ENABLE": ParamLimit(0, 1, integer=True),
    "GRIP_TYPE": ParamLimit(0, 6, integer=True),
    "GRIP_GRAB": ParamLimit(1000, 2000, integer=True),
    "GRIP_RELEASE": ParamLimit(1000, 2000, integer=True),
    "SERVO9_FUNCTION": ParamLimit(-1, 200, integer=True),
    "MOT_SLEWRATE": ParamLimit(0, 1000, integer=True),
    "MOT_THR_MAX": ParamLimit(5, 100, integer=True),
    "MOT_THR_MIN": ParamLimit(0, 20, integer=True),
    "ARMING_CHECK": ParamLimit(0, 2**31 - 1, integer=True),
    "SIM_THR_FWD_N": ParamLimit(1e-3, 1e5),
    "SIM_THR_REV_N": ParamLimit(1e-3, 1e5),
}
for _ch in range(1, 17):
    LIMITS[f"RC{_ch}_MIN"] = _RC_PWM
    LIMITS[f"RC{_ch}_TRIM"] = _RC_PWM
    LIMITS[f"RC{_ch}_MAX"] = _RC_PWM
    LIMITS[f"RC{_ch}_DZ"] = ParamLimit(0, 200, integer=True)


def param_value_problem(name: str, value: float) -> str:
    """Why ``value`` may not be set on ``name`` ("" if it may).

    >>> param_value_problem("RC3_DZ", -600)
    'RC3_DZ: -600 outside 0..200'
    >>> param_value_problem("RC3_DZ", 45), param_value_problem("SYSID_MYGCS", 0)
    ('', 'SYSID_MYGCS: 0 outside 1..255')
    >>> param_value_problem("MOT_SLEWRATE", float("nan"))
    'MOT_SLEWRATE: not a finite number'
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        return f"{name}: not a number"
    if not math.isfinite(v):
        return f"{name}: not a finite number"
    lim = LIMITS.get(name)
    if lim is None:
        return ""
    if not lim.lo <= v <= lim.hi:
        return f"{name}: {v:g} outside {lim.lo:g}..{lim.hi:g}"
    return ""

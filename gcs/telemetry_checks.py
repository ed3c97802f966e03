"""The boundary checks of :class:`gcs.telemetry.TelemetryCache`: whether a received
message's fields are usable (finite, in their documented range). Whether a position is
near enough to the world origin to be believed is
:meth:`asv_interface.frames.GeodeticOrigin.surely_within_m` and the exact conversion.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

HDG_UNKNOWN = 65535
MAX_SPEED_MPS = 50.0  # no surface vessel here is faster; beyond: a corrupt or forged value
MAX_YAW_RATE_RADPS = 20.0
MAX_LOCAL_M = 50_000.0  # also the farthest a position may be from the world origin
MAX_ABS_ALT_M = 100_000.0
_isfinite = math.isfinite


def _finite(*values: Any) -> bool:
    try:
        for v in values:
            if not math.isfinite(v if type(v) is float else float(v)):
                return False
    except (TypeError, ValueError, OverflowError):
        return False
    return True


def telemetry_problem(msg: Any) -> str:
    """Why a message's fields are unusable ("" if they are fine).

    >>> class A:
    ...     def get_type(self): return "ATTITUDE"
    ...     roll = pitch = 0.0; yaw = float("nan"); rollspeed = pitchspeed = yawspeed = 0.0
    >>> telemetry_problem(A())
    'ATTITUDE: non-finite angle or rate'
    """
    return problem_of_type(msg.get_type(), msg)


def problem_of_type(mtype: str, msg: Any) -> str:
    """:func:`telemetry_problem` of a message whose ``get_type()`` is ``mtype``."""
    check = CHECKS.get(mtype)
    return "" if check is None else check(mtype, msg)


def _global_position_int(mtype: str, msg: Any) -> str:
    if not (-900_000_000 <= msg.lat <= 900_000_000 and -1_800_000_000 <= msg.lon
            <= 1_800_000_000):
        return f"{mtype}: latitude/longitude out of range"
    if not (msg.hdg == HDG_UNKNOWN or 0 <= msg.hdg <= 35999):
        return f"{mtype}: hdg {msg.hdg} out of range"
    if abs(msg.alt) > MAX_ABS_ALT_M * 1000:
        return f"{mtype}: altitude out of range"
    if math.hypot(msg.vx, msg.vy) > MAX_SPEED_MPS * 100:
        return f"{mtype}: speed out of range"
    return ""


def _attitude(mtype: str, msg: Any) -> str:
    values = (msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed, msg.yawspeed)
    try:  # _finite of plain numbers without its loop; anything else decided by _finite
        finite = all(map(_isfinite, values))
    except Exception:
        finite = _finite(*values)
    if not finite:
        return f"{mtype}: non-finite angle or rate"
    if abs(msg.yaw) > 2 * math.pi + 1e-3 or abs(msg.roll) > math.pi + 1e-3 \
            or abs(msg.pitch) > math.pi + 1e-3:
        return f"{mtype}: angle out of range"
    if abs(msg.yawspeed) > MAX_YAW_RATE_RADPS:
        return f"{mtype}: yaw rate out of range"
    return ""


def _local_position_ned(mtype: str, msg: Any) -> str:
    if not _finite(msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz):
        return f"{mtype}: non-finite position or velocity"
    if max(abs(msg.x), abs(msg.y), abs(msg.z)) > MAX_LOCAL_M:
        return f"{mtype}: position out of range"
    if math.hypot(msg.vx, msg.vy) > MAX_SPEED_MPS:
        return f"{mtype}: speed out of range"
    return ""


def _gps_global_origin(mtype: str, msg: Any) -> str:
    if not (-900_000_000 <= msg.latitude <= 900_000_000 and -1_800_000_000
            <= msg.longitude <= 1_800_000_000) or abs(msg.altitude) > MAX_ABS_ALT_M * 1000:
        return f"{mtype}: origin out of range"
    return ""


def _statustext(mtype: str, msg: Any) -> str:
    if not 0 <= msg.severity <= 7:
        return f"{mtype}: severity {msg.severity} out of range"
    return ""


#: the checked message types and their checks (every other type has nothing to check):
#: ``CHECKS[mtype](mtype, msg)`` is :func:`problem_of_type`
CHECKS: dict[str, Callable[[str, Any], str]] = {
    "GLOBAL_POSITION_INT": _global_position_int,
    "ATTITUDE": _attitude,
    "LOCAL_POSITION_NED": _local_position_ned,
    "GPS_GLOBAL_ORIGIN": _gps_global_origin,
    "STATUSTEXT": _statustext,
}

"""Thrust (N) -> MAVLink throttle (MANUAL_CONTROL.z) for a latched vessel in MANUAL.

ArduPilot Rover reads MANUAL_CONTROL.z (-1000..1000) as RC3 = 1500 + z/2 and turns RC3
into a throttle fraction with a dead zone around trim (RC3_DZ) and RC3_MIN/MAX ends:
``f = (pwm - (trim + dz)) / (max - (trim + dz))`` above the dead zone (and mirrored below).
The measured SITL pairs (docs/simulator.md) fit RC3_MIN 1000, RC3_MAX 2000, RC3_DZ 30.
The map below inverts that, so a commanded thrust is not swallowed by the dead zone:
thrust -> fraction of the forward/reverse limit (linear, or a configured curve) ->
the z that produces it. This is the ground station's only RC / MANUAL_CONTROL mapping; the
autopilot's side (z -> PWM -> throttle -> thrust) is the simulator's own model
(:mod:`vehicle_sim.throttle_model`), and tests/test_throttle_against_sim.py checks the
round trip.
"""

from __future__ import annotations

import numpy as np

from asv_interface.config import ThrottleMap

RC_TRIM_US = 1500.0
RC_MAX_US = 2000.0
Z_PER_US = 2.0  # MANUAL_CONTROL.z units per RC microsecond (z -1000..1000 = RC 1000..2000)
Z_LIMIT = 1000.0


def throttle_fraction_from_thrust(
    thrust_n: float, forward_limit_n: float, reverse_limit_n: float, tmap: ThrottleMap
) -> float:
    """Throttle fraction in [-1, 1] for a thrust (N).

    >>> throttle_fraction_from_thrust(250.0, 500.0, 300.0, ThrottleMap())
    0.5
    >>> throttle_fraction_from_thrust(-600.0, 500.0, 300.0, ThrottleMap())
    -1.0
    """
    if abs(thrust_n) < 1e-9:
        return 0.0  # zero thrust is zero throttle, whatever the curve says
    if tmap.kind == "curve":
        return float(np.clip(np.interp(thrust_n, tmap.thrust_points_n, tmap.throttle_points),
                             -1.0, 1.0))
    if thrust_n >= 0:
        return float(min(thrust_n / forward_limit_n, 1.0))
    return float(max(thrust_n / reverse_limit_n, -1.0))


def manual_control_z_from_rc_offset(offset_us: float) -> int:
    """MANUAL_CONTROL.z for an RC3 offset from trim (us): Rover reads RC3 = trim + z / 2.

    The one place the ground station maps z to RC microseconds.

    >>> manual_control_z_from_rc_offset(265.0), manual_control_z_from_rc_offset(-600.0)
    (530, -1000)
    """
    return int(round(max(-Z_LIMIT, min(Z_PER_US * float(offset_us), Z_LIMIT))))


def manual_control_z_from_fraction(fraction: float, deadzone_us: float = 30.0) -> int:
    """MANUAL_CONTROL.z that makes the autopilot output this throttle fraction: the RC3
    offset just past the dead zone plus the fraction of the rest of the half-range.

    >>> manual_control_z_from_fraction(0.0), manual_control_z_from_fraction(1.0)
    (0, 1000)
    >>> manual_control_z_from_fraction(0.5), manual_control_z_from_fraction(-0.5)
    (530, -530)
    """
    f = float(fraction)
    f = -1.0 if f < -1.0 else 1.0 if f > 1.0 else f  # np.clip's result (NaN stays NaN)
    if abs(f) < 1e-6:
        return 0
    span = (RC_MAX_US - RC_TRIM_US) - deadzone_us
    pwm_offset = deadzone_us + abs(f) * span
    sign = 1.0 if f > 0.0 else -1.0 if f < 0.0 else f  # np.sign's, without numpy per call
    return manual_control_z_from_rc_offset(sign * pwm_offset)


def manual_control_z_from_thrust(
    thrust_n: float, forward_limit_n: float, reverse_limit_n: float, tmap: ThrottleMap
) -> int:
    """Thrust (N) -> MANUAL_CONTROL.z through the vessel's throttle map and dead zone.

    >>> manual_control_z_from_thrust(500.0, 500.0, 300.0, ThrottleMap())
    1000
    """
    f = throttle_fraction_from_thrust(thrust_n, forward_limit_n, reverse_limit_n, tmap)
    return manual_control_z_from_fraction(f, tmap.deadzone_us)


def manual_control_z_from_thrusts(
    thrust_n: np.ndarray, forward_limit_n: np.ndarray, reverse_limit_n: np.ndarray,
    deadzone_us: np.ndarray,
) -> np.ndarray:
    """:func:`manual_control_z_from_thrust` for many linear maps at once, bit for bit:
    thrusts already within their limits (finite, -reverse..forward), one vessel's limits and
    dead zone per element (all ``kind = "linear"``); the same float operations in the same
    order, rounded half to even as ``round`` does.

    >>> manual_control_z_from_thrusts(np.array([500.0, 250.0, -150.0, 0.0]),
    ...     np.full(4, 500.0), np.full(4, 300.0), np.full(4, 30.0)).tolist()
    [1000, 530, -530, 0]
    """
    t = np.asarray(thrust_n, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(t >= 0, np.minimum(t / forward_limit_n, 1.0),
                     np.maximum(t / reverse_limit_n, -1.0))
    f[np.abs(t) < 1e-9] = 0.0  # zero thrust is zero throttle
    a = np.abs(f)
    pwm_offset = deadzone_us + a * ((RC_MAX_US - RC_TRIM_US) - deadzone_us)
    z = np.rint(np.minimum(np.maximum(Z_PER_US * (np.sign(f) * pwm_offset), -Z_LIMIT),
                           Z_LIMIT))
    z[a < 1e-6] = 0.0
    return z.astype(np.int64)

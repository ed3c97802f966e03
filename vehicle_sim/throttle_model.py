"""The simulated boat's throttle path: MANUAL_CONTROL / RC PWM -> throttle -> thrust.

Written from ArduPilot Rover 4.5's documented behaviour (docs/ardupilot_behaviour.md,
*Throttle in MANUAL*; the measured SITL table in tests/test_sim_autopilot.py), on its own:
the ground station's inverse map (:mod:`gcs.throttle`) is not used here, and
tests/test_throttle_against_sim.py holds the two against each other.

1. A MANUAL_CONTROL axis ``v`` (-1000..1000) overrides its RC channel with
   ``RCn_MIN + (RCn_MAX - RCn_MIN) (v + 1000) / 2000`` us, truncated to an integer
   (Rover's ``handle_manual_control_axes`` -> ``manual_override``: z -> RC3, y -> RC1).
2. The channel's PWM, clamped to ``[RCn_MIN, RCn_MAX]``, becomes a control input in -1..1:
   zero within ``RCn_DZ`` of ``RCn_TRIM``, then linear from the dead zone's edge to the
   end (``RC_Channel::pwm_to_angle_dz_trim``)::

       above:  (pwm - (TRIM + DZ)) / (MAX - (TRIM + DZ))
       below:  (pwm - (TRIM - DZ)) / ((TRIM - DZ) - MIN)

3. Rover keeps the throttle as an integer percent (``control_in``), truncated toward zero.
4. A latched boat pushes linearly up to its limits: ``throttle * SIM_THR_FWD_N`` ahead,
   ``throttle * SIM_THR_REV_N`` astern (the slew limit MOT_SLEWRATE is the autopilot's,
   applied between 3 and 4).

Pure functions, SI units (microseconds for PWM, newtons for thrust).
"""

from __future__ import annotations

import math

#: ArduPilot's RCn_MIN / RCn_TRIM / RCn_MAX / RCn_DZ defaults (the simulated boats' values)
DEFAULT_MIN_US = 1000.0
DEFAULT_TRIM_US = 1500.0
DEFAULT_MAX_US = 2000.0
DEFAULT_DEADZONE_US = 30.0


def rc_pwm_from_manual_control(value: int, min_us: float = DEFAULT_MIN_US,
                               max_us: float = DEFAULT_MAX_US) -> int:
    """Step 1: a MANUAL_CONTROL axis (-1000..1000) -> the RC channel's PWM (us).

    >>> rc_pwm_from_manual_control(0), rc_pwm_from_manual_control(1000)
    (1500, 2000)
    >>> rc_pwm_from_manual_control(-531), rc_pwm_from_manual_control(531)
    (1234, 1765)
    """
    return int(min_us) + math.trunc((max_us - min_us) * (int(value) + 1000) / 2000.0)


def fraction_from_pwm(pwm_us: float, deadzone_us: float = DEFAULT_DEADZONE_US, *,
                      min_us: float = DEFAULT_MIN_US, trim_us: float = DEFAULT_TRIM_US,
                      max_us: float = DEFAULT_MAX_US) -> float:
    """Step 2: RC PWM (us) -> control input in -1..1, with the dead zone round trim.

    >>> fraction_from_pwm(1765), fraction_from_pwm(1530), fraction_from_pwm(1235)
    (0.5, 0.0, -0.5)
    >>> fraction_from_pwm(2400), fraction_from_pwm(1550, 0.0)
    (1.0, 0.1)
    """
    r = float(pwm_us)  # min(max(r, min_us), max_us) without the calls (NaN stays NaN)
    if r < min_us:
        r = min_us
    if r > max_us:
        r = max_us
    edge_high, edge_low = trim_us + deadzone_us, trim_us - deadzone_us
    if r > edge_high and max_us != edge_high:
        return (r - edge_high) / (max_us - edge_high)
    if r < edge_low and edge_low != min_us:
        return (r - edge_low) / (edge_low - min_us)
    return 0.0


def whole_percent(fraction: float) -> float:
    """Step 3: the throttle as Rover's integer percent, truncated toward zero (as a fraction).

    >>> whole_percent(0.2553), whole_percent(-0.2553), whole_percent(0.25)
    (0.25, -0.25, 0.25)
    """
    # rounded to 1e-6 % first, so that 0.25 stored as 24.999999999... % stays 25 %
    return math.trunc(round(float(fraction) * 100.0, 6)) / 100.0


def thrust_from_fraction(fraction: float, forward_limit_n: float,
                         reverse_limit_n: float) -> float:
    """Step 4: throttle (-1..1) -> thrust (N), linear to the forward / reverse limit.

    >>> thrust_from_fraction(0.5, 500.0, 300.0), thrust_from_fraction(-0.5, 500.0, 300.0)
    (250.0, -150.0)
    """
    return fraction * (forward_limit_n if fraction >= 0 else reverse_limit_n)


def thrust_from_manual_control_z(z: int, forward_limit_n: float, reverse_limit_n: float,
                                 deadzone_us: float = DEFAULT_DEADZONE_US, *,
                                 min_us: float = DEFAULT_MIN_US, trim_us: float = DEFAULT_TRIM_US,
                                 max_us: float = DEFAULT_MAX_US) -> float:
    """Steps 1-4: the steady thrust (N) a latched boat in MANUAL pushes for MANUAL_CONTROL z.

    >>> thrust_from_manual_control_z(530, 500.0, 300.0)  # RC3 1765: half ahead
    250.0
    >>> thrust_from_manual_control_z(58, 500.0, 300.0)  # RC3 1529: inside the dead zone
    0.0
    """
    pwm = rc_pwm_from_manual_control(z, min_us, max_us)
    f = fraction_from_pwm(pwm, deadzone_us, min_us=min_us, trim_us=trim_us, max_us=max_us)
    return thrust_from_fraction(whole_percent(f), forward_limit_n, reverse_limit_n)

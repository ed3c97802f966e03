"""ArduPilot Rover 4.5's speed and steering controllers, written afresh in Python.

What this models (our own code; it follows the behaviour of ArduPilot's
``libraries/APM_Control/AR_AttitudeControl.cpp``, ``libraries/AR_Motors/AP_MotorsUGV.cpp``
and ``Rover/mode.cpp`` / ``mode_guided.cpp`` / ``mode_loiter.cpp``, read for this purpose):

* :class:`Pid` -- AC_PID: error low-pass (``*_FLTE`` Hz), P, I with IMAX and anti-windup
  while the output is limited, feed-forward on the target, D = 0 here.
* :class:`SpeedController` -- ``get_throttle_out_speed``: the desired speed is limited by
  ``ATC_ACCEL_MAX`` / ``ATC_DECEL_MAX`` (m/s^2), throttle = PID(speed error) + feed-forward
  ``desired * CRUISE_THROTTLE / CRUISE_SPEED``; reverse throttle only with ``ATC_BRAKE``;
  ``get_throttle_out_stop``: below ``ATC_STOP_SPEED`` with a zero desired speed the
  controller declares "stopped" and outputs 0 (and stays stopped while it keeps being
  called), which is why a real boat creeps after a stop.
* :class:`SteeringController` -- ``get_turn_rate_from_heading``: heading error x
  ``ATC_STR_ANG_P``, capped by ``ATC_STR_RAT_MAX`` (deg/s) and by the lateral-acceleration
  limit ``ATC_TURN_MAX_G`` (g / |speed|); ``get_steering_out_rate``: the desired rate is
  limited by ``ATC_STR_ACC_MAX`` (deg/s^2) and ``ATC_STR_RAT_MAX``, steering =
  ``ATC_STR_RAT_FF`` x desired + PID(rate error).
* :class:`Motors` -- AP_MotorsUGV for a boat with a rudder: throttle (percent) slew limited
  by ``MOT_SLEWRATE`` %/s (at least 1 % per loop), steering scaled down by
  ``MOT_SPD_SCA_BASE / |speed|`` above that speed (below it the steering limits are set so
  the rate integrator does not wind up), steering reversed when moving astern; outputs are
  whole microseconds on servo1 / servo3 (1500 + 500 x), as SERVO_OUTPUT_RAW shows.
* :func:`loiter_speed_heading` -- boat loiter (what GUIDED falls back to after the 3 s
  setpoint timeout): inside ``LOIT_RADIUS`` brake to zero on the current heading, outside
  drive back at ``LOIT_SPEED_GAIN`` x (distance - radius), astern if the point is behind.

Everything runs at the autopilot loop rate (``SCHED_LOOP_RATE``, 50 Hz) whatever the world
step; the caller keeps the period. Angles here are NED (yaw clockwise from north, yaw rate
clockwise positive), as inside ArduPilot. No I/O, no clocks.
"""

from __future__ import annotations

import math
from typing import Protocol

from controllers.angles import wrap_angle_rad


class Params(Protocol):
    """What the controllers read their parameters from: a ``dict[str, float]`` or the
    autopilot's :class:`vehicle_sim.autopilot_params.ParamStore`."""

    def __getitem__(self, name: str, /) -> float: ...

    def get(self, name: str, default: float, /) -> float: ...


GRAVITY_MSS = 9.80665
TIMEOUT_S = 0.2  # AR_ATTCONTROL_TIMEOUT_MS: a controller not called for this long resets
STOP_HOLD_S = 0.3  # "if we were stopped in the last 300 ms, assume we are still stopped"

#: ArduPilot Rover 4.5.5 (boat frame) values of every parameter used here, read back from
#: the SITL motorboat (PARAM_REQUEST_LIST). Vessels override CRUISE_* / WP_SPEED.
ROVER_DEFAULTS: dict[str, float] = {
    "SCHED_LOOP_RATE": 50.0,
    "CRUISE_SPEED": 5.0,
    "CRUISE_THROTTLE": 30.0,
    "WP_SPEED": 5.0,
    "ATC_SPEED_P": 0.1,
    "ATC_SPEED_I": 0.2,
    "ATC_SPEED_D": 0.0,
    "ATC_SPEED_FF": 0.0,
    "ATC_SPEED_IMAX": 1.0,
    "ATC_SPEED_FLTE": 10.0,
    "ATC_ACCEL_MAX": 1.0,
    "ATC_DECEL_MAX": 0.0,
    "ATC_BRAKE": 1.0,
    "ATC_STOP_SPEED": 0.1,
    "ATC_STR_ANG_P": 2.0,
    "ATC_STR_RAT_P": 0.2,
    "ATC_STR_RAT_I": 0.2,
    "ATC_STR_RAT_D": 0.0,
    "ATC_STR_RAT_FF": 0.75,
    "ATC_STR_RAT_IMAX": 1.0,
    "ATC_STR_RAT_FLTE": 10.0,
    "ATC_STR_RAT_MAX": 120.0,
    "ATC_STR_ACC_MAX": 120.0,
    "ATC_TURN_MAX_G": 0.6,
    "MOT_SPD_SCA_BASE": 1.0,
    "MOT_THR_MAX": 100.0,
    "LOIT_TYPE": 0.0,
    "LOIT_RADIUS": 2.0,
    "LOIT_SPEED_GAIN": 0.5,
}


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def lowpass_alpha(dt_s: float, cutoff_hz: float) -> float:
    """First-order low-pass coefficient dt / (dt + 1/(2 pi f)); 1 (no filter) for f <= 0.

    >>> round(lowpass_alpha(0.02, 10.0), 3), lowpass_alpha(0.02, 0.0)
    (0.557, 1.0)
    """
    if cutoff_hz <= 0.0 or dt_s <= 0.0:
        return 1.0
    return dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff_hz))


def accel_limited_speed_mps(desired_mps: float, previous_mps: float, accel_max_mss: float,
                            decel_max_mss: float, dt_s: float) -> float:
    """The desired speed after ATC_ACCEL_MAX / ATC_DECEL_MAX (0 = that limit off; the
    deceleration limit applies when the desired speed's magnitude drops, else ACCEL_MAX).

    >>> accel_limited_speed_mps(1.5, 0.0, 1.0, 0.0, 0.02)
    0.02
    >>> accel_limited_speed_mps(0.0, 1.0, 1.0, 2.0, 0.1)
    0.8
    """
    if accel_max_mss <= 0.0:
        return desired_mps
    if abs(desired_mps) < abs(previous_mps) and decel_max_mss > 0.0:
        step = decel_max_mss * dt_s
    else:
        step = accel_max_mss * dt_s
    return _clip(desired_mps, previous_mps - step, previous_mps + step)


def cruise_feedforward(desired_mps: float, cruise_speed_mps: float,
                       cruise_throttle_pct: float) -> float:
    """Base throttle (-1..1 scale) = desired x CRUISE_THROTTLE / CRUISE_SPEED.

    >>> cruise_feedforward(0.5, 5.0, 30.0)
    0.03
    """
    if cruise_speed_mps <= 0.0 or cruise_throttle_pct <= 0.0:
        return 0.0
    return desired_mps * (cruise_throttle_pct * 0.01 / cruise_speed_mps)


class Pid:
    """AC_PID as the Rover controllers use it (D gain kept, normally 0).

    >>> p = Pid()
    >>> round(p.update(1.0, 0.0, 0.02, kp=0.1, ki=0.2, kd=0.0, imax=1.0, flte_hz=0.0), 4)
    0.104
    """

    __slots__ = ("error", "integrator", "derivative", "_reset")

    def __init__(self) -> None:
        self.error = 0.0
        self.integrator = 0.0
        self.derivative = 0.0
        self._reset = True

    def reset(self) -> None:
        """reset_filter() + reset_I()."""
        self.integrator = 0.0
        self._reset = True

    def update(self, target: float, measurement: float, dt_s: float, *, kp: float, ki: float,
               kd: float, imax: float, flte_hz: float, limit: bool = False) -> float:
        """P + I + D of the filtered error; the integrator only shrinks while ``limit``."""
        if self._reset:
            self._reset = False
            self.error = target - measurement
            self.derivative = 0.0
        else:
            last = self.error
            self.error += lowpass_alpha(dt_s, flte_hz) * ((target - measurement) - self.error)
            if dt_s > 0.0:
                self.derivative = (self.error - last) / dt_s
        if ki != 0.0 and dt_s > 0.0:
            if not limit or (self.integrator > 0.0 > self.error) or (
                    self.integrator < 0.0 < self.error):
                self.integrator = _clip(self.integrator + self.error * ki * dt_s, -imax, imax)
        else:
            self.integrator = 0.0
        return self.error * kp + self.integrator + self.derivative * kd


class SpeedController:
    """ATC speed controller state: the accel-limited desired speed, the PID, "stopped".

    >>> c = SpeedController()
    >>> P = dict(ROVER_DEFAULTS)
    >>> thr = [c.throttle_for_speed(1.0, 0.0, 0.02, P, t=0.02 * k) for k in range(3)]
    >>> [round(x, 4) for x in thr]
    [0.0033, 0.0057, 0.0087]
    """

    def __init__(self) -> None:
        self.pid = Pid()
        self.desired_mps = 0.0
        self._last_t: float | None = None
        self._stop_last_t: float | None = None
        self.stopped = False

    def active(self, t: float) -> bool:
        return self._last_t is not None and t - self._last_t <= TIMEOUT_S + 1e-9

    def accel_limited(self, desired_mps: float, dt_s: float, P: Params,
                      t: float) -> float:
        """get_desired_speed_accel_limited (no limiting while the controller is idle)."""
        if not self.active(t):
            return desired_mps
        return accel_limited_speed_mps(desired_mps, self.desired_mps, P["ATC_ACCEL_MAX"],
                                       P["ATC_DECEL_MAX"], dt_s)

    def throttle_for_speed(self, desired_mps: float, speed_mps: float, dt_s: float,
                           P: Params, *, t: float, limit_low: bool = False,
                           limit_high: bool = False) -> float:
        """get_throttle_out_speed: throttle -1..1 (not clipped here) for a desired speed."""
        if not self.active(t):
            self.pid.reset()
            self.desired_mps = speed_mps
        self._last_t = t
        self.desired_mps = self.accel_limited(desired_mps, dt_s, P, t)
        out = self.pid.update(
            self.desired_mps, speed_mps, dt_s, kp=P["ATC_SPEED_P"], ki=P["ATC_SPEED_I"],
            kd=P["ATC_SPEED_D"], imax=P["ATC_SPEED_IMAX"], flte_hz=P["ATC_SPEED_FLTE"],
            limit=limit_low or limit_high,
        )
        out += self.desired_mps * P["ATC_SPEED_FF"]
        out += cruise_feedforward(self.desired_mps, P["CRUISE_SPEED"], P["CRUISE_THROTTLE"])
        if P["ATC_BRAKE"] <= 0.0:  # no reverse thrust to slow down
            if self.desired_mps >= 0.0 and out <= 0.0:
                out = 0.0
            if self.desired_mps <= 0.0 and out >= 0.0:
                out = 0.0
        return out

    def throttle_to_stop(self, speed_mps: float, dt_s: float, P: Params, *,
                         t: float, limit_low: bool = False, limit_high: bool = False) -> float:
        """get_throttle_out_stop: brake to zero; 0 once below ATC_STOP_SPEED (sticky)."""
        stopped = self._stop_last_t is not None and t - self._stop_last_t < STOP_HOLD_S
        limited = self.accel_limited(0.0, dt_s, P, t)
        if limited == 0.0 and abs(speed_mps) <= abs(P["ATC_STOP_SPEED"]):
            stopped = True
        self.stopped = stopped
        if stopped:
            self._stop_last_t = t
            self._last_t = t
            self.desired_mps = 0.0
            return 0.0
        self._stop_last_t = None
        return self.throttle_for_speed(limited, speed_mps, dt_s, P, t=t, limit_low=limit_low,
                                       limit_high=limit_high)

    def calc_throttle(self, target_mps: float, speed_mps: float, dt_s: float,
                      P: Params, *, t: float, limit_low: bool = False,
                      limit_high: bool = False) -> float:
        """Mode::calc_throttle: accel-limit the target, then the stop or speed controller."""
        target = self.accel_limited(target_mps, dt_s, P, t)
        if target == 0.0:
            return self.throttle_to_stop(speed_mps, dt_s, P, t=t, limit_low=limit_low,
                                         limit_high=limit_high)
        return self.throttle_for_speed(target, speed_mps, dt_s, P, t=t, limit_low=limit_low,
                                       limit_high=limit_high)


def turn_rate_from_heading_radps(heading_error_rad: float, speed_mps: float,
                                 P: Params) -> float:
    """Desired turn rate (rad/s, clockwise +): ATC_STR_ANG_P x error, capped by
    ATC_STR_RAT_MAX and by the lateral limit ATC_TURN_MAX_G x g / |speed|.

    >>> P = dict(ROVER_DEFAULTS)
    >>> round(math.degrees(turn_rate_from_heading_radps(math.radians(45), 1.0, P)), 1)
    90.0
    >>> round(math.degrees(turn_rate_from_heading_radps(math.radians(90), 1.0, P)), 1)
    120.0
    >>> round(math.degrees(turn_rate_from_heading_radps(math.radians(90), 5.0, P)), 1)
    67.4
    """
    rate = P["ATC_STR_ANG_P"] * heading_error_rad
    rmax = math.radians(P["ATC_STR_RAT_MAX"])
    if rmax > 0.0:
        rate = _clip(rate, -rmax, rmax)
    g_max = P["ATC_TURN_MAX_G"] * GRAVITY_MSS
    if g_max > 0.0 and abs(speed_mps) > 1e-3:
        lim = max(g_max / abs(speed_mps), math.radians(1.0))
        rate = _clip(rate, -lim, lim)
    return rate


class SteeringController:
    """ATC steering-rate controller state (desired turn rate for the accel limit, PID).

    >>> s = SteeringController()
    >>> P = dict(ROVER_DEFAULTS)
    >>> round(s.steering_for_rate(1.0, 0.0, 0.02, P, t=0.0), 3)  # FF 0.75 + P 0.2 of it
    0.04
    >>> round(s.desired_radps, 4)  # ATC_STR_ACC_MAX 120 deg/s/s x 0.02 s
    0.0419
    """

    def __init__(self) -> None:
        self.pid = Pid()
        self.desired_radps = 0.0
        self._last_t: float | None = None
        self._saturated = False  # the last output hit +-1: do not wind the integrator up

    def steering_for_rate(self, desired_radps: float, yaw_rate_radps: float, dt_s: float,
                          P: Params, *, t: float, limit: bool = False) -> float:
        """get_steering_out_rate: steering -1..1 (> 0 = right) for a desired yaw rate."""
        if self._last_t is None or t - self._last_t > TIMEOUT_S + 1e-9:
            self.pid.reset()
            self.desired_radps = yaw_rate_radps
        self._last_t = t
        acc = math.radians(P["ATC_STR_ACC_MAX"]) * dt_s
        if acc > 0.0:
            desired_radps = _clip(desired_radps, self.desired_radps - acc,
                                  self.desired_radps + acc)
        rmax = math.radians(P["ATC_STR_RAT_MAX"])
        if rmax > 0.0:
            desired_radps = _clip(desired_radps, -rmax, rmax)
        self.desired_radps = desired_radps
        out = self.pid.update(
            desired_radps, yaw_rate_radps, dt_s, kp=P["ATC_STR_RAT_P"], ki=P["ATC_STR_RAT_I"],
            kd=P["ATC_STR_RAT_D"], imax=P["ATC_STR_RAT_IMAX"], flte_hz=P["ATC_STR_RAT_FLTE"],
            limit=limit or self._saturated,
        )
        out += desired_radps * P["ATC_STR_RAT_FF"]
        self._saturated = abs(out) >= 1.0
        return _clip(out, -1.0, 1.0)

    def steering_for_heading(self, heading_ned_rad: float, yaw_ned_rad: float,
                             yaw_rate_radps: float, speed_mps: float, dt_s: float,
                             P: Params, *, t: float, limit: bool = False) -> float:
        """get_steering_out_heading = rate controller on turn_rate_from_heading."""
        err = wrap_angle_rad(float(heading_ned_rad - yaw_ned_rad))
        rate = turn_rate_from_heading_radps(err, speed_mps, P)
        return self.steering_for_rate(rate, yaw_rate_radps, dt_s, P, t=t, limit=limit)


class Motors:
    """AP_MotorsUGV output stage of a rudder boat: slew, steering scaling, servo PWM.

    >>> m = Motors()
    >>> [m.output(0.5, 0.0, 0.0, 0.02, {"MOT_SLEWRATE": 100.0, "MOT_SPD_SCA_BASE": 1.0,
    ...  "MOT_THR_MAX": 100.0}) for _ in range(2)][-1]
    (1500, 1520)
    """

    def __init__(self) -> None:
        self.throttle_pct = 0.0  # after the slew limit
        self.steering = 0.0  # -1..1 after scaling / reversal
        self.limit_throttle_low = False
        self.limit_throttle_high = False
        self.limit_steer = False

    def reset(self) -> None:
        self.throttle_pct = 0.0
        self.steering = 0.0

    def output(self, throttle: float, steering: float, speed_mps: float, dt_s: float,
               P: Params, *, scale_steering: bool = True) -> tuple[int, int]:
        """Throttle and steering demands (-1..1) -> (servo1 us, servo3 us)."""
        self.limit_throttle_low = self.limit_throttle_high = self.limit_steer = False
        tmax = _clip(P.get("MOT_THR_MAX", 100.0), 0.0, 100.0)
        demand = _clip(100.0 * throttle, -tmax, tmax)
        if demand >= tmax:
            self.limit_throttle_high = True
        if demand <= -tmax:
            self.limit_throttle_low = True
        rate = P.get("MOT_SLEWRATE", 100.0)
        if rate > 0.0:
            step = max(1.0, rate * dt_s)
            if demand > self.throttle_pct + step:
                demand = self.throttle_pct + step
                self.limit_throttle_high = True
            elif demand < self.throttle_pct - step:
                demand = self.throttle_pct - step
                self.limit_throttle_low = True
        self.throttle_pct = demand
        if scale_steering:
            base = P.get("MOT_SPD_SCA_BASE", 1.0)
            if base > 0.0 and abs(speed_mps) > base:
                steering *= base / abs(speed_mps)
            else:
                self.limit_steer = True  # low speed: stop the rate integrator winding up
            if speed_mps < 0.0:
                steering = -steering
        elif demand < 0.0:
            steering = -steering
        steering = _clip(steering, -1.0, 1.0)
        if abs(steering) >= 1.0:
            self.limit_steer = True
        self.steering = steering
        return servo_pwm(steering), servo_pwm(self.throttle_pct / 100.0)


def servo_pwm(x: float) -> int:
    """-1..1 -> whole microseconds 1000..2000 (1500 + 500 x).

    >>> servo_pwm(0.0), servo_pwm(0.021), servo_pwm(-2.0)
    (1500, 1510, 1000)
    """
    return int(round(1500.0 + 500.0 * _clip(x, -1.0, 1.0)))


def stopping_distance_m(speed_mps: float, P: Params) -> float:
    """get_stopping_distance: 0.5 v^2 / a (a = ATC_DECEL_MAX, else ATC_ACCEL_MAX).

    >>> stopping_distance_m(1.5, ROVER_DEFAULTS)
    1.125
    """
    a = P["ATC_DECEL_MAX"] if P["ATC_DECEL_MAX"] > 0.0 else P["ATC_ACCEL_MAX"]
    if a <= 0.0:
        return 0.0
    return 0.5 * speed_mps * speed_mps / a


def loiter_speed_heading(distance_m: float, bearing_ned_rad: float, yaw_ned_rad: float,
                         desired_speed_mps: float, desired_yaw_ned_rad: float,
                         speed_default_mps: float, P: Params,
                         dt_s: float, accel_limit: SpeedController,
                         t: float) -> tuple[float, float]:
    """ModeLoiter::update for a boat (LOIT_TYPE 0 reverses to a point behind, 2 always
    reverses): returns (desired speed m/s, desired yaw rad).

    >>> c = SpeedController()
    >>> loiter_speed_heading(6.0, 0.0, 0.0, 0.0, 0.0, 5.0, ROVER_DEFAULTS, 0.02, c, 0.0)
    (2.0, 0.0)
    >>> loiter_speed_heading(6.0, math.pi, 0.0, 0.0, 0.0, 5.0, ROVER_DEFAULTS, 0.02, c, 0.0)
    (-2.0, 0.0)
    """
    radius = P["LOIT_RADIUS"]
    if distance_m <= radius:
        return accel_limit.accel_limited(0.0, dt_s, P, t), desired_yaw_ned_rad
    speed = min((distance_m - radius) * P["LOIT_SPEED_GAIN"], speed_default_mps)
    yaw = bearing_ned_rad
    err = wrap_angle_rad(float(yaw - yaw_ned_rad))
    loit_type = int(P["LOIT_TYPE"])
    if (abs(err) > math.pi / 2 and loit_type == 0) or loit_type == 2:
        yaw = wrap_angle_rad(float(yaw + math.pi))
        err = wrap_angle_rad(float(yaw - yaw_ned_rad))
        speed = -speed
    speed *= 1.0 - _clip(abs(err) / (math.pi / 2), 0.0, 1.0) * 0.5
    return speed, yaw

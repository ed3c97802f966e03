"""The simulated autopilot's outputs: actuation pushed into the world, servo and RC values.

Each tick (:meth:`vehicle_sim.autopilot_core.AutopilotCore.tick`) :meth:`Actuation._actuate`
turns the mode, the GUIDED target and the RC inputs into what the world applies (see
:mod:`vehicle_sim.autopilot` for the rules): the ideal model through speed / rudder /
velocity setpoints / thrust, the realistic one (``VesselSpec.model == "ardupilot"``)
through servo outputs computed by ArduPilot Rover's controllers
(:mod:`vehicle_sim.rover_control`). Also what SERVO_OUTPUT_RAW reports.
"""

from __future__ import annotations

import math

import numpy as np

from asv_interface.frames import ned_from_enu, yaw_ned_from_theta_enu
from controllers.angles import wrap_angle_rad
from controllers.kinematics import rudders_for_turn_rates_rad
from vehicle_sim import rover_control as rc
from vehicle_sim.autopilot_core import AutopilotCore, GuidedTarget
from vehicle_sim.rover_constants import (
    MODE_HOLD,
    MODE_INITIALISING,
    MODE_MANUAL,
    RC_TRIM_PWM,
    SERVO_FUNCTION_GRIPPER,
)
from vehicle_sim.throttle_model import fraction_from_pwm, thrust_from_fraction, whole_percent


def _clip(v: float, lo: float, hi: float) -> float:
    return float(min(hi, max(lo, v)))


class Actuation(AutopilotCore):
    """Actuation, servo outputs and the effective RC inputs."""

    def _slew(self, demand: float, dt: float) -> float:
        rate = float(self.params["MOT_SLEWRATE"])  # %/s of full throttle
        if rate <= 0:
            return demand
        step = rate / 100.0 * dt
        return _clip(demand, self._throttle_out - step, self._throttle_out + step)

    def _actuate(self, now_s: float, dt: float) -> None:
        w, i = self.world, self.index
        latched = w.is_latched(i)
        if self.realistic and not latched:
            self._actuate_realistic(now_s, dt)
            return
        running = self.armed and self.mode not in (MODE_HOLD, MODE_INITIALISING)
        if not running:
            self._throttle_out = 0.0
            self._steering_out = self._manual_steering() if self.mode == MODE_MANUAL else 0.0
            if latched:
                w.set_thrust(i, 0.0)
            else:
                w.set_speed_rudder(i, 0.0, 0.0)
            return
        if self.mode == MODE_MANUAL:
            self._throttle_out = self._slew(self._manual_throttle_demand(), dt)
            self._steering_out = self._manual_steering()
            if latched:
                w.set_thrust(i, self.thrust_n())
            else:
                w.set_speed_rudder(
                    i,
                    self._throttle_out * self.spec.max_speed_mps,
                    -self._steering_out * self.spec.max_rudder_rad,
                )
            return
        # GUIDED
        if latched:
            w.set_thrust(i, 0.0)
            self._throttle_out = 0.0
            self._steering_out = 0.0
            return
        t = self._target
        if t is None or not self.startup_complete(now_s):
            w.set_speed_rudder(i, 0.0, 0.0)
        elif t.kind == "velocity":
            w.set_velocity_setpoint(i, t.velocity_enu_mps.copy())
        else:
            w.set_speed_rudder(i, *self._heading_law(t))
        # what the servos would show: the speed/rudder the world applied on its last step
        speed, rudder = w.vessel_actuation(i)
        self._throttle_out = _clip(speed / self.spec.max_speed_mps, -1.0, 1.0)
        self._steering_out = _clip(-rudder / self.spec.max_rudder_rad, -1.0, 1.0)

    # --- the realistic model: ArduPilot Rover's controllers on the hull -----------------------
    def _set_servos(self, servo1_us: int, servo3_us: int) -> None:
        self._steering_out = (servo1_us - RC_TRIM_PWM) / 500.0
        self._throttle_out = (servo3_us - RC_TRIM_PWM) / 500.0
        self.world.set_actuators(self.index, self._throttle_out, self._steering_out)

    def _actuate_realistic(self, now_s: float, dt: float) -> None:
        running = self.armed and self.mode not in (MODE_HOLD, MODE_INITIALISING)
        if not running or self.mode == MODE_MANUAL:
            self._ctl_last_s = None
            if not running:
                throttle = 0.0
                steering = self._manual_steering() if self.mode == MODE_MANUAL else 0.0
            else:  # MANUAL: RC3 dead zone + whole percent, MOT_SLEWRATE, RC1 passthrough
                throttle = self._slew(self._manual_throttle_demand(), dt)
                steering = self._manual_steering()
                if throttle < 0.0:  # AP_MotorsUGV: steering reversed when backing up
                    steering = -steering
            self._motors.throttle_pct = 100.0 * throttle
            self._set_servos(rc.servo_pwm(steering), rc.servo_pwm(throttle))
            return
        # GUIDED: the controllers run at SCHED_LOOP_RATE; outputs hold in between
        loop = 1.0 / max(1.0, float(self.params["SCHED_LOOP_RATE"]))
        last = self._ctl_last_s
        if last is not None and now_s - last < loop - 1e-6:
            self.world.set_actuators(self.index, self._throttle_out, self._steering_out)
            return
        cdt = loop if last is None else min(1.0, max(loop, now_s - last))
        self._ctl_last_s = now_s
        throttle, steering, scale = self._guided_controllers(now_s, cdt)
        u = self.world.vessel_body_velocity(self.index)[0]
        self._set_servos(*self._motors.output(throttle, steering, u, cdt, self.params,
                                              scale_steering=scale))

    def _guided_controllers(self, now_s: float, dt: float) -> tuple[float, float, bool]:
        """One loop of Rover's GUIDED (boat): (throttle, steering, speed-scale steering)."""
        P = self.params
        w, i = self.world, self.index
        pose = w.vessel_pose(i)
        u, _v, r_enu = w.vessel_body_velocity(i)
        yaw = yaw_ned_from_theta_enu(float(pose[2]))  # NED yaw of the boat
        yaw_rate = -r_enu  # NED: clockwise + (ENU's CCW rate negated)
        m = self._motors
        lim_lo, lim_hi, lim_steer = m.limit_throttle_low, m.limit_throttle_high, m.limit_steer
        sc, st = self._speed_ctl, self._steer_ctl
        t = self._target
        if not self.startup_complete(now_s):  # stop_vehicle(): estimator not ready
            thr = sc.throttle_to_stop(u, dt, P, t=now_s, limit_low=lim_lo, limit_high=lim_hi)
            return thr, 0.0, False
        if t is not None:
            self._loiter = None
            if t.kind == "turn_rate":
                steer = st.steering_for_rate(-t.turn_rate_enu_radps, yaw_rate, dt, P, t=now_s,
                                             limit=lim_steer)
                speed = t.speed_mps
            else:
                if t.kind == "velocity":  # heading atan2(v_e, v_n): (0, 0) -> north
                    v_ned = ned_from_enu(t.velocity_enu_mps)
                    heading = math.atan2(float(v_ned[1]), float(v_ned[0]))
                else:
                    heading = yaw_ned_from_theta_enu(t.heading_enu_rad)
                steer = st.steering_for_heading(heading, yaw, yaw_rate, u, dt, P, t=now_s,
                                                limit=lim_steer)
                speed = t.speed_mps
            thr = sc.calc_throttle(speed, u, dt, P, t=now_s, limit_low=lim_lo, limit_high=lim_hi)
            return thr, steer, True
        # no target: boat loiter at the stopping point (ModeGuided::start_loiter)
        if self._loiter is None:
            vel = w.vessel_velocity(i)
            speed_g = float(math.hypot(vel[0], vel[1]))
            x, y = float(pose[0]), float(pose[1])
            if speed_g > 0.0:
                d = rc.stopping_distance_m(speed_g, P) / speed_g
                x, y = x + float(vel[0]) * d, y + float(vel[1]) * d
            self._loiter = (x, y, yaw)
        lx, ly, lyaw = self._loiter
        to_north, to_east = ned_from_enu(np.array([lx - float(pose[0]), ly - float(pose[1])]))
        speed, heading = rc.loiter_speed_heading(
            math.hypot(to_north, to_east), math.atan2(to_east, to_north), yaw, 0.0, lyaw,
            self.speed_limit_mps(), P, dt, sc, now_s)
        steer = st.steering_for_heading(heading, yaw, yaw_rate, u, dt, P, t=now_s,
                                        limit=lim_steer)
        thr = sc.calc_throttle(speed, u, dt, P, t=now_s, limit_low=lim_lo, limit_high=lim_hi)
        return thr, steer, True

    def _heading_law(self, t: GuidedTarget) -> tuple[float, float]:
        """Speed and rudder for heading+speed or turn-rate+speed targets (eq. 2's rudder law,
        with a signed speed so astern works: thetadot = u sin(delta) / 2L)."""
        s = self.spec
        u = t.speed_mps
        theta = float(self.world.vessel_pose(self.index)[2])
        if t.kind == "heading":
            rate = s.heading_gain_K_u * wrap_angle_rad(float(t.heading_enu_rad - theta))
        else:
            rate = t.turn_rate_enu_radps
        if abs(u) < 1e-9:
            return 0.0, 0.0
        return u, float(rudders_for_turn_rates_rad(u, rate, length_L_m=s.length_L_m,
                                                   max_rudder_rad=s.max_rudder_rad))


    # --- RC inputs and servo outputs -----------------------------------------------------------
    def channel_pwm(self, channel: int) -> int:
        """The effective RC input: the override if one is live, else trim (no transmitter)."""
        o = self._overrides.get(channel)
        return o.pwm if o is not None else RC_TRIM_PWM

    def _manual_throttle_demand(self) -> float:
        """RC3 -> throttle with the dead zone, truncated to whole percent as ArduPilot's
        integer ``control_in`` does: z = 300 -> RC3 1650 -> 25.5 % -> 25 % -> servo 1625,
        exactly the measured table (the float map alone would give 1628)."""
        return whole_percent(fraction_from_pwm(self.channel_pwm(3), float(self.params["RC3_DZ"])))

    def _manual_steering(self) -> float:
        return fraction_from_pwm(self.channel_pwm(1), float(self.params["RC1_DZ"]))

    @property
    def throttle_fraction(self) -> float:
        """Throttle after the dead zone and slew limit, -1..1 (what servo 3 shows)."""
        return self._throttle_out

    def thrust_n(self) -> float:
        """Thrust a latched boat applies for the current throttle (N)."""
        fwd, rev = float(self.params["SIM_THR_FWD_N"]), float(self.params["SIM_THR_REV_N"])
        return thrust_from_fraction(self._throttle_out, fwd, rev)

    def gripper_servo(self) -> tuple[int, int] | None:
        """(servo channel, PWM) of the gripper as SERVO_OUTPUT_RAW reports it: GRIP_GRAB
        after a grab, GRIP_RELEASE after a release and at boot; None without a gripper."""
        if not self._gripper_configured:
            return None
        for ch in range(1, 17):
            if self.params.get(f"SERVO{ch}_FUNCTION", 0.0) == SERVO_FUNCTION_GRIPPER:
                return ch, self._gripper_pwm
        return None

    def servo_outputs(self) -> tuple[int, int]:
        """(ch1 steering PWM, ch3 throttle PWM) as SERVO_OUTPUT_RAW reports them."""
        return (
            int(round(RC_TRIM_PWM + 500.0 * self._steering_out)),
            int(round(RC_TRIM_PWM + 500.0 * self._throttle_out)),
        )


__all__ = ["Actuation"]

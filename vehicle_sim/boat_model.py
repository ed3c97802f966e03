"""The hull of a free boat: thrust, quadratic drag, kinematic yaw, sway (one step at a time).

It follows the plant of ArduPilot's SITL ``libraries/SITL/SIM_Sailboat.cpp`` (class
MotorBoat), which produced the reference traces in ``tests/data/sitl_traces/``, with the
constants made parameters so our own vessels use the same equations with their own hull:

* thrust (N) from the throttle servo, -1..1 (servo3 = 1500 + 500 x): the vessel's forward
  or reverse full-throttle thrust times the throttle (SITL: 50 N, i.e. 0.1 N per us);
* hull drag ``c u |u|`` along the hull (SITL: c = 0.5 N/(m/s)^2, 10 m/s at full throttle);
* yaw rate kinematic: ``u / R(s)`` with turning radius ``R(s) = R_full sin(d_max) /
  sin(s d_max)`` for steering ``s`` in -1..1 (SITL: turning circle 1.8 m at full rudder,
  d_max = 35 deg; ours: R_full = 2 L / sin(max_rudder), the paper's eq. 1 geometry), so
  no turn at u = 0 and the turn reverses astern;
* sway: SITL's only lateral force is the centripetal term (yaw rate x u), which exactly
  keeps the velocity turning with the hull; in body axes that leaves ``dv/dt = -k v``
  (k = sway damping, 0 in SITL: sway is never damped) and ``du/dt`` gains ``r v``.

Frame: the world's ENU (x east, y north, heading theta CCW from east, yaw rate CCW +);
body x ahead, body y to port; steering > 0 is right rudder (a clockwise turn). SI units.
Pure: no I/O, no clocks, plain floats (this runs every world step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.angles import wrap_angle_rad


@dataclass(frozen=True)
class HullParams:
    """One hull. ``turn_radius_full_m`` is the turning radius at full rudder."""

    mass_kg: float
    forward_thrust_n: float  # at throttle +1
    reverse_thrust_n: float  # at throttle -1 (a positive number)
    drag_n_per_mps2: float  # c in D = c u |u|
    turn_radius_full_m: float
    rudder_max_rad: float
    sway_damping_per_s: float = 0.0

    @property
    def top_speed_mps(self) -> float:
        """Steady forward speed at full throttle: sqrt(F / c)."""
        return math.sqrt(self.forward_thrust_n / self.drag_n_per_mps2)


#: ArduPilot SITL ``--model motorboat``: 2 kg, 0.1 N/us (50 N at 2000 us, both ways),
#: drag 0.5 u^2, turning circle 1.8 m at full rudder (35 deg), sway undamped.
SITL_MOTORBOAT = HullParams(
    mass_kg=2.0, forward_thrust_n=50.0, reverse_thrust_n=50.0, drag_n_per_mps2=0.5,
    turn_radius_full_m=0.9, rudder_max_rad=math.radians(35.0), sway_damping_per_s=0.0,
)


def drag_coefficient_from_top_speed(thrust_n: float, top_speed_mps: float) -> float:
    """c such that full thrust balances drag at the top speed: F / v_top^2.

    >>> drag_coefficient_from_top_speed(50.0, 10.0)
    0.5
    """
    return thrust_n / (top_speed_mps * top_speed_mps)


def turn_radius_full_from_geometry_m(length_L_m: float, max_rudder_rad: float) -> float:
    """Minimum turning radius of the paper's eq. (1) boat: 2 L / sin(max_rudder).

    >>> round(turn_radius_full_from_geometry_m(0.5, math.radians(45)), 4)
    1.4142
    """
    return 2.0 * length_L_m / math.sin(max_rudder_rad)


def thrust_from_throttle_n(throttle: float, forward_thrust_n: float,
                           reverse_thrust_n: float) -> float:
    """Propeller thrust (N) for a throttle -1..1 (clipped), linear in each direction.

    >>> thrust_from_throttle_n(0.02, 50.0, 50.0)  # servo3 1510 us on the SITL boat
    1.0
    >>> thrust_from_throttle_n(-2.0, 500.0, 300.0)
    -300.0
    """
    t = max(-1.0, min(1.0, throttle))
    return t * (forward_thrust_n if t >= 0.0 else reverse_thrust_n)


def hull_drag_n(surge_mps: float, drag_n_per_mps2: float) -> float:
    """Quadratic hull drag along the hull (opposes the motion): c u |u|.

    >>> hull_drag_n(3.0, 0.5), hull_drag_n(-2.0, 0.5)
    (4.5, -2.0)
    """
    return drag_n_per_mps2 * surge_mps * abs(surge_mps)


def yaw_rate_enu_radps(surge_mps: float, steering: float, turn_radius_full_m: float,
                       rudder_max_rad: float) -> float:
    """Kinematic yaw rate: -u sin(s d_max) / (R_full sin d_max), CCW +, so right rudder
    (s > 0) turns clockwise going ahead and anticlockwise astern; none at u = 0.

    >>> round(math.degrees(-yaw_rate_enu_radps(1.0, 1.0, 0.9, math.radians(35))), 1)
    63.7
    >>> yaw_rate_enu_radps(0.0, 1.0, 0.9, 0.6)
    0.0
    """
    s = max(-1.0, min(1.0, steering))
    return -surge_mps * math.sin(s * rudder_max_rad) / (turn_radius_full_m
                                                        * math.sin(rudder_max_rad)) + 0.0


def surge_acceleration_mss(thrust_n: float, drag_n: float, mass_kg: float,
                           yaw_rate_radps: float, sway_mps: float) -> float:
    """du/dt = (thrust - drag) / m + r v (body axes; the r v term moves sway into surge).

    >>> surge_acceleration_mss(10.0, 4.0, 2.0, 0.0, 0.0)
    3.0
    """
    return (thrust_n - drag_n) / mass_kg + yaw_rate_radps * sway_mps


def sway_acceleration_mss(sway_mps: float, sway_damping_per_s: float) -> float:
    """dv/dt = -k v: the centripetal force r u cancels the frame's -r u exactly (SITL).

    >>> sway_acceleration_mss(0.2, 0.0), sway_acceleration_mss(0.2, 2.0)
    (0.0, -0.4)
    """
    return -sway_damping_per_s * sway_mps + 0.0  # (no -0.0)


class BoatState:
    """Pose and body velocities of one free boat (mutable, plain floats).

    >>> b = BoatState(0.0, 0.0, 0.0)
    >>> for _ in range(2000): b.step(1.0, 0.0, SITL_MOTORBOAT, 0.01)
    >>> round(b.u, 2), round(b.x, 0)  # full throttle: 10 m/s, 0.25 u^2 drag per kg
    (10.0, 197.0)
    """

    __slots__ = ("x", "y", "theta", "u", "v", "r")

    def __init__(self, x: float, y: float, theta: float, u: float = 0.0, v: float = 0.0,
                 r: float = 0.0) -> None:
        self.x, self.y, self.theta = float(x), float(y), float(theta)
        self.u, self.v, self.r = float(u), float(v), float(r)

    def world_velocity(self) -> tuple[float, float]:
        c, s = math.cos(self.theta), math.sin(self.theta)
        return self.u * c - self.v * s, self.u * s + self.v * c

    def step(self, throttle: float, steering: float, hull: HullParams, dt_s: float) -> None:
        """One step: yaw from the current speed (as SITL), then surge with semi-implicit
        drag (stable for any dt), sway decay, and the position from the new velocity."""
        r = yaw_rate_enu_radps(self.u, steering, hull.turn_radius_full_m, hull.rudder_max_rad)
        thrust = thrust_from_throttle_n(throttle, hull.forward_thrust_n, hull.reverse_thrust_n)
        m = hull.mass_kg
        # u' = (T - c u|u|)/m + r v, with the drag taken implicitly in its linearised form
        u = (self.u + dt_s * (thrust / m + r * self.v)) / (
            1.0 + dt_s * hull.drag_n_per_mps2 * abs(self.u) / m)
        v = self.v / (1.0 + dt_s * hull.sway_damping_per_s)
        theta = self.theta + r * dt_s
        theta = wrap_angle_rad(float(theta))
        c, s = math.cos(theta), math.sin(theta)
        self.x += dt_s * (u * c - v * s)
        self.y += dt_s * (u * s + v * c)
        self.theta, self.u, self.v, self.r = theta, u, v, r


def _clip_unit(a: np.ndarray) -> np.ndarray:
    """``max(-1.0, min(1.0, x))`` element-wise as Python computes it (NaN -> -1.0)."""
    a = np.where(a < 1.0, a, 1.0)
    return np.where(a > -1.0, a, -1.0)


def step_boats(boats: list[BoatState], throttle: list[float], steering: list[float],
               hulls: list[HullParams], dt_s: float) -> None:
    """:meth:`BoatState.step` of many boats at once: the same operations in the same
    order, element-wise, so the same floats bit for bit (tests/test_boat_batch.py checks
    it by Hypothesis against the one-boat step).

    >>> a, b = BoatState(0.0, 0.0, 0.0), BoatState(0.0, 0.0, 0.0)
    >>> for _ in range(50):
    ...     a.step(0.8, 0.3, SITL_MOTORBOAT, 0.01)
    ...     step_boats([b], [0.8], [0.3], [SITL_MOTORBOAT], 0.01)
    >>> (a.x, a.y, a.theta, a.u, a.v, a.r) == (b.x, b.y, b.theta, b.u, b.v, b.r)
    True
    """
    u0 = np.array([b.u for b in boats], dtype=float)
    v0 = np.array([b.v for b in boats], dtype=float)
    rudder = np.array([h.rudder_max_rad for h in hulls], dtype=float)
    radius = np.array([h.turn_radius_full_m for h in hulls], dtype=float)
    mass = np.array([h.mass_kg for h in hulls], dtype=float)
    s = _clip_unit(np.array(steering, dtype=float))
    r = -u0 * np.sin(s * rudder) / (radius * np.sin(rudder)) + 0.0  # yaw_rate_enu_radps
    t = _clip_unit(np.array(throttle, dtype=float))  # thrust_from_throttle_n
    thrust = t * np.where(t >= 0.0, [h.forward_thrust_n for h in hulls],
                          [h.reverse_thrust_n for h in hulls])
    u = (u0 + dt_s * (thrust / mass + r * v0)) / (
        1.0 + dt_s * np.array([h.drag_n_per_mps2 for h in hulls]) * np.abs(u0) / mass)
    v = v0 / (1.0 + dt_s * np.array([h.sway_damping_per_s for h in hulls]))
    theta = wrap_angle_rad(np.array([b.theta for b in boats], dtype=float) + r * dt_s)
    c, sn = np.cos(theta), np.sin(theta)
    x = np.array([b.x for b in boats], dtype=float) + dt_s * (u * c - v * sn)
    y = np.array([b.y for b in boats], dtype=float) + dt_s * (u * sn + v * c)
    for b, xb, yb, thb, ub, vb, rb in zip(boats, x.tolist(), y.tolist(), theta.tolist(),
                                          u.tolist(), v.tolist(), r.tolist(), strict=True):
        b.x, b.y, b.theta, b.u, b.v, b.r = xb, yb, thb, ub, vb, rb

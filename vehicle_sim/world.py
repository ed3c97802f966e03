"""The physics world: N vessels and one floating object, stepped with a fixed dt.

Each vessel has a ``model``:

* ``"ideal"`` (the paper's boats): a free vessel follows eq. (1); what drives it is either a
  velocity setpoint tracked by eq. (2) (what its autopilot does in GUIDED) or a direct
  speed/rudder pair (MANUAL). Speed changes instantly, it stops dead.
* ``"ardupilot"`` (realistic): a free vessel is a hull (:mod:`vehicle_sim.boat_model`:
  thrust, quadratic drag, inertia, kinematic yaw, sway) driven by throttle and steering
  servo outputs (:meth:`World.set_actuators`), which its autopilot computes with ArduPilot
  Rover's controllers (:mod:`vehicle_sim.rover_control`).

A latched vessel (either model) is rigid with the object, and its thrust acts on the object
through eqs. (3)-(4). The world keeps score of hull intrusions and vessel-vessel contacts.
No I/O and no clocks: time advances only through :meth:`World.step`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controllers.angles import body_to_world_point, rotation_2d, world_to_body_point, wrap_angle_rad
from controllers.attachment import DEFAULT_ACHIEVABLE_CONE_RAD
from controllers.capability import thrust_jacobian
from controllers.contact_scoring import candidate_pairs, prepare_pair_search, score_contacts
from controllers.hull import ConvexHull
from controllers.kinematics import (
    PAPER_HEADING_GAIN_K_U,
    PAPER_LENGTH_L_M,
    PAPER_MAX_RUDDER_RAD,
    PAPER_MAX_SPEED_MPS,
    advance_vessel_poses,
    open_water_velocity_tracker,
    track_velocities,
    vessel_turn_rates_radps,
)
from controllers.object_dynamics import integrate_object_state, object_world_acceleration
from vehicle_sim.boat_model import (
    BoatState,
    HullParams,
    drag_coefficient_from_top_speed,
    step_boats,
    turn_radius_full_from_geometry_m,
)

VESSEL_MODELS = ("ideal", "ardupilot")
GRIPPER_KINDS = ("sensing", "servo")
BATCH_HULLS_FROM = 8  # free hulls stepped as arrays from this many (fewer: one by one)


@dataclass(frozen=True)
class VesselSpec:
    name: str
    start_pose_world: np.ndarray  # [x_m, y_m, theta_rad]
    forward_thrust_limit_n: float
    reverse_thrust_limit_n: float
    length_L_m: float = PAPER_LENGTH_L_M
    max_rudder_rad: float = PAPER_MAX_RUDDER_RAD
    max_speed_mps: float = PAPER_MAX_SPEED_MPS
    heading_gain_K_u: float = PAPER_HEADING_GAIN_K_U
    has_gripper: bool = True
    #: "ideal" (eqs. 1-2, the paper's boats) | "ardupilot" (hull + Rover controllers)
    model: str = "ideal"
    #: "sensing" (grab FAILED out of reach) | "servo" (ACCEPTED anywhere, like ArduPilot's
    #: servo gripper; latches only if the hull is within reach)
    gripper: str = "sensing"
    # --- hull of an "ardupilot" vessel (see docs/simulator.md for the defaults' reasons) ---
    hull_mass_kg: float = 50.0
    top_speed_mps: float | None = None  # at full throttle; None: 2 x max_speed_mps
    sway_damping_per_s: float = 1.0
    turn_radius_full_m: float | None = None  # None: 2 L / sin(max_rudder) (eq. 1)
    cruise_throttle_pct: float | None = None  # CRUISE_THROTTLE; None: see cruise_throttle

    def __post_init__(self) -> None:
        if self.model not in VESSEL_MODELS:
            raise ValueError(f"model: must be one of {list(VESSEL_MODELS)} (got {self.model!r})")
        if self.gripper not in GRIPPER_KINDS:
            raise ValueError(f"gripper: must be one of {list(GRIPPER_KINDS)} "
                             f"(got {self.gripper!r})")

    @property
    def top_speed(self) -> float:
        """Full-throttle speed (m/s) of the hull."""
        return 2.0 * self.max_speed_mps if self.top_speed_mps is None else self.top_speed_mps

    def hull(self) -> HullParams:
        """The hull parameters of the "ardupilot" model, from this vessel's config."""
        radius = (turn_radius_full_from_geometry_m(self.length_L_m, self.max_rudder_rad)
                  if self.turn_radius_full_m is None else self.turn_radius_full_m)
        return HullParams(
            mass_kg=self.hull_mass_kg,
            forward_thrust_n=self.forward_thrust_limit_n,
            reverse_thrust_n=self.reverse_thrust_limit_n,
            drag_n_per_mps2=drag_coefficient_from_top_speed(self.forward_thrust_limit_n,
                                                            self.top_speed),
            turn_radius_full_m=radius,
            rudder_max_rad=self.max_rudder_rad,
            sway_damping_per_s=self.sway_damping_per_s,
        )

    @property
    def cruise_throttle(self) -> float:
        """CRUISE_THROTTLE (%) for this vessel: the configured value, else 1.2 x the
        throttle that really holds CRUISE_SPEED (= max_speed_mps) on this hull, i.e. tuned
        as (un)well as the SITL motorboat's defaults (30 % where 25 % would do)."""
        if self.cruise_throttle_pct is not None:
            return self.cruise_throttle_pct
        return min(100.0, 120.0 * (self.max_speed_mps / self.top_speed) ** 2)


@dataclass(frozen=True)
class ObjectSpec:
    hull: ConvexHull
    mass_kg: float  # lumped: object and attached vessels (NOTES P4)
    inertia_kg_m2: float
    damping_linear_per_s: float
    damping_angular_per_s: float
    start_pose_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    literal_damping: bool = False


@dataclass(frozen=True)
class LatchRules:
    """When a latch request succeeds (NOTES P13 and P9)."""

    capture_distance_m: float = 0.2
    achievable_cone_rad: float = DEFAULT_ACHIEVABLE_CONE_RAD


@dataclass
class _Vessel:
    spec: VesselSpec
    pose: np.ndarray
    speed_mps: float = 0.0
    rudder_rad: float = 0.0
    velocity_setpoint: np.ndarray | None = None
    thrust_n: float = 0.0
    attachment_body: np.ndarray | None = None  # [x_i, y_i, theta_i] once latched
    boat: BoatState | None = None  # "ardupilot" model: the hull's state
    hull: HullParams | None = None
    throttle: float = 0.0  # "ardupilot" model: servo outputs, -1..1
    steering: float = 0.0


@dataclass
class WorldStats:
    max_hull_intrusion_m: float = 0.0
    min_vessel_distance_m: float = math.inf
    contact_events: int = 0


class World:
    """Deterministic fixed-step simulation of the vessels and the object.

    >>> from controllers.hull import ConvexHull
    >>> obj = ObjectSpec(ConvexHull.rectangle(3, 2), 1000.0, 1083.0, 0.25, 0.25)
    >>> v = VesselSpec("a", np.array([5.0, 0.0, np.pi]), 500.0, 300.0)
    >>> w = World([v], obj)
    >>> w.set_velocity_setpoint(0, np.array([-1.0, 0.0]))
    >>> for _ in range(100): w.step(0.01)
    >>> w.vessel_pose(0).round(3).tolist()
    [4.0, 0.0, 3.142]
    """

    def __init__(
        self,
        vessels: list[VesselSpec],
        obj: ObjectSpec,
        latch_rules: LatchRules | None = None,
        contact_distance_m: float = 0.3,
    ) -> None:
        self.object_spec = obj
        self.latch_rules = latch_rules or LatchRules()
        self.contact_distance_m = contact_distance_m
        self.time_s = 0.0
        self._vessels = [_Vessel(spec=s, pose=np.array(s.start_pose_world, float)) for s in vessels]
        for v in self._vessels:
            if v.spec.model == "ardupilot":
                v.hull = v.spec.hull()
                v.boat = BoatState(*v.pose)
        self.object_pose = np.array(obj.start_pose_world, dtype=float)
        self.object_velocity = np.zeros(3)
        self.stats = WorldStats()
        self._in_contact: set[tuple[int, int]] = set()
        prepare_pair_search(len(self._vessels))

    # --- observation ----------------------------------------------------------------------
    @property
    def vessel_count(self) -> int:
        return len(self._vessels)

    def vessel_spec(self, i: int) -> VesselSpec:
        return self._vessels[i].spec

    def vessel_pose(self, i: int) -> np.ndarray:
        v = self._vessels[i]
        if v.attachment_body is None:
            return v.pose.copy()
        p = body_to_world_point(self.object_pose, v.attachment_body[:2])
        return np.array([p[0], p[1], wrap_angle_rad(self.object_pose[2] + v.attachment_body[2])])

    def vessel_xy(self, i: int) -> tuple[float, float]:
        """Vessel i's world position, the same floats as ``vessel_pose(i)[:2]`` without
        building the pose (a free vessel's: its own; a latched one's: from the object)."""
        v = self._vessels[i]
        if v.attachment_body is None:
            p = v.pose
            return p[0], p[1]
        q = body_to_world_point(self.object_pose, v.attachment_body[:2])
        return q[0], q[1]

    def vessel_theta(self, i: int) -> float:
        """Vessel i's heading, the same float as ``vessel_pose(i)[2]`` without the pose."""
        v = self._vessels[i]
        if v.attachment_body is None:
            return float(v.pose[2])
        return float(wrap_angle_rad(self.object_pose[2] + v.attachment_body[2]))

    def vessel_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Every vessel's world position (n, 2), as :meth:`vessel_pose` gives it, and
        which are latched (n,), in one call."""
        pos = np.ascontiguousarray(
            np.array([v.pose for v in self._vessels], float).reshape(-1, 3)[:, :2])
        latched = np.array([v.attachment_body is not None for v in self._vessels], bool)
        if latched.any():
            body = np.array([v.attachment_body[:2] for v in self._vessels
                             if v.attachment_body is not None])
            pos[latched] = body_to_world_point(self.object_pose, body)
        return pos, latched

    def vessel_velocity(self, i: int) -> np.ndarray:
        v = self._vessels[i]
        if v.attachment_body is None:
            if v.boat is not None:
                return np.array(v.boat.world_velocity())
            th = v.pose[2]
            return v.speed_mps * np.array([math.cos(th), math.sin(th)])
        r = rotation_2d(self.object_pose[2]) @ v.attachment_body[:2]
        w = self.object_velocity[2]
        return self.object_velocity[:2] + w * np.array([-r[1], r[0]])

    def vessel_velocity_xy(self, i: int) -> tuple[float, float]:
        """:meth:`vessel_velocity` as two floats (a free hull's without the array)."""
        v = self._vessels[i]
        if v.attachment_body is None and v.boat is not None:
            return v.boat.world_velocity()
        vel = self.vessel_velocity(i)
        return float(vel[0]), float(vel[1])

    def is_latched(self, i: int) -> bool:
        return self._vessels[i].attachment_body is not None

    def attachment_pose(self, i: int) -> np.ndarray | None:
        a = self._vessels[i].attachment_body
        return None if a is None else a.copy()

    def vessel_thrust(self, i: int) -> float:
        return self._vessels[i].thrust_n

    def vessel_actuation(self, i: int) -> tuple[float, float]:
        """(speed_mps, rudder_rad) of a free vessel's last step (for an "ardupilot" vessel:
        its surge speed and the rudder angle its steering servo gives)."""
        v = self._vessels[i]
        if v.boat is not None:
            return v.boat.u, -v.steering * v.spec.max_rudder_rad
        return v.speed_mps, v.rudder_rad

    def vessel_body_velocity(self, i: int) -> tuple[float, float, float]:
        """(surge u m/s, sway v m/s to port, yaw rate rad/s CCW) of a free vessel."""
        v = self._vessels[i]
        if v.boat is not None:
            return v.boat.u, v.boat.v, v.boat.r
        return v.speed_mps, 0.0, self.vessel_yaw_rate(i)

    def vessel_yaw_rate(self, i: int) -> float:
        """Heading rate (rad/s, CCW) of vessel i: the object's if latched, else its own."""
        v = self._vessels[i]
        if v.attachment_body is not None:
            return float(self.object_velocity[2])
        if v.boat is not None:
            return v.boat.r
        return v.speed_mps * math.sin(v.rudder_rad) / (2.0 * v.spec.length_L_m)

    def vessel_model(self, i: int) -> str:
        return self._vessels[i].spec.model

    def set_actuators(self, i: int, throttle: float, steering: float) -> None:
        """"ardupilot" vessel: servo outputs, throttle and steering in -1..1 (steering > 0 =
        right rudder). A latched vessel ignores them (its thrust comes from set_thrust)."""
        v = self._vessels[i]
        v.velocity_setpoint = None
        t, s = float(throttle), float(steering)  # min(1, max(-1, x)) (NaN: -1), no calls
        t = t if t > -1.0 else -1.0
        s = s if s > -1.0 else -1.0
        v.throttle = t if t < 1.0 else 1.0
        v.steering = s if s < 1.0 else 1.0

    # --- actuation --------------------------------------------------------------------------
    def set_velocity_setpoint(self, i: int, velocity_world_mps: np.ndarray | None) -> None:
        """GUIDED: track this world velocity with eq. (2) (None or zero stops the vessel)."""
        v = self._vessels[i]
        v.velocity_setpoint = None if velocity_world_mps is None else np.array(velocity_world_mps)

    def set_speed_rudder(self, i: int, speed_mps: float, rudder_rad: float) -> None:
        """MANUAL on a free vessel: direct speed and rudder (clipped to the vessel's limits).
        An "ardupilot" vessel gets the throttle and steering that hold them in steady state."""
        v = self._vessels[i]
        v.velocity_setpoint = None
        if v.boat is not None and v.hull is not None:
            top = v.hull.top_speed_mps
            f = max(-1.0, min(1.0, speed_mps / top))
            thr = math.copysign(f * f, f)
            if thr < 0:
                thr *= v.hull.forward_thrust_n / v.hull.reverse_thrust_n
            self.set_actuators(i, thr, -rudder_rad / v.spec.max_rudder_rad)
            return
        v.speed_mps = float(np.clip(speed_mps, -v.spec.max_speed_mps, v.spec.max_speed_mps))
        v.rudder_rad = float(np.clip(rudder_rad, -v.spec.max_rudder_rad, v.spec.max_rudder_rad))

    def set_thrust(self, i: int, thrust_n: float) -> None:
        """Thrust of a latched vessel on the object (clipped to its own limits, P2)."""
        s = self._vessels[i].spec
        self._vessels[i].thrust_n = float(
            np.clip(thrust_n, -s.reverse_thrust_limit_n, s.forward_thrust_limit_n)
        )

    def try_latch(self, i: int) -> tuple[bool, str]:
        """Latch vessel i if it is within the capture distance of the hull with an
        achievable heading (thrust into the hull within the cone of a face normal, P9/P13).
        Returns (ok, reason)."""
        v = self._vessels[i]
        if v.attachment_body is not None:
            return True, "already latched"
        hull = self.object_spec.hull
        p_body = world_to_body_point(self.object_pose, v.pose[:2])
        dist = abs(float(hull.signed_distance_m(p_body)))
        if dist > self.latch_rules.capture_distance_m:
            reach = self.latch_rules.capture_distance_m
            return False, f"hull out of reach ({dist:.2f} m > {reach:.2f} m)"
        s = hull.closest_param(p_body)
        theta_body = float(wrap_angle_rad(v.pose[2] - self.object_pose[2]))
        heading = np.array([math.cos(theta_body), math.sin(theta_body)])
        # every face within reach may serve (near a corner, either face: NOTES P9)
        best = max(float(heading @ n) for n in _faces_within(hull, p_body, dist + 1e-9,
                                                             self.latch_rules.capture_distance_m))
        off_deg = math.degrees(math.acos(max(-1.0, min(1.0, best))))
        if off_deg > math.degrees(self.latch_rules.achievable_cone_rad) + 1e-9:
            cone_deg = math.degrees(self.latch_rules.achievable_cone_rad)
            return False, f"heading {off_deg:.0f} deg off the hull normal (cone {cone_deg:.0f} deg)"
        contact = hull.point_at(s)
        v.attachment_body = np.array([contact[0], contact[1], theta_body])
        v.velocity_setpoint = None
        v.speed_mps = 0.0
        v.rudder_rad = 0.0
        v.thrust_n = 0.0
        v.throttle = v.steering = 0.0
        return True, "latched"

    def release(self, i: int) -> None:
        v = self._vessels[i]
        if v.attachment_body is None:
            return
        v.pose = self.vessel_pose(i)
        v.attachment_body = None
        v.thrust_n = 0.0
        v.speed_mps = 0.0
        if v.boat is not None:
            v.boat = BoatState(*v.pose)

    # --- time -------------------------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        """Advance the world by dt: free vessels by eqs. (1)-(2), the object by eqs. (3)-(4)."""
        latched = [i for i, v in enumerate(self._vessels) if v.attachment_body is not None]
        ideal: list[_Vessel] = []
        hulls: list[_Vessel] = []
        for v in self._vessels:
            if v.attachment_body is not None:
                continue
            if v.boat is not None and v.hull is not None:
                if v.velocity_setpoint is not None:  # a bare world driven by setpoints
                    self._track_setpoint_realistic(v)
                hulls.append(v)
                continue
            ideal.append(v)
        if hulls:
            self._step_hulls(hulls, dt_s)
        if ideal:
            self._step_ideal_vessels(ideal, dt_s)
        obj = self.object_spec
        if latched:
            poses = np.array([self._vessels[i].attachment_body for i in latched])
            thrust = np.array([self._vessels[i].thrust_n for i in latched])
            body_acc = thrust_jacobian(poses, obj.mass_kg, obj.inertia_kg_m2) @ thrust
        else:
            body_acc = np.zeros(3)
        acc = object_world_acceleration(
            body_acc,
            self.object_pose,
            self.object_velocity,
            obj.damping_linear_per_s,
            obj.damping_angular_per_s,
            literal_damping=obj.literal_damping,
        )
        self.object_pose, self.object_velocity = integrate_object_state(
            self.object_pose, self.object_velocity, acc, dt_s
        )
        self.time_s += dt_s
        self._score()

    @staticmethod
    def _step_hulls(free: list[_Vessel], dt_s: float) -> None:
        """The free "ardupilot" hulls: one at a time for a few, as arrays for a fleet
        (:func:`~vehicle_sim.boat_model.step_boats`: the same floats)."""
        if len(free) < BATCH_HULLS_FROM:
            for v in free:
                assert v.boat is not None and v.hull is not None
                v.boat.step(v.throttle, v.steering, v.hull, dt_s)
        else:
            step_boats([v.boat for v in free], [v.throttle for v in free],  # type: ignore[misc]
                       [v.steering for v in free], [v.hull for v in free], dt_s)  # type: ignore[misc]
        for v in free:
            b, pose = v.boat, v.pose
            assert b is not None
            pose[0], pose[1], pose[2] = b.x, b.y, b.theta

    @staticmethod
    def _step_ideal_vessels(ideal: list[_Vessel], dt_s: float) -> None:
        """The paper's free vessels, all at once: eq. (2) for those with a velocity setpoint
        (the others keep their speed and rudder), then eq. (1) exactly over ``dt_s``
        (:mod:`controllers.kinematics`, the one implementation of the motion)."""
        tracking = [v for v in ideal if v.velocity_setpoint is not None]
        if tracking:
            speed, rudder = track_velocities(
                np.array([v.velocity_setpoint for v in tracking], dtype=float)[:, :2],
                np.array([v.pose[2] for v in tracking], dtype=float),
                heading_gain_K_u=np.array([v.spec.heading_gain_K_u for v in tracking]),
                length_L_m=np.array([v.spec.length_L_m for v in tracking]),
                max_speed_mps=np.array([v.spec.max_speed_mps for v in tracking]),
                max_rudder_rad=np.array([v.spec.max_rudder_rad for v in tracking]))
            for v, u, d in zip(tracking, speed, rudder, strict=True):
                v.speed_mps, v.rudder_rad = float(u), float(d)
        speeds = np.array([v.speed_mps for v in ideal])
        lengths = np.array([v.spec.length_L_m for v in ideal])
        poses = advance_vessel_poses(
            np.array([v.pose for v in ideal], dtype=float), speeds,
            vessel_turn_rates_radps(speeds, np.array([v.rudder_rad for v in ideal]), lengths),
            dt_s)
        for v, pose in zip(ideal, poses, strict=True):
            v.pose = pose

    @staticmethod
    def _track_setpoint_realistic(v: _Vessel) -> None:
        """set_velocity_setpoint on an "ardupilot" vessel without an autopilot: the eq. (2)
        speed and rudder, turned into the throttle and steering that hold them."""
        assert v.boat is not None and v.hull is not None and v.velocity_setpoint is not None
        speed, rudder = open_water_velocity_tracker(
            v.velocity_setpoint, v.boat.theta, heading_gain_K_u=v.spec.heading_gain_K_u,
            length_L_m=v.spec.length_L_m, max_speed_mps=v.spec.max_speed_mps,
            max_rudder_rad=v.spec.max_rudder_rad)
        f = max(-1.0, min(1.0, speed / v.hull.top_speed_mps))
        v.throttle = math.copysign(f * f, f)
        v.steering = max(-1.0, min(1.0, -rudder / v.spec.max_rudder_rad))

    def _score(self) -> None:
        """Hull intrusion and vessel contacts from the true poses: the rule of
        :func:`controllers.contact_scoring.score_contacts` (the ground station's too)."""
        if not self._vessels:
            return
        positions, latched = self.vessel_positions()
        pairs = candidate_pairs(positions, latched, self.contact_distance_m)
        score = score_contacts(self.object_spec.hull, self.object_pose, positions, latched,
                               self._in_contact, self.contact_distance_m,
                               candidate_pairs=pairs)
        self.stats.max_hull_intrusion_m = max(self.stats.max_hull_intrusion_m,
                                              score.max_intrusion_m)
        self.stats.min_vessel_distance_m = min(self.stats.min_vessel_distance_m,
                                               score.min_distance_m)
        self.stats.contact_events += score.new_contacts
        self._in_contact = set(score.in_contact)


def _faces_within(hull: ConvexHull, point_body: np.ndarray, closest_m: float,
                  reach_m: float) -> list[np.ndarray]:
    """Inward normals of the hull faces within ``reach_m`` of a point (at least the closest)."""
    a = hull.vertices_m
    e = hull.edge_vectors_m
    u = np.clip(((point_body - a) * e).sum(axis=1) / hull.edge_lengths_m**2, 0.0, 1.0)
    d = np.linalg.norm(a + u[:, None] * e - point_body, axis=1)
    near = d <= max(reach_m, closest_m)
    return [n for n, ok in zip(hull.edge_inward_normals, near, strict=True) if ok]

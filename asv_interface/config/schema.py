"""The mission config's schema: one frozen dataclass per section, and every default.

The defaults written here are the only ones: the section parsers
(:mod:`asv_interface.config.sections`) read them from these fields
(:class:`asv_interface.config.reader.Reader` looks a key up in its section's dataclass), so
a missing field gets exactly the value the dataclass says.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from controllers.attachment import DEFAULT_ACHIEVABLE_CONE_RAD
from controllers.engagement import EngagementConfig
from controllers.hull import ConvexHull
from controllers.kinematics import (
    PAPER_HEADING_GAIN_K_U,
    PAPER_LENGTH_L_M,
    PAPER_MAX_RUDDER_RAD,
    PAPER_MAX_SPEED_MPS,
)

DEFAULT_MISSION_NAME = "mission"  # MissionConfig.name when the file gives none


def default_vessel_name(index: int) -> str:
    """A vessel's name when its table gives none: ``asv1``, ``asv2``, ...

    >>> default_vessel_name(0)
    'asv1'
    """
    return f"asv{index + 1}"


def default_vessel_sysid(index: int) -> int:
    """A vessel's MAVLink sysid when its table gives none: its position, from 1."""
    return index + 1


_ENG = EngagementConfig()  # the engagement's defaults, written once (in controllers/)


class ConfigError(ValueError):
    """A config file is unreadable or a field is missing or invalid."""


# --- sections -----------------------------------------------------------------------------
@dataclass(frozen=True)
class ThrottleMap:
    """Thrust (N) -> normalised throttle (-1..1) for MAVLink MANUAL_CONTROL z / RC3.

    ``kind = "linear"``: throttle = thrust / limit (forward or reverse). ``kind = "curve"``:
    piecewise-linear through ``thrust_points_n`` / ``throttle_points``. ``deadzone_us`` is
    the autopilot's RC3_DZ: the map adds it so small thrusts are not swallowed.
    """

    kind: str = "linear"
    thrust_points_n: tuple[float, ...] = ()
    throttle_points: tuple[float, ...] = ()
    deadzone_us: float = 30.0


@dataclass(frozen=True)
class VesselConfig:
    name: str
    sysid: int
    start_pose_world: np.ndarray  # [x_m, y_m, theta_rad] (simulator start)
    forward_thrust_limit_n: float
    reverse_thrust_limit_n: float
    length_L_m: float = PAPER_LENGTH_L_M
    max_rudder_rad: float = PAPER_MAX_RUDDER_RAD
    max_speed_mps: float = PAPER_MAX_SPEED_MPS
    heading_gain_K_u: float = PAPER_HEADING_GAIN_K_U
    has_gripper: bool = True
    # the gripper's servo output as SERVO_OUTPUT_RAW shows it (SERVOn_FUNCTION = 28): the
    # ground station checks it every tick against what it believes; 0 = not checked
    gripper_servo_channel: int = 9
    gripper_grab_pwm: int = 1900  # GRIP_GRAB
    gripper_release_pwm: int = 1100  # GRIP_RELEASE
    connection: str = ""  # GCS-side pymavlink connection string; "" = from [sim]
    throttle_map: ThrottleMap = field(default_factory=ThrottleMap)
    # hull of the simulator's realistic ("ardupilot") model; see docs/simulator.md
    hull_mass_kg: float = 50.0
    top_speed_mps: float | None = None  # full-throttle speed; None = 2 x max_speed_mps
    sway_damping_per_s: float = 1.0
    turn_radius_full_m: float | None = None  # None = 2 L / sin(max_rudder)
    cruise_throttle_pct: float | None = None  # None = 1.2 x what holds max_speed_mps
    signing_key_file: str = ""  # absolute path of the MAVLink 2 signing key; "" = unsigned
    udp_peer: str = ""  # UDP: "" = first peer heard, "any" = no lock, "host:port" = only it


@dataclass(frozen=True)
class ObjectConfig:
    hull: ConvexHull
    mass_kg: float
    inertia_kg_m2: float
    damping_linear_per_s: float
    damping_angular_per_s: float
    start_pose_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    literal_damping: bool = False  # NOTES P4
    tracker_sysid: int = 100
    tracker_connection: str = ""
    tracker_signing_key_file: str = ""
    tracker_udp_peer: str = ""


@dataclass(frozen=True)
class AttachmentConfig:
    method: str = "paper"  # "paper" (single climb, eq. 5) | "global" (many starts)
    measure: str = "volume"  # "volume" | "task_compatibility"
    task_direction_body: tuple[float, float, float] = (1.0, 0.0, 0.0)
    literal_task_compatibility: bool = False  # NOTES P5
    normalised_jacobian: bool = False  # NOTES P5 option
    achievable_cone_rad: float = DEFAULT_ACHIEVABLE_CONE_RAD  # NOTES P9
    min_separation_m: float = 0.5  # NOTES P10
    max_iterations: int = 2000
    global_starts: int = 64


@dataclass(frozen=True)
class EngagementSettings:
    """The ``[engagement]`` table. Defaults come from the controllers' own
    :class:`controllers.engagement.EngagementConfig` (written once, there);
    :func:`gcs.controller_settings.engagement_config` turns this into that config.
    ``docs/configuration.md`` documents every field."""

    method: str = _ENG.method  # "docking" (default) | "paper" (eq. 6)
    gain_K_e: float = _ENG.gain_K_e
    capture_distance_m: float = _ENG.capture_distance_m  # NOTES P13
    heading_tolerance_rad: float = _ENG.heading_tolerance_rad
    contact_distance_m: float = _ENG.contact_distance_m
    timeout_s: float = 300.0  # ArduPilot boats may need several passes
    vessel_response: str = ""  # "ardupilot" | "ideal"; "" = follow sim.vessel_model
    approach_speed_mps: float | None = _ENG.approach_speed_mps  # None: each vessel's max
    terminal_speed_mps: float = _ENG.terminal_speed_mps
    decel_mps2: float = _ENG.decel_mps2
    standoff_m: float | None = None  # shortest terminal run; None: the response's preset
    hull_clearance_m: float = _ENG.hull_clearance_m
    turn_radius_margin: float | None = None  # None: the vessel response's preset
    max_passes: int = _ENG.max_passes
    backoff_distance_m: float = _ENG.backoff_distance_m
    separation_moving_m: float | None = None  # None: the vessel response's preset
    separation_static_m: float = _ENG.separation_static_m
    latency_s: float | None = _ENG.latency_s  # None: estimated online
    via_poses_max: int = _ENG.via_poses_max  # 2: paths round two hull corners (slower plan)


@dataclass(frozen=True)
class ManipulationConfig:
    allocator: str = "paper"  # "pinv" | "paper" | "optimal"
    K_p: float = 10.0
    K_v: float = 10.0
    K_ptheta: float = 10.0
    K_vtheta: float = 10.0
    null_space_gain_K_N: float = 1.0
    redistribution_max_iterations: int = 50
    damping_feedforward: bool = False  # NOTES P14 option
    # predict the object one link round trip ahead before eq. (7) (a Smith predictor)
    latency_compensation: bool = True
    literal_max_scale: bool = False  # NOTES P16 option


@dataclass(frozen=True)
class MissionSettings:
    waypoints_world: tuple[np.ndarray, ...]  # object target poses [x_m, y_m, theta_rad]
    dt_s: float = 0.01
    control_period_s: float = 0.05
    max_duration_s: float = 300.0
    settle_position_m: float = 0.1
    settle_angle_rad: float = 0.05
    settle_hold_s: float = 5.0  # object must stay inside the tolerance this long
    settle_speed_mps: float = 0.03  # ... and at rest: slower than this ...
    settle_yaw_rate_radps: float = 0.03  # ... and turning slower than this
    settle_speed_window_s: float = 1.0  # speeds averaged over this long (0: one reading)
    degraded_mode: bool = True  # a vessel lost while moving: carry on without it if J allows
    brake_timeout_s: float = 20.0  # a stop while moving brakes the object at most this long
    waypoint_switch_m: float = 0.5  # intermediate waypoints: switch when this close
    detach_distance_m: float = 0.5  # a latched vessel this far from its attachment point: off
    tracker_disagreement_m: float = 1.0  # tracker vs pose fused from latched vessels: stop
    # goals (config waypoints and goals sent while running) must lie inside this area:
    operating_area_radius_m: float = 1000.0  # around the geodetic origin (world [0, 0])
    operating_area_polygon_m: tuple[tuple[float, float], ...] = ()  # convex or not; () = none
    max_goal_waypoints: int = 100


@dataclass(frozen=True)
class SimSettings:
    geodetic_origin: tuple[float, float, float] = (38.9786, -76.4800, 0.0)  # lat, lon, alt
    host: str = "127.0.0.1"
    base_port: int = 14550  # vessel i listens on base_port + i; the tracker on base + n
    startup_delay_s: float = 3.0  # arming refused and GUIDED inert this long after start
    fs_gcs_enable: int = 1
    mot_slewrate_pct_per_s: float = 100.0  # ArduPilot MOT_SLEWRATE (0 = no limit)
    vessel_model: str = "ardupilot"  # "ardupilot" (hull + Rover controllers) | "ideal" (1)-(2)
    gripper: str = "servo"  # "servo" (ACCEPTED anywhere) | "sensing" (FAILED out of reach)
    # fault injection (asv_interface/fault_specs.py): "kill:VESSEL@t=S" / "reboot:VESSEL@latched+S"
    faults: tuple[str, ...] = ()
    reboot_silence_s: float = 2.0  # a rebooting autopilot is silent this long (sim time)
    # autopilot parameters every simulated boat boots with (e.g. {RC_OVERRIDE_TIME = -1}),
    # over the simulator's defaults and the fields above; checked against ArduPilot's ranges
    params: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True)
class GcsSettings:
    sysid: int = 255
    compid: int = 190
    heartbeat_hz: float = 1.0
    telemetry_hz: float = 20.0
    command_timeout_s: float = 1.5
    command_retries: int = 3
    arm_timeout_s: float = 90.0
    link_timeout_s: float = 1.5  # mission time without telemetry before a link counts as lost


@dataclass(frozen=True)
class BusSettings:
    enabled: bool = True
    prefix: str = "swarm"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    remote_goals: bool = False  # accept new goals from Zenoh (``<prefix>/mission/goal``)
    # Zenoh's own authentication, for listening beyond loopback (paths are absolute):
    tls_root_ca_certificate: str = ""
    tls_listen_certificate: str = ""
    tls_listen_private_key: str = ""
    tls_connect_certificate: str = ""
    tls_connect_private_key: str = ""
    tls_enable_mtls: bool = False
    auth_user: str = ""
    auth_password_file: str = ""  # the password is read from this file, never the config
    auth_dictionary_file: str = ""  # "user:password" lines of the peers allowed in
    insecure_remote: bool = False  # listen beyond loopback without TLS or a password


@dataclass(frozen=True)
class FoxgloveSettings:
    """``[foxglove]``: the live Foxglove WebSocket view (off unless asked for)."""

    enabled: bool = False
    host: str = "127.0.0.1"
    port: int = 8765


@dataclass(frozen=True)
class MissionConfig:
    name: str
    vessels: tuple[VesselConfig, ...]
    object: ObjectConfig
    mission: MissionSettings
    attachment: AttachmentConfig
    engagement: EngagementSettings
    manipulation: ManipulationConfig
    sim: SimSettings
    gcs: GcsSettings
    bus: BusSettings
    source_path: str = ""
    raw: dict = field(default_factory=dict)
    foxglove: FoxgloveSettings = field(default_factory=FoxgloveSettings)

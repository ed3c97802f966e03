"""Mission configuration: TOML files in ``configs/``, validated on load.

Every error names the field it is about (``vessels[2].forward_thrust_limit_n: ...``) and is
raised as :class:`ConfigError`; the CLI prints it on one line and exits with code 2.
Angles are degrees at this edge (``*_deg``) or radians (``*_rad``): exactly one of the two;
inside the program everything is radians and SI.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from asv_interface.ardupilot_params import SIMULATED_PARAM_NAMES, param_value_problem
from asv_interface.endpoints import (
    check_host,
    check_mavlink_connection,
    check_zenoh_endpoint,
    is_loopback,
    split_host_port,
    udpin_address,
)
from asv_interface.fault_specs import parse_fault, vessel_index
from controllers.engagement import EngagementConfig
from controllers.hull import ConvexHull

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
    length_L_m: float = 0.5
    max_rudder_rad: float = math.pi / 4
    max_speed_mps: float = 2.0
    heading_gain_K_u: float = 1.0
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
    start_pose_world: np.ndarray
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
    achievable_cone_rad: float = math.radians(60.0)  # NOTES P9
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


# --- loading ----------------------------------------------------------------------------
def load_config(path: str | Path) -> MissionConfig:
    """Read and validate a mission TOML file; raise ConfigError naming the bad field."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read config ({exc.strerror or exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    return parse_config(data, source=str(p))


def parse_config(data: dict[str, Any], source: str = "<dict>") -> MissionConfig:
    r = _Reader(data, "")
    known_top = {"name", "mission", "object", "attachment", "engagement", "manipulation",
                 "vessels", "sim", "gcs", "bus", "foxglove"}
    for key in data:
        if key not in known_top:
            raise ConfigError(f"{key}: unknown section (expected one of {sorted(known_top)})")
    vessels_raw = data.get("vessels")
    if not isinstance(vessels_raw, list) or not vessels_raw:
        raise ConfigError("vessels: missing (need at least 3 [[vessels]] tables)")
    if len(vessels_raw) < 3:
        raise ConfigError(
            f"vessels: {len(vessels_raw)} given, need at least 3 "
            "(the task has 3 degrees of freedom)"
        )
    base = Path.cwd() if source.startswith("<") else Path(source).resolve().parent
    vessels = tuple(_vessel(_Reader(v, f"vessels[{i}]"), i, base)
                    for i, v in enumerate(vessels_raw))
    names = [v.name for v in vessels]
    sysids = [v.sysid for v in vessels]
    for i, v in enumerate(vessels):
        if names.count(v.name) > 1:
            raise ConfigError(f"vessels[{i}].name: duplicate name {v.name!r}")
        if sysids.count(v.sysid) > 1:
            raise ConfigError(f"vessels[{i}].sysid: duplicate sysid {v.sysid}")
    obj = _object(r.section("object"), base)
    if obj.tracker_sysid in sysids:
        raise ConfigError(f"object.tracker_sysid: {obj.tracker_sysid} is also a vessel's sysid")
    for i, v in enumerate(vessels):
        depth = -float(obj.hull.signed_distance_m(_world_to_body(obj.start_pose_world,
                                                                 v.start_pose_world[:2])))
        if depth > 0:
            raise ConfigError(f"vessels[{i}].start_position_m: inside the object's hull")
    cfg = MissionConfig(
        name=r.str("name", "mission"),
        vessels=vessels,
        object=obj,
        mission=_mission(r.section("mission")),
        attachment=_attachment(r.section("attachment", required=False)),
        engagement=_engagement(r.section("engagement", required=False)),
        manipulation=_manipulation(r.section("manipulation", required=False)),
        sim=_sim(r.section("sim", required=False)),
        gcs=_gcs(r.section("gcs", required=False)),
        bus=_bus(r.section("bus", required=False), base),
        source_path=source,
        raw=data,
        foxglove=_foxglove(r.section("foxglove", required=False)),
    )
    if cfg.gcs.sysid in sysids:
        raise ConfigError(f"gcs.sysid: {cfg.gcs.sysid} is also a vessel's sysid")
    _check_faults(cfg.sim, names)
    sim_fs_timeout = dict(cfg.sim.params).get("FS_GCS_TIMEOUT", 5.0)
    if cfg.gcs.heartbeat_hz * sim_fs_timeout < 3:
        raise ConfigError(
            f"gcs.heartbeat_hz: {cfg.gcs.heartbeat_hz:g} Hz gives fewer than 3 heartbeats per "
            f"FS_GCS_TIMEOUT ({sim_fs_timeout:g} s): lost heartbeats would trip the boats' GCS "
            f"failsafe (need >= {3 / sim_fs_timeout:g} Hz)")
    _check_bound_ports(cfg)
    for k, w in enumerate(cfg.mission.waypoints_world):
        problem = operating_area_problem(cfg.mission, w)
        if problem:
            raise ConfigError(f"mission.waypoints[{k}].position_m: {problem}")
    if len(cfg.mission.waypoints_world) > cfg.mission.max_goal_waypoints:
        raise ConfigError(f"mission.waypoints: {len(cfg.mission.waypoints_world)} given, "
                          f"mission.max_goal_waypoints is {cfg.mission.max_goal_waypoints}")
    return cfg


def _check_bound_ports(cfg: MissionConfig) -> None:
    """Two links binding the same local UDP port would steal each other's packets."""
    seen: dict[tuple[str, int], str] = {}
    items = [(f"vessels[{i}].connection", v.connection) for i, v in enumerate(cfg.vessels)]
    items.append(("object.tracker_connection", cfg.object.tracker_connection))
    for field_name, conn in items:
        addr = udpin_address(conn) if conn else None
        if addr is None:
            continue
        port = addr[1]
        for (h, p), other in seen.items():
            if p == port and (h == addr[0] or "0.0.0.0" in (h, addr[0])):
                raise ConfigError(f"{field_name}: UDP port {port} is also bound by {other}")
        seen[addr] = field_name


def operating_area_problem(m: MissionSettings, pose: np.ndarray) -> str:
    """Why an object target pose is not allowed ("" if it is).

    >>> operating_area_problem(MissionSettings(waypoints_world=()), np.array([1e6, 0, 0]))[:46]
    'outside the operating area (1e+06 m from the o'
    """
    p = np.asarray(pose, dtype=float)
    if p.shape[0] < 2 or not np.all(np.isfinite(p)):
        return "must be finite"
    r = float(math.hypot(p[0], p[1]))
    if r > m.operating_area_radius_m:
        return (f"outside the operating area ({r:.4g} m from the origin, "
                f"mission.operating_area_radius_m = {m.operating_area_radius_m:g})")
    if m.operating_area_polygon_m and not _inside_polygon(m.operating_area_polygon_m,
                                                          float(p[0]), float(p[1])):
        return "outside the operating area (mission.operating_area_polygon_m)"
    return ""


def _inside_polygon(poly: tuple[tuple[float, float], ...], x: float, y: float) -> bool:
    """Even-odd rule; points on an edge count as inside.

    >>> sq = ((0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0))
    >>> _inside_polygon(sq, 1, 1), _inside_polygon(sq, 3, 1), _inside_polygon(sq, 2, 1)
    (True, False, True)
    """
    inside = False
    n = len(poly)
    for k in range(n):
        (x1, y1), (x2, y2) = poly[k], poly[(k + 1) % n]
        cross = (x2 - x1) * (y - y1) - (y2 - y1) * (x - x1)
        if (min(x1, x2) <= x <= max(x1, x2) and min(y1, y2) <= y <= max(y1, y2)
                and abs(cross) <= 1e-9 * max(1.0, abs(x2 - x1) + abs(y2 - y1))):
            return True
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def _world_to_body(pose: np.ndarray, p: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    d = p - pose[:2]
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])


class _Reader:
    """Typed access to one TOML table, with errors that name the field's path."""

    def __init__(self, table: Any, path: str) -> None:
        if not isinstance(table, dict):
            raise ConfigError(f"{path or 'config'}: must be a table")
        self.t = table
        self.path = path
        self.used: set[str] = set()

    def name(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def _get(self, key: str, default: Any, required: bool) -> Any:
        self.used.add(key)
        if key in self.t:
            return self.t[key]
        if required:
            raise ConfigError(f"{self.name(key)}: missing")
        return default

    def section(self, key: str, required: bool = True) -> _Reader:
        v = self._get(key, {}, required)
        return _Reader(v, self.name(key))

    def str(self, key: str, default: str | None = None, choices: tuple[str, ...] = ()) -> str:
        v = self._get(key, default, default is None)
        if not isinstance(v, str):
            raise ConfigError(f"{self.name(key)}: must be a string (got {v!r})")
        if choices and v not in choices:
            raise ConfigError(f"{self.name(key)}: must be one of {list(choices)} (got {v!r})")
        return v

    def bool(self, key: str, default: bool) -> bool:
        v = self._get(key, default, False)
        if not isinstance(v, bool):
            raise ConfigError(f"{self.name(key)}: must be true or false (got {v!r})")
        return v

    def num(
        self,
        key: str,
        default: float | None = None,
        *,
        positive: bool = False,
        nonneg: bool = False,
        lo: float | None = None,
        hi: float | None = None,
    ) -> float:
        v = self._get(key, default, default is None)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ConfigError(f"{self.name(key)}: must be a finite number (got {v!r})")
        v = float(v)
        if positive and v <= 0:
            raise ConfigError(f"{self.name(key)}: must be > 0 (got {v:g})")
        if nonneg and v < 0:
            raise ConfigError(f"{self.name(key)}: must be >= 0 (got {v:g})")
        if lo is not None and v < lo:
            raise ConfigError(f"{self.name(key)}: must be >= {lo:g} (got {v:g})")
        if hi is not None and v > hi:
            raise ConfigError(f"{self.name(key)}: must be <= {hi:g} (got {v:g})")
        return v

    def int(self, key: str, default: int | None = None, lo: int | None = None,
            hi: int | None = None) -> int:
        v = self._get(key, default, default is None)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{self.name(key)}: must be an integer (got {v!r})")
        if lo is not None and v < lo:
            raise ConfigError(f"{self.name(key)}: must be >= {lo} (got {v})")
        if hi is not None and v > hi:
            raise ConfigError(f"{self.name(key)}: must be <= {hi} (got {v})")
        return v

    def vec(self, key: str, length: int, default: Any = None) -> np.ndarray:
        v = self._get(key, default, default is None)
        if (not isinstance(v, list | tuple) or len(v) != length
                or not all(isinstance(x, int | float) and not isinstance(x, bool)
                           and math.isfinite(x) for x in v)):
            raise ConfigError(f"{self.name(key)}: must be a list of {length} numbers (got {v!r})")
        return np.array(v, dtype=float)

    def angle(self, base: str, default_rad: float | None = None, *,
              positive: bool = False) -> float:
        """``base_deg`` or ``base_rad`` (exactly one), returned in radians."""
        has_deg, has_rad = f"{base}_deg" in self.t, f"{base}_rad" in self.t
        if has_deg and has_rad:
            raise ConfigError(
                f"{self.name(base + '_deg')}: give {base}_deg or {base}_rad, not both")
        if has_deg:
            v = math.radians(self.num(f"{base}_deg"))
            key = base + "_deg"
        elif has_rad:
            v = self.num(f"{base}_rad")
            key = base + "_rad"
        elif default_rad is not None:
            return default_rad
        else:
            raise ConfigError(f"{self.name(base + '_deg')}: missing (or {base}_rad)")
        if positive and v <= 0:
            raise ConfigError(f"{self.name(key)}: must be > 0")
        return v

    def pose(self, base: str, default: np.ndarray | None = None) -> np.ndarray:
        """``<base>_position_m = [x, y]`` plus ``<base>_heading_deg|rad``."""
        if default is not None and f"{base}_position_m" not in self.t:
            return default
        xy = self.vec(f"{base}_position_m", 2)
        return np.array([xy[0], xy[1], self.angle(f"{base}_heading",
                                                  0.0 if default is not None else None)])

    def check_unknown(self, extra_ok: tuple[str, ...] = ()) -> None:
        for key in self.t:
            if key in self.used or key in extra_ok:
                continue
            raise ConfigError(f"{self.name(key)}: unknown field")


def _connection(r: _Reader, key: str) -> str:
    v = r.str(key, "")
    if v:
        try:
            check_mavlink_connection(v)
        except ValueError as exc:
            raise ConfigError(f"{r.name(key)}: {exc}") from None
    return v


def _udp_peer(r: _Reader, key: str) -> str:
    v = r.str(key, "")
    if v and v != "any":
        try:
            split_host_port(v)
        except ValueError as exc:
            raise ConfigError(f"{r.name(key)}: {exc} (or \"any\", or \"\" for the first "
                              "peer heard)") from None
    return v


def _file(r: _Reader, key: str, base: Path, *, signing_key: bool = False) -> str:
    """An existing file named relative to the config's directory -> its absolute path."""
    v = r.str(key, "")
    if not v:
        return ""
    p = Path(v).expanduser()
    p = p if p.is_absolute() else base / p
    if not p.is_file():
        raise ConfigError(f"{r.name(key)}: no such file {str(p)!r}")
    if signing_key:
        from asv_interface.signing import KeyFileError, read_key_file

        try:
            read_key_file(p)
        except KeyFileError as exc:
            raise ConfigError(f"{r.name(key)}: {exc}") from None
    return str(p)


def _vessel(r: _Reader, i: int, base: Path) -> VesselConfig:
    name = r.str("name", f"asv{i + 1}")
    tm = r.section("throttle_map", required=False)
    kind = tm.str("kind", "linear", ("linear", "curve"))
    thrust_pts: tuple[float, ...] = ()
    throttle_pts: tuple[float, ...] = ()
    if kind == "curve":
        raw_t = tm._get("thrust_points_n", None, True)
        raw_u = tm._get("throttle_points", None, True)
        if not isinstance(raw_t, list) or not isinstance(raw_u, list) or len(raw_t) != len(raw_u) \
                or len(raw_t) < 2:
            raise ConfigError(f"{tm.name('thrust_points_n')}: needs >= 2 points, "
                              "as many as throttle_points")
        for key, pts in (("thrust_points_n", raw_t), ("throttle_points", raw_u)):
            for k, x in enumerate(pts):
                if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
                    raise ConfigError(f"{tm.name(key)}[{k}]: must be a finite number (got {x!r})")
        thrust_pts = tuple(float(x) for x in raw_t)
        throttle_pts = tuple(float(x) for x in raw_u)
        if any(b <= a for a, b in zip(thrust_pts, thrust_pts[1:], strict=False)):
            raise ConfigError(f"{tm.name('thrust_points_n')}: must be strictly increasing")
        if any(abs(u) > 1 for u in throttle_pts):
            raise ConfigError(f"{tm.name('throttle_points')}: must lie in [-1, 1]")
        if (any(b < a for a, b in zip(throttle_pts, throttle_pts[1:], strict=False))
                or throttle_pts[-1] <= throttle_pts[0]):
            raise ConfigError(f"{tm.name('throttle_points')}: must increase with thrust "
                              "(an inverted curve would push the wrong way)")
        if abs(float(np.interp(0.0, thrust_pts, throttle_pts))) > 1e-9:
            raise ConfigError(f"{tm.name('throttle_points')}: the curve must pass through "
                              "(0 N, 0 throttle) so that zero thrust is zero throttle")
    throttle_map = ThrottleMap(kind, thrust_pts, throttle_pts,
                               tm.num("deadzone_us", 30.0, nonneg=True, hi=200))
    tm.check_unknown()
    v = VesselConfig(
        name=name,
        sysid=r.int("sysid", i + 1, lo=1, hi=254),
        start_pose_world=r.pose("start"),
        forward_thrust_limit_n=r.num("forward_thrust_limit_n", positive=True),
        reverse_thrust_limit_n=r.num("reverse_thrust_limit_n", positive=True),
        length_L_m=r.num("length_L_m", 0.5, positive=True),
        max_rudder_rad=r.angle("max_rudder", math.pi / 4, positive=True),
        max_speed_mps=r.num("max_speed_mps", 2.0, positive=True),
        heading_gain_K_u=r.num("heading_gain_K_u", 1.0, positive=True),
        has_gripper=r.bool("has_gripper", True),
        gripper_servo_channel=r.int("gripper_servo_channel", 9, lo=0, hi=16),
        gripper_grab_pwm=r.int("gripper_grab_pwm", 1900, lo=800, hi=2200),
        gripper_release_pwm=r.int("gripper_release_pwm", 1100, lo=800, hi=2200),
        connection=_connection(r, "connection"),
        throttle_map=throttle_map,
        signing_key_file=_file(r, "signing_key_file", base, signing_key=True),
        udp_peer=_udp_peer(r, "udp_peer"),
    )
    if v.max_rudder_rad >= math.pi / 2:
        raise ConfigError(f"{r.name('max_rudder_deg')}: must be below 90 deg")
    v = _vessel_hull(r, v)
    r.check_unknown()
    return v


def _optional_num(r: _Reader, key: str, **kw: Any) -> float | None:
    return r.num(key, **kw) if key in r.t else None


def _vessel_hull(r: _Reader, v: VesselConfig) -> VesselConfig:
    """The optional hull fields of the simulator's realistic model."""
    top = _optional_num(r, "top_speed_mps", positive=True)
    if top is not None and top <= v.max_speed_mps:
        raise ConfigError(f"{r.name('top_speed_mps')}: must be > max_speed_mps "
                          f"({top:g} <= {v.max_speed_mps:g}: CRUISE_SPEED out of reach)")
    return replace(
        v,
        hull_mass_kg=r.num("hull_mass_kg", 50.0, positive=True),
        top_speed_mps=top,
        sway_damping_per_s=r.num("sway_damping_per_s", 1.0, nonneg=True),
        turn_radius_full_m=_optional_num(r, "turn_radius_full_m", positive=True),
        cruise_throttle_pct=_optional_num(r, "cruise_throttle_pct", positive=True, hi=100.0),
    )


def _object(r: _Reader, base: Path) -> ObjectConfig:
    verts = r._get("hull_vertices_m", None, True)
    try:
        hull = ConvexHull.from_vertices(np.asarray(verts, dtype=float))
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{r.name('hull_vertices_m')}: {exc}") from None
    o = ObjectConfig(
        hull=hull,
        mass_kg=r.num("mass_kg", positive=True),
        inertia_kg_m2=r.num("inertia_kg_m2", positive=True),
        damping_linear_per_s=r.num("damping_linear_per_s", nonneg=True),
        damping_angular_per_s=r.num("damping_angular_per_s", nonneg=True),
        start_pose_world=r.pose("start", np.zeros(3)),
        literal_damping=r.bool("literal_damping", False),
        tracker_sysid=r.int("tracker_sysid", 100, lo=1, hi=254),
        tracker_connection=_connection(r, "tracker_connection"),
        tracker_signing_key_file=_file(r, "tracker_signing_key_file", base, signing_key=True),
        tracker_udp_peer=_udp_peer(r, "tracker_udp_peer"),
    )
    r.check_unknown()
    return o


def _mission(r: _Reader) -> MissionSettings:
    wps = r._get("waypoints", None, True)
    if not isinstance(wps, list) or not wps:
        raise ConfigError(f"{r.name('waypoints')}: need at least one "
                          "{ position_m = [x, y], heading_deg = h }")
    poses = []
    for k, w in enumerate(wps):
        wr = _Reader(w, f"{r.name('waypoints')}[{k}]")
        xy = wr.vec("position_m", 2)
        poses.append(np.array([xy[0], xy[1], wr.angle("heading")]))
        wr.check_unknown()
    m = MissionSettings(
        waypoints_world=tuple(poses),
        dt_s=r.num("dt_s", 0.01, positive=True, hi=0.1),
        control_period_s=r.num("control_period_s", 0.05, positive=True, hi=1.0),
        max_duration_s=r.num("max_duration_s", 300.0, positive=True),
        settle_position_m=r.num("settle_position_m", 0.1, positive=True),
        settle_angle_rad=r.angle("settle_angle", 0.05, positive=True),
        settle_hold_s=r.num("settle_hold_s", 5.0, nonneg=True),
        settle_speed_mps=r.num("settle_speed_mps", 0.03, positive=True),
        settle_yaw_rate_radps=r.num("settle_yaw_rate_radps", 0.03, positive=True),
        degraded_mode=r.bool("degraded_mode", True),
        brake_timeout_s=r.num("brake_timeout_s", 20.0, nonneg=True, hi=600.0),
        waypoint_switch_m=r.num("waypoint_switch_m", 0.5, positive=True),
        detach_distance_m=r.num("detach_distance_m", 0.5, positive=True),
        tracker_disagreement_m=r.num("tracker_disagreement_m", 1.0, positive=True),
        operating_area_radius_m=r.num("operating_area_radius_m", 1000.0, positive=True,
                                      hi=1e5),
        operating_area_polygon_m=_polygon(r, "operating_area_polygon_m"),
        max_goal_waypoints=r.int("max_goal_waypoints", 100, lo=1, hi=10000),
    )
    if m.control_period_s < m.dt_s - 1e-12:
        raise ConfigError(f"{r.name('control_period_s')}: must be >= dt_s")
    r.check_unknown()
    return m


def _polygon(r: _Reader, key: str) -> tuple[tuple[float, float], ...]:
    v = r._get(key, [], False)
    if v == []:
        return ()
    if (not isinstance(v, list) or len(v) < 3 or not all(
            isinstance(p, list) and len(p) == 2 and all(
                isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
                for x in p) for p in v)):
        raise ConfigError(f"{r.name(key)}: must be a list of >= 3 [x, y] points (metres)")
    return tuple((float(p[0]), float(p[1])) for p in v)


def _attachment(r: _Reader) -> AttachmentConfig:
    a = AttachmentConfig(
        method=r.str("method", "paper", ("paper", "global")),
        measure=r.str("measure", "volume", ("volume", "task_compatibility")),
        task_direction_body=tuple(r.vec("task_direction_body", 3, [1.0, 0.0, 0.0])),
        literal_task_compatibility=r.bool("literal_task_compatibility", False),
        normalised_jacobian=r.bool("normalised_jacobian", False),
        achievable_cone_rad=r.angle("achievable_cone", math.radians(60.0), positive=True),
        min_separation_m=r.num("min_separation_m", 0.5, nonneg=True),
        max_iterations=r.int("max_iterations", 2000, lo=1),
        global_starts=r.int("global_starts", 64, lo=1),
    )
    if np.linalg.norm(a.task_direction_body) == 0:
        raise ConfigError(f"{r.name('task_direction_body')}: must not be zero")
    if a.achievable_cone_rad > math.pi / 2:
        raise ConfigError(f"{r.name('achievable_cone_deg')}: must be <= 90 deg")
    r.check_unknown()
    return a


def _engagement(r: _Reader) -> EngagementSettings:
    d = EngagementSettings()

    def optional_num(key: str, default: float | None, **kw: Any) -> float | None:
        if key not in r.t:
            r.used.add(key)
            return default
        return r.num(key, **kw)

    e = EngagementSettings(
        method=r.str("method", d.method, ("docking", "paper")),
        gain_K_e=r.num("gain_K_e", d.gain_K_e, positive=True),
        capture_distance_m=r.num("capture_distance_m", d.capture_distance_m, positive=True),
        heading_tolerance_rad=r.angle("heading_tolerance", d.heading_tolerance_rad,
                                      positive=True),
        contact_distance_m=r.num("contact_distance_m", d.contact_distance_m, nonneg=True),
        timeout_s=r.num("timeout_s", d.timeout_s, positive=True),
        vessel_response=r.str("vessel_response", d.vessel_response, ("", "ardupilot", "ideal")),
        approach_speed_mps=optional_num("approach_speed_mps", d.approach_speed_mps,
                                        positive=True),
        terminal_speed_mps=r.num("terminal_speed_mps", d.terminal_speed_mps, positive=True),
        decel_mps2=r.num("decel_mps2", d.decel_mps2, positive=True),
        standoff_m=optional_num("standoff_m", d.standoff_m, positive=True, hi=50.0),
        hull_clearance_m=r.num("hull_clearance_m", d.hull_clearance_m, nonneg=True, hi=20.0),
        turn_radius_margin=optional_num("turn_radius_margin", d.turn_radius_margin, lo=1.0,
                                        hi=10.0),
        max_passes=r.int("max_passes", d.max_passes, lo=1, hi=100),
        backoff_distance_m=r.num("backoff_distance_m", d.backoff_distance_m, positive=True,
                                 hi=50.0),
        separation_moving_m=optional_num("separation_moving_m", d.separation_moving_m,
                                         nonneg=True, hi=50.0),
        separation_static_m=r.num("separation_static_m", d.separation_static_m, nonneg=True,
                                  hi=50.0),
        latency_s=optional_num("latency_s", d.latency_s, nonneg=True, hi=5.0),
    )
    if e.capture_distance_m > e.backoff_distance_m:
        raise ConfigError(f"{r.name('backoff_distance_m')}: must be >= capture_distance_m")
    r.check_unknown()
    return e


def _manipulation(r: _Reader) -> ManipulationConfig:
    m = ManipulationConfig(
        allocator=r.str("allocator", "paper", ("pinv", "paper", "optimal")),
        K_p=r.num("K_p", 10.0, nonneg=True),
        K_v=r.num("K_v", 10.0, nonneg=True),
        K_ptheta=r.num("K_ptheta", 10.0, nonneg=True),
        K_vtheta=r.num("K_vtheta", 10.0, nonneg=True),
        null_space_gain_K_N=r.num("null_space_gain_K_N", 1.0, nonneg=True),
        redistribution_max_iterations=r.int("redistribution_max_iterations", 50, lo=1),
        damping_feedforward=r.bool("damping_feedforward", False),
        latency_compensation=r.bool("latency_compensation", True),
        literal_max_scale=r.bool("literal_max_scale", False),
    )
    r.check_unknown()
    return m


def _sim(r: _Reader) -> SimSettings:
    origin = r.vec("geodetic_origin", 3, [38.9786, -76.4800, 0.0])
    if not -90 <= origin[0] <= 90 or not -180 <= origin[1] <= 180:
        raise ConfigError(f"{r.name('geodetic_origin')}: latitude/longitude out of range")
    host = r.str("host", "127.0.0.1")
    try:
        check_host(host)
    except ValueError as exc:
        raise ConfigError(f"{r.name('host')}: {exc}") from None
    s = SimSettings(
        geodetic_origin=(float(origin[0]), float(origin[1]), float(origin[2])),
        host=host,
        base_port=r.int("base_port", 14550, lo=0, hi=65000),
        startup_delay_s=r.num("startup_delay_s", 3.0, nonneg=True),
        fs_gcs_enable=r.int("fs_gcs_enable", 1, lo=0, hi=1),
        mot_slewrate_pct_per_s=r.num("mot_slewrate_pct_per_s", 100.0, nonneg=True),
        vessel_model=r.str("vessel_model", SimSettings.vessel_model, ("ardupilot", "ideal")),
        gripper=r.str("gripper", SimSettings.gripper, ("servo", "sensing")),
        faults=_string_list(r, "faults"),
        reboot_silence_s=r.num("reboot_silence_s", 2.0, nonneg=True, hi=600.0),
        params=_autopilot_params(r, "params"),
    )
    r.check_unknown()
    return s


def _check_faults(sim: SimSettings, names: list[str]) -> None:
    for k, text in enumerate(sim.faults):
        try:
            vessel_index(parse_fault(text), names)
        except ValueError as exc:
            raise ConfigError(f"sim.faults[{k}]: {exc}") from None


def _string_list(r: _Reader, key: str) -> tuple[str, ...]:
    v = r._get(key, [], False)
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise ConfigError(f"{r.name(key)}: must be a list of strings")
    return tuple(v)


def _autopilot_params(r: _Reader, key: str) -> tuple[tuple[str, float], ...]:
    """``[sim] params``: {NAME = number}; names the simulated autopilot has, values finite
    and within ArduPilot's documented range."""
    v = r._get(key, {}, False)
    if not isinstance(v, dict):
        raise ConfigError(f"{r.name(key)}: must be a table of NAME = number")
    known = SIMULATED_PARAM_NAMES
    out = []
    for name, value in v.items():
        if name not in known:
            raise ConfigError(f"{r.name(key)}.{name}: not a parameter of the simulated "
                              "autopilot (docs/simulator.md lists them)")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{r.name(key)}.{name}: must be a number (got {value!r})")
        problem = param_value_problem(name, float(value))
        if problem:
            raise ConfigError(f"{r.name(key)}.{name}: {problem.split(': ', 1)[-1]}")
        out.append((str(name), float(value)))
    return tuple(out)


def _gcs(r: _Reader) -> GcsSettings:
    g = GcsSettings(
        sysid=r.int("sysid", 255, lo=1, hi=255),
        compid=r.int("compid", 190, lo=0, hi=255),
        heartbeat_hz=r.num("heartbeat_hz", 1.0, positive=True),
        telemetry_hz=r.num("telemetry_hz", 20.0, positive=True),
        command_timeout_s=r.num("command_timeout_s", 1.5, positive=True),
        command_retries=r.int("command_retries", 3, lo=0),
        arm_timeout_s=r.num("arm_timeout_s", 90.0, positive=True),
        link_timeout_s=r.num("link_timeout_s", 1.5, positive=True),
    )
    r.check_unknown()
    return g


def _bus(r: _Reader, base: Path) -> BusSettings:
    def endpoints(key: str) -> tuple[str, ...]:
        v = r._get(key, [], False)
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise ConfigError(f"{r.name(key)}: must be a list of strings")
        for k, e in enumerate(v):
            try:
                check_zenoh_endpoint(e)
            except ValueError as exc:
                raise ConfigError(f"{r.name(key)}[{k}]: {exc}") from None
        return tuple(v)

    prefix = r.str("prefix", "swarm")
    if not prefix.strip("/") or any(c in prefix for c in "*$?# "):
        raise ConfigError(f"{r.name('prefix')}: must be a plain key expression (got {prefix!r})")
    b = BusSettings(
        enabled=r.bool("enabled", True),
        prefix=prefix,
        listen=endpoints("listen"),
        connect=endpoints("connect"),
        remote_goals=r.bool("remote_goals", False),
        tls_root_ca_certificate=_file(r, "tls_root_ca_certificate", base),
        tls_listen_certificate=_file(r, "tls_listen_certificate", base),
        tls_listen_private_key=_file(r, "tls_listen_private_key", base),
        tls_connect_certificate=_file(r, "tls_connect_certificate", base),
        tls_connect_private_key=_file(r, "tls_connect_private_key", base),
        tls_enable_mtls=r.bool("tls_enable_mtls", False),
        auth_user=r.str("auth_user", ""),
        auth_password_file=_file(r, "auth_password_file", base),
        auth_dictionary_file=_file(r, "auth_dictionary_file", base),
        insecure_remote=r.bool("insecure_remote", False),
    )
    if bool(b.auth_user) != bool(b.auth_password_file):
        raise ConfigError(f"{r.name('auth_user')}: give auth_user and auth_password_file "
                          "together")
    if bool(b.tls_listen_certificate) != bool(b.tls_listen_private_key):
        raise ConfigError(f"{r.name('tls_listen_certificate')}: give tls_listen_certificate "
                          "and tls_listen_private_key together")
    for k, e in enumerate(b.listen):
        proto, host = check_zenoh_endpoint(e)
        if proto == "tls" and not b.tls_listen_certificate:
            raise ConfigError(f"{r.name('listen')}[{k}]: a tls/ endpoint needs "
                              "bus.tls_listen_certificate and bus.tls_listen_private_key")
        if is_loopback(host) or b.insecure_remote:
            continue
        authenticated = b.auth_dictionary_file or (proto in ("tls", "quic") and b.tls_enable_mtls)
        if not authenticated:
            raise ConfigError(
                f"{r.name('listen')}[{k}]: {e!r} listens beyond loopback without "
                "authentication: set bus.auth_dictionary_file (user/password) or use a tls/ "
                "endpoint with bus.tls_enable_mtls (or bus.insecure_remote = true)")
    r.check_unknown()
    return b


def _foxglove(r: _Reader) -> FoxgloveSettings:
    f = FoxgloveSettings(
        enabled=r.bool("enabled", False),
        host=r.str("host", "127.0.0.1"),
        port=r.int("port", 8765, lo=0, hi=65535),
    )
    r.check_unknown()
    return f

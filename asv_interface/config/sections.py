"""One parser per config section (``[object]``, ``[mission]``, ``[attachment]``,
``[engagement]``, ``[manipulation]``, ``[sim]``, ``[gcs]``, ``[bus]``, ``[foxglove]``).

Each reads its table through a :class:`~asv_interface.config.reader.Reader` bound to the
section's schema dataclass, so a missing field takes the dataclass's default; only the
checks (ranges, choices) are written here.

The simulator-only fields of ``[sim]`` are checked here too, against what the neutral
layer knows, so that loading a config never imports the simulator: fault specs with the
grammar of :mod:`asv_interface.fault_specs` (in :mod:`asv_interface.config.loader`, which
knows the vessel names) and ``params`` with the names and ArduPilot ranges of
:mod:`asv_interface.ardupilot_params`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from asv_interface.ardupilot_params import SIMULATED_PARAM_NAMES, param_value_problem
from asv_interface.config.reader import (
    REQUIRED,
    Reader,
    connection,
    existing_file,
    string_list,
    udp_peer,
)
from asv_interface.config.schema import (
    AttachmentConfig,
    BusSettings,
    ConfigError,
    EngagementSettings,
    FoxgloveSettings,
    GcsSettings,
    ManipulationConfig,
    MissionSettings,
    ObjectConfig,
    SimSettings,
)
from asv_interface.endpoints import check_host, check_zenoh_endpoint, is_loopback
from controllers.hull import ConvexHull


def parse_object(r: Reader, base: Path) -> ObjectConfig:
    verts = r.raw("hull_vertices_m", REQUIRED)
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
        start_pose_world=r.pose("start"),
        literal_damping=r.flag("literal_damping"),
        tracker_sysid=r.integer("tracker_sysid", lo=1, hi=254),
        tracker_connection=connection(r, "tracker_connection"),
        tracker_signing_key_file=existing_file(r, "tracker_signing_key_file", base,
                                               signing_key=True),
        tracker_udp_peer=udp_peer(r, "tracker_udp_peer"),
    )
    r.check_unknown()
    return o


def parse_mission(r: Reader) -> MissionSettings:
    m = MissionSettings(
        waypoints_world=_waypoints(r),
        dt_s=r.num("dt_s", positive=True, hi=0.1),
        control_period_s=r.num("control_period_s", positive=True, hi=1.0),
        max_duration_s=r.num("max_duration_s", positive=True),
        settle_position_m=r.num("settle_position_m", positive=True),
        settle_angle_rad=r.angle("settle_angle", positive=True),
        settle_hold_s=r.num("settle_hold_s", nonneg=True),
        settle_speed_mps=r.num("settle_speed_mps", positive=True),
        settle_yaw_rate_radps=r.num("settle_yaw_rate_radps", positive=True),
        settle_speed_window_s=r.num("settle_speed_window_s", nonneg=True, hi=30.0),
        degraded_mode=r.flag("degraded_mode"),
        brake_timeout_s=r.num("brake_timeout_s", nonneg=True, hi=600.0),
        waypoint_switch_m=r.num("waypoint_switch_m", positive=True),
        detach_distance_m=r.num("detach_distance_m", positive=True),
        tracker_disagreement_m=r.num("tracker_disagreement_m", positive=True),
        operating_area_radius_m=r.num("operating_area_radius_m", positive=True, hi=1e5),
        operating_area_polygon_m=_polygon(r, "operating_area_polygon_m"),
        max_goal_waypoints=r.integer("max_goal_waypoints", lo=1, hi=10000),
    )
    if m.control_period_s < m.dt_s - 1e-12:
        raise ConfigError(f"{r.name('control_period_s')}: must be >= dt_s")
    r.check_unknown()
    return m


def _waypoints(r: Reader) -> tuple[np.ndarray, ...]:
    wps = r.raw("waypoints", REQUIRED)
    if not isinstance(wps, list) or not wps:
        raise ConfigError(f"{r.name('waypoints')}: need at least one "
                          "{ position_m = [x, y], heading_deg = h }")
    poses = []
    for k, w in enumerate(wps):
        wr = Reader(w, f"{r.name('waypoints')}[{k}]")
        xy = wr.vec("position_m", 2)
        poses.append(np.array([xy[0], xy[1], wr.angle("heading")]))
        wr.check_unknown()
    return tuple(poses)


def _polygon(r: Reader, key: str) -> tuple[tuple[float, float], ...]:
    if not r.given(key) or r.t[key] == []:
        return tuple(r.default(key))
    v = r.t[key]
    if (not isinstance(v, list) or len(v) < 3 or not all(
            isinstance(p, list) and len(p) == 2 and all(
                isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
                for x in p) for p in v)):
        raise ConfigError(f"{r.name(key)}: must be a list of >= 3 [x, y] points (metres)")
    return tuple((float(p[0]), float(p[1])) for p in v)


def parse_attachment(r: Reader) -> AttachmentConfig:
    a = AttachmentConfig(
        method=r.text("method", choices=("paper", "global")),
        measure=r.text("measure", choices=("volume", "task_compatibility")),
        task_direction_body=tuple(r.vec("task_direction_body", 3)),
        literal_task_compatibility=r.flag("literal_task_compatibility"),
        normalised_jacobian=r.flag("normalised_jacobian"),
        achievable_cone_rad=r.angle("achievable_cone", positive=True),
        min_separation_m=r.num("min_separation_m", nonneg=True),
        max_iterations=r.integer("max_iterations", lo=1),
        global_starts=r.integer("global_starts", lo=1),
    )
    if np.linalg.norm(a.task_direction_body) == 0:
        raise ConfigError(f"{r.name('task_direction_body')}: must not be zero")
    if a.achievable_cone_rad > math.pi / 2:
        raise ConfigError(f"{r.name('achievable_cone_deg')}: must be <= 90 deg")
    r.check_unknown()
    return a


def parse_engagement(r: Reader) -> EngagementSettings:
    e = EngagementSettings(
        method=r.text("method", choices=("docking", "paper")),
        gain_K_e=r.num("gain_K_e", positive=True),
        capture_distance_m=r.num("capture_distance_m", positive=True),
        heading_tolerance_rad=r.angle("heading_tolerance", positive=True),
        contact_distance_m=r.num("contact_distance_m", nonneg=True),
        timeout_s=r.num("timeout_s", positive=True),
        vessel_response=r.text("vessel_response", choices=("", "ardupilot", "ideal")),
        approach_speed_mps=r.maybe_num("approach_speed_mps", positive=True),
        terminal_speed_mps=r.num("terminal_speed_mps", positive=True),
        decel_mps2=r.num("decel_mps2", positive=True),
        standoff_m=r.maybe_num("standoff_m", positive=True, hi=50.0),
        hull_clearance_m=r.num("hull_clearance_m", nonneg=True, hi=20.0),
        turn_radius_margin=r.maybe_num("turn_radius_margin", lo=1.0, hi=10.0),
        max_passes=r.integer("max_passes", lo=1, hi=100),
        backoff_distance_m=r.num("backoff_distance_m", positive=True, hi=50.0),
        separation_moving_m=r.maybe_num("separation_moving_m", nonneg=True, hi=50.0),
        separation_static_m=r.num("separation_static_m", nonneg=True, hi=50.0),
        latency_s=r.maybe_num("latency_s", nonneg=True, hi=5.0),
        via_poses_max=r.integer("via_poses_max", lo=1, hi=2),
    )
    if e.capture_distance_m > e.backoff_distance_m:
        raise ConfigError(f"{r.name('backoff_distance_m')}: must be >= capture_distance_m")
    r.check_unknown()
    return e


def parse_manipulation(r: Reader) -> ManipulationConfig:
    m = ManipulationConfig(
        allocator=r.text("allocator", choices=("pinv", "paper", "optimal")),
        K_p=r.num("K_p", nonneg=True),
        K_v=r.num("K_v", nonneg=True),
        K_ptheta=r.num("K_ptheta", nonneg=True),
        K_vtheta=r.num("K_vtheta", nonneg=True),
        null_space_gain_K_N=r.num("null_space_gain_K_N", nonneg=True),
        redistribution_max_iterations=r.integer("redistribution_max_iterations", lo=1),
        damping_feedforward=r.flag("damping_feedforward"),
        latency_compensation=r.flag("latency_compensation"),
        literal_max_scale=r.flag("literal_max_scale"),
    )
    r.check_unknown()
    return m


def parse_sim(r: Reader) -> SimSettings:
    origin = r.vec("geodetic_origin", 3)
    if not -90 <= origin[0] <= 90 or not -180 <= origin[1] <= 180:
        raise ConfigError(f"{r.name('geodetic_origin')}: latitude/longitude out of range")
    host = r.text("host")
    try:
        check_host(host)
    except ValueError as exc:
        raise ConfigError(f"{r.name('host')}: {exc}") from None
    s = SimSettings(
        geodetic_origin=(float(origin[0]), float(origin[1]), float(origin[2])),
        host=host,
        base_port=r.integer("base_port", lo=0, hi=65000),
        startup_delay_s=r.num("startup_delay_s", nonneg=True),
        fs_gcs_enable=r.integer("fs_gcs_enable", lo=0, hi=1),
        mot_slewrate_pct_per_s=r.num("mot_slewrate_pct_per_s", nonneg=True),
        vessel_model=r.text("vessel_model", choices=("ardupilot", "ideal")),
        gripper=r.text("gripper", choices=("servo", "sensing")),
        faults=string_list(r, "faults"),
        reboot_silence_s=r.num("reboot_silence_s", nonneg=True, hi=600.0),
        params=_autopilot_params(r, "params"),
    )
    r.check_unknown()
    return s


def _autopilot_params(r: Reader, key: str) -> tuple[tuple[str, float], ...]:
    """``[sim] params``: {NAME = number}; names the simulated autopilot has, values finite
    and within ArduPilot's documented range."""
    if not r.given(key):
        return tuple(r.default(key))
    v = r.t[key]
    if not isinstance(v, dict):
        raise ConfigError(f"{r.name(key)}: must be a table of NAME = number")
    out = []
    for name, value in v.items():
        if name not in SIMULATED_PARAM_NAMES:
            raise ConfigError(f"{r.name(key)}.{name}: not a parameter of the simulated "
                              "autopilot (docs/simulator.md lists them)")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{r.name(key)}.{name}: must be a number (got {value!r})")
        problem = param_value_problem(name, float(value))
        if problem:
            raise ConfigError(f"{r.name(key)}.{name}: {problem.split(': ', 1)[-1]}")
        out.append((str(name), float(value)))
    return tuple(out)


def parse_gcs(r: Reader) -> GcsSettings:
    g = GcsSettings(
        sysid=r.integer("sysid", lo=1, hi=255),
        compid=r.integer("compid", lo=0, hi=255),
        heartbeat_hz=r.num("heartbeat_hz", positive=True),
        telemetry_hz=r.num("telemetry_hz", positive=True),
        command_timeout_s=r.num("command_timeout_s", positive=True),
        command_retries=r.integer("command_retries", lo=0),
        arm_timeout_s=r.num("arm_timeout_s", positive=True),
        link_timeout_s=r.num("link_timeout_s", positive=True),
    )
    r.check_unknown()
    return g


def parse_bus(r: Reader, base: Path) -> BusSettings:
    prefix = r.text("prefix")
    if not prefix.strip("/") or any(c in prefix for c in "*$?# "):
        raise ConfigError(f"{r.name('prefix')}: must be a plain key expression (got {prefix!r})")
    b = BusSettings(
        enabled=r.flag("enabled"),
        prefix=prefix,
        listen=_zenoh_endpoints(r, "listen"),
        connect=_zenoh_endpoints(r, "connect"),
        remote_goals=r.flag("remote_goals"),
        tls_root_ca_certificate=existing_file(r, "tls_root_ca_certificate", base),
        tls_listen_certificate=existing_file(r, "tls_listen_certificate", base),
        tls_listen_private_key=existing_file(r, "tls_listen_private_key", base),
        tls_connect_certificate=existing_file(r, "tls_connect_certificate", base),
        tls_connect_private_key=existing_file(r, "tls_connect_private_key", base),
        tls_enable_mtls=r.flag("tls_enable_mtls"),
        auth_user=r.text("auth_user"),
        auth_password_file=existing_file(r, "auth_password_file", base),
        auth_dictionary_file=existing_file(r, "auth_dictionary_file", base),
        insecure_remote=r.flag("insecure_remote"),
    )
    if bool(b.auth_user) != bool(b.auth_password_file):
        raise ConfigError(f"{r.name('auth_user')}: give auth_user and auth_password_file "
                          "together")
    if bool(b.tls_listen_certificate) != bool(b.tls_listen_private_key):
        raise ConfigError(f"{r.name('tls_listen_certificate')}: give tls_listen_certificate "
                          "and tls_listen_private_key together")
    _check_listen_authenticated(r, b)
    r.check_unknown()
    return b


def _zenoh_endpoints(r: Reader, key: str) -> tuple[str, ...]:
    if not r.given(key):
        return tuple(r.default(key))
    v = r.t[key]
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise ConfigError(f"{r.name(key)}: must be a list of strings")
    for k, e in enumerate(v):
        try:
            check_zenoh_endpoint(e)
        except ValueError as exc:
            raise ConfigError(f"{r.name(key)}[{k}]: {exc}") from None
    return tuple(v)


def _check_listen_authenticated(r: Reader, b: BusSettings) -> None:
    """A Zenoh listener beyond loopback needs TLS + mTLS or a password dictionary."""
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


def parse_foxglove(r: Reader) -> FoxgloveSettings:
    f = FoxgloveSettings(
        enabled=r.flag("enabled"),
        host=r.text("host"),
        port=r.integer("port", lo=0, hi=65535),
    )
    r.check_unknown()
    return f

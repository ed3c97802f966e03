"""Reading a mission file: TOML -> :class:`MissionConfig`, sections, then the checks that
span sections (names and sysids unique, start positions outside the hull, faults naming
real vessels, heartbeat rate vs the boats' GCS failsafe, UDP ports, operating area)."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from asv_interface.config.geometry import operating_area_problem, world_to_body
from asv_interface.config.reader import Reader
from asv_interface.config.schema import (
    DEFAULT_MISSION_NAME,
    AttachmentConfig,
    BusSettings,
    ConfigError,
    EngagementSettings,
    FoxgloveSettings,
    GcsSettings,
    ManipulationConfig,
    MissionConfig,
    MissionSettings,
    ObjectConfig,
    SimSettings,
    VesselConfig,
)
from asv_interface.config.sections import (
    parse_attachment,
    parse_bus,
    parse_engagement,
    parse_foxglove,
    parse_gcs,
    parse_manipulation,
    parse_mission,
    parse_object,
    parse_sim,
)
from asv_interface.config.vessels import parse_vessel
from asv_interface.endpoints import udpin_address
from asv_interface.fault_specs import parse_fault, vessel_index

KNOWN_SECTIONS = frozenset({"name", "mission", "object", "attachment", "engagement",
                            "manipulation", "vessels", "sim", "gcs", "bus", "foxglove"})
#: FS_GCS_TIMEOUT (s) of a simulated boat unless ``[sim] params`` sets it (ArduPilot's)
DEFAULT_FS_GCS_TIMEOUT_S = 5.0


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
    """Validate a parsed TOML document (``source`` names it; relative paths in it are
    relative to its directory)."""
    r = Reader(data, "")
    for key in data:
        if key not in KNOWN_SECTIONS:
            raise ConfigError(f"{key}: unknown section (expected one of {sorted(KNOWN_SECTIONS)})")
    base = Path.cwd() if source.startswith("<") else Path(source).resolve().parent
    vessels = _vessels(data.get("vessels"), base)
    obj = parse_object(r.section("object", ObjectConfig), base)
    _check_object_against_vessels(obj, vessels)
    cfg = MissionConfig(
        name=r.text("name", DEFAULT_MISSION_NAME),
        vessels=vessels,
        object=obj,
        mission=parse_mission(r.section("mission", MissionSettings)),
        attachment=parse_attachment(r.section("attachment", AttachmentConfig, required=False)),
        engagement=parse_engagement(r.section("engagement", EngagementSettings,
                                              required=False)),
        manipulation=parse_manipulation(r.section("manipulation", ManipulationConfig,
                                                  required=False)),
        sim=parse_sim(r.section("sim", SimSettings, required=False)),
        gcs=parse_gcs(r.section("gcs", GcsSettings, required=False)),
        bus=parse_bus(r.section("bus", BusSettings, required=False), base),
        source_path=source,
        raw=data,
        foxglove=parse_foxglove(r.section("foxglove", FoxgloveSettings, required=False)),
    )
    _check_across_sections(cfg)
    return cfg


def _vessels(vessels_raw: Any, base: Path) -> tuple[VesselConfig, ...]:
    """``[[vessels]]``: at least three, names and sysids unique."""
    if not isinstance(vessels_raw, list) or not vessels_raw:
        raise ConfigError("vessels: missing (need at least 3 [[vessels]] tables)")
    if len(vessels_raw) < 3:
        raise ConfigError(
            f"vessels: {len(vessels_raw)} given, need at least 3 "
            "(the task has 3 degrees of freedom)"
        )
    vessels = tuple(parse_vessel(v, i, base) for i, v in enumerate(vessels_raw))
    names = [v.name for v in vessels]
    sysids = [v.sysid for v in vessels]
    for i, v in enumerate(vessels):
        if names.count(v.name) > 1:
            raise ConfigError(f"vessels[{i}].name: duplicate name {v.name!r}")
        if sysids.count(v.sysid) > 1:
            raise ConfigError(f"vessels[{i}].sysid: duplicate sysid {v.sysid}")
    return vessels


def _check_object_against_vessels(obj: ObjectConfig, vessels: tuple[VesselConfig, ...]) -> None:
    if obj.tracker_sysid in [v.sysid for v in vessels]:
        raise ConfigError(f"object.tracker_sysid: {obj.tracker_sysid} is also a vessel's sysid")
    for i, v in enumerate(vessels):
        depth = -float(obj.hull.signed_distance_m(world_to_body(obj.start_pose_world,
                                                                v.start_pose_world[:2])))
        if depth > 0:
            raise ConfigError(f"vessels[{i}].start_position_m: inside the object's hull")


def _check_across_sections(cfg: MissionConfig) -> None:
    if cfg.gcs.sysid in [v.sysid for v in cfg.vessels]:
        raise ConfigError(f"gcs.sysid: {cfg.gcs.sysid} is also a vessel's sysid")
    _check_faults(cfg)
    sim_fs_timeout = dict(cfg.sim.params).get("FS_GCS_TIMEOUT", DEFAULT_FS_GCS_TIMEOUT_S)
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


def _check_faults(cfg: MissionConfig) -> None:
    """``[sim] faults``: the grammar of :mod:`asv_interface.fault_specs`, real vessels."""
    names = [v.name for v in cfg.vessels]
    for k, text in enumerate(cfg.sim.faults):
        try:
            vessel_index(parse_fault(text), names)
        except ValueError as exc:
            raise ConfigError(f"sim.faults[{k}]: {exc}") from None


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

"""Every documented config value reaches the code that uses it (docs/configuration.md)."""

from __future__ import annotations

import copy
import re
import tomllib

import pytest

from asv_interface.config import parse_config
from gcs.controller_settings import engagement_config, vessel_response
from tests.conftest import ROOT

DOC = ROOT / "docs" / "configuration.md"


def _documented(section: str) -> list[str]:
    """The field names in the table under ``## `[section]` ...`` of docs/configuration.md."""
    text = DOC.read_text(encoding="utf-8")
    part = text.split(f"## `[{section}]`", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^\| `([A-Za-z0-9_]+)` \|", part, flags=re.M)


def _raw() -> dict:
    with open(ROOT / "configs" / "paper.toml", "rb") as f:
        return tomllib.load(f)


def _with(section: str, key: str, value: object) -> dict:
    raw = copy.deepcopy(_raw())
    table = raw.setdefault(section, {})
    for k in [k for k in table if k.startswith(key.removesuffix("_deg"))]:
        del table[k]  # e.g. heading_tolerance_deg replaces heading_tolerance_rad
    table[key] = value
    return raw


BASE = parse_config(_raw())
OTHER_RESPONSE = "ideal" if vessel_response(BASE) == "ardupilot" else "ardupilot"

# a value different from the default for every documented [engagement] field
ENGAGEMENT_CHANGES: dict[str, object] = {
    "method": "paper",
    "vessel_response": OTHER_RESPONSE,
    "gain_K_e": 2.5,
    "capture_distance_m": 0.15,
    "heading_tolerance_deg": 6.0,
    "contact_distance_m": 0.45,
    "timeout_s": 7.0,
    "approach_speed_mps": 0.7,
    "terminal_speed_mps": 0.2,
    "decel_mps2": 0.6,
    "standoff_m": 2.7,
    "hull_clearance_m": 0.9,
    "turn_radius_margin": 2.2,
    "max_passes": 2,
    "backoff_distance_m": 3.3,
    "separation_moving_m": 1.7,
    "separation_static_m": 0.65,
    "latency_s": 0.3,
    "via_poses_max": 2,
}
MISSION_LEVEL = {"timeout_s"}  # used by the mission itself, not by the controller


def test_the_table_and_the_test_list_the_same_fields() -> None:
    assert sorted(_documented("engagement")) == sorted(ENGAGEMENT_CHANGES)


@pytest.mark.parametrize("key", sorted(ENGAGEMENT_CHANGES))
def test_each_engagement_value_has_an_effect(key: str) -> None:
    cfg = parse_config(_with("engagement", key, ENGAGEMENT_CHANGES[key]))
    if key in MISSION_LEVEL:
        assert cfg.engagement.timeout_s == ENGAGEMENT_CHANGES[key]
        assert cfg.engagement.timeout_s != BASE.engagement.timeout_s
        return
    assert engagement_config(cfg) != engagement_config(BASE), key


def test_the_mission_period_and_the_cone_reach_the_engagement() -> None:
    cfg = parse_config(_with("mission", "control_period_s", 0.1))
    assert engagement_config(cfg).control_period_s == 0.1
    cfg = parse_config(_with("attachment", "achievable_cone_deg", 45.0))
    assert engagement_config(cfg).achievable_cone_rad == pytest.approx(0.7853981633974483)


def test_mission_and_gcs_fields_are_documented_and_parsed() -> None:
    # (their effects: tests/test_faults_degraded.py)
    assert _documented("mission") == ["detach_distance_m", "tracker_disagreement_m",
                                      "settle_speed_mps", "settle_yaw_rate_radps",
                                      "settle_speed_window_s", "degraded_mode",
                                      "brake_timeout_s"]
    changed = {"settle_speed_mps": 0.05, "settle_yaw_rate_radps": 0.07,
               "settle_speed_window_s": 2.0, "degraded_mode": False,
               "brake_timeout_s": 3.0}
    for key, value in changed.items():
        assert getattr(parse_config(_with("mission", key, value)).mission, key) == value
    assert _documented("manipulation") == ["latency_compensation"]
    assert not parse_config(_with("manipulation", "latency_compensation", False)) \
        .manipulation.latency_compensation
    assert parse_config(_with("mission", "tracker_disagreement_m", 2.5)).mission \
        .tracker_disagreement_m == 2.5
    assert _documented("gcs") == ["link_timeout_s", "heartbeat_hz"]
    assert parse_config(_with("gcs", "heartbeat_hz", 2.0)).gcs.heartbeat_hz == 2.0
    assert _documented("sim") == ["faults", "reboot_silence_s", "params"]
    sim = parse_config(_with("sim", "reboot_silence_s", 0.5)).sim
    assert sim.reboot_silence_s == 0.5
    assert parse_config(_with("sim", "faults", ["kill:asv1@t=1"])).sim.faults == (
        "kill:asv1@t=1",)
    assert dict(parse_config(_with("sim", "params", {"RC3_DZ": 40})).sim.params) == {
        "RC3_DZ": 40.0}
    assert parse_config(_with("mission", "detach_distance_m", 0.8)).mission.detach_distance_m \
        == 0.8
    assert parse_config(_with("gcs", "link_timeout_s", 3.0)).gcs.link_timeout_s == 3.0


def test_the_engagement_timeout_ends_the_mission() -> None:
    from gcs.mission import Mission
    from gcs.runner import run_mission
    from gcs.transport_inproc import InProcessTransport

    cfg = parse_config(_with("engagement", "timeout_s", 1.0))
    s = run_mission(Mission(cfg), InProcessTransport(cfg))
    assert s["phase"] == "failed" and "engagement timed out" in s["failure"]


@pytest.mark.parametrize("key,value,why", [
    ("max_passes", 0, "must be >= 1"),
    ("backoff_distance_m", 0.1, "must be >= capture_distance_m"),
    ("vessel_response", "fast", "must be one of"),
    ("turn_radius_margin", 0.5, "must be >= 1"),
    ("latency_s", -1.0, "must be >= 0"),
    ("standoff_m", "far", "must be a finite number"),
    ("via_poses_max", 3, "must be <= 2"),
    ("via_poses_max", 1.5, "must be an integer"),
])
def test_bad_engagement_values_name_the_field(key: str, value: object, why: str) -> None:
    from asv_interface.config import ConfigError

    with pytest.raises(ConfigError, match=f"engagement.{key}: {why}"):
        parse_config(_with("engagement", key, value))


@pytest.mark.parametrize("section,key,value", [
    ("mission", "settle_speed_mps", 0.0),
    ("mission", "settle_speed_mps", "slow"),
    ("mission", "settle_speed_window_s", -1.0),
    ("mission", "settle_speed_window_s", 60.0),
    ("mission", "settle_yaw_rate_radps", -0.1),
    ("mission", "degraded_mode", "yes"),
    ("mission", "brake_timeout_s", -1.0),
    ("mission", "brake_timeout_s", 1e9),
    ("manipulation", "latency_compensation", 1),
])
def test_bad_fault_handling_values_name_the_field(section: str, key: str, value: object) -> None:
    from asv_interface.config import ConfigError

    with pytest.raises(ConfigError, match=rf"^{section}\.{key}: "):
        parse_config(_with(section, key, value))


@pytest.mark.parametrize("key,value", [("gripper_servo_channel", 17),
                                       ("gripper_servo_channel", -1),
                                       ("gripper_grab_pwm", 5000),
                                       ("gripper_release_pwm", "low")])
def test_bad_gripper_servo_values_name_the_field(key: str, value: object) -> None:
    import copy

    from asv_interface.config import ConfigError

    raw = copy.deepcopy(_raw())
    raw["vessels"][0][key] = value
    with pytest.raises(ConfigError, match=rf"vessels\[0\]\.{key}: "):
        parse_config(raw)

"""Every default of the mission config is its schema dataclass's (written once): a config
that gives only the required fields parses to exactly the dataclasses' defaults."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from asv_interface.config import (
    AttachmentConfig,
    BusSettings,
    EngagementSettings,
    FoxgloveSettings,
    GcsSettings,
    ManipulationConfig,
    MissionSettings,
    ObjectConfig,
    SimSettings,
    ThrottleMap,
    VesselConfig,
    parse_config,
)
from asv_interface.config.reader import REQUIRED, Reader, schema_default
from asv_interface.config.schema import ConfigError

MINIMAL = {
    "vessels": [{"start_position_m": [x, -6.0], "start_heading_deg": 90.0,
                 "forward_thrust_limit_n": 500.0, "reverse_thrust_limit_n": 300.0}
                for x in (-4.0, 0.0, 4.0)],
    "object": {"hull_vertices_m": [[-1, -1], [1, -1], [1, 1], [-1, 1]], "mass_kg": 100.0,
               "inertia_kg_m2": 50.0, "damping_linear_per_s": 0.5,
               "damping_angular_per_s": 0.5},
    "mission": {"waypoints": [{"position_m": [5.0, 0.0], "heading_deg": 0.0}]},
}


def _same(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    return a == b


@pytest.mark.parametrize(("section", "schema"), [
    ("mission", MissionSettings), ("attachment", AttachmentConfig),
    ("engagement", EngagementSettings), ("manipulation", ManipulationConfig),
    ("sim", SimSettings), ("gcs", GcsSettings), ("bus", BusSettings),
    ("foxglove", FoxgloveSettings), ("object", ObjectConfig)])
def test_an_omitted_field_takes_the_dataclass_default(section: str, schema: type) -> None:
    value = getattr(parse_config(MINIMAL), section)
    checked = 0
    for f in dataclasses.fields(schema):
        default = schema_default(schema, f.name)
        if default is REQUIRED:
            continue
        assert _same(getattr(value, f.name), default), (section, f.name)
        checked += 1
    assert checked > 0


def test_vessel_defaults() -> None:
    cfg = parse_config(MINIMAL)
    assert [v.name for v in cfg.vessels] == ["asv1", "asv2", "asv3"]
    assert [v.sysid for v in cfg.vessels] == [1, 2, 3]
    for v in cfg.vessels:
        for f in dataclasses.fields(VesselConfig):
            default = schema_default(VesselConfig, f.name)
            if default is not REQUIRED:
                assert _same(getattr(v, f.name), default), f.name
    assert cfg.vessels[0].throttle_map == ThrottleMap()


def test_reader_defaults_and_required_fields() -> None:
    r = Reader({}, "gcs", GcsSettings)
    assert r.integer("sysid") == GcsSettings.sysid
    with pytest.raises(ConfigError, match=r"^vessels\[0\]\.forward_thrust_limit_n: missing$"):
        Reader({}, "vessels[0]", VesselConfig).num("forward_thrust_limit_n")
    with pytest.raises(ConfigError, match=r"^x\.heading_deg: missing \(or heading_rad\)$"):
        Reader({}, "x").angle("heading")

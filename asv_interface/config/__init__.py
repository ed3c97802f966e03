"""Mission configuration: TOML files in ``configs/``, validated on load.

Every error names the field it is about (``vessels[2].forward_thrust_limit_n: ...``) and is
raised as :class:`ConfigError`; the CLI prints it on one line and exits with code 2.
Angles are degrees at this edge (``*_deg``) or radians (``*_rad``): exactly one of the two;
inside the program everything is radians and SI.

The package (what both the ground station and the simulator read):

- :mod:`~asv_interface.config.schema`: one frozen dataclass per section; every default
  is written there, once;
- :mod:`~asv_interface.config.reader`: :class:`~asv_interface.config.reader.Reader`, typed
  access to one TOML table that takes a missing key's default from the section's dataclass;
- :mod:`~asv_interface.config.vessels`, :mod:`~asv_interface.config.sections`: one parser
  per section;
- :mod:`~asv_interface.config.geometry`: the operating area and polygon checks;
- :mod:`~asv_interface.config.loader`: :func:`load_config` / :func:`parse_config` and the
  checks across sections.

The simulator-only fields (``[sim] faults``, ``[sim] params``) are validated here against
the neutral layer's fault grammar (:mod:`asv_interface.fault_specs`) and ArduPilot
parameter names / ranges (:mod:`asv_interface.ardupilot_params`): loading a config never
imports ``vehicle_sim``.
"""

from asv_interface.config.geometry import operating_area_problem
from asv_interface.config.loader import load_config, parse_config
from asv_interface.config.schema import (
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
    ThrottleMap,
    VesselConfig,
)

__all__ = [
    "AttachmentConfig",
    "BusSettings",
    "ConfigError",
    "EngagementSettings",
    "FoxgloveSettings",
    "GcsSettings",
    "ManipulationConfig",
    "MissionConfig",
    "MissionSettings",
    "ObjectConfig",
    "SimSettings",
    "ThrottleMap",
    "VesselConfig",
    "load_config",
    "operating_area_problem",
    "parse_config",
]

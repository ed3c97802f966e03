"""The simulated autopilot's parameters: names, defaults per vessel, the store.

:class:`ParamStore` keeps them in a fixed order (PARAM_VALUE's param_index);
:func:`default_params` is what a boat boots with (ArduPilot Rover's values where they
matter, the vessel's own limits, the Rover controllers' defaults from
:mod:`vehicle_sim.rover_control`), overridden by the config (``[sim] params`` and the
ground station's sysid, :func:`vehicle_sim.scenario.autopilot_params`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import overload

from vehicle_sim import rover_control as rc
from vehicle_sim.rover_constants import (
    FAILSAFE_ACTION_HOLD,
    GRIPPER_SERVO_CHANNEL,
    SERVO_FUNCTION_GRIPPER,
)
from vehicle_sim.world import VesselSpec

#: parameters every simulated boat has besides the Rover controllers' (rover_control)
BASE_PARAM_NAMES = (
    "SYSID_THISMAV", "SYSID_MYGCS", "FRAME_CLASS", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT",
    "FS_ACTION", "RC_OVERRIDE_TIME", "CRUISE_SPEED", "WP_SPEED", "GRIP_ENABLE", "GRIP_TYPE",
    "RC1_MIN", "RC1_TRIM", "RC1_MAX", "RC1_DZ", "RC3_MIN", "RC3_TRIM", "RC3_MAX", "RC3_DZ",
    "MOT_SLEWRATE", "SIM_THR_FWD_N", "SIM_THR_REV_N", "CRUISE_THROTTLE",
    "GRIP_GRAB", "GRIP_RELEASE", "GRIP_NEUTRAL", f"SERVO{GRIPPER_SERVO_CHANNEL}_FUNCTION",
)


def known_param_names() -> frozenset[str]:
    """Every parameter name a simulated boat has (PARAM_REQUEST_LIST lists them all).

    >>> {"RC_OVERRIDE_TIME", "ATC_SPEED_P"} <= known_param_names()
    True
    """
    return frozenset(BASE_PARAM_NAMES) | frozenset(rc.ROVER_DEFAULTS)


class ParamStore:
    """Named float parameters in a fixed order (for PARAM_VALUE's param_index).

    >>> p = ParamStore({"A": 1.0, "B": 2.0})
    >>> p["B"], p.index_of("B"), p.name_at(0), len(p)
    (2.0, 1, 'A', 2)
    >>> p.set("B", 5), p["B"], p.set("NOPE", 1.0)
    (True, 5.0, False)
    """

    def __init__(self, values: dict[str, float]) -> None:
        self._values: dict[str, float] = {str(k): float(v) for k, v in values.items()}
        self._order: list[str] = list(self._values)
        self.version = 0  #: counts the changes (what derives from the values may be kept)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __contains__(self, name: object) -> bool:
        return name in self._values

    def __len__(self) -> int:
        return len(self._order)

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._order))

    @overload
    def get(self, name: str) -> float | None: ...

    @overload
    def get(self, name: str, default: float) -> float: ...

    @overload
    def get(self, name: str, default: float | None) -> float | None: ...

    def get(self, name: str, default: float | None = None) -> float | None:
        return self._values.get(name, default)

    def set(self, name: str, value: float) -> bool:
        """Set an existing parameter; unknown names are refused (False), like ArduPilot."""
        if name not in self._values or not math.isfinite(float(value)):
            return False
        self._values[name] = float(value)
        self.version += 1
        return True

    def names(self) -> list[str]:
        return list(self._order)

    def index_of(self, name: str) -> int:
        return self._order.index(name)

    def name_at(self, index: int) -> str | None:
        return self._order[index] if 0 <= index < len(self._order) else None

    def items(self) -> list[tuple[str, float]]:
        return [(n, self._values[n]) for n in self._order]

    def as_dict(self) -> dict[str, float]:
        return dict(self._values)


def default_params(spec: VesselSpec, sysid: int,
                   overrides: dict[str, float] | None = None) -> dict[str, float]:
    """The parameters a boat with ``spec`` and MAVLink ``sysid`` boots with, then
    ``overrides`` (any name, as float).

    >>> from asv_interface.config import load_config
    >>> from vehicle_sim.scenario import vessel_specs
    >>> spec = vessel_specs(load_config("configs/paper.toml"))[0]
    >>> p = default_params(spec, 1, {"RC3_DZ": 65})
    >>> p["SYSID_THISMAV"], p["RC3_DZ"], p["FS_ACTION"]
    (1.0, 65.0, 2.0)
    """
    defaults: dict[str, float] = {
        "SYSID_THISMAV": float(sysid),
        "SYSID_MYGCS": 255.0,
        "FRAME_CLASS": 2.0,  # boat
        "FS_GCS_ENABLE": 1.0,
        "FS_GCS_TIMEOUT": 5.0,
        "FS_ACTION": float(FAILSAFE_ACTION_HOLD),
        "RC_OVERRIDE_TIME": 3.0,
        "CRUISE_SPEED": float(spec.max_speed_mps),
        "WP_SPEED": float(spec.max_speed_mps),
        "GRIP_ENABLE": 1.0 if spec.has_gripper else 0.0,
        "GRIP_TYPE": 1.0 if spec.has_gripper else 0.0,
        "GRIP_GRAB": 1900.0,  # servo gripper PWMs (ArduPilot's defaults)
        "GRIP_RELEASE": 1100.0,
        "GRIP_NEUTRAL": 1500.0,
        f"SERVO{GRIPPER_SERVO_CHANNEL}_FUNCTION": (
            float(SERVO_FUNCTION_GRIPPER) if spec.has_gripper else 0.0),
        "RC1_MIN": 1000.0,
        "RC1_TRIM": 1500.0,
        "RC1_MAX": 2000.0,
        "RC1_DZ": 30.0,
        "RC3_MIN": 1000.0,
        "RC3_TRIM": 1500.0,
        "RC3_MAX": 2000.0,
        "RC3_DZ": 30.0,
        "MOT_SLEWRATE": 100.0,
        "SIM_THR_FWD_N": float(spec.forward_thrust_limit_n),
        "SIM_THR_REV_N": float(spec.reverse_thrust_limit_n),
    }
    for k, v in rc.ROVER_DEFAULTS.items():  # the Rover controllers' parameters
        defaults.setdefault(k, v)
    defaults["CRUISE_THROTTLE"] = float(spec.cruise_throttle)
    if overrides:
        for k, v in overrides.items():
            defaults[str(k)] = float(v)
    return defaults


__all__ = ["BASE_PARAM_NAMES", "ParamStore", "default_params", "known_param_names"]

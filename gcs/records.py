"""Plain-dict (JSON-able) encoding of fleet states, commands and per-tick mission records.

These dicts are what the recorder (:mod:`gcs.recorder`) writes to MCAP and what the
telemetry bus (:mod:`gcs.bus`) publishes, so a recording can be decoded back into the very
objects the mission saw. Rules:

* numpy arrays become lists of floats (decoded back as ``float64`` arrays);
* ``None`` stays ``None`` (e.g. a vessel whose pose is unknown);
* numbers keep their exact value: Python's ``json`` writes floats with ``repr``, which
  round-trips every float64, so ``decode(encode(x))`` reproduces ``x`` bit for bit;
* fields are taken from the dataclasses in :mod:`gcs.vessel` themselves, so a field added
  there is carried along; a field absent from an older record falls back to its default.

>>> import numpy as np
>>> from gcs.vessel import FleetState, VesselState, ObjectState, VelocityCommand, ArmCommand
>>> v = VesselState(index=0, name="asv0", time_s=1.5, pose_world=np.array([1.0, 2.0, 0.1]))
>>> obj = ObjectState(time_s=1.5, pose_world=np.zeros(3), velocity_world=np.zeros(3))
>>> fleet = FleetState(time_s=1.5, vessels=(v,), object=obj)
>>> cmds = [(0, VelocityCommand(np.array([0.5, -0.25]))), (0, ArmCommand(True))]
>>> d = tick_record(fleet, cmds, "approach", {"note": None})
>>> d["state"]["vessels"][0]["pose_world"], d["commands"][1]
([1.0, 2.0, 0.1], {'vessel': 0, 'type': 'arm', 'arm': True})
>>> state, commands, phase, extra = decode_tick(d)
>>> state.vessels[0].pose_world.tolist(), commands[0][1].velocity_world_mps.tolist(), phase
([1.0, 2.0, 0.1], [0.5, -0.25], 'approach')
>>> tick_record(state, commands, phase, extra) == d
True
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from gcs.vessel import (
    AddressedCommand,
    ArmCommand,
    Command,
    FleetState,
    GripperCommand,
    HeadingSpeedCommand,
    ModeCommand,
    ObjectState,
    ThrustCommand,
    VelocityCommand,
    VesselState,
)

#: Version of the dict layout below; bump on an incompatible change.
RECORD_VERSION = 1

#: Command class <-> the ``"type"`` tag of its dict.
COMMAND_TYPES: dict[str, type] = {
    "velocity": VelocityCommand,
    "heading_speed": HeadingSpeedCommand,
    "thrust": ThrustCommand,
    "gripper": GripperCommand,
    "mode": ModeCommand,
    "arm": ArmCommand,
}
_COMMAND_TAGS: dict[type, str] = {cls: tag for tag, cls in COMMAND_TYPES.items()}


class RecordError(ValueError):
    """A dict that does not decode as the record it claims to be."""


# --- generic helpers ----------------------------------------------------------------------
def to_jsonable(value: Any) -> Any:
    """A JSON-able copy of ``value``: arrays and tuples -> lists, numpy scalars -> Python.

    Dict keys become strings. Anything else that JSON cannot hold becomes its ``repr`` so
    that logging a stray object never fails.

    >>> to_jsonable({"a": np.array([1, 2]), 3: (np.float64(0.5), None)})
    {'a': [1, 2], '3': [0.5, None]}
    """
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, np.generic):  # before int/float: np.float64 subclasses float
        return value.item()
    if isinstance(value, int | float):
        return value
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [to_jsonable(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    return repr(value)


def safe_name(name: str) -> str:
    """``name`` made usable as one chunk of a Zenoh key expression / MCAP topic.

    >>> safe_name("asv 1/b*")
    'asv_1_b_'
    """
    cleaned = re.sub(r"[^A-Za-z0-9_.\-]", "_", name)
    return cleaned or "_"


def _is_array_field(f: dataclasses.Field[Any]) -> bool:
    return "ndarray" in str(f.type)


def _encode_dataclass(obj: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if value is None:
            out[f.name] = None
        elif _is_array_field(f) or isinstance(value, np.ndarray):
            out[f.name] = np.asarray(value, dtype=float).tolist()
        else:
            out[f.name] = to_jsonable(value)
    return out


def _decode_dataclass(cls: type, d: Mapping[str, Any], *, skip: Iterable[str] = ()) -> Any:
    if not isinstance(d, Mapping):
        raise RecordError(f"{cls.__name__}: expected a dict, got {type(d).__name__}")
    kwargs: dict[str, Any] = {}
    skipped = set(skip)
    for f in dataclasses.fields(cls):
        if f.name in skipped:
            continue
        if f.name not in d:
            has_default = (
                f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
            )
            if has_default:
                continue
            raise RecordError(f"{cls.__name__}: missing field {f.name!r}")
        value = d[f.name]
        if _is_array_field(f) and value is not None:
            value = np.asarray(value, dtype=float)
        kwargs[f.name] = value
    return cls(**kwargs)


# --- states -------------------------------------------------------------------------------
def vessel_to_dict(v: VesselState) -> dict[str, Any]:
    return _encode_dataclass(v)


def vessel_from_dict(d: Mapping[str, Any]) -> VesselState:
    return _decode_dataclass(VesselState, d)


def object_to_dict(o: ObjectState | None) -> dict[str, Any] | None:
    return None if o is None else _encode_dataclass(o)


def object_from_dict(d: Mapping[str, Any] | None) -> ObjectState | None:
    return None if d is None else _decode_dataclass(ObjectState, d)


def fleet_to_dict(state: FleetState) -> dict[str, Any]:
    return {
        "time_s": float(state.time_s),
        "vessels": [vessel_to_dict(v) for v in state.vessels],
        "object": object_to_dict(state.object),
    }


def fleet_from_dict(d: Mapping[str, Any]) -> FleetState:
    try:
        return FleetState(
            time_s=d["time_s"],
            vessels=tuple(vessel_from_dict(v) for v in d["vessels"]),
            object=object_from_dict(d.get("object")),
        )
    except (KeyError, TypeError) as exc:
        raise RecordError(f"FleetState: bad record ({exc!r})") from exc


# --- commands -----------------------------------------------------------------------------
def command_to_dict(vessel_index: int, command: Command) -> dict[str, Any]:
    tag = _COMMAND_TAGS.get(type(command))
    if tag is None:
        raise RecordError(f"unknown command type {type(command).__name__}")
    return {"vessel": int(vessel_index), "type": tag, **_encode_dataclass(command)}


def command_from_dict(d: Mapping[str, Any]) -> AddressedCommand:
    try:
        cls = COMMAND_TYPES[d["type"]]
        vessel = d["vessel"]
    except (KeyError, TypeError) as exc:
        raise RecordError(f"command: bad record {d!r}") from exc
    fields = {k: v for k, v in d.items() if k not in ("vessel", "type")}
    return (vessel, _decode_dataclass(cls, fields))


def commands_to_list(commands: Iterable[AddressedCommand]) -> list[dict[str, Any]]:
    return [command_to_dict(i, c) for i, c in commands]


def commands_from_list(items: Iterable[Mapping[str, Any]]) -> list[AddressedCommand]:
    return [command_from_dict(d) for d in items]


# --- mission tick -------------------------------------------------------------------------
def tick_record(
    state: FleetState,
    commands: Iterable[AddressedCommand],
    phase: str,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """One mission tick: what the mission saw, what it commanded, in which phase."""
    return {
        "v": RECORD_VERSION,
        "time_s": float(state.time_s),
        "phase": str(phase),
        "state": fleet_to_dict(state),
        "commands": commands_to_list(commands),
        "extra": to_jsonable(dict(extra)) if extra else {},
    }


def decode_tick(
    d: Mapping[str, Any],
) -> tuple[FleetState, list[AddressedCommand], str, dict[str, Any]]:
    """Inverse of :func:`tick_record`: ``(state, commands, phase, extra)``."""
    if not isinstance(d, Mapping):
        raise RecordError(f"tick: expected a dict, got {type(d).__name__}")
    version = d.get("v", RECORD_VERSION)
    if version != RECORD_VERSION:
        raise RecordError(f"tick: record version {version!r}, this code reads {RECORD_VERSION}")
    try:
        state = fleet_from_dict(d["state"])
        commands = commands_from_list(d.get("commands", []))
        phase = d["phase"]
    except KeyError as exc:
        raise RecordError(f"tick: missing {exc}") from exc
    extra = dict(d.get("extra") or {})
    return state, commands, phase, extra

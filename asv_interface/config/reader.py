"""Typed access to one TOML table, with errors that name the field's path.

A :class:`Reader` may be bound to its section's schema dataclass: a key not given then
takes that dataclass field's default (:func:`schema_default`), so every default is written
once, in :mod:`asv_interface.config.schema`. A field without a default is required. A key
names its field directly (``dt_s``), or through the angle / pose conventions
(``settle_angle_deg|rad`` -> ``settle_angle_rad``, ``start_position_m`` + heading ->
``start_pose_world``).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from asv_interface.config.schema import ConfigError
from asv_interface.endpoints import check_mavlink_connection, split_host_port


class _Marker:
    def __init__(self, name: str) -> None:
        self.name = name

    def __repr__(self) -> str:
        return self.name


#: no default: the key must be given
REQUIRED: Any = _Marker("REQUIRED")
#: the default of the schema dataclass's field of the same name (REQUIRED if it has none)
FROM_SCHEMA: Any = _Marker("FROM_SCHEMA")


def schema_default(schema: type | None, field_name: str) -> Any:
    """The default of ``schema``'s field ``field_name`` (its factory's value), or REQUIRED.

    >>> from asv_interface.config.schema import GcsSettings, VesselConfig
    >>> schema_default(GcsSettings, "sysid"), schema_default(VesselConfig, "name")
    (255, REQUIRED)
    """
    if schema is None or not dataclasses.is_dataclass(schema):
        return REQUIRED
    for f in dataclasses.fields(schema):
        if f.name != field_name:
            continue
        if f.default is not dataclasses.MISSING:
            return f.default
        if f.default_factory is not dataclasses.MISSING:
            return f.default_factory()
        return REQUIRED
    return REQUIRED


class Reader:
    """One TOML table (``path`` names it in errors), optionally bound to a schema dataclass.

    >>> from asv_interface.config.schema import GcsSettings
    >>> r = Reader({"heartbeat_hz": 2}, "gcs", GcsSettings)
    >>> r.num("heartbeat_hz", positive=True), r.integer("sysid", lo=1, hi=255)
    (2.0, 255)
    >>> Reader({"sysid": 0}, "gcs", GcsSettings).integer("sysid", lo=1)
    Traceback (most recent call last):
    ...
    asv_interface.config.schema.ConfigError: gcs.sysid: must be >= 1 (got 0)
    """

    def __init__(self, table: Any, path: str, schema: type | None = None) -> None:
        if not isinstance(table, dict):
            raise ConfigError(f"{path or 'config'}: must be a table")
        self.t = table
        self.path = path
        self.schema = schema
        self.used: set[str] = set()

    def name(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def default(self, field_name: str) -> Any:
        """The schema's default for ``field_name`` (REQUIRED if none)."""
        return schema_default(self.schema, field_name)

    def given(self, key: str) -> bool:
        """Whether ``key`` is in the table (and mark it as read)."""
        self.used.add(key)
        return key in self.t

    def raw(self, key: str, default: Any = FROM_SCHEMA) -> Any:
        """The value as TOML gave it, else ``default`` (the schema's by default)."""
        if default is FROM_SCHEMA:
            default = self.default(key)
        self.used.add(key)
        if key in self.t:
            return self.t[key]
        if default is REQUIRED:
            raise ConfigError(f"{self.name(key)}: missing")
        return default

    def section(self, key: str, schema: type | None = None, required: bool = True) -> Reader:
        v = self.raw(key, REQUIRED if required else {})
        return Reader(v, self.name(key), schema)

    def text(self, key: str, default: Any = FROM_SCHEMA, choices: tuple[str, ...] = ()) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            raise ConfigError(f"{self.name(key)}: must be a string (got {v!r})")
        if choices and v not in choices:
            raise ConfigError(f"{self.name(key)}: must be one of {list(choices)} (got {v!r})")
        return v

    def flag(self, key: str, default: Any = FROM_SCHEMA) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise ConfigError(f"{self.name(key)}: must be true or false (got {v!r})")
        return v

    def num(self, key: str, default: Any = FROM_SCHEMA, *, positive: bool = False,
            nonneg: bool = False, lo: float | None = None, hi: float | None = None) -> float:
        v = self.raw(key, default)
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

    def maybe_num(self, key: str, **checks: Any) -> float | None:
        """A number if given, else the schema's default (which may be None)."""
        if not self.given(key):
            return self.default(key)
        return self.num(key, REQUIRED, **checks)

    def integer(self, key: str, default: Any = FROM_SCHEMA, lo: int | None = None,
                hi: int | None = None) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{self.name(key)}: must be an integer (got {v!r})")
        if lo is not None and v < lo:
            raise ConfigError(f"{self.name(key)}: must be >= {lo} (got {v})")
        if hi is not None and v > hi:
            raise ConfigError(f"{self.name(key)}: must be <= {hi} (got {v})")
        return v

    def vec(self, key: str, length: int, default: Any = FROM_SCHEMA) -> np.ndarray:
        v = self.raw(key, default)
        if (not isinstance(v, list | tuple) or len(v) != length
                or not all(isinstance(x, int | float) and not isinstance(x, bool)
                           and math.isfinite(x) for x in v)):
            raise ConfigError(f"{self.name(key)}: must be a list of {length} numbers (got {v!r})")
        return np.array(v, dtype=float)

    def angle(self, base: str, default_rad: Any = FROM_SCHEMA, *,
              positive: bool = False) -> float:
        """``base_deg`` or ``base_rad`` (exactly one), returned in radians; if neither is
        given, the schema's ``base_rad`` default."""
        has_deg, has_rad = f"{base}_deg" in self.t, f"{base}_rad" in self.t
        if has_deg and has_rad:
            raise ConfigError(
                f"{self.name(base + '_deg')}: give {base}_deg or {base}_rad, not both")
        if has_deg:
            v = math.radians(self.num(f"{base}_deg", REQUIRED))
            key = base + "_deg"
        elif has_rad:
            v = self.num(f"{base}_rad", REQUIRED)
            key = base + "_rad"
        else:
            if default_rad is FROM_SCHEMA:
                default_rad = self.default(f"{base}_rad")
            if default_rad is REQUIRED:
                raise ConfigError(f"{self.name(base + '_deg')}: missing (or {base}_rad)")
            return default_rad
        if positive and v <= 0:
            raise ConfigError(f"{self.name(key)}: must be > 0")
        return v

    def pose(self, base: str) -> np.ndarray:
        """``<base>_position_m = [x, y]`` plus ``<base>_heading_deg|rad``: the schema's
        ``<base>_pose_world``; with a default there, the heading defaults to 0."""
        default = self.default(f"{base}_pose_world")
        optional = default is not REQUIRED
        if optional and f"{base}_position_m" not in self.t:
            return default
        xy = self.vec(f"{base}_position_m", 2, REQUIRED)
        return np.array([xy[0], xy[1],
                         self.angle(f"{base}_heading", 0.0 if optional else REQUIRED)])

    def check_unknown(self, extra_ok: tuple[str, ...] = ()) -> None:
        for key in self.t:
            if key in self.used or key in extra_ok:
                continue
            raise ConfigError(f"{self.name(key)}: unknown field")


# --- field kinds shared by several sections ----------------------------------------------------
def connection(r: Reader, key: str) -> str:
    """A pymavlink connection string ("" = none), checked."""
    v = r.text(key)
    if v:
        try:
            check_mavlink_connection(v)
        except ValueError as exc:
            raise ConfigError(f"{r.name(key)}: {exc}") from None
    return v


def udp_peer(r: Reader, key: str) -> str:
    """"" (first peer heard), "any", or host:port."""
    v = r.text(key)
    if v and v != "any":
        try:
            split_host_port(v)
        except ValueError as exc:
            raise ConfigError(f"{r.name(key)}: {exc} (or \"any\", or \"\" for the first "
                              "peer heard)") from None
    return v


def existing_file(r: Reader, key: str, base: Path, *, signing_key: bool = False) -> str:
    """An existing file named relative to the config's directory -> its absolute path."""
    v = r.text(key)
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


def string_list(r: Reader, key: str) -> tuple[str, ...]:
    """A list of strings (absent: the schema's default)."""
    if not r.given(key):
        return tuple(r.default(key))
    v = r.t[key]
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise ConfigError(f"{r.name(key)}: must be a list of strings")
    return tuple(v)

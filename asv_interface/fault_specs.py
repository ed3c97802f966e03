"""The fault-spec grammar: ``KIND:VESSEL@TRIGGER`` (what a config's ``[sim] faults``, the
simulator's ``--fault`` and the in-process transport's ``faults=`` accept).

- ``kill:VESSEL@TRIGGER``: the vessel's radio goes silent for good;
- ``reboot:VESSEL@TRIGGER``: the autopilot reboots.

``VESSEL`` is the vessel's config name or its index. ``TRIGGER`` is ``t=SECONDS``
(simulation time) or ``latched+SECONDS`` (that long after every vessel's gripper first
held the object). What a fault *does* is the simulator's (:mod:`vehicle_sim.faults`,
:class:`FaultSchedule` there); the grammar lives here, in the neutral layer, so that the
config loader can check ``[sim] faults`` without importing the simulator.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

KINDS = ("kill", "reboot")
DEFAULT_REBOOT_SILENCE_S = 2.0

_SPEC = re.compile(r"^\s*(?P<kind>[a-z]+)\s*:\s*(?P<vessel>[^@]+?)\s*@\s*(?P<trigger>.+?)\s*$")


@dataclass(frozen=True)
class FaultSpec:
    """One fault: ``kind`` on ``vessel`` (name or index string) at ``trigger`` + ``seconds``
    (``trigger``: "t" = absolute simulation time, "latched" = after everyone latched)."""

    kind: str
    vessel: str
    trigger: str
    seconds: float

    def __str__(self) -> str:
        when = f"t={self.seconds:g}" if self.trigger == "t" else f"latched+{self.seconds:g}"
        return f"{self.kind}:{self.vessel}@{when}"


def parse_fault(text: str) -> FaultSpec:
    """Parse ``KIND:VESSEL@t=S`` or ``KIND:VESSEL@latched+S``; ValueError says what is wrong.

    >>> parse_fault("kill:asv2@latched+5")
    FaultSpec(kind='kill', vessel='asv2', trigger='latched', seconds=5.0)
    >>> str(parse_fault("reboot:1@t=12.5"))
    'reboot:1@t=12.5'
    >>> parse_fault("explode:asv1@t=1")
    Traceback (most recent call last):
    ...
    ValueError: 'explode:asv1@t=1': unknown fault kind 'explode' (expected kill or reboot)
    """
    m = _SPEC.match(str(text))
    if m is None:
        raise ValueError(f"{text!r}: expected KIND:VESSEL@t=SECONDS or KIND:VESSEL@latched+SECONDS")
    kind, vessel, trigger = m.group("kind"), m.group("vessel"), m.group("trigger")
    if kind not in KINDS:
        raise ValueError(f"{text!r}: unknown fault kind {kind!r} (expected kill or reboot)")
    tm = re.fullmatch(r"(t\s*=|latched\s*\+)\s*([-+0-9.eE]+)", trigger)
    if tm is None:
        raise ValueError(f"{text!r}: trigger must be t=SECONDS or latched+SECONDS "
                         f"(got {trigger!r})")
    try:
        seconds = float(tm.group(2))
    except ValueError:
        raise ValueError(f"{text!r}: {tm.group(2)!r} is not a number of seconds") from None
    if not (math.isfinite(seconds) and seconds >= 0):
        raise ValueError(f"{text!r}: seconds must be a finite number >= 0")
    return FaultSpec(kind, vessel, "t" if tm.group(1).startswith("t") else "latched", seconds)


def vessel_index(spec: FaultSpec, names: Sequence[str]) -> int:
    """The index of the fault's vessel among ``names`` (by name, else as an index).

    >>> vessel_index(parse_fault("kill:b@t=1"), ["a", "b"]), vessel_index(
    ...     parse_fault("kill:0@t=1"), ["a", "b"])
    (1, 0)
    """
    if spec.vessel in names:
        return list(names).index(spec.vessel)
    if re.fullmatch(r"\d+", spec.vessel) and int(spec.vessel) < len(names):
        return int(spec.vessel)
    raise ValueError(f"{spec}: no vessel {spec.vessel!r} (vessels: {', '.join(names)}, "
                     f"or an index 0..{len(names) - 1})")


def parse_faults(texts: Sequence[str], names: Sequence[str]) -> list[FaultSpec]:
    """Parse and check every spec against the vessel names (ValueError on the first bad)."""
    out = []
    for text in texts:
        spec = parse_fault(text)
        vessel_index(spec, names)
        out.append(spec)
    return out


__all__ = ["DEFAULT_REBOOT_SILENCE_S", "KINDS", "FaultSpec", "parse_fault", "parse_faults",
           "vessel_index"]

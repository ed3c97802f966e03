"""Fault injection for the simulated fleet: a boat's radio dies, or its autopilot reboots.

A fault is ``KIND:VESSEL@TRIGGER`` (``--fault`` of ``python -m vehicle_sim``, the
``[sim] faults`` list of a config, or ``faults=`` of the in-process transport):

- ``kill:VESSEL@TRIGGER``: the vessel's radio goes silent for good (nothing out, every input
  ignored). Its autopilot keeps running as ArduPilot does when the GCS link dies: the RC
  override lapses after RC_OVERRIDE_TIME (throttle back to trim), the GCS failsafe fires
  after FS_GCS_TIMEOUT (FS_ACTION: HOLD). The physics goes on.
- ``reboot:VESSEL@TRIGGER``: the autopilot reboots (see
  :meth:`vehicle_sim.autopilot.RoverAutopilot.reboot`): silent for ``[sim]
  reboot_silence_s`` (2 s), then back MANUAL, disarmed, gripper released, a fresh boot's
  start-up sequence, EKF origin and (over MAVLink) sequence numbers and stream rates.

``VESSEL`` is the vessel's config name or its index. ``TRIGGER`` is ``t=SECONDS``
(simulation time) or ``latched+SECONDS`` (that long after every vessel's gripper first
held the object in the world: during manipulation; boats without a gripper are not
waited for). Both are simulation time, so a fault lands at the same point of a mission
however loaded the host is.

Pure logic, no I/O: :class:`FaultSchedule` is stepped by whoever steps the world (the
MAVLink server and the in-process transport).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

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


@dataclass
class _Pending:
    spec: FaultSpec
    index: int
    fired_at_s: float | None = None


class FaultSchedule:
    """Fires each fault once, when its trigger comes, on the autopilots given to :meth:`step`.

    >>> s = FaultSchedule([parse_fault("kill:a@t=1")], ["a", "b"])
    >>> [f.spec.kind for f in s.pending]
    ['kill']
    """

    def __init__(self, specs: Sequence[FaultSpec], names: Sequence[str], *,
                 reboot_silence_s: float = DEFAULT_REBOOT_SILENCE_S) -> None:
        self.pending = [_Pending(s, vessel_index(s, names)) for s in specs]
        self.reboot_silence_s = float(reboot_silence_s)
        self.all_latched_at_s: float | None = None
        self.fired: list[tuple[float, FaultSpec]] = []

    def step(self, now_s: float, world: Any, autopilots: Sequence[Any]) -> list[FaultSpec]:
        """Call once per world step before the autopilots' tick; returns the faults fired."""
        if not self.pending:
            return []
        if self.all_latched_at_s is None:
            # boats without a gripper hold on by thrust: the world never latches them
            gripping = [i for i in range(world.vessel_count)
                        if world.vessel_spec(i).has_gripper] or range(world.vessel_count)
            if all(world.is_latched(i) for i in gripping):
                self.all_latched_at_s = now_s
        fired = []
        for p in self.pending:
            if p.fired_at_s is not None:
                continue
            if p.spec.trigger == "t":
                due = p.spec.seconds
            elif self.all_latched_at_s is not None:
                due = self.all_latched_at_s + p.spec.seconds
            else:
                continue
            if now_s + 1e-9 < due:
                continue
            ap = autopilots[p.index]
            if p.spec.kind == "kill":
                ap.kill_radio(now_s)
            else:
                ap.reboot(now_s, silence_s=self.reboot_silence_s)
            p.fired_at_s = now_s
            self.fired.append((now_s, p.spec))
            fired.append(p.spec)
        return fired


__all__ = ["DEFAULT_REBOOT_SILENCE_S", "KINDS", "FaultSchedule", "FaultSpec", "parse_fault",
           "parse_faults", "vessel_index"]

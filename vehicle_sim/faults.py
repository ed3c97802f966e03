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

The grammar (:func:`~asv_interface.fault_specs.parse_fault`, :class:`FaultSpec`) is
:mod:`asv_interface.fault_specs`, so the config loader checks specs without this module.
Pure logic, no I/O: :class:`FaultSchedule` is stepped by whoever steps the world (the
MAVLink server and the in-process transport).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from asv_interface.fault_specs import DEFAULT_REBOOT_SILENCE_S, FaultSpec, vessel_index


@dataclass
class _Pending:
    spec: FaultSpec
    index: int
    fired_at_s: float | None = None


class FaultSchedule:
    """Fires each fault once, when its trigger comes, on the autopilots given to :meth:`step`.

    >>> from asv_interface.fault_specs import parse_fault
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


__all__ = ["FaultSchedule"]

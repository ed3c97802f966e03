"""The simulated fleet: one world, one autopilot per vessel, the fault schedule, one step.

Both ways of running the simulation use this: the MAVLink simulator
(:class:`vehicle_sim.mavlink_server.SimulatorServer`, sockets around it) and the
in-process ground-station transport (:class:`gcs.transport_inproc.InProcessTransport`,
direct calls). So the world and its autopilots are built and stepped the same way in
both, and a boat behaves the same with or without MAVLink.

No sockets and no clocks: time is the world's simulation time, advanced ``dt_s`` per
:meth:`SimulatedFleet.step`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from asv_interface.config import MissionConfig
from vehicle_sim.autopilot import RoverAutopilot
from vehicle_sim.faults import FaultSpec
from vehicle_sim.scenario import autopilot_params, build_world, fault_schedule


class SimulatedFleet:
    """The world at t = 0 and its autopilots, stepped at ``cfg.mission.dt_s``.

    >>> from asv_interface.config import load_config
    >>> fleet = SimulatedFleet(load_config("configs/paper.toml"))
    >>> fleet.step_to(0.05)
    >>> round(fleet.time_s, 6), len(fleet.autopilots)
    (0.05, 4)
    """

    def __init__(self, cfg: MissionConfig, *, startup_delay_s: float = 0.0,
                 faults: Sequence[str | FaultSpec] = (),
                 reboot_silence_s: float | None = None) -> None:
        """``faults`` come on top of ``[sim] faults``; ``reboot_silence_s`` overrides
        ``[sim] reboot_silence_s`` (see :func:`vehicle_sim.scenario.fault_schedule`)."""
        self.cfg = cfg
        self.dt_s = cfg.mission.dt_s
        self.world = build_world(cfg)
        params = autopilot_params(cfg)
        self.autopilots: list[RoverAutopilot] = [
            RoverAutopilot(self.world, i, sysid=v.sysid, startup_delay_s=startup_delay_s,
                           params=params)
            for i, v in enumerate(cfg.vessels)
        ]
        self.faults = fault_schedule(cfg, faults, reboot_silence_s)
        self.steps = 0

    @property
    def time_s(self) -> float:
        return float(self.world.time_s)

    def step(self, before_tick: Callable[[float], None] | None = None) -> None:
        """One world step: due faults fire, ``before_tick(t)`` (e.g. a ground station's
        heartbeats arriving), every autopilot ticks, then the physics."""
        t = self.world.time_s
        self.faults.step(t, self.world, self.autopilots)
        if before_tick is not None:
            before_tick(t)
        for ap in self.autopilots:
            ap.tick(t)
        self.world.step(self.dt_s)
        self.steps += 1

    def step_to(self, t_s: float) -> None:
        """Step until simulation time reaches ``t_s`` (to within a step)."""
        while self.world.time_s < t_s - 1e-9:
            self.step()


__all__ = ["SimulatedFleet"]

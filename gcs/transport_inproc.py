"""In-process transport: the mission drives the simulator's own autopilot model directly.

No sockets: each vessel is a :class:`vehicle_sim.autopilot.RoverAutopilot` on a shared
:class:`vehicle_sim.world.World`, the same objects the MAVLink simulator serves, so guided
timeouts, the throttle dead zone and slew, mode and arming rules behave exactly as they do
over MAVLink. Commands take effect at once (their acknowledgements are immediate) and time
is simulation time, advanced deterministically by :meth:`advance`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from asv_interface.config import MissionConfig
from asv_interface.fault_specs import FaultSpec
from asv_interface.frames import ned_from_enu, yaw_ned_from_theta_enu
from asv_interface.mavlink_vocab import ROVER_MODE_NAMES, ROVER_MODE_NUMBERS
from gcs.telemetry import gripper_servo_closed
from gcs.throttle import manual_control_z_from_thrust
from gcs.vessel import (
    AddressedCommand,
    ArmCommand,
    FleetState,
    GripperCommand,
    HeadingSpeedCommand,
    ModeCommand,
    ObjectState,
    ThrustCommand,
    VelocityCommand,
    VesselState,
)
from vehicle_sim.autopilot import RoverAutopilot
from vehicle_sim.scenario import autopilot_params, build_world, fault_schedule


class InProcessTransport:
    """FleetTransport over an in-memory world (deterministic, as fast as the CPU allows)."""

    def __init__(self, cfg: MissionConfig, *, startup_delay_s: float = 0.0,
                 command_latency_s: float = 0.0, telemetry_latency_s: float = 0.0,
                 faults: Sequence[str | FaultSpec] = (),
                 reboot_silence_s: float | None = None) -> None:
        """``command_latency_s`` / ``telemetry_latency_s`` delay commands and observations by
        that much simulation time (rounded to world steps): a deterministic stand-in for a
        radio link, for testing that the mission tolerates one.

        ``faults`` (:mod:`asv_interface.fault_specs`, on top of ``[sim] faults``): while a vessel's
        radio is down (killed, or rebooting) its commands and our heartbeats are dropped
        and the mission sees its last state, ``link_healthy`` False, ageing; its autopilot
        runs on (override lapse, GCS failsafe) exactly as behind the MAVLink simulator."""
        self.cfg = cfg
        self.command_latency_s = command_latency_s
        self.telemetry_latency_s = telemetry_latency_s
        self._pending: list[tuple[float, list[AddressedCommand]]] = []
        self._observed: list[FleetState] = []
        self.world = build_world(cfg)
        self.dt_s = cfg.mission.dt_s
        self.gcs_sysid = cfg.gcs.sysid
        self.autopilots = [
            RoverAutopilot(self.world, i, sysid=v.sysid, startup_delay_s=startup_delay_s,
                           params=autopilot_params(cfg))
            for i, v in enumerate(cfg.vessels)
        ]
        self._status = [""] * len(cfg.vessels)
        self._arm_refused = [False] * len(cfg.vessels)
        # what the ground station knows of each gripper: closed once a grab is ACCEPTED (as
        # over MAVLink); the world's latch is the physical truth, which it cannot see
        self._gripper_closed = [False] * len(cfg.vessels)
        self._next_heartbeat_s = 0.0
        self.faults = fault_schedule(cfg, faults, reboot_silence_s)
        self._last_heard: list[VesselState | None] = [None] * len(cfg.vessels)
        self._boots_seen = [0] * len(cfg.vessels)
        self.commands_dropped = 0  # sent to a vessel whose radio was down
        self.closed = False
        self.commands_applied = 0

    @property
    def now_s(self) -> float:
        return self.world.time_s

    def observe(self) -> FleetState:
        now = self._observe_now()
        if self.telemetry_latency_s <= 0:
            return now
        self._observed.append(now)
        cutoff = now.time_s - self.telemetry_latency_s + 1e-9
        while len(self._observed) > 1 and self._observed[1].time_s <= cutoff:
            self._observed.pop(0)
        old = self._observed[0]
        # the mission's clock is now; what it sees is as old as the link makes it
        return FleetState(now.time_s, old.vessels, old.object)

    def _observe_now(self) -> FleetState:
        w = self.world
        t = w.time_s
        vessels = []
        for i, (v, ap) in enumerate(zip(self.cfg.vessels, self.autopilots, strict=True)):
            texts = ap.pop_status_texts()
            last = self._last_heard[i]
            if not ap.radio_up(t):  # nothing heard: the last state, ageing, link lost
                if last is None:
                    last = VesselState(index=i, name=v.name, time_s=t, pose_world=None)
                vessels.append(replace(last, link_healthy=False,
                                       telemetry_age_s=t - last.time_s))
                continue
            for _severity, text in texts:
                self._status[i] = text
            if ap.boot_count != self._boots_seen[i]:  # heard again after a reboot: as over
                self._boots_seen[i] = ap.boot_count  # MAVLink, the latch is forgotten (a
                self._gripper_closed[i] = False  # rebooted servo gripper is open)
                self._arm_refused[i] = False
            state = VesselState(
                index=i, name=v.name, time_s=t, pose_world=w.vessel_pose(i),
                velocity_world_mps=w.vessel_velocity(i),
                mode=ROVER_MODE_NAMES.get(ap.mode, str(ap.mode)), armed=ap.armed,
                latched=self._gripper_closed[i], link_healthy=True,
                link_rtt_s=self.command_latency_s + self.telemetry_latency_s,
                gripper_servo_closed=self._servo_closed(i), boot_count=ap.boot_count,
                ready_to_arm=not self._arm_refused[i], status_text=self._status[i])
            self._last_heard[i] = state
            vessels.append(state)
        obj = ObjectState(t, w.object_pose.copy(), w.object_velocity.copy(), source="world")
        return FleetState(t, tuple(vessels), obj)

    def _servo_closed(self, i: int) -> bool | None:
        """The gripper servo as SERVO_OUTPUT_RAW would show it (the same judgement)."""
        v = self.cfg.vessels[i]
        grip = self.autopilots[i].gripper_servo()
        if grip is None or not v.has_gripper or grip[0] != v.gripper_servo_channel:
            return None
        outputs = [0] * 16
        outputs[grip[0] - 1] = grip[1]
        return gripper_servo_closed(tuple(outputs), v.gripper_servo_channel,
                                    v.gripper_grab_pwm, v.gripper_release_pwm)

    def apply(self, commands: Sequence[AddressedCommand]) -> None:
        if self.command_latency_s > 0:
            self._pending.append((self.world.time_s + self.command_latency_s, list(commands)))
            return
        self._apply_now(commands)

    def _apply_now(self, commands: Sequence[AddressedCommand]) -> None:
        t = self.world.time_s
        for i, cmd in commands:
            ap = self.autopilots[i]
            v = self.cfg.vessels[i]
            if not ap.radio_up(t):
                self.commands_dropped += 1
                continue
            self.commands_applied += 1
            if isinstance(cmd, VelocityCommand):
                north, east = ned_from_enu(cmd.velocity_world_mps)
                ap.guided_velocity_ned(float(north), float(east), t)
            elif isinstance(cmd, HeadingSpeedCommand):
                # as Rover reads a velocity + yaw target: speed |vx|, direction sign(vx)
                ap.guided_velocity_ned(float(cmd.speed_mps), 0.0, t,
                                       yaw_ned_rad=yaw_ned_from_theta_enu(cmd.heading_world_rad))
            elif isinstance(cmd, ThrustCommand):
                z = manual_control_z_from_thrust(cmd.thrust_n, v.forward_thrust_limit_n,
                                                 v.reverse_thrust_limit_n, v.throttle_map)
                ap.manual_control(z, 0, self.gcs_sysid, t)
            elif isinstance(cmd, GripperCommand):
                # no gripper: it holds on by thrust alone (as over MAVLink); else the ACK
                # (0 = MAV_RESULT_ACCEPTED) closes or opens it as far as the GCS knows
                if not v.has_gripper or ap.command_gripper(cmd.grab, t)[0] == 0:
                    self._gripper_closed[i] = cmd.grab
            elif isinstance(cmd, ModeCommand):
                ap.command_set_mode(ROVER_MODE_NUMBERS[cmd.mode], t)
            elif isinstance(cmd, ArmCommand):
                result, _text = ap.command_arm(cmd.arm, False, t)
                self._arm_refused[i] = result != 0
            else:  # pragma: no cover - the Command union is closed
                raise TypeError(f"unknown command {cmd!r}")

    def advance(self, period_s: float) -> None:
        steps = max(1, int(round(period_s / self.dt_s)))
        for _ in range(steps):
            t = self.world.time_s
            while self._pending and self._pending[0][0] <= t + 1e-9:
                self._apply_now(self._pending.pop(0)[1])
            self.faults.step(t, self.world, self.autopilots)
            if t >= self._next_heartbeat_s:
                for ap in self.autopilots:
                    if ap.radio_up(t):
                        ap.gcs_heartbeat(self.gcs_sysid, t)
                self._next_heartbeat_s = t + 1.0
            for ap in self.autopilots:
                ap.tick(t)
            self.world.step(self.dt_s)

    def close(self) -> None:
        """Zero thrust and HOLD for every vessel (grippers stay as they are)."""
        if self.closed:
            return
        for _due, cmds in self._pending:  # what was already on the way still arrives
            self._apply_now(cmds)
        self._pending.clear()
        t = self.world.time_s
        for i, ap in enumerate(self.autopilots):
            if not ap.radio_up(t):
                continue  # unreachable: its own failsafe and override lapse act
            ap.manual_control(0, 0, self.gcs_sysid, t)
            ap.command_set_mode(ROVER_MODE_NUMBERS["HOLD"], t)
            self.world.set_thrust(i, 0.0)
        self.closed = True

    def read_safety_params(self, names: Sequence[str]) -> dict[str, dict[str, float | None]]:
        """Each vessel's parameters ``names`` as its autopilot has them (the pre-flight
        check, :mod:`gcs.preflight`); None for one it lacks or a vessel out of reach."""
        t = self.world.time_s
        return {v.name: {n: (ap.params.get(n) if ap.radio_up(t) else None) for n in names}
                for v, ap in zip(self.cfg.vessels, self.autopilots, strict=True)}

    def vessel_thrusts_n(self) -> np.ndarray:
        return np.array([self.world.vessel_thrust(i) for i in range(self.world.vessel_count)])

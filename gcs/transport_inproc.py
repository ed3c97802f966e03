"""In-process transport: the mission drives the simulator's own autopilot model directly.

No sockets: the fleet is a :class:`vehicle_sim.fleet.SimulatedFleet` (one
:class:`~vehicle_sim.world.World`, one :class:`~vehicle_sim.autopilot.RoverAutopilot` per
vessel), the same objects the MAVLink simulator serves, so guided timeouts, the throttle
dead zone and slew, mode and arming rules behave exactly as they do over MAVLink. Commands
go through the same codec as over MAVLink (:mod:`gcs.command_codec`) and reach the
autopilot through the same handlers the simulator's MAVLink server calls
(:mod:`vehicle_sim.vehicle_commands`). They take effect at once (their acknowledgements
are immediate) and time is simulation time, advanced deterministically by :meth:`advance`.

A vessel's link is healthy while its newest telemetry is at most ``gcs.link_timeout_s``
of mission time old (the MAVLink transport's rule): a radio that is down (a ``kill:``
fault, a reboot) or ``telemetry_latency_s`` ages it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from asv_interface.config import MissionConfig
from asv_interface.mavlink_vocab import ROVER_MODE_NAMES, ROVER_MODE_NUMBERS
from gcs.command_codec import (
    LatchWithoutGripper,
    RejectCommand,
    RunCommandLong,
    SendHeadingSpeed,
    SendThrottle,
    SendVelocity,
    command_outcome,
    encode,
)
from gcs.telemetry import gripper_servo_closed
from gcs.vessel import AddressedCommand, FleetState, ObjectState, VesselState
from vehicle_sim.autopilot import RoverAutopilot
from vehicle_sim.faults import FaultSchedule, FaultSpec
from vehicle_sim.fleet import SimulatedFleet
from vehicle_sim.vehicle_commands import (
    MAV_FRAME_LOCAL_NED,
    autopilot_command,
    setpoint_local_ned,
)
from vehicle_sim.world import World


class InProcessTransport:
    """FleetTransport over an in-memory world (deterministic, as fast as the CPU allows)."""

    def __init__(self, cfg: MissionConfig, *, startup_delay_s: float = 0.0,
                 command_latency_s: float = 0.0, telemetry_latency_s: float = 0.0,
                 faults: Sequence[str | FaultSpec] = (),
                 reboot_silence_s: float | None = None) -> None:
        """``command_latency_s`` / ``telemetry_latency_s`` delay commands and observations by
        that much simulation time (rounded to world steps): a deterministic stand-in for a
        radio link, for testing that the mission tolerates one.

        ``faults`` (:mod:`vehicle_sim.faults`, on top of ``[sim] faults``): while a vessel's
        radio is down (killed, or rebooting) its commands and our heartbeats are dropped
        and the mission sees its last state, ageing (``link_healthy`` False once older than
        ``gcs.link_timeout_s``); its autopilot runs on (override lapse, GCS failsafe)
        exactly as behind the MAVLink simulator."""
        self.cfg = cfg
        self.command_latency_s = command_latency_s
        self.telemetry_latency_s = telemetry_latency_s
        self._pending: list[tuple[float, list[AddressedCommand]]] = []
        self._observed: list[FleetState] = []
        self.fleet = SimulatedFleet(cfg, startup_delay_s=startup_delay_s, faults=faults,
                                    reboot_silence_s=reboot_silence_s)
        self.dt_s = cfg.mission.dt_s
        self.gcs_sysid = cfg.gcs.sysid
        n = len(cfg.vessels)
        self._status = [""] * n
        self._ready_to_arm = [True] * n
        # what the ground station knows of each gripper: closed once a grab is ACCEPTED (as
        # over MAVLink); the world's latch is the physical truth, which it cannot see
        self._gripper_closed = [False] * n
        self._next_heartbeat_s = 0.0
        self._last_heard: list[VesselState | None] = [None] * n
        self._boots_seen = [0] * n
        self.commands_dropped = 0  # sent to a vessel whose radio was down
        self.closed = False
        self.commands_applied = 0

    @property
    def world(self) -> World:
        return self.fleet.world

    @property
    def autopilots(self) -> list[RoverAutopilot]:
        return self.fleet.autopilots

    @property
    def faults(self) -> FaultSchedule:
        return self.fleet.faults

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
        return FleetState(now.time_s, tuple(self._aged(v, now.time_s) for v in old.vessels),
                          old.object)

    def _aged(self, v: VesselState, t: float) -> VesselState:
        """``v`` seen at mission time ``t``: its age, and the link lost once too old."""
        age = max(0.0, t - v.time_s)
        return replace(v, telemetry_age_s=age,
                       link_healthy=v.pose_world is not None
                       and age <= self.cfg.gcs.link_timeout_s)

    def _observe_now(self) -> FleetState:
        w = self.world
        t = w.time_s
        vessels = []
        for i, (v, ap) in enumerate(zip(self.cfg.vessels, self.autopilots, strict=True)):
            texts = ap.pop_status_texts()
            last = self._last_heard[i]
            if not ap.radio_up(t):  # nothing heard: the last state, ageing
                if last is None:
                    last = VesselState(index=i, name=v.name, time_s=t, pose_world=None,
                                       link_healthy=False)
                vessels.append(self._aged(last, t))
                continue
            for _severity, text in texts:
                self._status[i] = text
            if ap.boot_count != self._boots_seen[i]:  # heard again after a reboot: as over
                self._boots_seen[i] = ap.boot_count  # MAVLink, the latch is forgotten (a
                self._gripper_closed[i] = False  # rebooted servo gripper is open)
                self._ready_to_arm[i] = True
            state = VesselState(
                index=i, name=v.name, time_s=t, pose_world=w.vessel_pose(i),
                velocity_world_mps=w.vessel_velocity(i),
                mode=ROVER_MODE_NAMES.get(ap.mode, str(ap.mode)), armed=ap.armed,
                latched=self._gripper_closed[i], link_healthy=True,
                link_rtt_s=self.command_latency_s + self.telemetry_latency_s,
                gripper_servo_closed=self._servo_closed(i), boot_count=ap.boot_count,
                ready_to_arm=self._ready_to_arm[i] or ap.armed, status_text=self._status[i])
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
        """Each command through :func:`gcs.command_codec.encode`, its wire action handed to
        the autopilot as the simulator's MAVLink server would (:meth:`_execute`)."""
        t = self.world.time_s
        for i, cmd in commands:
            if not self.autopilots[i].radio_up(t):
                self.commands_dropped += 1
                continue
            self.commands_applied += 1
            action = encode(cmd, self.cfg.vessels[i])
            if action is not None:
                self._execute[type(action)](self, i, action, t)

    # --- wire actions (gcs.command_codec) on the simulated autopilot ---------------------------
    def _send_velocity(self, i: int, a: SendVelocity, t: float) -> None:
        setpoint_local_ned(self.autopilots[i], MAV_FRAME_LOCAL_NED, a.type_mask, a.north_mps,
                           a.east_mps, 0.0, 0.0, t)

    def _send_heading_speed(self, i: int, a: SendHeadingSpeed, t: float) -> None:
        setpoint_local_ned(self.autopilots[i], MAV_FRAME_LOCAL_NED, a.type_mask, a.speed_mps,
                           0.0, a.yaw_ned_rad, 0.0, t)

    def _send_throttle(self, i: int, a: SendThrottle, t: float) -> None:
        self.autopilots[i].manual_control(a.z, 0, self.gcs_sysid, t)

    def _run_command_long(self, i: int, a: RunCommandLong, t: float) -> None:
        ap = self.autopilots[i]
        result = autopilot_command(ap, a.command, list(a.params), t)
        said = ap.pop_status_texts()  # what came with the ACK, before any note of ours
        for _severity, text in said:
            self._status[i] = text
        outcome = command_outcome(a, result, said[-1][1] if said else "")
        if outcome.ready_to_arm is not None:
            self._ready_to_arm[i] = outcome.ready_to_arm
        if outcome.latched is not None:
            self._gripper_closed[i] = outcome.latched
        if outcome.note is not None:
            self._status[i] = outcome.note

    def _latch_without_gripper(self, i: int, a: LatchWithoutGripper, t: float) -> None:
        self._gripper_closed[i] = a.grab  # no gripper: it holds on by thrust alone

    def _reject(self, i: int, a: RejectCommand, t: float) -> None:
        self._status[i] = a.reason

    _execute: dict[type, Callable[[InProcessTransport, int, Any, float], None]] = {
        SendVelocity: _send_velocity,
        SendHeadingSpeed: _send_heading_speed,
        SendThrottle: _send_throttle,
        RunCommandLong: _run_command_long,
        LatchWithoutGripper: _latch_without_gripper,
        RejectCommand: _reject,
    }

    def advance(self, period_s: float) -> None:
        steps = max(1, int(round(period_s / self.dt_s)))
        for _ in range(steps):
            t = self.world.time_s
            while self._pending and self._pending[0][0] <= t + 1e-9:
                self._apply_now(self._pending.pop(0)[1])
            self.fleet.step(self._heartbeats)

    def _heartbeats(self, t: float) -> None:
        """Our heartbeat at 1 Hz to every vessel whose radio is up (the GCS failsafe)."""
        if t >= self._next_heartbeat_s:
            for ap in self.autopilots:
                if ap.radio_up(t):
                    ap.gcs_heartbeat(self.gcs_sysid, t)
            self._next_heartbeat_s = t + 1.0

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

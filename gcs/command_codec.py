"""One translation of the mission's commands into what goes to an autopilot, for both transports.

The mission speaks :data:`gcs.vessel.Command` (paper frame, SI units). An autopilot speaks
MAVLink. :func:`encode` turns one command for one vessel into a small typed *wire action*:

========================  ====================================================================
command                   wire action
========================  ====================================================================
VelocityCommand           :class:`SendVelocity`: SET_POSITION_TARGET_LOCAL_NED velocity only
                          (NED, within the vessel's max speed); nothing if not finite
HeadingSpeedCommand       :class:`SendHeadingSpeed`: SET_POSITION_TARGET_LOCAL_NED velocity +
                          yaw (vx = signed speed, vy = 0); nothing if the heading is not finite
ThrustCommand             :class:`SendThrottle`: MANUAL_CONTROL z through the throttle map
ModeCommand               :class:`RunCommandLong` MAV_CMD_DO_SET_MODE; an unknown mode name:
                          :class:`RejectCommand`
ArmCommand                :class:`RunCommandLong` MAV_CMD_COMPONENT_ARM_DISARM
GripperCommand            :class:`RunCommandLong` MAV_CMD_DO_GRIPPER, or with
                          ``has_gripper = false``: :class:`LatchWithoutGripper` (the boat
                          holds on by thrust alone; nothing is sent)
========================  ====================================================================

Each transport executes the actions its own way: :mod:`gcs.transport_mavlink` encodes and
sends them, :mod:`gcs.transport_inproc` hands the same fields to the simulated autopilot
(:mod:`vehicle_sim.vehicle_commands`, which the MAVLink simulator uses too). What an
acknowledged command's result means to the ground station (the latch belief, ready to arm,
the refusal shown as status text) is :func:`command_outcome`, also shared.
"""

from __future__ import annotations

import contextlib
import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from asv_interface.config import VesselConfig
from asv_interface.frames import ned_from_enu, yaw_ned_from_theta_enu
from gcs.commands import (
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_GRIPPER,
    MAV_CMD_DO_SET_MODE,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_RESULT_ACCEPTED,
    TYPE_MASK_VELOCITY_ONLY,
    TYPE_MASK_VELOCITY_YAW,
    bounded_velocity,
)
from gcs.telemetry import rover_mode_number
from gcs.throttle import manual_control_z_from_thrust, manual_control_z_from_thrusts
from gcs.vessel import (
    ArmCommand,
    GripperCommand,
    HeadingSpeedCommand,
    ModeCommand,
    ThrustCommand,
    VelocityCommand,
)

AckedCommand = ModeCommand | ArmCommand | GripperCommand


# --- wire actions ---------------------------------------------------------------------------
@dataclass(frozen=True)
class SendVelocity:
    """GUIDED velocity target, NED (m/s): SET_POSITION_TARGET_LOCAL_NED, type_mask 3527."""

    north_mps: float
    east_mps: float
    type_mask: int = TYPE_MASK_VELOCITY_ONLY


@dataclass(frozen=True)
class SendHeadingSpeed:
    """GUIDED heading + signed speed: SET_POSITION_TARGET_LOCAL_NED, type_mask 2503, with
    vx = ``speed_mps`` (< 0 astern), vy = 0 and yaw = ``yaw_ned_rad``."""

    yaw_ned_rad: float
    speed_mps: float
    type_mask: int = TYPE_MASK_VELOCITY_YAW


@dataclass(frozen=True)
class SendThrottle:
    """MANUAL_CONTROL: z throttle (-1000..1000), steering neutral."""

    z: int


@dataclass(frozen=True)
class RunCommandLong:
    """An acknowledged COMMAND_LONG (``params`` 1..n) on behalf of ``request``."""

    request: AckedCommand
    command: int
    params: tuple[float, ...]

    @property
    def what(self) -> str:
        """The request in words, for refusals: "mode change", "arm", "release", ..."""
        r = self.request
        if isinstance(r, ModeCommand):
            return "mode change"
        if isinstance(r, ArmCommand):
            return "arm" if r.arm else "disarm"
        return "grab" if r.grab else "release"


@dataclass(frozen=True)
class LatchWithoutGripper:
    """A vessel without a gripper "grabs" by holding on with thrust: nothing to send, the
    ground station's latch belief becomes ``grab`` at once."""

    grab: bool


@dataclass(frozen=True)
class RejectCommand:
    """Nothing can be sent for this command; ``reason`` becomes the vessel's status text."""

    reason: str


WireAction = (SendVelocity | SendHeadingSpeed | SendThrottle | RunCommandLong
              | LatchWithoutGripper | RejectCommand)


# --- command -> wire action -----------------------------------------------------------------
@functools.singledispatch
def encode(cmd: Any, vcfg: VesselConfig) -> WireAction | None:
    """The wire action for ``cmd`` to the vessel ``vcfg``; None: nothing to send (a
    non-finite setpoint: a zero vector would make Rover steer north).

    >>> from asv_interface.config import load_config
    >>> v = load_config("configs/paper.toml").vessels[0]
    >>> encode(VelocityCommand(np.array([1.0, 0.0])), v)  # east = NED (0, 1)
    SendVelocity(north_mps=0.0, east_mps=1.0, type_mask=3527)
    >>> encode(ModeCommand("HOLD"), v)
    RunCommandLong(request=ModeCommand(mode='HOLD'), command=176, params=(1.0, 4.0))
    """
    raise TypeError(f"unknown command {cmd!r}")


@encode.register
def _velocity(cmd: VelocityCommand, vcfg: VesselConfig) -> SendVelocity | None:
    v = np.zeros(2)
    with contextlib.suppress(TypeError, ValueError):
        v = np.asarray(cmd.velocity_world_mps, dtype=float).reshape(-1)[:2]
    ned = ned_from_enu(v) if v.shape == (2,) else np.zeros(2)
    vn, ve = float(ned[0]), float(ned[1])
    if not (math.isfinite(vn) and math.isfinite(ve)):
        return None
    vn, ve = bounded_velocity(vn, ve, vcfg.max_speed_mps)
    return SendVelocity(vn, ve)


@encode.register
def _heading_speed(cmd: HeadingSpeedCommand, vcfg: VesselConfig) -> SendHeadingSpeed | None:
    try:
        heading, speed = float(cmd.heading_world_rad), float(cmd.speed_mps)
    except (TypeError, ValueError):
        return None
    if not math.isfinite(heading):
        return None
    yaw = yaw_ned_from_theta_enu(heading)
    speed = speed if math.isfinite(speed) else 0.0
    limit = vcfg.max_speed_mps
    return SendHeadingSpeed(math.remainder(yaw, 2.0 * math.pi),
                            max(-limit, min(limit, speed)))


@encode.register
def _thrust(cmd: ThrustCommand, vcfg: VesselConfig) -> SendThrottle:
    z = manual_control_z_from_thrust(bounded_thrust(cmd.thrust_n, vcfg),
                                     vcfg.forward_thrust_limit_n, vcfg.reverse_thrust_limit_n,
                                     vcfg.throttle_map)
    return SendThrottle(int(z))


@encode.register
def _mode(cmd: ModeCommand, vcfg: VesselConfig) -> RunCommandLong | RejectCommand:
    try:
        number = rover_mode_number(cmd.mode)
    except (ValueError, AttributeError) as exc:  # not a Rover mode name: nothing to send
        return RejectCommand(str(exc))
    return RunCommandLong(cmd, MAV_CMD_DO_SET_MODE,
                          (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(number)))


@encode.register
def _arm(cmd: ArmCommand, vcfg: VesselConfig) -> RunCommandLong:
    return RunCommandLong(cmd, MAV_CMD_COMPONENT_ARM_DISARM, (1.0 if cmd.arm else 0.0, 0.0))


@encode.register
def _gripper(cmd: GripperCommand, vcfg: VesselConfig) -> RunCommandLong | LatchWithoutGripper:
    if not vcfg.has_gripper:
        return LatchWithoutGripper(bool(cmd.grab))
    return RunCommandLong(cmd, MAV_CMD_DO_GRIPPER, (1.0, 1.0 if cmd.grab else 0.0))


def bounded_thrust(thrust_n: Any, vcfg: VesselConfig) -> float:
    """A thrust command inside the vessel's limits; non-finite -> 0 N.

    >>> from asv_interface.config import load_config
    >>> v = load_config("configs/paper.toml").vessels[0]
    >>> bounded_thrust(float("nan"), v), bounded_thrust(1e9, v) == v.forward_thrust_limit_n
    (0.0, True)
    """
    try:
        t = float(thrust_n)
    except (TypeError, ValueError):
        return 0.0
    if not math.isfinite(t):
        return 0.0
    return max(-vcfg.reverse_thrust_limit_n, min(vcfg.forward_thrust_limit_n, t))


class FleetCodec:
    """:func:`encode` of a whole tick's ThrustCommands or VelocityCommands in one numpy pass
    (issue 12): the same values, bit for bit, for a fleet's vessel configs (``vcfgs[i]`` is
    vessel ``i``'s).

    >>> from asv_interface.config import load_config
    >>> vs = load_config("configs/paper.toml").vessels
    >>> fc = FleetCodec(vs)
    >>> z = fc.thrust_z(np.array([0, 1]), [vs[0].forward_thrust_limit_n / 2, float("nan")])
    >>> z.tolist() == [encode(ThrustCommand(vs[0].forward_thrust_limit_n / 2), vs[0]).z, 0]
    True
    >>> keep, vn, ve = fc.velocity_ned(np.array([0, 1]), np.array([[1.0, 0.0], [np.inf, 0]]))
    >>> keep.tolist(), float(vn[0]), float(ve[0])  # east = NED (0, 1); not finite: nothing
    ([True, False], 0.0, 1.0)
    """

    def __init__(self, vcfgs: Any) -> None:
        self.vcfgs = tuple(vcfgs)
        vs = self.vcfgs
        self._linear = np.array([v.throttle_map.kind != "curve" for v in vs], dtype=bool)
        self._forward = np.array([float(v.forward_thrust_limit_n) for v in vs])
        self._reverse = np.array([float(v.reverse_thrust_limit_n) for v in vs])
        self._deadzone = np.array([v.throttle_map.deadzone_us for v in vs], dtype=float)
        limits = [max(0.0, float(v.max_speed_mps)) if math.isfinite(v.max_speed_mps) else 0.0
                  for v in vs]
        # below this squared speed bounded_velocity leaves a velocity as it is: math.hypot
        # is within an ulp, the margin is ~1e9 ulps
        self._unbounded_sq = np.array(limits) ** 2 * (1.0 - 1e-9)

    def thrust_z(self, index: np.ndarray, thrust_n: list[Any]) -> np.ndarray:
        """``encode(ThrustCommand(thrust_n[k]), vcfgs[index[k]]).z`` for every k."""
        t = np.array([x if type(x) is float else _float_or_nan(x) for x in thrust_n],
                     dtype=float)
        t[~np.isfinite(t)] = 0.0
        fwd, rev = self._forward[index], self._reverse[index]
        t = np.maximum(-rev, np.minimum(fwd, t))  # bounded_thrust
        z = manual_control_z_from_thrusts(t, fwd, rev, self._deadzone[index])
        for k in np.flatnonzero(~self._linear[index]).tolist():  # a throttle curve
            v = self.vcfgs[int(index[k])]
            z[k] = manual_control_z_from_thrust(float(t[k]), v.forward_thrust_limit_n,
                                                v.reverse_thrust_limit_n, v.throttle_map)
        return z

    def velocity_ned(self, index: np.ndarray, velocity_enu: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For ``VelocityCommand(velocity_enu[k])`` to vessel ``index[k]`` (rows of float
        ENU vectors): whether :func:`encode` gives a :class:`SendVelocity` (finite), and its
        north and east components for every k (meaningful where kept)."""
        ned = ned_from_enu(np.asarray(velocity_enu, dtype=float).T)
        vn, ve = ned[0], ned[1]
        keep = np.isfinite(vn) & np.isfinite(ve)
        with np.errstate(over="ignore", invalid="ignore"):
            slow = (vn * vn + ve * ve) < self._unbounded_sq[index]
        for k in np.flatnonzero(keep & ~slow).tolist():  # at or over the speed limit
            vn[k], ve[k] = bounded_velocity(float(vn[k]), float(ve[k]),
                                            self.vcfgs[int(index[k])].max_speed_mps)
        return keep, vn, ve

    def heading_speed(self, index: np.ndarray, cmds: list[HeadingSpeedCommand]
                      ) -> list[SendHeadingSpeed | None]:
        """``encode(cmds[k], vcfgs[index[k]])`` for every k (the scalar function itself:
        without the dispatch, the frame is what a batch saves here)."""
        vs = self.vcfgs
        return [_heading_speed(c, vs[i]) for c, i in zip(cmds, index.tolist(), strict=True)]


def _float_or_nan(x: Any) -> float:
    """``float(x)``, NaN if it is not a number (:func:`bounded_thrust` makes that 0 N)."""
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


# --- acknowledgement -> what the ground station now believes ----------------------------------
@dataclass(frozen=True)
class CommandOutcome:
    """What an acknowledged command's result changes on the ground station's side."""

    accepted: bool
    latched: bool | None = None  # the gripper belief after an ACCEPTED grab / release
    ready_to_arm: bool | None = None  # after an arm request was answered
    note: str | None = None  # a refusal, shown as the vessel's status text
    confirm: bool = False  # mode or armed changed: ask for a heartbeat to see it now


def command_outcome(action: RunCommandLong, result: int | None, status_text: str = "",
                    attempts: int = 1) -> CommandOutcome:
    """The outcome of ``action`` answered with MAV_RESULT ``result`` (None: no answer after
    ``attempts`` tries) and the autopilot's ``status_text`` sent with it.

    >>> arm = encode(ArmCommand(True), None)
    >>> o = command_outcome(arm, 4, "Arm: Gyros/Accels inconsistent")
    >>> o.accepted, o.ready_to_arm, o.note
    (False, False, 'Arm: Gyros/Accels inconsistent')
    >>> command_outcome(arm, None, attempts=2).note
    'arm: no response after 2 tries'
    """
    accepted = result == MAV_RESULT_ACCEPTED
    req = action.request
    if accepted:
        return CommandOutcome(
            True,
            latched=req.grab if isinstance(req, GripperCommand) else None,
            ready_to_arm=True if isinstance(req, ArmCommand) and req.arm else None,
            confirm=not isinstance(req, GripperCommand))
    ready = False if isinstance(req, ArmCommand) and req.arm and result is not None else None
    return CommandOutcome(False, ready_to_arm=ready,
                          note=status_text or refusal(action.what, result, attempts))


def refusal(what: str, result: int | None, attempts: int) -> str:
    """A refusal without the autopilot's own words.

    >>> refusal("mode change", 4, 1), refusal("grab", None, 3)
    ('mode change refused (result 4)', 'grab: no response after 3 tries')
    """
    if result is None:
        return f"{what}: no response after {attempts} tries"
    return f"{what} refused (result {result})"


__all__ = [
    "CommandOutcome",
    "FleetCodec",
    "LatchWithoutGripper",
    "RejectCommand",
    "RunCommandLong",
    "SendHeadingSpeed",
    "SendThrottle",
    "SendVelocity",
    "WireAction",
    "bounded_thrust",
    "command_outcome",
    "encode",
    "refusal",
]

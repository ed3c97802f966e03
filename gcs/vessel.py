"""The one interface the mission uses to see and command vessels.

The mission reads a :class:`FleetState` and returns a list of ``(vessel_index, command)``
pairs. A *transport* turns those into actions: :mod:`gcs.transport_inproc` on the
simulated world directly, :mod:`gcs.transport_mavlink` over MAVLink links. Everything in
these types is in the paper frame (local ENU, NOTES P1): conversion to NED / WGS84 is the
job of :mod:`asv_interface.frames`, called by the MAVLink transport only.

Requests that an autopilot acknowledges (latch, mode, arm) are fire-and-forget here: their
outcome shows up in later states (``latched``, ``mode``, ``armed``, ``status_text``), so the
mission logic is the same whether a command takes one tick in-process or a round trip
over a radio.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

# Rover mode names the mission uses (ArduPilot custom_mode numbers live in the transports).
MODE_MANUAL = "MANUAL"
MODE_GUIDED = "GUIDED"
MODE_HOLD = "HOLD"


@dataclass(frozen=True)
class VesselState:
    """What the ground station knows of one vessel at ``time_s``."""

    index: int
    name: str
    time_s: float
    pose_world: np.ndarray | None  # [x_m east, y_m north, theta_rad CCW from east]; None: unknown
    velocity_world_mps: np.ndarray = field(default_factory=lambda: np.zeros(2))
    mode: str = "UNKNOWN"
    armed: bool = False
    latched: bool = False
    link_healthy: bool = True
    ready_to_arm: bool = True
    status_text: str = ""  # the autopilot's latest STATUSTEXT (e.g. why arming is refused)
    telemetry_age_s: float = 0.0  # mission time since the last message from this vessel
    # reboots the transport has seen (its clock went back, or it came back after silence
    # with a new boot): a rebooted autopilot is MANUAL, disarmed, its gripper released
    boot_count: int = 0
    # the link's round trip (mission s) as the transport measured it (command -> ACK); 0:
    # unknown or none. The mission predicts the object over it (a Smith predictor)
    link_rtt_s: float = 0.0
    # the gripper servo's output as telemetry shows it: True at GRIP_GRAB, False at
    # GRIP_RELEASE (e.g. after a reboot), None unknown / not checked
    gripper_servo_closed: bool | None = None


_new_object = object.__new__
_set_attribute = object.__setattr__


def make_vessel_state(index: int, name: str, time_s: float, pose_world: np.ndarray | None,
                      velocity_world_mps: np.ndarray, mode: str, armed: bool, latched: bool,
                      link_healthy: bool, ready_to_arm: bool, status_text: str,
                      telemetry_age_s: float, boot_count: int, link_rtt_s: float,
                      gripper_servo_closed: bool | None) -> VesselState:
    """``VesselState(...)`` with every field given (in field order), without the frozen
    dataclass's ``__init__`` (one ``object.__setattr__`` per field, ~5 us; this ~1 us: the
    fleet transport builds one per vessel per tick). The same object: equal, the same
    ``__dict__`` in the same order, as frozen (tests/test_vessel_state_fast.py).

    >>> vel = np.zeros(2)
    >>> v = make_vessel_state(0, "a", 1.0, None, vel, "HOLD", False, False, True, True, "",
    ...                       0.0, 0, 0.0, None)
    >>> v == VesselState(0, "a", 1.0, None, vel, mode="HOLD")
    True
    """
    state = _new_object(VesselState)
    _set_attribute(state, "__dict__", {
        "index": index, "name": name, "time_s": time_s, "pose_world": pose_world,
        "velocity_world_mps": velocity_world_mps, "mode": mode, "armed": armed,
        "latched": latched, "link_healthy": link_healthy, "ready_to_arm": ready_to_arm,
        "status_text": status_text, "telemetry_age_s": telemetry_age_s,
        "boot_count": boot_count, "link_rtt_s": link_rtt_s,
        "gripper_servo_closed": gripper_servo_closed})
    return state


@dataclass(frozen=True)
class ObjectState:
    """The object's pose: from its tracker, the world, or fused from latched vessels."""

    time_s: float
    pose_world: np.ndarray  # [x_m, y_m, theta_rad]
    velocity_world: np.ndarray  # [xdot_mps, ydot_mps, thetadot_radps]
    source: str = "tracker"


@dataclass(frozen=True)
class FleetState:
    time_s: float
    vessels: tuple[VesselState, ...]
    object: ObjectState | None


# --- commands -----------------------------------------------------------------------------
@dataclass(frozen=True)
class VelocityCommand:
    """GUIDED velocity setpoint in the paper frame (m/s, east/north)."""

    velocity_world_mps: np.ndarray


@dataclass(frozen=True)
class HeadingSpeedCommand:
    """GUIDED heading + signed speed (paper frame heading, rad CCW from east; m/s, < 0 astern).

    Holding a free boat is ``speed_mps = 0`` with the heading it has: ArduPilot then brakes and
    keeps that heading. A zero *velocity vector* would instead make it steer toward north
    (atan2(0, 0) = 0), so the mission never sends one to a free boat. Over MAVLink this is
    SET_POSITION_TARGET_LOCAL_NED with velocity + yaw (type_mask 2503), vx = speed, vy = 0:
    Rover takes the speed's direction from the sign of vx.
    """

    heading_world_rad: float
    speed_mps: float


@dataclass(frozen=True)
class ThrustCommand:
    """Thrust along the vessel's heading (N; < 0 reverse). MAVLink: MANUAL throttle."""

    thrust_n: float


@dataclass(frozen=True)
class GripperCommand:
    """Latch onto (grab=True) or release the hull."""

    grab: bool


@dataclass(frozen=True)
class ModeCommand:
    mode: str


@dataclass(frozen=True)
class ArmCommand:
    arm: bool


Command = (VelocityCommand | HeadingSpeedCommand | ThrustCommand | GripperCommand | ModeCommand
           | ArmCommand)
AddressedCommand = tuple[int, Command]


@runtime_checkable
class FleetTransport(Protocol):
    """How the mission runner reaches the vessels: observe, apply, advance, close."""

    def observe(self) -> FleetState:
        """The latest state of every vessel and of the object."""
        ...

    def apply(self, commands: Sequence[AddressedCommand]) -> None:
        """Send commands (ack-able ones are requests; their outcome shows in later states)."""
        ...

    def advance(self, period_s: float) -> None:
        """Let ``period_s`` of mission time pass (step the world, or wait on the clock)."""
        ...

    def close(self) -> None:
        """Leave every vessel safe (zero thrust, HOLD) and release resources."""
        ...

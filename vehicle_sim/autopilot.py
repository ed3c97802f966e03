"""An ArduPilot-Rover-4.5-like autopilot for one simulated boat (FRAME_CLASS=2).

No sockets and no clocks: every method takes the simulation time ``now_s`` (seconds, the
world's clock). The MAVLink server (:mod:`vehicle_sim.mavlink_server`) and the in-process
GCS transport both drive this class, so a boat behaves the same with or without MAVLink.

Call :meth:`RoverAutopilot.tick` once per world step, *before* ``world.step``; it runs the
timers (GUIDED target timeout, RC override lapse, GCS failsafe), the throttle dead zone
and slew limit, and pushes the actuation into the :class:`~vehicle_sim.world.World`.

Behaviour follows the measured SITL facts (docs/simulator.md lists them):

Start-up (``D`` = ``startup_delay_s``, times after construction):
  * ``t < min(1 s, D/4)``: mode INITIALISING (16), system_status BOOT; mode changes refused.
  * ``t >= D/4``: "GPS fix": the EKF origin is set to where the boat is (its own origin,
    the reason two boats side by side both read LOCAL_POSITION_NED ~ (0, 0)), positions
    are valid, GUIDED may be entered (before this: "Flight mode change failed").
  * ``t < D``: arming refused ("PreArm: EKF3 waiting for GPS config data" before the fix,
    "Arm: Gyros/Accels inconsistent" after), unless forced (param2 21196); GUIDED
    setpoints are ignored (the real estimator is not yet using GPS), the boat does not move.
  * ``t >= D``: arming accepted, GUIDED drives.
  (Real SITL: ~1-2 s INITIALISING, ~10 s fix, ~23 s arming, ~42 s GUIDED; ``D`` compresses
  that sequence.)

Actuation pushed to the world each tick (NOTES P2/P3 semantics live in the world):
  * disarmed or HOLD: a free boat gets speed 0 / rudder 0, a latched one thrust 0;
  * GUIDED, free: velocity-only targets -> ``world.set_velocity_setpoint`` (eq. 2);
    heading+speed / turn-rate+speed targets -> a rudder law of the same form as eq. (2)
    through ``world.set_speed_rudder``; no target (or timed out) -> stop;
  * GUIDED, latched: thrust 0;
  * MANUAL, free: ``set_speed_rudder(throttle * max_speed, -steering * max_rudder)``
    (steering > 0 = right stick = clockwise, i.e. negative ENU rudder);
  * MANUAL, latched: ``set_thrust(thrust_from_fraction(throttle, SIM_THR_FWD_N, SIM_THR_REV_N))``.

A free vessel of the realistic model (``VesselSpec.model == "ardupilot"``) instead gets servo
outputs through ``world.set_actuators``, computed as ArduPilot Rover 4.5 does at
SCHED_LOOP_RATE (:mod:`vehicle_sim.rover_control`, parameters ATC_* / CRUISE_* / LOIT_* in
:attr:`RoverAutopilot.params`):
  * GUIDED velocity target (3527): heading atan2(v_e, v_n), speed |v|; so (0, 0) steers to
    north while braking; velocity + yaw (2503): that heading, speed |v| (0 brakes);
    velocity + yaw rate (1479): the steering-rate controller; all through the speed
    controller (accel limit, cruise feed-forward, brake, stop below ATC_STOP_SPEED);
  * no target (entering GUIDED, or 3 s after the last one): boat loiter around the stopping
    point (within LOIT_RADIUS: brake; outside: drive back); before start-up completes: stop;
  * HOLD / disarmed: throttle 0, rudder centred: the hull coasts;
  * MANUAL: RC3 (dead zone, slew) and RC1 straight to the servos (steering reversed when
    the throttle is astern, as AP_MotorsUGV does without speed scaling).
Servo outputs are whole microseconds, and the hull sees exactly what SERVO_OUTPUT_RAW shows.
The gripper follows ``VesselSpec.gripper``: "sensing" FAILs a grab out of reach, "servo"
ACKs it anyway (the autopilot does not know whether anything is held).
"""

from __future__ import annotations

from vehicle_sim.autopilot_actuation import Actuation
from vehicle_sim.autopilot_commands import CommandHandling
from vehicle_sim.autopilot_core import GuidedTarget
from vehicle_sim.autopilot_params import ParamStore, known_param_names
from vehicle_sim.rover_constants import (
    ARM_FORCE_MAGIC,
    GRIPPER_SERVO_CHANNEL,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    MODE_GUIDED,
    MODE_HOLD,
    MODE_INITIALISING,
    MODE_MANUAL,
    MODE_NAMES,
)


class RoverAutopilot(CommandHandling, Actuation):
    """One simulated ArduPilot Rover boat on vessel ``index`` of ``world``.

    Attributes: ``mode`` (custom_mode), ``armed``, ``params`` (:class:`ParamStore`),
    ``sysid`` (the MAVLink system id fixed at boot), ``counters`` (events for tests/logs).
    State, boot, radio and timers: :class:`~vehicle_sim.autopilot_core.AutopilotCore`;
    inputs and commands: :class:`~vehicle_sim.autopilot_commands.CommandHandling`;
    outputs: :class:`~vehicle_sim.autopilot_actuation.Actuation`.
    """


__all__ = [
    "ARM_FORCE_MAGIC",
    "GRIPPER_SERVO_CHANNEL",
    "MAV_RESULT_ACCEPTED",
    "MAV_RESULT_DENIED",
    "MAV_RESULT_FAILED",
    "MAV_RESULT_TEMPORARILY_REJECTED",
    "MAV_RESULT_UNSUPPORTED",
    "MODE_GUIDED",
    "MODE_HOLD",
    "MODE_INITIALISING",
    "MODE_MANUAL",
    "MODE_NAMES",
    "GuidedTarget",
    "ParamStore",
    "RoverAutopilot",
    "known_param_names",
]

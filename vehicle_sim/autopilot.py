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

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from asv_interface.frames import enu_from_ned, theta_enu_from_yaw_ned
from asv_interface.mavlink_vocab import (  # the MAVLink enums used here, from pymavlink
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_FAILED,
    MAV_RESULT_UNSUPPORTED,
    MAV_SEVERITY_CRITICAL,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    MAV_STATE_ACTIVE,
    MAV_STATE_BOOT,
    MAV_STATE_CRITICAL,
    MAV_STATE_STANDBY,
    ROVER_MODE_NAMES,
    ROVER_MODE_NUMBERS,
)
from controllers.angles import wrap_angle_rad
from vehicle_sim import rover_control as rc
from vehicle_sim.throttle_model import fraction_from_pwm, thrust_from_fraction
from vehicle_sim.world import World

# --- ArduPilot Rover custom_mode numbers (pymavlink's table: asv_interface.mavlink_vocab) ---
MODE_MANUAL = ROVER_MODE_NUMBERS["MANUAL"]
MODE_ACRO = ROVER_MODE_NUMBERS["ACRO"]
MODE_STEERING = ROVER_MODE_NUMBERS["STEERING"]
MODE_HOLD = ROVER_MODE_NUMBERS["HOLD"]
MODE_LOITER = ROVER_MODE_NUMBERS["LOITER"]
MODE_FOLLOW = ROVER_MODE_NUMBERS["FOLLOW"]
MODE_SIMPLE = ROVER_MODE_NUMBERS["SIMPLE"]
MODE_DOCK = ROVER_MODE_NUMBERS["DOCK"]
MODE_CIRCLE = ROVER_MODE_NUMBERS["CIRCLE"]
MODE_AUTO = ROVER_MODE_NUMBERS["AUTO"]
MODE_RTL = ROVER_MODE_NUMBERS["RTL"]
MODE_SMART_RTL = ROVER_MODE_NUMBERS["SMART_RTL"]
MODE_GUIDED = ROVER_MODE_NUMBERS["GUIDED"]
MODE_INITIALISING = ROVER_MODE_NUMBERS["INITIALISING"]

MODE_NAMES: dict[int, str] = ROVER_MODE_NAMES
SUPPORTED_MODES = (MODE_MANUAL, MODE_HOLD, MODE_GUIDED)
SERVO_FUNCTION_GRIPPER = 28  # ArduPilot SERVOn_FUNCTION "Gripper"
GRIPPER_SERVO_CHANNEL = 9  # where the simulated boats have theirs (AUX 1 on a Pixhawk)

RC_TRIM_PWM = 1500
RC_NO_CHANGE = 65535  # RC_CHANNELS_OVERRIDE: leave this channel as it is
MANUAL_CONTROL_UNSET = 32767  # INT16_MAX: axis not provided -> override released

FAILSAFE_ACTION_NONE = 0  # FS_ACTION values (Rover)
FAILSAFE_ACTION_RTL = 1
FAILSAFE_ACTION_HOLD = 2

GUIDED_TARGET_TIMEOUT_S = 3.0
HOME_MOVE_THRESHOLD_M = 0.5  # Rover moves home to the boat while disarmed (DISTANCE_HOME_MINCHANGE)


#: parameters every simulated boat has besides the Rover controllers' (rover_control)
BASE_PARAM_NAMES = (
    "SYSID_THISMAV", "SYSID_MYGCS", "FRAME_CLASS", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT",
    "FS_ACTION", "RC_OVERRIDE_TIME", "CRUISE_SPEED", "WP_SPEED", "GRIP_ENABLE", "GRIP_TYPE",
    "RC1_MIN", "RC1_TRIM", "RC1_MAX", "RC1_DZ", "RC3_MIN", "RC3_TRIM", "RC3_MAX", "RC3_DZ",
    "MOT_SLEWRATE", "SIM_THR_FWD_N", "SIM_THR_REV_N", "CRUISE_THROTTLE",
    "GRIP_GRAB", "GRIP_RELEASE", "GRIP_NEUTRAL", f"SERVO{GRIPPER_SERVO_CHANNEL}_FUNCTION",
)


def known_param_names() -> frozenset[str]:
    """Every parameter name a simulated boat has (PARAM_REQUEST_LIST lists them all).

    >>> {"RC_OVERRIDE_TIME", "ATC_SPEED_P"} <= known_param_names()
    True
    """
    return frozenset(BASE_PARAM_NAMES) | frozenset(rc.ROVER_DEFAULTS)


def _clip(v: float, lo: float, hi: float) -> float:
    return float(min(hi, max(lo, v)))


class ParamStore:
    """Named float parameters in a fixed order (for PARAM_VALUE's param_index).

    >>> p = ParamStore({"A": 1.0, "B": 2.0})
    >>> p["B"], p.index_of("B"), p.name_at(0), len(p)
    (2.0, 1, 'A', 2)
    >>> p.set("B", 5), p["B"], p.set("NOPE", 1.0)
    (True, 5.0, False)
    """

    def __init__(self, values: dict[str, float]) -> None:
        self._values: dict[str, float] = {str(k): float(v) for k, v in values.items()}
        self._order: list[str] = list(self._values)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __contains__(self, name: object) -> bool:
        return name in self._values

    def __len__(self) -> int:
        return len(self._order)

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._order))

    def get(self, name: str, default: float | None = None) -> float | None:
        return self._values.get(name, default)

    def set(self, name: str, value: float) -> bool:
        """Set an existing parameter; unknown names are refused (False), like ArduPilot."""
        if name not in self._values or not math.isfinite(float(value)):
            return False
        self._values[name] = float(value)
        return True

    def names(self) -> list[str]:
        return list(self._order)

    def index_of(self, name: str) -> int:
        return self._order.index(name)

    def name_at(self, index: int) -> str | None:
        return self._order[index] if 0 <= index < len(self._order) else None

    def items(self) -> list[tuple[str, float]]:
        return [(n, self._values[n]) for n in self._order]

    def as_dict(self) -> dict[str, float]:
        return dict(self._values)


@dataclass
class GuidedTarget:
    """The current GUIDED target (what Rover's set_desired_* stored) and when it came."""

    kind: str  # "velocity" | "heading" | "turn_rate"
    time_s: float
    velocity_enu_mps: np.ndarray  # world velocity; for "velocity" this is what eq. (2) tracks
    speed_mps: float  # signed (negative: astern) for "heading" / "turn_rate"
    heading_enu_rad: float = 0.0
    turn_rate_enu_radps: float = 0.0  # CCW positive


@dataclass
class _Override:
    pwm: int
    time_s: float


class RoverAutopilot:
    """One simulated ArduPilot Rover boat on vessel ``index`` of ``world``.

    Attributes: ``mode`` (custom_mode), ``armed``, ``params`` (:class:`ParamStore`),
    ``sysid`` (the MAVLink system id fixed at boot), ``counters`` (events for tests/logs).
    """

    def __init__(
        self,
        world: World,
        index: int,
        *,
        sysid: int,
        startup_delay_s: float,
        params: dict[str, float] | None = None,
    ) -> None:
        self.world = world
        self.index = index
        self.sysid = int(sysid)
        spec = world.vessel_spec(index)
        self.spec = spec
        self.startup_delay_s = max(0.0, float(startup_delay_s))
        self.boot_time_s = float(world.time_s)
        defaults: dict[str, float] = {
            "SYSID_THISMAV": float(sysid),
            "SYSID_MYGCS": 255.0,
            "FRAME_CLASS": 2.0,  # boat
            "FS_GCS_ENABLE": 1.0,
            "FS_GCS_TIMEOUT": 5.0,
            "FS_ACTION": float(FAILSAFE_ACTION_HOLD),
            "RC_OVERRIDE_TIME": 3.0,
            "CRUISE_SPEED": float(spec.max_speed_mps),
            "WP_SPEED": float(spec.max_speed_mps),
            "GRIP_ENABLE": 1.0 if spec.has_gripper else 0.0,
            "GRIP_TYPE": 1.0 if spec.has_gripper else 0.0,
            "GRIP_GRAB": 1900.0,  # servo gripper PWMs (ArduPilot's defaults)
            "GRIP_RELEASE": 1100.0,
            "GRIP_NEUTRAL": 1500.0,
            f"SERVO{GRIPPER_SERVO_CHANNEL}_FUNCTION": (
                float(SERVO_FUNCTION_GRIPPER) if spec.has_gripper else 0.0),
            "RC1_MIN": 1000.0,
            "RC1_TRIM": 1500.0,
            "RC1_MAX": 2000.0,
            "RC1_DZ": 30.0,
            "RC3_MIN": 1000.0,
            "RC3_TRIM": 1500.0,
            "RC3_MAX": 2000.0,
            "RC3_DZ": 30.0,
            "MOT_SLEWRATE": 100.0,
            "SIM_THR_FWD_N": float(spec.forward_thrust_limit_n),
            "SIM_THR_REV_N": float(spec.reverse_thrust_limit_n),
        }
        for k, v in rc.ROVER_DEFAULTS.items():  # the Rover controllers' parameters
            defaults.setdefault(k, v)
        defaults["CRUISE_THROTTLE"] = float(spec.cruise_throttle)
        if params:
            for k, v in params.items():
                defaults[str(k)] = float(v)
        self.params = ParamStore(defaults)
        #: radio state (fault injection): silent and deaf until this simulation time
        #: (inf: killed for good); see :meth:`kill_radio` / :meth:`reboot`
        self.radio_down_until_s: float | None = None
        self.boot_count = 0  # reboots since construction (the server resets its link state)
        self.counters: dict[str, int] = {}
        self._boot(self.boot_time_s)

    def _boot(self, now_s: float) -> None:
        """Everything a (re)boot resets; parameters persist (they live in storage)."""
        spec = self.spec
        self.boot_time_s = float(now_s)
        # the gripper servo is configured at boot only (facts: enabling later does nothing)
        self._gripper_configured = bool(spec.has_gripper) and self.params["GRIP_ENABLE"] > 0
        # a servo gripper is driven to its release position at boot
        self._gripper_pwm = int(self.params["GRIP_RELEASE"]) if self._gripper_configured else 0
        self.armed = False
        self._init_end_s = min(1.0, 0.25 * self.startup_delay_s)
        self._gps_fix_s = 0.25 * self.startup_delay_s
        self.mode = MODE_INITIALISING if self._init_end_s > 0 else MODE_MANUAL
        self._last_tick_s: float | None = None
        self._overrides: dict[int, _Override] = {}
        self._throttle_out = 0.0  # after dead zone and slew, -1..1
        self._steering_out = 0.0  # -1..1, > 0 = right
        self._target: GuidedTarget | None = None
        self._gcs_last_seen_s: float | None = None
        self._failsafe_on = False  # the GCS-lost condition holds
        self._failsafe_triggered = False  # its action has run
        self._status: list[tuple[int, str]] = []
        self.realistic = spec.model == "ardupilot"
        self._speed_ctl = rc.SpeedController()
        self._steer_ctl = rc.SteeringController()
        self._motors = rc.Motors()
        self._ctl_last_s: float | None = None  # last run of the 50 Hz controllers
        self._loiter: tuple[float, float, float] | None = None  # ENU x, y; yaw NED
        self.ekf_origin_world: np.ndarray | None = None  # ENU [x, y] of the EKF origin
        self.home_world: np.ndarray | None = None
        for key in ("guided_accepted", "guided_ignored", "guided_timeouts",
                    "manual_controls", "manual_controls_ignored", "rc_overrides",
                    "rc_overrides_ignored", "override_lapses", "gcs_heartbeats", "failsafes",
                    "reboots", "radio_kills"):
            self.counters.setdefault(key, 0)
        self._update_startup(self.boot_time_s)

    # --- faults: a dead radio, a reboot ----------------------------------------------------
    def radio_up(self, now_s: float) -> bool:
        """False while the radio is silent (killed, or rebooting): nothing goes out and
        every input is dropped. The MAVLink server and the in-process transport check it."""
        until = self.radio_down_until_s
        return until is None or now_s >= until

    @property
    def radio_killed(self) -> bool:
        return self.radio_down_until_s == math.inf

    def kill_radio(self, now_s: float) -> None:
        """The radio dies for good. The autopilot runs on: with no GCS input the RC
        overrides lapse (RC_OVERRIDE_TIME) and the GCS failsafe fires (FS_GCS_TIMEOUT)."""
        self.radio_down_until_s = math.inf
        self.counters["radio_kills"] += 1

    def reboot(self, now_s: float, *, silence_s: float = 2.0) -> None:
        """Reboot like ArduPilot: silent for ``silence_s``, then a fresh boot: MANUAL after
        INITIALISING, disarmed, no RC override or GUIDED target, GCS never seen, gripper
        released (a servo gripper returns to its default, open), a new EKF origin at the
        GPS fix, ``time_boot_ms`` from 0 at the reboot. Parameters persist."""
        if not self.radio_killed:
            self.radio_down_until_s = now_s + max(0.0, float(silence_s))
        self.world.release(self.index)
        self.counters["reboots"] += 1
        self.boot_count += 1
        self._status.clear()
        self._boot(now_s)
        self._last_tick_s = now_s

    def command_reboot(self, param1: float, now_s: float) -> int:
        """MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN as ArduPilot's handle_preflight_reboot: FAILED
        while armed, UNSUPPORTED unless param1 is 1 (reboot) or 3 (to the bootloader; here
        the same), else ACCEPTED (the ACK goes out first; call :meth:`reboot` after)."""
        if self.armed:
            return MAV_RESULT_FAILED
        if param1 not in (1.0, 3.0):
            return MAV_RESULT_UNSUPPORTED
        return MAV_RESULT_ACCEPTED

    # --- start-up state --------------------------------------------------------------------
    def time_since_boot_s(self, now_s: float) -> float:
        return max(0.0, now_s - self.boot_time_s)

    def time_boot_ms(self, now_s: float) -> int:
        return int(round(self.time_since_boot_s(now_s) * 1000.0)) & 0xFFFFFFFF

    def gps_ok(self, now_s: float) -> bool:
        """True once the simulated GPS has a fix (positions valid, EKF origin set)."""
        return self.time_since_boot_s(now_s) >= self._gps_fix_s

    def startup_complete(self, now_s: float) -> bool:
        return self.time_since_boot_s(now_s) >= self.startup_delay_s

    def initialising(self, now_s: float) -> bool:
        return self.time_since_boot_s(now_s) < self._init_end_s

    def _update_startup(self, now_s: float) -> None:
        if self.mode == MODE_INITIALISING and not self.initialising(now_s):
            self.mode = MODE_MANUAL
        if self.ekf_origin_world is None and self.gps_ok(now_s):
            self.ekf_origin_world = self.world.vessel_pose(self.index)[:2].copy()
        if self.ekf_origin_world is not None:
            pos = self.world.vessel_pose(self.index)[:2]
            if self.home_world is None or (
                not self.armed
                and float(np.linalg.norm(pos - self.home_world)) > HOME_MOVE_THRESHOLD_M
            ):
                self.home_world = pos.copy()

    @property
    def system_status(self) -> int:
        """MAV_STATE for HEARTBEAT."""
        if self.mode == MODE_INITIALISING:
            return MAV_STATE_BOOT
        if self._failsafe_triggered:
            return MAV_STATE_CRITICAL
        return MAV_STATE_ACTIVE if self.armed else MAV_STATE_STANDBY

    @property
    def failsafe_active(self) -> bool:
        return self._failsafe_triggered

    @property
    def guided_target(self) -> GuidedTarget | None:
        return self._target

    @property
    def mode_name(self) -> str:
        return MODE_NAMES.get(self.mode, f"MODE({self.mode})")

    # --- status texts -----------------------------------------------------------------------
    def _text(self, severity: int, text: str) -> None:
        self._status.append((severity, text))  # the server chunks > 50 chars

    def pop_status_texts(self) -> list[tuple[int, str]]:
        """(severity, text) queued since the last call, oldest first."""
        out, self._status = self._status, []
        return out

    # --- the periodic update -----------------------------------------------------------------
    def tick(self, now_s: float) -> None:
        """Run timers and push actuation to the world. Call every step before world.step."""
        dt = 0.0 if self._last_tick_s is None else max(0.0, now_s - self._last_tick_s)
        self._last_tick_s = now_s
        self._update_startup(now_s)
        self._expire_overrides(now_s)
        self._check_gcs_failsafe(now_s)
        if (
            self._target is not None
            and now_s - self._target.time_s > GUIDED_TARGET_TIMEOUT_S
        ):
            self._target = None
            self.counters["guided_timeouts"] += 1
            self._text(MAV_SEVERITY_WARNING, "target not received last 3secs, stopping")
        self._actuate(now_s, dt)

    def _expire_overrides(self, now_s: float) -> None:
        timeout = float(self.params["RC_OVERRIDE_TIME"])
        if timeout < 0:  # -1: overrides never time out
            return
        for ch in list(self._overrides):
            if timeout == 0 or now_s - self._overrides[ch].time_s > timeout:
                del self._overrides[ch]
                self.counters["override_lapses"] += 1

    def _check_gcs_failsafe(self, now_s: float) -> None:
        """Rover's gcs_failsafe_check + failsafe_trigger (FS_TIMEOUT not modelled)."""
        enabled = self.params["FS_GCS_ENABLE"] > 0
        if not enabled or self._gcs_last_seen_s is None:  # never fires if never seen
            on = False
        else:
            on = now_s - self._gcs_last_seen_s >= float(self.params["FS_GCS_TIMEOUT"])
        if not on:
            if self._failsafe_triggered:
                self._text(MAV_SEVERITY_INFO, "GCS Failsafe Cleared")
            self._failsafe_on = False
            self._failsafe_triggered = False
            return
        self._failsafe_on = True
        if self._failsafe_triggered or self.mode in (MODE_HOLD, MODE_RTL):
            return
        self._failsafe_triggered = True
        self.counters["failsafes"] += 1
        self._text(MAV_SEVERITY_WARNING, "GCS Failsafe")
        self._overrides.clear()
        if int(self.params["FS_ACTION"]) != FAILSAFE_ACTION_NONE:
            # RTL / SmartRTL are not simulated: every action other than None is HOLD
            self._enter_mode(MODE_HOLD)

    def _slew(self, demand: float, dt: float) -> float:
        rate = float(self.params["MOT_SLEWRATE"])  # %/s of full throttle
        if rate <= 0:
            return demand
        step = rate / 100.0 * dt
        return _clip(demand, self._throttle_out - step, self._throttle_out + step)

    def _actuate(self, now_s: float, dt: float) -> None:
        w, i = self.world, self.index
        latched = w.is_latched(i)
        if self.realistic and not latched:
            self._actuate_realistic(now_s, dt)
            return
        running = self.armed and self.mode not in (MODE_HOLD, MODE_INITIALISING)
        if not running:
            self._throttle_out = 0.0
            self._steering_out = self._manual_steering() if self.mode == MODE_MANUAL else 0.0
            if latched:
                w.set_thrust(i, 0.0)
            else:
                w.set_speed_rudder(i, 0.0, 0.0)
            return
        if self.mode == MODE_MANUAL:
            self._throttle_out = self._slew(self._manual_throttle_demand(), dt)
            self._steering_out = self._manual_steering()
            if latched:
                w.set_thrust(i, self.thrust_n())
            else:
                w.set_speed_rudder(
                    i,
                    self._throttle_out * self.spec.max_speed_mps,
                    -self._steering_out * self.spec.max_rudder_rad,
                )
            return
        # GUIDED
        if latched:
            w.set_thrust(i, 0.0)
            self._throttle_out = 0.0
            self._steering_out = 0.0
            return
        t = self._target
        if t is None or not self.startup_complete(now_s):
            w.set_speed_rudder(i, 0.0, 0.0)
        elif t.kind == "velocity":
            w.set_velocity_setpoint(i, t.velocity_enu_mps.copy())
        else:
            w.set_speed_rudder(i, *self._heading_law(t))
        # what the servos would show: the speed/rudder the world applied on its last step
        speed, rudder = w.vessel_actuation(i)
        self._throttle_out = _clip(speed / self.spec.max_speed_mps, -1.0, 1.0)
        self._steering_out = _clip(-rudder / self.spec.max_rudder_rad, -1.0, 1.0)

    # --- the realistic model: ArduPilot Rover's controllers on the hull -----------------------
    def _set_servos(self, servo1_us: int, servo3_us: int) -> None:
        self._steering_out = (servo1_us - RC_TRIM_PWM) / 500.0
        self._throttle_out = (servo3_us - RC_TRIM_PWM) / 500.0
        self.world.set_actuators(self.index, self._throttle_out, self._steering_out)

    def _actuate_realistic(self, now_s: float, dt: float) -> None:
        running = self.armed and self.mode not in (MODE_HOLD, MODE_INITIALISING)
        if not running or self.mode == MODE_MANUAL:
            self._ctl_last_s = None
            if not running:
                throttle = 0.0
                steering = self._manual_steering() if self.mode == MODE_MANUAL else 0.0
            else:  # MANUAL: RC3 dead zone + whole percent, MOT_SLEWRATE, RC1 passthrough
                throttle = self._slew(self._manual_throttle_demand(), dt)
                steering = self._manual_steering()
                if throttle < 0.0:  # AP_MotorsUGV: steering reversed when backing up
                    steering = -steering
            self._motors.throttle_pct = 100.0 * throttle
            self._set_servos(rc.servo_pwm(steering), rc.servo_pwm(throttle))
            return
        # GUIDED: the controllers run at SCHED_LOOP_RATE; outputs hold in between
        loop = 1.0 / max(1.0, float(self.params["SCHED_LOOP_RATE"]))
        last = self._ctl_last_s
        if last is not None and now_s - last < loop - 1e-6:
            self.world.set_actuators(self.index, self._throttle_out, self._steering_out)
            return
        cdt = loop if last is None else min(1.0, max(loop, now_s - last))
        self._ctl_last_s = now_s
        throttle, steering, scale = self._guided_controllers(now_s, cdt)
        u = self.world.vessel_body_velocity(self.index)[0]
        self._set_servos(*self._motors.output(throttle, steering, u, cdt, self.params,
                                              scale_steering=scale))

    def _guided_controllers(self, now_s: float, dt: float) -> tuple[float, float, bool]:
        """One loop of Rover's GUIDED (boat): (throttle, steering, speed-scale steering)."""
        P = self.params
        w, i = self.world, self.index
        pose = w.vessel_pose(i)
        u, _v, r_enu = w.vessel_body_velocity(i)
        yaw = math.pi / 2 - float(pose[2])  # NED yaw of the boat
        yaw_rate = -r_enu  # clockwise +
        m = self._motors
        lim_lo, lim_hi, lim_steer = m.limit_throttle_low, m.limit_throttle_high, m.limit_steer
        sc, st = self._speed_ctl, self._steer_ctl
        t = self._target
        if not self.startup_complete(now_s):  # stop_vehicle(): estimator not ready
            thr = sc.throttle_to_stop(u, dt, P, t=now_s, limit_low=lim_lo, limit_high=lim_hi)
            return thr, 0.0, False
        if t is not None:
            self._loiter = None
            if t.kind == "turn_rate":
                steer = st.steering_for_rate(-t.turn_rate_enu_radps, yaw_rate, dt, P, t=now_s,
                                             limit=lim_steer)
                speed = t.speed_mps
            else:
                if t.kind == "velocity":  # heading atan2(v_e, v_n): (0, 0) -> north
                    heading = math.atan2(float(t.velocity_enu_mps[0]),
                                         float(t.velocity_enu_mps[1]))
                else:
                    heading = math.pi / 2 - t.heading_enu_rad
                steer = st.steering_for_heading(heading, yaw, yaw_rate, u, dt, P, t=now_s,
                                                limit=lim_steer)
                speed = t.speed_mps
            thr = sc.calc_throttle(speed, u, dt, P, t=now_s, limit_low=lim_lo, limit_high=lim_hi)
            return thr, steer, True
        # no target: boat loiter at the stopping point (ModeGuided::start_loiter)
        if self._loiter is None:
            vel = w.vessel_velocity(i)
            speed_g = float(math.hypot(vel[0], vel[1]))
            x, y = float(pose[0]), float(pose[1])
            if speed_g > 0.0:
                d = rc.stopping_distance_m(speed_g, P) / speed_g
                x, y = x + float(vel[0]) * d, y + float(vel[1]) * d
            self._loiter = (x, y, yaw)
        lx, ly, lyaw = self._loiter
        dx, dy = lx - float(pose[0]), ly - float(pose[1])
        speed, heading = rc.loiter_speed_heading(
            math.hypot(dx, dy), math.atan2(dx, dy), yaw, 0.0, lyaw, self.speed_limit_mps(), P,
            dt, sc, now_s)
        steer = st.steering_for_heading(heading, yaw, yaw_rate, u, dt, P, t=now_s,
                                        limit=lim_steer)
        thr = sc.calc_throttle(speed, u, dt, P, t=now_s, limit_low=lim_lo, limit_high=lim_hi)
        return thr, steer, True

    def _heading_law(self, t: GuidedTarget) -> tuple[float, float]:
        """Speed and rudder for heading+speed or turn-rate+speed targets (eq. 2's rudder law,
        with a signed speed so astern works: thetadot = u sin(delta) / 2L)."""
        s = self.spec
        u = t.speed_mps
        theta = float(self.world.vessel_pose(self.index)[2])
        if t.kind == "heading":
            rate = s.heading_gain_K_u * float(wrap_angle_rad(t.heading_enu_rad - theta))
        else:
            rate = t.turn_rate_enu_radps
        if abs(u) < 1e-9:
            return 0.0, 0.0
        ratio = 2.0 * s.length_L_m * rate / u
        if abs(ratio) > math.sin(s.max_rudder_rad):
            return u, math.copysign(s.max_rudder_rad, ratio)
        return u, math.asin(ratio)

    # --- RC inputs ---------------------------------------------------------------------------
    def channel_pwm(self, channel: int) -> int:
        """The effective RC input: the override if one is live, else trim (no transmitter)."""
        o = self._overrides.get(channel)
        return o.pwm if o is not None else RC_TRIM_PWM

    def _manual_throttle_demand(self) -> float:
        """RC3 -> throttle with the dead zone, truncated to whole percent as ArduPilot's
        integer ``control_in`` does: z = 300 -> RC3 1650 -> 25.5 % -> 25 % -> servo 1625,
        exactly the measured table (the float map alone would give 1628)."""
        f = fraction_from_pwm(self.channel_pwm(3), float(self.params["RC3_DZ"]))
        return math.trunc(f * 100.0 + math.copysign(1e-6, f)) / 100.0

    def _manual_steering(self) -> float:
        return fraction_from_pwm(self.channel_pwm(1), float(self.params["RC1_DZ"]))

    @property
    def throttle_fraction(self) -> float:
        """Throttle after the dead zone and slew limit, -1..1 (what servo 3 shows)."""
        return self._throttle_out

    def thrust_n(self) -> float:
        """Thrust a latched boat applies for the current throttle (N)."""
        fwd, rev = float(self.params["SIM_THR_FWD_N"]), float(self.params["SIM_THR_REV_N"])
        return thrust_from_fraction(self._throttle_out, fwd, rev)

    def gripper_servo(self) -> tuple[int, int] | None:
        """(servo channel, PWM) of the gripper as SERVO_OUTPUT_RAW reports it: GRIP_GRAB
        after a grab, GRIP_RELEASE after a release and at boot; None without a gripper."""
        if not self._gripper_configured:
            return None
        for ch in range(1, 17):
            if self.params.get(f"SERVO{ch}_FUNCTION", 0.0) == SERVO_FUNCTION_GRIPPER:
                return ch, self._gripper_pwm
        return None

    def servo_outputs(self) -> tuple[int, int]:
        """(ch1 steering PWM, ch3 throttle PWM) as SERVO_OUTPUT_RAW reports them."""
        return (
            int(round(RC_TRIM_PWM + 500.0 * self._steering_out)),
            int(round(RC_TRIM_PWM + 500.0 * self._throttle_out)),
        )

    def _set_override(self, channel: int, pwm: int, now_s: float) -> None:
        if pwm == 0:
            self._overrides.pop(channel, None)
        elif pwm == RC_NO_CHANGE:
            return
        else:
            self._overrides[channel] = _Override(int(pwm), now_s)

    def _from_my_gcs(self, sender_sysid: int) -> bool:
        return int(sender_sysid) == int(self.params["SYSID_MYGCS"])

    def manual_control(self, z: int, y: int, sender_sysid: int, now_s: float) -> bool:
        """MANUAL_CONTROL: z -> RC3, y -> RC1 (pwm = 1000 + 1000 (v + 1000) / 2000, integer
        as in ArduPilot's manual_override); only from SYSID_MYGCS; counts as GCS contact."""
        if not self._from_my_gcs(sender_sysid):
            self.counters["manual_controls_ignored"] += 1
            return False
        self.counters["manual_controls"] += 1
        self._gcs_last_seen_s = now_s
        if self.params["RC_OVERRIDE_TIME"] == 0:
            return True
        for ch, value in ((3, int(z)), (1, int(y))):
            if value == MANUAL_CONTROL_UNSET:
                self._overrides.pop(ch, None)
            else:
                pwm = 1000 + (1000 * (value + 1000)) // 2000
                self._overrides[ch] = _Override(max(1, pwm), now_s)
        return True

    def rc_override(self, ch1_pwm: int, ch3_pwm: int, sender_sysid: int, now_s: float) -> bool:
        """RC_CHANNELS_OVERRIDE (channels 1 and 3 used): 0 releases, 65535 leaves the channel;
        only from SYSID_MYGCS; does not count as GCS contact."""
        if not self._from_my_gcs(sender_sysid):
            self.counters["rc_overrides_ignored"] += 1
            return False
        self.counters["rc_overrides"] += 1
        if self.params["RC_OVERRIDE_TIME"] == 0:
            return True
        self._set_override(1, int(ch1_pwm), now_s)
        self._set_override(3, int(ch3_pwm), now_s)
        return True

    def gcs_heartbeat(self, sender_sysid: int, now_s: float) -> None:
        if self._from_my_gcs(sender_sysid):
            self._gcs_last_seen_s = now_s
            self.counters["gcs_heartbeats"] += 1

    # --- commands ------------------------------------------------------------------------------
    def ready_to_arm(self, now_s: float) -> tuple[bool, str]:
        if self.startup_complete(now_s):
            return True, ""
        if not self.gps_ok(now_s):
            return False, "PreArm: EKF3 waiting for GPS config data"
        return False, "Arm: Gyros/Accels inconsistent"

    def command_arm(self, arm: bool, force: bool, now_s: float) -> tuple[int, str | None]:
        """MAV_CMD_COMPONENT_ARM_DISARM. Refusals are FAILED with the reason as STATUSTEXT."""
        if not arm:
            if self.armed:
                self.armed = False
                self._text(MAV_SEVERITY_INFO, "Throttle disarmed")
            return MAV_RESULT_ACCEPTED, None
        if self.armed:
            return MAV_RESULT_ACCEPTED, None
        ok, reason = self.ready_to_arm(now_s)
        if not ok and not force:
            self._text(MAV_SEVERITY_CRITICAL, reason)
            return MAV_RESULT_FAILED, reason
        self.armed = True
        if self.ekf_origin_world is not None:
            self.home_world = self.world.vessel_pose(self.index)[:2].copy()
        self._text(MAV_SEVERITY_INFO, "Throttle armed")
        return MAV_RESULT_ACCEPTED, None

    def command_set_mode(self, mode: int, now_s: float) -> tuple[int, str | None]:
        """DO_SET_MODE / SET_MODE. MANUAL, HOLD and GUIDED exist; others are refused."""
        mode = int(mode)
        self._update_startup(now_s)
        if mode == self.mode:
            return MAV_RESULT_ACCEPTED, None
        refused = (
            mode not in SUPPORTED_MODES
            or self.mode == MODE_INITIALISING
            or (mode == MODE_GUIDED and not self.gps_ok(now_s))  # GUIDED requires position
        )
        if refused:
            text = "Flight mode change failed"
            self._text(MAV_SEVERITY_WARNING, text)
            return MAV_RESULT_FAILED, text
        self._enter_mode(mode)
        return MAV_RESULT_ACCEPTED, None

    def _enter_mode(self, mode: int) -> None:
        self.mode = mode
        self._target = None  # GUIDED starts stopped; leaving GUIDED drops its target
        self._loiter = None  # (realistic model) GUIDED starts by loitering where it stops

    def command_gripper(self, grab: bool, now_s: float) -> tuple[int, str | None]:
        """MAV_CMD_DO_GRIPPER. GRIP_ENABLE=0: FAILED. A gripper enabled only at run time (or
        with no hardware) answers ACCEPTED and does nothing (as measured).

        Grab with ``VesselSpec.gripper == "sensing"``: latches through world.try_latch,
        ACCEPTED ("Gripper load grabbed") or FAILED with the reason. With ``"servo"`` (what
        ArduPilot's servo gripper does): always ACCEPTED with "Gripper load grabbing" /
        "Gripper load grabbed"; it latches only if world.try_latch succeeds, else nothing
        is held (``world.is_latched`` is the truth)."""
        if self.params["GRIP_ENABLE"] <= 0:
            return MAV_RESULT_FAILED, None
        if not self._gripper_configured:
            return MAV_RESULT_ACCEPTED, None
        self._gripper_pwm = int(self.params["GRIP_GRAB" if grab else "GRIP_RELEASE"])
        if grab:
            self._text(MAV_SEVERITY_INFO, "Gripper load grabbing")
            ok, reason = self.world.try_latch(self.index)
            if self.spec.gripper == "servo":
                if ok:
                    self._throttle_out = 0.0
                self._text(MAV_SEVERITY_INFO, "Gripper load grabbed")
                return MAV_RESULT_ACCEPTED, "Gripper load grabbed"
            if not ok:
                text = f"Gripper grab failed: {reason}"
                self._text(MAV_SEVERITY_WARNING, text)
                return MAV_RESULT_FAILED, text
            self._throttle_out = 0.0
            self._text(MAV_SEVERITY_INFO, "Gripper load grabbed")
            return MAV_RESULT_ACCEPTED, "Gripper load grabbed"
        self._text(MAV_SEVERITY_INFO, "Gripper load releasing")
        self.world.release(self.index)
        self._text(MAV_SEVERITY_INFO, "Gripper load released")
        return MAV_RESULT_ACCEPTED, "Gripper load released"

    def speed_limit_mps(self) -> float:
        """Rover's wp_nav default speed (WP_SPEED, else CRUISE_SPEED), within the hull's max."""
        wp = float(self.params["WP_SPEED"])
        lim = wp if wp > 0 else float(self.params["CRUISE_SPEED"])
        return max(0.0, min(lim, self.spec.max_speed_mps))

    def guided_velocity_ned(
        self,
        v_north_mps: float,
        v_east_mps: float,
        now_s: float,
        *,
        yaw_ned_rad: float | None = None,
        yaw_rate_radps: float | None = None,
        reverse: bool | None = None,
    ) -> bool:
        """A GUIDED velocity target in the boat's local NED axes (parallel to the world's).

        Velocity only: heading atan2(v_e, v_n), speed |v| capped at :meth:`speed_limit_mps`.
        With ``yaw_ned_rad`` (heading) or ``yaw_rate_radps`` (clockwise positive): speed |v|,
        astern when ``reverse`` (default: v_north < 0, Rover's "vx < 0" rule for LOCAL
        frames). Accepted only in GUIDED after the start-up delay; returns False otherwise.
        """
        if (
            self.mode != MODE_GUIDED
            or not self.startup_complete(now_s)
            or not all(math.isfinite(float(x)) for x in (v_north_mps, v_east_mps))
        ):
            self.counters["guided_ignored"] += 1
            return False
        v_enu = enu_from_ned(np.array([float(v_north_mps), float(v_east_mps)]))
        speed = float(np.hypot(v_enu[0], v_enu[1]))
        cap = self.speed_limit_mps()
        if speed > cap:
            v_enu = v_enu * (cap / speed)
            speed = cap
        if yaw_ned_rad is None and yaw_rate_radps is None:
            self._target = GuidedTarget("velocity", now_s, v_enu, speed)
        else:
            astern = (float(v_north_mps) < 0) if reverse is None else bool(reverse)
            signed = -speed if astern else speed
            if yaw_ned_rad is not None:
                if not math.isfinite(float(yaw_ned_rad)):
                    self.counters["guided_ignored"] += 1
                    return False
                th = theta_enu_from_yaw_ned(float(yaw_ned_rad))
                self._target = GuidedTarget(
                    "heading", now_s, signed * np.array([math.cos(th), math.sin(th)]), signed,
                    heading_enu_rad=th,
                )
            else:
                rate = float(yaw_rate_radps)  # type: ignore[arg-type]
                if not math.isfinite(rate):
                    self.counters["guided_ignored"] += 1
                    return False
                self._target = GuidedTarget(
                    "turn_rate", now_s, v_enu, signed, turn_rate_enu_radps=-rate
                )
        self.counters["guided_accepted"] += 1
        return True

"""The simulated autopilot's state and its clock-driven parts (no I/O, no clock of its own).

:class:`AutopilotCore` is what every part of :class:`vehicle_sim.autopilot.RoverAutopilot`
shares: boot and reboot, the radio (fault injection), start-up (INITIALISING, GPS fix,
EKF origin, home), status texts, and :meth:`AutopilotCore.tick`: the timers (GUIDED
target timeout, RC override lapse, GCS failsafe) and then the actuation, which
:mod:`vehicle_sim.autopilot_actuation` provides. Inputs (RC, commands, GUIDED targets)
are :mod:`vehicle_sim.autopilot_commands`; parameters :mod:`vehicle_sim.autopilot_params`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vehicle_sim import rover_control as rc
from vehicle_sim.autopilot_params import ParamStore, default_params
from vehicle_sim.rover_constants import (
    FAILSAFE_ACTION_NONE,
    GUIDED_TARGET_TIMEOUT_S,
    HOME_MOVE_THRESHOLD_M,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_FAILED,
    MAV_RESULT_UNSUPPORTED,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    MAV_STATE_ACTIVE,
    MAV_STATE_BOOT,
    MAV_STATE_CRITICAL,
    MAV_STATE_STANDBY,
    MODE_HOLD,
    MODE_INITIALISING,
    MODE_MANUAL,
    MODE_NAMES,
    MODE_RTL,
)
from vehicle_sim.world import World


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
class RcOverride:
    pwm: int
    time_s: float



class AutopilotCore:
    """State, boot, radio, start-up and timers of one simulated Rover boat."""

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
        self.params = ParamStore(default_params(spec, self.sysid, params))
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
        self._overrides: dict[int, RcOverride] = {}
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
        if self.ekf_origin_world is None:
            if not self.gps_ok(now_s):
                return
            self.ekf_origin_world = self.world.vessel_pose(self.index)[:2].copy()
        if self.home_world is not None and self.armed:
            return  # home is kept while armed (no pose needed)
        x, y = self.world.vessel_xy(self.index)
        home = self.home_world
        if home is None or math.hypot(float(x - home[0]),
                                      float(y - home[1])) > HOME_MOVE_THRESHOLD_M:
            self.home_world = np.array([x, y])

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

    @property
    def has_status_texts(self) -> bool:
        """Whether :meth:`pop_status_texts` would return any (checked every step)."""
        return bool(self._status)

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
        if not self._overrides:
            return  # (the common case: nothing to expire, no parameter lookup)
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


    def _enter_mode(self, mode: int) -> None:
        self.mode = mode
        self._target = None  # GUIDED starts stopped; leaving GUIDED drops its target
        self._loiter = None  # (realistic model) GUIDED starts by loitering where it stops


    def speed_limit_mps(self) -> float:
        """Rover's wp_nav default speed (WP_SPEED, else CRUISE_SPEED), within the hull's max."""
        wp = float(self.params["WP_SPEED"])
        lim = wp if wp > 0 else float(self.params["CRUISE_SPEED"])
        return max(0.0, min(lim, self.spec.max_speed_mps))

    def _actuate(self, now_s: float, dt: float) -> None:
        """Push this tick's actuation into the world (:mod:`vehicle_sim.autopilot_actuation`)."""
        raise NotImplementedError


__all__ = ["AutopilotCore", "GuidedTarget", "RcOverride"]

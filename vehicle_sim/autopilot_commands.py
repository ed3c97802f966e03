"""What the simulated autopilot does with its inputs: RC, GCS contact, commands, GUIDED targets.

MANUAL_CONTROL and RC_CHANNELS_OVERRIDE (only from SYSID_MYGCS), GCS heartbeats, arming,
mode changes, the gripper and GUIDED velocity targets, as ArduPilot Rover 4.5 answers
them (results are MAV_RESULT values; refusals come with a STATUSTEXT). The MAVLink
decoding around them is :mod:`vehicle_sim.vehicle_commands`.
"""

from __future__ import annotations

import math

import numpy as np

from asv_interface.frames import enu_from_ned, theta_enu_from_yaw_ned
from vehicle_sim.autopilot_core import AutopilotCore, GuidedTarget, RcOverride
from vehicle_sim.rover_constants import (
    MANUAL_CONTROL_UNSET,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_FAILED,
    MAV_SEVERITY_CRITICAL,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    MODE_GUIDED,
    MODE_INITIALISING,
    RC_NO_CHANGE,
    SUPPORTED_MODES,
)
from vehicle_sim.throttle_model import rc_pwm_from_manual_control


class CommandHandling(AutopilotCore):
    """RC inputs, GCS contact, acknowledged commands and GUIDED targets."""

    def _set_override(self, channel: int, pwm: int, now_s: float) -> None:
        if pwm == 0:
            self._overrides.pop(channel, None)
        elif pwm == RC_NO_CHANGE:
            return
        else:
            self._overrides[channel] = RcOverride(int(pwm), now_s)

    def _from_my_gcs(self, sender_sysid: int) -> bool:
        return int(sender_sysid) == int(self.params["SYSID_MYGCS"])

    def manual_control(self, z: int, y: int, sender_sysid: int, now_s: float) -> bool:
        """MANUAL_CONTROL: z -> RC3, y -> RC1 (the throttle model's
        ``rc_pwm_from_manual_control``, integer as in ArduPilot's manual_override); only from
        SYSID_MYGCS; counts as GCS contact."""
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
                pwm = rc_pwm_from_manual_control(value)
                self._overrides[ch] = RcOverride(max(1, pwm), now_s)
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


__all__ = ["CommandHandling"]

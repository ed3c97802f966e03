"""What the simulator's MAVLink messages say: the world and the autopilots, encoded.

:class:`TelemetryEncoder` turns a vessel's autopilot and the world into the messages an
ArduPilot Rover sends (HEARTBEAT, SYS_STATUS, SERVO_OUTPUT_RAW, AUTOPILOT_VERSION,
ATTITUDE, VFR_HUD, GLOBAL_POSITION_INT, LOCAL_POSITION_NED, GPS_GLOBAL_ORIGIN,
HOME_POSITION) and the object tracker's (HEARTBEAT, GLOBAL_POSITION_INT, ATTITUDE). The
world is ENU; messages are NED / WGS84 (conversions from :mod:`gcs.frames`). Timestamps
are the autopilot's time since boot (the tracker's: simulation time). No sockets: the
endpoint (:mod:`vehicle_sim.mavlink_endpoint`) sends what this returns.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from asv_interface import mavlink_fast as frames
from asv_interface.frames import (
    GeodeticOrigin,
    LocalNedFrame,
    degrees_to_e7,
    heading_cdeg_from_theta_enu,
    ned_from_enu,
    yaw_ned_from_theta_enu,
)
from asv_interface.mavlink_vocab import (  # from pymavlink, not retyped
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_INVALID,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_GUIDED_ENABLED,
    MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_MODE_FLAG_STABILIZE_ENABLED,
    MAV_STATE_ACTIVE,
    MAV_TYPE_GENERIC,
    MAV_TYPE_SURFACE_BOAT,
)
from vehicle_sim.autopilot import MODE_GUIDED, MODE_HOLD, MODE_MANUAL, RoverAutopilot
from vehicle_sim.mavlink_endpoint import Endpoint
from vehicle_sim.world import World

M = mavlink2
_ATTITUDE = M.MAVLINK_MSG_ID_ATTITUDE
_GLOBAL_POSITION_INT = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT

FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (7 << 8) | 255  # 4.5.7 official
CAPABILITIES = (
    1  # MISSION_FLOAT
    | 2  # PARAM_FLOAT
    | 8  # COMMAND_INT
    | 128  # SET_POSITION_TARGET_LOCAL_NED
    | 256  # SET_POSITION_TARGET_GLOBAL_INT
    | 8192  # MAVLINK2
)
SENSORS_PRESENT = 1 | 2 | 4 | 32 | (1 << 15) | (1 << 16)  # gyro accel mag gps motors rc


def clamp_int(v: float, lo: int, hi: int) -> int:
    """``v`` rounded into [lo, hi]; non-finite -> 0.

    >>> clamp_int(40000.4, -32768, 32767), clamp_int(float("nan"), 0, 100)
    (32767, 0)
    """
    v = float(v)  # a numpy scalar's round() is several times slower (the same integer)
    if not math.isfinite(v):
        return 0
    return int(max(lo, min(hi, round(v))))


def heartbeat_base_mode(mode: int, armed: bool) -> int:
    """HEARTBEAT base_mode as Rover sets it for its custom ``mode``.

    >>> heartbeat_base_mode(MODE_GUIDED, True)
    153
    """
    base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if mode == MODE_MANUAL:
        base |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    elif mode == MODE_GUIDED:
        base |= MAV_MODE_FLAG_GUIDED_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
    elif mode == MODE_HOLD:
        base |= MAV_MODE_FLAG_STABILIZE_ENABLED
    if armed:
        base |= MAV_MODE_FLAG_SAFETY_ARMED
    return base


def _emit(enc: Any, packer: frames.FramePacker, values: tuple[Any, ...], fast: bool) -> Any:
    """``values`` as a :class:`~asv_interface.mavlink_fast.FastMessage` (``fast``) or as
    pymavlink's message from codec ``enc``: the same bytes when packed."""
    if fast:
        return frames.FastMessage(packer, values)
    return getattr(enc, packer.encode_name)(*values)


class TelemetryEncoder:
    """Messages about ``world`` (geodetic positions about ``origin``)."""

    def __init__(self, world: World, origin: GeodeticOrigin) -> None:
        self.world = world
        self.origin = origin
        #: during :meth:`send_due`: None (not needed yet), the vessels' fixes
        #: (lat degE7, lon degE7, alt mm) computed in one call, or False (not in a pass)
        self._fixes: list[tuple[int, int, int]] | bool | None = False
        self._fixes_deg: list[tuple[float, float, float]] = []  # the same fixes in degrees

    def send_due(self, endpoints: list[Endpoint], now: float) -> None:
        """One telemetry pass: every endpoint's due streams sent as :meth:`fast_message`
        gives them, the vessels' WGS84 fixes computed for all in one call the first time a
        GLOBAL_POSITION_INT is due (the same integers as one by one; the world does not
        move within a pass)."""
        self._fixes = None
        try:
            for ep in endpoints:
                ep.send_due_telemetry(now, self.fast_message)
        finally:
            self._fixes = False

    def _vessel_fix(self, index: int) -> tuple[int, int, int]:
        """Vessel ``index``'s fix: from the pass's batch when in one."""
        fixes = self._fixes
        if fixes is None:
            fixes = self._fixes = self._all_fixes()
        if fixes is False or fixes is True:
            return self._geodetic(self.world.vessel_pose(index)[:2])
        return fixes[index]

    def _vessel_ned(self, index: int, frame: LocalNedFrame, pose: np.ndarray) -> np.ndarray:
        """``frame.ned_from_world(pose[:2])``, from the pass's batch when in one."""
        if self._fixes is False:
            return frame.ned_from_world(pose[:2])
        self._vessel_fix(index)  # (the batch, made if not yet)
        if self._fixes is True:
            return frame.ned_from_world(pose[:2])
        return frame.ned_from_geodetic(*self._fixes_deg[index])

    def _all_fixes(self) -> list[tuple[int, int, int]] | bool:
        world = self.world
        xy = np.array([world.vessel_xy(i) for i in range(world.vessel_count)],
                      dtype=float).reshape(-1, 2)
        if not np.isfinite(xy).all():
            return True  # one by one (as ever: a non-finite position fails its message)
        lat, lon, alt = self.origin.geodetic_from_enu_many(xy)
        self._fixes_deg = list(zip(lat.tolist(), lon.tolist(), alt.tolist(), strict=True))
        # degrees_to_e7's int(round(x)): numpy's rint rounds half to even alike
        return list(zip(np.rint(lat * 1e7).astype(np.int64).tolist(),
                        np.rint(lon * 1e7).astype(np.int64).tolist(),
                        np.rint(alt * 1000.0).astype(np.int64).tolist(), strict=True))

    def message(self, ep: Endpoint, mid: int, now: float, fast: bool = False) -> Any | None:
        """Message ``mid`` from endpoint ``ep`` at ``now``; None: not available (yet).
        A pymavlink message, or with ``fast`` for the hot types (GLOBAL_POSITION_INT,
        ATTITUDE, LOCAL_POSITION_NED, HEARTBEAT, VFR_HUD) a
        :class:`~asv_interface.mavlink_fast.FastMessage` that packs the same bytes."""
        if ep.autopilot is None:
            return self.tracker_message(ep, mid, now, fast)
        return self.vessel_message(ep, mid, now, fast)

    def fast_message(self, ep: Endpoint, mid: int, now: float) -> Any | None:
        """:meth:`message` with ``fast`` (what the stream scheduler sends)."""
        return self.message(ep, mid, now, True)

    def _geodetic(self, xy: np.ndarray) -> tuple[int, int, int]:
        lat, lon, alt = self.origin.geodetic_from_enu(xy)
        return degrees_to_e7(lat), degrees_to_e7(lon), int(round(alt * 1000.0))

    def _global_position(
        self, enc: Any, boot_ms: int, pose: np.ndarray, vel_enu: np.ndarray, fast: bool
    ) -> Any:
        lat, lon, alt = self._geodetic(pose[:2])
        v_ned = ned_from_enu(vel_enu)
        return _emit(enc, frames.GLOBAL_POSITION_INT, (
            boot_ms, lat, lon, alt, 0,
            clamp_int(v_ned[0] * 100, -32768, 32767), clamp_int(v_ned[1] * 100, -32768, 32767),
            0, heading_cdeg_from_theta_enu(float(pose[2]))), fast)

    def _ekf_frame(self, ep: Endpoint) -> LocalNedFrame | None:
        ap = ep.autopilot
        if ap is None or ap.ekf_origin_world is None:
            return None
        if ep.ekf_frame is None:
            lat, lon, alt = self.origin.geodetic_from_enu(
                np.array([ap.ekf_origin_world[0], ap.ekf_origin_world[1], 0.0]))
            ep.ekf_frame = LocalNedFrame(self.origin, lat, lon, alt)
        return ep.ekf_frame

    def vessel_message(self, ep: Endpoint, mid: int, now: float,
                       fast: bool = False) -> Any | None:
        ap = ep.autopilot
        assert ap is not None
        if mid == _ATTITUDE:  # the hot ones first, from floats (the same values)
            w, i = self.world, ep.index  # (yaw rate: CCW +; NED's yawspeed is CW +)
            return _emit(ep.encoder, frames.ATTITUDE, (
                ap.time_boot_ms(now), 0.0, 0.0, yaw_ned_from_theta_enu(w.vessel_theta(i)),
                0.0, 0.0, -w.vessel_yaw_rate(i)), fast)
        if mid == _GLOBAL_POSITION_INT:
            return self._vessel_global_position(ep, ap, now, fast) if ap.gps_ok(now) else None
        status = self._status_message(ep, ap, mid, now, fast)
        if status is not None:
            return status
        pose = self.world.vessel_pose(ep.index)
        vel = self.world.vessel_velocity(ep.index)
        if mid == M.MAVLINK_MSG_ID_VFR_HUD:
            hdg = heading_cdeg_from_theta_enu(float(pose[2])) // 100
            throttle = clamp_int(abs(ap.throttle_fraction) * 100.0, 0, 100)
            return _emit(ep.encoder, frames.VFR_HUD, (0.0, float(np.hypot(vel[0], vel[1])), hdg,
                                               throttle, self.origin.alt_m, 0.0), fast)
        if not ap.gps_ok(now):
            return None  # no fix yet: no positions, no origin
        return self._local_message(ep, ap, mid, now, pose, vel, fast)

    def _vessel_global_position(self, ep: Endpoint, ap: RoverAutopilot, now: float,
                                fast: bool) -> Any:
        """GLOBAL_POSITION_INT of a vessel (as :meth:`_global_position`, from floats)."""
        w, i = self.world, ep.index
        lat, lon, alt = self._vessel_fix(i)
        ve, vn = w.vessel_velocity_xy(i)  # NED: north, east
        return _emit(ep.encoder, frames.GLOBAL_POSITION_INT, (
            ap.time_boot_ms(now), lat, lon, alt, 0,
            clamp_int(vn * 100, -32768, 32767), clamp_int(ve * 100, -32768, 32767),
            0, heading_cdeg_from_theta_enu(w.vessel_theta(i))), fast)

    def _status_message(self, ep: Endpoint, ap: RoverAutopilot, mid: int,
                        now: float, fast: bool = False) -> Any | None:
        """The messages about the autopilot itself (no world state in them)."""
        enc = ep.encoder
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return _emit(enc, frames.HEARTBEAT, (
                MAV_TYPE_SURFACE_BOAT, MAV_AUTOPILOT_ARDUPILOTMEGA,
                heartbeat_base_mode(ap.mode, ap.armed), ap.mode, ap.system_status, 3), fast)
        if mid == M.MAVLINK_MSG_ID_SYS_STATUS:
            present = SENSORS_PRESENT
            health = present if ap.gps_ok(now) else present & ~32
            if not ap.startup_complete(now):
                health &= ~(1 | 2)  # "Gyros/Accels inconsistent" until start-up completes
            return enc.sys_status_encode(present, present, health, 100, 12600, -1, -1,
                                         0, 0, 0, 0, 0, 0)
        if mid == M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
            boot_us = int(round(ap.time_since_boot_s(now) * 1e6))
            ch1, ch3 = ap.servo_outputs()
            pwm = [ch1, 0, ch3] + [0] * 13
            grip = ap.gripper_servo()
            if grip is not None:
                pwm[grip[0] - 1] = grip[1]
            return enc.servo_output_raw_encode(boot_us & 0xFFFFFFFF, 0, *pwm)
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return enc.autopilot_version_encode(
                CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                ep.sysid)
        return None

    def _local_message(self, ep: Endpoint, ap: RoverAutopilot, mid: int, now: float,
                       pose: np.ndarray, vel: np.ndarray, fast: bool = False) -> Any | None:
        """The messages in the vessel's EKF frame (after its GPS fix set the origin)."""
        frame = self._ekf_frame(ep)
        if frame is None:
            return None
        enc = ep.encoder
        boot_ms = ap.time_boot_ms(now)
        boot_us = int(round(ap.time_since_boot_s(now) * 1e6))
        if mid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            ned = self._vessel_ned(ep.index, frame, pose)
            v_ned = ned_from_enu(vel)
            return _emit(enc, frames.LOCAL_POSITION_NED, (
                boot_ms, float(ned[0]), float(ned[1]), 0.0, float(v_ned[0]), float(v_ned[1]),
                0.0), fast)
        if mid == M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            return enc.gps_global_origin_encode(degrees_to_e7(frame.lat_deg),
                                                degrees_to_e7(frame.lon_deg),
                                                int(round(frame.alt_m * 1000.0)), boot_us)
        if mid == M.MAVLINK_MSG_ID_HOME_POSITION:
            if ap.home_world is None:
                return None
            lat, lon, alt = self._geodetic(ap.home_world)
            ned = frame.ned_from_world(ap.home_world)
            return enc.home_position_encode(lat, lon, alt, float(ned[0]), float(ned[1]), 0.0,
                                            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, boot_us)
        return None

    def tracker_message(self, ep: Endpoint, mid: int, now: float,
                        fast: bool = False) -> Any | None:
        enc = ep.encoder
        boot_ms = int(round(now * 1000.0)) & 0xFFFFFFFF
        pose = self.world.object_pose
        vel = self.world.object_velocity
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return _emit(enc, frames.HEARTBEAT, (MAV_TYPE_GENERIC, MAV_AUTOPILOT_INVALID, 0, 0,
                                                 MAV_STATE_ACTIVE, 3), fast)
        if mid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return self._global_position(enc, boot_ms, pose, vel[:2], fast)
        if mid == M.MAVLINK_MSG_ID_ATTITUDE:
            return _emit(enc, frames.ATTITUDE, (
                boot_ms, 0.0, 0.0, yaw_ned_from_theta_enu(float(pose[2])), 0.0, 0.0,
                -float(vel[2])), fast)
        return None


__all__ = ["TelemetryEncoder", "clamp_int", "heartbeat_base_mode"]

"""Closed loop over MAVLink: a small GCS client engages all four vessels of configs/paper.toml
with GUIDED velocity setpoints (20 Hz of sim time, from controllers.engagement's docking
planner fed by GLOBAL_POSITION_INT) and latches them with MAV_CMD_DO_GRIPPER."""

from __future__ import annotations

import math
import selectors
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: N812

from asv_interface.frames import GeodeticOrigin, theta_enu_from_yaw_ned
from controllers.angles import body_to_world_point, wrap_angle_rad
from controllers.engagement import EngagementConfig, engagement_step, start_engagement
from controllers.kinematics import min_turn_radius_m

try:
    from tests.test_sim_support import (
        CMD_DO_GRIPPER,
        MODE_GUIDED,
        Link,
        running_server,
        world_xy_from_gpi,
    )
except ImportError:  # pragma: no cover
    from test_sim_support import (  # type: ignore[no-redef]
        CMD_DO_GRIPPER,
        MODE_GUIDED,
        Link,
        running_server,
        world_xy_from_gpi,
    )

pytestmark = pytest.mark.integration


# attachment targets in the object's body frame: [x, y, thrust heading] (the vessel arrives
# heading along its thrust direction, into the hull)
TARGETS_BODY = np.array([
    [1.5, 0.6, math.pi],
    [1.5, -0.6, math.pi],
    [-0.6, 1.0, -math.pi / 2],
    [0.6, -1.0, math.pi / 2],
])
CONTROL_PERIOD_S = 0.05  # sim time: 20 Hz setpoints
# The docking tracker is deadbeat per control period and the client's wall-clock jitter is
# multiplied by the speedup in sim time: at 5 about 1 run in 8 misses; 2 held with two CPU
# hogs on 2 cores (the run takes ~6 s wall).
SPEEDUP = 2.0
GRAB_RETRY_S = 0.5  # sim time


def _pose(msg: object, origin: GeodeticOrigin) -> np.ndarray:
    xy = world_xy_from_gpi(msg, origin)
    theta = theta_enu_from_yaw_ned(math.radians(msg.hdg / 100.0))  # type: ignore[attr-defined]
    return np.array([xy[0], xy[1], theta])


@pytest.mark.slow
def test_four_vessels_engage_and_latch_over_mavlink() -> None:
    with running_server(speedup=SPEEDUP, startup_delay_s=0.5) as srv:
        cfg = srv.cfg
        origin = GeodeticOrigin(*cfg.sim.geodetic_origin)
        n = len(cfg.vessels)
        links = [Link(srv.ports()[v.name], target=v.sysid) for v in cfg.vessels]
        tracker = Link(srv.ports()["tracker"], target=cfg.object.tracker_sysid)
        sel = selectors.DefaultSelector()
        try:
            for lk in links:
                lk.heartbeat()
            tracker.heartbeat()
            for lk in links:
                lk.wait_ready(srv)
                assert lk.set_interval(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50) == 0
                assert lk.set_mode(MODE_GUIDED) == 0
                for other in links:  # keep every boat's GCS failsafe (5 s sim) quiet
                    other.heartbeat()
                lk.wait_mode(MODE_GUIDED)
            obj_msg = tracker.wait("GLOBAL_POSITION_INT")
            obj_pose = _pose(obj_msg, origin)
            targets = np.array([
                [*body_to_world_point(obj_pose, t[:2]), wrap_angle_rad(obj_pose[2] + t[2])]
                for t in TARGETS_BODY
            ])
            hull_world = body_to_world_point(obj_pose, cfg.object.hull.vertices_m)
            latest = [lk.wait("GLOBAL_POSITION_INT") for lk in links]
            ecfg = EngagementConfig(
                capture_distance_m=cfg.engagement.capture_distance_m,
                heading_tolerance_rad=cfg.engagement.heading_tolerance_rad,
                achievable_cone_rad=cfg.attachment.achievable_cone_rad,
                control_period_s=CONTROL_PERIOD_S,
            )
            state = start_engagement(
                ecfg,
                np.array([_pose(m, origin) for m in latest]),
                targets,
                hull_world,
                np.array([v.max_speed_mps for v in cfg.vessels]),
                np.array([min_turn_radius_m(v.length_L_m, v.max_rudder_rad)
                          for v in cfg.vessels]),
                np.array([v.heading_gain_K_u for v in cfg.vessels]),
            )
            for k, lk in enumerate(links):
                sel.register(lk.conn.port, selectors.EVENT_READ, k)
            latched = np.zeros(n, bool)
            poses = np.array([_pose(m, origin) for m in latest])
            grab_pending = np.zeros(n, bool)
            grab_sent_s = np.zeros(n)
            stalled_s = np.zeros(n)
            grab_failures = 0
            fail_texts: list[list[str]] = []
            setpoints = 0
            next_ctrl = max(m.time_boot_ms for m in latest) / 1000.0
            next_hb = 0.0
            deadline = time.monotonic() + 25.0
            while not latched.all():
                if time.monotonic() > deadline:
                    modes = [getattr(lk.last.get("HEARTBEAT"), "custom_mode", -1) for lk in links]
                    raise AssertionError(
                        f"latched {latched} after 25 s wall; status {state.status}; "
                        f"notes {state.notes[-6:]}; grab failures {fail_texts}; "
                        f"poses {np.round(poses, 3).tolist()}; modes {modes}")
                sel.select(0.002)
                for k, lk in enumerate(links):
                    while (msg := lk.poll()) is not None:
                        if msg.get_type() == "GLOBAL_POSITION_INT":
                            latest[k] = msg
                        elif msg.get_type() == "COMMAND_ACK" and msg.command == CMD_DO_GRIPPER:
                            grab_pending[k] = False
                            if msg.result == 0:
                                latched[k] = True
                            else:
                                grab_failures += 1
                                fail_texts.append(lk.texts[-1:])
                if time.monotonic() >= next_hb:  # 5 Hz wall: the GCS heartbeat
                    for lk in links:
                        lk.heartbeat()
                    next_hb = time.monotonic() + 0.2
                t = max(m.time_boot_ms for m in latest) / 1000.0
                if t < next_ctrl:
                    continue
                next_ctrl = t + CONTROL_PERIOD_S
                poses = np.array([_pose(m, origin) for m in latest])
                v, ready, state = engagement_step(state, t, poses, latched, hull_world, targets)
                for k, lk in enumerate(links):
                    if latched[k]:
                        continue
                    if grab_pending[k] and t - grab_sent_s[k] < GRAB_RETRY_S:
                        lk.velocity_ned(0.0, 0.0)  # hold still while the latch is pending
                        continue
                    d = float(np.hypot(*(poses[k, :2] - targets[k, :2])))
                    h = abs(float(wrap_angle_rad(poses[k, 2] - targets[k, 2])))
                    p13 = d <= ecfg.capture_distance_m and h <= ecfg.heading_tolerance_rad
                    still = latest[k].vx == 0 and latest[k].vy == 0
                    stalled_s[k] = stalled_s[k] + CONTROL_PERIOD_S if (p13 and still) else 0.0
                    # (re)try; an ACK can be lost under load. Fallback: NOTES P13 holds and the
                    # boat has stopped for 1 s (the planner withholds "ready" until it is
                    # within latch_distance_m, which latency can prevent)
                    if ready[k] or grab_pending[k] or stalled_s[k] >= 1.0:
                        lk.velocity_ned(0.0, 0.0)
                        lk.mav.command_long_send(lk.target, 1, CMD_DO_GRIPPER, 0, 1, 1,
                                                 0, 0, 0, 0, 0)
                        grab_pending[k] = True
                        grab_sent_s[k] = t
                    else:
                        lk.velocity_ned(float(v[k, 1]), float(v[k, 0]))  # ENU -> NED
                        setpoints += 1
            assert grab_failures <= 2, fail_texts
            assert setpoints > 100
            with srv.lock:
                w = srv.world
                for k in range(n):
                    assert w.is_latched(k)
                    a = w.attachment_pose(k)
                    assert a is not None
                    assert np.linalg.norm(a[:2] - TARGETS_BODY[k, :2]) < 0.15, (k, a)
                    assert abs(wrap_angle_rad(a[2] - TARGETS_BODY[k, 2])) < math.radians(12)
                # the world does not stop a boat at the hull; MAVLink latency (telemetry age +
                # one step) lets it run a few cm past the face before the latch lands
                assert w.stats.max_hull_intrusion_m < 0.15
                assert w.stats.contact_events == 0
                sim_t = w.time_s
            assert sim_t < 60.0
            counters = srv.counters
            for v_cfg in cfg.vessels:
                assert counters[v_cfg.name]["setpoints_accepted"] > 20
        finally:
            sel.close()
            for lk in [*links, tracker]:
                lk.close()

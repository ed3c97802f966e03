"""Closed loop over MAVLink: a small GCS client engages all four vessels of configs/paper.toml
with GUIDED velocity setpoints (20 Hz of sim time, from controllers.engagement's docking
planner fed by GLOBAL_POSITION_INT) and latches them with MAV_CMD_DO_GRIPPER."""

from __future__ import annotations

import math
import selectors
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: N812

from asv_interface.config import MissionConfig
from asv_interface.frames import GeodeticOrigin, theta_enu_from_yaw_ned
from controllers.angles import body_to_world_point, wrap_angle_rad
from controllers.engagement import EngagementConfig, engagement_step, start_engagement
from controllers.kinematics import min_turn_radius_m
from vehicle_sim.mavlink_server import SimulatorServer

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
SIM_BUDGET_S = 60.0  # sim time the four boats have to latch
WALL_HANG_GUARD_S = 240.0  # only against a wedged run; the run takes ~6-10 s wall


def _pose(msg: object, origin: GeodeticOrigin) -> np.ndarray:
    xy = world_xy_from_gpi(msg, origin)
    theta = theta_enu_from_yaw_ned(math.radians(msg.hdg / 100.0))  # type: ignore[attr-defined]
    return np.array([xy[0], xy[1], theta])


def _bring_up(srv: SimulatorServer, links: list[Link], tracker: Link) -> None:
    """Every boat heard, sending GLOBAL_POSITION_INT at 20 Hz, and in GUIDED."""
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


def _engagement_config(cfg: MissionConfig) -> EngagementConfig:
    return EngagementConfig(
        capture_distance_m=cfg.engagement.capture_distance_m,
        heading_tolerance_rad=cfg.engagement.heading_tolerance_rad,
        achievable_cone_rad=cfg.attachment.achievable_cone_rad,
        control_period_s=CONTROL_PERIOD_S,
    )


def _start(cfg: MissionConfig, ecfg: EngagementConfig, poses: np.ndarray, targets: np.ndarray,
           hull_world: np.ndarray) -> Any:
    """The docking planner started from the boats' first poses."""
    return start_engagement(
        ecfg,
        poses,
        targets,
        hull_world,
        np.array([v.max_speed_mps for v in cfg.vessels]),
        np.array([min_turn_radius_m(v.length_L_m, v.max_rudder_rad)
                  for v in cfg.vessels]),
        np.array([v.heading_gain_K_u for v in cfg.vessels]),
    )


@dataclass
class _Client:
    """The small GCS client's view while it docks the boats."""

    latest: list[Any]  # each boat's last GLOBAL_POSITION_INT
    state: Any  # the engagement state
    latched: np.ndarray
    poses: np.ndarray
    grab_pending: np.ndarray
    grab_sent_s: np.ndarray
    stalled_s: np.ndarray
    grab_failures: int = 0
    fail_texts: list[list[str]] = field(default_factory=list)
    setpoints: int = 0

    @classmethod
    def start(cls, latest: list[Any], state: Any, origin: GeodeticOrigin) -> _Client:
        n = len(latest)
        return cls(latest, state, np.zeros(n, bool),
                   np.array([_pose(m, origin) for m in latest]),
                   np.zeros(n, bool), np.zeros(n), np.zeros(n))

    def stuck_report(self, links: list[Link]) -> str:
        modes = [getattr(lk.last.get("HEARTBEAT"), "custom_mode", -1) for lk in links]
        return (f"latched {self.latched}; status {self.state.status}; "
                f"notes {self.state.notes[-6:]}; grab failures {self.fail_texts}; "
                f"poses {np.round(self.poses, 3).tolist()}; modes {modes}")

    def read(self, links: list[Link]) -> None:
        """Positions and the gripper's ACKs (a refusal counted, with the boat's last text)."""
        for k, lk in enumerate(links):
            while (msg := lk.poll()) is not None:
                if msg.get_type() == "GLOBAL_POSITION_INT":
                    self.latest[k] = msg
                elif msg.get_type() == "COMMAND_ACK" and msg.command == CMD_DO_GRIPPER:
                    self.grab_pending[k] = False
                    if msg.result == 0:
                        self.latched[k] = True
                    else:
                        self.grab_failures += 1
                        self.fail_texts.append(lk.texts[-1:])

    def command(self, links: list[Link], t: float, v: np.ndarray, ready: np.ndarray,
                targets: np.ndarray, ecfg: EngagementConfig) -> None:
        """Each free boat's setpoint, or a grab (held still while it is pending)."""
        poses, latest = self.poses, self.latest
        for k, lk in enumerate(links):
            if self.latched[k]:
                continue
            if self.grab_pending[k] and t - self.grab_sent_s[k] < GRAB_RETRY_S:
                lk.velocity_ned(0.0, 0.0)  # hold still while the latch is pending
                continue
            d = float(np.hypot(*(poses[k, :2] - targets[k, :2])))
            h = abs(float(wrap_angle_rad(poses[k, 2] - targets[k, 2])))
            p13 = d <= ecfg.capture_distance_m and h <= ecfg.heading_tolerance_rad
            still = latest[k].vx == 0 and latest[k].vy == 0
            self.stalled_s[k] = self.stalled_s[k] + CONTROL_PERIOD_S if (p13 and still) else 0.0
            # (re)try; an ACK can be lost under load. Fallback: NOTES P13 holds and the
            # boat has stopped for 1 s (the planner withholds "ready" until it is
            # within latch_distance_m, which latency can prevent)
            if ready[k] or self.grab_pending[k] or self.stalled_s[k] >= 1.0:
                lk.velocity_ned(0.0, 0.0)
                lk.mav.command_long_send(lk.target, 1, CMD_DO_GRIPPER, 0, 1, 1,
                                         0, 0, 0, 0, 0)
                self.grab_pending[k] = True
                self.grab_sent_s[k] = t
            else:
                lk.velocity_ned(float(v[k, 1]), float(v[k, 0]))  # ENU -> NED
                self.setpoints += 1


def _check_latched_on_target(srv: SimulatorServer, n: int) -> float:
    """Every boat latched near its target, none into the hull; the sim time it took."""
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
        return float(w.time_s)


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
            _bring_up(srv, links, tracker)
            obj_msg = tracker.wait("GLOBAL_POSITION_INT")
            obj_pose = _pose(obj_msg, origin)
            targets = np.array([
                [*body_to_world_point(obj_pose, t[:2]), wrap_angle_rad(obj_pose[2] + t[2])]
                for t in TARGETS_BODY
            ])
            hull_world = body_to_world_point(obj_pose, cfg.object.hull.vertices_m)
            latest = [lk.wait("GLOBAL_POSITION_INT") for lk in links]
            ecfg = _engagement_config(cfg)
            state = _start(cfg, ecfg, np.array([_pose(m, origin) for m in latest]), targets,
                           hull_world)
            for k, lk in enumerate(links):
                sel.register(lk.conn.port, selectors.EVENT_READ, k)
            client = _Client.start(latest, state, origin)
            next_ctrl = max(m.time_boot_ms for m in latest) / 1000.0
            next_hb = 0.0
            # The budget is sim time (a loaded machine slows the world, not the boats); the
            # wall-clock limit only keeps a wedged run from hanging the suite.
            hang_guard = time.monotonic() + WALL_HANG_GUARD_S
            while not client.latched.all():
                t_now = max(m.time_boot_ms for m in client.latest) / 1000.0
                if t_now > SIM_BUDGET_S:
                    raise AssertionError(f"not latched by {SIM_BUDGET_S} s of sim time: "
                                         + client.stuck_report(links))
                if time.monotonic() > hang_guard:
                    raise AssertionError(f"wedged: sim time {t_now:.1f} s after "
                                         f"{WALL_HANG_GUARD_S} s wall: "
                                         + client.stuck_report(links))
                sel.select(0.002)
                client.read(links)
                if time.monotonic() >= next_hb:  # 5 Hz wall: the GCS heartbeat
                    for lk in links:
                        lk.heartbeat()
                    next_hb = time.monotonic() + 0.2
                t = max(m.time_boot_ms for m in client.latest) / 1000.0
                if t < next_ctrl:
                    continue
                next_ctrl = t + CONTROL_PERIOD_S
                client.poses = np.array([_pose(m, origin) for m in client.latest])
                v, ready, client.state = engagement_step(client.state, t, client.poses,
                                                         client.latched, hull_world, targets)
                client.command(links, t, v, ready, targets, ecfg)
            assert client.grab_failures <= 2, client.fail_texts
            assert client.setpoints > 100
            sim_t = _check_latched_on_target(srv, n)
            assert sim_t < SIM_BUDGET_S + 1.0
            counters = srv.counters
            for v_cfg in cfg.vessels:
                assert counters[v_cfg.name]["setpoints_accepted"] > 20
        finally:
            sel.close()
            for lk in [*links, tracker]:
                lk.close()

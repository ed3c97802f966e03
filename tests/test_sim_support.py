"""Helpers shared by the simulator tests (no tests here): a polling pymavlink client and
config builders. Everything waits with deadlines; nothing sleeps for something pollable."""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil

from asv_interface import mavlink_vocab as vocab
from asv_interface.config import MissionConfig, load_config, parse_config
from asv_interface.frames import GeodeticOrigin, e7_to_degrees
from asv_interface.mavlink_vocab import ROVER_MODE_NUMBERS
from vehicle_sim.mavlink_server import SimulatorServer

REPO = Path(__file__).resolve().parents[1]
# The autopilot's wire semantics are checked with the paper's ideal vessels, whose motion is
# exact (speed at once, eq. 2); the realistic (ArduPilot) model has its own tests
# (test_sim_realistic.py, test_sitl_traces.py) and drives every mission test.
PAPER_TOML = REPO / "configs" / "paper_ideal.toml"
GCS_SYSID = 255
GCS_COMPID = 190

MODE_MANUAL = ROVER_MODE_NUMBERS["MANUAL"]
MODE_HOLD = ROVER_MODE_NUMBERS["HOLD"]
MODE_GUIDED = ROVER_MODE_NUMBERS["GUIDED"]
MODE_INITIALISING = ROVER_MODE_NUMBERS["INITIALISING"]
CMD_DO_SET_MODE = vocab.MAV_CMD_DO_SET_MODE
CMD_DO_GRIPPER = vocab.MAV_CMD_DO_GRIPPER
CMD_ARM = vocab.MAV_CMD_COMPONENT_ARM_DISARM
CMD_SET_MESSAGE_INTERVAL = vocab.MAV_CMD_SET_MESSAGE_INTERVAL
CMD_REQUEST_MESSAGE = vocab.MAV_CMD_REQUEST_MESSAGE
MASK_VELOCITY_ONLY = vocab.TYPE_MASK_VELOCITY_ONLY
MASK_VELOCITY_YAW = vocab.TYPE_MASK_VELOCITY_YAW
MASK_VELOCITY_YAW_RATE = vocab.TYPE_MASK_VELOCITY_YAW_RATE


def paper_config() -> MissionConfig:
    return load_config(PAPER_TOML)


def modified_config(edit: Callable[[dict[str, Any]], None]) -> MissionConfig:
    """The paper config with its raw TOML dict edited in place by ``edit``."""
    raw = copy.deepcopy(paper_config().raw)
    edit(raw)
    return parse_config(raw, source="<test>")


@contextmanager
def running_server(cfg: MissionConfig | None = None, **kw: Any) -> Iterator[SimulatorServer]:
    kw.setdefault("base_port", 0)
    kw.setdefault("startup_delay_s", 0.5)
    srv = SimulatorServer(cfg or paper_config(), **kw)
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()
    assert not srv.running
    assert srv.errors == [], srv.errors


class Link:
    """A GCS-side MAVLink connection to one simulated system (pymavlink udpout)."""

    def __init__(self, port: int, *, sysid: int = GCS_SYSID, compid: int = GCS_COMPID,
                 target: int = 1) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=compid
        )
        self.mav = self.conn.mav
        self.target = target
        self.texts: list[str] = []
        self.last: dict[str, Any] = {}

    def close(self) -> None:
        self.conn.close()

    def heartbeat(self) -> None:
        self.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID

    def _record(self, msg: Any) -> None:
        t = msg.get_type()
        self.last[t] = msg
        if t == "STATUSTEXT":
            self.texts.append(msg.text)

    def poll(self, timeout: float = 0.0) -> Any | None:
        msg = self.conn.recv_match(blocking=timeout > 0, timeout=timeout)
        if msg is not None:
            self._record(msg)
        return msg

    def drain(self) -> None:
        while self.poll() is not None:
            pass

    def wait(self, mtype: str | tuple[str, ...], cond: Callable[[Any], bool] | None = None,
             timeout: float = 5.0, keepalive: bool = False) -> Any:
        """The next message of ``mtype`` satisfying ``cond`` (AssertionError on timeout)."""
        types = (mtype,) if isinstance(mtype, str) else mtype
        deadline = time.monotonic() + timeout
        next_hb = 0.0
        while True:
            now = time.monotonic()
            if now > deadline:
                raise AssertionError(f"no {types} within {timeout} s")
            if keepalive and now >= next_hb:
                self.heartbeat()
                next_hb = now + 0.2
            msg = self.poll(timeout=min(0.05, max(0.001, deadline - now)))
            if msg is not None and msg.get_type() in types and (cond is None or cond(msg)):
                return msg

    def wait_text(self, needle: str, timeout: float = 5.0, since: int = 0) -> str:
        """A STATUSTEXT containing ``needle`` among those received from index ``since`` on
        (already received ones count: texts often arrive with the ACK)."""
        deadline = time.monotonic() + timeout
        seen = since
        while True:
            for t in self.texts[seen:]:
                if needle in t:
                    return t
            seen = len(self.texts)
            if time.monotonic() > deadline:
                raise AssertionError(f"no STATUSTEXT containing {needle!r}; got {self.texts}")
            self.poll(timeout=0.05)

    def command(self, cmd: int, *params: float, timeout: float = 3.0,
                target: int | None = None) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(self.target if target is None else target, 1, cmd, 0, *p)
        ack = self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout=timeout)
        return int(ack.result)

    def set_mode(self, mode: int) -> int:
        return self.command(CMD_DO_SET_MODE, 1, mode)

    def arm(self, force: bool = False) -> int:
        return self.command(CMD_ARM, 1, 21196 if force else 0)

    def velocity_ned(self, vn: float, ve: float, *, frame: int = 1,
                     mask: int = MASK_VELOCITY_ONLY, yaw: float = 0.0,
                     yaw_rate: float = 0.0) -> None:
        self.mav.set_position_target_local_ned_send(
            0, self.target, 1, frame, mask, 0, 0, 0, vn, ve, 0, 0, 0, 0, yaw, yaw_rate)

    def set_interval(self, msg_id: int, hz: float) -> int:
        return self.command(CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def wait_mode(self, mode: int, timeout: float = 5.0) -> Any:
        return self.wait("HEARTBEAT", lambda m: m.custom_mode == mode, timeout=timeout)

    def wait_ready(self, srv: SimulatorServer, timeout: float = 10.0) -> None:
        """Heartbeat until the boat accepts arming (its start-up delay is over), then arm."""
        deadline = time.monotonic() + timeout
        while True:
            self.heartbeat()
            if self.arm() == 0:
                return
            if time.monotonic() > deadline:
                raise AssertionError("arming never accepted")
            self.wait("HEARTBEAT", timeout=2.0)


def world_xy_from_gpi(msg: Any, origin: GeodeticOrigin) -> np.ndarray:
    """GLOBAL_POSITION_INT -> world ENU [x, y] (m)."""
    enu = origin.enu_from_geodetic(e7_to_degrees(msg.lat), e7_to_degrees(msg.lon),
                                   msg.alt / 1000.0)
    return np.array([enu[0], enu[1]])


def wait_until(pred: Callable[[], bool], timeout: float, poll: Callable[[], None] | None = None,
               what: str = "condition") -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} not reached within {timeout} s")
        if poll is not None:
            poll()
        else:
            time.sleep(0.005)


def wait_sim_time(srv: SimulatorServer, t_s: float, link: Link | None = None,
                  timeout: float = 30.0, keepalive: bool = True) -> None:
    """Poll until the server's simulation clock reaches ``t_s`` (heartbeating on ``link``)."""
    deadline = time.monotonic() + timeout
    next_hb = 0.0
    while srv.sim_time_s < t_s:
        now = time.monotonic()
        if now > deadline:
            raise AssertionError(f"sim time {srv.sim_time_s:.2f} < {t_s} after {timeout} s")
        if link is not None:
            if keepalive and now >= next_hb:
                link.heartbeat()
                next_hb = now + 0.2
            link.poll(timeout=0.01)
        else:
            time.sleep(0.005)


def angle_diff(a: float, b: float) -> float:
    return (a - b + math.pi) % (2 * math.pi) - math.pi

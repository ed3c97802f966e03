"""One command codec for both transports (gcs.command_codec): the same command leaves the
simulated autopilot in the same state whether it went in-process or over MAVLink on
127.0.0.1 to the bundled simulator (every command type, with and without a gripper)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
import pytest

from asv_interface.config import MissionConfig
from gcs.command_codec import (
    LatchWithoutGripper,
    RejectCommand,
    RunCommandLong,
    SendHeadingSpeed,
    SendThrottle,
    SendVelocity,
    command_outcome,
    encode,
)
from gcs.transport_inproc import InProcessTransport
from gcs.transport_mavlink import MavlinkFleetTransport
from gcs.vessel import (
    AddressedCommand,
    ArmCommand,
    GripperCommand,
    HeadingSpeedCommand,
    ModeCommand,
    ThrustCommand,
    VelocityCommand,
)
from vehicle_sim.autopilot import RoverAutopilot
from vehicle_sim.mavlink_server import SimulatorServer

pytestmark = pytest.mark.integration

try:
    from tests.test_sim_support import modified_config
except ImportError:  # pragma: no cover
    from test_sim_support import modified_config  # type: ignore[no-redef]

NO_GRIPPER = 3  # asv4 holds on by thrust alone


def config(gripper: str) -> MissionConfig:
    def edit(raw: dict[str, Any]) -> None:
        raw["sim"]["gripper"] = gripper
        raw["vessels"][NO_GRIPPER]["has_gripper"] = False

    return modified_config(edit)


# --- the codec on its own ------------------------------------------------------------------------
def test_every_command_has_one_wire_action() -> None:
    cfg = config("servo")
    v, bare = cfg.vessels[0], cfg.vessels[NO_GRIPPER]
    fast = encode(VelocityCommand(np.array([30.0, 40.0])), v)
    assert isinstance(fast, SendVelocity)
    assert math.hypot(fast.north_mps, fast.east_mps) == pytest.approx(v.max_speed_mps)
    assert fast.north_mps / fast.east_mps == pytest.approx(40.0 / 30.0)  # direction kept
    assert encode(VelocityCommand(np.array([math.nan, 0.0])), v) is None
    hs = encode(HeadingSpeedCommand(math.pi, -99.0), v)
    assert isinstance(hs, SendHeadingSpeed)
    assert hs.yaw_ned_rad == pytest.approx(-math.pi / 2) and hs.speed_mps == -v.max_speed_mps
    assert encode(HeadingSpeedCommand(math.inf, 1.0), v) is None
    full = encode(ThrustCommand(1e9), v)
    assert isinstance(full, SendThrottle) and full.z == 1000
    assert encode(ThrustCommand(math.nan), v) == encode(ThrustCommand(0.0), v)
    assert isinstance(encode(ModeCommand("GUIDED"), v), RunCommandLong)
    assert isinstance(encode(ModeCommand("warp"), v), RejectCommand)
    assert encode(ArmCommand(False), v) == RunCommandLong(ArmCommand(False), 400, (0.0, 0.0))
    assert encode(GripperCommand(True), v) == RunCommandLong(GripperCommand(True), 211,
                                                             (1.0, 1.0))
    assert encode(GripperCommand(True), bare) == LatchWithoutGripper(True)
    with pytest.raises(TypeError):
        encode("stop", v)


def test_outcomes_of_acknowledged_commands() -> None:
    v = config("servo").vessels[0]
    grab = encode(GripperCommand(True), v)
    release = encode(GripperCommand(False), v)
    assert isinstance(grab, RunCommandLong) and isinstance(release, RunCommandLong)
    assert command_outcome(grab, 0).latched is True
    assert command_outcome(release, 0).latched is False
    refused = command_outcome(grab, 4, "Gripper grab failed: too far")
    assert refused.latched is None and refused.note == "Gripper grab failed: too far"
    arm = encode(ArmCommand(True), v)
    disarm = encode(ArmCommand(False), v)
    assert isinstance(arm, RunCommandLong) and isinstance(disarm, RunCommandLong)
    assert command_outcome(arm, 0).ready_to_arm is True and command_outcome(arm, 0).confirm
    assert command_outcome(arm, 4).ready_to_arm is False
    assert command_outcome(arm, None, attempts=3).ready_to_arm is None  # never answered
    assert command_outcome(disarm, 4).ready_to_arm is None
    assert command_outcome(disarm, 4).note == "disarm refused (result 4)"


# --- both transports, the same resulting state ---------------------------------------------------
def autopilot_state(ap: RoverAutopilot) -> dict[str, Any]:
    """What a command leaves behind in a simulated autopilot (time-independent parts)."""
    t = ap.guided_target
    target = None if t is None else (
        t.kind, t.speed_mps, *t.velocity_enu_mps.tolist(),
        t.heading_enu_rad if t.kind == "heading" else 0.0)
    return {"mode": ap.mode, "armed": ap.armed, "target": target,
            "rc3": ap.channel_pwm(3), "rc1": ap.channel_pwm(1),
            "gripper_servo": ap.gripper_servo(), "world_latched": ap.world.is_latched(ap.index)}


def vessel_view(state: Any) -> list[tuple[Any, ...]]:
    """What the ground station believes of each vessel."""
    return [(v.mode, v.armed, v.latched, v.ready_to_arm) for v in state.vessels]


def same(a: Any, b: Any) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return (isinstance(b, list | tuple) and len(a) == len(b)
                and all(same(x, y) for x, y in zip(a, b, strict=True)))
    if isinstance(a, float) or isinstance(b, float):
        return isinstance(b, int | float) and abs(float(a) - float(b)) < 1e-4  # float32 wire
    return bool(a == b)


class Pair:
    """The in-process transport and the MAVLink transport against the bundled simulator,
    both on the same config, both fed the same commands."""

    def __init__(self, cfg: MissionConfig) -> None:
        self.cfg = cfg
        self.inproc = InProcessTransport(cfg)
        self.server = SimulatorServer(cfg, speedup=1.0, base_port=0, host="127.0.0.1",
                                      startup_delay_s=0.0).start()
        ports = self.server.ports()
        self.mavlink = MavlinkFleetTransport(
            cfg, connections={v.name: f"udpout:127.0.0.1:{ports[v.name]}" for v in cfg.vessels},
            tracker_connection=f"udpout:127.0.0.1:{ports['tracker']}")
        assert self.mavlink.wait_for_links(5.0) == []

    def close(self) -> None:
        self.mavlink.close()
        self.server.stop()

    def sim_states(self) -> list[dict[str, Any]]:
        return self.server.call(lambda: [autopilot_state(ap) for ap in self.server.autopilots])

    def step(self, commands: Sequence[AddressedCommand],
             check: Callable[[list[dict[str, Any]]], bool] = lambda s: True,
             timeout_s: float = 6.0) -> list[dict[str, Any]]:
        """Apply ``commands`` to both; wait until the simulator's autopilots are where the
        in-process ones are (setpoints re-sent meanwhile, as the mission does each tick)."""
        self.inproc.apply(commands)
        want = [autopilot_state(ap) for ap in self.inproc.autopilots]
        assert check(want), want
        # the addressed vessels in full; the others' mode and arming only (in the simulator
        # time passes: GUIDED targets and RC overrides of earlier steps time out there)
        addressed = {i for i, _ in commands}

        def relevant(states: list[dict[str, Any]], view: list[tuple[Any, ...]]) -> list[Any]:
            return [(s, v) if i in addressed else (s["mode"], s["armed"], v)
                    for i, (s, v) in enumerate(zip(states, view, strict=True))]

        deadline = time.monotonic() + timeout_s
        while True:
            self.mavlink.apply(commands)
            got = self.sim_states()
            if same(relevant(want, vessel_view(self.inproc.observe())),
                    relevant(got, vessel_view(self.mavlink.observe()))):
                return want
            if time.monotonic() > deadline:
                pytest.fail(f"over MAVLink {got} / {vessel_view(self.mavlink.observe())}; "
                            f"in-process {want} / {vessel_view(self.inproc.observe())}")
            time.sleep(0.02)


@pytest.fixture(params=["servo", "sensing"])
def pair(request: pytest.FixtureRequest) -> Iterator[Pair]:
    p = Pair(config(request.param))
    try:
        yield p
    finally:
        p.close()
    assert not p.server.errors


def test_both_transports_leave_the_same_state(pair: Pair) -> None:
    n = len(pair.cfg.vessels)
    everyone = range(n)
    s = pair.step([(i, ModeCommand("GUIDED")) for i in everyone],
                  lambda s: all(a["mode"] == 15 for a in s))
    s = pair.step([(i, ArmCommand(True)) for i in everyone], lambda s: all(a["armed"] for a in s))
    # velocity (capped at the vessel's max speed), heading + speed astern, no target
    s = pair.step([(0, VelocityCommand(np.array([-0.3, 0.4]))),
                   (1, HeadingSpeedCommand(2.0, -0.5)),
                   (2, VelocityCommand(np.array([10.0, 0.0])))],
                  lambda s: (s[0]["target"][0] == "velocity" and s[1]["target"][0] == "heading"
                             and s[1]["target"][1] < 0 and s[3]["target"] is None))
    # MANUAL and a thrust -> throttle
    pair.step([(2, ModeCommand("MANUAL"))], lambda s: s[2]["mode"] == 0)
    s = pair.step([(2, ThrustCommand(0.5 * pair.cfg.vessels[2].forward_thrust_limit_n))],
                  lambda s: s[2]["rc3"] > 1500)
    # a mode that does not exist: nothing sent, the reason is the vessel's status text
    pair.step([(1, ModeCommand("WARP"))])
    for t in (pair.inproc, pair.mavlink):
        assert "unknown Rover mode" in t.observe().vessels[1].status_text
    # grippers: the servo kind grabs (ACCEPTED) out of reach too; the sensing kind refuses;
    # a vessel without a gripper holds on by thrust: latched at once, nothing sent
    s = pair.step([(0, GripperCommand(True)), (NO_GRIPPER, GripperCommand(True))])
    view = vessel_view(pair.inproc.observe())
    assert view[NO_GRIPPER][2] is True and s[NO_GRIPPER]["gripper_servo"] is None
    assert view[0][2] is (pair.cfg.sim.gripper == "servo")
    if pair.cfg.sim.gripper == "sensing":
        # the in-process status is there at once; over MAVLink the refusal's STATUSTEXT
        # follows the "grabbing" one (polled, the commands re-sent as the mission would)
        assert pair.inproc.observe().vessels[0].status_text.startswith("Gripper grab failed")
        deadline = time.monotonic() + 6.0
        while not pair.mavlink.observe().vessels[0].status_text.startswith("Gripper grab failed"):
            assert time.monotonic() < deadline, pair.mavlink.observe().vessels[0].status_text
            time.sleep(0.02)
    pair.step([(0, GripperCommand(False)), (NO_GRIPPER, GripperCommand(False))])
    assert not any(v[2] for v in vessel_view(pair.inproc.observe()))
    pair.step([(i, ArmCommand(False)) for i in everyone],
              lambda s: not any(a["armed"] for a in s))

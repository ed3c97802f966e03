"""VesselCommands (COMMAND_LONG/ACK, retry, timeout, refusals) and VesselParams."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest

from asv_interface.mavlink_vocab import (
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_GRIPPER,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
)
from gcs.commands import VesselCommands
from gcs.link import VesselLink
from gcs.params import VesselParams
from tests.test_link_fakes import (
    FakeAutopilot,
    poll,
    refuse,
    silent,
    silent_then_accept,
)

pytestmark = pytest.mark.integration


@pytest.fixture
def pair() -> Iterator[tuple[FakeAutopilot, VesselLink]]:
    fake = FakeAutopilot(sysid=2)
    link = VesselLink(fake.connection, target_sysid=2, name="asv2", heartbeat_hz=20.0)
    fake.wait_for_gcs()
    yield fake, link
    link.close()
    fake.close()


def cmds(link: VesselLink, **kw: Any) -> VesselCommands:
    args = {"timeout_s": 0.15, "retries": 2}
    args.update(kw)
    return VesselCommands(link, **args)


def test_set_mode_sends_custom_mode_and_gets_ack(pair: tuple[FakeAutopilot, VesselLink]) -> None:
    fake, link = pair
    r = cmds(link).set_mode("GUIDED")
    assert r.accepted and r.result == 0 and r.attempts == 1 and not r.timed_out
    (m,) = fake.commands(MAV_CMD_DO_SET_MODE)
    assert (m.target_system, m.target_component) == (2, 1)
    assert m.param1 == 1.0 and m.param2 == 15.0 and m.confirmation == 0
    assert m.get_srcSystem() == 255 and m.get_srcComponent() == 190


def test_arm_gripper_and_stream_commands_parameters(
        pair: tuple[FakeAutopilot, VesselLink]) -> None:
    fake, link = pair
    c = cmds(link)
    assert c.arm(True).accepted and c.arm(False).accepted
    assert c.gripper(True).accepted and c.gripper(False).accepted
    assert c.set_message_interval(33, 20.0).accepted
    assert c.request_message(49).accepted is False  # the fake has no origin: FAILED
    arm, disarm = fake.commands(MAV_CMD_COMPONENT_ARM_DISARM)
    assert (arm.param1, arm.param2, disarm.param1) == (1.0, 0.0, 0.0)
    grab, release = fake.commands(MAV_CMD_DO_GRIPPER)
    assert (grab.param1, grab.param2, release.param2) == (1.0, 1.0, 0.0)
    (interval,) = fake.commands(MAV_CMD_SET_MESSAGE_INTERVAL)
    assert interval.param1 == 33 and interval.param2 == pytest.approx(50000.0)
    (req,) = fake.commands(MAV_CMD_REQUEST_MESSAGE)
    assert req.param1 == 49


def test_retry_with_confirmation_then_ack(pair: tuple[FakeAutopilot, VesselLink]) -> None:
    fake, link = pair
    fake.handlers[MAV_CMD_COMPONENT_ARM_DISARM] = silent_then_accept(2)
    r = cmds(link, retries=3).arm(True)
    assert r.accepted and r.attempts == 3
    assert [m.confirmation for m in fake.commands(MAV_CMD_COMPONENT_ARM_DISARM)] == [0, 1, 2]


def test_timeout_is_reported(pair: tuple[FakeAutopilot, VesselLink]) -> None:
    fake, link = pair
    fake.handlers[MAV_CMD_DO_SET_MODE] = silent()
    t0 = time.monotonic()
    r = cmds(link, timeout_s=0.1, retries=2).set_mode("HOLD")
    elapsed = time.monotonic() - t0
    assert r.timed_out and not r.accepted and r.result is None and r.attempts == 3
    assert 0.28 < elapsed < 1.0
    assert len(fake.commands(MAV_CMD_DO_SET_MODE)) == 3
    assert "no response after 3 tries" in r.describe()


def test_refusal_carries_statustext(pair: tuple[FakeAutopilot, VesselLink]) -> None:
    fake, link = pair
    fake.handlers[MAV_CMD_COMPONENT_ARM_DISARM] = refuse("Arm: Gyros/Accels inconsistent")
    r = cmds(link).arm(True)
    assert not r.accepted and r.result == 4 and r.attempts == 1  # a refusal is not retried
    assert r.status_text == "Arm: Gyros/Accels inconsistent"
    assert r.describe() == "arm/disarm: FAILED (Arm: Gyros/Accels inconsistent)"


def test_refusal_statustext_arriving_after_the_ack(
        pair: tuple[FakeAutopilot, VesselLink]) -> None:
    fake, link = pair
    fake.handlers[MAV_CMD_DO_SET_MODE] = refuse("Flight mode change failed", text_after_ack=True)
    r = cmds(link).set_mode("GUIDED")
    assert not r.accepted and r.status_text == "Flight mode change failed"


def test_refusal_with_chunked_statustext(pair: tuple[FakeAutopilot, VesselLink]) -> None:
    fake, link = pair
    text = "Gripper grab failed: " + "vessel is too far from the hull, 1.3 m > 0.3 m"
    fake.handlers[MAV_CMD_DO_GRIPPER] = refuse(text, text_after_ack=True)
    r = cmds(link).gripper(True)
    assert not r.accepted and r.status_text == text


def test_in_progress_then_accepted(pair: tuple[FakeAutopilot, VesselLink]) -> None:
    fake, link = pair

    def slow(f: FakeAutopilot, m: Any) -> None:
        f.ack(m, MAV_RESULT_IN_PROGRESS)
        time.sleep(0.1)
        f.ack(m, MAV_RESULT_IN_PROGRESS)
        time.sleep(0.1)
        f.ack(m, MAV_RESULT_ACCEPTED)

    fake.handlers[MAV_CMD_DO_GRIPPER] = slow
    r = cmds(link, timeout_s=0.15, retries=0).gripper(True)
    assert r.accepted and r.attempts == 1


def test_ack_addressed_to_another_gcs_is_ignored(pair: tuple[FakeAutopilot, VesselLink]) -> None:
    fake, link = pair

    def other(f: FakeAutopilot, m: Any) -> None:
        f.ack(m, MAV_RESULT_ACCEPTED, target_system=200)

    fake.handlers[MAV_CMD_DO_SET_MODE] = other
    r = cmds(link, timeout_s=0.1, retries=0).set_mode("HOLD")
    assert r.timed_out


def test_cancel_pending_aborts_a_wait(pair: tuple[FakeAutopilot, VesselLink]) -> None:
    fake, link = pair
    fake.handlers[MAV_CMD_COMPONENT_ARM_DISARM] = silent()
    c = cmds(link, timeout_s=5.0, retries=3)
    out: list[Any] = []
    th = threading.Thread(target=lambda: out.append(c.arm(True)))
    th.start()
    poll(lambda: fake.commands(MAV_CMD_COMPONENT_ARM_DISARM), what="arm sent")
    t0 = time.monotonic()
    c.cancel_pending()
    th.join(2.0)
    assert time.monotonic() - t0 < 0.5
    assert out[0].cancelled and not out[0].accepted and not out[0].timed_out
    # the next command works normally
    fake.handlers.pop(MAV_CMD_COMPONENT_ARM_DISARM)
    assert c.arm(True).accepted


def test_setpoint_senders(pair: tuple[FakeAutopilot, VesselLink]) -> None:
    fake, link = pair
    c = cmds(link)
    c.send_velocity_ned(0.5, -1.5)
    c.send_manual_control(1500, y=-20)
    sp = poll(lambda: fake.messages("SET_POSITION_TARGET_LOCAL_NED"), what="setpoint")[0]
    assert (sp.target_system, sp.target_component, sp.coordinate_frame) == (2, 1, 1)
    assert sp.type_mask == 3527 and sp.vx == 0.5 and sp.vy == -1.5
    mc = poll(lambda: fake.messages("MANUAL_CONTROL"), what="manual control")[0]
    assert (mc.target, mc.z, mc.y, mc.x, mc.r) == (2, 1000, -20, 0, 0)  # z clamped
    assert c.setpoints_sent == 1 and c.manual_controls_sent == 1


# --- parameters -------------------------------------------------------------------------------
def test_param_get_set_and_refused_set(pair: tuple[FakeAutopilot, VesselLink]) -> None:
    fake, link = pair
    fake.param_table = {"GRIP_ENABLE": 0.0, "RC3_DZ": 30.0, "RO_VALUE": 7.0}
    p = VesselParams(link, timeout_s=0.15, retries=1)
    v = p.get("RC3_DZ")
    assert v is not None and v.value == 30.0 and v.index == 1 and v.count == 3
    r = p.set("GRIP_ENABLE", 1.0)
    assert r.ok and r.value == 1.0 and fake.param_table["GRIP_ENABLE"] == 1.0
    bad = p.set("RO_VALUE", 3.0)  # the vehicle keeps 7: not confirmed
    assert not bad.ok and bad.value == 7.0 and bad.attempts == 2
    assert p.get("NOPE") is None


def test_param_fetch_all_re_requests_missing(pair: tuple[FakeAutopilot, VesselLink]) -> None:
    fake, link = pair
    fake.param_table = {f"P{i:02d}": float(i) for i in range(10)}
    fake.param_drop_indices = {2, 7}
    p = VesselParams(link)
    allp = p.fetch_all(timeout_s=3.0, idle_s=0.15)
    assert sorted(allp) == sorted(fake.param_table)
    assert allp["P07"].value == 7.0
    reads = [m for m in fake.messages("PARAM_REQUEST_READ")]
    assert sorted(m.param_index for m in reads) == [2, 7]

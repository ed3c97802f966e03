"""The MAVLink vocabulary (asv_interface/mavlink_vocab.py) comes from pymavlink; these are
the wire values ArduPilot and common.xml give them, checked once here."""

from __future__ import annotations

from asv_interface import mavlink_vocab as v


def test_the_values_on_the_wire() -> None:
    assert (v.MAV_CMD_DO_SET_MODE, v.MAV_CMD_DO_GRIPPER, v.MAV_CMD_COMPONENT_ARM_DISARM,
            v.MAV_CMD_SET_MESSAGE_INTERVAL, v.MAV_CMD_REQUEST_MESSAGE,
            v.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN) == (176, 211, 400, 511, 512, 246)
    assert (v.MAV_RESULT_ACCEPTED, v.MAV_RESULT_FAILED, v.MAV_RESULT_IN_PROGRESS) == (0, 4, 5)
    assert (v.MAV_FRAME_LOCAL_NED, v.MAV_FRAME_BODY_OFFSET_NED) == (1, 9)
    assert (v.TYPE_MASK_VELOCITY_ONLY, v.TYPE_MASK_VELOCITY_YAW,
            v.TYPE_MASK_VELOCITY_YAW_RATE) == (3527, 2503, 1479)
    assert (v.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, v.MAV_MODE_FLAG_SAFETY_ARMED) == (1, 128)


def test_the_rover_mode_table_is_rover_4s() -> None:
    assert v.ROVER_MODE_NUMBERS == {
        "MANUAL": 0, "ACRO": 1, "STEERING": 3, "HOLD": 4, "LOITER": 5, "FOLLOW": 6,
        "SIMPLE": 7, "DOCK": 8, "CIRCLE": 9, "AUTO": 10, "RTL": 11, "SMART_RTL": 12,
        "GUIDED": 15, "INITIALISING": 16}
    assert {n: k for k, n in v.ROVER_MODE_NUMBERS.items()} == v.ROVER_MODE_NAMES


def test_result_names() -> None:
    assert [v.MAV_RESULT_NAMES[k] for k in range(7)] == [
        "ACCEPTED", "TEMPORARILY_REJECTED", "DENIED", "UNSUPPORTED", "FAILED", "IN_PROGRESS",
        "CANCELLED"]

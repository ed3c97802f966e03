"""The ATTITUDE check's finite test without _finite's loop decides every value as
_finite does (plain floats and ints, non-finite, huge ints, strings, None, complex)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from gcs.telemetry_checks import _finite, telemetry_problem

ODD = [0.0, -0.0, 1.5, float("nan"), float("inf"), -float("inf"), 1, True, 10**400, "1.0",
       "x", None, b"1", 3 + 0j]


def _reference(msg: SimpleNamespace) -> str:  # the check as it was written before
    if not _finite(msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed, msg.yawspeed):
        return "ATTITUDE: non-finite angle or rate"
    if abs(msg.yaw) > 2 * math.pi + 1e-3 or abs(msg.roll) > math.pi + 1e-3 \
            or abs(msg.pitch) > math.pi + 1e-3:
        return "ATTITUDE: angle out of range"
    if abs(msg.yawspeed) > 20.0:
        return "ATTITUDE: yaw rate out of range"
    return ""


def _outcome(f: object, msg: SimpleNamespace) -> str:
    try:
        return str(f(msg))  # type: ignore[operator]
    except Exception as exc:  # the cache turns an exception into "<type>: <name>"
        return type(exc).__name__


@pytest.mark.parametrize("field", ["roll", "yaw", "yawspeed"])
@pytest.mark.parametrize("value", ODD, ids=repr)
@pytest.mark.parametrize("first", [0.0, float("nan"), "1.0"], ids=repr)
def test_attitude_check_is_unchanged(field: str, value: object, first: object) -> None:
    fields = dict.fromkeys(("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"),
                           0.0)
    fields["pitch"] = first
    fields[field] = value
    msg = SimpleNamespace(get_type=lambda: "ATTITUDE", **fields)
    assert _outcome(telemetry_problem, msg) == _outcome(_reference, msg)

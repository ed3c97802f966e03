"""controllers.angles.wrap_angle_rad: one float is wrapped with float arithmetic, an array
with numpy; both give the same bits (the simulator relies on it for identical runs)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from controllers.angles import wrap_angle_rad


def _numpy_wrap(x: float) -> float:
    return float(np.pi - np.mod(np.pi - np.float64(x), 2.0 * np.pi))


@given(st.floats(allow_nan=False, allow_infinity=False)
       | st.floats(-20.0, 20.0) | st.sampled_from([math.pi, -math.pi, 0.0, -0.0, 2 * math.pi]))
def test_one_float_wraps_to_the_bits_numpy_gives(x: float) -> None:
    fast = wrap_angle_rad(x)
    assert type(fast) is float
    assert math.copysign(1.0, fast) == math.copysign(1.0, _numpy_wrap(x))
    assert fast == _numpy_wrap(x) or (math.isnan(fast) and math.isnan(_numpy_wrap(x)))
    assert float(wrap_angle_rad(np.array([x]))[0]) == fast or math.isnan(fast)


def test_the_range_is_minus_pi_exclusive_to_pi_inclusive() -> None:
    assert wrap_angle_rad(-math.pi) == math.pi and wrap_angle_rad(math.pi) == math.pi
    assert -math.pi < wrap_angle_rad(3 * math.pi / 2) < 0.0

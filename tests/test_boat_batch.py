"""The boats stepped as arrays give the one-boat step's floats, bit for bit (where numpy's
float64 functions are libm's: :mod:`tests.libm_support`)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.libm_support import assert_same_floats
from vehicle_sim.boat_model import SITL_MOTORBOAT, BoatState, HullParams, step_boats

hulls = st.one_of(st.just(SITL_MOTORBOAT), st.builds(
    HullParams, st.floats(1.0, 500.0), st.floats(1.0, 800.0), st.floats(1.0, 800.0),
    st.floats(0.01, 50.0), st.floats(0.3, 20.0), st.floats(0.05, 1.5), st.floats(0.0, 3.0)))
inputs = st.one_of(st.floats(-1.5, 1.5), st.sampled_from([0.0, -0.0, 1.0, -1.0, math.nan]))
boats = st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.floats(-7.0, 7.0),
                  st.floats(-20.0, 20.0), st.floats(-5.0, 5.0), st.floats(-3.0, 3.0),
                  inputs, inputs, hulls)


def _floats(boats: list[BoatState]) -> list[list[float]]:
    return [[float(getattr(b, k)) for k in ("x", "y", "theta", "u", "v", "r")] for b in boats]


@settings(max_examples=200, deadline=None)
@given(st.lists(boats, min_size=1, max_size=12), st.sampled_from([0.01, 0.02, 0.0025]),
       st.integers(1, 20))
def test_many_boats_step_as_one_boat_steps(spec: list[tuple], dt_s: float,  # type: ignore[type-arg, unused-ignore]
                                           steps: int) -> None:
    one = [BoatState(*s[:6]) for s in spec]
    many = [BoatState(*s[:6]) for s in spec]
    for _ in range(steps):
        for b, s in zip(one, spec, strict=True):
            b.step(s[6], s[7], s[8], dt_s)
        step_boats(many, [s[6] for s in spec], [s[7] for s in spec], [s[8] for s in spec],
                   dt_s)
        assert_same_floats(np.array(_floats(many)), np.array(_floats(one)))

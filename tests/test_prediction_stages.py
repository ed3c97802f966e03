"""predict_vessel_poses: the stages (every vessel at once) equal, bit for bit, the general
group-by-group form (issue 12: the prediction at 240 vessels, each seen at its own time)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.engagement import prediction
from controllers.engagement.prediction import predict_vessel_poses

_Args = tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
              np.ndarray]


def _both(args: _Args, step_s: float) -> tuple[np.ndarray, np.ndarray]:
    saved = prediction._FEW_GROUPS
    try:
        prediction._FEW_GROUPS = 0  # the stages whenever the times are in order
        staged = predict_vessel_poses(*args, step_s=step_s)
        prediction._FEW_GROUPS = 10**9  # always group by group
        general = predict_vessel_poses(*args, step_s=step_s)
    finally:
        prediction._FEW_GROUPS = saved
    return staged, general


@settings(max_examples=100, deadline=None)
@given(n=st.integers(1, 9), k=st.integers(1, 7), seed=st.integers(0, 2**32 - 1),
       shared=st.booleans(), step_s=st.sampled_from([0.01, 0.02, 0.05]))
def test_stages_equal_the_group_by_group_form(n: int, k: int, seed: int, shared: bool,
                                              step_s: float) -> None:
    rng = np.random.default_rng(seed)
    time_s = float(rng.uniform(0.5, 3.0))
    # command times in order, some equal or within the tolerance, some after time_s
    times = np.sort(np.concatenate([rng.uniform(time_s - 1.5, time_s + 0.1, k),
                                    [time_s - 0.3, time_s - 0.3 + 5e-7][: k % 3]]))
    vel = rng.normal(0.0, 1.0, (len(times), n, 2))
    vel[rng.random((len(times), n)) < 0.3] = 0.0  # zero commands: the vessel stays
    choices = rng.uniform(0.0, 1.2, 3)
    choices[0] = 0.0  # a vessel seen now: not moved, not wrapped
    lat = rng.choice(choices, n) if shared else rng.uniform(0.0, 1.2, n)
    lat = np.where(rng.random(n) < 0.2, time_s - times[0] + rng.choice([0.0, 5e-7]), lat)
    poses = np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-4.0, 4.0, n)])
    args: _Args = (poses, lat, time_s, times, vel, rng.uniform(0.5, 2.0, n),
            rng.uniform(0.5, 3.0, n), rng.uniform(0.2, 2.0, n))
    staged, general = _both(args, step_s)
    assert staged.tobytes() == general.tobytes()


def test_stages_with_commands_out_of_order_take_the_general_form() -> None:
    poses = np.zeros((3, 3))
    args: _Args = (poses, np.array([0.2, 0.3, 0.4]), 1.0, np.array([0.9, 0.5]),
            np.ones((2, 3, 2)), np.full(3, 2.0), np.full(3, 1.4), np.ones(3))
    staged, general = _both(args, 0.01)
    assert staged.tobytes() == general.tobytes()
    assert np.all(staged[:, 0] > 0.0)

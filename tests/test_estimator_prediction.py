"""gcs.mission_estimator: the object predicted a round trip ahead reads only the commands
that can act from the observed time on (issue 12); the prediction is bit for bit the one
from the whole command log, also with equal times, a log out of time order, an empty
tail and round trips longer than the log (12 s: 240 commands at 20 Hz)."""

from __future__ import annotations

import numpy as np

from asv_interface.config import load_config
from controllers.object_dynamics import predict_object_state
from gcs.mission import Mission
from gcs.vessel import ObjectState
from tests.conftest import PAPER_CONFIG


def _whole_log(m: Mission, obj: ObjectState, t: float) -> tuple[bytes, bytes]:
    """What the prediction was with every row of the log (d24c3da)."""
    est, c = m.estimator, m.cfg.object
    log = est._accel_log
    pose, vel = predict_object_state(
        obj.pose_world, obj.velocity_world, np.array([a for a, _ in log]),
        np.array([b for _, b in log]), t - est.rtt_s, t, c.damping_linear_per_s,
        c.damping_angular_per_s, step_s=min(0.02, m.cfg.mission.control_period_s),
        literal_damping=c.literal_damping)
    return pose.tobytes(), vel.tobytes()


def test_prediction_from_the_tail_of_the_log_is_the_whole_logs() -> None:
    cfg = load_config(PAPER_CONFIG)
    assert cfg.manipulation.latency_compensation
    rng = np.random.default_rng(7)
    obj = ObjectState(0.0, np.array([1.0, -2.0, 0.3]), np.array([0.2, 0.1, -0.05]))
    for case in range(36):
        m = Mission(cfg)
        est = m.estimator
        t = 50.0
        for k in range(int(rng.integers(1, 260))):  # over the log's length too
            if case % 7 == 3 and k == 5:
                t -= 0.3  # out of time order once
            elif not (case % 5 == 0 and k % 3 == 0):  # else: two commands at one time
                t += float(rng.choice([0.05, 0.05, 0.01, 0.1]))
            est.note_command(t, rng.normal(size=3) * 0.01)
        now = t + float(rng.choice([0.0, 0.02, 0.05, 0.3]))
        for rtt in (1e-4, 0.004, 0.05, now - t, 0.2, 12.0):
            if rtt <= 0:
                continue
            est.rtt_s = rtt
            got = est.predicted(obj, now)
            assert (got.pose_world.tobytes(), got.velocity_world.tobytes()) == _whole_log(
                m, obj, now), (case, rtt)

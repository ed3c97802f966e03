"""The simulator's pacing: a starved simulator slips, it never bursts to catch up.

A burst would run the boats on seconds of sim time while the ground station had only a few
milliseconds of wall time to answer (seen as 0.5 m hull intrusions of the demo at speedup
10 on a loaded machine); real boats never outrun the ground station's clock that way.
"""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from vehicle_sim.pacing import MAX_LAG_SIM_S, steps_due

DT_S = 0.01


@given(speedup=st.sampled_from([1.0, 3.0, 10.0, 50.0]),
       stall_s=st.floats(0.0, 5.0), max_steps=st.integers(1, 50))
def test_after_a_stall_the_sim_runs_at_most_the_allowed_lag_ahead_of_real_time(
        speedup: float, stall_s: float, max_steps: int) -> None:
    period = DT_S / speedup
    now, next_wall = 100.0, 100.0
    # the process is starved for stall_s of wall time, then the loop spins with the host
    # giving it only 0.1 ms of wall time per pass for a while
    now += stall_s
    sim_run = 0.0
    wall_after = 0.0
    for _ in range(2000):
        steps, next_wall = steps_due(now, next_wall, period, max_steps, speedup)
        assert 0 <= steps <= max_steps
        sim_run += steps * DT_S
        now += 1e-4
        wall_after += 1e-4
    # what ran is what the wall clock allowed since the stall plus at most the lag (and
    # one step of rounding), never the stall's worth of sim time
    assert sim_run <= wall_after * speedup + MAX_LAG_SIM_S + 2 * DT_S


def test_a_small_deficit_is_caught_up_and_a_large_one_slips() -> None:
    steps, nxt = steps_due(10.0, 10.0 - 0.05 / 10.0, 0.001, 100, 10.0)
    assert 5 <= steps <= 6 and nxt > 10.0  # 0.05 s of sim behind: run, on time again
    steps, nxt = steps_due(10.0, 9.0, 0.001, 100, 10.0)
    assert steps == 1 and abs(nxt - 10.001) < 1e-9  # 10 s of sim behind: drop it


def test_a_sped_up_simulator_runs_at_real_time_while_the_gcs_lags() -> None:
    """At 10x a starved ground station would meet ten times its wall-clock latency in sim
    time; while its setpoint stream lags, the world runs at real time instead."""
    from vehicle_sim.pacing import GCS_LAG_SIM_S, GCS_STREAMING_SIM_S, effective_speedup

    assert effective_speedup(10.0, 100.0, 100.0 - GCS_LAG_SIM_S / 2) == 10.0
    assert effective_speedup(10.0, 100.0, 100.0 - 2 * GCS_LAG_SIM_S) == 1.0
    assert effective_speedup(10.0, 100.0, 100.0 - 2 * GCS_STREAMING_SIM_S) == 10.0
    assert effective_speedup(10.0, 100.0, None) == 10.0
    assert effective_speedup(0.5, 100.0, 99.0) == 0.5  # slowed down: never touched


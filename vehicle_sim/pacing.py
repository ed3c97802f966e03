"""Pacing of the simulator's loop: world steps against wall time / ``speedup``.

The MAVLink simulator (:mod:`vehicle_sim.mavlink_server`) steps the world at
``cfg.mission.dt_s`` of simulation time per step, paced to wall time / ``speedup``. If the
host cannot keep up, simulation time slips behind wall time instead of being skipped, and
it never bursts more than :data:`MAX_LAG_SIM_S` of simulation time to catch up (the sockets
are serviced every :data:`MAX_CATCHUP_SIM_S`). Sped up (``speedup`` > 1), the simulation
also never outruns the ground station: while the GCS streams setpoints and its newest one is
older than :data:`GCS_LAG_SIM_S` of sim time, the world runs at real time until the GCS
catches up (:func:`effective_speedup`). A real boat meets the GCS's wall-clock latency; at
10x a starved GCS would otherwise meet ten times that in sim time. Pure arithmetic, no clock
of its own.
"""

from __future__ import annotations

TELEMETRY_TICK_S = 0.02  # 50 Hz stream scheduler (sim time)
MAX_CATCHUP_SIM_S = 0.05  # sim time stepped per loop pass before I/O is serviced again
# Behind wall time x speedup by more than this much sim time, the simulation slips (drops the
# deficit) instead of bursting to catch up: a burst would run the boats on seconds of sim time
# while the ground station had only a few milliseconds to answer, which no real boat does.
MAX_LAG_SIM_S = 0.1
# Sped up: the GCS's newest setpoint older than this (sim time, 2 ticks at 20 Hz) while it
# streams (a setpoint within the last GCS_STREAMING_SIM_S) -> the world runs at real time.
GCS_LAG_SIM_S = 0.1
GCS_STREAMING_SIM_S = 1.0


def effective_speedup(speedup: float, sim_time_s: float,
                      last_setpoint_sim_s: float | None) -> float:
    """The speedup to run at now: ``speedup``, or 1 (real time) while a streaming ground
    station lags (its newest setpoint older than ``GCS_LAG_SIM_S``, younger than
    ``GCS_STREAMING_SIM_S``). Never slower than real time, so a GCS that stops streaming
    meets the boats' own timeouts as on the water.

    >>> effective_speedup(10.0, 5.0, 4.98)  # setpoints keep coming: full speed
    10.0
    >>> effective_speedup(10.0, 5.0, 4.7)   # 0.3 s of sim time without one: real time
    1.0
    >>> effective_speedup(10.0, 5.0, 2.0)   # not streaming (e.g. planning): full speed
    10.0
    >>> effective_speedup(1.0, 5.0, 4.7)
    1.0
    """
    if speedup <= 1.0 or last_setpoint_sim_s is None:
        return speedup
    age_s = sim_time_s - last_setpoint_sim_s
    return 1.0 if GCS_LAG_SIM_S < age_s < GCS_STREAMING_SIM_S else speedup


def steps_due(now_s: float, next_wall_s: float, period_s: float, max_steps: int,
              speedup: float) -> tuple[int, float]:
    """World steps to run now and the next step's wall deadline (monotonic seconds).

    A step is due every ``period_s`` of wall time (``dt_s / speedup``); at most ``max_steps``
    run before the sockets are serviced again; behind by more than ``MAX_LAG_SIM_S`` of sim
    time, the deficit is dropped (sim time slips) instead of being run in a burst.

    >>> n, nxt = steps_due(10.0, 9.995, 0.001, 5, 10.0)  # 0.05 s sim behind at 10x: catch up
    >>> n, round(nxt, 6)
    (5, 10.0)
    >>> n, nxt = steps_due(10.0, 9.5, 0.001, 5, 10.0)  # 5 s sim behind: slip, no burst
    >>> n, round(nxt, 6)
    (1, 10.001)
    """
    if now_s - next_wall_s > MAX_LAG_SIM_S / speedup:
        next_wall_s = now_s
    steps = 0
    while next_wall_s <= now_s and steps < max_steps:
        next_wall_s += period_s
        steps += 1
    return steps, next_wall_s


__all__ = ["MAX_CATCHUP_SIM_S", "MAX_LAG_SIM_S", "TELEMETRY_TICK_S", "steps_due"]

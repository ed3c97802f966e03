"""Pacing of the simulator's loop: world steps against wall time / ``speedup``.

The MAVLink simulator (:mod:`vehicle_sim.mavlink_server`) steps the world at
``cfg.mission.dt_s`` of simulation time per step, paced to wall time / ``speedup``. If the
host cannot keep up, simulation time slips behind wall time instead of being skipped, and
it never bursts more than :data:`MAX_LAG_SIM_S` of simulation time to catch up (the sockets
are serviced every :data:`MAX_CATCHUP_SIM_S`). Sped up (``speedup`` > 1), the simulation
also never outruns the ground station: while the GCS streams setpoints and its newest one is
older than :data:`GCS_LAG_SIM_S` of sim time, the world runs at real time until the GCS
catches up (:func:`effective_speedup`). The same while the GCS's setpoints are computed on
telemetry older than :data:`GCS_VIEW_LAG_SIM_S` (a GCS whose receive side fell behind keeps
streaming setpoints on time, but on a stale view: each setpoint carries the vehicle's
``time_boot_ms`` of the newest telemetry the GCS had when it sent it). A real boat meets the
GCS's wall-clock latency; at 10x a starved GCS would otherwise meet ten times that in sim
time. Pure arithmetic, no clock of its own.
"""

from __future__ import annotations

from typing import Any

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
# Sped up: the newest setpoint computed on telemetry older than this (sim time) -> real time.
# A GCS that keeps up sees telemetry one stream period (20-40 ms) plus its receive and tick
# latency (a few ms of wall time, x speedup) old: ~0.1 s at 10x. The 10x demo whose GCS fell
# 0.36 s of wall time behind on its receive side saw 3.6 s of sim time pass in one tick.
GCS_VIEW_LAG_SIM_S = 0.3
# ... for at most this long in a row (SetpointView): a receive backlog clears in well under
# a second of wall time; a stamp that stays stale is not one to wait for
GCS_VIEW_HOLD_MAX_SIM_S = 2.0


def effective_speedup(speedup: float, sim_time_s: float,
                      last_setpoint_sim_s: float | None,
                      setpoint_view_sim_s: float | None = None) -> float:
    """The speedup to run at now: ``speedup``, or 1 (real time) while a streaming ground
    station lags: its newest setpoint older than ``GCS_LAG_SIM_S`` (younger than
    ``GCS_STREAMING_SIM_S``), or computed on a view of the world (``setpoint_view_sim_s``:
    the sim time of the telemetry it was computed on, None: not known) older than
    ``GCS_VIEW_LAG_SIM_S``. Never slower than real time, so a GCS that stops streaming
    meets the boats' own timeouts as on the water.

    >>> effective_speedup(10.0, 5.0, 4.98)  # setpoints keep coming: full speed
    10.0
    >>> effective_speedup(10.0, 5.0, 4.7)   # 0.3 s of sim time without one: real time
    1.0
    >>> effective_speedup(10.0, 5.0, 2.0)   # not streaming (e.g. planning): full speed
    10.0
    >>> effective_speedup(1.0, 5.0, 4.7)
    1.0
    >>> effective_speedup(10.0, 5.0, 4.98, 4.9)  # on time, on telemetry 0.1 s old
    10.0
    >>> effective_speedup(10.0, 5.0, 4.98, 3.5)  # on time, on telemetry 1.5 s old
    1.0
    """
    if speedup <= 1.0 or last_setpoint_sim_s is None:
        return speedup
    age_s = sim_time_s - last_setpoint_sim_s
    if age_s >= GCS_STREAMING_SIM_S:
        return speedup
    if age_s > GCS_LAG_SIM_S:
        return 1.0
    view = setpoint_view_sim_s
    return 1.0 if view is not None and sim_time_s - view > GCS_VIEW_LAG_SIM_S else speedup


MAX_VIEW_LAG_SIM_S = 10.0  # an older "view" is not this GCS's (the link would have timed out)


def setpoint_view_sim_s(boot_time_s: float, time_boot_ms: Any, now_s: float) -> float | None:
    """The sim time of the telemetry a GCS setpoint was computed on: its ``time_boot_ms``
    read on the clock of an autopilot booted at ``boot_time_s`` (this ground station stamps
    its setpoints with the vehicle's ``time_boot_ms`` of the newest telemetry it had,
    ``gcs.link.VesselLink.setpoint_time_boot_ms``). None for 0 (not said), a value that is
    not an int, a time in the future (1 ms for rounding), or one more than
    ``MAX_VIEW_LAG_SIM_S`` old (e.g. another ground station's own uptime).

    >>> setpoint_view_sim_s(100.0, 4500, 105.0), setpoint_view_sim_s(100.0, 0, 105.0)
    (104.5, None)
    >>> setpoint_view_sim_s(100.0, 6000, 105.0), setpoint_view_sim_s(100.0, 1, 120.0)
    (None, None)
    """
    if type(time_boot_ms) is not int or time_boot_ms <= 0:
        return None
    view = boot_time_s + time_boot_ms / 1000.0
    if view > now_s + 0.001 or now_s - view > MAX_VIEW_LAG_SIM_S:
        return None
    return view


class SetpointView:
    """The oldest view (sim time of the telemetry used) among the stamped setpoints of the
    last ``GCS_LAG_SIM_S`` (any vessel's: a GCS behind on one link is behind), for
    :func:`effective_speedup`. A setpoint without a usable stamp changes nothing (it says
    nothing about the others). A stale view slows the simulation for at most
    ``GCS_VIEW_HOLD_MAX_SIM_S`` of sim time in a row; after that it counts again only once
    a fresh view has been seen: a stamp that is not this ground station's (another one's
    uptime) at a steady age would otherwise hold the simulation at real time for good, as
    would a telemetry rate too low for any view to be fresh.

    >>> sv = SetpointView()
    >>> sv.note(5.0, 0.0, 4000)
    >>> sv.current(5.05), sv.current(5.5)
    (4.0, None)
    >>> def stream(t0, t1, age):  # a setpoint every 0.1 s, its view ``age`` s old
    ...     for k in range(round((t1 - t0) / 0.1)):
    ...         t = t0 + 0.1 * k
    ...         sv.note(t, 0.0, round(1000 * (t - age)))
    ...         out = sv.current(t)
    ...     return None if out is None else round(out, 3)
    >>> stream(10.0, 11.5, 1.0), stream(11.5, 13.5, 1.0)  # 2 s of a steady 1 s age ...
    (10.3, None)
    >>> stream(13.5, 14.0, 0.05), stream(14.0, 14.5, 1.0)  # ... until a fresh view
    (13.75, 13.3)
    """

    def __init__(self) -> None:
        self._oldest: tuple[float, float] | None = None  # (sim time received, view)
        # the current stale episode's start (once it is GCS_VIEW_HOLD_MAX_SIM_S old, no
        # slowdown until a fresh view or a new stream starts another)
        self._stale_since_s: float | None = None
        self._last_note_s: float | None = None  # the newest stamped setpoint's sim time

    def note(self, now_s: float, boot_time_s: float, time_boot_ms: Any) -> None:
        view = setpoint_view_sim_s(boot_time_s, time_boot_ms, now_s)
        if view is None:
            return
        last, self._last_note_s = self._last_note_s, now_s
        fresh = now_s - view <= GCS_VIEW_LAG_SIM_S
        if fresh or (last is not None and now_s - last > GCS_STREAMING_SIM_S):
            # a fresh view, or a new stream (none for a while): a new episode
            self._stale_since_s = None
        if not fresh and self._stale_since_s is None:
            self._stale_since_s = now_s
        old = self._oldest
        if old is None or now_s - old[0] > GCS_LAG_SIM_S or view <= old[1]:
            self._oldest = (now_s, view)

    def current(self, now_s: float) -> float | None:
        old, since = self._oldest, self._stale_since_s
        if (old is None or now_s - old[0] > GCS_LAG_SIM_S
                or (since is not None and now_s - since > GCS_VIEW_HOLD_MAX_SIM_S)):
            return None
        return old[1]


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


__all__ = ["GCS_VIEW_HOLD_MAX_SIM_S", "GCS_VIEW_LAG_SIM_S", "MAX_CATCHUP_SIM_S", "MAX_LAG_SIM_S",
           "TELEMETRY_TICK_S", "SetpointView", "effective_speedup", "setpoint_view_sim_s",
           "steps_due"]

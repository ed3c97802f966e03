"""The vessels' part of :meth:`gcs.transport_mavlink.MavlinkFleetTransport.observe`: each
vessel's :class:`gcs.vessel.VesselState` from its link's telemetry cache (all at once:
:func:`gcs.telemetry_fleet.fleet_views`) and its channel's ground-station state (latch
belief, ready to arm, notes, reboots seen, round trip; :class:`gcs.vessel_channel.VesselChannel`).

- ``latched``: the channel's belief; until this ground station has commanded the gripper
  itself (a ``gcs run --resume`` over a latched fleet), the gripper servo's output where
  telemetry shows it.
- ``status_text``: the autopilot's latest STATUSTEXT, or the channel's note when that is
  newer (a refusal the transport noted).
- ``telemetry_age_s``: :func:`telemetry_ages_s`; ``link_healthy``: that age within
  ``gcs.link_timeout_s``, or a message within ``LINK_MIN_WALL_S`` of wall time.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from gcs.telemetry_fleet import fleet_views
from gcs.vessel import VesselState, make_vessel_state
from gcs.vessel_channel import VesselChannel, servo_closed

if TYPE_CHECKING:
    from gcs.mission_clock import MissionClock

# A link is lost after gcs.link_timeout_s of mission time, but never on less than this much
# wall time: at speedup 10, 1.5 s of simulation is 150 ms, within a busy host's scheduling
# noise for the receive loop (real boats run at speedup 1, where the timeout is larger)
LINK_MIN_WALL_S = 0.5


def telemetry_ages_s(channels: Sequence[VesselChannel], wall_s: Sequence[float],
                     clock: MissionClock, speedup: float, t: float) -> list[float]:
    """How long each vessel has been silent, in mission time (the one clock), given each
    one's wall seconds since its last message.

    Against real boats (speedup 1) that is wall time since its last message. Against a
    sped-up simulator, mission time is the simulator's own clock (the transport's
    ``mission_time``), so a vessel is silent only if the simulation has moved on without
    it: a starved simulator (every clock stopped together) is not a lost link, and one
    silent for ``SIMULATOR_SILENT_WALL_S`` of wall time is (the clock falls back to the wall).
    """
    if speedup <= 1.0 or not clock.anchored:
        return [w * speedup for w in wall_s]
    return [w * speedup if vt is None else max(0.0, t - vt)
            for w, vt in zip(wall_s, (ch.vehicle_time_s() for ch in channels), strict=True)]


def vessel_states(channels: Sequence[VesselChannel], now: float, t: float, *,
                  clock: MissionClock, speedup: float, link_timeout_s: float
                  ) -> tuple[VesselState, ...]:
    """Every vessel's state at monotonic ``now`` (mission time ``t``): see the module
    docstring."""
    views = fleet_views([ch.link.telemetry for ch in channels], now)
    wall = [ch.link.seconds_since_last_message(now) for ch in channels]
    ages = telemetry_ages_s(channels, wall, clock, speedup, t)
    states: list[VesselState] = []
    append, make = states.append, make_vessel_state
    for ch, pose, vel, mode, armed, servo_us, last, age_s, wall_s in zip(
            channels, views.poses, views.velocities, views.modes, views.armed,
            views.servo_outputs_us, views.last_status_texts, ages, wall, strict=True):
        with ch.lock:
            latched, ready, note = ch.latched, ch.ready_to_arm, ch.note
            boots = ch.boot_count
            commanded = ch.gripper_commanded
        memo, vcfg = ch.servo_memo, ch.vcfg
        if memo is not None and memo[0] is servo_us and memo[1] is vcfg:
            servo = memo[2]
        else:
            servo = servo_closed(servo_us, vcfg)
            ch.servo_memo = (servo_us, vcfg, servo)
        if not commanded and servo is not None:
            # a ground station started over a latched fleet (gcs run --resume) learns
            # the grippers' state from their servos until it commands them itself
            latched = servo
        if last is None:
            text = "" if note is None else note[1]
        elif note is not None and note[0] >= last.time:
            text = note[1]
        else:
            text = last.text
        append(make(ch.index, ch.name, t, pose, np.zeros(2) if vel is None else vel, mode,
                    armed, latched, age_s <= link_timeout_s or wall_s <= LINK_MIN_WALL_S,
                    ready or armed, text, age_s, boots, ch.rtt_s(), servo))
    return tuple(states)


__all__ = ["LINK_MIN_WALL_S", "telemetry_ages_s", "vessel_states"]

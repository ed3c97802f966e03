"""The per-vessel engagement state machine: tracking step, missed passes, back-offs, bounds
("Passes" in :mod:`controllers.engagement`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from controllers.engagement.geometry import _in_cone, _p13
from controllers.engagement.link import LinkHistory
from controllers.engagement.state import EngagementState
from controllers.engagement.tracking import _track
from controllers.hull import ConvexHull

REPLAN_CAP_FACTOR = 5  # new paths (any reason) per vessel at most this x max_passes


def _previous_speeds(state: EngagementState) -> np.ndarray:
    """The speed each vessel was commanded at the last step (0 before the first)."""
    n = len(state.max_speed_mps)
    link = state.link
    if link is None or len(link.cmd_v) == 0:
        return np.zeros(n)
    return np.hypot(link.cmd_v[-1][:, 0], link.cmd_v[-1][:, 1])


def _track_fleet(
    state: EngagementState,
    t_plan: float,
    poses: np.ndarray,
    latched: np.ndarray,
    hull: ConvexHull,
    link: LinkHistory,
) -> tuple[EngagementState, np.ndarray, np.ndarray, list[int]]:
    """One tracking step for every free vessel, and its engagement state machine:

    ``planned`` -> ``approaching`` (on its path; ``holding`` while its schedule waits) ->
    ready to latch; a vessel that ends its run without being ready (``missed``), or that has
    no collision-free path close to the hull (``stuck``), is ``backing_off``: astern on its
    own heading until ``backoff_distance_m`` from the hull, then ``retrying`` (a new pass).
    A vessel with no path further out holds its heading and tries planning again every
    ``retry_interval_s``. Passes are bounded by ``max_passes`` (then ``failed``).
    No vessel is ever left without something to do, and none is sent a zero velocity:
    stops and waits are heading holds (the mission sends them as such).
    """
    cfg = state.config
    n = len(poses)
    v_cmd = np.zeros((n, 2))
    ready = np.zeros(n, bool)
    progress = list(state.progress_s)
    status = list(state.status)
    astern = [0.0] * n
    next_try = list(state.next_try_s) if len(state.next_try_s) == n else [-math.inf] * n
    events = list(state.events)
    misses = list(state.misses) if len(state.misses) == n else [0] * n
    ready_since = (list(state.ready_since_s) if len(state.ready_since_s) == n
                   else [math.nan] * n)
    run_on = link.run_on_s(cfg)
    prev = _previous_speeds(state)
    step_s = float(link.tick_t[-1] - link.tick_t[-2]) if len(link.tick_t) >= 2 else None
    new_pass: list[int] = []

    def move(i: int, new: str, why: str) -> None:
        if status[i] != new:
            events.append((i, new, why))
        status[i] = new

    d_hulls = np.atleast_1d(hull.signed_distance_m(poses[:, :2])) if n else np.zeros(0)
    for i in range(n):
        if latched[i]:
            status[i] = "latched"
            continue
        if status[i] == "failed":
            continue
        plan = state.plans[i]
        d_hull = float(d_hulls[i])
        if status[i] == "backing_off":
            if d_hull >= cfg.backoff_distance_m:
                move(i, "retrying", f"{d_hull:.1f} m off the hull: new pass")
                new_pass.append(i)
            else:
                astern[i] = cfg.backoff_speed_mps
            continue
        if plan is None:
            ok, _ = _p13(poses[i], state.targets_world[i], cfg)
            ready[i] = ok and _in_cone(poses[i], hull, cfg)
            if ready[i]:
                continue
            if d_hull < cfg.backoff_distance_m:
                if status[i] != "backing_off":
                    misses[i] += 1
                move(i, "backing_off", f"no collision-free path {d_hull:.2f} m from the hull")
                astern[i] = cfg.backoff_speed_mps
            elif t_plan >= next_try[i]:
                misses[i] += 1
                next_try[i] = t_plan + cfg.retry_interval_s
                move(i, "retrying", "no collision-free path yet: planning again")
                new_pass.append(i)
            continue
        v, s, cross, herr, u, to_stop = _track(
            plan, poses[i], progress[i], t_plan, float(state.max_speed_mps[i]),
            float(state.min_turn_radius_m[i]), float(state.heading_gain_K_u[i]), hull, cfg,
            run_on, float(prev[i]), step_s)
        progress[i] = s
        ok, dist = _p13(poses[i], plan.target, cfg)
        ok = ok and _in_cone(poses[i], hull, cfg)
        near = plan.path.stop_back_m + cfg.latch_distance_m
        if cfg.vessel_response == "ardupilot":  # the boat cannot stop on the spot: grab early
            near = max(near, cfg.terminal_speed_mps * (state.latency_estimate_s
                                                       + 3.0 * cfg.control_period_s))
        arrived = float(plan.s_ref(t_plan)) >= plan.path.length_m - near
        if ok and (dist <= near or to_stop <= cfg.latch_distance_m or (u <= 1e-9 and arrived)):
            if math.isnan(ready_since[i]):
                ready_since[i] = t_plan
            if t_plan - ready_since[i] <= cfg.grab_timeout_s:
                ready[i] = True
                move(i, "ready", f"{dist:.2f} m from the attachment point")
                if cfg.vessel_response == "ardupilot":
                    # a boat told to stop brakes and drifts back: it keeps creeping onto
                    # the hull until the grab closes (its run ends short of the hull) ...
                    v_cmd[i] = v
                    if u <= 1e-9 and to_stop <= cfg.brake_zone_m:
                        # ... and at its stop point it is held off the hull: below
                        # ATC_STOP_SPEED (0.1 m/s) a zero speed target stops controlling
                        # and the hull coasts on (quadratic drag barely slows it)
                        astern[i] = cfg.brake_astern_mps
                # ideal vessels stop at once: the grab reaches them where predicted
                continue
            ready_since[i] = math.nan
            events.append((i, "missed", f"not latched {cfg.grab_timeout_s:g} s after it was "
                                        "ready (the grab failed or did not hold)"))
            status[i] = "missed"
            misses[i] += 1
            move(i, "backing_off", f"astern to {cfg.backoff_distance_m:g} m off the hull")
            astern[i] = cfg.backoff_speed_mps
            continue
        ready_since[i] = math.nan
        remaining = plan.path.length_m - s
        r_commit = cfg.turn_radius_margin * float(state.min_turn_radius_m[i]) + 0.3
        off_path = abs(cross) > cfg.replan_cross_track_m or abs(herr) > cfg.replan_heading_rad
        misaligned = (
            s >= plan.path.s_terminal
            and remaining > r_commit
            and (abs(cross) > cfg.abort_cross_track_m or abs(herr) > cfg.abort_heading_rad)
        )
        # ArduPilot boats cannot stop on the spot: one that is still well off its final line
        # close to the hull will not make the latch; it backs off before it gets there
        path_left = remaining - plan.path.stop_back_m
        # (what can still be corrected shrinks with the distance left)
        late_off = (cfg.vessel_response == "ardupilot" and s >= plan.path.s_terminal
                    and cfg.latch_distance_m < to_stop and path_left <= cfg.late_abort_m
                    and (abs(herr) > 3.0 * cfg.heading_tolerance_rad
                         or abs(cross) > cfg.capture_distance_m + 0.5 * path_left))
        if to_stop <= cfg.latch_distance_m or late_off:
            # at the end of its run but not ready (e.g. a heading the latch would refuse):
            # back off and go round again
            where = "close to the hull, " if late_off else ""
            events.append((i, "missed", f"{where}{dist:.2f} m from the attachment point, "
                                        f"heading {math.degrees(abs(herr)):.0f} deg and "
                                        f"{abs(cross):.2f} m off the path"))
            status[i] = "missed"
            misses[i] += 1
            move(i, "backing_off", f"astern to {cfg.backoff_distance_m:g} m off the hull")
            astern[i] = cfg.backoff_speed_mps
            continue
        if (off_path or misaligned) and remaining > r_commit:
            why = (f"{abs(cross):.2f} m off its path" if abs(cross) > cfg.abort_cross_track_m
                   else f"heading {math.degrees(abs(herr)):.0f} deg off its path")
            move(i, "retrying", why + ": new pass")
            new_pass.append(i)
            continue
        if cfg.vessel_response == "ardupilot" and u <= 1e-9 and to_stop <= cfg.brake_zone_m:
            astern[i] = cfg.brake_astern_mps  # held off the hull, as above
        move(i, "approaching" if u > 1e-9 or arrived else "holding",
             f"pass {state.passes[i]}: {plan.path.description}" if u > 1e-9 or arrived
             else "waiting for the vessels ahead")
        v_cmd[i] = v
    state = dataclasses.replace(state, progress_s=tuple(progress), status=tuple(status),
                                astern_speed_mps=tuple(astern), next_try_s=tuple(next_try),
                                events=tuple(events), misses=tuple(misses),
                                ready_since_s=tuple(ready_since))
    return state, v_cmd, ready, new_pass


def _bound_passes(state: EngagementState) -> EngagementState:
    """A vessel past ``max_passes`` passes has failed (the mission stops with the reason)."""
    cfg = state.config
    status = list(state.status)
    notes = dict(state.failure_notes)
    events = list(state.events)
    misses = state.misses if len(state.misses) == len(status) else (0,) * len(status)
    for i, (k, m) in enumerate(zip(state.passes, misses, strict=True)):
        if status[i] in ("latched", "failed"):
            continue
        if m >= cfg.max_passes:
            notes[i] = f"not latched after {m} failed passes (max_passes = {cfg.max_passes})"
        elif k > REPLAN_CAP_FACTOR * cfg.max_passes:
            notes[i] = f"re-planned {k} times without latching"
        else:
            continue
        status[i] = "failed"
        events.append((i, "failed", notes[i]))
    return dataclasses.replace(state, status=tuple(status), failure_notes=tuple(notes.items()),
                               events=tuple(events))


def _with_events(state: EngagementState, old: EngagementState) -> EngagementState:
    """Add an event for every status change this step that has none yet (planning)."""
    events = list(state.events)
    have = {(i, k) for i, k, _ in events}
    for i, (a, b) in enumerate(zip(old.status, state.status, strict=False)):
        if a == b or (i, b) in have or b == "latched":
            continue
        plan = state.plans[i] if i < len(state.plans) else None
        if b == "planned" and plan is not None:
            why = f"pass {state.passes[i]}: {plan.path.description}"
        elif b == "stuck":
            why = "no collision-free path"
        else:
            why = ""
        events.append((i, b, why))
    return dataclasses.replace(state, events=tuple(events))

"""The per-vessel engagement state machine: tracking step, missed passes, back-offs, bounds
("Passes" in :mod:`controllers.engagement`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from controllers.engagement.config import EngagementConfig
from controllers.engagement.docking_paths import _Plan
from controllers.engagement.fleet_tracking import _track_vessels, _Tracked, table_for
from controllers.engagement.geometry import _in_cone, _in_cone_many, _p13, _p13_many
from controllers.engagement.link import LinkHistory
from controllers.engagement.state import EngagementState
from controllers.engagement.track_table import TrackTable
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
    fs = _FleetStep.start(state, n)
    prev = _previous_speeds(state)
    step_s = float(link.tick_t[-1] - link.tick_t[-2]) if len(link.tick_t) >= 2 else None
    d_hulls = np.atleast_1d(hull.signed_distance_m(poses[:, :2])) if n else np.zeros(0)
    on_plan = [i for i in range(n) if not latched[i] and state.plans[i] is not None
               and fs.status[i] not in ("failed", "backing_off")]
    tb = table_for(state)
    op = _on_plan_rows(state, on_plan, poses, t_plan, hull, link.run_on_s(cfg), prev, step_s,
                       tb, fs.progress)
    rows: dict[int, _Row] = {}
    settled: set[int] = set()
    if op is not None:
        keep = _settled(state, op, tb, fs.status)
        settled = _apply_settled(fs, op, keep, cfg)
        rows = _rows(op, ~keep)
    for i in range(n):
        if i in settled:
            continue
        if latched[i]:
            fs.status[i] = "latched"
            continue
        if fs.status[i] == "failed":
            continue
        plan = state.plans[i]
        d_hull = float(d_hulls[i])
        if fs.status[i] == "backing_off":
            _step_backing_off(fs, i, d_hull, cfg)
        elif plan is None:
            _step_without_path(fs, i, poses[i], state.targets_world[i], d_hull, t_plan, hull,
                               cfg)
        else:
            _step_on_plan(fs, state, i, plan, t_plan, rows[i])
    state = dataclasses.replace(state, progress_s=tuple(fs.progress), status=tuple(fs.status),
                                astern_speed_mps=tuple(fs.astern),
                                next_try_s=tuple(fs.next_try), events=tuple(fs.events),
                                misses=tuple(fs.misses), ready_since_s=tuple(fs.ready_since),
                                track_table=tb)
    return state, fs.v_cmd, fs.ready, fs.new_pass


_Row = tuple[np.ndarray, float, float, float, float, float, float, bool, float]


@dataclass(frozen=True)
class _OnPlan:
    """The tracker's output for the vessels on a plan (arrays over ``idx``), and whether
    each is ready by NOTES P13 and the latch's cone, with its distance to the attachment
    point."""

    idx: np.ndarray
    tr: _Tracked
    ok: np.ndarray
    dist: np.ndarray


def _on_plan_rows(
    state: EngagementState,
    idx: list[int],
    poses: np.ndarray,
    t_plan: float,
    hull: ConvexHull,
    run_on_s: float,
    prev: np.ndarray,
    step_s: float | None,
    tb: TrackTable,
    progress: list[float],
) -> _OnPlan | None:
    """The vessels on a plan, all tracked at once (None: no vessel on a plan)."""
    if not idx:
        return None
    tr = _track_vessels(state, idx, poses, [progress[i] for i in idx], t_plan, hull,
                        run_on_s, prev, step_s, tb)
    ok, dist = _p13_many(poses[idx], tb.target[idx], state.config)
    ok &= _in_cone_many(poses[idx], hull, state.config)
    return _OnPlan(np.asarray(idx, np.int64), tr, ok, dist)


def _rows(op: _OnPlan, which: np.ndarray) -> dict[int, _Row]:
    """Per vessel of ``op`` (mask ``which``): ``(v, s, cross_track, heading_error, speed,
    to_stop, s_ref now, ready, distance to the attachment point)`` for :func:`_step_on_plan`."""
    r = np.flatnonzero(which)
    tr = op.tr
    cols = zip(tr.s[r].tolist(), tr.cross[r].tolist(), tr.heading_err[r].tolist(),
               tr.u[r].tolist(), tr.to_stop[r].tolist(), tr.s_ref_now[r].tolist(),
               op.ok[r].tolist(), op.dist[r].tolist(), strict=True)
    return {i: (tr.v[k], *c) for k, i, c in zip(r.tolist(), op.idx[r].tolist(), cols,
                                                 strict=True)}


def _settled(state: EngagementState, op: _OnPlan, tb: TrackTable,
             status: list[str]) -> np.ndarray:
    """Which vessels of ``op`` :func:`_step_on_plan` would only keep on their way in the
    status they have (``approaching`` / ``holding``: not ready, no missed run, no new pass,
    no event), decided as arrays with its tests in the same arithmetic."""
    cfg = state.config
    tr, idx = op.tr, op.idx
    s, cross, herr, u, to_stop = tr.s, np.abs(tr.cross), np.abs(tr.heading_err), tr.u, tr.to_stop
    length, stop_back, s_term = tb.length_m[idx], tb.stop_back_m[idx], tb.s_terminal[idx]
    ardupilot = cfg.vessel_response == "ardupilot"
    near = stop_back + cfg.latch_distance_m
    if ardupilot:
        near = np.maximum(near, cfg.terminal_speed_mps * (state.latency_estimate_s
                                                          + 3.0 * cfg.control_period_s))
    arrived = tr.s_ref_now >= length - near
    moving = u > 1e-9
    ready = op.ok & ((op.dist <= near) | (to_stop <= cfg.latch_distance_m)
                     | (~moving & arrived))
    remaining = length - s
    r_commit = cfg.turn_radius_margin * state.min_turn_radius_m[idx] + 0.3
    off_path = (cross > cfg.replan_cross_track_m) | (herr > cfg.replan_heading_rad)
    misaligned = ((s >= s_term) & (remaining > r_commit)
                  & ((cross > cfg.abort_cross_track_m) | (herr > cfg.abort_heading_rad)))
    path_left = length - s - stop_back
    late_off = (ardupilot & (s >= s_term) & (cfg.latch_distance_m < to_stop)
                & (path_left <= cfg.late_abort_m)
                & ((herr > 3.0 * cfg.heading_tolerance_rad)
                   | (cross > cfg.capture_distance_m + 0.5 * path_left)))
    missed = (to_stop <= cfg.latch_distance_m) | late_off
    new_pass = (off_path | misaligned) & (remaining > r_commit)
    now = np.array([status[i] for i in idx.tolist()])
    same = np.where(moving | arrived, now == "approaching", now == "holding")
    return ~ready & ~missed & ~new_pass & same


def _apply_settled(fs: _FleetStep, op: _OnPlan, keep: np.ndarray,
                   cfg: EngagementConfig) -> set[int]:
    """What :func:`_step_on_plan` does for the vessels :func:`_settled` found (``keep``):
    progress, not ready, the command (held off the hull at a stop point), all at once."""
    r = np.flatnonzero(keep)
    ii = op.idx[r].tolist()
    fs.v_cmd[op.idx[r]] = op.tr.v[r]
    for i, s in zip(ii, op.tr.s[r].tolist(), strict=True):
        fs.progress[i] = s
        fs.ready_since[i] = math.nan
    if cfg.vessel_response == "ardupilot":
        brake = (op.tr.u[r] <= 1e-9) & (op.tr.to_stop[r] <= cfg.brake_zone_m)
        for i in op.idx[r[brake]].tolist():
            fs.astern[i] = cfg.brake_astern_mps
    return set(ii)


@dataclass
class _FleetStep:
    """What one tracking step decides per vessel (filled in place, vessel by vessel)."""

    v_cmd: np.ndarray  # (n, 2) world m/s
    ready: np.ndarray  # (n,) ready to latch
    progress: list[float]
    status: list[str]
    astern: list[float]
    next_try: list[float]
    events: list[tuple[int, str, str]]
    misses: list[int]
    ready_since: list[float]
    new_pass: list[int]

    @staticmethod
    def start(state: EngagementState, n: int) -> _FleetStep:
        def per_vessel(values: tuple, default: float | int) -> list:
            return list(values) if len(values) == n else [default] * n

        return _FleetStep(
            np.zeros((n, 2)), np.zeros(n, bool), list(state.progress_s), list(state.status),
            [0.0] * n, per_vessel(state.next_try_s, -math.inf), list(state.events),
            per_vessel(state.misses, 0), per_vessel(state.ready_since_s, math.nan), [])

    def move(self, i: int, new: str, why: str) -> None:
        """Vessel ``i`` goes to status ``new`` (an event if that is a change)."""
        if self.status[i] != new:
            self.events.append((i, new, why))
        self.status[i] = new

    def missed(self, i: int, why: str, cfg: EngagementConfig) -> None:
        """A missed pass: counted, and the vessel backs off astern."""
        self.events.append((i, "missed", why))
        self.status[i] = "missed"
        self.misses[i] += 1
        self.move(i, "backing_off", f"astern to {cfg.backoff_distance_m:g} m off the hull")
        self.astern[i] = cfg.backoff_speed_mps


def _step_backing_off(fs: _FleetStep, i: int, d_hull: float, cfg: EngagementConfig) -> None:
    """Astern until ``backoff_distance_m`` off the hull, then a new pass."""
    if d_hull >= cfg.backoff_distance_m:
        fs.move(i, "retrying", f"{d_hull:.1f} m off the hull: new pass")
        fs.new_pass.append(i)
    else:
        fs.astern[i] = cfg.backoff_speed_mps


def _step_without_path(
    fs: _FleetStep,
    i: int,
    pose: np.ndarray,
    target: np.ndarray,
    d_hull: float,
    t_plan: float,
    hull: ConvexHull,
    cfg: EngagementConfig,
) -> None:
    """A vessel with no collision-free path: ready if it happens to be, else it backs off
    when near the hull, or plans again every ``retry_interval_s``."""
    ok, _ = _p13(pose, target, cfg)
    fs.ready[i] = ok and _in_cone(pose, hull, cfg)
    if fs.ready[i]:
        return
    if d_hull < cfg.backoff_distance_m:
        if fs.status[i] != "backing_off":
            fs.misses[i] += 1
        fs.move(i, "backing_off", f"no collision-free path {d_hull:.2f} m from the hull")
        fs.astern[i] = cfg.backoff_speed_mps
    elif t_plan >= fs.next_try[i]:
        fs.misses[i] += 1
        fs.next_try[i] = t_plan + cfg.retry_interval_s
        fs.move(i, "retrying", "no collision-free path yet: planning again")
        fs.new_pass.append(i)


def _step_on_plan(
    fs: _FleetStep,
    state: EngagementState,
    i: int,
    plan: _Plan,
    t_plan: float,
    row: _Row,
) -> None:
    """A vessel on its path: ready (or a missed grab), a missed run, a new pass after a
    deviation, or on its way (``approaching``; ``holding`` while its schedule waits)."""
    cfg = state.config
    v, s, cross, herr, u, to_stop, s_ref_now, ok, dist = row
    fs.progress[i] = s
    near = plan.path.stop_back_m + cfg.latch_distance_m
    if cfg.vessel_response == "ardupilot":  # the boat cannot stop on the spot: grab early
        near = max(near, cfg.terminal_speed_mps * (state.latency_estimate_s
                                                   + 3.0 * cfg.control_period_s))
    arrived = s_ref_now >= plan.path.length_m - near
    if ok and (dist <= near or to_stop <= cfg.latch_distance_m or (u <= 1e-9 and arrived)):
        _step_ready(fs, i, t_plan, v, u, to_stop, dist, cfg)
        return
    fs.ready_since[i] = math.nan
    remaining = plan.path.length_m - s
    r_commit = cfg.turn_radius_margin * float(state.min_turn_radius_m[i]) + 0.3
    off_path = abs(cross) > cfg.replan_cross_track_m or abs(herr) > cfg.replan_heading_rad
    misaligned = (
        s >= plan.path.s_terminal
        and remaining > r_commit
        and (abs(cross) > cfg.abort_cross_track_m or abs(herr) > cfg.abort_heading_rad)
    )
    late_off = _late_off_line(plan, s, cross, herr, to_stop, cfg)
    if to_stop <= cfg.latch_distance_m or late_off:
        # at the end of its run but not ready (e.g. a heading the latch would refuse):
        # back off and go round again
        where = "close to the hull, " if late_off else ""
        fs.missed(i, f"{where}{dist:.2f} m from the attachment point, heading "
                     f"{math.degrees(abs(herr)):.0f} deg and {abs(cross):.2f} m off the path",
                  cfg)
        return
    if (off_path or misaligned) and remaining > r_commit:
        why = (f"{abs(cross):.2f} m off its path" if abs(cross) > cfg.abort_cross_track_m
               else f"heading {math.degrees(abs(herr)):.0f} deg off its path")
        fs.move(i, "retrying", why + ": new pass")
        fs.new_pass.append(i)
        return
    if cfg.vessel_response == "ardupilot" and u <= 1e-9 and to_stop <= cfg.brake_zone_m:
        fs.astern[i] = cfg.brake_astern_mps  # held off the hull, as in _step_ready
    fs.move(i, "approaching" if u > 1e-9 or arrived else "holding",
            f"pass {state.passes[i]}: {plan.path.description}" if u > 1e-9 or arrived
            else "waiting for the vessels ahead")
    fs.v_cmd[i] = v


def _late_off_line(plan: _Plan, s: float, cross: float, herr: float, to_stop: float,
                   cfg: EngagementConfig) -> bool:
    """ArduPilot boats cannot stop on the spot: one still well off its final line close to
    the hull will not make the latch; it backs off before it gets there (what can still be
    corrected shrinks with the distance left)."""
    path_left = plan.path.length_m - s - plan.path.stop_back_m
    return (cfg.vessel_response == "ardupilot" and s >= plan.path.s_terminal
            and cfg.latch_distance_m < to_stop and path_left <= cfg.late_abort_m
            and (abs(herr) > 3.0 * cfg.heading_tolerance_rad
                 or abs(cross) > cfg.capture_distance_m + 0.5 * path_left))


def _step_ready(fs: _FleetStep, i: int, t_plan: float, v: np.ndarray, u: float,
                to_stop: float, dist: float, cfg: EngagementConfig) -> None:
    """Ready to latch (NOTES P13), until ``grab_timeout_s`` without a latch: a missed pass."""
    if math.isnan(fs.ready_since[i]):
        fs.ready_since[i] = t_plan
    if t_plan - fs.ready_since[i] <= cfg.grab_timeout_s:
        fs.ready[i] = True
        fs.move(i, "ready", f"{dist:.2f} m from the attachment point")
        if cfg.vessel_response == "ardupilot":
            # a boat told to stop brakes and drifts back: it keeps creeping onto the hull
            # until the grab closes (its run ends short of the hull) ...
            fs.v_cmd[i] = v
            if u <= 1e-9 and to_stop <= cfg.brake_zone_m:
                # ... and at its stop point it is held off the hull: below ATC_STOP_SPEED
                # (0.1 m/s) a zero speed target stops controlling and the hull coasts on
                # (quadratic drag barely slows it)
                fs.astern[i] = cfg.brake_astern_mps
        # ideal vessels stop at once: the grab reaches them where predicted
        return
    fs.ready_since[i] = math.nan
    fs.missed(i, f"not latched {cfg.grab_timeout_s:g} s after it was ready (the grab failed "
                 "or did not hold)", cfg)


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

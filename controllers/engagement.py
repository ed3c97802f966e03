"""Engagement: bring each free vessel to its attachment pose (Section III.B, eq. 6).

Two methods, chosen by :class:`EngagementConfig.method`:

``"paper"`` -- the paper's law, eq. (6), :func:`paper_engagement_velocity`, fed to the
    open-water tracker of eq. (2). Read per NOTES P11 (gamma measured from the approach line
    that points *away* from the object; the printed form is ``literal_gamma=True``). The
    paper calls it ad hoc and leaves out obstacle avoidance (NOTES P12): vessels may drive
    through the hull or each other, or never settle. It is kept for comparison only.

``"docking"`` (default) -- a planner and tracker that docks every vessel:

1. **Path.** For each vessel, the shortest collision-free candidate among Dubins paths
   (``controllers.dubins``, six words, radius = ``turn_radius_margin`` x the vessel's minimum
   turn radius) from its pose to a *standoff pose* on the approach line (the ray from the
   attachment point along minus the thrust direction, heading along the thrust, i.e. into the
   hull), followed by a straight terminal run to the attachment point. Candidates vary the
   standoff distance and optionally pass through one *via pose* beside the hull (near a
   corner or an edge, heading tangentially), which is how a vessel behind the object goes
   round it. The Dubins part must keep ``hull_clearance_m`` from the hull; the terminal run is
   outside the hull by convexity (NOTES P9: thrust within the cone of the face normal).
2. **Fleet schedule.** Paths are fixed geometry; only their timing is negotiated. Vessels
   are ranked (earliest nominal arrival first, but a vessel whose path passes close to another
   target docks before that target's vessel) and, in that order, each gets a space-time
   speed profile ``s(t)`` along its own path from a dynamic program over a grid in
   (arc length, time), with 0 <= ds/dt <= max speed, that keeps ``separation_moving_m``
   from every higher-ranked vessel's planned position and ``separation_static_m`` from
   vessels that have latched or arrived (latched vessels are static obstacles on the hull).
   Vessels can stop (u = 0) at once, so waiting is free; a vessel may not wait where a
   higher-ranked one will pass, nor inside the capture zone (it would latch there), and it
   may arrive only once no higher-ranked vessel will pass its attachment point any more
   (from then on it is static). An infeasible ranking is repaired by promoting the vessel
   that failed, then by other rankings, then by giving a failing vessel an alternative path
   that keeps clear of where the others are now.
3. **Link latency.** Every real link delays commands and telemetry, so the vessel a command
   reaches is not where the ground station last saw it. Measured in the time of the commands
   (each acts from when it was sent, shifted by the command latency), a pose seen at
   ``time_s`` is the vessel's state one round trip (command + telemetry latency) ago, and the
   command being computed starts acting at ``time_s``. "Docking" remembers the commands it
   returned (:class:`LinkHistory`; it assumes the mission sent them) and integrates
   eqs. (1)-(2) over the round trip from the pose seen (:func:`predict_vessel_poses`):
   everything below works on that *predicted* pose, so planning, tracking, the hull stop and
   ``ready_to_latch`` all refer to the moment the command and the grab arrive. The round trip
   is ``latency_s`` if configured, else estimated online
   (:func:`update_latency_estimate`: which delay best explains the displacement seen over a
   short window from the speeds commanded, eq. 2 making speed immediate; NOTES P3). A pose
   identical to the one before is a repeated telemetry sample, one step older; a step that
   comes more than a period late means the previous command left late (the ground station
   was busy), and if that was the first command the schedule starts later too.
4. **Tracker.** Each control period the vessel is projected on its path; the speed command
   is the schedule's own speed plus ``speed_feedback_fraction`` of the schedule error per
   period (1 = deadbeat: reach ``s_ref(t + T)`` at the end of the period), and limited near
   the hull (a missed latch never becomes an intrusion, a vessel that overshoots stops: it
   cannot reverse): the vessel stops ``stop_margin_m`` (signed distance) outside the hull
   along its heading and before the path's end (:func:`stop_back_m`), and the speed is at
   most the distance left over (T + run-on allowance), the allowance being
   ``latency_uncertainty_s`` plus how late recent steps came plus twice the latency
   estimate's recent error (:meth:`LinkHistory.run_on_s`; nil in simulation time), so a
   command held longer than expected still ends short of the hull: the terminal approach
   slows exponentially. The heading command compensates eq. (2)'s lag
   (``theta_dot = K_u * wrap(atan2(v_d) - theta)``, clipped by the rudder at u / R_min): the
   desired heading change over the period is the path's own heading change ahead (curvature
   feed-forward, kappa * u * T) plus ``heading_feedback_fraction`` of the heading and
   line-of-sight cross-track error (a share well below 1: prediction errors of a jittery
   link are not amplified into a zig-zag; the cross-track part fades out over the last
   ``terminal_heading_only_m``, where the heading matters for the latch and a few cm aside
   do not), and the direction offset that realises it within one period is obtained by
   inverting the first-order (saturating) heading response in closed form/bisection.
5. **New pass.** If a vessel leaves its path (cross-track or heading error above a
   threshold), is misaligned before the point of no return on its terminal run, or its
   target or the hull moves, it gets a new path from its current pose and the fleet is
   rescheduled with it ranked last; one that has stopped at its end without being ready
   (e.g. a heading the latch would refuse) first backs off (see "Passes" below). With
   ``halt_to_replan`` the whole fleet is first stopped for one step
   and the planning done at the next: planning takes tens of milliseconds (tenths of a
   second of a simulator run ten times faster than real time), during which every vessel
   would keep its last command.

The final heading aimed at is the target's thrust angle moved ``cone_margin_rad`` inside the
achievable cone of its face when it sits near the cone's edge (:func:`aim_heading_rad`,
NOTES P9), so a latch request is not refused by a hair. ``ready_to_latch`` follows NOTES P13
(within ``capture_distance_m`` of the attachment point and within ``heading_tolerance_rad``
of the desired world thrust angle, for the predicted pose) and the latch's own cone rule;
with "docking" the flag is withheld until the vessel has also closed to within
``latch_distance_m`` of its stop point (or is stopped on schedule), so the latched contact
lands on the target, not up to 0.2 m beside it, which matters for neighbours 0.5 m apart. A
ready vessel is stopped: the grab, sent with the command, meets it where it was predicted.

Passes (:func:`_track_fleet`): a vessel that ends its run unready, or stays ready
``grab_timeout_s`` without a latch, has missed; it backs off astern on its own heading to
``backoff_distance_m`` from the hull and takes a new pass. One with no collision-free path
backs off first when near the hull, else holds its heading and plans again every
``retry_interval_s``. Failed passes are bounded by ``max_passes`` (status "failed", with the
reason in ``failures``). No vessel is ever left without a command, and a stop is never a
zero velocity vector (the mission sends zero rows as heading holds, ``astern_speed_mps``
as astern targets). Every status change is in ``events`` for the mission to report.

``vessel_response = "ardupilot"`` (boats whose speed and heading lag and overshoot): the
tracker pursues a point ahead on the path instead of inverting eq. (2)'s lag, shapes the
speed (:func:`_ardupilot_speed`: approach speed, early braking to the terminal speed, a
creep, a rise limited to ``accel_mps2``), keeps a ready boat creeping until the grab closes,
holds a boat stopped at the hull off it with a slow astern target, and backs off early a
boat that arrives near the hull far off its final line.

Known limits of "docking": target sets in which each of two (or more) targets lies within
about ``separation_static_m`` of the other's approach line admit no docking order (whoever
latches first blocks the other's run); the planner then falls back to a best-effort schedule
and contacts can happen. The schedule's timing assumes vessels can stop at once, which
ArduPilot boats cannot: larger spacing absorbs most of it.
The object is assumed (nearly) still during engagement: if it moves, every move of more than
5 cm triggers a new pass for all free vessels. The predictor assumes the commands returned
are the commands sent, and a latency that changes faster than the estimate's memory
(``latency_memory_s``) is covered only by the run-on allowance.

Pure numpy: no I/O, no clocks (time comes in as ``time_s``). World frame is local ENU,
angles counter-clockwise from +x (NOTES P1); angle errors wrapped to (-pi, pi] (NOTES P3).
"""

from __future__ import annotations

import bisect
import dataclasses
import functools
import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from controllers.angles import wrap_angle_rad
from controllers.dubins import DubinsPath, dubins_all, sample_segments
from controllers.hull import ConvexHull

# --------------------------------------------------------------------------------------
# the paper's law, eq. (6)
# --------------------------------------------------------------------------------------


def paper_engagement_velocity(
    vessel_position_world: np.ndarray,
    target_position_world: np.ndarray,
    target_thrust_heading_world_rad: float | np.ndarray,
    gain_K_e: float,
    *,
    literal_gamma: bool = False,
) -> np.ndarray:
    """Eq. (6): ``v = K_e e + (|e| gamma)^2 tau_bar`` (world frame, m/s, unsaturated).

    ``e = target - position``, ``lambda = atan2(e)``; ``tau_bar`` is the unit vector at
    ``lambda + sgn(gamma) pi/2`` (the shortest swing onto the approach line). NOTES P11:
    ``gamma = wrap(lambda - theta_thrust)``, zero when the vessel sits behind the contact point
    on the approach line (so the field there is purely radial); ``literal_gamma=True`` gives
    the printed ``gamma = (pi + lambda) - theta_d`` (wrapped, NOTES P3), zero on the ray
    through the object. Works on one vessel ((2,) arrays) or many ((n, 2) arrays).

    >>> v = paper_engagement_velocity(np.array([5.0, 0.0]), np.array([1.5, 0.0]), np.pi, 1.0)
    >>> v.round(6).tolist()  # on the approach line: purely radial, K_e e
    [-3.5, 0.0]
    >>> v = paper_engagement_velocity(np.array([5.0, 1.0]), np.array([1.5, 0.0]), np.pi, 1.0)
    >>> bool(v[1] < 0)  # above the line: swung back down towards it
    True
    """
    p = np.asarray(vessel_position_world, dtype=float)
    q = np.asarray(target_position_world, dtype=float)
    single = p.ndim == 1 and q.ndim == 1
    p2, q2 = np.atleast_2d(p), np.atleast_2d(q)
    e = q2 - p2
    lam = np.arctan2(e[:, 1], e[:, 0])
    theta_d = np.broadcast_to(np.asarray(target_thrust_heading_world_rad, float), lam.shape)
    if literal_gamma:
        gamma = np.asarray(wrap_angle_rad((np.pi + lam) - theta_d))  # as printed
    else:
        gamma = np.asarray(wrap_angle_rad(lam - theta_d))  # NOTES P11
    sign = np.where(gamma >= 0.0, 1.0, -1.0)
    ang = lam + sign * (np.pi / 2.0)
    tau = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    mag = (np.linalg.norm(e, axis=1) * gamma) ** 2
    v = gain_K_e * e + mag[:, None] * tau
    return v[0] if single else v


# --------------------------------------------------------------------------------------
# configuration and state
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EngagementConfig:
    """Engagement settings. The first five are the mission-facing ones (NOTES P13).

    >>> EngagementConfig().method, round(math.degrees(EngagementConfig().heading_tolerance_rad))
    ('docking', 10)
    """

    method: str = "docking"  # or "paper"
    gain_K_e: float = 1.0  # eq. (6)
    capture_distance_m: float = 0.2  # NOTES P13
    heading_tolerance_rad: float = math.radians(10)  # NOTES P13
    contact_distance_m: float = 0.3  # vessel centres closer than this = contact
    achievable_cone_rad: float = math.radians(60)  # NOTES P9: the latch's cone round a normal
    cone_margin_rad: float = math.radians(3.0)  # docking aims this far inside the cone
    # --- paper method
    literal_gamma: bool = False  # NOTES P11
    # --- docking: geometry
    turn_radius_margin: float = 1.1  # plan at this x the minimum turn radius
    hull_clearance_m: float = 0.5  # Dubins part of a path keeps this from the hull
    standoff_distances_m: tuple[float, ...] = (0.3, 1.0, 2.0, 3.5, 6.0)  # terminal run lengths
    via_offsets_m: tuple[float, ...] = (0.15, 0.8, 2.0)  # via poses: this beyond the clearance
    path_spacing_m: float = 0.02  # path sampling for tracking
    # --- docking: tracking
    control_period_s: float = 0.05  # how often engagement_step is called
    lookahead_m: float = 1.0  # line-of-sight cross-track correction
    stop_margin_m: float = 0.04  # a vessel stops this far (signed distance) outside the hull
    latch_distance_m: float = 0.03  # report ready once this close to the stop point
    terminal_lookahead_m: float = 0.5  # line of sight on the straight terminal run
    terminal_heading_only_m: float = 0.15  # the cross-track correction fades out this far
    speed_feedback_fraction: float = 0.5  # of the schedule error corrected per period
    heading_feedback_fraction: float = 0.3  # of the heading error corrected per period
    # --- docking: link latency (commands and telemetry; see "Link latency" above)
    latency_s: float | None = None  # round trip (command + telemetry); None: estimate online
    latency_max_s: float = 1.0  # the online estimate lies in [0, latency_max_s]
    latency_resolution_s: float = 0.01  # grid of the online estimate
    latency_window_s: float = 0.2  # displacement window the estimate compares
    latency_memory_s: float = 10.0  # forgetting time of the estimator's evidence
    latency_loss_scale_m: float = 0.05  # residuals beyond this count less (robust loss)
    latency_uncertainty_s: float = 0.05  # extra run-on allowed for near the hull ...
    late_step_memory: int = 200  # ... plus the lateness of the latest steps (this many)
    late_step_ignore_s: float = 0.5  # steps later than this (planning) are not counted
    timing_error_gain: float = 2.0  # ... plus this x the latency estimate's recent error
    timing_error_memory_s: float = 5.0  # which fades over this time
    timing_error_min_speed_mps: float = 0.5  # (displacement error / speed, at least this)
    prediction_step_s: float = 0.01  # integration step of the eq. (1)-(2) predictor
    repeat_age_max_s: float = 0.3  # a repeated pose is taken as at most this much older
    halt_to_replan: bool = True  # stop the fleet for one step before planning new passes
    replan_cross_track_m: float = 0.5  # new pass if further off the path
    replan_heading_rad: float = math.radians(45)
    abort_cross_track_m: float = 0.1  # before the point of no return on the terminal run
    abort_heading_rad: float = math.radians(5)
    # --- docking: fleet schedule
    separation_moving_m: float = 0.7  # planned centre distance to a moving vessel
    separation_static_m: float = 0.4  # ... to a latched / arrived vessel
    schedule_dt_s: float = 0.1
    schedule_cells_per_step: int = 4  # arc-length cells a vessel may advance per step at v_max
    schedule_horizon_s: float = 300.0
    max_rankings_tried: int = 30
    # --- docking: the vessels' speed and heading response, passes
    vessel_response: str = "ideal"  # "ideal" (eqs. 1-2: speed at once) | "ardupilot" (lags)
    approach_speed_mps: float | None = None  # cruise speed on the path; None: the vessel's max
    terminal_speed_mps: float = 0.3  # ardupilot: speed of the last metres before the grab
    terminal_slow_m: float = 1.5  # ... over this distance before the stop point
    decel_mps2: float = 0.2  # ardupilot: the deceleration the planner asks for
    final_time_constant_s: float = 1.5  # ardupilot: within terminal speed x this of the stop
    creep_speed_mps: float = 0.1  # ... the speed falls with the distance, down to this
    accel_mps2: float = 0.5  # ardupilot: commanded speed rises at most this fast
    max_passes: int = 4  # failed passes (missed / no path) per vessel before engagement fails
    backoff_distance_m: float = 2.0  # a missed vessel backs off this far from the hull
    backoff_speed_mps: float = 0.4  # astern, holding its heading
    retry_interval_s: float = 1.0  # a vessel with no path tries planning again this often
    grab_timeout_s: float = 3.0  # ready this long without a latch: a missed pass
    late_abort_m: float = 1.0  # ardupilot: within this of its stop point, a boat far off its
    # final line (3 x heading tolerance, or the capture distance + half the distance left
    # aside) has missed
    brake_zone_m: float = 0.3  # ardupilot: a boat stopped this close to the hull is held ...
    brake_astern_mps: float = 0.05  # ... by a slow astern target (it would coast on)
    pursuit_lookahead_m: float = 1.0  # ardupilot: pure pursuit of a point this far ahead ...
    pursuit_lookahead_s: float = 1.5  # ... or this many seconds ahead at the commanded speed


@dataclass(frozen=True, eq=False)
class _Path:
    """A planned path, sampled: arc length, points, unwrapped heading, curvature."""

    s: np.ndarray
    xy: np.ndarray
    psi: np.ndarray
    kappa: np.ndarray
    s_terminal: float  # where the straight terminal run starts
    description: str
    stop_back_m: float = 0.0  # the vessel stops this far before the end (stop_margin_m)

    @property
    def length_m(self) -> float:
        return float(self.s[-1])

    @functools.cached_property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The bounding box ``(min_xy, max_xy)`` of the path (every point of it)."""
        return self.xy.min(axis=0), self.xy.max(axis=0)

    def at(self, s_m: float | np.ndarray) -> np.ndarray:
        s = np.clip(s_m, 0.0, self.length_m)
        return np.stack(
            [np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1])], -1
        )

    def heading_at(self, s_m: float) -> float:
        return float(np.interp(min(max(s_m, 0.0), self.length_m), self.s, self.psi))


@dataclass(frozen=True, eq=False)
class _Plan:
    path: _Path
    target: np.ndarray  # (3,) the target the path was planned for
    sched_t: np.ndarray  # plan-time stamps (s); the vessel is at sched_s[k] at sched_t[k]
    sched_s: np.ndarray

    @property
    def arrival_t(self) -> float:
        return float(self.sched_t[-1])

    def s_ref(self, t: float | np.ndarray) -> np.ndarray:
        return np.interp(t, self.sched_t, self.sched_s, right=self.path.length_m)

    def position(self, t: np.ndarray) -> np.ndarray:
        return self.path.at(self.s_ref(t))


# --------------------------------------------------------------------------------------
# link latency: what was sent, what was seen, and the pose the next command will meet
# --------------------------------------------------------------------------------------


def latency_candidates_s(config: EngagementConfig) -> np.ndarray:
    """The grid of round-trip latencies the online estimate chooses from.

    >>> c = latency_candidates_s(EngagementConfig())
    >>> len(c), float(c[0]), round(float(c[-1]), 6)
    (101, 0.0, 1.0)
    """
    k = max(1, int(round(config.latency_max_s / config.latency_resolution_s)))
    return np.arange(k + 1) * (config.latency_max_s / k)


@dataclass(frozen=True, eq=False)
class LinkHistory:
    """What "docking" remembers of the link (opaque to the mission).

    The velocity commands it returned (it assumes the mission sent them: zero for latched
    vessels), recent poses it was given with the time each was first seen (a pose identical
    to the one before, heading included, is a repeat of an old sample rather than a vessel
    that stopped dead: telemetry at the control rate beats against it, and a repeated sample
    is one period older than a fresh one; at rest the two readings agree anyway), and the
    online latency estimate with its evidence:
    ``cost[c]`` is the (forgetting) sum of squared differences between the displacement seen
    over a short window and the displacement the commands would have produced had the
    round trip been ``latency_candidates_s()[c]``. Arrays are replaced, never modified in
    place, so an old :class:`EngagementState` stays valid.
    """

    cmd_t: np.ndarray  # (K,) when the commands took effect, as far as can be told
    cmd_v: np.ndarray  # (K, n, 2) world m/s
    tick_t: np.ndarray  # (M,) times of the steps that saw the poses below
    obs_t: np.ndarray  # (M, n) when each pose was first seen (repeats keep the first time)
    obs_pose: np.ndarray  # (M, n, 3)
    obs_free: np.ndarray  # (M, n) bool
    cost: np.ndarray  # (C,)
    latency_s: float = 0.0
    sent: int = 0  # commands recorded so far
    gaps: np.ndarray = field(default_factory=lambda: np.zeros(0))  # recent step intervals
    timing_error_s: float = 0.0  # fading maximum of the latency estimate's recent error

    def run_on_s(self, config: EngagementConfig) -> float:
        """How long past one period a command may stay in force: the latency allowance,
        plus how late recent steps came, plus (a multiple of) how far off the latency
        estimate has recently been. The last two are nil in simulation time and tenths of a
        second over a busy MAVLink link with a sped-up simulator."""
        late = float(self.gaps.max()) - config.control_period_s if len(self.gaps) else 0.0
        return (
            config.latency_uncertainty_s
            + max(0.0, late)
            + config.timing_error_gain * self.timing_error_s
        )

    @staticmethod
    def empty(n: int, config: EngagementConfig) -> LinkHistory:
        c = len(latency_candidates_s(config))
        return LinkHistory(
            np.zeros(0), np.zeros((0, n, 2)), np.zeros(0), np.zeros((0, n)), np.zeros((0, n, 3)),
            np.zeros((0, n), bool), np.zeros(c), 0.0,
        )

    def observed(
        self,
        time_s: float,
        poses: np.ndarray,
        free: np.ndarray,
        config: EngagementConfig,
        pose_times_s: np.ndarray | None = None,
    ) -> LinkHistory:
        """With one more observation (keeps what the estimator's window needs).

        ``pose_times_s`` (mission clock), when the transport knows when each pose was
        measured, replaces the guess from repeated poses.

        A step that comes more than a period after the last command means that command left
        late (the ground station was busy, e.g. planning: with a simulator running faster
        than real time a few milliseconds of computing are tenths of a second of its time):
        it is taken as sent one period before this step, as an on-time command would be."""
        keep = max(1, int(round(config.latency_window_s / config.control_period_s)))
        first = max(0, len(self.obs_t) - keep)  # keep + 1 observations with the new one
        seen = np.full(len(poses), float(time_s))
        if pose_times_s is not None:
            seen = np.minimum(np.asarray(pose_times_s, float).reshape(-1), float(time_s))
        elif len(self.obs_t):
            same = np.all(poses == self.obs_pose[-1], axis=1)
            oldest = float(time_s) - config.repeat_age_max_s
            seen = np.where(same, np.maximum(self.obs_t[-1], oldest), seen)
        gaps = self.gaps
        if len(self.tick_t):
            gap = float(time_s) - float(self.tick_t[-1])
            if gap <= config.late_step_ignore_s:
                gaps = np.append(gaps[-config.late_step_memory + 1 :], gap)
        cmd_t = self.cmd_t
        if len(cmd_t) and float(time_s) - float(cmd_t[-1]) > config.control_period_s:
            cmd_t = cmd_t.copy()
            cmd_t[-1] = max(float(time_s) - config.control_period_s, float(cmd_t[-2:-1].max(
                initial=-math.inf)))
        return dataclasses.replace(
            self,
            gaps=gaps,
            cmd_t=cmd_t,
            tick_t=np.append(self.tick_t[first:], float(time_s)),
            obs_t=np.concatenate([self.obs_t[first:], seen[None]]),
            obs_pose=np.concatenate([self.obs_pose[first:], np.asarray(poses, float)[None]]),
            obs_free=np.concatenate([self.obs_free[first:], free[None]]),
        )

    def commanded(
        self, time_s: float, velocities: np.ndarray, config: EngagementConfig
    ) -> LinkHistory:
        """With one more command; drops commands older than any latency still considered
        (keeping the one in force at the cut, so the command signal stays exact there)."""
        cut = time_s - (
            max(config.latency_max_s, self.latency_s) + config.latency_window_s
            + config.repeat_age_max_s + 3.0 * config.control_period_s
        )
        first = max(0, int(np.searchsorted(self.cmd_t, cut, side="right")) - 1)
        return dataclasses.replace(
            self,
            sent=self.sent + 1,
            cmd_t=np.append(self.cmd_t[first:], time_s),
            cmd_v=np.concatenate([self.cmd_v[first:], np.asarray(velocities, float)[None]]),
        )


def _commanded_distance(
    cmd_t: np.ndarray, speeds: np.ndarray, query: np.ndarray
) -> np.ndarray:
    """Distance commanded between the first kept command and each query time, per vessel
    (speed held between commands, zero before the first): ``(n, len(query))``."""
    dt = np.diff(cmd_t)
    cum = np.vstack([np.zeros((1, speeds.shape[1])), np.cumsum(speeds[:-1] * dt[:, None], 0)])
    far = 1e3
    knots = np.append(cmd_t, cmd_t[-1] + far)
    cum = np.vstack([cum, cum[-1] + speeds[-1] * far])
    return np.array([np.interp(query, knots, cum[:, i]) for i in range(speeds.shape[1])])


def update_latency_estimate(
    link: LinkHistory, config: EngagementConfig, max_speed_mps: np.ndarray
) -> LinkHistory:
    """One step of the online round-trip latency estimate (after the newest observation).

    Under eq. (2) the applied speed is ``min(|v_d|, max_speed)`` at once (NOTES P3), so the
    distance a vessel covers over a window is the integral of its commanded speed over the
    same window moved back by the round trip. For each candidate latency, the difference
    between the displacement seen over the last ``latency_window_s`` and that integral is
    added to its evidence through a robust loss (``c^2 log(1 + r^2 / c^2)``, c =
    ``latency_loss_scale_m``: a rare odd window does not outvote the rest; old evidence
    fades over ``latency_memory_s``); the
    estimate is the candidate with the least evidence against it, the smallest one on a tie.
    While a vessel has not moved since its first command, every candidate at least as long
    as the time since is exact, so the estimate is that lower bound; once it moves, the
    onset pins it. Constant speed leaves every candidate equally good (no information), so
    a sluggish clock or a steady speed error does not bias it.
    """
    m_obs = len(link.obs_t)
    if m_obs < 2 or len(link.cmd_t) == 0:
        return link
    k = m_obs - 1
    a = 0  # the window: from the oldest kept observation (latency_window_s back)
    free = link.obs_free[a] & link.obs_free[k]
    cand = latency_candidates_s(config)
    step = max(0.0, float(np.max(link.obs_t[k]) - np.max(link.obs_t[k - 1])))
    cost = link.cost * math.exp(-step / config.latency_memory_s)
    idx = np.nonzero(free & (link.obs_t[k] > link.obs_t[a]))[0]
    if len(idx):
        speeds = np.minimum(np.linalg.norm(link.cmd_v[:, idx], axis=2), max_speed_mps[None, idx])
        nc = len(cand)
        residuals = []
        for col, i in enumerate(idx):
            q = np.concatenate([link.obs_t[k, i] - cand, link.obs_t[a, i] - cand])
            dist = _commanded_distance(link.cmd_t, speeds[:, col : col + 1], q)[0]
            seen = float(np.hypot(*(link.obs_pose[k, i, :2] - link.obs_pose[a, i, :2])))
            pred = dist[:nc] - dist[nc:]
            c2 = config.latency_loss_scale_m**2
            cost = cost + c2 * np.log1p((seen - pred) ** 2 / c2)
            span = max(1e-6, float(link.obs_t[k, i] - link.obs_t[a, i]))
            residuals.append((seen - pred, pred / span))
    j = int(np.argmin(cost))
    timing = link.timing_error_s * math.exp(-step / config.timing_error_memory_s)
    if len(idx):
        # how far off the chosen latency is now, in seconds (the displacement not explained
        # over the commanded speed): a link that is late now and then (a busy host) leaves
        # the vessels that much further on than predicted
        for r, mean_speed in residuals:
            speed = max(config.timing_error_min_speed_mps, float(mean_speed[j]))
            timing = max(timing, abs(float(r[j])) / speed)
    return dataclasses.replace(
        link, cost=cost, latency_s=float(cand[j]), timing_error_s=min(timing, 1.0)
    )


def predict_vessel_poses(
    poses_world: np.ndarray,
    latency_s: float | np.ndarray,
    time_s: float,
    command_times_s: np.ndarray,
    command_velocities: np.ndarray,
    max_speed_mps: np.ndarray,
    min_turn_radius_m: np.ndarray,
    heading_gain_K_u: np.ndarray,
    step_s: float = 0.01,
) -> np.ndarray:
    """Where free vessels are when a command sent at ``time_s`` reaches them.

    A pose observed at ``time_s`` left the vessel one telemetry latency ago; a command sent
    now acts one command latency from now. Measured in the time of the commands (each acts
    from when it was sent, shifted by the command latency), the observation is the state at
    ``time_s - latency_s`` (the round trip) and the new command starts acting at ``time_s``.
    This integrates eqs. (1)-(2) over that interval under the commands already sent (held
    between sends; zero before the first): speed ``min(|v_d|, max_speed)``, heading rate
    ``K_u * wrap(atan2(v_d) - theta)`` clipped by the rudder at ``u / R_min`` (NOTES P3),
    exact arcs over ``step_s`` steps, as ``vehicle_sim.world.World`` does. ``latency_s`` may
    differ per vessel (an observation that repeats an older sample is older still).

    >>> p = predict_vessel_poses(np.array([[0.0, 0.0, 0.0]]), 0.5, 1.0, np.array([0.0]),
    ...                          np.array([[[2.0, 0.0]]]), np.array([2.0]), np.array([1.4]),
    ...                          np.array([1.0]))
    >>> p.round(6).tolist()  # observed at rest at t = 0.5 - 0.5: 0.5 s at 2 m/s since
    [[1.0, 0.0, 0.0]]
    """
    out = np.array(poses_world, float).reshape(-1, 3).copy()
    lat = np.broadcast_to(np.asarray(latency_s, float), (len(out),))
    if len(command_times_s) == 0 or float(np.max(lat)) <= 1e-9:
        return out
    hi_t = float(time_s)
    tol = 1e-6
    times = [float(t) for t in command_times_s]
    vmax = np.broadcast_to(np.asarray(max_speed_mps, float), (len(out),))
    rmin = np.broadcast_to(np.asarray(min_turn_radius_m, float), (len(out),))
    ku = np.broadcast_to(np.asarray(heading_gain_K_u, float), (len(out),))
    vel = np.asarray(command_velocities, float)
    two_pi = 2.0 * math.pi
    # plain floats: a few vessels, tens of steps (numpy's per-call overhead would dominate)
    for i in range(len(out)):
        if lat[i] <= 1e-9:
            continue
        lo_t = hi_t - float(lat[i])
        bounds = [lo_t, *(t for t in times if lo_t + tol < t < hi_t - tol), hi_t]
        x, y, th = (float(c) for c in out[i])
        v_lim, r_i, k_i = float(vmax[i]), float(rmin[i]), float(ku[i])
        for lo, hi in itertools.pairwise(bounds):
            span = hi - lo
            if span <= tol:
                continue
            j = bisect.bisect_right(times, lo + tol) - 1
            if j < 0:
                continue  # before the first command: at rest
            vx, vy = float(vel[j, i, 0]), float(vel[j, i, 1])
            demand = math.hypot(vx, vy)
            if demand <= 1e-12:
                continue
            u = min(demand, v_lim)
            phi = math.atan2(vy, vx)
            w_max = u / r_i
            n_sub = max(1, int(round(span / step_s)))
            h = span / n_sub
            c, sn = math.cos(th), math.sin(th)
            for _ in range(n_sub):
                err = math.pi - (math.pi - (phi - th)) % two_pi
                w = min(max(k_i * err, -w_max), w_max)
                dth = w * h
                if abs(dth) < 1e-9:
                    x += u * h * c
                    y += u * h * sn
                    continue
                r = u / w
                th += dth
                c2, s2 = math.cos(th), math.sin(th)
                x += r * (s2 - sn)
                y -= r * (c2 - c)
                c, sn = c2, s2
        out[i] = (x, y, float(wrap_angle_rad(th)))
    return out
    lo_t, hi_t = float(time_s) - float(latency_s), float(time_s)
    tol = 1e-6
    inner = [float(t) for t in command_times_s if lo_t + tol < t < hi_t - tol]
    bounds = [lo_t, *inner, hi_t]
    x, y, th = out[:, 0].copy(), out[:, 1].copy(), out[:, 2].copy()
    vmax = np.asarray(max_speed_mps, float)
    rmin = np.asarray(min_turn_radius_m, float)
    ku = np.asarray(heading_gain_K_u, float)
    for lo, hi in itertools.pairwise(bounds):
        span = hi - lo
        if span <= tol:
            continue
        j = int(np.searchsorted(command_times_s, lo + tol, side="right")) - 1
        if j < 0:
            continue  # before the first command: at rest
        v = command_velocities[j]
        demand = np.hypot(v[:, 0], v[:, 1])
        moving = demand > 1e-12
        if not moving.any():
            continue
        u = np.where(moving, np.minimum(demand, vmax), 0.0)
        phi = np.arctan2(v[:, 1], v[:, 0])
        w_max = u / rmin
        n_sub = max(1, int(round(span / step_s)))
        h = span / n_sub
        for _ in range(n_sub):
            err = np.pi - np.mod(np.pi - (phi - th), 2.0 * np.pi)
            w = np.clip(ku * err, -w_max, w_max)
            dth = w * h
            straight = np.abs(dth) < 1e-9
            nth = th + dth
            with np.errstate(divide="ignore", invalid="ignore"):
                r = np.where(straight, 0.0, u / np.where(straight, 1.0, w))
            x = np.where(straight, x + u * h * np.cos(th), x + r * (np.sin(nth) - np.sin(th)))
            y = np.where(straight, y + u * h * np.sin(th), y - r * (np.cos(nth) - np.cos(th)))
            th = np.where(straight, th, nth)
    out[:, 0], out[:, 1] = x, y
    out[:, 2] = np.asarray(wrap_angle_rad(th))
    return out


@dataclass(frozen=True, eq=False)
class EngagementState:
    """Opaque to the mission: paths, schedules, ranking, passes."""

    config: EngagementConfig
    max_speed_mps: np.ndarray
    min_turn_radius_m: np.ndarray
    heading_gain_K_u: np.ndarray
    hull_world_vertices_m: np.ndarray
    targets_world: np.ndarray
    plans: tuple[_Plan | None, ...] = ()
    ranking: tuple[int, ...] = ()
    progress_s: tuple[float, ...] = ()
    passes: tuple[int, ...] = ()
    status: tuple[str, ...] = ()  # "approach", "latched", "stuck", "paper"
    t_origin_s: float | None = None  # plan time 0 = time_s of the first step
    notes: tuple[str, ...] = field(default_factory=tuple)  # replans, fallbacks (diagnostics)
    link: LinkHistory | None = None  # commands sent, poses seen, the latency estimate
    pending_pass: tuple[int, ...] = ()  # new passes planned next step (the fleet halted)
    events: tuple[tuple[int, str, str], ...] = ()  # (vessel, new status, why) of this step
    astern_speed_mps: tuple[float, ...] = ()  # > 0: back off astern at this speed, own heading
    failure_notes: tuple[tuple[int, str], ...] = ()  # (vessel, why) for status "failed"
    next_try_s: tuple[float, ...] = ()  # plan time of the next planning try ("stuck" vessels)
    misses: tuple[int, ...] = ()  # failed passes (missed, or no path) per vessel
    ready_since_s: tuple[float, ...] = ()  # plan time each vessel became ready (nan: not)

    @property
    def failures(self) -> dict[int, str]:
        return dict(self.failure_notes)

    @property
    def latency_estimate_s(self) -> float:
        """The round-trip latency the predictor uses (configured, or estimated online)."""
        if self.config.latency_s is not None:
            return float(self.config.latency_s)
        return 0.0 if self.link is None else self.link.latency_s


# --------------------------------------------------------------------------------------
# geometry helpers
# --------------------------------------------------------------------------------------


def ray_hull_distance_m(point: np.ndarray, direction: np.ndarray, hull: ConvexHull) -> float:
    """Distance along ``direction`` (unit) from ``point`` to the hull boundary (inf if none).

    >>> h = ConvexHull.rectangle(3.0, 2.0)
    >>> ray_hull_distance_m(np.array([5.0, 0.0]), np.array([-1.0, 0.0]), h)
    3.5
    """
    return _ray_hull_hit(point, direction, hull)[0]


def _ray_hull_hit(
    point: np.ndarray, direction: np.ndarray, hull: ConvexHull
) -> tuple[float, float]:
    """(distance along the unit ``direction`` to the hull boundary, cosine between the
    direction and the inward normal of the edge hit); ``(inf, 1)`` if the ray misses."""
    p = np.asarray(point, float)
    d = np.asarray(direction, float)
    a = hull.vertices_m
    e = hull.edge_vectors_m
    ap = a - p
    den = d[0] * e[:, 1] - d[1] * e[:, 0]
    ok = np.abs(den) > 1e-12
    den = np.where(ok, den, 1.0)
    t = (ap[:, 0] * e[:, 1] - ap[:, 1] * e[:, 0]) / den
    u = (ap[:, 0] * d[1] - ap[:, 1] * d[0]) / den
    valid = ok & (t >= 0.0) & (u >= -1e-9) & (u <= 1.0 + 1e-9)
    if not np.any(valid):
        return math.inf, 1.0
    j = int(np.argmin(np.where(valid, t, np.inf)))
    return float(t[j]), float(d @ hull.edge_inward_normals[j])


def stop_back_m(target_world: np.ndarray, hull: ConvexHull, config: EngagementConfig) -> float:
    """How far before the attachment point, along its approach line, "docking" stops a
    vessel: ``stop_margin_m / cos(alpha)`` with alpha the angle between the aimed thrust and
    the face's inward normal (the best face at a corner; at most 60 deg by NOTES P9), so the
    stopped vessel is at least ``stop_margin_m`` (signed distance) outside the hull however
    the link delays or quantises what the ground station sees, yet well within the gripper's
    reach (NOTES P13, 0.2 m).

    >>> h = ConvexHull.rectangle(3.0, 2.0)
    >>> round(stop_back_m(np.array([1.5, 0.0, np.pi]), h, EngagementConfig()), 6)
    0.04
    >>> round(stop_back_m(np.array([1.5, 0.0, np.pi + np.pi / 3]), h, EngagementConfig()), 6)
    0.08
    """
    s = hull.closest_param(np.asarray(target_world[:2], float))
    h = _unit(float(target_world[2]))
    c = max(float(h @ nrm) for nrm in hull.inward_normals_at(s))
    return config.stop_margin_m / max(0.5, c)


def heading_offset_for_turn(
    heading_change_rad: float,
    speed_mps: float,
    min_turn_radius_m: float,
    heading_gain_K_u: float,
    period_s: float,
    max_offset_rad: float = 3.0,
) -> float:
    """Direction offset ``atan2(v_d) - theta`` that turns the heading by the requested amount
    over one control period under eq. (2) (command held, heading error decaying).

    Unsaturated, eq. (2) gives ``theta_dot = K_u * err``, so a held command turns the heading
    by ``err0 (1 - exp(-K_u T))``; while ``K_u err > u / R_min`` the rudder saturates and the
    rate is ``u / R_min``. This inverts that response (the lag compensation of "docking").

    >>> off = heading_offset_for_turn(0.05, 2.0, 1.414, 1.0, 0.05)
    >>> round(off / 0.05, 3)  # unsaturated: 1 / (1 - e^-0.05)
    20.504
    >>> round(heading_offset_for_turn(1.0, 2.0, 1.414, 1.0, 0.05), 4)  # beyond reach: saturate
    1.5351
    """
    if speed_mps <= 0.0 or heading_change_rad == 0.0:
        return 0.0
    sgn = 1.0 if heading_change_rad > 0 else -1.0
    want = abs(heading_change_rad)
    w_max = speed_mps / min_turn_radius_m
    e_s = w_max / heading_gain_K_u
    a = 1.0 - math.exp(-heading_gain_K_u * period_s)
    if want <= e_s * a:
        return sgn * min(want / a, max_offset_rad)
    if want >= w_max * period_s or e_s >= max_offset_rad:
        return sgn * min(e_s + w_max * period_s + 0.05, max_offset_rad)

    def turned(e0: float) -> float:
        t_sat = (e0 - e_s) / w_max
        return (e0 - e_s) + e_s * (1.0 - math.exp(-heading_gain_K_u * (period_s - t_sat)))

    lo, hi = e_s, e_s + w_max * period_s
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if turned(mid) < want:
            lo = mid
        else:
            hi = mid
    return sgn * min(0.5 * (lo + hi), max_offset_rad)


def _unit(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


def aim_heading_rad(target_world: np.ndarray, hull: ConvexHull, config: EngagementConfig) -> float:
    """The heading "docking" steers for: the target's thrust angle, moved inside the
    achievable cone of its face (NOTES P9) by ``cone_margin_rad`` if it sits on or beyond the
    cone's edge, so that a latch request is not refused for a hair's breadth. The change is
    at most the margin for a valid target, far inside the heading tolerance (NOTES P13).

    >>> h = ConvexHull.rectangle(3.0, 2.0)
    >>> cfg = EngagementConfig()
    >>> round(math.degrees(aim_heading_rad(np.array([1.5, 0.0, np.pi]), h, cfg)), 6)
    180.0
    >>> edge = np.pi + math.radians(60)  # on the cone's edge of the +x face
    >>> round(math.degrees(aim_heading_rad(np.array([1.5, 0.0, edge]), h, cfg)), 6)
    -123.0
    """
    th = float(target_world[2])
    s = hull.closest_param(np.asarray(target_world[:2], float))
    normals = hull.inward_normals_at(s)
    lim = max(0.0, config.achievable_cone_rad - config.cone_margin_rad)
    best, best_dev = th, math.inf
    for nrm in normals:
        phi = math.atan2(nrm[1], nrm[0])
        dev = float(wrap_angle_rad(th - phi))
        clipped = phi + max(-lim, min(lim, dev))
        change = abs(dev - max(-lim, min(lim, dev)))
        if change < best_dev:
            best, best_dev = float(wrap_angle_rad(clipped)), change
    return best


def _via_poses(hull: ConvexHull, clearance: float, offsets: tuple[float, ...]) -> list[np.ndarray]:
    """Poses beside the hull (off corners along the bisector, off edge midpoints), heading
    tangentially both ways: the places a path may pass to go round the object."""
    v = hull.vertices_m
    n_out = -hull.edge_inward_normals  # outward normal of edge i (v_i -> v_{i+1})
    k = len(v)
    poses: list[np.ndarray] = []
    for i in range(k):
        b = n_out[i] + n_out[(i - 1) % k]
        b = b / np.linalg.norm(b)
        mid = v[i] + 0.5 * hull.edge_vectors_m[i]
        for off in offsets:
            for base, out in ((v[i], b), (mid, n_out[i])):
                p = base + out * (clearance + off)
                tang = math.atan2(out[1], out[0]) + math.pi / 2.0  # CCW round the hull
                poses.append(np.array([p[0], p[1], tang]))
                poses.append(np.array([p[0], p[1], tang + math.pi]))
    return poses


def _path_clear(
    path: DubinsPath,
    hull: ConvexHull,
    clearance: float,
    avoid_points: np.ndarray | None = None,
    avoid_radius_m: float = 0.0,
) -> bool:
    _, xy, _, _ = sample_segments(np.asarray(path.start_pose), path.segments, 0.1)
    sd = np.atleast_1d(hull.signed_distance_m(xy))
    if sd.min() < clearance:
        return False
    if avoid_points is not None and len(avoid_points):
        # only points within the radius of the samples' bounding box can be near a sample
        lo, hi = xy.min(axis=0) - avoid_radius_m, xy.max(axis=0) + avoid_radius_m
        near = avoid_points[np.all((avoid_points >= lo) & (avoid_points <= hi), axis=1)]
        if len(near):
            d = np.linalg.norm(xy[:, None, :] - near[None, :, :], axis=2)
            if d.min() < avoid_radius_m:
                return False
    return True


def plan_docking_path(
    pose_world: np.ndarray,
    target_world: np.ndarray,
    hull: ConvexHull,
    radius_m: float,
    config: EngagementConfig,
    avoid_points: np.ndarray | None = None,
    avoid_radius_m: float = 0.0,
) -> _Path | None:
    """Shortest candidate path (Dubins to a standoff pose, optionally via one pose beside the
    hull, then a straight terminal run) whose Dubins part keeps the hull clearance (and, if
    given, ``avoid_radius_m`` from ``avoid_points``: other vessels, for an alternative path
    when the fleet schedule is infeasible).

    >>> h = ConvexHull.rectangle(3.0, 2.0)
    >>> p = plan_docking_path(np.array([10.0, 0.0, np.pi]), np.array([1.5, 0.0, np.pi]), h,
    ...                       1.6, EngagementConfig())
    >>> round(p.length_m, 3), p.xy[-1].round(6).tolist()  # straight in
    (8.5, [1.5, 0.0])
    """
    pose = np.asarray(pose_world, float)
    tgt = np.asarray(target_world, float)
    clearance = config.hull_clearance_m
    if avoid_points is not None and len(avoid_points):
        avoid = np.asarray(avoid_points, float).reshape(-1, 2)
        avoid = avoid[np.linalg.norm(avoid - pose[:2], axis=1) > avoid_radius_m]
    else:
        avoid = None
    sd0 = float(hull.signed_distance_m(pose[:2]))
    first_clearance = min(clearance, sd0 - 0.02)  # a new pass may start inside the margin
    if first_clearance < 0.0:
        return None
    out = -_unit(float(tgt[2]))
    # standoff distances: the standoff pose itself must be clear of the hull margin
    d = np.arange(0.0, 20.0, 0.02)
    sd_line = np.atleast_1d(hull.signed_distance_m(tgt[:2] + d[:, None] * out))
    ok = np.nonzero(sd_line >= clearance + 0.02)[0]
    if len(ok) == 0:
        return None
    d_min = float(d[ok[0]])
    offs = sorted({round(max(d_min, x), 6) for x in config.standoff_distances_m})
    standoffs = [np.array([*(tgt[:2] + o * out), tgt[2]]) for o in offs]
    vias = _via_poses(hull, clearance, config.via_offsets_m)

    cache: dict[int, bool] = {}

    def clear(parts: tuple[DubinsPath, ...]) -> bool:
        for j, part in enumerate(parts):
            key = id(part)
            if key not in cache:
                cache[key] = _path_clear(
                    part, hull, first_clearance if j == 0 else clearance, avoid, avoid_radius_m
                )
            if not cache[key]:
                return False
        return True

    cand: list[tuple[float, tuple[DubinsPath, ...], float]] = []
    first_parts = [dubins_all(pose, so, radius_m)[:4] for so in standoffs]
    for o, parts in zip(offs, first_parts, strict=True):
        cand.extend((p.length_m + o, (p,), o) for p in parts)
    cand.sort(key=lambda c: c[0])
    # the shortest clear direct candidate bounds the rest: a path via a pose is at least as
    # long as the straight lines through it, so a via whose straight-line bound is not
    # shorter cannot win (ties go to direct candidates, listed first) and is not solved
    best_direct = next((c[0] for c in cand if clear(c[1])), math.inf)
    for via in vias:
        bound = math.hypot(via[0] - pose[0], via[1] - pose[1]) + min(
            math.hypot(so[0] - via[0], so[1] - via[1]) + o
            for o, so in zip(offs, standoffs, strict=True))
        if bound >= best_direct:
            continue
        a_parts = dubins_all(pose, via, radius_m)[:3]
        if not a_parts:
            continue
        for o, so in zip(offs, standoffs, strict=True):
            b_parts = dubins_all(via, so, radius_m)[:3]
            for pa in a_parts:
                for pb in b_parts:
                    cand.append((pa.length_m + pb.length_m + o, (pa, pb), o))
    cand.sort(key=lambda c: c[0])
    for _, parts, o in cand:
        if clear(parts):
            segs = [sg for part in parts for sg in part.segments] + [(0.0, o)]
            s, xy, psi, kap = sample_segments(pose, segs, config.path_spacing_m)
            xy[-1] = tgt[:2]  # exact end (round-off)
            desc = " + ".join(p.word for p in parts) + f" + S{o:.2f}"
            back = min(stop_back_m(tgt, hull, config), 0.5 * o) if o > 0 else 0.0
            return _Path(s, xy, np.unwrap(psi), kap, float(s[-1] - o), desc, back)
    return None


# --------------------------------------------------------------------------------------
# space-time speed scheduling along fixed paths
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Obstacle:
    """Another vessel as seen by the scheduler: a plan (moving, then static on arrival) or
    a fixed point."""

    plan: _Plan | None
    point: np.ndarray | None
    d_moving: float
    d_static: float

    def may_reach(self, lo: np.ndarray, hi: np.ndarray) -> bool:
        """Whether this obstacle may come within its radius of the box ``[lo, hi]`` (a
        plan's positions lie on its path, inside the path's bounding box)."""
        r = max(self.d_moving, self.d_static)
        if self.plan is None:
            a = b = self.point
        else:
            a, b = self.plan.path.bounds
        return bool(a[0] - r <= hi[0] and b[0] + r >= lo[0]
                    and a[1] - r <= hi[1] and b[1] + r >= lo[1])

    def positions_and_radii(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.plan is None:
            return np.broadcast_to(self.point, (len(t), 2)), np.full(len(t), self.d_static)
        pos = self.plan.position(t)
        r = np.where(t >= self.plan.arrival_t, self.d_static, self.d_moving)
        return pos, r


def _constant_speed_schedule(path: _Path, s_start: float, t_start: float,
                             max_speed_mps: float) -> tuple[np.ndarray, np.ndarray]:
    """The schedule of a vessel that runs its path at its top speed (no deconfliction)."""
    rest = max(0.0, path.length_m - s_start)
    duration = rest / max(1e-6, max_speed_mps)
    return (np.array([t_start, t_start + duration]), np.array([s_start, path.length_m]))


def schedule_along_path(
    path: _Path,
    s_start: float,
    t_start: float,
    max_speed_mps: float,
    obstacles: list[_Obstacle],
    config: EngagementConfig,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Earliest-arrival speed profile along a fixed path avoiding the obstacles in space-time.

    Dynamic program over cells of arc length ``ds = v_max dt / m`` and steps ``dt``: a cell is
    reachable at step k+1 if one of the m+1 cells behind it (speed 0..v_max) was reachable at
    k and no obstacle is within its radius there and then. Inside the capture zone at the end
    of the path the vessel may not wait (it would latch there), and it may only arrive once no
    higher-ranked vessel will pass within ``separation_static_m`` of its attachment point
    any more (it is static from then on). Backtracking from the first step that reaches the
    goal gives ``(t, s)``; the last sample is the path end. None if infeasible.

    >>> p = _Path(np.array([0.0, 10.0]), np.array([[0.0, 0.0], [10.0, 0.0]]), np.zeros(2),
    ...           np.zeros(2), 0.0, "S")
    >>> t, s = schedule_along_path(p, 0.0, 0.0, 2.0, [], EngagementConfig())
    >>> round(float(t[-1]), 3), round(float(s[-1]), 3)  # free run: 10 m at 2 m/s
    (5.0, 10.0)
    """
    dt = config.schedule_dt_s
    m = max(1, int(config.schedule_cells_per_step))
    ds = max_speed_mps * dt / m
    length = path.length_m
    end_xy = path.xy[-1]
    # only obstacles that ever come within their radius of this path's bounding box can
    # forbid a cell or hold the arrival back: the others are dropped unseen (the result is
    # the same; the cost no longer grows with every vessel of a large fleet)
    lo, hi = path.bounds
    obstacles = [ob for ob in obstacles if ob.may_reach(lo, hi)]
    # when may this vessel be static at its attachment point?
    t_clear = -math.inf
    for ob in obstacles:
        if ob.plan is None:
            if float(np.linalg.norm(ob.point - end_xy)) < ob.d_static:
                return None
            continue
        tt = np.arange(t_start, max(t_start, ob.plan.arrival_t) + dt, dt)
        pos, _ = ob.positions_and_radii(tt)
        near = np.linalg.norm(pos - end_xy, axis=1) < ob.d_static
        if near[-1] and float(np.linalg.norm(ob.plan.path.xy[-1] - end_xy)) < ob.d_static:
            return None  # its attachment point is too close to ours
        if near.any():
            t_clear = max(t_clear, float(tt[np.nonzero(near)[0][-1]]) + 2.0 * dt)
    goal = max(s_start, length - 0.05)
    n_goal = max(0, int(math.ceil((goal - s_start) / ds - 1e-9)))
    if n_goal == 0 and t_start >= t_clear:
        return np.array([t_start]), np.array([length])
    n_cells = n_goal + m + 1
    cell_s = s_start + ds * np.arange(n_cells)
    cell_xy = path.at(cell_s)
    no_wait = cell_s >= length - config.capture_distance_m - 0.1
    no_wait[0] = False  # already there (a new schedule from inside the zone)
    reach = np.zeros(n_cells, dtype=bool)
    reach[0] = True
    history = [reach]
    k_max = int(config.schedule_horizon_s / dt)
    chunk = 100
    k = 0
    found = -1
    while k < k_max and found < 0:
        ks = np.arange(k + 1, min(k + 1 + chunk, k_max + 1))
        times = t_start + ks * dt
        forb = np.zeros((len(ks), n_cells), dtype=bool)
        for ob in obstacles:
            pos, rad = ob.positions_and_radii(times)
            d2 = (cell_xy[None, :, 0] - pos[:, None, 0]) ** 2 + (
                cell_xy[None, :, 1] - pos[:, None, 1]
            ) ** 2
            forb |= d2 < (rad**2)[:, None]
        for j in range(len(ks)):
            new = reach & ~no_wait
            for sh in range(1, m + 1):
                new[sh:] |= reach[:-sh]
            new &= ~forb[j]
            if not new.any():
                return None
            reach = new
            history.append(reach)
            k += 1
            if times[j] >= t_clear and reach[n_goal:].any():
                found = k
                break
    if found < 0:
        return None
    c = n_goal + int(np.argmax(history[found][n_goal:]))
    cells = [c]
    for kk in range(found - 1, -1, -1):
        lo = max(0, c - m)
        window = history[kk][lo : c + 1].copy()
        if no_wait[c]:
            window[-1] = False  # did not wait in a no-wait cell
        idx = np.nonzero(window)[0]
        c = lo + int(idx[-1])
        cells.append(c)
    cells.reverse()
    s = np.minimum(cell_s[np.array(cells)], length)
    s[-1] = length
    t = t_start + dt * np.arange(len(cells))
    return t, s


# --------------------------------------------------------------------------------------
# docking internals
# --------------------------------------------------------------------------------------


def _blocks(path: _Path, point: np.ndarray, radius: float) -> bool:
    """True if ``path`` passes within ``radius`` of ``point`` (a latched vessel there would
    block it)."""
    d = np.linalg.norm(path.xy[:-1] - point, axis=1)
    return bool(np.any(d < radius))


def _initial_ranking(
    paths_only: list[_Path | None],
    targets: np.ndarray,
    speeds: np.ndarray,
    radius: float,
) -> list[int]:
    """Earliest nominal arrival first, subject to: if target j blocks i's path, i goes first."""
    idx = [i for i, p in enumerate(paths_only) if p is not None]
    nominal = {i: paths_only[i].length_m / speeds[i] for i in idx}  # type: ignore[union-attr]
    before: dict[int, set[int]] = {i: set() for i in idx}  # j in before[i]: j must precede i
    for i in idx:
        lo, hi = paths_only[i].bounds  # type: ignore[union-attr]
        for j in idx:
            # a target outside the path's bounding box (+ radius) cannot block it
            if i != j and bool(np.all(targets[j, :2] >= lo - radius)
                               and np.all(targets[j, :2] <= hi + radius)) and _blocks(
                    paths_only[i], targets[j, :2], radius):  # type: ignore[arg-type]
                before[j].add(i)
    order: list[int] = []
    remaining = set(idx)
    while remaining:
        free = [i for i in remaining if not (before[i] & remaining)]
        if not free:  # cycle: cannot be honoured, fall back to nominal order
            free = list(remaining)
        nxt = min(free, key=lambda i: (nominal[i], i))
        order.append(nxt)
        remaining.remove(nxt)
    return order


def _schedule_fleet(
    state: EngagementState,
    paths: list[_Path | None],
    targets: list[np.ndarray],
    s_now: list[float],
    t_now: float,
    poses: np.ndarray,
    latched: np.ndarray,
    ranking: list[int],
    *,
    try_permutations: bool = True,
    memo: dict | None = None,
) -> tuple[list[_Plan | None], list[int], list[str], set[int]]:
    """Schedule every free vessel with a path, in ranking order; repair infeasible rankings
    (promote the vessel that failed; then other rankings). Returns plans, the ranking used,
    notes and the vessels that could not be scheduled (empty on success)."""
    cfg = state.config
    n = len(paths)
    notes: list[str] = []
    fixed: list[_Obstacle] = []
    fixed_at: list[int] = []
    for i in range(n):
        if latched[i]:
            fixed.append(_Obstacle(None, poses[i, :2].copy(), 0.0, cfg.separation_static_m))
            fixed_at.append(i)
        elif paths[i] is None:
            fixed.append(_Obstacle(None, poses[i, :2].copy(), 0.0, cfg.separation_moving_m))
            fixed_at.append(i)
    active = [i for i in ranking if paths[i] is not None and not latched[i]]
    failed: set[int] = set()
    # which vessels can meet at all: bounding boxes of the paths (of the points, for fixed
    # obstacles) closer than the largest separation. A pair that cannot is never handed to
    # schedule_along_path (which would drop it unseen): a vessel is scheduled against its
    # neighbours only, not against the whole fleet.
    reach = max(cfg.separation_moving_m, cfg.separation_static_m)
    lo = np.full((n, 2), np.nan)
    hi = np.full((n, 2), np.nan)
    active_set = set(active)
    for i in range(n):
        if i in active_set:
            lo[i], hi[i] = paths[i].bounds  # type: ignore[union-attr]
        elif latched[i] or paths[i] is None:
            lo[i] = hi[i] = poses[i, :2]
    near = np.all((lo[:, None, :] - reach <= hi[None, :, :])
                  & (hi[:, None, :] + reach >= lo[None, :, :]), axis=2)
    near |= np.isnan(lo).any(axis=1)[:, None] | np.isnan(lo).any(axis=1)[None, :]
    fixed_near = [[k for k, j in enumerate(fixed_at) if near[i, j]] for i in range(n)]

    def pair_radius(i: int, j: int, base: float) -> float:
        # two vessels already closer than the margin: do not demand what cannot be had
        d_now = math.hypot(poses[i, 0] - poses[j, 0], poses[i, 1] - poses[j, 1])
        return min(base, max(cfg.contact_distance_m + 0.02, d_now - 0.05))

    def schedule_one(i: int, done: dict[int, _Plan]) -> _Plan | None:
        obs = [fixed[k] for k in fixed_near[i]]
        for j, pj in done.items():
            if near[i, j]:
                obs.append(
                    _Obstacle(
                        pj,
                        None,
                        pair_radius(i, j, cfg.separation_moving_m),
                        pair_radius(i, j, cfg.separation_static_m),
                    )
                )
        path = paths[i]
        assert path is not None
        res = schedule_along_path(path, s_now[i], t_now, float(state.max_speed_mps[i]), obs, cfg)
        return None if res is None else _Plan(path, targets[i], res[0], res[1])

    # A vessel's schedule depends only on the vessels ranked before it (their paths and
    # progress) and on what is fixed for this call: rankings tried in turn share long
    # prefixes, and so do the re-schedules of _replan with one alternative path. ``memo``
    # maps (prefix id, vessel, its path, its progress) -> (id of the longer prefix, plan);
    # the caller passes one memo only to calls with the same time, poses, latches, targets.
    if memo is None:
        memo = {}

    def attempt(order: list[int]) -> tuple[dict[int, _Plan], int | None]:
        done: dict[int, _Plan] = {}
        key = 0
        for i in order:
            mk = (key, i, paths[i], s_now[i])
            hit = memo.get(mk)
            if hit is None:
                hit = (len(memo) + 1, schedule_one(i, done))
                memo[mk] = hit
            key, plan = hit
            if plan is None:
                failed.add(i)
                return done, i
            done[i] = plan
        return done, None

    def alone(i: int) -> tuple[np.ndarray, np.ndarray] | None:
        mk = ("alone", i, paths[i], s_now[i])
        if mk not in memo:
            path = paths[i]
            assert path is not None
            memo[mk] = schedule_along_path(path, s_now[i], t_now,
                                           float(state.max_speed_mps[i]), [], cfg)
        return memo[mk]

    order = list(active)
    tried: set[tuple[int, ...]] = set()
    best: dict[int, _Plan] | None = None
    for _ in range(len(order) + 1):
        tried.add(tuple(order))
        done, fail = attempt(order)
        if fail is None:
            best = done
            break
        notes.append(f"ranking {order} failed at vessel {fail}")
        order = [fail] + [i for i in order if i != fail]
        if tuple(order) in tried:
            break
    if best is None and try_permutations:
        best_cost = math.inf
        for count, perm in enumerate(itertools.permutations(active)):
            if count >= cfg.max_rankings_tried:
                break
            if perm in tried:
                continue
            done, fail = attempt(list(perm))
            if fail is None:
                cost = sum(p.arrival_t for p in done.values())
                if cost < best_cost:
                    best, best_cost, order = done, cost, list(perm)
    unscheduled: set[int] = set()
    if best is None:
        # last resort: schedule in ranking order, unschedulable vessels run at full speed
        # (once a vessel fails here, every later one is scheduled alone: the vessels
        # before it would be scheduled again with it first, and it would fail again)
        order = list(active)
        best = dict(attempt(order)[0])
        for i in order[len(best):]:
            unscheduled.add(i)
            path = paths[i]
            assert path is not None
            res = alone(i)
            if res is None:  # beyond the schedule's horizon even alone: full speed
                res = _constant_speed_schedule(path, s_now[i], t_now,
                                               float(state.max_speed_mps[i]))
            best[i] = _Plan(path, targets[i], res[0], res[1])
        notes.append(f"no conflict-free ranking; best effort, unscheduled {sorted(unscheduled)}")
        unscheduled |= failed
    plans: list[_Plan | None] = [best.get(i) for i in range(n)]
    full_order = order + [i for i in ranking if i not in order]
    return plans, full_order, notes, unscheduled


def _track(
    plan: _Plan,
    pose: np.ndarray,
    s_hint: float,
    t_plan: float,
    v_max: float,
    r_min: float,
    k_u: float,
    hull: ConvexHull,
    cfg: EngagementConfig,
    run_on_s: float = 0.0,
    u_prev_mps: float = math.inf,
    step_s: float | None = None,
) -> tuple[np.ndarray, float, float, float, float, float]:
    """Velocity command on a plan for a vessel at ``pose`` (its predicted pose when the
    command arrives). Returns (v, s, cross_track, heading_error, speed, to_stop), ``to_stop``
    being the distance left to where the vessel must stop (path end or hull, less the
    stop margin). ``u_prev_mps`` is the speed commanded last step (ArduPilot response: the
    command rises at most ``accel_mps2``)."""
    path = plan.path
    T = cfg.control_period_s
    pos = pose[:2]
    theta = float(pose[2])
    # project on the path near the last arc length
    i0 = int(np.searchsorted(path.s, s_hint - 0.5))
    i1 = int(np.searchsorted(path.s, s_hint + max(1.0, 3.0 * v_max * T))) + 1
    i0 = min(max(0, i0), len(path.s) - 2)
    i1 = min(len(path.s), max(i1, i0 + 2))
    seg_a = path.xy[i0 : i1 - 1]
    seg_b = path.xy[i0 + 1 : i1]
    ab = seg_b - seg_a
    ab2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    u_par = np.clip(np.einsum("ij,ij->i", pos - seg_a, ab) / ab2, 0.0, 1.0)
    proj = seg_a + u_par[:, None] * ab
    j = int(np.argmin(np.einsum("ij,ij->i", proj - pos, proj - pos)))
    s = float(path.s[i0 + j] + u_par[j] * (path.s[i0 + j + 1] - path.s[i0 + j]))
    psi = path.heading_at(s)
    rel = pos - proj[j]
    cross = float(-math.sin(psi) * rel[0] + math.cos(psi) * rel[1])  # left of path positive
    heading_err = float(wrap_angle_rad(theta - psi))
    # speed: the schedule's own speed plus a share of the schedule error (1 = deadbeat)
    s_ref_now = float(plan.s_ref(t_plan))
    v_ff = (float(plan.s_ref(t_plan + T)) - s_ref_now) / T
    u = v_ff + cfg.speed_feedback_fraction * (s_ref_now - s) / T
    u = min(max(u, 0.0), v_max)
    # never run on past the stop point, even if the command is late by the allowance
    to_stop = path.length_m - s - path.stop_back_m
    ray, cos_in = _ray_hull_hit(pos, _unit(theta), hull)
    if math.isfinite(ray):
        to_stop = min(to_stop, ray - cfg.stop_margin_m / max(0.5, cos_in))
    if cfg.vessel_response == "ardupilot":
        u = _ardupilot_speed(u, to_stop, v_max, u_prev_mps, cfg, step_s)
    u = min(u, max(0.0, to_stop) / (T + run_on_s))
    if u <= 1e-9:
        return np.zeros(2), s, cross, heading_err, 0.0, to_stop
    if cfg.vessel_response == "ardupilot":
        # the autopilot steers to the direction it is sent with its own heading controller
        # (lag ~1 s): pure pursuit of a point ahead on the path, further ahead at speed
        ahead = max(cfg.pursuit_lookahead_m, cfg.pursuit_lookahead_s * u)
        if s >= path.s_terminal:
            ahead = min(ahead, max(cfg.terminal_lookahead_m, path.length_m - s))
        p_ahead = path.at(s + ahead)
        if s + ahead > path.length_m:  # past the end: keep on the final line
            p_ahead = path.at(path.length_m) + (s + ahead - path.length_m) * _unit(
                path.heading_at(path.length_m))
        d = p_ahead - pos
        return u * d / max(1e-9, float(np.hypot(d[0], d[1]))), s, cross, heading_err, u, to_stop
    # heading: the path's own turn over the period (curvature feed-forward) plus a share of
    # the heading / line-of-sight error, realised through eq. (2)'s lag
    psi_ahead = path.heading_at(s + u * T)
    if s >= path.s_terminal:
        los = math.atan2(cross, cfg.terminal_lookahead_m)
        # at the very end the heading matters (the latch's cone), a cm or two aside does not
        los *= min(1.0, max(0.0, to_stop / cfg.terminal_heading_only_m))
    else:
        los = math.atan2(cross, cfg.lookahead_m)
    err = float(wrap_angle_rad(psi - los - theta))
    want = (psi_ahead - psi) + cfg.heading_feedback_fraction * err
    off = heading_offset_for_turn(want, u, r_min, k_u, T)
    ang = theta + off
    return u * _unit(ang), s, cross, heading_err, u, to_stop


def _ardupilot_speed(u: float, to_stop_m: float, v_max: float, u_prev_mps: float,
                     cfg: EngagementConfig, step_s: float | None = None) -> float:
    """Speed command shaped for a boat whose speed lags and overshoots (ArduPilot's
    ATC_ACCEL_MAX ramp and speed PID): at most the approach speed; braking early, so that
    the boat is down to ``terminal_speed_mps`` ``terminal_slow_m`` before its stop point
    (the boat is asked for ``decel_mps2``, well inside what it can do, so the lag does not
    carry it on); and rising at most ``accel_mps2`` over ``step_s`` (the time since the last
    command; the control period if not given: a busy ground station steps less often).

    >>> c = EngagementConfig(vessel_response="ardupilot", approach_speed_mps=1.0)
    >>> _ardupilot_speed(2.0, 20.0, 2.0, 0.5, c), _ardupilot_speed(2.0, 20.0, 2.0, 1.0, c)
    (0.525, 1.0)
    >>> round(_ardupilot_speed(2.0, 2.0, 2.0, 1.0, c), 3), _ardupilot_speed(2.0, 1.2, 2.0, 1.0, c)
    (0.539, 0.3)
    >>> round(_ardupilot_speed(2.0, 0.3, 2.0, 1.0, c), 3)  # the last decimetres: slower
    0.2
    """
    v_app = min(v_max, cfg.approach_speed_mps if cfg.approach_speed_mps else v_max)
    brake = math.sqrt(cfg.terminal_speed_mps**2
                      + 2.0 * cfg.decel_mps2 * max(0.0, to_stop_m - cfg.terminal_slow_m))
    # the last decimetres: slower the closer (time constant 1 s), down to a creep
    final = max(cfg.creep_speed_mps, to_stop_m / cfg.final_time_constant_s)
    u = min(u, v_app, brake, final)
    step = cfg.control_period_s if step_s is None else max(cfg.control_period_s, step_s)
    return min(u, max(0.0, u_prev_mps) + cfg.accel_mps2 * step)


def _in_cone(pose: np.ndarray, hull: ConvexHull, cfg: EngagementConfig) -> bool:
    """The latch's own rule (NOTES P9, as ``vehicle_sim.world.World.try_latch`` applies it):
    the heading within the achievable cone of the inward normal of a face within reach."""
    p = np.asarray(pose[:2], float)
    a = hull.vertices_m
    e = hull.edge_vectors_m
    u = np.clip(((p - a) * e).sum(axis=1) / hull.edge_lengths_m**2, 0.0, 1.0)
    d = np.linalg.norm(a + u[:, None] * e - p, axis=1)
    near = d <= max(cfg.capture_distance_m, float(d.min()) + 1e-9)
    h = _unit(float(pose[2]))
    best = max(float(h @ nrm) for nrm, ok in zip(hull.edge_inward_normals, near, strict=True)
               if ok)
    return best >= math.cos(cfg.achievable_cone_rad) - 1e-12


def _p13(pose: np.ndarray, target: np.ndarray, cfg: EngagementConfig) -> tuple[bool, float]:
    dist = float(np.hypot(pose[0] - target[0], pose[1] - target[1]))
    head = abs(float(wrap_angle_rad(pose[2] - target[2])))
    return dist <= cfg.capture_distance_m and head <= cfg.heading_tolerance_rad, dist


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


# --------------------------------------------------------------------------------------
# mission API
# --------------------------------------------------------------------------------------


def start_engagement(
    config: EngagementConfig,
    vessel_poses_world: np.ndarray,
    targets_world: np.ndarray,
    hull_world_vertices_m: np.ndarray,
    max_speed_mps: np.ndarray,
    min_turn_radius_m: np.ndarray,
    heading_gain_K_u: np.ndarray,
) -> EngagementState:
    """Plan the engagement (Section III.B): paths and a fleet schedule for "docking".

    ``targets_world`` rows are ``[x_m, y_m, thrust_heading_rad]`` (the heading the vessel must
    have when latched, NOTES P2/P13). The schedule is anchored at the first
    :func:`engagement_step` call.

    >>> cfg = EngagementConfig()
    >>> hull = ConvexHull.rectangle(3.0, 2.0).vertices_m
    >>> st = start_engagement(cfg, np.array([[10.0, 0.0, np.pi]]), np.array([[1.5, 0, np.pi]]),
    ...                       hull, np.array([2.0]), np.array([1.414]), np.array([1.0]))
    >>> st.status, round(st.plans[0].path.length_m, 2)
    (('planned',), 8.5)
    """
    if config.method not in ("docking", "paper"):
        raise ValueError(f"unknown engagement method {config.method!r}")
    poses = np.asarray(vessel_poses_world, float).reshape(-1, 3)
    targets = np.asarray(targets_world, float).reshape(-1, 3)
    n = len(poses)
    if len(targets) != n:
        raise ValueError("one target per vessel")
    base = EngagementState(
        config=config,
        max_speed_mps=np.broadcast_to(np.asarray(max_speed_mps, float), (n,)).copy(),
        min_turn_radius_m=np.broadcast_to(np.asarray(min_turn_radius_m, float), (n,)).copy(),
        heading_gain_K_u=np.broadcast_to(np.asarray(heading_gain_K_u, float), (n,)).copy(),
        hull_world_vertices_m=np.asarray(hull_world_vertices_m, float).copy(),
        targets_world=targets.copy(),
        plans=(None,) * n,
        ranking=tuple(range(n)),
        progress_s=(0.0,) * n,
        passes=(0,) * n,
        status=("paper",) * n if config.method == "paper" else ("approach",) * n,
    )
    if config.method == "paper":
        return base
    planned = _replan(base, 0.0, poses, np.zeros(n, bool), list(range(n)), targets)
    return _with_events(planned, base)


def _replan(
    state: EngagementState,
    t_plan: float,
    poses: np.ndarray,
    latched: np.ndarray,
    which: list[int],
    targets: np.ndarray,
) -> EngagementState:
    """New paths for ``which`` (a new pass), then reschedule the whole free fleet."""
    cfg = state.config
    hull = ConvexHull.from_vertices(state.hull_world_vertices_m)
    n = len(poses)
    paths: list[_Path | None] = [p.path if p is not None else None for p in state.plans]
    status = list(state.status)
    passes = list(state.passes)
    s_now = list(state.progress_s)
    tg = [p.target if p is not None else targets[i] for i, p in enumerate(state.plans)]
    notes = list(state.notes)
    for i in which:
        if latched[i]:
            continue
        radius = cfg.turn_radius_margin * float(state.min_turn_radius_m[i])
        aim = np.array([targets[i, 0], targets[i, 1], aim_heading_rad(targets[i], hull, cfg)])
        path = plan_docking_path(poses[i], aim, hull, radius, cfg)
        paths[i] = path
        tg[i] = targets[i].copy()
        s_now[i] = 0.0
        passes[i] += 1
        if path is None:
            status[i] = "stuck"
            notes.append(f"t={t_plan:.2f}: vessel {i}: no collision-free path")
        else:
            status[i] = "planned"
            notes.append(f"t={t_plan:.2f}: vessel {i}: pass {passes[i]} {path.description}")
    for i in range(n):
        if latched[i]:
            paths[i] = None
    keep = [i for i in state.ranking if i not in which]
    if state.plans and all(p is None for p in state.plans):
        ranking = _initial_ranking(paths, targets, state.max_speed_mps, cfg.separation_static_m)
        ranking += [i for i in range(n) if i not in ranking]
    else:
        ranking = keep + [i for i in which if i not in keep]
    memo: dict = {}  # one time, one set of poses, latches and targets: schedules are shared
    plans, ranking, more, bad = _schedule_fleet(
        state, paths, tg, s_now, t_plan, poses, latched, ranking, memo=memo
    )
    notes.extend(f"t={t_plan:.2f}: {m}" for m in more)
    if bad:
        # no ranking works with these paths: give a conflicting vessel a path that keeps
        # clear of where the others are now (they may have to wait there)
        for f in sorted(bad):
            others = np.array([poses[j, :2] for j in range(n) if j != f and not latched[j]])
            radius = cfg.turn_radius_margin * float(state.min_turn_radius_m[f])
            aim = np.array([tg[f][0], tg[f][1], aim_heading_rad(tg[f], hull, cfg)])
            alt = plan_docking_path(
                poses[f],
                aim,
                hull,
                radius,
                cfg,
                avoid_points=others,
                avoid_radius_m=cfg.separation_moving_m + 0.5,
            )
            if alt is None:
                continue
            paths2 = list(paths)
            paths2[f] = alt
            s2 = list(s_now)
            s2[f] = 0.0
            plans2, ranking2, more2, bad2 = _schedule_fleet(
                state, paths2, tg, s2, t_plan, poses, latched, ranking, try_permutations=False,
                memo=memo,
            )
            if not bad2:
                notes.append(f"t={t_plan:.2f}: vessel {f}: alternative path {alt.description}")
                plans, ranking, paths, s_now = plans2, ranking2, paths2, s2
                passes[f] += 1
                break
    return dataclasses.replace(
        state,
        plans=tuple(plans),
        ranking=tuple(ranking),
        progress_s=tuple(s_now),
        passes=tuple(passes),
        status=tuple(status),
        notes=tuple(notes[-50:]),
    )


def _halt(
    state: EngagementState,
    time_s: float,
    which: list[int],
    v_cmd: np.ndarray,
    ready: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, EngagementState]:
    """Stop every vessel this step and plan the new passes of ``which`` at the next one.

    Planning takes the ground station a while (tens of milliseconds; several tenths of a
    second of a simulator running ten times faster than real time), and meanwhile every
    vessel keeps its last command: one that was slowing for the hull would run on into it.
    Stopped first, the fleet waits safely (u = 0 at once, eq. 2) and the plan starts from
    where the vessels are."""
    assert state.link is not None
    cmd = np.zeros_like(v_cmd)
    state = dataclasses.replace(
        state,
        pending_pass=tuple(sorted(set(state.pending_pass) | set(which))),
        link=state.link.commanded(float(time_s), cmd, state.config),
    )
    return cmd, ready, state


def engagement_step(
    state: EngagementState,
    time_s: float,
    vessel_poses_world: np.ndarray,
    latched: np.ndarray,
    hull_world_vertices_m: np.ndarray,
    targets_world: np.ndarray,
    *,
    pose_times_s: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, EngagementState]:
    """One control period: velocity commands (n, 2) world m/s (zero for latched vessels),
    ``ready_to_latch`` (n,) per NOTES P13, and the new state.

    ``time_s`` is the mission clock when the poses were read (the commands returned are
    taken as sent then, "Link latency" above); ``pose_times_s`` (n,), optional, is when each
    pose was measured on the same clock, if the transport knows (otherwise a repeated pose
    is taken as a repeated sample).

    >>> cfg = EngagementConfig()
    >>> hull = ConvexHull.rectangle(3.0, 2.0).vertices_m
    >>> poses, tg = np.array([[10.0, 0.0, np.pi]]), np.array([[1.5, 0.0, np.pi]])
    >>> st = start_engagement(cfg, poses, tg, hull, np.array([2.0]), np.array([1.414]),
    ...                       np.array([1.0]))
    >>> v, ready, st = engagement_step(st, 0.0, poses, np.array([False]), hull, tg)
    >>> v.round(6).tolist(), ready.tolist()
    ([[-2.0, 0.0]], [False])
    """
    cfg = state.config
    poses = np.asarray(vessel_poses_world, float).reshape(-1, 3)
    latched = np.asarray(latched, bool).reshape(-1)
    targets = np.asarray(targets_world, float).reshape(-1, 3)
    hull_v = np.asarray(hull_world_vertices_m, float)
    n = len(poses)
    v_cmd = np.zeros((n, 2))
    ready = np.zeros(n, bool)

    if cfg.method == "paper":
        for i in range(n):
            if latched[i]:
                continue
            ok, _ = _p13(poses[i], targets[i], cfg)
            ready[i] = ok
            v = paper_engagement_velocity(
                poses[i, :2],
                targets[i, :2],
                float(targets[i, 2]),
                cfg.gain_K_e,
                literal_gamma=cfg.literal_gamma,
            )
            sp = float(np.linalg.norm(v))
            if sp > state.max_speed_mps[i]:
                v = v * (state.max_speed_mps[i] / sp)
            v_cmd[i] = v
        return v_cmd, ready, state

    if state.t_origin_s is None:
        state = dataclasses.replace(state, t_origin_s=float(time_s))

    # the link: remember what was seen, estimate the round trip, predict where each free
    # vessel will be when this step's command reaches it ("Link latency")
    link = state.link if state.link is not None else LinkHistory.empty(n, cfg)
    before = link
    link = link.observed(float(time_s), poses, ~latched, cfg, pose_times_s)
    if before.sent == 1 and link.cmd_t[-1] > before.cmd_t[-1]:
        # the first command left late (planning): the whole fleet started late, so the
        # schedule starts then too
        late = float(link.cmd_t[-1] - before.cmd_t[-1])
        state = dataclasses.replace(state, t_origin_s=float(state.t_origin_s) + late)
    t_plan = float(time_s) - float(state.t_origin_s)  # type: ignore[arg-type]
    if cfg.latency_s is None:
        link = update_latency_estimate(link, cfg, state.max_speed_mps)
    state = dataclasses.replace(state, link=link)
    free = ~latched
    if free.any():
        age = float(time_s) - link.obs_t[-1]  # > 0: a repeated (older) sample
        poses = poses.copy()
        poses[free] = predict_vessel_poses(
            poses[free],
            state.latency_estimate_s + age[free],
            float(time_s),
            link.cmd_t,
            link.cmd_v[:, free],
            state.max_speed_mps[free],
            state.min_turn_radius_m[free],
            state.heading_gain_K_u[free],
            cfg.prediction_step_s,
        )

    # object moved (hull) or targets changed: new passes for the affected vessels
    which: list[int] = []
    hull_moved = (
        hull_v.shape != state.hull_world_vertices_m.shape
        or float(np.max(np.abs(hull_v - state.hull_world_vertices_m))) > 0.05
    )
    if hull_moved:
        state = dataclasses.replace(state, hull_world_vertices_m=hull_v.copy())
        which = [i for i in range(n) if not latched[i]]
    for i, plan in enumerate(state.plans):
        if plan is None or latched[i] or i in which:
            continue
        moved = float(np.hypot(*(plan.target[:2] - targets[i, :2])))
        turned = abs(float(wrap_angle_rad(plan.target[2] - targets[i, 2])))
        if moved > 0.05 or turned > math.radians(3.0):
            which.append(i)
    old = state
    state = dataclasses.replace(state, events=(), astern_speed_mps=(0.0,) * n)
    pending = [i for i in state.pending_pass if not latched[i]]
    if pending:  # the fleet was halted last step: plan now
        which = sorted(set(which) | set(pending))
        state = dataclasses.replace(state, pending_pass=())
        state = _replan(state, t_plan, poses, latched, which, targets)
    elif which and cfg.halt_to_replan:
        return _halt(state, time_s, which, v_cmd, ready)
    elif which:
        state = _replan(state, t_plan, poses, latched, which, targets)
    if pending or which:
        state = _bound_passes(state)

    hull = ConvexHull.from_vertices(state.hull_world_vertices_m)
    run_on = link.run_on_s(cfg)
    state, v_cmd, ready, new_pass = _track_fleet(state, t_plan, poses, latched, hull, link)
    if new_pass and cfg.halt_to_replan:
        return _halt(state, time_s, new_pass, np.zeros_like(v_cmd), ready)
    if new_pass:
        state = _replan(state, t_plan, poses, latched, new_pass, targets)
        state = _bound_passes(state)
        hull = ConvexHull.from_vertices(state.hull_world_vertices_m)
        progress = list(state.progress_s)
        prev = _previous_speeds(state)
        for i in new_pass:
            plan = state.plans[i]
            if plan is None or state.status[i] == "failed":
                continue
            v, s_i, *_ = _track(plan, poses[i], 0.0, t_plan, float(state.max_speed_mps[i]),
                                float(state.min_turn_radius_m[i]),
                                float(state.heading_gain_K_u[i]), hull, cfg, run_on,
                                float(prev[i]))
            progress[i] = s_i
            v_cmd[i] = v
        state = dataclasses.replace(state, progress_s=tuple(progress))
    state = _with_events(state, old)
    assert state.link is not None
    state = dataclasses.replace(state, link=state.link.commanded(float(time_s), v_cmd, cfg))
    return v_cmd, ready, state

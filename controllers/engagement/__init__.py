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
   round it (``via_poses_max = 2``, off by default: through two, round two corners, where no
   one-via path is clear). The Dubins part must keep ``hull_clearance_m`` from the hull; the
   terminal run is outside the hull by convexity (NOTES P9: thrust within the cone of the
   face normal). A batch screen (``screening``) rejects most failing candidate parts before
   the exact clearance test, without changing which path is chosen.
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
   that keeps clear of where the others are now (its path search screens the candidate
   parts against the other vessels too, ``screening.AvoidGrid``, before the exact test).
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
   The whole fleet is tracked at once (:mod:`controllers.engagement.fleet_tracking`) on a
   table of the plans built once per set of plans and kept in the state
   (:class:`~controllers.engagement.track_table.TrackTable`: every path's samples and
   segments and every schedule concatenated; row searches and interpolations that equal
   ``np.searchsorted`` / ``np.interp`` bit for bit), and the vessels that only keep on
   their way step as arrays (issue 12).
5. **New pass.** If a vessel leaves its path (cross-track or heading error above a
   threshold), is misaligned before the point of no return on its terminal run, or its
   target or the hull moves, it gets a new path from its current pose and the fleet is
   rescheduled with it ranked last; one that has stopped at its end without being ready
   (e.g. a heading the latch would refuse) first backs off (see "Passes" below). With
   ``halt_to_replan`` the whole fleet is first stopped for one step
   and the planning done at the next: planning takes tens of milliseconds (tenths of a
   second of a simulator run ten times faster than real time), during which every vessel
   would keep its last command.

Planning off the control tick: :func:`start_engagement` and :func:`engagement_step` hand
every plan and re-plan to a ``planner`` as a :class:`PlanJob` (its inputs; ``run()`` makes
the plan, pure). :func:`plan_now` (the default) plans when asked; a planner that is not
ready answers None, and until it answers every free vessel holds (zero rows, which the
mission sends as heading holds), none is ready to latch and the plan clock stands still
(the schedules start when the plan comes). A re-plan the fleet needs meanwhile is asked
for once the pending plan has come. The mission plans on a worker thread over MAVLink
(``gcs.planner``) and with :func:`plan_now` in process (deterministic). A planner off the
tick hands its plan over with the plans' tracking table already built
(:func:`with_track_table`), so the tick that takes a plan in does no fleet-wide work
for it.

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
``retry_interval_s``; a retry that finds no path again, from within 5 cm of where the last
search failed, leaves the rest of the fleet on its schedules (only a new path, or a vessel
that moved, re-schedules the fleet), and a search with the inputs of the last failed one
(to round-off) is not run again. Failed passes are bounded by ``max_passes`` (status
"failed", with the reason in ``failures``). No vessel is ever left without a command, and
a stop is never a zero velocity vector (the mission sends zero rows as heading holds,
``astern_speed_mps`` as astern targets). Every status change is in ``events`` for the
mission to report.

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

from controllers.engagement.config import EngagementConfig
from controllers.engagement.docking_paths import plan_docking_path
from controllers.engagement.fleet_tracking import with_track_table
from controllers.engagement.geometry import aim_heading_rad, ray_hull_distance_m, stop_back_m
from controllers.engagement.link import LinkHistory, latency_candidates_s, update_latency_estimate
from controllers.engagement.paper_law import paper_engagement_velocity
from controllers.engagement.plan_job import PlanJob, Planner, plan_now
from controllers.engagement.prediction import predict_vessel_poses
from controllers.engagement.scheduling import schedule_along_path
from controllers.engagement.state import EngagementState
from controllers.engagement.step import engagement_step, start_engagement
from controllers.engagement.tracking import heading_offset_for_turn

__all__ = [
    "EngagementConfig",
    "EngagementState",
    "LinkHistory",
    "PlanJob",
    "Planner",
    "aim_heading_rad",
    "engagement_step",
    "heading_offset_for_turn",
    "latency_candidates_s",
    "paper_engagement_velocity",
    "plan_docking_path",
    "plan_now",
    "predict_vessel_poses",
    "ray_hull_distance_m",
    "schedule_along_path",
    "start_engagement",
    "stop_back_m",
    "update_latency_estimate",
    "with_track_table",
]

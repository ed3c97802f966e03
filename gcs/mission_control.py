"""The control laws the mission applies, as functions of the configuration and the poses:
pose generation (NOTES P7, eq. 5), the PD demand (eq. 7) through the configured allocator
(eqs. 7-8 or the exact one), and what a free boat is sent while engaging."""

from __future__ import annotations

from typing import Any

import numpy as np

from asv_interface.config import MissionConfig
from controllers.allocation import (
    AllocationMatrices,
    AllocationResult,
    allocate_null_space_redistribution,
    allocate_pinv_scaled,
)
from controllers.angles import world_to_body_point
from controllers.attachment import (
    AttachmentResult,
    CapabilityMeasure,
    generate_attachment_poses,
    initial_phantoms,
    poses_from_phantoms,
)
from controllers.manipulation import (
    PdGains,
    body_acceleration_demand,
    pd_world_acceleration_demand,
)
from gcs.vessel import (
    FleetState,
    HeadingSpeedCommand,
    ObjectState,
    VelocityCommand,
    VesselState,
)

MIN_SETPOINT_MPS = 1e-3  # a velocity setpoint slower than this is sent as a heading hold


def allocate(name: str, J: np.ndarray, demand_body: np.ndarray, forward_limit_n: np.ndarray,
             reverse_limit_n: np.ndarray, *, null_space_gain_K_N: float = 1.0,
             max_iterations: int = 50, literal_max_scale: bool = False,
             matrices: AllocationMatrices | None = None) -> AllocationResult:
    """Dispatch to the configured allocator ("pinv", "paper" or "optimal"); ``matrices``:
    J's :func:`controllers.allocation.allocation_matrices`, if already made."""
    if name == "pinv":
        return allocate_pinv_scaled(J, demand_body, forward_limit_n, reverse_limit_n,
                                    matrices=matrices)
    if name == "paper":
        return allocate_null_space_redistribution(
            J, demand_body, forward_limit_n, reverse_limit_n,
            null_space_gain_K_N=null_space_gain_K_N, max_iterations=max_iterations,
            literal_max_scale=literal_max_scale, matrices=matrices)
    if name == "optimal":
        from controllers.allocation_optimal import allocate_optimal

        return allocate_optimal(J, demand_body, forward_limit_n, reverse_limit_n)
    raise ValueError(f"unknown allocator {name!r}")


def allocate_for_object(cfg: MissionConfig, gains: PdGains, matrices: AllocationMatrices,
                        obj: ObjectState, target_world: np.ndarray, allocator: str,
                        forward_limit_n: np.ndarray, reverse_limit_n: np.ndarray,
                        ) -> tuple[np.ndarray, AllocationResult]:
    """The thrust of the vessels whose J (eq. 3: ``thrust_jacobian`` of their body poses)
    and J+ are ``matrices`` (``allocation_matrices(J)``) for eq. (7)'s demand towards
    ``target_world`` (the object's own pose: PD on zero velocity), with the damping feed-
    forward when ``manipulation.damping_feedforward``; returns (J, the allocation)."""
    c = cfg
    J = matrices.jacobian
    world_demand = pd_world_acceleration_demand(
        target_world, obj.pose_world, obj.velocity_world, gains)
    if c.manipulation.damping_feedforward:
        kf, kft = c.object.damping_linear_per_s, c.object.damping_angular_per_s
        if c.object.literal_damping:  # the world damps with the printed K_f [K_f, K_ftheta]
            kf, kft = kf * kf, kf * kft
        body = body_acceleration_demand(
            world_demand, obj.pose_world, obj.velocity_world,
            damping_linear_per_s=kf, damping_angular_per_s=kft)
    else:
        body = body_acceleration_demand(world_demand, obj.pose_world)
    result = allocate(allocator, J, body, forward_limit_n, reverse_limit_n,
                      null_space_gain_K_N=c.manipulation.null_space_gain_K_N,
                      max_iterations=c.manipulation.redistribution_max_iterations,
                      literal_max_scale=c.manipulation.literal_max_scale, matrices=matrices)
    return J, result


def guidance_command(v: VesselState, velocity: np.ndarray, astern_mps: float,
                     ) -> VelocityCommand | HeadingSpeedCommand:
    """What a free boat is sent: the engagement's velocity; backing off: astern on its
    own heading; a stop or a wait: its own heading at speed 0. Never a zero velocity
    vector, which ArduPilot reads as "steer to north" (atan2(0, 0) = 0)."""
    heading = float(v.pose_world[2]) if v.pose_world is not None else 0.0
    if astern_mps > 0:
        return HeadingSpeedCommand(heading, -float(astern_mps))
    vel = np.asarray(velocity, dtype=float)
    if not np.all(np.isfinite(vel)) or float(np.hypot(vel[0], vel[1])) < MIN_SETPOINT_MPS:
        return HeadingSpeedCommand(heading, 0.0)
    return VelocityCommand(vel.copy())


def initial_phantom_poses(cfg: MissionConfig, state: FleetState,
                          obj: ObjectState) -> np.ndarray:
    """Body-frame phantom poses where the centre->vessel rays meet the hull (NOTES P7)."""
    s0, th0 = _initial_phantoms(cfg, state, obj)
    return poses_from_phantoms(cfg.object.hull, s0, th0)


def _initial_phantoms(cfg: MissionConfig, state: FleetState,
                      obj: ObjectState) -> tuple[np.ndarray, np.ndarray]:
    poses = np.array([v.pose_world for v in state.vessels])
    pos_body = world_to_body_point(obj.pose_world, poses[:, :2])
    head_body = poses[:, 2] - obj.pose_world[2]
    return initial_phantoms(cfg.object.hull, pos_body, head_body,
                            cfg.attachment.achievable_cone_rad)


def plan_attachment(cfg: MissionConfig, state: FleetState, obj: ObjectState) -> AttachmentResult:
    """Run the configured pose generator from the vessels' current poses (NOTES P7)."""
    a = cfg.attachment
    hull = cfg.object.hull
    s0, th0 = _initial_phantoms(cfg, state, obj)
    measure = CapabilityMeasure(
        kind="volume" if a.measure == "volume" else "task_compatibility",
        direction_body=a.task_direction_body,
        literal_task_compatibility=a.literal_task_compatibility,
        normalised_jacobian=a.normalised_jacobian,
    )
    kwargs: dict[str, Any] = dict(measure=measure, cone_half_angle_rad=a.achievable_cone_rad,
                                  min_separation_m=a.min_separation_m,
                                  max_iterations=a.max_iterations)
    if a.method == "global":
        from controllers.attachment import generate_attachment_poses_global

        return generate_attachment_poses_global(hull, s0, th0, cfg.object.mass_kg,
                                                cfg.object.inertia_kg_m2, starts=a.global_starts,
                                                **kwargs)
    return generate_attachment_poses(hull, s0, th0, cfg.object.mass_kg,
                                     cfg.object.inertia_kg_m2, **kwargs)

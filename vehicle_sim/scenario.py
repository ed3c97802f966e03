"""Build the simulated :class:`~vehicle_sim.world.World` from a mission config."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from asv_interface.config import MissionConfig
from asv_interface.fault_specs import FaultSpec, parse_fault
from vehicle_sim.faults import FaultSchedule
from vehicle_sim.world import LatchRules, ObjectSpec, VesselSpec, World


def vessel_specs(cfg: MissionConfig) -> list[VesselSpec]:
    """One VesselSpec per ``[[vessels]]`` table, in config order, with the ``[sim]``
    vessel model ("ideal" / "ardupilot") and gripper kind ("sensing" / "servo")."""
    return [
        VesselSpec(
            name=v.name,
            start_pose_world=np.array(v.start_pose_world, dtype=float),
            forward_thrust_limit_n=v.forward_thrust_limit_n,
            reverse_thrust_limit_n=v.reverse_thrust_limit_n,
            length_L_m=v.length_L_m,
            max_rudder_rad=v.max_rudder_rad,
            max_speed_mps=v.max_speed_mps,
            heading_gain_K_u=v.heading_gain_K_u,
            has_gripper=v.has_gripper,
            model=cfg.sim.vessel_model,
            gripper=cfg.sim.gripper,
            hull_mass_kg=v.hull_mass_kg,
            top_speed_mps=v.top_speed_mps,
            sway_damping_per_s=v.sway_damping_per_s,
            turn_radius_full_m=v.turn_radius_full_m,
            cruise_throttle_pct=v.cruise_throttle_pct,
        )
        for v in cfg.vessels
    ]


def object_spec(cfg: MissionConfig) -> ObjectSpec:
    o = cfg.object
    return ObjectSpec(
        hull=o.hull,
        mass_kg=o.mass_kg,
        inertia_kg_m2=o.inertia_kg_m2,
        damping_linear_per_s=o.damping_linear_per_s,
        damping_angular_per_s=o.damping_angular_per_s,
        start_pose_world=np.array(o.start_pose_world, dtype=float),
        literal_damping=o.literal_damping,
    )


def latch_rules(cfg: MissionConfig) -> LatchRules:
    """Latch tolerance: [engagement].capture_distance_m, and the gripper's angular range:
    the planner's achievable cone widened by the docking heading tolerance (P9/P13).

    The pose generator often puts a thrust angle exactly on the cone's edge (a constrained
    optimum), and the engagement latches within the heading tolerance of it; a gripper whose
    range were exactly the planner's cone would refuse half of those arrivals.
    """
    return LatchRules(
        capture_distance_m=cfg.engagement.capture_distance_m,
        achievable_cone_rad=cfg.attachment.achievable_cone_rad
        + cfg.engagement.heading_tolerance_rad,
    )


def autopilot_params(cfg: MissionConfig) -> dict[str, float]:
    """Parameter overrides every simulated autopilot gets from the config, the same for
    both transports (the rest are :class:`~vehicle_sim.autopilot.RoverAutopilot` defaults,
    some per vessel): FS_GCS_ENABLE, SYSID_MYGCS = [gcs].sysid, MOT_SLEWRATE, then
    whatever ``[sim] params`` sets (e.g. unsafe values for a pre-flight check test).

    >>> from asv_interface.config import load_config
    >>> sorted(autopilot_params(load_config("configs/paper.toml")))
    ['FS_GCS_ENABLE', 'MOT_SLEWRATE', 'SYSID_MYGCS']
    """
    out = {
        "FS_GCS_ENABLE": float(cfg.sim.fs_gcs_enable),
        "SYSID_MYGCS": float(cfg.gcs.sysid),
        "MOT_SLEWRATE": float(cfg.sim.mot_slewrate_pct_per_s),
    }
    out.update(dict(cfg.sim.params))
    return out


def fault_schedule(cfg: MissionConfig, extra: Sequence[str | FaultSpec] = (),
                   reboot_silence_s: float | None = None) -> FaultSchedule:
    """The faults of ``[sim] faults`` plus ``extra`` (e.g. ``--fault``), on the config's
    vessels. An empty schedule costs nothing per step.

    >>> from asv_interface.config import load_config
    >>> s = fault_schedule(load_config("configs/paper.toml"), ["kill:asv2@t=3"])
    >>> [(p.spec.kind, p.index) for p in s.pending]
    [('kill', 1)]
    """
    names = [v.name for v in cfg.vessels]
    specs = [parse_fault(f) for f in cfg.sim.faults]
    specs += [f if isinstance(f, FaultSpec) else parse_fault(f) for f in extra]
    silence = cfg.sim.reboot_silence_s if reboot_silence_s is None else reboot_silence_s
    return FaultSchedule(specs, names, reboot_silence_s=silence)


def build_world(cfg: MissionConfig) -> World:
    """The world at t = 0: vessels at their start poses, the object at its start pose.

    >>> from asv_interface.config import load_config
    >>> w = build_world(load_config("configs/paper.toml"))
    >>> w.vessel_count, w.vessel_pose(0).round(3).tolist()
    (4, [10.0, -0.1, 3.142])
    """
    return World(
        vessel_specs(cfg),
        object_spec(cfg),
        latch_rules(cfg),
        contact_distance_m=cfg.engagement.contact_distance_m,
    )

"""The analogues of the paper's Figs. 4-9 (matplotlib, Agg), drawn from :class:`FigureData`.

One code path for every source: :func:`figure_data_from_mission` takes the figures' data
from a mission in memory, :func:`figure_data_from_recording` from a mission recording
(the ``/mission/plan`` and ``/mission/analysis`` channels of :mod:`gcs.recorder`), and
:func:`write_figures` draws either. A run draws its figures from the recording it has
just closed, so ``gcs plot LOG.mcap`` redraws exactly what the run drew, and a run that
crashed or was killed still gets its figures from what reached the disk.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

FIGURES = ("fig4_attachment.png", "fig5_capability.png", "fig6_ellipsoids.png",
           "fig7_engagement.png", "fig8_object_motion.png", "fig9_thrust.png")

#: Units of the attachment measures (J has rows a_x, a_y per N in m/s^2/N = 1/kg, and
#: alpha per N in rad/s^2/N).
MEASURE_UNITS = {
    "volume": "V = sqrt(det J J^T)  [(m/s² per N)² · (rad/s² per N)]",
    "task_compatibility": "alpha along the task direction  [(m/s² or rad/s²) per N]",
}


@dataclass
class FigureData:
    """Everything the six figures show (recorded as the dicts of the row functions below)."""

    # context (from the config)
    hull_vertices_m: np.ndarray
    vessel_names: list[str]
    forward_limit_n: np.ndarray
    reverse_limit_n: np.ndarray
    mass_kg: float
    inertia_kg_m2: float
    allocator: str
    measure: str
    engagement_method: str
    # the attachment plan (None before planning)
    poses_body: np.ndarray | None = None
    initial_poses_body: np.ndarray | None = None
    measure_history: np.ndarray | None = None
    # per tick (the mission's own log: object pose as the mission used it, nan = unknown)
    times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    phases: list[str] = field(default_factory=list)
    object_poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    vessel_poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3)))
    target_poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # per manipulation tick
    manip_times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    raw_thrust_n: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    applied_thrust_n: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    def equals(self, other: FigureData) -> bool:
        """Same data, bit for bit (nan equal to nan)."""
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)
                        and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)):
                    return False
            elif a != b:
                return False
        return True


# --- context, plan and per-tick rows: what the recorder writes -----------------------------
def figure_context(cfg: Any) -> dict[str, Any]:
    """The config values the figures need (from a :class:`asv_interface.config.MissionConfig`)."""
    return {
        "hull_vertices_m": np.asarray(cfg.object.hull.vertices_m, float).tolist(),
        "vessel_names": [v.name for v in cfg.vessels],
        "forward_limit_n": [float(v.forward_thrust_limit_n) for v in cfg.vessels],
        "reverse_limit_n": [float(v.reverse_thrust_limit_n) for v in cfg.vessels],
        "mass_kg": float(cfg.object.mass_kg),
        "inertia_kg_m2": float(cfg.object.inertia_kg_m2),
        "allocator": str(cfg.manipulation.allocator),
        "measure": str(cfg.attachment.measure),
        "engagement_method": str(cfg.engagement.method),
    }


def attachment_plan(mission: Any) -> dict[str, Any] | None:
    """The attachment result as the figures use it (None before planning)."""
    a = mission.attachment
    if a is None:
        return None
    start = (mission.initial_phantom_poses if mission.initial_phantom_poses is not None
             else a.initial_poses_body)
    return {
        "poses_body": np.asarray(a.poses_body, float).tolist(),
        "initial_poses_body": np.asarray(start, float).tolist(),
        "measure_history": np.asarray(a.measure_history, float).tolist(),
    }


def _nan_to_none(a: np.ndarray) -> Any:
    """Plain lists of floats, NaN -> None (JSON has no NaN)."""
    x = np.asarray(a, float)
    if np.isfinite(x).all():
        return x.tolist()
    if x.ndim == 0:
        return None
    return [_nan_to_none(v) for v in x]


def _none_to_nan(v: Any) -> Any:
    if v is None:
        return math.nan
    if isinstance(v, list):
        return [_none_to_nan(x) for x in v]
    return v


def log_row(row: Any) -> dict[str, Any]:
    """One row of the mission's per-tick log (a :class:`gcs.history.LogRow`) as JSON-able
    dict (unknown poses are null)."""
    return {
        "time_s": float(row.time_s),
        "phase": str(row.phase),
        "object_pose": _nan_to_none(row.object_pose),
        "vessel_poses": _nan_to_none(row.vessel_poses),
        "target_pose": _nan_to_none(row.target_pose),
    }


def manip_row(row: Any) -> dict[str, Any]:
    """One row of the mission's manipulation log (a :class:`gcs.history.ManipRow`: thrust
    before / after allocation) as a JSON-able dict."""
    return {
        "time_s": float(row.time_s),
        "raw_thrust_n": np.asarray(row.raw_thrust_n, float).tolist(),
        "applied_thrust_n": np.asarray(row.applied_thrust_n, float).tolist(),
        "scale": float(row.scale),
    }


def figure_data_from_parts(context: Mapping[str, Any], plan: Mapping[str, Any] | None,
                           rows: Sequence[Mapping[str, Any]],
                           manip: Sequence[Mapping[str, Any]]) -> FigureData:
    """:class:`FigureData` from the recorded dicts (the inverse of the row functions)."""
    n = len(context["vessel_names"])

    def arr(v: Any, shape: tuple[int, ...]) -> np.ndarray:
        a = np.asarray(_none_to_nan(v), float)
        return a.reshape(shape) if a.size == 0 else a

    return FigureData(
        hull_vertices_m=np.asarray(context["hull_vertices_m"], float),
        vessel_names=list(context["vessel_names"]),
        forward_limit_n=np.asarray(context["forward_limit_n"], float),
        reverse_limit_n=np.asarray(context["reverse_limit_n"], float),
        mass_kg=float(context["mass_kg"]),
        inertia_kg_m2=float(context["inertia_kg_m2"]),
        allocator=str(context["allocator"]),
        measure=str(context["measure"]),
        engagement_method=str(context["engagement_method"]),
        poses_body=None if plan is None else np.asarray(plan["poses_body"], float),
        initial_poses_body=None if plan is None else np.asarray(plan["initial_poses_body"],
                                                                float),
        measure_history=None if plan is None else np.asarray(plan["measure_history"], float),
        times_s=np.array([r["time_s"] for r in rows], float),
        phases=[str(r["phase"]) for r in rows],
        object_poses=arr([r["object_pose"] for r in rows], (0, 3)),
        vessel_poses=arr([r["vessel_poses"] for r in rows], (0, n, 3)),
        target_poses=arr([r["target_pose"] for r in rows], (0, 3)),
        manip_times_s=np.array([r["time_s"] for r in manip], float),
        raw_thrust_n=arr([r["raw_thrust_n"] for r in manip], (0, n)),
        applied_thrust_n=arr([r["applied_thrust_n"] for r in manip], (0, n)),
    )


def figure_data_from_mission(mission: Any) -> FigureData:
    """The figures' data from a mission in memory (its bounded history: every tick of a run
    shorter than :data:`gcs.history.HISTORY_CAP` ticks, evenly thinned beyond; a run draws
    its figures from its recording, which has every tick)."""
    rows = [log_row(r) for r in mission.log.ticks.rows()]
    manip = [manip_row(r) for r in mission.log.manip.rows()]
    return figure_data_from_parts(figure_context(mission.cfg), attachment_plan(mission), rows,
                                  manip)


def figure_data_from_recording(rec: Any) -> FigureData | None:
    """The figures' data from a :class:`gcs.replay.Recording` (None: no figure channels)."""
    if rec.figure_context is None:
        return None
    return figure_data_from_parts(rec.figure_context, rec.plan, rec.analysis, rec.manip)


# --- drawing (gcs/figure_drawing.py, matplotlib) ---------------------------------------
def write_figures(data: Any, out_dir: Path) -> list[Path]:
    """Write every figure ``data`` (a :class:`FigureData`, or a mission) has data for."""
    if not isinstance(data, FigureData):
        data = figure_data_from_mission(data)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # matplotlib is imported only here: a run with --no-figures, the simulator and every
    # CLI verb start without its ~0.5 s import
    from gcs import figure_drawing

    return figure_drawing.draw_figures(data, out_dir, FIGURES)

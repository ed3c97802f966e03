"""The analogues of the paper's Figs. 4-9, drawn from a finished mission (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from controllers.angles import body_to_world_point  # noqa: E402
from controllers.capability import thrust_jacobian  # noqa: E402
from gcs.mission import Mission  # noqa: E402

FIGURES = ("fig4_attachment.png", "fig5_capability.png", "fig6_ellipsoids.png",
           "fig7_engagement.png", "fig8_object_motion.png", "fig9_thrust.png")


def write_figures(mission: Mission, out_dir: Path) -> list[Path]:
    """Write every figure the mission has data for; returns the paths written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, fn in (("fig4_attachment.png", _fig4), ("fig5_capability.png", _fig5),
                     ("fig6_ellipsoids.png", _fig6), ("fig7_engagement.png", _fig7),
                     ("fig8_object_motion.png", _fig8), ("fig9_thrust.png", _fig9)):
        fig = fn(mission)
        if fig is None:
            continue
        path = out_dir / name
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        written.append(path)
    return written


def _hull_xy(mission: Mission, pose: np.ndarray | None = None) -> np.ndarray:
    v = mission.cfg.object.hull.vertices_m
    pts = v if pose is None else body_to_world_point(pose, v)
    return np.vstack([pts, pts[:1]])


def _fig4(m: Mission):
    a = m.attachment
    if a is None:
        return None
    fig, ax = plt.subplots(figsize=(6, 5))
    h = _hull_xy(m)
    ax.plot(h[:, 0], h[:, 1], "k-", lw=2, label="hull (body frame)")
    start = m.initial_phantom_poses if m.initial_phantom_poses is not None else \
        a.initial_poses_body
    for label, poses, marker in (("initial phantoms", start, "x"),
                                 ("attachment poses", a.poses_body, "o")):
        ax.plot(poses[:, 0], poses[:, 1], marker, ms=9, mfc="none", label=label)
        for p in poses:
            ax.arrow(p[0], p[1], 0.45 * np.cos(p[2]), 0.45 * np.sin(p[2]), head_width=0.08,
                     color="C3" if marker == "o" else "C7", length_includes_head=True)
    for i, p in enumerate(a.poses_body):
        ax.annotate(m.cfg.vessels[i].name, p[:2], textcoords="offset points", xytext=(6, 6))
    ax.set_aspect("equal")
    ax.set_xlabel("x body (m)")
    ax.set_ylabel("y body (m)")
    ax.set_title("Fig. 4 analogue: attachment pose generation (arrows: thrust direction)")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def _fig5(m: Mission):
    a = m.attachment
    if a is None:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(np.arange(len(a.measure_history)), a.measure_history, "-o", ms=3)
    ax.set_xlabel("iteration")
    ax.set_ylabel(f"capability ({m.cfg.attachment.measure})")
    ax.set_title("Fig. 5 analogue: capability during attachment pose generation")
    ax.grid(alpha=0.3)
    return fig


def _ellipse(M2: np.ndarray) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, 200)
    L = np.linalg.cholesky(M2 + 1e-30 * np.eye(2))
    return (L @ np.vstack([np.cos(t), np.sin(t)])).T


def _fig6(m: Mission):
    a = m.attachment
    if a is None:
        return None
    c = m.cfg.object
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    pairs = ((0, 1, "a_x (m/s^2 per N)", "a_y"), (0, 2, "a_x", "alpha (rad/s^2 per N)"),
             (1, 2, "a_y", "alpha"))
    start = m.initial_phantom_poses if m.initial_phantom_poses is not None else \
        a.initial_poses_body
    for label, poses, style in (("start", start, "--"),
                                ("end", a.poses_body, "-")):
        J = thrust_jacobian(poses, c.mass_kg, c.inertia_kg_m2)
        M = J @ J.T
        for ax, (i, j, xl, yl) in zip(axes, pairs, strict=True):
            e = _ellipse(M[np.ix_([i, j], [i, j])])
            ax.plot(e[:, 0], e[:, 1], style, label=label)
            ax.set_xlabel(xl)
            ax.set_ylabel(yl)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Fig. 6 analogue: capability ellipsoid {J q : |q| <= 1}, projections, "
                 "start vs end")
    return fig


def _phase_mask(m: Mission, phases: tuple[str, ...]) -> np.ndarray:
    return np.array([p in phases for p in m.log.phases])


def _fig7(m: Mission):
    if not m.log.times_s or m.attachment is None:
        return None
    mask = _phase_mask(m, ("plan", "engage"))
    if not mask.any():
        return None
    vp = np.array(m.log.vessel_poses)[mask]
    obj = np.array(m.log.object_poses)[mask][0]
    fig, ax = plt.subplots(figsize=(7, 5))
    h = _hull_xy(m, obj)
    ax.fill(h[:, 0], h[:, 1], color="0.85", label="object")
    styles = ["-", "--", "-.", ":"]
    targets = body_to_world_point(obj, m.attachment.poses_body[:, :2])
    for i in range(vp.shape[1]):
        ax.plot(vp[:, i, 0], vp[:, i, 1], styles[i % 4], lw=1.5, label=m.cfg.vessels[i].name)
        ax.plot(vp[0, i, 0], vp[0, i, 1], "k^", ms=5)
        ax.plot(targets[i, 0], targets[i, 1], "ro", ms=5, mfc="none")
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title(f"Fig. 7 analogue: engagement ({m.cfg.engagement.method})")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def _fig8(m: Mission):
    mask = _phase_mask(m, ("manipulate", "hold", "done"))
    if not mask.any():
        return None
    t = np.array(m.log.times_s)[mask]
    obj = np.array(m.log.object_poses)[mask]
    tgt = np.array(m.log.target_poses)[mask]
    fig, ax = plt.subplots(figsize=(7, 6))
    ax.plot(obj[:, 0], obj[:, 1], "-", label="object centre")
    for k in np.linspace(0, len(obj) - 1, 8).astype(int):
        h = _hull_xy(m, obj[k])
        ax.plot(h[:, 0], h[:, 1], "-", color="0.6", lw=0.8)
    ax.plot(tgt[-1, 0], tgt[-1, 1], "r*", ms=12, label="target")
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title("Fig. 8 analogue: object motion (inset: tracking errors)")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)
    inset = ax.inset_axes([0.08, 0.08, 0.38, 0.3])
    err = tgt - obj
    err[:, 2] = np.arctan2(np.sin(err[:, 2]), np.cos(err[:, 2]))
    t0 = t - t[0]
    inset.plot(t0, err[:, 0], label="e_x (m)")
    inset.plot(t0, err[:, 1], label="e_y (m)")
    inset.plot(t0, err[:, 2], label="e_theta (rad)")
    inset.set_xlabel("t (s)", fontsize=7)
    inset.tick_params(labelsize=7)
    inset.legend(fontsize=6)
    inset.grid(alpha=0.3)
    return fig


def _fig9(m: Mission):
    if not m.log.manip_times_s:
        return None
    t = np.array(m.log.manip_times_s)
    t = t - t[0]
    raw = np.array(m.log.raw_thrust_n)
    app = np.array(m.log.applied_thrust_n)
    n = raw.shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.0 * n), sharex=True)
    for i, ax in enumerate(np.atleast_1d(axes)):
        ax.plot(t, raw[:, i], "--", label="J+ A (raw)")
        ax.plot(t, app[:, i], "-", label=f"applied ({m.cfg.manipulation.allocator})")
        ax.axhline(m.forward_limit_n[i], color="r", lw=0.8)
        ax.axhline(-m.reverse_limit_n[i], color="r", lw=0.8)
        ax.set_ylabel(f"{m.cfg.vessels[i].name} (N)")
        ax.grid(alpha=0.3)
        ymax = 1.3 * max(m.forward_limit_n[i], m.reverse_limit_n[i])
        ax.set_ylim(-ymax, ymax)
    np.atleast_1d(axes)[0].legend(fontsize=7, loc="upper right")
    np.atleast_1d(axes)[-1].set_xlabel("time since manipulation start (s)")
    fig.suptitle("Fig. 9 analogue: raw desired thrust vs thrust after allocation "
                 "(red: limits)")
    return fig

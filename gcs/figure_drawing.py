"""Drawing the paper's Figs. 4-9 analogues with matplotlib (Agg) from a
:class:`gcs.plots.FigureData`; :func:`gcs.plots.write_figures` is the entry point and
imports this module only when figures are drawn (matplotlib's import costs ~0.5 s)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from controllers.angles import body_to_world_point  # noqa: E402
from controllers.capability import thrust_jacobian  # noqa: E402
from gcs.plots import MEASURE_UNITS, FigureData  # noqa: E402


def draw_figures(data: FigureData, out_dir: Path, names: Sequence[str]) -> list[Path]:
    """Draw and save every figure ``data`` has data for, named ``names`` (Figs. 4-9)."""
    written = []
    for name, fn in zip(names, (_fig4, _fig5, _fig6, _fig7, _fig8, _fig9), strict=True):
        fig = fn(data)
        if fig is None:
            continue
        path = out_dir / name
        fig.savefig(path, dpi=110, bbox_inches="tight", metadata={"Software": None})
        plt.close(fig)
        written.append(path)
    return written


def _closed(pts: np.ndarray) -> np.ndarray:
    return np.vstack([pts, pts[:1]])


def _hull_xy(d: FigureData, pose: np.ndarray | None = None) -> np.ndarray:
    v = d.hull_vertices_m
    return _closed(v if pose is None else body_to_world_point(pose, v))


def _arrow_handle(color: str, label: str) -> Line2D:
    return Line2D([], [], color=color, marker=r"$\rightarrow$", ms=14, lw=0, label=label)


def _fig4(d: FigureData):
    if d.poses_body is None or d.initial_poses_body is None:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 5))
    h = _hull_xy(d)
    ax.plot(h[:, 0], h[:, 1], "k-", lw=2, label="hull (body frame)")
    for label, poses, marker, color in (("initial phantoms", d.initial_poses_body, "x", "C7"),
                                        ("attachment poses", d.poses_body, "o", "C3")):
        ax.plot(poses[:, 0], poses[:, 1], marker, ms=9, mfc="none", color=color, label=label)
        for p in poses:
            ax.arrow(p[0], p[1], 0.45 * np.cos(p[2]), 0.45 * np.sin(p[2]), head_width=0.08,
                     color=color, length_includes_head=True)
    for i, p in enumerate(d.poses_body):
        ax.annotate(d.vessel_names[i], p[:2], textcoords="offset points", xytext=(6, 6))
    handles, _ = ax.get_legend_handles_labels()
    handles += [_arrow_handle("C7", "thrust direction (initial)"),
                _arrow_handle("C3", "thrust direction (final)")]
    ax.set_aspect("equal")
    ax.set_xlabel("x body (m)")
    ax.set_ylabel("y body (m)")
    ax.set_title("Fig. 4 analogue: attachment pose generation")
    ax.legend(handles=handles, loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def _fig5(d: FigureData):
    if d.measure_history is None:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4))
    ax.plot(np.arange(len(d.measure_history)), d.measure_history, "-o", ms=3)
    ax.set_xlabel("iteration")
    ax.set_ylabel(MEASURE_UNITS.get(d.measure, d.measure), fontsize=8)
    ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
    ax.set_title(f"Fig. 5 analogue: capability ({d.measure}) during pose generation")
    ax.grid(alpha=0.3)
    return fig


def _ellipse(M2: np.ndarray) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, 200)
    L = np.linalg.cholesky(M2 + 1e-30 * np.eye(2))
    return (L @ np.vstack([np.cos(t), np.sin(t)])).T


def _fig6(d: FigureData):
    if d.poses_body is None or d.initial_poses_body is None:
        return None
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.6), layout="constrained")
    # J's rows in readable units: 1e-3 (m/s^2 per N), 1e-3 (rad/s^2 per N)
    names = ("a_x  (10⁻³ m/s² per N)", "a_y  (10⁻³ m/s² per N)", "α  (10⁻³ rad/s² per N)")
    pairs = ((0, 1), (0, 2), (1, 2))
    for label, poses, style in (("start (initial phantoms)", d.initial_poses_body, "--"),
                                ("end (attachment poses)", d.poses_body, "-")):
        J = thrust_jacobian(poses, d.mass_kg, d.inertia_kg_m2) * 1e3
        M = J @ J.T
        for ax, (i, j) in zip(axes, pairs, strict=True):
            e = _ellipse(M[np.ix_([i, j], [i, j])])
            ax.plot(e[:, 0], e[:, 1], style, label=label)
    for ax, (i, j) in zip(axes, pairs, strict=True):
        ax.set_xlabel(names[i])
        ax.set_ylabel(names[j])
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    fig.suptitle("Fig. 6 analogue: capability ellipsoid {J q : |q| <= 1} in three projections, "
                 "start vs end")
    return fig


def _phase_mask(d: FigureData, phases: tuple[str, ...]) -> np.ndarray:
    return np.array([p in phases for p in d.phases], dtype=bool)


def _fig7(d: FigureData):
    if not len(d.times_s) or d.poses_body is None:
        return None
    mask = _phase_mask(d, ("plan", "engage"))
    if not mask.any():
        return None
    vp = d.vessel_poses[mask]
    obj = d.object_poses[mask][0]
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    h = _hull_xy(d, obj)
    ax.fill(h[:, 0], h[:, 1], color="0.85", label="object")
    styles = ["-", "--", "-.", ":"]
    targets = body_to_world_point(obj, d.poses_body[:, :2])
    for i in range(vp.shape[1]):
        ax.plot(vp[:, i, 0], vp[:, i, 1], styles[i % 4], lw=1.5, label=d.vessel_names[i])
        ax.plot(vp[0, i, 0], vp[0, i, 1], "k^", ms=6)
        ax.plot(targets[i, 0], targets[i, 1], "ro", ms=6, mfc="none")
    handles, _ = ax.get_legend_handles_labels()
    handles += [Line2D([], [], color="k", marker="^", lw=0, label="start"),
                Line2D([], [], color="r", marker="o", mfc="none", lw=0,
                       label="attachment target")]
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title(f"Fig. 7 analogue: engagement ({d.engagement_method})")
    ax.legend(handles=handles, fontsize=8, loc="center left", bbox_to_anchor=(1.02, 0.5))
    ax.grid(alpha=0.3)
    return fig


def _distinct_targets(tgt: np.ndarray, t: np.ndarray) -> list[tuple[float, np.ndarray]]:
    out: list[tuple[float, np.ndarray]] = []
    for time_s, p in zip(t, tgt, strict=True):
        if not out or not np.allclose(out[-1][1], p):
            out.append((float(time_s), p))
    return out


def _fig8(d: FigureData):
    mask = _phase_mask(d, ("manipulate", "hold", "done"))
    if not mask.any():
        return None
    t = d.times_s[mask]
    obj = d.object_poses[mask]
    tgt = d.target_poses[mask]
    good = np.all(np.isfinite(obj), axis=1)
    t, obj, tgt = t[good], obj[good], tgt[good]
    if not len(t):
        return None
    fig, (ax, ex) = plt.subplots(2, 1, figsize=(7.5, 9), height_ratios=(3, 1.3),
                                 layout="constrained")
    ax.plot(obj[:, 0], obj[:, 1], "-", color="C0", label="object centre")
    for k in np.linspace(0, len(obj) - 2, 7).astype(int):
        h = _hull_xy(d, obj[k])
        ax.plot(h[:, 0], h[:, 1], "-", color="0.65", lw=0.8)
    h = _hull_xy(d, obj[-1])
    ax.plot(h[:, 0], h[:, 1], "-", color="C0", lw=1.8, label="final outline")
    handles, _ = ax.get_legend_handles_labels()
    handles.insert(1, Line2D([], [], color="0.65", lw=0.8, label="outline along the way"))
    t0 = t[0]
    targets = _distinct_targets(tgt, t)
    for n, (ts, p) in enumerate(targets):
        c = f"C{3 + n}"
        h = _hull_xy(d, p)
        ax.plot(h[:, 0], h[:, 1], ":", color=c, lw=1.2)
        label = "target" if n == 0 else f"target {n + 1} (new goal at t = {ts - t0:.1f} s)"
        handles.append(Line2D([], [], color=c, marker="*", ms=12, ls=":", label=label))
        ax.plot(p[0], p[1], "*", color=c, ms=14)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title("Fig. 8 analogue: object motion (dotted: hull at the target)")
    ax.legend(handles=handles, fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    err = tgt - obj
    err[:, 2] = np.arctan2(np.sin(err[:, 2]), np.cos(err[:, 2]))
    ex.plot(t - t0, err[:, 0], label="e_x (m)")
    ex.plot(t - t0, err[:, 1], label="e_y (m)")
    ex.plot(t - t0, err[:, 2], label="e_θ (rad)")
    for n, (ts, _p) in enumerate(targets[1:], start=1):
        ex.axvline(ts - t0, color=f"C{3 + n}", ls=":", lw=1.2,
                   label="new goal" if n == 1 else None)
    ex.set_xlabel("time since manipulation start (s)")
    ex.set_ylabel("tracking error (m, rad)")
    ex.legend(fontsize=8, loc="upper right")
    ex.grid(alpha=0.3)
    return fig


def _fig9(d: FigureData):
    if not len(d.manip_times_s):
        return None
    t = d.manip_times_s - d.manip_times_s[0]
    raw, app = d.raw_thrust_n, d.applied_thrust_n
    n = raw.shape[1]
    fig, grid = plt.subplots(n, 1, figsize=(8, 2.0 * n), sharex=True, layout="constrained",
                             squeeze=False)
    axes = grid[:, 0]
    for i, ax in enumerate(axes):
        ax.plot(t, raw[:, i], "--", label="J+ A (raw)")
        ax.plot(t, app[:, i], "-", label=f"applied ({d.allocator})")
        ax.axhline(d.forward_limit_n[i], color="r", lw=0.8, label="thrust limits")
        ax.axhline(-d.reverse_limit_n[i], color="r", lw=0.8)
        ax.set_ylabel(f"{d.vessel_names[i]} (N)")
        ax.grid(alpha=0.3)
        ymax = 1.3 * max(d.forward_limit_n[i], d.reverse_limit_n[i])
        ax.set_ylim(-ymax, ymax)
    axes[0].legend(fontsize=7, loc="upper right", ncols=3)
    axes[-1].set_xlabel("time since manipulation start (s)")
    fig.suptitle("Fig. 9 analogue: raw desired thrust vs thrust after allocation")
    return fig

"""Dubins shortest paths for the vessels of eq. (1) (forward-only, bounded curvature).

A vessel under eq. (2) moves forward only and turns no tighter than the radius
``R = 2L / sin(delta_max)`` (:func:`controllers.kinematics.min_turn_radius_m`), so its
shortest path between two poses is one of Dubins' six words LSL, RSR, LSR, RSL, RLR, LRL
(L = left arc at radius R, S = straight, R = right arc). The engagement controller
(``controllers.engagement``, method "docking") plans with these and the benchmark uses the
shortest one at the minimum radius as its lower bound on the time to dock.

A path is a start pose plus a tuple of ``(curvature_per_m, length_m)`` segments; poses are
world-frame ``[x_m, y_m, theta_rad]`` with theta counter-clockwise from +x (NOTES P1).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from controllers.angles import wrap_angle_rad

WORDS: tuple[str, ...] = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")
_TWO_PI = 2.0 * math.pi
_ENDPOINT_TOL = 1e-6


def _mod2pi(angle: float) -> float:
    """Angle in [0, 2 pi); a hair below 2 pi (round-off) counts as 0, not a full turn."""
    a = angle - _TWO_PI * math.floor(angle / _TWO_PI)
    return 0.0 if a > _TWO_PI - 1e-9 else a


@dataclass(frozen=True)
class DubinsPath:
    """One Dubins word from ``start_pose`` at turn radius ``radius_m``.

    ``segment_lengths_m`` are arc lengths in metres (arcs: angle x radius).

    >>> p = dubins_shortest(np.array([0.0, 0.0, 0.0]), np.array([5.0, 0.0, 0.0]), 1.0)
    >>> p.word, round(p.length_m, 6)
    ('LSL', 5.0)
    """

    start_pose: tuple[float, float, float]
    word: str
    segment_lengths_m: tuple[float, float, float]
    radius_m: float

    @functools.cached_property  # (computed once: the path searches ask many times)
    def length_m(self) -> float:
        return float(sum(self.segment_lengths_m))

    @functools.cached_property
    def segments(self) -> tuple[tuple[float, float], ...]:
        """``(curvature_per_m, length_m)`` per segment (left turns positive).

        >>> p = dubins_shortest(np.zeros(3), np.array([0.0, 2.0, np.pi]), 1.0)  # a U-turn
        >>> p.word, [(k, round(ln, 6)) for k, ln in p.segments]
        ('LSL', [(1.0, 3.141593), (0.0, 0.0), (1.0, 0.0)])
        """
        k = {"L": 1.0 / self.radius_m, "S": 0.0, "R": -1.0 / self.radius_m}
        return tuple((k[c], ln) for c, ln in zip(self.word, self.segment_lengths_m, strict=True))

    def end_pose(self) -> np.ndarray:
        """Where the path ends (its segments driven from the start pose).

        >>> dubins_shortest(np.zeros(3), np.array([0.0, 2.0, np.pi]), 1.0).end_pose().round(6)
        array([0.      , 2.      , 3.141593])
        """
        return advance_segments(np.asarray(self.start_pose, float), self.segments)


def _advance_fast(
    x: float, y: float, th: float, curvature_per_m: float, length_m: float
) -> tuple[float, float, float]:
    dth = curvature_per_m * length_m
    if abs(dth) < 1e-12:
        return x + length_m * math.cos(th), y + length_m * math.sin(th), th
    r = 1.0 / curvature_per_m
    return (
        x + r * (math.sin(th + dth) - math.sin(th)),
        y - r * (math.cos(th + dth) - math.cos(th)),
        th + dth,
    )


def advance_pose(pose: np.ndarray, curvature_per_m: float, length_m: float) -> np.ndarray:
    """The pose after driving ``length_m`` along a segment of constant curvature (eq. 1).

    >>> advance_pose(np.array([0.0, 0.0, 0.0]), 1.0, math.pi / 2).round(6)  # quarter circle
    array([1.      , 1.      , 1.570796])
    """
    x, y, th = (float(v) for v in pose)
    dth = curvature_per_m * length_m
    if abs(dth) < 1e-12:
        return np.array([x + length_m * math.cos(th), y + length_m * math.sin(th), th])
    r = 1.0 / curvature_per_m
    return np.array(
        [
            x + r * (math.sin(th + dth) - math.sin(th)),
            y - r * (math.cos(th + dth) - math.cos(th)),
            float(wrap_angle_rad(th + dth)),
        ]
    )


def advance_segments(pose: np.ndarray, segments) -> np.ndarray:
    """Chain :func:`advance_pose` over ``(curvature, length)`` segments.

    >>> advance_segments(np.zeros(3), [(0.0, 1.0), (0.0, 2.0)]).round(6)
    array([3., 0., 0.])
    """
    p = np.asarray(pose, dtype=float)
    for k, ln in segments:
        p = advance_pose(p, k, ln)
    return p


def _word_params(word: str, a: float, b: float, d: float) -> tuple[float, float, float] | None:
    """Normalised (unit radius) segment parameters of one word, or None if infeasible.

    Start at the origin heading ``a``, end at (d, 0) heading ``b`` (Shkel & Lumelsky).
    """
    sa, sb, ca, cb = math.sin(a), math.sin(b), math.cos(a), math.cos(b)
    cab = math.cos(a - b)
    tiny = -1e-10  # a CSC straight of length ~0 may come out as sqrt(-1e-16)
    if word == "LSL":
        p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sa - sb)
        if p2 < tiny:
            return None
        p2 = max(p2, 0.0)
        if p2 < 1e-18:  # both poses on one left circle: a single arc
            return _mod2pi(b - a), 0.0, 0.0
        tmp = math.atan2(cb - ca, d + sa - sb)
        return _mod2pi(-a + tmp), math.sqrt(p2), _mod2pi(b - tmp)
    if word == "RSR":
        p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sb - sa)
        if p2 < tiny:
            return None
        p2 = max(p2, 0.0)
        if p2 < 1e-18:  # both poses on one right circle: a single arc
            return _mod2pi(a - b), 0.0, 0.0
        tmp = math.atan2(ca - cb, d - sa + sb)
        return _mod2pi(a - tmp), math.sqrt(p2), _mod2pi(-b + tmp)
    if word == "LSR":
        p2 = -2.0 + d * d + 2.0 * cab + 2.0 * d * (sa + sb)
        if p2 < tiny:
            return None
        p2 = max(p2, 0.0)
        p = math.sqrt(p2)
        tmp = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        return _mod2pi(-a + tmp), p, _mod2pi(-b + tmp)
    if word == "RSL":
        p2 = d * d - 2.0 + 2.0 * cab - 2.0 * d * (sa + sb)
        if p2 < tiny:
            return None
        p2 = max(p2, 0.0)
        p = math.sqrt(p2)
        tmp = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        return _mod2pi(a - tmp), p, _mod2pi(b - tmp)
    if word == "RLR":
        tmp = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0
        if abs(tmp) > 1.0 + 1e-12:
            return None
        tmp = max(-1.0, min(1.0, tmp))
        p = _mod2pi(_TWO_PI - math.acos(tmp))
        t = _mod2pi(a - math.atan2(ca - cb, d - sa + sb) + p / 2.0)
        return t, p, _mod2pi(a - b - t + p)
    if word == "LRL":
        tmp = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0
        if abs(tmp) > 1.0 + 1e-12:
            return None
        tmp = max(-1.0, min(1.0, tmp))
        p = _mod2pi(_TWO_PI - math.acos(tmp))
        t = _mod2pi(-a - math.atan2(ca - cb, d + sa - sb) + p / 2.0)
        return t, p, _mod2pi(b - a - t + p)
    raise ValueError(f"unknown Dubins word {word!r}")


def dubins_all(start_pose: np.ndarray, end_pose: np.ndarray, radius_m: float) -> list[DubinsPath]:
    """Every feasible Dubins word from ``start_pose`` to ``end_pose``, shortest first.

    Each candidate is checked by integrating it (endpoint within 1e-6 m / rad); words whose
    closed form does not reach the goal are dropped.

    >>> paths = dubins_all(np.zeros(3), np.array([0.0, 4.0, math.pi]), 2.0)
    >>> paths[0].word, round(paths[0].length_m / math.pi, 6)  # a U-turn: half a circle
    ('LSL', 2.0)
    """
    if radius_m <= 0:
        raise ValueError("turn radius must be positive")
    s = np.asarray(start_pose, dtype=float)
    e = np.asarray(end_pose, dtype=float)
    dx, dy = float(e[0] - s[0]), float(e[1] - s[1])
    d = math.hypot(dx, dy) / radius_m
    phi = math.atan2(dy, dx) if d > 1e-12 else 0.0
    a = _mod2pi(float(s[2]) - phi)
    b = _mod2pi(float(e[2]) - phi)
    out: list[DubinsPath] = []
    for word in WORDS:
        prm = _word_params(word, a, b, d)
        if prm is None:
            continue
        p0, p1, p2 = prm
        lengths = (float(p0) * radius_m, float(p1) * radius_m, float(p2) * radius_m)
        path = DubinsPath((float(s[0]), float(s[1]), float(s[2])), word, lengths, radius_m)
        x, y, th = path.start_pose
        for k, ln in path.segments:
            x, y, th = _advance_fast(x, y, th, k, ln)
        dth = float(wrap_angle_rad(th - float(e[2])))
        err = max(abs(x - float(e[0])), abs(y - float(e[1])), abs(dth))
        if err <= _ENDPOINT_TOL * max(1.0, radius_m):
            out.append(path)
    out.sort(key=lambda p: p.length_m)
    return out


def dubins_shortest(start_pose: np.ndarray, end_pose: np.ndarray, radius_m: float) -> DubinsPath:
    """The shortest Dubins path (Dubins 1957: one of the six words is optimal).

    >>> p = dubins_shortest(np.zeros(3), np.array([0.0, 0.0, math.pi]), 1.0)
    >>> p.word in ("LRL", "RLR", "LSL", "RSR"), p.length_m > math.pi
    (True, True)
    """
    paths = dubins_all(start_pose, end_pose, radius_m)
    if not paths:  # cannot happen: LSL/RSR are always feasible
        raise RuntimeError("no Dubins word reaches the goal")
    return paths[0]


def dubins_length_m(start_pose: np.ndarray, end_pose: np.ndarray, radius_m: float) -> float:
    """Length of the shortest Dubins path.

    >>> round(dubins_length_m(np.zeros(3), np.array([3.0, 4.0, 0.0]), 1e-6), 4)  # tiny R
    5.0
    """
    return dubins_shortest(start_pose, end_pose, radius_m).length_m


def sample_segments(
    start_pose: np.ndarray, segments, spacing_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sample a chain of constant-curvature segments at (at most) ``spacing_m``.

    Returns ``(s_m, xy_m (N, 2), heading_rad (N,) unwrapped, curvature_per_m (N,))``; the
    curvature at a sample is that of the segment starting there. Segment ends are always
    samples, so the last sample is the exact end pose.

    >>> s, xy, th, k = sample_segments(np.zeros(3), [(0.0, 1.0)], 0.5)
    >>> s.tolist(), xy[:, 0].tolist()
    ([0.0, 0.5, 1.0], [0.0, 0.5, 1.0])
    """
    s_all: list[np.ndarray] = []
    xy_all: list[np.ndarray] = []
    th_all: list[np.ndarray] = []
    k_all: list[np.ndarray] = []
    x0, y0, th0 = (float(v) for v in start_pose)
    s0 = 0.0
    segs = [(float(k), float(ln)) for k, ln in segments if ln > 1e-12]
    for j, (k, ln) in enumerate(segs):
        n = max(1, int(math.ceil(ln / spacing_m - 1e-9)))
        last = j == len(segs) - 1
        u = np.linspace(0.0, ln, n + 1)
        if not last:
            u = u[:-1]
        th = th0 + k * u
        if abs(k) < 1e-12:
            x = x0 + u * math.cos(th0)
            y = y0 + u * math.sin(th0)
        else:
            r = 1.0 / k
            x = x0 + r * (np.sin(th) - math.sin(th0))
            y = y0 - r * (np.cos(th) - math.cos(th0))
        s_all.append(s0 + u)
        xy_all.append(np.stack([x, y], axis=1))
        th_all.append(th)
        k_all.append(np.full(len(u), k))
        # exact segment end
        th1 = th0 + k * ln
        if abs(k) < 1e-12:
            x0, y0 = x0 + ln * math.cos(th0), y0 + ln * math.sin(th0)
        else:
            r = 1.0 / k
            x0, y0 = (
                x0 + r * (math.sin(th1) - math.sin(th0)),
                y0 - r * (math.cos(th1) - math.cos(th0)),
            )
        th0 = th1
        s0 += ln
    if not segs:
        return np.zeros(1), np.array([[x0, y0]]), np.array([th0]), np.zeros(1)
    return (
        np.concatenate(s_all),
        np.concatenate(xy_all),
        np.concatenate(th_all),
        np.concatenate(k_all),
    )

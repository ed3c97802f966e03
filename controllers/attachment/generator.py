"""The paper's generator, eq. (5): one climb from the initial phantoms (with the NOTES P10
restart), or a stack of climbs from many starts.
"""

from __future__ import annotations

import numpy as np

from controllers.attachment.boundary import DEFAULT_ACHIEVABLE_CONE_RAD
from controllers.attachment.climb import _Climber
from controllers.attachment.measure import CapabilityMeasure
from controllers.attachment.phantoms import (
    min_pairwise_distance_m,
    poses_from_phantoms,
    spread_phantoms,
)
from controllers.attachment.results import AttachmentResult
from controllers.hull import ConvexHull

CORNER_RULES = ("transfer", "strict")


def _check_corner_rule(corner_rule: str) -> None:
    if corner_rule not in CORNER_RULES:
        raise ValueError(f"corner_rule must be one of {CORNER_RULES}, got {corner_rule!r}")


def generate_attachment_poses(
    hull: ConvexHull,
    initial_s_m: np.ndarray,
    initial_theta_rad: np.ndarray,
    mass_kg: float,
    inertia_kg_m2: float,
    *,
    measure: CapabilityMeasure | None = None,
    cone_half_angle_rad: float = DEFAULT_ACHIEVABLE_CONE_RAD,
    min_separation_m: float = 0.5,
    max_iterations: int = 2000,
    initial_step: float = 0.05,
    tolerance: float = 1e-9,
    corner_rule: str = "transfer",
) -> AttachmentResult:
    """Eq. (5), sampled: climb the capability measure from the given phantoms (the paper's
    method; NOTES P6-P10; ``corner_rule`` as in the module docstring).

    >>> from controllers.attachment.phantoms import initial_phantoms
    >>> hull = ConvexHull.rectangle(3.0, 2.0)
    >>> s0, th0 = initial_phantoms(hull, np.array([[10, -0.1], [15, 0], [13, 0.1], [7, 0.5]]),
    ...                            np.array([np.pi, np.pi, np.pi, np.pi + 0.1]),
    ...                            DEFAULT_ACHIEVABLE_CONE_RAD)
    >>> r = generate_attachment_poses(hull, s0, th0, 1000.0, 1083.0)
    >>> r.monotone, r.measure_final > 1000 * r.measure_initial
    (True, True)
    >>> strict = generate_attachment_poses(hull, s0, th0, 1000.0, 1083.0, corner_rule="strict")
    >>> bool(np.all(strict.poses_body[:, 0] == 1.5)), r.measure_final > strict.measure_final
    (True, True)
    """
    _check_corner_rule(corner_rule)
    climber = _Climber(hull, mass_kg, inertia_kg_m2, measure or CapabilityMeasure(),
                       cone_half_angle_rad, min_separation_m, max_iterations, initial_step,
                       tolerance, corner_rule)
    b = climber.boundary
    s0, e0, v0 = b.locate(np.asarray(initial_s_m, dtype=float))
    th0 = b.project(e0, v0, np.asarray(initial_theta_rad, dtype=float))
    result = climber.climb(s0[None], th0[None]).result(0)
    if min_pairwise_distance_m(result.poses_body[:, :2]) >= min_separation_m - 1e-9:
        return result
    # NOTES P10: a pair ended closer than sigma; climb from the spread start and from the
    # spread end state with sigma enforced from the first step, keep the higher
    restarts_s = [spread_phantoms(hull, s0, min_separation_m)]
    restarts_th = [th0]
    try:
        restarts_s.append(spread_phantoms(hull, result.arc_positions_m, min_separation_m))
        restarts_th.append(result.poses_body[:, 2])
    except ValueError:
        pass
    s1, e1, v1 = b.locate(np.array(restarts_s))
    again = climber.climb(s1, b.project(e1, v1, np.array(restarts_th)))
    best = int(np.argmax(again.final_values))
    r = again.result(best)
    return AttachmentResult(
        r.poses_body, r.arc_positions_m, r.measure_history, r.iterations, r.converged, True,
        poses_from_phantoms(hull, s0, th0),
    )


def generate_attachment_poses_many(
    hull: ConvexHull,
    starts_s_m: np.ndarray,
    starts_theta_rad: np.ndarray,
    mass_kg: float,
    inertia_kg_m2: float,
    *,
    measure: CapabilityMeasure | None = None,
    cone_half_angle_rad: float = DEFAULT_ACHIEVABLE_CONE_RAD,
    min_separation_m: float = 0.5,
    max_iterations: int = 2000,
    initial_step: float = 0.05,
    tolerance: float = 1e-9,
    corner_rule: str = "transfer",
    chunk: int = 2048,
) -> list[AttachmentResult]:
    """Eq. (5) from a stack of starts (rows of ``starts_*``), climbed together; the same
    climb as :func:`generate_attachment_poses` row by row, without its sigma restart (the
    starts should already be sigma apart, as :func:`attachment_starts` makes them).

    >>> from controllers.attachment.phantoms import attachment_starts
    >>> S, TH = attachment_starts(ConvexHull.rectangle(3.0, 2.0), 4, 4,
    ...                           DEFAULT_ACHIEVABLE_CONE_RAD, 0.5, np.random.default_rng(0))
    >>> rs = generate_attachment_poses_many(ConvexHull.rectangle(3.0, 2.0), S, TH, 1e3, 1083.0)
    >>> len(rs), all(r.monotone for r in rs)
    (4, True)
    """
    _check_corner_rule(corner_rule)
    climber = _Climber(hull, mass_kg, inertia_kg_m2, measure or CapabilityMeasure(),
                       cone_half_angle_rad, min_separation_m, max_iterations, initial_step,
                       tolerance, corner_rule)
    S = np.atleast_2d(np.asarray(starts_s_m, dtype=float))
    TH = np.atleast_2d(np.asarray(starts_theta_rad, dtype=float))
    out: list[AttachmentResult] = []
    for lo in range(0, len(S), chunk):
        stack = climber.climb(S[lo:lo + chunk], TH[lo:lo + chunk])
        out.extend(stack.result(b) for b in range(len(stack.count)))
    return out

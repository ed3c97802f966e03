"""Paths via two via poses (``EngagementConfig.via_poses_max = 2``, off by default): where
no path via one pose beside the hull is clear - a target on the far side of a long hull,
two corners away - the planner goes round both corners; the path keeps the hull clearance,
ends at the target, and a search with a one-via path is unchanged.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from controllers.engagement import EngagementConfig, plan_docking_path
from controllers.engagement.geometry import aim_heading_rad
from controllers.hull import ConvexHull

BARGE = ConvexHull.rectangle(60.0, 40.0)  # the barge (bench/fleet_scale.py)
CFG = EngagementConfig()
TWO = dataclasses.replace(CFG, via_poses_max=2)


def _aim(target: np.ndarray, hull: ConvexHull) -> np.ndarray:
    return np.array([target[0], target[1], aim_heading_rad(target, hull, CFG)])


def test_two_vias_are_off_by_default():
    assert EngagementConfig().via_poses_max == 1


def test_a_target_two_corners_away_gets_a_path_round_both():
    """Vessel 8 of the 240-vessel scenario: starts east of the barge, docks on its west
    side; no one-via path is clear."""
    start, aim = np.array([42.0, -12.27, 2.9]), _aim(np.array([-30.0, 8.15, -1.05]), BARGE)
    assert plan_docking_path(start, aim, BARGE, 2.26, CFG) is None
    path = plan_docking_path(start, aim, BARGE, 2.26, TWO)
    assert path is not None
    assert path.description.count("+") == 3  # three Dubins parts and the terminal run
    np.testing.assert_allclose(path.xy[0], start[:2])
    np.testing.assert_array_equal(path.xy[-1], aim[:2])
    dubins_part = path.xy[path.s <= path.s_terminal]
    # the clearance holds at the exact test's 0.1 m samples; between them (0.02 m here)
    # it can dip by a hair
    assert BARGE.signed_distance_m(dubins_part).min() >= CFG.hull_clearance_m - 0.01
    assert 60.0 + 40.0 < path.length_m < 130.0  # round half the barge, not further


def test_a_search_with_a_one_via_path_is_unchanged():
    hull = ConvexHull.rectangle(12.0, 6.0)
    start, aim = np.array([16.0, -2.0, np.pi]), _aim(np.array([-6.0, 1.0, 0.0]), hull)
    one, two = (plan_docking_path(start, aim, hull, 2.26, c) for c in (CFG, TWO))
    assert one is not None and two is not None
    assert one.description == two.description
    np.testing.assert_array_equal(one.xy, two.xy)

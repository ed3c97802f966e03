"""New mission goals while a mission runs (vessels stay latched; the mission re-plans).

A goal is one object pose or a sequence of them (waypoints), in the same shape as the
config's ``mission.waypoints``::

    {"waypoints": [{"position_m": [x, y], "heading_deg": h}, ...]}
    {"position_m": [x, y], "heading_rad": h}

They arrive on the Zenoh key ``<prefix>/mission/goal`` (``python -m gcs goal ...`` sends
one) or from code through :meth:`GoalInbox.submit`; the runner hands them to
:meth:`gcs.mission.Mission.set_goal` at the next tick. A malformed goal is rejected with a
reason naming the field, recorded as an event, and changes nothing.

Every goal is checked at this boundary, from any source: positions and headings finite,
headings within +-360 deg (+-2 pi rad), every position inside the mission's operating
area (``mission.operating_area_radius_m`` around the geodetic origin, and
``mission.operating_area_polygon_m`` when given), at most ``mission.max_goal_waypoints``
waypoints, and no field this module does not know (a typo must not be ignored silently).
Goals from Zenoh are only listened to when the config sets ``bus.remote_goals = true``.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np

from asv_interface.config import MissionSettings, operating_area_problem

_DEFAULT_LIMITS = MissionSettings(waypoints_world=())
_GOAL_KEYS = {"waypoints"}
_POSE_KEYS = {"position_m", "heading_deg", "heading_rad"}
MAX_PAYLOAD_BYTES = 1 << 20


def parse_goal(payload: Any, limits: MissionSettings | None = None) -> list[np.ndarray]:
    """Validate a goal message; return the waypoints [x_m, y_m, theta_rad].

    ``limits``: the mission settings whose operating area and waypoint bound apply
    (default: the defaults, a 1000 m radius and 100 waypoints).

    >>> [w.round(3).tolist() for w in parse_goal({"position_m": [1, 2], "heading_deg": 90})]
    [[1.0, 2.0, 1.571]]
    >>> parse_goal({"waypoints": []})
    Traceback (most recent call last):
    ...
    ValueError: waypoints: need at least one pose
    >>> parse_goal({"position_m": [1e6, 0], "heading_deg": 0})  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: goal.position_m: outside the operating area (1e+06 m from the origin, ...)
    >>> parse_goal({"position_m": [1, 2], "heading_deg": 0, "speed": 3})
    Traceback (most recent call last):
    ...
    ValueError: goal.speed: unknown field
    """
    lim = limits if limits is not None else _DEFAULT_LIMITS
    if not isinstance(payload, dict):
        raise ValueError("goal: must be a JSON object")
    if "waypoints" in payload:
        for key in payload:
            if key not in _GOAL_KEYS:
                raise ValueError(f"goal.{key}: unknown field")
    items = payload.get("waypoints", [payload])
    if not isinstance(items, list) or not items:
        raise ValueError("waypoints: need at least one pose")
    if len(items) > lim.max_goal_waypoints:
        raise ValueError(f"waypoints: {len(items)} given, at most "
                         f"{lim.max_goal_waypoints} (mission.max_goal_waypoints)")
    out = []
    for k, w in enumerate(items):
        where = f"waypoints[{k}]" if "waypoints" in payload else "goal"
        if not isinstance(w, dict):
            raise ValueError(f"{where}: must be an object")
        for key in w:
            if key not in _POSE_KEYS:
                raise ValueError(f"{where}.{key}: unknown field")
        xy = w.get("position_m")
        if (not isinstance(xy, list) or len(xy) != 2
                or not all(isinstance(v, int | float) and not isinstance(v, bool)
                           and math.isfinite(v) for v in xy)):
            raise ValueError(f"{where}.position_m: must be [x, y] in metres")
        if ("heading_deg" in w) == ("heading_rad" in w):
            raise ValueError(f"{where}: give exactly one of heading_deg, heading_rad")
        h = w.get("heading_deg", w.get("heading_rad"))
        hkey = "heading_deg" if "heading_deg" in w else "heading_rad"
        if not isinstance(h, int | float) or isinstance(h, bool) or not math.isfinite(h):
            raise ValueError(f"{where}.{hkey}: must be a finite number")
        bound = 360.0 if hkey == "heading_deg" else 2 * math.pi
        if abs(h) > bound + 1e-9:
            raise ValueError(f"{where}.{hkey}: must be within +-{bound:g}")
        theta = math.radians(h) if "heading_deg" in w else float(h)
        theta = math.atan2(math.sin(theta), math.cos(theta))
        pose = np.array([float(xy[0]), float(xy[1]), theta])
        problem = operating_area_problem(lim, pose)
        if problem:
            raise ValueError(f"{where}.position_m: {problem}")
        out.append(pose)
    return out


class GoalInbox:
    """Thread-safe hand-over of goals from any thread to the mission loop."""

    def __init__(self, limits: MissionSettings | None = None) -> None:
        self.limits = limits
        self._lock = threading.Lock()
        self._items: list[tuple[list[np.ndarray] | None, str]] = []

    def submit(self, payload: Any) -> None:
        try:
            item: tuple[list[np.ndarray] | None, str] = (parse_goal(payload, self.limits), "")
        except ValueError as exc:
            item = (None, str(exc))
        except Exception as exc:  # noqa: BLE001 - never let a goal kill the caller's thread
            item = (None, f"goal: {type(exc).__name__}")
        with self._lock:
            self._items.append(item)

    def take(self) -> list[tuple[list[np.ndarray] | None, str]]:
        """Everything submitted since the last call: (waypoints, "") or (None, reason)."""
        with self._lock:
            items, self._items = self._items, []
        return items


def subscribe_goals(bus: Any, inbox: GoalInbox) -> Any:
    """Feed ``<prefix>/mission/goal`` samples of an open TelemetryBus into ``inbox``.
    Returns the Zenoh subscriber (undeclared when the bus's session closes)."""
    import json

    def on_sample(sample: Any) -> None:
        raw = sample.payload.to_bytes()
        if len(raw) > MAX_PAYLOAD_BYTES:
            inbox.submit(None)
            return
        try:
            inbox.submit(json.loads(raw))
        except (ValueError, RecursionError):
            inbox.submit(None)

    return bus.session.declare_subscriber(bus.key("mission/goal"), on_sample)

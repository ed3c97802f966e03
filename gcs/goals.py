"""New mission goals while a mission runs (vessels stay latched; the mission re-plans).

A goal is one object pose or a sequence of them (waypoints), in the same shape as the
config's ``mission.waypoints``::

    {"waypoints": [{"position_m": [x, y], "heading_deg": h}, ...]}
    {"position_m": [x, y], "heading_rad": h}

They arrive on the Zenoh key ``<prefix>/mission/goal`` (``python -m gcs goal ...`` sends
one) or from code through :meth:`GoalInbox.submit`; the runner hands them to
:meth:`gcs.mission.Mission.set_goal` at the next tick. A malformed goal is rejected with a
reason naming the field, recorded as an event, and changes nothing.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np


def parse_goal(payload: Any) -> list[np.ndarray]:
    """Validate a goal message; return the waypoints [x_m, y_m, theta_rad].

    >>> [w.round(3).tolist() for w in parse_goal({"position_m": [1, 2], "heading_deg": 90})]
    [[1.0, 2.0, 1.571]]
    >>> parse_goal({"waypoints": []})
    Traceback (most recent call last):
    ...
    ValueError: waypoints: need at least one pose
    """
    if not isinstance(payload, dict):
        raise ValueError("goal: must be a JSON object")
    items = payload.get("waypoints", [payload])
    if not isinstance(items, list) or not items:
        raise ValueError("waypoints: need at least one pose")
    out = []
    for k, w in enumerate(items):
        where = f"waypoints[{k}]" if "waypoints" in payload else "goal"
        if not isinstance(w, dict):
            raise ValueError(f"{where}: must be an object")
        xy = w.get("position_m")
        if (not isinstance(xy, list) or len(xy) != 2
                or not all(isinstance(v, int | float) and not isinstance(v, bool)
                           and math.isfinite(v) for v in xy)):
            raise ValueError(f"{where}.position_m: must be [x, y] in metres")
        if ("heading_deg" in w) == ("heading_rad" in w):
            raise ValueError(f"{where}: give exactly one of heading_deg, heading_rad")
        h = w.get("heading_deg", w.get("heading_rad"))
        if not isinstance(h, int | float) or isinstance(h, bool) or not math.isfinite(h):
            raise ValueError(f"{where}.heading: must be a number")
        theta = math.radians(h) if "heading_deg" in w else float(h)
        out.append(np.array([float(xy[0]), float(xy[1]), theta]))
    return out


class GoalInbox:
    """Thread-safe hand-over of goals from any thread to the mission loop."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: list[tuple[list[np.ndarray] | None, str]] = []

    def submit(self, payload: Any) -> None:
        try:
            item: tuple[list[np.ndarray] | None, str] = (parse_goal(payload), "")
        except ValueError as exc:
            item = (None, str(exc))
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
        try:
            inbox.submit(json.loads(raw))
        except ValueError:
            inbox.submit(None)

    return bus.session.declare_subscriber(bus.key("mission/goal"), on_sample)

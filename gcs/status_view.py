"""The live terminal view: one status table per refresh (plain text, no dependencies)."""

from __future__ import annotations

import math
import sys
import time
from typing import TextIO

import numpy as np

from gcs.mission import Mission
from gcs.vessel import AddressedCommand, FleetState, ThrustCommand, VelocityCommand


def render_status_table(mission: Mission, state: FleetState, commands: list[AddressedCommand],
                        link_stats: dict[str, dict] | None = None) -> str:
    """A fixed-width table: vessel, link, mode, armed, phase, position, command / limit.

    >>> from gcs.config import load_config
    >>> from gcs.vessel import VesselState
    >>> cfg = load_config("configs/paper.toml")
    >>> m = Mission(cfg)
    >>> vs = tuple(VesselState(i, v.name, 0.0, v.start_pose_world)
    ...            for i, v in enumerate(cfg.vessels))
    >>> print(render_status_table(m, FleetState(0.0, vs, None), []).splitlines()[1].split()[:3])
    ['vessel', 'link', 'mode']
    """
    thrust = {i: c.thrust_n for i, c in commands if isinstance(c, ThrustCommand)}
    speed = {i: float(np.hypot(*c.velocity_world_mps)) for i, c in commands
             if isinstance(c, VelocityCommand)}
    obj = state.object
    head = f"t = {state.time_s:7.2f} s   phase: {mission.phase:<10}"
    if obj is not None:
        e = mission.target_pose - obj.pose_world
        head += (f"  object ({obj.pose_world[0]:6.2f}, {obj.pose_world[1]:6.2f}, "
                 f"{math.degrees(obj.pose_world[2]):6.1f} deg) [{obj.source}]  "
                 f"error {math.hypot(e[0], e[1]):5.2f} m")
    lines = [head, f"{'vessel':<8} {'link':<10} {'mode':<9} {'armed':<5} {'latched':<7} "
                   f"{'x (m)':>7} {'y (m)':>7} {'hdg':>6}  command / limit"]
    for v in state.vessels:
        stats = (link_stats or {}).get(v.name, {})
        link = "ok" if v.link_healthy else "LOST"
        if "loss_pct" in stats:
            link += f" {stats['loss_pct']:.0f}%"
        if v.pose_world is not None:
            pos = (f"{v.pose_world[0]:7.2f} {v.pose_world[1]:7.2f} "
                   f"{math.degrees(v.pose_world[2]):6.1f}")
        else:
            pos = f"{'-':>7} {'-':>7} {'-':>6}"
        cfg = mission.cfg.vessels[v.index]
        if v.index in thrust:
            t = thrust[v.index]
            lim = cfg.forward_thrust_limit_n if t >= 0 else cfg.reverse_thrust_limit_n
            cmd = f"thrust {t:7.1f} / {lim:.0f} N"
        elif v.index in speed:
            cmd = f"speed {speed[v.index]:4.2f} / {cfg.max_speed_mps:.1f} m/s"
        else:
            cmd = v.status_text[:40] if v.status_text else ""
        lines.append(f"{v.name:<8} {link:<10} {v.mode:<9} {'yes' if v.armed else 'no':<5} "
                     f"{'yes' if v.latched else 'no':<7} {pos}  {cmd}")
    return "\n".join(lines)


class LiveView:
    """Redraws the table in place on a terminal, or prints it now and then otherwise."""

    def __init__(self, stream: TextIO = sys.stderr, refresh_s: float = 0.25,
                 plain_every_s: float = 5.0) -> None:
        self.stream = stream
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self.refresh_s = refresh_s if self.tty else plain_every_s
        self._last = -math.inf
        self._lines = 0

    def update(self, text: str, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last < self.refresh_s:
            return
        self._last = now
        if self.tty and self._lines:
            self.stream.write(f"\x1b[{self._lines}F\x1b[J")
        self.stream.write(text + "\n")
        self.stream.flush()
        self._lines = text.count("\n") + 1 if self.tty else 0

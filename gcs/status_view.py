"""The live status table: built from a JSON-able *status snapshot*, so the ground station's
own table and ``gcs watch`` on another machine (which gets the snapshot over Zenoh, key
``<prefix>/mission/status``) show the same thing.

:class:`StatusBoard` makes the snapshot from the mission, its state and commands (and the
links' statistics); :func:`render_status` draws it in at most 80 columns (plain text, no
dependencies): ``waiting`` for a vessel not heard yet, ``LOST`` only for one heard before
and silent now, the MAVLink packet loss in its own labelled column, the compass heading
(degrees clockwise from north, as on a chart), and, once the mission is over, each
vessel's final mode.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any, TextIO

import numpy as np

from asv_interface.frames import heading_cdeg_from_theta_enu
from gcs.vessel import (
    AddressedCommand,
    FleetState,
    HeadingSpeedCommand,
    ThrustCommand,
    VelocityCommand,
)

WIDTH = 80


def compass_deg(theta_enu_rad: float) -> float:
    """Compass heading (deg, clockwise from north, 0..360) of a paper-frame angle.

    >>> compass_deg(0.0), compass_deg(math.pi / 2)
    (90.0, 0.0)
    """
    return heading_cdeg_from_theta_enu(theta_enu_rad) / 100.0


#: the engagement's per-vessel states, short enough for the 80-column table
STAGE_LABELS = {"planned": "plan", "approaching": "appr", "holding": "wait", "ready": "grab",
                "missed": "miss", "backing_off": "back", "retrying": "retry", "stuck": "stuck",
                "failed": "FAIL", "latched": "held"}


class StatusBoard:
    """Builds status snapshots; remembers which vessels have been heard (for ``waiting``)."""

    def __init__(self, mission_name: str = "") -> None:
        self.mission_name = mission_name
        self._heard: set[str] = set()
        self.last: dict[str, Any] | None = None

    def update(self, mission: Any, state: FleetState, commands: list[AddressedCommand],
               link_stats: dict[str, dict] | None = None) -> dict[str, Any]:
        thrust = {i: c.thrust_n for i, c in commands if isinstance(c, ThrustCommand)}
        speed = {i: float(np.hypot(*c.velocity_world_mps)) for i, c in commands
                 if isinstance(c, VelocityCommand)}
        hold = {i: c for i, c in commands if isinstance(c, HeadingSpeedCommand)}
        stages: dict[int, str] = getattr(mission, "engagement_stages", lambda: {})()
        recent = [e for e in getattr(mission, "events", [])
                  if e.kind in ("engagement", "latched", "detached", "failed", "goal")][-3:]
        snap: dict[str, Any] = {
            "time_s": float(state.time_s),
            "mission": self.mission_name or str(getattr(mission.cfg, "name", "")),
            "phase": str(mission.phase),
            "finished": bool(mission.finished),
            "failure": mission.failure,
            "object": None,
            "target": _pose_dict(mission.target_pose),
            "vessels": [],
            "final_modes": None,
            "recent_events": [{"time_s": float(e.time_s), "text": str(e.text)} for e in recent],
        }
        obj = state.object
        if obj is not None:
            e = mission.target_pose - obj.pose_world
            snap["object"] = {**_pose_dict(obj.pose_world), "source": obj.source,
                              "error_m": float(math.hypot(e[0], e[1]))}
        for v in state.vessels:
            stats = (link_stats or {}).get(v.name, {})
            if v.link_healthy and v.pose_world is not None:
                self._heard.add(v.name)
            link = ("waiting" if v.name not in self._heard
                    else "ok" if v.link_healthy else "LOST")
            vc = mission.cfg.vessels[v.index]
            if v.index in thrust:
                t = float(thrust[v.index])
                lim = vc.forward_thrust_limit_n if t >= 0 else vc.reverse_thrust_limit_n
                command = f"T {t:6.1f}/{lim:.0f} N"
            elif v.index in speed:
                command = f"v {speed[v.index]:4.2f}/{vc.max_speed_mps:.1f} m/s"
            elif v.index in hold:
                c = hold[v.index]
                command = (f"astern {-c.speed_mps:4.2f} m/s" if c.speed_mps < 0
                           else f"hold hdg {compass_deg(c.heading_world_rad):3.0f}")
            else:
                command = v.status_text or ""
            stage = STAGE_LABELS.get(stages.get(v.index, ""), stages.get(v.index, ""))
            if stage and v.index not in thrust:
                command = f"{command.replace(' m/s', '')} [{stage}]".strip()
            loss = stats.get("loss_pct")
            snap["vessels"].append({
                "name": v.name, "link": link,
                "loss_pct": None if loss is None else float(loss),
                "mode": v.mode, "armed": bool(v.armed), "latched": bool(v.latched),
                **({"x_m": None, "y_m": None, "heading_deg": None} if v.pose_world is None
                   else _pose_dict(v.pose_world)),
                "command": command,
            })
        self.last = snap
        return snap

    def finish(self, final_modes: dict[str, str]) -> dict[str, Any] | None:
        """The last snapshot with each vessel's final mode (after the safe stop)."""
        if self.last is None:
            return None
        self.last = {**self.last, "finished": True, "final_modes": dict(final_modes)}
        return self.last


def _pose_dict(pose: Any) -> dict[str, float]:
    p = np.asarray(pose, float)
    return {"x_m": float(p[0]), "y_m": float(p[1]), "heading_deg": compass_deg(float(p[2]))}


def _num(v: Any, fmt: str, width: int) -> str:
    return f"{'-':>{width}}" if v is None else f"{v:{fmt}}"


LEGEND = ("hdg: compass deg (0 = north, clockwise)   loss: MAVLink packets lost\n"
          "[appr] approaching [wait] holding [grab] grabbing [back] backing off [retry]")


def render_status(snap: dict[str, Any], width: int = WIDTH) -> str:
    """The status table of a snapshot; no line longer than ``width``.

    >>> snap = {"time_s": 1.0, "phase": "connect", "finished": False, "object": None,
    ...         "vessels": [{"name": "asv1", "link": "waiting", "loss_pct": None,
    ...                      "mode": "UNKNOWN", "armed": False, "latched": False,
    ...                      "x_m": None, "y_m": None, "heading_deg": None, "command": ""}]}
    >>> print(render_status(snap).splitlines()[2])
    asv1    waiting     -  UNKNOWN no  no          -       -    -
    """
    head = f"t = {snap['time_s']:7.2f} s  phase {snap['phase']:<10}"
    obj = snap.get("object")
    if obj is not None:
        head += (f" object ({obj['x_m']:.2f}, {obj['y_m']:.2f}) hdg {obj['heading_deg']:3.0f}"
                 f"  err {obj['error_m']:.2f} m")
    lines = [head, f"{'vessel':<7} {'link':<7} {'loss':>5}  {'mode':<7} {'arm':<3} "
                   f"{'latch':<5} {'x (m)':>7} {'y (m)':>7} {'hdg':>4}  command / limit"]
    final = snap.get("final_modes")
    for v in snap["vessels"]:
        loss = "-" if v.get("loss_pct") is None else f"{v['loss_pct']:.0f}%"
        cmd = v.get("command", "")
        if final is not None:
            cmd = f"final: {final.get(v['name'], '?')}"
        lines.append(
            f"{v['name'][:7]:<7} {v['link']:<7} {loss:>5}  {v['mode'][:7]:<7} "
            f"{'yes' if v['armed'] else 'no':<3} {'yes' if v['latched'] else 'no':<5} "
            f"{_num(v.get('x_m'), '7.2f', 7)} {_num(v.get('y_m'), '7.2f', 7)} "
            f"{_num(v.get('heading_deg'), '4.0f', 4)}  {cmd}".rstrip())
    for e in snap.get("recent_events") or []:
        lines.append(f"  {e['time_s']:7.1f} s  {e['text']}")
    if snap.get("finished"):
        end = f"mission over: {snap['phase']}"
        if snap.get("failure"):
            end += f" ({snap['failure']})"
        lines.append(end)
    lines.extend(LEGEND.splitlines())
    return "\n".join(line[:width] for line in lines)


def render_status_table(mission: Any, state: FleetState, commands: list[AddressedCommand],
                        link_stats: dict[str, dict] | None = None) -> str:
    """One-off table for a mission state (a fresh :class:`StatusBoard`).

    >>> from asv_interface.config import load_config
    >>> from gcs.mission import Mission
    >>> from gcs.vessel import VesselState
    >>> cfg = load_config("configs/paper.toml")
    >>> m = Mission(cfg)
    >>> vs = tuple(VesselState(i, v.name, 0.0, v.start_pose_world)
    ...            for i, v in enumerate(cfg.vessels))
    >>> print(render_status_table(m, FleetState(0.0, vs, None), []).splitlines()[1].split()[:3])
    ['vessel', 'link', 'loss']
    """
    return render_status(StatusBoard().update(mission, state, commands, link_stats))


def final_modes(transport: Any, names: list[str]) -> dict[str, str]:
    """Each vessel's mode after the transport's safe stop (call after ``close``).

    Over MAVLink: the HOLD acknowledgement of the close (``transport.hold_results``);
    in-process: the autopilot's mode as observed.
    """
    results = getattr(transport, "hold_results", None)
    if results is not None:
        out = {}
        for name in names:
            r = results.get(name)
            if r is None:
                out[name] = "HOLD not sent (never heard)"
            elif getattr(r, "accepted", False):
                out[name] = "HOLD (ack)"
            else:
                describe = getattr(r, "describe", None)
                out[name] = f"HOLD unconfirmed: {describe() if describe else r}"[:40]
        return out
    try:
        state = transport.observe()
    except Exception as exc:  # noqa: BLE001 - informational only
        return {name: f"unknown ({exc.__class__.__name__})" for name in names}
    return {v.name: v.mode for v in state.vessels}


class LiveView:
    """Redraws the table in place on a terminal, or prints it now and then otherwise."""

    def __init__(self, stream: TextIO = sys.stderr, refresh_s: float = 0.25,
                 plain_every_s: float = 5.0) -> None:
        self.stream = stream
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self.refresh_s = refresh_s if self.tty else plain_every_s
        self._last = -math.inf
        self._lines = 0

    def due(self) -> bool:
        """Whether the next :meth:`update` would draw (build the table only then)."""
        return time.monotonic() - self._last >= self.refresh_s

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

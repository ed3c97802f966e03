"""Resume a mission after the ground station died: ``gcs run --resume [RUN_DIR]``.

The scenario: the ground station is killed while the object is being moved. The boats'
RC overrides lapse (RC_OVERRIDE_TIME) and ArduPilot's GCS failsafe (FS_GCS_TIMEOUT) puts
them in HOLD, still armed, grippers still closed. A second ground station must re-attach
to the fleet as it is, not plan anew over a latched fleet.

* While it runs, the mission writes a **checkpoint** to its recording
  (``/mission/checkpoint``, :func:`checkpoint`): its phase, the planned attachment points
  and those measured at latch (body frame), the waypoints still to go, the object's pose;
  on every change of those and at least every second of mission time. The attachment plan
  itself (poses, climb) is on ``/mission/plan`` (:mod:`gcs.run_outputs`).
* :func:`read_resume_point` reads the newest checkpoint of a run (also of a log cut short
  by a SIGKILL: the file is read record by record, every complete chunk).
* :class:`ResumedMission` starts from it: it waits for telemetry, checks that every vessel
  is armed, has its gripper closed and is at its attachment point (within
  ``mission.detach_distance_m`` of where the object's pose puts it), baselines whatever
  contact there is, switches the vessels back to MANUAL and goes straight to manipulation
  for the remaining waypoints. The summary names the run it resumed from
  (``resumed_from``).
* :func:`latched_vessels` is the guard of a plain ``gcs run``: a fleet found armed with
  closed grippers is refused (exit 2, "use --resume") instead of being re-planned.
"""

from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import InvalidMagic
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from asv_interface.config import ConfigError, MissionConfig
from controllers.angles import body_to_world_point
from controllers.attachment import AttachmentResult
from controllers.object_estimate import object_pose_from_latched_vessels
from gcs.mission import Mission, PhaseHandler
from gcs.mission_phase import Phase
from gcs.recorder import TOPIC_PLAN, TOPIC_SUMMARY
from gcs.vessel import (
    MODE_MANUAL,
    AddressedCommand,
    FleetState,
    ModeCommand,
    ObjectState,
    ThrustCommand,
)

TOPIC_CHECKPOINT = "/mission/checkpoint"
CHECKPOINT_PERIOD_S = 1.0  # mission s between checkpoints while nothing changes
RESUME_SETTLE_S = 3.0  # mission s the fleet check may take (the gripper servo: 1 Hz)
FLEET_PROBE_S = 3.0  # mission s a plain run looks at the fleet before it starts

_POSES = {"type": "array", "items": {"type": ["array", "null"]}}
CHECKPOINT_SCHEMA: dict[str, Any] = {
    "title": "swarm.MissionCheckpoint",
    "type": "object",
    "description": "what gcs run --resume needs to continue the mission (gcs/resume.py)",
    "properties": {
        "time_s": {"type": "number"},
        "phase": {"type": "string"},
        "vessels": {"type": "array", "items": {"type": "string"}},
        "attachment_body": {**_POSES, "type": ["array", "null"],
                            "description": "planned [x, y, theta] per vessel (null: none)"},
        "latched_body": {**_POSES, "description": "measured at latch, null: not latched"},
        "waypoints": {"type": "array", "items": {"type": ["array", "null"]},
                      "description": "the waypoints still to go (world [x, y, theta])"},
        "object_pose": {"type": ["array", "null"]},
        "iterations": {"type": ["integer", "null"]},
        "resumed_from": {"type": ["string", "null"]},
    },
    "required": ["time_s", "phase", "vessels", "latched_body", "waypoints"],
}


class ResumeError(ConfigError):
    """Nothing (or nothing usable) to resume from: exit 2, one line."""


def _pose_list(p: Any) -> list[float] | None:
    if p is None:
        return None
    a = np.asarray(p, float)
    return [float(x) for x in a] if np.all(np.isfinite(a)) else None


def checkpoint(mission: Mission) -> dict[str, Any]:
    """The mission's resume state as a JSON-able dict (see the module docstring)."""
    att = mission.attachment_body
    last = mission._last_object  # noqa: SLF001 - the mission's own latest object pose
    return {
        "time_s": float(mission.log.last_time_s or 0.0),
        "phase": mission.phase,
        "vessels": [v.name for v in mission.cfg.vessels],
        "attachment_body": None if att is None else [_pose_list(r) for r in att],
        "latched_body": [_pose_list(b) for b in mission.latched_body],
        "waypoints": [_pose_list(w) for w in mission.waypoints[mission.waypoint_index:]],
        "object_pose": None if last is None else _pose_list(last.pose_world),
        "iterations": None if mission.attachment is None else int(mission.attachment.iterations),
        "resumed_from": (str(mission.resumed_from.run_dir)
                         if isinstance(mission, ResumedMission) else None),
    }


class CheckpointWriter:
    """Decides when the recorder writes a checkpoint: on any change of what a resume
    needs, and at least every ``CHECKPOINT_PERIOD_S`` of mission time."""

    def __init__(self) -> None:
        self._key: Any = None
        self._last_s = -math.inf

    def due(self, mission: Mission, time_s: float) -> bool:
        key = (mission.phase, mission.waypoint_index, id(mission.waypoints),
               tuple(None if b is None else id(b) for b in mission.latched_body),
               mission.attachment_body is not None)
        if key != self._key or time_s - self._last_s >= CHECKPOINT_PERIOD_S:
            self._key, self._last_s = key, time_s
            return True
        return False


@dataclass
class ResumePoint:
    """What a resumed mission starts from (the newest checkpoint of a run)."""

    run_dir: Path
    time_s: float
    phase: str
    vessels: list[str]
    attachment_body: np.ndarray  # (n, 3) planned
    latched_body: np.ndarray  # (n, 3) measured at latch
    waypoints: list[np.ndarray]
    object_pose: np.ndarray | None
    plan: dict[str, Any] | None = None  # /mission/plan's "plan" (poses, climb)
    iterations: int | None = None
    log_complete: bool = False  # the recording was closed by its writer
    problems: list[str] = field(default_factory=list)


def find_last_run(cfg: MissionConfig, root: Path) -> Path:
    """The most recent run directory of this mission under ``root`` (runs/)."""
    from gcs.records import safe_name

    # runs/<UTC time>-<mission name>[-k]/ (gcs.cli_runs.default_run_dir)
    pattern = re.compile(rf"\d{{8}}T\d{{6}}Z-{re.escape(safe_name(cfg.name))}(-\d+)?")
    runs = [p for p in root.glob("*") if pattern.fullmatch(p.name) and p.is_dir()
            and (p / "mission.mcap").exists()]
    if not runs:
        raise ResumeError(f"--resume: no run of mission {cfg.name!r} under {root}/ "
                          "(give the run directory: --resume RUN_DIR)")
    return max(runs, key=lambda p: ((p / "mission.mcap").stat().st_mtime, p.name))


def read_resume_point(run_dir: Path, cfg: MissionConfig) -> ResumePoint:
    """The newest checkpoint of the run in ``run_dir``; :class:`ResumeError` if there is
    none to resume from (not a run, finished, or never latched)."""
    run_dir = Path(run_dir)
    path = run_dir / "mission.mcap" if run_dir.is_dir() else run_dir
    if path.name == "mission.mcap":
        run_dir = path.parent
    run_dir = run_dir.resolve()
    last: dict[str, Any] | None = None
    plan: dict[str, Any] | None = None
    summary: dict[str, Any] | None = None
    complete = False
    problems: list[str] = []
    try:
        stream = open(path, "rb")  # noqa: SIM115 (closed below)
    except OSError as exc:
        raise ResumeError(f"--resume {run_dir}: cannot open {path} "
                          f"({exc.strerror or exc})") from None
    channels: dict[int, str] = {}
    with stream:
        try:
            for record in StreamReader(stream, validate_crcs=True,
                                       record_size_limit=1 << 30).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = channels.get(record.channel_id)
                    if topic == TOPIC_CHECKPOINT:
                        last = json.loads(record.data)
                    elif topic == TOPIC_PLAN:
                        payload = json.loads(record.data)
                        if payload.get("plan") is not None:
                            plan = payload["plan"]
                    elif topic == TOPIC_SUMMARY:
                        summary = json.loads(record.data)
            complete = True
        except InvalidMagic:
            raise ResumeError(f"--resume {run_dir}: {path} is not an MCAP file") from None
        except Exception as exc:  # noqa: BLE001 - a log cut by a crash: what was read
            problems.append(f"log ends early ({type(exc).__name__})")
    if last is None:
        raise ResumeError(f"--resume {run_dir}: no checkpoint in {path} (not a mission run "
                          "of this version, or it never started)")
    names = [v.name for v in cfg.vessels]
    if list(last["vessels"]) != names:
        raise ResumeError(f"--resume {run_dir}: its vessels {last['vessels']} are not this "
                          f"config's {names}")
    if last["phase"] == "done" or (summary is not None and summary.get("success")):
        raise ResumeError(f"--resume {run_dir}: nothing to resume, that run finished its "
                          "mission")
    latched = last["latched_body"]
    if last.get("attachment_body") is None or any(b is None for b in latched):
        raise ResumeError(f"--resume {run_dir}: the run stopped in phase {last['phase']} "
                          "before every vessel was latched: nothing to resume (release the "
                          "grippers, then a plain gcs run)")
    if not last["waypoints"] or any(w is None for w in last["waypoints"]):
        raise ResumeError(f"--resume {run_dir}: no waypoints left in its checkpoint")
    return ResumePoint(
        run_dir=run_dir, time_s=float(last["time_s"]), phase=str(last["phase"]),
        vessels=names,
        attachment_body=np.asarray(last["attachment_body"], float),
        latched_body=np.asarray(latched, float),
        waypoints=[np.asarray(w, float) for w in last["waypoints"]],
        object_pose=(None if last.get("object_pose") is None
                     else np.asarray(last["object_pose"], float)),
        plan=plan, iterations=last.get("iterations"),
        log_complete=complete and summary is not None, problems=problems)


def check_fleet(cfg: MissionConfig, point: ResumePoint, state: FleetState,
                tracker: ObjectState | None) -> tuple[list[str], np.ndarray | None]:
    """What stops a resume (one line per vessel), and the object pose it was judged by:
    each vessel must be armed, latched (gripper closed) and within
    ``mission.detach_distance_m`` of where the object's pose (the tracker's, else fused
    from the vessels) puts its attachment point (measured at latch)."""
    problems: list[str] = []
    for v in state.vessels:
        why = []
        if not v.link_healthy or v.pose_world is None:
            why.append("no telemetry")
        if not v.armed:
            why.append("not armed")
        if not v.latched:
            why.append("gripper not closed")
        if why:
            problems.append(f"{v.name}: {', '.join(why)}")
    known = [v for v in state.vessels if v.pose_world is not None]
    if tracker is not None:
        obj = np.asarray(tracker.pose_world, float)
    elif len(known) >= 2:
        obj = object_pose_from_latched_vessels(
            np.array([v.pose_world for v in known]),
            np.array([point.latched_body[v.index] for v in known]))
    else:
        problems.append("no object pose (tracker silent, too few vessels)")
        return problems, None
    limit = cfg.mission.detach_distance_m
    for v in known:
        at = body_to_world_point(obj, point.latched_body[v.index][:2])
        pose = v.pose_world
        assert pose is not None  # known: the vessels with a pose
        off = float(np.hypot(*(pose[:2] - at)))
        if off > limit:
            problems.append(f"{v.name}: {off:.2f} m from its attachment point "
                            f"(limit mission.detach_distance_m = {limit:g} m)")
    return problems, obj


class ResumedMission(Mission):
    """A mission that starts in manipulation from a :class:`ResumePoint`.

    Phases: ``connect`` (telemetry, then the fleet check of :func:`check_fleet`, given
    ``RESUME_SETTLE_S`` to come true) -> ``resume`` (vessels to MANUAL at zero thrust)
    -> ``manipulate`` -> ``hold`` -> ``done``, the remaining waypoints in turn."""

    def __init__(self, cfg: MissionConfig, point: ResumePoint) -> None:
        super().__init__(cfg)
        self.resumed_from = point
        self.waypoints = [w.copy() for w in point.waypoints]
        self.waypoint_index = 0
        self.attachment_body = point.attachment_body.copy()
        self.latched_body = [b.copy() for b in point.latched_body]
        plan = point.plan
        if plan is not None:
            hist = np.asarray(plan["measure_history"], float)
            self.attachment = AttachmentResult(
                poses_body=np.asarray(plan["poses_body"], float),
                arc_positions_m=np.zeros(self.n), measure_history=hist,
                iterations=int(point.iterations if point.iterations is not None
                               else max(0, len(hist) - 1)),
                converged=True, initial_poses_body=np.asarray(plan["initial_poses_body"],
                                                              float),
                method=cfg.attachment.method)
            self.initial_phantom_poses = self.attachment.initial_poses_body
        self._checked = False

    def _phase_handlers(self) -> dict[Phase, PhaseHandler]:
        return {**super()._phase_handlers(), Phase.RESUME: self._phase_resume}

    def _phase_connect(self, state: FleetState, obj: ObjectState | None,
                       ) -> list[AddressedCommand]:
        t = state.time_s
        problems, judged = check_fleet(self.cfg, self.resumed_from, state,
                                       self._fresh_tracker(state))
        if problems:
            if t - self._phase_start_s() > RESUME_SETTLE_S + (
                    0.0 if all(v.link_healthy and v.pose_world is not None
                               for v in state.vessels) else self.cfg.gcs.arm_timeout_s):
                return self._fail(t, f"cannot resume from {self.resumed_from.run_dir}: "
                                     + "; ".join(problems))
            return []
        # contact and hull intrusion present at the start are the state we resume from
        # (seen, e.g., before the gripper servo's state arrived), not new ones: baseline
        self.max_hull_intrusion_m = 0.0
        self.contact_events = 0
        known = [(v.index, v.pose_world) for v in state.vessels if v.pose_world is not None]
        contact = self.cfg.engagement.contact_distance_m
        self._in_contact = {(a, b) for k, (a, pa) in enumerate(known)
                            for b, pb in known[k + 1:]
                            if float(np.hypot(*(pa[:2] - pb[:2]))) < contact}
        moved = ""
        last = self.resumed_from.object_pose
        if last is not None and judged is not None:
            moved = (f"; the object moved {float(np.hypot(*(judged[:2] - last[:2]))):.2f} m "
                     "since the last checkpoint")
        self._event(t, "resume", f"resuming {self.resumed_from.run_dir} (stopped in phase "
                    f"{self.resumed_from.phase}): every vessel armed, latched and at its "
                    f"attachment point; {len(self.waypoints)} waypoint(s) to go{moved}")
        self._set_phase("resume", t)
        return self._phase_resume(state, obj)

    def _phase_resume(self, state: FleetState, obj: ObjectState | None,
                      ) -> list[AddressedCommand]:
        t = state.time_s
        off = [v.name for v in state.vessels if not (v.armed and v.latched)]
        if off:
            return self._fail(t, "vessel(s) disarmed or released while resuming: "
                              + ", ".join(off))
        cmds: list[AddressedCommand] = []
        for v in state.vessels:
            if v.mode != MODE_MANUAL:
                cmds += self._request(t, v.index, ModeCommand(MODE_MANUAL))
            cmds.append((v.index, ThrustCommand(0.0)))
        if all(v.mode == MODE_MANUAL for v in state.vessels):
            self._set_phase("manipulate", t)
            self.manip_started_s = t
        elif t - self._phase_start_s() > self.cfg.gcs.arm_timeout_s:
            modes = ", ".join(f"{v.name} {v.mode}" for v in state.vessels
                              if v.mode != MODE_MANUAL)
            return self._fail(t, f"vessels did not switch to MANUAL: {modes}")
        return cmds

    def summary(self) -> dict[str, Any]:
        s = super().summary()
        s["resumed_from"] = str(self.resumed_from.run_dir)
        return s


def wait_for_fleet(transport: Any, cfg: MissionConfig, probe_s: float = FLEET_PROBE_S,
                   ) -> tuple[FleetState, list[bool | None]]:
    """Poll the transport (no commands) until every vessel's pose, mode and gripper are
    known, or ``probe_s`` of mission time has passed; the last state and grippers."""
    state = transport.observe()
    t0 = state.time_s
    wall0 = time.monotonic()
    grippers: list[bool | None] = [v.latched for v in state.vessels]
    while True:
        gs = getattr(transport, "gripper_states", None)
        grippers = gs() if gs is not None else [v.latched for v in state.vessels]
        if all(v.pose_world is not None and v.mode not in ("", "UNKNOWN") and g is not None
               for v, g in zip(state.vessels, grippers, strict=True)):
            break
        if state.time_s - t0 >= probe_s or time.monotonic() - wall0 >= 4 * probe_s:
            break
        transport.advance(cfg.mission.control_period_s)
        state = transport.observe()
    return state, grippers


def latched_vessels(state: FleetState, grippers: list[bool | None]) -> list[str]:
    """The vessels found armed with their gripper closed (a plain run must not re-plan)."""
    return [v.name for v, g in zip(state.vessels, grippers, strict=True) if v.armed and g]

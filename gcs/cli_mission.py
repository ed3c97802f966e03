"""The mission commands of ``python -m gcs`` (:mod:`gcs.cli`): ``simulate`` (in-process),
``demo`` (against the bundled simulator), ``run`` (against the config's connections, also
``--resume``) and ``goal`` (a new goal to a running mission over Zenoh)."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from asv_interface.config import MissionConfig, load_config
from gcs.cli_runs import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_USAGE,
    RUNS_DIR,
    OperatorSignals,
    OutDirError,
    Progress,
    end_of_run,
    finish_run,
    load_mission_config,
    open_bus,
    open_recorder,
    preflight_check,
    prepare_out,
    record_mavlink,
    remove_if_empty,
    start_foxglove,
)

RESUME_LATEST = "<latest>"  # --resume without a directory


def cmd_simulate(args: argparse.Namespace) -> int:
    from gcs.mission import Mission
    from gcs.runner import run_mission
    from gcs.status_view import StatusBoard
    from gcs.transport_inproc import InProcessTransport

    cfg = load_mission_config(args.config, allocator=args.allocator)
    out = prepare_out(args.out, cfg, args.force)
    mission = Mission(cfg)
    transport = InProcessTransport(cfg)
    if not preflight_check(args, cfg, transport):
        return EXIT_USAGE
    progress = Progress(quiet=args.quiet)
    live = start_foxglove(args, cfg)
    t0 = time.monotonic()
    try:
        with OperatorSignals() as signals, \
                open_recorder(out, cfg, "in-process", mission, live) as recorder:
            summary = run_mission(mission, transport, recorder=recorder, on_tick=progress.tick,
                                  stop_event=signals.stop)
    finally:
        if live is not None:
            live.close()
    modes = end_of_run(transport, mission, StatusBoard(cfg.name), None, summary)
    if not args.quiet:
        print("final modes: " + ", ".join(f"{k} {v}" for k, v in modes.items()),
              file=sys.stderr)
    code = finish_run(args, cfg, mission, summary, out, time.monotonic() - t0)
    return signals.exit_code(code)


# --- demo / run --------------------------------------------------------------------------------
def cmd_demo(args: argparse.Namespace) -> int:
    from gcs.sim_process import SimulatorProcess

    cfg = _config_with_good_flags(args)
    if cfg is None:
        return EXIT_USAGE
    out = prepare_out(args.out, cfg, args.force)
    print(f"starting the bundled simulator ({cfg.source_path}, speedup {args.speedup:g}) ...",
          file=sys.stderr)
    with SimulatorProcess(args.config, speedup=args.speedup,
                          startup_delay_s=args.startup_delay) as sim:
        print(f"simulator ready: {sim.ports}", file=sys.stderr)
        return _run_mavlink(args, cfg, out, connections=sim.connections(),
                            tracker_connection=sim.tracker_connection())


def _config_with_good_flags(args: argparse.Namespace) -> MissionConfig | None:
    """``demo`` / ``run``: the config, or None once a bad numeric flag is named (stderr)."""
    cfg = load_mission_config(args.config)
    problem = flag_problem(args)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return None
    return cfg


def flag_problem(args: argparse.Namespace) -> str:
    """The first bad numeric flag of ``demo`` / ``run``, one line naming it ("" if none)."""
    speedup = getattr(args, "speedup", 1.0)
    if not (math.isfinite(speedup) and speedup > 0):
        return f"--speedup: must be a finite number > 0 (got {speedup:g})"
    if speedup > 1000:
        return f"--speedup: must be <= 1000 (got {speedup:g})"
    delay = getattr(args, "startup_delay", None)
    if delay is not None and not (math.isfinite(delay) and delay >= 0):
        return f"--startup-delay: must be a finite number >= 0 (got {delay:g})"
    return ""


def cmd_run(args: argparse.Namespace) -> int:
    cfg = _config_with_good_flags(args)
    if cfg is None:
        return EXIT_USAGE
    mission = None
    if getattr(args, "resume", None) is not None:
        from gcs.resume import ResumedMission, find_last_run, read_resume_point

        run_dir = (find_last_run(cfg, RUNS_DIR) if args.resume == RESUME_LATEST
                   else Path(args.resume))
        point = read_resume_point(run_dir, cfg)
        if args.out is not None and args.out.resolve() == point.run_dir.resolve():
            raise OutDirError(f"--out {args.out}: that is the run being resumed; a resumed "
                              "run writes a new directory")
        mission = ResumedMission(cfg, point)
        print(f"resuming {point.run_dir} (stopped in phase {point.phase} at t = "
              f"{point.time_s:.1f} s, {len(point.waypoints)} waypoint(s) to go)",
              file=sys.stderr)
    out = prepare_out(args.out, cfg, args.force)
    return _run_mavlink(args, cfg, out, connections=None, tracker_connection=None,
                        mission=mission, refuse_latched=mission is None)


def _run_mavlink(args: argparse.Namespace, cfg: MissionConfig, out: Path,
                 connections: dict[str, str] | None, tracker_connection: str | None,
                 mission: Any = None, refuse_latched: bool = False) -> int:
    from gcs.mission import Mission
    from gcs.run_outputs import RunBus
    from gcs.runner import run_mission
    from gcs.status_view import LiveView, StatusBoard, render_status
    from gcs.transport_mavlink import MavlinkFleetTransport

    mission = mission if mission is not None else Mission(cfg)
    transport = MavlinkFleetTransport(cfg, speedup=args.speedup, connections=connections,
                                      tracker_connection=tracker_connection)
    bus = live = None
    board = StatusBoard(cfg.name)
    if refuse_latched and _fleet_is_latched(transport, cfg, out):
        return EXIT_USAGE
    try:
        if not preflight_check(args, cfg, transport):
            return EXIT_USAGE
        view = LiveView()
        stats_fn = getattr(transport, "link_stats", None)

        def on_tick(m: Mission, state: Any, commands: Any) -> None:
            if m.finished or view.due():  # the table costs time: build it only to draw it
                view.update(render_status(board.update(m, state, commands,
                                                       stats_fn() if stats_fn else None)),
                            force=m.finished)

        bus = open_bus(cfg, disabled=args.no_zenoh)
        goals = remote_goals(cfg, bus)
        live = start_foxglove(args, cfg)
        t0 = time.monotonic()
        with OperatorSignals() as signals, \
                open_recorder(out, cfg, "mavlink", mission, live) as recorder:
            record_mavlink(transport, recorder)
            summary = run_mission(
                mission, transport, recorder=recorder,
                bus=None if bus is None else RunBus(bus, mission, StatusBoard(cfg.name),
                                                    stats_fn),
                on_tick=on_tick, stop_event=signals.stop, goals=goals)
        transport.close()  # done already by the runner; idempotent
        end_of_run(transport, mission, board, bus, summary, view)
    finally:
        transport.close()  # idempotent: also covers a failure before the mission started
        if bus is not None:
            bus.close()
        if live is not None:
            live.close()
    code = finish_run(args, cfg, mission, summary, out, time.monotonic() - t0)
    return signals.exit_code(code)


def _fleet_is_latched(transport: Any, cfg: MissionConfig, out: Path) -> bool:
    """A plain ``run`` over a fleet found armed and latched is refused: True (said on
    stderr, the transport closed, the empty run directory removed)."""
    from gcs.resume import latched_vessels, wait_for_fleet

    try:
        held = latched_vessels(*wait_for_fleet(transport, cfg))
    except BaseException:
        transport.close()
        raise
    if not held:
        return False
    transport.close()
    remove_if_empty(out)
    print(f"error: the fleet is armed and latched ({', '.join(held)}: gripper "
          "closed): a plain run would plan anew over it; continue the last run with "
          "gcs run --resume [RUN_DIR] (or release the grippers first)",
          file=sys.stderr)
    return True


def remote_goals(cfg: MissionConfig, bus: Any) -> Any:
    """A GoalInbox fed from Zenoh if the config allows remote goals, else None."""
    if bus is None:
        return None
    if not cfg.bus.remote_goals:
        print(f"telemetry on Zenoh {bus.locators} under '{cfg.bus.prefix}/' (remote goals "
              "off: bus.remote_goals = false)", file=sys.stderr)
        return None
    from gcs.goals import GoalInbox, subscribe_goals

    goals = GoalInbox(cfg.mission)
    subscribe_goals(bus, goals)
    print(f"telemetry on Zenoh {bus.locators} under '{cfg.bus.prefix}/'; new goals "
          f"on '{cfg.bus.prefix}/mission/goal'; watch it with: python -m gcs watch "
          "--connect ENDPOINT (keys: docs/telemetry.md)", file=sys.stderr)
    return goals


def cmd_goal(args: argparse.Namespace) -> int:
    from asv_interface.endpoints import check_zenoh_endpoint
    from gcs.bus import BusError, open_session
    from gcs.goals import parse_goal

    if len(args.position) != len(args.heading_deg):
        print("error: --heading-deg: give one per --position", file=sys.stderr)
        return EXIT_USAGE
    try:
        check_zenoh_endpoint(args.connect)
    except ValueError as exc:
        print(f"error: --connect: {exc}", file=sys.stderr)
        return EXIT_USAGE
    payload = {"waypoints": [{"position_m": list(p), "heading_deg": h}
                             for p, h in zip(args.position, args.heading_deg, strict=True)]}
    limits = load_config(args.config).mission if args.config is not None else None
    try:
        parse_goal(payload, limits)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        import zenoh

        session = open_session(listen=[], connect=[args.connect], require_connect=True)
    except BusError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    try:
        session.put(f"{args.prefix}/mission/goal", zenoh.ZBytes(json.dumps(payload).encode()))
        time.sleep(0.2)  # let the sample leave before the session closes
    finally:
        session.close()
    print(f"goal sent to {args.connect}: {payload}", file=sys.stderr)
    return EXIT_OK

"""``python -m gcs``: simulate | demo | run | goal | replay | summary | plot | watch.

- ``simulate --config FILE [--out DIR]``: the mission in-process against the simulated world
  (deterministic, fast); writes summary.json, mission.mcap and the Fig. 4-9 analogues.
- ``demo``: starts the bundled MAVLink simulator as a child process and runs the same
  mission over UDP with a live status table.
- ``run --config FILE``: the mission against whatever the config's connections point at
  (refused, exit 2, over a fleet found armed and latched); ``--resume [RUN_DIR]``
  continues a run that stopped mid-move (:mod:`gcs.resume`).
- ``replay FILE``: what a recorded mission did, re-published on Zenoh at the recorded pace.
- ``summary FILE``: the summary JSON of a recording (also of a truncated one).
- ``plot FILE --out DIR``: the Fig. 4-9 analogues from a recording alone.
- ``watch [--connect ENDPOINT]``: the live status table from Zenoh (from another machine).
- ``keys create|id|install``: MAVLink 2 signing keys (see :mod:`gcs.keys`).

Every run writes into its own ``runs/<UTC time>-<mission name>/`` unless ``--out DIR`` is
given (refused if DIR is not empty, unless ``--force``). ``--foxglove`` serves the live
Foxglove view (see :mod:`gcs.foxglove_live`).

Exit codes: 0 success, 1 mission failed, 2 bad input (config, arguments), 130 Ctrl-C,
143 SIGTERM (vessels are left at zero thrust in HOLD in every case).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from asv_interface.cli_common import LOG_LEVELS, configure_logging, package_version
from asv_interface.config import ConfigError
from gcs.cli_mission import RESUME_LATEST, cmd_demo, cmd_goal, cmd_run, cmd_simulate
from gcs.cli_runs import EXIT_USAGE

# configs/ ships inside the package (gcs/_configs links to it; pyproject package-data), so a
# non-editable install runs `swarm-gcs demo` / `simulate` from any directory
DEFAULT_CONFIG = (Path(__file__).resolve().parent / "_configs" / "paper.toml").resolve()


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(args.log_level)
    if not getattr(args, "command", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE


class OneLineParser(argparse.ArgumentParser):
    """Usage errors as one line naming the flag (``error: argument --x: ...``), exit 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"error: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    prog = "swarm-gcs" if Path(sys.argv[0]).name == "swarm-gcs" else "python -m gcs"
    p = OneLineParser(prog=prog, description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    p.add_argument("--log-level", choices=LOG_LEVELS, default="warning",
                   help="diagnostics on stderr from this level up (default: warning)")
    sub = p.add_subparsers(dest="command")
    _add_simulate_command(sub)
    _add_demo_command(sub)
    _add_run_command(sub)
    _add_goal_command(sub)

    from gcs.keys import add_keys_arguments

    add_keys_arguments(sub)

    try:
        from gcs.replay import add_replay_arguments, run_replay

        rp = sub.add_parser("replay", help="summarise / republish a recorded mission")
        add_replay_arguments(rp)
        rp.set_defaults(func=run_replay)
    except ImportError:  # pragma: no cover
        pass
    _add_log_commands(sub)
    return p


def _add_simulate_command(sub: Any) -> None:
    s = sub.add_parser("simulate", help="run the mission in-process (deterministic)")
    s.add_argument("--config", type=Path, default=DEFAULT_CONFIG)
    _add_output_arguments(s)
    s.add_argument("--allocator", choices=("pinv", "paper", "optimal"),
                   help="override manipulation.allocator")
    s.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    s.add_argument("--quiet", action="store_true", help="no progress lines")
    s.set_defaults(func=cmd_simulate)


def _add_demo_command(sub: Any) -> None:
    d = sub.add_parser("demo", help="the mission over MAVLink against the bundled simulator")
    d.add_argument("--config", type=Path, default=DEFAULT_CONFIG)
    _add_output_arguments(d)
    d.add_argument("--speedup", type=float, default=2.0,
                   help="simulation speed relative to real time (default 2)")
    d.add_argument("--startup-delay", type=float, default=None,
                   help="simulated autopilot start-up time (default: the config's)")
    d.add_argument("--no-figures", action="store_true")
    d.add_argument("--no-zenoh", action="store_true", help="do not publish telemetry on Zenoh")
    d.set_defaults(func=cmd_demo)


def _add_run_command(sub: Any) -> None:
    r = sub.add_parser("run", help="the mission against the config's MAVLink connections")
    r.add_argument("--config", type=Path, required=True)
    _add_output_arguments(r)
    r.add_argument("--speedup", type=float, default=1.0,
                   help="only for a simulator started with --speedup K")
    r.add_argument("--no-figures", action="store_true")
    r.add_argument("--no-zenoh", action="store_true")
    r.add_argument("--resume", nargs="?", const=RESUME_LATEST, default=None,
                   metavar="RUN_DIR",
                   help="continue a run that stopped mid-move (e.g. the ground station was "
                        "killed): re-attach to the latched fleet and finish the remaining "
                        "waypoints (default: the most recent run of this mission under runs/)")
    r.set_defaults(func=cmd_run)


def _add_goal_command(sub: Any) -> None:
    g = sub.add_parser("goal", help="send a new goal to a running mission (over Zenoh)")
    g.add_argument("--connect", default="tcp/127.0.0.1:7447",
                   help="the mission's Zenoh endpoint (default tcp/127.0.0.1:7447)")
    g.add_argument("--prefix", default="swarm")
    g.add_argument("--position", nargs=2, type=float, metavar=("X_M", "Y_M"), action="append",
                   required=True, help="object position (repeat for waypoints)")
    g.add_argument("--heading-deg", type=float, action="append", required=True,
                   help="object heading for each --position")
    g.add_argument("--config", type=Path, default=None,
                   help="check the goal against this mission's operating area first")
    g.set_defaults(func=cmd_goal)


def _add_output_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--accept-unsafe-params", action="store_true",
                   help="go on (with warnings) when the pre-flight check finds boat "
                        "parameters that leave a boat pushing if the ground station dies")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default: runs/<UTC time>-<mission name>/); "
                        "must be empty unless --force")
    p.add_argument("--force", action="store_true",
                   help="write into --out even if it is not empty (files there are replaced)")
    p.add_argument("--foxglove", action="store_true",
                   help="serve the live Foxglove view (WebSocket; [foxglove] in the config)")
    p.add_argument("--foxglove-port", type=int, default=None,
                   help="port of the Foxglove server (default: [foxglove] port, 8765)")


def _add_log_commands(sub: Any) -> None:
    from gcs.replay import add_plot_arguments, add_summary_arguments, run_plot, run_summary
    from gcs.watch import add_watch_arguments, run_watch

    sm = sub.add_parser("summary", help="print a recording's summary JSON (also truncated)")
    add_summary_arguments(sm)
    sm.set_defaults(func=run_summary)
    pl = sub.add_parser("plot", help="draw the Fig. 4-9 analogues from a recording")
    add_plot_arguments(pl)
    pl.set_defaults(func=run_plot)
    w = sub.add_parser("watch", help="live status table from the ground station's Zenoh bus")
    add_watch_arguments(w)
    w.set_defaults(func=run_watch)

"""``python -m vehicle_sim``: run the simulated fleet as MAVLink/UDP boats.

Prints ``READY {"vessels": {...}, "tracker": port, "host": host}`` on stdout once the
sockets are bound (ephemeral ports with ``--base-port 0``; with ``--workers K`` > 1 also
``"workers": [pid, ...]``, the endpoint processes of
:mod:`vehicle_sim.worker_server`; ``"cpu_policy"``: the scheduling policy that holds,
:mod:`vehicle_sim.cpu_policy`), then a status line on stderr
every few seconds. Bad config: ``error: <field>: <problem>`` on stderr, exit 2.
SIGINT / SIGTERM: clean stop, exit 0. On the way out a ``STATS {json}`` line on stderr:
the telemetry delivered / requested (:meth:`SimulatorServer.telemetry_stats`) and the
process's CPU seconds (``cpu_s``); the status lines carry the same ratios so far.
"""

from __future__ import annotations

import argparse
import errno
import functools
import json
import math
import socket
import sys
import time
from pathlib import Path

from asv_interface.cli_common import LOG_LEVELS, configure_logging, package_version
from asv_interface.config import ConfigError, load_config
from asv_interface.endpoints import check_host
from asv_interface.fault_specs import parse_fault, vessel_index
from vehicle_sim.cpu_policy import CPU_POLICIES, apply_cpu_policy
from vehicle_sim.mavlink_server import SimulatorServer
from vehicle_sim.stop_signals import stop_on_signals
from vehicle_sim.worker_server import WorkerSimulatorServer, workers_problem

STATUS_PERIOD_S = 5.0


class _OneLineParser(argparse.ArgumentParser):
    """Usage errors on one line (``error: ...``), exit 2, like every other bad input."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"error: {message} (see --help)\n")


def _flag_problem(args: argparse.Namespace) -> str:
    """The first bad flag value, as one line naming it ("" if all are fine)."""
    if not (math.isfinite(args.speedup) and args.speedup > 0):
        return f"--speedup: must be a finite number > 0 (got {args.speedup:g})"
    if args.base_port is not None and not 0 <= args.base_port <= 65000:
        return f"--base-port: must be in 0..65000 (got {args.base_port})"
    if args.startup_delay is not None and not (math.isfinite(args.startup_delay)
                                               and args.startup_delay >= 0):
        return f"--startup-delay: must be a finite number >= 0 (got {args.startup_delay:g})"
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        return f"--duration: must be a finite number > 0 (got {args.duration:g})"
    if args.host is not None:
        try:
            check_host(args.host)
        except ValueError as exc:
            return f"--host: {exc}"
    if args.reboot_silence is not None and not (math.isfinite(args.reboot_silence)
                                                and 0 <= args.reboot_silence <= 600):
        return f"--reboot-silence: must be a number in 0..600 (got {args.reboot_silence:g})"
    return ""


def _fault_problem(args: argparse.Namespace, names: list[str]) -> str:
    for text in args.fault or []:
        try:
            vessel_index(parse_fault(text), names)
        except ValueError as exc:
            return f"--fault: {exc}"
    return ""


def _workers_problem(workers: int, n_vessels: int) -> str:
    problem = workers_problem(workers, n_vessels)
    return f"--workers: {problem}" if problem else ""


def _parser() -> argparse.ArgumentParser:
    p = _OneLineParser(
        prog=("swarm-vehicle-sim" if Path(sys.argv[0]).name == "swarm-vehicle-sim"
              else "python -m vehicle_sim"),
        description="Simulated ArduPilot Rover boats (and an object tracker) over MAVLink/UDP.",
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    p.add_argument("--log-level", choices=LOG_LEVELS, default="warning",
                   help="diagnostics on stderr from this level up (default: warning)")
    p.add_argument("--config", required=True, help="mission TOML (e.g. configs/paper.toml)")
    p.add_argument("--speedup", type=float, default=1.0, help="run K times faster than wall time")
    p.add_argument("--base-port", type=int, default=None,
                   help="vessel i on P+i, tracker on P+n (0: ephemeral; default from [sim])")
    p.add_argument("--host", default=None, help="bind address (default from [sim])")
    p.add_argument("--startup-delay", type=float, default=None,
                   help="seconds of simulated boot before arming/GUIDED work (default [sim])")
    p.add_argument("--duration", type=float, default=None,
                   help="stop after this many seconds of simulation time")
    p.add_argument("--fault", action="append", metavar="SPEC",
                   help="inject a fault (repeatable): kill:VESSEL@t=S | reboot:VESSEL@t=S, "
                        "or @latched+S (S after every vessel latched); VESSEL = name or index")
    p.add_argument("--reboot-silence", type=float, default=None, metavar="S",
                   help="seconds of simulation time a rebooting boat is silent "
                        "(default [sim].reboot_silence_s, 2)")
    p.add_argument("--workers", type=int, default=1, metavar="K",
                   help="endpoint worker processes (1..vessels; default 1: one process). "
                        "K > 1: physics and autopilots here, the UDP endpoints in K workers")
    p.add_argument("--cpu-policy", choices=CPU_POLICIES, default=None,
                   help="scheduling policy of the simulator's processes (default: the one "
                        "it was started under; batch: its wakeups never preempt a ground "
                        "station sharing the machine; see vehicle_sim/cpu_policy.py)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    configure_logging(args.log_level)
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return 2
    problem = (_flag_problem(args) or _fault_problem(args, [v.name for v in cfg.vessels])
               or _workers_problem(args.workers, len(cfg.vessels)))
    if problem:
        print(f"error: {problem}", file=sys.stderr, flush=True)
        return 2
    cpu_policy = apply_cpu_policy(args.cpu_policy)  # before any thread or worker: inherited
    server = (SimulatorServer if args.workers == 1 else functools.partial(
        WorkerSimulatorServer, workers=args.workers))(
        cfg, speedup=args.speedup, base_port=args.base_port, host=args.host,
        startup_delay_s=args.startup_delay, faults=args.fault or (),
        reboot_silence_s=args.reboot_silence)
    try:
        server.start()
    except OSError as exc:
        host = server.host
        field = "--base-port" if args.base_port is not None else "sim.base_port"
        if exc.errno in (errno.EADDRNOTAVAIL, errno.EAFNOSUPPORT) or isinstance(
                exc, socket.gaierror):
            field = "--host" if args.host is not None else "sim.host"
        print(f"error: {field}: cannot bind {host}:{server.base_port} "
              f"({exc.strerror or exc})", file=sys.stderr, flush=True)
        return 2
    with stop_on_signals() as done:
        try:
            ports = server.ports()
            ready = {
                "vessels": {v.name: ports[v.name] for v in cfg.vessels},
                "tracker": ports["tracker"],
                "host": server.host,
                "cpu_policy": cpu_policy,
            }
            if isinstance(server, WorkerSimulatorServer):
                ready["workers"] = server.worker_pids()
            print("READY " + json.dumps(ready), flush=True)
            next_status = time.monotonic() + STATUS_PERIOD_S
            faults_reported = 0
            while not done.is_set():
                if args.duration is not None and server.sim_time_s >= args.duration:
                    break
                if not server.running:
                    print("error: simulation thread stopped", file=sys.stderr, flush=True)
                    return 1
                done.wait(0.05)
                fired = list(server.faults.fired)
                for t, spec in fired[faults_reported:]:
                    print(f"fault: {spec} fired at t={t:.2f}s", file=sys.stderr, flush=True)
                faults_reported = len(fired)
                if time.monotonic() >= next_status:
                    next_status += STATUS_PERIOD_S
                    print(server.status_line(), file=sys.stderr, flush=True)
                    print(telemetry_line(server.telemetry_stats()), file=sys.stderr,
                          flush=True)
        finally:
            server.stop()
            stats = dict(server.telemetry_stats(), cpu_s=time.process_time())  # this process's
            print("STATS " + json.dumps(stats), file=sys.stderr, flush=True)
    return 0


def telemetry_line(stats: dict[str, float]) -> str:
    """One status line of :meth:`SimulatorServer.telemetry_stats`.

    >>> telemetry_line({"delivered": 99, "requested_sim": 100.0, "requested_wall": 200.0,
    ...                 "delivered_of_requested_sim": 0.99, "delivered_of_requested_wall": 0.495,
    ...                 "sim_s": 5.0, "wall_s": 10.0})
    'telemetry delivered/requested: 99.0 % (sim time), 49.5 % (wall); sim 0.50 s/wall s'
    """
    ratio = stats["sim_s"] / stats["wall_s"] if stats["wall_s"] > 0 else float("nan")
    return (f"telemetry delivered/requested: "
            f"{100 * stats['delivered_of_requested_sim']:.1f} % (sim time), "
            f"{100 * stats['delivered_of_requested_wall']:.1f} % (wall); "
            f"sim {ratio:.2f} s/wall s")


if __name__ == "__main__":
    sys.exit(main())

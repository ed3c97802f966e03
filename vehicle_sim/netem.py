"""``python -m vehicle_sim.netem``: a UDP impairment relay between a ground station and boats.

For each port offset ``k`` (vessel ``i`` on ``base + i``, the tracker on ``base + n``, as
the simulator serves them) the relay listens on ``listen_base + k`` and forwards to
``target_base + k`` through its own socket, one per target port, so the simulator sees one
steady peer per port; replies go back to the ground-station address last seen on that
listen socket (the simulator's reply-to-last-sender semantics survive the relay). Each
direction ("up": ground station -> boat, "down": boat -> ground station) can lose,
delay (+ uniform jitter, so datagrams may reorder, as with netem) and duplicate
datagrams, drawn from one seeded generator; ``--blackhole K@T0:T1`` makes port offset K
silent both ways between T0 and T1 seconds of relay wall time.

::

    python -m vehicle_sim.netem --listen-base 15550 --target-base 14550 --count 5 \\
        --loss 0.2 --delay-ms 100 --jitter-ms 30 --dup 0.1 --seed 1

``--loss-up`` / ``--loss-down`` (and ``--delay-ms-up``, ``--jitter-ms-down``, ``--dup-up``
...) override the two-way value for one direction. ``--listen-base 0`` gives every listen
socket an ephemeral port; ``--target-ports P,P,...`` names the targets one by one (e.g. a
simulator started with ``--base-port 0``). Once bound it prints one line on stdout,
``READY {"listen": [...], "target": [...], "host": "127.0.0.1"}``; on exit (SIGINT,
SIGTERM, ``--duration``) one line ``COUNTS {...}`` on stderr: forwarded / dropped /
duplicated / blackholed per direction. Bad arguments: one line ``error: ...``, exit 2.

As a library (tests run it in a thread of their own process)::

    with NetemRelay([40001, 40002], loss_up=0.2, seed=1) as relay:
        relay.listen_ports()      # where the ground station connects
        relay.counts()            # {"up": {...}, "down": {...}}
"""

from __future__ import annotations

import argparse
import contextlib
import heapq
import json
import math
import random
import re
import selectors
import socket
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from vehicle_sim.stop_signals import stop_on_signals

DIRECTIONS = ("up", "down")
COUNTERS = ("received", "forwarded", "dropped", "duplicated", "blackholed", "no_peer",
            "send_errors")
MAX_DATAGRAM = 65535


@dataclass(frozen=True)
class Impairment:
    """What one direction does to each datagram (probabilities 0..1, times in ms)."""

    loss: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    dup: float = 0.0

    def problem(self) -> str:
        """Why these values are unusable ("" if fine).

        >>> Impairment(loss=1.5).problem()
        'loss: must be a probability in 0..1 (got 1.5)'
        """
        for name in ("loss", "dup"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                return f"{name}: must be a probability in 0..1 (got {v:g})"
        for name in ("delay_ms", "jitter_ms"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 60_000.0):
                return f"{name}: must be a number of milliseconds in 0..60000 (got {v:g})"
        return ""


@dataclass(frozen=True)
class Blackhole:
    """Port offset ``offset`` silent both ways from ``t0_s`` to ``t1_s`` (relay wall time)."""

    offset: int
    t0_s: float
    t1_s: float


def parse_blackhole(text: str) -> Blackhole:
    """``K@T0:T1`` (seconds of relay wall time since start).

    >>> parse_blackhole("1@2.5:4")
    Blackhole(offset=1, t0_s=2.5, t1_s=4.0)
    >>> parse_blackhole("1@4:2")
    Traceback (most recent call last):
    ...
    ValueError: '1@4:2': T1 must be after T0
    """
    m = re.fullmatch(r"\s*(\d+)\s*@\s*([0-9.eE+]+)\s*:\s*([0-9.eE+]+)\s*", str(text))
    if m is None:
        raise ValueError(f"{text!r}: expected PORT_OFFSET@T0:T1 (seconds), e.g. 1@5:8")
    try:
        t0, t1 = float(m.group(2)), float(m.group(3))
    except ValueError:
        raise ValueError(f"{text!r}: T0 and T1 must be numbers of seconds") from None
    if not (math.isfinite(t0) and math.isfinite(t1)):
        raise ValueError(f"{text!r}: T0 and T1 must be finite")
    if t1 <= t0:
        raise ValueError(f"{text!r}: T1 must be after T0")
    return Blackhole(int(m.group(1)), t0, t1)


@dataclass
class _Port:
    offset: int
    listen: socket.socket
    relay: socket.socket
    target: tuple[str, int]
    gcs: tuple[str, int] | None = None  # the ground station's address last seen
    counts: dict[str, dict[str, int]] = field(default_factory=lambda: {
        d: dict.fromkeys(COUNTERS, 0) for d in DIRECTIONS})


class NetemRelay:
    """The relay (see the module docstring). One thread; :meth:`close` is idempotent."""

    def __init__(
        self,
        target_ports: Sequence[int],
        *,
        listen_ports: Sequence[int] | None = None,
        host: str = "127.0.0.1",
        target_host: str = "127.0.0.1",
        up: Impairment | None = None,
        down: Impairment | None = None,
        seed: int | None = None,
        blackholes: Sequence[Blackhole] = (),
        **both: float,
    ) -> None:
        """``listen_ports``: one per target (0 or None: ephemeral). ``up`` / ``down``:
        per direction; keyword shorthands ``loss=``, ``delay_ms=``, ``jitter_ms=``,
        ``dup=`` set both directions, ``loss_up=`` etc. one of them."""
        n = len(target_ports)
        if n == 0:
            raise ValueError("target_ports: need at least one port")
        self.target_ports = [int(p) for p in target_ports]
        self.listen_req = [0] * n if listen_ports is None else [int(p) for p in listen_ports]
        if len(self.listen_req) != n:
            raise ValueError("listen_ports: one per target port")
        self.host = host
        self.target_host = target_host
        self.impair = {"up": up or Impairment(), "down": down or Impairment()}
        if both:
            for d in DIRECTIONS:
                base = self.impair[d]
                kw = {}
                for key in ("loss", "delay_ms", "jitter_ms", "dup"):
                    v = both.get(f"{key}_{d}", both.get(key))
                    kw[key] = getattr(base, key) if v is None else float(v)
                self.impair[d] = Impairment(**kw)
            unknown = set(both) - {f"{k}{s}" for k in ("loss", "delay_ms", "jitter_ms", "dup")
                                   for s in ("", "_up", "_down")}
            if unknown:
                raise TypeError(f"unknown impairment keywords {sorted(unknown)}")
        for d in DIRECTIONS:
            p = self.impair[d].problem()
            if p:
                raise ValueError(f"{d}: {p}")
        for b in blackholes:
            if not 0 <= b.offset < n:
                raise ValueError(f"blackhole: port offset {b.offset} not in 0..{n - 1}")
        self.blackholes = list(blackholes)
        self.rng = random.Random(seed)
        self._ports: list[_Port] = []
        self._queue: list[tuple[float, int, socket.socket, bytes, tuple[str, int], str,
                                _Port]] = []
        self._qseq = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._selector: selectors.BaseSelector | None = None
        self._wake_r, self._wake_w = socket.socketpair()
        self._t0 = time.monotonic()
        self._closed = False

    # --- lifecycle -------------------------------------------------------------------------
    def start(self) -> NetemRelay:
        """Bind every socket (OSError if a listen port is taken) and start the thread."""
        if self._thread is not None:
            return self
        socks: list[socket.socket] = []
        try:
            for k, (lp, tp) in enumerate(zip(self.listen_req, self.target_ports, strict=True)):
                ls = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(ls)
                ls.bind((self.host, lp))
                rs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(rs)
                rs.bind((self.target_host, 0))
                for s in (ls, rs):
                    s.setblocking(False)
                    with contextlib.suppress(OSError):  # room for bursts (capped by the OS)
                        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
                self._ports.append(_Port(k, ls, rs, (self.target_host, tp)))
        except OSError:
            for s in socks:
                s.close()
            self._ports.clear()
            raise
        sel = selectors.DefaultSelector()
        for p in self._ports:
            sel.register(p.listen, selectors.EVENT_READ, (p, "up"))
            sel.register(p.relay, selectors.EVENT_READ, (p, "down"))
        self._wake_r.setblocking(False)
        sel.register(self._wake_r, selectors.EVENT_READ, None)
        self._selector = sel
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="netem-relay", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self._selector is not None:
            self._selector.close()
        for p in self._ports:
            p.listen.close()
            p.relay.close()
        self._wake_r.close()
        self._wake_w.close()

    def __enter__(self) -> NetemRelay:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- queries ---------------------------------------------------------------------------
    def listen_ports(self) -> list[int]:
        return [int(p.listen.getsockname()[1]) for p in self._ports]

    def elapsed_s(self) -> float:
        return time.monotonic() - self._t0

    def counts(self, offset: int | None = None) -> dict[str, dict[str, int]]:
        """Totals per direction (over every port, or port ``offset``)."""
        with self._lock:
            ports = self._ports if offset is None else [self._ports[offset]]
            return {d: {c: sum(p.counts[d][c] for p in ports) for c in COUNTERS}
                    for d in DIRECTIONS}

    # --- the loop --------------------------------------------------------------------------
    def _blackholed(self, offset: int, t: float) -> bool:
        return any(b.offset == offset and b.t0_s <= t < b.t1_s for b in self.blackholes)

    def _run(self) -> None:
        assert self._selector is not None
        while not self._stop.is_set():
            with self._lock:
                due = self._queue[0][0] if self._queue else None
            timeout = 0.2 if due is None else max(0.0, min(0.2, due - time.monotonic()))
            try:
                events = self._selector.select(timeout)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                raise
            for key, _mask in events:
                if key.data is None:
                    with contextlib.suppress(OSError):
                        self._wake_r.recv(64)
                    continue
                port, direction = key.data
                self._drain(port, direction)
            self._send_due()

    def _drain(self, port: _Port, direction: str) -> None:
        sock = port.listen if direction == "up" else port.relay
        for _ in range(512):
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable from a target not up yet
                return
            self._on_datagram(port, direction, data, addr)

    def _on_datagram(self, port: _Port, direction: str, data: bytes,
                     addr: tuple[str, int]) -> None:
        now = time.monotonic()
        with self._lock:
            c = port.counts[direction]
            c["received"] += 1
            if direction == "up":
                port.gcs = addr  # replies go to the ground station last seen
                out_sock, dest = port.relay, port.target
            else:
                if port.gcs is None:
                    c["no_peer"] += 1
                    return
                out_sock, dest = port.listen, port.gcs
            if self._blackholed(port.offset, now - self._t0):
                c["blackholed"] += 1
                return
            imp = self.impair[direction]
            if imp.loss > 0 and self.rng.random() < imp.loss:
                c["dropped"] += 1
                return
            copies = 1
            if imp.dup > 0 and self.rng.random() < imp.dup:
                copies = 2
                c["duplicated"] += 1
            for _ in range(copies):
                delay = imp.delay_ms
                if imp.jitter_ms > 0:
                    delay += self.rng.uniform(-imp.jitter_ms, imp.jitter_ms)
                due = now + max(0.0, delay) / 1000.0
                self._qseq += 1
                heapq.heappush(self._queue, (due, self._qseq, out_sock, data, dest, direction,
                                             port))
        self._send_due()

    def _send_due(self) -> None:
        now = time.monotonic()
        while True:
            with self._lock:
                if not self._queue or self._queue[0][0] > now:
                    return
                _due, _seq, sock, data, dest, direction, port = heapq.heappop(self._queue)
            try:
                sock.sendto(data, dest)
                ok = True
            except OSError:
                ok = False
            with self._lock:
                port.counts[direction]["forwarded" if ok else "send_errors"] += 1


# --- command line ------------------------------------------------------------------------------
class _OneLineParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"error: {message} (see --help)\n")


def _parser() -> argparse.ArgumentParser:
    p = _OneLineParser(prog="python -m vehicle_sim.netem",
                       description="UDP impairment relay (loss, delay, jitter, duplication, "
                                   "blackholes) between a ground station and MAVLink boats.")
    from asv_interface.cli_common import package_version

    p.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    p.add_argument("--listen-base", type=int, required=True,
                   help="listen on LISTEN_BASE + k (0: ephemeral ports, see the READY line)")
    p.add_argument("--target-base", type=int, default=None,
                   help="forward port offset k to TARGET_BASE + k")
    p.add_argument("--count", type=int, default=None,
                   help="number of ports (vessels + 1 for the tracker)")
    p.add_argument("--target-ports", default=None,
                   help="comma-separated target ports instead of --target-base/--count")
    p.add_argument("--host", default="127.0.0.1", help="listen address (default 127.0.0.1)")
    p.add_argument("--target-host", default="127.0.0.1",
                   help="the simulator's / boats' address (default 127.0.0.1)")
    for key, metavar, what in (("loss", "P", "drop probability"),
                               ("delay-ms", "MS", "delay"),
                               ("jitter-ms", "MS", "uniform +-jitter on the delay"),
                               ("dup", "P", "duplication probability")):
        p.add_argument(f"--{key}", type=float, default=0.0, metavar=metavar,
                       help=f"{what}, both directions (default 0)")
        p.add_argument(f"--{key}-up", type=float, default=None, metavar=metavar,
                       help=f"{what}, ground station -> boat only")
        p.add_argument(f"--{key}-down", type=float, default=None, metavar=metavar,
                       help=f"{what}, boat -> ground station only")
    p.add_argument("--seed", type=int, default=None, help="random seed (reproducible draws)")
    p.add_argument("--blackhole", action="append", default=[], metavar="K@T0:T1",
                   help="port offset K silent both ways from T0 to T1 s of relay time "
                        "(repeatable)")
    p.add_argument("--duration", type=float, default=None,
                   help="stop after this many wall seconds")
    return p


def _impairment(args: argparse.Namespace, direction: str) -> Impairment:
    def pick(key: str) -> float:
        v = getattr(args, f"{key}_{direction}")
        return float(getattr(args, key) if v is None else v)

    return Impairment(pick("loss"), pick("delay_ms"), pick("jitter_ms"), pick("dup"))


def _ports_from_args(args: argparse.Namespace) -> tuple[list[int], list[int]]:
    """(listen ports, target ports) or ValueError naming the flag."""
    if args.target_ports is not None:
        if args.target_base is not None:
            raise ValueError("--target-ports: give it or --target-base, not both")
        try:
            targets = [int(x) for x in str(args.target_ports).split(",") if x.strip()]
        except ValueError:
            raise ValueError(f"--target-ports: not a list of ports ({args.target_ports!r})"
                             ) from None
        if args.count is not None and args.count != len(targets):
            raise ValueError(f"--count: {args.count} but --target-ports lists {len(targets)}")
    else:
        if args.target_base is None or args.count is None:
            raise ValueError("--target-base: give --target-base and --count "
                             "(or --target-ports)")
        if not 1 <= args.count <= 256:
            raise ValueError(f"--count: must be in 1..256 (got {args.count})")
        if not 1 <= args.target_base <= 65535 - args.count + 1:
            raise ValueError(f"--target-base: must be in 1..{65536 - args.count} "
                             f"(got {args.target_base})")
        targets = [args.target_base + k for k in range(args.count)]
    if not targets:
        raise ValueError("--target-ports: no ports given")
    for t in targets:
        if not 1 <= t <= 65535:
            raise ValueError(f"--target-ports: {t} is not a UDP port (1..65535)")
    n = len(targets)
    if args.listen_base == 0:
        listen = [0] * n
    elif 1 <= args.listen_base <= 65535 - n + 1:
        listen = [args.listen_base + k for k in range(n)]
    else:
        raise ValueError(f"--listen-base: must be 0 or in 1..{65536 - n} "
                         f"(got {args.listen_base})")
    return listen, targets


def main(argv: list[str] | None = None) -> int:
    from asv_interface.endpoints import check_host

    args = _parser().parse_args(argv)
    try:
        listen, targets = _ports_from_args(args)
        for flag, h in (("--host", args.host), ("--target-host", args.target_host)):
            try:
                check_host(h)
            except ValueError as exc:
                raise ValueError(f"{flag}: {exc}") from None
        up, down = _impairment(args, "up"), _impairment(args, "down")
        for d, imp in (("up", up), ("down", down)):
            problem = imp.problem()
            if problem:
                key, rest = problem.split(": ", 1)
                raise ValueError(f"--{key.replace('_', '-')} ({d}): {rest}")
        holes = [parse_blackhole(b) for b in args.blackhole]
        for b in holes:
            if not 0 <= b.offset < len(targets):
                raise ValueError(f"--blackhole: port offset {b.offset} not in "
                                 f"0..{len(targets) - 1}")
        if args.duration is not None and not (math.isfinite(args.duration)
                                              and args.duration > 0):
            raise ValueError(f"--duration: must be a finite number > 0 (got {args.duration:g})")
    except ValueError as exc:
        msg = str(exc)
        if not msg.startswith("--"):
            msg = f"--blackhole: {msg}"
        print(f"error: {msg}", file=sys.stderr, flush=True)
        return 2
    relay = NetemRelay(targets, listen_ports=listen, host=args.host,
                       target_host=args.target_host, up=up, down=down, seed=args.seed,
                       blackholes=holes)
    try:
        relay.start()
    except OSError as exc:
        print(f"error: --listen-base: cannot bind {args.host}:{args.listen_base} "
              f"({exc.strerror or exc})", file=sys.stderr, flush=True)
        return 2
    with stop_on_signals() as done:
        try:
            print("READY " + json.dumps({"listen": relay.listen_ports(), "target": targets,
                                         "host": args.host}), flush=True)
            end = None if args.duration is None else time.monotonic() + args.duration
            while not done.is_set() and (end is None or time.monotonic() < end):
                done.wait(0.1)
        finally:
            relay.close()
            print("COUNTS " + json.dumps(relay.counts()), file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

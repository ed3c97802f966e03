"""gcs.command_batch: ``MavlinkFleetTransport.apply`` with a tick's setpoints batched sends
what the per-command path (``encode`` + the wire action, as apply did before) sends, datagram
for datagram: any sequence numbers (the wrap too); thrusts, velocities, headings and speeds
incl. zero, NaN, infinite, out-of-range and non-float values; throttle curves; other
commands in between; a vessel index out of range (the commands before it are sent, then
ValueError); signed links (each frame signed, exactly); a link whose ``send`` is wrapped;
a closed link."""

from __future__ import annotations

import dataclasses
import socket
from collections.abc import Iterator
from typing import Any
from unittest import mock

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from asv_interface.config import ThrottleMap, load_config
from gcs.link import VesselLink
from gcs.transport_mavlink import MavlinkFleetTransport
from gcs.vessel import (
    ArmCommand,
    HeadingSpeedCommand,
    ModeCommand,
    ThrustCommand,
    VelocityCommand,
)
from tests.bench_support import load_bench

pytestmark = pytest.mark.integration  # opens sockets / builds the MAVLink transport

PAPER = "configs/paper.toml"
KEY = bytes(range(32))


# the benches' LinkHub stand-in (no thread: no heartbeats, no receive loop; nothing else
# sends); it stays in bench/ because that bench also runs against older trees
_IdleHub = load_bench("gcs_msg_cost")._IdleHub


class _Rig:
    """A transport and one sink socket per vessel (what each vessel receives)."""

    def __init__(self) -> None:
        cfg = load_config(PAPER)
        self.sinks = []
        for _ in cfg.vessels:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            self.sinks.append(s)
        self.tr = MavlinkFleetTransport(
            cfg, close_timeout_s=0.05, hub=_IdleHub(),
            tracker_connection="udpout:127.0.0.1:9",
            connections={v.name: f"udpout:127.0.0.1:{self.sinks[i].getsockname()[1]}"
                         for i, v in enumerate(cfg.vessels)})
        self.vcfgs = [ch.vcfg for ch in self.tr.vessels]

    def received(self) -> list[list[bytes]]:
        out = []
        for s in self.sinks:
            got = []
            while True:
                try:
                    got.append(s.recv(512))
                except OSError:
                    break
            out.append(got)
        return out

    def close(self) -> None:
        self.tr.close()
        for s in self.sinks:
            s.close()


@pytest.fixture(scope="module")
def rigs() -> Iterator[tuple[_Rig, _Rig]]:
    a, b = _Rig(), _Rig()
    try:
        yield a, b
    finally:
        a.close()
        b.close()


_VALUE = (st.floats(-3000.0, 3000.0) | st.sampled_from(
    [0.0, -0.0, float("nan"), float("inf"), -float("inf"), 1e300, -1e300, 1e-12]))
_THRUST = _VALUE | st.integers(-5000, 5000) | st.just("x")
_VELOCITY = st.tuples(_VALUE, _VALUE).map(lambda v: np.array(v))
_ODD_VELOCITY = st.sampled_from([[0.5, 0.25], np.array([1.0, 2.0, 3.0]), "x",
                                 np.array([1, 2])])
_COMMAND = st.one_of(
    _THRUST.map(ThrustCommand), _VELOCITY.map(VelocityCommand),
    _ODD_VELOCITY.map(VelocityCommand),
    st.tuples(_VALUE | st.just("x"), _VALUE).map(lambda hs: HeadingSpeedCommand(*hs)))


def _setup(rig: _Rig, seqs: list[int], signed: list[bool], curves: list[bool],
           wrapped: int | None) -> None:
    for i, ch in enumerate(rig.tr.vessels):
        mav = ch.link.mav
        mav.seq = seqs[i]
        mav.signing.secret_key = KEY if signed[i] else None
        mav.signing.sign_outgoing = signed[i]
        mav.signing.link_id = i
        mav.signing.timestamp = 1_000_000 + i
        v = rig.vcfgs[i]
        ch.vcfg = dataclasses.replace(v, throttle_map=ThrottleMap(
            "curve", (-v.reverse_thrust_limit_n, 0.0, v.forward_thrust_limit_n),
            (-1.0, 0.0, 0.8), 25.0)) if curves[i] else v
        ch.link.__dict__.pop("send", None)
    if wrapped is not None:  # as the run's MAVLink recording wraps send
        link = rig.tr.vessels[wrapped].link
        link.send = link.send  # type: ignore[method-assign]


def _per_command(rig: _Rig, commands: list[Any]) -> None:
    """What apply did before: each command through encode and its wire action."""
    sender = rig.tr.__dict__.get("_tick_sender")
    if sender is None:
        rig.tr.apply([])
        sender = rig.tr.__dict__["_tick_sender"]
    try:
        for index, cmd in commands:
            if not 0 <= index < len(rig.tr.vessels):
                raise ValueError(f"command for vessel index {index}")
            sender._one(index, cmd)
    finally:
        rig.tr.hub.release_receive()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
          HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_batched_apply_sends_what_the_per_command_path_sends(
        rigs: tuple[_Rig, _Rig], data: Any) -> None:
    n = len(rigs[0].tr.vessels)
    seqs = data.draw(st.lists(st.sampled_from([0, 1, 127, 254, 255]) | st.integers(0, 255),
                              min_size=n, max_size=n), label="seqs")
    signed = data.draw(st.lists(st.booleans(), min_size=n, max_size=n), label="signed")
    curves = data.draw(st.lists(st.booleans(), min_size=n, max_size=n), label="curves")
    wrapped = data.draw(st.none() | st.integers(0, n - 1), label="wrapped")
    commands = data.draw(st.lists(st.tuples(st.integers(0, n - 1), _COMMAND), max_size=3 * n)
                         | st.lists(st.integers(0, n - 1).map(
                             lambda i: (i, ThrustCommand(50.0 * i - 70.0))), max_size=2 * n),
                         label="commands")
    if data.draw(st.booleans(), label="bad index"):
        commands.insert(data.draw(st.integers(0, len(commands))), (n, ThrustCommand(1.0)))
    new, old = rigs
    outcomes = []
    with mock.patch.object(VesselLink, "setpoint_time_boot_ms", lambda self: 4242):
        for rig, run in ((new, rig_apply), (old, _per_command)):
            _setup(rig, seqs, signed, curves, wrapped)
            rig.received()
            try:
                run(rig, commands)
                outcomes.append(None)
            except ValueError as exc:
                outcomes.append(str(exc).split(":")[0])
    assert outcomes[0] == outcomes[1]
    assert new.received() == old.received()
    for a, b in zip(new.tr.vessels, old.tr.vessels, strict=True):
        assert a.link.mav.seq == b.link.mav.seq
        assert a.link.mav.signing.timestamp == b.link.mav.signing.timestamp
        assert a.commands.manual_controls_sent == b.commands.manual_controls_sent
        assert a.commands.setpoints_sent == b.commands.setpoints_sent
        assert a.link.stats().messages_tx == b.link.stats().messages_tx


def rig_apply(rig: _Rig, commands: list[Any]) -> None:
    rig.tr.apply(commands)


def test_a_frame_whose_sequence_number_moved_on_is_packed_again(
        rigs: tuple[_Rig, _Rig]) -> None:
    """Two throttles for one vessel in one tick: the second frame was packed with the
    first's sequence number; it goes out with the next one, as the per-frame path sends."""
    new, old = rigs
    n = len(new.tr.vessels)
    cmds = [(0, ThrustCommand(10.0)), (0, ThrustCommand(-20.0)), (1, ThrustCommand(5.0))]
    for rig in rigs:
        _setup(rig, [255] * n, [False] * n, [False] * n, None)
        rig.received()
    new.tr.apply(cmds)
    _per_command(old, cmds)
    got, ref = new.received(), old.received()
    assert got == ref
    assert [f[4] for f in got[0]] == [255, 0]


def test_a_closed_link_sends_nothing_and_counts_nothing() -> None:
    rig = _Rig()
    try:
        ch = rig.tr.vessels[1]
        ch.link.close()
        rig.tr.apply([(i, ThrustCommand(1.0)) for i in range(len(rig.tr.vessels))]
                     + [(1, VelocityCommand(np.array([0.1, 0.2])))])
        got = rig.received()
        assert got[1] == [] and all(len(g) == 1 for k, g in enumerate(got) if k != 1)
        assert ch.commands.manual_controls_sent == 0 and ch.commands.setpoints_sent == 0
        assert rig.tr.vessels[0].commands.manual_controls_sent == 1
    finally:
        rig.close()


def test_acknowledged_commands_do_not_split_the_setpoint_batch(
        rigs: tuple[_Rig, _Rig]) -> None:
    """A GUIDED request per vessel between the setpoints (the first engagement tick): the
    setpoints still go as one batch, the same datagrams as the per-command path, and every
    request is queued, in order, after them."""
    old = rigs[1]
    new = _Rig()  # its own: the queued requests go out (and are retried) on its links
    try:
        n = len(new.tr.vessels)
        cmds: list[Any] = []
        for i in range(n):
            cmds += [(i, ModeCommand("GUIDED")),
                     (i, VelocityCommand(np.array([0.1 * (i + 1), -0.2]))),
                     (i, ArmCommand(True))]
        new.tr.apply([])
        sender = new.tr.__dict__["_tick_sender"]
        calls: list[Any] = []
        flush, one = sender._flush, sender._one
        with mock.patch.object(VesselLink, "setpoint_time_boot_ms", lambda self: 4242):
            for rig in (new, old):
                _setup(rig, [7] * n, [False] * n, [False] * n, None)
                rig.received()
            with mock.patch.object(sender, "_flush", side_effect=lambda k, b: (
                    calls.append(("flush", len(b))), flush(k, b))), \
                 mock.patch.object(sender, "_one", side_effect=lambda i, c: (
                    calls.append(("one", i, type(c))), one(i, c))):
                new.tr.apply(cmds)
            _per_command(old, [c for c in cmds if isinstance(c[1], VelocityCommand)])
        assert calls[0] == ("flush", n)
        assert calls[1:] == [("one", i, t) for i in range(n)
                             for t in (ModeCommand, ArmCommand)]
        setpoints = [[f for f in got if f[7:10] == bytes([84, 0, 0])]  # not COMMAND_LONG
                     for got in new.received()]
        assert setpoints == old.received()
    finally:
        new.close()

"""A tick's commands to the fleet, the per-tick setpoints encoded and packed in one pass
(issue 12), for :meth:`gcs.transport_mavlink.MavlinkFleetTransport.apply`.

Each command does what :func:`gcs.command_codec.encode` and its wire action
(:data:`gcs.vessel_channel.EXECUTE`) do with it, in the order given. A run of consecutive
ThrustCommands (or VelocityCommands with a float ENU vector, or
HeadingSpeedCommands) is one batch: encoded by
:class:`gcs.command_codec.FleetCodec` (the same values, bit for bit), packed by
:mod:`asv_interface.mavlink_batch` (the same bytes as
:meth:`gcs.link.VesselLink.send_fields` packs) with each link's current sequence number,
then sent one datagram per vessel (:func:`gcs.link.send_packed`, under the
link's send lock). What the batch does not pack goes the per-frame way, exactly as before:
a link that signs, is not ``udpout:``, or whose ``send`` is wrapped (the run's MAVLink
recording), and a frame whose sequence number moved on between packing and sending
(another thread sent first). Any other command, and a batch whose encoding raises, runs
through ``encode`` one command at a time. Acknowledged commands (mode, arm, gripper),
which only queue a job for the command pool, run after the tick's batches: they no longer
split a run into one-vessel batches, and the job is queued in the same apply either way.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable, Sequence
from typing import Any, get_args

import numpy as np

from asv_interface.mavlink_batch import MANUAL_CONTROL_BATCH, SET_POSITION_TARGET_LOCAL_NED_BATCH
from asv_interface.mavlink_vocab import (
    MAV_FRAME_LOCAL_NED,
    TYPE_MASK_VELOCITY_ONLY,
    TYPE_MASK_VELOCITY_YAW,
)
from gcs.command_codec import AckedCommand, FleetCodec, SendThrottle, encode
from gcs.commands import VesselCommands
from gcs.link import send_packed
from gcs.vessel import AddressedCommand, HeadingSpeedCommand, ThrustCommand, VelocityCommand
from gcs.vessel_channel import EXECUTE, VesselChannel

_VCFG, _LINK = operator.attrgetter("vcfg"), operator.attrgetter("link")
_INDEX, _COMMAND = operator.itemgetter(0), operator.itemgetter(1)
_THRUST = operator.attrgetter("thrust_n")


_QUEUED = get_args(AckedCommand)
"""The acknowledged commands (gcs.command_codec.AckedCommand): their wire action is a job on
the vessel's queue (RunCommandLong; a gripper-less vessel's latch, a refusal: state only),
so they never break a run of setpoints (at 240 vessels, a GUIDED request per vessel between
the setpoints made the first engagement tick 240 one-vessel batches, ~90 ms)."""


def _batchable(cmd: Any) -> type | None:
    """The batch ``cmd`` belongs to (its type), or None: one at a time."""
    t = type(cmd)
    if t is ThrustCommand or t is HeadingSpeedCommand:
        return t
    if t is VelocityCommand:
        v = cmd.velocity_world_mps
        if type(v) is np.ndarray and v.shape == (2,) and v.dtype == np.float64:
            return t
    return None


class TickSender:
    """The fleet's channels (``channels[i]`` is vessel ``i``) and their :class:`FleetCodec`."""

    def __init__(self, channels: Sequence[VesselChannel]) -> None:
        self.channels = channels  # the transport's own list: looked at on every apply
        self._vcfgs: tuple[Any, ...] = ()
        self._links: list[Any] = []
        self._refresh()

    def _refresh(self) -> None:
        """The codec and per-link columns again if a channel's config or link changed."""
        chans = self.channels
        try:  # the same objects (or equal configs): nothing to do
            if (tuple(map(_VCFG, chans)) == self._vcfgs
                    and list(map(_LINK, chans)) == self._links):
                return
        except ValueError:  # configs with different arrays: not equal
            pass
        vcfgs = tuple(ch.vcfg for ch in chans)
        if any(v is None for v in vcfgs):
            raise ValueError("every vessel channel needs its vessel config")
        self.codec = FleetCodec(vcfgs)
        self._vcfgs = vcfgs
        self._links = links = [ch.link for ch in chans]
        self._mavs = [ln.mav for ln in links]  # a link's codec is its own for its life
        self._systems = [m.srcSystem for m in self._mavs]
        self._comps = [m.srcComponent for m in self._mavs]
        self._targets = np.array([ln.target_sysid for ln in links])
        self._target_comps = np.array([ln.target_compid for ln in links])
        self._all = list(range(len(links)))

    def apply(self, commands: Sequence[AddressedCommand]) -> None:
        """Execute ``commands`` in order (the batches as runs; see the module docstring),
        the acknowledged ones (mode, arm, gripper: queued to the vessel's job queue, sent
        by the command pool) after the tick's setpoints instead of between them."""
        self._refresh()
        n = len(self.channels)
        batch: list[tuple[int, Any]] = []
        queued: list[tuple[int, Any]] = []
        kind: type | None = None
        try:
            for index, cmd in commands:
                if not 0 <= index < n:
                    raise ValueError(f"command for vessel index {index}: only {n} vessels")
                if type(cmd) in _QUEUED:
                    queued.append((index, cmd))
                    continue
                k = ThrustCommand if type(cmd) is ThrustCommand else _batchable(cmd)
                if k is not None and (k is kind or not batch):
                    kind = k
                    batch.append((index, cmd))
                    continue
                if batch:
                    b, batch = batch, []
                    self._flush(kind, b)
                if k is not None:
                    kind = k
                    batch.append((index, cmd))
                else:
                    self._one(index, cmd)
        finally:
            if batch:
                self._flush(kind, batch)
            for index, cmd in queued:
                self._one(index, cmd)

    def _one(self, index: int, cmd: Any) -> None:
        ch = self.channels[index]
        assert ch.vcfg is not None
        action = encode(cmd, ch.vcfg)
        if type(action) is SendThrottle:  # the per-tick case, without EXECUTE's hop
            ch.commands.send_manual_control(action.z)
        elif action is not None:
            EXECUTE[type(action)](ch, action)

    def _flush(self, kind: type | None, batch: list[tuple[int, Any]]) -> None:
        index = np.fromiter(map(_INDEX, batch), dtype=np.intp, count=len(batch))
        try:
            if kind is ThrustCommand:
                z = self.codec.thrust_z(index, list(map(_THRUST, map(_COMMAND, batch))))
            elif kind is VelocityCommand:
                keep, vn, ve = self.codec.velocity_ned(
                    index, np.array([c.velocity_world_mps for _, c in batch]))
            else:
                actions = self.codec.heading_speed(index, [c for _, c in batch])
        except Exception:  # noqa: BLE001 - one at a time raises it where encode did
            for i, c in batch:
                self._one(i, c)
            return
        if kind is ThrustCommand:
            self._send_throttles(index, z)
        elif kind is VelocityCommand:
            rows = np.flatnonzero(keep)
            vn, ve = vn[rows], ve[rows]
            self._send_setpoints(index[rows], vn, ve, 0.0, TYPE_MASK_VELOCITY_ONLY,
                                 lambda c, k: c.send_velocity_ned(float(vn[k]), float(ve[k])))
        else:
            rows = np.flatnonzero([a is not None for a in actions])
            sent: list[Any] = [actions[k] for k in rows.tolist()]
            # what send_heading_speed_ned sends for them (the yaw wrapped once more)
            yaw = [math.remainder(a.yaw_ned_rad, 2.0 * math.pi) for a in sent]
            self._send_setpoints(index[rows], [a.speed_mps for a in sent], 0.0, yaw,
                                 TYPE_MASK_VELOCITY_YAW,
                                 lambda c, k: c.send_heading_speed_ned(sent[k].yaw_ned_rad,
                                                                       sent[k].speed_mps))

    def _columns(self, rows: list[int]) -> tuple[list[Any], list[int], list[int], list[int]]:
        """Per row: its link, the codec's sequence number, source system and component."""
        mavs = self._mavs
        if rows == self._all:  # the usual tick: every vessel once, in order
            return self._links, [m.seq for m in mavs], self._systems, self._comps
        links, systems, comps = self._links, self._systems, self._comps
        return ([links[i] for i in rows], [mavs[i].seq for i in rows],
                [systems[i] for i in rows], [comps[i] for i in rows])

    def _send_throttles(self, index: np.ndarray, z: np.ndarray) -> None:
        rows = index.tolist()
        links, seqs, systems, comps = self._columns(rows)
        frames = MANUAL_CONTROL_BATCH.frames(seqs, systems, comps,
                                             {"z": z, "target": self._targets[index]})
        chans = self.channels
        sent_all = send_packed(links, frames, seqs)
        for k, (r, sent) in enumerate(zip(rows, sent_all, strict=True)):
            if sent:
                chans[r].commands.manual_controls_sent += 1
            elif sent is None:  # the per-frame way: what it did before
                chans[r].commands.send_manual_control(int(z[k]))

    def _send_setpoints(self, index: np.ndarray, vx: Any, vy: Any, yaw: Any, type_mask: int,
                        one: Callable[[VesselCommands, int], Any]) -> None:
        """SET_POSITION_TARGET_LOCAL_NED to vessels ``index`` (``one(commands, k)``: row k
        the per-frame way)."""
        if not len(index):
            return
        rows = index.tolist()
        links, seqs, systems, comps = self._columns(rows)
        frames = SET_POSITION_TARGET_LOCAL_NED_BATCH.frames(seqs, systems, comps, {
            "time_boot_ms": [ln.setpoint_time_boot_ms() for ln in links], "vx": vx, "vy": vy,
            "yaw": yaw, "type_mask": type_mask, "target_system": self._targets[index],
            "target_component": self._target_comps[index],
            "coordinate_frame": MAV_FRAME_LOCAL_NED})
        chans = self.channels
        for k, sent in enumerate(send_packed(links, frames, seqs)):
            if sent:
                chans[rows[k]].commands.setpoints_sent += 1
            elif sent is None:
                one(chans[rows[k]].commands, k)


__all__ = ["TickSender"]

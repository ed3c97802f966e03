"""Inbound MAVLink the simulator answers on behalf of a vessel: parameters and signing setup.

The parameter protocol (PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET; values outside
ArduPilot's documented range, :mod:`vehicle_sim.param_limits`, are refused with a
STATUSTEXT and the unchanged value) and SETUP_SIGNING (refused while armed; an all-zero
key and timestamp turn signing off). Commands and setpoints are
:mod:`vehicle_sim.vehicle_commands`; the routing is
:meth:`vehicle_sim.mavlink_server.SimulatorServer._dispatch`.
"""

from __future__ import annotations

from typing import Any

from asv_interface.ardupilot_params import param_value_problem
from asv_interface.mavlink_vocab import (  # from pymavlink, not retyped
    MAV_PARAM_TYPE_REAL32,
)
from asv_interface.signing import key_id
from vehicle_sim.autopilot import RoverAutopilot
from vehicle_sim.mavlink_endpoint import Endpoint

PARAM_MESSAGES = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET")


def param_name(raw: Any) -> str:
    """A param_id field as text (bytes or str, NUL-padded).

    >>> param_name(b"RC3_DZ\\x00\\x00"), param_name("FS_ACTION")
    ('RC3_DZ', 'FS_ACTION')
    """
    if isinstance(raw, bytes | bytearray):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


def send_param(ep: Endpoint, ap: RoverAutopilot, name: str, now_s: float) -> None:
    """PARAM_VALUE of ``name`` (its index among all of them, as ArduPilot counts)."""
    value = float(ap.params[name])
    ep.send(ep.encoder.param_value_encode(
        name.encode("ascii"), value, MAV_PARAM_TYPE_REAL32,
        len(ap.params), ap.params.index_of(name)), now_s)


def handle_param(ep: Endpoint, ap: RoverAutopilot, msg: Any, mtype: str, now_s: float) -> None:
    """One of :data:`PARAM_MESSAGES` (already checked to be addressed to ``ep``)."""
    if mtype == "PARAM_REQUEST_LIST":
        ep.count("param_lists")
        for name in ap.params.names():
            send_param(ep, ap, name, now_s)
        return
    if mtype == "PARAM_REQUEST_READ":
        ep.count("param_reads")
        idx = int(msg.param_index)
        wanted = ap.params.name_at(idx) if idx >= 0 else param_name(msg.param_id)
        if wanted is None or wanted not in ap.params:
            ep.count("param_unknown")
            return
        send_param(ep, ap, wanted, now_s)
        return
    ep.count("param_sets")
    name = param_name(msg.param_id)
    if name not in ap.params:
        ep.count("param_unknown")
        return
    problem = param_value_problem(name, msg.param_value)
    if problem:
        ep.count("param_rejected")
        ep.send_text(4, f"Param rejected: {problem}"[:50], now_s)
        send_param(ep, ap, name, now_s)  # the unchanged value
        return
    if not ap.params.set(name, float(msg.param_value)):
        ep.count("param_unknown")
        return
    send_param(ep, ap, name, now_s)


def setup_signing(ep: Endpoint, msg: Any, now_s: float) -> None:
    """SETUP_SIGNING: install (or with all zeros remove) the endpoint's signing key."""
    ap = ep.autopilot
    ep.count("signing_setups")
    if ap is not None and ap.armed:
        ep.count("signing_setups_refused")
        ep.send_text(3, "ERROR: Won't setup signing when armed", now_s)
        return
    key = bytes(bytearray(msg.secret_key))
    if key == bytes(32) and int(msg.initial_timestamp) == 0:
        ep.set_signing_key(None)
        ep.send_text(6, "Signing disabled", now_s)
        return
    ep.set_signing_key(key, int(msg.initial_timestamp))
    ep.send_text(6, f"Signing key set (id {key_id(key)})", now_s)


__all__ = ["PARAM_MESSAGES", "handle_param", "param_name", "send_param", "setup_signing"]

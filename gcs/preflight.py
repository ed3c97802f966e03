"""Pre-flight parameter check: will a crashed ground station leave a boat pushing?

Before arming, the runner reads each boat's safety parameters (:data:`SAFETY_PARAMS`)
through its transport's ``read_safety_params()`` (over MAVLink: PARAM_REQUEST_READ via
:class:`gcs.params.VesselParams`; in process: the simulated autopilot's own parameters),
prints one table (boat x parameter) and judges the values with ONE pure function,
:func:`judge_safety_params`. The mission is refused (exit 2, one line per problem naming
the boat, the parameter and why) when a ground-station crash mid-push would leave a boat
with its last throttle on, or the failsafe would watch someone else:

- ``RC_OVERRIDE_TIME = -1``: the RC override never lapses (the last MANUAL throttle stays);
- ``RC_OVERRIDE_TIME = 0``: overrides are disabled (MANUAL_CONTROL ignored: no pushing);
- ``FS_GCS_ENABLE = 0``: no GCS failsafe (nothing puts the boat in HOLD);
- ``SYSID_MYGCS`` not our ``[gcs] sysid``: our heartbeats and throttle are not "the GCS";
- ``FS_GCS_TIMEOUT`` shorter than :data:`MIN_HEARTBEATS_PER_TIMEOUT` of our heartbeat
  periods (``[gcs] heartbeat_hz``): one or two lost heartbeats would trip the failsafe;
- a parameter that could not be read.

``--accept-unsafe-params`` turns the refusal into warnings. Warnings that never refuse:
GRIP_ENABLE = 0 on a boat configured with a gripper (its grabs will fail), RC3_DZ not the
dead zone its throttle map assumes (thrust off by the difference), an RC_OVERRIDE_TIME
shorter than three control periods (the override lapses between our ticks).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TextIO

SAFETY_PARAMS = ("SYSID_MYGCS", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "RC_OVERRIDE_TIME",
                 "MOT_SLEWRATE", "GRIP_ENABLE", "RC3_DZ")
MIN_HEARTBEATS_PER_TIMEOUT = 3

ParamTable = Mapping[str, Mapping[str, float | None]]  # boat -> parameter -> value (None: unread)


@dataclass(frozen=True)
class BoatExpectation:
    """What the config says about one boat, for the checks that compare against it."""

    name: str
    has_gripper: bool = True
    rc3_deadzone_us: float = 30.0


@dataclass(frozen=True)
class ParamFinding:
    vessel: str
    param: str
    reason: str
    unsafe: bool  # True: refuses the mission (unless accepted); False: a warning

    def line(self) -> str:
        return f"{self.vessel}: {self.param} {self.reason}"


def _fmt(v: float) -> str:
    return f"{v:g}"


def judge_safety_params(values: ParamTable, boats: Sequence[BoatExpectation], *,
                        gcs_sysid: int, heartbeat_hz: float,
                        control_period_s: float = 0.05) -> list[ParamFinding]:
    """Every problem with the boats' safety parameters, in boat then parameter order.

    >>> ok = {"SYSID_MYGCS": 255, "FS_GCS_ENABLE": 1, "FS_GCS_TIMEOUT": 5,
    ...       "RC_OVERRIDE_TIME": 3, "MOT_SLEWRATE": 100, "GRIP_ENABLE": 1, "RC3_DZ": 30}
    >>> judge_safety_params({"a": ok}, [BoatExpectation("a")], gcs_sysid=255, heartbeat_hz=1)
    []
    >>> [f.line() for f in judge_safety_params({"a": {**ok, "RC_OVERRIDE_TIME": -1}},
    ...     [BoatExpectation("a")], gcs_sysid=255, heartbeat_hz=1)]  # doctest: +ELLIPSIS
    ['a: RC_OVERRIDE_TIME = -1: the RC override never lapses...']
    """
    out: list[ParamFinding] = []
    period_s = 1.0 / heartbeat_hz if heartbeat_hz > 0 else math.inf
    for boat in boats:
        got = values.get(boat.name, {})
        name = boat.name

        def bad(param: str, reason: str, unsafe: bool = True, _n: str = name) -> None:
            out.append(ParamFinding(_n, param, reason, unsafe))

        for param in SAFETY_PARAMS:
            v = got.get(param)
            if v is None or not math.isfinite(float(v)):
                bad(param, "unreadable: no PARAM_VALUE came back, so the failsafe settings "
                           "cannot be checked")
                continue
            v = float(v)
            if param == "SYSID_MYGCS" and int(round(v)) != int(gcs_sysid):
                bad(param, f"= {_fmt(v)}, not our gcs.sysid {gcs_sysid}: the boat ignores our "
                           "throttle and its GCS failsafe watches another ground station's "
                           "heartbeat")
            elif param == "FS_GCS_ENABLE" and v == 0:
                bad(param, "= 0: no GCS failsafe: if the ground station dies nothing puts "
                           "the boat in HOLD (set 1)")
            elif param == "RC_OVERRIDE_TIME" and v < 0:
                bad(param, f"= {_fmt(v)}: the RC override never lapses: a crashed ground "
                           "station leaves the boat on its last throttle (set e.g. 3)")
            elif param == "RC_OVERRIDE_TIME" and v == 0:
                bad(param, "= 0: RC overrides are disabled: the boat ignores our MANUAL "
                           "throttle and cannot push (set e.g. 3)")
            elif param == "RC_OVERRIDE_TIME" and v < 3 * control_period_s:
                bad(param, f"= {_fmt(v)} s: shorter than 3 control periods "
                           f"({_fmt(control_period_s)} s): the override lapses between our "
                           "ticks", unsafe=False)
            elif param == "FS_GCS_TIMEOUT" and v < MIN_HEARTBEATS_PER_TIMEOUT * period_s:
                fix = (f"raise gcs.heartbeat_hz to >= {_fmt(MIN_HEARTBEATS_PER_TIMEOUT / v)}"
                       if v > 0 else "set FS_GCS_TIMEOUT (ArduPilot: 2..120 s)")
                bad(param, f"= {_fmt(v)} s: fewer than {MIN_HEARTBEATS_PER_TIMEOUT} of our "
                           f"heartbeats (gcs.heartbeat_hz = {_fmt(heartbeat_hz)}) per timeout: "
                           f"lost heartbeats would trip the failsafe; {fix}")
            elif param == "GRIP_ENABLE" and v <= 0 and boat.has_gripper:
                bad(param, "= 0 but the config says the boat has a gripper: its grabs will "
                           "fail", unsafe=False)
            elif param == "RC3_DZ" and abs(v - boat.rc3_deadzone_us) > 0.5:
                bad(param, f"= {_fmt(v)} but its throttle_map.deadzone_us is "
                           f"{_fmt(boat.rc3_deadzone_us)}: thrust will be off by the "
                           "difference", unsafe=False)
    return out


def boat_expectations(cfg: Any) -> list[BoatExpectation]:
    """The checks' view of a :class:`asv_interface.config.MissionConfig`'s vessels."""
    return [BoatExpectation(v.name, bool(v.has_gripper), float(v.throttle_map.deadzone_us))
            for v in cfg.vessels]


def judge_config(values: ParamTable, cfg: Any) -> list[ParamFinding]:
    """:func:`judge_safety_params` with the config's boats, sysid and heartbeat rate."""
    return judge_safety_params(values, boat_expectations(cfg), gcs_sysid=cfg.gcs.sysid,
                               heartbeat_hz=cfg.gcs.heartbeat_hz,
                               control_period_s=cfg.mission.control_period_s)


def format_table(values: ParamTable, boats: Sequence[str]) -> str:
    """One row per boat, one column per parameter ("?" = unreadable).

    >>> print(format_table({"a": {"SYSID_MYGCS": 255.0}}, ["a"]).splitlines()[1].split()[:3])
    ['a', '255', '?']
    """
    width = max([4, *(len(b) for b in boats)])
    cols = [max(len(p), 6) for p in SAFETY_PARAMS]
    head = "boat".ljust(width) + "  " + "  ".join(p.rjust(c) for p, c in
                                                 zip(SAFETY_PARAMS, cols, strict=True))
    rows = [head]
    for b in boats:
        got = values.get(b, {})
        cells = []
        for p, c in zip(SAFETY_PARAMS, cols, strict=True):
            v = got.get(p)
            cells.append(("?" if v is None else _fmt(float(v))).rjust(c))
        rows.append(b.ljust(width) + "  " + "  ".join(cells))
    return "\n".join(rows)


def run_preflight(transport: Any, cfg: Any, *, accept_unsafe: bool,
                  out: TextIO) -> bool:
    """Read, print the table, judge. False: refused (the problems are printed, one line
    each, ``error: BOAT: PARAM ...``); True: go on (unsafe values only warned about when
    ``accept_unsafe``)."""
    reader = getattr(transport, "read_safety_params", None)
    names = [v.name for v in cfg.vessels]
    values: dict[str, dict[str, float | None]] = (
        reader(SAFETY_PARAMS) if reader is not None else {n: {} for n in names})
    print("pre-flight parameters:\n" + format_table(values, names), file=out, flush=True)
    findings = judge_config(values, cfg)
    unsafe = [f for f in findings if f.unsafe]
    for f in findings:
        if not f.unsafe or accept_unsafe:
            print(f"warning: {f.line()}", file=out)
    if unsafe and not accept_unsafe:
        for f in unsafe:
            print(f"error: {f.line()}", file=out)
        print("error: refusing to arm with unsafe boat parameters "
              "(--accept-unsafe-params to go on anyway)", file=out, flush=True)
        return False
    if unsafe:
        print("warning: going on with unsafe boat parameters (--accept-unsafe-params)",
              file=out, flush=True)
    return True


__all__ = ["MIN_HEARTBEATS_PER_TIMEOUT", "SAFETY_PARAMS", "BoatExpectation", "ParamFinding",
           "boat_expectations", "format_table", "judge_config", "judge_safety_params",
           "run_preflight"]

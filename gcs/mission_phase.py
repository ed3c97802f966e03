"""The mission's phases: a ``str`` enum (``phase == "done"`` keeps working, and a phase is
recorded, published and serialised as its text) and the transitions allowed between them.

Phases::

    connect -> prepare -> plan -> engage -> manipulate <-> hold -> done
                                    (any) -> failed      (operator) -> aborted
         manipulate, hold -> braking -> failed | aborted

``resume`` is the phase of a resumed mission (:class:`gcs.resume.ResumedMission`):
connect -> resume -> manipulate.
"""

from __future__ import annotations

from enum import StrEnum


class Phase(StrEnum):
    """A mission phase; compares equal to (and formats as) its text."""

    CONNECT = "connect"
    PREPARE = "prepare"
    PLAN = "plan"
    ENGAGE = "engage"
    MANIPULATE = "manipulate"
    HOLD = "hold"
    BRAKING = "braking"
    DONE = "done"
    FAILED = "failed"
    ABORTED = "aborted"
    RESUME = "resume"

    @property
    def finished(self) -> bool:
        return self in FINISHED


FINISHED = frozenset({Phase.DONE, Phase.FAILED, Phase.ABORTED})
MOVING = frozenset({Phase.MANIPULATE, Phase.HOLD})  # the object is being moved

# phase -> the phases it may move to (a stop may come from any unfinished phase)
_STOPS = frozenset({Phase.FAILED, Phase.ABORTED})
ALLOWED_TRANSITIONS: dict[Phase, frozenset[Phase]] = {
    Phase.CONNECT: frozenset({Phase.PREPARE, Phase.RESUME}) | _STOPS,
    Phase.PREPARE: frozenset({Phase.PLAN}) | _STOPS,
    Phase.PLAN: frozenset({Phase.ENGAGE}) | _STOPS,
    Phase.ENGAGE: frozenset({Phase.MANIPULATE}) | _STOPS,
    Phase.MANIPULATE: frozenset({Phase.HOLD, Phase.DONE, Phase.BRAKING}) | _STOPS,
    Phase.HOLD: frozenset({Phase.MANIPULATE, Phase.DONE, Phase.BRAKING}) | _STOPS,
    Phase.BRAKING: _STOPS,
    Phase.RESUME: frozenset({Phase.MANIPULATE}) | _STOPS,
    Phase.DONE: frozenset(),
    Phase.FAILED: frozenset(),
    Phase.ABORTED: frozenset(),
}

PHASES = tuple(p.value for p in Phase if p is not Phase.RESUME)

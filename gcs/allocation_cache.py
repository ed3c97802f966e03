"""What the manipulation tick's allocation needs of the active vessels, made once while
they and their latched poses stay the same (issue 12): J of the latched body poses
(eq. 3), its pseudo-inverse and null-space projector (eq. 7,
:func:`controllers.allocation.allocation_matrices`), the rank test that picks the
allocator, and the active vessels' thrust limits. The same numpy calls on the same inputs
as making them every tick: the allocation is bit for bit the same."""

from __future__ import annotations

import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from controllers.allocation import AllocationMatrices, allocation_matrices
from controllers.capability import thrust_jacobian


@dataclass(frozen=True)
class ActiveAllocation:
    """The active vessels (by index, also as an index array), their allocation matrices,
    whether their J has rank 3 (:meth:`gcs.mission_safety.SafetyMonitor.full_rank`) and
    their forward / reverse thrust limits (N)."""

    active: list[int]
    index: np.ndarray
    matrices: AllocationMatrices
    full_rank: bool
    forward_limit_n: np.ndarray
    reverse_limit_n: np.ndarray


class AllocationCache:
    """One :class:`ActiveAllocation`, made again when the active set, any active vessel's
    latched pose (a latch stores a new array; the mission never writes into one), the
    object's mass or inertia or the limits change."""

    def __init__(self) -> None:
        self._key: tuple[list[int], list[object], float, float, bytes, bytes] | None = None
        self._entry: ActiveAllocation | None = None

    def get(self, active: list[int], latched_body: Sequence[np.ndarray | None],
            mass_kg: float, inertia_kg_m2: float, forward_limit_n: np.ndarray,
            reverse_limit_n: np.ndarray, full_rank: Callable[[list[int]], bool],
            ) -> ActiveAllocation:
        """The active vessels' allocation, from the cache when nothing it depends on
        changed (``full_rank(active)`` is asked only when it is made)."""
        poses: list[object] = [latched_body[i] for i in active]
        fwd, rev = forward_limit_n.tobytes(), reverse_limit_n.tobytes()
        key, entry = self._key, self._entry
        if (key is not None and entry is not None and key[0] == active
                and len(key[1]) == len(poses) and all(map(operator.is_, key[1], poses))
                and key[2] == mass_kg and key[3] == inertia_kg_m2 and key[4] == fwd
                and key[5] == rev):
            return entry
        J = thrust_jacobian(np.array(poses), mass_kg, inertia_kg_m2)
        entry = ActiveAllocation(list(active), np.array(active, dtype=np.intp),
                                 allocation_matrices(J), bool(full_rank(active)),
                                 forward_limit_n[active], reverse_limit_n[active])
        self._key, self._entry = (list(active), poses, mass_kg, inertia_kg_m2, fwd, rev), entry
        return entry

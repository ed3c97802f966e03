"""The engagement tick's arrays (issue 12): the track table's row searches and
interpolations against ``np.searchsorted`` / ``np.interp`` on each row's own arrays, bit
for bit (Hypothesis); the table is a cache (rebuilt for new plans, never pickled); and the
on-plan state machine's array fast path (``passes._settled``) against every vessel stepped
one by one, over closed-loop dockings (every step's commands, flags and state equal).

The whole tick against the code before it: ``bench/engagement_step_equivalence.py --old``.
"""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import controllers.engagement.passes as passes
from controllers.engagement import EngagementConfig, start_engagement
from controllers.engagement.fleet_tracking import table_for
from controllers.engagement.track_table import TrackTable, interp_rows, search_rows
from tests.test_engagement import HULL, PAPER_STARTS, PAPER_TARGETS, R_MIN, _dock

_values = st.sampled_from([-1.0, -0.0, 0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 1e-300])


@st.composite
def _rows(draw: st.DrawFn) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    k = draw(st.integers(1, 5))
    xs = [np.sort(np.array(draw(st.lists(_values, min_size=1, max_size=8)))) for _ in range(k)]
    fs = [np.array(draw(st.lists(st.floats(-5, 5), min_size=len(x), max_size=len(x))))
          for x in xs]
    q = np.array(draw(st.lists(st.one_of(_values, st.floats(-4, 4), st.just(math.nan)),
                               min_size=k, max_size=k)))
    return xs, fs, q


@settings(max_examples=150, deadline=None)
@given(rows=_rows(), right=st.floats(-9, 9))
def test_row_searches_and_interpolation_are_numpys_bit_for_bit(rows, right):
    xs, fs, q = rows
    a, f = np.concatenate(xs), np.concatenate(fs)
    cnt = np.array([len(x) for x in xs])
    lo = np.cumsum(cnt) - cnt
    hi = lo + cnt
    for side in ("left", "right"):
        got = search_rows(a, lo, hi, q, right=side == "right")
        assert got.tolist() == [int(b) + int(np.searchsorted(x, v, side))
                                for b, x, v in zip(lo, xs, q, strict=True)]
    got = interp_rows(a, f, lo, hi, q, np.full(len(xs), right))
    want = np.array([np.interp(v, x, y, right=right) for x, y, v in zip(xs, fs, q, strict=True)])
    assert got.tobytes() == want.tobytes()


def _state(n: int = 4):
    cfg = EngagementConfig()
    return start_engagement(cfg, PAPER_STARTS[:n], PAPER_TARGETS[:n], HULL.vertices_m,
                            np.full(n, 2.0), np.full(n, R_MIN), np.ones(n))


def test_the_table_is_a_cache_of_the_plans():
    state = _state()
    tb = table_for(state)
    assert tb.fits(state.plans)
    kept = dataclasses.replace(state, track_table=tb)
    assert table_for(kept) is tb  # the same plans: the same table
    moved = dataclasses.replace(kept, plans=(None, *state.plans[1:]))
    fresh = table_for(moved)  # another set of plans: a new table
    assert fresh is not tb and fresh.count[0] == 0 and fresh.count[1] == tb.count[1]
    assert pickle.loads(pickle.dumps(kept)).track_table is None  # never pickled
    p = state.plans[2]
    assert p is not None
    rows = slice(tb.start[2], tb.start[2] + tb.count[2])
    assert tb.s[rows].tobytes() == p.path.s.tobytes()
    assert tb.x[rows].tobytes() == p.path.xy[:, 0].tobytes()
    assert tb.target[2].tobytes() == np.asarray(p.target, float).tobytes()
    assert isinstance(TrackTable.build(()), TrackTable)


def _table_plan_by_plan(plans: tuple) -> dict[str, np.ndarray]:
    """The table's arrays built path by path (the first implementation's way)."""
    real = [p for p in plans if p is not None]
    nan = float("nan")

    def cat(parts, shape):
        return np.concatenate(parts) if parts else np.zeros(shape)

    xy = cat([p.path.xy for p in real], (0, 2))
    ab = cat([np.vstack([p.path.xy[1:] - p.path.xy[:-1], np.zeros((1, 2))]) for p in real],
             (0, 2))
    return {
        "s": cat([p.path.s for p in real], (0,)), "x": xy[:, 0].copy(), "y": xy[:, 1].copy(),
        "psi": cat([p.path.psi for p in real], (0,)), "abx": ab[:, 0].copy(),
        "aby": ab[:, 1].copy(), "ab2": np.maximum(ab[:, 0] ** 2 + ab[:, 1] ** 2, 1e-18),
        "length_m": np.array([nan if p is None else p.path.length_m for p in plans], float),
        "stop_back_m": np.array([nan if p is None else p.path.stop_back_m for p in plans],
                                float),
        "s_terminal": np.array([nan if p is None else p.path.s_terminal for p in plans],
                               float),
        "sched_t": cat([np.asarray(p.sched_t, float) for p in real], (0,)),
        "sched_s": cat([np.asarray(p.sched_s, float) for p in real], (0,)),
        "target": np.array([np.full(3, nan) if p is None else np.asarray(p.target, float)
                            for p in plans], float).reshape(len(plans), 3)}


@pytest.mark.parametrize("pick", [(0, 1, 2, 3), (None, 1, None, 3, 0), (None,), (), (2,)])
def test_the_table_equals_the_plans_concatenated_path_by_path(pick):
    plans = _state().plans
    sub = tuple(None if i is None else plans[i] for i in pick)
    tb = TrackTable.build(sub)
    for name, want in _table_plan_by_plan(sub).items():
        got = getattr(tb, name)
        assert got.dtype == want.dtype and got.shape == want.shape, name
        assert got.tobytes() == want.tobytes(), name


def _run(config: EngagementConfig | None, latency: float, fast: bool,
         monkeypatch: pytest.MonkeyPatch) -> list[tuple]:
    """Every step's outputs of a docking of the paper scenario (``fast``: with the array
    fast path, else every vessel through ``_step_on_plan``)."""
    with monkeypatch.context() as m:
        if not fast:
            m.setattr(passes, "_settled",
                      lambda state, op, tb, status: np.zeros(len(op.idx), bool))
        out: list[tuple] = []

        def on_step(t, v, ready, state):
            out.append((t, v.tobytes(), ready.tobytes(), pickle.dumps(
                (state.progress_s, state.status, state.events, state.astern_speed_mps,
                 state.misses, state.ready_since_s, state.pending_pass))))

        _dock(PAPER_STARTS, PAPER_TARGETS, t_max=40.0, command_latency_s=latency,
              telemetry_latency_s=latency, config=config, on_step=on_step,
              disturb=(4.0, 5.0, 1))
    return out


@pytest.mark.parametrize("response", ["ideal", "ardupilot"])
def test_the_fast_path_steps_as_every_vessel_one_by_one(response, monkeypatch):
    cfg = EngagementConfig(vessel_response=response,
                           approach_speed_mps=1.0 if response == "ardupilot" else None)
    fast = _run(cfg, 0.1, True, monkeypatch)
    slow = _run(cfg, 0.1, False, monkeypatch)
    assert len(fast) == len(slow) > 100
    for a, b in zip(fast, slow, strict=True):
        assert a == b, a[0]

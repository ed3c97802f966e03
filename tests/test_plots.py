"""The figure fixes of issue 9, checked on the figures' artists (the PNGs were looked at),
the [foxglove] config section, and the status table's numbers."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from asv_interface.config import load_config
from gcs import figure_drawing, plots
from gcs.mission import Mission
from gcs.runner import run_mission
from gcs.transport_inproc import InProcessTransport
from tests.conftest import PAPER_CONFIG


@pytest.fixture(scope="module")
def goal_change_data() -> plots.FigureData:
    cfg = load_config(PAPER_CONFIG)
    m = Mission(cfg)
    changed: list[float] = []

    def on_tick(mission: Mission, state, _cmds) -> None:
        if not changed and mission.phase == "manipulate" \
                and state.time_s - mission.manip_started_s > 6:
            mission.set_goal([np.array([-2.0, -12.0, np.pi / 2])], state.time_s)
            changed.append(state.time_s)

    assert run_mission(m, InProcessTransport(cfg), on_tick=on_tick)["success"]
    return plots.figure_data_from_mission(m)


def _legend(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


@pytest.mark.integration  # goal_change_data flies a whole mission
def test_fig8_errors_in_their_own_panel_and_every_target(goal_change_data) -> None:
    fig = figure_drawing._fig8(goal_change_data)
    ax, ex = fig.axes
    fig.canvas.draw()
    a, b = ax.get_window_extent(), ex.get_window_extent()
    assert not a.overlaps(b)  # no inset over the target and the final outline
    labels = _legend(ax)
    assert "final outline" in labels and "target" in labels
    assert any(t.startswith("target 2 (new goal") for t in labels)
    stars = [line for line in ax.get_lines() if line.get_marker() == "*"]
    assert len(stars) == 2
    assert "new goal" in _legend(ex) and "(m, rad)" in ex.get_ylabel()
    plt.close(fig)


@pytest.mark.integration  # goal_change_data flies a whole mission
def test_fig6_units_on_every_axis_fig5_unit_and_legends(goal_change_data) -> None:
    fig = figure_drawing._fig6(goal_change_data)
    for ax in fig.axes:
        assert "per N" in ax.get_xlabel() and "per N" in ax.get_ylabel()
    plt.close(fig)
    fig = figure_drawing._fig5(goal_change_data)
    assert "[" in fig.axes[0].get_ylabel() and "per N" in fig.axes[0].get_ylabel()
    plt.close(fig)
    fig = figure_drawing._fig4(goal_change_data)
    assert {"thrust direction (initial)", "thrust direction (final)", "initial phantoms",
            "attachment poses"} <= set(_legend(fig.axes[0]))
    plt.close(fig)
    fig = figure_drawing._fig7(goal_change_data)
    assert {"start", "attachment target", "object"} <= set(_legend(fig.axes[0]))
    plt.close(fig)


def test_foxglove_config_section(tmp_path) -> None:
    from asv_interface.config import ConfigError, load_config

    base = PAPER_CONFIG.read_text()
    assert load_config(PAPER_CONFIG).foxglove.enabled is False
    good = tmp_path / "good.toml"
    good.write_text(base.replace("[bus]\n", '[foxglove]\nenabled = true\nport = 0\n\n[bus]\n'))
    f = load_config(good).foxglove
    assert (f.enabled, f.host, f.port) == (True, "127.0.0.1", 0)
    bad = tmp_path / "bad.toml"
    bad.write_text(base.replace("[bus]\n", "[foxglove]\nport = 70000\n\n[bus]\n"))
    with pytest.raises(ConfigError, match=r"foxglove\.port"):
        load_config(bad)
    bad.write_text(base.replace("[bus]\n", "[foxglove]\nprot = 1\n\n[bus]\n"))
    with pytest.raises(ConfigError, match=r"foxglove\.prot"):
        load_config(bad)


# --- the status table's numbers (hypothesis) --------------------------------------------------

_finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@given(st.floats(min_value=-50.0, max_value=50.0, allow_nan=False))
def test_compass_heading_is_clockwise_from_north(theta: float) -> None:
    from gcs.status_view import compass_deg

    h = compass_deg(theta)
    assert 0.0 <= h < 360.0
    expected = (90.0 - np.degrees(theta)) % 360.0
    assert min(abs(h - expected), 360.0 - abs(h - expected)) <= 0.006


@given(x=_finite, y=_finite, hdg=st.floats(0.0, 359.99), loss=st.floats(0.0, 100.0),
       name=st.text(min_size=1, max_size=30), mode=st.text(min_size=1, max_size=20),
       t=st.floats(0.0, 1e6))
def test_status_table_never_exceeds_80_columns(x, y, hdg, loss, name, mode, t) -> None:
    from gcs.status_view import render_status

    v = {"name": name, "link": "ok", "loss_pct": loss, "mode": mode, "armed": True,
         "latched": False, "x_m": x, "y_m": y, "heading_deg": hdg,
         "command": "T -300.0/300 N"}
    snap = {"time_s": t, "phase": "manipulate", "finished": True, "failure": "x" * 100,
            "object": {"x_m": x, "y_m": y, "heading_deg": hdg, "error_m": abs(x),
                       "source": "tracker"},
            "vessels": [v, {**v, "x_m": None, "y_m": None, "heading_deg": None}],
            "final_modes": {name: "HOLD (ack)"}}
    lines = render_status(snap).splitlines()
    assert all(len(line) <= 80 for line in lines)
    assert lines[1].split()[:3] == ["vessel", "link", "loss"]

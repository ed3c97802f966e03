"""The figure fixes of issue 9, checked on the figures' artists (the PNGs were looked at)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest

from gcs import plots
from gcs.config import load_config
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


def test_fig8_errors_in_their_own_panel_and_every_target(goal_change_data) -> None:
    fig = plots._fig8(goal_change_data)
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


def test_fig6_units_on_every_axis_fig5_unit_and_legends(goal_change_data) -> None:
    fig = plots._fig6(goal_change_data)
    for ax in fig.axes:
        assert "per N" in ax.get_xlabel() and "per N" in ax.get_ylabel()
    plt.close(fig)
    fig = plots._fig5(goal_change_data)
    assert "[" in fig.axes[0].get_ylabel() and "per N" in fig.axes[0].get_ylabel()
    plt.close(fig)
    fig = plots._fig4(goal_change_data)
    assert {"thrust direction (initial)", "thrust direction (final)", "initial phantoms",
            "attachment poses"} <= set(_legend(fig.axes[0]))
    plt.close(fig)
    fig = plots._fig7(goal_change_data)
    assert {"start", "attachment target", "object"} <= set(_legend(fig.axes[0]))
    plt.close(fig)


def test_foxglove_config_section(tmp_path) -> None:
    from gcs.config import ConfigError, load_config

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

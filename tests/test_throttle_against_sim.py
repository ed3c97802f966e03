"""The ground station's thrust -> MANUAL_CONTROL z map (gcs/throttle.py) against the
simulator's own throttle model (vehicle_sim/throttle_model.py, written from ArduPilot's
documented behaviour), and that model against the simulated autopilot itself.

Thrust -> z -> the sim's thrust must come back within the quantisation of the path:
z -> integer RC3 PWM (1 us = 1/span of the limit, span = MAX - (TRIM + DZ); the GCS rounds
z, the autopilot truncates the PWM) and Rover's whole-percent throttle (up to 1 % lost).
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_interface.config import ThrottleMap
from gcs.throttle import manual_control_z_from_thrust
from vehicle_sim.autopilot import MODE_MANUAL
from vehicle_sim.throttle_model import (
    fraction_from_pwm,
    rc_pwm_from_manual_control,
    thrust_from_manual_control_z,
    whole_percent,
)

try:
    from tests.test_sim_autopilot import Fleet
except ImportError:  # pragma: no cover - pytest rootdir-less import mode
    from test_sim_autopilot import Fleet  # type: ignore[no-redef]

TRIM, RC_MAX = 1500.0, 2000.0
DEADZONES_US = (0.0, 10.0, 30.0, 45.0, 100.0, 200.0)


def _round_trip_error(thrust_n: float, fwd_n: float, rev_n: float, dz_us: float) -> tuple[
        float, float]:
    """(sim thrust, signed shortfall as a fraction of the limit: > 0 = the sim pushes less)."""
    z = manual_control_z_from_thrust(thrust_n, fwd_n, rev_n, ThrottleMap(deadzone_us=dz_us))
    assert -1000 <= z <= 1000
    sim = thrust_from_manual_control_z(z, fwd_n, rev_n, dz_us)
    wanted = min(max(thrust_n, -rev_n), fwd_n)
    limit = fwd_n if thrust_n >= 0 else rev_n
    return sim, (abs(wanted) - abs(sim)) / limit


def _check(thrust_n: float, fwd_n: float, rev_n: float, dz_us: float) -> None:
    sim, shortfall = _round_trip_error(thrust_n, fwd_n, rev_n, dz_us)
    step = 1.0 / (RC_MAX - (TRIM + dz_us))  # one PWM microsecond, as a fraction of the limit
    assert sim == 0.0 or math.copysign(1.0, sim) == math.copysign(1.0, thrust_n)
    assert -1.5 * step - 1e-12 <= shortfall <= 0.01 + 1.5 * step + 1e-12, (
        thrust_n, dz_us, sim, shortfall)


@pytest.mark.parametrize("dz_us", DEADZONES_US)
def test_grid_of_thrusts_comes_back_within_quantisation(dz_us: float) -> None:
    fwd, rev = 500.0, 300.0
    for k in range(-1200, 1201):
        _check(k * 0.5, fwd, rev, dz_us)  # -600 .. 600 N: both limits and beyond


@settings(max_examples=300, deadline=None)
@given(thrust=st.floats(-5000, 5000, allow_nan=False),
       fwd=st.floats(1.0, 2000.0), rev=st.floats(1.0, 2000.0),
       dz=st.sampled_from(DEADZONES_US) | st.integers(0, 200).map(float))
def test_any_thrust_comes_back_within_quantisation(thrust: float, fwd: float, rev: float,
                                                   dz: float) -> None:
    _check(thrust, fwd, rev, dz)


@pytest.mark.parametrize("dz_us", DEADZONES_US)
def test_dead_zone_edges(dz_us: float) -> None:
    fwd, rev = 500.0, 300.0
    tmap = ThrottleMap(deadzone_us=dz_us)
    assert manual_control_z_from_thrust(0.0, fwd, rev, tmap) == 0
    assert thrust_from_manual_control_z(0, fwd, rev, dz_us) == 0.0
    for sign, limit in ((1.0, fwd), (-1.0, rev)):
        # any nonzero thrust lands on or beyond the dead zone's edge, never inside it
        for frac in (1e-6, 1e-3, 0.005, 0.02):
            z = manual_control_z_from_thrust(sign * frac * limit, fwd, rev, tmap)
            pwm = rc_pwm_from_manual_control(z)
            assert abs(pwm - TRIM) >= dz_us, (frac, z, pwm)
        # two percent of the limit is never swallowed by the dead zone
        sim = thrust_from_manual_control_z(
            manual_control_z_from_thrust(sign * 0.02 * limit, fwd, rev, tmap), fwd, rev, dz_us)
        assert sim * sign >= 0.01 * limit - 1e-9
        # full thrust reaches the end of the channel
        z_full = manual_control_z_from_thrust(sign * limit, fwd, rev, tmap)
        assert z_full == sign * 1000
        assert thrust_from_manual_control_z(z_full, fwd, rev, dz_us) == pytest.approx(
            sign * limit)
    # the sim's side: one microsecond inside the edge is zero, one outside is not
    assert fraction_from_pwm(TRIM + dz_us, dz_us) == 0.0
    assert fraction_from_pwm(TRIM - dz_us, dz_us) == 0.0
    assert fraction_from_pwm(TRIM + dz_us + 1, dz_us) > 0.0
    assert fraction_from_pwm(TRIM - dz_us - 1, dz_us) < 0.0


@pytest.mark.parametrize("dz_us", [30.0, 45.0])
def test_the_model_is_what_the_simulated_autopilot_does(dz_us: float) -> None:
    """Every z: the autopilot's RC3 and its (pre-slew) whole-percent throttle demand equal
    the model's; then the settled thrust of a few, after the slew limit."""
    f = Fleet(params={"RC3_DZ": dz_us})
    ap = f.ready(0, MODE_MANUAL)
    for z in range(-1000, 1001):
        ap.manual_control(z, 0, 255, f.t)
        pwm = rc_pwm_from_manual_control(z)
        assert ap.channel_pwm(3) == pwm
        assert ap._manual_throttle_demand() == whole_percent(fraction_from_pwm(pwm, dz_us))
    fwd, rev = float(ap.params["SIM_THR_FWD_N"]), float(ap.params["SIM_THR_REV_N"])
    for z in (-1000, -531, 300, 1000):
        f.run(2.5, each=lambda z=z: ap.manual_control(z, 0, 255, f.t))
        assert ap.thrust_n() == pytest.approx(
            thrust_from_manual_control_z(z, fwd, rev, dz_us), abs=1e-9)

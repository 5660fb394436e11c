"""Linear 3- and 5-axle articulated models: stability and steady-state physics."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from jackknife_ros.vehicle.linear_model import (
    AxleLayout,
    kinematic_hitch_angle,
    kinematic_hitch_gain,
    linear_matrices,
    state_space,
    steady_state_gains,
)

U60 = 60 / 3.6


@pytest.mark.parametrize('axles', [3, 5])
def test_stable_at_60_kph(half_gvw, empty_vehicle, axles):
    for p in (half_gvw, empty_vehicle):
        rep = steady_state_gains(p, U60, axles)
        assert rep.stable
        assert np.max(rep.eigenvalues.real) < -0.5  # well damped at this speed


@pytest.mark.parametrize('axles', [3, 5])
def test_steady_state_relations_at_60_kph(half_gvw, axles):
    p = half_gvw
    rep = steady_state_gains(p, U60, axles)
    L = p.tractor_wheelbase
    # Understeer: yaw gain below neutral steer u/L, with a small positive understeer gradient.
    assert 0 < rep.yaw_rate_gain < U60 / L
    K_us = (U60 / rep.yaw_rate_gain - L) / U60 ** 2  # s²/m, from r/δ = u/(L + K u²)
    assert 0 < K_us < 0.01
    # Lateral acceleration is u·r in a steady turn, the hitch rate is zero.
    assert rep.lateral_accel_gain == pytest.approx(U60 * rep.yaw_rate_gain, rel=1e-12)
    assert abs(rep.hitch_rate_gain) < 1e-9
    # The trailer lags by about (kingpin to trailer axles)·r/u in a left turn (γ < 0).
    expected = -p.trailer_wheelbase * rep.yaw_rate_gain / U60
    assert rep.hitch_angle_gain < 0
    assert rep.hitch_angle_gain == pytest.approx(expected, rel=0.05)


def test_walking_speed_approaches_kinematic_hitch_angle(half_gvw):
    p = half_gvw
    kin = kinematic_hitch_gain(p)
    # Single-axle lumping rolls without scrub: the limit is the geometric value.
    assert steady_state_gains(p, 0.3, 3).hitch_angle_gain == pytest.approx(kin, rel=2e-3)
    # With tandems the axles scrub against each other and the effective wheelbase grows, so the
    # 5-axle model sits a few percent below the single-axle geometry.
    five = steady_state_gains(p, 0.3, 5).hitch_angle_gain
    assert five == pytest.approx(kin, rel=0.06)
    # Yaw rate approaches u/L (no lateral acceleration to make it understeer).
    assert steady_state_gains(p, 0.3, 3).yaw_rate_gain == pytest.approx(0.3 / p.tractor_wheelbase, rel=2e-3)


def test_kinematic_hitch_angle_geometry(half_gvw):
    p = half_gvw
    assert kinematic_hitch_angle(p, 1e-5) / 1e-5 == pytest.approx(kinematic_hitch_gain(p), rel=1e-6)
    assert kinematic_hitch_angle(p, -0.1) == -kinematic_hitch_angle(p, 0.1)
    # Tight turn: the trailer axle must move along the trailer, i.e. the line from the turn centre to
    # it is perpendicular to the trailer heading (checked in the tractor frame, rear axle at origin).
    delta = np.radians(15)
    g = kinematic_hitch_angle(p, delta)
    R1 = p.tractor_wheelbase / np.tan(delta)
    centre = np.array([0.0, R1])
    kingpin = np.array([p.tractor_wheelbase - p.c, 0.0])
    heading = np.array([np.cos(g), np.sin(g)])
    axle = kingpin - p.trailer_wheelbase * heading
    assert np.dot(axle - centre, heading) == pytest.approx(0.0, abs=1e-9)
    assert np.degrees(g) < -30  # large articulation in a yard turn
    with pytest.raises(ValueError, match='no steady state'):
        kinematic_hitch_angle(p, np.radians(30))


def test_locked_drive_axles_diverge_locked_steer_does_not(half_gvw):
    # Locked wheels carry (almost) no side force: zero cornering stiffness on the drive axles is the
    # linear picture of a tractor jackknife; on the steer axle it is plough-out, which is stable.
    locked_drive = replace(half_gvw, C2=0.0, C3=0.0)
    locked_steer = replace(half_gvw, C1=0.0)
    for u in (10.0, U60, 25.0):
        A, _ = state_space(locked_drive, u)
        assert np.max(np.linalg.eigvals(A).real) > 0
        A, _ = state_space(locked_steer, u)
        assert np.max(np.linalg.eigvals(A).real) < 0


def test_three_axle_is_five_axle_with_lumped_tandems(half_gvw):
    p = half_gvw
    # Collapsing each tandem's spread to zero makes the 5-axle model the 3-axle one.
    bt, ft = p.tractor_wheelbase, p.trailer_wheelbase
    collapsed = replace(p, b1=bt - 1e-9, b2=bt + 1e-9, f1=ft - 1e-9, f2=ft + 1e-9)
    A5, B5 = state_space(collapsed, U60, 5)
    A3, B3 = state_space(p, U60, 3)
    np.testing.assert_allclose(A5, A3, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(B5, B3, rtol=1e-6)


def test_rejects_nonpositive_speed(half_gvw):
    with pytest.raises(ValueError, match='positive'):
        linear_matrices(AxleLayout.five_axle(half_gvw), 0.0)

"""Pottinger Magic-Formula truck tire: published self-check values and physical behaviour."""
from __future__ import annotations

import numpy as np
import pytest

from jackknife_ros.vehicle.tire import (
    DRIVE_TIRE_COEFFS,
    N_PER_LB,
    SLIDING_SLIP_START,
    STEER_TIRE_COEFFS,
    axle_cornering_stiffness,
    axle_lateral_force,
    peak_slip_angle_deg,
    shape_parameters,
    slip_derating,
    tire_cornering_stiffness,
    tire_lateral_force,
)

LB = N_PER_LB


def test_steer_tire_self_check_values():
    s = shape_parameters(5763 * LB, STEER_TIRE_COEFFS)
    assert float(s.D) == pytest.approx(4675, rel=2e-3)
    assert float(s.D) / 5763 == pytest.approx(0.81, abs=0.005)
    assert float(s.St) == pytest.approx(-722, rel=2e-3)
    assert float(s.B) == pytest.approx(0.0829, rel=2e-3)
    assert float(s.E) == pytest.approx(0.622, rel=2e-3)
    assert float(s.C) == pytest.approx(-1.864, rel=2e-3)
    assert float(peak_slip_angle_deg(s)) == pytest.approx(17, abs=0.5)


def test_drive_tire_self_check_values():
    s = shape_parameters(2515 * LB, DRIVE_TIRE_COEFFS)
    assert float(s.D) == pytest.approx(2130, rel=2e-3)
    assert float(s.St) == pytest.approx(-333, rel=2e-3)


def test_lumped_stiffness_within_10_percent_of_table_5_2(half_gvw):
    k = axle_cornering_stiffness(half_gvw.static_axle_loads, half_gvw.tires.tires_per_axle)
    np.testing.assert_allclose(k[[0, 1, 3]], [3.68e5, 3.40e5, 4.03e5], rtol=0.005)
    np.testing.assert_allclose(k, half_gvw.cornering_stiffness, rtol=0.10)


def test_iso_sign_and_odd_symmetry():
    alpha = np.radians(np.linspace(-20, 20, 81))
    fy = tire_lateral_force(alpha, 25000.0)
    assert np.all(fy[alpha > 0] > 0) and np.all(fy[alpha < 0] < 0)
    np.testing.assert_allclose(fy, -fy[::-1], atol=1e-9)
    assert tire_lateral_force(0.0, 25000.0) == 0.0


def test_small_angle_slope_is_cornering_stiffness():
    a = 1e-6
    for coeffs in (STEER_TIRE_COEFFS, DRIVE_TIRE_COEFFS):
        for load in (8000.0, 15000.0, 30000.0):
            slope = float(tire_lateral_force(a, load, coeffs)) / a
            assert slope == pytest.approx(float(tire_cornering_stiffness(load, coeffs)), rel=1e-6)


def test_saturation_peak_and_friction_scaling():
    load = 25000.0
    alpha = np.radians(np.linspace(0, 40, 401))
    fy = tire_lateral_force(alpha, load)
    i = int(np.argmax(fy))
    assert 14 < np.degrees(alpha[i]) < 20  # peak near 17° (spec §2)
    assert fy[-1] < fy[i]                  # falls beyond the peak
    assert fy[i] / load == pytest.approx(0.81, abs=0.01)
    # Friction scales the whole curve by mu / 0.95 (eq. 5.90).
    np.testing.assert_allclose(tire_lateral_force(alpha, load, mu=0.3), fy * 0.3 / 0.95)


def test_longitudinal_slip_derating():
    assert float(slip_derating(0.0)) == pytest.approx(1.0)
    assert float(slip_derating(-1.0)) == pytest.approx(0.15 + 0.85 * np.exp(-3.471512))
    assert float(slip_derating(-1.0)) == pytest.approx(0.176, abs=0.001)
    k = np.linspace(-1, 0, 21)
    assert np.all(np.diff(slip_derating(k)) > 0)  # more slip, less lateral force
    assert float(slip_derating(0.2)) == float(slip_derating(-0.2))


def test_zero_and_light_loads_are_safe():
    # Zero load (a lifted wheel) gives zero force; light loads taper continuously.
    assert float(tire_lateral_force(0.1, 0.0)) == 0.0
    loads = np.linspace(0, 5000, 101)
    fy = tire_lateral_force(0.05, loads, DRIVE_TIRE_COEFFS)
    assert np.all(np.isfinite(fy)) and np.all(fy >= 0) and np.all(np.diff(fy) >= -1e-9)


def test_axle_force_is_sum_of_its_tires(half_gvw):
    alpha = np.radians([2.0, -1.0, 3.0, 0.5, -4.0])
    loads = np.array(half_gvw.static_axle_loads)
    kappa = np.array([0.0, -0.1, -0.2, 0.0, -1.0])
    mu = np.array([0.3, 0.3, 0.55, 0.55, 0.9])
    fa = axle_lateral_force(alpha, loads, kappa, mu)
    n = [2, 4, 4, 4, 4]
    coeffs = [STEER_TIRE_COEFFS] + [DRIVE_TIRE_COEFFS] * 4
    for i in range(5):
        single = tire_lateral_force(alpha[i], loads[i] / n[i], coeffs[i], kappa[i], mu[i])
        assert fa[i] == pytest.approx(n[i] * float(single), rel=1e-12)


def test_a_locked_tire_slides_with_its_friction_force_along_the_sliding_velocity():
    """κ = −1: the similarity method's limit, the pure curve's 90° force times the sliding
    direction's lateral share tan α/√(1 + tan²α) — on every road, at every slip angle."""
    load = 2515.0 * LB
    for mu in (0.3, 0.55, 0.95):
        sliding = float(tire_lateral_force(np.pi / 2, load, DRIVE_TIRE_COEFFS, 0.0, mu))
        for alpha in (0.005, 0.05, 0.3, 1.0):
            got = float(tire_lateral_force(alpha, load, DRIVE_TIRE_COEFFS, -1.0, mu))
            assert got == pytest.approx(sliding * alpha / np.hypot(1.0, alpha), rel=1e-12)
    # Its cornering stiffness is the sliding force per radian: on μ 0.3 about 1 % of the rolling
    # tire's, where eq. 5.89's floor would keep 17.6 %.
    a = 1e-4
    ratio = float(tire_lateral_force(a, load, DRIVE_TIRE_COEFFS, -1.0, 0.3)
                  / tire_lateral_force(a, load, DRIVE_TIRE_COEFFS, 0.0, 0.95))
    assert 0.005 < ratio < 0.03


def test_lateral_force_falls_with_slip_continuously_through_the_sliding_band():
    """Up to SLIDING_SLIP_START the source's eq. 5.89 exactly; then a continuous, non-increasing
    hand-over to the sliding force (the plant's tires)."""
    load = 2515.0 * LB
    kap = np.linspace(0.0, -1.0, 401)
    for mu in (0.3, 0.95):
        for alpha in (0.01, 0.05, 0.15):
            f = np.array([float(tire_lateral_force(alpha, load, DRIVE_TIRE_COEFFS, k, mu)) for k in kap])
            pure = float(tire_lateral_force(alpha, load, DRIVE_TIRE_COEFFS, 0.0, mu))
            rolling = kap >= -SLIDING_SLIP_START
            np.testing.assert_allclose(f[rolling], pure * slip_derating(kap[rolling]), rtol=1e-12)
            assert np.all(np.diff(np.abs(f)) <= 1e-9 * abs(pure)), (mu, alpha)
            assert np.max(np.abs(np.diff(f))) < 0.05 * abs(pure)     # no jump at the band's edges

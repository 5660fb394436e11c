"""The observer model's fast scalar path agrees with the vectorised reference tire and matrices."""
from __future__ import annotations

import numpy as np
import pytest

from jackknife_ros.vehicle.linear_model import AxleLayout, centripetal_column, force_lever_matrix, mass_matrix
from jackknife_ros.vehicle.load_transfer import tire_loads
from jackknife_ros.vehicle.observer_model import ObserverModel, observer_dynamics, observer_jacobian
from jackknife_ros.vehicle.tire import AXLE_TIRE_COEFFS, axle_lateral_force, tire_lateral_force

RNG = np.random.default_rng(7)


def _random_case(p):
    x = RNG.normal(0, [0.5, 0.2, 0.2, 0.2])
    delta = RNG.normal(0, 0.05)
    u = RNG.uniform(3, 30)
    kappa = -RNG.uniform(0, 1, 5) * (RNG.uniform(0, 1, 5) < 0.5)
    mu = RNG.uniform(0.2, 1.0, 5)
    loads = tire_loads(p, RNG.uniform(-4, 1), RNG.uniform(-3, 3)).side
    return x, delta, u, kappa, mu, loads


def test_axle_forces_match_vectorised_tire_model(half_gvw):
    m = ObserverModel(half_gvw)
    n = np.array(half_gvw.tires.tires_per_axle)
    for _ in range(50):
        x, delta, u, kappa, mu, side = _random_case(half_gvw)
        alpha = np.array(m.slip_angles(x, delta, u))
        axle = side.sum(axis=1)
        got = m.axle_forces(x, delta, u, m.prepare(axle, kappa, mu))
        np.testing.assert_allclose(got, axle_lateral_force(alpha, axle, kappa, mu), rtol=1e-12, atol=1e-9)
        # Per side: half the axle's tires on each side, each at its own load.
        got_side = m.axle_forces(x, delta, u, m.prepare(side, kappa, mu))
        want = [sum(n[i] / 2 * float(tire_lateral_force(alpha[i], side[i, s] / (n[i] / 2),
                                                         AXLE_TIRE_COEFFS[i], kappa[i], mu[i]))
                    for s in (0, 1)) for i in range(5)]
        np.testing.assert_allclose(got_side, want, rtol=1e-12, atol=1e-9)


def test_f_is_the_mass_matrix_solve_of_the_generalised_forces(half_gvw):
    m = ObserverModel(half_gvw)
    L = AxleLayout.five_axle(half_gvw)
    M, G, w = mass_matrix(L), force_lever_matrix(L), centripetal_column(L)
    for _ in range(20):
        x, delta, u, kappa, mu, side = _random_case(half_gvw)
        xd = observer_dynamics(m, x, delta, u, kappa, mu, side)
        F = np.array(m.axle_forces(x, delta, u, m.prepare(side, kappa, mu)))
        rhs = np.zeros(4)
        rhs[:3] = G @ F
        rhs -= u * x[1] * w
        rhs[3] = x[2]
        np.testing.assert_allclose(M @ xd, rhs, rtol=1e-10, atol=1e-8)


def test_jacobian_matches_central_differences(half_gvw):
    m = ObserverModel(half_gvw)
    for _ in range(20):
        x, delta, u, kappa, mu, side = _random_case(half_gvw)
        J = observer_jacobian(m, x, delta, u, kappa, mu, side)
        eps = 1e-6
        Jn = np.empty((4, 4))
        for j in range(4):
            dx = np.zeros(4)
            dx[j] = eps
            Jn[:, j] = (observer_dynamics(m, x + dx, delta, u, kappa, mu, side)
                        - observer_dynamics(m, x - dx, delta, u, kappa, mu, side)) / (2 * eps)
        np.testing.assert_allclose(J, Jn, rtol=1e-5, atol=1e-6 * np.abs(Jn).max())


def test_lateral_acceleration_output(half_gvw):
    m = ObserverModel(half_gvw)
    x, delta, u = (0.1, 0.05, 0.0, -0.02), 0.01, 20.0
    c = m.prepare(half_gvw.static_axle_loads)
    xd = m.f(x, delta, u, c)
    # Ay is the total lateral tire force over the total mass plus the trailer's relative terms:
    # check it against row 1 of the equations directly.
    L = AxleLayout.five_axle(half_gvw)
    F = sum(m.axle_forces(x, delta, u, c))
    ay = m.lateral_acceleration(xd, x, u)
    lhs = (L.m1 + L.m2) * ay - L.m2 * (L.h + L.d) * xd[1] - L.m2 * L.d * xd[2]
    assert lhs == pytest.approx(F, rel=1e-10)


def test_bad_shapes_are_rejected(half_gvw):
    m = ObserverModel(half_gvw)
    with pytest.raises(ValueError, match='shape'):
        m.prepare(np.ones(4))
    with pytest.raises(ValueError, match='5 per-axle'):
        m.prepare(half_gvw.static_axle_loads, kappa=[0, 0])


def test_a_slipping_tire_keeps_less_cornering_force_on_low_friction(half_gvw):
    """Friction circle: a braking slip ratio that costs a fraction of the lateral force on a dry road
    costs more on ice, where the same slip uses more of the grip (similarity method, the plant's
    combined slip). A locked tire slides, and keeps less on ice too."""
    from jackknife_ros.observer.model_kernel import TireCoefficientCache, _Kernel

    cache = TireCoefficientCache(half_gvw, accel_step=0.05, load_transfer=True, friction_slip_exponent=1.0)
    kernel = _Kernel(half_gvw)
    x, delta, u = (0.0, 0.0, 0.0, 0.02), 0.0, 15.0     # trailer axles at a 1.1° slip angle

    def trailer_force_fraction(kappa: float, mu: float) -> float:
        slipping = kernel.forces(*x, delta, u, cache.coefficients(0.0, 0.0, (kappa,) * 5, mu))[3]
        rolling = kernel.forces(*x, delta, u, cache.coefficients(0.0, 0.0, (0.0,) * 5, mu))[3]
        return slipping / rolling
    for kappa in (-0.05, -0.15, -0.3):
        dry, ice = trailer_force_fraction(kappa, 0.95), trailer_force_fraction(kappa, 0.3)
        assert ice < dry - 0.05, (kappa, dry, ice)
    # Below the sliding band, on the fit's own road, eq. 5.89 as published.
    assert trailer_force_fraction(-0.3, 0.95) == pytest.approx(0.15 + 0.85 * np.exp(-3.471512 * 0.3), rel=1e-9)
    # Locked, the tire slides with its friction force along the sliding velocity: far below eq. 5.89's
    # floor (0.176 of the rolling force on any road), and less again on ice.
    locked_dry, locked_ice = trailer_force_fraction(-1.0, 0.95), trailer_force_fraction(-1.0, 0.3)
    assert 0.0 < locked_ice < 0.5 * locked_dry < 0.5 * 0.176

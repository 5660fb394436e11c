"""The EKF's fused scalar kernel and 4×4 algebra against the reference implementations.

``jackknife_ros.observer.model_kernel._Kernel`` re-implements :class:`~jackknife_ros.vehicle.observer_model.ObserverModel`
(right-hand side and analytic Jacobian) in flat scalar code, and ``TireCoefficientCache`` re-uses
tire shape coefficients across steps; the covariance propagation, the Joseph update and the
positive-definiteness check work on the packed upper triangle. Each is checked here against the
straightforward numpy form to rounding.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from jackknife_ros.observer.covariance import cap, repair, unpack
from jackknife_ros.observer.kernels import ldl_positive, propagate, scalar_update
from jackknife_ros.observer.tire_kernels import slip_derating as slip_derating_scalar
from jackknife_ros.observer.model_kernel import TireCoefficientCache, _Kernel
from jackknife_ros.vehicle.load_transfer import tire_loads
from jackknife_ros.vehicle.observer_model import ObserverModel
from jackknife_ros.vehicle.tire import slip_derating


def _cases(rng: np.random.Generator, n: int = 40):
    """Random but physical operating points: states, steer, speed, accelerations, slips, friction."""
    for _ in range(n):
        x = (rng.normal(0, 0.4), rng.normal(0, 0.15), rng.normal(0, 0.15), rng.normal(0, 0.2))
        yield (x, rng.normal(0, 0.05), rng.uniform(4.0, 30.0), rng.uniform(-5, 1), rng.uniform(-3, 3),
               tuple(-rng.uniform(0, 1.0, 5) * (rng.random(5) < 0.6)), rng.uniform(0.2, 1.0))


@pytest.mark.parametrize('vehicle_name', ['half_gvw', 'empty_vehicle'])
def test_kernel_rhs_and_jacobian_match_observer_model(vehicle_name, request):
    p = request.getfixturevalue(vehicle_name)
    model = ObserverModel(p)
    K = _Kernel(p)
    cache = TireCoefficientCache(p, accel_step=0.0, load_transfer=True)
    rng = np.random.default_rng(5)
    for x, delta, u, ax, ay, kappa, mu in _cases(rng):
        c = model.prepare(tire_loads(p, ax, ay).side, kappa, mu)
        G = cache.coefficients(ax, ay, kappa, mu)
        ref_f = np.array(model.f(x, delta, u, c))
        ref_xd, ref_J = model.f_and_jacobian(x, delta, u, c)
        f = np.array(K.f(*x, delta, u, G))
        xd, J, F, dF = K.f_jac(*x, delta, u, G)
        scale_f = np.abs(ref_f) + 1e-9
        assert np.all(np.abs(f - ref_f) <= 1e-10 * scale_f + 1e-12)
        assert np.allclose(xd, ref_xd[:3], rtol=1e-10, atol=1e-12)
        assert np.allclose(np.reshape(J, (3, 4)), np.array(ref_J)[:3], rtol=1e-10, atol=1e-10)
        assert np.allclose(F, model.axle_forces(x, delta, u, c), rtol=1e-10, atol=1e-8)
        # dF/dα of the trailer axles against a central difference in γ (which moves their slip
        # angles one to one and nothing else).
        for i in (3, 4):
            eps = 1e-7
            xp = list(x)
            xp[3] += eps
            fp = model.axle_forces(xp, delta, u, c)[i]
            xp[3] -= 2 * eps
            fm = model.axle_forces(xp, delta, u, c)[i]
            assert dF[i] == pytest.approx((fp - fm) / (2 * eps), rel=1e-5, abs=1e-3)
        al = model.slip_angles(x, delta, u)
        assert all(math.isfinite(a) for a in al)


def test_kernel_jacobian_matches_finite_differences(half_gvw):
    K = _Kernel(half_gvw)
    cache = TireCoefficientCache(half_gvw, 0.05, True)
    G = cache.coefficients(-2.0, 1.5, (-0.02, -0.1, -0.1, -0.3, -0.3), 0.5)
    x = (0.3, 0.12, -0.05, -0.06)
    _, J, _, _ = K.f_jac(*x, 0.03, 18.0, G)
    J = np.reshape(J, (3, 4))
    for j in range(4):
        h = 1e-6 * max(1.0, abs(x[j]))
        xp, xm = list(x), list(x)
        xp[j] += h
        xm[j] -= h
        fd = (np.array(K.f(*xp, 0.03, 18.0, G)) - np.array(K.f(*xm, 0.03, 18.0, G))) / (2 * h)
        assert np.allclose(J[:, j], fd[:3], rtol=1e-6, atol=1e-6)


def test_rk4_is_fourth_order(half_gvw):
    """Halving the step cuts the RK4 error ~16× (the prediction really is RK4)."""
    K = _Kernel(half_gvw)
    G = TireCoefficientCache(half_gvw, 0.05, True).coefficients(0.0, 1.0, (0.0,) * 5, 0.55)
    x0 = (0.1, 0.1, -0.1, -0.05)

    def integrate(h: float, T: float = 0.4):
        x = x0
        for _ in range(int(round(T / h))):
            x = K.rk4(*x, 0.02, 15.0, G, h)
        return np.array(x)
    ref = integrate(0.0005)
    e1 = np.abs(integrate(0.02) - ref).max()
    e2 = np.abs(integrate(0.01) - ref).max()
    assert 10.0 < e1 / e2 < 24.0


def test_coefficient_cache_refresh_threshold(half_gvw):
    """Within the refresh step the cache keeps the shape coefficients (amplitudes still follow slip
    and μ exactly); beyond it they are recomputed."""
    cache = TireCoefficientCache(half_gvw, 0.05, True)
    model = ObserverModel(half_gvw)
    cache.coefficients(0.0, 1.0, (0.0,) * 5, 0.55)
    n0 = cache.refreshes
    G = cache.coefficients(0.0, 1.04, (-0.2,) * 5, 0.3)
    assert cache.refreshes == n0
    c = model.prepare(tire_loads(half_gvw, 0.0, 1.0).side, -0.2, 0.3)
    assert np.allclose(G[0:50:5], c.A, rtol=1e-12)
    assert np.allclose(G[60:65], c.derate[0::2], rtol=1e-12)     # per axle (groups are sides)
    cache.coefficients(0.0, 1.2, (0.0,) * 5, 0.55)
    assert cache.refreshes == n0 + 1


@pytest.mark.parametrize('vehicle_name', ['half_gvw', 'empty_vehicle'])
def test_compiled_coefficient_refresh_equals_observer_model_prepare(vehicle_name, request):
    """The cache's compiled refresh gives ObserverModel.prepare's coefficients bit for bit, also on a
    lifted wheel (zero load), below and above the load fits' range; and with load transfer off the
    static loads'."""
    p = request.getfixturevalue(vehicle_name)
    model = ObserverModel(p)
    cache = TireCoefficientCache(p, accel_step=0.0, load_transfer=True)
    for ax, ay in ((0.0, 0.0), (-4.0, 1.5), (-6.0, 5.5), (2.0, -7.0), (-9.0, 9.0)):
        cache.base(ax, ay)
        side = tire_loads(p, ax, ay).side
        c = model.prepare(side, 0.0)
        expected = [v for A, B, C, E in zip(c.A, c.B, c.C, c.E) for v in (A, B, B * (1.0 - E), C, E)]
        assert cache._base == tuple(expected)
    assert (side <= 0.0).any()     # the last case lifts a wheel
    static = TireCoefficientCache(p, accel_step=0.0, load_transfer=False)
    static.base(-3.0, 2.0)
    c = model.prepare(np.asarray(p.static_axle_loads, dtype=float), 0.0)
    # Each side carries half its axle's load on half its tires: the axle's coefficients, with A halved.
    assert np.array_equal(np.array(static._base[0::5]), np.repeat(np.array(c.A) * 0.5, 2))


def test_slip_derating_scalar_matches_tire_module():
    for k in (0.0, -0.05, -0.2, -0.5, -1.0, -1.5, 0.1):
        assert slip_derating_scalar(k) == pytest.approx(float(slip_derating(k)), rel=1e-12)
    assert slip_derating_scalar(-1.0) == pytest.approx(0.15 + 0.85 * math.exp(-3.471512))


def _packed(M: np.ndarray) -> tuple:
    return (M[0, 0], M[0, 1], M[0, 2], M[0, 3], M[1, 1], M[1, 2], M[1, 3], M[2, 2], M[2, 3], M[3, 3])


def _random_spd(rng: np.random.Generator) -> np.ndarray:
    A = rng.normal(size=(4, 4)) * np.array([0.3, 0.03, 0.03, 0.05])
    return A @ A.T + np.diag([1e-3, 1e-5, 1e-5, 1e-5])


def test_propagate_matches_dense_second_order_transition():
    rng = np.random.default_rng(2)
    for _ in range(20):
        P = _random_spd(rng)
        J3 = rng.normal(size=(3, 4)) * 5
        h = 0.01
        qc = tuple(rng.uniform(1e-6, 1e-2, 4))
        J = np.vstack([J3, [0, 0, 1, 0]])
        A = J * h
        Phi = np.eye(4) + A + A @ A / 2
        ref = Phi @ P @ Phi.T + np.diag(qc) * h
        got = unpack(propagate(_packed(P), J3.ravel(), h, qc))
        assert np.allclose(got, ref, rtol=1e-12, atol=1e-15)


def test_scalar_update_is_joseph_form_and_gates():
    rng = np.random.default_rng(3)
    for _ in range(20):
        P = _random_spd(rng)
        H = rng.normal(size=4)
        R = 0.01
        x = tuple(rng.normal(size=4))
        S = H @ P @ H + R
        innov = 0.5 * math.sqrt(S)
        k = P @ H / S
        IKH = np.eye(4) - np.outer(k, H)
        ref_P = IKH @ P @ IKH.T + R * np.outer(k, k)
        xn, Pn, nis, ok = scalar_update(x, _packed(P), tuple(H), innov, R, gate=10.0)
        assert ok and nis == pytest.approx(0.25)
        assert np.allclose(unpack(Pn), ref_P, rtol=1e-10, atol=1e-14)
        assert np.allclose(xn, np.array(x) + k * innov, rtol=1e-12)
        # An innovation beyond the gate leaves x and P untouched and reports its NIS.
        xr, Pr, nis_r, ok_r = scalar_update(x, _packed(P), tuple(H), 5 * math.sqrt(S), R, gate=10.0)
        assert not ok_r and nis_r == pytest.approx(25.0) and xr == x and Pr == _packed(P)
    # Non-finite innovation: rejected, no nan leaks into the state.
    P = _packed(_random_spd(rng))
    xr, Pr, nis, ok = scalar_update((0.0,) * 4, P, (0, 1, 0, 0), math.nan, 1e-4, 10.0)
    assert not ok and xr == (0.0,) * 4 and Pr == P


def test_positive_definite_check_repair_and_cap():
    rng = np.random.default_rng(4)
    for _ in range(20):
        P = _random_spd(rng)
        assert ldl_positive(_packed(P))
        w, V = np.linalg.eigh(P)
        w[rng.integers(4)] = -abs(w).max() * 0.1
        bad = (V * w) @ V.T
        assert not ldl_positive(_packed(bad))
        fixed = unpack(repair(_packed(bad), (0.09, 9e-4, 9e-4, 2.5e-3)))
        assert np.allclose(fixed, fixed.T) and np.linalg.eigvalsh(fixed).min() > 0
        capped, flag = cap(_packed(P * 1e4), (1.0, 1.0, 1.0, 1.0))
        C = unpack(capped)
        assert flag and np.diag(C).max() <= 1.0 + 1e-12 and np.linalg.eigvalsh(C).min() > 0
    assert not ldl_positive((math.nan,) + (0.0,) * 9)
    reset = unpack(repair((math.inf,) * 10, (0.09, 9e-4, 9e-4, 2.5e-3)))
    assert np.allclose(reset, np.diag([0.09, 9e-4, 9e-4, 2.5e-3]))

"""The nonlinear observer model and its analytic Jacobian against independent references.

* (a) central finite differences of :meth:`ObserverModel.f` at many seeded random states, including
  deep tire saturation, per-axle (5,) and per-side (5, 2) loads, loads outside the fit range and a
  lifted wheel, slip derating, a sliding wheel's combined slip and friction;
* (b) a sympy expression of the spec §3 model (spec mass matrix, centripetal column, force levers,
  linearised slip angles) with the spec §2 Magic Formula ``F = −A sin(C atan(Bα(1−E) + E atan(Bα)))``
  per tire group, differentiated by sympy;
* the Magic-Formula coefficients of :meth:`ObserverModel.prepare`, recomputed from the spec §2 tables;
* small-signal: the nonlinear model linearises to :func:`state_space` with ``C_i`` = the tire model's
  lumped cornering stiffness at the same loads.

The spec's mass matrix, levers and slip angles used here are themselves checked against a Kane's-
method derivation in ``test_symbolic_derivation.py``.
"""
from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
import sympy as sp

from jackknife_ros.vehicle.linear_model import state_space
from jackknife_ros.vehicle.observer_model import ObserverModel
from jackknife_ros.vehicle.params import VehicleParams, load_vehicle
from jackknife_ros.vehicle.tire import (AXLE_TIRE_COEFFS, SLIDING_SLIP_START, axle_cornering_stiffness,
                                        tire_cornering_stiffness)

LB_PER_N = 1.0 / 4.4482216152605
MU_REF = 0.95

# Spec §2 tables (rows c0..c3, columns D, Sx, Sy, St, B, E), typed from models.md.
SPEC_STEER = np.array([
    [-1.0337e+02, -1.1188, -8.7463e+01, 3.8691e+01, 5.5313e-02, 8.8461e-01],
    [-1.1302, -5.0940e-04, -4.0421e-02, 1.7837e-01, -1.2251e-05, 2.7795e-04],
    [-6.7475e-05, -6.3361e-08, -2.3053e-06, 8.8465e-06, -1.7103e-09, 6.4848e-08],
    [-2.6407e-09, -2.4844e-12, -1.3419e-10, 1.3960e-10, -7.2049e-14, 4.2541e-12]])
SPEC_DRIVE = np.array([
    [9.6131e+01, 1.8946e-01, 1.3765e+01, 2.7054e+01, 6.4179e-02, 4.9194e-01],
    [-8.9545e-01, 1.0704e-04, -3.1592e-02, 1.6133e-01, -9.5343e-06, -7.9762e-05],
    [-3.7244e-05, 1.3082e-08, -9.7336e-07, 7.4003e-06, -8.7104e-10, -2.0456e-08],
    [-1.0775e-09, 4.0276e-13, 1.3974e-11, 8.6558e-11, -2.0294e-14, -1.1298e-12]])
SPEC_TABLES = (SPEC_STEER, SPEC_DRIVE, SPEC_DRIVE, SPEC_DRIVE, SPEC_DRIVE)
# Per-tire loads inside the range where the cubic fit is used as is (800–10 000 lb).
FIT_N = (800.0 / LB_PER_N, 10000.0 / LB_PER_N)


def spec_derating(kappa: np.ndarray) -> np.ndarray:
    return 0.15 + 0.85 * np.exp(3.471512 * np.asarray(kappa, dtype=float))


def spec_group(axle: int, per_tire_n: float, count: float, kappa: float, mu: float):
    """(A [N], B [1/rad], C, E) of ``count`` tires at ``per_tire_n`` each, from spec §2."""
    fz = -per_tire_n * LB_PER_N
    D, _sx, _sy, St, B, E = (SPEC_TABLES[axle].T @ np.array([1.0, fz, fz ** 2, fz ** 3]))
    C = St / (B * D)
    A = D / LB_PER_N * count * float(spec_derating(kappa)) * mu / MU_REF
    return A, B * 180.0 / math.pi, C, E


def spec_mass_terms(p: VehicleParams):
    """Spec §3: M (3×3), centripetal column w, force levers G (3×5), slip-angle geometry."""
    h = p.c - p.a
    l2, l3 = p.b1 - p.a, p.b2 - p.a
    m1, m2, J1, J2, d = p.m1, p.m2, p.J1, p.J2, p.d
    M = np.array([[m1 + m2, -m2 * (h + d), -m2 * d],
                  [-m2 * (h + d), J1 + J2 + m2 * (h + d) ** 2, J2 + m2 * d * (h + d)],
                  [-m2 * d, J2 + m2 * d * (h + d), J2 + m2 * d ** 2]])
    w = np.array([m1 + m2, -m2 * (h + d), -m2 * d])
    G = np.array([[1, 1, 1, 1, 1],
                  [p.a, -l2, -l3, -(h + p.f1), -(h + p.f2)],
                  [0, 0, 0, -p.f1, -p.f2]], dtype=float)
    return M, w, G, (p.a, l2, l3, h, p.f1, p.f2)


@functools.lru_cache(maxsize=None)
def symbolic_observer():
    """Lambdified spec §3 nonlinear model and its sympy Jacobian.

    Arguments: ``(v, r, q, γ, δ, u, Minv (9), w (3), G (15), geom (6), coeffs (5 axles × 2 groups ×
    (A, B, C, E)))``.
    """
    v, r, q, g, delta, u = sp.symbols('v r q gamma delta u', real=True)
    Minv = sp.Matrix(3, 3, sp.symbols('Mi0:9'))
    w = sp.Matrix(sp.symbols('w0:3'))
    G = sp.Matrix(3, 5, sp.symbols('G0:15'))
    a, l2, l3, h, f1, f2 = geom = sp.symbols('a l2 l3 h f1 f2')
    alpha = [delta - (v + a * r) / u, -(v - l2 * r) / u, -(v - l3 * r) / u,
             g - (v - (h + f1) * r - f1 * q) / u, g - (v - (h + f2) * r - f2 * q) / u]
    coeff_syms = []
    F = []
    for i in range(5):
        Fi = 0
        for k in range(2):
            A_, B_, C_, E_ = sp.symbols(f'A{i}{k} B{i}{k} C{i}{k} E{i}{k}')
            coeff_syms += [A_, B_, C_, E_]
            z = B_ * alpha[i] * (1 - E_) + E_ * sp.atan(B_ * alpha[i])
            Fi += -A_ * sp.sin(C_ * sp.atan(z))
        F.append(Fi)
    rhs = -u * w * r + G * sp.Matrix(F)
    acc = Minv * rhs
    f = sp.Matrix([acc[0], acc[1], acc[2], q])
    J = f.jacobian([v, r, q, g])
    args = [v, r, q, g, delta, u] + list(Minv) + list(w) + list(G) + list(geom) + coeff_syms
    return sp.lambdify(args, f, 'numpy', cse=True), sp.lambdify(args, J, 'numpy', cse=True)


def slot_coeffs(c) -> list[float]:
    """Map ``prepare``'s tire groups onto two slots per axle (an empty slot has A = 0)."""
    slots = [[(0.0, 1.0, 1.0, 0.0)] * 2 for _ in range(5)]
    used = [0] * 5
    for i, A, B, C, E, derate in zip(c.axle, c.A, c.B, c.C, c.E, c.derate):
        slots[i][used[i]] = (A * derate, B, C, E)
        used[i] += 1
    return [v for axle in slots for grp in axle for v in grp]


def sym_eval(p: VehicleParams, x, delta, u, c):
    f_fun, J_fun = symbolic_observer()
    M, w, G, geom = spec_mass_terms(p)
    args = (list(x) + [delta, u] + list(np.linalg.inv(M).ravel()) + list(w) + list(G.ravel())
            + list(geom) + slot_coeffs(c))
    return np.array(f_fun(*args), dtype=float).ravel(), np.array(J_fun(*args), dtype=float)


def random_case(rng: np.random.Generator, p: VehicleParams, per_side: bool, in_fit_range: bool,
                rolling: bool = False):
    """``rolling``: slip ratios only up to where the source's eq. 5.89 holds (the spec's model; a
    sliding wheel's combined-slip force goes beyond it and is checked by finite differences)."""
    n = np.array(p.tires.tires_per_axle, dtype=float)
    if in_fit_range:
        lo, hi = FIT_N[0] * 1.01, FIT_N[1] * 0.99
    else:   # includes the taper below 800 lb and the hold above 10 000 lb
        lo, hi = 200.0, 60000.0
    if per_side:
        loads = rng.uniform(lo, hi, (5, 2)) * (n[:, None] / 2)
        if not in_fit_range and rng.random() < 0.3:
            loads[rng.integers(5), rng.integers(2)] = 0.0        # a lifted wheel
    else:
        loads = rng.uniform(lo, hi, 5) * n
    kappa = np.where(rng.random(5) < 0.3, 0.0, rng.uniform(-SLIDING_SLIP_START if rolling else -1.0, 0.0, 5))
    mu = rng.uniform(0.1, 1.0, 5)
    x = (rng.uniform(-3.0, 3.0), rng.uniform(-0.6, 0.6), rng.uniform(-0.8, 0.8), rng.uniform(-0.6, 0.6))
    if rng.random() < 0.3:      # near straight running, where the tires are linear
        x = tuple(0.01 * np.array(x))
    u = rng.uniform(2.0, 35.0)
    delta = rng.uniform(-0.15, 0.15)
    return loads, kappa, mu, x, delta, u


@pytest.fixture(scope='module', params=['half_gvw', 'empty'])
def vehicle(request) -> VehicleParams:
    return load_vehicle(request.param)


@pytest.fixture(scope='module')
def model(vehicle) -> ObserverModel:
    return ObserverModel(vehicle)


# ---------------------------------------------------------------------------------------------------

@pytest.mark.parametrize('per_side', [False, True])
def test_prepare_coefficients_follow_spec_tables(vehicle, model, per_side):
    rng = np.random.default_rng(11 + per_side)
    n = np.array(vehicle.tires.tires_per_axle, dtype=float)
    for _ in range(20):
        loads, kappa, mu, *_ = random_case(rng, vehicle, per_side, in_fit_range=True, rolling=True)
        c = model.prepare(loads, kappa, mu)
        want = []
        for i in range(5):
            if per_side:
                want += [spec_group(i, loads[i, s] / (n[i] / 2), n[i] / 2, kappa[i], mu[i]) for s in (0, 1)]
            else:
                want.append(spec_group(i, loads[i] / n[i], n[i], kappa[i], mu[i]))
        assert list(c.axle) == ([i for i in range(5) for _ in (0, 1)] if per_side else list(range(5)))
        got = np.array([np.array(c.A) * np.array(c.derate), c.B, c.C, c.E]).T
        np.testing.assert_allclose(got, np.array(want), rtol=1e-12)


def test_self_check_values_of_spec_tire_fit():
    """Spec §2 self-check (steer tire at 5763 lb) through this file's own spec evaluation."""
    A, B, C, E = spec_group(0, 5763.0 / LB_PER_N, 1, 0.0, MU_REF)
    assert A * LB_PER_N == pytest.approx(4675, rel=2e-3)
    assert B * math.pi / 180 == pytest.approx(0.0829, rel=2e-3)
    assert C == pytest.approx(-1.864, rel=2e-3)
    assert E == pytest.approx(0.622, rel=2e-3)


@pytest.mark.parametrize('per_side', [False, True])
def test_f_and_jacobian_match_sympy_model(vehicle, model, per_side):
    rng = np.random.default_rng(1234 + per_side)
    saturated = 0
    for _ in range(150):
        loads, kappa, mu, x, delta, u = random_case(rng, vehicle, per_side, in_fit_range=True, rolling=True)
        c = model.prepare(loads, kappa, mu)
        f_ref, J_ref = sym_eval(vehicle, x, delta, u, c)
        f_imp = np.array(model.f(x, delta, u, c))
        fj, J = model.f_and_jacobian(x, delta, u, c)
        np.testing.assert_allclose(f_imp, f_ref, rtol=1e-9, atol=1e-12 * (1 + np.abs(f_ref).max()))
        np.testing.assert_allclose(np.array(fj), f_ref, rtol=1e-9, atol=1e-12 * (1 + np.abs(f_ref).max()))
        np.testing.assert_allclose(np.array(J), J_ref, rtol=1e-9, atol=1e-9 * np.abs(J_ref).max())
        alpha_front = delta - (x[0] + vehicle.a * x[1]) / u
        saturated += abs(alpha_front) > math.radians(17.0)
    assert saturated > 10, 'the sample must reach beyond the tire force peak'


@pytest.mark.parametrize('per_side', [False, True])
def test_jacobian_matches_central_differences(vehicle, model, per_side):
    rng = np.random.default_rng(99 + per_side)
    for k in range(150):
        loads, kappa, mu, x, delta, u = random_case(rng, vehicle, per_side, in_fit_range=(k % 2 == 0))
        c = model.prepare(loads, kappa, mu)
        _, J = model.f_and_jacobian(x, delta, u, c)
        J = np.array(J)
        J_fd = np.empty((4, 4))
        for j in range(4):
            hstep = 1e-6 * max(1.0, abs(x[j]))
            xp, xm = list(x), list(x)
            xp[j] += hstep
            xm[j] -= hstep
            fp, fm = np.array(model.f(xp, delta, u, c)), np.array(model.f(xm, delta, u, c))
            J_fd[:, j] = (fp - fm) / (2 * hstep)
        np.testing.assert_allclose(J, J_fd, rtol=1e-6, atol=1e-7 * np.abs(J_fd).max())


def test_jacobian_tolerance_detects_a_1pct_lever_error(vehicle, model):
    """Guard: a Jacobian with one lever arm off by 1 % is caught by the same tolerance."""
    c = model.prepare(vehicle.static_axle_loads)
    x = (0.3, 0.1, -0.05, 0.02)
    _, J = model.f_and_jacobian(x, 0.01, 15.0, c)
    bad = ObserverModel(dataclasses.replace(vehicle, f1=vehicle.f1 * 1.01))
    _, J_bad = bad.f_and_jacobian(x, 0.01, 15.0, bad.prepare(vehicle.static_axle_loads))
    assert not np.allclose(np.array(J), np.array(J_bad), rtol=1e-6, atol=1e-7 * np.abs(np.array(J)).max())


def _linear_with_stiffness(p: VehicleParams, C: np.ndarray, u: float):
    q = dataclasses.replace(p, C1=float(C[0]), C2=float(C[1]), C3=float(C[2]), C4=float(C[3]),
                            C5=float(C[4]))
    return state_space(q, u, 5)


@pytest.mark.parametrize('case', ['static', 'random_axle', 'per_side_derated'])
def test_small_signal_equals_linear_model(vehicle, model, case):
    rng = np.random.default_rng({'static': 1, 'random_axle': 2, 'per_side_derated': 3}[case])
    n = np.array(vehicle.tires.tires_per_axle, dtype=float)
    for _ in range(10):
        kappa = np.zeros(5)
        mu = np.full(5, MU_REF)
        if case == 'static':
            loads = np.array(vehicle.static_axle_loads)
            C = axle_cornering_stiffness(loads, vehicle.tires.tires_per_axle)
        elif case == 'random_axle':
            loads = np.array(vehicle.static_axle_loads) * rng.uniform(0.7, 1.5, 5)
            C = axle_cornering_stiffness(loads, vehicle.tires.tires_per_axle)
        else:
            share = rng.uniform(0.35, 0.65, 5)
            axle = np.array(vehicle.static_axle_loads) * rng.uniform(0.95, 1.3, 5)
            loads = np.stack([axle * share, axle * (1 - share)], axis=1)
            kappa = rng.uniform(-0.5, 0.0, 5)
            mu = rng.uniform(0.2, 1.0, 5)
            C = np.array([sum(float(tire_cornering_stiffness(loads[i, s] / (n[i] / 2), AXLE_TIRE_COEFFS[i]))
                              * n[i] / 2 for s in (0, 1)) for i in range(5)])
            C = C * spec_derating(kappa) * mu / MU_REF
        u = rng.uniform(5.0, 30.0)
        A, B = _linear_with_stiffness(vehicle, C, u)
        c = model.prepare(loads, kappa, mu)
        # Jacobian at straight running is the linear system matrix.
        _, J0 = model.f_and_jacobian((0.0, 0.0, 0.0, 0.0), 0.0, u, c)
        np.testing.assert_allclose(np.array(J0), A, rtol=1e-9, atol=1e-12 * np.abs(A).max())
        # A tiny state and steer: f(x) = A x + B δ up to the cubic terms of the Magic Formula.
        eps = 1e-6
        x = eps * rng.uniform(-1, 1, 4)
        delta = eps * rng.uniform(-1, 1)
        f = np.array(model.f(tuple(x), delta, u, c))
        lin = A @ x + B * delta
        np.testing.assert_allclose(f, lin, rtol=1e-7, atol=1e-9 * np.abs(lin).max())

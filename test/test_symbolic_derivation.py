"""Independent symbolic derivation of the planar tractor-semitrailer (spec ``models.md`` §3).

The equations of motion are derived here from first principles with Kane's method
(``sympy.physics.mechanics``) and compared, number for number, with the hand-written matrices of
:func:`jackknife_ros.vehicle.linear_model.linear_matrices`:

* inertial frame N; tractor body A (yaw ψ1), CG P1 moving with ``u·A.x + v·A.y`` (u constant, so the
  forward direction carries no equation); kingpin K at ``h`` behind P1; trailer body B at hitch angle
  γ = ψ2 − ψ1 relative to A, CG P2 at ``d`` behind K;
* generalised speeds ``v``, ``r = ψ1'``, ``q = γ'`` → the three Kane equations are the lateral force
  balance, the yaw moment about the tractor CG and the trailer yaw moment about the kingpin;
* lateral tire forces along each body's y axis at the axle points; slip angles derived from the
  velocity of each axle point (ISO: angle from the velocity vector to the wheel heading, steer angle
  δ on the first tractor axle) and linearised about straight running.

Nothing here reads the implementation's equations; only the public ``linear_matrices`` /
``state_space`` results are compared.
"""
from __future__ import annotations

import functools

import numpy as np
import pytest
import sympy as sp
import sympy.physics.mechanics as me

from jackknife_ros.vehicle.linear_model import AxleLayout, linear_matrices, state_space
from jackknife_ros.vehicle.params import VehicleParams, load_vehicle

SPEEDS = (5.0, 60.0 / 3.6, 25.0, 110.0 / 3.6)
RTOL = 1e-12


@functools.lru_cache(maxsize=None)
def planar_model(n_tractor: int, n_trailer: int) -> dict:
    """Kane's equations for a tractor with ``n_tractor`` axles (the first one steered) and a trailer
    with ``n_trailer`` axles, linearised about straight running.

    Returns symbols, the symbolic results and lambdified ``M(p)``, ``K(p, u)``, ``B(p, u)`` where
    ``p = (m1, m2, J1, J2, h, d, x_1..x_n, f_1..f_k, C_1..C_{n+k})``; ``x_j`` is the position of a
    tractor axle ahead of the tractor CG (negative behind), ``f_k`` a trailer axle behind the kingpin.
    """
    t = me.dynamicsymbols._t
    psi1, gam = me.dynamicsymbols('psi1 gamma')
    v, r, q = me.dynamicsymbols('v r q')
    m1, m2, J1, J2, h, d = sp.symbols('m1 m2 J1 J2 h d', positive=True)
    u = sp.Symbol('u', positive=True)
    delta = sp.Symbol('delta', real=True)
    xs = sp.symbols(f'x1:{n_tractor + 1}', real=True)
    fs = sp.symbols(f'f1:{n_trailer + 1}', positive=True)
    Cs = sp.symbols(f'C1:{n_tractor + n_trailer + 1}', positive=True)
    Fs = sp.symbols(f'F1:{n_tractor + n_trailer + 1}', real=True)

    N = me.ReferenceFrame('N')
    A = me.ReferenceFrame('A')
    B = me.ReferenceFrame('B')
    A.orient_axis(N, N.z, psi1)
    A.set_ang_vel(N, r * A.z)
    B.orient_axis(A, A.z, gam)
    B.set_ang_vel(A, q * A.z)
    W1 = me.ReferenceFrame('W1')          # steered wheel heading
    W1.orient_axis(A, A.z, delta)

    P1 = me.Point('P1')
    P1.set_vel(N, u * A.x + v * A.y)
    K = P1.locatenew('K', -h * A.x)
    K.v2pt_theory(P1, N, A)
    P2 = K.locatenew('P2', -d * B.x)
    P2.v2pt_theory(K, N, B)

    axle_pts, headings, force_dirs = [], [], []
    for j, xj in enumerate(xs):
        S = P1.locatenew(f'S{j + 1}', xj * A.x)
        S.v2pt_theory(P1, N, A)
        axle_pts.append(S)
        headings.append(W1 if j == 0 else A)
        force_dirs.append(A.y)
    for k, fk in enumerate(fs):
        S = K.locatenew(f'T{k + 1}', -fk * B.x)
        S.v2pt_theory(K, N, B)
        axle_pts.append(S)
        headings.append(B)
        force_dirs.append(B.y)

    tractor = me.RigidBody('tractor', P1, A, m1, (me.inertia(A, 0, 0, J1), P1))
    trailer = me.RigidBody('trailer', P2, B, m2, (me.inertia(B, 0, 0, J2), P2))
    loads = [(S, Fi * e) for S, Fi, e in zip(axle_pts, Fs, force_dirs)]
    kane = me.KanesMethod(N, q_ind=[psi1, gam], u_ind=[v, r, q],
                          kd_eqs=[psi1.diff(t) - r, gam.diff(t) - q])
    kane.kanes_equations([tractor, trailer], loads)

    # Plain symbols for the state so that the linearisation is ordinary differentiation.
    sv, sr, sq, sg, sp1 = sp.symbols('v_ r_ q_ gamma_ psi1_', real=True)
    to_plain = {v: sv, r: sr, q: sq, gam: sg, psi1: sp1}
    state = (sv, sr, sq, sg)
    zero = {sv: 0, sr: 0, sq: 0, sg: 0, sp1: 0, delta: 0}

    # Slip angles from the kinematics: α = angle from the velocity vector to the wheel heading
    # = −atan2(V·W.y, V·W.x) in the wheel's own frame W.
    alpha_exact = []
    for S, W in zip(axle_pts, headings):
        V = S.vel(N)
        alpha_exact.append(-sp.atan2(V.dot(W.y), V.dot(W.x)).subs(to_plain))
    alpha_lin = []
    for al in alpha_exact:
        lin = sum(sp.diff(al, s).subs(zero) * s for s in state + (delta,))
        alpha_lin.append(sp.simplify(lin + al.subs(zero)))

    M3 = kane.mass_matrix.subs(to_plain)
    f3 = kane.forcing.subs(to_plain)
    M_lin = sp.simplify(M3.subs(zero))
    # Linearise the forcing with F_i = C_i α_i (exact α, differentiated at straight running).
    f_sub = f3.subs({Fi: Ci * al for Fi, Ci, al in zip(Fs, Cs, alpha_exact)})
    K3 = sp.simplify(f_sub.jacobian(state).subs(zero))
    B3 = sp.simplify(f_sub.jacobian([delta]).subs(zero))
    # Generalised-force matrix: ∂(forcing)/∂F at straight running (tire-force levers).
    G3 = sp.simplify(f3.jacobian(Fs).subs(zero))
    # The centripetal column (coefficient of u·r with the tire forces removed).
    w3 = sp.simplify(-f3.subs({Fi: 0 for Fi in Fs}).jacobian([sr]).subs(zero) / u)

    M4 = sp.zeros(4, 4)
    M4[:3, :3] = M_lin
    M4[3, 3] = 1
    K4 = sp.zeros(4, 4)
    K4[:3, :] = K3
    K4[3, 2] = 1                                   # γ' = q
    B4 = sp.zeros(4, 1)
    B4[:3, 0] = B3

    params = (m1, m2, J1, J2, h, d) + xs + fs + Cs
    return dict(
        params=params, u=u, delta=delta, state=state, xs=xs, fs=fs, Cs=Cs, Fs=Fs,
        m1=m1, m2=m2, J1=J1, J2=J2, h=h, d=d,
        M=M4, K=K4, B=B4, G=G3, w=w3, alpha_exact=alpha_exact, alpha_lin=alpha_lin,
        M_num=sp.lambdify(params, M4, 'numpy'),
        K_num=sp.lambdify(params + (u,), K4, 'numpy'),
        B_num=sp.lambdify(params + (u,), B4, 'numpy'),
        G_num=sp.lambdify(params, G3, 'numpy'),
        w_num=sp.lambdify(params, w3, 'numpy'),
    )


def layout_params(L: AxleLayout) -> tuple[float, ...]:
    return ((L.m1, L.m2, L.J1, L.J2, L.h, L.d) + tuple(L.tractor_x) + tuple(L.trailer_f)
            + tuple(L.tractor_C) + tuple(L.trailer_C))


def five_axle_params(p: VehicleParams) -> tuple[float, ...]:
    """Parameter tuple of the 5-axle derivation straight from the spec §1.1 names."""
    h = p.c - p.a
    return (p.m1, p.m2, p.J1, p.J2, h, p.d, p.a, -(p.b1 - p.a), -(p.b2 - p.a), p.f1, p.f2,
            p.C1, p.C2, p.C3, p.C4, p.C5)


def three_axle_params(p: VehicleParams) -> tuple[float, ...]:
    """Tandems lumped at their centres with summed stiffness (Dunn 2003 Table 5.1)."""
    h = p.c - p.a
    return (p.m1, p.m2, p.J1, p.J2, h, p.d, p.a, -(0.5 * (p.b1 + p.b2) - p.a), 0.5 * (p.f1 + p.f2),
            p.C1, p.C2 + p.C3, p.C4 + p.C5)


def derived_matrices(n_tractor: int, n_trailer: int, params: tuple[float, ...], u: float):
    mdl = planar_model(n_tractor, n_trailer)
    M = np.array(mdl['M_num'](*params), dtype=float)
    K = np.array(mdl['K_num'](*params, u), dtype=float)
    B = np.array(mdl['B_num'](*params, u), dtype=float).reshape(4)
    return M, K, B


@pytest.fixture(scope='module', params=['half_gvw', 'empty'])
def vehicle(request) -> VehicleParams:
    return load_vehicle(request.param)


# ---------------------------------------------------------------------------------------------------
# The derivation itself against the spec's printed equations (symbolic identities).

def test_kane_mass_matrix_is_the_spec_lagrange_mass_matrix():
    m = planar_model(3, 2)
    m1, m2, J1, J2, h, d = (m[k] for k in ('m1', 'm2', 'J1', 'J2', 'h', 'd'))
    spec = sp.Matrix([
        [m1 + m2, -m2 * (h + d), -m2 * d, 0],
        [-m2 * (h + d), J1 + J2 + m2 * (h + d) ** 2, J2 + m2 * d * (h + d), 0],
        [-m2 * d, J2 + m2 * d * (h + d), J2 + m2 * d ** 2, 0],
        [0, 0, 0, 1]])
    assert sp.simplify(m['M'] - spec) == sp.zeros(4, 4)
    # Coefficient of u·r in the equations: the spec's [m1+m2, −m2(h+d), −m2 d].
    assert sp.simplify(m['w'] - sp.Matrix([m1 + m2, -m2 * (h + d), -m2 * d])) == sp.zeros(3, 1)


def test_kane_generalised_forces_are_force_and_moments_about_cg_and_kingpin():
    m = planar_model(3, 2)
    x1, x2, x3 = m['xs']
    f1, f2 = m['fs']
    h = m['h']
    spec = sp.Matrix([[1, 1, 1, 1, 1],
                      [x1, x2, x3, -(h + f1), -(h + f2)],
                      [0, 0, 0, -f1, -f2]])
    assert sp.simplify(m['G'] - spec) == sp.zeros(3, 5)


def test_linearised_slip_angles_match_spec():
    m = planar_model(3, 2)
    v, r, q, g = m['state']
    u, delta, h = m['u'], m['delta'], m['h']
    x1, x2, x3 = m['xs']
    f1, f2 = m['fs']
    # Spec §3 with x1 = a, x2 = −l2, x3 = −l3.
    spec = [delta - (v + x1 * r) / u, -(v + x2 * r) / u, -(v + x3 * r) / u,
            g - (v - (h + f1) * r - f1 * q) / u, g - (v - (h + f2) * r - f2 * q) / u]
    for got, want in zip(m['alpha_lin'], spec):
        assert sp.simplify(got - want) == 0, (got, want)


def test_exact_slip_angle_sign_is_iso():
    """A pure leftward sideslip of the tractor (v > 0) gives negative slip → rightward force on
    every axle, i.e. the tires resist the sideslip; positive steer gives positive front slip."""
    m = planar_model(3, 2)
    v, r, q, g = m['state']
    u, delta = m['u'], m['delta']
    vals = {v: 0.3, r: 0, q: 0, g: 0, u: 20.0, delta: 0, m['h']: 2.5}
    vals.update({s: 1.0 for s in m['xs'] + m['fs']})
    for al in m['alpha_exact']:
        assert float(al.subs(vals)) < 0
    vals[v] = 0
    vals[delta] = 0.05
    assert float(m['alpha_exact'][0].subs(vals)) == pytest.approx(0.05, rel=1e-12)


# ---------------------------------------------------------------------------------------------------
# Numbers: derived model vs the implementation.

#: axles → (layout, tractor and trailer axles of the derivation, its parameters)
LAYOUTS = {5: (AxleLayout.five_axle, 3, 2, five_axle_params), 3: (AxleLayout.three_axle, 2, 1, three_axle_params)}


@pytest.mark.parametrize('u', SPEEDS)
@pytest.mark.parametrize('axles', sorted(LAYOUTS))
def test_linear_matrices_match_derivation(vehicle, axles, u):
    layout, n_tractor, n_trailer, params = LAYOUTS[axles]
    M, K, Bm = linear_matrices(layout(vehicle), u)
    Md, Kd, Bd = derived_matrices(n_tractor, n_trailer, params(vehicle), u)
    np.testing.assert_allclose(M, Md, rtol=RTOL, atol=RTOL * np.abs(Md).max())
    np.testing.assert_allclose(K, Kd, rtol=RTOL, atol=RTOL * np.abs(Kd).max())
    np.testing.assert_allclose(Bm, Bd, rtol=RTOL, atol=RTOL * np.abs(Bd).max())


@pytest.mark.parametrize('axles', [3, 5])
def test_state_space_matches_derivation(vehicle, axles):
    u = 60.0 / 3.6
    A, B = state_space(vehicle, u, axles)
    prm = five_axle_params(vehicle) if axles == 5 else three_axle_params(vehicle)
    Md, Kd, Bd = derived_matrices(3, 2, prm, u) if axles == 5 else derived_matrices(2, 1, prm, u)
    Ad = np.linalg.solve(Md, Kd)
    Bdd = np.linalg.solve(Md, Bd)
    np.testing.assert_allclose(A, Ad, rtol=1e-10, atol=1e-12 * np.abs(Ad).max())
    np.testing.assert_allclose(B, Bdd, rtol=1e-10, atol=1e-12 * np.abs(Bdd).max())


def test_layouts_place_axles_where_the_spec_says(vehicle):
    """The layouts feed the derivation the spec's geometry (this makes the comparison above a
    comparison of equations, not of two copies of the same wrong geometry)."""
    assert layout_params(AxleLayout.five_axle(vehicle)) == pytest.approx(five_axle_params(vehicle),
                                                                         rel=1e-15)
    assert layout_params(AxleLayout.three_axle(vehicle)) == pytest.approx(three_axle_params(vehicle),
                                                                          rel=1e-15)


def test_three_axle_lumping_reproduces_table_5_1():
    """Dunn 2003 Table 5.1 (3-axle, half GVW): b = 2.723, c = 2.539 (CG → kingpin), e = 3.760,
    C2 = 7.3339e5, C3 = 8.8144e5 (printed to the source's rounding).

    The tandem centre is 0.5·(4.126 + 5.452) = 4.789 m behind the steer axle, so b = 2.727 m; the
    source's 2.723 m (spec §1.1: "4.785 m, the midpoint") is 4 mm off the midpoint it claims, hence
    the 5 mm tolerance on b only."""
    p = load_vehicle('half_gvw')
    prm = three_axle_params(p)
    h, d, x_drive, f_trailer = prm[4], prm[5], prm[7], prm[8]
    assert -x_drive == pytest.approx(2.723, abs=5e-3)
    assert h == pytest.approx(2.539, abs=5e-4)
    assert f_trailer - d == pytest.approx(3.760, abs=5e-4)
    assert prm[10] == pytest.approx(7.3339e5, rel=2e-4)
    assert prm[11] == pytest.approx(8.8144e5, rel=2e-4)


def test_derivation_detects_a_perturbed_model(vehicle):
    """The comparison can fail: moving the kingpin 1 cm changes K beyond the tolerance."""
    u = 20.0
    M, K, _ = linear_matrices(AxleLayout.five_axle(vehicle), u)
    prm = list(five_axle_params(vehicle))
    prm[4] += 0.01
    Md, Kd, _ = derived_matrices(3, 2, tuple(prm), u)
    assert not np.allclose(K, Kd, rtol=1e-6, atol=0) or not np.allclose(M, Md, rtol=1e-6, atol=0)

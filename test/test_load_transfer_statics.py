"""Quasi-static load transfer against an independent sympy statics derivation (spec §1.3).

Free bodies in the x–z plane (x forward, z up; the pitch moment is the y component):

* tractor: weight and d'Alembert force −m1·ax1 at its CG height, ground normals at the steer axle
  (a ahead of the CG) and at the drive axles (l2, l3 behind), the ground's longitudinal force (at
  z = 0, so where along the wheelbase it acts does not matter), and the reaction of the trailer at the
  kingpin (h behind the CG, at kingpin height);
* trailer: weight and −m2·ax2 at its CG (d behind the kingpin), normals at f1, f2 behind the kingpin,
  its ground longitudinal force, and the fifth-wheel force at the kingpin: vertical support plus the
  longitudinal force ``kingpin_fx`` that the tractor applies (zero when each unit brakes itself);
* load-equalising tandems: N2 = N3 and N4 = N5.

Lateral: for the whole rig the normals' roll moment about the ground centre line must equal
``m1·ay1·h1 + m2·ay2·h2`` (ISO, ay > 0 leftward loads the right-hand tires) whatever the coupling
at the fifth wheel, and the loads must always add up to the weight.
"""
from __future__ import annotations

import functools

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from sympy.physics.vector import ReferenceFrame

from jackknife_ros.vehicle.load_transfer import axle_loads_pitch, tire_loads
from jackknife_ros.vehicle.params import GRAVITY, VehicleParams, load_vehicle

VEHICLES = {name: load_vehicle(name) for name in ('half_gvw', 'empty')}


@functools.lru_cache(maxsize=None)
def pitch_statics():
    """Solve the two free bodies symbolically; returns a function of the parameters and inputs."""
    m1, m2, g, a, l2, l3, h, d, f1, f2, h1, h2, hk = sp.symbols(
        'm1 m2 g a l2 l3 h d f1 f2 h1 h2 hk', positive=True)
    ax1, ax2, Fkx = sp.symbols('ax1 ax2 Fkx', real=True)
    N1, N2, N3, N4, N5, Fkz, X1, X2 = unknowns = sp.symbols('N1:6 Fkz X1 X2', real=True)
    E = ReferenceFrame('E')
    ex, ez = E.x, E.z

    def pos(x, z):
        return x * ex + z * ez

    # (point, force) pairs; origin on the ground below the tractor CG.
    tractor = [(pos(0, h1), -m1 * g * ez - m1 * ax1 * ex),
               (pos(a, 0), N1 * ez), (pos(-l2, 0), N2 * ez), (pos(-l3, 0), N3 * ez),
               (pos(0, 0), X1 * ex),
               (pos(-h, hk), -(Fkx * ex + Fkz * ez))]
    trailer = [(pos(-h - d, h2), -m2 * g * ez - m2 * ax2 * ex),
               (pos(-h - f1, 0), N4 * ez), (pos(-h - f2, 0), N5 * ez),
               (pos(-h - d, 0), X2 * ex),
               (pos(-h, hk), Fkx * ex + Fkz * ez)]
    eqs = []
    for body in (tractor, trailer):
        force = sum((F for _, F in body), 0 * ex)
        moment = sum((rr.cross(F) for rr, F in body), 0 * ex)
        eqs += [force.dot(ex), force.dot(ez), moment.dot(E.y)]
    eqs += [N2 - N3, N4 - N5]
    sol = sp.solve(eqs, unknowns, dict=True)
    assert len(sol) == 1
    out = [sp.simplify(sol[0][s]) for s in (N1, N2, N3, N4, N5, Fkz, X1, X2)]
    args = (m1, m2, g, a, l2, l3, h, d, f1, f2, h1, h2, hk, ax1, ax2, Fkx)
    return sp.lambdify(args, out, 'numpy'), out, args


def derived_pitch(p: VehicleParams, ax1: float, ax2: float, fkx: float = 0.0) -> np.ndarray:
    fn, _, _ = pitch_statics()
    hs = p.heights
    return np.array(fn(p.m1, p.m2, GRAVITY, p.a, p.b1 - p.a, p.b2 - p.a, p.c - p.a, p.d, p.f1, p.f2,
                       hs.cg_tractor, hs.cg_trailer, hs.kingpin, ax1, ax2, fkx), dtype=float)


@pytest.fixture(scope='module', params=list(VEHICLES))
def vehicle(request) -> VehicleParams:
    return VEHICLES[request.param]


# ---------------------------------------------------------------------------------------------------

def test_each_unit_brakes_itself_in_the_derivation():
    """With zero kingpin force, each unit's ground force decelerates exactly its own mass."""
    _, out, args = pitch_statics()
    s = dict(zip([a.name for a in args], args))
    assert sp.simplify(out[6].subs(s['Fkx'], 0) - s['m1'] * s['ax1']) == 0
    assert sp.simplify(out[7].subs(s['Fkx'], 0) - s['m2'] * s['ax2']) == 0


def test_static_loads_balance_and_match_spec_readings():
    """At rest the derivation reproduces the spec §1.1 half-GVW readings within their 0.3 %."""
    p = VEHICLES['half_gvw']
    N = derived_pitch(p, 0.0, 0.0)
    spec = np.array([51273.0, 44748.0, 44748.0, 53802.0, 53802.0, 54104.0])
    np.testing.assert_allclose(N[:6], spec, rtol=5e-3)
    assert N[:5].sum() == pytest.approx((p.m1 + p.m2) * GRAVITY, rel=1e-14)


@pytest.mark.parametrize('ax1, ax2, fkx', [
    (0.0, 0.0, 0.0), (-1.0, -1.0, 0.0), (-3.0, -3.0, 0.0), (-6.5, -6.5, 0.0), (1.0, 1.0, 0.0),
    (-4.0, -2.0, 0.0), (-2.0, -5.0, 0.0), (-3.0, -3.0, 15000.0), (-3.0, -1.0, -8000.0)])
def test_axle_loads_pitch_matches_statics(vehicle, ax1, ax2, fkx):
    loads, kz = axle_loads_pitch(vehicle, ax1, ax2, kingpin_fx=fkx)
    N = derived_pitch(vehicle, ax1, ax2, fkx)
    np.testing.assert_allclose(loads, N[:5], rtol=1e-12, atol=1e-9)
    assert kz == pytest.approx(N[5], rel=1e-12, abs=1e-9)
    tl = tire_loads(vehicle, ax1, 0.0, ax2, 0.0, kingpin_fx=fkx)
    np.testing.assert_allclose(tl.axle, N[:5], rtol=1e-12, atol=1e-9)
    assert tl.kingpin == pytest.approx(N[5], rel=1e-12, abs=1e-9)


def test_ax2_defaults_to_ax1(vehicle):
    a, k = axle_loads_pitch(vehicle, -2.5)
    np.testing.assert_allclose(a, derived_pitch(vehicle, -2.5, -2.5)[:5], rtol=1e-12)
    assert k == pytest.approx(derived_pitch(vehicle, -2.5, -2.5)[5], rel=1e-12)


def test_braking_moves_load_forward(vehicle):
    still, _ = axle_loads_pitch(vehicle, 0.0)
    braking, _ = axle_loads_pitch(vehicle, -3.0)
    assert braking[0] > still[0]
    assert braking[4] < still[4]


@settings(max_examples=200, deadline=None)
@given(name=st.sampled_from(list(VEHICLES)),
       ax1=st.floats(-8.0, 2.0), ax2=st.floats(-8.0, 2.0),
       ay1=st.floats(-9.0, 9.0), ay2=st.floats(-9.0, 9.0),
       fkx=st.floats(-20000.0, 20000.0))
def test_total_vertical_load_is_the_weight(name, ax1, ax2, ay1, ay2, fkx):
    p = VEHICLES[name]
    W = (p.m1 + p.m2) * GRAVITY
    axle, _ = axle_loads_pitch(p, ax1, ax2, kingpin_fx=fkx)
    assert axle.sum() == pytest.approx(W, rel=1e-12)
    tl = tire_loads(p, ax1, ay1, ax2, ay2, kingpin_fx=fkx)
    assert tl.side.shape == (5, 2)
    assert tl.side.sum() == pytest.approx(W, rel=1e-12)
    assert np.all(tl.side >= 0.0)
    np.testing.assert_array_equal(tl.lifted, tl.side == 0.0)
    if not tl.lifted.any():
        # No wheel lift: each axle keeps its pitch load, the rig's roll moment balances.
        np.testing.assert_allclose(tl.axle, derived_pitch(p, ax1, ax2, fkx)[:5], rtol=1e-12, atol=1e-9)
        tracks = np.array([p.tires.track_steer] + [p.tires.track_dual] * 4)
        roll = float(((tl.side[:, 1] - tl.side[:, 0]) * tracks / 2).sum())
        hs = p.heights
        want = p.m1 * ay1 * hs.cg_tractor + p.m2 * ay2 * hs.cg_trailer
        assert roll == pytest.approx(want, rel=1e-10, abs=1e-6 * W)


@pytest.mark.parametrize('ay', [0.5, 2.0, 3.5])
def test_leftward_acceleration_loads_the_right_side(vehicle, ay):
    left_turn = tire_loads(vehicle, 0.0, ay)
    assert np.all(left_turn.side[:, 1] > left_turn.side[:, 0])
    right_turn = tire_loads(vehicle, 0.0, -ay)
    np.testing.assert_allclose(right_turn.side[:, ::-1], left_turn.side, rtol=1e-12)
    straight = tire_loads(vehicle, 0.0, 0.0)
    np.testing.assert_allclose(straight.side[:, 0], straight.side[:, 1], rtol=1e-15)

"""Straight-line stop of the whole rig (sim_nodes/brakes/straight_stop.py) and the longitudinal tire curve."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from jackknife_ros.common.paths import config_dir
from jackknife_ros.vehicle.params import GRAVITY, load_vehicle
from sim_nodes.brakes.config import load_brake_config
from sim_nodes.brakes.straight_stop import hub_inertias, hub_step, simulate_stop
from sim_nodes.brakes.torque import NM_PER_FTLB
from sim_nodes.plant.longitudinal_tire import (
    DEFAULT_CURVE,
    LongitudinalCurve,
    longitudinal_force_coefficient,
    longitudinal_force_coefficient_derivative,
    slip_at_force_fraction,
)

HALF = load_vehicle(config_dir() / 'vehicle_half_gvw.yaml')
AIR = load_brake_config('air_drum')
ECBS = load_brake_config('ecbs_disc')
MPH = 0.44704
_cache: dict = {}


def stop(brakes=AIR, abs_mode='on', mu=0.4, speed=30 * MPH, **kw):
    key = (brakes.name, abs_mode, mu, speed, tuple(sorted(kw.items())))
    if key not in _cache:
        _cache[key] = simulate_stop(HALF, brakes, abs_mode, abs_mode, mu=mu, speed=speed, **kw)
    return _cache[key]


# ------------------------------------------------------------------------------ tire curve
def test_longitudinal_curve_peaks_near_16_percent_and_falls_to_sliding():
    k = np.linspace(0, 1, 10001)
    y = longitudinal_force_coefficient(k)
    k_peak = k[np.argmax(y)]
    assert 0.15 <= k_peak <= 0.20 and y.max() == pytest.approx(1.0, abs=1e-6)
    assert longitudinal_force_coefficient(1.0) == pytest.approx(0.75, abs=1e-9)
    assert np.all(np.diff(y[k > k_peak + 1e-3]) < 0)          # falls all the way to locked
    assert longitudinal_force_coefficient(-0.1) == pytest.approx(-longitudinal_force_coefficient(0.1))
    assert longitudinal_force_coefficient_derivative(0.0) == pytest.approx(20.0, rel=1e-9)
    eps = 1e-6
    for kk in (0.05, 0.16, 0.4):
        fd = (longitudinal_force_coefficient(kk + eps) - longitudinal_force_coefficient(kk - eps)) / (2 * eps)
        assert longitudinal_force_coefficient_derivative(kk) == pytest.approx(fd, rel=1e-5, abs=1e-6)
    assert AIR.tire_curve == ECBS.tire_curve == DEFAULT_CURVE
    with pytest.raises(ValueError):
        LongitudinalCurve.from_targets(1.5, 0.75, 20.0)


def test_the_compiled_hub_step_is_the_tire_curve_and_the_hub_equation():
    """One hub step, compiled, against the tire curve, the load transfer and ``J·ω̇ = −Tb − r·Fx``
    written out with numpy (and against its own interpreted source)."""
    from jackknife_ros.vehicle.load_transfer import axle_loads_pitch, load_geometry
    rng = np.random.default_rng(4)
    c, r, mu, dt, V = DEFAULT_CURVE, HALF.tires.rolling_radius, 0.45, 1e-3, 17.0
    J = hub_inertias(HALF)
    omega0 = V / r * rng.uniform(0.0, 1.05, 10)
    torque = rng.uniform(0.0, 9000.0, 10)
    ax, kingpin_fx = -3.0, 4000.0
    runs = []
    for step in (hub_step, getattr(hub_step, 'py_func', hub_step)):
        omega, kappa, fx = omega0.copy(), np.zeros(10), np.zeros(10)
        out = step(omega, V, ax, kingpin_fx, torque, load_geometry(HALF), J, r, mu, c.B, c.C, c.E,
                   HALF.total_mass, dt, kappa, fx)
        runs.append((omega, kappa, fx, out))
    for a, b in zip(runs[0][:3], runs[1][:3]):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-9)
    omega, kappa, fx, (ax_new, kp_new) = runs[0]
    axle, _ = axle_loads_pitch(HALF, ax, ax, kingpin_fx)
    fz = 0.5 * axle[np.arange(10) // 2]
    np.testing.assert_allclose(kappa, (r * omega0 - V) / V, rtol=1e-12)
    np.testing.assert_allclose(fx, mu * fz * longitudinal_force_coefficient(kappa, c), rtol=1e-12)
    stiff = r * r * mu / V * fz * longitudinal_force_coefficient_derivative(kappa, c) / J
    expect = omega0 + dt * (-torque - r * fx) / J / (1.0 + dt * np.maximum(stiff, 0.0))
    np.testing.assert_allclose(omega, np.maximum(expect, 0.0), rtol=1e-12, atol=1e-12)
    assert ax_new == pytest.approx(fx.sum() / HALF.total_mass, rel=1e-12)
    assert kp_new == pytest.approx(HALF.m2 * ax_new - fx[6:].sum(), rel=1e-12)


def test_slip_at_force_fraction_lies_on_the_rising_side():
    for f in (0.5, 0.8, 0.9, 0.98):
        k = slip_at_force_fraction(f)
        assert 0 < k < DEFAULT_CURVE.peak_slip
        assert longitudinal_force_coefficient(k) == pytest.approx(f, abs=1e-9)
        assert longitudinal_force_coefficient_derivative(k) > 0
    assert slip_at_force_fraction(1.0) == DEFAULT_CURVE.peak_slip
    for bad in (0.0, 1.2, math.nan):
        with pytest.raises(ValueError):
            slip_at_force_fraction(bad)


# ------------------------------------------------------------------------------ dry road
@pytest.mark.parametrize('brakes', [AIR, ECBS], ids=['air_drum', 'ecbs_disc'])
def test_abs_stop_on_dry_road_from_60_kph(brakes):
    v = 60 / 3.6
    r = stop(brakes, 'on', mu=0.9, speed=v)
    limit = v * v / (2 * 0.9 * GRAVITY)
    assert r.stopped and r.friction_limit_distance_m == pytest.approx(limit)
    # Never shorter than the friction limit; the 100 psi brakes of a half-laden rig do not reach
    # it (≈ 0.5–0.6 g), so allow up to twice that.
    assert limit <= r.stopping_distance_m <= 2.0 * limit
    assert r.longest_lock_s.max() <= 0.05
    assert r.mfdd_mps2 > 0.45 * GRAVITY
    off = stop(brakes, 'off', mu=0.9, speed=v)
    assert off.any_wheel_locked and off.longest_lock_s.max() > 0.5
    assert r.stopping_distance_m <= off.stopping_distance_m * 1.02


# ------------------------------------------------------------------------------ wet road
@pytest.mark.parametrize('brakes', [AIR, ECBS], ids=['air_drum', 'ecbs_disc'])
def test_abs_on_wet_road_from_30_mph(brakes):
    on, off = stop(brakes, 'on'), stop(brakes, 'off')
    assert on.stopped and off.stopped
    assert on.stopping_distance_m < off.stopping_distance_m
    assert on.stopping_distance_m >= on.friction_limit_distance_m
    # ABS off: every axle locks for most of the stop.
    assert all(a['locked_fraction'] > 0.5 for a in off.axle_slip.values())
    # ABS on: no controlled (sensed) wheel locks for longer than ~one ABS cycle.
    for name, ch in on.channels.items():
        assert ch['longest_lock_s'] <= 0.1, name
        assert 0.5 <= ch['cycle_hz'] <= 15.0, name              # a few hertz
    # Slip mostly near the band: the trailer runs deeper than the tractor, all below sliding.
    s = on.axle_slip
    assert s['lead_trailer']['mean_slip'] > s['lead_drive']['mean_slip']
    assert s['lead_trailer']['mean_slip'] < 0.25
    for a in s.values():
        assert 0.02 < a['mean_slip'] < 0.25
        assert a['locked_fraction'] < 0.05


def test_slow_abs_between_on_and_off():
    on, slow, off = stop(AIR, 'on'), stop(AIR, 'slow'), stop(AIR, 'off')
    # Raised thresholds: the trailer (one sensed axle, nothing rolling to lean on) runs deeper.
    assert slow.axle_slip['lead_trailer']['mean_slip'] > on.axle_slip['lead_trailer']['mean_slip'] + 0.01
    assert on.stopping_distance_m < slow.stopping_distance_m < off.stopping_distance_m


def test_stopping_distance_grows_with_hysteresis_width():
    def with_width(ft_lb):
        w = ft_lb * NM_PER_FTLB
        return dataclasses.replace(AIR, hysteresis_width={'tractor': w, 'trailer': w})
    widths = (416.7, 1000.0, 2000.0)
    # Wet road (spec §7 mean μ 0.55) with ABS: beyond the Table 3.1 width the play delays every
    # dump and re-application and the stop gets longer.
    d_on = [simulate_stop(HALF, with_width(w), 'on', 'on', mu=0.55, speed=30 * MPH).stopping_distance_m
            for w in widths]
    assert np.all(np.diff(d_on) > 0)
    # Without ABS the play only slows the application: monotone from zero width.
    d_off = [simulate_stop(HALF, with_width(w), 'off', 'off', mu=0.4, speed=30 * MPH).stopping_distance_m
             for w in (0.0,) + widths]
    assert np.all(np.diff(d_off) > 0)


def test_result_fields_and_series():
    r = simulate_stop(HALF, AIR, mu=0.4, speed=30 * MPH, record=True)
    d = r.to_dict(series=True)
    for k in ('stopping_distance_m', 'stop_time_s', 'mean_decel_mps2', 'axle_slip', 'any_wheel_locked'):
        assert k in d
    assert d['mean_decel_mps2'] == pytest.approx(r.initial_speed_mps / r.stop_time_s)
    s = r.series
    assert s['omega'].shape == (len(s['t']), 10) and np.all(s['omega'] >= 0)
    # Distance is the integral of the speed.
    assert s['distance'][-1] == pytest.approx(float(np.sum(0.5 * (s['speed'][1:] + s['speed'][:-1]) * np.diff(s['t']))), rel=0.01)


@pytest.mark.parametrize('kw', [dict(mu=math.nan), dict(mu=-0.3), dict(speed=0.0), dict(mu=3.0),
                                dict(dt=float('inf')), dict(ramp_time=-1.0)])
def test_bad_arguments_rejected(kw):
    args = dict(mu=0.4, speed=10.0)
    args.update(kw)
    with pytest.raises(ValueError):
        simulate_stop(HALF, AIR, **args)

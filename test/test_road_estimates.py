"""Online friction and mass estimates (issue #10): they move towards the truth where the evidence
allows, stay inside physical bounds, and without evidence keep the configured value with its prior σ
(never a confident wrong value)."""
from __future__ import annotations

import math
from functools import lru_cache

import pytest

from jackknife_ros.observer.brake_risk import BrakeRiskConfig
from jackknife_ros.observer.config import load_observer_config
from jackknife_ros.observer.ekf import HitchObserver
from jackknife_ros.observer.road_estimates import (
    FrictionEstimator,
    G,
    MassEstimator,
    RoadEstimateConfig,
)
from jackknife_ros.observer.sensor_frame import ABS_ACTIVE, ABS_READY
from jackknife_ros.vehicle.params import load_vehicle
from sim_nodes.scenarios import get_scenario, scenario_from_dict
from sim_nodes.simulation import simulate

DT = 0.01
ABS_SLIPS = (-0.08, -0.1, -0.1, -0.15, -0.15)


def brake_friction(est: FrictionEstimator, used: float, seconds: float, abs_state: float = ABS_ACTIVE,
                   slips: tuple = ABS_SLIPS, ramp: float = 0.0, t0: float = 0.0) -> float:
    """Feed ``seconds`` of straight braking at friction use ``used`` (rising at ``ramp`` g/s)."""
    t = t0
    for _ in range(round(seconds / DT)):
        t += DT
        u = used + ramp * (t - t0 - seconds)
        est.update(t, DT, -u * G, 0.0, slips, abs_state, abs_state, True, 15.0)
    return est.mu


def test_steady_abs_braking_bounds_the_friction_from_both_sides():
    c = RoadEstimateConfig()
    est = FrictionEstimator(c, 0.55)
    used = 0.25                               # a μ 0.3 road braked at 83 % of its peak
    mu = brake_friction(est, used, 1.0)
    assert est.at_limit
    assert c.lower_bound_margin * used <= mu <= used / c.abs_efficiency + 1e-12
    assert est.std <= 0.5 * (used / c.abs_efficiency - c.lower_bound_margin * used) + 1e-3
    assert abs(mu - 0.3) <= 2 * est.std       # the true μ inside the reported uncertainty


def test_friction_in_use_bounds_it_from_below_without_abs():
    est = FrictionEstimator(RoadEstimateConfig(), 0.3)
    t = 0.0
    for _ in range(100):                      # a hard, steady corner on a better road than assumed
        t += DT
        est.update(t, DT, -2.0, 4.0, (0.0,) * 5, ABS_READY, ABS_READY, True, 20.0)
    used = math.hypot(2.0, 4.0) / G
    assert est.mu == pytest.approx(1.05 * used)
    assert not est.at_limit


@pytest.mark.parametrize('case', ['decel_still_building', 'short_cycle', 'one_abs_only', 'slow'])
def test_no_upper_bound_without_steady_braking_at_the_limit(case):
    c = RoadEstimateConfig()
    est = FrictionEstimator(c, 0.55)
    std0 = est.std
    if case == 'decel_still_building':
        brake_friction(est, 0.25, 1.0, ramp=0.5)          # 4.9 m/s³: the ABS cycles on a rising decel
    elif case == 'short_cycle':
        brake_friction(est, 0.25, 0.8 * c.steady_time)
    elif case == 'one_abs_only':
        t = 0.0
        for _ in range(100):
            t += DT
            est.update(t, DT, -0.25 * G, 0.0, ABS_SLIPS, ABS_ACTIVE, ABS_READY, True, 15.0)
    else:
        t = 0.0
        for _ in range(100):
            t += DT
            est.update(t, DT, -0.25 * G, 0.0, ABS_SLIPS, ABS_ACTIVE, ABS_ACTIVE, True, 0.5 * c.min_speed)
    assert not est.at_limit
    assert est.mu == 0.55
    assert est.std >= std0 - 1e-12


def test_friction_stays_bounded_and_ignores_unusable_accelerations():
    c = RoadEstimateConfig()
    est = FrictionEstimator(c, 0.55)
    est.update(0.01, DT, math.nan, 1.0, ABS_SLIPS, ABS_ACTIVE, ABS_ACTIVE, True, 15.0)
    assert est.mu == 0.55
    est.update(0.02, DT, -30.0, 0.0, (0.0,) * 5, ABS_READY, ABS_READY, True, 15.0)   # a broken sensor
    assert est.mu == c.friction_max
    est = FrictionEstimator(c, 0.55)
    brake_friction(est, 0.03, 1.0)
    assert est.mu == c.friction_min


def feed_mass(est: MassEstimator, rig_mass: float, demand: float, seconds: float,
              slips: tuple = (0.0,) * 5, abs_state: float = ABS_READY, a_coast: float = -0.1) -> None:
    """Coast 1 s, then brake at ``demand``: the deceleration the plant's brakes give ``rig_mass``."""
    b = est.brakes
    t = 0.0
    for _ in range(100):
        t += DT
        est.update(t, DT, 0.0, a_coast, slips, abs_state, abs_state, 15.0)
    applied = t
    for _ in range(round(seconds / DT)):
        t += DT
        since = t - applied
        lag = [1.0 - math.exp(-max(0.0, since - b.valve_delay[g]) / b.chamber_time_constant) for g in (0, 1, 1, 2, 2)]
        force = sum(b.axle_torque_full[g] * max(0.0, demand * x - b.pushout_fraction) / (1 - b.pushout_fraction)
                    for g, x in zip((0, 1, 1, 2, 2), lag)) / est.radius
        est.update(t, DT, demand, a_coast - force / rig_mass, slips, abs_state, abs_state, 15.0)


def test_mass_converges_from_a_wrong_payload_with_an_honest_sigma():
    half, empty = load_vehicle('half_gvw'), load_vehicle('empty')
    c = RoadEstimateConfig()
    est = MassEstimator(c, BrakeRiskConfig(), empty)
    true_mass = half.m1 + half.m2
    feed_mass(est, true_mass, 0.3, 3.0)
    assert est.samples > 0
    assert est.mass == pytest.approx(true_mass, rel=0.05)
    assert est.trailer_mass == pytest.approx(half.m2, rel=0.1)
    assert est.std >= c.mass_model_std_fraction * est.mass - 1e-6     # the brakes are not known better


@pytest.mark.parametrize('case', ['slipping', 'abs_cycling', 'nan_accel'])
def test_mass_is_not_read_where_the_brake_force_may_not_reach_the_road(case):
    empty = load_vehicle('empty')
    est = MassEstimator(RoadEstimateConfig(), BrakeRiskConfig(), empty)
    m0, s0 = est.mass, est.std
    if case == 'slipping':
        feed_mass(est, 2 * m0, 0.3, 3.0, slips=(-0.01, -0.05, -0.05, -0.02, -0.02))
    elif case == 'abs_cycling':
        feed_mass(est, 2 * m0, 0.3, 3.0, abs_state=ABS_ACTIVE)
    else:
        feed_mass(est, 2 * m0, 0.3, 3.0, a_coast=math.nan)
    assert est.samples == 0 and est.mass == m0 and est.std == s0


@lru_cache(maxsize=None)
def observed(scenario: str, observer_vehicle: str | None = None, treadle_psi: float | None = None):
    """A named scenario (or, with ``treadle_psi``, a gentle stop of vehicle ``scenario``) observed
    with the observer assuming ``observer_vehicle``."""
    sc = get_scenario(scenario) if treadle_psi is None else gentle_stop(scenario, treadle_psi)
    r = simulate(sc)
    vehicle = load_vehicle(observer_vehicle) if observer_vehicle else r.vehicle
    obs = HitchObserver(vehicle, load_observer_config())
    out = [obs.step(f) for f in r.frames]
    return r, obs, out


def test_friction_converges_on_a_plant_run_braked_at_the_abs_limit():
    # Brake in the μ 0.30 curve, both ABS working, with the observer assuming μ 0.55.
    r, obs, out = observed('bit-half-mu030-abson-drum-full')
    true_mu = r.summary['mu']
    assert obs.config.friction == 0.55
    final = out[-1]
    assert abs(final.friction - true_mu) < abs(0.55 - true_mu) / 2
    assert abs(final.friction - true_mu) <= 2 * final.friction_std
    # Never below what the rig was using at any moment of the run.
    assert all(o.friction >= 0.9 * true_mu for o in out)


def gentle_stop(vehicle: str, treadle_psi: float):
    return scenario_from_dict({
        'name': f'gentle-stop-{vehicle}-{treadle_psi:g}', 'road': {'segments': [{'length': 600.0}], 'mu': 0.9},
        'speed_kph': 60.0, 'speed_mode': 'coast', 'vehicle': vehicle, 'duration': 6.0,
        'braking': {'treadle_psi': treadle_psi, 'ramp_s': 0.5, 'trigger': 'time', 'value': 1.0}})


def test_payload_moves_towards_the_plant_truth_on_a_gentle_stop():
    r, obs, out = observed('half_gvw', 'empty', 25.0)
    prior = load_vehicle('empty').m2
    final = out[-1]
    assert obs.mass_estimate.samples > 0
    assert abs(final.trailer_mass - r.vehicle.m2) < 0.5 * abs(prior - r.vehicle.m2)
    assert abs(final.trailer_mass - r.vehicle.m2) <= 2 * final.trailer_mass_std


def test_without_a_usable_stop_the_payload_keeps_its_prior_and_sigma():
    # The empty rig's gentle stop: no sample passes the conditions (chamber settled, no ABS cycle,
    # slips within mass_max_slip, above min_speed), so nothing is read; the assumed half-GVW
    # payload is reported with its prior σ, which covers the truth.
    r, obs, out = observed('empty', 'half_gvw', 25.0)
    final = out[-1]
    assert obs.mass_estimate.samples == 0
    assert final.trailer_mass == load_vehicle('half_gvw').m2
    assert abs(final.trailer_mass - r.vehicle.m2) <= 2 * final.trailer_mass_std


def test_a_hard_stop_whose_abs_cycles_at_once_keeps_the_prior_mass():
    r, obs, out = observed('stop60-half-abson', 'empty')
    assert obs.mass_estimate.samples == 0
    assert out[-1].trailer_mass == load_vehicle('empty').m2
    assert out[-1].trailer_mass_std == pytest.approx(0.3 * obs.mass_estimate.m0)

"""Physics of the simulated truck (issue #4, "What shows it is right").

Each test checks the plant against something it was not built from: the linear 5-axle model, the
slip-free kinematics, conservation laws, the friction limit, and the known ways a braked rig loses
control.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import with_and_without_numba

from jackknife_ros.vehicle.linear_model import kinematic_hitch_angle, steady_state_gains
from jackknife_ros.vehicle.params import load_vehicle
from sim_nodes.plant import dynamics as pd
from sim_nodes.plant.config import load_plant_config
from sim_nodes.plant.truck import TruckPlant
from sim_nodes.scenarios import get_scenario, scenario_from_dict
from sim_nodes.simulation import ScenarioRun, simulate
from sim_nodes.world.road import FrictionField, LanePath, Segment

G = 9.80665


def _open_loop(steer_deg: float, speed_kph: float, duration: float, mu: float = 0.9) -> dict:
    return {'name': f'test-step-{steer_deg}', 'vehicle': 'half_gvw',
            'road': {'segments': [{'length': 2000.0}], 'mu': mu, 'mu_variation': 0.0, 'lane_width': 500.0},
            'speed_kph': speed_kph, 'speed_mode': 'hold',
            'steering': {'mode': 'open_loop', 'kind': 'step', 'amplitude_deg': steer_deg, 'start': 0.5},
            'duration': duration}


def _steady(res, key: str, last_s: float = 1.0) -> float:
    n = int(last_s / (res.t[1] - res.t[0]))
    return float(np.mean(res.series[key][-n:]))


def test_small_steer_matches_the_linear_five_axle_model() -> None:
    """Brakes off, 0.5° road-wheel steer, μ 0.9, 60 km/h: the nonlinear multibody plant settles on
    the linear model's yaw-rate and hitch-angle gains (within a few percent: the plant's relaxation,
    load transfer, steer-axle trail-free geometry and speed-held drive torque are not in it)."""
    p = load_vehicle('half_gvw')
    res = simulate(scenario_from_dict(_open_loop(0.5, 60.0, 12.0)), record_frames=False)
    u = _steady(res, 'speed')
    delta = math.radians(0.5)
    gains = steady_state_gains(p, u)
    r_lin = gains.yaw_rate_gain * delta
    g_lin = gains.hitch_angle_gain * delta
    assert _steady(res, 'yaw_rate') == pytest.approx(r_lin, rel=0.05)
    assert _steady(res, 'hitch_angle') == pytest.approx(g_lin, rel=0.07)


def test_walking_speed_hitch_angle_is_the_kinematic_one() -> None:
    """At 5 km/h the articulation in a steady turn is the geometric (slip-free) hitch angle, even
    at 8° road-wheel steer where small-angle formulas are off. Within 6 %: the kinematic model
    lumps each tandem into one axle at its centre, while the plant's two axles per tandem scrub
    against each other (slip angles that do not vanish with speed), which moves the effective
    axle slightly — measured 17.9° against 18.9°."""
    p = load_vehicle('half_gvw')
    res = simulate(scenario_from_dict(_open_loop(8.0, 5.0, 60.0)), record_frames=False)
    expected = kinematic_hitch_angle(p, math.radians(8.0))
    assert math.degrees(expected) < -15.0   # a large articulation, not a small-angle check
    assert _steady(res, 'hitch_angle', 2.0) == pytest.approx(expected, rel=0.06)
    assert res.summary['outcome'] == 'stable'


def _kinetic_energy_and_momentum(plant: TruckPlant) -> tuple[float, np.ndarray]:
    p, y = plant.vehicle, plant.y
    u, v, r, q, g, psi = y[pd.IU], y[pd.IV], y[pd.IR], y[pd.IQ], y[pd.IGAM], y[pd.IPSI]
    w2 = r + q
    # Trailer CG velocity in tractor axes: kingpin h behind the tractor CG, trailer CG d behind it.
    v2 = np.array([u + w2 * p.d * math.sin(g), v - p.h * r - w2 * p.d * math.cos(g)])
    v1 = np.array([u, v])
    ke = 0.5 * (p.m1 * v1 @ v1 + p.J1 * r * r + p.m2 * v2 @ v2 + p.J2 * w2 * w2)
    ke += 0.5 * float(np.sum(plant.prm[pd.P_HUBJ:pd.P_HUBJ + 10] * plant.omega ** 2))
    rot = np.array([[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]])
    return ke, rot @ (p.m1 * v1 + p.m2 * v2)


def test_without_friction_energy_and_momentum_are_conserved() -> None:
    """μ = 0, no rolling resistance, no drag: a rig set spinning and articulating keeps its kinetic
    energy and linear momentum while the kingpin constraint exchanges them between the units —
    a check of the γ-dependent mass matrix and the constraint forces through large angles."""
    p = load_vehicle('half_gvw')
    cfg = replace(load_plant_config(), rolling_resistance=0.0, aero_drag_coeff=0.0)
    path = LanePath([Segment(500.0)])
    plant = TruckPlant(p, cfg, path, FrictionField(0.5, seed=0), 15.0)
    plant.mu[:] = 0.0
    plant.y[pd.IV], plant.y[pd.IR], plant.y[pd.IQ] = 0.5, 0.3, -0.6
    e0, m0 = _kinetic_energy_and_momentum(plant)
    zero = np.zeros(10)
    gammas = []
    for _ in range(3000):
        plant.step(0.0, zero, zero)
        gammas.append(plant.hitch_angle)
    e1, m1 = _kinetic_energy_and_momentum(plant)
    assert max(abs(g) for g in gammas) > math.radians(30.0)
    assert e1 == pytest.approx(e0, rel=1e-6)
    np.testing.assert_allclose(m1, m0, rtol=1e-6, atol=1e-6 * np.linalg.norm(m0))


def _locked(hubs: list[int], scenario: str = 'bit-half-mu055-abson-drum-full', lock_after: float = 1.0):
    """The unbraked Phase-I run with the given hubs locked by a large brake torque from
    ``lock_after`` s after the first steering input (no ABS, nothing else braked)."""
    sc = replace(get_scenario(scenario), braking=None, duration=10.0)
    run = ScenarioRun(sc, record_frames=False)
    torque = np.zeros(10)
    while (cmd := run.begin_period()) is not None:
        t_steer = run.driver.first_steer_time
        if t_steer is not None and cmd.t >= t_steer + lock_after:
            torque[hubs] = 40e3
        for _ in range(run.substeps):
            run.step(torque)
        run.end_period()
    return run.finish()


def test_locked_drive_axles_in_a_curve_jackknife_the_tractor() -> None:
    res = _locked([2, 3, 4, 5])
    assert res.summary['outcome'] == 'jackknife'
    assert res.summary['instability'] == 'tractor_jackknife'


def test_locked_trailer_axles_in_a_curve_swing_the_trailer() -> None:
    res = _locked([6, 7, 8, 9])
    assert res.summary['outcome'] in ('jackknife', 'near_jackknife')
    assert res.summary['instability'] == 'trailer_swing'


def test_locked_steer_axle_in_a_curve_ploughs_out() -> None:
    res = _locked([0, 1])
    assert res.summary['outcome'] == 'stable'
    assert res.summary['instability'] == 'plough_out'
    assert res.summary['lane_excursion']


@pytest.mark.parametrize('name', ['bit-half-mu055-abson-drum-full', 'bit-empty-mu055-abson-disc-full'])
def test_abs_on_both_units_keeps_the_rig_stable_in_the_curve(name: str) -> None:
    res = simulate(get_scenario(name), record_frames=False)
    assert res.summary['outcome'] == 'stable'
    assert res.summary['instability'] == 'none'
    assert res.summary['max_abs_hitch_deg'] < 8.0
    assert res.summary['end_reason'] == 'stopped'


@pytest.mark.parametrize('name', ['stop60-half-abson', 'stop60-empty-absoff'])
def test_straight_stop_respects_the_friction_limit(name: str) -> None:
    sc = get_scenario(name)
    res = simulate(sc, record_frames=False)
    d = res.summary['stopping_distance_m']
    v0 = res.series['speed'][int(round(res.events['brake_time'] / 0.01))]
    assert d is not None and d >= v0 ** 2 / (2 * sc.road.mu * (1 + 3 * sc.road.mu_variation) * G)
    assert d < 3.0 * v0 ** 2 / (2 * sc.road.mu * G)
    # Chamber pressure follows the air-brake model: none before the application, then it rises.
    k_b = int(round(res.events['brake_time'] / 0.01))
    cp = res.series['chamber_pressure']
    assert np.all(cp[:k_b] == 0.0)
    assert np.nanmax(cp[k_b:k_b + 100]) > 2.0e5


def test_same_scenario_and_seed_are_bit_identical() -> None:
    sc = replace(get_scenario('bit-half-mu030-absoff-drum-full'), duration=6.0)
    a = simulate(sc, seed=3)
    b = simulate(sc, seed=3)
    for k in a.series:
        assert np.array_equal(a.series[k], b.series[k], equal_nan=True), k
    assert [f.yaw_rate for f in a.frames] == [f.yaw_rate for f in b.frames]
    c = simulate(sc, seed=4)
    assert not np.array_equal(a.series['yaw_rate'], c.series['yaw_rate'])


def test_a_jackknife_run_ends_when_the_bodies_would_touch() -> None:
    """Drive and trailer axles locked at speed in the curve: the trailer swings round until it meets
    the cab, and the run ends there, at the articulation the body outline allows."""
    res = _locked([2, 3, 4, 5], scenario='bit-half-mu055-abson-drum-full', lock_after=0.5)
    ev = res.events
    assert 90.0 < ev['contact_angle_deg'] < 130.0
    assert ev['contact'] and res.summary['end_reason'] == 'contact'
    assert res.summary['max_abs_hitch_deg'] == pytest.approx(ev['contact_angle_deg'], abs=2.0)
    assert res.t[-1] < 9.0          # ended by the contact, not by the 10 s duration


_COMPARE = r'''
import json, sys
from dataclasses import replace
from sim_nodes.scenarios import get_scenario
from sim_nodes.simulation import simulate
r = simulate(replace(get_scenario('bit-half-mu055-absoff-drum-full'), duration=4.0), record_frames=False)
json.dump({k: r.series[k].tolist() for k in ('yaw_rate', 'hitch_angle', 'speed')}, sys.stdout)
'''


@pytest.mark.slow
def test_compiled_and_pure_python_plants_agree() -> None:
    """numba is optional: the plain-Python derivative must give the same run (to rounding)."""
    out = with_and_without_numba(_COMPARE)
    for k in out['0']:
        np.testing.assert_allclose(out['0'][k], out['1'][k], rtol=1e-7, atol=1e-9, err_msg=k)


@pytest.mark.slow
def test_abs_on_prevents_every_loss_of_control_in_the_whole_matrix() -> None:
    """All 16 brake-in-turn runs with both ABS controllers working: no jackknife, no trailer swing,
    no plough-out (spec §8: the source kept |γ| below 5°; here every run stays below 15°)."""
    from sim_nodes.scenarios import load_scenarios
    names = [n for n in load_scenarios() if n.startswith('bit-') and '-abson-' in n]
    assert len(names) == 16
    for name in names:
        s = simulate(get_scenario(name), record_frames=False).summary
        assert (s['outcome'], s['instability']) == ('stable', 'none'), name
        assert s['max_abs_hitch_deg'] < 15.0, name
        # Half treadle on snow-ice takes longer than the 20 s run to come to rest; it has slowed.
        assert s['final_speed_kph'] < 0.15 * s['entry_speed_kph'], name

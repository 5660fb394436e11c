"""The brake actuation's compiled per-step kernels give the numpy reference's results.

The reference (test/_brake_reference.py) is the per-step code as it was before the kernels; the
kernels (sim_nodes/brakes/torque.py ``torque_bank_step``, sim_nodes/brakes/pneumatics.py
``pneumatics_step``/``chamber_step``) run compiled with numba, or as the same Python functions
with JACKKNIFE_NO_NUMBA=1. Torque arithmetic is identical operation for operation (compared
exactly); the chamber's push-out crossing uses libm's exp/log where numpy has its own SIMD
versions, so pressures may differ in the last bit there (compared to 1e-13 relative), and whole
scenario runs agree to 1e-9 relative.
"""
from __future__ import annotations

import numpy as np
import pytest
from _brake_reference import (
    ReferenceActuation,
    ReferenceTorqueBank,
    reference_brake_system,
    reference_chamber_step,
)
from conftest import with_and_without_numba

from jackknife_ros.common.paths import config_dir
from jackknife_ros.vehicle.params import load_vehicle
from sim_nodes.brakes.config import load_brake_config
from sim_nodes.brakes.pneumatics import HUB_POSITION, ChamberBank, ValveCommand
from sim_nodes.brakes.straight_stop import simulate_stop
from sim_nodes.brakes.system import BrakeActuation, BrakeSystem
from sim_nodes.brakes.torque import PA_PER_PSI, BrakeTorqueBank

V = load_vehicle(config_dir() / 'vehicle_half_gvw.yaml')
R = V.tires.rolling_radius
CONFIGS = ['air_drum', 'ecbs_disc']
BUILD, HOLD, DUMP, FAULT = (int(m) for m in (ValveCommand.BUILD, ValveCommand.HOLD,
                                             ValveCommand.DUMP, ValveCommand.FAULT))


def pressure_sequence(rng: np.random.Generator, n: int, limits) -> np.ndarray:
    """(n, 10) chamber pressures that visit every region of the fit, hub by hub: 0, below and at
    push-out, the line, the quadratic, above the reservoir, slow ramps and jumps."""
    levels = np.array([0.0, 0.5 * limits.pushout, limits.pushout, 0.5 * (limits.pushout + limits.linear_limit),
                       limits.linear_limit, 0.5 * (limits.linear_limit + limits.reservoir),
                       limits.reservoir, 1.2 * limits.reservoir])
    p = np.empty((n, 10))
    for h in range(10):
        k = 0
        while k < n:
            m = int(rng.integers(5, 60))
            a, b = rng.choice(levels, 2) * rng.uniform(0.9, 1.1, 2)
            p[k:k + m, h] = np.linspace(a, b, m)[: n - k] if rng.random() < 0.6 else a
            k += m
    # Whole-bank releases (the all-below shortcut) every so often.
    p[rng.random(n) < 0.03] = 0.0
    return np.maximum(p, 0.0)


@pytest.mark.parametrize('name', CONFIGS)
def test_torque_bank_matches_reference_exactly(name):
    cfg = load_brake_config(name)
    rng = np.random.default_rng(11)
    new = BrakeTorqueBank(cfg.hub_coefficients(), cfg.hub_hysteresis(), cfg.limits, speed_scale=R)
    ref = ReferenceTorqueBank(new)
    n = 3000
    p = pressure_sequence(rng, n, cfg.limits)
    # Hub speeds across and beyond the fitted range, both signs.
    w = rng.uniform(-5.0, 70.0, (n, 10)) * rng.choice([-1.0, 1.0], (n, 10))
    for k in range(n):
        if k in (700, 2100):
            new.reset()
            ref.reset()
        a = ref.step(p[k], w[k]).copy()
        b = new.step(p[k], w[k])
        np.testing.assert_array_equal(b, a, err_msg=f'step {k}')
        np.testing.assert_array_equal(new.static_torque, ref.static_torque, err_msg=f'step {k}')
        np.testing.assert_array_equal(new.application_speed, ref.application_speed, err_msg=f'step {k}')
    assert (new.torque > 0).any() and (new.application_speed > cfg.limits.speed_min).any()


def test_non_finite_latch_speed_is_an_error_and_changes_nothing():
    cfg = load_brake_config('air_drum')
    new = BrakeTorqueBank(cfg.hub_coefficients(), cfg.hub_hysteresis(), cfg.limits, speed_scale=R)
    ref = ReferenceTorqueBank(new)
    hi = np.full(10, 60 * PA_PER_PSI)
    w = np.full(10, 20.0)
    for bank in (new, ref):
        for _ in range(5):
            bank.step(hi, w)
    # An applied hub (above push-out) does not read its speed: NaN there is fine.
    w_bad = w.copy()
    w_bad[3] = np.nan
    np.testing.assert_array_equal(new.step(hi, w_bad), ref.step(hi, w_bad))
    # A released hub takes its speed: NaN or inf there is an error, and no state changes.
    p = hi.copy()
    p[3] = 0.0
    for bad in (np.nan, np.inf):
        w_bad[3] = bad
        state = [x.copy() for x in (new.torque, new.static_torque, new.application_speed, new._coef)]
        for bank in (new, ref):
            with pytest.raises(ValueError, match='hub speed must be finite'):
                bank.step(p, w_bad)
        for before, after in zip(state, (new.torque, new.static_torque, new.application_speed, new._coef)):
            np.testing.assert_array_equal(before, after)
    with pytest.raises(ValueError, match=r'\(10,\)'):
        new.step(hi[:4], w[:4])
    # After the refused steps both continue identically.
    w[3] = 25.0
    np.testing.assert_array_equal(new.step(p, w), ref.step(p, w))


@pytest.mark.parametrize('name', CONFIGS)
def test_chamber_bank_matches_reference(name):
    cfg = load_brake_config(name)
    rng = np.random.default_rng(5)
    bank = ChamberBank([cfg.chambers[p] for p in HUB_POSITION], cfg.limits.pushout, 1e-3)
    args = (bank._a_fill, bank._a_rise, bank._a_fall, bank._tau_fill, bank._tau_rise, bank.pushout, bank.dt)
    pc_ref = np.zeros(10)
    lim = cfg.limits
    # Per hub: releases (to 0 or below push-out) alternating with applications, so that the
    # chamber often passes push-out inside a step; the odd hold-level jump in between.
    n = 6000
    targets = np.empty((n, 10))
    for h in range(10):
        k, applied = 0, False
        while k < n:
            m = int(rng.integers(20, 150) if applied else rng.integers(250, 600))
            level = (rng.uniform(lim.pushout * 1.01, 1.2 * lim.reservoir) if applied
                     else rng.choice([0.0, rng.uniform(0.0, lim.pushout)]))
            targets[k:k + m, h] = level
            k, applied = k + m, not applied
    crossings = 0
    for t in targets:
        crossings += int(np.sum((pc_ref <= bank.pushout) & (t > pc_ref)
                                & (pc_ref + bank._a_fill * (t - pc_ref) > bank.pushout)))
        pc_ref = reference_chamber_step(pc_ref, t, *args)
        got = bank.step(t)
        np.testing.assert_allclose(got, pc_ref, rtol=1e-13, atol=0)
    assert crossings > 50     # the exact push-out crossing was exercised
    with pytest.raises(ValueError, match='shape'):
        bank.step(np.zeros(3))


def _random_actuation_inputs(rng, n):
    demand = np.repeat(rng.uniform(-10, 130, n // 40 + 1), 40)[:n] * PA_PER_PSI
    demand[rng.random(n) < 0.01] = 0.0
    modes = np.repeat(rng.choice([BUILD, BUILD, HOLD, DUMP, FAULT], size=(n // 15 + 1, 6)), 15, axis=0)[:n]
    modes[: n // 4] = BUILD          # a stretch of plain building first
    omega = np.abs(np.cumsum(rng.normal(0.0, 0.3, (n, 10)), axis=0) + 30.0)
    return demand, modes.astype(np.int8), omega


@pytest.mark.parametrize('name', CONFIGS)
def test_actuation_matches_reference(name):
    cfg = load_brake_config(name)
    rng = np.random.default_rng(2)
    n = 4000
    demand, modes, omega = _random_actuation_inputs(rng, n)
    new = BrakeActuation(cfg, R, 1e-3)
    ref = ReferenceActuation(cfg, R, 1e-3)
    for k in range(n):
        if k == 2500:
            new.reset()
            ref.reset()
        m = None if k % 97 == 0 else modes[k]
        a = ref.step(float(demand[k]), m, omega[k]).copy()
        b = new.step(float(demand[k]), m, omega[k])
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=0, err_msg=f'step {k}')
        np.testing.assert_allclose(new.chamber_pressure, ref.chamber_pressure, rtol=1e-13, atol=0)
        np.testing.assert_array_equal(new.pneumatics.modulator_supply, ref.pneumatics.modulator_supply)
        assert new.pneumatics.control_pressure == ref.pneumatics.control_pressure
        np.testing.assert_array_equal(new.hub_mode, ref.hub_mode)
    assert new.torque.max() > 0
    with pytest.raises(ValueError, match='channel_modes'):
        new.step(1e5, np.zeros(10, dtype=np.int8), omega[0])


@pytest.mark.parametrize('name', CONFIGS)
def test_brake_system_abs_stop_matches_reference(name):
    cfg = load_brake_config(name)
    rec = simulate_stop(V, cfg, 'on', 'on', mu=0.3, speed=20.0, record=True).series
    omega, demand = rec['omega'], rec['demand']
    sensed = omega.copy()
    sensed[len(demand) // 2:, 2] = np.nan          # a sensor lost half-way: fault, safe state
    new = BrakeSystem(cfg, V, 'on', 'on', 1e-3)
    ref = reference_brake_system(cfg, V, 'on', 'on', 1e-3)
    modulating = 0
    for k in range(len(demand)):
        a = ref.step(float(demand[k]), sensed[k], omega[k]).copy()
        b = new.step(float(demand[k]), sensed[k], omega[k])
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=0, err_msg=f'step {k}')
        np.testing.assert_array_equal(new.modulator_mode, ref.modulator_mode)
        modulating += int((new.modulator_mode != BUILD).any())
    np.testing.assert_allclose(new.chamber_pressure, ref.chamber_pressure, rtol=1e-13, atol=0)
    assert modulating > 50
    assert [f.to_dict() for f in new.faults] == [f.to_dict() for f in ref.faults] != []


@pytest.mark.parametrize('scenario', ['bit-half-mu055-abson-drum-full', 'bit-empty-mu030-abson-disc-half',
                                      'bit-half-mu030-abson-drum-full', 'bit-half-mu055-absoff-drum-full'])
def test_scenario_runs_match_reference(scenario, monkeypatch):
    import sim_nodes.simulation as simulation
    from sim_nodes.scenarios import get_scenario
    sc = get_scenario(scenario)
    new = simulation.simulate(sc, record_frames=False)
    monkeypatch.setattr(simulation, 'BrakeSystem', reference_brake_system)
    ref = simulation.simulate(sc, record_frames=False)
    assert len(new.series['speed']) == len(ref.series['speed'])
    for key in ('chamber_pressure', 'brake_torque', 'hitch_angle', 'yaw_rate', 'speed', 'omega'):
        a, b = np.asarray(ref.series[key]), np.asarray(new.series[key])
        np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-12 * np.nanmax(np.abs(a)), err_msg=key)
    assert new.events['end_reason'] == ref.events['end_reason']
    assert np.nanmax(new.series['brake_torque']) > 0


_PATHS = r'''
import json, sys
import numpy as np
from jackknife_ros.common.jit import HAVE_NUMBA
from jackknife_ros.vehicle.params import load_vehicle
from jackknife_ros.common.paths import config_dir
from sim_nodes.brakes.config import load_brake_config
from sim_nodes.brakes.torque import torque_bank_step
from sim_nodes.brakes.straight_stop import simulate_stop
v = load_vehicle(config_dir() / 'vehicle_half_gvw.yaml')
out = {'numba': HAVE_NUMBA, 'compiled': hasattr(torque_bank_step, 'py_func')}
for name in ('air_drum', 'ecbs_disc'):
    s = simulate_stop(v, load_brake_config(name), 'on', 'on', mu=0.3, speed=15.0, record=True).series
    for k in ('chamber', 'torque', 'omega', 'mode'):
        out[name + k] = np.asarray(s[k], dtype=float).tolist()
json.dump(out, sys.stdout)
'''


@pytest.mark.slow
def test_compiled_and_pure_python_kernels_agree():
    """numba is optional: with JACKKNIFE_NO_NUMBA=1 the same kernels run as Python, same results."""
    out = with_and_without_numba(_PATHS)
    assert out['0']['compiled'] and not out['1']['compiled'] and not out['1']['numba']
    for k in out['0']:
        if k in ('numba', 'compiled'):
            continue
        np.testing.assert_allclose(out['1'][k], out['0'][k], rtol=1e-12, atol=0, err_msg=k)
    assert np.max(out['0']['air_drumtorque']) > 0

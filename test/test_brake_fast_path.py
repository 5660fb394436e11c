"""The brake system's idle skip (BrakeActuation.skip_idle) gives exactly the reference results."""
from __future__ import annotations

import numpy as np
import pytest

from jackknife_ros.common.paths import config_dir
from jackknife_ros.vehicle.params import load_vehicle
from sim_nodes.brakes.config import load_brake_config
from sim_nodes.brakes.straight_stop import simulate_stop
from sim_nodes.brakes.system import BrakeSystem
from sim_nodes.brakes.torque import PA_PER_PSI

V = load_vehicle(config_dir() / 'vehicle_half_gvw.yaml')


@pytest.mark.parametrize('name', ['air_drum', 'ecbs_disc'])
def test_idle_skip_is_exact(name):
    cfg = load_brake_config(name)
    rec = simulate_stop(V, cfg, 'on', 'on', mu=0.4, speed=13.4, record=True).series
    # 0.7 s coasting with a lost sensor first (faults must still be detected while idle), then
    # the recorded ABS stop.
    n_idle = 700
    omega = np.vstack([np.repeat(rec['omega'][:1], n_idle, axis=0), rec['omega']])
    demand = np.concatenate([np.zeros(n_idle), rec['demand']])
    sensed = omega.copy()
    sensed[300:, 3] = np.nan
    ref = BrakeSystem(cfg, V, 'on', 'on', 1e-3)
    ref.actuation.skip_idle = False
    fast = BrakeSystem(cfg, V, 'on', 'on', 1e-3)
    assert fast.actuation.skip_idle
    for k in range(len(demand)):
        a = ref.step(float(demand[k]), sensed[k], omega[k]).copy()
        b = fast.step(float(demand[k]), sensed[k], omega[k])
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(ref.chamber_pressure, fast.chamber_pressure)
        assert ref.control_pressure == fast.control_pressure
    np.testing.assert_array_equal(ref.modulator_mode, fast.modulator_mode)
    assert [f.to_dict() for f in ref.faults] == [f.to_dict() for f in fast.faults]
    assert [(f.spn, f.fmi) for f in fast.faults] == [(792, 5)]
    # After reset the skip applies again, and a first application still latches the speed.
    fast.reset()
    w = np.full(10, 30.0)
    for _ in range(50):
        fast.step(0.0, w, w)
    for _ in range(400):
        fast.step(100 * PA_PER_PSI, w, w)
    np.testing.assert_allclose(fast.actuation.torque_bank.application_speed,
                               np.clip(30.0 * V.tires.rolling_radius, cfg.limits.speed_min,
                                       cfg.limits.speed_max))
    assert np.all(fast.torque > 0)

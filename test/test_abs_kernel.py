"""The compiled ABS ECU (sim_nodes.brakes.abs_kernel) is the plain-Python AbsController tick by
tick: commands, reference speed and deceleration, slips, wheel decelerations, channel states and
fault records equal to the last bit, on wheels that lock and recover under the ECU's own
commands, with lost, erratic and jumping sensors, for both ECUs, both brake kinds and every mode."""
from __future__ import annotations

import math

import numpy as np
import pytest

from jackknife_ros.common.paths import config_dir
from jackknife_ros.vehicle.params import load_vehicle
from sim_nodes.brakes.abs_controller import BUILD, DUMP, HOLD, AbsController
from sim_nodes.brakes.abs_kernel import CompiledAbsController
from sim_nodes.brakes.config import load_brake_config

R = load_vehicle(config_dir() / 'vehicle_half_gvw.yaml').tires.rolling_radius


def assert_same_state(fast: CompiledAbsController, ref: AbsController, tick: int) -> None:
    where = f'tick {tick}'
    np.testing.assert_array_equal(fast.commands, ref.commands, err_msg=where)
    np.testing.assert_array_equal(fast.abs_active, ref.abs_active, err_msg=where)
    np.testing.assert_array_equal(fast.slip, ref.slip, err_msg=where)
    np.testing.assert_array_equal(fast.wheel_decel, ref.wheel_decel, err_msg=where)
    np.testing.assert_array_equal(fast.channel_failed, ref.channel_failed, err_msg=where)
    np.testing.assert_array_equal(fast.dump_counts, ref.dump_counts, err_msg=where)
    # repr of plain floats: equal to the last bit, NaN equal to NaN (the Python ECU's estimate is
    # sometimes a numpy float, the compiled one's a float).
    assert repr((float(fast.reference_speed), float(fast.reference_decel), fast.ticks)) == \
        repr((float(ref.reference_speed), float(ref.reference_decel), ref.ticks)), where
    assert repr([f.to_dict() for f in fast.faults]) == repr([f.to_dict() for f in ref.faults]), where
    assert [f.spn for f in fast.active_faults] == [f.spn for f in ref.active_faults], where


def wheels_under_commands(n_ticks: int, n: int, seed: int, faults: bool):
    """Surface speeds (m/s) of ``n`` braked wheels on a decelerating vehicle, each wheel's slip
    growing under BUILD, holding under HOLD and recovering under DUMP of its channel (the
    reference ECU's commands, sent back in), with sensor noise; ``faults``: a lost signal, an
    infinite and an implausible reading and a jump on some wheels at some ticks."""
    rng = np.random.default_rng(seed)
    slip = np.zeros(n)
    growth = rng.uniform(0.01, 0.05, n)
    v = 22.0
    commands = np.full(n, BUILD)
    for k in range(n_ticks):
        v = max(v - 0.04 + 0.01 * math.sin(0.05 * k), 0.0)
        slip = np.clip(np.where(commands == BUILD, slip + growth, np.where(commands == HOLD, slip, slip - 0.08)),
                       0.0, 1.0)
        speeds = v * (1 - slip) + rng.normal(0.0, 0.01, n)
        if faults:
            if 40 <= k < 44 and n > 1:
                speeds[1] = math.nan
            if k == 70:
                speeds[0] = math.inf
            if k == 90:
                speeds[-1] = 300.0
            if k == 120:
                speeds[-1] *= 0.2
        commands = yield speeds / R


@pytest.mark.parametrize('brakes', ['air_drum', 'ecbs_disc'])
@pytest.mark.parametrize('ecu', ['abs_tractor', 'abs_trailer'])
@pytest.mark.parametrize('mode', ['on', 'slow', 'off'])
@pytest.mark.parametrize('faults', [False, True])
def test_compiled_ecu_is_the_python_ecu_tick_by_tick(brakes, ecu, mode, faults):
    params = getattr(load_brake_config(brakes), ecu)
    ref, fast = AbsController(params, R, mode), CompiledAbsController(params, R, mode)
    n = ref.n_sensed
    T = params.control_period
    source = wheels_under_commands(400, n, seed=len(brakes) + n, faults=faults)
    speeds = next(source)
    dumped = 0
    for k in range(400):
        # Called every 1 ms step as the brake system does; the ECUs compute only on their ticks.
        for sub in range(10):
            t = k * T + sub * T / 10
            assert fast.due(t) == ref.due(t)
            ref.update(t, speeds)
            fast.update(t, speeds)
        assert_same_state(fast, ref, k)
        dumped += int(np.sum(ref.commands == DUMP))
        try:
            speeds = source.send(ref.commands.astype(int))
        except StopIteration:
            break
    if mode != 'off':
        assert dumped > 0                  # the wheels did lock and the ECU did modulate
    if faults and mode != 'off':
        assert ref.faults and ref.channel_failed.any()
    fast.reset()
    ref.reset()
    assert_same_state(fast, ref, -1)


def test_a_late_call_resumes_on_the_next_period_as_the_python_ecu():
    params = load_brake_config('air_drum').abs_trailer
    ref, fast = AbsController(params, R), CompiledAbsController(params, R)
    speeds = np.full(ref.n_sensed, 15.0 / R)
    for t in (0.0, 0.0037, 0.031, 0.0405, 0.05, 0.9):
        ref.update(t, speeds)
        fast.update(t, speeds)
        assert_same_state(fast, ref, int(t * 1e4))
        assert fast.due(t + 0.01) == ref.due(t + 0.01)


def test_compiled_ecu_refuses_what_the_python_ecu_refuses():
    params = load_brake_config('air_drum').abs_tractor
    with pytest.raises(ValueError, match='ABS mode'):
        CompiledAbsController(params, R, 'sometimes')
    with pytest.raises(ValueError, match='rolling radius'):
        CompiledAbsController(params, 0.0)

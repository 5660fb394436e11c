"""Pneumatics (spec §5): treadle lag, transport delays, chamber dynamics, modulator modes."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim_nodes.brakes.config import load_brake_config
from sim_nodes.brakes.pneumatics import (
    HUB_POSITION,
    ChamberBank,
    ChamberParams,
    DelayLine,
    TreadleValve,
    ValveCommand,
    first_order_factor,
)
from sim_nodes.brakes.system import BrakeActuation
from sim_nodes.brakes.torque import PA_PER_PSI

DT = 1e-3
PSI = PA_PER_PSI
AIR = load_brake_config('air_drum')
ECBS = load_brake_config('ecbs_disc')
BUILD, HOLD, DUMP, FAULT = (ValveCommand.BUILD, ValveCommand.HOLD, ValveCommand.DUMP,
                            ValveCommand.FAULT)


def chamber_step_solution(t: np.ndarray, p_cmd: float, ppo: float, c: ChamberParams) -> np.ndarray:
    """Continuous response from 0 to a step p_cmd: τ_filling up to push-out, τ_rising after."""
    t1 = c.tau_filling * math.log(p_cmd / (p_cmd - ppo))
    fill = p_cmd * -np.expm1(-t / c.tau_filling)
    rise = p_cmd - (p_cmd - ppo) * np.exp(-(t - t1) / c.tau_rising)
    return np.where(t <= t1, fill, rise)


@pytest.mark.parametrize('position', ['steer', 'drive', 'trailer'])
def test_chamber_step_response_matches_first_order(position):
    c = AIR.chambers[position]
    ppo = AIR.limits.pushout
    bank = ChamberBank([c], ppo, DT)
    n = 1500
    p_cmd = 100 * PSI
    got = np.array([bank.step(np.array([p_cmd]))[0] for _ in range(n)])
    t = DT * np.arange(1, n + 1)
    np.testing.assert_allclose(got, chamber_step_solution(t, p_cmd, ppo, c), rtol=1e-10, atol=1e-6)
    # Release: τ_falling all the way down.
    p_top = got[-1]
    down = np.array([bank.step(np.array([0.0]))[0] for _ in range(n)])
    np.testing.assert_allclose(down, p_top * np.exp(-t / c.tau_falling), rtol=1e-10, atol=1e-6)


def test_chamber_time_constants_from_table_3_2():
    # Time to 63.2 % of the gap above push-out is τ_rising (plus the filling time), spec Table 3.2.
    expected = {'steer': (0.030, 0.214, 0.146), 'drive': (0.053, 0.264, 0.155),
                'trailer': (0.053, 0.212, 0.200)}
    for pos, taus in expected.items():
        c = AIR.chambers[pos]
        assert (c.tau_filling, c.tau_rising, c.tau_falling) == taus


def test_treadle_first_order_rise_and_fall():
    tv = TreadleValve(AIR.treadle_tau_rising, AIR.treadle_tau_falling, DT)
    n = 800
    t = DT * np.arange(1, n + 1)
    up = np.array([tv.step(100 * PSI) for _ in range(n)])
    np.testing.assert_allclose(up, 100 * PSI * -np.expm1(-t / 0.110), rtol=1e-10)
    top = up[-1]
    down = np.array([tv.step(0.0) for _ in range(n)])
    np.testing.assert_allclose(down, top * np.exp(-t / 0.060), rtol=1e-10, atol=1e-9)


def run_actuation(config, reference, n, modes=None):
    act = BrakeActuation(config, rolling_radius=0.51, dt=DT)
    omega = np.full(10, 20.0)
    rec = {'control': [], 'supply': [], 'chamber': [], 'torque': []}
    for k in range(n):
        ref = reference(k * DT)
        rec['control'].append(act.pneumatics.control_pressure)   # at the start of step k
        m = None if modes is None else modes(k * DT)
        act.step(ref, m, omega)
        rec['supply'].append(act.pneumatics.modulator_supply.copy())
        rec['chamber'].append(act.chamber_pressure.copy())
        rec['torque'].append(act.torque.copy())
    return act, {k: np.array(v) for k, v in rec.items()}


def test_transport_delays_exact_to_the_step():
    n = 900
    act, rec = run_actuation(AIR, lambda t: 100 * PSI, n)
    assert act.pneumatics.delay_steps == {'steer': 20, 'drive': 60, 'trailer': 300}
    control = rec['control']
    for hubs, d in ((slice(0, 2), 20), (slice(2, 6), 60), (slice(6, 10), 300)):
        sup = rec['supply'][:, hubs]
        # Step k's modulator supply is the control pressure of step k - d, exactly.
        np.testing.assert_array_equal(sup[d:, 0], control[:n - d])
        assert np.all(sup[:d] == 0.0)
        # The chamber starts to fill only once the delayed control pressure is non-zero.
        first = np.argmax(rec['chamber'][:, hubs][:, 0] > 0)
        assert first == d + 1


def test_ecbs_tractor_has_no_lag_or_delay_trailer_stays_pneumatic():
    n = 900
    p = 80 * PSI
    act, rec = run_actuation(ECBS, lambda t: p, n)
    assert act.pneumatics.delay_steps == {'steer': 0, 'drive': 0, 'trailer': 300}
    # Tractor modulators see the driver's reference itself from the first step.
    assert np.all(rec['supply'][:, 0:6] == p)
    t = DT * np.arange(1, n + 1)
    for hub in (0, 2):
        pos = HUB_POSITION[hub]
        np.testing.assert_allclose(rec['chamber'][:, hub],
                                   chamber_step_solution(t, p, ECBS.limits.pushout, ECBS.chambers[pos]),
                                   rtol=1e-10, atol=1e-6)
    # Trailer: treadle lag, then 300 ms.
    np.testing.assert_array_equal(rec['supply'][300:, 6], rec['control'][:n - 300])
    assert rec['supply'][299, 6] == 0.0


def test_reference_saturated_at_reservoir():
    act, rec = run_actuation(ECBS, lambda t: 200 * PSI, 3000)
    assert rec['chamber'].max() <= 110 * PSI
    assert rec['chamber'][-1, 0] == pytest.approx(110 * PSI, rel=1e-4)


def test_hold_keeps_pressure_and_dump_exhausts():
    p = 90 * PSI

    def modes(t):
        m = np.full(6, BUILD)
        if 0.5 <= t < 0.8:
            m[0] = HOLD
        elif 0.8 <= t < 1.1:
            m[0] = DUMP
        if t >= 0.5:
            m[1] = FAULT
        return m

    act, rec = run_actuation(ECBS, lambda t: p, 1100, modes)
    pc = rec['chamber']
    held = pc[500:800, 0]
    assert np.all(held == pc[499, 0])
    tau = ECBS.chambers['steer'].tau_falling
    k = np.arange(1, 301)
    np.testing.assert_allclose(pc[800:1100, 0], held[-1] * np.exp(-k * DT / tau), rtol=1e-10)
    # FAULT exhausts exactly like DUMP.
    np.testing.assert_allclose(pc[500:, 1], pc[499, 1] * np.exp(-np.arange(1, 601) * DT / tau), rtol=1e-10)
    # Hubs on other channels are unaffected.
    _, free = run_actuation(ECBS, lambda t: p, 1100)
    np.testing.assert_array_equal(pc[:, 2:], free['chamber'][:, 2:])


def test_hold_follows_a_falling_demand_down():
    def ref(t):
        return 90 * PSI if t < 0.6 else 30 * PSI

    def modes(t):
        m = np.full(6, BUILD)
        m[0] = HOLD if t >= 0.4 else BUILD
        return m

    act, rec = run_actuation(ECBS, ref, 3000, modes)
    pc = rec['chamber'][:, 0]
    assert np.all(np.diff(pc[400:]) <= 0)            # never rises while held
    assert pc[-1] == pytest.approx(30 * PSI, rel=1e-6)  # but does not stay above the demand


def test_modulator_never_raises_pressure_above_demand():
    rng = np.random.default_rng(7)
    refs = rng.uniform(0, 110, 200).repeat(25) * PSI
    mode_seq = rng.choice([BUILD, HOLD, DUMP], size=(500, 6)).repeat(10, axis=0)
    act = BrakeActuation(AIR, 0.51, DT)
    omega = np.full(10, 15.0)
    for k in range(len(refs)):
        before = act.chamber_pressure.copy()
        act.step(refs[k], mode_seq[k], omega)
        after = act.chamber_pressure
        supply = act.pneumatics.modulator_supply
        rose = after > before
        assert np.all(after[rose] <= supply[rose] + 1e-9)
        hub_modes = mode_seq[k][[0, 1, 2, 3, 2, 3, 4, 5, 4, 5]]
        assert not np.any(rose & (hub_modes != BUILD))


def test_first_order_factor_and_delay_line():
    assert first_order_factor(1e-3, 0.0) == 1.0
    assert first_order_factor(1e-3, 0.1) == pytest.approx(1 - math.exp(-0.01))
    with pytest.raises(ValueError):
        first_order_factor(1e-3, -1.0)
    d = DelayLine([0.0, 0.0024, 0.003], 1e-3)
    assert d.delay_steps == (0, 2, 3)
    for v in range(1, 6):
        d.push(float(v))
    assert d.read() == [5.0, 3.0, 2.0]
    with pytest.raises(ValueError):
        DelayLine([-0.1], 1e-3)
    with pytest.raises(ValueError):
        ChamberParams(0.0, 0.2, 0.1)


def test_non_finite_inputs_are_errors():
    act = BrakeActuation(AIR, 0.51, DT)
    with pytest.raises(ValueError, match='treadle'):
        act.step(float('nan'), None, np.zeros(10))
    act.step(50 * PSI, None, np.full(10, 10.0))
    with pytest.raises(ValueError, match='hub speed'):
        act.step(50 * PSI, None, np.full(10, np.nan))

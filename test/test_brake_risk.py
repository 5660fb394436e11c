"""The warning's brake-risk prediction (issue #10): brake demand and ABS states from the bus predict
which axle locks and what the rig then does, so the CAUTION comes while the slip is still building."""
from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest

from jackknife_ros.observer.brake_risk import BrakeRiskConfig, axle_torque, lock_time
from jackknife_ros.observer.config import load_observer_config
from jackknife_ros.observer.ekf import HitchObserver
from jackknife_ros.observer.sensor_frame import ABS_ACTIVE, ABS_FAILED, ABS_READY
from jackknife_ros.observer.warning import WarningLevel
from sim_nodes.scenarios import get_scenario
from sim_nodes.simulation import simulate

DEG = math.pi / 180.0


def test_lock_time_follows_the_chamber_lag():
    c = BrakeRiskConfig()
    torque_full, capacity = 38.0e3, 12.5e3
    delay = c.valve_delay[1]              # a drive axle's
    need = c.pushout_fraction + (1 - c.pushout_fraction) * capacity / torque_full
    # Below the lock pressure, never; above it, the chamber's first-order rise after the valve delay.
    assert lock_time(0.9 * need, 0.0, torque_full, capacity, c, delay) == math.inf
    t = lock_time(0.9, 0.0, torque_full, capacity, c, delay)
    assert t == pytest.approx(delay - c.chamber_time_constant * math.log(1 - need / 0.9))
    assert axle_torque(0.9 * (1 - math.exp(-(t - delay) / c.chamber_time_constant)), torque_full, c) == \
        pytest.approx(capacity, rel=1e-9)
    # Later in the application, less time to go; never negative.
    assert lock_time(0.9, 0.1, torque_full, capacity, c, delay) == pytest.approx(t - 0.1)
    assert lock_time(0.9, 5.0, torque_full, capacity, c, delay) == 0.0
    # A more slippery road locks at a lower pressure, sooner.
    assert lock_time(0.9, 0.0, torque_full, 0.5 * capacity, c, delay) < t


@lru_cache(maxsize=None)
def run(name: str):
    r = simulate(get_scenario(name))
    g, q = r.series['hitch_angle'], r.series['hitch_rate']
    out = (np.abs(g) > 8 * DEG) | (np.abs(q) > 8 * DEG)
    exit_t = float(r.t[np.argmax(out)]) if out.any() else None
    return r.frames, r.vehicle, r.summary, exit_t


def first_caution(frames, vehicle, cfg=None):
    obs = HitchObserver(vehicle, cfg or load_observer_config())
    for f in frames:
        o = obs.step(f)
        if o.warning >= WarningLevel.CAUTION:
            return o
    return None


def test_the_brake_risk_is_set_for_the_brakes_fitted():
    """The shipped torques and delays are the air-drum rig's (full treadle at 40 mph, two brakes per
    axle); an ECBS tractor with disc brakes has twice the steer torque and no tractor delay, and
    the harnesses give each scenario's observer its own brakes."""
    from sim_nodes.brakes.config import brake_risk_settings, load_brake_config, observer_config_for_brakes
    shipped = load_observer_config()
    drum = brake_risk_settings(load_brake_config('air_drum'))
    np.testing.assert_allclose(drum['axle_torque_full'], shipped.brake_risk.axle_torque_full, rtol=3e-3)
    assert drum['valve_delay'] == shipped.brake_risk.valve_delay
    assert drum['pushout_fraction'] == pytest.approx(shipped.brake_risk.pushout_fraction, rel=1e-2)
    disc = observer_config_for_brakes(shipped, 'ecbs_disc')
    steer, drive, trailer = disc.brake_risk.axle_torque_full
    assert steer / drum['axle_torque_full'][0] > 1.8 and drive == steer and trailer == drum['axle_torque_full'][2]
    assert disc.brake_risk.valve_delay == (0.0, 0.0, drum['valve_delay'][2])
    assert replace(disc, brake_risk=shipped.brake_risk) == shipped          # nothing else changes


@pytest.mark.parametrize('name', ['bit-half-mu055-tractoroff-drum-full', 'bit-empty-mu055-absoff-drum-half'])
def test_failed_abs_braking_in_the_curve_is_warned_as_the_brakes_apply(name):
    frames, vehicle, summary, exit_t = run(name)
    # a run that loses control: it leaves the box and ends near-jackknife or jackknife
    assert summary['outcome'] in ('jackknife', 'near_jackknife') and exit_t is not None
    brake = summary['brake_time_s']
    o = first_caution(frames, vehicle)
    assert o is not None and o.cause == 'tractor_jackknife'
    assert o.t - brake <= 0.3                   # while the drive slip is still building
    assert exit_t - o.t >= 0.35
    assert 0.0 < o.time_to_limit <= 1.5
    # Without the prediction the same observer warns only once the articulation moves.
    cfg = load_observer_config()
    late = first_caution(frames, vehicle, replace(cfg, brake_risk=replace(cfg.brake_risk, enabled=False)))
    assert late is not None and late.t > o.t + 0.1


def test_no_risk_without_the_brake_status_or_with_working_abs():
    frames, vehicle, summary, exit_t = run('bit-half-mu055-tractoroff-drum-full')
    # The same run with the bus not saying how the ABS is: no prediction (the old timing).
    blind = [replace(f, tractor_abs=math.nan, trailer_abs=math.nan) for f in frames]
    with_status = first_caution(frames, vehicle)
    without = first_caution(blind, vehicle)
    assert without.t > with_status.t + 0.1
    # ABS working on both units: nothing is predicted to lock (the run is stable anyway).
    frames, vehicle, summary, exit_t = run('bit-half-mu055-abson-drum-full')
    assert summary['outcome'] == 'stable' and exit_t is None
    assert all(f.tractor_abs in (ABS_READY, ABS_ACTIVE) for f in frames if math.isfinite(f.tractor_abs))
    obs = HitchObserver(vehicle, load_observer_config())
    for f in frames:
        o = obs.step(f)
        assert o.warning == WarningLevel.OK and not math.isfinite(obs.brake_risk.time_to_limit)


def test_light_braking_with_failed_abs_locks_nothing():
    """The demand that cannot overpower the tires predicts no lock: a failed ABS alone is no alarm."""
    frames, vehicle, summary, exit_t = run('bit-half-mu055-tractoroff-drum-full')
    brake = summary['brake_time_s']
    # The same application at a sixth of the pressure (the pedal ramping to 0.15 over 0.3 s).
    light = [replace(f, brake_demand=f.brake_demand * 0.15 / 0.91) if math.isfinite(f.brake_demand) else f
             for f in frames if f.t < brake + 0.25]
    obs = HitchObserver(vehicle, load_observer_config())
    for f in light:
        o = obs.step(f)
        assert f.tractor_abs != ABS_FAILED or obs.brake_risk.locking == ()
        assert o.warning == WarningLevel.OK


def test_the_warning_message_carries_the_cause():
    from jackknife_ros import ros_messages as rm
    frames, vehicle, summary, exit_t = run('bit-half-mu055-tractoroff-drum-full')
    o = first_caution(frames, vehicle)
    rep = rm.parse_warning(rm.warning_message(o))
    assert rep.values['cause'] == 'tractor_jackknife'
    assert float(rep.values['time_to_limit_s']) == pytest.approx(o.time_to_limit, rel=1e-5)


def test_a_working_abs_is_not_predicted_to_lock_its_axles():
    """Braking in the μ 0.30 curve with both ABS working: the slips fall fast as the ABS first cycles,
    which the slip trend would extrapolate to lock. With the bus saying the ABS works the prediction
    holds those slips, and the run (inside the box all through the application) raises no CAUTION
    (extrapolated, they raised one 0.36 s after the application)."""
    frames, vehicle, summary, exit_t = run('bit-empty-mu030-abson-drum-full')
    brake = summary['brake_time_s']
    window = [f for f in frames if f.t < brake + 1.5]
    assert all(f.tractor_abs in (ABS_READY, ABS_ACTIVE) for f in window if math.isfinite(f.tractor_abs))
    assert first_caution(window, vehicle) is None

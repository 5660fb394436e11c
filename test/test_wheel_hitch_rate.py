"""The hitch rate from wheel speeds (trailer minus steer-axle yaw rate) and the gyro bias learnt
while rolling: what they measure, when they are withheld, and what they do to the estimate."""
from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest

from jackknife_ros.evaluation import scoring as ev
from jackknife_ros.observer.config import load_observer_config
from jackknife_ros.observer.ekf import HitchObserver
from jackknife_ros.observer.sensor_frame import ABS_ACTIVE, ABS_READY
from jackknife_ros.vehicle.params import load_vehicle
from jackknife_ros.evaluation.scoring import scale_trailer_payload
from jackknife_ros.studies.tasks import build_scenario
from sim_nodes.simulation import simulate

_OFF = dict(wheel_hitch_rate_std=0.0, gyro_bias_rolling_time_constant=0.0)


def _truth(name: str) -> ev.TruthRun:
    p = load_vehicle('half_gvw')
    return ev.simulate_truth(ev.scenario_library(p)[name], p)


@lru_cache(maxsize=None)
def _sine_truth() -> ev.TruthRun:
    return _truth('sine_2deg_60kph')


def _conditioned(frames, cfg=None):
    """Run the observer over ``frames``; the conditioned inputs of every step."""
    obs = HitchObserver(load_vehicle('half_gvw'), cfg or load_observer_config())
    seen = []
    step = obs.inputs.process

    def spy(*a, **k):
        inp = step(*a, **k)
        seen.append(inp)
        return inp

    obs.inputs.process = spy
    for f in frames:
        obs.step(f)
    return obs, seen


def test_wheel_hitch_rate_follows_the_true_hitch_rate():
    tr = _sine_truth()
    frames = ev.make_frames(tr, ev.SensorNoise(seed=3))
    _, inps = _conditioned(frames)
    z = np.array([i.wheel_hitch_rate for i in inps])
    q = np.interp([f.t for f in frames], tr.t, tr.q)
    used = np.isfinite(z)
    assert used.mean() > 0.9
    assert np.max(np.abs(q)) > 0.05                       # the run swings the trailer
    assert np.sqrt(np.mean((z[used] - q[used]) ** 2)) < 0.03


@pytest.mark.parametrize('what', ['brake demand', 'trailer ABS active', 'tractor ABS active', 'hub lost'])
def test_wheel_hitch_rate_is_withheld_unless_both_wheel_pairs_roll_freely(what):
    frames = ev.make_frames(_sine_truth(), ev.SensorNoise(seed=3))
    for f in frames[200:]:
        f.brake_stamp = f.t
        f.brake_demand = 0.0
        f.tractor_abs = f.trailer_abs = ABS_READY
        if what == 'brake demand':
            f.brake_demand = 0.1
        elif what == 'trailer ABS active':
            f.trailer_abs = ABS_ACTIVE
        elif what == 'tractor ABS active':
            f.tractor_abs = ABS_ACTIVE
        else:
            f.wheel_speed = f.wheel_speed.copy()
            f.wheel_speed[7] = math.nan
    _, inps = _conditioned(frames)
    assert np.isfinite([i.wheel_hitch_rate for i in inps[100:200]]).all()
    assert not np.isfinite([i.wheel_hitch_rate for i in inps[210:]]).any()


def test_gyro_bias_is_learnt_while_rolling_and_not_with_it_off():
    p = load_vehicle('half_gvw')
    # Four time constants of the learner on a curve (the turn's transient averages out).
    tr = ev.simulate_truth(ev.SyntheticScenario('long_curve', 40.0, 70 / 3.6, steer=ev.curve_steer(p, scale=1.15)), p)
    frames = ev.make_frames(tr, ev.SensorNoise(yaw_rate_bias=0.01, seed=5))
    obs, _ = _conditioned(frames)
    assert obs.inputs.gyro_bias == pytest.approx(0.01, abs=0.002)
    off, _ = _conditioned(frames, replace(load_observer_config(), gyro_bias_rolling_time_constant=0.0))
    assert off.inputs.gyro_bias == 0.0


@lru_cache(maxsize=None)
def _abrupt_dlc(payload: float):
    """The plant's double lane change in the curve driven abruptly (0.45 s preview: the source's
    "abrupt" change, out of the box and back), the trailer ``payload`` × the mass the observer
    assumes and the gyro 0.5 °/s off: frames and the true hitch angle. The first 10 s: the lane
    change and the swing back; this short-preview driver's correction later grows into a jackknife."""
    sc = build_scenario('dlc-curve', [('driver.preview_time', 0.45), ('sensors.yaw_rate.bias', math.radians(0.5)),
                                      ('duration', 10.0)])
    truth = scale_trailer_payload(load_vehicle(sc.vehicle), payload)
    res = simulate(sc, seed=11, vehicle=truth)
    return res.frames, res.t, res.series['hitch_angle']


def _rms_hitch_error_deg(payload: float, cfg) -> float:
    frames, t, gamma = _abrupt_dlc(payload)
    obs = HitchObserver(load_vehicle('half_gvw'), cfg)
    est = np.array([obs.step(f).hitch_angle for f in frames])
    true = np.interp([f.t for f in frames], t, gamma)
    return math.degrees(float(np.sqrt(np.mean((est - true) ** 2))))


@pytest.mark.parametrize('payload, ratio_max, rms_max', [(1.25, 0.75, 1.5), (0.75, 0.6, 0.3)])
def test_wheel_hitch_rate_tracks_an_abrupt_manoeuvre_the_model_alone_gets_wrong(payload, ratio_max, rms_max):
    # Measured (seed 11): 1.08° against 1.90° without (heavier trailer), 0.16° against 0.51°
    # (lighter); over seeds 11–14 the ratio was 0.57–0.90 and 0.32–0.70.
    frames, t, gamma = _abrupt_dlc(payload)
    assert np.max(np.abs(gamma)) > math.radians(8.0)       # it leaves the box (and recovers)
    cfg = load_observer_config()
    with_wheels = _rms_hitch_error_deg(payload, cfg)
    without = _rms_hitch_error_deg(payload, replace(cfg, **_OFF))
    assert with_wheels < ratio_max * without
    assert with_wheels < rms_max


@lru_cache(maxsize=None)
def _straight_then_curve() -> ev.TruthRun:
    p = load_vehicle('half_gvw')
    scn = ev.SyntheticScenario('straight_then_curve', 75.0, 70 / 3.6,
                               steer=ev.curve_steer(p, scale=1.15, t0=60.0, t1=61.0))
    return ev.simulate_truth(scn, p)


def _right_tires_larger(frames, factor: float):
    """R1 and R4 read ``factor`` × their true speed (larger tires on the right, e.g. less worn)."""
    out = []
    for f in frames:
        g = replace(f, wheel_speed=f.wheel_speed.copy())
        g.wheel_speed[[1, 7]] *= factor
        out.append(g)
    return out


def test_a_tire_radius_mismatch_is_learnt_on_the_straight_and_kept_out_of_the_hitch_angle():
    tr = _straight_then_curve()
    frames = _right_tires_larger(ev.make_frames(tr, ev.SensorNoise(seed=4)), 1.004)
    t = np.array([f.t for f in frames])
    true = np.interp(t, tr.t, tr.gamma)
    curve = t >= 62.0
    errors = {}
    for name, cfg in (('learnt', load_observer_config()),
                      ('not learnt', replace(load_observer_config(), radius_ratio_time_constant=0.0))):
        obs = HitchObserver(load_vehicle('half_gvw'), cfg)
        est = np.array([obs.step(f).hitch_angle for f in frames])
        errors[name] = math.degrees(float(np.sqrt(np.mean((est[curve] - true[curve]) ** 2))))
        if name == 'learnt':
            # (rR − rL) / (rR + rL) = 0.002 on the steer axle and the trailer's sensed axle.
            assert obs.inputs.radius_ratio[0] == pytest.approx(0.002, abs=0.0004)
            assert obs.inputs.radius_ratio[1] == pytest.approx(0.002, abs=0.0004)
            assert obs.inputs.radius_ratio[2] == 0.0                  # axle 5 has no sensors
        else:
            assert obs.inputs.radius_ratio == [0.0, 0.0, 0.0]
    assert errors['learnt'] < 0.5 * errors['not learnt']

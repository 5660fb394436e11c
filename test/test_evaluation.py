"""Offline evaluation (jackknife_ros.evaluation.scoring): the scoring rules, the JSON block for
``jackknife sim``, the synthetic truth and sensor-frame generator, and one plant run end to end."""
from __future__ import annotations

import json
import math
from functools import lru_cache

import numpy as np
import pytest
from _library_truth import half_gvw as p
from _library_truth import library_truth as truth

from jackknife_ros.evaluation import scoring as ev
from jackknife_ros.observer.config import load_observer_config
from jackknife_ros.vehicle.params import check_static_balance

DEG = math.pi / 180.0


@lru_cache(maxsize=None)
def evaluated(name: str) -> dict:
    tr = truth(name)
    return ev.observer_block(ev.make_frames(tr), tr.t, tr.gamma, tr.q, p(), load_observer_config(),
                             truth_speed=tr.u)


# ==================================================================================================
# scoring rules on prescribed level sequences
# ==================================================================================================
def _score(levels, exit_t, stable=False):
    t = np.arange(len(levels)) * 0.1
    z = np.zeros(len(levels))
    return ev._metrics(t, z, z, np.array(levels), z, z, exit_t, stable, 10 * DEG)


def test_alert_episodes():
    t = np.arange(8) * 0.1
    eps = ev.alert_episodes(t, np.array([0, 1, 1, 0, 2, 2, 1, 0]))
    assert [(round(e['start'], 3), round(e['end'], 3), e['max_level']) for e in eps] == \
        [(0.1, 0.2, 1), (0.4, 0.6, 2)]
    assert ev.alert_episodes(t, np.zeros(8)) == []
    assert len(ev.alert_episodes(t, np.ones(8))) == 1


def test_lead_time_counts_the_episode_active_at_exit():
    # A released caution at 0.1–0.2 s is a false alarm, not early detection; the episode from 0.5 s
    # is active at the exit (0.8 s): lead 0.3 s.
    m = _score([0, 1, 1, 0, 0, 1, 1, 2, 2, 2], exit_t=0.8)
    assert m['lead_time_s'] == pytest.approx(0.3) and m['alert_start_t'] == pytest.approx(0.5)
    assert m['first_caution_t'] == pytest.approx(0.1) and m['first_warning_t'] == pytest.approx(0.7)
    assert m['false_alarm_count'] == 1 and m['false_alarm_times'] == [pytest.approx(0.1)]
    # Alert only after the exit: negative lead (late).
    m = _score([0, 0, 0, 0, 0, 0, 0, 2, 2, 2], exit_t=0.4)
    assert m['lead_time_s'] == pytest.approx(-0.3) and not m['false_alarm']
    # No alert at all on a run that leaves the box: no lead time, no false alarm.
    m = _score([0] * 10, exit_t=0.4)
    assert m['lead_time_s'] is None and not m['false_alarm']
    # Stable run: every episode is a false alarm.
    m = _score([0, 1, 0, 0, 2, 0, 0, 0, 0, 0], exit_t=None, stable=True)
    assert m['false_alarm_count'] == 2 and m['lead_time_s'] is None


def test_alarm_is_false_unless_the_truth_leaves_the_box_while_it_lasts():
    # A run that leaves the box at 0.3–0.4 s and recovers: a CAUTION over 0.2–0.3 s (predicting the
    # exit) and a WARNING over 0.4–0.5 s are borne out; a CAUTION at 0.8 s, after the recovery, is false.
    t = np.arange(10) * 0.1
    z = np.zeros(10)
    outside = np.array([0, 0, 0, 1, 1, 0, 0, 0, 0, 0], dtype=bool)
    levels = np.array([0, 0, 1, 1, 2, 2, 0, 0, 1, 0])
    m = ev._metrics(t, z, z, levels, z, z, 0.3, False, 10 * DEG, outside)
    assert [e['borne_out'] for e in m['alarm_episodes']] == [True, False]
    assert m['false_alarm'] and m['false_alarm_times'] == [pytest.approx(0.8)]
    assert m['lead_time_s'] == pytest.approx(0.1)
    # The same alarms on a run that never leaves the box are both false.
    m = ev._metrics(t, z, z, levels, z, z, None, True, 10 * DEG, np.zeros(10, dtype=bool))
    assert m['false_alarm_count'] == 2 and not any(e['borne_out'] for e in m['alarm_episodes'])


def test_error_metrics_small_angle_split():
    t = np.arange(4) * 0.1
    true_g = np.array([0.0, 5, 15, 20]) * DEG
    est_g = true_g + np.array([1.0, -1, 3, 3]) * DEG
    z = np.zeros(4)
    m = ev._metrics(t, est_g, z, np.zeros(4, int), true_g, z, None, True, 10 * DEG)
    assert m['hitch_angle_rms_error_small_deg'] == pytest.approx(1.0)
    assert m['hitch_angle_max_error_deg'] == pytest.approx(3.0)
    assert m['hitch_angle_rms_error_deg'] == pytest.approx(math.sqrt((1 + 1 + 9 + 9) / 4))


def test_box_exit_respects_the_arming_speed():
    t = np.arange(5.0)
    g = np.array([0, 9, 0, 9, 9]) * DEG
    z = np.zeros(5)
    assert ev.box_exit_time(t, g, z, 8 * DEG, 8 * DEG) == 1.0
    assert ev.box_exit_time(t, g, z, 8 * DEG, 8 * DEG, np.array([20, 2, 20, 20, 20.0]), 5.0) == 3.0
    assert ev.box_exit_time(t, z, z, 8 * DEG, 8 * DEG) is None


def test_bad_truth_is_a_clear_error():
    tr = truth('step_1deg_60kph')
    fr = ev.make_frames(tr)[:50]
    with pytest.raises(ValueError, match='strictly increasing'):
        ev.evaluate_observer(fr, tr.t[::-1], tr.gamma, tr.q, p(), load_observer_config())
    with pytest.raises(ValueError, match='shape'):
        ev.evaluate_observer(fr, tr.t, tr.gamma[:-1], tr.q, p(), load_observer_config())
    with pytest.raises(ValueError, match='at least 2'):
        ev.evaluate_observer(fr, [0.0], [0.0], [0.0], p(), load_observer_config())


# ==================================================================================================
# whole runs
# ==================================================================================================
def test_observer_block_is_strict_json_with_every_number():
    b = evaluated('locked_drive_jackknife_mu055')
    text = json.dumps(b, allow_nan=False)
    assert json.loads(text) == b
    assert set(b['estimators']) == {'ekf', 'kinematic', 'linear_kf'}
    for m in b['estimators'].values():
        for k in ('hitch_angle_rms_error_deg', 'hitch_angle_max_error_deg', 'hitch_angle_rms_error_small_deg',
                  'hitch_angle_max_error_small_deg', 'first_caution_t', 'first_warning_t', 'lead_time_s',
                  'false_alarm', 'false_alarm_count'):
            assert k in m
    assert b['observer_vehicle'] == 'half_gvw' and b['observer_config'].endswith('observer.yaml')


def test_jackknife_run_scores():
    tr = truth('locked_drive_jackknife_mu055')
    b = evaluated('locked_drive_jackknife_mu055')
    out = (np.abs(tr.gamma) > 8 * DEG) | (np.abs(tr.q) > 8 * DEG)
    assert b['true_box_exit_t'] == pytest.approx(tr.t[np.argmax(out)], abs=0.011)
    assert not b['stable']
    ekf = b['estimators']['ekf']
    # Divergence path only (no brake status on a synthetic run): 0.13 s with the 0.25 s threshold;
    # RMS 0.11° (0.05° before the locked axles slid in the model, which makes this truth faster).
    assert ekf['lead_time_s'] > 0.1 and ekf['hitch_angle_rms_error_small_deg'] < 0.15
    assert not ekf['false_alarm']
    # Both baselines alert only after the exit on this run; the EKF beats them on both counts.
    for k in ('kinematic', 'linear_kf'):
        assert b['estimators'][k]['lead_time_s'] < 0
    assert b['ekf_beats_baselines'] == {'hitch_angle_rms_error': True, 'lead_time': True}


def test_stable_run_scores():
    b = evaluated('brake_in_turn_abs_mu055')
    assert b['true_box_exit_t'] is None and b['stable']
    ekf = b['estimators']['ekf']
    assert not ekf['false_alarm'] and ekf['first_caution_t'] is None and ekf['lead_time_s'] is None
    assert ekf['hitch_angle_rms_error_deg'] < 0.1


def test_wrong_friction_is_passed_to_the_observer():
    tr = truth('brake_in_turn_abs_mu055')
    fr = ev.make_frames(tr)
    right = ev.evaluate_observer(fr, tr.t, tr.gamma, tr.q, p(), load_observer_config(), estimators=('ekf',))
    wrong = ev.evaluate_observer(fr, tr.t, tr.gamma, tr.q, p(), load_observer_config(), estimators=('ekf',),
                                 friction=0.3)
    assert (wrong['estimators']['ekf']['hitch_angle_rms_error_deg']
            > 3 * right['estimators']['ekf']['hitch_angle_rms_error_deg'])


# ==================================================================================================
# synthetic truth and frames
# ==================================================================================================
def test_make_frames_noise_and_faults():
    tr = truth('steady_curve_70kph')
    noise = ev.SensorNoise(yaw_rate_std=0.01, dropout_prob=0.1, nan_prob=0.1, stale_prob=0.1, seed=4)
    fr = ev.make_frames(tr, noise)
    assert len(fr) == 1001 and fr[1].t - fr[0].t == pytest.approx(0.01)
    r = np.array([f.yaw_rate for f in fr])
    true_r = np.interp([f.t for f in fr], tr.t, tr.r)
    e = (r - true_r)[np.isfinite(r)]
    assert 0.008 < np.std(e) < 0.012
    # 10 Hz low-pass: successive 100 Hz samples are strongly correlated.
    assert np.corrcoef(e[:-1], e[1:])[0, 1] > 0.5
    assert 0.1 < np.mean(~np.isfinite(r)) < 0.35            # dropouts + nan/inf
    stale = np.mean([f.imu_stamp < f.t - 0.1 for f in fr])
    assert 0.05 < stale < 0.15
    # Wheel speeds only on the ABS-sensed hubs (tractor 4s/4m, trailer 2s/2m).
    ws = fr[500].wheel_speed
    assert np.isfinite(ws[[0, 1, 2, 3, 6, 7]]).all() and np.isnan(ws[[4, 5, 8, 9]]).all()


def test_scale_trailer_payload_keeps_balance():
    q = ev.scale_trailer_payload(p(), 0.7)
    assert q.m2 == pytest.approx(0.7 * p().m2) and q.J2 == pytest.approx(0.7 * p().J2)
    assert q.d == pytest.approx(p().d)
    check_static_balance(q)


# ==================================================================================================
# the plant, end to end (the plant is someone else's: only the plumbing is asserted here)
# ==================================================================================================
def test_plant_run_through_observer_block():
    from sim_nodes import simulation as sim
    from sim_nodes.scenarios import get_scenario
    res = sim.simulate(get_scenario('step-1deg'), 0)
    b = ev.observer_block(res.frames, res.t, res.series['hitch_angle'], res.series['hitch_rate'], res.vehicle,
                          truth_speed=res.series['speed'])
    json.dumps(b, allow_nan=False)
    assert b['frames'] == len(res.frames) and set(b['estimators']) == {'ekf', 'kinematic', 'linear_kf'}
    assert b['estimators']['ekf']['estimate_available_fraction'] > 0.99

"""``jackknife evaluate``: plant, synthetic and bag runs, user errors as one-line errors."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import run_json

from jackknife_ros.cli import main


def test_synthetic_run(capsys):
    rc, out = run_json(capsys, ['evaluate', '--synthetic', 'locked_drive_jackknife_mu055'])
    assert rc == 0
    assert out['run']['source'] == 'synthetic' and not out['run']['designed_stable']
    ekf = out['observer']['estimators']['ekf']
    # Divergence path only (a synthetic run has no brake status): 0.13 s with the 0.25 s threshold.
    assert ekf['lead_time_s'] > 0.1 and not ekf['false_alarm']
    assert out['observer']['true_box_exit_t'] == pytest.approx(3.44, abs=0.02)   # the locked drive axles slide


def test_wrong_assumptions_change_the_result(capsys):
    base = run_json(capsys, ['evaluate', '--synthetic', 'brake_in_turn_abs_mu055'])[1]
    wrong_mu = run_json(capsys, ['evaluate', '--synthetic', 'brake_in_turn_abs_mu055', '--mu', '0.3'])[1]
    wrong_load = run_json(capsys, ['evaluate', '--synthetic', 'brake_in_turn_abs_mu055',
                                    '--vehicle-model', 'empty'])[1]
    e0 = base['observer']['estimators']['ekf']['hitch_angle_rms_error_deg']
    assert wrong_mu['observer']['observer_friction'] == 0.3
    assert wrong_load['observer']['observer_vehicle'] == 'empty'
    assert wrong_mu['observer']['estimators']['ekf']['hitch_angle_rms_error_deg'] > 3 * e0
    assert wrong_load['observer']['estimators']['ekf']['hitch_angle_rms_error_deg'] > 3 * e0


def test_plant_scenario(capsys):
    rc, out = run_json(capsys, ['evaluate', '--scenario', 'step-1deg', '--seed', '1'])
    assert rc == 0
    assert out['run']['source'] == 'plant' and out['run']['seed'] == 1
    assert 'outcome' in out['run']['plant_summary']
    assert set(out['observer']['estimators']) == {'ekf', 'kinematic', 'linear_kf'}


def test_bag_run(tmp_path, capsys):
    from jackknife_ros.bag.sensor_bag import TruthTrack, write_sensor_bag
    from jackknife_ros.evaluation import scoring as ev
    from jackknife_ros.vehicle.params import load_vehicle
    p = load_vehicle('half_gvw')
    tr = ev.simulate_truth(ev.scenario_library(p)['locked_drive_jackknife_mu055'], p)
    frames = ev.make_frames(tr, ev.SensorNoise(seed=3))
    k = slice(None, None, 10)
    bag = write_sensor_bag(tmp_path / 'run.mcap', frames, TruthTrack(tr.t[k], tr.gamma[k], tr.q[k]))
    rc, out = run_json(capsys, ['evaluate', '--bag', str(bag)])
    assert rc == 0 and out['run']['source'] == 'bag'
    direct = run_json(capsys, ['evaluate', '--synthetic', 'locked_drive_jackknife_mu055', '--seed', '3'])[1]
    a, b = out['observer']['estimators']['ekf'], direct['observer']['estimators']['ekf']
    # Same frames (same noise seed) through a bag: the same answer (truth resampled at 100 Hz, so
    # errors agree closely).
    assert a['first_caution_t'] == pytest.approx(b['first_caution_t'], abs=0.011)
    assert a['hitch_angle_rms_error_small_deg'] == pytest.approx(b['hitch_angle_rms_error_small_deg'], abs=0.02)
    # Without a truth track: a clear error.
    nobag = write_sensor_bag(tmp_path / 'notruth.mcap', frames[:100])
    rc, out = run_json(capsys, ['evaluate', '--bag', str(nobag)])
    assert rc == 2 and 'truth' in out['error']


@pytest.mark.parametrize('argv, words', [
    (['evaluate', '--scenario', 'no-such-run'], 'no scenario'),
    (['evaluate', '--synthetic', 'nope'], 'no synthetic run'),
    (['evaluate', '--synthetic', 'step_1deg_60kph', '--vehicle-model', '/nonexistent.yaml'], 'nonexistent'),
    (['evaluate', '--synthetic', 'step_1deg_60kph', '--mu', '-1'], '--mu'),
    (['evaluate', '--synthetic', 'step_1deg_60kph', '--config', '/nonexistent.yaml'], 'no such file'),
    (['evaluate', '--bag', '/nonexistent.mcap'], 'nonexistent'),
])
def test_user_errors(capsys, argv, words):
    rc, out = run_json(capsys, argv)
    assert rc == 2 and words in out['error']


def test_text_output(capsys):
    assert main(['evaluate', '--synthetic', 'step_1deg_60kph']) == 0
    text = capsys.readouterr().out
    assert 'lead_time_s' in text and 'hitch_angle_rms_error_deg' in text
    assert np.isfinite(float(next(ln for ln in text.splitlines() if 'true_max_abs' in ln).split(':')[1]))

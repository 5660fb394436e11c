"""The detection study: the Monte-Carlo split and draws, the statistics (false alarms with their
Wilson interval, actionable margin, threshold choice on training runs), and one small study end to
end (points of no return included)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from jackknife_ros.studies import detection as det
from jackknife_ros.studies import detection_report as rep
from jackknife_ros.studies import detection_stats as st
from jackknife_ros.studies.detection_config import DetectionStudyConfig
from jackknife_ros.studies.tables import read_csv
from jackknife_ros.studies.tasks import StudyError, build_scenario

BASES = ['bit-half-mu055-absoff-drum-full', 'bit-empty-mu030-abson-disc-half']


# --------------------------------------------------------------------------------------------------
# Configuration, split and draws
# --------------------------------------------------------------------------------------------------
def test_bad_configuration_is_a_clear_error():
    with pytest.raises(ValueError, match='test_runs'):
        DetectionStudyConfig(test_runs=-1)
    with pytest.raises(ValueError, match='threshold'):
        DetectionStudyConfig(thresholds=(1.0, -2.0))
    with pytest.raises(ValueError, match='preview_time'):
        DetectionStudyConfig(preview_time=(1.0, 0.5))
    with pytest.raises(ValueError, match='manoeuvre_share'):
        DetectionStudyConfig(manoeuvre_share=1.5)
    with pytest.raises(StudyError, match='base scenario'):
        det.make_tasks(cfg=DetectionStudyConfig(train_runs=1, test_runs=0), only='step-1deg')


def test_splits_are_disjoint_seeded_and_independent_of_their_sizes():
    cfg5, cfg3 = DetectionStudyConfig(train_runs=5, test_runs=5), DetectionStudyConfig(train_runs=3, test_runs=3)
    a = det.monte_carlo_tasks('train', BASES, cfg5, seed=11, max_duration=None)
    b = det.monte_carlo_tasks('train', BASES, cfg3, seed=11, max_duration=None)
    c = det.monte_carlo_tasks('train', BASES, cfg3, seed=12, max_duration=None)
    held = det.monte_carlo_tasks('test', BASES, cfg5, seed=11, max_duration=None)
    assert a[:3] == b and a[:3] != c
    assert not {t.seed for t in a} & {t.seed for t in held} and len({t.seed for t in a + held}) == 10
    assert all(t.param['split'] == 'train' for t in a) and all(t.param['split'] == 'test' for t in held)
    # The point of no return is bisected on held-out runs only (nothing is tuned on it).
    assert not any(t.param['no_return'] for t in a) and all(t.param['no_return'] for t in held)


def test_draws_vary_driver_and_manoeuvre_within_their_ranges():
    cfg = DetectionStudyConfig(train_runs=0, test_runs=40)
    tasks = det.monte_carlo_tasks('test', BASES, cfg, seed=3, max_duration=None)
    kinds = [t.param['base_kind'] for t in tasks]
    assert 10 < kinds.count('manoeuvre') < 30        # manoeuvre_share 0.5
    amps = []
    for t in tasks:
        p, ov = t.param, dict(t.overrides)
        sc = build_scenario(t.scenario)
        assert cfg.preview_time[0] <= ov['driver.preview_time'] <= cfg.preview_time[1]
        assert cfg.lag[0] <= ov['driver.lag'] <= cfg.lag[1]
        assert cfg.steer_gain[0] <= ov['driver.steer_gain'] <= cfg.steer_gain[1]
        lo, hi = cfg.payload_empty if sc.vehicle == 'empty' else cfg.payload_half_gvw
        assert lo <= p['payload_factor'] <= hi and p['informed'] is False and p['observer_mu'] == sc.road.mu
        if p['base_kind'] == 'manoeuvre':
            lo, hi = cfg.lane_change_amplitude
            assert t.scenario == 'dlc-curve' and lo <= abs(ov['road.lane_change.amplitude']) <= hi
            amps.append(ov['road.lane_change.amplitude'])
        else:
            assert t.scenario in BASES and 'road.lane_change.amplitude' not in ov
        built = build_scenario(t.scenario, t.overrides)           # every draw is a valid scenario
        assert built.driver['preview_time'] == ov['driver.preview_time']
    assert min(amps) < 0 < max(amps)                            # either side


def test_every_lane_change_draw_ends_with_time_left_to_settle_or_lose_control():
    """An outcome is what happened by the end of the run: a run cut off mid-swing is called stable
    whatever comes next. At 10 s a third of these lane changes ended mid-swing; 20 s leaves at
    least 6 s after the lane change at the slowest draw."""
    cfg = DetectionStudyConfig(train_runs=0, test_runs=200)
    tasks = [t for t in det.monte_carlo_tasks('test', BASES, cfg, seed=5, max_duration=None)
             if t.param['base_kind'] == 'manoeuvre']
    assert len(tasks) > 50
    for t in tasks:
        sc = build_scenario(t.scenario, t.overrides)
        start, length, _ = sc.road.lane_change
        assert (start + length) / sc.speed + 6.0 <= sc.duration, t.run_id


@pytest.mark.parametrize('preview_end, gain_end', [(0, 0), (0, 1), (1, 0), (1, 1)])
def test_the_drawn_drivers_hold_the_rig_through_the_nominal_lane_change(preview_end, gain_end):
    """Each corner of the drawn driver (preview × gain) brings the rig back after dlc-curve's lane
    change: the stable runs are the drivers' recoveries and the jackknifes the rig's, not a preview
    loop that cannot hold this rig (measured at the quick, soft corner: 3.3°/s left in the last 3 s,
    the others ≤ 0.4°/s)."""
    from sim_nodes.simulation import simulate
    cfg = DetectionStudyConfig()
    sc = build_scenario('dlc-curve', (('driver.preview_time', cfg.preview_time[preview_end]),
                                      ('driver.steer_gain', cfg.steer_gain[gain_end])))
    res = simulate(sc, record_frames=False)
    assert res.summary['outcome'] == 'stable'
    late = res.t > res.t[-1] - 3.0
    assert np.degrees(np.abs(res.series['hitch_rate'][late])).max() < 5.0


def test_task_list_covers_the_study():
    tasks = det.make_tasks(seed=0, cfg=DetectionStudyConfig(train_runs=20, test_runs=30))
    runs = [t for t in tasks if t.param['kind'] == 'run']
    splits = [t.param['split'] for t in runs]
    assert splits.count('fixed') == 48 + 9 and splits.count('train') == 20 and splits.count('test') == 30
    assert {'dlc-curve', 'dlc-curve-abrupt', 'yard-turn', 'sine-2deg', 'step-4deg', 'ramp-4p5deg'} <= \
        {t.scenario for t in runs if t.param['split'] == 'fixed'}
    assert sum(t.param['kind'] == 'sensitivity' for t in tasks) == 13  # 12 half-GVW full-treadle runs + dlc-curve
    # --only keeps the manoeuvre base only when it is selected.
    only = det.make_tasks(cfg=DetectionStudyConfig(train_runs=5, test_runs=5), only='bit-half-*', sensitivity=False)
    assert {t.param.get('base_kind') for t in only if t.param['split'] != 'fixed'} == {'braking'}


# --------------------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------------------
def test_the_percentile_interval_covers_the_true_percentile_as_often_as_it_says():
    rng = np.random.default_rng(4)
    hits = 0
    for _ in range(2000):
        lo, hi = st.percentile_interval(rng.uniform(size=300).tolist(), 95)
        hits += lo <= 0.95 <= hi
    assert 0.94 <= hits / 2000 <= 0.985                 # the order-statistic bound is conservative
    assert st.percentile_interval([1.0, 2.0, 3.0], 95) is None      # too few for two sides
    assert st.percentile_interval([], 95) is None


def test_wilson_interval():
    lo, hi = st.wilson_interval(0, 300)
    z2 = st.Z95 ** 2
    assert lo == 0.0 and hi == pytest.approx(z2 / (300 + z2))      # k = 0: closed form
    lo, hi = st.wilson_interval(5, 10)
    assert lo == pytest.approx(1 - hi) and lo < 0.5 < hi           # symmetric about 1/2
    lo, hi = st.wilson_interval(3, 300)
    assert lo < 0.01 < hi and hi == pytest.approx(0.0290, abs=2e-4)
    assert st.wilson_interval(0, 0) is None
    with pytest.raises(ValueError):
        st.wilson_interval(4, 3)


def _row(i, outcome, stable, exit_t=None, lead=None, fa=False, alarmed=False, nr=None, brake=None, margin=None,
         split='test', sweep=None):
    r = {'run_id': f'r{i}', 'split': split, 'group': 'mc', 'base_kind': 'braking', 'outcome': outcome,
         'stable': stable, 'true_box_exit_t': exit_t, 'no_return_t': nr, 'brake_t': brake,
         'ekf_rms_deg': 1.0, 'ekf_rms_small_deg': 0.5, 'ekf_lead_s': lead, 'ekf_false_alarm': fa,
         'ekf_alarmed': alarmed or fa, 'ekf_margin_s': margin}
    for thr, (l, f, m) in (sweep or {}).items():
        r.update({f'roc_ekf_lead_s_{thr:g}s': l, f'roc_ekf_false_alarm_{thr:g}s': f, f'roc_ekf_margin_s_{thr:g}s': m})
    return r


def _rows():
    return [
        _row(0, 'jackknife', False, 3.0, lead=0.3, nr=2.9, brake=2.0, margin=0.5, sweep={1.0: (0.3, False, 0.5),
                                                                                         2.0: (0.6, False, 0.8)}),
        _row(1, 'jackknife', False, 4.0, lead=-0.2, nr=3.5, brake=3.0, margin=-0.1, sweep={1.0: (-0.2, False, -0.1),
                                                                                           2.0: (0.1, False, 0.2)}),
        _row(2, 'near_jackknife', False, 5.0, lead=None, nr=None, brake=None, sweep={1.0: (None, False, None),
                                                                                     2.0: (None, False, None)}),
        # stable runs: in the box (one false alarm), leaving the box and recovering (alarm borne out).
        _row(3, 'stable', True, sweep={1.0: (None, False, None), 2.0: (None, True, None)}),
        _row(4, 'stable', True, fa=True, sweep={1.0: (None, True, None), 2.0: (None, True, None)}),
        _row(5, 'stable', False, 6.0, alarmed=True, sweep={1.0: (None, False, None), 2.0: (None, False, None)}),
    ]


def test_false_alarms_count_stable_outcomes_with_an_unjustified_alarm():
    fa = st.false_alarm_stats(_rows(), 'ekf')
    assert fa['stable_runs'] == 3 and fa['false_alarms'] == 1 and fa['rate'] == pytest.approx(1 / 3)
    assert (fa['ci95_low'], fa['ci95_high']) == pytest.approx(st.wilson_interval(1, 3))
    assert fa['in_box_runs'] == 2 and fa['in_box_false_alarms'] == 1
    assert fa['recovering_runs'] == 1 and fa['recovering_false_alarms'] == 0 and fa['recovering_alarmed'] == 1


def test_margin_and_window_statistics():
    m = st.margin_stats(_rows(), 'ekf', 0.2)
    assert m['positive_runs'] == 3 and m['runs'] == 2 and m['no_point_of_no_return'] == 1
    assert m['at_least_target'] == 1 and m['median_s'] == pytest.approx(0.2) and m['min_s'] == pytest.approx(-0.1)
    w = st.window_stats(_rows())
    assert w['windows'] == 2 and w['window_median_s'] == pytest.approx(0.7)


def test_threshold_sweep_and_choice_on_training_rows():
    pts = {p['threshold_s']: p for p in st.roc_points(_rows())}
    assert pts[1.0]['detected'] == 1 and pts[1.0]['positives'] == 3 and pts[1.0]['false_alarms'] == 1
    assert pts[2.0]['detected'] == 2 and pts[2.0]['false_alarms'] == 2 and pts[2.0]['median_margin_s'] == \
        pytest.approx(0.5)
    # No threshold meets 1 %: the one with the fewest false alarms.
    thr, why = st.select_threshold(list(pts.values()), 0.01, 0.03)
    assert thr == 1.0 and 'fewest' in why
    # With a loose target both qualify: the one with more early detections.
    thr, why = st.select_threshold(list(pts.values()), 0.9, 1.0)
    assert thr == 2.0 and 'most early' in why
    s = det.summarise([dict(r, split='train') for r in _rows()] + _rows(), [], DetectionStudyConfig())
    assert s['selected_threshold']['threshold_s'] == 1.0
    assert s['selected_threshold']['held_out']['false_alarms'] == 1
    assert s['held_out']['estimators']['ekf']['false_alarm']['false_alarms'] == 1
    text = ' '.join(rep.headline(s, DetectionStudyConfig()))
    assert 'false alarms on 1/3 stable runs' in text and 'margin ≥ 0.2 s on 1/2 positive runs' in text


def test_actionable_alarm_counts_from_the_brake_application():
    eps = [{'start': 1.0, 'end': 1.5}, {'start': 2.5, 'end': 3.0}, {'start': 4.0, 'end': 5.0}]
    assert det.actionable_alarm_t(eps, 2.0) == 2.5          # the released alarm before braking is moot
    assert det.actionable_alarm_t(eps, 2.7) == 2.7          # on at the brake application: counts from it
    assert det.actionable_alarm_t(eps, 5.5) is None


def test_inflection_is_where_the_articulation_starts_to_run_away():
    t = np.arange(0, 6, 0.01)
    # A slow drift (0.05°/s², below the threshold), then divergence from 3 s on.
    e = np.radians(-0.02 * t ** 2 - np.where(t > 3.0, np.expm1(3.0 * (t - 3.0)), 0.0))
    exit_t = float(t[np.argmax(np.abs(np.degrees(e)) > 8.0)])
    t_i = det.inflection_time(t, e, exit_t)
    assert 2.9 <= t_i <= 3.1 and exit_t - t_i > 0.5          # within the 50 ms smoothing
    assert det.inflection_time(t, e, None) is None
    assert det.inflection_time(t, np.radians(5.0 * np.sin(t)), 3.5) is None   # returning at the exit


# --------------------------------------------------------------------------------------------------
# A small study end to end
# --------------------------------------------------------------------------------------------------
def test_detection_study_small(tmp_path):
    only = 'bit-half-mu055-absoff-drum-half,dlc-curve,step-2deg'
    cfg = DetectionStudyConfig(train_runs=1, test_runs=2, thresholds=(0.5, 1.5))
    kw = dict(seed=5, cfg=cfg, only=only, progress=False, max_duration=6.0)
    info = det.run_study(tmp_path / 'a', jobs=2, **kw)
    assert info['runs'] == 6 and not info['failed'] and info['real_time_factor'] > 0
    rows = read_csv(tmp_path / 'a' / 'detection.csv')
    assert [r['split'] for r in rows] == ['fixed'] * 3 + ['train'] + ['test'] * 2
    jk = rows[0]
    assert jk['outcome'] == 'jackknife' and jk['no_return_status'] == 'found'
    # The point of no return lies between the brake application and the box exit's aftermath, and
    # the margin is the point of no return less the actionable alarm.
    assert float(jk['brake_t']) < float(jk['no_return_t']) < float(jk['true_box_exit_t']) + 1.0
    margin, alarm = float(jk['ekf_margin_s']), max(float(jk['ekf_caution_t']), float(jk['brake_t']))
    assert margin <= float(jk['no_return_t']) - float(jk['brake_t']) + 1e-9
    assert margin == pytest.approx(float(jk['no_return_t']) - alarm, abs=1e-6)
    assert float(jk['inflection_to_limit_s']) > 0
    for r in rows:
        if r['outcome'] == 'stable':
            assert r['no_return_t'] == '' and r['ekf_margin_s'] == ''
    run = json.loads((tmp_path / 'a' / 'detection_run.json').read_text())
    ho = run['held_out']
    assert ho['ci_method'].startswith('Wilson') and ho['estimator'] == 'ekf'
    assert {'false_alarm_rate', 'false_alarm_rate_ci95_low', 'false_alarm_rate_ci95_high'} <= set(ho)
    md = (tmp_path / 'a' / 'detection.md').read_text()
    for h in ('## Definitions and split', '## Actionable margin and lead time, held-out runs',
              '## False alarms and hitch-angle error, held-out runs', '## CAUTION threshold', '## Wrong payload'):
        assert h in md
    assert 'Wilson' in md and 'training' in md
    for f in ('figures/lead-time-histogram.png', 'figures/margin-histogram.png', 'figures/phase-planes-annotated.png'):
        assert (tmp_path / 'a' / f).stat().st_size > 5_000
    # Same seed, serial → identical tables.
    det.run_study(tmp_path / 'b', jobs=1, figures=False, **kw)
    for f in ('detection.csv', 'detection_sensitivity.csv', 'detection_roc.csv'):
        assert (tmp_path / 'a' / f).read_bytes() == (tmp_path / 'b' / f).read_bytes()


def test_cli_detection_arguments(tmp_path, capsys):
    from jackknife_ros.cli import main
    assert main(['study', 'detection', '--train-runs', '-1', '--out', str(tmp_path), '--json']) == 2
    assert '--train-runs' in json.loads(capsys.readouterr().out)['error']

"""Studies: task overrides, executors, the brake-in-turn matrix report, the detection and mitigation studies.

Fast tests run 1–3 scenarios cut short with ``max_duration``; the full matrix is one slow test.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from jackknife_ros.studies import brake_in_turn as bit
from jackknife_ros.studies.executors import executor_available, run_tasks
from jackknife_ros.studies.tables import fmt, read_csv
from jackknife_ros.studies.tasks import StudyError, Task, build_scenario, select

SUBSET = 'bit-half-mu030-absoff-drum-full,bit-half-mu030-absoff-disc-full,bit-half-mu030-tractoroff-drum-full'
SHORT = 6.0   # s: braking starts at ≈ 3.3 s (Phase I) / ≈ 5–6 s (Phase II)


# --------------------------------------------------------------------------------------------------
# Tasks and overrides
# --------------------------------------------------------------------------------------------------
def test_override_applies_and_is_validated():
    base = build_scenario('bit-half-mu055-abson-drum-full')
    sc = build_scenario('bit-half-mu055-abson-drum-full', [('road.mu', 0.4), ('speed_kph', 50.0),
                                                          ('sensors.yaw_rate.bias', 0.01), ('duration', 3.0)])
    assert base.road.mu == pytest.approx(0.55) and sc.road.mu == pytest.approx(0.4)
    assert sc.speed == pytest.approx(50.0 / 3.6)
    assert sc.duration == 3.0 and sc.sensors.yaw_rate.bias == 0.01
    # Everything not overridden is the file's scenario.
    assert sc.braking == base.braking and sc.road.segments == base.road.segments


@pytest.mark.parametrize('overrides, words', [
    ([('road.mu', -0.3)], ['road.mu']),
    ([('road.frobnicate', 1.0)], ['frobnicate', 'unknown key']),
    ([('speed_kph', float('nan'))], ['speed_kph', 'finite']),
    ([('sensors.gyro.bias', 0.1)], ['gyro']),
    ([('name', 'x')], ['rename']),
])
def test_bad_override_is_a_clear_error(overrides, words):
    with pytest.raises(StudyError) as exc:
        build_scenario('dlc-curve', overrides)
    for w in words:
        assert w in str(exc.value)


def test_unknown_scenario_and_bad_selection():
    with pytest.raises(StudyError, match='no scenario named'):
        build_scenario('bit-nope')
    names = bit.matrix_names()
    assert len(names) == 48 and names[0] == 'bit-empty-mu030-abson-drum-full'
    assert select(names, 'bit-half-*-disc-full') == [n for n in names if n.startswith('bit-half') and
                                                    n.endswith('disc-full')]
    assert len(select(names, 'bit-half-*-disc-full')) == 6
    with pytest.raises(StudyError, match="'bit-hlaf-\\*'"):
        select(names, 'bit-half-*,bit-hlaf-*')
    with pytest.raises(StudyError):
        select(names, ' , ')


def test_study_argument_errors():
    with pytest.raises(StudyError, match='max-duration'):
        bit.make_tasks(max_duration=0.0)
    with pytest.raises(StudyError, match='--jobs'):
        run_tasks(bit.run_matrix_task, [], jobs=0)
    with pytest.raises(StudyError, match='unique'):
        run_tasks(bit.run_matrix_task, [Task('dlc-curve'), Task('dlc-curve')])
    with pytest.raises(StudyError, match='unknown executor'):
        run_tasks(bit.run_matrix_task, [Task('dlc-curve')], executor='slurm')


def test_fmt_is_deterministic_and_marks_missing():
    assert fmt(None) == '' and fmt(float('nan')) == '' and fmt(float('inf')) == ''
    assert fmt(True) == 'true' and fmt(3) == '3' and fmt(1 / 3) == '0.333333' and fmt(-0.0) == '0'


# --------------------------------------------------------------------------------------------------
# Executors
# --------------------------------------------------------------------------------------------------
def test_missing_optional_executor_is_a_clear_error(monkeypatch):
    # Ray is optional: without it (here: hidden, a None entry makes its import fail) the message
    # says how to get it.
    import sys
    monkeypatch.setitem(sys.modules, 'ray', None)
    assert not executor_available('ray')
    with pytest.raises(StudyError) as exc:
        run_tasks(bit.run_matrix_task, [Task('step-1deg', overrides=(('duration', 1.0),))], executor='ray')
    msg = str(exc.value)
    assert '--executor ray' in msg and 'pip install' in msg and '--executor pool' in msg


def test_dask_local_cluster_gives_the_serial_rows():
    """dask[distributed] is pinned: a LocalCluster of two single-threaded worker processes runs the
    tasks and returns the same rows, in task order, as the serial executor."""
    assert executor_available('dask')
    tasks = [Task('step-1deg', overrides=(('duration', 2.0),)), Task('step-2deg', overrides=(('duration', 2.0),)),
             Task('step-3deg', overrides=(('road.mu', -1.0),), run_id='bad')]
    ref = run_tasks(bit.run_matrix_task, tasks, jobs=1, progress=False)
    got = run_tasks(bit.run_matrix_task, tasks, jobs=2, executor='dask', progress=False)
    assert [o.rows for o in got] == [o.rows for o in ref]
    assert 'road.mu' in got[2].rows[0]['error']


@pytest.mark.skipif(not executor_available('ray'), reason='ray is optional and not installed')
def test_ray_local_cluster():
    tasks = [Task('step-1deg', overrides=(('duration', 2.0),)), Task('step-2deg', overrides=(('duration', 2.0),))]
    ref = run_tasks(bit.run_matrix_task, tasks, jobs=1, progress=False)
    got = run_tasks(bit.run_matrix_task, tasks, jobs=2, executor='ray', progress=False)
    assert [o.rows for o in got] == [o.rows for o in ref]


def test_failing_task_becomes_an_error_row_and_others_finish():
    tasks = [Task('step-1deg', overrides=(('duration', 1.5),)),
             Task('step-2deg', overrides=(('road.mu', -1.0),), run_id='bad')]
    out = run_tasks(bit.run_matrix_task, tasks, jobs=2, progress=False)
    assert 'error' not in out[0].rows[0] and out[0].rows[0]['duration_s'] == pytest.approx(1.5)
    assert out[1].rows[0]['run_id'] == 'bad' and 'road.mu' in out[1].rows[0]['error']


def test_workers_are_not_forked_from_a_multithreaded_caller():
    """A worker forked from this (multi-threaded) test process once died in its garbage collector;
    workers must come from the single-threaded fork server (or be spawned)."""
    import concurrent.futures as cf
    import os
    import threading

    from jackknife_ros.studies.executors import mp_context
    busy = threading.Event()
    t = threading.Thread(target=busy.wait, daemon=True)
    t.start()  # the caller has another thread running, as after any rclpy test
    try:
        ctx = mp_context()
        assert ctx.get_start_method() in ('forkserver', 'spawn')
        with cf.ProcessPoolExecutor(max_workers=2, mp_context=ctx) as pool:
            parent = pool.submit(os.getppid).result(timeout=60)
        assert parent != os.getpid()
    finally:
        busy.set()


# --------------------------------------------------------------------------------------------------
# Brake-in-turn
# --------------------------------------------------------------------------------------------------
def test_unit_kinematics_match_differentiated_positions():
    """Trailer yaw rate r₁ + dγ/dt and both side slips against finite differences of the simulated
    positions (tractor CG, trailer CG d behind the kingpin) — checks the sign convention."""
    from sim_nodes.simulation import simulate
    sc = build_scenario('step-4deg', [('duration', 4.0)])
    res = simulate(sc, record_frames=False)
    s, p = res.series, res.vehicle
    kin = bit.unit_kinematics(s, p.h, p.d)
    psi, g = s['yaw'], s['hitch_angle']
    kx, ky = s['X'] - p.h * np.cos(psi), s['Y'] - p.h * np.sin(psi)
    tx, ty = kx - p.d * np.cos(psi + g), ky - p.d * np.sin(psi + g)
    dt = res.t[1] - res.t[0]
    sl = slice(150, -2)   # after the step, away from the ends
    psi2_rate = np.gradient(np.unwrap(psi + g), dt)
    assert np.max(np.abs(psi2_rate - kin['trailer_yaw_rate'])[sl]) < 2e-3
    assert np.max(np.abs(kin['trailer_yaw_rate'])[sl]) > 0.05          # the test has a real turn
    vx, vy = np.gradient(tx, dt), np.gradient(ty, dt)
    beta2 = np.arctan2(vy, vx) - (psi + g)
    assert np.max(np.abs(np.angle(np.exp(1j * (beta2 - kin['trailer_sideslip'])))[sl])) < 2e-3
    vx1, vy1 = np.gradient(s['X'], dt), np.gradient(s['Y'], dt)
    beta1 = np.arctan2(vy1, vx1) - psi
    assert np.max(np.abs(np.angle(np.exp(1j * (beta1 - kin['tractor_sideslip'])))[sl])) < 2e-3


@pytest.fixture(scope='module')
def bit_subset(tmp_path_factory):
    out = tmp_path_factory.mktemp('bit')
    info = bit.run_study(out, jobs=2, seed=3, only=SUBSET, progress=False, max_duration=SHORT)
    return out, info


def test_brake_in_turn_subset_outputs(bit_subset):
    out, info = bit_subset
    assert info['runs'] == 3 and info['completed'] == 3 and not info['failed']
    assert info['real_time_factor'] > 0 and info['simulated_s'] == pytest.approx(3 * SHORT, abs=0.05)
    rows = read_csv(out / 'results.csv')
    assert [r['scenario'] for r in rows] == SUBSET.split(',')
    assert [r['phase'] for r in rows] == ['I', 'I', 'II']
    for r in rows:
        assert r['outcome'] in ('stable', 'near_jackknife', 'jackknife')
        # Trailer and tractor yaw rates differ (two units), and the peaks are physical numbers.
        assert 0 < float(r['max_yaw_rate_deg_s']) < 90 and float(r['max_trailer_yaw_rate_deg_s']) > 0
        assert float(r['brake_time_s']) < SHORT
    files = set(info['files'])
    assert {'results.csv', 'results.md', 'results_run.json', 'figures/grid-half-mu030-full.png'} <= files
    for n in SUBSET.split(','):
        assert (out / 'figures' / 'runs' / f'{n}.png').stat().st_size > 10_000
    timing = json.loads((out / 'results_run.json').read_text())
    assert timing['wall_s'] > 0 and timing['jobs'] == 2


def test_same_seed_identical_tables_other_seed_differs(bit_subset, tmp_path):
    out, _ = bit_subset
    # Serial this time: neither worker count nor scheduling order may change a number.
    bit.run_study(tmp_path / 'a', jobs=1, seed=3, only=SUBSET, progress=False, figures=False, max_duration=SHORT)
    assert (tmp_path / 'a' / 'results.csv').read_bytes() == (out / 'results.csv').read_bytes()
    md_a = (tmp_path / 'a' / 'results.md').read_text()
    md_b = (out / 'results.md').read_text()
    strip = lambda s: s.split('## Figures')[0].rstrip()  # noqa: E731 - the figure list depends on --no-figures
    assert strip(md_a) == strip(md_b)
    bit.run_study(tmp_path / 'b', jobs=1, seed=4, only=SUBSET.split(',')[0], progress=False, figures=False,
                  max_duration=SHORT)
    r3 = read_csv(out / 'results.csv')[0]
    r4 = read_csv(tmp_path / 'b' / 'results.csv')[0]
    assert r3['seed'] == '3' and r4['seed'] == '4'
    assert r3['max_abs_hitch_deg'] != r4['max_abs_hitch_deg']   # the friction field is seeded


def test_results_md_layout(bit_subset):
    out, _ = bit_subset
    md = (out / 'results.md').read_text()
    rows = {r['scenario']: r for r in read_csv(out / 'results.csv')}
    assert md.index('## Findings') < md.index('## Phase I') < md.index('## Phase II') < md.index('## All runs')
    phase1 = md.split('## Phase I —')[1].split('##')[0]
    header = [l for l in phase1.splitlines() if l.startswith('| load')][0]
    assert [c.strip() for c in header.strip('|').split('|')] == [
        'load', 'μ', 'treadle', 'air-drum, ABS on', 'air-drum, ABS off', 'ECBS-disc, ABS on', 'ECBS-disc, ABS off']
    body = [l for l in phase1.splitlines() if l.startswith('| half GVW')]
    assert len(body) == 1
    cells = [c.strip() for c in body[0].strip('|').split('|')]
    assert cells[:3] == ['half GVW', '0.30', 'full'] and cells[3] == '—' and cells[5] == '—'
    drum = rows['bit-half-mu030-absoff-drum-full']
    assert cells[4].startswith(f'{float(drum["max_yaw_rate_deg_s"]):.1f} · ')
    assert bit.OUTCOME_LABEL[drum['outcome']] in cells[4]
    phase2 = md.split('## Phase II')[1].split('##')[0]
    assert 'air-drum, tractor ABS off' in phase2 and 'ECBS-disc, tractor ABS off' in phase2


def _row(load, mu, abs_, brakes, treadle, yaw, hitch, outcome):
    return {'run_id': f'bit-{load}-{mu}-{abs_}-{brakes}-{treadle}', 'load': load, 'mu_case': mu, 'abs': abs_,
            'brakes': brakes, 'treadle': treadle, 'max_yaw_rate_deg_s': yaw, 'max_abs_hitch_deg': hitch,
            'outcome': outcome}


def test_findings_follow_the_numbers():
    rows = [_row('half', 'mu030', 'abson', 'drum', 'full', 8.0, 5.0, 'stable'),
            _row('half', 'mu030', 'abson', 'disc', 'full', 7.0, 4.0, 'stable'),
            _row('half', 'mu030', 'absoff', 'drum', 'full', 30.0, 70.0, 'jackknife'),
            _row('half', 'mu030', 'absoff', 'disc', 'full', 12.0, 20.0, 'near_jackknife'),
            _row('empty', 'mu055', 'tractoroff', 'drum', 'full', 20.0, 30.0, 'near_jackknife'),
            _row('empty', 'mu055', 'tractoroff', 'disc', 'full', 19.0, 25.0, 'near_jackknife')]
    f = bit.findings(rows)
    assert f['ecbs']['pairs'] == 3 and f['ecbs']['outcome_better'] == 1 and f['ecbs']['outcome_worse'] == 0
    assert f['ecbs']['mean_delta_hitch_deg'] == pytest.approx((-1 - 50 - 5) / 3)
    assert f['abs']['most_dangerous'] == 'absoff'
    # Mean outcome severity: empty/0.55 (1.0, two near-jackknifes) above half/0.30 (0.75).
    assert f['load_mu']['worst'] == 'empty-mu055'
    text = ' '.join(f['text'])
    assert 'better in 1, worse in 0' in text and 'ABS off' in text and '70.0° → 20.0°' in text
    # Make the tractor-off runs worse: the verdict must follow.
    rows[4]['outcome'] = rows[5]['outcome'] = 'jackknife'
    rows[4]['max_abs_hitch_deg'] = rows[5]['max_abs_hitch_deg'] = 90.0
    f2 = bit.findings(rows)
    assert f2['abs']['most_dangerous'] == 'tractoroff' and f2['load_mu']['worst'] == 'empty-mu055'
    assert 'Most dangerous ABS failure mode: tractor ABS off' in ' '.join(f2['text'])
    rows[4]['outcome'] = rows[5]['outcome'] = 'stable'
    f2b = bit.findings(rows)
    assert f2b['load_mu']['worst'] == 'half-mu030' and f2b['abs']['most_dangerous'] == 'absoff'
    assert 'Worst load/μ: half GVW, μ 0.30' in ' '.join(f2b['text'])
    # Failed runs are named and left out.
    f3 = bit.findings(rows + [{'run_id': 'bit-x', 'error': 'boom'}])
    assert 'bit-x' in f3['text'][-1] and f3['ecbs']['pairs'] == 3
    assert bit.findings([])['text'] == ['No successful runs: no findings.']


# --------------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------------
def test_cli_brake_in_turn_json(tmp_path, capsys):
    from jackknife_ros.cli import main
    rc = main(['study', 'brake-in-turn', '--only', 'bit-empty-mu055-abson-drum-full', '--max-duration', '4',
               '--out', str(tmp_path), '--no-figures', '--json'])
    assert rc == 0
    info = json.loads(capsys.readouterr().out)
    assert info['runs'] == 1 and info['real_time_factor'] > 0 and info['wall_s'] > 0
    assert (tmp_path / 'results.csv').exists() and len(info['findings']) == 3


def test_cli_errors(tmp_path, capsys):
    from jackknife_ros.cli import main
    assert main(['study', 'brake-in-turn', '--only', 'bit-typo*', '--out', str(tmp_path), '--json']) == 2
    assert 'bit-typo*' in json.loads(capsys.readouterr().out)['error']
    assert main(['study', 'detection', '--test-runs', '-3', '--out', str(tmp_path), '--json']) == 2
    assert '--test-runs' in json.loads(capsys.readouterr().out)['error']
    if not executor_available('ray'):
        assert main(['study', 'brake-in-turn', '--executor', 'ray', '--out', str(tmp_path), '--json']) == 2
        assert 'pip install ray' in json.loads(capsys.readouterr().out)['error']


def test_mitigation_study_subset(tmp_path):
    """Two matrix runs and one training and one held-out Monte-Carlo run, cut short: every run
    without and with mitigation, the reference stop with both ABS only for a run that is not stable,
    the report generated from the rows."""
    from jackknife_ros.studies import mitigation as mit
    from jackknife_ros.studies.detection_config import DetectionStudyConfig
    only = 'bit-half-mu055-absoff-drum-half,bit-half-mu055-abson-drum-full'
    info = mit.run_study(tmp_path, jobs=2, seed=1, cfg=DetectionStudyConfig(train_runs=1, test_runs=1), only=only,
                         progress=False, max_duration=7.0)
    rows = read_csv(tmp_path / 'mitigation.csv')
    assert info['runs'] == 4 and [r['split'] for r in rows] == ['fixed', 'fixed', 'train', 'test']
    fixed = {r['scenario']: r for r in rows if r['split'] == 'fixed'}
    healthy, failed = fixed['bit-half-mu055-abson-drum-full'], fixed['bit-half-mu055-absoff-drum-half']
    assert healthy['abs_both_on'] == 'true' and healthy['intervened'] == 'false'
    assert healthy['stop_abs_on_m'] == ''                        # stable without mitigation: no reference run
    assert failed['intervened'] == 'true' and 'drive' in failed['releases']
    assert float(failed['max_hitch_excess_on_deg']) < float(failed['max_hitch_excess_off_deg'])
    md = (tmp_path / 'mitigation.md').read_text()
    assert '## Summary' in md and 'brake-in-turn matrix' in md and 'held-out' in md
    assert json.loads((tmp_path / 'mitigation_run.json').read_text())['runs'] == 4


@pytest.mark.slow
def test_full_matrix(tmp_path):
    """All 48 runs (≈ 1 min on 2 cores): every cell of both phase tables is filled."""
    info = bit.run_study(tmp_path, jobs=2, progress=False, per_run_figures=False)
    assert info['runs'] == 48 and info['completed'] == 48, info['failed']
    md = (tmp_path / 'results.md').read_text()
    tables = md.split('## Phase I —')[1].split('## All runs')[0]
    body = [l for l in tables.splitlines() if l.startswith('| empty') or l.startswith('| half GVW')]
    assert len(body) == 16 and not any('—' in l or 'error' in l for l in body)
    assert len([p for p in info['files'] if 'grid-' in p]) == 8

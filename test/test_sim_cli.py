"""``jackknife scenarios``, ``jackknife sim`` and ``jackknife drive-through`` (issue #4 CLI)."""
from __future__ import annotations

import json

import pytest

from jackknife_ros.cli import main

MATRIX_LOADS = ('empty', 'half')


def _run(capsys, *argv: str) -> tuple[int, dict]:
    code = main(list(argv))
    out = capsys.readouterr().out
    return code, json.loads(out)


def test_scenarios_lists_the_matrix_and_the_manoeuvres(capsys) -> None:
    code, res = _run(capsys, 'scenarios', '--json')
    assert code == 0
    names = {r['name'] for r in res['scenarios']}
    bit = {f'bit-{l}-{m}-{a}-{b}-{t}' for l in MATRIX_LOADS for m in ('mu030', 'mu055')
           for a in ('abson', 'absoff', 'tractoroff') for b in ('drum', 'disc') for t in ('full', 'half')}
    assert bit <= names and len(bit) == 48
    assert {'dlc-curve', 'yard-turn', 'sine-2deg', 'ramp-4p5deg', 'stop60-empty-abson', 'stop60-half-absoff'} <= names
    assert {f'step-{k}deg' for k in range(1, 5)} <= names
    code = main(['scenarios'])
    assert code == 0 and 'bit-half-mu055-abson-drum-full' in capsys.readouterr().out


def test_sim_prints_the_summary_and_the_observer_block(capsys, tmp_path) -> None:
    png = tmp_path / 'run.png'
    code, res = _run(capsys, 'sim', '--scenario', 'bit-half-mu055-absoff-drum-full', '--json', '--plot', str(png))
    assert code == 0
    for key in ('max_yaw_rate_deg_s', 'max_abs_hitch_deg', 'outcome', 'lane_excursion', 'stopping_distance_m',
                'duration_s', 'events'):
        assert key in res
    assert res['outcome'] == 'jackknife'
    obs = res['observer']
    assert set(obs['estimators']) == {'ekf', 'kinematic', 'linear_kf'}
    assert obs['true_box_exit_t'] is not None
    assert png.stat().st_size > 10_000


def test_sim_series_on_request(capsys) -> None:
    code, res = _run(capsys, 'sim', '--scenario', 'step-1deg', '--json', '--series', '--no-observer')
    assert code == 0 and 'observer' not in res
    n = len(res['series']['t'])
    assert n == len(res['series']['hitch_angle']) == len(res['series']['speed']) > 100
    assert res['outcome'] == 'stable' and res['max_lane_offset_m'] is None   # open loop: no lane judged


def test_unknown_scenario_is_a_clear_error(capsys) -> None:
    code, res = _run(capsys, 'sim', '--scenario', 'bit-half-mu055', '--json')
    assert code == 2
    assert 'no scenario named' in res['error'] and 'did you mean' in res['error']


def test_drive_through_rejects_bad_input(capsys) -> None:
    code, res = _run(capsys, 'drive-through', '--mu', '-0.3', '--json')
    assert code == 2 and '--mu' in res['error']
    code, res = _run(capsys, 'drive-through', '--mu', '0.5', '--vehicle', '/nonexistent.yaml', '--json')
    assert code == 2


@pytest.mark.slow
def test_drive_through_speed_is_near_the_sources(capsys) -> None:
    """Half GVW on μ 0.55: the source's entry speed 73.0 km/h is 90 % of the drive-through lateral
    acceleration, i.e. a drive-through near 77 km/h; the plant's driver and tires differ, so within
    10 %."""
    code, res = _run(capsys, 'drive-through', '--mu', '0.55', '--tolerance', '2.0', '--json')
    assert code == 0
    assert res['drive_through_kph'] == pytest.approx(73.0 / 0.9 ** 0.5, rel=0.10)
    assert res['max_lane_offset_m'] <= 3.66 / 2 - 1.3 + 1e-9

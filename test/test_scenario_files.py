"""Runs users bring: ``jackknife sim``, ``evaluate`` and ``no-return`` take a scenario name or a YAML
file in the schema of config/scenarios (one scenario, or FILE:NAME of several or of a matrix)."""
from __future__ import annotations

import json

import pytest
import yaml

from jackknife_ros.cli import main
from jackknife_ros.common.config import ConfigError
from sim_nodes.scenarios import load_scenario_file, resolve_scenario

STEP = {'name': 'my-step', 'description': 'a short step steer', 'vehicle': 'half_gvw',
        'road': {'segments': [{'length': 500.0}], 'mu': 0.9, 'lane_width': 30.0},
        'speed_kph': 60.0, 'steering': {'mode': 'open_loop', 'kind': 'step', 'amplitude_deg': 1.0, 'start': 0.5},
        'duration': 2.0}


def write(path, data):
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding='utf-8')
    return path


def test_a_file_with_one_scenario_runs_in_all_three_commands(tmp_path, capsys):
    f = write(tmp_path / 'mine.yaml', {'scenarios': [STEP]})
    sc = resolve_scenario(str(f))
    assert sc.name == 'my-step' and sc.source == str(f) and sc.duration == 2.0
    assert main(['sim', '--scenario', str(f), '--no-observer', '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['scenario'] == 'my-step' and out['duration_s'] == pytest.approx(2.0)
    assert main(['evaluate', '--scenario', str(f), '--json']) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev['run']['scenario'] == 'my-step' and ev['run']['scenario_file'] == str(f)
    assert ev['observer']['estimators']['ekf']['hitch_angle_rms_error_deg'] < 1.0
    assert main(['no-return', '--scenario', str(f), '--json']) == 0
    assert json.loads(capsys.readouterr().out)['status'] == 'stable_anyway'


def test_several_scenarios_or_a_matrix_are_picked_by_name(tmp_path):
    other = dict(STEP, name='my-other', speed_kph=50.0)
    f = write(tmp_path / 'two.yaml', {'scenarios': [STEP, other],
                                      'matrices': [{'template': 'grid-{mu}', 'base': STEP,
                                                    'axes': {'mu': {'dry': {'road.mu': 0.9}, 'wet': {'road.mu': 0.5}}}}]})
    assert resolve_scenario(f'{f}:my-other').speed == pytest.approx(50.0 / 3.6)
    assert resolve_scenario(f'{f}:grid-wet').road.mu == 0.5
    with pytest.raises(ConfigError) as exc:
        resolve_scenario(str(f))
    assert str(f) in str(exc.value) and 'holds 4 scenarios' in str(exc.value) and ':NAME' in str(exc.value)
    with pytest.raises(ConfigError, match='grid-damp: no scenario of that name'):
        resolve_scenario(f'{f}:grid-damp')


@pytest.mark.parametrize('content, words', [
    ({'scenarios': [dict(STEP, road={'segments': [{'length': 500.0}], 'muu': 0.9})]}, ['my-step.road', 'muu']),
    ({'scenarios': [dict(STEP, speed_kph=-3)]}, ['my-step.speed_kph', '(0, 200]', '-3']),
    ({'scenarios': [dict(STEP, driver={'preview_time': 'soon'})]}, ['my-step.driver.preview_time']),
    ({'scenarios': []}, ['holds no scenario']),
    ({'scenarios': [STEP, STEP]}, ['my-step', 'duplicate']),
])
def test_file_errors_name_the_file_and_the_key(tmp_path, capsys, content, words):
    f = write(tmp_path / 'bad.yaml', content)
    assert main(['sim', '--scenario', str(f), '--no-observer', '--json']) == 2
    err = json.loads(capsys.readouterr().out)['error']
    assert str(f) in err and '\n' not in err
    for w in words:
        assert w in err


def test_unreadable_and_missing_files(tmp_path, capsys):
    f = tmp_path / 'broken.yaml'
    f.write_text('scenarios: [ {name: x\n', encoding='utf-8')
    for argv in (['sim', '--scenario', str(f)], ['evaluate', '--scenario', str(f)],
                 ['no-return', '--scenario', str(tmp_path / 'absent.yaml')]):
        assert main([*argv, '--json']) == 2
        err = json.loads(capsys.readouterr().out)['error']
        assert str(tmp_path) in err and '\n' not in err
    # A plain name is still a name of config/scenarios.
    assert resolve_scenario('dlc-curve').name == 'dlc-curve'
    with pytest.raises(KeyError):
        resolve_scenario('dlc-curv')


GRID = {'template': 'grid-{mu}', 'base': {k: v for k, v in STEP.items() if k != 'name'},
        'axes': {'mu': {'dry': {'road.mu': 0.9}, 'wet': {'road.mu': 0.5}}}}


@pytest.mark.parametrize('content, key, problem', [
    ({'matrix': [GRID]}, 'matrix', 'unknown key'),
    ({'matrices': GRID}, 'matrices', 'must be a list'),
    ({'matrices': [dict(GRID, bogus=1)]}, 'matrices[0].bogus', 'unknown key'),
    ({'matrices': [{k: v for k, v in GRID.items() if k != 'base'}]}, 'matrices[0].base', 'missing required key'),
    ({'matrices': [dict(GRID, base='x')]}, 'matrices[0].base', 'must be a mapping'),
    ({'matrices': [dict(GRID, template='grid-{colour}')]}, 'matrices[0].template', "unknown axis 'colour'"),
    ({'matrices': [dict(GRID, description='{mu')]}, 'matrices[0].description', 'not a format text'),
    ({'matrices': [dict(GRID, axes={})]}, 'matrices[0].axes', 'at least one axis'),
    ({'matrices': [dict(GRID, axes={'mu': {}})]}, 'matrices[0].axes.mu', 'at least one value'),
    ({'matrices': [dict(GRID, axes={'mu': {'dry': 0.9}})]}, 'matrices[0].axes.mu.dry', 'must be a mapping'),
    ({'matrices': [dict(GRID, overrides=[{'when': {'mu': 'damp'}, 'set': {'speed_kph': 40}}])]},
     'matrices[0].overrides[0].when.mu', "'damp' is not a value"),
    ({'matrices': [dict(GRID, overrides=[{'when': {'mu': 'wet'}}])]}, 'matrices[0].overrides[0].set',
     'missing required key'),
    ({'matrices': [GRID, dict(GRID, overrides={'when': {}})]}, 'matrices[1].overrides', 'must be a list'),
    # An expanded scenario is checked by the scenario schema, under its own name.
    ({'matrices': [dict(GRID, axes={'mu': {'dry': {'road.mu': 0.9}, 'wet': {'road.mu': -1}}})]},
     'grid-wet.road.mu', 'in (0, 1.5]'),
])
def test_matrix_errors_name_the_file_and_the_key(tmp_path, content, key, problem):
    f = write(tmp_path / 'grid.yaml', content)
    with pytest.raises(ConfigError) as exc:
        resolve_scenario(f'{f}:grid-dry')
    assert (exc.value.source, exc.value.key) == (str(f), key) and problem in exc.value.problem


def test_a_matrix_expands_every_combination_with_its_overrides(tmp_path):
    grid = dict(GRID, template='grid-{mu}-{abs}', description='{mu} road, {abs}',
                axes={**GRID['axes'], 'abs': {'on': {'text': 'ABS'}, 'off': {
                    'abs': {'tractor': 'off', 'trailer': 'off'}, 'text': 'no ABS'}}},
                overrides=[{'when': {'mu': 'wet', 'abs': 'off'}, 'set': {'speed_kph': 40.0}}])
    found = {sc.name: sc for sc in load_scenario_file(write(tmp_path / 'grid.yaml', {'matrices': [grid]}))}
    assert sorted(found) == ['grid-dry-off', 'grid-dry-on', 'grid-wet-off', 'grid-wet-on']
    wet_off = found['grid-wet-off']
    assert wet_off.road.mu == 0.5 and wet_off.tractor_abs == wet_off.trailer_abs == 'off'
    assert wet_off.speed == pytest.approx(40.0 / 3.6) and wet_off.description == 'wet road, no ABS'
    assert wet_off.tags == ('mu=wet', 'abs=off')
    assert found['grid-dry-off'].speed == found['grid-wet-on'].speed == pytest.approx(60.0 / 3.6)

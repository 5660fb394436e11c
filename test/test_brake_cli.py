"""``jackknife brake-dyno``, ``jackknife stop`` and ``jackknife brake-report`` (jackknife_ros/cli/brake_cmds.py) through main()."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from jackknife_ros.cli import main


def run_json(capsys, args: list[str]) -> tuple[int, dict]:
    rc = main(args + ['--json'])
    out = capsys.readouterr().out.strip().splitlines()
    return rc, json.loads(out[-1])


def test_dyno_time_to_60_psi_matches_chamber_solution(capsys):
    rc, d = run_json(capsys, ['brake-dyno', '--brake', 'drive_drum', '--command-psi', '100',
                              '--speed-mph', '20'])
    assert rc == 0
    # First-order chamber (Table 3.2 drive: τ_filling 53 ms to push-out, τ_rising 264 ms after).
    p, ppo, p60 = 100.0, 7.0, 60.0
    t1 = 0.053 * math.log(p / (p - ppo))
    t60 = t1 + 0.264 * math.log((p - ppo) / (p - p60))
    assert d['time_to_60psi_s'] == pytest.approx(t60, abs=1.5e-3)
    # Without release the drum is braked to a stop; peak torque ≤ the 100 psi fit value at 20 mph
    # (spec §4 self-check 14 223 ft·lb), reached below 100 psi.
    assert d['final_speed_mph'] == 0.0
    assert 0.8 * 14223 < d['peak_torque_ftlb'] <= 14223 + 1
    assert d['application_speed_mph'] == pytest.approx(20.0)


def test_dyno_release_and_series(capsys):
    rc, d = run_json(capsys, ['brake-dyno', '--brake', 'steer_drum', '--command-psi', '50',
                              '--speed-mph', '60', '--release-at', '0.8', '--series',
                              '--inertia-kgm2', '5000'])
    assert rc == 0 and d['final_torque_ftlb'] == 0.0
    s = {k: np.array(v) for k, v in d['series'].items()}
    assert s['t_s'][0] == 0 and s['t_s'][-1] == pytest.approx(2.0)   # default max(2, release + 1)
    assert np.all(s['command_psi'][s['t_s'] > 0.8 + 1e-9] == 0)
    # Chamber never exceeds the command; torque zero at or below push-out.
    assert np.all(s['chamber_psi'] <= 50 + 1e-9)
    assert np.all(s['torque_ftlb'][s['chamber_psi'] <= 7.0] == 0)
    # Latched at the 60 mph application speed: the torque at 50 psi is the 60 mph fit value
    # (spec §4 self-check 2698 ft·lb) less the chamber's remaining gap.
    assert d['application_speed_mph'] == pytest.approx(60.0, abs=1.0)   # slowed a little before push-out
    assert 2400 < d['peak_torque_ftlb'] < 2698
    assert d['final_speed_mph'] > 0                            # heavy drum, released before it stopped


def test_dyno_hysteresis_width_reported_and_used(capsys):
    _, narrow = run_json(capsys, ['brake-dyno', '--brake', 'disc', '--command-psi', '80',
                                  '--speed-mph', '30', '--release-at', '0.5', '--series'])
    _, wide = run_json(capsys, ['brake-dyno', '--brake', 'disc', '--command-psi', '80',
                                '--speed-mph', '30', '--release-at', '0.5', '--series',
                                '--hysteresis-ftlb', '2000'])
    assert narrow['hysteresis_ftlb'] == 83.3 and wide['hysteresis_ftlb'] == 2000
    tn, tw = np.array(narrow['series']['torque_ftlb']), np.array(wide['series']['torque_ftlb'])
    t = np.array(narrow['series']['t_s'])
    falling = (t > 0.55) & (t < 0.7)
    assert np.all(tw[falling] >= tn[falling])                 # the wide play lags the release
    assert np.max(tw[falling] - tn[falling]) > 500


def test_dyno_plot_written(tmp_path, capsys):
    out = tmp_path / 'dyno.png'
    rc, d = run_json(capsys, ['brake-dyno', '--brake', 'trailer_drum', '--command-psi', '90',
                              '--speed-mph', '40', '--release-at', '1', '--plot', str(out)])
    assert rc == 0 and out.is_file() and out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert d['plot'] == str(out)


@pytest.mark.parametrize('args,match', [
    (['--command-psi', 'nan', '--speed-mph', '20'], 'command-psi'),
    (['--command-psi', '-5', '--speed-mph', '20'], 'command-psi'),
    (['--command-psi', '80', '--speed-mph', 'inf'], 'speed-mph'),
    (['--command-psi', '80', '--speed-mph', '20', '--release-at', '-1'], 'release-at'),
])
def test_dyno_bad_input_is_a_clear_error(capsys, args, match):
    rc, d = run_json(capsys, ['brake-dyno', '--brake', 'disc'] + args)
    assert rc == 2 and match in d['error']


def test_stop_json_fields(capsys):
    rc, d = run_json(capsys, ['stop', '--vehicle', 'half_gvw', '--brakes', 'air_drum', '--abs', 'on',
                              '--mu', '0.4', '--speed-kph', '48.28'])
    assert rc == 0
    for k in ('stopping_distance_m', 'stop_time_s', 'mean_decel_mps2', 'axle_slip',
              'any_wheel_locked', 'locked_hubs', 'channels', 'friction_limit_distance_m'):
        assert k in d
    assert d['stopped'] and d['stopping_distance_m'] >= d['friction_limit_distance_m']
    assert set(d['axle_slip']) == {'steer', 'lead_drive', 'trailing_drive', 'lead_trailer',
                                   'trailing_trailer'}
    assert d['settings']['brakes'] == 'air_drum' and d['settings']['tractor_abs'] == 'on'
    assert d['initial_speed_mps'] == pytest.approx(48.28 / 3.6)


def test_stop_abs_off_longer_and_locks(capsys):
    _, on = run_json(capsys, ['stop', '--vehicle', 'empty', '--brakes', 'ecbs_disc', '--abs', 'on',
                              '--mu', '0.4', '--speed-kph', '50'])
    _, off = run_json(capsys, ['stop', '--vehicle', 'empty', '--brakes', 'ecbs_disc', '--abs', 'off',
                               '--mu', '0.4', '--speed-kph', '50'])
    assert off['any_wheel_locked'] and off['stopping_distance_m'] > on['stopping_distance_m']
    assert on['settings']['vehicle'] != ''


@pytest.mark.parametrize('args,match', [
    (['--mu', '0', '--speed-kph', '50'], 'mu'),
    (['--mu', '0.4', '--speed-kph', 'nan'], 'speed-kph'),
    (['--mu', '0.4', '--speed-kph', '50', '--vehicle', '/nonexistent/truck.yaml'], 'truck.yaml'),
    (['--mu', '0.4', '--speed-kph', '50', '--brakes', 'hydraulic'], 'no configuration'),
])
def test_stop_bad_input_is_a_clear_error(capsys, args, match):
    rc, d = run_json(capsys, ['stop'] + args)
    assert rc == 2 and match in d['error']


@pytest.mark.slow
def test_brake_report_writes_the_tables_and_both_figures(tmp_path, capsys):
    rc, d = run_json(capsys, ['brake-report', '--out', str(tmp_path), '--vehicle', 'gvw',
                              '--brakes', 'ecbs_disc'])
    assert rc == 0 and len(d['cells']) == 6
    text = (tmp_path / 'brakes.md').read_text()
    assert text.startswith('<!-- Generated by `jackknife brake-report')
    assert sum(line.startswith('| gvw | ecbs_disc |') for line in text.splitlines()) == 6
    for stem in ('abs-slip-dry', 'abs-slip-wet'):
        png = tmp_path / 'figures' / f'{stem}.png'
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    rc, d = run_json(capsys, ['brake-report', '--out', str(tmp_path), '--vehicle', 'lorry'])
    assert rc == 2 and 'lorry' in d['error']

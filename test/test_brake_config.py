"""Brake configuration file: both configurations load with the spec's values; bad files fail clearly."""
from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml
from conftest import CONFIG

from jackknife_ros.common.config import ConfigError
from jackknife_ros.common.yamlio import read_yaml
from sim_nodes.brakes.config import brake_configuration_names, load_brake_config, parse_brake_config
from sim_nodes.brakes.torque import NM_PER_FTLB, PA_PER_PSI
from sim_nodes.plant.longitudinal_tire import longitudinal_force_coefficient

RAW = read_yaml(CONFIG / 'brakes.yaml')


def test_both_configurations_available():
    assert {'air_drum', 'ecbs_disc'} <= set(brake_configuration_names())


def test_air_drum_values():
    c = load_brake_config('air_drum')
    assert c.tractor_control == 'pneumatic'
    assert [c.fits[p].name for p in ('steer', 'drive', 'trailer')] == ['steer_drum', 'drive_drum',
                                                                       'trailer_drum']
    assert c.transport_delay == {'steer': 0.020, 'drive': 0.060, 'trailer': 0.300}
    assert c.hysteresis_width['tractor'] == pytest.approx(416.7 * NM_PER_FTLB)
    assert c.limits.pushout == pytest.approx(7 * PA_PER_PSI)
    assert c.limits.reservoir == pytest.approx(110 * PA_PER_PSI)
    assert (c.treadle_tau_rising, c.treadle_tau_falling) == (0.110, 0.060)
    # Slip thresholds: where the tire curve's force reaches the configured fraction of its peak.
    curve = c.tire_curve
    for params, section in ((c.abs_tractor, RAW['abs']['tractor']), (c.abs_trailer, RAW['abs']['trailer'])):
        for which, slips in (('hold', params.hold_slip), ('dump', params.dump_slip)):
            for pos, slip in slips.items():
                assert longitudinal_force_coefficient(slip, curve) == pytest.approx(
                    section[f'{which}_force_fraction'][pos], abs=1e-9)
    # The ECU's chamber model uses the chambers' own time constants.
    assert c.abs_trailer.chamber_tau['trailer'] == (c.chambers['trailer'].tau_rising,
                                                    c.chambers['trailer'].tau_falling)
    assert c.abs_tractor.source_address == 0x0B and c.abs_trailer.source_address == 0xC8
    assert c.abs_tractor.sensor_spn == (789, 790, 791, 792)


def test_ecbs_disc_values():
    c = load_brake_config('ecbs_disc')
    assert c.tractor_control == 'ecbs'
    assert c.fits['steer'].name == 'disc' and c.fits['drive'].name == 'disc'
    assert c.fits['trailer'].name == 'trailer_drum'
    assert c.transport_delay == {'steer': 0.0, 'drive': 0.0, 'trailer': 0.300}
    assert c.hysteresis_width['tractor'] == pytest.approx(83.3 * NM_PER_FTLB)
    assert c.hysteresis_width['trailer'] == pytest.approx(416.7 * NM_PER_FTLB)
    widths = c.hub_hysteresis()
    assert widths.shape == (10,) and np.all(widths[6:] == widths[6]) and widths[0] < widths[6]


def test_load_from_path(tmp_path):
    data = copy.deepcopy(RAW)
    data['configurations'] = {'only': data['configurations']['air_drum']}
    f = tmp_path / 'mine.yaml'
    f.write_text(yaml.safe_dump(data))
    assert load_brake_config(f).name == 'only'
    f2 = tmp_path / 'both.yaml'
    f2.write_text(yaml.safe_dump(RAW))
    assert load_brake_config(f2, 'ecbs_disc').name == 'ecbs_disc'
    with pytest.raises(ConfigError, match='choose one configuration'):
        load_brake_config(f2)


def mutate(path: list, value):
    data = copy.deepcopy(RAW)
    d = data
    for k in path[:-1]:
        d = d[k]
    if value is KeyError:
        del d[path[-1]]
    else:
        d[path[-1]] = value
    return data


@pytest.mark.parametrize('path,value,match', [
    (['pressure', 'pushout_psi'], 30.0, 'pushout < linear_limit'),
    (['pressure', 'reservoir_psi'], 'lots', 'must be a positive number'),
    (['brake_fits', 'disc'], [[1, 2, 3], [4, 5, 6]], '3 rows'),
    (['chambers', 'steer', 'tau_rising_s'], -0.2, 'positive'),
    (['chambers', 'drive', 'tau_falling_s'], KeyError, 'missing required key'),
    (['configurations', 'air_drum', 'brakes', 'steer'], 'magic_drum', 'unknown brake fit'),
    (['configurations', 'ecbs_disc', 'chambers', 'drive'], 'big', 'unknown chamber'),
    (['configurations', 'air_drum', 'tractor_control'], 'hydraulic', 'one of pneumatic, ecbs'),
    (['configurations', 'air_drum', 'transport_delay_s', 'drive'], -0.06, 'non-negative'),
    (['configurations', 'air_drum', 'hystersis_ft_lb'], 3, 'unknown key'),
    (['abs', 'tractor', 'hold_force_fraction', 'steer'], 0.99, 'must be below dump_force_fraction'),
    (['abs', 'trailer', 'dump_force_fraction', 'trailer'], 1.5, r'in \(0, 1\]'),
    (['abs', 'tractor', 'hold_force_fraction'], {'steer': 0.9}, 'exactly the positions drive, steer'),
    (['abs', 'tractor', 'reference', 'decel_window_s'], KeyError, 'missing required key'),
    (['abs', 'trailer'], KeyError, 'missing required key'),
    (['longitudinal_tire', 'peak_slip'], 2.0, 'longitudinal_tire.peak_slip'),
    (['longitudinal_tire', 'slip_stiffness'], 0.5, 'no well-shaped curve'),
    (['chambers'], {}, 'at least one chamber'),
    (['abs', 'tractor', 'sensor_spn'], [789, 790], 'list of 4 SPNs'),
    (['abs', 'tractor', 'sensor_spn'], [789, 790, 791, 2 ** 19], r'\[3\] must be'),
    (['abs', 'tractor', 'source_address'], 254, r'in \[0, 253\]'),
    (['abs', 'tractor', 'computation_lag_periods'], 1.5, 'non-negative integer'),
    (['abs', 'trailer', 'reference', 'decel_min_g'], 2.0, 'must not exceed'),
])
def test_invalid_config_names_key_and_problem(path, value, match):
    with pytest.raises(ConfigError, match=match) as exc:
        parse_brake_config(mutate(path, value), 'brakes.yaml', 'air_drum')
    assert str(exc.value).startswith('brakes.yaml: ')


def test_unknown_configuration_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match='no configuration'):
        load_brake_config('drum_magic')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('pressure: [1, 2\n')
    with pytest.raises(ConfigError, match='bad.yaml') as exc:
        load_brake_config(bad, 'air_drum')
    assert 'line' in str(exc.value)
    with pytest.raises(ConfigError, match='no such file'):
        load_brake_config(tmp_path / 'missing.yaml')

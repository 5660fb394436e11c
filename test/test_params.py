"""Vehicle parameter files: the published set, the derived empty set, and every kind of error."""
from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from jackknife_ros.common.config import ConfigError
from jackknife_ros.vehicle.params import (
    GRAVITY,
    check_static_balance,
    load_vehicle,
    static_loads_from_statics,
)
from jackknife_ros.vehicle.tire import axle_cornering_stiffness

CONFIG = Path(__file__).resolve().parent.parent / 'config'
BLOCKS = [(1928.0, 2.0)] * 2 + [(1928.0, 11.0)] * 3


def test_half_gvw_matches_table_5_2(half_gvw):
    p = half_gvw
    assert (p.m1, p.m2, p.J1, p.J2) == (8812.0, 16484.0, 46100.0, 452010.0)
    assert p.b2 == 5.452  # the corrected value (spec §1.1), not the printed 4.452
    assert p.cornering_stiffness == (3.8193e5, 3.6669e5, 3.6669e5, 4.4072e5, 4.4072e5)
    # The 3-axle lumping of Table 5.1 follows from the 5-axle geometry.
    assert p.h == pytest.approx(2.539)
    assert p.trailer_wheelbase - p.d == pytest.approx(3.760)


def test_half_gvw_static_loads_balance(half_gvw):
    res = check_static_balance(half_gvw)
    assert max(abs(v) for v in res.values()) < 0.004  # spec: within 0.3 %
    # Our statics with load-equalising tandems reproduce the published loads.
    loads, kingpin = static_loads_from_statics(half_gvw)
    np.testing.assert_allclose(loads, half_gvw.static_axle_loads, rtol=0.005)
    assert kingpin == pytest.approx(half_gvw.kingpin_load, rel=0.003)


def test_empty_is_derived_from_half_gvw(half_gvw, empty_vehicle):
    e, h = empty_vehicle, half_gvw
    m_blocks = sum(m for m, _ in BLOCKS)
    assert e.m2 == pytest.approx(h.m2 - m_blocks)
    assert e.m1 == h.m1 and e.J1 == h.J1 and e.a == h.a  # tractor unchanged
    # Adding the blocks back reproduces the half-GVW trailer's first and second moments.
    first = e.m2 * e.d + sum(m * x for m, x in BLOCKS)
    assert first / h.m2 == pytest.approx(h.d, rel=1e-12)
    second = e.J2 + e.m2 * (e.d - h.d) ** 2 + sum(m * (x - h.d) ** 2 for m, x in BLOCKS)
    assert second == pytest.approx(h.J2, rel=1e-12)
    # Static loads balance the lighter trailer: total equals the weight.
    assert sum(e.static_axle_loads) == pytest.approx((e.m1 + e.m2) * GRAVITY, rel=1e-9)
    assert e.heights.cg_trailer == 1.25
    # Lighter axles corner less stiffly, by the tire model's load sensitivity.
    ratio = np.array(e.cornering_stiffness) / np.array(h.cornering_stiffness)
    tire_ratio = (axle_cornering_stiffness(e.static_axle_loads)
                  / axle_cornering_stiffness(h.static_axle_loads))
    np.testing.assert_allclose(ratio, tire_ratio, rtol=1e-12)
    assert ratio[3] < 0.6 and 0.95 < ratio[0] < 1.0


def test_lookup_by_name_and_by_path(half_gvw):
    assert load_vehicle('half_gvw') == load_vehicle(CONFIG / 'vehicle_half_gvw.yaml')
    assert load_vehicle('vehicle_empty.yaml').name == 'empty'


def _write(tmp_path: Path, text: str, name: str = 'v.yaml') -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def _half_gvw_text(**replace: str) -> str:
    text = (CONFIG / 'vehicle_half_gvw.yaml').read_text()
    for key, line in replace.items():
        lines = [ln for ln in text.splitlines() if not ln.startswith(f'{key}:')]
        if line:
            lines.append(line)
        text = '\n'.join(lines) + '\n'
    return text


@pytest.mark.parametrize('replace, key, words', [
    ({'m1': 'm1: -8812'}, 'm1', 'must be a number in (0, 100000] (kg), got -8812'),
    ({'m1': 'm1: 8812e3'}, 'm1', 'in (0, 100000] (kg)'),
    ({'m2': 'm2: heavy'}, 'm2', 'must be a number'),
    ({'J2': ''}, 'J2', 'missing'),
    ({'b2': 'b2: 4.0'}, 'b2', 'behind the lead drive axle'),
    ({'f2': 'f2: 10.0'}, 'f2', 'behind the lead trailer axle'),
    ({'zeta': 'zeta: 1.0'}, 'zeta', 'unknown key'),
    ({'C1': 'C1: .nan'}, 'C1', 'finite'),
    ({'d': 'd: true'}, 'd', 'must be a number'),
])
def test_config_errors_name_file_key_and_problem(tmp_path, replace, key, words):
    path = _write(tmp_path, _half_gvw_text(**replace))
    with pytest.raises(ConfigError) as err:
        load_vehicle(path)
    msg = str(err.value)
    assert str(path) in msg and key in msg and words in msg, msg
    assert err.value.key.endswith(key)


def test_unbalanced_static_loads_rejected(tmp_path):
    text = _half_gvw_text().replace('axles: [51273.0,', 'axles: [61273.0,')
    with pytest.raises(ConfigError, match='static_loads: loads do not balance'):
        load_vehicle(_write(tmp_path, text))


def test_nested_section_errors(tmp_path):
    text = _half_gvw_text().replace('tires_per_axle: [2, 4, 4, 4, 4]', 'tires_per_axle: [2, 4, 4]')
    with pytest.raises(ConfigError, match=r'tires\.tires_per_axle: must be a list of 5 integers'):
        load_vehicle(_write(tmp_path, text))
    text = _half_gvw_text().replace('  kingpin: 1.20', '  kingpin: 1.20\n  roof: 4.0')
    with pytest.raises(ConfigError, match=r'heights\.roof: unknown key'):
        load_vehicle(_write(tmp_path, text))


def test_invalid_yaml_names_the_line(tmp_path):
    path = _write(tmp_path, 'm1: 8812\nm2: [unclosed\n')
    with pytest.raises(ConfigError, match=r'v\.yaml.*not valid YAML at line'):
        load_vehicle(path)
    with pytest.raises(ConfigError, match='must be a mapping'):
        load_vehicle(_write(tmp_path, '- 1\n- 2\n', 'list.yaml'))
    with pytest.raises(ConfigError, match='no such file'):
        load_vehicle(tmp_path / 'absent.yaml')


def test_derived_file_errors(tmp_path):
    (tmp_path / 'base.yaml').write_text(_half_gvw_text())
    bad_ref = _write(tmp_path, 'derive_from: nowhere.yaml\nremove_payload: [{mass: 1, x_behind_kingpin: 1}]\n',
                     'd1.yaml')
    with pytest.raises(ConfigError, match="derive_from: file 'nowhere.yaml' not found"):
        load_vehicle(bad_ref)
    too_heavy = _write(tmp_path, 'derive_from: base.yaml\nremove_payload: [{mass: 20000, x_behind_kingpin: 5}]\n',
                       'd2.yaml')
    with pytest.raises(ConfigError, match='remove_payload: payload'):
        load_vehicle(too_heavy)
    missing = _write(tmp_path, 'derive_from: base.yaml\nremove_payload: [{mass: 100}]\n', 'd3.yaml')
    with pytest.raises(ConfigError, match=r'remove_payload\[0\]\.x_behind_kingpin: missing'):
        load_vehicle(missing)
    cycle = _write(tmp_path, 'derive_from: d4.yaml\nremove_payload: [{mass: 1, x_behind_kingpin: 1}]\n',
                   'd4.yaml')
    with pytest.raises(ConfigError, match='too deep'):
        load_vehicle(cycle)


def test_yaml_1_2_floats_are_numbers(tmp_path):
    # PyYAML alone reads 3.8193e5 as a string; the project's loader must not.
    text = _half_gvw_text(C1='C1: 3.8193e5')
    assert load_vehicle(_write(tmp_path, text)).C1 == 3.8193e5

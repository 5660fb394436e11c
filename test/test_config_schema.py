"""The declarative configuration schema: one declaration per value, checked against the YAML files
and the README tables."""
from __future__ import annotations

import importlib
import math
import re
import runpy
import typing
from dataclasses import dataclass, fields

import pytest
from conftest import CONFIG, REPO

# Import list: alike in other modules importing the same names (a deliberate pair, not logic).
from jackknife_ros.common.config import (
    Config,
    ConfigError,
    entries,
    read_config_yaml,
    required,
    section,
    setting,
)
from jackknife_ros.common.config_tables import documented
from jackknife_ros.common.numbers import bounds_text, number_problem
from jackknife_ros.mitigation.config import GroupTuning, StabilityConfig
from jackknife_ros.observer.config import ObserverConfig
from jackknife_ros.observer.faults import SensorCheckConfig
from jackknife_ros.observer.warning import WarningConfig
from jackknife_ros.vehicle.params import DerivedVehicle, Heights, PointMass, TireFitment, VehicleParams, load_vehicle
from sim_nodes.brakes.abs_controller import AbsTuning
from sim_nodes.brakes.config import BrakeSetup, BrakesFile, read_brakes_file
from sim_nodes.brakes.pneumatics import ChamberParams, TreadleTimes
from sim_nodes.brakes.torque import PressureLimits
from sim_nodes.plant.config import PlantConfig
from sim_nodes.plant.longitudinal_tire import CurveTargets
from sim_nodes.scenarios import (
    BrakingSpec,
    LaneChangeSpec,
    MatrixOverride,
    MatrixSpec,
    RoadSpec,
    Scenario,
    ScenarioFile,
    SegmentSpec,
    SteeringSpec,
    load_scenarios,
)
from sim_nodes.world.driver import DriverConfig
from sim_nodes.world.sensors import ChannelSpec, SensorConfig

GENERATOR = runpy.run_path(str(REPO / 'docs' / 'gen_parameter_tables.py'))

#: Each schema whose defaults a YAML file states in full, with that file.
DEFAULT_FILES = [(ObserverConfig, 'observer.yaml'), (PlantConfig, 'plant.yaml'),
                 (StabilityConfig, 'stability.yaml')]
ALL_SCHEMAS = [ObserverConfig, WarningConfig, SensorCheckConfig, VehicleParams, TireFitment, Heights, PointMass, PlantConfig,
               Scenario, RoadSpec, SegmentSpec, LaneChangeSpec, SteeringSpec, BrakingSpec, DriverConfig,
               ScenarioFile, MatrixSpec, MatrixOverride,
               SensorConfig, ChannelSpec, StabilityConfig, GroupTuning, BrakesFile, PressureLimits, TreadleTimes,
               ChamberParams, BrakeSetup, AbsTuning, CurveTargets, DerivedVehicle]
#: Every configuration file (glob under config/) with the README table that documents it; a new
#: file needs a schema and a table before it ships.
CONFIG_FILES = {'brakes.yaml': 'brakes.yaml', 'observer.yaml': 'observer.yaml', 'plant.yaml': 'plant.yaml',
                'stability.yaml': 'stability.yaml', 'vehicle_*.yaml': 'vehicle', 'scenarios/*.yaml': 'scenario'}
#: Schemas whose file gives every declared key (entries: at least one name each), with that file.
COMPLETE_FILES = [(BrakesFile, 'brakes.yaml'), (ObserverConfig, 'observer.yaml'), (PlantConfig, 'plant.yaml'),
                  (StabilityConfig, 'stability.yaml'), (VehicleParams, 'vehicle_half_gvw.yaml')]
#: Schemas of files that give some of the declared keys.
PARTIAL_FILES = [(DerivedVehicle, 'vehicle_empty.yaml'), (DerivedVehicle, 'vehicle_gvw.yaml')]
#: Plain (undeclared) fields: filled by the loader from keys it parses itself (lists, optional
#: blocks), or the file name.
PLAIN_FIELDS = {Scenario: {'road', 'braking', 'driver'},
                RoadSpec: {'segments', 'lane_change', 'curve_start'}}


def _strip(d: dict) -> dict:
    return {k: v for k, v in d.items() if k != 'description'}


@pytest.mark.parametrize('cls, name', DEFAULT_FILES, ids=[n for _, n in DEFAULT_FILES])
def test_yaml_file_states_exactly_the_declared_defaults(cls, name):
    """Every key of the file is declared, every declared key is in the file, with its default."""
    data = _strip(read_config_yaml(CONFIG / name))
    assert data == cls.defaults()


@pytest.mark.parametrize('cls, name', DEFAULT_FILES, ids=[n for _, n in DEFAULT_FILES])
def test_loading_the_file_gives_the_dataclass_defaults(cls, name):
    cfg = cls.from_mapping(read_config_yaml(CONFIG / name), name)
    kw = {'source': name} if 'source' in {f.name for f in fields(cls)} else {}
    assert cfg == cls(**kw)


def test_vehicle_file_gives_every_setting_and_the_documented_defaults():
    """vehicle_half_gvw.yaml is the full reference file: every declared key is in it, and where a
    setting has a default (tires, heights, steering: spec §1.3 assumptions) the file states it."""
    data = _strip(read_config_yaml(CONFIG / 'vehicle_half_gvw.yaml'))
    flat = dict(_flatten(data))
    declared = dict(VehicleParams.all_settings())
    assert set(flat) == set(declared)
    for key, s in declared.items():
        if not s.required and key != 'name':
            assert flat[key] == (list(s.default) if isinstance(s.default, tuple) else s.default), key


def _flatten(d: dict, prefix: str = ''):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _flatten(v, f'{prefix}{k}.')
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                yield from _flatten(x, f'{prefix}{k}[].')
        else:
            yield prefix + k, v


@pytest.mark.parametrize('cls', ALL_SCHEMAS, ids=lambda c: c.__name__)
def test_every_field_is_a_declared_setting_of_the_annotated_type(cls):
    hints = typing.get_type_hints(cls)
    declared = {s.name for s in (*cls.settings(), *cls.sections(), *cls.entries())}
    plain = {f.name for f in fields(cls)} - declared - {'source'}
    assert plain == PLAIN_FIELDS.get(cls, set()), f'{cls.__name__} fields without a declaration'
    for e in cls.entries():
        want = tuple if e.listed else dict
        assert typing.get_origin(hints[e.name]) is want, f'{cls.__name__}.{e.name}: entries are a {want.__name__}'
    for s in cls.settings():
        want = {'bool': bool, 'int': int, 'float': float, 'str': str, 'mapping': dict}.get(s.kind, tuple)
        hint = hints[s.name]
        if s.optional:
            hint = next(a for a in typing.get_args(hint) if a is not type(None))
        assert (typing.get_origin(hint) or hint) is want, f'{cls.__name__}.{s.name}: annotated {hint}, ' \
                                                         f'declared {s.kind}'
        assert s.doc and '\n' not in s.doc and len(s.doc) <= 120, f'{s.name}: one line of doc'


def _instances():
    sc = load_scenarios()['bit-half-mu055-abson-drum-full']
    return [ObserverConfig(), WarningConfig(), SensorCheckConfig(), PlantConfig(), SensorConfig(), DriverConfig(), ChannelSpec(),
            SteeringSpec(), load_vehicle('half_gvw'), load_vehicle('empty'), sc, sc.road, sc.braking,
            read_brakes_file(CONFIG / 'brakes.yaml'), PressureLimits(), TreadleTimes(), CurveTargets()]


@pytest.mark.parametrize('cfg', _instances(), ids=lambda c: type(c).__name__)
def test_defaults_and_shipped_values_are_valid_and_round_trip(cfg):
    cls = type(cfg)
    cfg.validate('<test>')
    plain = {f.name: getattr(cfg, f.name) for f in fields(cls) if f.name in PLAIN_FIELDS.get(cls, ())}
    again = cls.from_mapping(cfg.to_mapping(), '<test>', **plain)
    assert again.to_mapping() == cfg.to_mapping()


def test_readme_tables_are_generated_from_the_schema():
    text = (REPO / 'README.md').read_text(encoding='utf-8')
    assert GENERATOR['render'](text) == text, 'run: python docs/gen_parameter_tables.py'
    for name, (parts, _node, only) in GENERATOR['TABLES'].items():
        for module, cls_name, prefix in parts:
            cls = getattr(importlib.import_module(module), cls_name)
            for key, _s in documented(cls, prefix):
                if only is None:
                    assert f'| `{key}` |' in text, f'{name}: {key} missing from the README'


def test_every_configuration_file_has_a_schema_and_a_readme_table():
    files = {p.relative_to(CONFIG).as_posix() for p in CONFIG.rglob('*.yaml')}
    for path in files:
        globs = [g for g in CONFIG_FILES if re.fullmatch(re.escape(g).replace(r'\*', '[^/]*'), path)]
        assert len(globs) == 1, f'config/{path}: no schema claims it (add it to CONFIG_FILES)'
    for glob, table in CONFIG_FILES.items():
        assert table in GENERATOR['TABLES'], f'{glob}: no README table'
        assert any(re.fullmatch(re.escape(glob).replace(r'\*', '[^/]*'), p) for p in files), f'{glob}: no file'


def _patterns(cls) -> dict[str, re.Pattern]:
    """Documented key -> regex of the file keys it stands for (``<name>`` any name, ``{a,b}`` one of them)."""
    def rx(key: str) -> re.Pattern:
        out = re.escape(key)
        out = re.sub(r'<[^>]+>', '[^.]+', out)
        out = re.sub(r'\\\{([^}]*)\\\}', lambda m: '(' + m.group(1).replace(',', '|') + ')', out)
        return re.compile(out)
    return {key: rx(key) for key, _s in documented(cls)}


def _declarations_used(cls, name: str) -> set[str]:
    """The declarations the file's values match, each value matching exactly one."""
    flat = dict(_flatten(_strip(read_config_yaml(CONFIG / name))))
    patterns = _patterns(cls)
    used = set()
    for key in flat:
        hits = [k for k, p in patterns.items() if p.fullmatch(key)]
        assert len(hits) == 1, f'{name}: {key} matches {hits or "no declaration"}'
        used.update(hits)
    return used


@pytest.mark.parametrize('cls, name', COMPLETE_FILES, ids=[n for _, n in COMPLETE_FILES])
def test_every_key_of_the_file_is_declared_and_every_declaration_is_used(cls, name):
    """Each value of the file matches exactly one declaration, and each declaration (each
    name pattern included) has at least one value in the file."""
    unused = set(_patterns(cls)) - _declarations_used(cls, name)
    assert not unused, f'{name}: declared but not in the file: {sorted(unused)}'


@pytest.mark.parametrize('cls, name', PARTIAL_FILES, ids=[n for _, n in PARTIAL_FILES])
def test_every_key_of_a_derived_file_is_declared(cls, name):
    assert _declarations_used(cls, name)


def test_brakes_file_states_the_declared_defaults():
    """Where brakes.yaml's schema has a default (pressure, treadle, tire curve), the file says it."""
    flat = dict(_flatten(_strip(read_config_yaml(CONFIG / 'brakes.yaml'))))
    with_default = {k: s for k, s in documented(BrakesFile) if not s.required and not re.search('[<{]', k)}
    assert with_default
    for key, s in with_default.items():
        assert flat[key] == (list(s.default) if isinstance(s.default, tuple) else s.default), key


def test_a_stale_readme_table_is_detected():
    text = (REPO / 'README.md').read_text(encoding='utf-8')
    stale = text.replace('| `ekf.gate_nis` | `10.83` |', '| `ekf.gate_nis` | `9.21` |')
    assert stale != text and GENERATOR['render'](stale) == text


# --------------------------------------------------------------------------------------------------
# the validator and the loader
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize('value, kw, problem', [
    ('fast', {'gt': 0}, "must be a positive number, got 'fast'"),
    (True, {}, 'must be a number, got True'),
    (math.nan, {}, 'finite'),
    (math.inf, {'ge': 0}, 'finite'),
    (1e300, {'le': 1e3}, '≤ 1000, got 1e+300'),
    (0, {'gt': 0}, 'positive'),
    (-1, {'gt': -1}, 'must be a number > -1, got -1'),
    (2.5, {'integer': True}, 'integer'),
    (-1, {'integer': True, 'ge': 0}, 'must be a non-negative integer, got -1'),
    (0, {'integer': True, 'ge': 1}, 'must be an integer ≥ 1, got 0'),
    (1.5, {'gt': 0, 'le': 1}, 'in (0, 1]'),
])
def test_number_rejects_with_what_is_allowed(value, kw, problem):
    assert problem in number_problem(value, **kw)


def test_number_accepts_what_is_allowed():
    assert number_problem(3, gt=0) is None and number_problem(3, integer=True) is None
    assert number_problem(1.0, gt=0, le=1) is None and number_problem(0, ge=0) is None


def test_bounds_text():
    assert bounds_text(gt=0) == '> 0' and bounds_text(ge=0, le=1) == 'in [0, 1]'
    assert bounds_text() == '' and bounds_text(lt=5) == '< 5'


@dataclass(frozen=True)
class _Inner(Config):
    angle: float = setting(10.0, 'deg', 'an angle', key='angle_deg', gt=0, le=90, scale=math.pi / 180)


@dataclass(frozen=True)
class _Outer(Config):
    count: int = setting(3, '', 'a count', ge=1)
    gain: float = setting(0.5, '', 'a gain', key='loop.gain', ge=0, le=1)
    names: tuple[str, ...] = setting(('a',), '', 'names', kind='strings')
    inner: _Inner = section(_Inner, 'inner', 'nested')
    source: str = '<defaults>'

    def relation_problems(self):
        if self.count > 5 and self.gain > 0.9:
            yield 'loop.gain', 'must be ≤ 0.9 with count > 5'


def test_loader_reads_nested_keys_units_and_sections():
    c = _Outer.from_mapping({'count': 4, 'loop': {'gain': 1}, 'inner': {'angle_deg': 45},
                             'names': ['x', 'y'], 'description': 'free text'}, 's.yaml')
    assert c.count == 4 and c.gain == 1.0 and c.names == ('x', 'y') and c.source == 's.yaml'
    assert c.inner.angle == pytest.approx(math.pi / 4)
    assert c.to_mapping()['inner']['angle_deg'] == pytest.approx(45)
    assert _Outer.defaults() == {'count': 3, 'loop': {'gain': 0.5}, 'names': ['a'],
                                 'inner': {'angle_deg': 10.0}}


@dataclass(frozen=True, kw_only=True)
class _Table(Config):
    rows: dict[str, _Inner] = entries(_Inner, label='row')
    weights: dict[str, float] = entries(required('kg', 'a weight', gt=0), label='side', names=('left', 'right'))
    grid: tuple = required('', 'a grid', kind='matrix', shape=(2, 2))


def test_entries_and_matrices_load_convert_round_trip_and_document():
    data = {'rows': {'a': {'angle_deg': 30}, 'b': {}}, 'weights': {'left': 1, 'right': 2.5},
            'grid': [[1, 2], [3, 4]]}
    t = _Table.from_mapping(data, 't.yaml')
    assert t.rows['a'].angle == pytest.approx(math.pi / 6) and t.rows['b'] == _Inner()
    assert t.weights == {'left': 1.0, 'right': 2.5} and t.grid == ((1.0, 2.0), (3.0, 4.0))
    assert _Table.from_mapping(t.to_mapping(), 't.yaml') == t
    assert [k for k, _s in documented(_Table)] == ['rows.<row>.angle_deg', 'weights.{left,right}', 'grid']


@pytest.mark.parametrize('data, key, problem', [
    ({'rows': {}}, 'rows', 'at least one row'),
    ({'rows': {'a': {'angle_deg': 0}}}, 'rows.a.angle_deg', 'in (0, 90]'),
    ({'weights': {'left': 1}}, 'weights.right', 'missing required key'),
    ({'weights': {'left': 1, 'right': 1, 'up': 1}}, 'weights.up', 'unknown key'),
    ({'weights': {'left': 1, 'right': -1}}, 'weights.right', 'positive'),
    ({'grid': [[1, 2]]}, 'grid', 'must be 2 rows of 2 numbers'),
    ({'grid': [[1, 2], [3, 'x']]}, 'grid', '[1][1] must be a number'),
    ({'grid': None}, 'grid', 'must be 2 rows of 2 numbers'),
])
def test_entries_and_matrix_errors_name_the_key(data, key, problem):
    full = {'rows': {'a': {}}, 'weights': {'left': 1, 'right': 1}, 'grid': [[1, 2], [3, 4]]}
    full.update(data)
    with pytest.raises(ConfigError) as ei:
        _Table.from_mapping(full, 't.yaml')
    assert (ei.value.source, ei.value.key) == ('t.yaml', key) and problem in ei.value.problem


def test_missing_entries_are_reported():
    with pytest.raises(ConfigError, match='rows: missing required key'):
        _Table.from_mapping({'weights': {'left': 1, 'right': 1}, 'grid': [[1, 2], [3, 4]]}, 't.yaml')


@pytest.mark.parametrize('data, key, problem', [
    ({'loop': {'gian': 1}}, 'loop.gian', 'unknown key (allowed: gain)'),
    ({'loop': 3}, 'loop', 'must be a mapping'),
    ({'inner': {'angle_deg': 120}}, 'inner.angle_deg', 'in (0, 90] (deg), got 120'),
    ({'inner': []}, 'inner', 'must be a mapping'),
    ({'count': 2.0}, 'count', 'integer'),
    ({'names': 'x'}, 'names', 'list of strings'),
    ({'names': ['x', 3]}, 'names', '[1] must be text'),
    ({'count': 6, 'loop': {'gain': 0.95}}, 'loop.gain', 'with count > 5'),
    ({'bogus': 1}, 'bogus', 'unknown key'),
])
def test_loader_errors_name_the_key_value_and_what_is_allowed(data, key, problem):
    with pytest.raises(ConfigError) as ei:
        _Outer.from_mapping(data, 's.yaml')
    assert (ei.value.source, ei.value.key) == ('s.yaml', key) and problem in ei.value.problem


def test_validate_checks_a_dataclass_built_in_code():
    from dataclasses import replace
    with pytest.raises(ConfigError, match='count'):
        replace(_Outer(), count=0).validate()
    with pytest.raises(ConfigError, match='inner.angle_deg'):
        replace(_Outer(), inner=_Inner(angle=math.pi)).validate()


def test_a_bad_declaration_fails_at_import():
    with pytest.raises(ValueError, match='default'):
        setting(-1.0, 's', 'negative default', gt=0)
    with pytest.raises(TypeError):
        setting([1.0], 's', 'a list is not a default')


@pytest.mark.parametrize('text, problem', [
    (b'a: 1\na: 2\n', "duplicate key 'a' (first at line 1)"),
    (b'a: {b: 1, b: 2}\n', "duplicate key 'b'"),
    (b'a: \xff\xfe\n', 'not UTF-8'),
    (b'a: [1\n', 'not valid YAML'),
])
def test_read_config_yaml_rejects_duplicates_and_bad_encoding(tmp_path, text, problem):
    f = tmp_path / 'x.yaml'
    f.write_bytes(text)
    with pytest.raises(ConfigError) as ei:
        read_config_yaml(f)
    assert ei.value.source == str(f) and ei.value.key == '<file>' and problem in ei.value.problem


def test_merge_keys_may_be_overridden(tmp_path):
    f = tmp_path / 'x.yaml'
    f.write_text('base: &b {p: 1, q: 2}\nrun:\n  <<: *b\n  p: 3\n')
    assert read_config_yaml(f)['run'] == {'p': 3, 'q': 2}

"""Scenario definitions (``config/scenarios/*.yaml``) and their validation.

A file (:class:`ScenarioFile`) holds a list of ``scenarios`` and/or ``matrices``. A matrix
(:class:`MatrixSpec`) expands a ``template`` name over named axis values, each value a set of
dotted-key overrides of ``base``, with optional ``overrides`` for particular combinations (e.g. the
entry speed that depends on load and μ). Every scenario is validated into a :class:`Scenario`;
every error names the file, the scenario (or the matrix) and the key.
"""
from __future__ import annotations

import copy
import itertools
import math
import string
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping

from jackknife_ros.common.config import (
    Config,
    ConfigError,
    check_keys,
    entries,
    mapping,
    read_config_yaml,
    required,
    section,
    setting,
)
from jackknife_ros.common.paths import config_dir
from sim_nodes.world.driver import DriverConfig
from sim_nodes.world.sensors import SensorConfig

PSI = 6894.757293168  # Pa per psi
ABS_MODES = ('on', 'slow', 'off')
TRIGGERS = ('time', 'after_steer', 'peak_lateral_accel')
#: Driver settings a scenario may override (the vehicle file sets the steering ratio).
DRIVER_KEYS = ('handwheel_limit_deg', 'handwheel_rate_limit_deg_s', 'preview_time', 'min_preview', 'lag',
               'steer_gain')
_DEG = math.pi / 180.0


@dataclass(frozen=True)
class SegmentSpec(Config):
    """One piece of road: straight (radius 0), a curve, or a clothoid (spiral) into a curve."""

    length: float = required('m', 'length along the lane centre', gt=0, le=1e5)
    radius: float = setting(0.0, 'm', 'curve radius, left positive; 0 = straight', ge=-1e5, le=1e5)
    spiral: bool = setting(False, '', 'curvature runs linearly from the previous segment\'s to 1/radius')

    def relation_problems(self) -> Iterator[tuple[str, str]]:
        if self.radius != 0 and abs(self.radius) < 5:
            yield 'radius', f'|radius| must be ≥ 5 m (or 0 for straight), got {self.radius:g}'


@dataclass(frozen=True)
class LaneChangeSpec(Config):
    """A lateral offset of the lane, out and back (``road.LateralOffset``)."""

    start: float = required('m', 'path position where it begins', ge=0, le=1e5)
    length: float = required('m', 'its length', gt=0, le=1e4)
    amplitude: float = required('m', 'lateral offset, left positive', ge=-20, le=20)


@dataclass(frozen=True)
class RoadSpec(Config):
    """The lane and its friction. ``segments``: (length m, radius m; 0 = straight, spiral) per
    piece; ``lane_change`` (start, length, amplitude) m or None; ``curve_start`` the path position
    where the first curve begins (reporting)."""

    OTHER_KEYS = frozenset({'segments', 'lane_change'})

    segments: tuple[tuple[float, float, bool], ...]
    mu: float = required('', 'mean road friction coefficient', gt=0, le=1.5)
    lane_width: float = setting(3.66, 'm', 'lane width (wide on a test pad for open-loop steer)', gt=0,
                              le=1000)
    mu_variation: float = setting(0.03, '', 'relative standard deviation of the friction field', ge=0, le=1)
    mu_correlation: float = setting(5.0, 'm', 'correlation length of the friction field', gt=0, le=1e4)
    split_mu_right: float | None = setting(None, '', 'friction under the right wheels (split μ); null: none',
                                           kind='float', gt=0, le=1.5)
    lane_change: tuple[float, float, float] | None = None
    curve_start: float = 0.0


@dataclass(frozen=True)
class SteeringSpec(Config):
    """Lane following by the preview driver, or an open-loop road-wheel steer profile."""

    mode: str = setting('lane', '', "'lane' (preview driver) or 'open_loop'", choices=('lane', 'open_loop'))
    kind: str = setting('step', '', 'open-loop profile', choices=('sine', 'step', 'ramp'))
    amplitude: float = setting(0.0, 'deg', 'open-loop road-wheel steer amplitude', key='amplitude_deg',
                               ge=-45, le=45, scale=_DEG)
    start: float = setting(1.0, 's', 'open-loop profile start', ge=0)
    frequency: float = setting(0.5, 'Hz', 'sine frequency', key='frequency_hz', gt=0, le=20)
    ramp_rate: float = setting(0.0, 'deg/s', 'ramp rate (sine: amplitude ramp)', key='ramp_deg_s', ge=0,
                               le=1000, scale=_DEG)


@dataclass(frozen=True)
class BrakingSpec(Config):
    """The driver's brake application."""

    treadle: float = required('psi', "driver's reference (treadle) pressure, at most the reservoir's",
                              key='treadle_psi', gt=0, le=130, scale=PSI)
    ramp_time: float = required('s', 'treadle ramp time', key='ramp_s', ge=0, le=10)
    trigger: str = required('', 'when the brakes are applied', kind='str', choices=TRIGGERS)
    value: float = setting(1.0, 's or –', 'time (time, after_steer) or fraction of the peak |ay| '
                           '(peak_lateral_accel)', ge=0, le=3600)


@dataclass(frozen=True)
class Scenario(Config):
    """One validated run of ``config/scenarios``; ``speed`` m/s (file: ``speed_kph``)."""

    OTHER_KEYS = frozenset({'road', 'braking', 'driver'})

    name: str = required('', 'unique scenario name', kind='str')
    road: RoadSpec
    speed: float = required('km/h', 'entry speed', key='speed_kph', gt=0, le=200, scale=1 / 3.6)
    duration: float = required('s', 'simulated time', gt=0, le=3600)
    description: str = setting('', '', 'one line, shown by jackknife scenarios')
    vehicle: str = setting('half_gvw', '', 'vehicle file (config/vehicle_<name>.yaml or a path)',
                           allow_empty=False)
    brakes: str = setting('air_drum', '', 'brake configuration in brakes.yaml, or a path', allow_empty=False)
    tractor_abs: str = setting('on', '', 'tractor ABS', key='abs.tractor', choices=ABS_MODES)
    trailer_abs: str = setting('on', '', 'trailer ABS', key='abs.trailer', choices=ABS_MODES)
    speed_mode: str = setting('hold', '', "'hold': the driver holds the entry speed; 'coast'",
                              choices=('hold', 'coast'))
    steering: SteeringSpec = section(SteeringSpec, 'steering', 'steering')
    braking: BrakingSpec | None = None
    sensors: SensorConfig = section(SensorConfig, 'sensors', 'sensor error models')
    wheel_lost_from: dict[int, float] = entries(
        required('s', 'from this time on the hub reports no wheel speed (0..9 = L1 R1 … R5)', ge=0),
        key='faults.wheel_lost', label='hub', names=tuple(range(10)), optional=True)
    source: str = '<memory>'
    tags: tuple[str, ...] = setting((), '', 'labels for jackknife scenarios --tag and the studies',
                                    kind='strings', any_length=True)
    #: Driver overrides (keys of :class:`sim_nodes.world.driver.DriverConfig`, e.g. a yard turn needs
    #: more than the ±240° emergency hand-wheel limit of the highway tests).
    driver: Mapping[str, float] = field(default_factory=dict)


def _set_dotted(d: dict, key: str, value: Any) -> None:
    parts = key.split('.')
    for p in parts[:-1]:
        d = d.setdefault(p, {})
    d[parts[-1]] = copy.deepcopy(value)


def _road(src: str, w: str, road: Any) -> RoadSpec:
    road = mapping(src, f'{w}road', road)
    segs = road.get('segments')
    if not isinstance(segs, list) or not segs:
        raise ConfigError(src, f'{w}road.segments', 'must be a non-empty list of {length, radius, spiral}')
    segments, curve_start, s_acc = [], None, 0.0
    for i, sg in enumerate(segs):
        seg = SegmentSpec.from_mapping(sg, src, prefix=f'{w}road.segments[{i}].')
        if seg.radius != 0 and curve_start is None:
            curve_start = s_acc
        s_acc += seg.length
        segments.append((seg.length, seg.radius, seg.spiral))
    lc = None
    if road.get('lane_change') is not None:
        c = LaneChangeSpec.from_mapping(road['lane_change'], src, prefix=f'{w}road.lane_change.')
        lc = (c.start, c.length, c.amplitude)
    return RoadSpec.from_mapping(road, src, prefix=f'{w}road.', segments=tuple(segments), lane_change=lc,
                                 curve_start=curve_start if curve_start is not None else 0.0)


def _abs_modes(d: Mapping[str, Any]) -> Any:
    """``abs`` with YAML 1.1's bare ``on``/``off`` (read as booleans) turned back into the words."""
    a = d.get('abs')
    if not isinstance(a, Mapping):
        return a
    return {k: ('on' if v is True else 'off' if v is False else v) for k, v in a.items()}


def scenario_from_dict(d: Mapping[str, Any], src: str = '<dict>') -> Scenario:
    """Validate one scenario mapping; errors name the file, the scenario and the key."""
    d = mapping(src, '<scenario>', d)
    name = d.get('name')
    if not isinstance(name, str) or not name:
        raise ConfigError(src, 'name', f'every scenario needs a non-empty text name, got {name!r}')
    w = f'{name}.'
    declared = (*Scenario.settings(), *Scenario.sections(), *Scenario.entries())
    check_keys(src, w, d, {s.key.split('.')[0] for s in declared} | set(Scenario.OTHER_KEYS),
               {'road', 'speed_kph', 'duration'})
    road = _road(src, w, d['road'])
    braking = None
    if d.get('braking') is not None:
        braking = BrakingSpec.from_mapping(d['braking'], src, prefix=f'{w}braking.')
    drv = mapping(src, f'{w}driver', d.get('driver') or {})
    check_keys(src, f'{w}driver.', drv, set(DRIVER_KEYS))
    driver = {k: DriverConfig.setting(k).parse(src, f'{w}driver.{k}', v) for k, v in drv.items()}
    data = {k: v for k, v in d.items() if k not in Scenario.OTHER_KEYS}
    data['abs'] = _abs_modes(d) if 'abs' in d else {}
    if data.get('sensors') is None:
        data.pop('sensors', None)
    return Scenario.from_mapping(data, src, prefix=w, road=road, braking=braking, driver=driver)


@dataclass(frozen=True, kw_only=True)
class MatrixOverride(Config):
    """Dotted keys set in the combinations of a matrix whose axes have the values of ``when``."""

    when: dict[str, str] = entries(required('', 'the value label the axis must have', kind='str'),
                                   label='axis')
    values: dict[str, Any] = required('', 'dotted scenario keys and the values they take there',
                                      key='set', kind='mapping')


@dataclass(frozen=True, kw_only=True)
class MatrixSpec(Config):
    """A grid of scenarios: for every combination of one value per axis, ``base`` with the dotted
    keys of those values set, then those of every override whose ``when`` matches."""

    template: str = required('', 'scenario name; {axis} stands for the value label', kind='str')
    description: str = setting('', '', "scenario description; {axis} stands for the value's text "
                               '(default: its label)')
    base: dict[str, Any] = required('', 'the scenario every combination starts from (no name)',
                                    kind='mapping')
    axes: dict[str, dict[str, Any]] = entries(
        required('', 'value label → the dotted scenario keys it sets; text: how it reads in the '
                 'description', kind='mapping'), label='axis')
    overrides: tuple[MatrixOverride, ...] = entries(MatrixOverride, listed=True, optional=True,
                                                    label='override')

    def relation_problems(self) -> Iterator[tuple[str, str]]:
        for axis, values in self.axes.items():
            if not values:
                yield f'axes.{axis}', 'must name at least one value'
            for label, sets in values.items():
                if sets is not None and not isinstance(sets, Mapping):
                    yield f'axes.{axis}.{label}', f'must be a mapping of dotted scenario keys, got {sets!r}'
        for key in ('template', 'description'):
            try:
                unknown = [f for _, f, _, _ in string.Formatter().parse(getattr(self, key))
                           if f is not None and f not in self.axes]
            except ValueError as exc:
                yield key, f'is not a format text ({exc})'
                continue
            if unknown:
                yield key, f'names an unknown axis {unknown[0]!r} (axes: {", ".join(self.axes)})'
        for i, ov in enumerate(self.overrides):
            for axis, label in ov.when.items():
                if label not in self.axes.get(axis, {}):
                    yield f'overrides[{i}].when.{axis}', f'{label!r} is not a value of an axis {axis!r}'

    def expand(self) -> list[dict]:
        """The plain scenario mappings of every combination (:func:`scenario_from_dict` validates
        each)."""
        names = list(self.axes)
        out = []
        for combo in itertools.product(*[list(self.axes[a].items()) for a in names]):
            d = copy.deepcopy(self.base)
            labels, texts = {}, {}
            for axis, (label, sets) in zip(names, combo):
                labels[axis] = label
                sets = dict(sets or {})
                texts[axis] = str(sets.pop('text', label))
                for k, v in sets.items():
                    _set_dotted(d, k, v)
            if self.description:
                d['description'] = self.description.format(**texts)
            for ov in self.overrides:
                if all(labels[a] == v for a, v in ov.when.items()):
                    for k, v in ov.values.items():
                        _set_dotted(d, k, v)
            d['name'] = self.template.format(**labels)
            d.setdefault('tags', []).extend(f'{a}={labels[a]}' for a in names)
            out.append(d)
        return out


@dataclass(frozen=True, kw_only=True)
class ScenarioFile(Config):
    """A file of ``config/scenarios``: scenarios one by one (:class:`Scenario`) and matrices."""

    scenarios: tuple[dict[str, Any], ...] = entries(
        required('', 'one scenario (the keys of the next table)', kind='mapping'), listed=True,
        optional=True, label='scenario')
    matrices: tuple[MatrixSpec, ...] = entries(MatrixSpec, listed=True, optional=True, label='matrix')

    def raw_scenarios(self) -> list[dict]:
        """The scenario mappings of the file, matrices expanded, in file order (not validated)."""
        return [copy.deepcopy(d) for d in self.scenarios] + [d for m in self.matrices for d in m.expand()]


def scenario_mappings(path: Path) -> list[dict]:
    """The raw scenario mappings of a scenario file (layout checked, matrices expanded)."""
    return ScenarioFile.from_mapping(read_config_yaml(path), str(path)).raw_scenarios()


def load_scenario_file(path: Path) -> list[Scenario]:
    return [scenario_from_dict(d, str(path)) for d in scenario_mappings(path)]


def load_scenarios(directory: Path | None = None) -> dict[str, Scenario]:
    """All scenarios of ``config/scenarios`` by name (names must be unique)."""
    directory = directory or (config_dir() / 'scenarios')
    out: dict[str, Scenario] = {}
    for path in sorted(Path(directory).glob('*.yaml')):
        for sc in load_scenario_file(path):
            if sc.name in out:
                raise ConfigError(str(path), sc.name, f'duplicate scenario name (also in {out[sc.name].source})')
            out[sc.name] = sc
    return out


def get_scenario(name: str, directory: Path | None = None) -> Scenario:
    scenarios = load_scenarios(directory)
    if name not in scenarios:
        close = [n for n in scenarios if name and name in n][:5]
        hint = f'; did you mean {", ".join(close)}?' if close else ''
        raise KeyError(f'no scenario named {name!r}{hint} (`jackknife scenarios` lists them)')
    return scenarios[name]


def resolve_scenario(ref: str, directory: Path | None = None) -> Scenario:
    """The scenario a user names: a name of ``config/scenarios``, or a YAML file in the same schema.

    ``PATH`` — a file holding exactly one scenario (after matrix expansion); ``PATH:NAME`` — one
    scenario of a file holding several (or matrices). A reference is a file when it contains ``/``,
    ends in ``.yaml``/``.yml`` or exists. File problems are :class:`ConfigError` naming the file
    and the key; an unknown name of ``config/scenarios`` is a ``KeyError`` (as :func:`get_scenario`).
    """
    path, name = _file_reference(ref)
    if path is None:
        return get_scenario(ref, directory)
    src = str(path)
    if not path.is_file():
        raise ConfigError(src, '<file>', 'no such scenario file' if not path.exists() else 'not a file')
    found = load_scenario_file(path)
    names = [sc.name for sc in found]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(src, dup[0], 'duplicate scenario name in this file')
    listing = ', '.join(names[:8]) + (' …' if len(names) > 8 else '')
    if name is None:
        if not found:
            raise ConfigError(src, '<root>', 'holds no scenario')
        if len(found) > 1:
            raise ConfigError(src, '<root>', f'holds {len(found)} scenarios ({listing}): name one as {src}:NAME')
        return found[0]
    for sc in found:
        if sc.name == name:
            return sc
    raise ConfigError(src, name, f'no scenario of that name in this file (it holds {listing or "none"})')


def _file_reference(ref: str) -> tuple[Path | None, str | None]:
    """(file, scenario name or None) if ``ref`` names a file, else (None, None)."""
    def is_file_like(s: str) -> bool:
        # Path('') is '.', which exists: an empty reference is a (missing) name, not a file.
        return bool(s) and ('/' in s or s.endswith(('.yaml', '.yml')) or Path(s).exists())
    head, sep, tail = ref.rpartition(':')
    if sep and head and tail and is_file_like(head) and Path(head).exists():
        return Path(head), tail
    return (Path(ref), None) if is_file_like(ref) else (None, None)

"""Scenario definitions (``config/scenarios/*.yaml``) and their validation.

A file holds a list of ``scenarios`` and/or ``matrices``. A matrix expands a ``template`` name over
named axis values, each value a set of dotted-key overrides of ``base``, with optional ``overrides``
for particular combinations (e.g. the entry speed that depends on load and μ). Every scenario is
validated into a :class:`Scenario`; every error names the file, the scenario and the key.
"""
from __future__ import annotations

import copy
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from jackknife_ros.common.paths import config_dir
from jackknife_ros.vehicle.params import ConfigError, _check_keys, read_config_yaml

PSI = 6894.757293168  # Pa per psi
ABS_MODES = ('on', 'slow', 'off')
TRIGGERS = ('time', 'after_steer', 'peak_lateral_accel')
#: Driver settings a scenario may override.
DRIVER_KEYS = ('handwheel_limit_deg', 'handwheel_rate_limit_deg_s', 'preview_time', 'min_preview', 'lag',
               'steer_gain')


@dataclass(frozen=True)
class RoadSpec:
    #: (length m, radius m; 0 = straight, spiral): a spiral segment is a clothoid whose curvature
    #: runs linearly from the previous segment's to 1/radius (a highway curve's transition).
    segments: tuple[tuple[float, float, bool], ...]
    lane_width: float = 3.66
    mu: float = 0.9
    mu_variation: float = 0.03                       # relative standard deviation
    mu_correlation: float = 5.0                      # m
    split_mu_right: float | None = None
    lane_change: tuple[float, float, float] | None = None  # (start s, length, amplitude) m
    curve_start: float = 0.0                         # s where the first curve begins (reporting)


@dataclass(frozen=True)
class SteeringSpec:
    mode: str = 'lane'                  # 'lane' (preview driver) or 'open_loop'
    kind: str = 'step'                  # open loop: 'sine' | 'step' | 'ramp'
    amplitude: float = 0.0              # rad road-wheel
    start: float = 1.0                  # s
    frequency: float = 0.5              # Hz
    ramp_rate: float = 0.0              # rad/s


@dataclass(frozen=True)
class BrakingSpec:
    treadle: float                      # Pa, driver's reference pressure
    ramp_time: float                    # s
    trigger: str = 'time'               # 'time' | 'after_steer' | 'peak_lateral_accel'
    value: float = 1.0                  # s (time, after_steer) or fraction of peak |ay|


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    vehicle: str
    brakes: str
    tractor_abs: str
    trailer_abs: str
    road: RoadSpec
    speed: float                        # m/s entry speed
    speed_mode: str                     # 'hold' | 'coast'
    steering: SteeringSpec
    braking: BrakingSpec | None
    duration: float                     # s
    sensors: Mapping[str, Any] = field(default_factory=dict)
    wheel_lost_from: Mapping[int, float] = field(default_factory=dict)
    source: str = '<memory>'
    tags: tuple[str, ...] = ()
    #: Driver overrides (keys of :class:`sim_nodes.world.driver.DriverConfig`, e.g. a yard turn needs
    #: more than the ±240° emergency hand-wheel limit of the highway tests).
    driver: Mapping[str, float] = field(default_factory=dict)


def _set_dotted(d: dict, key: str, value: Any) -> None:
    parts = key.split('.')
    for p in parts[:-1]:
        d = d.setdefault(p, {})
    d[parts[-1]] = copy.deepcopy(value)


def _num(src: str, where: str, v: Any, positive: bool = True, allow_zero: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(src, where, f'must be a finite number, got {v!r}')
    if positive and (v < 0 or (v == 0 and not allow_zero)):
        raise ConfigError(src, where, f'must be {"non-negative" if allow_zero else "positive"}, got {v}')
    return float(v)


def _check(src: str, where: str, d: Any, allowed: set[str], required: set[str] = frozenset()) -> Mapping:
    if not isinstance(d, Mapping):
        raise ConfigError(src, where, 'must be a mapping')
    _check_keys(src, f'{where}.', d, allowed, required)
    return d


def scenario_from_dict(d: Mapping[str, Any], src: str = '<dict>') -> Scenario:
    """Validate one scenario mapping."""
    name = d.get('name')
    if not isinstance(name, str) or not name:
        raise ConfigError(src, 'name', 'every scenario needs a non-empty string name')
    w = name
    _check(src, w, d, {'name', 'description', 'vehicle', 'brakes', 'abs', 'road', 'speed_kph',
                       'speed_mode', 'steering', 'braking', 'duration', 'sensors', 'faults', 'tags',
                       'driver'},
           {'road', 'speed_kph', 'duration'})
    road = _check(src, f'{w}.road', d['road'], {'segments', 'lane_width', 'mu', 'mu_variation',
                                                'mu_correlation', 'split_mu_right', 'lane_change'},
                  {'segments', 'mu'})
    segs = road['segments']
    if not isinstance(segs, list) or not segs:
        raise ConfigError(src, f'{w}.road.segments', 'must be a non-empty list of {length, radius}')
    segments = []
    curve_start, s_acc = None, 0.0
    for i, sg in enumerate(segs):
        sg = _check(src, f'{w}.road.segments[{i}]', sg, {'length', 'radius', 'spiral'}, {'length'})
        length = _num(src, f'{w}.road.segments[{i}].length', sg['length'])
        radius = _num(src, f'{w}.road.segments[{i}].radius', sg.get('radius', 0.0), positive=False)
        if radius != 0 and abs(radius) < 5:
            raise ConfigError(src, f'{w}.road.segments[{i}].radius', f'|radius| must be ≥ 5 m, got {radius}')
        if radius != 0 and curve_start is None:
            curve_start = s_acc
        spiral = sg.get('spiral', False)
        if not isinstance(spiral, bool):
            raise ConfigError(src, f'{w}.road.segments[{i}].spiral', f'must be true or false, got {spiral!r}')
        s_acc += length
        segments.append((length, radius, spiral))
    lc = None
    if road.get('lane_change') is not None:
        l = _check(src, f'{w}.road.lane_change', road['lane_change'], {'start', 'length', 'amplitude'},
                   {'start', 'length', 'amplitude'})
        lc = (_num(src, f'{w}.road.lane_change.start', l['start'], allow_zero=True),
              _num(src, f'{w}.road.lane_change.length', l['length']),
              _num(src, f'{w}.road.lane_change.amplitude', l['amplitude'], positive=False))
    mu = _num(src, f'{w}.road.mu', road['mu'])
    if mu > 1.5:
        raise ConfigError(src, f'{w}.road.mu', f'must be at most 1.5, got {mu}')
    split = road.get('split_mu_right')
    road_spec = RoadSpec(
        segments=tuple(segments), lane_width=_num(src, f'{w}.road.lane_width', road.get('lane_width', 3.66)),
        mu=mu, mu_variation=_num(src, f'{w}.road.mu_variation', road.get('mu_variation', 0.03), allow_zero=True),
        mu_correlation=_num(src, f'{w}.road.mu_correlation', road.get('mu_correlation', 5.0)),
        split_mu_right=None if split is None else _num(src, f'{w}.road.split_mu_right', split),
        lane_change=lc, curve_start=curve_start if curve_start is not None else 0.0)

    abs_cfg = _check(src, f'{w}.abs', d.get('abs', {}), {'tractor', 'trailer'})
    modes = []
    for unit in ('tractor', 'trailer'):
        m = abs_cfg.get(unit, 'on')
        if m is True:  # YAML 1.1 reads a bare `on` as true
            m = 'on'
        elif m is False:
            m = 'off'
        if m not in ABS_MODES:
            raise ConfigError(src, f'{w}.abs.{unit}', f'must be one of {", ".join(ABS_MODES)}, got {m!r}')
        modes.append(m)

    st = _check(src, f'{w}.steering', d.get('steering', {}), {'mode', 'kind', 'amplitude_deg', 'start',
                                                             'frequency_hz', 'ramp_deg_s'})
    mode = st.get('mode', 'lane')
    if mode not in ('lane', 'open_loop'):
        raise ConfigError(src, f'{w}.steering.mode', f"must be 'lane' or 'open_loop', got {mode!r}")
    kind = st.get('kind', 'step')
    if kind not in ('sine', 'step', 'ramp'):
        raise ConfigError(src, f'{w}.steering.kind', f"must be 'sine', 'step' or 'ramp', got {kind!r}")
    steering = SteeringSpec(
        mode=mode, kind=kind,
        amplitude=math.radians(_num(src, f'{w}.steering.amplitude_deg', st.get('amplitude_deg', 0.0), positive=False)),
        start=_num(src, f'{w}.steering.start', st.get('start', 1.0), allow_zero=True),
        frequency=_num(src, f'{w}.steering.frequency_hz', st.get('frequency_hz', 0.5)),
        ramp_rate=math.radians(_num(src, f'{w}.steering.ramp_deg_s', st.get('ramp_deg_s', 0.0), allow_zero=True)))

    braking = None
    if d.get('braking') is not None:
        b = _check(src, f'{w}.braking', d['braking'], {'treadle_psi', 'ramp_s', 'trigger', 'value'},
                   {'treadle_psi', 'ramp_s', 'trigger'})
        trig = b['trigger']
        if trig not in TRIGGERS:
            raise ConfigError(src, f'{w}.braking.trigger', f'must be one of {", ".join(TRIGGERS)}, got {trig!r}')
        psi = _num(src, f'{w}.braking.treadle_psi', b['treadle_psi'])
        if psi > 130:
            raise ConfigError(src, f'{w}.braking.treadle_psi', f'above reservoir pressure: {psi} psi')
        braking = BrakingSpec(treadle=psi * PSI, ramp_time=_num(src, f'{w}.braking.ramp_s', b['ramp_s'], allow_zero=True),
                              trigger=trig, value=_num(src, f'{w}.braking.value', b.get('value', 1.0), allow_zero=True))
    speed_mode = d.get('speed_mode', 'hold')
    if speed_mode not in ('hold', 'coast'):
        raise ConfigError(src, f'{w}.speed_mode', f"must be 'hold' or 'coast', got {speed_mode!r}")
    drv = _check(src, f'{w}.driver', d.get('driver') or {}, set(DRIVER_KEYS))
    driver = {k: _num(src, f'{w}.driver.{k}', v) for k, v in drv.items()}
    faults = _check(src, f'{w}.faults', d.get('faults', {}), {'wheel_lost'})
    lost = {}
    for hub, t in (faults.get('wheel_lost') or {}).items():
        if not isinstance(hub, int) or not 0 <= hub < 10:
            raise ConfigError(src, f'{w}.faults.wheel_lost', f'hub index must be 0..9, got {hub!r}')
        lost[hub] = _num(src, f'{w}.faults.wheel_lost.{hub}', t, allow_zero=True)
    tags = d.get('tags', [])
    if not isinstance(tags, list) or not all(isinstance(t, str) for t in tags):
        raise ConfigError(src, f'{w}.tags', 'must be a list of strings')
    brakes = d.get('brakes', 'air_drum')
    if not isinstance(brakes, str):
        raise ConfigError(src, f'{w}.brakes', f'must be a configuration name, got {brakes!r}')
    vehicle = d.get('vehicle', 'half_gvw')
    if not isinstance(vehicle, str):
        raise ConfigError(src, f'{w}.vehicle', f'must be a vehicle file name, got {vehicle!r}')
    sensors = d.get('sensors', {}) or {}
    if not isinstance(sensors, Mapping):
        raise ConfigError(src, f'{w}.sensors', 'must be a mapping')
    return Scenario(
        name=name, description=str(d.get('description', '')), vehicle=vehicle, brakes=brakes,
        tractor_abs=modes[0], trailer_abs=modes[1], road=road_spec,
        speed=_num(src, f'{w}.speed_kph', d['speed_kph']) / 3.6, speed_mode=speed_mode,
        steering=steering, braking=braking, duration=_num(src, f'{w}.duration', d['duration']),
        sensors=dict(sensors), wheel_lost_from=lost, source=src, tags=tuple(tags), driver=driver)


def expand_matrix(m: Mapping[str, Any], src: str) -> list[dict]:
    """Expand a matrix block into plain scenario mappings."""
    m = _check(src, 'matrix', m, {'template', 'base', 'axes', 'overrides', 'description'},
               {'template', 'base', 'axes'})
    axes = m['axes']
    if not isinstance(axes, Mapping) or not axes:
        raise ConfigError(src, 'matrix.axes', 'must be a non-empty mapping of axis → values')
    names = list(axes)
    out = []
    for combo in itertools.product(*[list(axes[a].items()) for a in names]):
        d = copy.deepcopy(dict(m['base']))
        labels, texts = {}, {}
        for axis, (label, sets) in zip(names, combo):
            labels[axis] = label
            sets = dict(sets or {})
            # `text`: how this axis value reads in the matrix's description template.
            texts[axis] = str(sets.pop('text', label))
            for k, v in sets.items():
                _set_dotted(d, k, v)
        if m.get('description'):
            try:
                d['description'] = str(m['description']).format(**texts)
            except KeyError as exc:
                raise ConfigError(src, 'matrix.description', f'names an unknown axis {exc}') from None
        for i, ov in enumerate(m.get('overrides', []) or []):
            ov = _check(src, f'matrix.overrides[{i}]', ov, {'when', 'set'}, {'when', 'set'})
            if all(labels.get(a) == v for a, v in ov['when'].items()):
                for k, v in ov['set'].items():
                    _set_dotted(d, k, v)
        try:
            d['name'] = m['template'].format(**labels)
        except KeyError as exc:
            raise ConfigError(src, 'matrix.template', f'names an unknown axis {exc}') from None
        d.setdefault('tags', []).extend(f'{a}={labels[a]}' for a in names)
        out.append(d)
    return out


def load_scenario_file(path: Path) -> list[Scenario]:
    src = str(path)
    data = _check(src, '<root>', read_config_yaml(path) or {}, {'scenarios', 'matrices'})
    raw: list[dict] = list(data.get('scenarios', []) or [])
    for m in data.get('matrices', []) or []:
        raw.extend(expand_matrix(m, src))
    return [scenario_from_dict(d, src) for d in raw]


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
        close = [n for n in scenarios if name in n][:5]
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
        return '/' in s or s.endswith(('.yaml', '.yml')) or Path(s).exists()
    head, sep, tail = ref.rpartition(':')
    if sep and head and tail and is_file_like(head) and Path(head).exists():
        return Path(head), tail
    return (Path(ref), None) if is_file_like(ref) else (None, None)

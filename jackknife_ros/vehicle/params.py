"""Vehicle parameters: typed, validated, loaded from YAML (spec ``models.md`` §1).

A parameter file either lists every field itself (``vehicle_half_gvw.yaml``) or derives a new
configuration from another file by removing or adding point-mass payload (``vehicle_empty.yaml``,
spec §1.2; ``vehicle_gvw.yaml``).
Every error names the file, the key and the problem, so that a typo in a config never turns into a
silently wrong vehicle.

All quantities are SI: kg, kg·m², m, N, N/rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping

from jackknife_ros.common.paths import resolve_config
from jackknife_ros.common.yamlio import YamlError, read_yaml

GRAVITY = 9.80665  # m/s², standard gravity
N_AXLES = 5
#: Axle names front to rear (spec §0).
AXLE_NAMES = ('steer', 'lead_drive', 'trailing_drive', 'lead_trailer', 'trailing_trailer')


class ConfigError(ValueError):
    """A configuration file is invalid; the message names the file, the key and the problem."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source = source
        self.key = key
        self.problem = problem
        super().__init__(f'{source}: {key}: {problem}')


@dataclass(frozen=True)
class TireFitment:
    """Wheels and tires: what the planar observer ignores but a plant needs (spec §1.3)."""

    rolling_radius: float = 0.51      # m, 11R22.5
    hub_inertia_single: float = 11.0  # kg·m², steer hub (one tire)
    hub_inertia_dual: float = 22.0    # kg·m², dual hub (two tires)
    track_steer: float = 2.0          # m
    track_dual: float = 1.85          # m, between dual centres
    tires_per_axle: tuple[int, ...] = (2, 4, 4, 4, 4)


@dataclass(frozen=True)
class Heights:
    """Centre-of-gravity and kingpin heights above ground (spec §1.3, assumptions), m."""

    cg_tractor: float = 1.10
    cg_trailer: float = 1.60
    kingpin: float = 1.20


@dataclass(frozen=True)
class VehicleParams:
    """Five-axle tractor-semitrailer (spec §1.1 names; distances from the steer axle except d, f1, f2).

    ``static_axle_loads`` are the five axle loads standing still on level ground, N, front to rear.
    """

    name: str
    m1: float
    m2: float
    J1: float
    J2: float
    a: float
    b1: float
    b2: float
    c: float
    d: float
    f1: float
    f2: float
    C1: float
    C2: float
    C3: float
    C4: float
    C5: float
    static_axle_loads: tuple[float, float, float, float, float]
    kingpin_load: float
    tires: TireFitment = field(default_factory=TireFitment)
    heights: Heights = field(default_factory=Heights)
    steering_ratio: float = 25.0
    handwheel_limit_deg: float = 240.0
    source: str = '<memory>'

    # Derived geometry (spec §3): lever arms behind the tractor CG and the CG-to-kingpin distance.
    @property
    def h(self) -> float:
        """Tractor CG to kingpin, m."""
        return self.c - self.a

    @property
    def l2(self) -> float:
        """Tractor CG to lead drive axle, m."""
        return self.b1 - self.a

    @property
    def l3(self) -> float:
        """Tractor CG to trailing drive axle, m."""
        return self.b2 - self.a

    @property
    def cornering_stiffness(self) -> tuple[float, float, float, float, float]:
        """Lumped linear cornering stiffness per axle, N/rad."""
        return (self.C1, self.C2, self.C3, self.C4, self.C5)

    @property
    def total_mass(self) -> float:
        return self.m1 + self.m2

    @property
    def tractor_wheelbase(self) -> float:
        """Steer axle to the drive tandem centre, m."""
        return 0.5 * (self.b1 + self.b2)

    @property
    def trailer_wheelbase(self) -> float:
        """Kingpin to the trailer tandem centre, m."""
        return 0.5 * (self.f1 + self.f2)

    def axle_x_tractor(self) -> tuple[float, ...]:
        """Longitudinal position of each axle in the tractor frame at zero articulation, m.

        Positive forward of the tractor CG; the trailer axles are placed behind the kingpin.
        """
        h = self.h
        return (self.a, -self.l2, -self.l3, -(h + self.f1), -(h + self.f2))


_SCALAR_KEYS = ('m1', 'm2', 'J1', 'J2', 'a', 'b1', 'b2', 'c', 'd', 'f1', 'f2',
                'C1', 'C2', 'C3', 'C4', 'C5')
_POSITIVE_KEYS = _SCALAR_KEYS
_LOAD_KEYS = ('axle1', 'axle2', 'axle3', 'axle4', 'axle5', 'kingpin')
_TOP_KEYS = set(_SCALAR_KEYS) | {'name', 'static_loads', 'tires', 'heights', 'steering',
                                 'description', 'derive_from', 'remove_payload', 'add_payload'}
#: Relative force/moment imbalance allowed in given static loads (spec §1.1 quotes ≤ 0.3 %).
STATIC_BALANCE_TOLERANCE = 0.005


def _number(src: str, key: str, value: Any, *, positive: bool = True, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(src, key, f'must be a number, got {value!r}')
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(src, key, f'must be finite, got {value!r}')
    if positive and (v < 0 or (v == 0 and not allow_zero)):
        word = 'non-negative' if allow_zero else 'positive'
        raise ConfigError(src, key, f'must be {word}, got {v:g}')
    return v


def _mapping(src: str, key: str, value: Any) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(src, key, f'must be a mapping, got {type(value).__name__}')
    return value


def _check_keys(src: str, prefix: str, data: Mapping[str, Any], allowed: set[str],
                required: set[str] = frozenset()) -> None:
    for k in data:
        if k not in allowed:
            raise ConfigError(src, f'{prefix}{k}', f'unknown key (allowed: {", ".join(sorted(allowed))})')
    for k in sorted(required):
        if k not in data:
            raise ConfigError(src, f'{prefix}{k}', 'missing required key')


def _dataclass_section(src: str, name: str, data: Any, cls: type) -> Any:
    data = _mapping(src, name, data)
    allowed = {f.name for f in fields(cls)}
    _check_keys(src, f'{name}.', data, allowed)
    kw: dict[str, Any] = {}
    for k, v in data.items():
        if k == 'tires_per_axle':
            if not isinstance(v, (list, tuple)) or len(v) != N_AXLES or not all(
                    isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in v):
                raise ConfigError(src, f'{name}.{k}', f'must be a list of {N_AXLES} positive integers')
            kw[k] = tuple(v)
        else:
            kw[k] = _number(src, f'{name}.{k}', v)
    return cls(**kw)


def check_geometry(p: VehicleParams) -> None:
    """Raise :class:`ConfigError` unless the axle, CG and kingpin positions are consistent."""
    src = p.source
    if not p.b1 < p.b2:
        raise ConfigError(src, 'b2', f'trailing drive axle (b2={p.b2:g} m) must be behind the lead '
                                     f'drive axle (b1={p.b1:g} m)')
    if not p.a < p.b1:
        raise ConfigError(src, 'a', f'tractor CG (a={p.a:g} m) must lie ahead of the drive axles '
                                    f'(b1={p.b1:g} m)')
    if not p.a < p.c <= p.b2:
        raise ConfigError(src, 'c', f'kingpin (c={p.c:g} m) must lie between the tractor CG '
                                    f'(a={p.a:g} m) and the trailing drive axle (b2={p.b2:g} m)')
    if not p.f1 < p.f2:
        raise ConfigError(src, 'f2', f'trailing trailer axle (f2={p.f2:g} m) must be behind the lead '
                                     f'trailer axle (f1={p.f1:g} m)')
    if not p.d < p.f1:
        raise ConfigError(src, 'd', f'trailer CG (d={p.d:g} m) must lie ahead of the trailer axles '
                                    f'(f1={p.f1:g} m)')


def static_loads_from_statics(p: VehicleParams, g: float = GRAVITY) -> tuple[tuple[float, ...], float]:
    """Axle and kingpin loads standing on level ground, N.

    Each tandem is assumed load-equalising (both axles carry the same load, acting at the tandem
    centre), which is what the source's axle loads show (equal drive loads, equal trailer loads).
    """
    trailer_weight = p.m2 * g
    ft = p.trailer_wheelbase
    kingpin = trailer_weight * (ft - p.d) / ft
    trailer_axle = 0.5 * (trailer_weight - kingpin)
    tractor_weight = p.m1 * g
    bt = p.tractor_wheelbase
    # Moments about the drive tandem centre.
    steer = (tractor_weight * (bt - p.a) + kingpin * (bt - p.c)) / bt
    drive_axle = 0.5 * (tractor_weight + kingpin - steer)
    return (steer, drive_axle, drive_axle, trailer_axle, trailer_axle), kingpin


def check_static_balance(p: VehicleParams, g: float = GRAVITY,
                         tolerance: float = STATIC_BALANCE_TOLERANCE) -> dict[str, float]:
    """Check that the static loads balance weight and moments; return the relative residuals.

    Raises :class:`ConfigError` if any residual exceeds ``tolerance``.
    """
    W1, W2, W3, W4, W5 = p.static_axle_loads
    K = p.kingpin_load
    weight = p.total_mass * g
    res = {
        # Vertical force on the whole rig.
        'total_force': (W1 + W2 + W3 + W4 + W5 - weight) / weight,
        # Trailer: moments about the kingpin.
        'trailer_moment': (W4 * p.f1 + W5 * p.f2 - p.m2 * g * p.d) / (p.m2 * g * p.d),
        # Tractor: moments about the steer axle.
        'tractor_moment': (W2 * p.b1 + W3 * p.b2 - p.m1 * g * p.a - K * p.c) / (W2 * p.b1 + W3 * p.b2),
        # Trailer: vertical force.
        'trailer_force': (W4 + W5 + K - p.m2 * g) / (p.m2 * g),
    }
    for key, r in res.items():
        if abs(r) > tolerance:
            raise ConfigError(p.source, 'static_loads',
                              f'loads do not balance ({key} off by {100 * r:.2f} %, '
                              f'allowed {100 * tolerance:.2f} %)')
    return res


def _parse_full(src: str, data: Mapping[str, Any]) -> VehicleParams:
    _check_keys(src, '', data, _TOP_KEYS - {'derive_from', 'remove_payload', 'add_payload'},
                set(_SCALAR_KEYS) | {'static_loads'})
    kw: dict[str, Any] = {k: _number(src, k, data[k]) for k in _SCALAR_KEYS}
    loads = _mapping(src, 'static_loads', data['static_loads'])
    _check_keys(src, 'static_loads.', loads, set(_LOAD_KEYS), set(_LOAD_KEYS))
    axle = tuple(_number(src, f'static_loads.{k}', loads[k]) for k in _LOAD_KEYS[:5])
    kw['static_axle_loads'] = axle
    kw['kingpin_load'] = _number(src, 'static_loads.kingpin', loads['kingpin'])
    if 'tires' in data:
        kw['tires'] = _dataclass_section(src, 'tires', data['tires'], TireFitment)
    if 'heights' in data:
        kw['heights'] = _dataclass_section(src, 'heights', data['heights'], Heights)
    if 'steering' in data:
        st = _mapping(src, 'steering', data['steering'])
        _check_keys(src, 'steering.', st, {'ratio', 'handwheel_limit_deg'})
        if 'ratio' in st:
            kw['steering_ratio'] = _number(src, 'steering.ratio', st['ratio'])
        if 'handwheel_limit_deg' in st:
            kw['handwheel_limit_deg'] = _number(src, 'steering.handwheel_limit_deg',
                                                st['handwheel_limit_deg'])
    name = data.get('name', Path(src).stem)
    if not isinstance(name, str):
        raise ConfigError(src, 'name', f'must be a string, got {name!r}')
    p = VehicleParams(name=name, source=src, **kw)
    check_geometry(p)
    check_static_balance(p)
    return p


@dataclass(frozen=True)
class PointMass:
    """A payload item on the trailer floor: mass (kg) at a distance behind the kingpin (m)."""

    mass: float
    x_behind_kingpin: float


def remove_payload(base: VehicleParams, payload: list[PointMass], name: str,
                   cg_trailer_height: float | None = None, source: str = '<memory>') -> VehicleParams:
    """Derive a lighter configuration by removing point masses from the trailer (spec §1.2).

    Mass and CG follow from the first moment, yaw inertia from the parallel-axis theorem (each
    block is a point mass, so it carries no inertia about its own centre). Static loads come from
    statics. The lumped cornering stiffnesses are rescaled per axle by the ratio of the tire model's
    cornering stiffness at the new and old axle loads, which keeps the calibration of the published
    values (Table 5.2) and follows the tire's load sensitivity.
    """
    m_pay = sum(b.mass for b in payload)
    if base.m2 - m_pay <= 0:
        raise ConfigError(source, 'remove_payload', f'payload ({m_pay:g} kg) is not lighter than the '
                                                    f'trailer ({base.m2:g} kg)')
    return _change_payload(base, payload, -1.0, name, cg_trailer_height, source)


def add_payload(base: VehicleParams, payload: list[PointMass], name: str,
                cg_trailer_height: float | None = None, source: str = '<memory>') -> VehicleParams:
    """Derive a heavier configuration by adding point masses to the trailer; see :func:`remove_payload`."""
    return _change_payload(base, payload, 1.0, name, cg_trailer_height, source)


def _change_payload(base: VehicleParams, payload: list[PointMass], sign: float, name: str,
                    cg_trailer_height: float | None, source: str) -> VehicleParams:
    from jackknife_ros.vehicle.tire import axle_cornering_stiffness  # local: tire imports params

    key = 'add_payload' if sign > 0 else 'remove_payload'
    m2 = base.m2 + sign * sum(b.mass for b in payload)
    d = (base.m2 * base.d + sign * sum(b.mass * b.x_behind_kingpin for b in payload)) / m2
    # Parallel axis: J2(heavy, about its CG) = J2(light) + m2(light)·(d_light − d)² + Σ mi (xi − d)².
    J2 = base.J2 + sign * sum(b.mass * (b.x_behind_kingpin - base.d) ** 2 for b in payload) \
        - m2 * (d - base.d) ** 2
    if J2 <= 0:
        raise ConfigError(source, key, 'this payload leaves a non-positive trailer yaw inertia')
    heights = base.heights if cg_trailer_height is None else replace(base.heights,
                                                                     cg_trailer=cg_trailer_height)
    derived = replace(base, name=name, m2=m2, d=d, J2=J2, heights=heights, source=source)
    loads, kingpin = static_loads_from_statics(derived)
    derived = replace(derived, static_axle_loads=loads, kingpin_load=kingpin)
    old_k = axle_cornering_stiffness(base.static_axle_loads, base.tires.tires_per_axle)
    new_k = axle_cornering_stiffness(loads, base.tires.tires_per_axle)
    C = [Ci * kn / ko for Ci, kn, ko in zip(base.cornering_stiffness, new_k, old_k)]
    derived = replace(derived, C1=C[0], C2=C[1], C3=C[2], C4=C[3], C5=C[4])
    check_geometry(derived)
    check_static_balance(derived)
    return derived


def _parse_derived(src: str, data: Mapping[str, Any], path: Path, depth: int) -> VehicleParams:
    allowed = {'name', 'description', 'derive_from', 'remove_payload', 'add_payload', 'heights'}
    _check_keys(src, '', data, allowed, {'derive_from'})
    changes = [k for k in ('remove_payload', 'add_payload') if k in data]
    if len(changes) != 1:
        raise ConfigError(src, 'remove_payload', 'give exactly one of remove_payload and add_payload')
    key = changes[0]
    base_ref = data['derive_from']
    if not isinstance(base_ref, str):
        raise ConfigError(src, 'derive_from', f'must be a file name, got {base_ref!r}')
    base_path = (path.parent / base_ref) if not Path(base_ref).is_absolute() else Path(base_ref)
    if not base_path.exists():
        raise ConfigError(src, 'derive_from', f'file {base_ref!r} not found next to {path.name}')
    base = _load(base_path, depth + 1)
    items = data[key]
    if not isinstance(items, list) or not items:
        raise ConfigError(src, key, 'must be a non-empty list of {mass, x_behind_kingpin}')
    payload = []
    for i, it in enumerate(items):
        it = _mapping(src, f'{key}[{i}]', it)
        _check_keys(src, f'{key}[{i}].', it, {'mass', 'x_behind_kingpin'},
                    {'mass', 'x_behind_kingpin'})
        payload.append(PointMass(_number(src, f'{key}[{i}].mass', it['mass']),
                                 _number(src, f'{key}[{i}].x_behind_kingpin',
                                         it['x_behind_kingpin'], allow_zero=True)))
    cg_h = None
    if 'heights' in data:
        hs = _mapping(src, 'heights', data['heights'])
        _check_keys(src, 'heights.', hs, {'cg_trailer'})
        if 'cg_trailer' in hs:
            cg_h = _number(src, 'heights.cg_trailer', hs['cg_trailer'])
    name = data.get('name', path.stem)
    if not isinstance(name, str):
        raise ConfigError(src, 'name', f'must be a string, got {name!r}')
    change = remove_payload if key == 'remove_payload' else add_payload
    return change(base, payload, name=name, cg_trailer_height=cg_h, source=src)


def read_config_yaml(path: str | Path) -> Any:
    """Parsed YAML of a configuration file; a read or parse failure is a :class:`ConfigError`
    naming the file (every config loader of the project reads through here)."""
    try:
        return read_yaml(path)
    except YamlError as exc:
        raise ConfigError(str(path), '<file>', str(exc).split(': ', 1)[-1]) from None


def _load(path: Path, depth: int = 0) -> VehicleParams:
    src = str(path)
    if depth > 4:
        raise ConfigError(src, 'derive_from', 'derivation chain too deep (a cycle?)')
    data = read_config_yaml(path)
    if not isinstance(data, Mapping):
        raise ConfigError(src, '<root>', 'must be a mapping of parameter names to values')
    if 'derive_from' in data:
        return _parse_derived(src, data, path, depth)
    return _parse_full(src, data)


def load_vehicle(path: str | Path) -> VehicleParams:
    """Load and validate a vehicle parameter file.

    ``path`` is a file path, or a bare name such as ``half_gvw`` / ``vehicle_empty.yaml`` looked up
    in the package's ``config/`` directory.
    """
    return _load(resolve_config(path, prefix='vehicle_'))


def vehicle_from_dict(data: Mapping[str, Any], source: str = '<dict>') -> VehicleParams:
    """Build a full (non-derived) parameter set from a mapping laid out like the YAML file."""
    return _parse_full(source, data)

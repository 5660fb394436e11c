"""Vehicle parameters: typed, validated, loaded from YAML (spec ``models.md`` §1).

A parameter file either lists every field itself (``vehicle_half_gvw.yaml``) or derives a new
configuration from another file by removing or adding point-mass payload (``vehicle_empty.yaml``,
spec §1.2; ``vehicle_gvw.yaml``).
Every error names the file, the key and the problem, so that a typo in a config never turns into a
silently wrong vehicle.

All quantities are SI: kg, kg·m², m, N, N/rad.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Iterator, Mapping

from jackknife_ros.common.config import (
    Config,
    ConfigError,
    entries,
    find_config,
    read_config_yaml,
    required,
    section,
    setting,
)

GRAVITY = 9.80665  # m/s², standard gravity
N_AXLES = 5
#: Axle names front to rear (spec §0).
AXLE_NAMES = ('steer', 'lead_drive', 'trailing_drive', 'lead_trailer', 'trailing_trailer')


@dataclass(frozen=True)
class TireFitment(Config):
    """Wheels and tires: what the planar observer ignores but a plant needs (spec §1.3)."""

    rolling_radius: float = setting(0.51, 'm', 'tire rolling radius (11R22.5)', gt=0, le=1.5)
    hub_inertia_single: float = setting(11.0, 'kg·m²', 'spin inertia of a single-tire hub (steer)', gt=0,
                                        le=500)
    hub_inertia_dual: float = setting(22.0, 'kg·m²', 'spin inertia of a dual-tire hub', gt=0, le=500)
    track_steer: float = setting(2.0, 'm', 'steer axle track width', gt=0, le=3.5)
    track_dual: float = setting(1.85, 'm', 'track between dual centres', gt=0, le=3.5)
    tires_per_axle: tuple[int, ...] = setting((2, 4, 4, 4, 4), '', 'tires on each axle, front to rear', ge=1,
                                              le=8)


@dataclass(frozen=True)
class Heights(Config):
    """Centre-of-gravity and kingpin heights above ground (spec §1.3, assumptions), m."""

    cg_tractor: float = setting(1.10, 'm', 'tractor CG height', gt=0, le=5)
    cg_trailer: float = setting(1.60, 'm', 'semitrailer CG height', gt=0, le=5)
    kingpin: float = setting(1.20, 'm', 'kingpin (fifth wheel) height', gt=0, le=5)


_MASS = {'gt': 0, 'le': 1e5}          # kg; a 100 t unit is beyond any road vehicle
_INERTIA = {'gt': 0, 'le': 1e8}       # kg·m²
_LENGTH = {'gt': 0, 'le': 30.0}       # m; a 53 ft trailer is 16.2 m
_STIFFNESS = {'gt': 0, 'le': 1e7}     # N/rad per axle; a real axle is 1e5-1e6
_LOAD = {'gt': 0, 'le': 1e6}          # N per axle


@dataclass(frozen=True)
class VehicleParams(Config):
    """Five-axle tractor-semitrailer (spec §1.1 names; distances from the steer axle except d, f1, f2).

    ``static_axle_loads`` are the five axle loads standing still on level ground, N, front to rear.
    """

    m1: float = required('kg', 'tractor mass', **_MASS)
    m2: float = required('kg', 'semitrailer mass', **_MASS)
    J1: float = required('kg·m²', 'tractor yaw inertia about its CG', **_INERTIA)
    J2: float = required('kg·m²', 'semitrailer yaw inertia about its CG', **_INERTIA)
    a: float = required('m', 'steer axle to tractor CG', **_LENGTH)
    b1: float = required('m', 'steer axle to lead drive axle', **_LENGTH)
    b2: float = required('m', 'steer axle to trailing drive axle', **_LENGTH)
    c: float = required('m', 'steer axle to kingpin', **_LENGTH)
    d: float = required('m', 'kingpin to semitrailer CG', **_LENGTH)
    f1: float = required('m', 'kingpin to lead trailer axle', **_LENGTH)
    f2: float = required('m', 'kingpin to trailing trailer axle', **_LENGTH)
    C1: float = required('N/rad', 'steer axle lumped cornering stiffness', **_STIFFNESS)
    C2: float = required('N/rad', 'lead drive axle lumped cornering stiffness', **_STIFFNESS)
    C3: float = required('N/rad', 'trailing drive axle lumped cornering stiffness', **_STIFFNESS)
    C4: float = required('N/rad', 'lead trailer axle lumped cornering stiffness', **_STIFFNESS)
    C5: float = required('N/rad', 'trailing trailer axle lumped cornering stiffness', **_STIFFNESS)
    static_axle_loads: tuple[float, ...] = required('N', 'static axle loads on level ground, front to rear',
                                                    kind='floats', length=N_AXLES, key='static_loads.axles',
                                                    **_LOAD)
    kingpin_load: float = required('N', 'static kingpin load', key='static_loads.kingpin', **_LOAD)
    name: str = setting('', '', 'configuration name (empty: the file name without vehicle_ and .yaml)')
    tires: TireFitment = section(TireFitment, 'tires', 'wheels and tires (spec §1.3, assumptions)')
    heights: Heights = section(Heights, 'heights', 'heights above ground (spec §1.3, assumptions)')
    steering_ratio: float = setting(25.0, '', 'hand wheel : road wheel', key='steering.ratio', gt=1, le=60)
    handwheel_limit_deg: float = setting(240.0, 'deg', 'emergency hand-wheel angle limit',
                                         key='steering.handwheel_limit_deg', gt=0, le=1080)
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


#: Relative force/moment imbalance allowed in given static loads (spec §1.1 quotes ≤ 0.3 %).
STATIC_BALANCE_TOLERANCE = 0.005


def check_geometry(p: VehicleParams) -> None:
    """Raise :class:`ConfigError` unless the axle, CG and kingpin positions are consistent."""
    src = p.source
    # (front, back, field reported, what must hold): each pair in front-to-back order.
    order = (('b1', 'b2', 'b2', 'trailing drive axle (b2={b2:g} m) must be behind the lead drive '
                                'axle (b1={b1:g} m)'),
             ('a', 'b1', 'a', 'tractor CG (a={a:g} m) must lie ahead of the drive axles (b1={b1:g} m)'),
             ('f1', 'f2', 'f2', 'trailing trailer axle (f2={f2:g} m) must be behind the lead trailer '
                                'axle (f1={f1:g} m)'),
             ('d', 'f1', 'd', 'trailer CG (d={d:g} m) must lie ahead of the trailer axles (f1={f1:g} m)'))
    values = {k: getattr(p, k) for k in ('a', 'b1', 'b2', 'c', 'd', 'f1', 'f2')}
    for front, back, key, text in order:
        if not values[front] < values[back]:
            raise ConfigError(src, key, text.format(**values))
    if not p.a < p.c <= p.b2:
        raise ConfigError(src, 'c', f'kingpin (c={p.c:g} m) must lie between the tractor CG '
                                    f'(a={p.a:g} m) and the trailing drive axle (b2={p.b2:g} m)')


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
    p = VehicleParams.from_mapping(data, src)
    if not p.name:
        p = replace(p, name=Path(src).stem.removeprefix('vehicle_'))
    check_geometry(p)
    check_static_balance(p)
    return p


@dataclass(frozen=True)
class PointMass(Config):
    """A payload item on the trailer floor: mass (kg) at a distance behind the kingpin (m)."""

    mass: float = required('kg', 'payload mass', **_MASS)
    x_behind_kingpin: float = required('m', 'its distance behind the kingpin', ge=0, le=_LENGTH['le'])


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


@dataclass(frozen=True, kw_only=True)
class DerivedVehicle(Config):
    """A vehicle file that derives its rig from another file by moving payload (``vehicle_empty.yaml``)."""

    derive_from: str = required('', 'the vehicle file this one changes (a path relative to this file)', kind='str')
    name: str = setting('', '', 'configuration name (empty: the file name without vehicle_ and .yaml)')
    remove_payload: tuple[PointMass, ...] = entries(PointMass, label='point mass', listed=True, optional=True)
    add_payload: tuple[PointMass, ...] = entries(PointMass, label='point mass', listed=True, optional=True)
    cg_trailer_height: float | None = setting(None, 'm', "semitrailer CG height of the new rig; null: the base's",
                                              key='heights.cg_trailer', kind='float', gt=0, le=5)

    def relation_problems(self) -> Iterator[tuple[str, str]]:
        if bool(self.remove_payload) == bool(self.add_payload):
            yield 'remove_payload', 'give exactly one of remove_payload and add_payload'


def _parse_derived(src: str, data: Mapping[str, Any], path: Path, depth: int) -> VehicleParams:
    spec = DerivedVehicle.from_mapping(data, src)
    base_path = path.parent / spec.derive_from
    if not base_path.exists():
        raise ConfigError(src, 'derive_from', f'file {spec.derive_from!r} not found next to {path.name}')
    base = _load(base_path, depth + 1)
    change = remove_payload if spec.remove_payload else add_payload
    return change(base, list(spec.remove_payload or spec.add_payload),
                  name=spec.name or path.stem.removeprefix('vehicle_'), cg_trailer_height=spec.cg_trailer_height,
                  source=src)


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
    return _load(find_config(path, prefix='vehicle_'))

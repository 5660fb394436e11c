"""Stability-controller tuning: :class:`StabilityConfig` and its YAML file (``config/stability.yaml``).

Every value is documented (unit, meaning, why this value) in the YAML file; the defaults here equal
it. A missing key takes the default; an unknown key, a wrong type or a value out of its bounds is a
:class:`~jackknife_ros.vehicle.params.ConfigError` naming the file and the key.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping

from jackknife_ros.can.intervention import AxleGroup
from jackknife_ros.common.paths import resolve_config
from jackknife_ros.vehicle.params import ConfigError, read_config_yaml

CONFIG_NAME = 'stability'
GROUP_KEYS = ('steer', 'drive', 'trailer')


@dataclass(frozen=True)
class GroupTuning:
    """One axle group's thresholds (slips as |κ| fractions of the reference speed; rates 1/s)."""

    lock_slip: float          #: the worst wheel beyond this for ``lock_time`` is a lock
    arm_slip: float           #: ... beyond this for ``arm_time`` while the hitch diverges with its cause
    target_slip: float        #: a limited group's limit falls while its worst wheel slips beyond this
    limit_margin: float       #: limit after a release = this × the pressure at which the wheel broke away
    limit_rise_rate: float    #: relative growth of the limit per second while the wheels roll
    limit_fall_rate: float    #: relative fall of the limit per second beyond ``target_slip``


@dataclass(frozen=True)
class StabilityConfig:
    """Stability-controller tuning, SI (Pa, m/s, s, rad, rad/s)."""

    braking_pressure: float = 1.4e4
    min_speed: float = 5.0
    lock_time: float = 0.06
    arm_time: float = 0.06
    recovered_slip: float = 0.06
    recovered_time: float = 0.03
    limit_initial: float = 0.3
    limit_exit_time: float = 0.6
    divergence_angle: float = math.radians(4.0)
    divergence_rate: float = math.radians(6.0)
    safe_angle: float = math.radians(3.0)
    safe_rate: float = math.radians(3.0)
    safe_time: float = 0.5
    frame_period: float = 0.02
    steer: GroupTuning = field(default_factory=lambda: GroupTuning(0.3, 0.15, 0.08, 0.85, 0.25, 1.5))
    drive: GroupTuning = field(default_factory=lambda: GroupTuning(0.3, 0.15, 0.08, 0.85, 0.25, 1.5))
    trailer: GroupTuning = field(default_factory=lambda: GroupTuning(0.5, 0.3, 0.15, 0.7, 0.1, 1.0))

    def group(self, group: AxleGroup) -> GroupTuning:
        return (self.steer, self.drive, self.trailer)[group]

    def validate(self, src: str = '<StabilityConfig>') -> None:
        """:raises ConfigError: a value out of its bounds (the key named as in the YAML file)."""
        for f in fields(self):
            if f.name in GROUP_KEYS:
                continue
            _positive(src, f.name, getattr(self, f.name))
        for name in GROUP_KEYS:
            g: GroupTuning = getattr(self, name)
            for f in fields(g):
                _positive(src, f'{name}.{f.name}', getattr(g, f.name))
            for k in ('lock_slip', 'arm_slip', 'target_slip', 'limit_margin'):
                if getattr(g, k) >= 1.0:
                    raise ConfigError(src, f'{name}.{k}', f'is a fraction, must be < 1, got {getattr(g, k):g}')
            if not self.recovered_slip < g.target_slip <= g.arm_slip <= g.lock_slip:
                raise ConfigError(src, f'{name}.arm_slip',
                                  'need recovered_slip < target_slip <= arm_slip <= lock_slip')
            if g.limit_fall_rate * self.lock_time >= 1.0:
                raise ConfigError(src, f'{name}.limit_fall_rate', 'must be below 1/lock_time')
        if self.limit_initial >= 1.0:
            raise ConfigError(src, 'limit_initial', 'is a fraction, must be < 1')
        if self.safe_angle > self.divergence_angle or self.safe_rate > self.divergence_rate:
            raise ConfigError(src, 'safe_angle_deg', 'the safe region must lie inside the divergence '
                                                     'thresholds (hysteresis)')


def _positive(src: str, key: str, v: Any) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise ConfigError(src, key, f'must be a positive number, got {v!r}')


#: YAML keys in other units than the dataclass: name → (field, factor).
_UNIT_KEYS = {'divergence_angle_deg': ('divergence_angle', math.pi / 180),
              'divergence_rate_deg_s': ('divergence_rate', math.pi / 180),
              'safe_angle_deg': ('safe_angle', math.pi / 180), 'safe_rate_deg_s': ('safe_rate', math.pi / 180),
              'braking_pressure_kpa': ('braking_pressure', 1e3)}


def _number(src: str, key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(src, key, f'must be a number, got {v!r}')
    return float(v)


def config_from_mapping(data: Mapping[str, Any], src: str) -> StabilityConfig:
    """A validated :class:`StabilityConfig` from the YAML layout (top-level values, one mapping per
    axle group; ``*_deg``/``*_deg_s`` in degrees, ``*_kpa`` in kPa, the rest SI)."""
    if not isinstance(data, Mapping):
        raise ConfigError(src, '<root>', f'must be a mapping, got {type(data).__name__}')
    base = StabilityConfig()
    renamed = {f for f, _ in _UNIT_KEYS.values()}
    plain = {f.name for f in fields(StabilityConfig)} - renamed - set(GROUP_KEYS)
    allowed = plain | set(_UNIT_KEYS) | set(GROUP_KEYS) | {'description'}
    values: dict[str, Any] = {}
    for k, v in data.items():
        if k not in allowed:
            raise ConfigError(src, k, f'unknown key (allowed: {", ".join(sorted(allowed))})')
        if k == 'description':
            continue
        if k in GROUP_KEYS:
            if not isinstance(v, Mapping):
                raise ConfigError(src, k, f'must be a mapping, got {type(v).__name__}')
            names = {f.name for f in fields(GroupTuning)}
            for gk in v:
                if gk not in names:
                    raise ConfigError(src, f'{k}.{gk}', f'unknown key (allowed: {", ".join(sorted(names))})')
            values[k] = replace(getattr(base, k), **{gk: _number(src, f'{k}.{gk}', gv) for gk, gv in v.items()})
        elif k in _UNIT_KEYS:
            name, factor = _UNIT_KEYS[k]
            values[name] = _number(src, k, v) * factor
        else:
            values[k] = _number(src, k, v)
    cfg = replace(base, **values)
    cfg.validate(src)
    return cfg


def load_stability_config(name: str | Path = CONFIG_NAME) -> StabilityConfig:
    """Read ``config/stability.yaml`` (or a file laid out like it)."""
    path = resolve_config(name)
    return config_from_mapping(read_config_yaml(path) or {}, str(path))

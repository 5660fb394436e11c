"""Plant-only parameters (``config/plant.yaml``): what the simulated truck needs beyond the vehicle file."""
from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping

from jackknife_ros.common.config import ConfigError, read_config_yaml
from jackknife_ros.common.paths import resolve_config


@dataclass(frozen=True)
class PlantConfig:
    """Tire transients, resistances, the longitudinal tire curve, body outline and integration.

    Every field is an **assumption** documented in ``config/plant.yaml``.
    """

    relaxation_long: float = 0.3       # m, longitudinal slip relaxation length
    relaxation_lat: float = 0.6        # m, lateral slip relaxation length
    rolling_resistance: float = 0.006  # -, rolling resistance coefficient
    aero_drag_coeff: float = 3.6       # kg/m, ½·ρ·Cd·A of the rig
    long_B: float = 8.2                # longitudinal curve: stiffness factor
    long_C: float = 1.65               # longitudinal curve: shape factor
    long_E: float = 0.0                # longitudinal curve: curvature factor
    friction_slip_exponent: float = 1.0  # -, lateral curve vs road friction (pack_parameters)
    dt: float = 1e-3                   # s, integration step (RK4)
    driver_period: float = 0.01        # s, driver and sensor update period
    cab_back_ahead_of_kingpin: float = 1.9   # m
    cab_half_width: float = 1.25             # m
    cab_length: float = 2.6                  # m
    trailer_front_overhang: float = 0.91     # m, kingpin set-back from the trailer front
    trailer_half_width: float = 1.30         # m
    trailer_length: float = 16.15            # m (53 ft)
    min_speed: float = 0.5                   # m/s, a run ends as 'stopped' below this after braking


def load_plant_config(path: str | Path = 'plant') -> PlantConfig:
    """Load ``config/plant.yaml`` (or a given file); unknown keys and bad values are errors."""
    p = resolve_config(path)
    return plant_config_from_dict(read_config_yaml(p), str(p))


def plant_config_from_dict(data: Mapping[str, Any] | None, src: str = '<dict>') -> PlantConfig:
    if data is None:
        return PlantConfig()
    if not isinstance(data, Mapping):
        raise ConfigError(src, '<root>', 'must be a mapping')
    allowed = {f.name for f in fields(PlantConfig)}
    kw = {}
    for k, v in data.items():
        if k not in allowed:
            raise ConfigError(src, k, f'unknown key (allowed: {", ".join(sorted(allowed))})')
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(src, k, f'must be a number, got {v!r}')
        if k not in ('long_E', 'friction_slip_exponent') and not v > 0:
            raise ConfigError(src, k, f'must be positive, got {v}')
        kw[k] = float(v)
    cfg = PlantConfig(**kw)
    ratio = cfg.driver_period / cfg.dt
    if abs(ratio - round(ratio)) > 1e-9:
        raise ConfigError(src, 'driver_period', f'must be a whole number of steps dt={cfg.dt}')
    return cfg

"""Plant-only parameters (``config/plant.yaml``): what the simulated truck needs beyond the vehicle file."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from jackknife_ros.common.config import Config, find_config, read_config_yaml, setting


@dataclass(frozen=True)
class PlantConfig(Config):
    """Tire transients, resistances, the longitudinal tire curve, body outline and integration.

    Every field is an **assumption**; ``config/plant.yaml`` says where each number comes from.
    """

    # Declarative settings table, one `setting` per value: rows alike by design, not copy-paste.
    relaxation_long: float = setting(0.3, 'm', 'longitudinal slip relaxation length', gt=0, le=5)
    relaxation_lat: float = setting(0.6, 'm', 'lateral slip relaxation length', gt=0, le=5)
    rolling_resistance: float = setting(0.006, '', 'rolling resistance coefficient', ge=0, le=0.1)
    aero_drag_coeff: float = setting(3.6, 'kg/m', '½·ρ·Cd·A of the rig', ge=0, le=50)
    long_B: float = setting(8.2, '', 'longitudinal curve: stiffness factor B', gt=0, le=100)
    long_C: float = setting(1.65, '', 'longitudinal curve: shape factor C', gt=0, le=2)
    long_E: float = setting(0.0, '', 'longitudinal curve: curvature factor E', le=1)
    friction_slip_exponent: float = setting(1.0, '', 'p in Fy(α; μ) = (μ/μ_ref)·F(α·(μ_ref/μ)^p)', ge=0, le=2)
    dt: float = setting(1e-3, 's', 'integration step (RK4)', gt=0, le=0.01)
    driver_period: float = setting(0.01, 's', 'driver and sensor update period (a whole number of dt)', gt=0,
                                   le=0.1)
    cab_back_ahead_of_kingpin: float = setting(1.9, 'm', 'cab back ahead of the kingpin', gt=0, le=10)
    cab_half_width: float = setting(1.25, 'm', 'cab half width', gt=0, le=2)
    cab_length: float = setting(2.6, 'm', 'cab length', gt=0, le=10)
    trailer_front_overhang: float = setting(0.91, 'm', 'kingpin set-back from the trailer front', gt=0, le=5)
    trailer_half_width: float = setting(1.30, 'm', 'trailer half width', gt=0, le=2)
    trailer_length: float = setting(16.15, 'm', 'trailer length (53 ft)', gt=0, le=30)
    min_speed: float = setting(0.5, 'm/s', "a run ends as 'stopped' below this once braking began", gt=0, le=5)

    def relation_problems(self) -> Iterator[tuple[str, str]]:
        ratio = self.driver_period / self.dt
        if abs(ratio - round(ratio)) > 1e-9:
            yield 'driver_period', f'must be a whole number of steps dt={self.dt:g} s'


def load_plant_config(path: str | Path = 'plant') -> PlantConfig:
    """Load ``config/plant.yaml`` (or a given file); unknown keys and bad values are errors."""
    p = find_config(path)
    return PlantConfig.from_mapping(read_config_yaml(p), str(p))

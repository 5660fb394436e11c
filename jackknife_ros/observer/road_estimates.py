"""Online estimates of what the observer's model assumes about the road and the load: the tire-road
friction μ and the rig's mass (the trailer payload), each with its uncertainty (no ROS import).

Friction (:class:`FrictionEstimator`): the tires can never carry less than the rig is using, so the
friction in use, ``√(a_x² + a_y²)/g`` from the filtered accelerations, bounds μ from below. At the
limit it also bounds μ from above: while the rig brakes steadily with both ABS ECUs cycling and
every measured axle slipping in the ABS band (5–30 %), every braked wheel is held near its slip
peak and the rig uses at least ``η·μ`` (``η`` the lowest friction efficiency of a cycling ABS), so
``μ ≤ used/η``. The estimate (a slow random walk from the configured μ, since μ changes along the
road) is kept inside the interval the evidence allows; its σ shrinks to the interval's width. An
ABS that starts cycling while the deceleration still builds says nothing yet (the steady
condition), which kept a μ 0.55 road from being read as 0.2 on the brake-in-turn runs.

Mass (:class:`MassEstimator`): before any wheel slips, all of the brake force reaches the road, so
the rig's deceleration per brake force is its mass, ``m = ΣT/r_w / (a_coast − a_x)``, with the
brake torque from the demand through the chamber lag (the torque fit of
:mod:`jackknife_ros.observer.brake_risk`) and ``a_coast`` the rolling and air resistance seen before
the application. The estimate is reported with its σ; the payload follows as ``m − m_tractor``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Mapping

from jackknife_ros.observer.brake_risk import AXLE_GROUP, BrakeRiskConfig, axle_torque
from jackknife_ros.observer.sensor_frame import ABS_ACTIVE
from jackknife_ros.vehicle.params import ConfigError, VehicleParams

G = 9.80665


@dataclass(frozen=True)
class RoadEstimateConfig:
    """Settings of the friction and mass estimators (``config/observer.yaml`` section ``estimates``)."""

    friction: bool = True
    friction_initial_std: float = 0.2       # σ of the configured μ
    friction_walk: float = 0.02             # 1/√s: how fast μ may change along the road
    friction_min: float = 0.1
    friction_max: float = 1.2
    abs_efficiency: float = 0.7             # the lowest friction used / peak while an ABS cycles
    steady_time: float = 0.3                # s of steady braking at the limit before it bounds μ
    steady_jerk: float = 2.0                # m/s³: |ȧ_x| below this is steady
    min_speed: float = 5.0                  # m/s: below it slips (and ABS cut-outs) say little
    correlated_samples: float = 20.0        # samples a measurement's error stays correlated over
    lower_bound_margin: float = 1.05        # μ ≥ this × the friction in use
    slip_band: tuple[float, float] = (0.05, 0.3)   # |κ| of an axle near its slip peak
    mass: bool = True
    mass_initial_std_fraction: float = 0.3  # σ of the configured rig mass, as a fraction of it
    mass_measurement_std_fraction: float = 0.15
    mass_model_std_fraction: float = 0.25   # σ floor: the brakes' torque is not known better
    mass_min_demand: float = 0.1            # pedal fraction
    mass_settle_time: float = 0.3           # s after the application before the chamber is trusted
    mass_max_slip: float = 0.03             # |κ| beyond which the brake force may not reach the road
    mass_min_decel: float = 0.5             # m/s²

    def validate(self, src: str = '<config>') -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ('friction', 'mass'):
                if not isinstance(v, bool):
                    raise ConfigError(src, f'estimates.{f.name}', f'must be true or false, got {v!r}')
                continue
            vals = v if isinstance(v, tuple) else (v,)
            for x in vals:
                if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or x < 0:
                    raise ConfigError(src, f'estimates.{f.name}', f'must be finite numbers ≥ 0, got {v!r}')
        if not 0 < self.friction_min < self.friction_max:
            raise ConfigError(src, 'estimates.friction_min', 'must satisfy 0 < friction_min < friction_max')
        if not 0 < self.abs_efficiency <= 1:
            raise ConfigError(src, 'estimates.abs_efficiency', 'must be in (0, 1]')
        if len(self.slip_band) != 2 or not self.slip_band[0] < self.slip_band[1]:
            raise ConfigError(src, 'estimates.slip_band', 'must be [low, high] with low < high')
        for name in ('friction_initial_std', 'steady_time', 'correlated_samples',
                     'mass_initial_std_fraction', 'mass_measurement_std_fraction'):
            if not getattr(self, name) > 0:
                raise ConfigError(src, f'estimates.{name}', 'must be positive')


def road_estimate_config_from_mapping(data: Any, src: str) -> RoadEstimateConfig:
    """Parse the ``estimates`` section of ``observer.yaml``."""
    if not isinstance(data, Mapping):
        raise ConfigError(src, 'estimates', f'must be a mapping, got {type(data).__name__}')
    known = {f.name for f in fields(RoadEstimateConfig)}
    kw: dict[str, Any] = {}
    for k, v in data.items():
        if k not in known:
            raise ConfigError(src, f'estimates.{k}', f'unknown key (allowed: {", ".join(sorted(known))})')
        kw[k] = tuple(v) if isinstance(v, list) else v
    cfg = RoadEstimateConfig(**kw)
    cfg.validate(src)
    return cfg


class FrictionEstimator:
    """Tire-road friction μ and its σ (module docstring)."""

    def __init__(self, config: RoadEstimateConfig, mu0: float) -> None:
        self.config = config
        self.mu0 = float(mu0)
        self.reset()

    def reset(self) -> None:
        self.mu = self.mu0
        self.var = self.config.friction_initial_std ** 2
        self.at_limit = False
        self._limit_since = math.nan
        self._ax = math.nan

    @property
    def std(self) -> float:
        return math.sqrt(self.var)

    def update(self, t: float, dt: float, ax: float, ay: float, kappa: tuple, tractor_abs: float,
               trailer_abs: float, braking: bool, speed: float) -> float:
        """One step at time ``t`` with the filtered accelerations (m/s²), the filtered axle slips,
        the ABS states and the forward speed (m/s); returns μ."""
        c = self.config
        if not c.friction:
            return self.mu
        if math.isfinite(dt) and dt > 0:
            self.var = min(self.var + c.friction_walk ** 2 * dt, c.friction_initial_std ** 2)
        used = math.hypot(ax, ay) / G if math.isfinite(ax) and math.isfinite(ay) else math.nan
        jerk = (ax - self._ax) / dt if math.isfinite(self._ax) and math.isfinite(dt) and dt > 0 else math.inf
        self._ax = ax
        if not math.isfinite(used):
            self.at_limit = False
            self._limit_since = math.nan
            return self.mu
        lo, hi = c.slip_band
        slips = [abs(k) for k in kappa if k != 0.0]
        limit = (braking and speed >= c.min_speed and tractor_abs == ABS_ACTIVE and trailer_abs == ABS_ACTIVE and len(slips) >= 3
                 and all(lo <= s <= hi for s in slips) and abs(jerk) <= c.steady_jerk)
        if limit:
            if not math.isfinite(self._limit_since):
                self._limit_since = t
        else:
            self._limit_since = math.nan
        self.at_limit = limit and t - self._limit_since >= c.steady_time - 1e-9
        floor = c.lower_bound_margin * used
        ceiling = used / c.abs_efficiency if self.at_limit else c.friction_max
        if self.mu < floor or self.mu > ceiling:
            # Outside what the evidence allows: to its edge, with σ no wider than the interval.
            self.mu = floor if self.mu < floor else ceiling
            width = max(ceiling - floor, 0.0) if self.at_limit else c.friction_initial_std
            self.var = min(self.var, (0.5 * width) ** 2 + 1e-6)
        self.mu = min(max(self.mu, c.friction_min), c.friction_max)
        return self.mu


class MassEstimator:
    """The rig's mass from its deceleration per brake force (module docstring)."""

    def __init__(self, config: RoadEstimateConfig, brakes: BrakeRiskConfig, params: VehicleParams) -> None:
        self.config = config
        self.brakes = brakes
        self.m0 = float(params.m1 + params.m2)
        self.m_tractor = float(params.m1)
        self.radius = float(params.tires.rolling_radius)
        self.reset()

    def reset(self) -> None:
        self.mass = self.m0
        self.var = (self.config.mass_initial_std_fraction * self.m0) ** 2
        self.samples = 0
        self._applied_at = math.nan
        self._a_coast = math.nan

    @property
    def std(self) -> float:
        return math.sqrt(self.var)

    @property
    def trailer_mass(self) -> float:
        return self.mass - self.m_tractor

    def update(self, t: float, dt: float, demand: float, ax: float, kappa: tuple, tractor_abs: float,
               trailer_abs: float) -> float:
        """One step with the brake demand (fraction), the filtered longitudinal acceleration (m/s²)
        and the filtered axle slips; returns the mass (kg)."""
        c, b = self.config, self.brakes
        if not (c.mass and math.isfinite(ax)):
            return self.mass
        if not (math.isfinite(demand) and demand >= c.mass_min_demand):
            if not (math.isfinite(demand) and demand > b.pushout_fraction):
                self._applied_at = math.nan
                # Resistance while coasting, low-passed over ~1 s.
                a = dt / (1.0 + dt) if math.isfinite(dt) and dt > 0 else 1.0
                self._a_coast = ax if not math.isfinite(self._a_coast) else self._a_coast + a * (ax - self._a_coast)
            return self.mass
        if not math.isfinite(self._applied_at):
            self._applied_at = t
        since = t - self._applied_at
        if since < c.mass_settle_time or tractor_abs == ABS_ACTIVE or trailer_abs == ABS_ACTIVE:
            return self.mass
        if any(abs(k) > c.mass_max_slip for k in kappa):
            return self.mass
        decel = (self._a_coast if math.isfinite(self._a_coast) else 0.0) - ax
        if decel < c.mass_min_decel:
            return self.mass
        lag = 1.0 - math.exp(-max(0.0, since - b.valve_delay) / b.chamber_time_constant)
        force = sum(axle_torque(demand * lag, b.axle_torque_full[g], b) for g in AXLE_GROUP) / self.radius
        z = force / decel
        R = c.correlated_samples * (c.mass_measurement_std_fraction * z) ** 2
        k = self.var / (self.var + R)
        self.mass += k * (z - self.mass)
        self.var = max(self.var * (1.0 - k), (c.mass_model_std_fraction * self.mass) ** 2)
        self.samples += 1
        return self.mass

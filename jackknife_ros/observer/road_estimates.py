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
the application. Only a settled chamber is read (``mass_settle_time`` ≈ valve delay + 3 chamber
time constants): on the rising ramp the modelled and the real chamber differ most, and a full-treadle
stop read there gave a 16.5 t trailer as 25 t. The measured (unfiltered) a_x is used: the 0.1 s
low-pass of the load model would lag the force. A hard stop whose ABS cycles before the chamber
settles gives no sample, and the mass stays the configured one with its prior σ. The estimate is
reported with its σ; the payload follows as ``m − m_tractor``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator

from jackknife_ros.common.config import Config, setting
from jackknife_ros.observer.brake_risk import AXLE_GROUP, BrakeRiskConfig, axle_torque
from jackknife_ros.observer.sensor_frame import ABS_ACTIVE
from jackknife_ros.vehicle.params import VehicleParams

G = 9.80665
_isfinite = math.isfinite
_hypot = math.hypot
_nan = math.nan
_inf = math.inf


@dataclass(frozen=True)
class RoadEstimateConfig(Config):
    """Settings of the friction and mass estimators (``config/observer.yaml`` section ``estimates``)."""

    # Declarative settings table, one `setting` per value: rows alike by design, not copy-paste.
    friction: bool = setting(True, '', 'estimate the road friction online')
    friction_initial_std: float = setting(0.2, '', 'σ of the configured μ', gt=0)
    friction_walk: float = setting(0.02, '1/√s', 'how fast μ may change along the road', ge=0)
    friction_min: float = setting(0.1, '', 'lowest μ the estimate may take', gt=0)
    friction_max: float = setting(1.2, '', 'highest μ the estimate may take', gt=0)
    abs_efficiency: float = setting(0.7, '', 'the lowest friction used / peak while an ABS cycles', gt=0, le=1)
    steady_time: float = setting(0.3, 's', 'steady braking at the limit this long before it bounds μ', gt=0)
    steady_jerk: float = setting(2.0, 'm/s³', '|ȧ_x| below this is steady braking', ge=0)
    min_speed: float = setting(5.0, 'm/s', 'below this slips (and ABS cut-outs) say little', ge=0)
    correlated_samples: float = setting(20.0, '', "samples a measurement's error stays correlated over",
                                        gt=0)
    lower_bound_margin: float = setting(1.05, '', 'μ ≥ this × the friction in use', ge=1)
    slip_band: tuple[float, ...] = setting((0.05, 0.3), '', '|κ| range of an axle near its slip peak',
                                           ge=0, le=1)
    mass: bool = setting(True, '', 'estimate the rig mass (trailer payload) online')
    mass_initial_std_fraction: float = setting(0.3, '', 'σ of the configured rig mass, as a fraction of it',
                                               gt=0)
    mass_measurement_std_fraction: float = setting(0.15, '', 'σ of one mass measurement, as a fraction',
                                                   gt=0)
    mass_model_std_fraction: float = setting(0.25, '', "σ floor: the brakes' torque is not known better",
                                             ge=0)
    mass_min_demand: float = setting(0.1, '', 'pedal fraction from which the mass is measured', ge=0, le=1)
    mass_settle_time: float = setting(0.85, 's', 'after the application before the chamber is trusted', ge=0)
    mass_max_slip: float = setting(0.03, '', '|κ| beyond which the brake force may not reach the road', ge=0)
    mass_min_decel: float = setting(0.5, 'm/s²', 'least braked deceleration that measures the mass', ge=0)

    def relation_problems(self) -> Iterator[tuple[str, str]]:
        if not self.friction_min < self.friction_max:
            yield 'friction_min', 'must be below friction_max'
        if not self.slip_band[0] < self.slip_band[1]:
            yield 'slip_band', 'must be [low, high] with low < high'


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
        if _isfinite(dt) and dt > 0:
            var, var_max = self.var + c.friction_walk ** 2 * dt, c.friction_initial_std ** 2
            self.var = var_max if var_max < var else var
        used = _hypot(ax, ay) / G if _isfinite(ax) and _isfinite(ay) else _nan
        jerk = (ax - self._ax) / dt if _isfinite(self._ax) and _isfinite(dt) and dt > 0 else _inf
        self._ax = ax
        if not _isfinite(used):
            self.at_limit = False
            self._limit_since = math.nan
            return self.mu
        limit = braking and speed >= c.min_speed and tractor_abs == ABS_ACTIVE and trailer_abs == ABS_ACTIVE
        if limit:
            lo, hi = c.slip_band
            slips = [abs(k) for k in kappa if k != 0.0]
            limit = len(slips) >= 3 and all(lo <= s <= hi for s in slips) and abs(jerk) <= c.steady_jerk
        if limit:
            if not _isfinite(self._limit_since):
                self._limit_since = t
        else:
            self._limit_since = _nan
        self.at_limit = limit and t - self._limit_since >= c.steady_time - 1e-9
        floor = c.lower_bound_margin * used
        ceiling = used / c.abs_efficiency if self.at_limit else c.friction_max
        if self.mu < floor or self.mu > ceiling:
            # Outside what the evidence allows: to its edge, with σ no wider than the interval.
            self.mu = floor if self.mu < floor else ceiling
            width = max(ceiling - floor, 0.0) if self.at_limit else c.friction_initial_std
            self.var = min(self.var, (0.5 * width) ** 2 + 1e-6)
        elif self.at_limit:
            # Inside a two-sided interval: σ no wider than it (the walk must not outgrow the evidence).
            self.var = min(self.var, (0.5 * max(ceiling - floor, 0.0)) ** 2 + 1e-6)
        mu, lo, hi = self.mu, c.friction_min, c.friction_max
        mu = lo if lo > mu else mu          # min(max(μ, lo), hi), as Python's min/max order them
        self.mu = hi if hi < mu else mu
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
        self._applied_at = _nan
        self._a_coast = _nan

    @property
    def std(self) -> float:
        return math.sqrt(self.var)

    @property
    def trailer_mass(self) -> float:
        return self.mass - self.m_tractor

    def update(self, t: float, dt: float, demand: float, ax: float, kappa: tuple, tractor_abs: float,
               trailer_abs: float, speed: float) -> float:
        """One step with the brake demand (fraction), the measured longitudinal acceleration (m/s²),
        the filtered axle slips and the forward speed (m/s); returns the mass (kg). Nothing is read
        below ``min_speed``: there the slip ratios say little and the last metres of a stop (ABS
        released, the brakes at standstill friction) read a 16.5 t trailer as 30 t."""
        c, b = self.config, self.brakes
        if not (c.mass and _isfinite(ax)):
            return self.mass
        if not (_isfinite(demand) and demand >= c.mass_min_demand):
            if not (_isfinite(demand) and demand > b.pushout_fraction):
                self._applied_at = _nan
                # Resistance while coasting, low-passed over ~1 s.
                a = dt / (1.0 + dt) if _isfinite(dt) and dt > 0 else 1.0
                self._a_coast = ax if not _isfinite(self._a_coast) else self._a_coast + a * (ax - self._a_coast)
            return self.mass
        if not _isfinite(self._applied_at):
            self._applied_at = t
        since = t - self._applied_at
        if (since < c.mass_settle_time or tractor_abs == ABS_ACTIVE or trailer_abs == ABS_ACTIVE
                or not speed >= c.min_speed):
            return self.mass
        if any(abs(k) > c.mass_max_slip for k in kappa):
            return self.mass
        decel = (self._a_coast if _isfinite(self._a_coast) else 0.0) - ax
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

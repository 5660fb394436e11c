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

import numpy as np

from jackknife_ros.common.config import Config, setting
from jackknife_ros.common.jit import njit
from jackknife_ros.observer.brake_risk import AXLE_GROUP, BrakeRiskConfig
from jackknife_ros.observer.input_kernels import filter_slips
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


def friction_in_use(ax: float, ay: float) -> float:
    """The friction the rig uses, ``√(a_x² + a_y²)/g`` (nan if an acceleration is not finite).
    Computed in Python: ``math.hypot`` need not match a compiled hypot bit for bit."""
    return _hypot(ax, ay) / G if _isfinite(ax) and _isfinite(ay) else _nan


#: Layout of the friction estimator's state vector: μ, its variance, at the limit (1/0), since when
#: the limit condition holds (s), the previous a_x (m/s²).
F_MU, F_VAR, F_AT_LIMIT, F_LIMIT_SINCE, F_AX = range(5)
#: Layout of its settings vector (:meth:`FrictionEstimator.settings`); ``FS_TWO`` is the exponent 2.0.
(FS_ON, FS_WALK_VAR, FS_INITIAL_VAR, FS_INITIAL_STD, FS_MIN_SPEED, FS_SLIP_LO, FS_SLIP_HI, FS_STEADY_JERK,
 FS_STEADY_TIME, FS_MARGIN, FS_EFFICIENCY, FS_MIN, FS_MAX, FS_TWO) = range(14)
#: Layout of the mass estimator's state vector: mass (kg), variance, samples taken, when the brakes
#: were applied (s), the coasting acceleration (m/s²).
M_MASS, M_VAR, M_SAMPLES, M_APPLIED_AT, M_A_COAST = range(5)
(MS_ON, MS_MIN_DEMAND, MS_PUSHOUT, MS_SETTLE, MS_MIN_SPEED, MS_MAX_SLIP, MS_MIN_DECEL,
 MS_CHAMBER_TC, MS_RADIUS, MS_CORRELATED, MS_MEASUREMENT_FRACTION, MS_MODEL_FRACTION, MS_TWO,
 MS_TORQUE) = range(14)   # MS_TORQUE.. MS_TORQUE + 4: full-demand torque of each axle (N·m)
MS_VALVE_DELAY = MS_TORQUE + 5  # .. MS_VALVE_DELAY + 4: each axle's modulator behind the treadle valve (s)
N_FRICTION_STATE, N_FRICTION_SETTINGS, N_MASS_STATE, N_MASS_SETTINGS = 5, FS_TWO + 1, 5, MS_VALVE_DELAY + 5

#: The observer's road bookkeeping (:func:`road_step`) in two vectors, since a compiled call unboxes
#: each array argument (~0.2 µs); :func:`road_views` names the parts. State: the fast-filtered axle
#: slips (5) and their rates (5, 1/s) of the warning's slip trend, then the friction and the mass
#: estimators' states. Settings: the slip filters' time constants (s) and whether the trend is
#: used (1/0), then the two estimators' settings.
R_SLIP_TREND = 0
R_FRICTION = R_SLIP_TREND + 10
R_MASS = R_FRICTION + N_FRICTION_STATE
N_ROAD_STATE = R_MASS + N_MASS_STATE
RS_TAU, RS_TAU_TREND, RS_TREND = 0, 1, 2
RS_FRICTION = 3
RS_MASS = RS_FRICTION + N_FRICTION_SETTINGS
N_ROAD_SETTINGS = RS_MASS + N_MASS_SETTINGS


@njit
def road_views(state, settings) -> tuple:
    """The named parts of the road ``state`` (N_ROAD_STATE) and ``settings`` (N_ROAD_SETTINGS), as
    views: ``(slip_trend, friction_state, mass_state, friction_settings, mass_settings)``."""
    return (state[R_SLIP_TREND:R_FRICTION], state[R_FRICTION:R_MASS], state[R_MASS:N_ROAD_STATE],
            settings[RS_FRICTION:RS_MASS], settings[RS_MASS:N_ROAD_SETTINGS])


@njit
def _python_square(x: float, two: float) -> float:
    """``x ** 2`` exactly as CPython's float power computes it: the C library's ``pow(|x|, 2.0)``.
    ``two`` (2.0) arrives at run time so that the compiler cannot turn it into ``x * x``, which may
    round differently."""
    return math.pow(abs(x), two)


@njit
def friction_step(s, k, t: float, dt: float, ax: float, used: float, kappa: tuple, tractor_abs: float,
                  trailer_abs: float, braking: bool, speed: float) -> float:
    """One step of :class:`FrictionEstimator` on its state ``s`` (updated in place) with settings
    ``k``: the filtered a_x (m/s²), the friction in use (:func:`friction_in_use`), the filtered axle
    slips, the ABS states, whether the rig brakes and the forward speed (m/s); returns μ."""
    if k[FS_ON] == 0.0:
        return float(s[F_MU])
    if math.isfinite(dt) and dt > 0:
        var, var_max = s[F_VAR] + k[FS_WALK_VAR] * dt, k[FS_INITIAL_VAR]
        s[F_VAR] = var_max if var_max < var else var
    ax_prev = s[F_AX]
    jerk = (ax - ax_prev) / dt if math.isfinite(ax_prev) and math.isfinite(dt) and dt > 0 else math.inf
    s[F_AX] = ax
    if not math.isfinite(used):
        s[F_AT_LIMIT] = 0.0
        s[F_LIMIT_SINCE] = math.nan
        return float(s[F_MU])
    limit = (braking and speed >= k[FS_MIN_SPEED] and tractor_abs == ABS_ACTIVE
             and trailer_abs == ABS_ACTIVE)
    if limit:
        lo, hi = k[FS_SLIP_LO], k[FS_SLIP_HI]
        n = 0
        in_band = True
        for i in range(5):
            if kappa[i] != 0.0:
                n += 1
                a = abs(kappa[i])
                if not lo <= a <= hi:
                    in_band = False
        limit = n >= 3 and in_band and abs(jerk) <= k[FS_STEADY_JERK]
    if limit:
        if not math.isfinite(s[F_LIMIT_SINCE]):
            s[F_LIMIT_SINCE] = t
    else:
        s[F_LIMIT_SINCE] = math.nan
    at_limit = limit and t - s[F_LIMIT_SINCE] >= k[FS_STEADY_TIME] - 1e-9
    s[F_AT_LIMIT] = 1.0 if at_limit else 0.0
    floor = k[FS_MARGIN] * used
    ceiling = used / k[FS_EFFICIENCY] if at_limit else k[FS_MAX]
    mu = s[F_MU]
    if mu < floor or mu > ceiling:
        # Outside what the evidence allows: to its edge, with σ no wider than the interval.
        mu = floor if mu < floor else ceiling
        width = ceiling - floor
        width = (0.0 if 0.0 > width else width) if at_limit else k[FS_INITIAL_STD]
        bound = _python_square(0.5 * width, k[FS_TWO]) + 1e-6
        if bound < s[F_VAR]:
            s[F_VAR] = bound
    elif at_limit:
        # Inside a two-sided interval: σ no wider than it (the walk must not outgrow the evidence).
        width = ceiling - floor
        bound = _python_square(0.5 * (0.0 if 0.0 > width else width), k[FS_TWO]) + 1e-6
        if bound < s[F_VAR]:
            s[F_VAR] = bound
    lo, hi = k[FS_MIN], k[FS_MAX]
    mu = lo if lo > mu else mu          # min(max(μ, lo), hi), as Python's min/max order them
    mu = hi if hi < mu else mu
    s[F_MU] = mu
    return float(mu)


@njit
def _axle_torque(chamber: float, torque_full: float, pushout: float) -> float:
    """:func:`~jackknife_ros.observer.brake_risk.axle_torque`, compiled."""
    x = chamber - pushout
    return torque_full * (x if x > 0.0 else 0.0) / (1.0 - pushout)


@njit
def mass_step(s, k, t: float, dt: float, demand: float, ax: float, kappa: tuple, tractor_abs: float,
              trailer_abs: float, speed: float) -> float:
    """One step of :class:`MassEstimator` on its state ``s`` (updated in place) with settings ``k``:
    the brake demand (fraction), the measured a_x (m/s²), the filtered axle slips, the ABS states and
    the forward speed (m/s); returns the mass (kg)."""
    if not (k[MS_ON] != 0.0 and math.isfinite(ax)):
        return float(s[M_MASS])
    if not (math.isfinite(demand) and demand >= k[MS_MIN_DEMAND]):
        if not (math.isfinite(demand) and demand > k[MS_PUSHOUT]):
            s[M_APPLIED_AT] = math.nan
            # Resistance while coasting, low-passed over ~1 s.
            a = dt / (1.0 + dt) if math.isfinite(dt) and dt > 0 else 1.0
            ac = s[M_A_COAST]
            s[M_A_COAST] = ax if not math.isfinite(ac) else ac + a * (ax - ac)
        return float(s[M_MASS])
    if not math.isfinite(s[M_APPLIED_AT]):
        s[M_APPLIED_AT] = t
    since = t - s[M_APPLIED_AT]
    if (since < k[MS_SETTLE] or tractor_abs == ABS_ACTIVE or trailer_abs == ABS_ACTIVE
            or not speed >= k[MS_MIN_SPEED]):
        return float(s[M_MASS])
    for i in range(5):
        if abs(kappa[i]) > k[MS_MAX_SLIP]:
            return float(s[M_MASS])
    ac = s[M_A_COAST]
    decel = (ac if math.isfinite(ac) else 0.0) - ax
    if decel < k[MS_MIN_DECEL]:
        return float(s[M_MASS])
    force = 0.0
    for i in range(5):
        x = since - k[MS_VALVE_DELAY + i]
        lag = 1.0 - math.exp(-(x if x > 0.0 else 0.0) / k[MS_CHAMBER_TC])
        force += _axle_torque(demand * lag, k[MS_TORQUE + i], k[MS_PUSHOUT])
    force = force / k[MS_RADIUS]
    z = force / decel
    R = k[MS_CORRELATED] * _python_square(k[MS_MEASUREMENT_FRACTION] * z, k[MS_TWO])
    var = s[M_VAR]
    gain = var / (var + R)
    mass = s[M_MASS] + gain * (z - s[M_MASS])
    floor = _python_square(k[MS_MODEL_FRACTION] * mass, k[MS_TWO])
    var = var * (1.0 - gain)
    s[M_MASS] = mass
    s[M_VAR] = floor if floor > var else var
    s[M_SAMPLES] += 1.0
    return float(mass)


@njit
def road_step(kf: tuple, kappa: tuple, dt: float, t: float, ax_f: float, used: float, braking: bool, speed: float,
              tractor_abs: float, trailer_abs: float, demand: float, ax: float, state, settings) -> tuple:
    """The observer's per-step road bookkeeping in one call on its ``state`` (updated in place)
    and ``settings`` (:func:`road_views`): :func:`~jackknife_ros.observer.input_kernels.filter_slips`
    (the fast-filtered slips and their rates), then :func:`friction_step` and :func:`mass_step` on
    the low-passed slips ``kf``. Returns ``(kf, μ)``."""
    s, friction_state, mass_state, friction_settings, mass_settings = road_views(state, settings)
    kf, kfast, krate = filter_slips(kf, (s[0], s[1], s[2], s[3], s[4]), (s[5], s[6], s[7], s[8], s[9]), kappa, dt,
                                    settings[RS_TAU], settings[RS_TAU_TREND], settings[RS_TREND] != 0.0)
    for i in range(5):
        s[i] = kfast[i]
        s[5 + i] = krate[i]
    mu = friction_step(friction_state, friction_settings, t, dt, ax_f, used, kf, tractor_abs, trailer_abs,
                       braking, speed)
    mass_step(mass_state, mass_settings, t, dt, demand, ax, kf, tractor_abs, trailer_abs, speed)
    return kf, mu


class FrictionEstimator:
    """Tire-road friction μ and its σ (module docstring); the step is :func:`friction_step`."""

    def __init__(self, config: RoadEstimateConfig, mu0: float, state: np.ndarray | None = None,
                 settings: np.ndarray | None = None) -> None:
        """``state`` (N_FRICTION_STATE) and ``settings`` (N_FRICTION_SETTINGS): the vectors to keep them
        in (the observer's road vectors, :func:`road_views`); new ones if not given."""
        self.config = config
        self.mu0 = float(mu0)
        c = config
        self.settings = np.empty(N_FRICTION_SETTINGS) if settings is None else settings
        self.settings[:] = (1.0 if c.friction else 0.0, c.friction_walk ** 2, c.friction_initial_std ** 2,
                            c.friction_initial_std, c.min_speed, c.slip_band[0], c.slip_band[1],
                            c.steady_jerk, c.steady_time, c.lower_bound_margin, c.abs_efficiency,
                            c.friction_min, c.friction_max, 2.0)
        self.state = np.zeros(N_FRICTION_STATE) if state is None else state
        self.reset()

    def reset(self) -> None:
        self.state[:] = (self.mu0, self.config.friction_initial_std ** 2, 0.0, _nan, _nan)

    # Named views of the compiled state vector, as in the mass estimator (alike in shape by design).
    @property
    def mu(self) -> float:
        return float(self.state[F_MU])

    @property
    def var(self) -> float:
        return float(self.state[F_VAR])

    @property
    def at_limit(self) -> bool:
        """Whether the last step bounded μ from above (steady braking at the limit)."""
        return bool(self.state[F_AT_LIMIT])

    @property
    def std(self) -> float:
        return math.sqrt(self.state[F_VAR])

    def update(self, t: float, dt: float, ax: float, ay: float, kappa: tuple, tractor_abs: float,
               trailer_abs: float, braking: bool, speed: float) -> float:
        """One step at time ``t`` with the filtered accelerations (m/s²), the filtered axle slips,
        the ABS states and the forward speed (m/s); returns μ."""
        return friction_step(self.state, self.settings, t, dt, ax, friction_in_use(ax, ay), tuple(kappa),
                             tractor_abs, trailer_abs, braking, speed)


class MassEstimator:
    """The rig's mass from its deceleration per brake force (module docstring); the step is
    :func:`mass_step`."""

    def __init__(self, config: RoadEstimateConfig, brakes: BrakeRiskConfig, params: VehicleParams,
                 state: np.ndarray | None = None, settings: np.ndarray | None = None) -> None:
        """``state`` (N_MASS_STATE) and ``settings`` (N_MASS_SETTINGS) as for :class:`FrictionEstimator`."""
        self.config = config
        self.brakes = brakes
        self.m0 = float(params.m1 + params.m2)
        self.m_tractor = float(params.m1)
        self.radius = float(params.tires.rolling_radius)
        c, b = config, brakes
        self.settings = np.empty(N_MASS_SETTINGS) if settings is None else settings
        self.settings[:] = (1.0 if c.mass else 0.0, c.mass_min_demand, b.pushout_fraction, c.mass_settle_time,
                            c.min_speed, c.mass_max_slip, c.mass_min_decel,
                            b.chamber_time_constant, self.radius, c.correlated_samples,
                            c.mass_measurement_std_fraction, c.mass_model_std_fraction, 2.0,
                            *(b.axle_torque_full[g] for g in AXLE_GROUP), *(b.valve_delay[g] for g in AXLE_GROUP))
        self.state = np.zeros(N_MASS_STATE) if state is None else state
        self.reset()

    def reset(self) -> None:
        self.state[:] = (self.m0, (self.config.mass_initial_std_fraction * self.m0) ** 2, 0.0, _nan, _nan)

    # Named views of the compiled state vector, as in the friction estimator (alike in shape by design).
    @property
    def mass(self) -> float:
        return float(self.state[M_MASS])

    @property
    def samples(self) -> int:
        """Mass measurements taken so far."""
        return int(self.state[M_SAMPLES])

    @property
    def std(self) -> float:
        return math.sqrt(self.state[M_VAR])

    @property
    def trailer_mass(self) -> float:
        return float(self.state[M_MASS]) - self.m_tractor

    def update(self, t: float, dt: float, demand: float, ax: float, kappa: tuple, tractor_abs: float,
               trailer_abs: float, speed: float) -> float:
        """One step with the brake demand (fraction), the measured longitudinal acceleration (m/s²),
        the filtered axle slips and the forward speed (m/s); returns the mass (kg). Nothing is read
        below ``min_speed``: there the slip ratios say little and the last metres of a stop (ABS
        released, the brakes at standstill friction) read a 16.5 t trailer as 30 t."""
        return mass_step(self.state, self.settings, t, dt, demand, ax, tuple(kappa), tractor_abs, trailer_abs,
                         speed)

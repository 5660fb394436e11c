"""Hitch-angle observer: extended Kalman filter on the nonlinear 4-state model (spec ``models.md`` §3, §8).

One class, :class:`HitchObserver`, is what the live ROS node, bag replay and the studies call:
``step(frame: SensorFrame) -> ObserverOutput`` once per sensor sample (100 Hz nominal, ``dt`` from
the frame times). It never raises on bad input; everything it could not use is in the output's
``status`` flags and ``mode``.

Estimator (Dunn 2003 Ch. 6, with the changes listed in ``config/observer.yaml``)
------------------------------------------------------------------------------
* States ``x = [v, r, q, γ]`` (tractor lateral velocity, yaw rate, hitch rate, hitch angle).
* Prediction: fixed-step RK4 of :class:`~jackknife_ros.vehicle.observer_model.ObserverModel` (sub-stepped so
  that no step exceeds ``max_step``), covariance ``P ← Φ P Φᵀ + Q_c h`` with the second-order
  transition ``Φ = I + J h + (J h)²/2`` from the analytic Jacobian ``J`` at the predicted state.
* Inputs: road-wheel steer = hand-wheel angle / steering ratio; forward speed = the fastest tractor
  axle's mean wheel speed, rate-limited around the integrated longitudinal acceleration (so a locked
  or spinning axle does not drag it); per-axle longitudinal slip from the wheel speeds, corrected for
  the turn, select-low per axle (spec §2); the trailer axles' slips from the trailer wheel speeds when
  the trailer ABS publishes them, else free rolling (flagged).
* Tire loads: quasi-static pitch and roll transfer from the low-passed measured accelerations
  (:func:`jackknife_ros.vehicle.load_transfer.tire_loads`) instead of the source's hand-tuned scale factors.
  Friction scales the lateral curve as ``F(α; μ) = (μ/μ_ref)·F(α·(μ_ref/μ)^p)``
  (``friction_slip_exponent`` p; 1 = Magic-Formula scaling, 0 = the source's eq. 5.90).
* Measurements: tractor yaw rate and lateral acceleration ``Ay = v̇ + u r``, processed one at a
  time (their cross-correlation in the source's R is 1 %, dropped), each gated on its normalised
  innovation squared (NIS) and applied with the Joseph form, evaluated as the rank-one product
  ``(I − k hᵀ) P (I − k hᵀ)ᵀ + k R kᵀ`` and symmetrised; P is checked positive definite (LDLᵀ) every
  step and repaired (flagged) if rounding ever breaks that.
* Below ``kinematic_speed_enter`` the dynamic model is not valid (its slip angles divide by ``u``):
  the hitch angle then follows the no-slip kinematic hitch model driven by the measured yaw rate, and
  the mode says ``kinematic``. Above ``kinematic_speed_exit`` the EKF resumes from that state.
* Divergence: non-finite state or covariance, a hitch-angle estimate beyond the physical limit
  (``max_hitch_angle``, 90°), a sustained high NIS (rejected measurements counted at the gate
  value, so sporadic outliers do not add up), or a run of consecutive steps each with a gated
  measurement re-initialise the filter with a diagnostic.
* Low observability: with every wheel locked (ABS off) the tires' lateral forces are derated to
  ~18 %, so γ barely affects yaw rate and ``Ay`` and the NIS cannot reveal a drift: left alone the
  estimate followed the model (with a wrong payload or μ, to 50-90° on runs that stayed within 8°)
  and the warning fired on it. While the low-passed slip of every axle is locked (``observability``
  in ``observer.yaml``, hysteresis) the hitch rate is damped to zero ("articulation held"), γ's
  variance grows, the output carries ``LOW_OBSERVABILITY`` and is marked invalid, so the warning
  freezes. The same hold (no extra variance) applies whenever σ_γ already exceeds half the box.
  Known limit: a jackknife that starts only after every axle has locked is not warned (in the
  detection study every jackknife alarm came before the lock, with the drive slip ≈ −0.1).

The numeric hot path (model, Jacobian, covariance propagation, Joseph updates, wheel-speed
conditioning, the warning's forward prediction) is in :mod:`jackknife_ros.observer.kernels` as flat scalar
functions compiled with numba when available (``JACKKNIFE_NO_NUMBA=1`` runs the same functions
interpreted, with identical outputs; ``test_ekf_core.py``); one compiled call does a whole
predict-and-update step. ``test_ekf_model.py`` checks the kernels against
:class:`~jackknife_ros.vehicle.observer_model.ObserverModel` to rounding.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from jackknife_ros.common.paths import resolve_config
from jackknife_ros.observer import kernels as core
from jackknife_ros.observer.sensor_frame import SensorFrame
from jackknife_ros.observer.warning import (
    JackknifeWarning,
    WarningConfig,
    WarningLevel,
    warning_config_from_mapping,
)
from jackknife_ros.vehicle.linear_model import AxleLayout, centripetal_column, force_lever_matrix, mass_matrix
from jackknife_ros.vehicle.load_transfer import tire_loads
from jackknife_ros.vehicle.observer_model import ObserverModel
from jackknife_ros.vehicle.params import ConfigError, VehicleParams, read_config_yaml
from jackknife_ros.vehicle.tire import MU_REF

_atan = math.atan
_sin = math.sin
_cos = math.cos
_exp = math.exp
_isfinite = math.isfinite
_nan = math.nan
_inf = math.inf
_RAD = math.pi / 180.0

STATE_NAMES = ('v', 'r', 'q', 'gamma')


# ==================================================================================================
# Status
# ==================================================================================================
class ObserverStatus(enum.IntFlag):
    """Per-step status bits of :class:`ObserverOutput` (several may be set at once)."""

    NONE = 0
    NOT_INITIALISED = enum.auto()         # no valid forward speed seen yet: no estimate
    TIME_INVALID = enum.auto()            # frame time non-finite or not advancing: frame ignored
    TIME_GAP = enum.auto()                # gap longer than max_gap: filter re-initialised
    YAW_RATE_MISSING = enum.auto()        # nan / inf / absent
    YAW_RATE_STALE = enum.auto()          # older than max_age, or stamped in the future
    YAW_RATE_OUT_OF_RANGE = enum.auto()
    YAW_RATE_REJECTED = enum.auto()       # failed the NIS gate (outlier)
    LATERAL_ACCEL_MISSING = enum.auto()
    LATERAL_ACCEL_STALE = enum.auto()
    LATERAL_ACCEL_OUT_OF_RANGE = enum.auto()
    LATERAL_ACCEL_REJECTED = enum.auto()
    LONGITUDINAL_ACCEL_INVALID = enum.auto()  # loads / speed use the last good value
    STEER_HELD = enum.auto()              # steer invalid or stale: last good value held
    STEER_LOST = enum.auto()              # no valid steer for longer than steer_hold_time
    SPEED_DEAD_RECKONING = enum.auto()    # no usable wheel speed: speed integrated from ax (or held)
    SPEED_LOST = enum.auto()              # dead reckoning for longer than speed_hold_time
    WHEEL_SPEED_PARTIAL = enum.auto()     # some expected hub speeds invalid
    TRAILER_SLIP_UNKNOWN = enum.auto()    # no trailer wheel speeds: trailer axles assumed free rolling
    PREDICT_ONLY = enum.auto()            # no measurement used this step
    LOW_SPEED_KINEMATIC = enum.auto()     # kinematic hitch model (below the dynamic model's speed)
    STANDSTILL = enum.auto()
    GYRO_BIAS_LEARNING = enum.auto()      # at standstill, gyro bias being learned
    REINITIALISED = enum.auto()           # see ObserverOutput.diagnostic
    DIVERGENCE = enum.auto()              # divergence detected this step (then re-initialised)
    COVARIANCE_REPAIRED = enum.auto()     # P was not positive definite and was repaired
    COVARIANCE_CAPPED = enum.auto()       # a standard deviation reached its configured maximum
    WARNING_DISARMED = enum.auto()        # below the warning's arming speed
    INTERNAL_ERROR = enum.auto()          # an unexpected exception was caught (see diagnostic)
    # Appended after INTERNAL_ERROR so that the values of the older bits do not change.
    LOW_OBSERVABILITY = enum.auto()       # every measured axle locked/sliding: γ nearly unobservable,
    #                                       hitch rate damped, estimate invalid (warning frozen)


def status_names(status: int) -> tuple[str, ...]:
    """Names of the bits set in ``status``."""
    return tuple(m.name for m in ObserverStatus if m.value and status & m.value)


# Plain ints of the status bits set on every step (IntFlag arithmetic costs ~0.5 µs per operation).
_YAW_RATE_MISSING = int(ObserverStatus.YAW_RATE_MISSING)
_YAW_RATE_STALE = int(ObserverStatus.YAW_RATE_STALE)
_YAW_RATE_OUT_OF_RANGE = int(ObserverStatus.YAW_RATE_OUT_OF_RANGE)
_LATERAL_ACCEL_MISSING = int(ObserverStatus.LATERAL_ACCEL_MISSING)
_LATERAL_ACCEL_STALE = int(ObserverStatus.LATERAL_ACCEL_STALE)
_LATERAL_ACCEL_OUT_OF_RANGE = int(ObserverStatus.LATERAL_ACCEL_OUT_OF_RANGE)
_LONGITUDINAL_ACCEL_INVALID = int(ObserverStatus.LONGITUDINAL_ACCEL_INVALID)
_STEER_HELD = int(ObserverStatus.STEER_HELD)
_STEER_LOST = int(ObserverStatus.STEER_LOST)
_SPEED_DEAD_RECKONING = int(ObserverStatus.SPEED_DEAD_RECKONING)
_SPEED_LOST = int(ObserverStatus.SPEED_LOST)
_WHEEL_SPEED_PARTIAL = int(ObserverStatus.WHEEL_SPEED_PARTIAL)
_TRAILER_SLIP_UNKNOWN = int(ObserverStatus.TRAILER_SLIP_UNKNOWN)
_STANDSTILL = int(ObserverStatus.STANDSTILL)
_GYRO_BIAS_LEARNING = int(ObserverStatus.GYRO_BIAS_LEARNING)
_LOW_OBSERVABILITY = int(ObserverStatus.LOW_OBSERVABILITY)
_NAN10_KERNEL = core.as_kernel_vector((math.nan,) * 10)
_F64 = np.dtype(np.float64)


# ==================================================================================================
# Configuration
# ==================================================================================================
@dataclass(frozen=True)
class ObserverConfig:
    """Observer tuning (SI units). ``config/observer.yaml`` documents every value and its origin."""

    vehicle: str = 'half_gvw'
    friction: float = 0.55
    # model
    max_step: float = 0.01
    load_transfer: bool = True
    accel_filter_time_constant: float = 0.1
    load_refresh_accel_step: float = 0.05
    friction_slip_exponent: float = 1.0
    # EKF
    initial_state: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    initial_std: tuple[float, float, float, float] = (0.3, 0.03, 0.03, 0.05)
    process_noise_density: tuple[float, float, float, float] = (0.02, 1e-3, 2e-3, 1e-6)
    yaw_rate_std: float = 0.006
    lateral_accel_std: float = 0.15
    pseudo_measurements: bool = False
    pseudo_hitch_rate_std: float = 0.7115
    pseudo_hitch_angle_std: float = 0.7115
    gate_nis: float = 10.83
    max_std: tuple[float, float, float, float] = (3.0, 0.5, 0.5, 0.35)
    # inputs
    max_age: float = 0.05
    future_tolerance: float = 0.005
    yaw_rate_limit: float = 3.0
    lateral_accel_limit: float = 15.0
    longitudinal_accel_limit: float = 15.0
    wheel_speed_limit: float = 60.0
    handwheel_limit_margin: float = 1.1
    steer_hold_time: float = 0.5
    speed_hold_time: float = 1.0
    speed_accel_margin: float = 1.5
    max_speed_rise: float = 3.0
    max_speed_fall: float = 10.0
    slip_min_speed: float = 1.0
    use_trailer_wheel_speeds: bool = True
    # time
    max_gap: float = 0.5
    # kinematic mode
    kinematic_speed_enter: float = 2.5
    kinematic_speed_exit: float = 3.5
    standstill_speed: float = 0.3
    kinematic_hitch_noise_density: float = 1e-5
    kinematic_initial_hitch_angle_std: float = 0.35
    # gyro bias learning at standstill
    gyro_bias_learning: bool = True
    gyro_bias_standstill_time: float = 1.0
    gyro_bias_time_constant: float = 3.0
    gyro_bias_limit: float = 0.05
    # divergence
    nis_time_constant: float = 1.0
    nis_divergence_level: float = 8.0
    nis_divergence_time: float = 1.0
    max_consecutive_rejections: int = 30
    max_hitch_angle: float = 0.5 * math.pi
    divergence_grace_time: float = 1.0
    # prediction for the warning
    prediction_step: float = 0.05
    slip_prediction_time_constant: float = 0.15
    slip_trend_time_constant: float = 0.05
    slip_trend_horizon: float = 0.3
    slip_trend_min_rate: float = 0.5
    prediction_inflection_fraction: float = 0.85
    # low-observability regime (every measured axle locked)
    low_observability: bool = True
    lock_slip_enter: float = 0.4
    lock_slip_exit: float = 0.25
    low_observability_hitch_rate_time_constant: float = 0.1
    low_observability_hitch_angle_noise_density: float = 1.5e-3
    warning: WarningConfig = field(default_factory=WarningConfig)
    source: str = '<defaults>'

    def validate(self) -> None:
        src = self.source
        for f in fields(self):
            name = f.name
            v = getattr(self, name)
            if name in ('vehicle', 'source', 'warning') or isinstance(v, bool):
                continue
            vals = v if isinstance(v, tuple) else (v,)
            for x in vals:
                if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                    raise ConfigError(src, name, f'must be finite numbers, got {v!r}')
            if name == 'initial_state':
                continue
            if any(x < 0 for x in vals):
                raise ConfigError(src, name, f'must be non-negative, got {v!r}')
        positive = ('max_step', 'yaw_rate_std', 'lateral_accel_std', 'gate_nis', 'max_age',
                    'wheel_speed_limit', 'yaw_rate_limit', 'lateral_accel_limit', 'max_gap',
                    'kinematic_speed_enter', 'prediction_step', 'nis_time_constant', 'friction',
                    'pseudo_hitch_rate_std', 'pseudo_hitch_angle_std', 'gyro_bias_time_constant',
                    'handwheel_limit_margin', 'max_consecutive_rejections', 'max_hitch_angle')
        for name in positive:
            if not getattr(self, name) > 0:
                raise ConfigError(src, name, f'must be positive, got {getattr(self, name)!r}')
        for name in ('initial_std', 'max_std'):
            if any(x <= 0 for x in getattr(self, name)):
                raise ConfigError(src, name, 'every standard deviation must be positive')
        if any(m < s for m, s in zip(self.max_std, self.initial_std)):
            raise ConfigError(src, 'max_std', 'must be ≥ initial_std for every state')
        if self.kinematic_speed_exit <= self.kinematic_speed_enter:
            raise ConfigError(src, 'kinematic_speed_exit', 'must exceed kinematic_speed_enter (hysteresis)')
        if not 0.0 < self.lock_slip_exit < self.lock_slip_enter <= 1.0:
            raise ConfigError(src, 'lock_slip_exit', 'must satisfy 0 < lock_slip_exit < lock_slip_enter ≤ 1 '
                              '(slip magnitudes, hysteresis)')
        if not self.low_observability_hitch_rate_time_constant > 0:
            raise ConfigError(src, 'low_observability_hitch_rate_time_constant', 'must be positive')
        if self.standstill_speed >= self.kinematic_speed_enter:
            raise ConfigError(src, 'standstill_speed', 'must be below kinematic_speed_enter')
        if self.max_step > self.max_gap:
            raise ConfigError(src, 'max_step', 'must not exceed max_gap')
        self.warning.validate(src)


# YAML layout: section -> {yaml key: (field name, kind)}. Kinds: num, int, bool, vec4, str.
_YAML_LAYOUT: dict[str, dict[str, tuple[str, str]]] = {
    '': {'vehicle': ('vehicle', 'str'), 'friction_mu': ('friction', 'num')},
    'model': {'max_step': ('max_step', 'num'), 'load_transfer': ('load_transfer', 'bool'),
              'accel_filter_time_constant': ('accel_filter_time_constant', 'num'),
              'load_refresh_accel_step': ('load_refresh_accel_step', 'num'),
              'friction_slip_exponent': ('friction_slip_exponent', 'num')},
    'ekf': {'initial_state': ('initial_state', 'vec4'), 'initial_std': ('initial_std', 'vec4'),
            'process_noise_density': ('process_noise_density', 'vec4'),
            'yaw_rate_std': ('yaw_rate_std', 'num'), 'lateral_accel_std': ('lateral_accel_std', 'num'),
            'pseudo_measurements': ('pseudo_measurements', 'bool'),
            'pseudo_hitch_rate_std': ('pseudo_hitch_rate_std', 'num'),
            'pseudo_hitch_angle_std': ('pseudo_hitch_angle_std', 'num'),
            'gate_nis': ('gate_nis', 'num'), 'max_std': ('max_std', 'vec4')},
    'inputs': {k: (k, 'bool' if k == 'use_trailer_wheel_speeds' else 'num') for k in (
        'max_age', 'future_tolerance', 'yaw_rate_limit', 'lateral_accel_limit',
        'longitudinal_accel_limit', 'wheel_speed_limit', 'handwheel_limit_margin', 'steer_hold_time',
        'speed_hold_time', 'speed_accel_margin', 'max_speed_rise', 'max_speed_fall', 'slip_min_speed',
        'use_trailer_wheel_speeds')},
    'time': {'max_gap': ('max_gap', 'num')},
    'kinematic': {'speed_enter': ('kinematic_speed_enter', 'num'),
                  'speed_exit': ('kinematic_speed_exit', 'num'),
                  'standstill_speed': ('standstill_speed', 'num'),
                  'hitch_angle_noise_density': ('kinematic_hitch_noise_density', 'num'),
                  'initial_hitch_angle_std': ('kinematic_initial_hitch_angle_std', 'num')},
    'gyro_bias': {'learn_at_standstill': ('gyro_bias_learning', 'bool'),
                  'standstill_time': ('gyro_bias_standstill_time', 'num'),
                  'time_constant': ('gyro_bias_time_constant', 'num'),
                  'limit': ('gyro_bias_limit', 'num')},
    'divergence': {'nis_time_constant': ('nis_time_constant', 'num'),
                   'nis_level': ('nis_divergence_level', 'num'),
                   'nis_time': ('nis_divergence_time', 'num'),
                   'max_consecutive_rejections': ('max_consecutive_rejections', 'int'),
                   'max_hitch_angle': ('max_hitch_angle', 'num'),
                   'grace_time': ('divergence_grace_time', 'num')},
    'prediction': {'step': ('prediction_step', 'num'),
                   'slip_time_constant': ('slip_prediction_time_constant', 'num'),
                   'slip_trend_time_constant': ('slip_trend_time_constant', 'num'),
                   'slip_trend_horizon': ('slip_trend_horizon', 'num'),
                   'slip_trend_min_rate': ('slip_trend_min_rate', 'num'),
                   'inflection_fraction': ('prediction_inflection_fraction', 'num')},
    'observability': {'enabled': ('low_observability', 'bool'),
                      'lock_slip_enter': ('lock_slip_enter', 'num'),
                      'lock_slip_exit': ('lock_slip_exit', 'num'),
                      'hitch_rate_time_constant': ('low_observability_hitch_rate_time_constant', 'num'),
                      'hitch_angle_noise_density': ('low_observability_hitch_angle_noise_density', 'num')},
}


def _yaml_value(src: str, key: str, kind: str, v: Any) -> Any:
    if kind == 'bool':
        if not isinstance(v, bool):
            raise ConfigError(src, key, f'must be true or false, got {v!r}')
        return v
    if kind == 'str':
        if not isinstance(v, str) or not v:
            raise ConfigError(src, key, f'must be a non-empty string, got {v!r}')
        return v
    if kind == 'int':
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(src, key, f'must be an integer, got {v!r}')
        return v
    if kind == 'vec4':
        if not isinstance(v, (list, tuple)) or len(v) != 4:
            raise ConfigError(src, key, f'must be a list of 4 numbers [v, r, q, gamma], got {v!r}')
        out = []
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
                raise ConfigError(src, f'{key}[{i}]', f'must be a finite number, got {x!r}')
            out.append(float(x))
        return tuple(out)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise ConfigError(src, key, f'must be a finite number, got {v!r}')
    return float(v)


def observer_config_from_mapping(data: Mapping[str, Any], source: str = '<dict>') -> ObserverConfig:
    """Build and validate an :class:`ObserverConfig` from a mapping laid out like ``observer.yaml``."""
    if not isinstance(data, Mapping):
        raise ConfigError(source, '<root>', 'must be a mapping of sections')
    kw: dict[str, Any] = {}
    sections = set(_YAML_LAYOUT) - {''} | {'warning', 'description'}
    for top, v in data.items():
        if top in _YAML_LAYOUT['']:
            name, kind = _YAML_LAYOUT[''][top]
            kw[name] = _yaml_value(source, top, kind, v)
        elif top == 'description':
            continue
        elif top == 'warning':
            kw['warning'] = warning_config_from_mapping(v, source)
        elif top in _YAML_LAYOUT:
            if not isinstance(v, Mapping):
                raise ConfigError(source, top, f'must be a mapping, got {type(v).__name__}')
            layout = _YAML_LAYOUT[top]
            for k, val in v.items():
                if k not in layout:
                    raise ConfigError(source, f'{top}.{k}',
                                      f'unknown key (allowed: {", ".join(sorted(layout))})')
                name, kind = layout[k]
                kw[name] = _yaml_value(source, f'{top}.{k}', kind, val)
        else:
            allowed = sorted(sections | set(_YAML_LAYOUT['']))
            raise ConfigError(source, str(top), f'unknown key (allowed: {", ".join(allowed)})')
    cfg = ObserverConfig(source=source, **kw)
    try:
        cfg.validate()
    except ConfigError as exc:
        # validate() speaks in field names; the user edits YAML keys.
        raise ConfigError(source, _YAML_KEY_OF_FIELD.get(exc.key, exc.key), exc.problem) from None
    return cfg


#: ObserverConfig field name -> its dotted key in observer.yaml (for error messages).
_YAML_KEY_OF_FIELD: dict[str, str] = {
    name: (f'{sec}.{key}' if sec else key)
    for sec, layout in _YAML_LAYOUT.items() for key, (name, _kind) in layout.items()}


def load_observer_config(path: str | Path = 'observer') -> ObserverConfig:
    """Load ``config/observer.yaml`` (or a given file); errors name the file, key and problem."""
    p = resolve_config(path)
    data = read_config_yaml(p)
    return observer_config_from_mapping(data if data is not None else {}, str(p))


# ==================================================================================================
# Model kernel (scalar, fused)
# ==================================================================================================
class _Kernel:
    """The vehicle constants of :class:`ObserverModel` in the flat layout of
    :mod:`jackknife_ros.observer.kernels`, with method wrappers over its functions. Tire coefficients are a
    flat tuple ``(A, B, B(1−E), C, E) × 10`` in the order axle 1 L, axle 1 R, …, axle 5 R."""

    __slots__ = ('geom', 'P', 'w')

    def __init__(self, params: VehicleParams) -> None:
        L = AxleLayout.five_axle(params)
        Minv = np.linalg.inv(mass_matrix(L)[:3, :3])
        Pm = Minv @ force_lever_matrix(L)
        wv = Minv @ centripetal_column(L)[:3]
        p = params
        self.geom = tuple(float(v) for v in (p.a, p.l2, p.l3, p.h + p.f1, p.h + p.f2, p.f1, p.f2))
        self.P = tuple(float(v) for v in Pm.ravel())   # 3×5 row-major
        self.w = tuple(float(v) for v in wv)

    def forces(self, v: float, r: float, q: float, g: float, delta: float, u: float,
               G: tuple) -> tuple[float, float, float, float, float]:
        """Axle lateral forces (N)."""
        return core.model_forces(v, r, q, g, delta, u, G, self.geom)

    def f(self, v: float, r: float, q: float, g: float, delta: float, u: float,
          G: tuple) -> tuple[float, float, float, float]:
        """``ẋ`` as a 4-tuple."""
        return core.model_f(v, r, q, g, delta, u, G, self.geom, self.P, self.w)

    def f_jac(self, v: float, r: float, q: float, g: float, delta: float, u: float, G: tuple):
        """``(ẋ[0:3], J[0:3] flat (12), F (5), dF/dα (5))``; row 3 of J is ``[0, 0, 1, 0]``."""
        return core.model_f_jac(v, r, q, g, delta, u, G, self.geom, self.P, self.w)

    def rk4(self, v: float, r: float, q: float, g: float, delta: float, u: float, G: tuple,
            h: float) -> tuple[float, float, float, float]:
        return core.model_rk4(v, r, q, g, delta, u, G, self.geom, self.P, self.w, h)


slip_derating_scalar = core.slip_derating


class TireCoefficientCache:
    """Shape coefficients of the ten tire groups at the current loads, refreshed only when the
    filtered accelerations that set the loads have moved by more than ``accel_step`` (m/s²); the
    amplitudes then scale with the per-axle slip derating and the friction ratio every call.

    A 0.05 m/s² change in lateral acceleration moves about 0.3 % of an axle's load from one side to
    the other, so the refresh threshold changes the forces by far less than the load model's own
    uncertainty, and saves the numpy evaluation of the Magic-Formula cubics on most steps.
    """

    def __init__(self, params: VehicleParams, accel_step: float, load_transfer: bool,
                 friction_slip_exponent: float = 0.0) -> None:
        self.params = params
        self.friction_slip_exponent = friction_slip_exponent
        self.model = ObserverModel(params)
        self.accel_step = accel_step
        self.load_transfer = load_transfer
        self._ax = _nan
        self._ay = _nan
        self._base: tuple = ()
        self._base_vec: Any = ()
        self.side_loads = np.zeros((5, 2))
        self.refreshes = 0

    def _refresh(self, ax: float, ay: float) -> None:
        if self.load_transfer:
            side = tire_loads(self.params, ax, ay).side
        else:
            side = np.repeat(np.asarray(self.params.static_axle_loads, dtype=float)[:, None] * 0.5, 2, axis=1)
        c = self.model.prepare(side, 0.0, MU_REF)
        base: list[float] = []
        for A, B, C, E in zip(c.A, c.B, c.C, c.E):
            base += (float(A), float(B), float(B * (1.0 - E)), float(C), float(E))
        self._base = tuple(base)
        self._base_vec = core.as_kernel_vector(base)
        self.side_loads = side
        self._ax, self._ay = ax, ay
        self.refreshes += 1

    def coefficients(self, ax: float, ay: float, kappa: Sequence[float], mu: float) -> tuple:
        """Flat coefficient tuple for :class:`_Kernel` at filtered accelerations ``ax, ay`` (m/s²),
        per-axle slips ``kappa`` (5) and friction ``mu``."""
        if not (abs(ax - self._ax) <= self.accel_step and abs(ay - self._ay) <= self.accel_step):
            self._refresh(ax, ay)
        k0, k1, k2, k3, k4 = kappa
        ratio, slip_scale = self.friction_factors(mu)
        return core.compose_coefficients(self._base, float(k0), float(k1), float(k2), float(k3),
                                         float(k4), ratio, slip_scale)

    def friction_factors(self, mu: float) -> tuple[float, float]:
        """``(μ/μ_ref, (μ_ref/μ)^p)``: the force and slip-angle scale factors for friction ``mu``."""
        ratio = mu / MU_REF
        p = self.friction_slip_exponent
        return ratio, (1.0 / ratio) ** p if p != 0.0 else 1.0

    def base(self, ax: float, ay: float) -> tuple:
        """Load-dependent coefficients (50) at the reference friction, no slip derating, in the
        kernels' container (:func:`jackknife_ros.observer.kernels.as_kernel_vector`)."""
        if not (abs(ax - self._ax) <= self.accel_step and abs(ay - self._ay) <= self.accel_step):
            self._refresh(ax, ay)
        return self._base_vec


# ==================================================================================================
# Input conditioning (shared with the baselines)
# ==================================================================================================
@dataclass
class ConditionedInputs:
    """What one frame gives the estimators after validation (SI; ``nan`` = not usable)."""

    t: float = _nan
    dt: float = _nan
    steer: float = 0.0                 # road-wheel steer, rad (held if invalid)
    speed: float = _nan                # tractor forward speed, m/s
    kappa: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    yaw_rate: float = _nan             # bias-corrected gyro, rad/s, nan if not usable
    lateral_accel: float = _nan        # m/s², nan if not usable
    longitudinal_accel: float = _nan   # m/s², nan if not usable
    ax_filtered: float = 0.0
    ay_filtered: float = 0.0
    new_yaw_rate: bool = False         # a fresh sample (not the one used last step)
    new_lateral_accel: bool = False
    status: int = 0


_STEER_FLAGS = ObserverStatus.STEER_HELD | ObserverStatus.STEER_LOST


class InputConditioner:
    """Validates a :class:`SensorFrame` and derives steer, speed, slips and filtered accelerations.

    Also learns the gyro bias at standstill (all wheel speeds ~0 for ``gyro_bias_standstill_time``).
    """

    def __init__(self, params: VehicleParams, config: ObserverConfig) -> None:
        self.params = params
        self.config = config
        tr = params.tires
        self._y = tuple(float(v) for v in (0.5 * tr.track_steer, 0.5 * tr.track_dual, 0.5 * tr.track_dual,
                                           0.5 * tr.track_dual, 0.5 * tr.track_dual))
        self._hw_limit = math.radians(params.handwheel_limit_deg) * config.handwheel_limit_margin
        self._steering_ratio = params.steering_ratio
        self.reset()

    def reset(self) -> None:
        self.t = _nan
        self.speed = _nan
        self.steer = 0.0
        self.steer_time = _nan
        self.speed_time = _nan
        self.ax_f = 0.0
        self.ay_f = 0.0
        self.ax_last = _nan
        self.gyro_bias = 0.0
        self.standstill_since = _nan
        self._last_stamp = [_nan, _nan]    # imu stamps of the yaw rate and Ay samples used last

    # ----------------------------------------------------------------------------------------------
    def _fresh(self, stamp: Any, t: float) -> bool:
        try:
            s = float(stamp)
        except (TypeError, ValueError):
            return False
        if not _isfinite(s):
            return True   # no stamp given: the value is taken as of the frame time
        c = self.config
        return t - c.max_age <= s <= t + c.future_tolerance

    @staticmethod
    def _number(value: Any) -> float:
        """``value`` as a float, nan if it is not a number."""
        if value.__class__ is float:
            return value
        try:
            return float(value)
        except (TypeError, ValueError):
            return _nan

    def process(self, frame: Any, t: float, dt: float, state_r: float, state_q: float,
                state_gamma: float) -> ConditionedInputs:
        """Condition one frame taken at time ``t`` (already validated), ``dt`` after the previous
        one (nan on the first). ``state_*`` are the current estimates (used for the turn correction
        of the wheel slips and as fallbacks)."""
        c = self.config
        g = getattr
        num = self._number
        status = 0

        # --- IMU: one stamp for yaw rate, lateral and longitudinal acceleration ---------------------
        imu_stamp = g(frame, 'imu_stamp', _nan)
        imu_fresh = self._fresh(imu_stamp, t)
        stamp = num(imu_stamp)
        r = num(g(frame, 'yaw_rate', _nan))
        if not _isfinite(r):
            status |= _YAW_RATE_MISSING
            r = _nan
        elif not imu_fresh:
            status |= _YAW_RATE_STALE
            r = _nan
        elif abs(r) > c.yaw_rate_limit:
            status |= _YAW_RATE_OUT_OF_RANGE
            r = _nan
        ay = num(g(frame, 'lateral_accel', _nan))
        if not _isfinite(ay):
            status |= _LATERAL_ACCEL_MISSING
            ay = _nan
        elif not imu_fresh:
            status |= _LATERAL_ACCEL_STALE
            ay = _nan
        elif abs(ay) > c.lateral_accel_limit:
            status |= _LATERAL_ACCEL_OUT_OF_RANGE
            ay = _nan
        ax = num(g(frame, 'longitudinal_accel', _nan))
        if not (_isfinite(ax) and abs(ax) <= c.longitudinal_accel_limit and imu_fresh):
            ax = _nan
            status |= _LONGITUDINAL_ACCEL_INVALID
        # A sample is new unless it carries the stamp of the one used last step.
        stamped = _isfinite(stamp)
        last = self._last_stamp
        new_r = _isfinite(r) and not (stamped and stamp == last[0])
        if new_r:
            last[0] = stamp
        new_ay = _isfinite(ay) and not (stamped and stamp == last[1])
        if new_ay:
            last[1] = stamp

        # --- steer ---------------------------------------------------------------------------------
        hw = num(g(frame, 'handwheel_angle', _nan))
        if _isfinite(hw) and abs(hw) <= self._hw_limit and self._fresh(g(frame, 'steering_stamp', _nan), t):
            self.steer = hw / self._steering_ratio
            self.steer_time = t
        else:
            status |= _STEER_HELD
            if not (_isfinite(self.steer_time) and t - self.steer_time <= c.steer_hold_time):
                status |= _STEER_LOST

        # --- wheel speeds -> speed, slips ----------------------------------------------------------
        ws = g(frame, 'wheel_speed', None)
        w = _NAN10_KERNEL
        if ws is not None and self._fresh(g(frame, 'wheel_speed_stamp', _nan), t):
            if ws.__class__ is np.ndarray and ws.dtype == _F64 and ws.shape == (10,):
                # The SensorFrame layout: handed to the compiled kernel as is.
                w = ws if core.HAVE_NUMBA else tuple(ws.tolist())
            else:
                try:
                    wl = [float(x) for x in ws]
                except (TypeError, ValueError):
                    wl = []
                if len(wl) == 10:
                    w = np.array(wl) if core.HAVE_NUMBA else tuple(wl)
        r_turn = r if _isfinite(r) else (state_r if _isfinite(state_r) else 0.0)
        u, source, kap, n_ok, w_max = core.condition_wheels(
            w, c.wheel_speed_limit, r_turn, self.speed, dt, ax, state_q, state_gamma, self._y,
            c.speed_accel_margin, c.max_speed_rise, c.max_speed_fall, c.slip_min_speed,
            c.use_trailer_wheel_speeds)
        if source == 0:
            self.speed_time = t
        elif source == 1:
            status |= _SPEED_DEAD_RECKONING
            if not (_isfinite(self.speed_time) and t - self.speed_time <= c.speed_hold_time):
                status |= _SPEED_LOST
        else:
            status |= _SPEED_DEAD_RECKONING | _SPEED_LOST
        self.speed = u
        k0, k1, k2, k3, k4 = kap
        if _isfinite(u) and u >= c.slip_min_speed:
            if not (_isfinite(k3) and _isfinite(k4)):
                status |= _TRAILER_SLIP_UNKNOWN
            if n_ok < 3 and not (_isfinite(k0) and _isfinite(k1)):
                status |= _WHEEL_SPEED_PARTIAL
        kappa = (k0 if _isfinite(k0) else 0.0, k1 if _isfinite(k1) else 0.0, k2 if _isfinite(k2) else 0.0,
                 k3 if _isfinite(k3) else 0.0, k4 if _isfinite(k4) else 0.0)

        # --- filtered accelerations for the loads, standstill and gyro bias -----------------------
        if _isfinite(dt) and dt > 0:
            a = dt / (c.accel_filter_time_constant + dt)
        else:
            a = 1.0
        if _isfinite(ax):
            self.ax_f += a * (ax - self.ax_f)
        if _isfinite(ay):
            self.ay_f += a * (ay - self.ay_f)

        # Wheels at rest AND the speed estimate (dead-reckoned from ax when the wheels disagree) near
        # zero: locked wheels on a sliding rig must not be taken for standstill (the gyro bias
        # would then learn the real yaw rate). A nan w_max (no usable wheel) is not standstill.
        still = w_max < 0.05 and not (_isfinite(u) and u >= c.standstill_speed)
        if still:
            if not _isfinite(self.standstill_since):
                self.standstill_since = t
            status |= _STANDSTILL
            if (c.gyro_bias_learning and _isfinite(r) and _isfinite(dt)
                    and t - self.standstill_since >= c.gyro_bias_standstill_time):
                b = self.gyro_bias + dt / (c.gyro_bias_time_constant + dt) * (r - self.gyro_bias)
                self.gyro_bias = max(-c.gyro_bias_limit, min(c.gyro_bias_limit, b))
                status |= _GYRO_BIAS_LEARNING
        else:
            self.standstill_since = _nan
        self.t = t
        return ConditionedInputs(t, dt, self.steer, u, kappa, r - self.gyro_bias if _isfinite(r) else _nan,
                                 ay, ax, self.ax_f, self.ay_f, new_r, new_ay, status)


# ==================================================================================================
# Output
# ==================================================================================================
@dataclass(slots=True)
class ObserverOutput:
    """One observer step. Angles rad, rates rad/s, forces N (ISO), ``nan`` where not available."""

    t: float
    hitch_angle: float
    hitch_rate: float
    hitch_angle_std: float
    hitch_rate_std: float
    lateral_velocity: float
    yaw_rate_est: float
    hitch_accel: float
    speed: float
    steer: float
    tire_forces: tuple[float, float, float, float, float]
    nis: float                      # Σ normalised innovations² of the measurements tried (nan if none)
    nis_dof: int                    # how many measurements that sum covers
    status: int                     # ObserverStatus bits
    mode: str                       # 'dynamic' | 'predict_only' | 'kinematic' | 'uninitialised'
    warning: WarningLevel
    time_to_limit: float            # predicted time to leave the safe box, s (inf: not diverging)
    diagnostic: str = ''

    @property
    def status_names(self) -> tuple[str, ...]:
        return status_names(self.status)

    def as_dict(self) -> dict[str, Any]:
        """Plain, JSON-able mapping (non-finite floats become ``None``)."""
        def fl(x: float) -> float | None:
            return float(x) if _isfinite(x) else None
        return {'t': fl(self.t), 'hitch_angle': fl(self.hitch_angle), 'hitch_rate': fl(self.hitch_rate),
                'hitch_angle_std': fl(self.hitch_angle_std), 'hitch_rate_std': fl(self.hitch_rate_std),
                'lateral_velocity': fl(self.lateral_velocity), 'yaw_rate_est': fl(self.yaw_rate_est),
                'hitch_accel': fl(self.hitch_accel), 'speed': fl(self.speed), 'steer': fl(self.steer),
                'tire_forces': [fl(f) for f in self.tire_forces], 'nis': fl(self.nis),
                'nis_dof': self.nis_dof, 'status': int(self.status), 'status_names': list(self.status_names),
                'mode': self.mode, 'warning': self.warning.name, 'time_to_limit': fl(self.time_to_limit),
                'diagnostic': self.diagnostic}


_NAN5 = (_nan,) * 5
_ZERO5 = (0.0,) * 5
_YAW_RATE_REJECTED = int(ObserverStatus.YAW_RATE_REJECTED)
_PREDICT_ONLY = int(ObserverStatus.PREDICT_ONLY)
_LOW_SPEED_KINEMATIC = int(ObserverStatus.LOW_SPEED_KINEMATIC)
_TIME_GAP = int(ObserverStatus.TIME_GAP)
_REINITIALISED = int(ObserverStatus.REINITIALISED)
_DIVERGENCE = int(ObserverStatus.DIVERGENCE)
_NOT_INITIALISED = int(ObserverStatus.NOT_INITIALISED)
_INTERNAL_ERROR = int(ObserverStatus.INTERNAL_ERROR)
_WARNING_DISARMED = int(ObserverStatus.WARNING_DISARMED)
_COVARIANCE_REPAIRED = int(ObserverStatus.COVARIANCE_REPAIRED)
_COVARIANCE_CAPPED = int(ObserverStatus.COVARIANCE_CAPPED)
_LATERAL_ACCEL_REJECTED = int(ObserverStatus.LATERAL_ACCEL_REJECTED)


# ==================================================================================================
# Observer
# ==================================================================================================
class HitchObserver:
    """Hitch-angle EKF plus jackknife warning for one vehicle.

    Parameters
    ----------
    vehicle : the vehicle the observer assumes (it may differ from the real one).
    config : tuning; :func:`load_observer_config` reads ``config/observer.yaml``.
    """

    def __init__(self, vehicle: VehicleParams, config: ObserverConfig | None = None) -> None:
        self.vehicle = vehicle
        self.config = config or ObserverConfig()
        self.config.validate()
        c = self.config
        self.kernel = _Kernel(vehicle)
        self.tires = TireCoefficientCache(vehicle, c.load_refresh_accel_step, c.load_transfer,
                                          c.friction_slip_exponent)
        self.inputs = InputConditioner(vehicle, c)
        self.warning = JackknifeWarning(c.warning)
        self.friction = c.friction
        p = vehicle
        self._bt = p.tractor_wheelbase
        self._e = p.tractor_wheelbase - p.c          # kingpin lead over the drive tandem centre
        self._ft = p.trailer_wheelbase
        self._v_lever = p.tractor_wheelbase - p.a    # CG ahead of the tandem centre
        self._qc = tuple(float(v) for v in c.process_noise_density)
        self._R_r = float(c.yaw_rate_std) ** 2
        self._R_ay = float(c.lateral_accel_std) ** 2
        K = self.kernel
        self._consts = core.as_kernel_vector(core.pack_constants(K.geom, K.P, K.w, self._qc, c.max_step,
                                                                 self._R_r, self._R_ay, c.gate_nis))
        # One compiled call per step, unless a subclass brings its own model (the linear baseline)
        # or the source's pseudo-measurements are on (applied after the update, in Python).
        self._fused = (type(self)._predict is HitchObserver._predict
                       and type(self)._model_eval is HitchObserver._model_eval and not c.pseudo_measurements)
        self._p0 = tuple(s * s for s in c.initial_std)
        self._pmax = tuple(s * s for s in c.max_std)
        # The low-observability regime is a property of this tire model (derated locked tires); a
        # subclass with its own model (the linear baseline) keeps its plain behaviour.
        self._low_obs_capable = c.low_observability and type(self)._predict is HitchObserver._predict
        self._invalid_hitch_var = (0.5 * c.warning.hitch_angle_limit) ** 2
        self.reset()

    # ----------------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything: back to the state before the first frame."""
        self.inputs.reset()
        self.warning.reset()
        self.x = tuple(self.config.initial_state)
        self.P = self._diag(self._p0)
        self.t = _nan
        self.mode = 'uninitialised'
        self.initialised = False
        self.kinematic = False
        self.reinit_count = 0
        self.last_reinit_reason = ''
        self._nis_avg = 0.0
        self._nis_high_since = _nan
        self._consecutive_rejections = 0
        self._grace_until = _nan
        self._kappa_f = (0.0,) * 5
        self._kappa_rate = (0.0,) * 5
        self._kappa_fast = (0.0,) * 5
        self.low_observability = False
        self._predictor_args: tuple = ()
        self._last_output: ObserverOutput | None = None

    def set_friction(self, mu: float) -> None:
        """Set the surface friction the model assumes (e.g. from a friction estimate). Ignores
        non-finite or non-positive values."""
        try:
            m = float(mu)
        except (TypeError, ValueError):
            return
        if _isfinite(m) and m > 0:
            self.friction = m

    @staticmethod
    def _diag(d: Sequence[float]) -> tuple:
        return (d[0], 0.0, 0.0, 0.0, d[1], 0.0, 0.0, d[2], 0.0, d[3])

    # ----------------------------------------------------------------------------------------------
    def step(self, frame: SensorFrame) -> ObserverOutput:
        """Process one frame; never raises (an unexpected internal error is reported, the filter
        re-initialised, and the output flagged ``INTERNAL_ERROR``)."""
        try:
            return self._step(frame)
        except Exception as exc:  # noqa: BLE001 - an on-vehicle component must keep running
            msg = f'internal error: {type(exc).__name__}: {exc}'
            try:
                t = float(getattr(frame, 't', _nan))
            except (TypeError, ValueError):
                t = _nan
            self._reinitialise(msg)
            out = self._make_output(t, ObserverStatus.INTERNAL_ERROR | ObserverStatus.REINITIALISED,
                                    _nan, 0, _NAN5, _nan, _nan, 0.0, msg)
            return out

    def _step(self, frame: Any) -> ObserverOutput:
        c = self.config
        status = 0
        diag = ''
        try:
            t = float(getattr(frame, 't'))
        except (AttributeError, TypeError, ValueError):
            t = _nan
        if not _isfinite(t) or (_isfinite(self.t) and t <= self.t):
            return self._repeat_output(t, ObserverStatus.TIME_INVALID,
                                       'frame time not finite or not advancing: frame ignored')
        dt = t - self.t if _isfinite(self.t) else _nan
        if _isfinite(dt) and dt > c.max_gap:
            diag = f'time gap of {dt:.3f} s (> max_gap {c.max_gap:g} s): re-initialised'
            self._reinitialise(diag)
            status |= ObserverStatus.TIME_GAP | ObserverStatus.REINITIALISED
            dt = _nan
        x = self.x
        inp = self.inputs.process(frame, t, dt, x[1], x[2], x[3])
        status |= inp.status
        self.t = t
        u = inp.speed
        if not _isfinite(u):
            self.mode = 'uninitialised'
            return self._make_output(t, status | ObserverStatus.NOT_INITIALISED, _nan, 0, _NAN5, u,
                                     inp.steer, 0.0, diag)
        if not self.initialised:
            self.initialised = True
            dt = _nan
            self.kinematic = u < c.kinematic_speed_exit
            self.x = tuple(c.initial_state)
            p0 = list(self._p0)
            if self.kinematic:
                # Powered up slowly: the articulation can be anything the yard left it at.
                p0[3] = c.kinematic_initial_hitch_angle_std ** 2
            self.P = self._diag(p0)
        if status & _TIME_GAP:
            # Restart from what this frame says (yaw rate, speed) rather than the stale state.
            self._reinitialise(diag, inp, count=False)

        # --- mode selection with hysteresis ------------------------------------------------------
        if self.kinematic and u > c.kinematic_speed_exit:
            self._leave_kinematic(inp)
        elif not self.kinematic and u < c.kinematic_speed_enter:
            self.kinematic = True

        # Low-passed slips for the warning's prediction (ABS cycles would otherwise dominate it), and
        # the faster-filtered slips and their rate for its slip trend.
        if _isfinite(dt):
            self._kappa_f, self._kappa_fast, self._kappa_rate = core.filter_slips(
                self._kappa_f, self._kappa_fast, self._kappa_rate, inp.kappa, dt,
                c.slip_prediction_time_constant, c.slip_trend_time_constant, c.slip_trend_horizon > 0.0)
        else:
            self._kappa_f = self._kappa_fast = inp.kappa
            self._kappa_rate = _ZERO5

        if self.kinematic:
            status |= _LOW_SPEED_KINEMATIC
            forces, hitch_accel = self._kinematic_step(inp, dt)
            self.mode = 'kinematic'
            nis, dof = _nan, 0
            self.low_observability = False
        else:
            nis, dof, forces, hitch_accel, st, why = self._ekf_step(inp, dt)
            status |= st
            if why:
                diag = f'divergence: {why}: re-initialised'
                status |= _REINITIALISED | _DIVERGENCE
            if self._low_obs_capable:
                if self._low_observability_regime():
                    status |= _LOW_OBSERVABILITY
                    hitch_accel = self._damp_hitch_rate(dt, hitch_accel, True)
                elif self.P[9] > self._invalid_hitch_var:
                    # The estimate is already flagged invalid (σ_γ beyond half the box, e.g. ABS
                    # cycling at low speed): hold the articulation instead of letting the
                    # unobserved model integrate it away.
                    hitch_accel = self._damp_hitch_rate(dt, hitch_accel, False)
        return self._make_output(t, status, nis, dof, forces, u, inp.steer, hitch_accel, diag, inp)

    # ----------------------------------------------------------------------------------------------
    def _predict(self, dt: float, delta: float, u: float, G: tuple):
        """Propagate ``(x, P)`` over ``dt`` (RK4 sub-steps, second-order transition for P).

        Returns ``(x, P, xd, J, F, dF)`` with ``xd`` = rows 0–2 of ``ẋ`` and ``J`` rows 0–2 of the
        Jacobian (flat, 12) at the predicted state, ``F`` the axle forces and ``dF`` their slopes
        ``∂F/∂α``. The linear-model baseline overrides this and :meth:`_model_eval`.
        """
        K = self.kernel
        return core.ekf_predict(self.x, self.P, dt, self.config.max_step, delta, u, G, K.geom, K.P, K.w,
                                self._qc)

    def _model_eval(self, x: tuple, delta: float, u: float, G: tuple):
        """``(xd, J, F, dF)`` of the model at ``x`` (see :meth:`_predict`)."""
        return self.kernel.f_jac(*x, delta, u, G)

    def _ekf_step(self, inp: ConditionedInputs, dt: float):
        c = self.config
        u = inp.speed
        delta = inp.steer
        status = 0
        use_r, use_ay = inp.new_yaw_rate, inp.new_lateral_accel
        G = None
        if self._fused:
            k0, k1, k2, k3, k4 = inp.kappa
            x, P, nis_r, ok_r, nis_ay, ok_ay, pd, hitch_accel, forces = core.ekf_step(
                self.x, self.P, self.tires.base(inp.ax_filtered, inp.ay_filtered), k0, k1, k2, k3, k4,
                *self.tires.friction_factors(self.friction), dt, delta, u, self._consts, use_r,
                inp.yaw_rate, use_ay,
                inp.lateral_accel)
        else:
            G = self.tires.coefficients(inp.ax_filtered, inp.ay_filtered, inp.kappa, self.friction)
            x0, P, xd, J, F, dF = self._predict(dt, delta, u, G)
            xd, J = tuple(xd), tuple(J)
            # Measurements: yaw rate, then Ay = v̇ + u r (H from the Jacobian), each gated.
            x, P, nis_r, ok_r, nis_ay, ok_ay = core.ekf_update(
                x0, P, xd, J, u, use_r, inp.yaw_rate, self._R_r, use_ay, inp.lateral_accel, self._R_ay,
                c.gate_nis)
        nis_sum = 0.0
        nis_clipped = 0.0
        dof = 0
        used = 0
        rejected = 0
        gate = c.gate_nis
        if use_r:
            nis_sum += nis_r
            nis_clipped += min(nis_r, gate) if _isfinite(nis_r) else gate
            dof += 1
            if ok_r:
                used += 1
            else:
                rejected += 1
                status |= _YAW_RATE_REJECTED
        if use_ay:
            nis_sum += nis_ay
            nis_clipped += min(nis_ay, gate) if _isfinite(nis_ay) else gate
            dof += 1
            if ok_ay:
                used += 1
            else:
                rejected += 1
                status |= _LATERAL_ACCEL_REJECTED
        if c.pseudo_measurements and dof:
            # Source (Dunn 2003 §6): zero pseudo-measurements of q and γ with a large variance.
            for idx, std in ((2, c.pseudo_hitch_rate_std), (3, c.pseudo_hitch_angle_std)):
                H = tuple(1.0 if i == idx else 0.0 for i in range(4))
                x, P, _, _ = _scalar_update(x, P, H, -x[idx], std * std, _inf)
        if not self._fused:
            pd = _ldl_positive(P)
            # Outputs at the posterior, first order about the prediction.
            hitch_accel, forces = core.posterior_outputs(x, x0, xd, J, tuple(F), tuple(dF), u, self.kernel.geom)
        if used == 0:
            status |= _PREDICT_ONLY
            self.mode = 'predict_only'
        else:
            self.mode = 'dynamic'

        # Covariance health: symmetric by construction; positive definite checked (LDLᵀ).
        if not pd:
            P = _repair(P, self._p0)
            status |= _COVARIANCE_REPAIRED
        P, capped = _cap(P, self._pmax)
        if capped:
            status |= _COVARIANCE_CAPPED
        self.x = x
        self.P = P

        # Divergence monitors.
        diverged = ''
        if not (_isfinite(x[0]) and _isfinite(x[1]) and _isfinite(x[2]) and _isfinite(x[3])
                # A nan or inf anywhere in P makes its sum non-finite (finite entries large enough to
                # overflow the sum are a blown-up covariance too).
                and _isfinite(sum(P))):
            diverged = 'non-finite state or covariance'
        elif abs(x[3]) > c.max_hitch_angle:
            # Beyond the cab contact no real rig goes: the model has lost the hitch angle (e.g. all
            # wheels locked, where γ hardly affects the measurements).
            diverged = f'hitch angle estimate {math.degrees(x[3]):.0f}° beyond the physical limit'
        in_grace = _isfinite(self._grace_until) and inp.t < self._grace_until
        if dof:
            a = (dt / (c.nis_time_constant + dt)) if _isfinite(dt) and dt > 0 else 1.0
            # Rejected measurements count at most the gate value: a sustained run of rejections
            # still drives the mean past the divergence level (gate > level), a single 50σ outlier
            # does not.
            self._nis_avg += a * (nis_clipped / dof - self._nis_avg)
            # A run of steps each with a gated measurement: sporadic outliers never make one, a
            # failed sensor or a diverged filter does (even while the other measurement passes).
            if rejected:
                self._consecutive_rejections += 1
            else:
                self._consecutive_rejections = 0
        if not in_grace and not diverged:
            if self._nis_avg > c.nis_divergence_level:
                if not _isfinite(self._nis_high_since):
                    self._nis_high_since = inp.t
                elif inp.t - self._nis_high_since >= c.nis_divergence_time:
                    diverged = (f'sustained NIS: mean {self._nis_avg:.1f} per measurement for '
                                f'{inp.t - self._nis_high_since:.2f} s')
            else:
                self._nis_high_since = _nan
            if self._consecutive_rejections >= c.max_consecutive_rejections:
                diverged = (f'{self._consecutive_rejections} consecutive steps with a measurement rejected '
                            f'by the gate')
        if diverged:
            self._reinitialise(diverged, inp)
            x = self.x
            if G is None:
                G = self.tires.coefficients(inp.ax_filtered, inp.ay_filtered, inp.kappa, self.friction)
            xd, J, F, dF = self._model_eval(x, delta, u, G)
            return (nis_sum if dof else _nan), dof, tuple(F), xd[2], status, diverged
        return (nis_sum if dof else _nan), dof, forces, hitch_accel, status, ''

    # ----------------------------------------------------------------------------------------------
    def _low_observability_regime(self) -> bool:
        """True while every axle's low-passed slip magnitude is at least ``lock_slip_enter`` (until one
        falls below ``lock_slip_exit``): all wheels locked, the rig sliding or ploughing.

        Why: a locked tire's lateral force is derated to a small fraction and no longer follows the
        slip angle the way the model's does, so γ hardly affects the measured yaw rate and ``Ay``;
        the estimate then follows the model's (wrong) hitch acceleration and drifts while the NIS
        stays small (no innovation tells). An axle whose slip is unknown (trailer without wheel
        speeds: assumed free rolling, 0) never counts as locked, so the regime needs measured
        evidence on every axle. No plant truth: only the conditioned wheel-speed slips.
        """
        c = self.config
        k = self._kappa_f
        m = min(abs(k[0]), abs(k[1]), abs(k[2]), abs(k[3]), abs(k[4]))
        if self.low_observability:
            self.low_observability = m >= c.lock_slip_exit
        else:
            self.low_observability = m >= c.lock_slip_enter
        return self.low_observability

    def _damp_hitch_rate(self, dt: float, hitch_accel: float, grow: bool) -> float:
        """In the low-observability regime: decay the hitch-rate estimate toward zero with
        ``low_observability_hitch_rate_time_constant`` (a dead-reckoned "articulation held" model
        instead of the unobservable dynamic one), so that γ cannot run away on the model's hitch
        acceleration; its variance grows with ``low_observability_hitch_angle_noise_density``
        (rad²/s), which is honest about what is not known. Returns the hitch acceleration of the damped model (rad/s²)."""
        if not (_isfinite(dt) and dt > 0):
            return hitch_accel
        v, r, q, g = self.x
        s = _exp(-dt / self.config.low_observability_hitch_rate_time_constant)
        self.x = (v, r, q * s, g)
        p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = self.P
        # γ's variance grows as a random walk: after a few seconds σ_γ exceeds half the box and the
        # estimate stays flagged invalid after the regime ends until measurements have pulled it in.
        if grow:
            p33 = min(p33 + self.config.low_observability_hitch_angle_noise_density * dt, self._pmax[3])
        self.P = (p00, p01, p02 * s, p03, p11, p12 * s, p13, p22 * s * s, p23 * s, p33)
        return -q * (1.0 - s) / dt

    def _kinematic_rates(self, g: float, r: float, u: float) -> tuple[float, float, float]:
        """Hitch rate of the no-slip rig and its partial derivatives by γ and r."""
        e, ft = self._e, self._ft
        cg, sg = _cos(g), _sin(g)
        q = (-u * sg + e * r * cg) / ft - r
        return q, (-u * cg - e * r * sg) / ft, e * cg / ft - 1.0

    def _kinematic_step(self, inp: ConditionedInputs, dt: float):
        c = self.config
        u = inp.speed
        r = inp.yaw_rate
        r_var = c.yaw_rate_std ** 2
        if not _isfinite(r):
            # No gyro: the no-slip tractor turns at u·tan(δ)/wheelbase.
            r = u * math.tan(inp.steer) / self._bt
            r_var = (0.1 * r) ** 2 + r_var
        if u < c.standstill_speed:
            r = 0.0   # a rolling-without-slip rig cannot yaw without moving
        g = self.x[3]
        pgg = self.P[9]
        if _isfinite(dt) and dt > 0:
            q1, a1, b1 = self._kinematic_rates(g, r, u)
            # RK2 (midpoint) is plenty for this slow, stable scalar equation.
            gm = g + 0.5 * dt * q1
            qm, am, bm = self._kinematic_rates(gm, r, u)
            g = g + dt * qm
            phi = _exp(am * dt)
            pgg = phi * phi * pgg + (c.kinematic_hitch_noise_density + bm * bm * r_var * dt) * dt
        g = max(-math.pi, min(math.pi, g))
        q, dq_dg, dq_dr = self._kinematic_rates(g, r, u)
        pgg = min(pgg, self._pmax[3])
        v = self._v_lever * r
        self.x = (v, r, q, g)
        pqq = dq_dg * dq_dg * pgg + dq_dr * dq_dr * r_var
        self.P = (self._v_lever ** 2 * r_var, 0.0, 0.0, 0.0, r_var, 0.0, 0.0, pqq + 1e-12,
                  dq_dg * pgg, pgg)
        # ∂q/∂γ·q: the hitch acceleration of the kinematic model with r and u held.
        return _NAN5, dq_dg * q

    def _leave_kinematic(self, inp: ConditionedInputs) -> None:
        v, r, q, g = self.x
        p0 = self._p0
        self.x = (v, r if _isfinite(r) else 0.0, q, g)
        self.P = (p0[0], 0.0, 0.0, 0.0, p0[1], 0.0, 0.0, p0[2], 0.0, self.P[9])
        self.kinematic = False

    def _reinitialise(self, reason: str, inp: ConditionedInputs | None = None, count: bool = True) -> None:
        """Restart the filter from what the measurements say, with the initial covariance."""
        c = self.config
        r = inp.yaw_rate if inp is not None and _isfinite(inp.yaw_rate) else 0.0
        u = inp.speed if inp is not None and _isfinite(inp.speed) else _nan
        if _isfinite(u) and u > 0.1:
            # Steady no-slip articulation for this yaw rate and speed (small angles).
            g = max(-0.5, min(0.5, -(self._ft - self._e) * r / u))
        else:
            g = self.x[3] if _isfinite(self.x[3]) else 0.0
        self.x = (self._v_lever * r, r, 0.0, g)
        self.P = self._diag(self._p0)
        self._nis_avg = 0.0
        self._nis_high_since = _nan
        self._consecutive_rejections = 0
        self._grace_until = (inp.t + c.divergence_grace_time) if inp is not None else _nan
        if count:
            self.reinit_count += 1
            self.last_reinit_reason = reason

    # ----------------------------------------------------------------------------------------------
    def _predict_time_to_limit(self, horizon: float, delta: float, u: float, ax: float, ax_f: float,
                               ay_f: float, kappa: Sequence[float], mu: float,
                               kappa_rate: Sequence[float] | None = None) -> float:
        """Integrate the model forward from the estimate with steer ``delta`` held, speed ``u``
        following ``ax`` (m/s²) and the tires at the loads of the filtered accelerations ``ax_f``,
        ``ay_f`` with slips ``kappa``; time (s) to leave the box, ``inf`` if not within ``horizon``.

        With ``kappa_rate`` (1/s) the slips falling faster than ``slip_trend_min_rate`` are
        extrapolated along their trend, ``κ(τ) = max(κ + κ̇·τ, −1)`` for the first
        ``slip_trend_horizon`` s, and the tires re-derated every prediction step, so that a wheel on
        its way to lock is predicted locked before it is.
        """
        c = self.config
        wc = c.warning
        use = kappa_rate is not None
        return core.predict_time_to_limit(
            self.x, self.tires.base(ax_f, ay_f), tuple(kappa), *self.tires.friction_factors(mu), self._consts,
            delta, u, ax,
            wc.hitch_angle_limit, wc.hitch_rate_limit, c.prediction_step, horizon, c.kinematic_speed_enter,
            wc.min_outward_rate, use, tuple(kappa_rate) if use else _ZERO5, c.slip_trend_horizon,
            c.slip_trend_min_rate, c.prediction_inflection_fraction)

    def _warning_predictor(self, horizon: float) -> float:
        """The warning's time-to-limit prediction for the step being output (see
        :meth:`_predict_time_to_limit`): current steer, speed, braking deceleration, loads and
        filtered slips, with the slip trend when a slip is falling faster than its threshold."""
        inp, u, kf, kr, mu = self._predictor_args
        c = self.config
        trend = kr if (c.slip_trend_horizon > 0.0 and min(kr) < -c.slip_trend_min_rate) else None
        return self._predict_time_to_limit(horizon, inp.steer, u, min(inp.ax_filtered, 0.0), inp.ax_filtered,
                                           inp.ay_filtered, kf, mu, trend)

    def _make_output(self, t: float, status: int, nis: float, dof: int, forces: tuple, u: float,
                     steer: float, hitch_accel: float, diag: str,
                     inp: ConditionedInputs | None = None) -> ObserverOutput:
        wc = self.config.warning
        if self.initialised and not (status & _NOT_INITIALISED):
            v, r, q, g = self.x
            P = self.P
            gstd, qstd = math.sqrt(max(P[9], 0.0)), math.sqrt(max(P[7], 0.0))
            # Low observability (every axle locked): the estimate rests on a held articulation, not
            # on evidence; the warning freezes rather than alarm (or clear) on it.
            valid = (gstd <= 0.5 * wc.hitch_angle_limit and not status & (_INTERNAL_ERROR | _LOW_OBSERVABILITY))
            predictor = None
            if inp is not None and not self.kinematic and wc.prediction == 'model':
                # Called by the warning only while the trajectory diverges.
                self._predictor_args = (inp, u, self._kappa_f, self._kappa_rate, self.friction)
                predictor = self._warning_predictor
            level = self.warning.update(t, g, q, hitch_accel, u, valid, predictor)
            if not self.warning.armed:
                status |= _WARNING_DISARMED
            ttl = self.warning.time_to_limit
        else:
            v = r = q = g = gstd = qstd = _nan
            level = self.warning.level
            ttl = _inf
        out = ObserverOutput(t, g, q, gstd, qstd, v, r, hitch_accel, u, steer, forces, nis, dof, int(status),
                             self.mode, level, ttl, diag)
        self._last_output = out
        return out

    def _repeat_output(self, t: float, status: int, diag: str) -> ObserverOutput:
        last = self._last_output
        if last is None:
            return ObserverOutput(t=t, hitch_angle=_nan, hitch_rate=_nan, hitch_angle_std=_nan,
                                  hitch_rate_std=_nan, lateral_velocity=_nan, yaw_rate_est=_nan,
                                  hitch_accel=_nan, speed=_nan, steer=_nan, tire_forces=_NAN5, nis=_nan,
                                  nis_dof=0, status=int(status | ObserverStatus.NOT_INITIALISED),
                                  mode='uninitialised', warning=self.warning.level, time_to_limit=_inf,
                                  diagnostic=diag)
        return replace(last, t=t, status=int(status | (last.status & ObserverStatus.NOT_INITIALISED)),
                       nis=_nan, nis_dof=0, diagnostic=diag)

    # ----------------------------------------------------------------------------------------------
    @property
    def covariance(self) -> np.ndarray:
        """Current 4×4 covariance of ``[v, r, q, γ]``."""
        return _full(self.P)

    @property
    def state(self) -> np.ndarray:
        return np.array(self.x, dtype=float)


# ==================================================================================================
# Scalar 4×4 algebra on the upper triangle (p00 p01 p02 p03 p11 p12 p13 p22 p23 p33)
# ==================================================================================================
def _full(P: Sequence[float]) -> np.ndarray:
    p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = P
    return np.array([[p00, p01, p02, p03], [p01, p11, p12, p13], [p02, p12, p22, p23], [p03, p13, p23, p33]])


# The numeric kernels live in jackknife_ros.observer.kernels (numba-compiled when available); these names
# are kept for the baselines and the tests.
_propagate = core.propagate
_scalar_update = core.scalar_update
_ldl_positive = core.ldl_positive


def _repair(P: tuple, floor: Sequence[float]) -> tuple:
    """Nearest-ish positive definite matrix: clip the eigenvalues of the symmetric part at a small
    fraction of the initial variances; reset to the initial covariance if P is not finite."""
    M = _full(P)
    if not np.all(np.isfinite(M)):
        return HitchObserver._diag(floor)
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    eps = 1e-9 * min(floor)
    w = np.maximum(w, eps)
    R = (V * w) @ V.T
    return (R[0, 0], R[0, 1], R[0, 2], R[0, 3], R[1, 1], R[1, 2], R[1, 3], R[2, 2], R[2, 3], R[3, 3])


def _cap(P: tuple, pmax: Sequence[float]) -> tuple[tuple, bool]:
    """Scale rows and columns so that no variance exceeds its maximum (keeps P positive definite)."""
    d = (P[0], P[4], P[7], P[9])
    if d[0] <= pmax[0] and d[1] <= pmax[1] and d[2] <= pmax[2] and d[3] <= pmax[3]:
        return P, False
    s = [math.sqrt(mi / di) if di > mi else 1.0 for di, mi in zip(d, pmax)]
    idx = ((0, 0), (0, 1), (0, 2), (0, 3), (1, 1), (1, 2), (1, 3), (2, 2), (2, 3), (3, 3))
    return tuple(p * s[i] * s[j] for p, (i, j) in zip(P, idx)), True

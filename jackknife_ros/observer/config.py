"""Observer tuning: :class:`ObserverConfig` and its YAML file (``config/observer.yaml``)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

from jackknife_ros.common.paths import resolve_config
from jackknife_ros.observer.brake_risk import BrakeRiskConfig, brake_risk_config_from_mapping
from jackknife_ros.observer.faults import SensorCheckConfig, sensor_check_config_from_mapping
from jackknife_ros.observer.road_estimates import RoadEstimateConfig, road_estimate_config_from_mapping
from jackknife_ros.observer.warning import (
    WarningConfig,
    warning_config_from_mapping,
)
from jackknife_ros.vehicle.params import ConfigError, read_config_yaml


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
    slip_min_speed: float = 1.0
    # forward-speed estimator
    speed_consensus_tolerance: float = 0.3
    speed_consensus_tolerance_rel: float = 0.015
    braking_decel: float = 0.8
    wheel_speed_std: float = 0.05
    accel_noise_density: float = 0.05
    accel_bias_walk: float = 0.002
    accel_bias_initial_std: float = 0.1
    accel_bias_limit: float = 0.5
    speed_fall_noise: float = 2.0
    speed_gate: float = 4.0
    speed_std_limit: float = 0.2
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
    max_predict_only_time: float = 0.5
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
    sensor_checks: SensorCheckConfig = field(default_factory=SensorCheckConfig)
    brake_risk: BrakeRiskConfig = field(default_factory=BrakeRiskConfig)
    estimates: RoadEstimateConfig = field(default_factory=RoadEstimateConfig)
    source: str = '<defaults>'

    def validate(self) -> None:
        src = self.source
        for f in fields(self):
            name = f.name
            v = getattr(self, name)
            if name in ('vehicle', 'source', 'warning', 'sensor_checks', 'brake_risk', 'estimates') or isinstance(v, bool):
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
                    'handwheel_limit_margin', 'max_consecutive_rejections', 'max_hitch_angle',
                    'speed_consensus_tolerance', 'braking_decel', 'wheel_speed_std', 'accel_noise_density',
                    'accel_bias_initial_std', 'accel_bias_limit', 'speed_fall_noise', 'speed_gate',
                    'speed_std_limit')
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
        self.sensor_checks.validate(src)
        self.brake_risk.validate(src)
        self.estimates.validate(src)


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
        'slip_min_speed', 'use_trailer_wheel_speeds')},
    'speed': {'consensus_tolerance': ('speed_consensus_tolerance', 'num'),
              'consensus_tolerance_rel': ('speed_consensus_tolerance_rel', 'num'),
              'braking_decel': ('braking_decel', 'num'), 'wheel_speed_std': ('wheel_speed_std', 'num'),
              'accel_noise_density': ('accel_noise_density', 'num'),
              'accel_bias_walk': ('accel_bias_walk', 'num'),
              'accel_bias_initial_std': ('accel_bias_initial_std', 'num'),
              'accel_bias_limit': ('accel_bias_limit', 'num'), 'fall_noise': ('speed_fall_noise', 'num'),
              'gate': ('speed_gate', 'num'), 'std_limit': ('speed_std_limit', 'num')},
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
                   'grace_time': ('divergence_grace_time', 'num'),
                   'max_predict_only_time': ('max_predict_only_time', 'num')},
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
    sections = set(_YAML_LAYOUT) - {''} | {'warning', 'sensor_checks', 'brake_risk', 'estimates', 'description'}
    for top, v in data.items():
        if top in _YAML_LAYOUT['']:
            name, kind = _YAML_LAYOUT[''][top]
            kw[name] = _yaml_value(source, top, kind, v)
        elif top == 'description':
            continue
        elif top == 'warning':
            kw['warning'] = warning_config_from_mapping(v, source)
        elif top == 'sensor_checks':
            kw['sensor_checks'] = sensor_check_config_from_mapping(v, source)
        elif top == 'brake_risk':
            kw['brake_risk'] = brake_risk_config_from_mapping(v, source)
        elif top == 'estimates':
            kw['estimates'] = road_estimate_config_from_mapping(v, source)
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

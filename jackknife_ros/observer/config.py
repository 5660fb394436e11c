"""Observer tuning: :class:`ObserverConfig` and its YAML file (``config/observer.yaml``)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from jackknife_ros.common.config import Config, find_config, read_config_yaml, section, setting
from jackknife_ros.observer.brake_risk import BrakeRiskConfig
from jackknife_ros.observer.faults import SensorCheckConfig
from jackknife_ros.observer.road_estimates import RoadEstimateConfig
from jackknife_ros.observer.warning import WarningConfig


@dataclass(frozen=True)
class ObserverConfig(Config):
    """Observer tuning (SI units). ``config/observer.yaml`` gives every value and its origin."""

    # Declarative settings table, one `setting` per value: rows alike by design, not copy-paste.
    vehicle: str = setting('half_gvw', '', 'vehicle the observer assumes (config/vehicle_<name>.yaml or a '
                           'path)', allow_empty=False)
    friction: float = setting(0.55, '', 'surface friction the tire model assumes', key='friction_mu',
                              gt=0, le=1.5)
    # model
    max_step: float = setting(0.01, 's', 'RK4 sub-step limit', key='model.max_step', gt=0)
    load_transfer: bool = setting(True, '', 'axle loads from measured ax/ay (quasi-static load transfer)',
                                  key='model.load_transfer')
    accel_filter_time_constant: float = setting(0.1, 's', 'low-pass of the accelerations that set the loads',
                                                key='model.accel_filter_time_constant', ge=0)
    load_refresh_accel_step: float = setting(0.05, 'm/s²', 'tire shapes re-evaluated when filtered ax or ay '
                                             'moved this much', key='model.load_refresh_accel_step', ge=0)
    friction_slip_exponent: float = setting(1.0, '', 'p in F(α, κ; μ) = (μ/0.95)·F(α·s, κ·s), s = (0.95/μ)^p '
                                            '(source: 0)',
                                            key='model.friction_slip_exponent', ge=0, le=2)
    # EKF
    initial_state: tuple[float, ...] = setting((0.0, 0.0, 0.0, 0.0), 'm/s, rad/s, rad/s, rad',
                                               'x0 = [v, r, q, γ]', key='ekf.initial_state')
    initial_std: tuple[float, ...] = setting((0.3, 0.03, 0.03, 0.05), 'm/s, rad/s, rad/s, rad',
                                             'initial standard deviations of [v, r, q, γ]',
                                             key='ekf.initial_std', gt=0)
    process_noise_density: tuple[float, ...] = setting(
        (0.02, 1e-3, 2e-3, 1e-6), '(unit)²/s', 'continuous process-noise densities of [v, r, q, γ]',
        key='ekf.process_noise_density', ge=0)
    yaw_rate_std: float = setting(0.006, 'rad/s', 'yaw-rate measurement σ', key='ekf.yaw_rate_std', gt=0)
    lateral_accel_std: float = setting(0.15, 'm/s²', 'lateral-acceleration measurement σ',
                                       key='ekf.lateral_accel_std', gt=0)
    wheel_hitch_rate_std: float = setting(0.1, 'rad/s', 'σ of the hitch rate from the free-rolling steer and '
                                          'trailer wheel pairs; 0 = not used', key='ekf.wheel_hitch_rate_std', ge=0)
    wheel_hitch_rate_settle_time: float = setting(1.0, 's', '… not used this soon after a (re-)initialisation',
                                                  key='ekf.wheel_hitch_rate_settle_time', ge=0)
    pseudo_measurements: bool = setting(False, '', "the source's zero pseudo-measurements of q and γ",
                                        key='ekf.pseudo_measurements')
    pseudo_hitch_rate_std: float = setting(0.7115, 'rad/s', 'pseudo-measurement σ of q',
                                           key='ekf.pseudo_hitch_rate_std', gt=0)
    pseudo_hitch_angle_std: float = setting(0.7115, 'rad', 'pseudo-measurement σ of γ',
                                            key='ekf.pseudo_hitch_angle_std', gt=0)
    gate_nis: float = setting(10.83, '', 'NIS gate per scalar measurement (χ², 1 dof)', key='ekf.gate_nis',
                              gt=0)
    max_std: tuple[float, ...] = setting((3.0, 0.5, 0.5, 0.35), 'm/s, rad/s, rad/s, rad',
                                         'standard deviation caps of [v, r, q, γ] (COVARIANCE_CAPPED)',
                                         key='ekf.max_std', gt=0)
    # inputs
    max_age: float = setting(0.05, 's', 'a measurement older than this is stale', key='inputs.max_age', gt=0)
    future_tolerance: float = setting(0.005, 's', 'stamps this far in the future are accepted',
                                      key='inputs.future_tolerance', ge=0)
    yaw_rate_limit: float = setting(3.0, 'rad/s', 'yaw rates beyond this are out of range',
                                    key='inputs.yaw_rate_limit', gt=0)
    lateral_accel_limit: float = setting(15.0, 'm/s²', 'lateral accelerations beyond this are out of range',
                                         key='inputs.lateral_accel_limit', gt=0)
    longitudinal_accel_limit: float = setting(15.0, 'm/s²', 'longitudinal accelerations beyond this are '
                                              'out of range', key='inputs.longitudinal_accel_limit', gt=0)
    wheel_speed_limit: float = setting(60.0, 'm/s', 'wheel speeds beyond this are out of range',
                                       key='inputs.wheel_speed_limit', gt=0)
    handwheel_limit_margin: float = setting(1.1, '', "hand-wheel angles beyond this × the vehicle's limit "
                                            'are invalid', key='inputs.handwheel_limit_margin', gt=0)
    steer_hold_time: float = setting(0.5, 's', 'last good steer held this long before STEER_LOST',
                                     key='inputs.steer_hold_time', ge=0)
    slip_min_speed: float = setting(1.0, 'm/s', 'no slip ratio below this speed', key='inputs.slip_min_speed',
                                    ge=0)
    free_rolling_max_demand: float = setting(0.02, '', 'a wheel pair gives a yaw rate only below this brake '
                                             'demand (pedal fraction)', key='inputs.free_rolling_max_demand',
                                             ge=0, le=1)
    free_rolling_max_slip: float = setting(0.02, '', '… and while its axle slip is below this',
                                           key='inputs.free_rolling_max_slip', gt=0, le=1)
    radius_ratio_time_constant: float = setting(20.0, 's', "learning time of a wheel pair's tire-radius "
                                                'mismatch on a straight road; 0 = not learnt',
                                                key='inputs.radius_ratio_time_constant', ge=0)
    radius_ratio_min_speed: float = setting(8.0, 'm/s', '… above this speed', key='inputs.radius_ratio_min_speed',
                                            ge=0)
    straight_lateral_accel: float = setting(0.1, 'm/s²', '… while the filtered lateral acceleration is below '
                                            'this', key='inputs.straight_lateral_accel', gt=0)
    radius_ratio_limit: float = setting(0.02, '', 'learnt mismatch limited to ± this',
                                        key='inputs.radius_ratio_limit', ge=0, le=0.1)
    use_trailer_wheel_speeds: bool = setting(True, '', "trailer axles' slip from trailer wheel speeds when "
                                             'published', key='inputs.use_trailer_wheel_speeds')
    # forward-speed estimator
    speed_consensus_tolerance: float = setting(0.3, 'm/s', 'axles agree within this ...',
                                               key='speed.consensus_tolerance', gt=0)
    speed_consensus_tolerance_rel: float = setting(0.015, '', '... plus this × speed',
                                                   key='speed.consensus_tolerance_rel', ge=0)
    braking_decel: float = setting(0.8, 'm/s²', 'below −this a_x every wheel may slip: the fastest is a lower '
                                   'bound only', key='speed.braking_decel', gt=0)
    wheel_speed_std: float = setting(0.05, 'm/s', 'wheel-speed measurement noise', key='speed.wheel_speed_std',
                                     gt=0)
    accel_noise_density: float = setting(0.05, 'm/s²/√Hz', 'accelerometer white noise',
                                         key='speed.accel_noise_density', gt=0)
    accel_bias_walk: float = setting(0.002, 'm/s³/√Hz', 'accelerometer bias random walk',
                                     key='speed.accel_bias_walk', ge=0)
    accel_bias_initial_std: float = setting(0.1, 'm/s²', 'initial accelerometer bias σ',
                                            key='speed.accel_bias_initial_std', gt=0)
    accel_bias_limit: float = setting(0.5, 'm/s²', 'accelerometer bias clamp', key='speed.accel_bias_limit', gt=0)
    speed_fall_noise: float = setting(2.0, 'm/s²', 'uncertainty of the held a_x when none is usable',
                                      key='speed.fall_noise', gt=0)
    speed_gate: float = setting(4.0, 'σ', 'a wheel measurement further than this from the prediction is not '
                                'used', key='speed.gate', gt=0)
    speed_std_limit: float = setting(0.2, 'm/s', 'speed σ above which SPEED_LOST is flagged',
                                     key='speed.std_limit', gt=0)
    # time
    max_gap: float = setting(0.5, 's', 'a gap between frames longer than this re-initialises the filter',
                             key='time.max_gap', gt=0)
    # kinematic mode
    kinematic_speed_enter: float = setting(4.0, 'm/s', 'below this the no-slip kinematic model runs',
                                           key='kinematic.speed_enter', gt=0)
    kinematic_speed_exit: float = setting(5.0, 'm/s', 'above this the EKF resumes', key='kinematic.speed_exit',
                                          gt=0)
    standstill_speed: float = setting(0.3, 'm/s', 'standing still below this', key='kinematic.standstill_speed',
                                      ge=0)
    kinematic_hitch_noise_density: float = setting(1e-5, 'rad²/s', 'process noise of γ in kinematic mode',
                                                   key='kinematic.hitch_angle_noise_density', ge=0)
    kinematic_initial_hitch_angle_std: float = setting(0.35, 'rad', 'γ σ assumed when powered up slowly',
                                                       key='kinematic.initial_hitch_angle_std', ge=0)
    # gyro bias learning at standstill
    gyro_bias_learning: bool = setting(True, '', 'learn the gyro bias while standing still',
                                       key='gyro_bias.learn_at_standstill')
    gyro_bias_standstill_time: float = setting(1.0, 's', 'standing still this long before learning',
                                               key='gyro_bias.standstill_time', ge=0)
    gyro_bias_time_constant: float = setting(3.0, 's', 'first-order filter of the bias',
                                             key='gyro_bias.time_constant', gt=0)
    gyro_bias_rolling_time_constant: float = setting(
        10.0, 's', 'while rolling, the bias is learnt against the steer axle wheel speeds with this time '
        'constant; 0 = only at standstill', key='gyro_bias.rolling_time_constant', ge=0)
    gyro_bias_rolling_min_speed: float = setting(5.0, 'm/s', '… above this speed',
                                                 key='gyro_bias.rolling_min_speed', ge=0)
    gyro_bias_limit: float = setting(0.05, 'rad/s', 'learnt bias limited to ± this', key='gyro_bias.limit',
                                     ge=0)
    # divergence
    nis_time_constant: float = setting(1.0, 's', 'low-pass of the NIS per measurement',
                                       key='divergence.nis_time_constant', gt=0)
    nis_divergence_level: float = setting(8.0, '', 're-initialise when the low-passed NIS stays above this',
                                          key='divergence.nis_level', ge=0)
    nis_divergence_time: float = setting(1.0, 's', '… for this long', key='divergence.nis_time', ge=0)
    max_consecutive_rejections: int = setting(30, '', 're-initialise after this many steps in a row with a '
                                              'gated measurement', key='divergence.max_consecutive_rejections',
                                              ge=1)
    divergence_grace_time: float = setting(1.0, 's', 'no divergence test this soon after a (re-)'
                                           'initialisation', key='divergence.grace_time', ge=0)
    max_predict_only_time: float = setting(0.5, 's', 'no usable yaw rate or a_y this long: estimate '
                                           'unsupported, warning disarmed', key='divergence.max_predict_only_time',
                                           ge=0)
    max_hitch_angle: float = setting(0.5 * math.pi, 'rad', 'a hitch-angle estimate beyond this is a diverged '
                                     'filter', key='divergence.max_hitch_angle', gt=0, le=math.pi)
    # prediction for the warning
    prediction_step: float = setting(0.05, 's', "step of the warning's time-to-limit prediction",
                                     key='prediction.step', gt=0)
    slip_prediction_time_constant: float = setting(0.15, 's', 'low-pass of the wheel slips the prediction '
                                                   'holds', key='prediction.slip_time_constant', ge=0)
    slip_trend_time_constant: float = setting(0.05, 's', 'low-pass of the slips for their trend',
                                              key='prediction.slip_trend_time_constant', ge=0)
    slip_trend_horizon: float = setting(0.3, 's', 'a falling slip is extrapolated this far (0: held slip)',
                                        key='prediction.slip_trend_horizon', ge=0)
    slip_trend_min_rate: float = setting(0.5, '1/s', 'slip falling faster than this counts as locking',
                                         key='prediction.slip_trend_min_rate', ge=0)
    prediction_inflection_fraction: float = setting(0.85, '', 'prediction stops diverging once |q| falls '
                                                    'below this × its peak (0 disables)',
                                                    key='prediction.inflection_fraction', ge=0, le=1)
    # low-observability regime (every measured axle locked)
    low_observability: bool = setting(True, '', 'hold the articulation while every measured axle is locked',
                                      key='observability.enabled')
    lock_slip_enter: float = setting(0.4, '', 'every axle\'s |slip| at least this: locked',
                                     key='observability.lock_slip_enter', gt=0, le=1)
    lock_slip_exit: float = setting(0.25, '', 'one axle\'s |slip| below this: no longer locked',
                                    key='observability.lock_slip_exit', gt=0, le=1)
    low_observability_hitch_rate_time_constant: float = setting(
        0.1, 's', 'hitch-rate estimate decays with this while locked',
        key='observability.hitch_rate_time_constant', gt=0)
    low_observability_hitch_angle_noise_density: float = setting(
        1.5e-3, 'rad²/s', 'γ variance growth while locked', key='observability.hitch_angle_noise_density', ge=0)
    warning: WarningConfig = section(WarningConfig, 'warning', 'phase-plane jackknife warning')
    sensor_checks: SensorCheckConfig = section(SensorCheckConfig, 'sensor_checks',
                                               'sensor fault detection and isolation')
    brake_risk: BrakeRiskConfig = section(BrakeRiskConfig, 'brake_risk',
                                          'wheel-lock prediction from brake demand and ABS state')
    estimates: RoadEstimateConfig = section(RoadEstimateConfig, 'estimates',
                                            'online road-friction and rig-mass estimates')
    source: str = '<defaults>'

    def relation_problems(self) -> Iterator[tuple[str, str]]:
        if any(m < s for m, s in zip(self.max_std, self.initial_std)):
            yield 'ekf.max_std', 'must be ≥ ekf.initial_std for every state'
        if self.kinematic_speed_exit <= self.kinematic_speed_enter:
            yield 'kinematic.speed_exit', 'must exceed kinematic.speed_enter (hysteresis)'
        if self.standstill_speed >= self.kinematic_speed_enter:
            yield 'kinematic.standstill_speed', 'must be below kinematic.speed_enter'
        if not self.lock_slip_exit < self.lock_slip_enter:
            yield 'observability.lock_slip_exit', 'must be below observability.lock_slip_enter (hysteresis)'
        if self.max_step > self.max_gap:
            yield 'model.max_step', 'must not exceed time.max_gap'


def load_observer_config(path: str | Path = 'observer') -> ObserverConfig:
    """Load ``config/observer.yaml`` (or a given file); errors name the file, key and problem."""
    p = find_config(path)
    return ObserverConfig.from_mapping(read_config_yaml(p), str(p))

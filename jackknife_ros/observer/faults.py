"""Sensor fault detection and isolation for the observer's inputs (no ROS import).

Every frame, :class:`SensorMonitor` decides for each of the fourteen input channels — yaw rate,
lateral and longitudinal acceleration, hand-wheel angle and the ten hub speeds — whether the
estimators may use it, and says why not. Two layers:

1. **Signal checks** (compiled, :func:`jackknife_ros.observer.fault_kernels.check_signals`): range,
   steps no physical signal can make (``JUMP``), bit-identical values where the sensor carries noise
   (``STUCK``), one-sample spikes and bursts of them (``ERRATIC``). They catch every abrupt fault in
   the frame it appears, before the value reaches the filter.
2. **Cross-checks** (analytic redundancy, compiled, :func:`jackknife_ros.observer.fault_kernels.cross_check`): each hub against the
   rig's speed and yaw rate (the speed estimator's wheel consensus does not need the hub being
   judged; under braking the tops of the wheel's ABS recoveries, where a braked wheel rolls at the
   rig's speed and never faster, :func:`~jackknife_ros.observer.fault_kernels.wheel_tops`); the gyro against the yaw rate of the unbraked steer axle's wheel-speed difference; the lateral
   accelerometer against ``u·r`` (steady state, low-passed); the longitudinal accelerometer against
   the wheels' deceleration; the hand-wheel against the yaw rate its steady-state gain predicts,
   only where the tires are far from their limit (a plough-out is physics, not a sensor fault).
   They catch biases, wrong signs and values stuck away from the truth, and they are what re-admits
   a channel after a latched fault: a channel comes back only after agreeing with its witnesses for
   ``readmit_time``.

What a faulted channel costs is decided by the estimators: a faulted gyro or accelerometer is a
missing measurement, a faulted hub is a hub without a sensor, a faulted hand-wheel is replaced by
the steer the yaw rate implies. Faults are reported with J1939-style SPN/FMI codes
(:func:`fault_records`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jackknife_ros.common.config import Config, setting
from jackknife_ros.observer import fault_kernels as fk
from jackknife_ros.observer.sensor_frame import HUB_NAMES

CHANNEL_NAMES = ('yaw_rate', 'lateral_accel', 'longitudinal_accel', 'handwheel_angle') + tuple(
    f'wheel_{h}' for h in HUB_NAMES)
YAW, AY, AX, HW = 0, 1, 2, 3
CODE_NAMES = {fk.OK: 'ok', fk.MISSING: 'missing', fk.OUT_OF_RANGE: 'out of range', fk.JUMP: 'jump',
              fk.STUCK: 'stuck', fk.SPIKE: 'spike', fk.ERRATIC: 'erratic', fk.INCONSISTENT: 'inconsistent',
              fk.LOST: 'signal lost'}
#: J1939 SPNs of the channels (SAE J1939-71): VDC2 steering wheel angle 1807, yaw rate 1808, lateral
#: 1809 and longitudinal acceleration 1810; ABS wheel-speed sensors 789–794 (axles 1–3, left/right).
#: The trailer's hubs are numbered by the trailer ECU (ISO 11992) and have no tractor-side SPN.
CHANNEL_SPN = (1808, 1809, 1810, 1807, 789, 790, 791, 792, 793, 794, None, None, None, None)
#: Failure mode identifiers (J1939-73): 2 data erratic or incorrect, 9 abnormal update rate,
#: 10 abnormal rate of change, 13 out of calibration, 0/1 above/below the normal range.
CODE_FMI = {fk.LOST: 9, fk.JUMP: 10, fk.SPIKE: 10, fk.ERRATIC: 2, fk.STUCK: 2, fk.INCONSISTENT: 13}
#: Codes that mean "this channel is faulty" (not merely absent: a hub without a sensor is MISSING).
FAULT_CODES = frozenset((fk.OUT_OF_RANGE, fk.JUMP, fk.STUCK, fk.SPIKE, fk.ERRATIC, fk.INCONSISTENT, fk.LOST))


@dataclass(frozen=True)
class SensorCheckConfig(Config):
    """Thresholds of the signal checks and cross-checks (SI). ``config/observer.yaml`` section
    ``sensor_checks`` says why each value has the size it has."""

    # Declarative settings table, one `setting` per value: rows alike by design, not copy-paste.
    enabled: bool = setting(True, '', 'signal checks and cross-checks on (range checks always are)')
    # the fastest the true signal changes (per s) and the noise allowance of the jump test
    yaw_rate_max_rate: float = setting(5.0, 'rad/s²', 'jump test: fastest true yaw-rate change', ge=0)
    yaw_rate_jump_margin: float = setting(0.03, 'rad/s', 'jump test: yaw-rate noise allowance', ge=0)
    lateral_accel_max_rate: float = setting(40.0, 'm/s³', 'jump test: fastest true a_y change', ge=0)
    lateral_accel_jump_margin: float = setting(0.5, 'm/s²', 'jump test: a_y noise allowance', ge=0)
    longitudinal_accel_max_rate: float = setting(40.0, 'm/s³', 'jump test: fastest true a_x change', ge=0)
    longitudinal_accel_jump_margin: float = setting(0.5, 'm/s²', 'jump test: a_x noise allowance', ge=0)
    handwheel_max_rate: float = setting(30.0, 'rad/s', 'jump test: fastest hand wheel (1700°/s: beyond any '
                                        'driver)', ge=0)
    handwheel_jump_margin: float = setting(0.05, 'rad', 'jump test: hand-wheel noise allowance', ge=0)
    wheel_speed_max_rate: float = setting(600.0, 'm/s²', 'jump test: fastest wheel-speed change at the tread',
                                          ge=0)
    wheel_speed_jump_margin: float = setting(0.5, 'm/s', 'jump test: wheel-speed noise allowance', ge=0)
    # one-sample spikes (excursion from both neighbours)
    yaw_rate_spike: float = setting(0.03, 'rad/s', 'one-sample spike: excursion from both neighbours', ge=0)
    lateral_accel_spike: float = setting(0.6, 'm/s²', 'one-sample spike of a_y', ge=0)
    longitudinal_accel_spike: float = setting(0.6, 'm/s²', 'one-sample spike of a_x', ge=0)
    handwheel_spike: float = setting(0.06, 'rad', 'one-sample spike of the hand wheel', ge=0)
    wheel_speed_spike: float = setting(1.0, 'm/s', 'one-sample spike of a wheel speed', ge=0)
    # stuck: bit-identical for this long (s, 0 = off) while |value| ≥ the floor
    yaw_rate_stuck_time: float = setting(0.3, 's', 'stuck: bit-identical this long (0 = off)', ge=0)
    lateral_accel_stuck_time: float = setting(0.3, 's', 'stuck a_y: bit-identical this long (0 = off)', ge=0)
    longitudinal_accel_stuck_time: float = setting(0.3, 's', 'stuck a_x: bit-identical this long (0 = off)',
                                                   ge=0)
    handwheel_stuck_time: float = setting(0.4, 's', 'stuck hand wheel: bit-identical this long (0 = off)', ge=0)
    wheel_speed_stuck_time: float = setting(0.3, 's', 'stuck wheel speed: bit-identical this long (0 = off)',
                                            ge=0)
    wheel_speed_stuck_floor: float = setting(1.0, 'm/s', 'a wheel below this may read a constant (at rest)',
                                             ge=0)
    # erratic: this many events within the window (s)
    erratic_events: int = setting(3, '', 'erratic: this many check events within erratic_window', ge=2)
    erratic_window: float = setting(0.5, 's', 'erratic: the window', gt=0)
    erratic_quiet_time: float = setting(0.2, 's', 'an erratic channel is used again after this without an event',
                                        gt=0)
    # cross-checks
    readmit_time: float = setting(0.3, 's', 'agreement before a faulted channel is used again', gt=0)
    readmit_probation: float = setting(1.0, 's', 'a re-admitted yaw rate or a_y that the filter\'s gate rejects '
                                       'within this is faulted again', ge=0)
    min_speed: float = setting(3.0, 'm/s', 'no cross-check below this (slips, u·r meaningless)', ge=0)
    hub_tolerance: float = setting(0.6, 'm/s', 'hub against the consensus: tolerance ...', ge=0)
    hub_tolerance_rel: float = setting(0.04, '', '... plus this × speed', ge=0)
    hub_time: float = setting(0.15, 's', '... for this long', ge=0)
    hub_top_leak: float = setting(2.0, 'm/s²', 'under braking a hub is judged by the tops of its ABS recoveries, '
                                  'carried down at the rig\'s deceleration plus this', ge=0)
    hub_top_age: float = setting(0.6, 's', 'braking: a faulted hub comes back after this below the rig\'s speed '
                                 '(one ABS cycle), having reached it since the fault', gt=0)
    wheel_decel_time_constant: float = setting(0.4, 's', 'low-pass of the fastest tractor hub\'s rate while the '
                                               'ABS cycles it: the rig\'s deceleration without a_x', gt=0)
    yaw_rate_tolerance: float = setting(0.03, 'rad/s', 'yaw rate against u·(wheel-speed difference): '
                                        'tolerance ...', ge=0)
    yaw_rate_tolerance_rel: float = setting(0.1, '', '... plus this × |r|', ge=0)
    yaw_rate_time: float = setting(0.2, 's', '... for this long', ge=0)
    lateral_accel_tolerance: float = setting(0.8, 'm/s²', 'a_y against u·r: tolerance ...', ge=0)
    lateral_accel_tolerance_rel: float = setting(0.2, '', '... plus this × |a_y|', ge=0)
    lateral_accel_time: float = setting(0.2, 's', '... for this long', ge=0)
    longitudinal_accel_tolerance: float = setting(0.6, 'm/s²', 'a_x against the wheels\' speed change: '
                                                  'tolerance ...', ge=0)
    longitudinal_accel_time: float = setting(0.2, 's', '... for this long', ge=0)
    handwheel_tolerance: float = setting(0.04, 'rad/s', 'hand wheel against the yaw rate it implies: '
                                         'tolerance ...', ge=0)
    handwheel_tolerance_rel: float = setting(0.35, '', '... plus this × |r|', ge=0)
    handwheel_time: float = setting(0.4, 's', '... for this long', ge=0)
    handwheel_max_lateral_accel: float = setting(2.0, 'm/s²', 'no hand-wheel check above this |a_y| (tires '
                                                 'may saturate)', ge=0)
    sliding_slip: float = setting(0.3, '', 'axle slip beyond which the rig may slide (no u·r check)', ge=0)
    cross_check_time_constant: float = setting(0.15, 's', 'low-pass of the cross-check residuals', gt=0)
    yaw_lag_time_constant: float = setting(0.35, 's', "the yaw rate's lag behind the steer", gt=0)

    def cross_check_params(self) -> tuple[float, ...]:
        """The cross-check thresholds in the order of :func:`fault_kernels.cross_check
        <jackknife_ros.observer.fault_kernels.cross_check>`."""
        return tuple(float(x) for x in (
            self.readmit_time, self.min_speed, self.hub_tolerance, self.hub_tolerance_rel, self.hub_time,
            self.yaw_rate_tolerance, self.yaw_rate_tolerance_rel, self.yaw_rate_time, self.lateral_accel_tolerance,
            self.lateral_accel_tolerance_rel, self.lateral_accel_time, self.longitudinal_accel_tolerance,
            self.longitudinal_accel_time, self.handwheel_tolerance, self.handwheel_tolerance_rel, self.handwheel_time,
            self.handwheel_max_lateral_accel, self.sliding_slip, self.cross_check_time_constant,
            self.yaw_lag_time_constant, 1.0 if self.enabled else 0.0, self.hub_top_leak,
            self.hub_top_age, self.wheel_decel_time_constant))


@dataclass(frozen=True)
class FaultRecord:
    """One active sensor fault, as the observer reports it."""

    channel: str
    code: int
    spn: int | None
    fmi: int
    since: float

    @property
    def text(self) -> str:
        spn = f'SPN {self.spn} ' if self.spn is not None else ''
        return f'{self.channel}: {CODE_NAMES[self.code]} ({spn}FMI {self.fmi})'


class SensorMonitor:
    """Per-channel usability of the observer's inputs, frame by frame (module docstring): the
    state, configuration and verdicts of the compiled checks, which
    :func:`~jackknife_ros.observer.input_kernels.condition_step` runs on :attr:`values` (the frame's
    raw values, written by the conditioner); :attr:`usable` (14 bools) says what the estimators may
    use and :attr:`codes` (14 ints) why not.
    """

    def __init__(self, config: SensorCheckConfig, yaw_rate_limit: float,
                 lateral_accel_limit: float, longitudinal_accel_limit: float, handwheel_limit: float,
                 wheel_speed_limit: float) -> None:
        self.config = c = config
        n = fk.N_CHANNELS
        lo = np.array([-yaw_rate_limit, -lateral_accel_limit, -longitudinal_accel_limit, -handwheel_limit]
                     + [-0.5] * 10)
        hi = np.array([yaw_rate_limit, lateral_accel_limit, longitudinal_accel_limit, handwheel_limit]
                     + [wheel_speed_limit] * 10)
        rate = np.array([c.yaw_rate_max_rate, c.lateral_accel_max_rate, c.longitudinal_accel_max_rate,
                               c.handwheel_max_rate] + [c.wheel_speed_max_rate] * 10)
        margin = np.array([c.yaw_rate_jump_margin, c.lateral_accel_jump_margin,
                                 c.longitudinal_accel_jump_margin, c.handwheel_jump_margin]
                     + [c.wheel_speed_jump_margin] * 10)
        spike = np.array([c.yaw_rate_spike, c.lateral_accel_spike, c.longitudinal_accel_spike,
                                c.handwheel_spike] + [c.wheel_speed_spike] * 10)
        stuck_time = np.array([c.yaw_rate_stuck_time, c.lateral_accel_stuck_time,
                                     c.longitudinal_accel_stuck_time, c.handwheel_stuck_time]
                     + [c.wheel_speed_stuck_time] * 10)
        stuck_min = np.array([0.0, 0.0, 0.0, 0.0] + [c.wheel_speed_stuck_floor] * 10)
        quiet = np.full(n, c.erratic_quiet_time)
        if not c.enabled:
            rate[:] = math.inf
            spike[:] = math.inf
            stuck_time[:] = 0.0
        # The float arrays are views of two vectors (fault_kernels.monitor_views), which is how the
        # compiled conditioning receives them.
        self.block = np.full(fk.N_BLOCK, math.nan)
        self.settings = np.empty(fk.N_SETTINGS)
        self.values, self.state, self.aux, self.cfg, self.cross_params, _, _ = fk.monitor_views(self.block,
                                                                                                self.settings)
        #: Per-channel configuration of the signal checks (14 × N_CFG, columns fk.C_*).
        self.cfg[:] = np.column_stack((lo, hi, rate, margin, spike, stuck_time, stuck_min, quiet))
        self._hi = hi
        #: Cross-check thresholds (fault_kernels.cross_check) and their scalar state (aux).
        self.cross_params[:] = c.cross_check_params()
        self.settings[fk.K_ERRATIC_EVENTS] = float(c.erratic_events)
        self.settings[fk.K_ERRATIC_WINDOW] = c.erratic_window
        self.codes = np.zeros(n, dtype=np.int64)
        self.usable = np.zeros(n, dtype=np.bool_)
        self.reset()

    def reset(self) -> None:
        self.state[:] = math.nan
        self.state[:, fk.S_CODE] = fk.OK
        self.state[:, fk.S_EVENTS] = 0.0
        self.codes[:] = fk.MISSING
        self.usable[:] = False
        self.aux[:] = math.nan
        self.aux[fk.A_DU] = 0.0
        self.aux[fk.A_V_RATE] = 0.0

    # ----------------------------------------------------------------------------------------------
    def gate_rejected(self, channel: int, t: float) -> None:
        """The filter's gate rejected ``channel``'s sample (:data:`YAW` or :data:`AY`) at ``t`` (s):
        latched again if the channel is on probation after a fault (:func:`fault_kernels.probation_reject
        <jackknife_ros.observer.fault_kernels.probation_reject>`); it is then unusable from the next frame."""
        fk.probation_reject(self.state, channel, t, self.config.readmit_probation)

    def faults(self) -> tuple[FaultRecord, ...]:
        """The channels flagged faulty now (codes in :data:`FAULT_CODES`), as reportable records."""
        out = []
        for ch in range(fk.N_CHANNELS):
            code = int(self.codes[ch])
            if code in FAULT_CODES:
                fmi = CODE_FMI.get(code, 2)
                if code == fk.OUT_OF_RANGE:
                    fmi = 0 if self.values[ch] > self._hi[ch] else 1
                # Latched faults date from when they were set; a lost or out-of-range signal from the
                # last sample that was fine.
                since = self.state[ch, fk.S_CODE_T] if code >= fk.JUMP and code != fk.LOST else self.state[ch, fk.S_RAW_T]
                out.append(FaultRecord(CHANNEL_NAMES[ch], code, CHANNEL_SPN[ch], fmi, float(since)))
        return tuple(out)

"""Input conditioning shared by the EKF and the baselines: validated steer, forward speed,
per-axle slips, filtered accelerations and the gyro bias, from one :class:`SensorFrame`.

Here the frame's fields become numbers; everything else, from the stamps' freshness to the
wheel-pair yaw rates, is one compiled call per frame (:mod:`jackknife_ros.observer.conditioning_kernel`).
"""
from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import Any

import numpy as np

from jackknife_ros.observer import conditioning_kernel as ck
from jackknife_ros.observer.config import ObserverConfig
from jackknife_ros.observer.faults import SensorMonitor
from jackknife_ros.observer.input_kernels import steer_gain
from jackknife_ros.vehicle.linear_model import steady_state_gains
from jackknife_ros.vehicle.params import VehicleParams

_nan = math.nan

_F64 = np.dtype(np.float64)
_NO_WHEELS = np.full(10, _nan)
_ALL_STAMPS = ck.IMU_STAMP | ck.STEERING_STAMP | ck.WHEEL_STAMP
#: The frame's fields the conditioner reads, and what a frame without one counts as.
_FIELD_DEFAULTS = (('imu_stamp', _nan), ('steering_stamp', _nan), ('wheel_speed_stamp', _nan), ('wheel_speed', None),
                   ('yaw_rate', _nan), ('lateral_accel', _nan), ('longitudinal_accel', _nan),
                   ('handwheel_angle', _nan), ('brake_demand', _nan), ('tractor_abs', _nan), ('trailer_abs', _nan),
                   ('brake_stamp', _nan))
_frame_fields = operator.attrgetter(*(name for name, _ in _FIELD_DEFAULTS))


def _number(value: Any) -> float:
    """``value`` as a float, nan if it is not a number."""
    if value.__class__ is float:
        return value
    try:
        return float(value)
    except (TypeError, ValueError):
        return _nan


def _stamp_numbers(imu: Any, steering: Any, wheels: Any) -> tuple[float, float, float, int]:
    """The three stamps as floats (nan where not a number) and the bits
    (:data:`~jackknife_ros.observer.conditioning_kernel.IMU_STAMP` …) of those that were numbers:
    a stamp that is not a number makes its sample stale, a nan stamp means "as of the frame time"."""
    out = []
    bits = 0
    for bit, stamp in ((ck.IMU_STAMP, imu), (ck.STEERING_STAMP, steering), (ck.WHEEL_STAMP, wheels)):
        try:
            out.append(float(stamp))
            bits |= bit
        except (TypeError, ValueError):
            out.append(_nan)
    return out[0], out[1], out[2], bits


def _hub_speeds(ws: Any) -> np.ndarray:
    """Ten hub speeds (m/s) from anything that is not already a float array of them: nan where
    absent (``None``) or malformed."""
    if ws is None:
        return _NO_WHEELS
    try:
        wl = [float(x) for x in ws]
    except (TypeError, ValueError):
        return _NO_WHEELS
    return np.array(wl, dtype=np.float64) if len(wl) == 10 else _NO_WHEELS


@dataclass(slots=True)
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
    brake_demand: float = _nan         # pedal fraction 0–1, nan unknown or stale
    tractor_abs: float = _nan          # ABS states (sensor_frame.ABS_*), nan unknown or stale
    trailer_abs: float = _nan
    wheel_hitch_rate: float = _nan     # trailer − tractor yaw rate from free-rolling wheel pairs, rad/s,
                                       # nan if not usable or not new


class InputConditioner:
    """Validates a :class:`SensorFrame` and derives steer, speed, slips and filtered accelerations.

    Every channel goes through the :class:`~jackknife_ros.observer.faults.SensorMonitor` first: what
    it flags is not used (a faulted hand wheel is replaced by the steer the yaw rate implies). The
    forward speed comes from :func:`~jackknife_ros.observer.input_kernels.estimate_speed`. Also
    learns the gyro bias at standstill (all wheel speeds ~0 for ``gyro_bias_standstill_time``).
    """

    def __init__(self, params: VehicleParams, config: ObserverConfig) -> None:
        self.params = params
        self.config = config
        tr = params.tires
        self._hw_limit = math.radians(params.handwheel_limit_deg) * config.handwheel_limit_margin
        c = config
        # The state and the constants of the compiled conditioning, the sensor monitor's included,
        # each one vector (conditioning_kernel.split_vectors and conditioner_views name the parts,
        # as views): a compiled call unboxes each array argument (~0.2 µs).
        self._vectors = (np.zeros(ck.N_STATE_VECTOR), np.empty(ck.N_CONSTANT_VECTOR))
        monitor_block, monitor_settings, self._block, self._constants = ck.split_vectors(*self._vectors)
        self.monitor = SensorMonitor(c.sensor_checks, c.yaw_rate_limit, c.lateral_accel_limit,
                                     c.longitudinal_accel_limit, self._hw_limit, c.wheel_speed_limit, monitor_block,
                                     monitor_settings)
        (self._speed_state, self._state, speed_params, settings, half_tracks, self._gain, _,
         _) = ck.conditioner_views(self._block, self._constants)
        speed_params[:] = (c.speed_consensus_tolerance, c.speed_consensus_tolerance_rel, c.braking_decel,
                           c.wheel_speed_std, c.accel_noise_density, c.accel_bias_walk, c.speed_fall_noise,
                           c.speed_gate, c.accel_bias_limit, c.slip_min_speed,
                           1.0 if c.use_trailer_wheel_speeds else 0.0, c.accel_bias_initial_std, c.speed_std_limit)
        settings[:] = ck.settings_vector(c)
        half_tracks[:] = (0.5 * tr.track_steer, 0.5 * tr.track_dual, 0.5 * tr.track_dual, 0.5 * tr.track_dual,
                          0.5 * tr.track_dual)
        # Steady-state yaw-rate gain r/δ (1/s) of the linear 5-axle model over speed: the hand wheel's
        # cross-check and, with the hand wheel faulted, the steer the yaw rate implies.
        self._gain[:] = [steady_state_gains(params, float(u)).yaw_rate_gain for u in range(2, 2 + ck.N_GAIN)]
        self._constants[ck.C_TRACK_STEER] = float(tr.track_steer)
        self._constants[ck.C_STEERING_RATIO] = params.steering_ratio
        self._constants[ck.C_HITCH_ANGLE_LIMIT] = c.warning.hitch_angle_limit
        self._constants[ck.C_HITCH_RATE_LIMIT] = c.warning.hitch_rate_limit
        # The arrays are updated in place, never replaced: bound once.
        mon = self.monitor
        self._kernel_arrays = (*self._vectors, mon.codes, mon.usable)
        self.reset()

    def reset(self) -> None:
        self.t = _nan
        self._speed_state[:] = (_nan, _nan, 0.0, 0.0, 0.0, 0.0, _nan)
        st = self._state
        st[:] = 0.0
        st[ck.S_STEER_T] = st[ck.S_STANDSTILL] = st[ck.S_LAST_R] = st[ck.S_LAST_AY] = st[ck.S_LAST_WHEELS] = _nan
        self.monitor.reset()

    @property
    def gyro_bias(self) -> float:
        """The gyro's learnt bias, rad/s."""
        return float(self._state[ck.S_GYRO_BIAS])

    @property
    def radius_ratio(self) -> list[float]:
        """Learnt tire-radius mismatch (rR − rL) / (rR + rL) of each wheel pair of
        :data:`~jackknife_ros.observer.conditioning_kernel.PAIR_LEFT_HUB`."""
        return self._state[ck.S_RATIO:ck.S_RATIO + 3].tolist()

    # ----------------------------------------------------------------------------------------------
    @property
    def speed(self) -> float:
        """The forward-speed estimate, m/s (nan before the first)."""
        return float(self._speed_state[0])

    @property
    def speed_std(self) -> float:
        """Its standard deviation, m/s."""
        return math.sqrt(max(float(self._speed_state[1]), 0.0))

    @property
    def accel_bias(self) -> float:
        """The longitudinal accelerometer's estimated bias, m/s²."""
        return float(self._speed_state[4])

    def steer_gain(self, u: float) -> float:
        """Steady-state yaw-rate gain r/δ (1/s) at forward speed ``u`` (m/s); nan below 2 m/s."""
        return steer_gain(self._gain, u)

    def process(self, frame: Any, t: float, dt: float, state_v: float, state_r: float, state_q: float,
                state_gamma: float, trusted: bool = True) -> ConditionedInputs:
        """Condition one frame taken at time ``t`` (already validated), ``dt`` after the previous
        one (nan on the first). ``state_*`` are the current estimates (lateral velocity, yaw rate,
        hitch rate and angle: the turn correction of the wheel slips, the accelerometer's v·r term
        and fallbacks); ``trusted`` whether the filter vouches for those estimates (the cross-checks'
        kinematics hold only where they are also inside the rig's normal envelope,
        :func:`~jackknife_ros.observer.conditioning_kernel.normal_state`). Here only the frame's
        fields become numbers (whatever the frame holds); the rest is one compiled call
        (:func:`~jackknife_ros.observer.conditioning_kernel.condition_frame`)."""
        try:
            (imu_stamp, steering_stamp, wheel_stamp, ws, r, ay, ax, hw, demand, tractor_abs, trailer_abs,
             brake_stamp) = _frame_fields(frame)
        except AttributeError:
            (imu_stamp, steering_stamp, wheel_stamp, ws, r, ay, ax, hw, demand, tractor_abs, trailer_abs,
             brake_stamp) = (getattr(frame, name, default) for name, default in _FIELD_DEFAULTS)
        if imu_stamp.__class__ is float and steering_stamp.__class__ is float and wheel_stamp.__class__ is float:
            stamps = _ALL_STAMPS
        else:
            imu_stamp, steering_stamp, wheel_stamp, stamps = _stamp_numbers(imu_stamp, steering_stamp, wheel_stamp)
        if not (ws.__class__ is np.ndarray and ws.dtype == _F64 and ws.shape == (10,)):
            ws = _hub_speeds(ws)
        if not (r.__class__ is float and ay.__class__ is float and ax.__class__ is float and hw.__class__ is float
                and demand.__class__ is float and tractor_abs.__class__ is float
                and trailer_abs.__class__ is float and brake_stamp.__class__ is float):
            num = _number
            r, ay, ax, hw, demand = num(r), num(ay), num(ax), num(hw), num(demand)
            tractor_abs, trailer_abs, brake_stamp = num(tractor_abs), num(trailer_abs), num(brake_stamp)
        state_vector, constant_vector, codes, usable = self._kernel_arrays
        (status, steer, u, kappa, r, ay, ax, ax_f, ay_f, new_r, new_ay, demand, tractor_abs, trailer_abs,
         q_wheels) = ck.condition_frame(
            t, dt, r, ay, ax, imu_stamp, hw, steering_stamp, ws, wheel_stamp, stamps, demand, tractor_abs,
            trailer_abs, brake_stamp, state_vector, constant_vector, codes, usable, state_v, state_r, state_q,
            state_gamma, trusted)
        self.t = t
        return ConditionedInputs(t, dt, steer, u, kappa, r, ay, ax, ax_f, ay_f, new_r, new_ay, status, demand,
                                 tractor_abs, trailer_abs, q_wheels)

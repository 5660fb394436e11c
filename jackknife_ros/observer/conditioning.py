"""Input conditioning shared by the EKF and the baselines: validated steer, forward speed,
per-axle slips, filtered accelerations and the gyro bias, from one :class:`SensorFrame`."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from jackknife_ros.observer import kernels as core
from jackknife_ros.observer.config import ObserverConfig
from jackknife_ros.observer.output import ObserverStatus
from jackknife_ros.vehicle.params import VehicleParams

_isfinite = math.isfinite
_nan = math.nan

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
_NAN10_KERNEL = core.as_kernel_vector((math.nan,) * 10)
_F64 = np.dtype(np.float64)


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

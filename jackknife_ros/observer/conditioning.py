"""Input conditioning shared by the EKF and the baselines: validated steer, forward speed,
per-axle slips, filtered accelerations and the gyro bias, from one :class:`SensorFrame`."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from jackknife_ros.observer.config import ObserverConfig
from jackknife_ros.observer.fault_kernels import HUB0, MISSING, OUT_OF_RANGE
from jackknife_ros.observer.faults import SensorMonitor
from jackknife_ros.observer.input_kernels import condition_step, steer_gain
from jackknife_ros.observer.output import ObserverStatus
from jackknife_ros.observer.sensor_frame import ABS_ACTIVE
from jackknife_ros.vehicle.linear_model import steady_state_gains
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
_YAW_RATE_FAULT = int(ObserverStatus.YAW_RATE_FAULT)
_LATERAL_ACCEL_FAULT = int(ObserverStatus.LATERAL_ACCEL_FAULT)
_HANDWHEEL_FAULT = int(ObserverStatus.HANDWHEEL_FAULT)
_WHEEL_SPEED_FAULT = int(ObserverStatus.WHEEL_SPEED_FAULT)
_STEER_FROM_YAW_RATE = int(ObserverStatus.STEER_FROM_YAW_RATE)
_SLIP_UNKNOWN = int(ObserverStatus.SLIP_UNKNOWN)
_HUB_BITS = ((1 << 10) - 1) << HUB0
#: Left hub (0–9) of each wheel pair whose speed difference measures a yaw rate: steer axle, trailer
#: axles 4 and 5.
_PAIR_LEFT_HUB = (0, 6, 8)
_F64 = np.dtype(np.float64)


def _number(value: Any) -> float:
    """``value`` as a float, nan if it is not a number."""
    if value.__class__ is float:
        return value
    try:
        return float(value)
    except (TypeError, ValueError):
        return _nan


def _fresh(stamp: Any, t: float, oldest: float, newest: float) -> bool:
    """Whether a sample stamped ``stamp`` (s) is usable at ``t``: within ``[t − oldest, t + newest]``,
    or unstamped (nan: taken as of the frame time); a stamp that is not a number is not."""
    if stamp.__class__ is not float:
        try:
            stamp = float(stamp)
        except (TypeError, ValueError):
            return False
    if not _isfinite(stamp):
        return True
    return t - oldest <= stamp <= t + newest


def _clip(x: float, limit: float) -> float:
    """``x`` limited to ``[−limit, limit]`` (nan-preserving like ``max(−limit, min(limit, x))``)."""
    x = x if x < limit else limit          # min(limit, x): limit unless x is below it (also for nan)
    return x if x > -limit else -limit


def _imu_channel(value: float, fresh: bool, missing_bit: int, stale_bit: int) -> tuple[float, int]:
    """An IMU value and the status bit that says why it is not usable (nan, 0 if it is)."""
    if not _isfinite(value):
        return _nan, missing_bit
    if not fresh:
        return _nan, stale_bit
    return value, 0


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
        self._y = tuple(float(v) for v in (0.5 * tr.track_steer, 0.5 * tr.track_dual, 0.5 * tr.track_dual,
                                           0.5 * tr.track_dual, 0.5 * tr.track_dual))
        self._hw_limit = math.radians(params.handwheel_limit_deg) * config.handwheel_limit_margin
        self._steering_ratio = params.steering_ratio
        c = config
        self.monitor = SensorMonitor(c.sensor_checks, c.yaw_rate_limit, c.lateral_accel_limit,
                                     c.longitudinal_accel_limit, self._hw_limit, c.wheel_speed_limit)
        self._speed_params = np.array((c.speed_consensus_tolerance, c.speed_consensus_tolerance_rel, c.braking_decel,
                              c.wheel_speed_std, c.accel_noise_density, c.accel_bias_walk, c.speed_fall_noise,
                              c.speed_gate, c.accel_bias_limit, c.slip_min_speed,
                              1.0 if c.use_trailer_wheel_speeds else 0.0, c.accel_bias_initial_std,
                                      c.speed_std_limit), dtype=np.float64)
        self._speed_state = np.zeros(7)
        # Steady-state yaw-rate gain r/δ (1/s) of the linear 5-axle model over speed: the hand wheel's
        # cross-check and, with the hand wheel faulted, the steer the yaw rate implies.
        self._gain = np.array([steady_state_gains(params, float(u)).yaw_rate_gain for u in range(2, 47)])
        self._track_steer = float(tr.track_steer)
        sc = c.sensor_checks
        self._erratic = (float(sc.erratic_events), sc.erratic_window)
        # The monitor's arrays are updated in place, never replaced: bound once.
        mon = self.monitor
        self._hubs = mon.values[HUB0:]
        self._kernel_arrays = (mon.state, mon.cfg, mon.codes, mon.usable, mon.aux, mon.cross_params)
        self._brake_max_age = c.brake_risk.max_age
        self.reset()

    def reset(self) -> None:
        self.t = _nan
        self.speed_source = 3
        self._speed_state[:] = (_nan, _nan, 0.0, 0.0, 0.0, 0.0, _nan)
        self.steer = 0.0
        self.steer_time = _nan
        self.speed_time = _nan
        self.ax_f = 0.0
        self.ay_f = 0.0
        self.gyro_bias = 0.0
        #: Learnt tire-radius mismatch of each pair of :data:`_PAIR_LEFT_HUB`, (rR − rL) / (rR + rL).
        self.radius_ratio = [0.0, 0.0, 0.0]
        self.standstill_since = _nan
        self._last_stamp = [_nan, _nan, _nan]   # stamps of the yaw-rate, Ay and wheel samples used last
        self.monitor.reset()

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

    def _wheels(self, frame: Any, t: float) -> bool:
        """The frame's ten hub speeds into the monitor's channels 4–13 (nan where absent, stale or
        malformed); whether the frame's wheel sample is new (it does not carry the stamp of the one
        used last step)."""
        ws = getattr(frame, 'wheel_speed', None)
        stamp = getattr(frame, 'wheel_speed_stamp', _nan)
        c = self.config
        hubs = self._hubs
        if ws is not None and _fresh(stamp, t, c.max_age, c.future_tolerance):
            if ws.__class__ is np.ndarray and ws.dtype == _F64 and ws.shape == (10,):
                hubs[:] = ws
            else:
                try:
                    wl = [float(x) for x in ws]
                except (TypeError, ValueError):
                    wl = []
                hubs[:] = wl if len(wl) == 10 else _nan
        else:
            hubs[:] = _nan
        stamp = _number(stamp)
        if not _isfinite(stamp):
            return True
        last = self._last_stamp
        new = stamp != last[2]
        last[2] = stamp
        return new

    def process(self, frame: Any, t: float, dt: float, state_v: float, state_r: float, state_q: float,
                state_gamma: float, normal_state: bool = True) -> ConditionedInputs:
        """Condition one frame taken at time ``t`` (already validated), ``dt`` after the previous
        one (nan on the first). ``state_*`` are the current estimates (lateral velocity, yaw rate,
        hitch rate and angle: the turn correction of the wheel slips, the accelerometer's v·r term
        and fallbacks); ``normal_state`` whether those estimates are trustworthy and inside the
        rig's normal envelope (the cross-checks' kinematics hold only there)."""
        c = self.config
        g = getattr
        num = _number
        status = 0
        max_age, future = c.max_age, c.future_tolerance

        # --- IMU: one stamp for yaw rate, lateral and longitudinal acceleration ---------------------
        imu_stamp = g(frame, 'imu_stamp', _nan)
        imu_fresh = _fresh(imu_stamp, t, max_age, future)
        stamp = num(imu_stamp)
        r, bits = _imu_channel(num(g(frame, 'yaw_rate', _nan)), imu_fresh, _YAW_RATE_MISSING, _YAW_RATE_STALE)
        status |= bits
        ay, bits = _imu_channel(num(g(frame, 'lateral_accel', _nan)), imu_fresh, _LATERAL_ACCEL_MISSING,
                                _LATERAL_ACCEL_STALE)
        status |= bits
        ax = num(g(frame, 'longitudinal_accel', _nan))
        if not (_isfinite(ax) and imu_fresh):
            ax = _nan
        hw = num(g(frame, 'handwheel_angle', _nan))
        if not _fresh(g(frame, 'steering_stamp', _nan), t, max_age, future):
            hw = _nan
        v = self.monitor.values
        v[0] = r
        v[1] = ay
        v[2] = ax
        v[3] = hw
        new_wheels = self._wheels(frame, t)

        # --- signal checks, speed and slips, cross-checks: one compiled call ------------------------
        mon_state, mon_cfg, codes, ok, aux, cross_params = self._kernel_arrays
        erratic_events, erratic_window = self._erratic
        faulty, source, kap, n_ok, w_max, consensus, braking, gain = condition_step(
            v, t, dt, mon_state, mon_cfg, erratic_events, erratic_window, codes, ok, aux, cross_params,
            self._speed_state, self._speed_params, state_v, state_r, state_q, state_gamma, normal_state, self._y,
            self._track_steer, self._gain, self._steering_ratio)
        if faulty:
            if _isfinite(r) and not ok[0]:
                status |= _YAW_RATE_OUT_OF_RANGE if codes[0] == OUT_OF_RANGE else _YAW_RATE_FAULT
            if _isfinite(ay) and not ok[1]:
                status |= _LATERAL_ACCEL_OUT_OF_RANGE if codes[1] == OUT_OF_RANGE else _LATERAL_ACCEL_FAULT
            if faulty & _HUB_BITS:
                status |= _WHEEL_SPEED_FAULT
        ok0, ok1, ok2, ok3, ok_l1, ok_r1 = ok[:HUB0 + 2].tolist()   # IMU, hand wheel, hubs L1 R1
        if not ok0:
            r = _nan
        r_finite = _isfinite(r)
        r_turn = r if r_finite else (state_r if _isfinite(state_r) else 0.0)
        if not ok1:
            ay = _nan
        if not ok2:
            ax = _nan
            status |= _LONGITUDINAL_ACCEL_INVALID
        # A sample is new unless it carries the stamp of the one used last step.
        stamped = _isfinite(stamp)
        last = self._last_stamp
        new_r = r_finite and not (stamped and stamp == last[0])
        if new_r:
            last[0] = stamp
        ay_finite = _isfinite(ay)
        new_ay = ay_finite and not (stamped and stamp == last[1])
        if new_ay:
            last[1] = stamp
        u, p_uu = self._speed_state[:2].tolist()
        u_finite = _isfinite(u)
        self.speed_source = source
        if source <= 1:
            self.speed_time = t
        else:
            status |= _SPEED_DEAD_RECKONING
        if not (u_finite and p_uu <= c.speed_std_limit * c.speed_std_limit):
            status |= _SPEED_LOST

        # --- steer: the hand wheel, or the steer the yaw rate implies ------------------------------
        if ok3:
            self.steer = hw / self._steering_ratio
            self.steer_time = t
        else:
            status |= _STEER_HELD
            if _isfinite(hw) or codes[3] != MISSING:
                status |= _HANDWHEEL_FAULT
            if r_finite and _isfinite(gain) and gain > 0.05:
                self.steer = r / gain
                status |= _STEER_FROM_YAW_RATE
            elif not (_isfinite(self.steer_time) and t - self.steer_time <= c.steer_hold_time):
                status |= _STEER_LOST

        k0, k1, k2, k3, k4 = kap
        slip_speed = u_finite and u >= c.slip_min_speed
        if braking and slip_speed:
            if not (_isfinite(k0) or _isfinite(k1) or _isfinite(k2)):
                status |= _SLIP_UNKNOWN
            # A braked tractor axle whose wheels are lost is not free rolling: the other tractor
            # axle's slip (same treadle, same kind of ABS control) is the better guess.
            elif not _isfinite(k1):
                k1 = k2 = k0
            elif not _isfinite(k0):
                k0 = k1
        if slip_speed:
            if not (_isfinite(k3) and _isfinite(k4)):
                status |= _TRAILER_SLIP_UNKNOWN
            if n_ok < 2 and not (_isfinite(k0) and _isfinite(k1)):
                status |= _WHEEL_SPEED_PARTIAL
        kappa = (k0 if _isfinite(k0) else 0.0, k1 if _isfinite(k1) else 0.0, k2 if _isfinite(k2) else 0.0,
                 k3 if _isfinite(k3) else 0.0, k4 if _isfinite(k4) else 0.0)

        # --- filtered accelerations for the loads, standstill and gyro bias -----------------------
        dt_ok = _isfinite(dt) and dt > 0
        a = dt / (c.accel_filter_time_constant + dt) if dt_ok else 1.0
        if _isfinite(ax):
            self.ax_f += a * (ax - self.ax_f)
        if ay_finite:
            self.ay_f += a * (ay - self.ay_f)
        elif u_finite and _isfinite(r_turn):
            # No usable lateral accelerometer: the loads follow the steady-state u·r instead.
            self.ay_f += a * (u * r_turn - self.ay_f)

        # Wheels at rest AND the speed estimate (dead-reckoned from ax when the wheels disagree) near
        # zero: locked wheels on a sliding rig must not be taken for standstill (the gyro bias
        # would then learn the real yaw rate). A nan w_max (no usable wheel) is not standstill.
        limit = c.gyro_bias_limit
        if w_max < 0.05 and not (u_finite and u >= c.standstill_speed):
            if not _isfinite(self.standstill_since):
                self.standstill_since = t
            status |= _STANDSTILL
            if (c.gyro_bias_learning and r_finite and _isfinite(dt)
                    and t - self.standstill_since >= c.gyro_bias_standstill_time):
                self.gyro_bias = _clip(self.gyro_bias + dt / (c.gyro_bias_time_constant + dt) * (r - self.gyro_bias),
                                       limit)
                status |= _GYRO_BIAS_LEARNING
        else:
            self.standstill_since = _nan
        self.t = t
        demand = tractor_abs = trailer_abs = _nan
        bs = num(g(frame, 'brake_stamp', _nan))
        if _isfinite(bs) and t - self._brake_max_age <= bs <= t + future:
            demand = num(g(frame, 'brake_demand', _nan))
            if not 0.0 <= demand <= 1.0:
                demand = _nan
            tractor_abs = num(g(frame, 'tractor_abs', _nan))
            trailer_abs = num(g(frame, 'trailer_abs', _nan))
        # The steer axle's yaw rate: its wheels roll freely unless braked, and steer is known. On a
        # straight road (no lateral acceleration, whatever the gyro says) the pairs' tire-radius
        # mismatch is learnt. Once per wheel sample: a repeated one is neither learnt nor measured again.
        q_wheels = _nan
        if (new_wheels and not braking and slip_speed and not demand > c.free_rolling_max_demand
                and tractor_abs != ABS_ACTIVE and abs(k0) <= c.free_rolling_max_slip and ok3 and ok_l1 and ok_r1):
            straight = (c.radius_ratio_time_constant > 0.0 and dt_ok
                        and u >= c.radius_ratio_min_speed and abs(self.ay_f) <= c.straight_lateral_accel)
            r_steer_axle = self._pair_difference(0, straight, dt) / (self._track_steer * math.cos(self.steer))
            if (_isfinite(r_steer_axle) and c.gyro_bias_rolling_time_constant > 0.0 and r_finite and _isfinite(dt)
                    and u >= c.gyro_bias_rolling_min_speed):
                # Learnt slowly: the difference is noisy (0.015 rad/s per sample) and a turn's
                # transients average out.
                self.gyro_bias = _clip(self.gyro_bias + dt / (c.gyro_bias_rolling_time_constant + dt)
                                       * (r - r_steer_axle - self.gyro_bias), limit)
            if _isfinite(r_steer_axle) and c.wheel_hitch_rate_std > 0.0:
                q_wheels = self._trailer_yaw_rate(k3, trailer_abs, straight, dt) - r_steer_axle
        return ConditionedInputs(t, dt, self.steer, u, kappa, r - self.gyro_bias if r_finite else _nan,
                                 ay, ax, self.ax_f, self.ay_f, new_r, new_ay, status, demand, tractor_abs,
                                 trailer_abs, q_wheels)

    def _trailer_yaw_rate(self, k_trailer: float, trailer_abs: float, straight: bool, dt: float) -> float:
        """The trailer's yaw rate (rad/s) from its left/right wheel speeds, mean over the sensed
        axles; nan unless both wheels of an axle are usable and roll freely (the caller checked the
        brake demand and that the sample is new; here no ABS control and a small axle slip)."""
        c = self.config
        if not (abs(k_trailer) <= c.free_rolling_max_slip and trailer_abs != ABS_ACTIVE):
            return _nan
        ok = self.monitor.usable
        total = 0.0
        n = 0
        for pair, half_track in ((1, self._y[3]), (2, self._y[4])):
            left = HUB0 + _PAIR_LEFT_HUB[pair]
            if ok[left] and ok[left + 1]:
                total += self._pair_difference(pair, straight, dt) / (2.0 * half_track)
                n += 1
        return total / n if n else _nan

    def _pair_difference(self, pair: int, straight: bool, dt: float) -> float:
        """Right minus left hub speed (m/s) of wheel pair ``pair`` (:data:`_PAIR_LEFT_HUB`), less what
        the pair's tire-radius mismatch explains. ``straight``: no turn, so the pair's relative
        difference (wR − wL) / (wR + wL) is that mismatch, and it is learnt (first order)."""
        c = self.config
        left = HUB0 + _PAIR_LEFT_HUB[pair]
        w = self.monitor.values
        wl, wr = w[left], w[left + 1]
        total = wr + wl
        ratio = self.radius_ratio
        if straight and total > 0.0:
            e = ratio[pair] + dt / (c.radius_ratio_time_constant + dt) * ((wr - wl) / total - ratio[pair])
            ratio[pair] = _clip(e, c.radius_ratio_limit)
        return (wr - wl) - ratio[pair] * total

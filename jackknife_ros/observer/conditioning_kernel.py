"""The compiled part of the observer's input conditioning (:mod:`jackknife_ros.observer.conditioning`).

One call per frame, :func:`condition_frame`, runs the signal checks, the forward-speed estimator and
the cross-checks (:func:`~jackknife_ros.observer.input_kernels.condition_step`) and then turns
their verdicts into what the estimators use: the status bits, the steer, the per-axle slips, the
filtered accelerations, the gyro bias and the hitch rate of the free-rolling wheel pairs (numba
when available; ``JACKKNIFE_NO_NUMBA=1`` runs the same functions interpreted, with the same
results). The conditioner's state and settings travel as two float vectors (layouts below), so
that a call unboxes few arguments.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from jackknife_ros.common.jit import njit
from jackknife_ros.observer.fault_kernels import HUB0, MISSING, OUT_OF_RANGE, monitor_views
from jackknife_ros.observer.fault_kernels import N_BLOCK as N_MONITOR_BLOCK
from jackknife_ros.observer.fault_kernels import N_SETTINGS as N_MONITOR_SETTINGS
from jackknife_ros.observer.input_kernels import A_HOLD, U, condition_step
from jackknife_ros.observer.output import ObserverStatus
from jackknife_ros.observer.sensor_frame import ABS_ACTIVE

#: Layout of the conditioner's state vector: the held road-wheel steer (rad) and when it was last
#: measured (s), the filtered a_x and a_y (m/s²), the gyro bias (rad/s), the start of the current
#: standstill (s, nan while rolling), the stamps of the yaw-rate, a_y and wheel-speed samples seen
#: last (s), and from S_RATIO on the learnt tire-radius mismatch of each pair of :data:`PAIR_LEFT_HUB`.
S_STEER, S_STEER_T, S_AX_F, S_AY_F, S_GYRO_BIAS, S_STANDSTILL, S_LAST_R, S_LAST_AY, S_LAST_WHEELS, S_RATIO = range(10)
N_STATE = S_RATIO + 3
#: Lengths of the speed estimator's state (layout ``U … A_HOLD`` of
#: :mod:`~jackknife_ros.observer.input_kernels`) and settings, and of the steady-state yaw-rate gain
#: table (1/s at 2, 3, … m/s).
N_SPEED_STATE = A_HOLD + 1
N_SPEED_PARAMS = 13
N_GAIN = 45

#: Layout of the settings vector (SI; ``config/observer.yaml`` section ``inputs`` and ``gyro_bias``).
(K_MAX_AGE, K_FUTURE_TOLERANCE, K_BRAKE_MAX_AGE, K_SPEED_STD_LIMIT, K_STEER_HOLD_TIME, K_SLIP_MIN_SPEED,
 K_ACCEL_TIME_CONSTANT, K_STANDSTILL_SPEED, K_BIAS_LEARNING, K_BIAS_STANDSTILL_TIME, K_BIAS_TIME_CONSTANT,
 K_BIAS_LIMIT, K_FREE_ROLLING_DEMAND, K_FREE_ROLLING_SLIP, K_RATIO_TIME_CONSTANT, K_RATIO_MIN_SPEED, K_STRAIGHT_AY,
 K_RATIO_LIMIT, K_BIAS_ROLLING_TIME_CONSTANT, K_BIAS_ROLLING_MIN_SPEED, K_WHEEL_HITCH_RATE_STD) = range(21)
N_SETTINGS = K_WHEEL_HITCH_RATE_STD + 1

#: The conditioner's arrays travel as two vectors (a compiled call unboxes each array argument,
#: ~0.2 µs; :func:`conditioner_views` names the parts): its state, the speed estimator's state
#: then the state above; its constants, the speed estimator's settings, the settings above, the
#: five axles' half-tracks (m), the gain table, the steer axle's track (m), the steering ratio and
#: the warning's box (hitch angle limit, rad; hitch rate limit, rad/s) that bounds the normal envelope.
B_SPEED = 0
B_STATE = B_SPEED + N_SPEED_STATE
N_BLOCK = B_STATE + N_STATE
C_SPEED_PARAMS = 0
C_SETTINGS = C_SPEED_PARAMS + N_SPEED_PARAMS
C_HALF_TRACKS = C_SETTINGS + N_SETTINGS
C_GAIN = C_HALF_TRACKS + 5
C_TRACK_STEER = C_GAIN + N_GAIN
C_STEERING_RATIO = C_TRACK_STEER + 1
C_HITCH_ANGLE_LIMIT = C_STEERING_RATIO + 1
C_HITCH_RATE_LIMIT = C_HITCH_ANGLE_LIMIT + 1
N_CONSTANTS = C_HITCH_RATE_LIMIT + 1
#: Two vectors travel to :func:`condition_frame`: the sensor monitor's state block then the
#: conditioner's, and the monitor's settings then the conditioner's constants (:func:`split_vectors`).
N_STATE_VECTOR = N_MONITOR_BLOCK + N_BLOCK
N_CONSTANT_VECTOR = N_MONITOR_SETTINGS + N_CONSTANTS


@njit
def split_vectors(state, constants) -> tuple:
    """The four vectors in the conditioning's ``state`` (N_STATE_VECTOR) and ``constants``
    (N_CONSTANT_VECTOR), as views: ``(monitor block, monitor settings, conditioner block,
    conditioner constants)``."""
    return (state[:N_MONITOR_BLOCK], constants[:N_MONITOR_SETTINGS], state[N_MONITOR_BLOCK:],
            constants[N_MONITOR_SETTINGS:])


@njit
def conditioner_views(block, constants) -> tuple:
    """The named parts of the conditioner's ``block`` (N_BLOCK) and ``constants`` (N_CONSTANTS), as
    views: ``(speed_state, state, speed_params, settings, half_tracks, gain_table, track_steer,
    steering_ratio)``."""
    return (block[B_SPEED:B_STATE], block[B_STATE:N_BLOCK], constants[C_SPEED_PARAMS:C_SETTINGS],
            constants[C_SETTINGS:C_HALF_TRACKS], constants[C_HALF_TRACKS:C_GAIN], constants[C_GAIN:C_TRACK_STEER],
            constants[C_TRACK_STEER], constants[C_STEERING_RATIO])



def settings_vector(c: Any) -> np.ndarray:
    """The settings vector (layout ``K_*``) of an :class:`~jackknife_ros.observer.config.ObserverConfig`."""
    v = np.zeros(N_SETTINGS)
    for i, x in ((K_MAX_AGE, c.max_age), (K_FUTURE_TOLERANCE, c.future_tolerance),
                 (K_BRAKE_MAX_AGE, c.brake_risk.max_age), (K_SPEED_STD_LIMIT, c.speed_std_limit),
                 (K_STEER_HOLD_TIME, c.steer_hold_time), (K_SLIP_MIN_SPEED, c.slip_min_speed),
                 (K_ACCEL_TIME_CONSTANT, c.accel_filter_time_constant), (K_STANDSTILL_SPEED, c.standstill_speed),
                 (K_BIAS_LEARNING, float(c.gyro_bias_learning)), (K_BIAS_STANDSTILL_TIME, c.gyro_bias_standstill_time),
                 (K_BIAS_TIME_CONSTANT, c.gyro_bias_time_constant), (K_BIAS_LIMIT, c.gyro_bias_limit),
                 (K_FREE_ROLLING_DEMAND, c.free_rolling_max_demand), (K_FREE_ROLLING_SLIP, c.free_rolling_max_slip),
                 (K_RATIO_TIME_CONSTANT, c.radius_ratio_time_constant), (K_RATIO_MIN_SPEED, c.radius_ratio_min_speed),
                 (K_STRAIGHT_AY, c.straight_lateral_accel), (K_RATIO_LIMIT, c.radius_ratio_limit),
                 (K_BIAS_ROLLING_TIME_CONSTANT, c.gyro_bias_rolling_time_constant),
                 (K_BIAS_ROLLING_MIN_SPEED, c.gyro_bias_rolling_min_speed),
                 (K_WHEEL_HITCH_RATE_STD, c.wheel_hitch_rate_std)):
        v[i] = x
    return v


#: Bits of ``stamp_numbers`` (:func:`condition_frame`): the IMU, steering and wheel-speed stamps were numbers.
IMU_STAMP, STEERING_STAMP, WHEEL_STAMP = 1, 2, 4

#: Left hub (0–9) of each wheel pair whose speed difference measures a yaw rate: steer axle, trailer
#: axles 4 and 5.
PAIR_LEFT_HUB = (0, 6, 8)

_YAW_RATE_MISSING = int(ObserverStatus.YAW_RATE_MISSING)
_YAW_RATE_STALE = int(ObserverStatus.YAW_RATE_STALE)
_LATERAL_ACCEL_MISSING = int(ObserverStatus.LATERAL_ACCEL_MISSING)
_LATERAL_ACCEL_STALE = int(ObserverStatus.LATERAL_ACCEL_STALE)
_YAW_RATE_OUT_OF_RANGE = int(ObserverStatus.YAW_RATE_OUT_OF_RANGE)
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


@njit
def fresh(stamp: float, number: bool, t: float, oldest: float, newest: float) -> bool:
    """Whether a sample stamped ``stamp`` (s) is usable at ``t``: within ``[t − oldest, t + newest]``,
    or unstamped (not finite: taken as of the frame time); never if the stamp was not a number
    (``number`` False)."""
    if not number:
        return False
    if not math.isfinite(stamp):
        return True
    return t - oldest <= stamp <= t + newest


@njit
def imu_channel(value: float, fresh_sample: bool, missing_bit: int, stale_bit: int) -> tuple:
    """An IMU value and the status bit that says why it is not usable (nan and the bit; the
    value and 0 if it is usable)."""
    if not math.isfinite(value):
        return math.nan, missing_bit
    if not fresh_sample:
        return math.nan, stale_bit
    return value, 0


@njit
def clip(x: float, limit: float) -> float:
    """``x`` limited to ``[−limit, limit]``; nan becomes ``limit`` (as ``max(−limit, min(limit, x))``
    does in Python)."""
    x = x if x < limit else limit
    return x if x > -limit else -limit


@njit
def pair_difference(values, state, settings, pair: int, straight: bool, dt: float) -> float:
    """Right minus left hub speed (m/s) of wheel pair ``pair`` (:data:`PAIR_LEFT_HUB`; ``values`` the
    monitor's 14 channels), less what the pair's tire-radius mismatch explains. ``straight``: no
    turn, so the pair's relative difference (wR − wL) / (wR + wL) is that mismatch, and it is learnt
    (first order, into ``state``)."""
    left = HUB0 + PAIR_LEFT_HUB[pair]
    wl = values[left]
    wr = values[left + 1]
    total = wr + wl
    i = S_RATIO + pair
    if straight and total > 0.0:
        e = state[i] + dt / (settings[K_RATIO_TIME_CONSTANT] + dt) * ((wr - wl) / total - state[i])
        state[i] = clip(e, settings[K_RATIO_LIMIT])
    return (wr - wl) - state[i] * total


@njit
def trailer_yaw_rate(values, usable, state, settings, ys: tuple, k_trailer: float, trailer_abs: float,
                     straight: bool, dt: float) -> float:
    """The trailer's yaw rate (rad/s) from its left/right wheel speeds, mean over the sensed axles;
    nan unless both wheels of an axle are usable and roll freely (the caller checked the brake
    demand and that the sample is new; here no ABS control and a small axle slip). ``ys``: the
    axles' half tracks (m)."""
    if not (abs(k_trailer) <= settings[K_FREE_ROLLING_SLIP] and trailer_abs != ABS_ACTIVE):
        return math.nan
    total = 0.0
    n = 0
    for pair in (1, 2):
        left = HUB0 + PAIR_LEFT_HUB[pair]
        if usable[left] and usable[left + 1]:
            total += pair_difference(values, state, settings, pair, straight, dt) / (2.0 * ys[2 + pair])
            n += 1
    return total / n if n else math.nan


@njit
def normal_state(v: float, q: float, gamma: float, u: float, gamma_limit: float, rate_limit: float) -> bool:
    """Whether the filter's estimate (lateral velocity ``v`` m/s, hitch rate ``q`` rad/s and angle
    ``gamma`` rad, at the last forward speed ``u`` m/s) is inside the rig's normal envelope: inside
    the warning's box and with a side slip below ~3°, where the sensor cross-checks' kinematics
    hold. Only asked of an estimate the filter trusts (initialised, dynamic, σ_γ valid)."""
    return abs(gamma) <= gamma_limit and abs(q) <= rate_limit and math.isfinite(u) and abs(v) <= 0.05 * u + 0.3


@njit
def lost_wheel_slip(usable, k0: float, k1: float, k2: float) -> float:
    """The slip that stands in for a braked wheel whose hub is lost: the lowest select-low slip of
    the fully sensed tractor axles (``k0 … k2``; ``usable``: the monitor's 14 channel verdicts), nan
    if there is none. Every wheel is braked by the same treadle, and while an ABS cycles it, held
    near the peak of its slip curve as the tractor's wheels are."""
    k = (k0, k1, k2)
    lowest = math.inf
    for a in range(3):
        if usable[HUB0 + 2 * a] and usable[HUB0 + 2 * a + 1] and k[a] < lowest:
            lowest = k[a]
    return lowest if lowest < math.inf else math.nan


@njit
def one_hub_lost_slips(usable, k0: float, k1: float, k2: float, stand_in: float, abs_cycling: bool) -> tuple:
    """The select-low slips ``k0 … k2`` of the three tractor axles under braking, where one hub of
    an axle is lost: such an axle's slip is its other wheel's alone, which is never more than the
    select-low of both. ABS-cycled wheels of one axle differ by their loads (in the ABS
    brake-in-turn run one steer wheel at 13 % slip, the other at 7 %; losing the first hub halved the
    axle's slip and moved the hitch estimate by 1.9°): while the tractor's ABS cycles them
    (``abs_cycling``) the lower of it and ``stand_in`` (:func:`lost_wheel_slip`) is taken. Only
    wheels an ABS holds near their slip peak are alike: in a jackknife the rig decelerates without
    brakes, its wheels' slips say little, and the lowest of another axle's grew a dlc-curve
    jackknife's estimate error from 4° to 41°."""
    if not abs_cycling:
        return k0, k1, k2
    out = [k0, k1, k2]
    for a in range(3):
        if usable[HUB0 + 2 * a] != usable[HUB0 + 2 * a + 1] and stand_in < out[a]:
            out[a] = stand_in
    return out[0], out[1], out[2]


@njit
def condition_frame(t: float, dt: float, yaw_rate: float, lateral_accel: float, longitudinal_accel: float,
                    imu_stamp: float, handwheel_angle: float, steering_stamp: float, wheel_speed,
                    wheel_stamp: float, stamp_numbers: int, brake_demand: float, tractor_abs: float,
                    trailer_abs: float, brake_stamp: float, state_vector, constant_vector, codes, usable,
                    state_v: float, state_r: float, state_q: float, state_gamma: float, trusted: bool) -> tuple:
    """Condition one frame taken at time ``t``, ``dt`` after the previous one (nan on the first).

    The frame's values as numbers (nan where absent or not a number): the IMU's yaw rate (rad/s),
    a_y and a_x (m/s²) and their stamp, the hand-wheel angle (rad) and its stamp, the ten hub speeds
    (m/s, nan where no sensor) and their stamp, the brake demand (fraction), the ABS states and
    their stamp (s; a stamp that was not a number has its bit clear in ``stamp_numbers``). What is
    stale is not used: an unusable IMU value and why go into the status bits, the hand wheel and
    hubs are written into the monitor's channels ``values`` (nan where stale).
    The monitor's and the conditioner's vectors in ``state_vector`` and ``constant_vector``
    (:func:`split_vectors`; their parts :func:`~jackknife_ros.observer.fault_kernels.monitor_views`
    and :func:`conditioner_views`) and the monitor's ``codes`` and ``usable`` are updated in place;
    ``state_*`` are the filter's current estimates, ``trusted`` whether the filter vouches for them
    (see :func:`normal_state`).

    Returns ``(status, steer, speed, kappa (5), yaw_rate, lateral_accel, longitudinal_accel,
    ax_filtered, ay_filtered, new_yaw_rate, new_lateral_accel, brake_demand, tractor_abs,
    trailer_abs, wheel_hitch_rate)`` (see :class:`~jackknife_ros.observer.conditioning.ConditionedInputs`).
    """
    monitor_block, monitor_settings, block, constants = split_vectors(state_vector, constant_vector)
    values, mon_state, aux, mon_cfg, cross_params, erratic_events, erratic_window = monitor_views(monitor_block,
                                                                                                 monitor_settings)
    speed_state, state, speed_params, settings, ys, gain_table, track_steer, steering_ratio = conditioner_views(
        block, constants)
    max_age = settings[K_MAX_AGE]
    future = settings[K_FUTURE_TOLERANCE]
    normal = trusted and normal_state(state_v, state_q, state_gamma, speed_state[U], constants[C_HITCH_ANGLE_LIMIT],
                                      constants[C_HITCH_RATE_LIMIT])
    status = 0
    # --- IMU: one stamp for yaw rate, lateral and longitudinal acceleration ----------------------
    imu_fresh = fresh(imu_stamp, stamp_numbers & IMU_STAMP != 0, t, max_age, future)
    r, bit = imu_channel(yaw_rate, imu_fresh, _YAW_RATE_MISSING, _YAW_RATE_STALE)
    status |= bit
    ay, bit = imu_channel(lateral_accel, imu_fresh, _LATERAL_ACCEL_MISSING, _LATERAL_ACCEL_STALE)
    status |= bit
    ax = longitudinal_accel
    if not (math.isfinite(ax) and imu_fresh):
        ax = math.nan
    hw = handwheel_angle
    if not fresh(steering_stamp, stamp_numbers & STEERING_STAMP != 0, t, max_age, future):
        hw = math.nan
    values[0] = r
    values[1] = ay
    values[2] = ax
    values[3] = hw
    wheels_fresh = fresh(wheel_stamp, stamp_numbers & WHEEL_STAMP != 0, t, max_age, future)
    for i in range(10):
        values[HUB0 + i] = wheel_speed[i] if wheels_fresh else math.nan
    # A wheel sample is new unless it carries the stamp of the one seen last step.
    new_wheels = True
    if math.isfinite(wheel_stamp):
        new_wheels = wheel_stamp != state[S_LAST_WHEELS]
        state[S_LAST_WHEELS] = wheel_stamp
    demand = tractor = trailer = math.nan
    if math.isfinite(brake_stamp) and t - settings[K_BRAKE_MAX_AGE] <= brake_stamp <= t + future:
        demand = brake_demand
        if not 0.0 <= demand <= 1.0:
            demand = math.nan
        tractor = tractor_abs
        trailer = trailer_abs
    tractor_abs, trailer_abs = tractor, trailer

    # --- signal checks, speed and slips, cross-checks ---------------------------------------------
    faulty, source, kap, n_ok, w_max, consensus, braking, gain = condition_step(
        values, t, dt, mon_state, mon_cfg, erratic_events, erratic_window, codes, usable, aux, cross_params,
        speed_state, speed_params, state_v, state_r, state_q, state_gamma, normal, ys, track_steer,
        gain_table, steering_ratio, tractor_abs == ABS_ACTIVE, tractor_abs == ABS_ACTIVE or trailer_abs == ABS_ACTIVE)
    ok = usable
    if faulty:
        if math.isfinite(r) and not ok[0]:
            status |= _YAW_RATE_OUT_OF_RANGE if codes[0] == OUT_OF_RANGE else _YAW_RATE_FAULT
        if math.isfinite(ay) and not ok[1]:
            status |= _LATERAL_ACCEL_OUT_OF_RANGE if codes[1] == OUT_OF_RANGE else _LATERAL_ACCEL_FAULT
        if faulty & _HUB_BITS:
            status |= _WHEEL_SPEED_FAULT
    if not ok[0]:
        r = math.nan
    r_finite = math.isfinite(r)
    r_turn = r if r_finite else (state_r if math.isfinite(state_r) else 0.0)
    if not ok[1]:
        ay = math.nan
    if not ok[2]:
        ax = math.nan
        status |= _LONGITUDINAL_ACCEL_INVALID
    # A sample is new unless it carries the stamp of the one used last step.
    stamped = math.isfinite(imu_stamp)
    new_r = r_finite and not (stamped and imu_stamp == state[S_LAST_R])
    if new_r:
        state[S_LAST_R] = imu_stamp
    ay_finite = math.isfinite(ay)
    new_ay = ay_finite and not (stamped and imu_stamp == state[S_LAST_AY])
    if new_ay:
        state[S_LAST_AY] = imu_stamp
    u = speed_state[0]
    p_uu = speed_state[1]
    u_finite = math.isfinite(u)
    if source > 1:
        status |= _SPEED_DEAD_RECKONING
    if not (u_finite and p_uu <= settings[K_SPEED_STD_LIMIT] * settings[K_SPEED_STD_LIMIT]):
        status |= _SPEED_LOST

    # --- steer: the hand wheel, or the steer the yaw rate implies ----------------------------------
    if ok[3]:
        state[S_STEER] = hw / steering_ratio
        state[S_STEER_T] = t
    else:
        status |= _STEER_HELD
        if math.isfinite(hw) or codes[3] != MISSING:
            status |= _HANDWHEEL_FAULT
        if r_finite and math.isfinite(gain) and gain > 0.05:
            state[S_STEER] = r / gain
            status |= _STEER_FROM_YAW_RATE
        elif not (math.isfinite(state[S_STEER_T]) and t - state[S_STEER_T] <= settings[K_STEER_HOLD_TIME]):
            status |= _STEER_LOST

    k0, k1, k2, k3, k4 = kap
    slip_speed = u_finite and u >= settings[K_SLIP_MIN_SPEED]
    stand_in = math.nan
    if braking and slip_speed:
        stand_in = lost_wheel_slip(usable, k0, k1, k2)
        k0, k1, k2 = one_hub_lost_slips(usable, k0, k1, k2, stand_in, tractor_abs == ABS_ACTIVE)
        if not (math.isfinite(k0) or math.isfinite(k1) or math.isfinite(k2)):
            status |= _SLIP_UNKNOWN
        # A braked tractor axle whose wheels are lost is not free rolling: the other tractor axle's
        # slip (same treadle, same kind of ABS control) is the better guess.
        elif not math.isfinite(k1):
            k1 = k0
            k2 = k0
        elif not math.isfinite(k0):
            k0 = k1
    if slip_speed:
        if not (math.isfinite(k3) and math.isfinite(k4)):
            status |= _TRAILER_SLIP_UNKNOWN
            # Trailer wheels that its ABS cycles are at an ABS slip, not rolling free: the braked
            # wheels' stand-in is the better guess (both hubs of axle 4 biased by 3 m/s for 1 s of
            # the ABS stop left the hitch estimate 0.55° off 2 s later on free-rolling trailer
            # tires, 0.08° on the stand-in).
            if trailer_abs == ABS_ACTIVE and math.isfinite(stand_in):
                k3 = stand_in
                k4 = stand_in
        if n_ok < 2 and not (math.isfinite(k0) and math.isfinite(k1)):
            status |= _WHEEL_SPEED_PARTIAL
    kappa = (k0 if math.isfinite(k0) else 0.0, k1 if math.isfinite(k1) else 0.0, k2 if math.isfinite(k2) else 0.0,
             k3 if math.isfinite(k3) else 0.0, k4 if math.isfinite(k4) else 0.0)

    # --- filtered accelerations for the loads, standstill and gyro bias ---------------------------
    dt_ok = math.isfinite(dt) and dt > 0
    a = dt / (settings[K_ACCEL_TIME_CONSTANT] + dt) if dt_ok else 1.0
    if math.isfinite(ax):
        state[S_AX_F] += a * (ax - state[S_AX_F])
    if ay_finite:
        state[S_AY_F] += a * (ay - state[S_AY_F])
    elif u_finite and math.isfinite(r_turn):
        # No usable lateral accelerometer: the loads follow the steady-state u·r instead.
        state[S_AY_F] += a * (u * r_turn - state[S_AY_F])

    # Wheels at rest AND the speed estimate (dead-reckoned from ax when the wheels disagree) near
    # zero: locked wheels on a sliding rig must not be taken for standstill (the gyro bias would
    # then learn the real yaw rate). A nan w_max (no usable wheel) is not standstill.
    limit = settings[K_BIAS_LIMIT]
    if w_max < 0.05 and not (u_finite and u >= settings[K_STANDSTILL_SPEED]):
        if not math.isfinite(state[S_STANDSTILL]):
            state[S_STANDSTILL] = t
        status |= _STANDSTILL
        if (settings[K_BIAS_LEARNING] != 0.0 and r_finite and math.isfinite(dt)
                and t - state[S_STANDSTILL] >= settings[K_BIAS_STANDSTILL_TIME]):
            b = state[S_GYRO_BIAS]
            state[S_GYRO_BIAS] = clip(b + dt / (settings[K_BIAS_TIME_CONSTANT] + dt) * (r - b), limit)
            status |= _GYRO_BIAS_LEARNING
    else:
        state[S_STANDSTILL] = math.nan

    # The steer axle's yaw rate: its wheels roll freely unless braked, and steer is known. On a
    # straight road (no lateral acceleration, whatever the gyro says) the pairs' tire-radius
    # mismatch is learnt. Once per wheel sample: a repeated one is neither learnt nor measured again.
    q_wheels = math.nan
    if (new_wheels and not braking and slip_speed and not demand > settings[K_FREE_ROLLING_DEMAND]
            and tractor_abs != ABS_ACTIVE and abs(k0) <= settings[K_FREE_ROLLING_SLIP] and ok[3]
            and ok[HUB0] and ok[HUB0 + 1]):
        straight = (settings[K_RATIO_TIME_CONSTANT] > 0.0 and dt_ok and u >= settings[K_RATIO_MIN_SPEED]
                    and abs(state[S_AY_F]) <= settings[K_STRAIGHT_AY])
        r_steer_axle = (pair_difference(values, state, settings, 0, straight, dt)
                        / (track_steer * math.cos(state[S_STEER])))
        if (math.isfinite(r_steer_axle) and settings[K_BIAS_ROLLING_TIME_CONSTANT] > 0.0 and r_finite
                and math.isfinite(dt) and u >= settings[K_BIAS_ROLLING_MIN_SPEED]):
            # Learnt slowly: the difference is noisy (0.015 rad/s per sample) and a turn's
            # transients average out.
            b = state[S_GYRO_BIAS]
            state[S_GYRO_BIAS] = clip(b + dt / (settings[K_BIAS_ROLLING_TIME_CONSTANT] + dt)
                                      * (r - r_steer_axle - b), limit)
        if math.isfinite(r_steer_axle) and settings[K_WHEEL_HITCH_RATE_STD] > 0.0:
            q_wheels = (trailer_yaw_rate(values, usable, state, settings, ys, k3, trailer_abs, straight, dt)
                        - r_steer_axle)
    r_out = r - state[S_GYRO_BIAS] if r_finite else math.nan
    return (status, state[S_STEER], u, kappa, r_out, ay, ax, state[S_AX_F], state[S_AY_F], new_r, new_ay, demand,
            tractor_abs, trailer_abs, q_wheels)

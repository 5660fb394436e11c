"""Compiled sensor-fault kernels of the observer (numba when available; ``JACKKNIFE_NO_NUMBA=1``
runs the same functions interpreted, with the same results): per-channel signal checks and the
cross-checks between redundant sensors. :mod:`jackknife_ros.observer.faults` explains the checks
and holds their configuration.

Channels, in the order of every per-channel array here: 0 yaw rate, 1 lateral acceleration,
2 longitudinal acceleration, 3 hand-wheel angle, 4–13 the hub speeds L1 R1 … L5 R5.

Signal checks (:func:`check_signals`) look at one channel at a time, with no model: out of range,
a step no physical signal can make in the time since the last trusted sample (``JUMP``), a
bit-identical value for longer than the channel's noise allows (``STUCK``), one-sample excursions
(``SPIKE``) and a burst of them (``ERRATIC``). A jump or a stuck value makes the channel unusable
until the cross-checks (:func:`cross_check`) re-admit it (consistent with the redundant sensors)
or, for a jump, until the value is back where the signal was before it; an erratic channel is
unusable until it has been quiet for a while.
"""
from __future__ import annotations

import math

from jackknife_ros.common.jit import njit

N_CHANNELS = 14
#: Index of the first hub in the per-channel arrays, and of the longitudinal accelerometer.
HUB0 = 4
AX = 2

# Fault codes of one channel (``check_signals`` / ``cross_check``).
OK = 0
MISSING = 1          # nan, stale or absent this frame (not latched)
OUT_OF_RANGE = 2     # outside the physical range (not latched)
JUMP = 3             # a step faster than the signal can change: latched
STUCK = 4            # bit-identical for longer than its noise allows: latched while it lasts
SPIKE = 5            # one-sample excursion (already over); flagged for the event hold time
ERRATIC = 6          # repeated jumps / spikes: latched until quiet
INCONSISTENT = 7     # disagrees with the redundant sensors (set by the cross-checks): latched
LOST = 8             # a channel that had data reads nan / not available (not latched)

# Per-channel state columns of check_signals.
S_RAW = 0         # previous finite, in-range raw value
S_RAW2 = 1        # the one before it
S_SAME_SINCE = 2  # time from which the raw value has been bit-identical (nan: changing)
S_REF = 3         # last trusted value
S_REF_T = 4       # its time
S_CODE = 5        # latched fault code
S_EVENT_T = 6     # time of the last fault event (jump, spike, stuck onset)
S_EVENTS = 7      # events within the erratic window (decays)
S_CODE_T = 8      # time the latched code was set
S_RAW_T = 9       # time of S_RAW
S_BAD_SINCE = 10  # cross-check failing since (nan: passing or not applicable)
S_GOOD_SINCE = 11  # cross-check passing since
S_RES = 12        # low-passed cross-check residual
S_TOP = 13        # hubs: the wheel's recovery envelope under braking (wheel_tops), m/s
S_TOUCH_T = 14    # hubs: when the reading last agreed with the rig's speed (cross_check)
S_READMIT_T = 15  # when a latched fault last cleared (the channel's probation, :func:`probation_reject`)
N_STATE = 16
#: Columns of the cross-checks' scalar state (``aux``): the last frame time, the low-passed
#: steady-state yaw rate of the hand wheel, the previous consensus speed and its low-passed rate;
#: the previous fastest tractor hub and its low-passed rate (:func:`wheel_deceleration`); the filter's
#: previous lateral velocity and its low-passed rate (the a_y check under ABS).
A_T, A_R_SS, A_CS_PREV, A_DU, A_TOP_PREV, A_TOP_RATE, A_V_PREV, A_V_RATE = 0, 1, 2, 3, 4, 5, 6, 7
N_AUX = 8


#: Entries of the cross-check parameter array
#: (:meth:`~jackknife_ros.observer.faults.SensorCheckConfig.cross_check_params`) read outside
#: :func:`cross_check`: the hub tops' leak (:func:`wheel_tops`) and the low-pass time constant of
#: :func:`wheel_deceleration`.
P_HUB_TOP_LEAK, P_WHEEL_DECEL_TAU = 21, 23

#: Columns of the per-channel configuration of :func:`check_signals`.
C_LO, C_HI, C_RATE, C_MARGIN, C_SPIKE, C_STUCK_TIME, C_STUCK_MIN, C_QUIET = 0, 1, 2, 3, 4, 5, 6, 7
N_CFG = 8
#: Length of the cross-check parameter array.
N_CROSS = 24

#: Layout of the monitor's float state in one vector (:func:`monitor_views`): the frame's raw values
#: (N_CHANNELS), the per-channel state (N_CHANNELS × N_STATE, row-major), the cross-checks' scalars
#: (N_AUX). A compiled call unboxes each array argument (~0.2 µs), so the monitor's arrays travel
#: as two vectors, this and the settings (layout ``K_*``).
B_VALUES = 0
B_STATE = B_VALUES + N_CHANNELS
B_AUX = B_STATE + N_CHANNELS * N_STATE
N_BLOCK = B_AUX + N_AUX
#: Layout of the monitor's settings vector: the per-channel configuration (N_CHANNELS × N_CFG,
#: row-major), the cross-check parameters (N_CROSS), the erratic-event count and window (s).
K_CFG = 0
K_CROSS = K_CFG + N_CHANNELS * N_CFG
K_ERRATIC_EVENTS = K_CROSS + N_CROSS
K_ERRATIC_WINDOW = K_ERRATIC_EVENTS + 1
N_SETTINGS = K_ERRATIC_WINDOW + 1


@njit
def monitor_views(block, settings) -> tuple:
    """The named parts of the monitor's state ``block`` (N_BLOCK) and ``settings`` (N_SETTINGS),
    as views (writes go to the vectors): ``(values, state, aux, cfg, cross_params, erratic_events,
    erratic_window)``."""
    return (block[B_VALUES:B_STATE], block[B_STATE:B_AUX].reshape((N_CHANNELS, N_STATE)), block[B_AUX:N_BLOCK],
            settings[K_CFG:K_CROSS].reshape((N_CHANNELS, N_CFG)), settings[K_CROSS:K_ERRATIC_EVENTS],
            settings[K_ERRATIC_EVENTS], settings[K_ERRATIC_WINDOW])


@njit
def check_signals(values, t: float, state, cfg, erratic_events: float, erratic_window: float, codes,
                  usable) -> None:
    """One frame of per-channel signal checks; updates ``state`` (14 × N_STATE) in place and writes
    each channel's code and usability into ``codes`` (int) and ``usable`` (bool) (14 each).

    ``values``: raw values (nan = not available this frame); ``cfg`` (14 × N_CFG) per channel: the
    physical range ``lo``/``hi``; ``rate``, the fastest the true signal can change (unit/s), and
    ``margin``, its noise allowance (unit), for the jump test; ``spike``, the excursion that flags a
    one-sample spike; ``stuck_time`` (s, 0 = off) and ``stuck_min`` (|value| below which a constant
    reading is plausible, e.g. a wheel at rest); ``quiet`` (s), how long an erratic channel must be
    free of events to be used again. ``erratic_events`` events within ``erratic_window`` (s) make the
    channel erratic.
    """
    for c in range(values.shape[0]):
        x = values[c]
        lo = cfg[c, C_LO]
        hi = cfg[c, C_HI]
        code = state[c, S_CODE]
        if not math.isfinite(x):
            # A sensor that never sent anything (a hub without one) is absent, not lost.
            codes[c] = int(code) if code >= JUMP else (LOST if math.isfinite(state[c, S_RAW]) else MISSING)
            usable[c] = False
            continue
        if x < lo or x > hi:
            codes[c] = int(code) if code >= JUMP else OUT_OF_RANGE
            usable[c] = False
            continue
        raw = state[c, S_RAW]
        raw2 = state[c, S_RAW2]
        frame_dt = t - state[c, S_RAW_T]
        if not (frame_dt > 0.0 and frame_dt < 0.05):
            frame_dt = 0.05
        # --- stuck: bit-identical raw values while the signal is large enough to carry noise ---
        stuck = False
        stuck_time = cfg[c, C_STUCK_TIME]
        if x == raw and abs(x) >= cfg[c, C_STUCK_MIN] and stuck_time > 0.0:
            if not math.isfinite(state[c, S_SAME_SINCE]):
                state[c, S_SAME_SINCE] = t
            # The first equal pair is one sample period in: count from the sample before.
            stuck = t - state[c, S_SAME_SINCE] >= stuck_time
        elif x != raw:
            state[c, S_SAME_SINCE] = math.nan
        # --- jump against the last trusted value ----------------------------------------------
        ref = state[c, S_REF]
        gap = t - state[c, S_REF_T]
        if not gap > 0.0:
            gap = 0.0
        # A long gap must not license any value: the allowance stops growing after 50 ms (a step
        # after a drop-out is judged against what the signal could have done meanwhile, capped).
        if gap > 0.05:
            gap = 0.05
        rate = cfg[c, C_RATE]
        margin = cfg[c, C_MARGIN]
        spike = cfg[c, C_SPIKE]
        jump = math.isfinite(ref) and abs(x - ref) > rate * gap + margin
        # --- spike: the previous sample stood out against both neighbours ---------------------
        spiked = (math.isfinite(raw) and math.isfinite(raw2) and abs(raw - raw2) > spike
                  and abs(x - raw) > spike and (raw - raw2) * (x - raw) < 0.0)
        state[c, S_RAW2] = raw
        state[c, S_RAW] = x
        state[c, S_RAW_T] = t
        if code == OK:
            if jump or stuck or spiked:
                # A leaky count of events, decaying with the erratic window: sporadic outliers never
                # add up, a burst does.
                last_t = state[c, S_EVENT_T]
                decay = math.exp(-(t - last_t) / erratic_window) if math.isfinite(last_t) else 0.0
                state[c, S_EVENTS] = state[c, S_EVENTS] * decay + 1.0
                state[c, S_EVENT_T] = t
                if state[c, S_EVENTS] >= erratic_events:
                    code = ERRATIC
                elif jump:
                    code = JUMP
                elif stuck:
                    code = STUCK
                if code != OK:
                    state[c, S_CODE] = code
                    state[c, S_CODE_T] = t
            if code == OK:
                state[c, S_REF] = x
                state[c, S_REF_T] = t
                codes[c] = SPIKE if spiked else OK
                usable[c] = True
                continue
            codes[c] = int(code)
            usable[c] = False
            continue
        # --- a latched fault ------------------------------------------------------------------
        if code == JUMP:
            # Back within one sample's reach of where the signal was before the step: the excursion
            # is over. (After a long fault the true signal has moved on: the cross-checks re-admit.)
            if math.isfinite(ref) and abs(x - ref) <= rate * frame_dt + margin:
                code = OK
        elif code == STUCK:
            if not stuck:
                code = OK
        elif code == ERRATIC:
            if jump or spiked:
                state[c, S_EVENT_T] = t
            elif t - state[c, S_EVENT_T] >= cfg[c, C_QUIET]:
                code = OK
                state[c, S_EVENTS] = 0.0
        # INCONSISTENT is cleared by the cross-checks only.
        if code == OK:
            state[c, S_READMIT_T] = t
            state[c, S_CODE] = OK
            state[c, S_REF] = x
            state[c, S_REF_T] = t
            codes[c] = OK
            usable[c] = True
        else:
            state[c, S_CODE] = code
            codes[c] = int(code)
            usable[c] = False


@njit
def wheel_tops(values, usable, state, cfg, dt: float, braking: bool, a_rig: float, leak: float) -> None:
    """Each hub's recovery envelope (``state[:, S_TOP]``, m/s): under braking the highest recent
    reading, carried down at the rig's acceleration ``a_rig`` (m/s², negative braking) less
    ``leak`` (m/s²); otherwise the reading itself (nan where the reading is missing or out of
    ``cfg``'s range, and for a hub not in use: what it read while faulted says nothing).

    An ABS releases every wheel it controls once per cycle, and at the top of each recovery the
    wheel rolls at its ground speed again: between tops the envelope stands for that speed, where
    the reading itself is anywhere in the dip below it. A wheel-speed sensor reading high by a
    constant bias shows the bias at every top, and the envelope keeps it through the dips, so that
    the cross-checks see it for the whole cycle and not only for the ~0.1 s the top lasts. The
    leak forgets a top over about one cycle: a locked wheel (no ABS) falls away from it.
    """
    a = a_rig if math.isfinite(a_rig) else 0.0
    for hub in range(10):
        ch = HUB0 + hub
        x = values[ch]
        # An out-of-range reading must not raise the envelope (the range check flags it), nor a
        # faulted one (it starts afresh when the hub is back).
        if not (usable[ch] and math.isfinite(x) and cfg[ch, C_LO] <= x <= cfg[ch, C_HI]):
            state[ch, S_TOP] = math.nan
            continue
        top = state[ch, S_TOP]
        # The carry-down needs the rig's deceleration, measured: not with the accelerometer lost.
        if braking and usable[AX] and math.isfinite(top) and math.isfinite(dt) and dt > 0.0:
            top = top + (a - leak) * dt
            state[ch, S_TOP] = x if x > top else top
        else:
            state[ch, S_TOP] = x


@njit
def wheel_deceleration(values, usable, aux, dt: float, abs_active: bool, tau: float) -> float:
    """The rig's acceleration (m/s², negative braking) as an ABS controller sees it while it cycles
    the tractor's wheels: the low-passed (``tau``, s) rate of the fastest usable tractor hub, whose
    recoveries keep it a near-constant slip below the rig's speed (0.2-0.4 m/s² from the rig's
    deceleration through a 0.55-μ stop, the wheels 7 % below its speed). nan unless the tractor ABS
    is active (locked or free-rolling wheels say nothing of it: the estimate starts afresh)."""
    top = -math.inf
    for ch in range(HUB0, HUB0 + 6):
        if usable[ch] and values[ch] > top:
            top = values[ch]
    prev = aux[A_TOP_PREV]
    if not (abs_active and math.isfinite(top)):
        aux[A_TOP_PREV] = math.nan
        aux[A_TOP_RATE] = math.nan
        return math.nan
    aux[A_TOP_PREV] = top
    if not (math.isfinite(prev) and math.isfinite(dt) and dt > 0.0):
        return math.nan
    rate = (top - prev) / dt
    r = aux[A_TOP_RATE]
    if not math.isfinite(r):
        r = 0.0
    r += dt / (tau + dt) * (rate - r)
    aux[A_TOP_RATE] = r
    return r


@njit
def _judge(state, values, cfg, codes, usable, ch: int, t: float, applies: bool, passing: bool,
           fail_time: float, readmit_time: float) -> None:
    """Latch INCONSISTENT after ``fail_time`` of failing; re-admit a channel latched INCONSISTENT or
    JUMP after ``readmit_time`` of passing (counted from the fault, not from before it)."""
    if not applies:
        state[ch, S_BAD_SINCE] = math.nan
        state[ch, S_GOOD_SINCE] = math.nan
        return
    code = state[ch, S_CODE]
    if passing:
        state[ch, S_BAD_SINCE] = math.nan
        if not math.isfinite(state[ch, S_GOOD_SINCE]):
            state[ch, S_GOOD_SINCE] = t
        since = state[ch, S_GOOD_SINCE]
        if math.isfinite(state[ch, S_CODE_T]) and state[ch, S_CODE_T] > since:
            since = state[ch, S_CODE_T]
        if (code == INCONSISTENT or code == JUMP) and t - since >= readmit_time - 1e-9:
            state[ch, S_CODE] = OK
            state[ch, S_READMIT_T] = t
            x = values[ch]
            state[ch, S_REF] = x
            state[ch, S_REF_T] = t
            if math.isfinite(x) and cfg[ch, C_LO] <= x <= cfg[ch, C_HI]:
                codes[ch] = OK
                usable[ch] = True
    else:
        state[ch, S_GOOD_SINCE] = math.nan
        if not math.isfinite(state[ch, S_BAD_SINCE]):
            state[ch, S_BAD_SINCE] = t
        if code == OK and t - state[ch, S_BAD_SINCE] >= fail_time - 1e-9:
            state[ch, S_CODE] = INCONSISTENT
            state[ch, S_CODE_T] = t
            state[ch, S_EVENT_T] = t
            codes[ch] = INCONSISTENT
            usable[ch] = False


@njit
def _lowpass(state, ch: int, x: float, a: float) -> float:
    r = state[ch, S_RES]
    r = x if not math.isfinite(r) else r + a * (x - r)
    state[ch, S_RES] = r
    return r


@njit
def _longitudinal_accel_check(values, usable, codes, state, cfg, t: float, a: float, braking: bool,
                              du: float, a_wheels: float, tol: float, fail_time: float, readmit: float) -> None:
    """The longitudinal accelerometer against the wheels: the low-passed rate ``du`` of their consensus
    speed (m/s², nan: none) when not braking. Braking, the wheels slip and their consensus says nothing
    of a_x; while the ABS cycles them its view of the deceleration ``a_wheels``
    (:func:`wheel_deceleration`) re-admits an accelerometer latched by a fault, which would otherwise
    stay out until the stop ends (and the speed dead-reckoned without it); a usable one is not judged
    by it. ``a`` is the residual's low-pass factor."""
    x = values[AX]
    ref = a_wheels if braking else du
    applies = (math.isfinite(x) and cfg[AX, C_LO] <= x <= cfg[AX, C_HI] and math.isfinite(ref)
               and (not braking or not usable[AX]))
    passing = False
    if applies:
        e = _lowpass(state, AX, x - ref, a)
        passing = abs(e) <= tol
    _judge(state, values, cfg, codes, usable, AX, t, applies, passing, fail_time, readmit)


@njit
def cross_check(values, usable, codes, state, aux, cfg, t: float, u: float, speed_trusted: bool,
                braking: bool, consensus: int, consensus_speed: float, kappa: tuple, r_state: float,
                q_state: float, gamma_state: float, normal_state: bool, steer_gain: float,
                steering_ratio: float, ys: tuple, track_steer: float, a_wheels: float, v_state: float,
                abs_active: bool, p) -> None:
    """Analytic-redundancy checks of one frame, after its speed estimate ``u`` (m/s; trusted when
    the wheels anchor it). ``braking``: the rig decelerates (wheels may slip); ``consensus`` axles
    agreed on ``consensus_speed`` (m/s); ``kappa`` the axle slips (nan where unknown);
    ``steer_gain`` the steady-state yaw-rate gain r/δ (1/s) at this speed; the state estimates
    (``r_state``, ``q_state``, ``gamma_state``) fill in what a faulted channel cannot, and
    ``normal_state`` says they are trustworthy and inside the rig's normal envelope (else no check
    applies); ``ys`` the
    half tracks of the five axles (m); ``a_wheels`` the rig's acceleration from the ABS-cycled wheels
    (:func:`wheel_deceleration`, m/s², nan if none); ``v_state`` the filter's lateral velocity (m/s)
    and ``abs_active`` whether an ABS cycles its wheels. ``p``: array of the thresholds of
    :class:`~jackknife_ros.observer.faults.SensorCheckConfig` in the order of
    :meth:`~jackknife_ros.observer.faults.SensorCheckConfig.cross_check_params`.

    Updates ``state``, ``aux``, ``codes`` and ``usable`` in place.
    """
    readmit = p[0]
    min_speed = p[1]
    hub_tol_abs = p[2]
    hub_tol_rel = p[3]
    hub_time = p[4]
    yaw_tol = p[5]
    yaw_tol_rel = p[6]
    yaw_time = p[7]
    ay_tol = p[8]
    ay_tol_rel = p[9]
    ay_time = p[10]
    ax_tol = p[11]
    ax_time = p[12]
    hw_tol = p[13]
    hw_tol_rel = p[14]
    hw_time = p[15]
    hw_max_ay = p[16]
    sliding_slip = p[17]
    tau = p[18]
    yaw_lag = p[19]
    top_age = p[22]
    if p[20] < 0.5:     # sensor checks disabled
        return
    dt = t - aux[A_T] if math.isfinite(aux[A_T]) else math.nan
    aux[A_T] = t
    have_dt = math.isfinite(dt) and dt > 0.0
    a = dt / (tau + dt) if have_dt else 1.0
    v_prev = aux[A_V_PREV]
    aux[A_V_PREV] = v_state
    if have_dt and math.isfinite(v_prev) and math.isfinite(v_state):
        aux[A_V_RATE] += a * ((v_state - v_prev) / dt - aux[A_V_RATE])
    # Only in the rig's normal envelope: the checks' kinematics (no sideslip, steady state) do not
    # hold in a jackknife, and a sensor must never be dropped for what the rig really does.
    if not (normal_state and speed_trusted and math.isfinite(u) and u >= min_speed):
        for ch in range(values.shape[0]):
            if ch != AX:
                _judge(state, values, cfg, codes, usable, ch, t, False, False, 0.0, readmit)
        # The ABS's view of the deceleration needs neither the speed estimate nor the rig's state.
        _longitudinal_accel_check(values, usable, codes, state, cfg, t, a, braking, math.nan, a_wheels, ax_tol,
                                  ax_time, readmit)
        aux[A_CS_PREV] = consensus_speed
        return
    v = values
    ok = usable
    # Yaw rates: the gyro's, and what the free-rolling steer axle's wheel speeds say. (Not the drive
    # axle: with drive torque and tandem scrub its side-to-side difference was 10-90 % short of
    # track × r in the plant's curves; the steer axle's stayed within 0.012 rad/s.)
    r_gyro = v[0] if ok[0] else math.nan
    r_wheels = math.nan
    if not braking and ok[HUB0] and ok[HUB0 + 1]:
        r_wheels = (v[HUB0 + 1] - v[HUB0]) / track_steer
    r_ref = r_gyro if math.isfinite(r_gyro) else (r_wheels if math.isfinite(r_wheels) else r_state)
    if not math.isfinite(r_ref):
        r_ref = 0.0
    q = q_state if math.isfinite(q_state) else 0.0
    cg = math.cos(gamma_state) if math.isfinite(gamma_state) else 1.0
    # --- hubs against the rig ------------------------------------------------------------------
    tol = hub_tol_abs + hub_tol_rel * u
    for hub in range(10):
        ch = HUB0 + hub
        x = v[ch]
        axle = hub // 2
        # A faulted hub is judged against a rig speed the other wheels anchor, or, braking, the
        # accelerometer (no two axles need agree while the ABS cycles them).
        applies = math.isfinite(x) and cfg[ch, C_LO] <= x <= cfg[ch, C_HI] and (
            consensus >= 2 or ok[ch] or (braking and ok[AX]))
        passing = False
        readmit_hub = readmit
        if applies:
            side = -1.0 if hub % 2 == 0 else 1.0
            if axle < 3:
                expect = u + side * ys[axle] * r_ref
            else:
                expect = u * cg + side * ys[axle] * (r_ref + q)
            d = x - expect
            if abs(d) <= tol:
                state[ch, S_TOUCH_T] = t
            if braking:
                # A braked wheel may be anywhere below the rig's speed, above it only a fault; the
                # tops of its ABS recoveries (wheel_tops) reach the rig's speed and no further. A
                # faulted hub comes back once it has stayed below the rig's speed for a whole ABS
                # cycle (top_age: a biased one shows its bias at the next top) and has reached it
                # since the fault (a hub reading zero never does; a biased one in its dips does).
                mate = ch + 1 if hub % 2 == 0 else ch - 1
                if ok[ch]:
                    passing = state[ch, S_TOP] - expect <= tol
                    state[ch, S_RES] = math.nan
                elif not ok[AX]:
                    passing = abs(d) <= tol
                elif ok[mate] and math.isfinite(v[mate]):
                    # The axle's other wheel runs the same ABS logic on the same road: their mean
                    # difference (low-passed through the out-of-phase cycling, less the turn's)
                    # shows a bias or a lost signal all the time, not only at the tops, and the
                    # hub is back after readmit_time of agreeing with it and staying below the rig.
                    yr = ys[axle] * (r_ref if axle < 3 else r_ref + q)
                    dm = _lowpass(state, ch, x - v[mate] - 2.0 * side * yr, a)
                    passing = d <= tol and abs(dm) <= tol
                else:
                    touched = state[ch, S_TOUCH_T]
                    passing = d <= tol and not touched < state[ch, S_CODE_T]
                    readmit_hub = top_age
            else:
                passing = abs(d) <= tol
        _judge(state, values, cfg, codes, usable, ch, t, applies, passing, hub_time, readmit_hub)
    # --- gyro against the wheels ---------------------------------------------------------------
    x = v[0]
    applies = math.isfinite(x) and cfg[0, C_LO] <= x <= cfg[0, C_HI] and math.isfinite(r_wheels)
    passing = False
    if applies:
        e = _lowpass(state, 0, x - r_wheels, a)
        passing = abs(e) <= yaw_tol + yaw_tol_rel * abs(r_wheels)
    _judge(state, values, cfg, codes, usable, 0, t, applies, passing, yaw_time, readmit)
    # --- lateral accelerometer against u·r, not while a wheel slides (a sliding rig's v̇ is large)
    r_for_ay = r_wheels if math.isfinite(r_wheels) else r_gyro
    sliding = False
    for k in kappa:
        if math.isfinite(k) and k < -sliding_slip:
            sliding = True
    x = v[1]
    applies = math.isfinite(x) and cfg[1, C_LO] <= x <= cfg[1, C_HI] and math.isfinite(r_for_ay) and not sliding
    passing = False
    if applies:
        ur = u * r_for_ay
        e = _lowpass(state, 1, x - ur, a)
        tol_ay = ay_tol + ay_tol_rel * abs(ur)
        # An ABS cycling the wheels holds the tires at their limit, where the rig slides sideways:
        # a_y = v̇ + u·r, and a tractor yawing up under braking read 1.8 m/s² below u·r, a sound
        # sensor flagged for the rest of the stop. The filter's state follows that sideslip (its
        # v̇, low-passed alike); a bias it cannot follow for long: v̇ would have to stay non-zero.
        passing = abs(e) <= tol_ay or (abs_active and abs(e - aux[A_V_RATE]) <= tol_ay)
    _judge(state, values, cfg, codes, usable, 1, t, applies, passing, ay_time, readmit)
    # --- longitudinal accelerometer against the wheels' consensus speed --------------------------
    cs = consensus_speed
    prev = aux[A_CS_PREV]
    aux[A_CS_PREV] = cs
    du = (cs - prev) / dt if math.isfinite(prev) and math.isfinite(cs) and have_dt else math.nan
    if math.isfinite(du):
        aux[A_DU] += a * (du - aux[A_DU])
    _longitudinal_accel_check(values, usable, codes, state, cfg, t, a, braking,
                              aux[A_DU] if math.isfinite(du) else math.nan, a_wheels, ax_tol, ax_time, readmit)
    # --- hand wheel against the yaw rate its steady-state gain predicts --------------------------
    x = v[3]
    ay = v[1] if ok[1] else u * r_ref
    r_meas = r_gyro if math.isfinite(r_gyro) else r_wheels
    applies = (math.isfinite(x) and cfg[3, C_LO] <= x <= cfg[3, C_HI] and math.isfinite(r_meas) and math.isfinite(steer_gain)
               and not braking and abs(ay) <= hw_max_ay)
    passing = False
    if applies:
        r_ss = steer_gain * x / steering_ratio
        b = dt / (yaw_lag + dt) if have_dt else 1.0
        rf = aux[A_R_SS]
        rf = r_ss if not math.isfinite(rf) else rf + b * (r_ss - rf)
        aux[A_R_SS] = rf
        e = _lowpass(state, 3, r_meas - rf, a)
        passing = abs(e) <= hw_tol + hw_tol_rel * abs(r_meas)
    else:
        aux[A_R_SS] = math.nan
    _judge(state, values, cfg, codes, usable, 3, t, applies, passing, hw_time, readmit)


@njit
def probation_reject(state, ch: int, t: float, probation: float) -> bool:
    """The filter's gate rejected channel ``ch``'s sample at ``t``: within ``probation`` (s) of the
    channel's re-admission that is one more witness against it (a bias the cross-check's tolerance
    let through, in a manoeuvre where its kinematics hold only roughly), and it is latched
    INCONSISTENT again, to be re-admitted by the cross-checks as after any fault. Returns whether it was."""
    if state[ch, S_CODE] == OK and t - state[ch, S_READMIT_T] <= probation:
        state[ch, S_CODE] = INCONSISTENT
        state[ch, S_CODE_T] = t
        state[ch, S_EVENT_T] = t
        state[ch, S_GOOD_SINCE] = math.nan
        return True
    return False


@njit
def fault_mask(codes) -> int:
    """Bit ``c`` set for every channel whose code says it is faulty (not merely absent)."""
    m = 0
    for c in range(codes.shape[0]):
        k = codes[c]
        if k == OUT_OF_RANGE or k == LOST or k >= JUMP:
            m |= 1 << c
    return m

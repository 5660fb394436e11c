"""Compiled input kernels of the observer: the forward-speed estimator and the per-axle slips
(numba when available; ``JACKKNIFE_NO_NUMBA=1`` runs the same functions interpreted, with the same
results).

The speed estimator (:func:`estimate_speed`) is a two-state Kalman filter on the tractor's forward
speed and the accelerometer's bias. Its measurement is the wheel speeds' *consensus* — the largest
group of axles that agree with each other, free-rolling axles preferred — so that one spinning,
slipping or faulty axle cannot drag it; under braking, where every wheel may slip together, the
fastest wheel is used only as a lower bound, and the speed is dead-reckoned from the accelerometer
in between. Whenever the wheels agree again the estimate returns to them.
"""
from __future__ import annotations

import math

from jackknife_ros.common.jit import njit
from jackknife_ros.observer.fault_kernels import (
    P_HUB_TOP_LEAK,
    P_WHEEL_DECEL_TAU,
    check_signals,
    cross_check,
    fault_mask,
    wheel_deceleration,
    wheel_tops,
)


@njit
def axle_slip(wl: float, wr: float, vl: float, vr: float) -> float:
    """Select-low slip of one axle from its wheel speeds and the wheels' ground speeds (nan: none)."""
    k = math.nan
    if math.isfinite(wl) and vl > 0.5:
        k = (wl - vl) / vl
    if math.isfinite(wr) and vr > 0.5:
        kr = (wr - vr) / vr
        if not kr >= k:      # also true while k is nan
            k = kr
    if math.isfinite(k):
        k = -1.0 if k < -1.0 else (1.0 if k > 1.0 else k)
    return k


@njit
def _axle_speed(wl: float, wr: float, y: float, r: float) -> float:
    """Forward speed of an axle's centre from its hub speeds (one side corrected by the yaw rate)."""
    if math.isfinite(wl) and math.isfinite(wr):
        return 0.5 * (wl + wr)
    if math.isfinite(wl):
        return wl + y * r
    if math.isfinite(wr):
        return wr - y * r
    return math.nan


@njit
def estimate_speed(w_raw, usable, r_turn: float, v_lat: float, u: float, p_uu: float, p_ub: float, p_bb: float,
                   bias: float, ax_lost: float, a_hold: float, dt: float, ax: float, state_q: float,
                   state_gamma: float, ys: tuple, params, abs_active: bool, a_wheels: float) -> tuple:
    """One step of the forward-speed estimator (module docstring).

    ``w_raw``: the ten hub speeds (m/s), used where ``usable[4 + hub]`` (the sensor monitor's
    verdict, 14 channels); ``r_turn`` yaw rate (rad/s) for the turn
    correction, ``v_lat`` lateral velocity at the CG (m/s; ``u̇ = a_x + v·r``), ``(u, P, bias)`` the
    previous estimate (speed m/s, its 2×2 covariance with the accelerometer bias, bias m/s²),
    ``ax_lost`` how long (s) the accelerometer has been unusable, ``ax`` the measured longitudinal
    acceleration (nan: none), the hitch state for the trailer axles. ``params``: (tol_abs m/s,
    tol_rel, braking_decel m/s², wheel_std m/s, accel_noise_density m/s²/√Hz, bias_walk m/s³/√Hz,
    fall_noise m/s² without ax, gate σ, bias_limit m/s², slip_min_speed m/s, use_trailer 0/1,
    bias_initial_std m/s²).

    Without a usable accelerometer the last deceleration is held, uncertain by ``fall_noise``: the
    speed's variance grows with the square of the time since (an unknown constant change), every
    wheel may be braked, and the fastest wheel is a soft measurement (it may slip too).

    ``a_hold`` is the low-passed rig acceleration (m/s², bias and v·r included) of the last usable
    accelerometer samples, carried from call to call. ``abs_active``: an ABS controller cycles the
    wheels (they all slip, agreeing or not); ``a_wheels`` its view of the rig's acceleration
    (:func:`~jackknife_ros.observer.fault_kernels.wheel_deceleration`, nan if none), which replaces
    the held one while the accelerometer is lost (the last a_x before a fault that strikes as the
    brakes build up is a fraction of the stop's deceleration).

    Returns ``(u, p_uu, p_ub, p_bb, bias, ax_lost, a_hold, source, (κ1…κ5), n_axles, w_max, consensus,
    consensus_speed, braking)`` with ``source`` 0 wheels, 1 wheels as a lower bound (braking), 2
    dead-reckoned, 3 none yet; ``consensus`` the number of axles that agreed on
    ``consensus_speed`` (m/s, nan if fewer than two) and ``braking`` whether the rig decelerates
    beyond ``braking_decel`` (or may: no accelerometer).
    """
    tol_abs = params[0]
    tol_rel = params[1]
    brake_decel = params[2]
    wheel_std = params[3]
    acc_nd = params[4]
    bias_walk = params[5]
    fall_noise = params[6]
    gate = params[7]
    bias_limit = params[8]
    slip_min = params[9]
    use_trailer = params[10]
    bias_std0 = params[11]
    nan = math.nan
    w0 = w_raw[0] if usable[4] else nan
    w1 = w_raw[1] if usable[5] else nan
    w2 = w_raw[2] if usable[6] else nan
    w3 = w_raw[3] if usable[7] else nan
    w4 = w_raw[4] if usable[8] else nan
    w5 = w_raw[5] if usable[9] else nan
    w6 = w_raw[6] if usable[10] else nan
    w7 = w_raw[7] if usable[11] else nan
    w8 = w_raw[8] if usable[12] else nan
    w9 = w_raw[9] if usable[13] else nan
    w = (w0, w1, w2, w3, w4, w5, w6, w7, w8, w9)
    w_max = math.nan
    for x in (w0, w1, w2, w3, w4, w5, w6, w7, w8, w9):
        if math.isfinite(x) and not x <= w_max:
            w_max = x
    cg = math.cos(state_gamma) if math.isfinite(state_gamma) else 1.0
    if cg < 0.3:
        cg = 0.3
    r2 = r_turn + (state_q if math.isfinite(state_q) else 0.0)
    # Axle candidates in tractor forward speed; the trailer's through the articulation.
    c0 = _axle_speed(w0, w1, ys[0], r_turn)
    c1 = _axle_speed(w2, w3, ys[1], r_turn)
    c2 = _axle_speed(w4, w5, ys[2], r_turn)
    c3 = math.nan
    c4 = math.nan
    if use_trailer > 0.5:
        c3 = _axle_speed(w6, w7, ys[3], r2) / cg
        c4 = _axle_speed(w8, w9, ys[4], r2) / cg
    cands = (c0, c1, c2, c3, c4)
    n_ok = 0
    c_max = -math.inf
    for x in cands:
        if math.isfinite(x):
            n_ok += 1
            if x > c_max:
                c_max = x
    ax_known = math.isfinite(ax)
    # --- prediction (u, bias): u̇ = (a_x − bias) + v·r ------------------------------------------
    have_prev = math.isfinite(u) and math.isfinite(dt) and dt > 0.0
    braking = not ax_known
    if have_prev:
        vr = v_lat * r_turn if math.isfinite(v_lat) and math.isfinite(r_turn) else 0.0
        # A diverged filter must not steer the speed: the term is bounded by 1 g.
        if vr > 10.0:
            vr = 10.0
        elif vr < -10.0:
            vr = -10.0
        if ax_known:
            ax_lost = 0.0
            a = ax - bias + vr
            braking = a < -brake_decel
            # Low-passed (0.1 s) for when the accelerometer is lost.
            a_hold = a_hold + dt / (0.1 + dt) * (a - a_hold) if math.isfinite(a_hold) else a
            # Φ = [[1, −dt], [0, 1]]
            n_uu = p_uu - 2.0 * dt * p_ub + dt * dt * p_bb + acc_nd * acc_nd * dt
            n_ub = p_ub - dt * p_bb
            p_uu, p_ub = n_uu, n_ub
        else:
            # The last deceleration held (or the ABS's view of it); its change is unknown: σ_u
            # grows as fall_noise × (time without a_x).
            a = a_hold if math.isfinite(a_hold) else vr
            if math.isfinite(a_wheels):
                a = a_wheels
            p_uu = p_uu + fall_noise * fall_noise * (2.0 * ax_lost * dt + dt * dt)
            ax_lost = ax_lost + dt
        p_bb = p_bb + bias_walk * bias_walk * dt
        u = u + a * dt
    # --- the wheels' consensus: the largest group within tolerance, free-rolling axles preferred --
    best_n = 0
    best_mean = math.nan
    best_free = False
    for i in range(5):
        ci = cands[i]
        if not math.isfinite(ci):
            continue
        tol = tol_abs + tol_rel * ci
        n = 0
        s = 0.0
        free = False
        for j in range(5):
            cj = cands[j]
            if math.isfinite(cj) and ci - 1e-9 <= cj <= ci + tol:
                n += 1
                s += cj
                if j == 0 or j >= 3:
                    free = True
        if n > best_n or (n == best_n and free and not best_free):
            best_n = n
            best_mean = s / n
            best_free = free
    consensus_speed = best_mean if best_n >= 2 else math.nan
    source = 3
    if not have_prev:
        if n_ok > 0:
            # First speed: the consensus if any, else the fastest axle (nothing is known of slip).
            u = best_mean if best_n >= 2 else c_max
            p_uu = wheel_std * wheel_std + (0.25 * tol_rel * u) ** 2
            p_ub = 0.0
            p_bb = bias_std0 * bias_std0
            bias = 0.0
            source = 0
    else:
        # Every axle agreeing without an accelerometer: free rolling (or a light, even brake) —
        # unless an ABS cycles them: then they agree on a slip.
        all_agree = best_n >= 2 and best_n == n_ok and not abs_active
        z = math.nan
        mode = 0          # 1 consensus, 2 lower bound, 3 free-rolling witness
        if best_n >= 2 and (not braking or (not ax_known and all_agree)):
            z = best_mean
            mode = 1
        elif braking and n_ok > 0:
            # Every wheel may slip, none can be faster than the rig: the fastest hub that the
            # prediction's uncertainty allows bounds the speed from below (a hub far above it reads
            # high: skipped, the cross-checks will flag it). Tractor hubs only while there are any:
            # a trailer hub's speed depends on the articulation state (it read 0.7 m/s above the
            # tractor's speed in a plant run as the rig slowed through 4 m/s with the trailer yawing).
            # The bound is the second-fastest axle's fastest hub when two axles give one: a
            # wheel-speed sensor reading high (both hubs of an axle biased by a common fault, a
            # wrong tooth count) is faster than the rig too, and one such axle must not lift the
            # speed for the rest of the stop (nothing pulls a lower bound back down).
            sd = math.sqrt(p_uu + wheel_std * wheel_std)
            reach = u + gate * sd + tol_abs
            tractor_hubs = math.isfinite(w0) or math.isfinite(w1) or math.isfinite(w2) or math.isfinite(w3) \
                or math.isfinite(w4) or math.isfinite(w5)
            first = -math.inf
            second = -math.inf
            for i in range(3 if tractor_hubs else 5):
                if i >= 3 and use_trailer <= 0.5:
                    continue
                best = -math.inf
                for side_i in range(2):
                    x = w[2 * i + side_i]
                    if not math.isfinite(x):
                        continue
                    side = 1.0 if side_i == 0 else -1.0      # left hubs run on the inside of a left turn
                    if i < 3:
                        xh = x + side * ys[i] * r_turn
                    else:
                        xh = (x + side * ys[i] * r2) / cg
                    if xh > best and (not ax_known or xh <= reach):
                        best = xh
                if best > first:
                    second = first
                    first = best
                elif best > second:
                    second = best
            # With a usable a_x the dead-reckoned speed holds for seconds: a lone axle while other
            # tractor hubs are faulted (maybe by the same cause: every hub biased, one of them
            # re-admitted at the bottom of its ABS dips) does not lift it; without a_x it is all
            # there is.
            hubs_faulted = False
            for h in range(6):
                if math.isfinite(w_raw[h]) and not usable[4 + h]:
                    hubs_faulted = True
            z = second if math.isfinite(second) or (ax_known and hubs_faulted) else first
            if not math.isfinite(z):
                z = math.nan
            mode = 2
        elif n_ok > 0:
            # Wheels disagree without braking: one axle spins or reads wrong. A free-rolling axle
            # (steer or trailer) is the better witness; else the slowest driven one.
            z = math.inf
            for i in range(5):
                ci = cands[i]
                if math.isfinite(ci) and (i == 0 or i >= 3) and ci < z:
                    z = ci
            if not math.isfinite(z):
                for x in cands:
                    if math.isfinite(x) and x < z:
                        z = x
            mode = 3
        source = 2
        if math.isfinite(z):
            R = wheel_std * wheel_std + (0.25 * tol_rel * z) ** 2
            if not ax_known and mode == 2:
                # The fastest wheel may itself slip (ABS keeps it within ~10 %), and that error lasts
                # for the whole stop: a soft measurement, its variance scaled by the ~0.5 s the
                # error stays correlated over, per 10 ms sample.
                R = R + 50.0 * (0.1 * z) ** 2
            S = p_uu + R
            tol = tol_abs + tol_rel * z
            # The gate never closes tighter than the consensus tolerance: wheels within it of the
            # prediction are always believed; a jump far beyond both is no speed the rig can have.
            g2 = gate * gate * (S if S > tol * tol else tol * tol)
            nu = z - u
            accept = nu * nu <= g2
            if mode == 2 and ax_known:
                # A wheel recovering from slip shows the rig is faster than dead-reckoned: a
                # constraint, u ≥ z − 2σ_wheel, not a measurement (the maximum of noisy wheels
                # would bias the estimate up; a braked wheel's agreement with the others says
                # nothing: under ABS they all slip alike at low speed).
                accept = False
                if z - 2.0 * wheel_std > u:
                    u = z - 2.0 * wheel_std
                    source = 1
            if accept:
                k_u = p_uu / S
                # The fastest wheel of an unknown-deceleration stop says nothing reliable of the
                # accelerometer's bias: only consensus and witness wheels teach it.
                k_b = p_ub / S if mode != 2 else 0.0
                u = u + k_u * nu
                bias = bias + k_b * nu
                n_uu = (1.0 - k_u) * p_uu
                n_ub = (1.0 - k_u) * p_ub
                n_bb = p_bb - k_b * p_ub if mode != 2 else p_bb
                p_uu, p_ub, p_bb = n_uu, n_ub, n_bb
                source = 1 if mode == 2 else 0
        if bias > bias_limit:
            bias = bias_limit
        elif bias < -bias_limit:
            bias = -bias_limit
    if math.isfinite(u) and u < 0.0:
        u = 0.0
    k0 = k1 = k2 = k3 = k4 = math.nan
    if math.isfinite(u) and u >= slip_min:
        k0 = axle_slip(w0, w1, u - ys[0] * r_turn, u + ys[0] * r_turn)
        k1 = axle_slip(w2, w3, u - ys[1] * r_turn, u + ys[1] * r_turn)
        k2 = axle_slip(w4, w5, u - ys[2] * r_turn, u + ys[2] * r_turn)
        if use_trailer > 0.5:
            ut = u * cg
            k3 = axle_slip(w6, w7, ut - ys[3] * r2, ut + ys[3] * r2)
            k4 = axle_slip(w8, w9, ut - ys[4] * r2, ut + ys[4] * r2)
    # Axles of a tandem share their ABS modulator: one sensed axle stands for both.
    if not math.isfinite(k1):
        k1 = k2
    if not math.isfinite(k2):
        k2 = k1
    if not math.isfinite(k3):
        k3 = k4
    if not math.isfinite(k4):
        k4 = k3
    return (u, p_uu, p_ub, p_bb, bias, ax_lost, a_hold, source, (k0, k1, k2, k3, k4), n_ok, w_max, best_n,
            consensus_speed, braking)


@njit
def filter_slips(kf: tuple, kfast: tuple, krate: tuple, kappa: tuple, dt: float, tau: float,
                 tau_trend: float, trend: bool) -> tuple:
    """First-order low-pass (time constant ``tau``, s) of the five axle slips for the warning's
    prediction; with ``trend`` also the faster one (``tau_trend``) and the low-passed (same filter)
    rate of that, 1/s. Returns ``(kf, kfast, krate)``."""
    a = dt / (tau + dt)
    kf = (kf[0] + a * (kappa[0] - kf[0]), kf[1] + a * (kappa[1] - kf[1]), kf[2] + a * (kappa[2] - kf[2]),
          kf[3] + a * (kappa[3] - kf[3]), kf[4] + a * (kappa[4] - kf[4]))
    if trend:
        b = dt / (tau_trend + dt)
        old = kfast
        kfast = (old[0] + b * (kappa[0] - old[0]), old[1] + b * (kappa[1] - old[1]),
                 old[2] + b * (kappa[2] - old[2]), old[3] + b * (kappa[3] - old[3]),
                 old[4] + b * (kappa[4] - old[4]))
        krate = (krate[0] + b * ((kfast[0] - old[0]) / dt - krate[0]),
                 krate[1] + b * ((kfast[1] - old[1]) / dt - krate[1]),
                 krate[2] + b * ((kfast[2] - old[2]) / dt - krate[2]),
                 krate[3] + b * ((kfast[3] - old[3]) / dt - krate[3]),
                 krate[4] + b * ((kfast[4] - old[4]) / dt - krate[4]))
    return kf, kfast, krate


#: Layout of the speed estimator's state vector (``speed_state``).
U, P_UU, P_UB, P_BB, BIAS, AX_LOST, A_HOLD = 0, 1, 2, 3, 4, 5, 6


@njit
def steer_gain(table, u: float) -> float:
    """Steady-state yaw-rate gain r/δ (1/s) at forward speed ``u`` (m/s), linear between the
    ``table`` entries at 2, 3, … m/s; nan below 2 m/s."""
    if not (math.isfinite(u) and u >= 2.0):
        return math.nan
    i = int(u) - 2
    n = table.shape[0]
    if i >= n - 1:
        return table[n - 1]
    f = u - int(u)
    return table[i] + f * (table[i + 1] - table[i])


@njit
def condition_step(values, t: float, dt: float, mon_state, mon_cfg, erratic_events: float,
                   erratic_window: float, codes, usable, aux, cross_params, speed_state, speed_params,
                   state_v: float, state_r: float, state_q: float, state_gamma: float,
                   normal_state: bool, ys: tuple, track_steer: float, gain_table,
                   steering_ratio: float, tractor_abs_active: bool, abs_active: bool) -> tuple:
    """One frame of the observer's input conditioning in one compiled call: the signal checks of
    the 14 channels in ``values`` (yaw rate, a_y, a_x, hand wheel, ten hubs; nan = absent), the
    forward-speed estimate from the usable ones (``speed_state`` updated in place, layout ``U …
    AX_LOST``) and the cross-checks between them. ``state_*`` are the filter's current estimates;
    ``tractor_abs_active`` / ``abs_active`` whether the tractor's / either ABS controller cycles its wheels.

    Returns ``(fault_mask, source, kappa (5), n_axles, w_max, consensus, braking, gain)``: the mask
    of faulty channels after the signal checks, the speed estimate's source (see
    :func:`estimate_speed`), the axle slips, and the steady-state yaw-rate gain at the new speed.
    """
    check_signals(values, t, mon_state, mon_cfg, erratic_events, erratic_window, codes, usable)
    mask = fault_mask(codes)
    r = values[0] if usable[0] else math.nan
    r_turn = r if math.isfinite(r) else (state_r if math.isfinite(state_r) else 0.0)
    ax = values[2] if usable[2] else math.nan
    a_wheels = wheel_deceleration(values, usable, aux, dt, tractor_abs_active, cross_params[P_WHEEL_DECEL_TAU])
    (u, p_uu, p_ub, p_bb, bias, ax_lost, a_hold, source, kap, n_ok, w_max, consensus, consensus_speed,
     braking) = estimate_speed(values[4:], usable, r_turn, state_v, speed_state[U], speed_state[P_UU],
                               speed_state[P_UB], speed_state[P_BB], speed_state[BIAS], speed_state[AX_LOST],
                               speed_state[A_HOLD], dt, ax, state_q, state_gamma, ys, speed_params,
                               abs_active, a_wheels)
    speed_state[U] = u
    speed_state[P_UU] = p_uu
    speed_state[P_UB] = p_ub
    speed_state[P_BB] = p_bb
    speed_state[BIAS] = bias
    speed_state[AX_LOST] = ax_lost
    speed_state[A_HOLD] = a_hold
    gain = steer_gain(gain_table, u)
    wheel_tops(values, usable, mon_state, mon_cfg, dt, braking, a_hold, cross_params[P_HUB_TOP_LEAK])
    trusted = source <= 1 or p_uu <= speed_params[12] * speed_params[12]
    cross_check(values, usable, codes, mon_state, aux, mon_cfg, t, u, trusted, braking, consensus,
                consensus_speed, kap, r if math.isfinite(r) else state_r, state_q, state_gamma,
                normal_state, gain, steering_ratio, ys, track_steer, a_wheels, state_v, abs_active, cross_params)
    return mask, source, kap, n_ok, w_max, consensus, braking, gain

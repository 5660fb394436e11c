"""The EKF step's numeric bookkeeping around the predict-and-update kernel, compiled with it
(:mod:`jackknife_ros.observer.ekf` keeps the strings, the re-initialisation and the warning).

* :func:`nis_monitor`: the normalised innovations of the yaw rate and ``Ay`` summed for the output,
  clipped at the gate for the divergence monitor's running mean, and the run of steps with a
  gated measurement;
* :func:`covariance_health`: the variance caps and whether the estimate is still finite;
* :func:`ekf_step_monitored`: the road step
  (:func:`~jackknife_ros.observer.road_estimates.road_step`: slip filters, friction and mass),
  :func:`~jackknife_ros.observer.kernels.ekf_step` at the friction just estimated, then both
  monitors: one compiled call per dynamic step.

* :func:`divergence`: which divergence test fails (the caller words the diagnostic and re-initialises);
* :func:`hold_articulation`: the low-observability regime and the unsupported-estimate hold (see
  :mod:`jackknife_ros.observer.regimes`).

``limits`` is the settings vector of layout ``L_*`` (:func:`monitor_limits`).
"""
from __future__ import annotations

import math
from typing import Any

from jackknife_ros.observer import kernels as core
from jackknife_ros.observer.covariance import cap
from jackknife_ros.common.jit import njit
from jackknife_ros.observer.output import ObserverStatus
from jackknife_ros.observer.road_estimates import N_ROAD_STATE, road_step
from jackknife_ros.observer.tire_kernels import friction_factors

_YAW_RATE_REJECTED = int(ObserverStatus.YAW_RATE_REJECTED)
_LATERAL_ACCEL_REJECTED = int(ObserverStatus.LATERAL_ACCEL_REJECTED)
_LOW_OBSERVABILITY = int(ObserverStatus.LOW_OBSERVABILITY)
_ESTIMATE_UNSUPPORTED = int(ObserverStatus.ESTIMATE_UNSUPPORTED)

#: Layout of ``limits``: the variance caps of v, r, q, γ; the NIS gate and time constant; the
#: divergence tests; the low-observability hold (``L_LOW_OBS`` 1 where the regime applies).
#: ``L_SLIP_EXPONENT`` is the model's ``friction_slip_exponent``
#: (:func:`~jackknife_ros.observer.tire_kernels.friction_factors`).
(L_PMAX, L_GATE, L_NIS_TAU, L_MAX_HITCH, L_NIS_LEVEL, L_NIS_TIME, L_MAX_REJECTIONS, L_LOCK_ENTER, L_LOCK_EXIT,
 L_PREDICT_ONLY_TIME, L_INVALID_HITCH_VAR, L_HOLD_TAU, L_HOLD_NOISE, L_LOW_OBS, L_SLIP_EXPONENT) = (0, *range(4, 18))

N_LIMITS = L_SLIP_EXPONENT + 1

#: Layout of the monitors' state, which :func:`ekf_step_monitored` updates in place behind the road
#: state (:func:`~jackknife_ros.observer.road_estimates.road_step`'s) in one state vector: the NIS
#: running mean, the consecutive steps with a rejection, since when the NIS mean is high (s, nan),
#: until when a (re-)initialisation's grace lasts (s, nan), the low-observability regime (1/0),
#: since when no measurement is used (s, nan).
MON_NIS_AVG, MON_REJECTIONS, MON_NIS_HIGH_SINCE, MON_GRACE_UNTIL, MON_LOW_OBS, MON_PREDICT_ONLY_SINCE = range(6)
N_MONITOR = 6
N_STEP_STATE = N_ROAD_STATE + N_MONITOR

#: :func:`divergence` codes.
STEADY, NOT_FINITE, BEYOND_LIMIT, SUSTAINED_NIS, REJECTIONS = range(5)
#: :func:`hold_articulation` codes of why the estimate is unsupported.
SUPPORTED, SLIPS_UNKNOWN, NO_MEASUREMENTS = range(3)


def monitor_limits(c: Any, pmax: tuple, invalid_hitch_var: float, low_observability: bool) -> Any:
    """The ``limits`` vector of an :class:`~jackknife_ros.observer.config.ObserverConfig` with the
    variance caps ``pmax``, the γ variance beyond which the estimate is invalid, and whether the
    low-observability regime applies (a property of the EKF's tire model)."""
    return core.as_kernel_vector((*pmax, c.gate_nis, c.nis_time_constant, c.max_hitch_angle, c.nis_divergence_level,
                                  c.nis_divergence_time, c.max_consecutive_rejections, c.lock_slip_enter,
                                  c.lock_slip_exit, c.max_predict_only_time, invalid_hitch_var,
                                  c.low_observability_hitch_rate_time_constant,
                                  c.low_observability_hitch_angle_noise_density, 1.0 if low_observability else 0.0,
                                  c.friction_slip_exponent))


def step_settings(consts: Any, limits: Any, road_settings: Any) -> Any:
    """The constants of :func:`ekf_step_monitored` in one vector, since a compiled call unboxes
    each array argument (~0.2 µs): the model's ``consts``, the monitors' ``limits`` and the road
    settings, in that order. A copy: none of the three changes after the observer is built."""
    assert len(consts) == core.N_CONSTS and len(limits) == N_LIMITS
    return core.as_kernel_vector((*consts, *limits, *road_settings))


@njit
def nis_monitor(use_r: bool, nis_r: float, ok_r: bool, use_ay: bool, nis_ay: float, ok_ay: bool, dt: float,
                limits, nis_avg: float, rejections: int) -> tuple:
    """Returns ``(NIS sum or nan, dof, measurements used, rejected status bits, NIS running mean,
    consecutive steps with a rejection)``.

    The wheel-speed hitch rate is an auxiliary measurement and not counted: wheels that slip
    unevenly without a brake demand (a split-μ road) must not re-initialise the filter. Rejected
    measurements count at most the gate value in the mean: a sustained run of rejections still
    drives it past the divergence level (gate > level), a single 50σ outlier does not. A run of
    steps each with a gated measurement is what a failed sensor or a diverged filter makes, even
    while the other measurement passes; sporadic outliers never make one."""
    gate = limits[L_GATE]
    nis_sum = 0.0
    nis_clipped = 0.0
    dof = 0
    used = 0
    bits = 0
    for use, nis, ok, rejected_bit in ((use_r, nis_r, ok_r, _YAW_RATE_REJECTED),
                                       (use_ay, nis_ay, ok_ay, _LATERAL_ACCEL_REJECTED)):
        if use:
            nis_sum += nis
            nis_clipped += (gate if gate < nis else nis) if math.isfinite(nis) else gate
            dof += 1
            if ok:
                used += 1
            else:
                bits |= rejected_bit
    if dof == 0:
        return math.nan, dof, used, bits, nis_avg, rejections
    a = (dt / (limits[L_NIS_TAU] + dt)) if math.isfinite(dt) and dt > 0 else 1.0
    nis_avg += a * (nis_clipped / dof - nis_avg)
    rejections = rejections + 1 if bits else 0
    return nis_sum, dof, used, bits, nis_avg, rejections


@njit
def covariance_health(x: tuple, P: tuple, limits) -> tuple:
    """``(P capped, capped, finite)``: ``finite`` whether state and capped covariance are finite (a
    nan or inf anywhere in P makes its sum non-finite; finite entries large enough to overflow the
    sum are a blown-up covariance too)."""
    P, capped = cap(P, (limits[0], limits[1], limits[2], limits[3]))
    s = 0.0
    for p in P:
        s += p
    finite = (math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(x[2]) and math.isfinite(x[3])
              and math.isfinite(s))
    return P, capped, finite


@njit
def ekf_step_monitored(x: tuple, P: tuple, base, kappa: tuple, kf: tuple, dt: float, t: float, ax_f: float,
                       used: float, tractor_abs: float, trailer_abs: float, demand: float, ax: float,
                       state, settings, delta: float, u: float, use_r: bool, z_r: float, use_ay: bool, z_ay: float,
                       use_q: bool, z_q: float, slips_unknown: bool) -> tuple:
    """One dynamic step in one compiled call (a call boundary costs about a microsecond).

    :func:`~jackknife_ros.observer.road_estimates.road_step` on the road state and settings (the
    arguments from ``kf`` to ``ax`` are its own; it returns the new low-passed slips ``kf`` and the
    friction μ; ``state`` is the road state then the monitors' (``MON_*``), ``settings``
    :func:`step_settings`, both updated in place), then
    :func:`~jackknife_ros.observer.kernels.ekf_step` with the measured slips ``kappa`` at
    that friction and :func:`nis_monitor`; then, if P is still positive definite,
    :func:`covariance_health` and :func:`divergence`, and without a divergence
    :func:`hold_articulation` (otherwise the caller repairs P or re-initialises first, and goes on
    from there). Returns ``(x, P, positive definite, capped, divergence code, hitch_accel, forces,
    NIS sum, dof, used, status bits, unsupported code, kf, μ, the road step's estimate report)``;
    the hold ran if P was positive definite and the code is ``STEADY``."""
    consts = settings[:core.N_CONSTS]
    limits = settings[core.N_CONSTS:core.N_CONSTS + N_LIMITS]
    monitor = state[N_ROAD_STATE:]
    nis_avg, nis_high_since = monitor[MON_NIS_AVG], monitor[MON_NIS_HIGH_SINCE]
    rejections = int(monitor[MON_REJECTIONS])
    low_observability = monitor[MON_LOW_OBS] != 0.0
    predict_only_since = monitor[MON_PREDICT_ONLY_SINCE]
    kf, mu, estimates = road_step(kf, kappa, dt, t, ax_f, used, u, tractor_abs, trailer_abs, demand, ax,
                       state[:N_ROAD_STATE], settings[core.N_CONSTS + N_LIMITS:])
    ratio, slip_scale = friction_factors(mu, limits[L_SLIP_EXPONENT])
    k0, k1, k2, k3, k4 = kappa
    x, P, nis_r, ok_r, nis_ay, ok_ay, nis_q, ok_q, pd, hitch_accel, forces = core.ekf_step(
        x, P, base, k0, k1, k2, k3, k4, ratio, slip_scale, dt, delta, u, consts, use_r, z_r, use_ay, z_ay, use_q,
        z_q)
    nis_sum, dof, measured, bits, nis_avg, rejections = nis_monitor(use_r, nis_r, ok_r, use_ay, nis_ay, ok_ay, dt,
                                                                    limits, nis_avg, rejections)
    capped = False
    code = STEADY
    why = SUPPORTED
    if pd:
        P, capped, finite = covariance_health(x, P, limits)
        code, nis_high_since = divergence(x, finite, t, nis_avg, nis_high_since, rejections,
                                          monitor[MON_GRACE_UNTIL], limits)
        if code == STEADY:
            x, P, hitch_accel, low_observability, predict_only_since, hold_bits, why = hold_articulation(
                x, P, dt, hitch_accel, kf, low_observability, measured == 0, slips_unknown, t, predict_only_since,
                limits)
            bits |= hold_bits
    monitor[MON_NIS_AVG] = nis_avg
    monitor[MON_REJECTIONS] = rejections
    monitor[MON_NIS_HIGH_SINCE] = nis_high_since
    monitor[MON_LOW_OBS] = 1.0 if low_observability else 0.0
    monitor[MON_PREDICT_ONLY_SINCE] = predict_only_since
    return x, P, pd, capped, code, hitch_accel, forces, nis_sum, dof, measured, bits, why, kf, mu, estimates


@njit
def divergence(x: tuple, finite: bool, t: float, nis_avg: float, nis_high_since: float, rejections: int,
               grace_until: float, limits) -> tuple:
    """``(code, NIS high since)``: the first divergence test that fails (``STEADY`` if none) and
    when the NIS mean rose above its level (nan while below). Tested: a non-finite estimate; a
    hitch angle beyond the cab contact (no real rig goes there: the model has lost it, e.g. with
    every wheel locked); outside the grace time after a (re-)initialisation, the NIS mean above its
    level for too long or too many consecutive steps with a rejection."""
    code = STEADY
    if not finite:
        code = NOT_FINITE
    elif abs(x[3]) > limits[L_MAX_HITCH]:
        code = BEYOND_LIMIT
    in_grace = math.isfinite(grace_until) and t < grace_until
    if not in_grace and code == STEADY:
        if nis_avg > limits[L_NIS_LEVEL]:
            if not math.isfinite(nis_high_since):
                nis_high_since = t
            elif t - nis_high_since >= limits[L_NIS_TIME]:
                code = SUSTAINED_NIS
        else:
            nis_high_since = math.nan
        if rejections >= limits[L_MAX_REJECTIONS]:
            code = REJECTIONS
    return code, nis_high_since


@njit
def _damp_hitch_rate(x: tuple, P: tuple, dt: float, hitch_accel: float, grow: bool, limits) -> tuple:
    """Decay the hitch rate toward zero (a dead-reckoned "articulation held" model instead of the
    unobservable dynamic one) so that γ cannot run away on the model's hitch acceleration; with
    ``grow`` γ's variance grows as a random walk (after a few seconds σ_γ exceeds half the box and
    the estimate stays invalid after the hold until measurements have pulled it in). Returns ``(x,
    P, hitch acceleration of the damped model)``."""
    if not (math.isfinite(dt) and dt > 0):
        return x, P, hitch_accel
    v, r, q, g = x
    s = math.exp(-dt / limits[L_HOLD_TAU])
    p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = P
    if grow:
        p33 = p33 + limits[L_HOLD_NOISE] * dt
        pmax = limits[L_PMAX + 3]
        p33 = pmax if pmax < p33 else p33
    return ((v, r, q * s, g), (p00, p01, p02 * s, p03, p11, p12 * s, p13, p22 * s * s, p23 * s, p33),
            -q * (1.0 - s) / dt)


@njit
def hold_articulation(x: tuple, P: tuple, dt: float, hitch_accel: float, kf: tuple, low_observability: bool,
                      predict_only: bool, slips_unknown: bool, t: float, predict_only_since: float,
                      limits) -> tuple:
    """After the EKF update: hold the articulation where the estimate rests on no evidence.

    * Low observability: while every axle's low-passed slip magnitude ``kf`` is at least
      ``lock_slip_enter`` (until one falls below ``lock_slip_exit``), every wheel locked: a locked
      tire's lateral force no longer follows its slip angle, γ hardly affects the yaw rate and
      ``Ay``, and the estimate would follow the model's hitch acceleration with no innovation to
      tell. An axle whose slip is unknown (0, assumed free rolling) never counts as locked.
    * Unsupported: the slips unknown while braking, or no usable yaw rate and ``Ay`` for longer
      than ``max_predict_only_time``.
    * Otherwise, with σ_γ already beyond half the box (the estimate invalid, e.g. ABS cycling at
      low speed), the articulation is held without growing its variance.

    Returns ``(x, P, hitch_accel, low_observability, predict_only_since, status bits, unsupported
    code)``."""
    if predict_only:
        if not math.isfinite(predict_only_since):
            predict_only_since = t
    else:
        predict_only_since = math.nan
    why = SUPPORTED
    if slips_unknown:
        why = SLIPS_UNKNOWN
    elif math.isfinite(predict_only_since) and t - predict_only_since >= limits[L_PREDICT_ONLY_TIME]:
        why = NO_MEASUREMENTS
    capable = limits[L_LOW_OBS] != 0.0
    bits = 0
    if capable:
        m = min(abs(kf[0]), abs(kf[1]), abs(kf[2]), abs(kf[3]), abs(kf[4]))
        low_observability = m >= (limits[L_LOCK_EXIT] if low_observability else limits[L_LOCK_ENTER])
    if capable and low_observability:
        bits = _LOW_OBSERVABILITY
        x, P, hitch_accel = _damp_hitch_rate(x, P, dt, hitch_accel, True, limits)
    elif why != SUPPORTED:
        bits = _ESTIMATE_UNSUPPORTED
        x, P, hitch_accel = _damp_hitch_rate(x, P, dt, hitch_accel, True, limits)
    elif capable and P[9] > limits[L_INVALID_HITCH_VAR]:
        x, P, hitch_accel = _damp_hitch_rate(x, P, dt, hitch_accel, False, limits)
    return x, P, hitch_accel, low_observability, predict_only_since, bits, why

"""The EKF step's numeric bookkeeping around the predict-and-update kernel, compiled with it
(:mod:`jackknife_ros.observer.ekf` keeps the strings, the re-initialisation and the warning).

* :func:`nis_monitor`: the normalised innovations of the yaw rate and ``Ay`` summed for the output,
  clipped at the gate for the divergence monitor's running mean, and the run of steps with a
  gated measurement;
* :func:`covariance_health`: the variance caps and whether the estimate is still finite;
* :func:`ekf_step_monitored`: :func:`~jackknife_ros.observer.kernels.ekf_step` followed by both, one
  compiled call per dynamic step.

``limits`` = ``(max variance of v, r, q, γ, NIS gate, NIS time constant)`` (:func:`monitor_limits`).
"""
from __future__ import annotations

import math
from typing import Any

from jackknife_ros.observer import kernels as core
from jackknife_ros.observer.covariance import cap
from jackknife_ros.common.jit import njit
from jackknife_ros.observer.output import ObserverStatus

_YAW_RATE_REJECTED = int(ObserverStatus.YAW_RATE_REJECTED)
_LATERAL_ACCEL_REJECTED = int(ObserverStatus.LATERAL_ACCEL_REJECTED)


def monitor_limits(pmax: tuple, gate: float, nis_time_constant: float) -> Any:
    """The ``limits`` vector of the kernels here."""
    return core.as_kernel_vector((*pmax, gate, nis_time_constant))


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
    gate = limits[4]
    nis_sum = 0.0
    nis_clipped = 0.0
    dof = 0
    used = 0
    bits = 0
    if use_r:
        nis_sum += nis_r
        nis_clipped += (gate if gate < nis_r else nis_r) if math.isfinite(nis_r) else gate
        dof += 1
        if ok_r:
            used += 1
        else:
            bits |= _YAW_RATE_REJECTED
    if use_ay:
        nis_sum += nis_ay
        nis_clipped += (gate if gate < nis_ay else nis_ay) if math.isfinite(nis_ay) else gate
        dof += 1
        if ok_ay:
            used += 1
        else:
            bits |= _LATERAL_ACCEL_REJECTED
    if dof == 0:
        return math.nan, dof, used, bits, nis_avg, rejections
    a = (dt / (limits[5] + dt)) if math.isfinite(dt) and dt > 0 else 1.0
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
def ekf_step_monitored(x: tuple, P: tuple, base, k0: float, k1: float, k2: float, k3: float, k4: float,
                       ratio: float, slip_scale: float, dt: float, delta: float, u: float, consts, use_r: bool,
                       z_r: float, use_ay: bool, z_ay: float, use_q: bool, z_q: float, limits, nis_avg: float,
                       rejections: int) -> tuple:
    """:func:`~jackknife_ros.observer.kernels.ekf_step`, :func:`nis_monitor` and, if P is still
    positive definite, :func:`covariance_health` (else the caller repairs P first). Returns ``(x, P,
    positive definite, capped, finite, hitch_accel, forces, NIS sum, dof, used, rejected bits, NIS
    mean, rejections)``."""
    x, P, nis_r, ok_r, nis_ay, ok_ay, nis_q, ok_q, pd, hitch_accel, forces = core.ekf_step(
        x, P, base, k0, k1, k2, k3, k4, ratio, slip_scale, dt, delta, u, consts, use_r, z_r, use_ay, z_ay, use_q,
        z_q)
    nis_sum, dof, used, bits, nis_avg, rejections = nis_monitor(use_r, nis_r, ok_r, use_ay, nis_ay, ok_ay, dt,
                                                                limits, nis_avg, rejections)
    capped = False
    finite = False
    if pd:
        P, capped, finite = covariance_health(x, P, limits)
    return x, P, pd, capped, finite, hitch_accel, forces, nis_sum, dof, used, bits, nis_avg, rejections

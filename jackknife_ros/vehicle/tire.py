"""Truck tire lateral force: Pottinger's Magic-Formula fit (spec ``models.md`` §2, Dunn 2003 eqs. 5.84–5.92).

The published fit works in US units with SAE signs: slip angle in degrees, vertical load entered as
``Fz = -(load in lb)``, force in lb, and ``f(α) < 0`` for ``α > 0``. Everything here takes and returns
SI with ISO 8855 signs (``α`` in rad from the velocity vector to the wheel heading, positive ``α``
gives a positive, leftward ``Fy`` in N); the conversion happens only inside :func:`shape_parameters`
and :func:`_magic_formula_lb`.

Functions are vectorised over axles (numpy broadcasting); the observer uses the scalar fast path in
:mod:`jackknife_ros.vehicle.observer_model`, which evaluates the same formulas.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike

LB_PER_N = 1.0 / 4.4482216152605
N_PER_LB = 4.4482216152605
DEG_PER_RAD = 180.0 / np.pi

# Columns: D, Sx, Sy, St, B, E; rows: c0, c1, c2, c3 of p = c0 + c1 Fz + c2 Fz² + c3 Fz³ (Fz in lb, SAE).
STEER_TIRE_COEFFS = np.array([
    [-1.0337e+02, -1.1188, -8.7463e+01, 3.8691e+01, 5.5313e-02, 8.8461e-01],
    [-1.1302, -5.0940e-04, -4.0421e-02, 1.7837e-01, -1.2251e-05, 2.7795e-04],
    [-6.7475e-05, -6.3361e-08, -2.3053e-06, 8.8465e-06, -1.7103e-09, 6.4848e-08],
    [-2.6407e-09, -2.4844e-12, -1.3419e-10, 1.3960e-10, -7.2049e-14, 4.2541e-12],
])  # Dunn 2003 eq. 5.87
DRIVE_TIRE_COEFFS = np.array([
    [9.6131e+01, 1.8946e-01, 1.3765e+01, 2.7054e+01, 6.4179e-02, 4.9194e-01],
    [-8.9545e-01, 1.0704e-04, -3.1592e-02, 1.6133e-01, -9.5343e-06, -7.9762e-05],
    [-3.7244e-05, 1.3082e-08, -9.7336e-07, 7.4003e-06, -8.7104e-10, -2.0456e-08],
    [-1.0775e-09, 4.0276e-13, 1.3974e-11, 8.6558e-11, -2.0294e-14, -1.1298e-12],
])  # Dunn 2003 eq. 5.88; used for the drive and the trailer axles

#: Per-axle tire fit, front to rear (spec §2: drive tire for axles 2–5).
AXLE_TIRE_COEFFS = (STEER_TIRE_COEFFS, DRIVE_TIRE_COEFFS, DRIVE_TIRE_COEFFS,
                    DRIVE_TIRE_COEFFS, DRIVE_TIRE_COEFFS)

# Range of tire loads (lb) where the cubic fits behave. Below the lower bound the fitted cornering
# stiffness heads for a sign change (drive fit: St = 0 near 170 lb), so the force is tapered
# linearly to zero at zero load; above the upper bound the fit's D and St stop growing physically,
# so the coefficients are held and the force scales with load. Both are **assumptions**
# (the fit was made between about 1 500 and 9 000 lb).
FIT_LOAD_MIN_LB = 800.0
FIT_LOAD_MAX_LB = 10000.0

# Longitudinal-slip derating of lateral force, eq. 5.89 with the constants of eq. 5.92.
DERATE_C1 = 0.15
DERATE_C2 = 0.85
DERATE_C3 = 3.471512
# A sliding wheel (|κ| from SLIDING_SLIP_START, fully from SLIDING_SLIP_FULL on) carries the
# combined-slip force of the similarity method instead of eq. 5.89's: the fit's floor keeps 17.6 %
# of the rolling cornering stiffness at any friction, but a locked tire slides with its friction
# force opposing the sliding velocity, which on μ 0.3 is about 1 % of the rolling cornering
# stiffness (the plant's tires). ABS cycling (|κ| ≤ 0.3) stays on the source's fit. The band was
# chosen on the detection study's training runs (issue #10): hitch-angle RMS error p95 over 700 runs
# 5.15° → 4.20°, false alarms and early alarms unchanged; 0.3–0.6 and 0.5–0.8 were tried.
SLIDING_SLIP_START = 0.5
SLIDING_SLIP_FULL = 0.8
#: Friction of the surface the fit was measured on (eq. 5.90).
MU_REF = 0.95


@dataclass(frozen=True)
class MagicFormulaShape:
    """Shape parameters of the fit at given loads (arrays broadcast over axles). SAE units, lb/deg.

    ``scale`` multiplies the force outside the fit's load range (1 inside it).
    """

    D: np.ndarray
    B: np.ndarray
    C: np.ndarray
    E: np.ndarray
    St: np.ndarray
    scale: np.ndarray


def _poly(coeffs: np.ndarray, fz_lb: np.ndarray) -> np.ndarray:
    """Evaluate the six cubics at SAE load ``fz_lb``; returns shape ``fz.shape + (6,)``."""
    fz = np.asarray(fz_lb, dtype=float)[..., None]
    c = np.asarray(coeffs)
    return c[..., 0, :] + fz * (c[..., 1, :] + fz * (c[..., 2, :] + fz * c[..., 3, :]))


def shape_parameters(load_n: ArrayLike, coeffs: np.ndarray = STEER_TIRE_COEFFS) -> MagicFormulaShape:
    """Magic-Formula shape parameters of one tire at vertical load ``load_n`` (N, ≥ 0).

    ``coeffs`` is a 4×6 fit, or an ``(n, 4, 6)`` stack for one fit per entry of ``load_n``.
    The lateral offsets Sx and Sy are zero, as in the source (eq. 5.85).
    """
    load_lb = np.asarray(load_n, dtype=float) * LB_PER_N
    eval_lb = np.clip(load_lb, FIT_LOAD_MIN_LB, FIT_LOAD_MAX_LB)
    p = _poly(coeffs, -eval_lb)
    D, St, B, E = p[..., 0], p[..., 3], p[..., 4], p[..., 5]
    C = St / (B * D)
    scale = np.clip(load_lb, 0.0, None) / eval_lb
    return MagicFormulaShape(D=D, B=B, C=C, E=E, St=St, scale=scale)


def _magic_formula_lb(alpha_deg: np.ndarray, s: MagicFormulaShape) -> np.ndarray:
    """SAE force f(α) in lb for SAE slip angle in degrees (Sx = Sy = 0)."""
    bx = s.B * alpha_deg
    return s.scale * s.D * np.sin(s.C * np.arctan(bx * (1.0 - s.E) + s.E * np.arctan(bx)))


def slip_derating(kappa: ArrayLike) -> np.ndarray:
    """Lateral-force factor for longitudinal slip ratio κ (eq. 5.89): 1 free rolling, ≈0.176 locked.

    The fit is for braking (κ ≤ 0); driving slip (κ > 0) is derated by the same amount as the
    equal braking slip (an **assumption**: the source never drives the wheels hard).
    """
    k = -np.abs(np.asarray(kappa, dtype=float))
    k = np.maximum(k, -1.0)
    return DERATE_C1 + DERATE_C2 * np.exp(DERATE_C3 * k)


def sliding_weight(kappa: ArrayLike) -> np.ndarray:
    """Share (0–1) of the sliding (combined-slip) force in a wheel's lateral force at slip ratio κ:
    0 up to ``SLIDING_SLIP_START``, 1 from ``SLIDING_SLIP_FULL`` on, linear between."""
    k = np.abs(np.asarray(kappa, dtype=float))
    return np.clip((k - SLIDING_SLIP_START) / (SLIDING_SLIP_FULL - SLIDING_SLIP_START), 0.0, 1.0)


def _lateral_lb(alpha: ArrayLike, kappa: ArrayLike, s: MagicFormulaShape) -> np.ndarray:
    """SAE lateral force (lb) at ISO slip angle ``alpha`` (rad, taken as tan α) and slip ratio κ.

    Rolling: the pure curve times eq. 5.89. Sliding (similarity method, Pacejka, *Tyre and Vehicle
    Dynamics* §4.3.2, as the plant's tires): with the theoretical slips σx = κ/(1+κ),
    σy = tan α/(1+κ) (1 for 1+κ while the wheel drives) the force is the pure curve at the slip
    angle atan|σ| times its share σy/|σ|; locked, the curve's 90° force along the sliding velocity.
    The two are blended by :func:`sliding_weight`.
    """
    a = np.asarray(alpha, dtype=float)
    k = np.maximum(np.asarray(kappa, dtype=float), -1.0)
    rolling = _magic_formula_lb(a * DEG_PER_RAD, s) * slip_derating(k)
    base = np.where(k < 0.0, 1.0 + k, 1.0)
    rho = np.hypot(k, a)
    theta = np.arctan2(rho, base)
    share = np.divide(a, rho, out=np.zeros(np.broadcast(a, rho).shape), where=rho > 0.0)
    sliding = _magic_formula_lb(theta * DEG_PER_RAD, s) * share
    w = sliding_weight(k)
    return (1.0 - w) * rolling + w * sliding


def tire_lateral_force(alpha: ArrayLike, load_n: ArrayLike, coeffs: np.ndarray = STEER_TIRE_COEFFS,
                       kappa: ArrayLike = 0.0, mu: ArrayLike = MU_REF) -> np.ndarray:
    """Lateral force of one tire, N, ISO signs.

    :param alpha: ISO slip angle, rad (from the velocity vector to the wheel heading).
    :param load_n: vertical load on the tire, N (≥ 0; zero load gives zero force).
    :param coeffs: the 4×6 Pottinger fit (:data:`STEER_TIRE_COEFFS` or :data:`DRIVE_TIRE_COEFFS`).
    :param kappa: longitudinal slip ratio (−1 locked): eq. 5.89 while rolling, the sliding force of
        the similarity method once the wheel slides (:func:`_lateral_lb`).
    :param mu: surface friction; the fit is scaled by ``mu / MU_REF`` (eq. 5.90).
    """
    s = shape_parameters(load_n, coeffs)
    # SAE force is negative for positive slip angle; ISO Fy = -f.
    return -_lateral_lb(alpha, kappa, s) * N_PER_LB * (np.asarray(mu, dtype=float) / MU_REF)


def axle_lateral_force(alpha: ArrayLike, axle_load_n: ArrayLike, kappa: ArrayLike = 0.0,
                       mu: ArrayLike = MU_REF,
                       tires_per_axle: Sequence[int] = (2, 4, 4, 4, 4)) -> np.ndarray:
    """Lumped lateral force of each of the five axles, N (ISO signs).

    The axle load is shared equally by the axle's tires; each tire sees the axle's slip angle.
    All array arguments broadcast against shape ``(5,)``.
    """
    n = np.asarray(tires_per_axle, dtype=float)
    coeffs = np.stack(AXLE_TIRE_COEFFS)
    per_tire = np.asarray(axle_load_n, dtype=float) / n
    s = shape_parameters(per_tire, coeffs)
    return -n * _lateral_lb(alpha, kappa, s) * N_PER_LB * (np.asarray(mu, dtype=float) / MU_REF)


def tire_cornering_stiffness(load_n: ArrayLike, coeffs: np.ndarray = STEER_TIRE_COEFFS) -> np.ndarray:
    """Small-angle cornering stiffness of one tire, N/rad (positive), from the fit's St."""
    s = shape_parameters(load_n, coeffs)
    return np.abs(s.St) * s.scale * N_PER_LB * DEG_PER_RAD


def axle_cornering_stiffness(axle_load_n: Sequence[float],
                             tires_per_axle: Sequence[int] = (2, 4, 4, 4, 4)) -> np.ndarray:
    """Sum of the tires' cornering stiffness on each of the five axles, N/rad."""
    n = np.asarray(tires_per_axle, dtype=float)
    per_tire = np.asarray(axle_load_n, dtype=float) / n
    return n * tire_cornering_stiffness(per_tire, np.stack(AXLE_TIRE_COEFFS))


def peak_slip_angle_deg(s: MagicFormulaShape) -> np.ndarray:
    """Slip angle (deg) at which |f| peaks: where C·atan(...) = π/2, solved by bisection."""
    target = np.pi / (2.0 * np.abs(s.C))
    lo = np.zeros_like(np.asarray(s.B, dtype=float))
    hi = np.full_like(lo, 90.0)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        bx = s.B * mid
        arg = np.arctan(bx * (1.0 - s.E) + s.E * np.arctan(bx))
        below = arg < target
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return 0.5 * (lo + hi)

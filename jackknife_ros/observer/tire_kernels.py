"""The observer model's tire forces in the flat layout of :mod:`jackknife_ros.observer.kernels`:
the coefficient tuple ``G`` of the ten tire groups at the current loads, slips and friction, and
each axle's lateral force and slope — eq. 5.89 while a wheel rolls, the similarity method's sliding
force once it slides (:func:`axle_force`). Scalar numba-compilable functions, like the kernels.
"""
from __future__ import annotations

import math

from jackknife_ros.common.jit import njit
from jackknife_ros.vehicle.tire import (
    DERATE_C1,
    DERATE_C2,
    DERATE_C3,
    MU_REF,
    SLIDING_SLIP_FULL,
    SLIDING_SLIP_START,
)


@njit
def slip_derating(kappa: float) -> float:
    """Eq. 5.89 for one slip ratio (same as :func:`jackknife_ros.vehicle.tire.slip_derating`)."""
    k = -abs(kappa)
    if k < -1.0:
        k = -1.0
    return DERATE_C1 + DERATE_C2 * math.exp(DERATE_C3 * k)


@njit
def friction_factors(mu: float, slip_exponent: float) -> tuple:
    """``(μ/μ_ref, (μ_ref/μ)^p)``: the force and slip-angle scale factors of
    :func:`compose_coefficients` for friction ``mu`` and ``friction_slip_exponent`` p."""
    ratio = mu / MU_REF
    return ratio, ((1.0 / ratio) ** slip_exponent if slip_exponent != 0.0 else 1.0)


@njit
def _axle_slip_terms(kappa: float, slip_scale: float) -> tuple:
    """``(κ, 1 + κ or 1 driving, eq. 5.89 derating, sliding share)`` of one axle's slip ratio."""
    k = -1.0 if kappa < -1.0 else kappa
    ak = abs(k)
    w = (ak - SLIDING_SLIP_START) / (SLIDING_SLIP_FULL - SLIDING_SLIP_START)
    w = 0.0 if w < 0.0 else (1.0 if w > 1.0 else w)
    return k, (1.0 + k if k < 0.0 else 1.0), slip_derating(k * slip_scale), w


@njit
def compose_coefficients(base: tuple, k0: float, k1: float, k2: float, k3: float, k4: float,
                         ratio: float, slip_scale: float) -> tuple:
    """Coefficient tuple ``G`` (70) from the load-dependent ``base`` (50, at the reference
    friction): each group's amplitude scaled by the friction ratio ``μ/μ_ref``, the slip-angle
    coefficients ``B`` and ``B(1−E)`` by ``slip_scale`` (``(μ_ref/μ)^p``, see
    ``friction_slip_exponent`` in ``observer.yaml``: 1 keeps the cornering stiffness as μ changes,
    i.e. ``F(α; μ) = (μ/μ_ref)·F(α·μ_ref/μ)``); then the slip terms of the axles' slip ratios
    ``k0…k4`` that :func:`axle_force` reads. The eq. 5.89 derating (fitted on a high-friction
    surface) is taken at the slip ratio scaled the same way: on low friction the same slip ratio
    uses more of the grip, so it leaves less for cornering. A sliding wheel's force comes from the
    similarity method at the true slip ratio (the friction is in the curve)."""
    a0, s0, d0, w0 = _axle_slip_terms(k0, slip_scale)
    a1, s1, d1, w1 = _axle_slip_terms(k1, slip_scale)
    a2, s2, d2, w2 = _axle_slip_terms(k2, slip_scale)
    a3, s3, d3, w3 = _axle_slip_terms(k3, slip_scale)
    a4, s4, d4, w4 = _axle_slip_terms(k4, slip_scale)
    b = base
    m = slip_scale
    f = ratio
    return (b[0] * f, b[1] * m, b[2] * m, b[3], b[4], b[5] * f, b[6] * m, b[7] * m, b[8], b[9],
            b[10] * f, b[11] * m, b[12] * m, b[13], b[14], b[15] * f, b[16] * m, b[17] * m, b[18], b[19],
            b[20] * f, b[21] * m, b[22] * m, b[23], b[24], b[25] * f, b[26] * m, b[27] * m, b[28], b[29],
            b[30] * f, b[31] * m, b[32] * m, b[33], b[34], b[35] * f, b[36] * m, b[37] * m, b[38], b[39],
            b[40] * f, b[41] * m, b[42] * m, b[43], b[44], b[45] * f, b[46] * m, b[47] * m, b[48], b[49],
            a0, a1, a2, a3, a4, s0, s1, s2, s3, s4, d0, d1, d2, d3, d4, w0, w1, w2, w3, w4)


@njit
def _group(G: tuple, k: int) -> tuple:
    """Tire group ``k``'s pure-slip coefficients ``(A, B, B(1−E), C, E)`` in ``G``."""
    return G[5 * k], G[5 * k + 1], G[5 * k + 2], G[5 * k + 3], G[5 * k + 4]


@njit
def _group_force_slope(G: tuple, k: int, x: float) -> tuple:
    """Pure-slip force of tire group ``k`` at slip angle ``x`` (rad), SAE sign, and its slope."""
    A, B, D, C, E = _group(G, k)
    ba = B * x
    z = D * x + E * math.atan(ba)
    phi = C * math.atan(z)
    return (A * math.sin(phi), A * C * math.cos(phi) * (D + E * B / (1.0 + ba * ba)) / (1.0 + z * z))


@njit
def axle_force(G: tuple, i: int, al: float) -> tuple:
    """Lateral force of axle ``i`` (N, ISO) at slip angle ``al`` and its slope ∂F/∂α.

    Rolling: the pure curve times eq. 5.89's derating. Sliding (similarity method, as the plant's
    tires and :func:`jackknife_ros.vehicle.tire._lateral_lb`): the pure curve at the slip angle
    ``θ = atan2(ρ, 1 + κ)``, ``ρ = |(κ, α)|``, times its share ``α/ρ`` — a locked wheel slides
    with the curve's 90° force along its sliding velocity. Blended by the sliding share, which is
    zero below |κ| = ``SLIDING_SLIP_START``; above it ρ ≥ that slip, so nothing divides by zero.
    """
    w = G[65 + i]
    F = 0.0
    dF = 0.0
    if w < 1.0:        # a locked wheel (the whole stop with an ABS failed) has no rolling share
        fa, da = _group_force_slope(G, 2 * i, al)
        fb, db = _group_force_slope(G, 2 * i + 1, al)
        r = (1.0 - w) * G[60 + i]
        F = r * (fa + fb)
        dF = r * (da + db)
    if w > 0.0:
        kap = G[50 + i]
        s = G[55 + i]
        rho2 = kap * kap + al * al
        rho = math.sqrt(rho2)
        c = al / rho
        th = math.atan2(rho, s)
        fa, da = _group_force_slope(G, 2 * i, th)
        fb, db = _group_force_slope(G, 2 * i + 1, th)
        f = fa + fb
        F += w * f * c
        dF += w * ((da + db) * s * c * c / (s * s + rho2) + f * kap * kap / (rho2 * rho))
    return -F, -dF


@njit
def _group_force(G: tuple, k: int, x: float) -> float:
    # The force of _group_force_slope without its slope, on purpose: the integrator evaluates the
    # forces four times per sub-step and never needs the cosine and the derivative.
    A, B, D, C, E = _group(G, k)
    return A * math.sin(C * math.atan(D * x + E * math.atan(B * x)))


@njit
def _axle_force_only(G: tuple, i: int, al: float) -> float:
    """:func:`axle_force` without the slope (the integrator's hot path)."""
    w = G[65 + i]
    F = 0.0
    if w < 1.0:
        F = (1.0 - w) * G[60 + i] * (_group_force(G, 2 * i, al) + _group_force(G, 2 * i + 1, al))
    if w > 0.0:
        kap = G[50 + i]
        rho = math.sqrt(kap * kap + al * al)
        th = math.atan2(rho, G[55 + i])
        F += w * (_group_force(G, 2 * i, th) + _group_force(G, 2 * i + 1, th)) * al / rho
    return -F

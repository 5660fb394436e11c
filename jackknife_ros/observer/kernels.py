"""Numeric core of the hitch-angle EKF (:mod:`jackknife_ros.observer.ekf`): model, Jacobian, covariance
propagation, scalar Joseph updates and the warning's forward prediction, as flat scalar functions.

Every function here takes and returns floats and tuples of floats only, in the subset of Python
that numba compiles. :func:`jackknife_ros.common.jit.njit` compiles them when numba is installed (and not
disabled with ``JACKKNIFE_NO_NUMBA=1``); otherwise the very same functions run as plain Python,
which for a 4-state filter is also the fastest interpreted form (tuples, no numpy calls). Both
paths give the same results: fastmath stays off, and the transcendental functions are the C
library's in both. ``test_ekf_core.py`` checks that on a recorded run.

Layouts (all flat tuples):

* state ``x = (v, r, q, γ)``; covariance ``P`` = upper triangle ``(p00 p01 p02 p03 p11 p12 p13 p22
  p23 p33)``;
* tire coefficients ``G`` (70): ``(A, B, B(1−E), C, E) × 10`` in the order axle 1 L, axle 1 R, …,
  axle 5 R, then per axle (5 each) the slip ratio κ, ``1 + κ`` (1 driving), eq. 5.89's derating and
  the sliding share (:func:`compose_coefficients`, :func:`axle_force`);
* ``geom = (a, l2, l3, h + f1, h + f2, f1, f2)`` (m); ``Pm`` the 3×5 force-to-acceleration matrix,
  row-major (15); ``w`` the centripetal column (3);
* Jacobian rows 0–2 flat (12); row 3 is ``[0, 0, 1, 0]``.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from jackknife_ros.common.jit import HAVE_NUMBA, njit
from jackknife_ros.observer.tire_kernels import _axle_force_only, axle_force, compose_coefficients


#: Container for the constant vectors passed to the kernels: numba unboxes a float array much
#: faster than a tuple, plain Python indexes a tuple faster than an array.
def as_kernel_vector(values) -> Any:
    """``values`` as the kernels' preferred constant container (array with numba, else tuple)."""
    t = tuple(float(v) for v in values)
    return np.array(t, dtype=np.float64) if HAVE_NUMBA else t


_atan = math.atan
_sin = math.sin
_cos = math.cos
_exp = math.exp
_isfinite = math.isfinite


@njit
def model_forces(v: float, r: float, q: float, g: float, delta: float, u: float, G: tuple,
                 geom: tuple) -> tuple:
    """Axle lateral forces (5, N, ISO) at the linearised slip angles."""
    a, l2, l3, H4, H5, f1, f2 = geom
    iu = 1.0 / u
    return (_axle_force_only(G, 0, delta - (v + a * r) * iu),
            _axle_force_only(G, 1, (l2 * r - v) * iu),
            _axle_force_only(G, 2, (l3 * r - v) * iu),
            _axle_force_only(G, 3, g - (v - H4 * r - f1 * q) * iu),
            _axle_force_only(G, 4, g - (v - H5 * r - f2 * q) * iu))


@njit
def model_f(v: float, r: float, q: float, g: float, delta: float, u: float, G: tuple, geom: tuple,
            Pm: tuple, w: tuple) -> tuple:
    """``ẋ`` (4)."""
    F0, F1, F2, F3, F4 = model_forces(v, r, q, g, delta, u, G, geom)
    ur = u * r
    return (Pm[0] * F0 + Pm[1] * F1 + Pm[2] * F2 + Pm[3] * F3 + Pm[4] * F4 - w[0] * ur,
            Pm[5] * F0 + Pm[6] * F1 + Pm[7] * F2 + Pm[8] * F3 + Pm[9] * F4 - w[1] * ur,
            Pm[10] * F0 + Pm[11] * F1 + Pm[12] * F2 + Pm[13] * F3 + Pm[14] * F4 - w[2] * ur,
            q)


@njit
def model_rk4(v: float, r: float, q: float, g: float, delta: float, u: float, G: tuple, geom: tuple,
              Pm: tuple, w: tuple, h: float) -> tuple:
    """One classical RK4 step of length ``h`` (s) with inputs held."""
    k1 = model_f(v, r, q, g, delta, u, G, geom, Pm, w)
    hh = 0.5 * h
    k2 = model_f(v + hh * k1[0], r + hh * k1[1], q + hh * k1[2], g + hh * k1[3], delta, u, G, geom, Pm, w)
    k3 = model_f(v + hh * k2[0], r + hh * k2[1], q + hh * k2[2], g + hh * k2[3], delta, u, G, geom, Pm, w)
    k4 = model_f(v + h * k3[0], r + h * k3[1], q + h * k3[2], g + h * k3[3], delta, u, G, geom, Pm, w)
    h6 = h / 6.0
    return (v + h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
            r + h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
            q + h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]),
            g + h6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]))


@njit
def model_f_jac(v: float, r: float, q: float, g: float, delta: float, u: float, G: tuple, geom: tuple,
                Pm: tuple, w: tuple) -> tuple:
    """``(ẋ[0:3], J[0:3] flat (12), F (5), dF/dα (5))`` at one state."""
    a, l2, l3, H4, H5, f1, f2 = geom
    iu = 1.0 / u
    al0 = delta - (v + a * r) * iu
    al1 = (l2 * r - v) * iu
    al2 = (l3 * r - v) * iu
    al3 = g - (v - H4 * r - f1 * q) * iu
    al4 = g - (v - H5 * r - f2 * q) * iu
    F0, d0 = axle_force(G, 0, al0)
    F1, d1 = axle_force(G, 1, al1)
    F2, d2 = axle_force(G, 2, al2)
    F3, d3 = axle_force(G, 3, al3)
    F4, d4 = axle_force(G, 4, al4)
    ur = u * r
    # Row k of J: ∂ẋ_k/∂(v, r, q, γ) through the five slip angles. The three rows are written out
    # on purpose (alike in shape, rows of Pm apart): numba keeps them in registers, a loop over
    # rows would build arrays on every call.
    p0, p1, p2, p3, p4 = Pm[0], Pm[1], Pm[2], Pm[3], Pm[4]
    xd0 = p0 * F0 + p1 * F1 + p2 * F2 + p3 * F3 + p4 * F4 - w[0] * ur
    g0, g1, g2, g3, g4 = p0 * d0, p1 * d1, p2 * d2, p3 * d3, p4 * d4
    j00 = -(g0 + g1 + g2 + g3 + g4) * iu
    j01 = (-a * g0 + l2 * g1 + l3 * g2 + H4 * g3 + H5 * g4) * iu - w[0] * u
    j02 = (f1 * g3 + f2 * g4) * iu
    j03 = g3 + g4
    p0, p1, p2, p3, p4 = Pm[5], Pm[6], Pm[7], Pm[8], Pm[9]
    xd1 = p0 * F0 + p1 * F1 + p2 * F2 + p3 * F3 + p4 * F4 - w[1] * ur
    g0, g1, g2, g3, g4 = p0 * d0, p1 * d1, p2 * d2, p3 * d3, p4 * d4
    j10 = -(g0 + g1 + g2 + g3 + g4) * iu
    j11 = (-a * g0 + l2 * g1 + l3 * g2 + H4 * g3 + H5 * g4) * iu - w[1] * u
    j12 = (f1 * g3 + f2 * g4) * iu
    j13 = g3 + g4
    p0, p1, p2, p3, p4 = Pm[10], Pm[11], Pm[12], Pm[13], Pm[14]
    xd2 = p0 * F0 + p1 * F1 + p2 * F2 + p3 * F3 + p4 * F4 - w[2] * ur
    g0, g1, g2, g3, g4 = p0 * d0, p1 * d1, p2 * d2, p3 * d3, p4 * d4
    j20 = -(g0 + g1 + g2 + g3 + g4) * iu
    j21 = (-a * g0 + l2 * g1 + l3 * g2 + H4 * g3 + H5 * g4) * iu - w[2] * u
    j22 = (f1 * g3 + f2 * g4) * iu
    j23 = g3 + g4
    return ((xd0, xd1, xd2), (j00, j01, j02, j03, j10, j11, j12, j13, j20, j21, j22, j23),
            (F0, F1, F2, F3, F4), (d0, d1, d2, d3, d4))


@njit
def propagate(P: tuple, J: tuple, h: float, qc: tuple) -> tuple:
    """``Φ P Φᵀ + Q_c h`` with ``Φ = I + A + A²/2``, ``A = J h``; rows 0–2 of ``J`` given (12),
    row 3 is ``[0, 0, 1, 0]``."""
    a00 = J[0] * h
    a01 = J[1] * h
    a02 = J[2] * h
    a03 = J[3] * h
    a10 = J[4] * h
    a11 = J[5] * h
    a12 = J[6] * h
    a13 = J[7] * h
    a20 = J[8] * h
    a21 = J[9] * h
    a22 = J[10] * h
    a23 = J[11] * h
    # A² (row 3 of A is [0, 0, h, 0]).
    s00 = a00 * a00 + a01 * a10 + a02 * a20
    s01 = a00 * a01 + a01 * a11 + a02 * a21
    s02 = a00 * a02 + a01 * a12 + a02 * a22 + a03 * h
    s03 = a00 * a03 + a01 * a13 + a02 * a23
    s10 = a10 * a00 + a11 * a10 + a12 * a20
    s11 = a10 * a01 + a11 * a11 + a12 * a21
    s12 = a10 * a02 + a11 * a12 + a12 * a22 + a13 * h
    s13 = a10 * a03 + a11 * a13 + a12 * a23
    s20 = a20 * a00 + a21 * a10 + a22 * a20
    s21 = a20 * a01 + a21 * a11 + a22 * a21
    s22 = a20 * a02 + a21 * a12 + a22 * a22 + a23 * h
    s23 = a20 * a03 + a21 * a13 + a22 * a23
    f00, f01, f02, f03 = 1.0 + a00 + 0.5 * s00, a01 + 0.5 * s01, a02 + 0.5 * s02, a03 + 0.5 * s03
    f10, f11, f12, f13 = a10 + 0.5 * s10, 1.0 + a11 + 0.5 * s11, a12 + 0.5 * s12, a13 + 0.5 * s13
    f20, f21, f22, f23 = a20 + 0.5 * s20, a21 + 0.5 * s21, 1.0 + a22 + 0.5 * s22, a23 + 0.5 * s23
    hh = 0.5 * h
    f30, f31, f32, f33 = hh * a20, hh * a21, h + hh * a22, 1.0 + hh * a23
    p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = P
    # M = Φ P
    m00 = f00 * p00 + f01 * p01 + f02 * p02 + f03 * p03
    m01 = f00 * p01 + f01 * p11 + f02 * p12 + f03 * p13
    m02 = f00 * p02 + f01 * p12 + f02 * p22 + f03 * p23
    m03 = f00 * p03 + f01 * p13 + f02 * p23 + f03 * p33
    m10 = f10 * p00 + f11 * p01 + f12 * p02 + f13 * p03
    m11 = f10 * p01 + f11 * p11 + f12 * p12 + f13 * p13
    m12 = f10 * p02 + f11 * p12 + f12 * p22 + f13 * p23
    m13 = f10 * p03 + f11 * p13 + f12 * p23 + f13 * p33
    m20 = f20 * p00 + f21 * p01 + f22 * p02 + f23 * p03
    m21 = f20 * p01 + f21 * p11 + f22 * p12 + f23 * p13
    m22 = f20 * p02 + f21 * p12 + f22 * p22 + f23 * p23
    m23 = f20 * p03 + f21 * p13 + f22 * p23 + f23 * p33
    m30 = f30 * p00 + f31 * p01 + f32 * p02 + f33 * p03
    m31 = f30 * p01 + f31 * p11 + f32 * p12 + f33 * p13
    m32 = f30 * p02 + f31 * p12 + f32 * p22 + f33 * p23
    m33 = f30 * p03 + f31 * p13 + f32 * p23 + f33 * p33
    q0, q1, q2, q3 = qc
    return (m00 * f00 + m01 * f01 + m02 * f02 + m03 * f03 + q0 * h,
            m00 * f10 + m01 * f11 + m02 * f12 + m03 * f13,
            m00 * f20 + m01 * f21 + m02 * f22 + m03 * f23,
            m00 * f30 + m01 * f31 + m02 * f32 + m03 * f33,
            m10 * f10 + m11 * f11 + m12 * f12 + m13 * f13 + q1 * h,
            m10 * f20 + m11 * f21 + m12 * f22 + m13 * f23,
            m10 * f30 + m11 * f31 + m12 * f32 + m13 * f33,
            m20 * f20 + m21 * f21 + m22 * f22 + m23 * f23 + q2 * h,
            m20 * f30 + m21 * f31 + m22 * f32 + m23 * f33,
            m30 * f30 + m31 * f31 + m32 * f32 + m33 * f33 + q3 * h)


@njit
def ekf_predict(x: tuple, P: tuple, dt: float, max_step: float, delta: float, u: float, G: tuple,
                geom: tuple, Pm: tuple, w: tuple, qc: tuple) -> tuple:
    """Propagate ``(x, P)`` over ``dt`` (RK4 sub-steps no longer than ``max_step``, second-order
    transition for P); ``dt`` not finite or ≤ 0: no propagation.

    Returns ``(x, P, xd, J, F, dF)`` with ``xd``, ``J`` (rows 0–2), ``F`` and ``dF`` of the model at
    the predicted state.
    """
    v, r, q, g = x
    n = 0
    h = 0.0
    if math.isfinite(dt) and dt > 0.0:
        n = max(1, int(math.ceil(dt / max_step - 1e-9)))
        h = dt / n
    for _ in range(n - 1):
        v, r, q, g = model_rk4(v, r, q, g, delta, u, G, geom, Pm, w, h)
        xd, J, F, dF = model_f_jac(v, r, q, g, delta, u, G, geom, Pm, w)
        P = propagate(P, J, h, qc)
    if n > 0:
        v, r, q, g = model_rk4(v, r, q, g, delta, u, G, geom, Pm, w, h)
    xd, J, F, dF = model_f_jac(v, r, q, g, delta, u, G, geom, Pm, w)
    if n > 0:
        P = propagate(P, J, h, qc)
    return (v, r, q, g), P, xd, J, F, dF


@njit
def scalar_update(x: tuple, P: tuple, H: tuple, innovation: float, R: float, gate: float) -> tuple:
    """One scalar measurement, Joseph form ``(I − k hᵀ) P (I − k hᵀ)ᵀ + k R kᵀ``.

    Returns ``(x, P, nis, accepted)``; a measurement whose NIS exceeds ``gate`` (or with a non-finite
    innovation, NIS nan) leaves x and P as they were.
    """
    p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = P
    h0, h1, h2, h3 = H
    b0 = p00 * h0 + p01 * h1 + p02 * h2 + p03 * h3
    b1 = p01 * h0 + p11 * h1 + p12 * h2 + p13 * h3
    b2 = p02 * h0 + p12 * h1 + p22 * h2 + p23 * h3
    b3 = p03 * h0 + p13 * h1 + p23 * h2 + p33 * h3
    S = h0 * b0 + h1 * b1 + h2 * b2 + h3 * b3 + R
    if not (S > 0.0 and math.isfinite(innovation)):
        return x, P, math.nan, False
    nis = innovation * innovation / S
    if nis > gate:
        return x, P, nis, False
    k0, k1, k2, k3 = b0 / S, b1 / S, b2 / S, b3 / S
    # T = (I − k hᵀ) P = P − k bᵀ (full 4×4), c = T h, P' = T − c kᵀ + R k kᵀ.
    t00, t01, t02, t03 = p00 - k0 * b0, p01 - k0 * b1, p02 - k0 * b2, p03 - k0 * b3
    t10, t11, t12, t13 = p01 - k1 * b0, p11 - k1 * b1, p12 - k1 * b2, p13 - k1 * b3
    t20, t21, t22, t23 = p02 - k2 * b0, p12 - k2 * b1, p22 - k2 * b2, p23 - k2 * b3
    t30, t31, t32, t33 = p03 - k3 * b0, p13 - k3 * b1, p23 - k3 * b2, p33 - k3 * b3
    c0 = t00 * h0 + t01 * h1 + t02 * h2 + t03 * h3
    c1 = t10 * h0 + t11 * h1 + t12 * h2 + t13 * h3
    c2 = t20 * h0 + t21 * h1 + t22 * h2 + t23 * h3
    c3 = t30 * h0 + t31 * h1 + t32 * h2 + t33 * h3
    Rk0, Rk1, Rk2, Rk3 = R * k0, R * k1, R * k2, R * k3
    # Symmetrise: average the (i, j) and (j, i) entries of T − c kᵀ.
    newP = (t00 - c0 * k0 + Rk0 * k0,
            0.5 * (t01 - c0 * k1 + t10 - c1 * k0) + Rk0 * k1,
            0.5 * (t02 - c0 * k2 + t20 - c2 * k0) + Rk0 * k2,
            0.5 * (t03 - c0 * k3 + t30 - c3 * k0) + Rk0 * k3,
            t11 - c1 * k1 + Rk1 * k1,
            0.5 * (t12 - c1 * k2 + t21 - c2 * k1) + Rk1 * k2,
            0.5 * (t13 - c1 * k3 + t31 - c3 * k1) + Rk1 * k3,
            t22 - c2 * k2 + Rk2 * k2,
            0.5 * (t23 - c2 * k3 + t32 - c3 * k2) + Rk2 * k3,
            t33 - c3 * k3 + Rk3 * k3)
    x0, x1, x2, x3 = x
    return (x0 + k0 * innovation, x1 + k1 * innovation, x2 + k2 * innovation, x3 + k3 * innovation), newP, nis, True


@njit
def ekf_update(x: tuple, P: tuple, xd: tuple, J: tuple, u: float, use_r: bool, z_r: float, R_r: float,
               use_ay: bool, z_ay: float, R_ay: float, gate: float, use_q: bool, z_q: float,
               R_q: float) -> tuple:
    """Yaw rate, then ``Ay = v̇ + u r`` (first order about the prediction ``x``), then the hitch rate
    ``q`` (from the wheel speeds), each gated.

    Returns ``(x, P, nis_r, ok_r, nis_ay, ok_ay, nis_q, ok_q)`` (nis nan for a measurement not
    used).
    """
    x0 = x
    nis_r = math.nan
    ok_r = False
    nis_ay = math.nan
    ok_ay = False
    if use_r:
        x, P, nis_r, ok_r = scalar_update(x, P, (0.0, 1.0, 0.0, 0.0), z_r - x0[1], R_r, gate)
    if use_ay:
        H0, H1, H2, H3 = J[0], J[1] + u, J[2], J[3]
        pred = (xd[0] + u * x0[1] + H0 * (x[0] - x0[0]) + H1 * (x[1] - x0[1]) + H2 * (x[2] - x0[2])
                + H3 * (x[3] - x0[3]))
        x, P, nis_ay, ok_ay = scalar_update(x, P, (H0, H1, H2, H3), z_ay - pred, R_ay, gate)
    nis_q = math.nan
    ok_q = False
    if use_q:
        x, P, nis_q, ok_q = scalar_update(x, P, (0.0, 0.0, 1.0, 0.0), z_q - x[2], R_q, gate)
    return x, P, nis_r, ok_r, nis_ay, ok_ay, nis_q, ok_q


@njit
def ldl_positive(P: tuple) -> bool:
    """True if the symmetric P is positive definite (LDLᵀ pivots all positive and finite)."""
    p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = P
    d0 = p00
    if not d0 > 0.0:
        return False
    l10, l20, l30 = p01 / d0, p02 / d0, p03 / d0
    d1 = p11 - l10 * p01
    if not d1 > 1e-15 * p11:
        return False
    e21 = p12 - l20 * p01
    e31 = p13 - l30 * p01
    l21, l31 = e21 / d1, e31 / d1
    d2 = p22 - l20 * p02 - l21 * e21
    if not d2 > 1e-15 * p22:
        return False
    e32 = p23 - l30 * p02 - l31 * e21
    l32 = e32 / d2
    d3 = p33 - l30 * p03 - l31 * e31 - l32 * e32
    return d3 > 1e-15 * p33 and math.isfinite(d3)


@njit
def posterior_outputs(x: tuple, x0: tuple, xd: tuple, J: tuple, F: tuple, dF: tuple, u: float,
                      geom: tuple) -> tuple:
    """Hitch acceleration (rad/s²) and axle forces (5, N) at the posterior ``x``, first order about
    the prediction ``x0``."""
    a, l2, l3, H4, H5, f1, f2 = geom
    dx0, dx1, dx2, dx3 = x[0] - x0[0], x[1] - x0[1], x[2] - x0[2], x[3] - x0[3]
    hitch_accel = xd[2] + J[8] * dx0 + J[9] * dx1 + J[10] * dx2 + J[11] * dx3
    iu = 1.0 / u
    return hitch_accel, (F[0] + dF[0] * (-(dx0 + a * dx1) * iu),
                         F[1] + dF[1] * ((l2 * dx1 - dx0) * iu),
                         F[2] + dF[2] * ((l3 * dx1 - dx0) * iu),
                         F[3] + dF[3] * (dx3 - (dx0 - H4 * dx1 - f1 * dx2) * iu),
                         F[4] + dF[4] * (dx3 - (dx0 - H5 * dx1 - f2 * dx2) * iu))


#: Layout of the constants vector ``consts`` of :func:`ekf_step` and :func:`predict_time_to_limit`:
#: geom (7), Pm (15), w (3), qc (4), max_step, R_yaw_rate, R_lateral_accel, gate, R_hitch_rate.
N_CONSTS = 34


def pack_constants(geom: tuple, Pm: tuple, w: tuple, qc: tuple, max_step: float, R_r: float, R_ay: float,
                   gate: float, R_q: float) -> tuple:
    """The flat constants tuple (see :data:`N_CONSTS`)."""
    out = tuple(float(v) for v in (*geom, *Pm, *w, *qc, max_step, R_r, R_ay, gate, R_q))
    assert len(out) == N_CONSTS
    return out


@njit
def _unpack_constants(c) -> tuple:
    geom = (c[0], c[1], c[2], c[3], c[4], c[5], c[6])
    Pm = (c[7], c[8], c[9], c[10], c[11], c[12], c[13], c[14], c[15], c[16], c[17], c[18], c[19], c[20], c[21])
    w = (c[22], c[23], c[24])
    qc = (c[25], c[26], c[27], c[28])
    return geom, Pm, w, qc, c[29], c[30], c[31], c[32]


#: Index of R_hitch_rate in ``consts`` (only :func:`ekf_step` uses it).
_R_Q = 33


@njit
def _base_tuple(b) -> tuple:
    return (b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7], b[8], b[9],
            b[10], b[11], b[12], b[13], b[14], b[15], b[16], b[17], b[18], b[19],
            b[20], b[21], b[22], b[23], b[24], b[25], b[26], b[27], b[28], b[29],
            b[30], b[31], b[32], b[33], b[34], b[35], b[36], b[37], b[38], b[39],
            b[40], b[41], b[42], b[43], b[44], b[45], b[46], b[47], b[48], b[49])


@njit
def ekf_step(x: tuple, P: tuple, base, k0: float, k1: float, k2: float, k3: float, k4: float,
             ratio: float, slip_scale: float, dt: float, delta: float, u: float, consts, use_r: bool,
             z_r: float, use_ay: bool, z_ay: float, use_q: bool, z_q: float) -> tuple:
    """One EKF step fused: tire coefficients from the load-dependent ``base`` (50) and the slips
    ``k0…k4``, :func:`ekf_predict`, :func:`ekf_update`, the LDLᵀ check and
    :func:`posterior_outputs`.

    ``base`` and ``consts`` may be tuples or float arrays (numba unboxes arrays faster). Returns
    ``(x, P, nis_r, ok_r, nis_ay, ok_ay, nis_q, ok_q, positive_definite, hitch_accel, forces)``.
    """
    geom, Pm, w, qc, max_step, R_r, R_ay, gate = _unpack_constants(consts)
    G = compose_coefficients(_base_tuple(base), k0, k1, k2, k3, k4, ratio, slip_scale)
    x0, P, xd, J, F, dF = ekf_predict(x, P, dt, max_step, delta, u, G, geom, Pm, w, qc)
    x, P, nis_r, ok_r, nis_ay, ok_ay, nis_q, ok_q = ekf_update(x0, P, xd, J, u, use_r, z_r, R_r, use_ay, z_ay,
                                                               R_ay, gate, use_q, z_q, consts[_R_Q])
    pd = ldl_positive(P)
    hitch_accel, forces = posterior_outputs(x, x0, xd, J, F, dF, u, geom)
    return x, P, nis_r, ok_r, nis_ay, ok_ay, nis_q, ok_q, pd, hitch_accel, forces


@njit
def predict_time_to_limit(x: tuple, base, kap: tuple, ratio: float, slip_scale: float, consts,
                          delta: float, u: float,
                          ax: float, gl: float, ql: float, h: float, horizon: float, umin: float,
                          q_slow: float, use_trend: bool, krate: tuple, t_trend: float,
                          kmin: float, inflection: float) -> float:
    """Time (s) until the model, integrated forward from ``x`` in steps ``h`` with steer held and the
    speed following ``ax`` (not below ``umin``), leaves the box ``|γ| ≤ gl``, ``|q| ≤ ql``; ``inf``
    if not within ``horizon`` or once the predicted hitch rate has settled below ``q_slow``.

    Tire coefficients from ``base`` (50) and the slips ``kap`` (5). With ``use_trend`` the slips
    falling faster than ``kmin`` (1/s, rate ``krate``) are extrapolated along their trend for the
    first ``t_trend`` s (clipped at −1, lock) and the coefficients re-composed every step; the
    settling test waits until that stretch is over.

    With ``inflection`` > 0 the prediction also ends (``inf``) once the predicted ``|q|`` has fallen
    below ``inflection`` × its predicted peak: the trajectory has inflected, it approaches a steady
    state instead of diverging (the held steer may put that steady state outside the box; a driver
    who follows the road does not hold it). For the same reason a crossing of the angle limit
    counts only while ``|q|`` still grows there (the rate limit always counts).
    """
    geom, Pm, w, qc, max_step, R_r, R_ay, gate = _unpack_constants(consts)
    b = _base_tuple(base)
    G = compose_coefficients(b, kap[0], kap[1], kap[2], kap[3], kap[4], ratio, slip_scale)
    v, r, q, g = x
    if abs(g) > gl or abs(q) > ql:
        return 0.0
    t = 0.0
    t_settle = t_trend if use_trend else 0.0
    q_peak = abs(q)
    while t < horizon - 1e-9:
        q_old = q
        if use_trend and t < t_settle + 1e-9:
            tau = t + 0.5 * h
            k0 = kap[0] + krate[0] * tau if krate[0] < -kmin else kap[0]
            k1 = kap[1] + krate[1] * tau if krate[1] < -kmin else kap[1]
            k2 = kap[2] + krate[2] * tau if krate[2] < -kmin else kap[2]
            k3 = kap[3] + krate[3] * tau if krate[3] < -kmin else kap[3]
            k4 = kap[4] + krate[4] * tau if krate[4] < -kmin else kap[4]
            G = compose_coefficients(b, max(k0, -1.0), max(k1, -1.0), max(k2, -1.0), max(k3, -1.0),
                                     max(k4, -1.0), ratio, slip_scale)
        v, r, q, g = model_rk4(v, r, q, g, delta, u, G, geom, Pm, w, h)
        t += h
        if not (math.isfinite(g) and math.isfinite(q)):
            return math.inf
        # Settling: the hitch rate has decayed below the divergence threshold and is still
        # decaying, so the predicted trajectory has stopped moving out (a stable response to the
        # steering). Not while the slips are still being extrapolated (a locking axle can turn it
        # round).
        if t >= t_settle and abs(q) < q_slow and q * (q - q_old) < 0.0:
            return math.inf
        if abs(q) > ql or (abs(g) > gl and q * (q - q_old) > 0.0):
            return t
        if abs(g) > gl:
            return math.inf
        aq = abs(q)
        if aq > q_peak:
            q_peak = aq
        elif t >= t_settle and aq < inflection * q_peak:
            return math.inf
        u = max(umin, u + ax * h)
    return math.inf


@njit
def _ramped(k: float, target: float, t_lock: float, tau: float, ramp: float) -> float:
    """An axle slip ``k`` on its way to ``target`` over ``ramp`` s from ``t_lock`` (never rising)."""
    if not (math.isfinite(t_lock) and tau > t_lock):
        return k
    f = (tau - t_lock) / ramp
    if f > 1.0:
        f = 1.0
    kt = k + f * (target - k)
    return kt if kt < k else k


@njit
def predict_brake_risk(x: tuple, base, kap: tuple, kap_target: tuple, t_lock: tuple, ramp: tuple,
                       ratio: float, slip_scale: float, consts, delta: float, u: float, ax: float, gl: float,
                       ql: float, h: float, horizon: float, umin: float) -> float:
    """Time (s) until the model leaves the box ``|γ| ≤ gl``, ``|q| ≤ ql`` when each axle's slip goes
    from ``kap[i]`` to ``kap_target[i]`` (−1: locked; an ABS's working slip) over ``ramp[i]`` s
    from ``t_lock[i]`` s on (``inf``: it does not); ``inf`` if not within ``horizon``.

    The brakes' verdict before they act: which axle the demand locks (its brake torque beyond what
    the tire can carry), when (the pneumatic lag), and what the rig does then, steer held and the
    speed following ``ax`` (not below ``umin``). Past the last lock the trajectory may settle: once
    the predicted hitch rate decays below a twentieth of the rate limit the prediction ends (``inf``).
    """
    geom, Pm, w, qc, max_step, R_r, R_ay, gate = _unpack_constants(consts)
    b = _base_tuple(base)
    v, r, q, g = x
    if abs(g) > gl or abs(q) > ql:
        return 0.0
    t_done = 0.0
    for i in range(5):
        if math.isfinite(t_lock[i]) and t_lock[i] + ramp[i] > t_done:
            t_done = t_lock[i] + ramp[i]
    t = 0.0
    while t < horizon - 1e-9:
        tau = t + 0.5 * h
        G = compose_coefficients(b, _ramped(kap[0], kap_target[0], t_lock[0], tau, ramp[0]),
                                 _ramped(kap[1], kap_target[1], t_lock[1], tau, ramp[1]),
                                 _ramped(kap[2], kap_target[2], t_lock[2], tau, ramp[2]),
                                 _ramped(kap[3], kap_target[3], t_lock[3], tau, ramp[3]),
                                 _ramped(kap[4], kap_target[4], t_lock[4], tau, ramp[4]), ratio, slip_scale)
        q_old = q
        v, r, q, g = model_rk4(v, r, q, g, delta, u, G, geom, Pm, w, h)
        t += h
        if not (math.isfinite(g) and math.isfinite(q)):
            return math.inf
        if abs(g) > gl or abs(q) > ql:
            return t
        if t >= t_done and abs(q) < 0.05 * ql and q * (q - q_old) < 0.0:
            return math.inf
        u = max(umin, u + ax * h)
    return math.inf

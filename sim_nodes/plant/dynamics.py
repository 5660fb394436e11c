"""Equations of motion of the simulated tractor-semitrailer (the "real vehicle").

Richer than the observer's model on purpose, so the observer is tested against physics it does not
know:

* **Planar multibody with the kingpin constraint**, no small-angle approximation. Generalised speeds
  are the tractor's body-frame velocity (u, v), its yaw rate r and the hitch rate q; the mass matrix
  depends on the hitch angle γ. Derived with Kane's method (partial velocities of the tractor CG,
  the trailer CG and every tire contact point); valid through a full jackknife.
* **Ten hubs with spin dynamics** (steer singles, dual hubs elsewhere), driven by brake and drive
  torque and the longitudinal tire force, with static brake friction at standstill (a locked wheel
  stays locked while the brake torque exceeds the tire's spin-up torque).
* **Tire transients**: first-order relaxation of longitudinal and lateral slip (relaxation lengths
  σκ, σα), which also keeps the stiff wheel/tire loop integrable at 1 ms down to walking speed.
* **Combined slip by the similarity method** (Pacejka, *Tyre and Vehicle Dynamics*, §4.3.2): the
  theoretical slips σx = κ/(1+κ), σy = tan α/(1+κ) form a vector of magnitude σ; each pure-slip curve
  is evaluated at the slip whose theoretical slip is σ, and the force components are its share
  σx/σ, σy/σ. Longitudinal and lateral force thus share the available friction, a locked wheel
  slides with a force opposing its sliding velocity, and pure slip gives back the pure curves.
* Lateral pure-slip curve: the Pottinger Magic-Formula fit of spec §2 at each hub's own vertical
  load; longitudinal: :func:`longitudinal_mu` (peak near 17 % slip, falling towards sliding).
* Quasi-static load transfer (pitch and roll, spec §1.3) from the previous step's accelerations
  and kingpin force, through :func:`jackknife_ros.vehicle.load_transfer.hub_loads_kernel`.

State layout (float array of length :data:`N_STATE`):
``X, Y, ψ1, γ`` (tractor CG position in the road frame, tractor yaw, hitch angle),
``u, v, r, q``, ``ω[10]`` hub spin (rad/s), ``κ'[10]`` transient longitudinal slip,
``α'[10]`` transient lateral slip (tan of the slip angle). Hub order L1 R1 L2 R2 … L5 R5.

Everything here is scalar numpy code that :mod:`jackknife_ros.common.jit` compiles with numba when
it can.
"""
from __future__ import annotations

import math

import numpy as np

from jackknife_ros.common.jit import njit
from jackknife_ros.vehicle.load_transfer import hub_loads_kernel as _hub_loads_py
from jackknife_ros.vehicle.load_transfer import load_geometry
from jackknife_ros.vehicle.params import VehicleParams
from jackknife_ros.vehicle.tire import (
    AXLE_TIRE_COEFFS,
    FIT_LOAD_MAX_LB,
    FIT_LOAD_MIN_LB,
    LB_PER_N,
    MU_REF,
    N_PER_LB,
)

N_HUBS = 10
# State indices.
IX, IY, IPSI, IGAM, IU, IV, IR, IQ = range(8)
IOMEGA = 8
IKAPPA = IOMEGA + N_HUBS
IALPHA = IKAPPA + N_HUBS
N_STATE = IALPHA + N_HUBS

# Parameter array indices (see :func:`pack_parameters`).
P_M1, P_M2, P_J1, P_J2, P_H, P_D, P_R, P_SIGK, P_SIGA, P_FRR, P_AERO, P_MUREF = range(12)
P_LX_B, P_LX_C, P_LX_E = 12, 13, 14    # longitudinal curve shape
P_MUSLIP = 15     # friction-similarity exponent of the lateral curve (see pack_parameters)
P_HUBX = 16       # 10 × hub x: tractor hubs ahead of the tractor CG; trailer hubs f behind the kingpin
P_HUBY = 26       # 10 × hub y (left positive)
P_HUBJ = 36       # 10 × hub spin inertia
P_NTIRE = 46      # 10 × tires per hub
N_PARAM = 56

# Auxiliary outputs of the derivative (see :func:`derivatives`).
A_AX1, A_AY1, A_AX2, A_AY2, A_KFX, A_KFY = range(6)
A_FX = 6           # 10 × longitudinal tire force, wheel frame, N
A_FY = 16          # 10 × lateral tire force, wheel frame, N
A_KAPPA = 26       # 10 × steady-state longitudinal slip
A_ALPHA = 36       # 10 × slip angle, rad
A_UDOT, A_VDOT, A_RDOT, A_QDOT = 46, 47, 48, 49
N_AUX = 50

# Tire shape array: per hub (A_lb·n, B per deg, C, E).
N_SHAPE = 4


def pack_parameters(p: VehicleParams, *, relaxation_long: float, relaxation_lat: float,
                    rolling_resistance: float, aero_drag_coeff: float, long_B: float, long_C: float,
                    long_E: float, friction_slip_exponent: float = 1.0) -> np.ndarray:
    """Float parameter array for the compiled derivative.

    ``aero_drag_coeff`` is ½ρ·Cd·A (kg/m); ``long_*`` the longitudinal curve (:func:`longitudinal_mu`).
    ``friction_slip_exponent`` p sets how the lateral curve changes with road friction:
    ``Fy(α; μ) = (μ/μ_ref)·F(α·(μ_ref/μ)^p)``. p = 0 is the source's scaling (spec §2, eq. 5.90: the
    whole curve, cornering stiffness included, shrinks with μ, which the observer assumes); p = 1 is
    the Magic Formula's own friction scaling λμ (peak force ∝ μ, cornering stiffness kept, the peak
    moves to smaller slip angles), closer to measured tires on wet and icy roads.
    """
    prm = np.zeros(N_PARAM)
    prm[P_M1], prm[P_M2], prm[P_J1], prm[P_J2] = p.m1, p.m2, p.J1, p.J2
    prm[P_H], prm[P_D] = p.h, p.d
    prm[P_R] = p.tires.rolling_radius
    prm[P_SIGK], prm[P_SIGA] = relaxation_long, relaxation_lat
    prm[P_FRR], prm[P_AERO], prm[P_MUREF] = rolling_resistance, aero_drag_coeff, MU_REF
    prm[P_LX_B], prm[P_LX_C], prm[P_LX_E] = long_B, long_C, long_E
    prm[P_MUSLIP] = friction_slip_exponent
    x_axle = (p.a, -p.l2, -p.l3, p.f1, p.f2)
    half_track = (0.5 * p.tires.track_steer,) + (0.5 * p.tires.track_dual,) * 4
    for i in range(N_HUBS):
        axle, side = divmod(i, 2)
        prm[P_HUBX + i] = x_axle[axle]
        prm[P_HUBY + i] = half_track[axle] if side == 0 else -half_track[axle]
        prm[P_HUBJ + i] = p.tires.hub_inertia_single if axle == 0 else p.tires.hub_inertia_dual
        prm[P_NTIRE + i] = p.tires.tires_per_axle[axle] / 2
    return prm


def tire_fit_table() -> np.ndarray:
    """(10, 4, 6) Pottinger coefficients per hub (steer fit on L1/R1, drive fit elsewhere)."""
    return np.stack([AXLE_TIRE_COEFFS[i // 2] for i in range(N_HUBS)]).astype(float)


@njit
def longitudinal_mu(slip: float, B: float, C: float, E: float) -> float:
    """Normalised longitudinal friction coefficient at |κ| = ``slip`` (0 ≤ slip ≤ 1).

    Magic-Formula shape ``sin(C·atan(B s − E (B s − atan(B s))))``: rises with slope B·C, peaks at 1
    where C·atan(…) = π/2, and falls towards ``sin(C·atan(…))`` at slip 1 (the sliding value).
    """
    bs = B * slip
    return math.sin(C * math.atan(bs - E * (bs - math.atan(bs))))


@njit
def tire_shapes(fits: np.ndarray, load_n: np.ndarray, out: np.ndarray) -> None:
    """Pottinger shape parameters (D·n·scale in lb, B per deg, C, E) per hub at its load."""
    for i in range(load_n.shape[0]):
        ntire = 2.0 if i >= 2 else 1.0
        per_tire_lb = max(load_n[i], 0.0) / ntire * LB_PER_N
        lb = min(max(per_tire_lb, FIT_LOAD_MIN_LB), FIT_LOAD_MAX_LB)
        fz = -lb
        c = fits[i]
        D = c[0, 0] + fz * (c[1, 0] + fz * (c[2, 0] + fz * c[3, 0]))
        St = c[0, 3] + fz * (c[1, 3] + fz * (c[2, 3] + fz * c[3, 3]))
        B = c[0, 4] + fz * (c[1, 4] + fz * (c[2, 4] + fz * c[3, 4]))
        E = c[0, 5] + fz * (c[1, 5] + fz * (c[2, 5] + fz * c[3, 5]))
        out[i, 0] = ntire * D * per_tire_lb / lb
        out[i, 1] = B
        out[i, 2] = St / (B * D)
        out[i, 3] = E


@njit
def _solve4(M: np.ndarray, b: np.ndarray, x: np.ndarray) -> None:
    """Solve the symmetric positive-definite 4×4 system ``M x = b`` by Cholesky (in place safe)."""
    L = np.zeros((4, 4))
    for i in range(4):
        for j in range(i + 1):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    y = np.zeros(4)
    for i in range(4):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(3, -1, -1):
        s = y[i]
        for k in range(i + 1, 4):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@njit
def derivatives(y: np.ndarray, delta: float, brake_torque: np.ndarray, drive_torque: np.ndarray,
                mu: np.ndarray, load_n: np.ndarray, shape: np.ndarray, prm: np.ndarray,
                dy: np.ndarray, aux: np.ndarray) -> None:
    """State derivative ``dy`` and auxiliary outputs ``aux`` (accelerations, forces, slips)."""
    psi, gam = y[IPSI], y[IGAM]
    u, v, r, q = y[IU], y[IV], y[IR], y[IQ]
    m1, m2, J1, J2, h, d = prm[P_M1], prm[P_M2], prm[P_J1], prm[P_J2], prm[P_H], prm[P_D]
    Rw, sig_k, sig_a = prm[P_R], prm[P_SIGK], prm[P_SIGA]
    cg, sg = math.cos(gam), math.sin(gam)
    cd, sd = math.cos(delta), math.sin(delta)
    w2 = r + q
    # Kingpin velocity in the trailer frame.
    vk_x = cg * u + sg * (v - h * r)
    vk_y = -sg * u + cg * (v - h * r)

    Qu = 0.0
    Qv = 0.0
    Qr = 0.0
    Qq = 0.0
    fx_trailer_B = 0.0
    fy_trailer_B = 0.0
    for i in range(N_HUBS):
        hx = prm[P_HUBX + i]
        hy = prm[P_HUBY + i]
        if i < 6:
            vxa = u - r * hy
            vya = v + r * hx
            if i < 2:
                vx = vxa * cd + vya * sd
                vy = -vxa * sd + vya * cd
            else:
                vx = vxa
                vy = vya
        else:
            vx = vk_x - w2 * hy
            vy = vk_y - w2 * hx
        avx = abs(vx)
        omega = y[IOMEGA + i]
        kap = y[IKAPPA + i]
        alp = y[IALPHA + i]
        # Slip relaxation (Pacejka's first-order transient model).
        dy[IKAPPA + i] = (Rw * omega - vx - avx * kap) / sig_k
        dy[IALPHA + i] = (-vy - avx * alp) / sig_a
        # Combined slip, similarity method.
        kc = max(kap, -0.999)
        if kc < 0.0:
            sx = kc / (1.0 + kc)
            sy = alp / (1.0 + kc)
        else:
            sx = kc
            sy = alp
        sig = math.sqrt(sx * sx + sy * sy)
        fz = load_n[i]
        fx = 0.0
        fy = 0.0
        if sig > 1e-12 and fz > 0.0 and mu[i] > 1e-9:
            kap_eq = sig / (1.0 + sig) if kc < 0.0 else min(sig, 1.0)
            X = mu[i] * fz * longitudinal_mu(kap_eq, prm[P_LX_B], prm[P_LX_C], prm[P_LX_E])
            a_deg = math.atan(sig) * 57.29577951308232
            if prm[P_MUSLIP] != 0.0:
                a_deg *= (prm[P_MUREF] / mu[i]) ** prm[P_MUSLIP]
            ba = shape[i, 1] * a_deg
            E = shape[i, 3]
            Y = -(mu[i] / prm[P_MUREF]) * shape[i, 0] * N_PER_LB * math.sin(
                shape[i, 2] * math.atan(ba * (1.0 - E) + E * math.atan(ba)))
            fx = sx / sig * X
            fy = sy / sig * Y
        # Wheel spin with static brake friction at standstill.
        tb = brake_torque[i]
        spin = drive_torque[i] - Rw * fx
        if omega <= 1e-6 and tb >= spin:
            dy[IOMEGA + i] = 0.0 if omega >= 0.0 else -omega / 1e-3
        else:
            dy[IOMEGA + i] = (spin - tb) / prm[P_HUBJ + i]
        # Rolling resistance acts on the vehicle, opposing the contact point's travel.
        fx_body = fx - prm[P_FRR] * fz * math.tanh(vx / 0.1)
        aux[A_FX + i] = fx
        aux[A_FY + i] = fy
        aux[A_KAPPA + i] = (Rw * omega - vx) / max(avx, 0.1)
        aux[A_ALPHA + i] = -math.atan2(vy, max(avx, 1e-3))
        if i < 6:
            if i < 2:
                fxa = fx_body * cd - fy * sd
                fya = fx_body * sd + fy * cd
            else:
                fxa = fx_body
                fya = fy
            Qu += fxa
            Qv += fya
            Qr += hx * fya - hy * fxa
        else:
            fxa = cg * fx_body - sg * fy
            fya = sg * fx_body + cg * fy
            Qu += fxa
            Qv += fya
            Qr += -h * fya - hx * fy - hy * fx_body
            Qq += -hx * fy - hy * fx_body
            fx_trailer_B += fx_body
            fy_trailer_B += fy
    # Aerodynamic drag on the rig, along the tractor axis.
    Qu -= prm[P_AERO] * u * abs(u)

    # Mass matrix M(γ) and velocity terms b (Kane's equations, generalised speeds u, v, r, q).
    M = np.empty((4, 4))
    M[0, 0] = m1 + m2
    M[0, 1] = 0.0
    M[0, 2] = m2 * d * sg
    M[0, 3] = m2 * d * sg
    M[1, 1] = m1 + m2
    M[1, 2] = -m2 * (h + d * cg)
    M[1, 3] = -m2 * d * cg
    M[2, 2] = J1 + J2 + m2 * (h * h + 2.0 * h * d * cg + d * d)
    M[2, 3] = J2 + m2 * d * (d + h * cg)
    M[3, 3] = J2 + m2 * d * d
    for i in range(4):
        for j in range(i):
            M[i, j] = M[j, i]
    vk = v - h * r
    b = np.empty(4)
    b[0] = -m1 * v * r - m2 * vk * r + m2 * d * w2 * w2 * cg
    b[1] = (m1 + m2) * u * r + m2 * d * w2 * w2 * sg
    b[2] = -h * m2 * (u * r + d * w2 * w2 * sg) - d * m2 * (sg * vk * r + cg * u * r)
    b[3] = -d * m2 * (sg * vk * r + cg * u * r)
    rhs = np.empty(4)
    rhs[0] = Qu - b[0]
    rhs[1] = Qv - b[1]
    rhs[2] = Qr - b[2]
    rhs[3] = Qq - b[3]
    acc = np.empty(4)
    _solve4(M, rhs, acc)
    cp, sp = math.cos(psi), math.sin(psi)
    dy[IX] = u * cp - v * sp
    dy[IY] = u * sp + v * cp
    dy[IPSI] = r
    dy[IGAM] = q
    dy[IU] = acc[0]
    dy[IV] = acc[1]
    dy[IR] = acc[2]
    dy[IQ] = acc[3]

    # Accelerations of both CGs (each in its own body frame) and the kingpin force on the trailer.
    ud, vd, rd, qd = acc[0], acc[1], acc[2], acc[3]
    akx = ud - vk * r
    aky = vd - h * rd + u * r
    a2x_A = akx + d * (rd + qd) * sg + d * w2 * w2 * cg
    a2y_A = aky - d * (rd + qd) * cg + d * w2 * w2 * sg
    a2x = cg * a2x_A + sg * a2y_A
    a2y = -sg * a2x_A + cg * a2y_A
    aux[A_AX1] = ud - v * r
    aux[A_AY1] = vd + u * r
    aux[A_AX2] = a2x
    aux[A_AY2] = a2y
    aux[A_KFX] = m2 * a2x - fx_trailer_B
    aux[A_KFY] = m2 * a2y - fy_trailer_B
    aux[A_UDOT] = ud
    aux[A_VDOT] = vd
    aux[A_RDOT] = rd
    aux[A_QDOT] = qd


_hub_loads = _hub_loads_py


@njit
def plant_step(y: np.ndarray, dt: float, delta: float, brake_torque: np.ndarray,
               drive_torque: np.ndarray, mu: np.ndarray, prm: np.ndarray, geo: np.ndarray,
               fits: np.ndarray, load_n: np.ndarray, shape: np.ndarray, aux: np.ndarray,
               work: np.ndarray) -> float:
    """Advance ``y`` by one RK4 step of ``dt`` with inputs held; returns the kingpin load, N.

    On entry ``aux`` holds the previous step's outputs, from which the quasi-static tire loads of
    this step are computed (a one-step lag that breaks the algebraic loop loads → forces →
    accelerations → loads). On exit ``aux`` holds the outputs at the start of this step and
    ``load_n`` the loads used.
    """
    kz = _hub_loads(geo, aux[A_AX1], aux[A_AY1], aux[A_AX2], aux[A_AY2], aux[A_KFX], load_n)
    tire_shapes(fits, load_n, shape)
    n = y.shape[0]
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    ytmp = work[4]
    scratch = np.empty(N_AUX)
    derivatives(y, delta, brake_torque, drive_torque, mu, load_n, shape, prm, k1, aux)
    for i in range(n):
        ytmp[i] = y[i] + 0.5 * dt * k1[i]
    derivatives(ytmp, delta, brake_torque, drive_torque, mu, load_n, shape, prm, k2, scratch)
    for i in range(n):
        ytmp[i] = y[i] + 0.5 * dt * k2[i]
    derivatives(ytmp, delta, brake_torque, drive_torque, mu, load_n, shape, prm, k3, scratch)
    for i in range(n):
        ytmp[i] = y[i] + dt * k3[i]
    derivatives(ytmp, delta, brake_torque, drive_torque, mu, load_n, shape, prm, k4, scratch)
    for i in range(n):
        y[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    # Wheels do not spin backwards: a brake that stops a wheel within the step holds it at rest.
    for i in range(N_HUBS):
        if y[IOMEGA + i] < 0.0:
            y[IOMEGA + i] = 0.0
    return kz


def initial_state(u0: float, *, rolling_radius: float, X0: float = 0.0, Y0: float = 0.0,
                  psi0: float = 0.0) -> np.ndarray:
    """Straight-running state at speed ``u0`` (m/s), wheels rolling freely, no articulation."""
    y = np.zeros(N_STATE)
    y[IX], y[IY], y[IPSI] = X0, Y0, psi0
    y[IU] = u0
    y[IOMEGA:IOMEGA + N_HUBS] = u0 / rolling_radius
    return y


def make_geometry(p: VehicleParams) -> np.ndarray:
    """Load-transfer geometry array (re-exported for the plant)."""
    return load_geometry(p)

"""Linear planar tractor-semitrailer models (spec ``models.md`` §3, Dunn 2003 eqs. 5.57–5.82).

States ``x = [v, r, q, γ]``: tractor lateral velocity at its CG (m/s), tractor yaw rate (rad/s),
hitch rate (rad/s), hitch angle γ = ψ_trailer − ψ_tractor (rad). Input: road-wheel steer angle δ
(rad). Forward speed ``u`` (m/s) is a parameter. ``M ẋ = K x + B δ`` and ``A = M⁻¹K``.

The same code builds the 5-axle model (every axle) and the 3-axle model (each tandem lumped into one
axle at its centre), because both are an :class:`AxleLayout`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jackknife_ros.vehicle.params import VehicleParams

STATE_NAMES = ('v', 'r', 'q', 'gamma')


@dataclass(frozen=True)
class AxleLayout:
    """Masses, inertias and axle positions of a planar articulated model.

    ``tractor_x``: axle positions ahead of the tractor CG (m, negative behind);
    ``trailer_f``: trailer axle distances behind the kingpin (m); stiffnesses in N/rad.
    """

    m1: float
    m2: float
    J1: float
    J2: float
    h: float
    d: float
    tractor_x: tuple[float, ...]
    tractor_C: tuple[float, ...]
    trailer_f: tuple[float, ...]
    trailer_C: tuple[float, ...]
    steered: tuple[bool, ...]

    @classmethod
    def five_axle(cls, p: VehicleParams) -> AxleLayout:
        return cls(p.m1, p.m2, p.J1, p.J2, p.h, p.d,
                   tractor_x=(p.a, -p.l2, -p.l3), tractor_C=(p.C1, p.C2, p.C3),
                   trailer_f=(p.f1, p.f2), trailer_C=(p.C4, p.C5), steered=(True, False, False))

    @classmethod
    def three_axle(cls, p: VehicleParams) -> AxleLayout:
        """Tandems lumped at their centres with the summed stiffness (Dunn 2003 Table 5.1)."""
        return cls(p.m1, p.m2, p.J1, p.J2, p.h, p.d,
                   tractor_x=(p.a, -(p.tractor_wheelbase - p.a)), tractor_C=(p.C1, p.C2 + p.C3),
                   trailer_f=(p.trailer_wheelbase,), trailer_C=(p.C4 + p.C5,), steered=(True, False))

    @classmethod
    def for_axles(cls, p: VehicleParams, axles: int) -> AxleLayout:
        if axles == 5:
            return cls.five_axle(p)
        if axles == 3:
            return cls.three_axle(p)
        raise ValueError(f'axles must be 3 or 5, got {axles}')


def mass_matrix(L: AxleLayout) -> np.ndarray:
    """4×4 mass matrix of ``[v, r, q, γ]`` (the inertial terms of eqs. 5.57–5.59; row 4 is γ̇ = q)."""
    m1, m2, J1, J2, h, d = L.m1, L.m2, L.J1, L.J2, L.h, L.d
    return np.array([
        [m1 + m2, -m2 * (h + d), -m2 * d, 0.0],
        [-m2 * (h + d), J1 + J2 + m2 * (h + d) ** 2, J2 + m2 * d * (h + d), 0.0],
        [-m2 * d, J2 + m2 * d * (h + d), J2 + m2 * d ** 2, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ])


def centripetal_column(L: AxleLayout) -> np.ndarray:
    """Coefficient vector ``w`` of the ``u·r`` term: ``M ẋ = -u·w·r + Q``."""
    return np.array([L.m1 + L.m2, -L.m2 * (L.h + L.d), -L.m2 * L.d, 0.0])


def force_lever_matrix(L: AxleLayout) -> np.ndarray:
    """3×n map from axle lateral forces to generalised forces (force, moment about the tractor CG,
    moment of the trailer forces about the kingpin)."""
    cols = [[1.0, x, 0.0] for x in L.tractor_x]
    cols += [[1.0, -(L.h + f), -f] for f in L.trailer_f]
    return np.array(cols).T


def slip_angle_matrix(L: AxleLayout, u: float) -> tuple[np.ndarray, np.ndarray]:
    """Linearised ISO slip angles ``α = S x + s δ`` for every axle, front to rear.

    Tractor axle at ``x`` ahead of the CG: α = δ·[steered] − (v + x r)/u. Trailer axle ``f`` behind
    the kingpin: α = γ − (v − (h + f) r − f q)/u.
    """
    rows, srow = [], []
    for x, steered in zip(L.tractor_x, L.steered):
        rows.append([-1.0 / u, -x / u, 0.0, 0.0])
        srow.append(1.0 if steered else 0.0)
    for f in L.trailer_f:
        rows.append([-1.0 / u, (L.h + f) / u, f / u, 1.0])
        srow.append(0.0)
    return np.array(rows), np.array(srow)


def linear_matrices(L: AxleLayout, u: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(M, K, Bm)`` of ``M ẋ = K x + Bm δ`` at forward speed ``u`` (m/s, > 0)."""
    if not u > 0:
        raise ValueError(f'forward speed must be positive, got {u!r} m/s')
    M = mass_matrix(L)
    G = force_lever_matrix(L)
    S, s = slip_angle_matrix(L, u)
    Cd = np.diag(np.array(L.tractor_C + L.trailer_C))
    K = np.zeros((4, 4))
    K[:3, :] = G @ Cd @ S
    K[:, 1] -= u * centripetal_column(L)
    K[3, 2] = 1.0
    Bm = np.zeros(4)
    Bm[:3] = G @ Cd @ s
    return M, K, Bm


def state_space(p: VehicleParams, u: float, axles: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of ``ẋ = A x + B δ``, with ``B`` of shape (4,)."""
    M, K, Bm = linear_matrices(AxleLayout.for_axles(p, axles), u)
    return np.linalg.solve(M, K), np.linalg.solve(M, Bm)


@dataclass(frozen=True)
class LinearReport:
    """Eigenvalues and steady-state gains per radian of road-wheel steer."""

    speed: float
    axles: int
    eigenvalues: np.ndarray
    yaw_rate_gain: float          # 1/s
    hitch_angle_gain: float       # rad/rad
    hitch_rate_gain: float        # 1/s (zero in a steady state)
    lateral_velocity_gain: float  # m/s per rad
    lateral_accel_gain: float     # m/s² per rad

    @property
    def stable(self) -> bool:
        return bool(np.all(self.eigenvalues.real < 0))


def steady_state_gains(p: VehicleParams, u: float, axles: int = 5) -> LinearReport:
    """Eigenvalues of ``A`` and the steady-state response ``x_ss = -A⁻¹ B`` to a unit steer."""
    A, B = state_space(p, u, axles)
    xss = -np.linalg.solve(A, B)
    v, r, q, g = xss
    # In a steady state v̇ = 0, so the lateral acceleration at the tractor CG is u·r.
    return LinearReport(speed=u, axles=axles, eigenvalues=np.linalg.eigvals(A), yaw_rate_gain=float(r),
                        hitch_angle_gain=float(g), hitch_rate_gain=float(q),
                        lateral_velocity_gain=float(v), lateral_accel_gain=float(u * r))


def kinematic_hitch_gain(p: VehicleParams) -> float:
    """Small-steer limit of :func:`kinematic_hitch_angle`: γ/δ = −(f_t − e)/b_t (rad/rad).

    ``b_t`` tractor wheelbase to the tandem centre, ``e = b_t − c`` the kingpin's lead over it,
    ``f_t`` kingpin to the trailer tandem centre.
    """
    bt = p.tractor_wheelbase
    return -(p.trailer_wheelbase - (bt - p.c)) / bt


def kinematic_hitch_angle(p: VehicleParams, delta: float) -> float:
    """Steady hitch angle (rad) of the rig rolling without side slip at road-wheel steer ``delta``.

    Each tandem is one axle at its centre. The tractor's rear axle moves tangentially, so the turn
    centre lies on its axis at R1 = b_t / tan|δ|; the kingpin, ``e = b_t − c`` ahead of it, moves
    at β_k = atan(e/R1) to the tractor heading; the trailer axle, ``f_t`` behind the kingpin, moves
    along the trailer, so the trailer heading trails the kingpin velocity by θ = asin(f_t/R_k).
    γ = β_k − θ: negative in a left turn (spec §0). Exact for any steer angle with a steady state;
    raises ValueError when the kingpin's turn radius is shorter than the trailer (no steady state).
    """
    if delta == 0.0:
        return 0.0
    bt = p.tractor_wheelbase
    e = bt - p.c
    f_t = p.trailer_wheelbase
    R1 = bt / np.tan(abs(delta))
    Rk = np.hypot(R1, e)
    beta_k = np.arctan2(e, R1)
    if f_t >= Rk:
        raise ValueError(f'no steady state: at {np.degrees(delta):.1f}° steer the kingpin turns on '
                         f'{Rk:.2f} m, inside the trailer length {f_t:.2f} m')
    theta = np.arcsin(f_t / Rk)
    return float(np.sign(delta) * (beta_k - theta))

"""Nonlinear 4-state planar observer model and its analytic Jacobian (spec ``models.md`` §3).

``M ẋ = −u·w·r + Q(x, δ)`` with ``x = [v, r, q, γ]``, the constant mass matrix ``M`` of
:mod:`jackknife_ros.vehicle.linear_model`, and generalised forces ``Q`` from the Magic-Formula axle forces of
:mod:`jackknife_ros.vehicle.tire` evaluated at the linearised slip angles of spec §3 (so the model equals the
linear one for small slip and saturates like the tires beyond it). The measured output is the
tractor lateral acceleration ``Ay = v̇ + u r``.

:meth:`ObserverModel.f` and :meth:`ObserverModel.f_and_jacobian` are written out in scalar Python
(with a 4-state model numpy's per-call overhead costs more than the arithmetic);
:meth:`ObserverModel.prepare` folds everything that does not depend on the state (tire loads,
slip derating, friction) into per-tire-group coefficients once per step. The filter itself runs
the compiled kernels of :mod:`jackknife_ros.observer.kernels`; this class is their reference
(``test_ekf_model.py`` checks them against it) and the model of the synthetic truth runs
(:mod:`jackknife_ros.evaluation.scoring`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike

from jackknife_ros.vehicle.linear_model import AxleLayout, centripetal_column, force_lever_matrix, mass_matrix
from jackknife_ros.vehicle.params import VehicleParams
from jackknife_ros.vehicle.tire import (
    AXLE_TIRE_COEFFS,
    DEG_PER_RAD,
    DERATE_C1,
    DERATE_C2,
    DERATE_C3,
    SLIDING_SLIP_FULL,
    SLIDING_SLIP_START,
    FIT_LOAD_MAX_LB,
    FIT_LOAD_MIN_LB,
    LB_PER_N,
    MU_REF,
    N_PER_LB,
)

_DEG = DEG_PER_RAD


@dataclass(frozen=True)
class TireGroupCoeffs:
    """Per tire group (one side of one axle, or a whole axle): the pure curve
    ``f(α) = A sin(C atan(z))``, ``z = B α (1 − E) + E atan(B α)`` with α in rad and f in N, at the
    group's friction; its slip ratio ``kappa`` (clipped at −1), eq. 5.89's ``derate`` of it and the
    ``sliding`` share of the combined-slip force (:func:`jackknife_ros.vehicle.tire._lateral_lb`):
    ``F = −[(1 − w)·derate·f(α) + w·f(atan2(ρ, s))·α/ρ]``, ``ρ = |(κ, α)|``, ``s = 1 + κ`` braking,
    1 driving (ISO)."""

    axle: tuple[int, ...]
    A: tuple[float, ...]
    B: tuple[float, ...]
    C: tuple[float, ...]
    E: tuple[float, ...]
    kappa: tuple[float, ...]
    derate: tuple[float, ...]
    sliding: tuple[float, ...]


class ObserverModel:
    """The observer's vehicle model for one parameter set.

    :param params: the vehicle the observer *assumes* (it may differ from the real one).
    """

    def __init__(self, params: VehicleParams) -> None:
        self.params = params
        L = AxleLayout.five_axle(params)
        M = mass_matrix(L)
        Minv = np.linalg.inv(M[:3, :3])
        self.M = M
        self._P = Minv @ force_lever_matrix(L)          # 3×5: axle forces → accelerations
        self._w = Minv @ centripetal_column(L)[:3]      # 3: coefficient of −u r
        p = params
        self._geom = (p.a, p.l2, p.l3, p.h + p.f1, p.h + p.f2, p.f1, p.f2)
        self._tires = tuple(params.tires.tires_per_axle)
        self._fits = tuple(tuple(tuple(float(v) for v in row) for row in c) for c in AXLE_TIRE_COEFFS)
        self._P_rows = tuple(tuple(float(v) for v in row) for row in self._P)
        self._w_t = tuple(float(v) for v in self._w)

    # ----------------------------------------------------------------------------------------------
    def prepare(self, loads: ArrayLike, kappa: ArrayLike = 0.0, mu: ArrayLike = MU_REF) -> TireGroupCoeffs:
        """Coefficients of the axle forces at given vertical loads, slips and friction.

        ``loads``: per-axle loads, shape (5,), or per-side loads, shape (5, 2) (left, right), N.
        ``kappa``: per-axle longitudinal slip (select-low of the axle's wheels), ``mu``: per-axle
        friction; scalars or length-5 sequences. Written in scalar Python because the observer
        calls it every step; :func:`jackknife_ros.vehicle.tire.shape_parameters` is the reference it is
        tested against.
        """
        la = np.asarray(loads, dtype=float)
        if la.shape == (5,):
            groups = [(i, float(la[i]), self._tires[i]) for i in range(5)]
        elif la.shape == (5, 2):
            groups = [(i, float(la[i, s]), 0.5 * self._tires[i]) for i in range(5) for s in (0, 1)]
        else:
            raise ValueError(f'loads must have shape (5,) or (5, 2), got {la.shape}')
        kap = _per_axle(kappa)
        mus = _per_axle(mu)
        axle, A, B, C, E, K, R, W = [], [], [], [], [], [], [], []
        lo, hi = FIT_LOAD_MIN_LB, FIT_LOAD_MAX_LB
        for i, load, n in groups:
            per_tire_lb = max(load, 0.0) / n * LB_PER_N
            lb = min(max(per_tire_lb, lo), hi)
            fz = -lb
            c0, c1, c2, c3 = self._fits[i]
            D = c0[0] + fz * (c1[0] + fz * (c2[0] + fz * c3[0]))
            St = c0[3] + fz * (c1[3] + fz * (c2[3] + fz * c3[3]))
            Bd = c0[4] + fz * (c1[4] + fz * (c2[4] + fz * c3[4]))
            Ee = c0[5] + fz * (c1[5] + fz * (c2[5] + fz * c3[5]))
            k = max(kap[i], -1.0)
            axle.append(i)
            A.append(n * (per_tire_lb / lb) * D * N_PER_LB * mus[i] / MU_REF)
            B.append(Bd * _DEG)
            C.append(St / (Bd * D))
            E.append(Ee)
            K.append(k)
            R.append(DERATE_C1 + DERATE_C2 * math.exp(DERATE_C3 * -abs(k)))
            W.append(min(1.0, max(0.0, (abs(k) - SLIDING_SLIP_START) / (SLIDING_SLIP_FULL - SLIDING_SLIP_START))))
        return TireGroupCoeffs(axle=tuple(axle), A=tuple(A), B=tuple(B), C=tuple(C), E=tuple(E),
                               kappa=tuple(K), derate=tuple(R), sliding=tuple(W))

    # ----------------------------------------------------------------------------------------------
    def slip_angles(self, x: Sequence[float], delta: float, u: float) -> tuple[float, ...]:
        """Linearised ISO slip angles of the five axles, rad (spec §3)."""
        v, r, q, g = x
        a, l2, l3, H4, H5, f1, f2 = self._geom
        iu = 1.0 / u
        return (delta - (v + a * r) * iu, -(v - l2 * r) * iu, -(v - l3 * r) * iu,
                g - (v - H4 * r - f1 * q) * iu, g - (v - H5 * r - f2 * q) * iu)

    def axle_forces(self, x: Sequence[float], delta: float, u: float, c: TireGroupCoeffs) -> list[float]:
        """Lateral force of each axle, N (ISO)."""
        al = self.slip_angles(x, delta, u)
        F = [0.0] * 5
        for j, i in enumerate(c.axle):
            F[i] -= _group_force(c, j, al[i])[0]
        return F

    def f(self, x: Sequence[float], delta: float, u: float, c: TireGroupCoeffs) -> tuple[float, float, float, float]:
        """State derivative ``ẋ`` (tuple of 4 floats)."""
        F = self.axle_forces(x, delta, u, c)
        r = x[1]
        P0, P1, P2 = self._P_rows
        w0, w1, w2 = self._w_t
        ur = u * r
        F0, F1, F2, F3, F4 = F
        return (P0[0] * F0 + P0[1] * F1 + P0[2] * F2 + P0[3] * F3 + P0[4] * F4 - w0 * ur,
                P1[0] * F0 + P1[1] * F1 + P1[2] * F2 + P1[3] * F3 + P1[4] * F4 - w1 * ur,
                P2[0] * F0 + P2[1] * F1 + P2[2] * F2 + P2[3] * F3 + P2[4] * F4 - w2 * ur,
                x[2])

    def f_and_jacobian(self, x: Sequence[float], delta: float, u: float,
                       c: TireGroupCoeffs) -> tuple[tuple[float, ...], tuple[tuple[float, ...], ...]]:
        """``(ẋ, ∂ẋ/∂x)``; the Jacobian as a 4-tuple of 4-tuples (row-major)."""
        v, r, q, g = x
        a, l2, l3, H4, H5, f1, f2 = self._geom
        iu = 1.0 / u
        al = (delta - (v + a * r) * iu, -(v - l2 * r) * iu, -(v - l3 * r) * iu,
              g - (v - H4 * r - f1 * q) * iu, g - (v - H5 * r - f2 * q) * iu)
        F = [0.0] * 5
        dF = [0.0] * 5
        for j, i in enumerate(c.axle):
            fj, dj = _group_force(c, j, al[i])
            F[i] -= fj
            dF[i] -= dj
        P0, P1, P2 = self._P_rows
        w0, w1, w2 = self._w_t
        ur = u * r
        F0, F1, F2, F3, F4 = F
        xd = (P0[0] * F0 + P0[1] * F1 + P0[2] * F2 + P0[3] * F3 + P0[4] * F4 - w0 * ur,
              P1[0] * F0 + P1[1] * F1 + P1[2] * F2 + P1[3] * F3 + P1[4] * F4 - w1 * ur,
              P2[0] * F0 + P2[1] * F1 + P2[2] * F2 + P2[3] * F3 + P2[4] * F4 - w2 * ur,
              q)
        # dα/dx rows: α1 [−1, −a, 0, 0]/u; α2 [−1, l2, 0, 0]/u; α3 [−1, l3, 0, 0]/u;
        # α4 [−1/u, H4/u, f1/u, 1]; α5 [−1/u, H5/u, f2/u, 1].
        d0, d1, d2, d3, d4 = dF
        jac = []
        for (p0, p1, p2, p3, p4), w in ((P0, w0), (P1, w1), (P2, w2)):
            g0, g1, g2, g3, g4 = p0 * d0, p1 * d1, p2 * d2, p3 * d3, p4 * d4
            jac.append((-(g0 + g1 + g2 + g3 + g4) * iu,
                        (-a * g0 + l2 * g1 + l3 * g2 + H4 * g3 + H5 * g4) * iu - w * u,
                        (f1 * g3 + f2 * g4) * iu,
                        g3 + g4))
        jac.append((0.0, 0.0, 1.0, 0.0))
        return xd, tuple(jac)

    def lateral_acceleration(self, xdot: Sequence[float], x: Sequence[float], u: float) -> float:
        """Tractor CG lateral acceleration ``Ay = v̇ + u r`` (m/s²)."""
        return xdot[0] + u * x[1]


def _pure_curve(A: float, B: float, C: float, E: float, al: float) -> tuple[float, float]:
    """``f(α)`` of one tire group (N, SAE sign: positive for positive α) and ``df/dα``."""
    ba = B * al
    z = ba * (1.0 - E) + E * math.atan(ba)
    phi = math.atan(z)
    dz = B * ((1.0 - E) + E / (1.0 + ba * ba))
    return A * math.sin(C * phi), A * C * math.cos(C * phi) * dz / (1.0 + z * z)


def _group_force(c: TireGroupCoeffs, j: int, al: float) -> tuple[float, float]:
    """Lateral force of tire group ``j`` at slip angle ``al`` (SAE sign) and its slope: eq. 5.89
    while rolling, blended into the similarity method's sliding force (:class:`TireGroupCoeffs`)."""
    A, B, C, E = c.A[j], c.B[j], c.C[j], c.E[j]
    k, w = c.kappa[j], c.sliding[j]
    f, d = _pure_curve(A, B, C, E, al)
    r = (1.0 - w) * c.derate[j]
    f, d = r * f, r * d
    if w > 0.0:
        s = 1.0 + k if k < 0.0 else 1.0
        rho2 = k * k + al * al
        rho = math.sqrt(rho2)
        share = al / rho
        fs, ds = _pure_curve(A, B, C, E, math.atan2(rho, s))
        # d/dα [f(θ)·α/ρ], θ = atan2(ρ, s): f'(θ)·s·α²/(ρ²(s² + ρ²)) + f(θ)·κ²/ρ³.
        f += w * fs * share
        d += w * (ds * s * share * share / (s * s + rho2) + fs * k * k / (rho2 * rho))
    return f, d


def _per_axle(value: ArrayLike) -> tuple[float, ...]:
    if isinstance(value, (int, float)):
        return (float(value),) * 5
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return (float(arr),) * 5
    if arr.shape != (5,):
        raise ValueError(f'expected a scalar or 5 per-axle values, got shape {arr.shape}')
    return tuple(float(v) for v in arr)


def observer_dynamics(model: ObserverModel, x: ArrayLike, delta: float, u: float, kappa: ArrayLike,
                      mu: ArrayLike, loads: ArrayLike) -> np.ndarray:
    """``ẋ = f(x, δ, u, κ, μ, loads)`` of spec §3 as one call (convenient, not the fast path)."""
    c = model.prepare(loads, kappa, mu)
    return np.array(model.f(tuple(float(v) for v in np.asarray(x, dtype=float)), float(delta), float(u), c))


def observer_jacobian(model: ObserverModel, x: ArrayLike, delta: float, u: float, kappa: ArrayLike,
                      mu: ArrayLike, loads: ArrayLike) -> np.ndarray:
    """``∂f/∂x`` (4×4) at the given point."""
    c = model.prepare(loads, kappa, mu)
    _, J = model.f_and_jacobian(tuple(float(v) for v in np.asarray(x, dtype=float)), float(delta),
                                float(u), c)
    return np.array(J)

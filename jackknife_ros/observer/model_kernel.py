"""The observer model in the flat layout of :mod:`jackknife_ros.observer.kernels`: vehicle
constants, and tire coefficients at the current loads, slips and friction."""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from jackknife_ros.common.jit import HAVE_NUMBA, njit
from jackknife_ros.observer import kernels as core
from jackknife_ros.observer.tire_kernels import compose_coefficients, friction_factors
from jackknife_ros.vehicle.linear_model import AxleLayout, centripetal_column, force_lever_matrix, mass_matrix
from jackknife_ros.vehicle.load_transfer import hub_loads_kernel, load_geometry
from jackknife_ros.vehicle import tire as tr
from jackknife_ros.vehicle.params import VehicleParams
from jackknife_ros.vehicle.tire import MU_REF

_nan = math.nan


class _Kernel:
    """The vehicle constants of :class:`ObserverModel` in the flat layout of
    :mod:`jackknife_ros.observer.kernels`, with method wrappers over its functions. Tire coefficients are a
    flat tuple ``(A, B, B(1−E), C, E) × 10`` in the order axle 1 L, axle 1 R, …, axle 5 R."""

    __slots__ = ('geom', 'P', 'w')

    def __init__(self, params: VehicleParams) -> None:
        L = AxleLayout.five_axle(params)
        Minv = np.linalg.inv(mass_matrix(L)[:3, :3])
        Pm = Minv @ force_lever_matrix(L)
        wv = Minv @ centripetal_column(L)[:3]
        p = params
        self.geom = tuple(float(v) for v in (p.a, p.l2, p.l3, p.h + p.f1, p.h + p.f2, p.f1, p.f2))
        self.P = tuple(float(v) for v in Pm.ravel())   # 3×5 row-major
        self.w = tuple(float(v) for v in wv)

    def forces(self, v: float, r: float, q: float, g: float, delta: float, u: float,
               G: tuple) -> tuple[float, float, float, float, float]:
        """Axle lateral forces (N)."""
        return core.model_forces(v, r, q, g, delta, u, G, self.geom)

    def f(self, v: float, r: float, q: float, g: float, delta: float, u: float,
          G: tuple) -> tuple[float, float, float, float]:
        """``ẋ`` as a 4-tuple."""
        return core.model_f(v, r, q, g, delta, u, G, self.geom, self.P, self.w)

    def f_jac(self, v: float, r: float, q: float, g: float, delta: float, u: float, G: tuple):
        """``(ẋ[0:3], J[0:3] flat (12), F (5), dF/dα (5))``; row 3 of J is ``[0, 0, 1, 0]``."""
        return core.model_f_jac(v, r, q, g, delta, u, G, self.geom, self.P, self.w)

    def rk4(self, v: float, r: float, q: float, g: float, delta: float, u: float, G: tuple,
            h: float) -> tuple[float, float, float, float]:
        return core.model_rk4(v, r, q, g, delta, u, G, self.geom, self.P, self.w, h)


@njit
def side_coefficients(side, fits, tires_per_axle, out) -> None:
    """Fill ``out`` (50) with ``(A, B, B(1−E), C, E)`` of the ten tire groups (axle 1 L, axle 1 R,
    …, axle 5 R) at the per-side loads ``side`` (10, N, hub order), at the reference friction and
    without slip: :meth:`~jackknife_ros.vehicle.observer_model.ObserverModel.prepare` of those loads,
    operation for operation (``test_ekf_model.py``). ``fits``: the load fits of
    :data:`~jackknife_ros.vehicle.tire.AXLE_TIRE_COEFFS` (5 × 4 × 6); ``tires_per_axle`` (5)."""
    k = -abs(0.0)
    derate = tr.DERATE_C1 + tr.DERATE_C2 * math.exp(tr.DERATE_C3 * (-1.0 if -1.0 > k else k))   # slip 0
    for j in range(10):
        i = j // 2
        n = 0.5 * tires_per_axle[i]
        load = side[j]
        per_tire_lb = (0.0 if 0.0 > load else load) / n * tr.LB_PER_N
        lb = tr.FIT_LOAD_MIN_LB if tr.FIT_LOAD_MIN_LB > per_tire_lb else per_tire_lb
        lb = tr.FIT_LOAD_MAX_LB if tr.FIT_LOAD_MAX_LB < lb else lb
        fz = -lb
        D = fits[i, 0, 0] + fz * (fits[i, 1, 0] + fz * (fits[i, 2, 0] + fz * fits[i, 3, 0]))
        St = fits[i, 0, 3] + fz * (fits[i, 1, 3] + fz * (fits[i, 2, 3] + fz * fits[i, 3, 3]))
        Bd = fits[i, 0, 4] + fz * (fits[i, 1, 4] + fz * (fits[i, 2, 4] + fz * fits[i, 3, 4]))
        E = fits[i, 0, 5] + fz * (fits[i, 1, 5] + fz * (fits[i, 2, 5] + fz * fits[i, 3, 5]))
        B = Bd * tr.DEG_PER_RAD
        out[5 * j] = n * (per_tire_lb / lb) * D * tr.N_PER_LB * derate * MU_REF / MU_REF   # μ = μ_ref
        out[5 * j + 1] = B
        out[5 * j + 2] = B * (1.0 - E)
        out[5 * j + 3] = St / (Bd * D)
        out[5 * j + 4] = E


class TireCoefficientCache:
    """Shape coefficients of the ten tire groups at the current loads, refreshed only when the
    filtered accelerations that set the loads have moved by more than ``accel_step`` (m/s²); the
    amplitudes then scale with the friction ratio and the slip terms join every call.

    A 0.05 m/s² change in lateral acceleration moves about 0.3 % of an axle's load from one side to
    the other, so the refresh threshold changes the forces by far less than the load model's own
    uncertainty, and saves the evaluation of the Magic-Formula load fits on most steps.
    """

    def __init__(self, params: VehicleParams, accel_step: float, load_transfer: bool,
                 friction_slip_exponent: float = 0.0) -> None:
        self.params = params
        self.friction_slip_exponent = friction_slip_exponent
        self._geometry = load_geometry(params)
        self._fits = np.array(tr.AXLE_TIRE_COEFFS, dtype=np.float64)
        self._tires_per_axle = np.array(params.tires.tires_per_axle, dtype=np.float64)
        self._static_sides = np.repeat(np.asarray(params.static_axle_loads, dtype=float) * 0.5, 2)
        self.accel_step = accel_step
        self.load_transfer = load_transfer
        self._ax = _nan
        self._ay = _nan
        self._base: tuple = ()
        self._base_vec: Any = ()
        self.side_loads = np.zeros((5, 2))
        self.refreshes = 0
        self._factors_mu = _nan
        self._factors = (_nan, _nan)

    def _refresh(self, ax: float, ay: float) -> None:
        side = np.empty(10)
        if self.load_transfer:
            hub_loads_kernel(self._geometry, ax, ay, ax, ay, 0.0, side)
        else:
            side[:] = self._static_sides
        base = np.empty(50)
        side_coefficients(side, self._fits, self._tires_per_axle, base)
        self._base = tuple(base.tolist())
        self._base_vec = base if HAVE_NUMBA else self._base
        self.side_loads = side.reshape(5, 2)
        self._ax, self._ay = ax, ay
        self.refreshes += 1

    def coefficients(self, ax: float, ay: float, kappa: Sequence[float], mu: float) -> tuple:
        """Flat coefficient tuple for :class:`_Kernel` at filtered accelerations ``ax, ay`` (m/s²),
        per-axle slips ``kappa`` (5) and friction ``mu``."""
        if not (abs(ax - self._ax) <= self.accel_step and abs(ay - self._ay) <= self.accel_step):
            self._refresh(ax, ay)
        k0, k1, k2, k3, k4 = kappa
        ratio, slip_scale = self.friction_factors(mu)
        return compose_coefficients(self._base, float(k0), float(k1), float(k2), float(k3),
                                         float(k4), ratio, slip_scale)

    def friction_factors(self, mu: float) -> tuple[float, float]:
        """``(μ/μ_ref, (μ_ref/μ)^p)``: the force and slip-angle scale factors for friction ``mu``
        (kept for the last ``mu``: it is asked for up to three times a step and changes slowly)."""
        if mu == self._factors_mu:
            return self._factors
        self._factors = friction_factors(mu, self.friction_slip_exponent)
        self._factors_mu = mu
        return self._factors

    def base(self, ax: float, ay: float) -> tuple:
        """Load-dependent coefficients (50) at the reference friction, no slip derating, in the
        kernels' container (:func:`jackknife_ros.observer.kernels.as_kernel_vector`)."""
        if not (abs(ax - self._ax) <= self.accel_step and abs(ay - self._ay) <= self.accel_step):
            self._refresh(ax, ay)
        return self._base_vec

"""Benchmark: one evaluation of the observer model f and of f + Jacobian.

Baseline, measured in the same run: a straightforward numpy implementation of the same model
(vectorised tire forces from jackknife_ros.vehicle.tire, matrix solve) with a forward-difference Jacobian.
Target (issue 2): f + Jacobian ≤ 10 µs median for what the observer calls at 100 Hz.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import report, time_call  # noqa: E402

from jackknife_ros.vehicle.linear_model import AxleLayout, centripetal_column, force_lever_matrix, mass_matrix  # noqa: E402
from jackknife_ros.vehicle.load_transfer import tire_loads  # noqa: E402
from jackknife_ros.vehicle.observer_model import ObserverModel  # noqa: E402
from jackknife_ros.vehicle.params import load_vehicle  # noqa: E402
from jackknife_ros.vehicle.tire import axle_lateral_force  # noqa: E402


def numpy_baseline(p):
    L = AxleLayout.five_axle(p)
    M3 = mass_matrix(L)[:3, :3]
    G = force_lever_matrix(L)
    w = centripetal_column(L)[:3]
    a, l2, l3, h, f1, f2 = p.a, p.l2, p.l3, p.h, p.f1, p.f2

    def f(x, delta, u, loads, kappa, mu):
        v, r, q, g = x
        alpha = np.array([delta - (v + a * r) / u, -(v - l2 * r) / u, -(v - l3 * r) / u,
                          g - (v - (h + f1) * r - f1 * q) / u, g - (v - (h + f2) * r - f2 * q) / u])
        F = axle_lateral_force(alpha, loads, kappa, mu)
        acc = np.linalg.solve(M3, G @ F - u * r * w)
        return np.array([acc[0], acc[1], acc[2], q])

    def f_and_fd_jacobian(x, delta, u, loads, kappa, mu, eps=1e-6):
        f0 = f(x, delta, u, loads, kappa, mu)
        J = np.empty((4, 4))
        for j in range(4):
            xp = x.copy()
            xp[j] += eps
            J[:, j] = (f(xp, delta, u, loads, kappa, mu) - f0) / eps
        return f0, J

    return f, f_and_fd_jacobian


def main() -> dict:
    p = load_vehicle('half_gvw')
    model = ObserverModel(p)
    u, delta = 20.0, 0.02
    x = (0.2, 0.1, -0.03, 0.04)
    xa = np.array(x)
    kappa = np.array([0.0, -0.05, -0.05, -0.1, -0.1])
    mu = np.full(5, 0.55)
    side = tire_loads(p, -2.0, 1.5).side
    axle = side.sum(axis=1)
    c_axle = model.prepare(axle, kappa, mu)
    c_side = model.prepare(side, kappa, mu)
    f_np, fj_np = numpy_baseline(p)
    rows = [
        ('numpy f + forward-difference Jacobian', time_call(lambda: fj_np(xa, delta, u, axle, kappa, mu), 500)),
        ('numpy f', time_call(lambda: f_np(xa, delta, u, axle, kappa, mu), 1000)),
        ('scalar f (per-axle loads)', time_call(lambda: model.f(x, delta, u, c_axle))),
        ('scalar f + analytic Jacobian (per-axle)', time_call(lambda: model.f_and_jacobian(x, delta, u, c_axle))),
        ('scalar f + analytic Jacobian (per-side)', time_call(lambda: model.f_and_jacobian(x, delta, u, c_side))),
        ('prepare (loads/slip/mu -> coeffs, per-side)', time_call(lambda: model.prepare(side, kappa, mu), 1000)),
    ]
    return report('observer_model', rows, 'numpy f + forward-difference Jacobian')


if __name__ == '__main__':
    main()

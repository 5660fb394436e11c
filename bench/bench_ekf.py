"""Benchmark: one hitch-observer step (input conditioning + predict + update + warning).

Cases, all measured in this run on the same recorded frames (synthetic truth, 100 Hz):

* ``HitchObserver.step`` on a stable run (the warning's model prediction idle) and on a jackknife run
  (the prediction runs while the trajectory diverges), median and p99;
* the two baselines (kinematic observer, linear KF), same machinery;
* **baseline** (issue 5): filterpy's ``ExtendedKalmanFilter`` on the same nonlinear model
  (:class:`~jackknife_ros.vehicle.observer_model.ObserverModel`, RK4, loads from load transfer) with
  forward-difference Jacobians of the dynamics and of the measurement function, no input
  validation, no gating, no warning — i.e. less work than the observer step;
* a plain numpy EKF step with the analytic Jacobian (same model), to separate the cost of numpy
  small-matrix calls from the cost of finite differences.

Target in the issue: ≤ 20 µs median, ≥ 20× faster than the filterpy baseline. Timing is printed,
never asserted.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import report, sample_stats, time_call  # noqa: E402

from jackknife_ros.evaluation import scoring as ev  # noqa: E402
from jackknife_ros.observer.baselines import KinematicHitchObserver, LinearHitchKF  # noqa: E402
from jackknife_ros.observer.config import load_observer_config  # noqa: E402
from jackknife_ros.observer.ekf import HitchObserver
from jackknife_ros.vehicle.load_transfer import tire_loads  # noqa: E402
from jackknife_ros.vehicle.observer_model import ObserverModel  # noqa: E402
from jackknife_ros.vehicle.params import load_vehicle  # noqa: E402


def stepper(est, frames):
    """A zero-argument callable stepping ``est`` through ``frames`` (reset and restart at the end)."""
    it = iter(frames)

    def step():
        nonlocal it
        try:
            f = next(it)
        except StopIteration:
            est.reset()
            it = iter(frames)
            f = next(it)
        return est.step(f)
    return step


def filterpy_stepper(p, cfg, frames):
    from filterpy.kalman import ExtendedKalmanFilter

    model = ObserverModel(p)
    ratio = p.steering_ratio
    dt = 0.01
    ekf = ExtendedKalmanFilter(dim_x=4, dim_z=2)
    ekf.x = np.zeros(4)
    ekf.P = np.diag(np.square(cfg.initial_std))
    ekf.Q = np.diag(cfg.process_noise_density) * dt
    ekf.R = np.diag([cfg.yaw_rate_std ** 2, cfg.lateral_accel_std ** 2])
    state = {'i': 0}

    def f(x, delta, u, c):
        return np.array(model.f(tuple(x), delta, u, c))

    def rk4(x, delta, u, c):
        k1 = f(x, delta, u, c)
        k2 = f(x + 0.5 * dt * k1, delta, u, c)
        k3 = f(x + 0.5 * dt * k2, delta, u, c)
        k4 = f(x + dt * k3, delta, u, c)
        return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def fd_jac(fun, x, m, eps=1e-6):
        f0 = fun(x)
        J = np.empty((m, 4))
        for j in range(4):
            xp = x.copy()
            xp[j] += eps
            J[:, j] = (fun(xp) - f0) / eps
        return J

    def step():
        fr = frames[state['i'] % len(frames)]
        state['i'] += 1
        ws = np.asarray(fr.wheel_speed)
        u = float(np.nanmax(ws[:6]))
        delta = fr.handwheel_angle / ratio
        c = model.prepare(tire_loads(p, fr.longitudinal_accel, fr.lateral_accel).side, 0.0, cfg.friction)
        # Predict: x via RK4, F = ∂(RK4 step)/∂x by forward differences.
        ekf.F = fd_jac(lambda x: rk4(x, delta, u, c), ekf.x, 4)
        ekf.x = rk4(ekf.x, delta, u, c)
        ekf.predict()    # covariance only: F P Fᵀ + Q (filterpy's predict_x is the linear F x)

        def hx(x):
            xd = f(x, delta, u, c)
            return np.array([x[1], xd[0] + u * x[1]])
        z = np.array([fr.yaw_rate, fr.lateral_accel])
        ekf.update(z, lambda x: fd_jac(hx, x, 2), hx)
        return ekf.x
    return step, ekf


def numpy_analytic_stepper(p, cfg, frames):
    """Textbook numpy EKF with the analytic Jacobian (no FD), same model and noise."""
    model = ObserverModel(p)
    dt = 0.01
    x = np.zeros(4)
    P = np.diag(np.square(cfg.initial_std))
    Q = np.diag(cfg.process_noise_density) * dt
    R = np.diag([cfg.yaw_rate_std ** 2, cfg.lateral_accel_std ** 2])
    I4 = np.eye(4)
    state = {'i': 0, 'x': x, 'P': P}

    def step():
        fr = frames[state['i'] % len(frames)]
        state['i'] += 1
        x, P = state['x'], state['P']
        u = float(np.nanmax(np.asarray(fr.wheel_speed)[:6]))
        delta = fr.handwheel_angle / p.steering_ratio
        c = model.prepare(tire_loads(p, fr.longitudinal_accel, fr.lateral_accel).side, 0.0, cfg.friction)

        def f(xx):
            return np.array(model.f(tuple(xx), delta, u, c))
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        xd, J = model.f_and_jacobian(tuple(x), delta, u, c)
        J = np.array(J)
        A = J * dt
        Phi = I4 + A + A @ A / 2
        P = Phi @ P @ Phi.T + Q
        H = np.vstack([[0, 1, 0, 0], J[0] + np.array([0, u, 0, 0])])
        y = np.array([fr.yaw_rate - x[1], fr.lateral_accel - (xd[0] + u * x[1])])
        S = H @ P @ H.T + R
        K = np.linalg.solve(S, H @ P).T
        x = x + K @ y
        IKH = I4 - K @ H
        P = IKH @ P @ IKH.T + K @ R @ K.T
        state['x'], state['P'] = x, 0.5 * (P + P.T)
        return x
    return step


def main() -> dict:
    p = load_vehicle('half_gvw')
    cfg = load_observer_config()
    lib = ev.scenario_library(p)
    stable = ev.make_frames(ev.simulate_truth(lib['brake_in_turn_abs_mu055'], p))
    jk_truth = ev.simulate_truth(lib['locked_drive_jackknife_mu055'], p)
    jk = ev.make_frames(jk_truth)
    # The diverging part only (from steering-in to just after the box exit): where the warning's
    # model prediction runs.
    jk_div = [f for f in jk if 3.0 <= f.t <= 3.7]
    fp_step, _ = filterpy_stepper(p, cfg, stable)
    n = 3000
    rows = [
        ('filterpy EKF, FD Jacobians (baseline)', time_call(fp_step, 1000, 100)),
        ('numpy EKF, analytic Jacobian', time_call(numpy_analytic_stepper(p, cfg, stable), 1000, 100)),
        ('HitchObserver.step, stable run', time_call(stepper(HitchObserver(p, cfg), stable), n)),
        ('HitchObserver.step, jackknife run (whole)', time_call(stepper(HitchObserver(p, cfg), jk), n)),
        ('KinematicHitchObserver.step, stable run', time_call(stepper(KinematicHitchObserver(p, cfg), stable), n)),
        ('LinearHitchKF.step, stable run', time_call(stepper(LinearHitchKF(p, cfg), stable), n)),
    ]
    # Diverging stretch: step the observer through the first 3 s untimed, then time each step of
    # the diverging part (fresh observer per pass so the state really is diverging).
    import time as _time
    samples = []
    for _ in range(5):
        obs = HitchObserver(p, cfg)
        for f in jk:
            if f.t >= 3.0:
                break
            obs.step(f)
        for f in jk_div:
            t0 = _time.perf_counter_ns()
            obs.step(f)
            samples.append((_time.perf_counter_ns() - t0) / 1000.0)
    rows.append(('HitchObserver.step, while diverging (t 3.0–3.7 s)', sample_stats(samples)))
    return report('ekf', rows, 'filterpy EKF, FD Jacobians (baseline)')


if __name__ == '__main__':
    main()

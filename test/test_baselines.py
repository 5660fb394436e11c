"""The two baselines (jackknife_ros.observer.baselines): the kinematic hitch observer and the linear Kalman
filter on the 5-axle linear model. Each is checked on the truth its own model describes exactly (so
a wrong implementation fails), then against the EKF on the nonlinear truth."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from _library_truth import half_gvw as p
from _library_truth import library_truth as nonlinear_truth

from jackknife_ros.evaluation import scoring as ev
from jackknife_ros.observer.baselines import KinematicHitchObserver, LinearHitchKF
from jackknife_ros.observer.config import load_observer_config
from jackknife_ros.observer.ekf import HitchObserver
from jackknife_ros.observer.output import ObserverStatus
from jackknife_ros.observer.sensor_frame import SensorFrame
from jackknife_ros.observer.warning import WarningLevel
from jackknife_ros.vehicle.linear_model import kinematic_hitch_angle, state_space

DEG = math.pi / 180.0
S = ObserverStatus


def linear_truth(u: float = 60 / 3.6, steer_deg: float = 1.0, T: float = 8.0, dt: float = 1e-3) -> ev.TruthRun:
    """The 5-axle linear model itself, integrated exactly (matrix exponential), step steer at 1 s
    (applied at 500°/s of hand wheel, an ISO 7401 step-steer rate: an instant step is a jump no
    steering sensor reads, and the observer flags it)."""
    from scipy.linalg import expm
    A, B = state_space(p(), u, 5)
    Phi = expm(A * dt)
    Gam = np.linalg.solve(A, (Phi - np.eye(4)) @ B)
    n = int(round(T / dt)) + 1
    t = np.arange(n) * dt
    rise = steer_deg * p().steering_ratio / 500.0
    d = steer_deg * DEG * np.clip((t - 1.0) / rise, 0.0, 1.0)
    X = np.zeros((n, 4))
    for i in range(n - 1):
        X[i + 1] = Phi @ X[i] + Gam * d[i]
    xdot = X @ A.T + np.outer(d, B)
    scn = ev.SyntheticScenario('linear_step', T, u, steer=lambda _t: 0.0)
    return ev.TruthRun(t=t, v=X[:, 0], r=X[:, 1], q=X[:, 2], gamma=X[:, 3], u=np.full(n, u), steer=d,
                       ax=np.zeros(n), ay=xdot[:, 0] + u * X[:, 1], kappa=np.zeros((n, 5)), scenario=scn,
                       vehicle=p())


def errs(est, fr, tr):
    outs = [est.step(f) for f in fr]
    t = np.array([o.t for o in outs])
    return outs, np.degrees(np.array([o.hitch_angle for o in outs]) - np.interp(t, tr.t, tr.gamma))


# ==================================================================================================
def test_kinematic_observer_is_exact_on_kinematic_truth():
    """Yard turn (exact no-slip kinematics, up to 70° articulation): only sensor noise remains."""
    tr = nonlinear_truth('yard_turn')
    outs, e = errs(KinematicHitchObserver(p(), load_observer_config()), ev.make_frames(tr), tr)
    assert np.max(np.abs(np.degrees(tr.gamma))) > 60
    assert np.max(np.abs(e)) < 1.5 and np.sqrt(np.mean(e ** 2)) < 0.7
    assert all(o.mode == 'kinematic' for o in outs)
    assert not any(o.status & S.LOW_SPEED_KINEMATIC for o in outs)   # not a fallback for this one


def test_kinematic_observer_steady_state_is_the_kinematic_hitch_angle():
    """At highway speed in a steady curve it settles on the no-slip articulation for the measured
    yaw rate, which differs from the true one by the tire slip angles — the baseline's weakness."""
    tr = nonlinear_truth('steady_curve_70kph')
    fr = ev.make_frames(tr, ev.SensorNoise(yaw_rate_std=0.0, lateral_accel_std=0.0, handwheel_std=0.0,
                                           wheel_speed_std=0.0))
    outs, e = errs(KinematicHitchObserver(p(), load_observer_config()), fr, tr)
    u, r = tr.u[-1], tr.r[-1]
    # Kinematic articulation for yaw rate r at speed u: the tractor's no-slip steer tan δ = r·b_t/u.
    g_kin = kinematic_hitch_angle(p(), math.atan(r * p().tractor_wheelbase / u))
    assert outs[-1].hitch_angle == pytest.approx(g_kin, abs=0.02 * DEG)
    assert abs(e[-1]) > 0.05                                          # off the truth by the slip
    _, e_ekf = errs(HitchObserver(p(), load_observer_config()), fr, tr)
    assert np.sqrt(np.mean(e_ekf ** 2)) < 0.3 * np.sqrt(np.mean(e ** 2))


def test_linear_kf_is_accurate_on_linear_truth():
    tr = linear_truth()
    fr = ev.make_frames(tr)
    outs, e = errs(LinearHitchKF(p(), load_observer_config()), fr, tr)
    assert np.sqrt(np.mean(e ** 2)) < 0.03 and np.max(np.abs(e)) < 0.1
    assert all(o.mode == 'dynamic' for o in outs)
    # Its axle forces are C_i·α_i: in the steady state they sum to (m1 + m2)·Ay (noise-free run).
    quiet = ev.SensorNoise(yaw_rate_std=0.0, lateral_accel_std=0.0, longitudinal_accel_std=0.0,
                           handwheel_std=0.0, wheel_speed_std=0.0)
    outs, _ = errs(LinearHitchKF(p(), load_observer_config()), ev.make_frames(tr, quiet), tr)
    o = outs[-1]
    assert sum(o.tire_forces) == pytest.approx((p().m1 + p().m2) * tr.ay[-1], rel=0.03)


def test_linear_kf_matrices_follow_speed():
    kf = LinearHitchKF(p(), load_observer_config(), speed_step=0.05)
    A20, _ = kf._matrices(20.0)
    A_same, _ = kf._matrices(20.04)
    assert A_same is A20
    A10, _ = kf._matrices(10.0)
    assert A10 != A20
    assert np.allclose(np.reshape(A10, (3, 4)), state_space(p(), 10.0)[0][:3])


def test_linear_kf_misses_saturation_the_ekf_models():
    """Locked drive axles on μ 0.3: the linear model has no saturation, the EKF has."""
    tr = nonlinear_truth('locked_drive_jackknife_mu03')
    fr = ev.make_frames(tr)
    t = np.array([f.t for f in fr])
    small = np.abs(np.interp(t, tr.t, tr.gamma)) < 10 * DEG
    _, e_lin = errs(LinearHitchKF(p(), load_observer_config()), fr, tr)
    _, e_ekf = errs(HitchObserver(p(), load_observer_config()), fr, tr)
    assert np.sqrt(np.mean(e_ekf[small] ** 2)) < 0.5 * np.sqrt(np.mean(e_lin[small] ** 2))


@pytest.mark.parametrize('cls', [KinematicHitchObserver, LinearHitchKF])
def test_baselines_share_the_robustness(cls):
    tr = nonlinear_truth('brake_in_turn_abs_mu055')
    noise = ev.SensorNoise(dropout_prob=0.05, nan_prob=0.05, stale_prob=0.05, outlier_prob=0.01, seed=3)
    est = cls(p(), load_observer_config())
    for j in (None, object(), SensorFrame(t=math.nan)):
        assert est.step(j).status & S.TIME_INVALID
    flags = 0
    for f in ev.make_frames(tr, noise):
        o = est.step(f)
        flags |= o.status
        json.dumps(o.as_dict(), allow_nan=False)
        assert math.isfinite(o.hitch_angle) and not o.status & S.INTERNAL_ERROR
        P = est.covariance
        assert np.array_equal(P, P.T) and np.linalg.eigvalsh(P).min() > 0
    assert flags & S.YAW_RATE_MISSING and flags & S.YAW_RATE_STALE
    # The kinematic model needs only r: without it r follows from the steer (no-slip), flagged as
    # YAW_RATE_MISSING; 'predict-only' exists only for the filter.
    assert bool(flags & S.PREDICT_ONLY) == (cls is LinearHitchKF)


@pytest.mark.parametrize('cls', [KinematicHitchObserver, LinearHitchKF])
def test_baselines_warn_with_the_trend_predictor(cls):
    est = cls(p(), load_observer_config())
    assert est.config.warning.prediction == 'trend'
    tr = nonlinear_truth('locked_drive_jackknife_mu055')
    levels = [est.step(f).warning for f in ev.make_frames(tr)]
    assert WarningLevel.WARNING in levels

"""Hitch-angle EKF (jackknife_ros.observer.ekf.HitchObserver): accuracy on synthetic truth, robustness to bad
input, gating, covariance health, low-speed mode, divergence handling and model-error sensitivity
(its configuration file: test_observer_config.py).

Truth comes from :mod:`jackknife_ros.evaluation.scoring` (the nonlinear observer model integrated at 1 ms,
or exact no-slip kinematics for the yard turn, sampled at 100 Hz with 10 Hz low-passed noise). The
end-to-end numbers against the truck plant are in the evaluation, not here.
"""
from __future__ import annotations

import copy
import json
import math
from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest

from jackknife_ros.common.config import ConfigError
from jackknife_ros.evaluation import scoring as ev
from jackknife_ros.observer.config import ObserverConfig, load_observer_config
from jackknife_ros.observer.ekf import HitchObserver
from jackknife_ros.observer.output import ObserverStatus
from jackknife_ros.observer.sensor_frame import SensorFrame
from jackknife_ros.observer.warning import WarningLevel
from jackknife_ros.vehicle.params import load_vehicle

DEG = math.pi / 180.0
S = ObserverStatus


@lru_cache(maxsize=None)
def vehicle(name: str = 'half_gvw'):
    return load_vehicle(name)


@lru_cache(maxsize=None)
def truth(name: str, truth_vehicle: str = 'half_gvw', payload: float = 1.0) -> ev.TruthRun:
    p = vehicle(truth_vehicle)
    if payload != 1.0:
        p = ev.scale_trailer_payload(p, payload)
    return ev.simulate_truth(ev.scenario_library(vehicle(truth_vehicle))[name], p)


def frames(name: str, noise: ev.SensorNoise = ev.SensorNoise(), **kw) -> list[SensorFrame]:
    return ev.make_frames(truth(name, **kw), noise)


def run(fr, cfg: ObserverConfig | None = None, p=None, mu: float | None = None):
    obs = HitchObserver(p or vehicle(), cfg or load_observer_config())
    if mu is not None:
        obs.set_friction(mu)
    return obs, [obs.step(f) for f in fr]


def errors_deg(outs, tr: ev.TruthRun, t_from: float = 0.0) -> np.ndarray:
    t = np.array([o.t for o in outs])
    g = np.array([o.hitch_angle for o in outs])
    e = np.degrees(g - np.interp(t, tr.t, tr.gamma))
    return e[t >= t_from]


# -- accuracy on synthetic truth -------------------------------------------------------------------
#: (scenario, RMS bound °, max bound °) — measured 0.04–0.10° RMS, 0.09–0.21° max (0.01–0.07° RMS without wheel q).
LINEAR_RUNS = [('sine_2deg_60kph', 0.1, 0.3), ('step_1deg_60kph', 0.1, 0.3), ('step_2deg_60kph', 0.1, 0.3),
               ('step_3deg_60kph', 0.15, 0.4), ('steady_curve_70kph', 0.15, 0.4),
               ('brake_in_turn_abs_mu055', 0.1, 0.3)]


@pytest.mark.parametrize('name, rms_max, abs_max', LINEAR_RUNS)
def test_hitch_angle_error_on_stable_runs(name, rms_max, abs_max):
    tr = truth(name)
    obs, outs = run(frames(name))
    e = errors_deg(outs, tr)
    assert np.all(np.isfinite(e))
    assert np.sqrt(np.mean(e ** 2)) < rms_max
    assert np.max(np.abs(e)) < abs_max
    # Dynamic throughout, except the end of a braked run's stop below the kinematic speed.
    exit_speed = load_observer_config().kinematic_speed_exit
    assert all(o.mode == 'dynamic' or (o.mode == 'kinematic' and o.speed < exit_speed)
               for o in outs) and obs.reinit_count == 0
    # The reported σ is honest: at least ~90 % of the errors within 3σ.
    std = np.degrees([o.hitch_angle_std for o in outs])
    assert np.mean(np.abs(e) <= 3 * std) > 0.9
    assert all(o.warning == WarningLevel.OK for o in outs)


def test_converges_from_a_wrong_initial_state():
    name = 'steady_curve_70kph'
    tr = truth(name)
    fr = frames(name)[300:]          # join in the middle of the curve (γ ≈ −4.6°, r ≈ 0.13 rad/s)
    cfg = replace(load_observer_config(), initial_state=(0.0, 0.0, 0.0, 3 * DEG))
    _, outs = run(fr, cfg)
    e = errors_deg(outs, tr)
    assert abs(e[0]) > 5.0                       # starts 7–8° off
    # γ is seen only through the trailer's tire forces, so the error decays with the trailer's
    # (lightly damped) yaw mode: measured < 1° after 1.5 s, < 0.3° after 5 s.
    assert np.max(np.abs(errors_deg(outs, tr, t_from=fr[0].t + 1.5))) < 1.2
    assert np.max(np.abs(errors_deg(outs, tr, t_from=fr[0].t + 5.0))) < 0.3


@pytest.mark.parametrize('name', ['locked_drive_jackknife_mu03', 'locked_drive_jackknife_mu055'])
def test_tracks_the_jackknife_while_small_and_warns_before_box_exit(name):
    """Divergence path only (no brake status in these frames): the shipped 0.25 s threshold warns
    before the exit; a 1.5 s one gives ≥ 0.2 s (the brake risk gives the early alarm on a bus)."""
    tr = truth(name)
    cfg = load_observer_config()
    _, outs = run(frames(name), replace(cfg, warning=replace(cfg.warning, caution_time_to_limit=1.5)))
    t = np.array([o.t for o in outs])
    tg = np.interp(t, tr.t, tr.gamma)
    e = np.degrees(np.array([o.hitch_angle for o in outs]) - tg)
    small = np.abs(tg) < 10 * DEG
    assert np.sqrt(np.mean(e[small] ** 2)) < 0.5           # measured 0.36° / 0.11°
    out_box = (np.abs(tr.gamma) > 8 * DEG) | (np.abs(tr.q) > 8 * DEG)
    t_exit = tr.t[np.argmax(out_box)]
    lv = np.array([int(o.warning) for o in outs])
    t_caution = t[np.argmax(lv >= 1)]
    assert lv.max() == WarningLevel.WARNING
    assert t_exit - t_caution >= 0.2       # measured 0.24 / 0.29 s (0.32 / 0.31 s before the locked axles slid)
    _, outs = run(frames(name), cfg)
    lv = np.array([int(o.warning) for o in outs])
    assert t_exit - t[np.argmax(lv >= 1)] > 0.04            # measured 0.06 s / 0.13 s (eq. 5.89: 0.14 / 0.15)


# -- bad input: predict-only with a status, never an exception -------------------------------------
def _clean(name='steady_curve_70kph'):
    return [copy.copy(f) for f in frames(name)]


@pytest.mark.parametrize('field, value, flag', [
    ('yaw_rate', math.nan, S.YAW_RATE_MISSING),
    ('yaw_rate', math.inf, S.YAW_RATE_MISSING),
    ('yaw_rate', 'garbage', S.YAW_RATE_MISSING),
    ('yaw_rate', None, S.YAW_RATE_MISSING),
    ('yaw_rate', 5.0, S.YAW_RATE_OUT_OF_RANGE),
    ('lateral_accel', -math.inf, S.LATERAL_ACCEL_MISSING),
    ('lateral_accel', 40.0, S.LATERAL_ACCEL_OUT_OF_RANGE),
])
def test_invalid_measurement_is_skipped_and_flagged(field, value, flag):
    fr = _clean()
    bad = range(500, 520)
    for i in bad:
        setattr(fr[i], field, value)
    _, outs = run(fr)
    _, ref = run(_clean())
    for i in bad:
        assert outs[i].status & flag, (i, outs[i].status_names)
        assert outs[i].nis_dof == 1           # the other measurement still used
    # 0.2 s on one measurement only: the estimate barely moves away from the clean run's.
    assert max(abs(outs[i].hitch_angle - ref[i].hitch_angle) for i in bad) < 0.1 * DEG


def test_whole_imu_missing_or_stale_is_predict_only():
    fr = _clean()
    for i in range(400, 430):
        fr[i].yaw_rate = fr[i].lateral_accel = math.nan
    for i in range(600, 630):
        fr[i].imu_stamp = fr[i].t - 0.2       # older than max_age (0.05 s)
    for i in range(700, 710):
        fr[i].imu_stamp = fr[i].t + 0.1       # from the future
    tr = truth('steady_curve_70kph')
    _, outs = run(fr)
    for i in list(range(400, 430)) + list(range(600, 630)) + list(range(700, 710)):
        assert outs[i].mode == 'predict_only' and outs[i].status & S.PREDICT_ONLY
        assert math.isnan(outs[i].nis) and outs[i].nis_dof == 0
    for i in range(600, 630):
        assert outs[i].status & S.YAW_RATE_STALE and outs[i].status & S.LATERAL_ACCEL_STALE
    # Prediction alone keeps the estimate on the truth (same model) and σ grows while predicting.
    assert np.max(np.abs(errors_deg(outs, tr))) < 0.3
    assert outs[429].hitch_angle_std > outs[399].hitch_angle_std
    assert outs[440].mode == 'dynamic'


def test_garbage_frames_never_raise():
    fr = _clean()
    junk = [None, object(), 'frame', SensorFrame(t=math.nan), SensorFrame(t=fr[10].t)]   # last: repeated time
    weird = copy.copy(fr[20])
    weird.wheel_speed = np.array([1.0, 2.0])          # wrong length
    weird2 = copy.copy(fr[21])
    weird2.wheel_speed = 'fast'
    weird3 = copy.copy(fr[22])
    weird3.handwheel_angle = math.nan
    weird3.steering_stamp = 'yesterday'
    obs = HitchObserver(vehicle(), load_observer_config())
    outs = [obs.step(f) for f in fr[:11]]
    for j in junk:
        o = obs.step(j)
        assert o.status & S.TIME_INVALID and 'ignored' in o.diagnostic
        json.dumps(o.as_dict(), allow_nan=False)
    for f in fr[11:20] + [weird, weird2, weird3] + fr[23:200]:
        o = obs.step(f)
        outs.append(o)
        json.dumps(o.as_dict(), allow_nan=False)
    assert outs[-1].mode == 'dynamic' and math.isfinite(outs[-1].hitch_angle)
    flagged = outs[11 + 9:11 + 12]
    assert flagged[0].status & S.SPEED_DEAD_RECKONING        # no wheel speeds: speed from ax
    assert flagged[1].status & S.SPEED_DEAD_RECKONING
    assert flagged[2].status & S.STEER_HELD and not flagged[2].status & S.STEER_LOST


def test_steer_and_speed_loss_escalate():
    fr = _clean()
    for f in fr[300:450]:
        f.handwheel_angle = math.nan
        f.wheel_speed = np.full(10, np.nan)
    _, outs = run(fr)
    # The hand wheel is replaced by the steer the yaw rate implies; the speed is dead-reckoned from
    # a_x with the bias learned beforehand, and SPEED_LOST waits for its σ to pass the limit.
    for o in outs[301:450]:
        assert o.status & S.STEER_HELD and o.status & S.STEER_FROM_YAW_RATE and not o.status & S.STEER_LOST
        assert o.status & S.SPEED_DEAD_RECKONING and o.status & S.WHEEL_SPEED_FAULT
        assert {f.channel for f in o.sensor_faults} >= {'wheel_L1', 'wheel_R1', 'wheel_L2', 'wheel_R2'}
    assert not outs[449].status & S.SPEED_LOST
    assert abs(outs[449].speed - 70 / 3.6) < 0.2          # dead-reckoned from ax for 1.5 s
    assert abs(outs[449].steer - outs[299].steer) < 0.1 * abs(outs[299].steer)
    assert not outs[460].status & (S.STEER_HELD | S.SPEED_DEAD_RECKONING | S.WHEEL_SPEED_FAULT)
    assert all(math.isfinite(o.hitch_angle) for o in outs)


def test_speed_lost_when_dead_reckoning_grows_too_uncertain():
    """Neither wheels nor accelerometer: the speed's σ grows with the unknown deceleration and
    passes the limit within a second; the flag clears once the wheels are back."""
    fr = _clean()
    for f in fr[300:450]:
        f.longitudinal_accel = math.nan
        f.wheel_speed = np.full(10, np.nan)
    _, outs = run(fr)
    lost = [bool(o.status & S.SPEED_LOST) for o in outs]
    assert not any(lost[:300]) and lost[440] and not any(lost[470:])


def test_no_speed_ever_is_uninitialised_not_a_guess():
    fr = _clean()[:50]
    for f in fr:
        f.wheel_speed = np.full(10, np.nan)
    _, outs = run(fr)
    assert all(o.mode == 'uninitialised' and o.status & S.NOT_INITIALISED for o in outs)
    assert all(math.isnan(o.hitch_angle) for o in outs)


def test_time_gap_reinitialises_with_diagnostic():
    fr = _clean()
    fr = fr[:300] + fr[400:]          # 1 s of frames lost
    tr = truth('steady_curve_70kph')
    obs, outs = run(fr)
    o = outs[300]
    assert o.status & S.TIME_GAP and o.status & S.REINITIALISED and 'gap' in o.diagnostic
    assert np.max(np.abs(errors_deg(outs[300:], tr, t_from=fr[300].t + 1.5))) < 0.3


# -- NIS gating and covariance health --------------------------------------------------------------
def test_nis_gate_rejects_an_injected_outlier_and_reports_it():
    fr = _clean()
    _, ref = run(_clean())
    fr[500].yaw_rate += 0.06            # 3.4°/s spike, 10 σ: below the signal checks' jump test
    _, outs = run(fr)
    o = outs[500]
    assert not o.status & S.YAW_RATE_FAULT
    assert o.status & S.YAW_RATE_REJECTED and o.nis > load_observer_config().gate_nis
    assert not ref[500].status & S.YAW_RATE_REJECTED
    assert abs(o.hitch_angle - ref[500].hitch_angle) < 1e-3 * DEG
    assert abs(o.yaw_rate_est - ref[500].yaw_rate_est) < 0.01
    # Without the gate the same spike drags the estimate (so the test can tell the difference).
    _, ungated = run(fr, replace(load_observer_config(), gate_nis=1e9))
    assert abs(ungated[500].yaw_rate_est - ref[500].yaw_rate_est) > 0.01


def test_a_spike_no_gyro_can_make_never_reaches_the_filter():
    fr = _clean()
    _, ref = run(_clean())
    fr[500].yaw_rate += 0.3             # 17°/s in one 10 ms frame
    _, outs = run(fr)
    o = outs[500]
    assert o.status & S.YAW_RATE_FAULT and not o.status & S.YAW_RATE_REJECTED
    assert [f.channel for f in o.sensor_faults] == ['yaw_rate'] and o.sensor_faults[0].fmi == 10
    assert abs(o.hitch_angle - ref[500].hitch_angle) < 1e-3 * DEG
    assert not outs[501].status & S.YAW_RATE_FAULT      # back the next frame


def test_random_outliers_are_rejected_not_followed():
    tr = truth('sine_2deg_60kph')
    noise = ev.SensorNoise(outlier_prob=0.02, outlier_size=0.3, seed=7)
    _, outs = run(ev.make_frames(tr, noise))
    # 17°/s outliers (~2 % of 1200 frames): stopped by the signal checks (a step no gyro makes)
    # before the NIS gate; where two or three come close together the gyro is briefly declared
    # erratic (not used for 0.5 s), which costs some clean frames too.
    rejected = sum(bool(o.status & (S.YAW_RATE_REJECTED | S.YAW_RATE_FAULT)) for o in outs)
    assert 10 <= rejected <= 0.15 * len(outs)
    # Rejected outliers count at most the gate value in the divergence monitor: no false re-init.
    assert not any(o.status & S.REINITIALISED for o in outs)
    assert np.sqrt(np.mean(errors_deg(outs, tr) ** 2)) < 0.1


def test_covariance_stays_symmetric_positive_definite_under_faults():
    tr = truth('brake_in_turn_abs_mu055')
    noise = ev.SensorNoise(dropout_prob=0.05, nan_prob=0.05, stale_prob=0.05, outlier_prob=0.01, seed=3)
    obs = HitchObserver(vehicle(), load_observer_config())
    worst = math.inf
    for f in ev.make_frames(tr, noise):
        o = obs.step(f)
        P = obs.covariance
        assert np.array_equal(P, P.T)
        worst = min(worst, np.linalg.eigvalsh(P).min())
        assert not o.status & S.INTERNAL_ERROR
        assert math.isfinite(o.hitch_angle)
    assert worst > 0.0


def test_long_predict_only_stretch_stays_bounded_and_capped():
    fr = _clean()
    for f in fr[200:]:
        f.yaw_rate = f.lateral_accel = math.nan
    obs, outs = run(fr)
    # The model is stable, so prediction alone settles at a finite σ (no blow-up) ...
    stds = np.array([o.hitch_angle_std for o in outs[200:]])
    assert np.all(np.isfinite(stds)) and stds[-1] > stds[0] and stds[-1] < 0.35
    # ... and with tight caps the caps hold and P stays positive definite.
    cfg = replace(load_observer_config(), initial_std=(0.1, 0.01, 0.01, 0.01), max_std=(0.12, 0.012, 0.02, 0.012))
    obs, outs = run(fr, cfg)
    assert outs[-1].status & S.COVARIANCE_CAPPED
    assert np.all(np.diag(obs.covariance) <= np.array(cfg.max_std) ** 2 * (1 + 1e-9))
    assert np.linalg.eigvalsh(obs.covariance).min() > 0


# -- low speed and divergence ----------------------------------------------------------------------
def test_yard_turn_runs_the_kinematic_model():
    tr = truth('yard_turn')
    _, outs = run(frames('yard_turn'))
    assert all(o.mode == 'kinematic' and o.status & S.LOW_SPEED_KINEMATIC for o in outs)
    assert np.max(np.abs(np.degrees(tr.gamma))) > 60        # large, controlled articulation
    e = errors_deg(outs, tr)
    assert np.max(np.abs(e)) < 1.5                          # measured 0.8° at 70°
    assert all(o.warning == WarningLevel.OK and o.status & S.WARNING_DISARMED for o in outs)


def test_mode_switch_has_hysteresis():
    """Accelerate through the switch speeds with noise on the wheel speeds: one switch, no chatter."""
    p = vehicle()
    c = load_observer_config()   # from 1 m/s below the entry speed to 1 m/s above the exit speed
    start, end = c.kinematic_speed_enter - 1.0, c.kinematic_speed_exit + 1.0
    scn = ev.SyntheticScenario('accel', (end - start) / 0.6, start, steer=lambda t: 0.0, accel=lambda t: 0.6)
    fr = ev.make_frames(ev.simulate_truth(scn, p), ev.SensorNoise(wheel_speed_std=0.3, seed=2))
    _, outs = run(fr)
    modes = [o.mode for o in outs]
    switches = sum(a != b for a, b in zip(modes, modes[1:]) if 'predict_only' not in (a, b))
    assert modes[0] == 'kinematic' and modes[-1] == 'dynamic' and switches == 1
    first_dyn = next(o for o in outs if o.mode == 'dynamic')
    assert first_dyn.speed > load_observer_config().kinematic_speed_exit


def test_a_gyro_that_jumps_is_isolated_not_followed():
    """A gyro that jumps by 0.1 rad/s (a failed sensor) is flagged in the frame it jumps and kept out
    (it disagrees with the steer axle's wheel speeds): the estimate goes on from Ay alone."""
    fr = _clean()
    _, ref = run(_clean())
    for f in fr[300:]:
        f.yaw_rate += 0.1
    obs, outs = run(fr)
    assert all(o.status & S.YAW_RATE_FAULT for o in outs[300:])
    assert not any(o.status & S.DIVERGENCE for o in outs) and obs.reinit_count == 0
    assert max(abs(a.hitch_angle - b.hitch_angle) for a, b in zip(outs, ref)) < 0.3 * DEG


def test_sustained_inconsistency_reinitialises_with_diagnostic():
    """Without the sensor checks, the same failed gyro fails the NIS gate on every sample: the filter
    declares divergence, re-initialises from the measurements and says why."""
    fr = _clean()
    for f in fr[300:]:
        f.yaw_rate += 0.1
    cfg = replace(load_observer_config(), sensor_checks=replace(load_observer_config().sensor_checks, enabled=False))
    obs, outs = run(fr, cfg)
    div = [o for o in outs if o.status & S.DIVERGENCE]
    assert div, 'no divergence detected'
    assert div[0].status & S.REINITIALISED and 'divergence' in div[0].diagnostic
    assert obs.reinit_count >= 1 and obs.last_reinit_reason
    assert div[0].t < fr[300].t + 1.5
    assert all(math.isfinite(o.hitch_angle) for o in outs)


def test_internal_error_is_caught_and_reported(monkeypatch):
    obs = HitchObserver(vehicle(), load_observer_config())
    fr = _clean()
    for f in fr[:100]:
        obs.step(f)

    def boom(*a, **k):
        raise ZeroDivisionError('injected')
    monkeypatch.setattr(obs, '_ekf_step', boom)
    o = obs.step(fr[100])
    assert o.status & S.INTERNAL_ERROR and 'injected' in o.diagnostic
    monkeypatch.undo()
    assert obs.step(fr[101]).mode in ('dynamic', 'predict_only')


# -- model error: payload and friction -------------------------------------------------------------
@pytest.mark.parametrize('truth_vehicle, payload, rms_max, abs_max', [
    ('half_gvw', 0.7, 0.5, 1.0), ('half_gvw', 1.3, 0.5, 1.0), ('empty', 1.0, 1.0, 2.0)])
def test_wrong_payload_still_bounded(truth_vehicle, payload, rms_max, abs_max):
    """The observer assumes half GVW; the truth carries 30 % less or more trailer mass (target:
    ≤ 0.5° RMS), or no payload at all (60 % less trailer mass: bounded, not within target)."""
    for name in ('steady_curve_70kph', 'brake_in_turn_abs_mu055'):
        tr = truth(name, truth_vehicle, payload)
        _, outs = run(ev.make_frames(tr, ev.SensorNoise()))
        e = errors_deg(outs, tr)
        assert np.sqrt(np.mean(e ** 2)) < rms_max and np.max(np.abs(e)) < abs_max, (name, payload)


@pytest.mark.parametrize('mu_assumed, rms_max', [(0.3, 4.0), (0.45, 0.5), (0.7, 0.5), (0.9, 0.5)])
def test_wrong_friction_still_bounded(mu_assumed, rms_max):
    """True μ 0.55. Assuming μ far too low (0.3) costs most: the model then saturates the tires
    at the braking slips, which the measurements only partly correct. Since the slip derating
    follows the friction similarity (a slip ratio on μ 0.3 is read as 1.8× that on 0.55) this costs
    3.6° RMS (was 0.89°): the online friction estimate's lower bound (the friction in use) lifts
    the assumed μ only to about 0.42 in this ABS-free synthetic run, a known limit (issue #10)."""
    tr = truth('brake_in_turn_abs_mu055')
    _, outs = run(ev.make_frames(tr, ev.SensorNoise()), mu=mu_assumed)
    e = errors_deg(outs, tr)
    assert np.sqrt(np.mean(e ** 2)) < rms_max and np.max(np.abs(e)) < 3 * rms_max


def test_outputs_are_json_and_complete():
    _, outs = run(_clean()[:800])
    d = outs[-1].as_dict()
    json.dumps(d, allow_nan=False)
    for k in ('hitch_angle', 'hitch_rate', 'hitch_angle_std', 'hitch_rate_std', 'lateral_velocity',
              'tire_forces', 'nis', 'status_names', 'mode', 'warning', 'time_to_limit'):
        assert k in d
    assert len(d['tire_forces']) == 5 and all(isinstance(x, float) for x in d['tire_forces'])
    # Tire forces in a steady left turn: all axles push left (ISO y), total ≈ (m1 + m2)·Ay.
    p = vehicle()
    assert sum(d['tire_forces']) == pytest.approx((p.m1 + p.m2) * truth('steady_curve_70kph').ay[7990], rel=0.05)


def test_locked_wheels_while_moving_are_not_standstill():
    """All wheels locked on a sliding rig: wheel speeds read ~0, but the dead-reckoned speed does
    not, so the gyro bias must not learn the real yaw rate."""
    fr = _clean()
    rng = np.random.default_rng(1)
    for k, f in enumerate(fr[300:600]):
        f.wheel_speed = np.where(np.isfinite(f.wheel_speed), 0.0, np.nan)
        # A real accelerometer is noisy, and the rig's deceleration builds up over 0.2 s.
        f.longitudinal_accel = -2.0 * min(1.0, k / 20) + 0.05 * rng.standard_normal()
    obs, outs = run(fr)
    assert not any(o.status & (S.STANDSTILL | S.GYRO_BIAS_LEARNING) for o in outs[300:600])
    assert abs(obs.inputs.gyro_bias) < 0.002        # not the sliding rig's ~0.1 rad/s yaw rate
    assert outs[599].speed == pytest.approx(70 / 3.6 - 2.0 * 2.9, abs=0.3)


def test_gyro_bias_is_learned_at_a_real_standstill():
    p = vehicle()
    scn = ev.SyntheticScenario('parked', 8.0, 0.0, steer=lambda t: 0.0, min_speed=0.0, kinematic=True)
    tr = ev.simulate_truth(scn, p)
    fr = ev.make_frames(tr, ev.SensorNoise(yaw_rate_bias=0.01, wheel_speed_std=0.005, seed=5))
    obs, outs = run(fr)
    assert outs[-1].status & S.STANDSTILL and outs[-1].status & S.GYRO_BIAS_LEARNING
    assert obs.inputs.gyro_bias == pytest.approx(0.01, abs=0.003)


def test_hitch_estimate_beyond_the_physical_limit_reinitialises():
    fr = _clean()
    obs = HitchObserver(vehicle(), load_observer_config())
    for f in fr[:300]:
        obs.step(f)
    obs.x = obs.x[:3] + (2.0,)           # 115°: a lost filter
    o = obs.step(fr[300])
    assert o.status & S.DIVERGENCE and 'physical limit' in o.diagnostic
    assert abs(o.hitch_angle) < 0.5


def test_slip_trend_predicts_a_locking_drive_axle_before_it_locks():
    # Mid-curve state of the observer; the drive tandem's slip is still small (−0.05) but falling
    # at 3/s (a wheel on its way to lock). Held slips predict the rig stays inside the box; the
    # trend extrapolation predicts the box exit within the horizon. An ABS-like slow drift below
    # slip_trend_min_rate is not extrapolated.
    cfg = load_observer_config()
    obs, outs = run(frames('steady_curve_70kph'), cfg)
    assert obs.mode == 'dynamic'
    kap = (0.0, -0.05, -0.05, 0.0, 0.0)
    o = outs[-1]
    ay = o.speed * o.yaw_rate_est
    args = (2.5, o.steer, o.speed, -2.0, 0.0, ay, kap, obs.friction)
    held = obs._predict_time_to_limit(*args)
    locking = obs._predict_time_to_limit(*args, (0.0, -3.0, -3.0, 0.0, 0.0))
    assert held == math.inf
    assert 0.0 < locking < 2.5
    drift = obs._predict_time_to_limit(*args, (0.0, -0.3, -0.3, 0.0, 0.0))
    assert drift == math.inf


def test_prediction_inflection_rejects_a_settling_trajectory_outside_the_box():
    # Mid-curve, the steer doubled and held: the model's hitch angle moves to a new steady state
    # beyond the 8° box, its |q| peaking on the way (a stable, inflected response). That is no
    # predicted box exit: the inflection test ends the prediction, and without it (fraction 0) the
    # crossing of the angle limit with |q| already falling does not count either. The same steer
    # with the drive axle locked diverges and is predicted to leave the box.
    cfg = load_observer_config()
    obs, outs = run(frames('steady_curve_70kph'), cfg)
    o = outs[-1]
    args = (2.5, 2.0 * o.steer, o.speed, 0.0, 0.0, o.speed * o.yaw_rate_est, (0.0,) * 5, obs.friction)
    assert cfg.prediction_inflection_fraction > 0
    assert obs._predict_time_to_limit(*args) == math.inf
    obs.config = replace(cfg, prediction_inflection_fraction=0.0)
    assert obs._predict_time_to_limit(*args) == math.inf
    locked = args[:6] + ((0.0, -1.0, -1.0, 0.0, 0.0), obs.friction)
    assert 0.0 < obs._predict_time_to_limit(*locked) < 1.0


@pytest.mark.parametrize('p, stiffness_ratio', [(1.0, 1.0), (0.0, 0.3 / 0.55)])
def test_friction_slip_exponent_sets_how_the_tire_curve_scales_with_mu(p, stiffness_ratio):
    # F(α; μ) = (μ/μ_ref)·F(α·(μ_ref/μ)^p): the peak force scales with μ either way; the cornering
    # stiffness (small-α slope) is kept with p = 1 and scales with μ with p = 0 (eq. 5.90).
    from jackknife_ros.observer.model_kernel import TireCoefficientCache, _Kernel
    p_ = vehicle()
    cache = TireCoefficientCache(p_, 0.05, True, friction_slip_exponent=p)
    K = _Kernel(p_)
    u = 20.0

    def steer_axle_force(delta: float, mu: float) -> float:
        return K.forces(0.0, 0.0, 0.0, 0.0, delta, u, cache.coefficients(0.0, 0.0, (0.0,) * 5, mu))[0]
    small = 1e-4
    assert steer_axle_force(small, 0.3) / steer_axle_force(small, 0.55) == pytest.approx(stiffness_ratio, rel=1e-3)
    peak = {mu: max(abs(steer_axle_force(a * DEG, mu)) for a in range(1, 40)) for mu in (0.3, 0.55)}
    assert peak[0.3] / peak[0.55] == pytest.approx(0.3 / 0.55, rel=0.02)


# -- low-observability regime (every axle locked) --------------------------------------------------
def _all_locked_frames(lock_at: float = 3.0):
    """A steady curve at 60 km/h, then every axle (trailer included) locks at ``lock_at``: the truth
    is the observer's own model, so only the regime logic is under test."""
    p = vehicle()
    scn = ev.SyntheticScenario(
        'all_locked', 7.0, 60 / 3.6, steer=lambda t: 0.02 * min(1.0, t / 1.0),
        accel=lambda t: -2.0 if t >= lock_at else 0.0,
        # Wheels lock over 0.1 s (a braked wheel's spin-down), not in one frame.
        kappa=lambda t: (-min(1.0, (t - lock_at) / 0.1),) * 5 if t >= lock_at else (0.0,) * 5, mu=0.55,
        stable=True)
    tr = ev.simulate_truth(scn, p)
    return tr, ev.make_frames(tr, ev.SensorNoise(seed=3))


def test_all_axles_locked_is_flagged_and_freezes_the_warning():
    tr, fr = _all_locked_frames()
    obs, outs = run(fr)
    t = np.array([o.t for o in outs])
    low = np.array([bool(o.status & S.LOW_OBSERVABILITY) for o in outs])
    assert not low[t < 3.0].any()
    # Entered once the low-passed slips (0.15 s) pass lock_slip_enter, and held to the end.
    assert low[(t > 3.5) & (t < 6.5) & np.array([o.mode == 'dynamic' for o in outs])].all()
    i0 = int(np.argmax(low))
    assert 3.0 < t[i0] < 3.5
    lv = {int(o.warning) for o in outs[i0:] if o.mode == 'dynamic'}
    assert lv == {int(outs[i0].warning)}, 'warning level must be frozen while unobservable'
    # The hitch rate decays (time constant 0.1 s) and the articulation is held, σ_γ grows.
    late = [o for o in outs if 4.0 < o.t < 6.0 and o.mode == 'dynamic']
    assert max(abs(o.hitch_rate) for o in late) < math.radians(1.0)
    assert max(abs(o.hitch_angle - outs[i0].hitch_angle) for o in late) < math.radians(2.0)
    assert late[-1].hitch_angle_std > outs[i0].hitch_angle_std


def test_low_observability_off_restores_the_plain_filter():
    tr, fr = _all_locked_frames()
    cfg = replace(load_observer_config(), low_observability=False)
    _, outs = run(fr, cfg)
    assert not any(o.status & S.LOW_OBSERVABILITY for o in outs)


def test_unmeasured_trailer_slip_never_counts_as_locked():
    tr, fr = _all_locked_frames()
    for f in fr:
        f.wheel_speed = np.where(np.arange(10) >= 6, np.nan, f.wheel_speed)
    _, outs = run(fr)
    assert any(o.status & S.TRAILER_SLIP_UNKNOWN for o in outs)
    assert not any(o.status & S.LOW_OBSERVABILITY for o in outs)


@pytest.mark.parametrize('name', ['brake_in_turn_abs_mu055', 'locked_drive_jackknife_mu03'])
def test_abs_cycling_or_a_locked_drive_axle_alone_is_not_low_observability(name):
    """ABS slip cycles, or the drive axle locking while the trailer rolls (the tractor jackknife
    the warning exists for), leave γ observable: no flag, the warning stays live."""
    _, outs = run(frames(name))
    assert not any(o.status & S.LOW_OBSERVABILITY for o in outs)


@pytest.mark.parametrize('text', ['observability:\n  lock_slip_enter: 0.3\n  lock_slip_exit: 0.3\n',
                                  'observability:\n  lock_slip_enter: 1.5\n',
                                  'observability:\n  hitch_rate_time_constant: 0\n'])
def test_low_observability_config_is_checked(text):
    import yaml

    with pytest.raises(ConfigError) as ei:
        ObserverConfig.from_mapping(yaml.safe_load(text), 'x.yaml')
    assert 'observability.' in str(ei.value)

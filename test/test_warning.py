"""Phase-plane jackknife warning (jackknife_ros.observer.warning): levels, hysteresis, latching and release,
low-speed disarming, freezing on invalid estimates, and the time-to-limit extrapolation.

The warning is driven here with prescribed (γ, q, q̇) trajectories so each rule is tested on its
own; the end-to-end behaviour with the EKF is in test_ekf.py and the evaluation.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from jackknife_ros.common.config import ConfigError
from jackknife_ros.observer.warning import (
    JackknifeWarning,
    WarningConfig,
    WarningLevel,
    trend_time_to_limit,
)

DEG = math.pi / 180.0
OK, CAUTION, WARNING = WarningLevel.OK, WarningLevel.CAUTION, WarningLevel.WARNING
DT = 0.01


def drive(w: JackknifeWarning, t: np.ndarray, g: np.ndarray, q: np.ndarray, qd: np.ndarray,
          speed=20.0, valid=True) -> list[WarningLevel]:
    sp = np.broadcast_to(np.asarray(speed, dtype=float), t.shape)
    va = np.broadcast_to(np.asarray(valid), t.shape)
    return [w.update(float(ti), float(gi), float(qi), float(ai), float(si), bool(vi))
            for ti, gi, qi, ai, si, vi in zip(t, g, q, qd, sp, va)]


def exp_divergence(t0: float = 1.0, tau: float = 0.4, g0: float = -0.3 * DEG, T: float = 4.0):
    """γ = g0·exp((t − t0)/τ) after t0 (a jackknife's unstable mode), 0 before."""
    t = np.arange(0.0, T, DT)
    s = np.where(t >= t0, np.exp((t - t0) / tau), 0.0)
    return t, g0 * s, g0 * s / tau, g0 * s / tau ** 2


def first(levels, level, t):
    idx = [i for i, lv in enumerate(levels) if lv >= level]
    return t[idx[0]] if idx else None


def transitions(levels) -> int:
    return sum(a != b for a, b in zip(levels, levels[1:]))


# ==================================================================================================
def test_quiet_driving_stays_ok():
    """Stable steering: a damped hitch oscillation well inside the box."""
    t = np.arange(0, 10, DT)
    g = 2.5 * DEG * np.exp(-0.3 * t) * np.sin(2 * np.pi * 0.5 * t)     # |q| ≤ 7.9°/s
    q = np.gradient(g, DT)
    qd = np.gradient(q, DT)
    w = JackknifeWarning()
    assert set(drive(w, t, g, q, qd)) == {OK}


def test_steady_articulation_near_the_limit_is_not_a_caution():
    """A steady γ of 7.5° (inside the 8° box) with q = 0 is not diverging."""
    t = np.arange(0, 5, DT)
    w = JackknifeWarning()
    assert set(drive(w, t, np.full_like(t, -7.5 * DEG), np.zeros_like(t), np.zeros_like(t))) == {OK}


def test_divergence_gives_caution_before_warning():
    t, g, q, qd = exp_divergence()
    w = JackknifeWarning(WarningConfig(caution_time_to_limit=1.5))
    lv = drive(w, t, g, q, qd)
    t_exit = t[np.argmax((np.abs(g) > 8 * DEG) | (np.abs(q) > 8 * DEG))]
    tc, tw = first(lv, CAUTION, t), first(lv, WARNING, t)
    assert tc is not None and tw is not None
    assert tc < tw
    # CAUTION when the extrapolated time to the box is ≤ 1.5 s (+ 50 ms confirmation); the trend
    # extrapolation underestimates exponential growth, so the lead is shorter than 1.5 s but real.
    assert 0.3 < t_exit - tc < 1.6
    assert 0.0 <= tw - t_exit <= 0.03                 # 15 ms confirmation, one frame of rounding
    assert w.reason == 'hitch state outside the safe box'


def test_warning_needs_confirmation_one_sample_is_not_enough():
    t = np.arange(0, 2, DT)
    g = np.full_like(t, 2 * DEG)
    g[100] = 9 * DEG                               # a single 10 ms excursion
    w = JackknifeWarning()
    assert WARNING not in drive(w, t, g, np.zeros_like(t), np.zeros_like(t))
    g[100:103] = 9 * DEG                           # 30 ms: confirmed
    w = JackknifeWarning()
    assert WARNING in drive(w, t, g, np.zeros_like(t), np.zeros_like(t))


def test_warning_hold_and_release_with_hysteresis():
    """Out for 0.2 s, then back at 7° (inside the box, outside the 75 % release box): held; at 5°
    (inside the release box) for warning_release_time: released to OK, not before min hold."""
    c = WarningConfig()
    t = np.arange(0, 8, DT)
    g = np.where(t < 1.0, 2.0, np.where(t < 1.2, 9.0, np.where(t < 4.0, 7.0, 5.0))) * DEG
    w = JackknifeWarning(c)
    lv = drive(w, t, g, np.zeros_like(t), np.zeros_like(t))
    t_warn = first(lv, WARNING, t)
    assert t_warn == pytest.approx(1.0 + c.warning_confirm_time, abs=0.011)
    held = [lv[i] for i in range(len(t)) if t_warn <= t[i] < 4.0]
    assert set(held) == {WARNING}                  # 7° is not inside the release box (6°)
    t_rel = next(t[i] for i in range(len(t)) if t[i] > t_warn and lv[i] != WARNING)
    assert t_rel == pytest.approx(4.0 + c.warning_release_time, abs=0.011)
    assert lv[-1] == OK and transitions(lv) == 2


def test_warning_min_hold():
    c = WarningConfig()
    t = np.arange(0, 6, DT)
    g = np.where((t >= 1.0) & (t < 1.1), 9.0, 1.0) * DEG    # out 0.1 s, then deep inside at once
    lv = drive(JackknifeWarning(c), t, g, np.zeros_like(t), np.zeros_like(t))
    t_warn = first(lv, WARNING, t)
    t_rel = next(t[i] for i in range(len(t)) if t[i] > t_warn and lv[i] != WARNING)
    assert t_rel - t_warn == pytest.approx(c.warning_min_hold, abs=0.011)


def test_latched_warning_stays_until_standstill_or_reset():
    c = replace(WarningConfig(), latch_warning=True)
    t = np.arange(0, 10, DT)
    g = np.where((t >= 1.0) & (t < 1.5), 9.0, 1.0) * DEG
    speed = np.where(t < 8.0, 20.0, 0.2)
    w = JackknifeWarning(c)
    lv = drive(w, t, g, np.zeros_like(t), np.zeros_like(t), speed)
    assert all(lv[i] == WARNING for i in range(len(t)) if 1.1 <= t[i] < 8.0)
    assert lv[-1] == OK and w.reason == 'standstill'
    w2 = JackknifeWarning(c)
    drive(w2, t[:200], g[:200], np.zeros(200), np.zeros(200))
    assert w2.level == WARNING
    w2.reset()
    assert w2.level == OK


def test_caution_hysteresis_does_not_chatter():
    """A trajectory whose time to limit wobbles around the 1.5 s entry threshold: one CAUTION, held
    (the keep threshold is 2.5 s), no toggling."""
    c = WarningConfig(caution_time_to_limit=1.5)
    t = np.arange(0, 6, DT)
    # γ, q diverging; q̇ chosen so the trend time to the 8° limit swings between ~1.4 and ~1.9 s.
    g = np.full_like(t, -3.5 * DEG)
    q = np.full_like(t, -2.0 * DEG)
    qd = (-1.0 - 0.6 * np.sin(2 * np.pi * 1.5 * t)) * DEG
    rng = np.random.default_rng(0)
    q = q + rng.normal(0, 0.1 * DEG, t.size)
    w = JackknifeWarning(c)
    lv = []
    ttl = []
    for i in range(t.size):
        lv.append(w.update(t[i], g[i], q[i], qd[i], 20.0))
        ttl.append(w.time_to_limit)
    ttl = np.array(ttl)
    assert ttl.min() < c.caution_time_to_limit < ttl.max() < c.caution_release_time_to_limit
    assert transitions(lv) == 1 and lv[-1] == CAUTION
    # Without the hysteresis band (keep = enter) and with zero hold the same input chatters.
    c0 = replace(c, caution_release_time_to_limit=c.caution_time_to_limit, caution_min_hold=0.0,
                 caution_release_time=0.0)
    w0 = JackknifeWarning(c0)
    lv0 = [w0.update(t[i], g[i], q[i], qd[i], 20.0) for i in range(t.size)]
    assert transitions(lv0) > 6


def test_caution_released_when_the_trajectory_turns_back():
    """An overshoot that bends back (a stable response): CAUTION may be raised while it diverges,
    and it is released once the divergence stops, after min hold and release time."""
    c = WarningConfig()
    t = np.arange(0, 6, DT)
    g = -6.5 * DEG * np.sin(np.clip((t - 1.0) / 1.2, 0, np.pi / 2)) ** 2 * (t >= 1.0)
    q = np.gradient(g, DT)
    qd = np.gradient(q, DT)
    w = JackknifeWarning(c)
    lv = drive(w, t, g, q, qd)
    assert WARNING not in lv
    if CAUTION in lv:
        t_c = first(lv, CAUTION, t)
        t_ok = next(t[i] for i in range(len(t)) if t[i] > t_c and lv[i] == OK)
        assert t_ok - t_c >= c.caution_min_hold - 1e-9
    assert lv[-1] == OK


def test_low_speed_disarms_yard_turn_articulation():
    """Walking-speed turn with 60° articulation: no CAUTION or WARNING; at speed the same state
    warns."""
    t = np.arange(0, 20, DT)
    g = -60 * DEG * np.clip((t - 2) / 8, 0, 1)
    q = np.gradient(g, DT)
    qd = np.gradient(q, DT)
    w = JackknifeWarning()
    assert set(drive(w, t, g, q, qd, speed=1.5)) == {OK}
    assert not w.armed
    w = JackknifeWarning()
    assert WARNING in drive(w, t, g, q, qd, speed=20.0)


def test_arming_hysteresis_and_what_slowing_down_clears():
    c = WarningConfig()
    w = JackknifeWarning(c)
    w.update(0.0, 0.0, 0.0, 0.0, 4.5)
    assert not w.armed                               # between disarm and arm: not yet armed
    w.update(0.01, 0.0, 0.0, 0.0, 5.5)
    assert w.armed
    w.update(0.02, 0.0, 0.0, 0.0, 4.5)
    assert w.armed                                   # stays armed until below disarm_speed
    w.update(0.03, 0.0, 0.0, 0.0, 3.9)
    assert not w.armed
    # A CAUTION is dropped when the speed falls below disarm_speed ...
    t, g, q, qd = exp_divergence()
    w = JackknifeWarning(c)
    tc_idx = next(i for i in range(t.size) if w.update(t[i], g[i], q[i], qd[i], 20.0) == CAUTION)
    assert w.update(t[tc_idx] + 0.01, g[tc_idx], q[tc_idx], qd[tc_idx], 3.0) == OK
    # ... a WARNING is not (only its release rule or standstill clears it).
    w = JackknifeWarning(c)
    drive(w, t, g, q, qd)
    assert w.level == WARNING
    assert w.update(t[-1] + 0.01, g[-1], q[-1], qd[-1], 3.0) == WARNING
    assert w.update(t[-1] + 0.02, g[-1], q[-1], qd[-1], 0.1) == OK


def test_frozen_while_invalid():
    c = WarningConfig()
    t, g, q, qd = exp_divergence()
    w = JackknifeWarning(c)
    drive(w, t, g, q, qd)
    assert w.level == WARNING
    # Back to zero for 5 s but flagged invalid: the level neither releases ...
    t2 = t[-1] + DT + np.arange(0, 5, DT)
    z = np.zeros_like(t2)
    assert set(drive(w, t2, z, z, z, valid=False)) == {WARNING}
    assert 'frozen' in w.reason
    # ... nor do non-finite values count as data.
    assert w.update(t2[-1] + DT, math.nan, 0.0, 0.0, 20.0) == WARNING
    # A fresh warning does not escalate on invalid data either.
    w = JackknifeWarning(c)
    assert set(drive(w, t, g, q, qd, valid=False)) == {OK}
    # Time going backwards or nan: ignored.
    assert w.update(math.nan, 1.0, 1.0, 1.0, 20.0) == OK
    assert w.update(-1.0, 1.0, 1.0, 1.0, 20.0) == OK


def test_model_predictor_is_used_only_while_diverging():
    calls = []

    def predictor(horizon):
        calls.append(horizon)
        return 0.2       # within the default CAUTION threshold
    w = JackknifeWarning()
    w.update(0.0, -2 * DEG, 0.0, 0.0, 20.0, True, predictor)
    assert not calls
    for i in range(10):
        w.update(0.01 * (i + 1), -2 * DEG, -2 * DEG, -1 * DEG, 20.0, True, predictor)
    assert calls and calls[0] == WarningConfig().prediction_horizon
    assert w.level == CAUTION and w.time_to_limit == 0.2
    # With prediction: trend the predictor is ignored.
    w = JackknifeWarning(replace(WarningConfig(), prediction='trend'))
    n = len(calls)
    w.update(0.0, -2 * DEG, -2 * DEG, -1 * DEG, 20.0, True, predictor)
    assert len(calls) == n and math.isfinite(w.time_to_limit)


# ==================================================================================================
def test_trend_time_to_limit():
    L = 8 * DEG
    assert trend_time_to_limit(0.0, 0.0, 0.0, L, L, 10.0) == math.inf
    assert trend_time_to_limit(9 * DEG, 0.0, 0.0, L, L, 10.0) == 0.0
    # Constant rate: (8 − 2)/2 = 3 s.
    assert trend_time_to_limit(2 * DEG, 2 * DEG, 0.0, L, L, 10.0) == pytest.approx(3.0)
    # Beyond the horizon: inf.
    assert trend_time_to_limit(2 * DEG, 2 * DEG, 0.0, L, L, 2.5) == math.inf
    # Accelerating: the rate limit (q = 8°/s after 3 s at 2°/s²) vs the angle: ½·2τ² + 1·τ = 6 → τ=2.
    assert trend_time_to_limit(2 * DEG, 1 * DEG, 2 * DEG, L, L, 10.0) == pytest.approx(2.0)
    # Decelerating back: peaks at 2.5° after 1 s, within the horizon it reaches neither limit (the
    # parabola would reach −8° after 5.6 s; the warning only asks while q·q̇ > 0).
    assert trend_time_to_limit(2 * DEG, 1 * DEG, -1 * DEG, L, L, 2.5) == math.inf
    assert trend_time_to_limit(2 * DEG, 1 * DEG, -1 * DEG, L, L, 10.0) == pytest.approx(1 + math.sqrt(21))
    # Symmetric for negative γ.
    assert trend_time_to_limit(-2 * DEG, -1 * DEG, -2 * DEG, L, L, 10.0) == pytest.approx(2.0)


def test_config_from_mapping_and_errors():
    c = WarningConfig.from_mapping({'hitch_angle_limit_deg': 6, 'hitch_rate_limit_deg_s': 10,
                                     'latch_warning': True, 'prediction': 'trend'}, prefix='warning.')
    assert c.hitch_angle_limit == pytest.approx(6 * DEG) and c.hitch_rate_limit == pytest.approx(10 * DEG)
    for bad, key in [({'nope': 1}, 'warning.nope'), ({'latch_warning': 'yes'}, 'warning.latch_warning'),
                     ({'release_fraction': 1.5}, 'warning.release_fraction'),
                     ({'caution_time_to_limit': 3.0}, 'warning.caution_release_time_to_limit'),
                     ({'hitch_rate_limit_deg_s': math.inf}, 'warning.hitch_rate_limit_deg_s')]:
        with pytest.raises(ConfigError) as ei:
            WarningConfig.from_mapping(bad, 'f.yaml', prefix='warning.')
        assert ei.value.key == key and ei.value.source == 'f.yaml'


def test_outward_hitch_acceleration_counts_as_diverging_even_with_the_rate_still_inward():
    # A Phase II jackknife starts from the curve's steady articulation: γ = −5°, q still slightly
    # positive (returning), q̇ strongly outward (negative). The acceleration branch calls that
    # diverging; the rate branch alone does not (γ·q < 0).
    g, q, qd = -5.0 * DEG, 0.2 * DEG, -20.0 * DEG
    w = JackknifeWarning(WarningConfig())
    w.update(0.0, g, q, qd, 20.0)
    assert w.diverging and math.isfinite(w.time_to_limit)
    off = JackknifeWarning(WarningConfig(min_outward_accel=0.0))
    off.update(0.0, g, q, qd, 20.0)
    assert not off.diverging and off.time_to_limit == math.inf
    # Acceleration back toward the origin, or below the threshold, is not divergence.
    for qd2 in (+20.0 * DEG, -4.0 * DEG):
        w2 = JackknifeWarning(WarningConfig())
        w2.update(0.0, g, q, qd2, 20.0)
        assert not w2.diverging


def test_a_swing_back_through_the_rate_limit_is_caught_before_it_leaves_the_box():
    # The trailer swings back from −6° toward the lane's articulation with the hitch rate growing
    # (q̇ = +20°/s²): it leaves the box through the rate limit while γ still points the other way
    # (γ·q < 0), which neither the outward-rate nor the outward-acceleration branch calls diverging.
    # The estimator's prediction (here: the trajectory's own future) sees the exit coming.
    t = np.arange(0.0, 1.0, DT)
    qd = 20.0 * DEG
    q = 1.0 * DEG + qd * t
    g = -6.0 * DEG + 1.0 * DEG * t + 0.5 * qd * t ** 2
    exit_t = float(t[np.argmax(np.abs(q) > 8.0 * DEG)])

    def run(cfg: WarningConfig) -> list[WarningLevel]:
        w = JackknifeWarning(cfg)
        out = []
        for ti, gi, qi in zip(t, g, q):
            def predictor(horizon: float, now: float = float(ti)) -> float:
                return exit_t - now if exit_t - now <= horizon else math.inf
            out.append(w.update(float(ti), float(gi), float(qi), qd, 20.0, True, predictor))
        return out

    levels = run(WarningConfig())
    caution = first(levels, CAUTION, t)
    assert caution is not None and caution < exit_t - 0.15
    assert first(levels, WARNING, t) > caution
    assert first(run(WarningConfig(rate_approach_fraction=0.0)), CAUTION, t) >= exit_t
    # Without a prediction (the trend baselines) the branch stays off: a trend cannot tell this
    # swing from one that peaks just below the limit.
    assert first(drive(JackknifeWarning(WarningConfig(prediction='trend')), t, g, q, np.full(t.shape, qd)),
                 CAUTION, t) >= exit_t
    # Below the fraction of the rate limit, or with |q| no longer growing, it is not diverging.
    for q_now, qd_now in ((3.9, 20.0), (6.0, -3.0)):
        w = JackknifeWarning(WarningConfig())
        w.update(0.0, -6.0 * DEG, q_now * DEG, qd_now * DEG, 20.0, True, lambda h: 0.1)
        assert not w.diverging


def test_min_outward_accel_is_read_in_degrees():
    cfg = WarningConfig.from_mapping({'min_outward_accel_deg_s2': 10.0}, prefix='warning.')
    assert cfg.min_outward_accel == pytest.approx(10.0 * DEG)
    with pytest.raises(ConfigError, match='min_outward_accel_deg_s2'):
        WarningConfig.from_mapping({'min_outward_accel_deg_s2': -1.0}, prefix='warning.')


def test_hitch_accel_filter_keeps_a_noisy_outward_acceleration_diverging():
    # γ = −5°, q still slightly inward, q̇ outward on average (−9°/s²) but alternating −20 / +2:
    # filtered (default 0.05 s) the acceleration branch holds through the confirmation and CAUTION
    # is raised; unfiltered it flickers every frame and never confirms.
    n = 60
    t = np.arange(n) * DT
    g = np.full(n, -5.0 * DEG)
    q = np.full(n, 0.2 * DEG)
    qd = np.where(np.arange(n) % 2 == 0, -20.0, 2.0) * DEG
    on = JackknifeWarning(WarningConfig(prediction='trend', caution_time_to_limit=2.5))
    assert first(drive(on, t, g, q, qd), CAUTION, t) is not None
    off = JackknifeWarning(WarningConfig(prediction='trend', caution_time_to_limit=2.5, hitch_accel_time_constant=0.0))
    assert first(drive(off, t, g, q, qd), CAUTION, t) is None


def test_brake_risk_has_its_own_threshold_and_needs_no_confirmation():
    """The brake risk (pedal and ABS states off the bus) raises CAUTION at once, out to its own,
    longer horizon; the same predicted time from a diverging estimate does not."""
    c = WarningConfig(caution_time_to_limit=0.25, caution_risk_time_to_limit=1.5, caution_risk_confirm_time=0.0)
    w = JackknifeWarning(c)
    assert w.update(0.0, -2 * DEG, -0.2 * DEG, 0.0, 20.0, risk_time=1.2, risk_cause='tractor_jackknife') == CAUTION
    assert w.cause == 'tractor_jackknife' and w.reason.startswith('brake risk (tractor jackknife)')
    w = JackknifeWarning(c)
    for i in range(20):
        lv = w.update(0.01 * i, -2 * DEG, -2 * DEG, -1 * DEG, 20.0, True, lambda horizon: 1.2)
    assert lv == OK and w.diverging
    w = JackknifeWarning(replace(c, caution_risk_confirm_time=0.1))
    levels = [w.update(0.01 * i, -2 * DEG, -0.2 * DEG, 0.0, 20.0, risk_time=1.2) for i in range(12)]
    assert levels[9] == OK and levels[11] == CAUTION

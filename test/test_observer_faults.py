"""The observer under single-sensor faults (issue #14): every fault class on every channel on a
straight, a curve and a braking plant run; and the attacks the issue measured, one by one.

Targets: no false WARNING; every fault that changes the data flagged within 0.5 s; the estimate
back to the fault-free run's within 2 s of the fault clearing; no speed error above 0.5 m/s without
SPEED_LOST. Every fault, the braking run's included, is flagged within 0.5 s, and on the straight
and curve runs every target holds. Known limits, on the ABS braking run only, are asserted as such
(not hidden), each at the size measured (:func:`_braking_limit`): with every wheel speed faulted
during the ABS stop the tire slips are unknown, so the articulation is held, flagged and the
warning disarmed, and what the rig did meanwhile is missed; with the longitudinal accelerometer
faulted the speed is dead-reckoned on the ABS's view of the deceleration (flagged SPEED_LOST) and
the slips carry its error until the stop ends.
"""
from __future__ import annotations

import json
import math
from functools import lru_cache

import numpy as np
import pytest

from jackknife_ros.evaluation.fault_injection import FAULT_KINDS, InjectedFault, inject_faults
from jackknife_ros.evaluation.fault_suite import SUITE_CHANNELS, run_observer, run_suite, suite_faults
from jackknife_ros.observer.config import load_observer_config
from jackknife_ros.observer.ekf import HitchObserver
from jackknife_ros.observer.output import ObserverStatus as S
from jackknife_ros.observer.warning import WarningLevel
from sim_nodes.scenarios import get_scenario
from sim_nodes.simulation import simulate

DEG = math.pi / 180.0
#: Base runs and when their fault starts and how long it lasts (s). The braking run's fault lies
#: inside the ABS stop (brakes at 2.87 s) and its 2 s recovery window ends at 6.2 s, while the rig
#: still runs at 6 m/s: slower, the hitch angle is barely excited and its estimate converges on the
#: time scale of the stop itself.
BASES = {'cruise-straight': (10.0, 5.0), 'curve-steady': (10.0, 5.0),
         'bit-half-mu055-abson-drum-full': (3.2, 1.0)}


@lru_cache(maxsize=None)
def base(name: str):
    r = simulate(get_scenario(name))
    return r.frames, r.series['hitch_angle'], r.series['speed'], r.vehicle


def observer_factory(vehicle):
    cfg = load_observer_config()
    return lambda: HitchObserver(vehicle, cfg)


#: Known limits on the ABS braking run (issue #14), per channel kind: the hitch estimate's largest
#: difference from the fault-free run's 2 s after the fault (°) and the largest unflagged speed error
#: (m/s), each a little above what was measured. Every wheel speed faulted: 0.77-1.46°, the slips
#: unknown for the fault's second (the articulation held, SLIP_UNKNOWN, the warning disarmed). The
#: longitudinal accelerometer: 0.59-0.74° where the speed was dead-reckoned without it (SPEED_LOST,
#: the fastest wheel a slip below the rig's speed); a 1 m/s² bias that starts while the brakes build
#: up is inside the jump test's reach of the rising deceleration and is used: 0.57 m/s, 0.59°. One
#: hub or one axle lost, lateral acceleration, yaw rate and hand wheel meet the targets.
BRAKING_LIMITS = {'wheels:all': (1.5, 0.5), 'longitudinal_accel': (0.8, 0.6)}


def _braking_limit(score, name: str) -> tuple[float, float]:
    """``(recovery °, unflagged speed error m/s)`` the case is held to: the issue's (0.5°, 0.5 m/s),
    or on the braking run its known limit (:data:`BRAKING_LIMITS`)."""
    if name.startswith('bit-'):
        for prefix, limit in BRAKING_LIMITS.items():
            if score.fault.channel.startswith(prefix):
                return limit
    return 0.5, 0.5


@pytest.mark.slow
@pytest.mark.parametrize('name', list(BASES))
def test_every_single_sensor_fault_class(name):
    frames, hitch, speed, vehicle = base(name)
    start, duration = BASES[name]
    faults = suite_faults(start, duration)
    assert len(faults) == len(SUITE_CHANNELS) * len(FAULT_KINDS)
    scores = run_suite(observer_factory(vehicle), frames, hitch, speed, faults)
    false_warnings = [s.label for s in scores if s.false_warning]
    late = [(s.label, s.flag_delay) for s in scores if not s.no_effect and not s.flag_delay <= 0.5]
    not_back = [(s.label, round(s.recovery_error_deg, 2)) for s in scores
                if not s.recovered and not s.recovery_error_deg <= _braking_limit(s, name)[0]]
    speed_err = [(s.label, round(s.unflagged_speed_error, 2)) for s in scores
                 if not s.unflagged_speed_error <= _braking_limit(s, name)[1]]
    assert not false_warnings
    assert not late
    assert not not_back
    assert not speed_err
    # Faults without an effect on the data can only be those that leave a value where it was (stuck
    # on a steady run, zero or the wrong sign of a signal that is zero); a frozen value is flagged
    # all the same, since real sensors carry noise.
    assert {s.fault.kind for s in scores if s.no_effect} <= {'stuck', 'zero', 'wrong_sign'}
    assert all(s.flag_delay <= 0.5 for s in scores if s.fault.kind == 'stuck')
    # A recovery beyond the tolerance is only ever a matter of the hitch angle: the warning level is
    # the fault-free run's 2 s after every fault (recovered == within tolerance and the same level).
    assert all(s.recovered or s.recovery_error_deg > 0.5 for s in scores)


# --------------------------------------------------------------------------------------------------
# The attacks, one by one
# --------------------------------------------------------------------------------------------------
def _run(frames, vehicle):
    return run_observer(observer_factory(vehicle), frames)[0]


def test_clean_curve_speed_does_not_drift():
    """The old estimator ratcheted up on noisy wheels and the accelerometer's v·r term: 1.3 m/s off
    after 30 s on the steady curve, unflagged."""
    frames, hitch, speed, vehicle = base('curve-steady')
    outs = _run(frames, vehicle)
    err = np.abs(np.array([o.speed for o in outs]) - speed[:len(outs)])
    assert err.max() < 0.15
    assert not any(o.status & (S.SPEED_LOST | S.SPEED_DEAD_RECKONING) for o in outs)


@pytest.mark.parametrize('accel_bias', [0.0, 0.05])
def test_drive_wheel_spin_does_not_latch_the_speed(accel_bias):
    """1 s of drive-wheel spin (+2 m/s on the drive tandem), wheels otherwise true: the speed comes
    back to the wheels (it used to stay 1.5 m/s high for the rest of the run, 4.5 m/s with a
    0.05 m/s² accelerometer bias), and while the axles disagree nothing is taken from the spinning
    one."""
    frames, hitch, speed, vehicle = base('cruise-straight')
    faulty = inject_faults(frames, [InjectedFault('wheels:drive', 'bias', 10.0, 1.0, 2.0),
                                    InjectedFault('longitudinal_accel', 'bias', 0.0, 1e9, accel_bias)])
    outs = _run(faulty, vehicle)
    u = np.array([o.speed for o in outs])
    t = np.array([o.t for o in outs])
    err = np.abs(u - speed[:len(u)])
    assert err[t >= 11.5].max() < 0.1
    lost = np.array([bool(o.status & S.SPEED_LOST) for o in outs])
    assert err[~lost].max() < 0.5


def test_wheel_speed_spikes_ten_times_a_second_are_flagged_and_harmless():
    """A one-frame spike on one hub ten times a second for the whole run (it used to leave 27.4 m/s
    for 19.45 and a hitch angle of +29° for −4.15°, frozen at OK behind σ)."""
    frames, hitch, speed, vehicle = base('curve-steady')
    faulty = inject_faults(frames, [InjectedFault('wheel:R1', 'spike', 2.0, 1e9, 8.0, period=0.1)])
    outs = _run(faulty, vehicle)
    t = np.array([o.t for o in outs])
    late = t > 5.0
    assert np.abs(np.array([o.speed for o in outs]) - speed[:len(outs)])[late].max() < 0.15
    g = np.array([o.hitch_angle for o in outs])
    assert np.degrees(np.abs(g - hitch[:len(g)]))[late].max() < 1.0
    assert all(o.warning == WarningLevel.OK for o in outs)
    assert sum(bool(o.status & S.WHEEL_SPEED_FAULT) for o in outs if o.t > 2.0) >= 0.1 * (len(outs) - 200)


def test_trailer_wheel_speeds_at_zero_for_5_s_leave_no_warning():
    """Both trailer wheel speeds reading 0 for 5 s on the steady curve drove the estimate to +16.7°
    (true −4.15°) and left WARNING 23.7 s into clean data."""
    frames, hitch, speed, vehicle = base('curve-steady')
    faulty = inject_faults(frames, [InjectedFault('axle:4', 'zero', 10.0, 5.0)])
    outs = _run(faulty, vehicle)
    clean = _run(frames, vehicle)
    assert all(o.warning == WarningLevel.OK for o in outs)
    assert all(o.status & S.WHEEL_SPEED_FAULT for o in outs if 10.0 <= o.t < 15.0)
    assert all({'wheel_L4', 'wheel_R4'} <= {f.channel for f in o.sensor_faults} for o in outs if 10.0 <= o.t < 15.0)
    g = np.array([o.hitch_angle for o in outs])
    gc = np.array([o.hitch_angle for o in clean])
    t = np.array([o.t for o in outs])
    assert np.degrees(np.abs(g - gc)).max() < 0.5
    assert not any(o.status & S.WHEEL_SPEED_FAULT for o in outs if o.t > 15.5)
    assert t[-1] > 29.0


def test_a_handwheel_stuck_at_3_rad_is_replaced_by_the_yaw_rate():
    """Hand-wheel angle stuck at 3 rad (172°) on the curve: it kept WARNING 15.3 s after the fault."""
    frames, hitch, speed, vehicle = base('curve-steady')
    faulty = inject_faults(frames, [InjectedFault('handwheel_angle', 'stuck', 10.0, 5.0, 3.0)])
    outs = _run(faulty, vehicle)
    assert all(o.warning == WarningLevel.OK for o in outs)
    during = [o for o in outs if 10.0 <= o.t < 15.0]
    assert all(o.status & S.HANDWHEEL_FAULT and o.status & S.STEER_FROM_YAW_RATE for o in during)
    g = np.array([o.hitch_angle for o in outs])
    assert np.degrees(np.abs(g - hitch[:len(g)])).max() < 1.0
    rec = [f for f in during[0].sensor_faults if f.channel == 'handwheel_angle'][0]
    assert rec.spn == 1807 and rec.fmi == 10     # a step no driver makes: abnormal rate of change


def test_a_yaw_rate_stuck_at_half_a_radian_on_a_straight_road():
    """It gave WARNING within 0.31 s while every measurement was being rejected."""
    frames, hitch, speed, vehicle = base('cruise-straight')
    faulty = inject_faults(frames, [InjectedFault('yaw_rate', 'stuck', 10.0, 5.0, 0.5)])
    outs = _run(faulty, vehicle)
    assert all(o.warning == WarningLevel.OK for o in outs)
    assert all(o.status & S.YAW_RATE_FAULT for o in outs if 10.0 <= o.t < 15.0)
    assert not any(o.status & S.DIVERGENCE for o in outs)
    g = np.array([o.hitch_angle for o in outs])
    assert np.degrees(np.abs(g - hitch[:len(g)])).max() < 0.5


def test_no_yaw_rate_and_no_lateral_acceleration_disarm_the_warning_with_a_reason():
    frames, hitch, speed, vehicle = base('curve-steady')
    faulty = inject_faults(frames, [InjectedFault('yaw_rate', 'dropout', 10.0, 3.0),
                                    InjectedFault('lateral_accel', 'dropout', 10.0, 3.0)])
    outs = _run(faulty, vehicle)
    late = [o for o in outs if 10.6 <= o.t < 13.0]
    assert all(o.status & S.WARNING_DISARMED and o.status & S.ESTIMATE_UNSUPPORTED for o in late)
    assert all('no usable yaw rate or lateral acceleration' in o.disarm_reason for o in late)
    assert not any(o.status & S.WARNING_DISARMED for o in outs if 14.0 < o.t)
    d = late[0].as_dict()
    json.dumps(d, allow_nan=False)
    assert d['disarm_reason'] and 'WARNING_DISARMED' in d['status_names']


def test_every_tractor_wheel_lost_while_braking_holds_the_articulation():
    """Braking with no tractor wheel speed: the tire slips are unknown, so the estimate is held
    (flagged, warning frozen) instead of running on free-rolling tires (it used to reach −45°)."""
    frames, hitch, speed, vehicle = base('bit-half-mu055-abson-drum-full')
    faulty = inject_faults(frames, [InjectedFault('wheels:all', 'zero', 3.5, 1.5)])
    outs = _run(faulty, vehicle)
    during = [o for o in outs if 3.6 <= o.t < 5.0]
    assert all(o.status & S.SLIP_UNKNOWN and o.status & S.WARNING_DISARMED for o in during)
    assert 'tire slips unknown' in during[-1].disarm_reason
    g = np.array([o.hitch_angle for o in outs])
    # A held estimate misses what the articulation does meanwhile, and no more than that (plus the
    # fault-free error): the true articulation moves by a few degrees during the 1.5 s outage.
    t = np.array([o.t for o in outs])
    moved = np.degrees(np.ptp(hitch[:len(g)][(t >= 3.5) & (t <= 5.0)]))
    assert 1.0 < moved < 10.0
    assert np.degrees(np.abs(g - hitch[:len(g)])).max() < moved + 1.0
    assert all(o.warning != WarningLevel.WARNING for o in outs)


def test_uncertain_estimate_says_the_warning_cannot_fire():
    """σ_γ beyond the validity limit used to freeze the warning at OK silently."""
    frames, hitch, speed, vehicle = base('curve-steady')
    cfg = load_observer_config()
    obs = HitchObserver(vehicle, cfg)
    for f in frames[:300]:
        obs.step(f)
    obs.P = obs.P[:9] + ((cfg.warning.hitch_angle_limit) ** 2,)     # σ_γ = the whole box
    o = obs.step(frames[300])
    assert o.status & S.WARNING_DISARMED and 'too uncertain' in o.disarm_reason


def test_the_cross_check_parameters_read_by_name_are_the_settings_they_name():
    # The compiled kernels read two entries of the positional parameter array outside the
    # cross-check itself; a setting inserted before them must not shift them silently.
    from dataclasses import replace as _replace

    from jackknife_ros.observer import fault_kernels as fk
    from jackknife_ros.observer.faults import SensorCheckConfig
    cfg = _replace(SensorCheckConfig(), hub_top_leak=1.234, wheel_decel_time_constant=0.567)
    p = cfg.cross_check_params()
    assert p[fk.P_HUB_TOP_LEAK] == 1.234
    assert p[fk.P_WHEEL_DECEL_TAU] == 0.567


@pytest.mark.parametrize('case', ['sideslip_under_abs', 'sideslip_without_abs', 'bias_under_abs'])
def test_the_lateral_accelerometer_is_judged_with_the_sideslip_an_abs_stop_allows(case):
    """a_y = v̇ + u·r. A tractor yawing up under ABS braking (training run 269: a_y 0.7 m/s² while
    u·r read 2.4) has v̇ ≈ −1.7 m/s², which the filter's state follows; judged against u·r alone,
    the sound sensor was flagged for the rest of the stop and the estimate ran 25° off. Without an
    ABS cycling the wheels the tires are off their limit and the steady-state check stands; a 1.5 m/s²
    bias, which the state's sideslip cannot follow, is flagged under ABS too."""
    from jackknife_ros.observer import fault_kernels as fk
    from jackknife_ros.observer.faults import SensorMonitor
    cfg = load_observer_config()
    mon = SensorMonitor(cfg.sensor_checks, 2.0, 15.0, 15.0, 12.0, 70.0)
    u, r, dt = 17.0, 0.14, 0.01
    v_rate = 0.0 if case == 'bias_under_abs' else -1.7
    ay = u * r + (1.5 if case == 'bias_under_abs' else v_rate)
    abs_active = case != 'sideslip_without_abs'
    flagged = None
    for i in range(100):
        t = 5.0 + i * dt
        mon.values[:] = math.nan
        mon.values[0], mon.values[1] = r, ay
        if i == 0:
            mon.codes[:2] = fk.OK
        mon.usable[:] = False
        mon.usable[0], mon.usable[1] = True, mon.codes[1] == fk.OK
        fk.cross_check(mon.values, mon.usable, mon.codes, mon.state, mon.aux, mon.cfg, t, u, True, True, 0,
                       math.nan, (-0.15,) * 5, r, 0.0, -0.1, True, 2.0, 20.0, (1.0,) * 5, 2.0, math.nan,
                       -0.5 + v_rate * (t - 5.0), abs_active, mon.cross_params)
        if flagged is None and mon.codes[1] == fk.INCONSISTENT:
            flagged = t - 5.0
    if case == 'sideslip_under_abs':
        assert flagged is None
    else:
        assert flagged is not None and flagged <= 0.5


@pytest.mark.parametrize('abs_cycling', [True, False])
def test_a_lost_hub_takes_the_stand_in_slip_only_while_the_abs_cycles_the_wheels(abs_cycling):
    from jackknife_ros.observer import fault_kernels as fk
    from jackknife_ros.observer.conditioning_kernel import lost_wheel_slip, one_hub_lost_slips
    usable = np.ones(fk.N_CHANNELS, dtype=np.bool_)
    usable[fk.HUB0] = False                     # L1 lost: the steer axle's slip is R1's alone
    k = (-0.07, -0.12, -0.10)                   # R1 7 %, drive axles 12 % and 10 %
    stand_in = lost_wheel_slip(usable, *k)
    assert stand_in == -0.12                    # the lowest of the fully sensed axles
    got = one_hub_lost_slips(usable, *k, stand_in, abs_cycling)
    # Cycled by an ABS, the wheels of the rig are alike and the lost one is taken at the stand-in;
    # without (a jackknife decelerating by tire scrub) the axle keeps its own wheel's slip.
    assert got == ((-0.12, -0.12, -0.10) if abs_cycling else k)

"""ABS controllers (spec §6): truth table, acceleration criterion, re-application, reference speed
from the ECU's own wheels, failure modes and wheel-speed sensor faults (DM1 SPN/FMI, can.md)."""
from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from jackknife_ros.can.decoder import J1939Decoder
from jackknife_ros.can.encoder import J1939Encoder
from jackknife_ros.can.groups import DiagnosticLamps, Dtc
from jackknife_ros.common.paths import config_dir
from jackknife_ros.vehicle.params import load_vehicle
# Import list: alike in other modules importing the same names (a deliberate pair, not logic).
from sim_nodes.brakes.abs_controller import (
    BUILD,
    DUMP,
    FAULT,
    FMI_ABNORMAL_RATE,
    FMI_ERRATIC,
    FMI_OPEN_CIRCUIT,
    HOLD,
    AbsController,
    truth_table_command,
)
from sim_nodes.brakes.config import load_brake_config
from sim_nodes.brakes.pneumatics import ValveCommand
from sim_nodes.brakes.system import BrakeActuation, BrakeSystem
from sim_nodes.brakes.torque import PA_PER_PSI

AIR = load_brake_config('air_drum')
ECBS = load_brake_config('ecbs_disc')
VEHICLE = load_vehicle(config_dir() / 'vehicle_half_gvw.yaml')
R = VEHICLE.tires.rolling_radius
T_TR = AIR.abs_tractor.control_period
V0 = 20.0  # m/s, vehicle speed of the synthetic runs


def controller(params=AIR.abs_tractor, mode: str = 'on') -> AbsController:
    return AbsController(params, R, mode)


def run(ctrl: AbsController, surface_speeds, n_ticks: int, t0: float = 0.0) -> list[tuple[int, ...]]:
    """Feed ``surface_speeds(k) -> list of m/s`` (one per sensed wheel) at each control tick;
    returns the commands in force after each tick."""
    T = ctrl.params.control_period
    out = []
    for k in range(n_ticks):
        t = t0 + k * T
        ctrl.update(t, np.asarray(surface_speeds(k), dtype=float) / R)
        out.append(tuple(int(c) for c in ctrl.commands))
    return out


# ------------------------------------------------------------------------------ truth table
@pytest.mark.parametrize('bits,expected', [
    ((0, 0, 0), BUILD), ((0, 0, 1), HOLD), ((0, 1, 0), HOLD), ((0, 1, 1), DUMP),
    ((1, 0, 0), DUMP), ((1, 0, 1), DUMP), ((1, 1, 0), FAULT), ((1, 1, 1), FAULT)])
def test_truth_table_of_spec(bits, expected):
    # Spec §6, except 001 (decelerating fast, slip below the band): hold, as on the published
    # ABS cycle's deceleration threshold, not dump (abs_controller module docstring).
    assert truth_table_command(*bits) == expected


def slow_slip(target: float, ticks: int = 200):
    """Wheel 0 creeps to ``target`` slip (slowly: no acceleration criterion), others roll at V0."""
    def f(k):
        s = target * min(1.0, k / ticks)
        return [V0 * (1 - s), V0, V0, V0]
    return f


STEER_HOLD, STEER_DUMP = AIR.abs_tractor.hold_slip['steer'], AIR.abs_tractor.dump_slip['steer']


@pytest.mark.parametrize('slip,expected', [(0.5 * STEER_HOLD, BUILD),
                                           (0.5 * (STEER_HOLD + STEER_DUMP), HOLD),
                                           (1.2 * STEER_DUMP, DUMP)])
def test_steer_channel_follows_table_on_slip(slip, expected):
    ctrl = controller()
    cmds = run(ctrl, slow_slip(slip), 260)
    assert ctrl.reference_speed == pytest.approx(V0)          # the other wheels roll at V0
    assert ctrl.slip[0] == pytest.approx(-slip, abs=1e-9)
    assert cmds[-1][0] == expected
    assert cmds[-1][1:] == (BUILD, BUILD, BUILD)               # untouched channels


def test_thresholds_lie_on_the_stable_side_of_the_tire_curve():
    """Every hold and dump slip sits below the peak of the tire curve the thresholds are drawn
    from and of the plant's own curve (plant.yaml), the drive axle's lowest of all: its lateral
    force is what keeps the tractor from jackknifing."""
    from sim_nodes.plant.config import load_plant_config
    from sim_nodes.plant.dynamics import longitudinal_mu
    pc = load_plant_config()
    k = np.linspace(0.0, 1.0, 20001)
    plant_peak = k[np.argmax([longitudinal_mu(x, pc.long_B, pc.long_C, pc.long_E) for x in k])]
    for cfg in (AIR, ECBS):
        peak = cfg.tire_curve.peak_slip
        for params in (cfg.abs_tractor, cfg.abs_trailer):
            for pos, dump in params.dump_slip.items():
                assert 0 < params.hold_slip[pos] < dump < min(peak, plant_peak), pos
        assert cfg.abs_tractor.dump_slip['drive'] < cfg.abs_trailer.dump_slip['trailer'] \
            < cfg.abs_tractor.dump_slip['steer']


def test_drive_thresholds_are_more_conservative():
    # A slip between the drive and the steer hold thresholds: the steer channel builds, the
    # drive channel holds.
    p = AIR.abs_tractor
    target = 0.5 * (p.hold_slip['drive'] + p.hold_slip['steer'])

    def f(k):
        s = target * min(1.0, k / 200)
        return [V0 * (1 - s), V0, V0 * (1 - s), V0]
    cmds = run(controller(), f, 260)
    assert cmds[-1][0] == BUILD and cmds[-1][2] == HOLD


def test_acceleration_criterion_holds_before_slip_builds():
    # Wheel 0 starts decelerating at 60 rad/s² (≈ 31 m/s² at the rim): alpha_high with slip still
    # below the hold threshold -> 001 -> HOLD, one computation lag later.
    ctrl = controller()
    run(ctrl, lambda k: [V0] * 4, 50)
    a = 60.0 * R
    T = ctrl.params.control_period
    cmds = run(ctrl, lambda k: [V0 - a * T * (k + 1), V0, V0, V0], 3, t0=50 * T)
    assert -ctrl.slip[0] < ctrl._hold[0]                      # slip alone would say BUILD
    assert ctrl.wheel_decel[0] == pytest.approx(60.0, rel=1e-6)
    assert cmds[0][0] == BUILD and cmds[1][0] == HOLD        # computed at tick 0, out at tick 1
    # Still diving, the slip reaches the band: 011 -> DUMP.
    cmds = run(ctrl, lambda k: [V0 - a * T * (k + 4), V0, V0, V0], 12, t0=53 * T)
    assert DUMP in [c[0] for c in cmds]


def test_acceleration_threshold_scales_with_vehicle_deceleration():
    # K1·|a_ref|/r + K2: a 25 rad/s² wheel deceleration is alpha_high (hold) on a coasting vehicle
    # but not on a vehicle decelerating at 0.8 g (threshold 15 + 1.0·7.85/0.51 ≈ 30 rad/s²).
    p = AIR.abs_tractor
    assert p.accel_k2 < 25.0 < p.accel_k2 + p.accel_k1 * 0.8 * 9.80665 / R
    T = p.control_period
    ramp_ticks, k0 = 100, 160

    def vehicle(k, decel):
        # Deceleration ramped in over 1 s (a step would leave the reference behind).
        kr = min(k, ramp_ticks)
        return V0 - decel * T * (kr * kr / (2 * ramp_ticks) + max(k - ramp_ticks, 0))

    for decel, expect_hold in ((0.0, True), (0.8 * 9.80665, False)):
        ctrl = controller()
        cmds = run(ctrl, lambda k: [vehicle(k, decel)] * 4, k0)
        assert set(itertools.chain.from_iterable(cmds)) == {BUILD} and not ctrl.abs_active.any()
        v_k0 = vehicle(k0 - 1, decel)       # the last sample fed
        cmds = run(ctrl, lambda k: [v_k0 - 25.0 * R * T * (k + 1)] + [v_k0 - decel * T * (k + 1)] * 3,
                   3, t0=k0 * T)
        assert ctrl.reference_decel == pytest.approx(decel, abs=0.3)
        assert (cmds[1][0] == HOLD) is expect_hold


def test_computation_lag_is_one_period():
    ctrl = controller()
    cmds = run(ctrl, lambda k: [V0 * (0.8 if k >= 60 else 1.0), V0, V0, V0], 64)
    # The 20 % step appears at tick 60; the command computed there is output at tick 61.
    assert cmds[60][0] == BUILD and cmds[61][0] in (DUMP, FAULT)


def slip_cycle(slip_after: float):
    """Wheel speeds of one channel slipping slowly to 14 % over 150 ticks (an ABS dump), then at
    ``slip_after`` from tick 200 on."""
    def f(k):
        s = 0.14 * min(1.0, k / 150) if k < 200 else slip_after
        return [V0 * (1 - s), V0, V0, V0]
    return f


def test_build_hold_build_reapplication_after_first_cycle():
    ctrl = controller()
    p = ctrl.params
    T = p.control_period
    # Back to 1 % slip after the dump (table says BUILD): the channel re-applies in steps of
    # reapply_build then reapply_hold, not with a plain build.
    cmds = [c[0] for c in run(ctrl, slip_cycle(0.01), 262)]
    assert DUMP in cmds[150:200]
    after = cmds[202:202 + int(round(0.6 / T))]
    assert set(after) == {BUILD, HOLD}
    nb, nh = round(p.reapply_build / T), round(p.reapply_hold / T)
    runs = [(m, len(list(g))) for m, g in itertools.groupby(after)]
    inner = runs[1:-1]
    assert {n for m, n in inner if m == BUILD} == {nb}
    assert {n for m, n in inner if m == HOLD} == {nh}
    assert abs((nb + nh) * T - 0.06) <= 0.021                 # ≈ 60 ms period (spec §6)
    assert ctrl.abs_active[0]
    # A channel that never dumped builds plainly.
    assert all(c[1] == BUILD for c in run(controller(), lambda k: [V0] * 4, 50))


def test_cycle_ends_and_driver_pressure_passes():
    ctrl = controller()
    p = ctrl.params
    T = p.control_period
    n_exit = 200 + int(math.ceil(p.cycle_exit / T)) + 5
    cmds = [c[0] for c in run(ctrl, slip_cycle(0.0), n_exit + 20)]
    assert not ctrl.abs_active[0]
    assert set(cmds[n_exit:]) == {BUILD}


# ------------------------------------------------------------------------------ reference speed
def test_reference_is_fastest_own_wheel_with_limited_ramp():
    ctrl = controller()
    run(ctrl, lambda k: [V0] * 4, 50)
    # Every wheel drops to half speed at once: the reference may not follow faster than the ramp.
    cmds = run(ctrl, lambda k: [0.5 * V0] * 4, 10, t0=50 * T_TR)
    p = ctrl.params
    max_drop = 10 * p.ref_decel_max * T_TR
    assert V0 - max_drop <= ctrl.reference_speed < V0
    assert all(c in (DUMP, FAULT) for c in cmds[-1])
    # One wheel faster than the others sets the reference.
    ctrl = controller()
    run(ctrl, lambda k: [V0, V0, V0 * 1.01, V0], 20)
    assert ctrl.reference_speed == pytest.approx(1.01 * V0)


def test_each_ecu_sees_only_its_own_sensed_wheels():
    bs = BrakeSystem(AIR, VEHICLE, 'on', 'on', 1e-3)
    w_tr, w_tl = 20.0 / R, 15.0 / R
    sensed = np.array([w_tr, w_tr, w_tr, w_tr, np.nan, np.nan, w_tl, w_tl, np.nan, np.nan])
    # Unsensed hubs (L3 R3 L5 R5) carry nonsense: NaN in one run, a far faster spin in the other.
    for unsensed in (np.nan, 80.0):
        ws = sensed.copy()
        ws[[4, 5, 8, 9]] = unsensed
        bs.reset()
        for _ in range(200):
            bs.step(0.0, ws, np.full(10, 30.0))
        np.testing.assert_allclose(bs.reference_speed, [20.0, 15.0], rtol=1e-12)
        assert not bs.channel_failed.any() and bs.faults == []
    # The trailer ECU does not see a tractor wheel fault, and vice versa.
    ws = sensed.copy()
    ws[0] = np.nan
    bs.reset()
    for _ in range(50):
        bs.step(0.0, ws, np.full(10, 30.0))
    assert bs.channel_failed.tolist() == [True, False, False, False, False, False]
    assert bs.reference_speed[1] == pytest.approx(15.0)


def test_reference_speed_tracks_true_speed_in_a_stop():
    # In a full stop (ABS cycling) each ECU's estimate stays close to the truth although it never
    # sees the vehicle speed: never more than 2 % above it after the first 0.2 s while the ECU
    # controls (above it every wheel would look slipping), and biased low by a few percent (the
    # wheels recover above a reference that falls too fast and re-sync it).
    from sim_nodes.brakes.straight_stop import simulate_stop
    for cfg in (AIR, ECBS):
        r = simulate_stop(VEHICLE, cfg, 'on', 'on', mu=0.4, speed=30 * 0.44704, record=True)
        s = r.series
        v, t = s['speed'], s['t']
        keep = (t >= 0.2) & (s['reference_speed'] > cfg.abs_tractor.min_speed).all(axis=1)
        err = (s['reference_speed'][keep] - v[keep, None]) / v[keep, None]
        assert err.max() < 0.02, cfg.name
        assert np.median(-err, axis=0).max() < 0.1, cfg.name


def test_trailer_reference_not_dragged_down_by_both_wheels_dipping():
    # Vehicle at a steady 0.25 g, both trailer wheels at 1 % slip for 1 s; then both dip together
    # every 0.4 s to 40 % slip and recover to 2 %. The reference must not fall below the truth
    # (the dangerous side: slip read too small, brakes kept on) by more than a few percent, must
    # not run above it either, and each dip must read as a dump.
    ctrl = controller(AIR.abs_trailer)
    T = ctrl.params.control_period
    a = 0.25 * 9.80665
    def v(k):
        return V0 - a * T * k
    def slip(k):
        if k < 100:
            return 0.01
        ph = ((k - 100) % 40) / 40
        return 0.02 + 0.38 * math.sin(math.pi * ph / 0.5) if ph < 0.5 else 0.02
    low = high = 0.0
    for k in range(600):
        s = slip(k)
        run(ctrl, lambda _k: [v(k) * (1 - s)] * 2, 1, t0=k * T)
        if k > 50:
            e = (ctrl.reference_speed - v(k)) / v(k)
            low, high = min(low, e), max(high, e)
            if k > 100 and (k - 100) % 40 == 10:          # deepest point of a dip
                assert -ctrl.slip[0] > ctrl._dump[0]
    assert low > -0.09 and high < 0.05
    assert ctrl.reference_decel == pytest.approx(a, abs=0.1 * 9.80665)


# ------------------------------------------------------------------------------ failure modes
def test_off_never_modulates_and_monitors_nothing():
    ctrl = controller(mode='off')
    cmds = run(ctrl, lambda k: [0.0 if k > 5 else V0, math.nan, V0, V0], 100)
    assert set(itertools.chain.from_iterable(cmds)) == {BUILD}
    assert ctrl.faults == [] and not ctrl.abs_active.any()


def test_slow_raises_both_thresholds():
    k = AIR.abs_tractor.slow_threshold_factor
    f = slow_slip(0.5 * k * (STEER_HOLD + STEER_DUMP))      # inside the raised band, above the normal one
    on, slow = controller(mode='on'), controller(mode='slow')
    assert run(on, f, 260)[-1][0] == DUMP
    assert run(slow, f, 260)[-1][0] == HOLD                   # inside the raised band
    g = slow_slip(0.5 * (STEER_HOLD + STEER_DUMP))
    assert run(controller(mode='slow'), g, 260)[-1][0] == BUILD
    assert slow._hold[0] == pytest.approx(k * on._hold[0]) and slow._dump[0] == pytest.approx(k * on._dump[0])


def test_modes_validated():
    with pytest.raises(ValueError, match='ABS mode'):
        AbsController(AIR.abs_tractor, R, 'sometimes')
    with pytest.raises(ValueError, match='tractor_abs'):
        BrakeSystem(AIR, VEHICLE, 'maybe', 'on')


# ------------------------------------------------------------------------------ sensor faults
@pytest.mark.parametrize('params,wheel,spn,sa', [
    (AIR.abs_tractor, 0, 789, 0x0B), (AIR.abs_tractor, 3, 792, 0x0B),
    (AIR.abs_trailer, 1, 790, 0xC8)])
def test_lost_signal_makes_channel_safe_with_dtc(params, wheel, spn, sa):
    ctrl = controller(params)
    n = ctrl.n_sensed
    T = params.control_period
    # The lost wheel reads NaN from tick 20; every other wheel (and the lost one before) is locked
    # deep, so any live channel dumps.
    def f(k):
        v = [0.3 * V0] * n if k >= 10 else [V0] * n
        if k >= 20:
            v[wheel] = math.nan
        return v
    cmds = run(ctrl, f, 80)
    assert all(c[wheel] == BUILD for c in cmds[22:])          # safe: the driver's pressure passes
    others = [j for j in range(n) if j != wheel]
    assert all(cmds[-1][j] != BUILD for j in others)         # still modulating elsewhere
    assert ctrl.channel_failed.tolist() == [j == wheel for j in range(n)]
    assert not ctrl.abs_active[wheel]
    (rec,) = ctrl.faults
    assert (rec.spn, rec.fmi, rec.source_address) == (spn, FMI_OPEN_CIRCUIT, sa)
    assert rec.active and rec.occurrence_count == 1
    assert rec.first_time == pytest.approx(20 * T)
    # Signal back: record inactive, channel stays safe (latched until reset).
    run(ctrl, lambda k: [V0] * n, 5, t0=80 * T)
    assert not rec.active and ctrl.channel_failed[wheel]
    # It returns: a second occurrence.
    run(ctrl, lambda k: [V0 if j != wheel else math.nan for j in range(n)], 3, t0=85 * T)
    assert rec.active and rec.occurrence_count == 2


def test_fault_record_goes_into_a_dm1_frame():
    ctrl = controller()
    run(ctrl, lambda k: [V0, V0, math.nan if k > 3 else V0, V0], 10)
    (rec,) = ctrl.active_faults
    frames = J1939Encoder().encode_dm1(rec.source_address, DiagnosticLamps(amber_warning=True),
                                       [Dtc(rec.spn, rec.fmi, rec.occurrence_count)])
    dec = J1939Decoder()
    got = [d for d in (dec.decode(m, 0.0) for m in frames) if d is not None]
    assert got and got[-1].source == 0x0B
    assert got[-1].value.faults == (Dtc(791, FMI_OPEN_CIRCUIT, 1),)


@pytest.mark.parametrize('bad,fmi', [(math.inf, FMI_ERRATIC), (250 / 3.6 / R, FMI_ERRATIC)])
def test_implausible_speed_is_erratic(bad, fmi):
    ctrl = controller()
    T = T_TR
    for k in range(10):
        ctrl.update(k * T, np.array([V0 / R, V0 / R, V0 / R, bad if k >= 5 else V0 / R]))
    assert ctrl.channel_failed.tolist() == [False, False, False, True]
    assert [(f.spn, f.fmi) for f in ctrl.faults] == [(792, fmi)]


def test_implausible_jump_is_abnormal_rate():
    ctrl = controller()
    for k in range(10):
        w = V0 / R if k < 5 else 0.0             # 20 m/s in 10 ms: 204 g at the rim
        ctrl.update(k * T_TR, np.array([w, V0 / R, V0 / R, V0 / R]))
    assert [(f.spn, f.fmi) for f in ctrl.faults] == [(789, FMI_ABNORMAL_RATE)]
    assert ctrl.channel_failed[0]


def test_all_sensors_lost_all_channels_pass_driver_pressure():
    bs = BrakeSystem(AIR, VEHICLE, 'on', 'on', 1e-3)
    ws = np.full(10, np.nan)
    for _ in range(400):
        bs.step(100 * PA_PER_PSI, ws, np.full(10, 20.0))
    assert bs.channel_failed.all()
    assert (bs.modulator_mode == BUILD).all()
    assert sorted((f.source_address, f.spn) for f in bs.faults) == sorted(
        [(0x0B, s) for s in (789, 790, 791, 792)] + [(0xC8, s) for s in (789, 790)])
    # Pure pneumatics: same chamber pressure as a system without ABS.
    ref = BrakeActuation(AIR, R, 1e-3)
    for _ in range(400):
        ref.step(100 * PA_PER_PSI, None, np.full(10, 20.0))
    np.testing.assert_allclose(bs.chamber_pressure, ref.chamber_pressure, rtol=0, atol=0)


# ------------------------------------------------------------------------------ modulators
@pytest.mark.parametrize('config', [AIR, ECBS], ids=['air_drum', 'ecbs_disc'])
def test_modulator_never_raises_pressure_above_driver_demand(config):
    rng = np.random.default_rng(3)
    dt = 1e-3
    free = BrakeActuation(config, R, dt)       # every modulator building: the driver's demand
    mod = BrakeActuation(config, R, dt)
    w = np.full(10, 20.0)
    modes = np.full(6, BUILD, dtype=np.int8)
    demand = 0.0
    for k in range(4000):
        if k % 150 == 0:
            demand = float(rng.uniform(0, 110)) * PA_PER_PSI
        if k % 20 == 0:
            modes = rng.choice([BUILD, HOLD, DUMP, FAULT], size=6).astype(np.int8)
        before = mod.chamber_pressure.copy()
        free.step(demand, None, w)
        mod.step(demand, modes, w)
        p = mod.chamber_pressure
        assert np.all(p <= free.chamber_pressure + 1e-6)
        hub_mode = modes[[0, 1, 2, 3, 2, 3, 4, 5, 4, 5]]
        held = hub_mode != BUILD
        assert np.all(p[held] <= before[held] + 1e-9)          # hold/dump never raise it
        dumped = hub_mode <= DUMP
        assert np.all(p[dumped] <= before[dumped])


def test_modulator_override_replaces_the_ecus():
    bs = BrakeSystem(AIR, VEHICLE, 'on', 'on', 1e-3)
    ws = np.full(10, 20.0)
    V = ValveCommand
    override = (V.BUILD, V.DUMP, V.HOLD, V.BUILD, V.DUMP, V.BUILD)
    for _ in range(600):
        bs.step(100 * PA_PER_PSI, ws, ws, modulator_override=override)
    p = bs.chamber_pressure
    assert p[1] == 0.0 and p[6] == 0.0 and p[8] == 0.0
    assert p[0] > 50 * PA_PER_PSI and p[7] > 0 and p[2] == 0.0   # hold from empty stays empty
    with pytest.raises(ValueError, match='6 channel commands'):
        bs.step(0.0, ws, ws, modulator_override=override[:4])


def test_modulator_override_refuses_bus_modes_and_bare_numbers():
    """The bus numbers its modes differently (BUILD 0 = our HOLD, DUMP 2 = nothing of ours): a bus
    mode or a bare integer handed to the brake system is refused, and nothing is stepped."""
    from jackknife_ros.can.groups import ModulatorMode
    bs = BrakeSystem(AIR, VEHICLE, 'on', 'on', 1e-3)
    ws = np.full(10, 20.0)
    for bad in ([ModulatorMode.DUMP] * 6, [2] * 6, np.zeros(6, dtype=np.int8)):
        with pytest.raises(TypeError, match='ValveCommand'):
            bs.step(100 * PA_PER_PSI, ws, ws, modulator_override=bad)
    assert bs.steps == 0 and not bs.chamber_pressure.any()


def test_params_validation():
    p = AIR.abs_tractor
    with pytest.raises(ValueError, match='hold_slip < dump_slip'):
        dataclasses.replace(p, hold_slip={'steer': 0.2, 'drive': 0.04})
    with pytest.raises(ValueError, match='control_period_s: must be a positive number'):
        dataclasses.replace(p, control_period=0.0)
    with pytest.raises(ValueError, match='rolling radius'):
        AbsController(p, 0.0)
    assert ValveCommand.FAULT == FAULT

"""Plant ↔ brake exchange over CAN (sim_nodes.can_link): lockstep over python-can ``virtual``
reproduces the in-process simulate(); bad, missing and corrupted frames are counted, held or
reported stale, never a crash or a made-up number; the standard groups go out at their rates."""
from __future__ import annotations

import math
import random
import uuid

import can
import numpy as np
import pytest

from jackknife_ros.can.decoder import J1939Decoder
from jackknife_ros.can.groups import AbsStatus, Dm1, Ebc1, Ebc3, Hrw, ModulatorMode
from jackknife_ros.can.health import BAD_CHECKSUM, WRONG_DLC
from jackknife_ros.can.ids import SA_PLANT, SA_TRACTOR_ABS, SA_TRAILER_ABS
from jackknife_ros.can.transport import CanEndpoint
from sim_nodes.brakes.config import load_brake_config
from sim_nodes.brakes.pneumatics import ValveCommand
from sim_nodes.brakes.system import BrakeSystem
from sim_nodes.can_link import (
    ANSWER_FRAMES,
    BrakeLink,
    BrakeReporter,
    PlantLink,
    bus_modulator_mode,
    drain_into,
    frame_counter,
    simulate_over_can,
    valve_command,
)
from sim_nodes.scenarios import get_scenario
from sim_nodes.simulation import ScenarioRun, simulate

# CAN lockstep vs simulate(), measured (seed 0, this code): without ABS cycling (both ECUs off) the
# two agree to 0.003° hitch / 0.001 °/s yaw; with ABS cycling the brake sees the wheel speeds of the
# period start (1/256 km/h) and the plant applies the period-mean torque, which shifts dump/build
# pulses by a few ms: 'bit-half-mu055-abson-drum-full' 7.62 vs 7.16° max |hitch|, 8.20 vs 7.81 °/s
# max |yaw rate|, 70.3 m stop both. That is inside the scenario's own seed-to-seed spread under
# simulate() (seeds 0-2: 7.6-9.5°, 8.2-9.3 °/s), so the tolerances are per case.
TOLERANCES = {  # scenario: (hitch °, yaw rate °/s)
    'bit-half-mu055-abson-drum-full': (1.5, 1.0),
    'bit-half-mu055-absoff-drum-full': (0.05, 0.05),
}


def _brakes(run: ScenarioRun) -> BrakeSystem:
    sc = run.scenario
    return BrakeSystem(load_brake_config(sc.brakes), run.vehicle, sc.tractor_abs, sc.trailer_abs,
                       run.cfg.dt)


def _receive(ep: CanEndpoint, n: int, timeout: float = 2.0) -> list[can.Message]:
    out = []
    while len(out) < n:
        m = ep.receive(timeout=timeout)
        if m is None:
            break
        out.append(m)
    return out


def _run_over_virtual_bus(name: str):
    """ScenarioRun + PlantLink on one endpoint, BrakeLink on another, lockstep over ``virtual``."""
    sc = get_scenario(name)
    run = ScenarioRun(sc, 0, record_frames=False)
    brakes = _brakes(run)
    r = run.vehicle.tires.rolling_radius
    plant, brake = PlantLink(r), BrakeLink(brakes, r, run.substeps)
    ch = f'link-{uuid.uuid4().hex}'
    with CanEndpoint('virtual', ch, own_addresses={SA_PLANT}) as pe, \
            CanEndpoint('virtual', ch, own_addresses={SA_TRACTOR_ABS, SA_TRAILER_ABS}) as be:
        state = None
        while True:
            cmd = run.begin_period(state)
            if cmd is None:
                break
            assert pe.send(plant.period_frames(cmd.t, run.abs_wheel_speeds(), cmd.treadle)) == 4
            answer = drain_into(brake, _receive(be, 4), brakes.time)
            assert be.send(answer) == len(ANSWER_FRAMES)
            drain_into(plant, _receive(pe, len(ANSWER_FRAMES)), cmd.t)
            assert plant.answered
            state = plant
            for _ in range(run.substeps):
                run.step(plant.torque)
            run.end_period()
        assert pe.stats.send_errors == {} and be.stats.send_errors == {}
    return run.finish(brakes.faults), plant, brake



def test_valve_commands_and_bus_modes_convert_both_ways_by_meaning():
    V, B = ValveCommand, ModulatorMode
    pairs = {V.BUILD: B.BUILD, V.HOLD: B.HOLD, V.DUMP: B.DUMP, V.FAULT: B.ERROR}
    for valve, bus in pairs.items():
        assert bus_modulator_mode(valve) is bus and bus_modulator_mode(int(valve)) is bus
        assert valve_command(bus) is valve
    # Same numbers, other meanings: valve HOLD is 0, bus BUILD is 0.
    assert int(V.HOLD) == int(B.BUILD) and bus_modulator_mode(int(B.BUILD)) is B.HOLD
    assert bus_modulator_mode(7) is B.ERROR
    with pytest.raises(TypeError, match='bus ModulatorMode'):
        valve_command(0)
    with pytest.raises(TypeError):
        valve_command(V.DUMP)
    with pytest.raises(ValueError, match='NOT_AVAILABLE'):
        valve_command(B.NOT_AVAILABLE)

@pytest.mark.parametrize('name', sorted(TOLERANCES))
def test_lockstep_over_virtual_bus_reproduces_simulate(name):
    ref = simulate(get_scenario(name), record_frames=False).summary
    res, plant, brake = _run_over_virtual_bus(name)
    s = res.summary
    hitch_tol, yaw_tol = TOLERANCES[name]
    assert s['outcome'] == ref['outcome']
    assert s['end_reason'] == ref['end_reason']
    assert abs(s['max_abs_hitch_deg'] - ref['max_abs_hitch_deg']) < hitch_tol
    assert abs(s['max_yaw_rate_deg_s'] - ref['max_yaw_rate_deg_s']) < yaw_tol
    # The real bus changes nothing against the bus-less loop: same frames, same numbers.
    direct = simulate_over_can(get_scenario(name))[0].summary
    for key in ('max_abs_hitch_deg', 'max_yaw_rate_deg_s', 'stopping_distance_m', 'duration_s'):
        assert s[key] == direct[key], key
    # Every period answered completely; nothing rejected on either side.
    n = plant.periods
    assert plant.counts['complete'] == n - 1            # the last period is closed by the next one
    assert plant.decoder.health.problems == {} and brake.decoder.health.problems == {}
    assert brake.counts['periods'] == n
    # The brakes really worked through CAN: the recorded chamber pressures came back over the bus.
    assert np.nanmax(res.series['chamber_pressure']) > 2.0e5


def test_without_brake_answers_the_rig_does_not_stop():
    """The plant brakes only through the CAN answers: with none, the stop never happens."""
    sc = get_scenario('bit-half-mu055-abson-drum-full')
    run = ScenarioRun(sc, 0, record_frames=False)
    plant = PlantLink(run.vehicle.tires.rolling_radius)
    while (cmd := run.begin_period(None)) is not None:
        plant.period_frames(cmd.t, run.abs_wheel_speeds(), cmd.treadle)
        for _ in range(run.substeps):
            run.step(plant.torque)
        run.end_period()
    s = run.finish().summary
    assert s['end_reason'] != 'stopped'
    assert set(plant.stale(run.k * run.cfg.driver_period)) == set(ANSWER_FRAMES)
    assert plant.counts['unanswered'] == plant.periods - 1


# --------------------------------------------------------------------------------------------------
# Frame-level behaviour on a small fixture: a braking rig at 20 m/s

@pytest.fixture
def link_pair(half_gvw):
    brakes = BrakeSystem(load_brake_config('air_drum'), half_gvw, 'on', 'on', 1e-3)
    r = half_gvw.tires.rolling_radius
    return PlantLink(r), BrakeLink(brakes, r, 10), brakes, r


def _period(plant, brake, t, omega, treadle, mutate=None):
    frames = plant.period_frames(t, omega, treadle)
    if mutate is not None:
        frames = mutate(frames)
    answer = drain_into(brake, frames, t)
    drain_into(plant, answer, t)
    return frames, answer


def test_answer_carries_the_demand_counter_through_wraparound(link_pair):
    plant, brake, brakes, r = link_pair
    omega = np.full(10, 20.0 / r)
    for k in range(40):
        frames, answer = _period(plant, brake, k * 0.01, omega, 4e5)
        demand_counter = frame_counter(frames[-1])
        assert demand_counter == k % 16
        mods = answer[-2:]
        assert [frame_counter(m) for m in mods] == [demand_counter] * 2
        assert plant.answered
    assert brakes.steps == 400
    assert brake.decoder.health.problems == {} and plant.decoder.health.problems == {}
    # 40 periods of 400 kPa treadle: chambers filling (the trailer's later, through its longer
    # line), torque applied and echoed back to the plant.
    assert np.all(plant.chamber_pressure[:6] > 1e5) and np.all(plant.chamber_pressure[6:] > 5e4)
    np.testing.assert_allclose(plant.chamber_pressure, brakes.chamber_pressure, atol=0.02e3)
    np.testing.assert_allclose(plant.torque, brake.mean_torque, atol=0.26)
    assert np.all(plant.torque[:6] > 1000.0) and np.all(plant.torque > 0.0)


def test_an_answer_after_the_next_period_began_is_counted_late_not_taken_as_in_time(link_pair):
    plant, brake, brakes, r = link_pair
    omega = np.full(10, 20.0 / r)
    _period(plant, brake, 0.0, omega, 4e5)
    late = drain_into(brake, plant.period_frames(0.01, omega, 4e5), 0.01)   # answered ...
    plant.period_frames(0.02, omega, 4e5)                                    # ... after the deadline
    drain_into(plant, late, 0.02)
    assert not plant.answered
    drain_into(plant, drain_into(brake, plant.period_frames(0.03, omega, 4e5), 0.03), 0.03)
    assert plant.answered
    # Period 0 in time; period 1's answer came during period 2 (late); period 2 never answered.
    assert plant.counts['complete'] == 1 and plant.counts['unanswered'] == 2
    assert plant.counts['late'] == 1 and plant.counts['answer_other_period'] == 2
    # The late answer's values are still the newest the plant has, so it applies them.
    np.testing.assert_allclose(plant.torque, brake.mean_torque, atol=0.26)


def test_lost_wheel_signal_goes_out_not_available_and_the_abs_sees_it_lost(link_pair):
    plant, brake, brakes, r = link_pair
    omega = np.full(10, 20.0 / r)
    omega[0] = math.nan
    for k in range(5):
        _period(plant, brake, k * 0.01, omega, 4e5)
    sensed = brake.last.wheel_speed
    assert math.isnan(sensed[0])
    np.testing.assert_allclose(sensed[1:], 20.0 / r, rtol=1e-3)
    assert brake.counts['wheel_speed_not_available'] == 5
    assert brake.decoder.health.problems['not_available'] == 5
    # The tractor ECU logs an open-circuit sensor fault for L1 (SPN 789 per brakes.yaml).
    spns = {f.spn for f in brakes.tractor_abs.faults if f.active}
    assert spns, 'the lost L1 sensor must raise an ABS fault'


def test_bad_checksum_demand_is_counted_not_stepped_and_times_out(link_pair):
    plant, brake, brakes, r = link_pair
    omega = np.full(10, 20.0 / r)
    _period(plant, brake, 0.0, omega, 4e5)

    def corrupt_demand(frames):
        d = bytearray(frames[-1].data)
        d[0] ^= 0x01                       # payload changed, checksum not: must be rejected
        frames[-1] = can.Message(arbitration_id=frames[-1].arbitration_id, data=d, is_extended_id=True)
        return frames

    steps = brakes.steps
    for k in range(1, 5):
        _, answer = _period(plant, brake, k * 0.01, omega, 4e5, corrupt_demand)
        assert answer == []
        assert not plant.answered
    assert brakes.steps == steps           # no trusted demand: the brake system did not advance
    assert brake.decoder.health.problems_by_frame['BrakeDemand'][BAD_CHECKSUM] == 4
    assert 'BrakeDemand' in brake.stale(0.045)
    # The plant misses its answers; three missed cycles make them stale, counted once.
    assert plant.stale(0.03) == ()          # up to three periods without: not yet
    assert set(plant.stale(0.04)) == set(ANSWER_FRAMES)
    assert set(plant.decoder.health.timeouts) == set(ANSWER_FRAMES)
    # The held torque stays what the last answer said: finite, not zero, not NaN.
    assert np.all(np.isfinite(plant.torque))
    # Recovery: a good demand is answered and nothing is stale any more.
    _period(plant, brake, 0.05, omega, 4e5)
    assert plant.answered and plant.stale(0.05) == ()


def test_malformed_answer_frames_are_counted_and_those_hubs_held(link_pair):
    plant, brake, brakes, r = link_pair
    omega = np.full(10, 20.0 / r)
    for k in range(20):
        _period(plant, brake, k * 0.01, omega, 4e5)
    held = plant.torque.copy()
    frames = plant.period_frames(0.2, omega, 4e5)
    answer = drain_into(brake, frames, 0.2)
    axle1 = answer[0]
    answer[0] = can.Message(arbitration_id=axle1.arbitration_id, data=axle1.data[:6], is_extended_id=True)
    junk = can.Message(arbitration_id=0x18FFEEEE & 0x1FFFFF00 | 0x0B, data=b'\x00' * 8, is_extended_id=True)
    drain_into(plant, [junk] + answer, 0.2)
    assert plant.answered                  # the modulator commands made it
    assert plant.decoder.health.problems_by_frame['AppliedBrake_Axle1'][WRONG_DLC] == 1
    assert plant.decoder.health.unknown.total == 1
    np.testing.assert_array_equal(plant.torque[:2], held[:2])       # axle 1 held
    np.testing.assert_allclose(plant.torque[2:], brake.mean_torque[2:], atol=0.26)
    plant.period_frames(0.21, omega, 4e5)  # closes the period: counted as incomplete
    assert plant.counts['applied_missing'] == 1


def test_not_available_treadle_is_held_not_zeroed(link_pair):
    plant, brake, brakes, r = link_pair
    omega = np.full(10, 20.0 / r)
    for k in range(10):
        _period(plant, brake, k * 0.01, omega, 3e5)
    frames = plant.period_frames(0.1, omega, 3e5)
    na = plant.encoder.encode_brake_demand(None, None)[0]
    answer = drain_into(brake, frames[:3] + [na], 0.1)
    assert answer, 'a valid frame whose value is n/a still ticks the period'
    assert brake.counts['treadle_held'] == 1
    assert brake.last.treadle_pressure == pytest.approx(3e5, abs=20)


def test_random_garbage_never_raises_and_never_becomes_a_number(link_pair):
    plant, brake, brakes, r = link_pair
    rng = random.Random(6)
    omega = np.full(10, 15.0 / r)
    ids = [m.arbitration_id for m in plant.period_frames(0.0, omega, 2e5)]
    plant.counter = None
    for k in range(300):
        frames = plant.period_frames(k * 0.01, omega, 2e5)
        noisy = []
        for m in frames:
            roll = rng.random()
            if roll < 0.15:
                continue                                            # lost
            if roll < 0.3:
                m = can.Message(arbitration_id=m.arbitration_id, is_extended_id=True,
                                data=bytes(rng.randrange(256) for _ in range(rng.randrange(9))))
            noisy.append(m)
        if rng.random() < 0.2:
            noisy.append(can.Message(arbitration_id=rng.choice(ids) ^ rng.randrange(1 << 29) & 0x1FFFFFFF,
                                     data=bytes(8), is_extended_id=rng.random() < 0.8))
        answer = drain_into(brake, noisy, brakes.time)
        drain_into(plant, answer, k * 0.01)
        assert np.all(np.isfinite(plant.torque)) and np.all(plant.torque >= 0)
        assert np.all(np.isfinite(plant.chamber_pressure))
    h = brake.decoder.health
    assert sum(h.problems.values()) > 30
    assert brake.counts['periods'] > 150


# --------------------------------------------------------------------------------------------------
# The standard groups

def test_reporter_sends_the_standard_groups_at_their_rates_and_dm1_carries_the_fault(link_pair):
    plant, brake, brakes, r = link_pair
    rep = BrakeReporter(brakes, brake, 'on', 'on')
    dec = J1939Decoder()
    omega = np.full(10, 20.0 / r)
    got: dict[str, list] = {}
    for k in range(100):                  # 1 s of brake time
        if k == 50:
            omega = omega.copy()
            omega[2] = math.nan           # L2 sensor lost half-way
        _period(plant, brake, k * 0.01, omega, 4e5)
        for m in rep.due(brakes.time - 0.01):
            d = dec.decode(m, k * 0.01)
            if d is not None:
                got.setdefault(d.name, []).append(d.value)
        for m in rep.due(brakes.time - 0.005):   # a second call in the same period sends nothing
            raise AssertionError(f'duplicate frame {m}')
    assert dec.health.problems.get(BAD_CHECKSUM, 0) == 0 and dec.health.problems.get(WRONG_DLC, 0) == 0
    assert len(got['HRW']) == 50 and len(got['HRW_Trailer']) == 50
    assert len(got['AbsStatus_Tractor']) == 50 and len(got['AbsStatus_Trailer']) == 50
    assert len(got['EBC1']) == 10 and len(got['EBC3']) == 10
    assert len(got['DM1']) == 1 and len(got['DM1_Trailer']) == 1
    hrw = got['HRW'][10]
    assert isinstance(hrw, Hrw) and hrw.front_left == pytest.approx(20.0, abs=0.01)
    assert got['HRW'][-1].rear_left is None            # lost signal: not available, not 0
    ebc3 = got['EBC3'][-1]
    assert isinstance(ebc3, Ebc3) and ebc3.application_pressure[0] > 1e5
    assert ebc3.application_pressure[6] is None        # no third rear axle on the tractor
    ebc1 = got['EBC1'][-1]
    assert isinstance(ebc1, Ebc1) and 0.3 < ebc1.brake_pedal_position < 0.6
    assert isinstance(got['AbsStatus_Tractor'][0], AbsStatus)
    # DM1 goes out once per second (at t = 0 here, before the loss); ask for the next one.
    for k in range(100, 101):
        _period(plant, brake, k * 0.01, omega, 4e5)
    dm1 = [dec.decode(m, 1.0) for m in rep.due(1.0)]
    tractor_dm1 = [d.value for d in dm1 if d is not None and d.name == 'DM1']
    assert tractor_dm1 and isinstance(tractor_dm1[0], Dm1)
    assert tractor_dm1[0].faults and tractor_dm1[0].lamps.amber_warning
    assert {f.spn for f in tractor_dm1[0].faults} <= set(range(789, 795))


def test_missing_wheel_speed_frame_is_held_then_timed_out_to_lost(link_pair):
    plant, brake, brakes, r = link_pair
    omega = np.full(10, 20.0 / r)
    _period(plant, brake, 0.0, omega, 4e5)
    drop_first = lambda frames: frames[1:]                      # noqa: E731 - WheelSpeed1 lost
    seen = []
    for k in range(1, 6):
        _period(plant, brake, k * 0.01, omega, 4e5, drop_first)
        seen.append(brake.last.wheel_speed[:4].copy())
    # Periods 1-3: the last valid copy (t = 0) is at most three periods old: held.
    for s in seen[:3]:
        np.testing.assert_allclose(s, 20.0 / r, rtol=1e-3)
    # Period 4 on: stale, the ABS sees the four hubs of that frame as lost, never a number.
    for s in seen[3:]:
        assert np.all(np.isnan(s))
    assert np.all(np.isfinite(brake.last.wheel_speed[4:]))
    assert brake.stale(brakes.time) == ('WheelSpeed1',)
    assert brake.decoder.health.timeouts['WheelSpeed1'] == 1


@pytest.mark.parametrize('trailer_mode', ['on', 'off'])
def test_a_trailer_without_abs_reads_as_not_operational_over_can_not_as_ready(half_gvw, trailer_mode):
    """A trailer without an ABS ECU has no DM1 fault to report; the tractor relays the trailer ABS's
    status in EBC1 SPN 1836, which is then "not available" — and that must read as not operational
    on both sides of the bus (the brake-status sample and the plant's view), never as ready."""
    from jackknife_ros.can.sensors import J1939SensorAssembler
    from jackknife_ros.observer.sensor_frame import ABS_FAILED, ABS_READY

    brakes = BrakeSystem(load_brake_config('air_drum'), half_gvw, 'on', trailer_mode, 1e-3)
    r = half_gvw.tires.rolling_radius
    plant, brake = PlantLink(r), BrakeLink(brakes, r, 10)
    rep = BrakeReporter(brakes, brake, 'on', trailer_mode)
    dec, sensors = J1939Decoder(), J1939SensorAssembler()
    omega = np.full(10, 20.0 / r)
    ebc1, dm1_trailer = [], []
    for k in range(20):
        _period(plant, brake, k * 0.01, omega, 0.0)
        for m in rep.due(brakes.time - 0.01):
            d = dec.decode(m, k * 0.01)
            if d is None:
                continue
            drain_into(plant, [m], k * 0.01)
            if d.name == 'EBC1':
                ebc1.append(sensors.update(d, k * 0.01)[-1])
            elif d.name == 'DM1_Trailer':
                dm1_trailer.append(d.value)
    assert ebc1 and dm1_trailer and not dm1_trailer[-1].faults     # no fault to tell the two apart
    assert sensors.ebc1.trailer_abs_active is (None if trailer_mode == 'off' else False)
    assert ebc1[-1].trailer_abs == (ABS_FAILED if trailer_mode == 'off' else ABS_READY)
    assert plant.abs_operational() == (True, trailer_mode == 'on')

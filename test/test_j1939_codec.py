"""J1939 codec: DBC against can.md, SI round trips, raw-value screening, counter/checksum, DM1/BAM,
frame health and timeouts."""
from __future__ import annotations

import math
import random

import can
import cantools
import pytest
from conftest import CONFIG

from jackknife_ros.can.database import J1939Database, frames_from
from jackknife_ros.can.decoder import J1939Decoder
from jackknife_ros.can.encoder import J1939Encoder
# Import list: alike in other modules importing the same names (a deliberate pair, not logic).
from jackknife_ros.can.groups import (
    AbsControllerMode,
    AbsStatus,
    AppliedBrakes,
    BrakeDemand,
    Ccvs1,
    DiagnosticLamps,
    Dm1,
    Dtc,
    Ebc1,
    Ebc2,
    Ebc3,
    Hrw,
    ModulatorCommand,
    ModulatorMode,
    Vdc2,
    WheelSpeeds,
)
from jackknife_ros.can.ids import (
    KMH,
    SA_PLANT,
    SA_TRACTOR_ABS,
    SA_TRAILER_ABS,
    SA_VDC,
    J1939Id,
    pack_id,
    unpack_id,
    xbr_checksum,
)
from jackknife_ros.common.config import ConfigError

DBC = CONFIG / 'j1939.dbc'

# can.md tables: name -> (PGN, priority, source address, period ms)
EXPECTED_FRAMES = {
    'EBC1': (0xF001, 6, 0x0B, 100), 'HRW': (0xFE6E, 2, 0x0B, 20), 'HRW_Trailer': (0xFE6E, 2, 0xC8, 20),
    'EBC2': (0xFEBF, 6, 0x0B, 100), 'EBC3': (0xFEAD, 6, 0x0B, 100), 'VDC2': (0xF009, 6, 0x3E, 10),
    'CCVS1': (0xFEF1, 6, 0x0B, 100), 'DM1': (0xFECA, 6, 0x0B, 1000),
    'DM1_Trailer': (0xFECA, 6, 0xC8, 1000),
    'WheelSpeed1': (0xFF10, 3, 0xFC, 10), 'WheelSpeed2': (0xFF11, 3, 0xFC, 10),
    'WheelSpeed3': (0xFF12, 3, 0xFC, 10), 'BrakeDemand': (0xFF20, 3, 0xFC, 10),
    'ModulatorCmd_Tractor': (0xEF00, 3, 0x0B, 10), 'ModulatorCmd_Trailer': (0xEF00, 3, 0xC8, 10),
    'AppliedBrake_Axle1': (0xFF30, 3, 0x0B, 10), 'AppliedBrake_Axle2': (0xFF31, 3, 0x0B, 10),
    'AppliedBrake_Axle3': (0xFF32, 3, 0x0B, 10), 'AppliedBrake_Axle4': (0xFF33, 3, 0xC8, 10),
    'AppliedBrake_Axle5': (0xFF34, 3, 0xC8, 10),
    'AbsStatus_Tractor': (0xFF40, 6, 0x0B, 20), 'AbsStatus_Trailer': (0xFF40, 6, 0xC8, 20),
    'XBR': (0x0400, 3, 0xFD, 20), 'AxleGroupIntervention': (0xEF00, 3, 0xFD, 20),
}

# Half a least significant bit in SI, the round-trip tolerance.
HALF_LSB_SPEED = 0.5 / 256 * KMH        # m/s
HALF_LSB_PRESSURE = 0.5 * 5 / 256 * 1e3  # Pa
HALF_LSB_TORQUE = 0.25                   # N·m
EPS = 1e-9


@pytest.fixture
def enc() -> J1939Encoder:
    return J1939Encoder()


@pytest.fixture
def dec() -> J1939Decoder:
    return J1939Decoder()


def one(dec: J1939Decoder, msgs: list[can.Message], now: float = 0.0):
    assert len(msgs) == 1
    d = dec.decode(msgs[0], now)
    assert d is not None
    return d.value


# --- DBC ---------------------------------------------------------------------------------------------

def test_dbc_loads_with_cantools_and_matches_can_md():
    db = cantools.database.load_file(str(DBC))
    names = {m.name for m in db.messages}
    assert names == set(EXPECTED_FRAMES)
    raw = DBC.read_text()
    for m in db.messages:
        pgn, prio, sa, period = EXPECTED_FRAMES[m.name]
        assert m.is_extended_frame and m.protocol == 'j1939', m.name
        assert f'BO_ {m.frame_id | 0x80000000} {m.name}:' in raw
        ident = unpack_id(m.frame_id)
        assert (ident.pgn, ident.priority, ident.source, m.cycle_time) == (pgn, prio, sa, period)
        assert m.length == 8
    mod = unpack_id(db.get_message_by_name('ModulatorCmd_Trailer').frame_id)
    assert mod.destination == SA_PLANT  # proprietary A, addressed to the plant


def test_dbc_scaling_follows_can_md():
    db = cantools.database.load_file(str(DBC))

    def sig(msg, name):
        return db.get_message_by_name(msg).get_signal_by_name(name)

    vdc = [sig('VDC2', n) for n in ('SteeringWheelAngle', 'YawRate', 'LateralAcceleration',
                                    'LongitudinalAcceleration')]
    assert [(s.start, s.length, s.scale, s.offset) for s in vdc] == [
        (0, 16, 1 / 1024, -31.374), (24, 16, 1 / 8192, -3.92), (40, 16, 1 / 2048, -15.687),
        (56, 8, 0.1, -12.5)]
    ebc1 = {n: (sig('EBC1', n).start, sig('EBC1', n).length) for n in
            ('ABSActive', 'BrakePedalPosition', 'ABSFullyOperational', 'ABSAmberWarning',
             'TrailerABSStatus')}
    # J1939 byte.bit (1-based) -> DBC little-endian start bit = 8*(byte-1) + bit-1
    assert ebc1 == {'ABSActive': (4, 2), 'BrakePedalPosition': (8, 8), 'ABSFullyOperational': (40, 2),
                    'ABSAmberWarning': (44, 2), 'TrailerABSStatus': (60, 2)}
    assert sig('EBC1', 'BrakePedalPosition').scale == 0.4
    assert sig('CCVS1', 'WheelBasedVehicleSpeed').start == 8
    assert sig('EBC2', 'RelativeSpeedFrontLeft').offset == -7.8125
    assert sig('EBC3', 'ApplicationPressureRear3Right').scale == 5
    assert sig('BrakeDemand', 'TreadlePressure').scale == 5 / 256
    torque = sig('AppliedBrake_Axle1', 'BrakeTorqueL1')
    assert torque.maximum >= 25000.0  # covers 0-25 kN·m
    assert sig('AbsStatus_Tractor', 'SlipChannel1').scale == 0.4


def test_bad_dbc_is_a_config_error_naming_file_and_key(tmp_path):
    text = DBC.read_text().replace('[0|250.99609375] "km/h" TractorABS', '[0|255.99] "km/h" TractorABS',
                                   1)
    bad = tmp_path / 'bad.dbc'
    bad.write_text(text)
    with pytest.raises(ConfigError, match=r'bad\.dbc: WheelSpeed1\.WheelSpeedL1: maximum'):
        J1939Database(bad)
    unit = tmp_path / 'unit.dbc'
    unit.write_text(DBC.read_text().replace('"N.m" Plant', '"ft.lb" Plant', 1))
    with pytest.raises(ConfigError, match=r"BrakeTorqueL1: unit 'ft.lb'"):
        J1939Database(unit)
    with pytest.raises(ConfigError, match='not found'):
        J1939Database(tmp_path / 'missing.dbc')


# --- identifiers and checksum --------------------------------------------------------------------

def test_id_pack_unpack():
    assert pack_id(6, 0xF001, SA_TRACTOR_ABS) == 0x18F0010B
    assert pack_id(3, 0xEF00, SA_TRAILER_ABS, destination=SA_PLANT) == 0x0CEFFCC8
    assert unpack_id(0x0CEFFCC8) == J1939Id(3, 0xEF00, 0xC8, 0xFC)
    assert unpack_id(0x18FECA0B) == J1939Id(6, 0xFECA, 0x0B, None)
    for prio, pgn, sa, da in [(7, 0xEC00, 0x0B, 0xFF), (2, 0xFE6E, 0xC8, None), (0, 0x1FF00, 1, None)]:
        assert unpack_id(pack_id(prio, pgn, sa, da)) == J1939Id(prio, pgn, sa, da)
    with pytest.raises(ValueError, match='PDU1'):
        pack_id(3, 0xEF00, 0x0B)
    with pytest.raises(ValueError, match='PDU2'):
        pack_id(6, 0xFECA, 0x0B, destination=0xFC)
    with pytest.raises(ValueError, match='29-bit'):
        unpack_id(0x3FFFFFFF)


def test_xbr_checksum_hand_computed():
    # bytes 1-7: 00 64 FD FF FF FF FF = 1373; counter 0; id 0x0CFF20FC bytes 0C FF 20 FC = 551
    s = 1373 + 0 + 551
    assert xbr_checksum(bytes([0, 0x64, 0xFD, 0xFF, 0xFF, 0xFF, 0xFF, 0]), 0, 0x0CFF20FC) == \
        ((s >> 4) + s) & 0x0F == 0xC


# --- round trips --------------------------------------------------------------------------------

def test_wheel_speeds_round_trip_and_raw_bytes(enc, dec):
    speeds = [0.0, 1.234, 5.5, 10.0, 20.0, 27.0 + 7 / 9, 30.0, 33.3, 40.0, 69.7]
    msgs = enc.encode_wheel_speeds(speeds)
    assert [m.arbitration_id for m in msgs] == [0x0CFF10FC, 0x0CFF11FC, 0x0CFF12FC]
    # 100 km/h = 27.777... m/s = 25600 counts of 1/256 km/h, little-endian
    assert bytes(msgs[1].data[2:4]) == (25600).to_bytes(2, 'little')
    assert bytes(msgs[2].data[4:]) == b'\xff' * 4   # unused bytes go out as ones
    got = [None] * 10
    for m in msgs:
        v = dec.decode(m, 0.0).value
        assert isinstance(v, WheelSpeeds)
        for h, s in zip(v.hubs, v.speed):
            got[h] = s
    assert all(abs(g - s) <= HALF_LSB_SPEED + EPS for g, s in zip(got, speeds))


def test_brake_demand_round_trip(enc, dec):
    for p, switch in [(0.0, False), (689475.7, True), (1.2e6, True)]:
        v = one(dec, enc.encode_brake_demand(p, switch))
        assert isinstance(v, BrakeDemand)
        assert abs(v.treadle_pressure - p) <= HALF_LSB_PRESSURE + EPS and v.brake_switch is switch


def test_modulator_command_round_trip(enc, dec):
    modes = [ModulatorMode.BUILD, ModulatorMode.HOLD, ModulatorMode.DUMP, ModulatorMode.ERROR]
    v = one(dec, enc.encode_modulator_command(SA_TRACTOR_ABS, modes, [False, True, True, False]))
    assert v == ModulatorCommand(SA_TRACTOR_ABS, tuple(modes), (False, True, True, False))
    v = one(dec, enc.encode_modulator_command(SA_TRAILER_ABS, [ModulatorMode.DUMP, None], [True, None]))
    assert v == ModulatorCommand(SA_TRAILER_ABS, (ModulatorMode.DUMP, ModulatorMode.NOT_AVAILABLE),
                                 (True, None))


def test_applied_brakes_round_trip_covers_25_kNm(enc, dec):
    pressures = [i * 75e3 for i in range(10)]          # 0 .. 675 kPa
    torques = [i * 2777.7 for i in range(10)]          # 0 .. 25 kN·m
    msgs = enc.encode_applied_brakes(pressures, torques)
    assert [unpack_id(m.arbitration_id).source for m in msgs] == [0x0B] * 3 + [0xC8] * 2
    p_out, t_out = [None] * 10, [None] * 10
    for m in msgs:
        v = dec.decode(m, 0.0).value
        assert isinstance(v, AppliedBrakes)
        for h, p, t in zip(v.hubs, v.chamber_pressure, v.brake_torque):
            p_out[h], t_out[h] = p, t
    assert all(abs(a - b) <= HALF_LSB_PRESSURE + EPS for a, b in zip(p_out, pressures))
    assert all(abs(a - b) <= HALF_LSB_TORQUE + EPS for a, b in zip(t_out, torques))
    assert not enc.saturated
    # one brake system alone sends only its own hubs' frames
    trailer = enc.encode_applied_brakes(pressures[6:], torques[6:], source=SA_TRAILER_ABS)
    assert [m.arbitration_id for m in trailer] == [m.arbitration_id for m in msgs[3:]]
    assert [bytes(m.data) for m in trailer] == [bytes(m.data) for m in msgs[3:]]


def test_abs_status_round_trip(enc, dec):
    slip = [-0.0, -0.052, -0.5, -1.0]
    modes = [ModulatorMode.BUILD, ModulatorMode.HOLD, ModulatorMode.DUMP, ModulatorMode.DUMP]
    v = one(dec, enc.encode_abs_status(SA_TRACTOR_ABS, slip, modes, [False, True, True, True],
                                       AbsControllerMode.SLOW))
    assert isinstance(v, AbsStatus)
    assert all(abs(a - b) <= 0.002 + EPS for a, b in zip(v.slip, slip))
    assert v.modes == tuple(modes) and v.abs_active == (False, True, True, True)
    assert v.controller_mode is AbsControllerMode.SLOW
    v = one(dec, enc.encode_abs_status(SA_TRAILER_ABS, [-0.15, -0.2], modes[:2], [True, True],
                                       AbsControllerMode.ON))
    assert len(v.slip) == 2 and v.source == SA_TRAILER_ABS


def test_standard_groups_round_trip(enc, dec):
    v = one(dec, enc.encode_ebc1(abs_active=True, brake_pedal_position=0.62,
                                 abs_fully_operational=True, amber_warning=False,
                                 trailer_abs_active=True))
    assert v == Ebc1(True, pytest.approx(0.62, abs=0.002), True, False, True)
    v = one(dec, enc.encode_hrw(SA_TRACTOR_ABS, 20.0, 20.1, 19.0, 19.5))
    assert isinstance(v, Hrw) and abs(v.rear_right - 19.5) <= HALF_LSB_SPEED + EPS
    v = one(dec, enc.encode_hrw(SA_TRAILER_ABS, 18.0, 18.2))
    assert v.source == SA_TRAILER_ABS and v.rear_left is None and abs(v.front_right - 18.2) < 1e-3
    v = one(dec, enc.encode_ebc2(20.0, [0.1, -0.1, 0.5, -0.5, 2.0, -2.0]))
    assert isinstance(v, Ebc2) and abs(v.front_axle_speed - 20.0) <= HALF_LSB_SPEED + EPS
    assert all(abs(a - b) <= 0.5 / 16 * KMH + EPS for a, b in
               zip(v.relative_speed, [0.1, -0.1, 0.5, -0.5, 2.0, -2.0]))
    v = one(dec, enc.encode_ebc3([0, 1e5, 2e5, 3e5, 4e5, 5e5, None, None]))
    assert v == Ebc3((0.0, 1e5, 2e5, 3e5, 4e5, 5e5, None, None))
    v = one(dec, enc.encode_vdc2(-2.5, 0.35, 3.2, -6.0))
    assert isinstance(v, Vdc2)
    assert abs(v.steering_wheel_angle + 2.5) <= 0.5 / 1024 + EPS
    assert abs(v.yaw_rate - 0.35) <= 0.5 / 8192 + EPS
    assert abs(v.lateral_acceleration - 3.2) <= 0.5 / 2048 + EPS
    assert abs(v.longitudinal_acceleration + 6.0) <= 0.05 + EPS
    v = one(dec, enc.encode_ccvs1(24.0))
    assert isinstance(v, Ccvs1) and abs(v.wheel_based_vehicle_speed - 24.0) <= HALF_LSB_SPEED + EPS


def test_spec_offsets_are_applied(dec):
    # raw zero is the bottom of each range: -31.374 rad, -3.92 rad/s, -15.687 m/s², -12.5 m/s²
    v = dec.decode_frame(0x18F0093E, bytes(8), 0.0).value
    assert (v.steering_wheel_angle, v.yaw_rate, v.lateral_acceleration,
            v.longitudinal_acceleration) == pytest.approx((-31.374, -3.92, -15.687, -12.5))


def test_saturation_is_counted_not_silent(enc, dec):
    msgs = enc.encode_wheel_speeds([80.0, -1.0] + [10.0] * 8)
    v = dec.decode(msgs[0], 0.0).value
    assert v.speed[0] == pytest.approx(64255 / 256 * KMH) and v.speed[1] == 0.0
    assert enc.saturated == {'WheelSpeed1.WheelSpeedL1': 1, 'WheelSpeed1.WheelSpeedR1': 1}
    v = one(dec, enc.encode_ebc2(10.0, [3.0, -3.0, 0, 0, 0, 0]))  # ±10.8 km/h: beyond ±7.8125
    assert v.relative_speed[:2] == pytest.approx((7.8125 * KMH, -7.8125 * KMH))


def test_encoder_rejects_programming_errors(enc):
    with pytest.raises(ValueError, match='expected 10'):
        enc.encode_wheel_speeds([1.0] * 9)
    with pytest.raises(ValueError, match='no ABS controller'):
        enc.encode_modulator_command(SA_PLANT, [ModulatorMode.HOLD] * 4, [False] * 4)
    with pytest.raises(ValueError, match='expected 4'):
        enc.encode_applied_brakes([0.0] * 6, [0.0] * 6, source=SA_TRAILER_ABS)
    with pytest.raises(ValueError, match='DTC out of range'):
        enc.encode_dm1(SA_TRACTOR_ABS, DiagnosticLamps(), [Dtc(1 << 19, 0)])
    with pytest.raises(ValueError, match='bool'):
        enc.encode_brake_demand(1e5, 2)


# --- screening ---------------------------------------------------------------------------------

def test_not_available_and_error_never_become_numbers(enc, dec):
    raw_db = cantools.database.load_file(str(DBC))
    frame = bytes([0xFF, 0xFF, 0x00, 0xFE, 0x00, 0xFB, 0x00, 0x40])  # n/a, error, reserved, valid
    # plain cantools reads these as speeds of 256, 254 and 251 km/h:
    plain = raw_db.decode_message(0x0CFF10FC, frame)
    assert plain['WheelSpeedL1'] > 255
    v = dec.decode_frame(0x0CFF10FC, frame, 0.0)
    assert v.value.speed[:3] == (None, None, None)
    assert v.value.speed[3] == pytest.approx(0x4000 / 256 * KMH)
    assert set(v.issues) == {'not_available:WheelSpeedL1', 'error_value:WheelSpeedR1',
                             'reserved_value:WheelSpeedL2'}
    assert dec.health.problems_by_frame['WheelSpeed1'] == {
        'not_available': 1, 'error_value': 1, 'reserved_value': 1}
    # None -> not available, NaN/inf -> error indicator on the wire
    m = enc.encode_vdc2(None, math.nan, math.inf, 0.0)[0]
    assert bytes(m.data[0:2]) == b'\xff\xff' and m.data[4] == 0xFE and m.data[6] == 0xFE
    v = dec.decode(m, 0.0)
    assert (v.value.steering_wheel_angle, v.value.yaw_rate, v.value.lateral_acceleration) == (None,) * 3
    assert v.value.longitudinal_acceleration == pytest.approx(0.0)


def test_two_bit_and_mode_screening(dec):
    # EBC1: ABS active raw 10 (error), fully operational 11 (n/a), pedal 0xFE (error)
    data = bytearray(b'\xff' * 8)
    data[0] = 0b1110_1111
    data[1] = 0xFE
    data[5] = 0b1111_1100 | 0b01                            # fully operational = 01, amber = 11
    v = dec.decode_frame(0x18F0010B, bytes(data), 0.0).value
    assert v == Ebc1(None, None, True, None, None)
    # AbsStatus modes: 7 is reserved -> ERROR (flagged), 14 -> ERROR, 15 -> NOT_AVAILABLE
    d = dec.decode_frame(0x18FF40C8, bytes([250, 0, 0xFF, 0xFF, 0xE7, 0xFF, 0b1111_0100, 0xF1]), 0.0)
    assert d.value.modes == (ModulatorMode.ERROR, ModulatorMode.ERROR)
    assert d.value.slip == (0.0, -1.0) and d.value.abs_active == (False, True)
    assert 'reserved_value:ModeChannel1' in d.issues and 'error_value:ModeChannel2' in d.issues


# --- counter and checksum ------------------------------------------------------------------------

def test_every_single_bit_flip_is_caught_by_the_checksum(enc, dec):
    rng = random.Random(7)
    for _ in range(20):
        m = enc.encode_brake_demand(rng.uniform(0, 1e6), rng.choice([True, False, None]))[0]
        for byte in range(8):
            for bit in range(8):
                data = bytearray(m.data)
                data[byte] ^= 1 << bit
                assert dec.decode_frame(m.arbitration_id, bytes(data), 0.0) is None
    assert dec.health.problems['bad_checksum'] == 20 * 64
    assert not dec.health.decoded


def test_random_byte_corruption_mostly_caught(enc, dec):
    rng = random.Random(11)
    caught = 0
    n = 2000
    for i in range(n):
        m = enc.encode_modulator_command(SA_TRACTOR_ABS, [ModulatorMode(rng.choice([0, 1, 2]))] * 4,
                                         [True] * 4)[0]
        data = bytearray(m.data)
        b = rng.randrange(8)
        data[b] = (data[b] + rng.randrange(1, 256)) & 0xFF
        fresh = J1939Decoder()
        caught += fresh.decode_frame(m.arbitration_id, bytes(data), 0.0) is None
    assert caught / n > 0.9  # a 4-bit check misses about 1 in 16 arbitrary corruptions


def test_rolling_counter_repeat_skip_and_wrap(enc, dec):
    msgs = [enc.encode_brake_demand(1e5 * i / 40, True)[0] for i in range(40)]
    t = 0.0
    for m in msgs[:20]:                          # counter wraps 15 -> 0 inside this run
        t += 0.01
        assert dec.decode(m, t).issues == ()
    t += 0.01
    assert dec.decode(msgs[19], t) is None       # the same frame again: stuck sender
    assert dec.health.problems['counter_repeat'] == 1
    t += 0.01
    d = dec.decode(msgs[21], t)                  # msgs[20] lost: accepted, flagged
    assert d is not None and d.issues == ('counter_skip',)
    t += 1.0                                     # a long gap: the counter check restarts
    assert dec.decode(msgs[30], t).issues == ()
    assert dec.health.problems['counter_skip'] == 1
    assert dec.health.decoded['BrakeDemand'] == 22


def test_checksum_covers_the_identifier(enc, dec):
    m = enc.encode_modulator_command(SA_TRAILER_ABS, [ModulatorMode.DUMP] * 2, [True] * 2)[0]
    # the same payload claimed by another priority (a different id) fails the check
    other = (m.arbitration_id & 0x03FFFFFF) | (6 << 26)
    assert dec.decode_frame(other, bytes(m.data), 0.0) is None
    assert dec.health.problems['bad_checksum'] == 1
    assert dec.decode(m, 0.0) is not None


# --- malformed frames ----------------------------------------------------------------------------

def test_wrong_dlc_is_a_problem_and_traffic_not_read_is_only_tallied(enc, dec):
    m = enc.encode_wheel_speeds([10.0] * 10)[0]
    assert dec.decode_frame(m.arbitration_id, bytes(m.data[:7]), 0.0) is None
    assert dec.decode_frame(m.arbitration_id, bytes(m.data) + b'\x00', 0.0) is None
    assert dec.decode_frame(0x18FEE6EE, bytes(8), 0.0) is None                 # not in the DBC
    assert dec.decode(can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False), 0) is None
    assert dec.decode(can.Message(arbitration_id=m.arbitration_id, is_remote_frame=True, dlc=8), 0) is None
    assert dec.decode(can.Message(is_error_frame=True), 0.0) is None
    assert dec.health.problems == {'wrong_dlc': 2, 'error_frame': 1}
    assert dec.health.problems_by_frame == {'WheelSpeed1': {'wrong_dlc': 2}, 'bus': {'error_frame': 1}}
    assert dec.health.unknown.total == 3
    assert {k for k, _, _ in dec.health.unknown.top(5)} == {
        '0x18FEE6EE', '0x123', f'0x{m.arbitration_id:08X} RTR'}
    assert not dec.health.decoded


def test_priority_is_ignored_on_receipt(enc, dec):
    m = enc.encode_wheel_speeds([12.0] * 10)[0]
    d = dec.decode_frame((m.arbitration_id & 0x03FFFFFF) | (6 << 26), bytes(m.data), 0.0)
    assert d is not None and d.name == 'WheelSpeed1'


# --- DM1 -------------------------------------------------------------------------------------------

def test_dm1_single_frame_layout(enc, dec):
    msgs = enc.encode_dm1(SA_TRACTOR_ABS, DiagnosticLamps(amber_warning=True), [Dtc(789, 2, 3)])
    assert len(msgs) == 1 and msgs[0].arbitration_id == 0x18FECA0B
    # lamp byte: amber (bits 3-4) = 01; SPN 789 = 0x315 LSB first; FMI 2 in the low 5 bits; OC 3
    assert bytes(msgs[0].data) == bytes([0x04, 0xFF, 0x15, 0x03, 0x02, 0x03, 0xFF, 0xFF])
    v = one(dec, msgs)
    assert v == Dm1(SA_TRACTOR_ABS, DiagnosticLamps(False, True, False, False), (Dtc(789, 2, 3),))
    none = one(dec, enc.encode_dm1(SA_TRAILER_ABS, DiagnosticLamps()))
    assert none.faults == () and none.source == SA_TRAILER_ABS
    assert bytes(enc.encode_dm1(SA_TRAILER_ABS, DiagnosticLamps())[0].data[2:6]) == bytes(4)


def test_dm1_many_faults_go_by_bam(enc, dec):
    faults = [Dtc(789 + i, 2 + i, i + 1) for i in range(6)] + [Dtc(520000, 31, None)]
    msgs = enc.encode_dm1(SA_TRACTOR_ABS, DiagnosticLamps(amber_warning=True, red_stop=None), faults)
    size = 2 + 4 * len(faults)
    assert msgs[0].arbitration_id == 0x1CECFF0B
    assert bytes(msgs[0].data) == bytes([0x20, size, 0, -(-size // 7), 0xFF, 0xCA, 0xFE, 0x00])
    assert [m.arbitration_id for m in msgs[1:]] == [0x1CEBFF0B] * (-(-size // 7))
    assert [m.data[0] for m in msgs[1:]] == list(range(1, len(msgs)))
    out = [dec.decode(m, 0.01 * i) for i, m in enumerate(msgs)]
    assert out[:-1] == [None] * (len(msgs) - 1)
    assert out[-1].name == 'DM1' and out[-1].value.faults == tuple(faults)
    assert out[-1].value.lamps == DiagnosticLamps(False, True, None, False)
    assert dec.health.decoded['DM1'] == 1 and not dec.health.problems.get('transport_error')


def test_bam_errors_are_counted(enc, dec):
    faults = [Dtc(795 + i, 5, 1) for i in range(4)]
    msgs = enc.encode_dm1(SA_TRAILER_ABS, DiagnosticLamps(), faults)
    assert len(msgs) == 4
    # a lost packet
    assert [dec.decode(m, 0.0) for m in (msgs[0], msgs[1], msgs[3])] == [None] * 3
    # too slow: more than 750 ms between packets
    assert [dec.decode(m, t) for m, t in zip(msgs, (1.0, 1.1, 2.0, 2.1))] == [None] * 4
    # data with no announcement
    assert dec.decode(msgs[2], 3.0) is None
    assert dec.health.problems['transport_error'] == 4
    # connection mode (RTS, addressed to another node) is other nodes' business: not read
    rts = can.Message(arbitration_id=pack_id(7, 0xEC00, SA_TRAILER_ABS, 0xFC),
                      data=bytes([16, 18, 0, 3, 0xFF, 0xCA, 0xFE, 0]))
    assert dec.decode(rts, 3.0) is None
    assert dec.health.problems['transport_error'] == 4 and dec.health.unknown.total == 1
    # the decoder is not left in a bad state
    out = [dec.decode(m, 4.0) for m in msgs]
    assert out[-1].value.faults == tuple(faults)


# --- health and timeouts ---------------------------------------------------------------------------

def test_timeout_after_three_missed_periods(enc, dec):
    names = frames_from(SA_PLANT)
    assert set(names) == {'WheelSpeed1', 'WheelSpeed2', 'WheelSpeed3', 'BrakeDemand'}
    dec.health.expect(names, now=0.0)
    assert dec.health.stale(0.029) == ()
    assert set(dec.health.stale(0.031)) == set(names)         # never arrived
    t = 0.0
    for _ in range(10):
        t += 0.01
        for m in enc.encode_wheel_speeds([5.0] * 10) + enc.encode_brake_demand(2e5, True):
            dec.decode(m, t)
    last = t
    assert dec.health.stale(last + 0.029) == ()
    # wheel speeds keep coming; brake demand arrives corrupted only: it must not count as alive
    for k in range(1, 5):
        for m in enc.encode_wheel_speeds([5.0] * 10):
            dec.decode(m, last + 0.01 * k)
        bad = enc.encode_brake_demand(2e5, True)[0]
        bad.data[0] ^= 0x01
        dec.decode(bad, last + 0.01 * k)
    assert dec.health.stale(last + 0.0299) == ()
    assert dec.health.stale(last + 0.0301) == ('BrakeDemand',)
    assert dec.health.stale(last + 0.0401) == ('BrakeDemand',)
    # one count per stale episode: all four at the start, brake demand once more
    assert dec.health.timeouts == {**{n: 1 for n in names}, 'BrakeDemand': 2}
    dec.decode(enc.encode_brake_demand(2e5, True)[0], last + 0.05)
    assert dec.health.stale(last + 0.05) == ()
    s = dec.health.summary(now=last + 0.05)
    assert s['decoded']['BrakeDemand'] == 11 and s['problems']['bad_checksum'] == 4


def test_expect_needs_a_period(dec):
    with pytest.raises(ValueError, match='no nominal period'):
        dec.health.expect(['NoSuchFrame'], now=0.0)
    dec.health.expect(['NoSuchFrame'], now=0.0, period=0.5)
    assert dec.health.stale(1.6) == ('NoSuchFrame',)


def test_slow_standard_frames_use_their_own_period(enc, dec):
    dec.health.expect(frames_from(SA_VDC) + ('EBC1', 'DM1'), now=0.0)
    dec.decode(enc.encode_vdc2(0, 0, 0, 0)[0], 0.0)
    dec.decode(enc.encode_ebc1(abs_active=False, brake_pedal_position=0, abs_fully_operational=True,
                               amber_warning=False, trailer_abs_active=False)[0], 0.0)
    dec.decode(enc.encode_dm1(SA_TRACTOR_ABS, DiagnosticLamps())[0], 0.0)
    assert dec.health.stale(0.2) == ('VDC2',)            # 10 ms frame
    assert dec.health.stale(0.31) == ('VDC2', 'EBC1')    # 100 ms frame
    assert dec.health.stale(2.9) == ('VDC2', 'EBC1')     # 1 s DM1 still fine
    assert dec.health.stale(3.01) == ('VDC2', 'EBC1', 'DM1')

"""Stability intervention frames: XBR and the axle-group intervention in the DBC at can.md's byte
positions, the encoder, the strict receiver (checksum, counter sequence, reserved and out-of-range
values, timeouts), and 10⁴ fuzzed or replayed frames against an independent oracle."""
from __future__ import annotations

import math

import can
import cantools
import pytest
from _intervention_stream import AXLE_ID, CYCLE, XBR_ID, Oracle, signed, stream
from conftest import CONFIG
from hypothesis import given, settings
from hypothesis import strategies as st

from jackknife_ros.can.ids import SA_STABILITY, SA_TRACTOR_ABS, pack_id, unpack_id
# Import list: alike in other modules importing the same names (a deliberate pair, not logic).
from jackknife_ros.can.intervention import (
    AxleGroup,
    AxleGroupCommand,
    AxleGroupIntervention,
    AxleGroupMode,
    ExternalBrakeRequest,
    InterventionEncoder,
    XbrControlMode,
    XbrEbiMode,
    XbrPriority,
)
from jackknife_ros.can.intervention_receiver import (
    ACTIVE,
    IDLE,
    NEVER_RECEIVED,
    REJECTED,
    TIMEOUT,
    WITHDRAWN,
    InterventionReceiver,
)

BRAKING = ExternalBrakeRequest(XbrControlMode.MAXIMUM, -2.5, 1.0)
DRIVE_RELEASE = AxleGroupIntervention(drive=AxleGroupCommand(AxleGroupMode.RELEASE),
                                      trailer=AxleGroupCommand(AxleGroupMode.LIMIT, 0.6))


# --- DBC -------------------------------------------------------------------------------------------

def test_the_dbc_has_both_frames_at_can_md_positions():
    db = cantools.database.load_file(str(CONFIG / 'j1939.dbc'))
    xbr, axle = db.get_message_by_name('XBR'), db.get_message_by_name('AxleGroupIntervention')
    assert (xbr.frame_id, axle.frame_id) == (XBR_ID, AXLE_ID)
    assert unpack_id(xbr.frame_id).destination == unpack_id(axle.frame_id).destination == SA_TRACTOR_ABS
    assert xbr.cycle_time == axle.cycle_time == 20 and xbr.send_type == 'IfActive'
    assert db.get_node_by_name('StabilityController').dbc.attributes['NmStationAddress'].value == SA_STABILITY

    def layout(m):
        return {s.name: (s.start, s.length, s.scale, s.offset) for s in m.signals}
    assert layout(xbr) == {
        'ExternalAccelerationDemand': (0, 16, 1 / 2048, -15.687),     # SPN 2920, bytes 1-2
        'EBIMode': (16, 2, 1, 0), 'Priority': (18, 2, 1, 0),          # SPN 2914, 2915: byte 3
        'ControlMode': (20, 2, 1, 0),                                 # SPN 2916, byte 3 bits 5-6
        'Urgency': (24, 8, 0.4, 0),                                   # SPN 4207, byte 4
        'XBR_Counter': (56, 4, 1, 0), 'XBR_Checksum': (60, 4, 1, 0)}  # SPN 3189, 3188: byte 8
    assert layout(axle)['DriveAllowedFraction'] == (8, 8, 0.4, 0)
    assert layout(axle)['TrailerMode'][:2] == (32, 4)
    assert 'stability controller' in db.get_node_by_name('StabilityController').comment.lower()


def test_xbr_bytes_by_hand():
    m = InterventionEncoder().encode_xbr(ExternalBrakeRequest(
        XbrControlMode.ADDITION, -3.0, 0.5, XbrPriority.HIGH, XbrEbiMode.ENDURANCE_BRAKE_INTEGRATION_ALLOWED))
    demand = round((-3.0 + 15.687) * 2048)
    # byte 3: EBI 10, priority 01, control mode 01, unused 11 -> 0b11_01_01_10
    data7 = demand.to_bytes(2, 'little') + bytes([0b11010110, 125, 0xFF, 0xFF, 0xFF])
    assert m.arbitration_id == XBR_ID and bytes(m.data) == signed(XBR_ID, data7, 0)


# --- encoder ---------------------------------------------------------------------------------------

def test_the_encoder_refuses_what_it_cannot_send_honestly():
    enc = InterventionEncoder()
    for bad in (ExternalBrakeRequest(XbrControlMode.MAXIMUM, math.nan, 1.0),
                ExternalBrakeRequest(XbrControlMode.MAXIMUM, -20.0, 1.0),
                ExternalBrakeRequest(XbrControlMode.MAXIMUM, None, 1.0),
                ExternalBrakeRequest(XbrControlMode.ADDITION, -1.0, None),
                ExternalBrakeRequest(XbrControlMode.ADDITION, -1.0, 1.5)):
        with pytest.raises(ValueError):
            enc.encode_xbr(bad)
    for fraction in (-0.01, 1.01, math.inf):
        with pytest.raises(ValueError):
            enc.encode_axle_groups(AxleGroupIntervention(
                steer=AxleGroupCommand(AxleGroupMode.LIMIT, fraction)))
    off = enc.encode_xbr(ExternalBrakeRequest())          # override disabled: demand not available
    assert bytes(off.data[:2]) == b'\xff\xff'


requests = st.builds(ExternalBrakeRequest, st.sampled_from([XbrControlMode.ADDITION, XbrControlMode.MAXIMUM]),
                     st.floats(-15.687, 15.687), st.floats(0.0, 1.0), st.sampled_from(XbrPriority),
                     st.sampled_from(XbrEbiMode))
commands = st.builds(AxleGroupCommand, st.sampled_from(AxleGroupMode),
                     st.one_of(st.none(), st.floats(0.0, 1.0)))


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(requests, st.builds(AxleGroupIntervention, commands, commands, commands)),
                min_size=1, max_size=20))
def test_valid_frames_round_trip_within_half_a_bit(stream):
    enc, rx = InterventionEncoder(), InterventionReceiver()
    for k, (xbr, axle) in enumerate(stream):
        vx = rx.receive(enc.encode_xbr(xbr), k * CYCLE)
        va = rx.receive(enc.encode_axle_groups(axle), k * CYCLE)
        assert vx.accepted and va.accepted, (vx, va)
        got = vx.value
        assert (got.control_mode, got.priority, got.ebi_mode) == \
            (xbr.control_mode, xbr.priority, xbr.ebi_mode)
        assert abs(got.acceleration_demand - xbr.acceleration_demand) <= 0.5 / 2048 + 1e-9
        assert abs(got.urgency - xbr.urgency) <= 0.002 + 1e-9
        for g in AxleGroup:
            want, have = axle.command(g), va.value.command(g)
            assert have.mode == want.mode
            assert (have.allowed_fraction is None) == (want.allowed_fraction is None)
            if want.allowed_fraction is not None:
                assert abs(have.allowed_fraction - want.allowed_fraction) <= 0.002 + 1e-9
    st_ = rx.status(len(stream) * CYCLE - CYCLE)
    assert st_.xbr.state == ACTIVE and rx.counts['XBR.accepted'] == len(stream)


@given(commands, st.floats(0.0, 1.3e6))
def test_an_axle_group_command_never_allows_more_than_the_driver_asks(cmd, driver):
    allowed = cmd.allowed_pressure(driver)
    assert 0.0 <= allowed <= driver
    if cmd.mode == AxleGroupMode.RELEASE:
        assert allowed == 0.0
    elif cmd.mode == AxleGroupMode.LIMIT and cmd.allowed_fraction is not None:
        assert allowed == pytest.approx(cmd.allowed_fraction * driver)
    else:                                    # no intervention, or a limit "not available"
        assert allowed == driver


# --- strict receiver -------------------------------------------------------------------------------

def _xbr_bytes(demand_raw: int = 0x657F, mode: int = 2, ebi: int = 0, prio: int = 0,
               urgency: int = 250) -> bytes:
    return demand_raw.to_bytes(2, 'little') + bytes([0xC0 | mode << 4 | prio << 2 | ebi, urgency,
                                                     0xFF, 0xFF, 0xFF])


def _axle_bytes(fractions=(0xFF, 0xFF, 0xFF), modes=(0, 2, 0)) -> bytes:
    return bytes(fractions) + bytes([modes[1] << 4 | modes[0], 0xF0 | modes[2], 0xFF, 0xFF])


@pytest.mark.parametrize('data7, reason', [
    (_xbr_bytes(mode=3), 'reserved_value:ControlMode'),
    (_xbr_bytes(ebi=3), 'reserved_value:EBIMode'),
    (_xbr_bytes(demand_raw=0xFE00), 'error_value:ExternalAccelerationDemand'),
    (_xbr_bytes(demand_raw=0xFB10), 'reserved_value:ExternalAccelerationDemand'),
    (_xbr_bytes(demand_raw=0xFFFF), 'not_available:ExternalAccelerationDemand'),
    (_xbr_bytes(urgency=0xFB), 'reserved_value:Urgency'),
    (_xbr_bytes(urgency=0xFF), 'not_available:Urgency'),
])
def test_an_xbr_with_a_reserved_or_missing_value_is_refused_with_the_field(data7, reason):
    rx = InterventionReceiver()
    v = rx.receive_frame(XBR_ID, signed(XBR_ID, data7, 0), 0.0)
    assert not v.accepted and v.reason == reason and v.value is None
    st_ = rx.status(0.0)
    assert st_.xbr.state == REJECTED and st_.xbr_request is None and st_.dtcs()[0].fmi == 19
    assert rx.counts[f'XBR.{reason.split(":")[0]}'] == 1


def test_override_disabled_needs_no_demand():
    rx = InterventionReceiver()
    v = rx.receive_frame(XBR_ID, signed(XBR_ID, _xbr_bytes(0xFFFF, mode=0, urgency=0xFF), 0), 0.0)
    assert v.accepted and not v.value.active
    assert rx.status(0.0).xbr.state == IDLE and rx.status(0.0).faults == ()


@pytest.mark.parametrize('fractions, modes, reason', [
    ((0xFF, 0xFF, 0xFF), (0, 3, 0), 'reserved_value:DriveMode'),
    ((0xFF, 0xFF, 0xFF), (14, 0, 0), 'error_value:SteerMode'),
    ((0xFF, 0xFF, 0xFF), (0, 0, 15), 'not_available:TrailerMode'),
    ((0xFF, 0xFB, 0xFF), (0, 1, 0), 'reserved_value:DriveAllowedFraction'),
    ((0xFE, 0xFF, 0xFF), (1, 0, 0), 'error_value:SteerAllowedFraction'),
])
def test_an_axle_group_frame_with_a_bad_field_is_refused(fractions, modes, reason):
    rx = InterventionReceiver()
    v = rx.receive_frame(AXLE_ID, signed(AXLE_ID, _axle_bytes(fractions, modes), 0), 0.0)
    assert not v.accepted and v.reason == reason
    assert rx.status(0.0).axle_group_request is None


def test_not_available_fraction_means_no_limit():
    rx = InterventionReceiver()
    v = rx.receive_frame(AXLE_ID, signed(AXLE_ID, _axle_bytes((0xFF, 0xFF, 0xFF), (1, 2, 1)), 0), 0.0)
    assert v.accepted and v.value.steer == AxleGroupCommand(AxleGroupMode.LIMIT, None)
    assert v.value.steer.allowed_pressure(4e5) == 4e5 and v.value.drive.allowed_pressure(4e5) == 0.0


def test_checksum_length_and_counter_sequence():
    enc, rx = InterventionEncoder(), InterventionReceiver()
    frames = [enc.encode_xbr(BRAKING) for _ in range(20)]          # counters 0..15, 0..3
    assert all(rx.receive(m, k * CYCLE).accepted for k, m in enumerate(frames[:3]))
    bad = bytearray(frames[3].data)
    bad[0] ^= 0x01
    assert rx.receive_frame(XBR_ID, bytes(bad), 3 * CYCLE).reason == 'bad_checksum'
    # the corrupted frame's counter is not trusted: the next one is a skip, then in sequence again
    assert rx.receive(frames[4], 4 * CYCLE).reason == 'counter_skip'
    assert rx.receive(frames[5], 5 * CYCLE).accepted
    assert rx.receive(frames[5], 6 * CYCLE).reason == 'counter_repeat'          # replayed
    assert rx.receive_frame(XBR_ID, bytes(frames[6].data[:7]), 6 * CYCLE).reason == 'wrong_dlc'
    assert all(rx.receive(m, (6 + k) * CYCLE).accepted for k, m in enumerate(frames[6:]))  # wraps 15 -> 0
    # after a gap longer than three cycles a new sequence may start anywhere
    assert rx.receive(frames[2], 30 * CYCLE).accepted
    assert rx.counts == {'XBR.accepted': 19, 'XBR.bad_checksum': 1, 'XBR.counter_skip': 1,
                         'XBR.counter_repeat': 1, 'XBR.wrong_dlc': 1}


def test_only_the_configured_sender_to_the_brakes_is_heard_at_any_priority():
    enc, rx = InterventionEncoder(), InterventionReceiver()
    m = enc.encode_xbr(BRAKING)
    assert not rx.handles(pack_id(3, 0x0400, 0x2A, SA_TRACTOR_ABS))      # another requester (ACC)
    assert not rx.handles(pack_id(3, 0x0400, SA_STABILITY, 0xFF))        # not to the brakes
    assert rx.receive(can.Message(arbitration_id=pack_id(3, 0x0400, 0x2A, 0x0B), data=m.data), 0.0) is None
    low = (6 << 26) | (m.arbitration_id & 0x03FFFFFF)        # the checksum covers the priority bits
    assert rx.receive_frame(low, bytes(m.data), 0.0).reason == 'bad_checksum'
    v = rx.receive_frame(low, signed(low, bytes(m.data[:7]), m.data[7] & 0x0F), 0.1)
    assert v.accepted
    other = InterventionReceiver(source=0x2A)
    assert other.handles(pack_id(3, 0x0400, 0x2A, SA_TRACTOR_ABS)) and not other.handles(XBR_ID)


def test_timeouts_withdrawal_and_recovery():
    enc, rx = InterventionEncoder(), InterventionReceiver()
    assert rx.status(0.0).axle_groups.reason == NEVER_RECEIVED and not rx.status(0.0).faults
    for k in range(5):
        rx.receive(enc.encode_axle_groups(DRIVE_RELEASE), k * CYCLE)
    t_last = 4 * CYCLE
    assert rx.status(t_last + 3 * CYCLE - 1e-6).axle_group_request == DRIVE_RELEASE  # 3 cycles: on
    late = rx.status(t_last + 3 * CYCLE + 1e-3)
    assert late.axle_groups.state == TIMEOUT and late.axle_group_request is None
    assert late.dtcs()[0].spn == 520192 and late.dtcs()[0].fmi == 9
    rx.status(t_last + 1.0)
    assert rx.counts['AxleGroupIntervention.timeout'] == 1                        # counted once
    rx.receive(enc.encode_axle_groups(DRIVE_RELEASE), t_last + 1.0)
    assert rx.status(t_last + 1.0).axle_groups.state == ACTIVE                     # recovers
    # a withdrawn intervention followed by silence is idle, not a fault
    rx.receive(enc.encode_axle_groups(AxleGroupIntervention()), t_last + 1.02)
    for t in (t_last + 1.03, t_last + 5.0):
        s = rx.status(t)
        assert s.axle_groups.state == IDLE and s.axle_groups.reason == WITHDRAWN and not s.faults
    # a refused frame stays a fault, then a timeout, until a valid frame comes
    bad = bytearray(enc.encode_axle_groups(DRIVE_RELEASE).data)
    bad[7] ^= 0x10
    rx.receive_frame(AXLE_ID, bytes(bad), 6.0)
    assert rx.status(6.01).axle_groups.state == REJECTED
    assert rx.status(6.2).axle_groups.state == TIMEOUT


# --- 10⁴ fuzzed and replayed frames ----------------------------------------------------------------

def test_ten_thousand_fuzzed_or_replayed_frames_give_a_request_only_when_valid():
    rx, oracle = InterventionReceiver(), Oracle()
    latest_valid: dict[str, tuple[float, object]] = {}
    accepted = refused = active_steps = 0
    for ident, data, t in stream(11, 10_000):
        v = rx.receive_frame(ident, data, t)
        assert v.accepted == oracle.valid(ident, data, t), (hex(ident), data.hex(), t, v)
        if v.accepted:
            accepted += 1
            latest_valid[v.frame] = (t, v.value)
        else:
            refused += 1
            latest_valid.pop(v.frame, None)      # a refused frame withdraws the request
        s = rx.status(t)
        for fs in (s.xbr, s.axle_groups):
            if fs.request is not None:
                active_steps += 1
                t_valid, value = latest_valid[fs.frame]
                assert fs.request == value and value.active and t - t_valid <= 3 * CYCLE
            else:
                assert fs.frame not in latest_valid or not latest_valid[fs.frame][1].active \
                    or t - latest_valid[fs.frame][0] > 3 * CYCLE
    # the stream exercised both outcomes in earnest
    assert accepted > 1000 and refused > 3000 and active_steps > 500

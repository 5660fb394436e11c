"""Groups matched by PGN from configured senders, at any priority; senders ranked; traffic not read
tallied in bounded memory; EBC2 hub speeds range-checked (no ROS)."""
from __future__ import annotations

import math
import random

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jackknife_ros.can.database import load_database
from jackknife_ros.can.decoder import J1939Decoder, bind_sources
from jackknife_ros.can.encoder import J1939Encoder
from jackknife_ros.can.groups import Ccvs1, Decoded, DiagnosticLamps, Dtc, Ebc1, Ebc2, Hrw, Vdc2
from jackknife_ros.can.health import NOT_AVAILABLE, TopCounts
from jackknife_ros.can.ids import KMH, SA_TRACTOR_ABS, SA_TRAILER_ABS, SA_VDC, group_key, pack_id
from jackknife_ros.can.sensors import DEFAULT_SOURCES, J1939SensorAssembler, bridge_sources

DB = load_database()
ENC = J1939Encoder()
#: One frame of each group the observer needs, with the value it carries.
FRAMES = {
    'VDC2': (ENC.encode_vdc2(0.5, 0.1, 1.5, -0.5)[0], Vdc2),
    'CCVS1': (ENC.encode_ccvs1(21.0)[0], Ccvs1),
    'EBC1': (ENC.encode_ebc1(abs_active=True, brake_pedal_position=0.4, abs_fully_operational=True,
                             amber_warning=False, trailer_abs_active=None)[0], Ebc1),
    'EBC2': (ENC.encode_ebc2(20.0, [0.1, -0.1, 0.2, 0.0, -0.3, 0.3])[0], Ebc2),
    'HRW': (ENC.encode_hrw(SA_TRACTOR_ABS, 20.0, 20.1, 19.9, 20.2)[0], Hrw),
    'HRW_Trailer': (ENC.encode_hrw(SA_TRAILER_ABS, 19.0, 19.1)[0], Hrw),
}
addresses = st.integers(0, 0xFD)


def _readdress(msg: can.Message, priority: int, source: int) -> tuple[int, bytes]:
    return (priority << 26) | group_key(msg.arbitration_id) | source, bytes(msg.data)


def _fields(value) -> dict:
    return {k: getattr(value, k) for k in value.__slots__ if k != 'source'}


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(sorted(FRAMES)), addresses, st.integers(0, 7))
def test_each_group_is_decoded_from_any_configured_sender_at_any_priority(name, source, priority):
    msg, kind = FRAMES[name]
    reference = J1939Decoder().decode(msg, 0.0).value
    dec = J1939Decoder(sources={'HRW': (), 'HRW_Trailer': (), name: (source,)})   # HRW: one role
    d = dec.decode_frame(*_readdress(msg, priority, source), 0.0)
    assert d is not None and d.name == name and d.source == source and isinstance(d.value, kind)
    assert _fields(d.value) == _fields(reference)
    if isinstance(d.value, Hrw):
        assert d.value.source == source
    other = (source + 1 + random.Random(source).randrange(0xFD)) % 0xFE
    assert dec.decode_frame(*_readdress(msg, priority, other), 0.0) is None
    assert dec.health.unknown.total == 1 and set(dec.health.problems) <= {NOT_AVAILABLE}


def test_several_senders_of_one_group_are_all_read():
    dec = J1939Decoder(sources={'CCVS1': (0x00, 0x17, 0x31)})
    msg = FRAMES['CCVS1'][0]
    got = [dec.decode_frame(*_readdress(msg, 6, sa), 0.0) for sa in (0x00, 0x17, 0x31, 0x0B)]
    assert [d.source for d in got[:3]] == [0x00, 0x17, 0x31] and got[3] is None


def test_bad_source_configuration_is_refused_with_the_reason():
    with pytest.raises(ValueError, match='0-253'):
        bind_sources(DB, {'VDC2': (0xFE,)})
    with pytest.raises(ValueError, match='0-253'):
        bind_sources(DB, {'VDC2': (True,)})
    with pytest.raises(ValueError, match='both HRW and HRW_Trailer'):
        bind_sources(DB, {'HRW_Trailer': (SA_TRACTOR_ABS,)})
    with pytest.raises(ValueError, match='twice'):
        bind_sources(DB, {'VDC2': (0x3E, 0x3E)})
    with pytest.raises(ValueError, match="'XBR2'"):
        bind_sources(DB, {'XBR2': (0x3E,)})
    with pytest.raises(ValueError, match='reads no frame EBC3'):
        bridge_sources(DB, {'EBC3': (0x0B,)})


def test_the_bridge_reads_only_the_observers_groups():
    bound = bridge_sources(DB)
    assert {n for n, sas in bound.items() if sas} == set(DEFAULT_SOURCES)
    assert bound['VDC2'] == (SA_VDC, SA_TRACTOR_ABS)
    dec = J1939Decoder(DB, bound)
    assert dec.decode(ENC.encode_wheel_speeds([10.0] * 10)[0], 0.0) is None   # plant I/O
    assert dec.health.unknown.total == 1


def test_transport_sessions_of_other_senders_and_groups_are_not_problems():
    dec = J1939Decoder()
    lamps_only = bytes([0x00, 0xFF]) + bytes(4) + bytes(4)
    for sa in (0x00, SA_TRACTOR_ABS):   # engine DM1 (not read) / brakes' component id (other PGN)
        pgn = 0xFECA if sa == 0x00 else 0xFEEB
        cm = bytes([0x20, 10, 0, 2, 0xFF]) + pgn.to_bytes(3, 'little')
        dec.decode_frame(pack_id(7, 0xEC00, sa, 0xFF), cm, 0.0)
        dec.decode_frame(pack_id(7, 0xEB00, sa, 0xFF), bytes([1]) + lamps_only[:7], 0.05)
        dec.decode_frame(pack_id(7, 0xEB00, sa, 0xFF), bytes([2]) + lamps_only[7:] + b'\xff' * 4, 0.1)
    assert not dec.health.problems and dec.health.unknown.total == 6
    # and the brakes' own DM1 by BAM is still read afterwards
    fault = Dtc(789, 2, 1)
    msgs = ENC.encode_dm1(SA_TRACTOR_ABS, DiagnosticLamps(amber_warning=True), [fault] * 3)
    assert [dec.decode(m, 1.0) for m in msgs][-1].value.faults == (fault,) * 3


# --- ranking senders -------------------------------------------------------------------------------

def _decoded(name: str, source: int, value) -> Decoded:
    return Decoded(name, source, 0, 0.0, value)


def test_a_less_preferred_sender_is_used_only_while_the_preferred_one_is_silent():
    a = J1939SensorAssembler()            # VDC2 from the cluster 0x3E, else the brakes 0x0B
    cluster, brakes = Vdc2(0.1, 0.1, 1.0, 0.0), Vdc2(0.2, 0.2, 2.0, 0.0)
    assert a.update(_decoded('VDC2', SA_TRACTOR_ABS, brakes), 0.000)[0].yaw_rate == 0.2
    assert a.update(_decoded('VDC2', SA_VDC, cluster), 0.005)[0].yaw_rate == 0.1
    assert a.update(_decoded('VDC2', SA_TRACTOR_ABS, brakes), 0.010) == []      # cluster fresh
    assert a.deferred == 1
    # the cluster falls silent: after 3 × 10 ms the brakes' VDC2 is used again
    assert a.update(_decoded('VDC2', SA_TRACTOR_ABS, brakes), 0.030) == []
    assert a.update(_decoded('VDC2', SA_TRACTOR_ABS, brakes), 0.040)[0].yaw_rate == 0.2


# --- EBC2 merge range -----------------------------------------------------------------------------

def test_ebc2_hub_speeds_outside_the_wheel_speed_range_are_dropped():
    a = J1939SensorAssembler()
    top = 250.99 * KMH
    s = a.update(_decoded('EBC2', SA_TRACTOR_ABS, Ebc2(top, (2.0, 0.0, -0.5, None, 0.0, 0.0))), 0.0)[0]
    assert math.isnan(s.wheel_speed[0]) and s.wheel_speed[1] == top
    assert s.wheel_speed[2] == pytest.approx(top - 0.5) and math.isnan(s.wheel_speed[3])
    assert a.ebc2_out_of_range == 1
    res = KMH / 16
    s = a.update(_decoded('EBC2', SA_TRACTOR_ABS, Ebc2(0.0, (-res, -2 * res, 0.0, res, 0, 0))), 0.1)[0]
    assert s.wheel_speed[0] == 0.0                 # one LSB below standstill: rounding
    assert math.isnan(s.wheel_speed[1])            # further below: not a speed
    assert s.wheel_speed[3] == pytest.approx(res) and a.ebc2_out_of_range == 2
    assert all(0.0 <= w <= a.max_wheel_speed for w in s.wheel_speed if not math.isnan(w))


# --- bounded tally --------------------------------------------------------------------------------

def test_top_counts_stay_bounded_and_keep_the_heavy_hitters():
    rng = random.Random(3)
    tally = TopCounts(capacity=16)
    truth: dict[str, int] = {}
    for _ in range(100_000):
        key = rng.choice(['EEC1', 'ETC1']) if rng.random() < 0.3 else f'{rng.randrange(1 << 29):08X}'
        tally.add(key)
        truth[key] = truth.get(key, 0) + 1
    assert tally.total == 100_000 and len(tally) == 16 and len(truth) > 60_000
    top = tally.top(2)
    assert {k for k, _, _ in top} == {'EEC1', 'ETC1'}
    for key, count, over in top:
        assert count - over <= truth[key] <= count
    with pytest.raises(ValueError):
        TopCounts(0)

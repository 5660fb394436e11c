"""Fuzzing the J1939 decoder: arbitrary ids and bytes never raise and never give NaN/inf or a value
outside its signal's physical range; SI round trips hold for arbitrary in-range values."""
from __future__ import annotations

import dataclasses
import enum
import math

import can
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jackknife_ros.can.database import MEASURED, load_database
from jackknife_ros.can.decoder import J1939Decoder
from jackknife_ros.can.encoder import J1939Encoder
from jackknife_ros.can.groups import Decoded
from jackknife_ros.can.ids import KMH, PGN_TP_CM, PGN_TP_DT, SA_TRACTOR_ABS, SA_TRAILER_ABS, pack_id

DB = load_database()
KNOWN_IDS = [DB.layout(n).frame_id for n in DB.frame_names]
TP_IDS = [pack_id(7, pgn, sa, 0xFF) for pgn in (PGN_TP_CM, PGN_TP_DT)
          for sa in (SA_TRACTOR_ABS, SA_TRAILER_ABS, 0x00)]
FUZZ = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])

ids = st.one_of(st.sampled_from(KNOWN_IDS + TP_IDS),
                st.sampled_from(KNOWN_IDS).map(lambda i: (i & 0x03FFFFFF) | (6 << 26)),
                st.integers(0, 0x1FFFFFFF), st.integers(-5, 1 << 32))
payloads = st.one_of(st.binary(min_size=8, max_size=8), st.binary(max_size=64))


def _numbers(obj):
    """Every float in a decoded value (recursing into dataclasses and tuples)."""
    if isinstance(obj, bool) or isinstance(obj, enum.Enum) or obj is None:
        return
    if isinstance(obj, float):
        yield obj
    elif isinstance(obj, tuple):
        for x in obj:
            yield from _numbers(x)
    elif dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            yield from _numbers(getattr(obj, f.name))


def _si_ranges(name: str) -> tuple[float, float]:
    lay = DB.layout(name)
    lo = min((s.raw_min * s.scale + s.offset) * s.si for s in lay.signals if s.kind == MEASURED)
    hi = max((s.raw_max * s.scale + s.offset) * s.si for s in lay.signals if s.kind == MEASURED)
    return lo, hi


RANGES = {n: _si_ranges(n) for n in DB.frame_names
          if any(s.kind == MEASURED for s in DB.layout(n).signals)}


def _check(d: Decoded | None) -> None:
    if d is None:
        return
    values = list(_numbers(d.value))
    assert all(math.isfinite(v) for v in values), d
    if d.name in RANGES:
        lo, hi = RANGES[d.name]
        assert all(lo - 1e-9 <= v <= hi + 1e-9 for v in values), d


@FUZZ
@given(ids, payloads, st.floats(-1e6, 1e6))
def test_arbitrary_frames_never_raise(arbitration_id, data, now):
    dec = J1939Decoder()
    _check(dec.decode_frame(arbitration_id, data, now))
    h = dec.health
    total = sum(h.decoded.values()) + sum(h.problems.values()) + h.unknown.total
    assert total >= 1 or arbitration_id in TP_IDS  # every frame is accounted for (TP may wait)


@FUZZ
@given(st.lists(st.tuples(st.sampled_from(KNOWN_IDS + TP_IDS), st.binary(min_size=8, max_size=8),
                          st.floats(0.0, 0.05)), max_size=40))
def test_frame_streams_never_raise(stream):
    """Stateful paths: counters, BAM sessions, timeouts over a random stream."""
    dec = J1939Decoder()
    dec.health.expect(DB.frame_names, now=0.0)
    t = 0.0
    for arbitration_id, data, dt in stream:
        t += dt
        _check(dec.decode_frame(arbitration_id, data, t))
        assert all(name in DB.frame_names for name in dec.health.stale(t))


@FUZZ
@given(st.builds(can.Message, arbitration_id=st.integers(0, 0x1FFFFFFF),
                 data=st.binary(max_size=8), is_extended_id=st.booleans(),
                 is_remote_frame=st.booleans(), is_error_frame=st.booleans()))
def test_arbitrary_messages_never_raise(msg):
    _check(J1939Decoder().decode(msg, 0.0))


speed = st.floats(0.0, 250.99 * KMH)


@FUZZ
@given(st.lists(st.one_of(speed, st.none()), min_size=10, max_size=10))
def test_wheel_speed_round_trip_within_half_lsb(speeds):
    enc, dec = J1939Encoder(), J1939Decoder()
    out = {}
    for m in enc.encode_wheel_speeds(speeds):
        v = dec.decode(m, 0.0).value
        out.update(zip(v.hubs, v.speed))
    for h, s in enumerate(speeds):
        if s is None:
            assert out[h] is None
        else:
            assert abs(out[h] - s) <= 0.5 / 256 * KMH + 1e-9
    assert not enc.saturated


@FUZZ
@given(st.floats(-31.374, 31.375), st.floats(-3.92, 3.9236), st.floats(-15.687, 15.6875),
       st.floats(-12.5, 12.5))
def test_vdc2_round_trip_within_half_lsb(swa, yaw, ay, ax):
    v = J1939Decoder().decode(J1939Encoder().encode_vdc2(swa, yaw, ay, ax)[0], 0.0).value
    assert abs(v.steering_wheel_angle - swa) <= 0.5 / 1024 + 1e-9
    assert abs(v.yaw_rate - yaw) <= 0.5 / 8192 + 1e-9
    assert abs(v.lateral_acceleration - ay) <= 0.5 / 2048 + 1e-9
    assert abs(v.longitudinal_acceleration - ax) <= 0.05 + 1e-9


@FUZZ
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=10, max_size=10),
       st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=10, max_size=10))
def test_any_float_encodes_to_a_frame_that_decodes_safely(pressures, torques):
    """NaN/inf go out as error indicators, out-of-range values saturate; nothing raises."""
    enc, dec = J1939Encoder(), J1939Decoder()
    for m in enc.encode_applied_brakes(pressures, torques):
        d = dec.decode(m, 0.0)
        _check(d)
        for h, p, t in zip(d.value.hubs, d.value.chamber_pressure, d.value.brake_torque):
            assert (p is None) == (not math.isfinite(pressures[h]))
            assert (t is None) == (not math.isfinite(torques[h]))

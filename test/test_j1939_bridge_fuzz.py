"""10⁵ fuzzed frames through j1939_bridge: no crash, no published value outside its signal's range,
and diagnostics whose size does not grow with the traffic."""
from __future__ import annotations

import math
import random
import uuid

import can
from rclpy.parameter import Parameter

from jackknife_ros import ros_messages as rm
from jackknife_ros import sensor_messages as sm
from jackknife_ros.can.database import MEASURED, load_database
from jackknife_ros.can.encoder import J1939Encoder
from jackknife_ros.can.ids import SA_TRACTOR_ABS, SA_TRAILER_ABS, group_key, pack_id
from jackknife_ros.can.sensors import DEFAULT_SOURCES
from jackknife_ros.nodes.j1939_bridge import J1939BridgeNode

DB = load_database()
N_FRAMES = 100_000
READ = sorted(DEFAULT_SOURCES)
SENDERS = sorted({sa for sas in DEFAULT_SOURCES.values() for sa in sas})


def _si_range(frame: str, signal: str) -> tuple[float, float]:
    s = DB.layout(frame).by_name[signal]
    assert s.kind == MEASURED
    return (s.raw_min * s.scale + s.offset) * s.si, (s.raw_max * s.scale + s.offset) * s.si


RANGES = {'yaw_rate': _si_range('VDC2', 'YawRate'),
          'lateral_accel': _si_range('VDC2', 'LateralAcceleration'),
          'longitudinal_accel': _si_range('VDC2', 'LongitudinalAcceleration'),
          'handwheel_angle': _si_range('VDC2', 'SteeringWheelAngle'),
          'wheel_speed': _si_range('HRW', 'FrontAxleLeftWheelSpeed')}


def _in_range(what: str, x: float) -> bool:
    lo, hi = RANGES[what]
    return math.isnan(x) or lo - 1e-9 <= x <= hi + 1e-9


def _value(rng: random.Random) -> float | None:
    roll = rng.random()
    if roll < 0.1:
        return None
    if roll < 0.2:
        return rng.choice([math.nan, math.inf, -math.inf, 1e300, -1e300])
    return rng.uniform(-100.0, 300.0)


def _encoded(enc: J1939Encoder, rng: random.Random) -> list[can.Message]:
    """Frames the project's encoder makes from arbitrary (often absurd) values."""
    v = lambda: _value(rng)   # noqa: E731
    kind = rng.randrange(5)
    if kind == 0:
        return enc.encode_vdc2(v(), v(), v(), v())
    if kind == 1:
        return enc.encode_hrw(rng.choice((SA_TRACTOR_ABS, SA_TRAILER_ABS)), v(), v())
    if kind == 2:
        return enc.encode_ebc2(v(), [rng.uniform(-3, 3) if rng.random() < 0.9 else v() for _ in range(6)])
    if kind == 3:
        return enc.encode_ccvs1(v())
    return enc.encode_ebc1(abs_active=rng.random() < 0.5, brake_pedal_position=v(),
                           abs_fully_operational=None, amber_warning=False, trailer_abs_active=True)


def fuzzed_frames(seed: int, n: int):
    """A seeded stream: frames of the groups the bridge reads from configured and other senders
    at any priority with random payloads and lengths; encoder frames with absurd values; transport
    protocol fragments; random 29-bit and 11-bit identifiers; remote and error frames."""
    rng = random.Random(seed)
    enc = J1939Encoder()
    pending: list[can.Message] = []
    ids = [DB.layout(n).frame_id for n in READ]
    while n > 0:
        if pending:
            yield pending.pop()
            n -= 1
            continue
        roll = rng.random()
        if roll < 0.4:
            sa = rng.choice(SENDERS) if rng.random() < 0.8 else rng.randrange(256)
            ident = (rng.randrange(8) << 26) | group_key(rng.choice(ids)) | sa
            dlc = 8 if rng.random() < 0.9 else rng.randrange(9)
            pending.append(can.Message(arbitration_id=ident, data=rng.randbytes(dlc)))
        elif roll < 0.55:
            pending.extend(reversed(_encoded(enc, rng)))
        elif roll < 0.65:
            pgn = rng.choice((0xEC00, 0xEB00))
            ident = pack_id(7, pgn, rng.choice((SA_TRACTOR_ABS, SA_TRAILER_ABS, 0x00)),
                            0xFF if rng.random() < 0.8 else rng.randrange(256))
            data = bytearray(rng.randbytes(8))
            if pgn == 0xEC00 and rng.random() < 0.5:
                data[0], data[5:8] = 0x20, (0xFECA).to_bytes(3, 'little')
            elif pgn == 0xEB00:
                data[0] = rng.randrange(1, 5)
            pending.append(can.Message(arbitration_id=ident, data=bytes(data)))
        elif roll < 0.9:
            pending.append(can.Message(arbitration_id=rng.randrange(1 << 29),
                                       data=rng.randbytes(rng.randrange(9))))
        elif roll < 0.95:
            pending.append(can.Message(arbitration_id=rng.randrange(1 << 11), is_extended_id=False,
                                       data=rng.randbytes(8)))
        else:
            pending.append(can.Message(arbitration_id=rng.randrange(1 << 29), is_remote_frame=True,
                                       is_error_frame=rng.random() < 0.5, dlc=8))


def _size(arr: rm.DiagnosticArray) -> tuple[int, int]:
    """(key/value pairs, characters) of a diagnostics message."""
    pairs = sum(len(st.values) for st in arr.status)
    chars = sum(len(st.message) + sum(len(k.key) + len(k.value) for k in st.values)
                for st in arr.status)
    return pairs, chars


def test_a_hundred_thousand_fuzzed_frames(ros_context):
    bridge = J1939BridgeNode(context=ros_context, parameter_overrides=[
        Parameter('can_channel', value=f'bridge-fuzz-{uuid.uuid4().hex[:8]}'),
        Parameter('diagnostics_period', value=3600.0)])
    out: dict[str, list] = {'imu': [], 'steering': [], 'wheels': [], 'diagnostics': []}
    for key, pub in (('imu', bridge.imu_pub), ('steering', bridge.steer_pub),
                     ('wheels', bridge.wheel_pub), ('diagnostics', bridge.diag_pub)):
        def record(msg, _sent=pub.publish, _into=out[key]):
            _into.append(msg)
            _sent(msg)
        pub.publish = record
    sizes = []
    try:
        for i, msg in enumerate(fuzzed_frames(14, N_FRAMES)):
            bridge._on_frame(msg)          # the notifier's entry point, exception guard included
            if i % 10_000 == 9_999:
                bridge.publish_diagnostics()
                sizes.append(_size(out['diagnostics'][-1]))
    finally:
        bridge.destroy_node()

    assert bridge.counts['handler_error'] == 0
    health = bridge.decoder.health
    accounted = sum(health.decoded.values()) + health.unknown.total + sum(health.problems.values())
    assert accounted >= N_FRAMES * 0.9           # TP packets of an open session count at its end
    assert len(health.unknown) <= health.unknown.capacity and health.unknown.total > N_FRAMES / 3
    # enough of each kind came through to mean something
    assert len(out['imu']) > 1000 and len(out['wheels']) > 1000

    for m in out['imu']:
        s = sm.parse_imu(m)
        assert _in_range('yaw_rate', s.yaw_rate) and _in_range('lateral_accel', s.lateral_accel)
        assert _in_range('longitudinal_accel', s.longitudinal_accel)
    for m in out['steering']:
        assert _in_range('handwheel_angle', sm.parse_steering(m).handwheel_angle)
    for m in out['wheels']:
        assert all(_in_range('wheel_speed', w) for w in sm.parse_wheel_speeds(m).wheel_speed)
    # some merged EBC2 hub speeds would have left the range: they were dropped, not published
    assert bridge.assembler.ebc2_out_of_range > 0

    # The diagnostics stopped growing after the first 10⁴ frames: bounded by the DBC, not the bus.
    pairs, chars = zip(*sizes)
    assert max(pairs) <= 70 and max(chars) <= 4000, sizes
    # A pair or two may come and go with wall-clock staleness of a source (seen 58 -> 59 on a loaded
    # machine); the unbounded growth this guards against was thousands of entries.
    assert abs(pairs[-1] - pairs[1]) <= 2 and abs(chars[-1] - chars[1]) < 200, sizes

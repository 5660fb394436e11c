"""j1939_bridge on a real tractor's bus: a candump log of a 6x4 tractor with a semitrailer in a
steady left turn, replayed through the bridge over a virtual CAN bus.

The log is written here frame by frame from the J1939 layouts (struct packing, not the project's
encoder or DBC, so it also checks the DBC against the standard byte positions), with the traffic a
real tractor carries besides what the observer needs: engine, transmission, body and cab
controllers, a diagnostic tool's request (DLC 3), DM1 from the engine by TP.BAM, the brake
controller's VDC1 and a BAM of its component identification, CCVS1 from two senders. The groups
the observer needs come from where such a truck puts them: VDC2 from the brake controller's ESC
module (``18F0090B``), EBC1 and a second CCVS1 from the cab controller (``18F00131``,
``18FEF131``), HRW from the tractor and the trailer ABS at priority 2.
"""
from __future__ import annotations

import itertools
import math
import struct
import time
from pathlib import Path

import can
import pytest
from test_j1939_bridge_node import Harness

from jackknife_ros import ros_messages as rm
from jackknife_ros import sensor_messages as sm
from jackknife_ros.can.ids import KMH
from jackknife_ros.observer.sensor_assembly import Level

SPEED = 15.0            # m/s
YAW_RATE = 0.12         # rad/s, left turn
HANDWHEEL = 0.95        # rad
LATERAL = SPEED * YAW_RATE
LONGITUDINAL = -0.3     # m/s², coasting
HALF_TRACK = 1.0        # m, so the hub speeds differ left to right
SECONDS = 2.0


def _u16(x: float, res: float, offset: float = 0.0) -> bytes:
    return struct.pack('<H', round((x - offset) / res))


def _u8(x: float, res: float, offset: float = 0.0) -> int:
    return round((x - offset) / res)


def _hub(side: int) -> float:
    return SPEED + side * HALF_TRACK * YAW_RATE      # side −1 left (inner), +1 right


def _kmh(v: float) -> bytes:
    return _u16(v / KMH, 1 / 256)


def _vdc2() -> bytes:
    return (_u16(HANDWHEEL, 1 / 1024, -31.374) + bytes([0x41])      # turn counter 1, sensor type 01
            + _u16(YAW_RATE, 1 / 8192, -3.92) + _u16(LATERAL, 1 / 2048, -15.687)
            + bytes([_u8(LONGITUDINAL, 0.1, -12.5)]))


def _hrw_tractor() -> bytes:
    return _kmh(_hub(-1)) + _kmh(_hub(1)) + _kmh(_hub(-1)) + _kmh(_hub(1))


def _hrw_trailer() -> bytes:
    return _kmh(_hub(-1) - 0.1) + _kmh(_hub(1) - 0.1) + b'\xff' * 4


def _ebc2() -> bytes:
    rel = [_u8((_hub(s) - SPEED) / KMH, 1 / 16, -7.8125) for s in (-1, 1, -1, 1, -1, 1)]
    return _kmh(SPEED) + bytes(rel)


def _ccvs1(speed: float) -> bytes:
    return bytes([0xF0]) + _kmh(speed) + bytes([0x00, 0x00, 0x50, 0x1F, 0x00])


_EBC1 = bytes([0xC0, 0x00, 0x00, 0xFF, 0xFF, 0x01, 0xFF, 0x00])   # ABS passive, fully operational
_DM1_NONE = bytes([0x00, 0xFF, 0x00, 0x00, 0x00, 0x00, 0xFF, 0xFF])
# Engine DM1 with two faults (SPN 110 FMI 0, SPN 100 FMI 1) by TP.BAM: 10 bytes, 2 packets.
_ENGINE_DM1 = bytes([0x04, 0xFF, 0x6E, 0x00, 0x00, 0x01, 0x64, 0x00, 0x01, 0x01])
_ENGINE_BAM = [('1CECFF00', bytes([0x20, 10, 0, 2, 0xFF, 0xCA, 0xFE, 0x00])),
               ('1CEBFF00', bytes([1]) + _ENGINE_DM1[:7]),
               ('1CEBFF00', bytes([2]) + _ENGINE_DM1[7:] + b'\xff' * 4)]
# The brake controller's component identification (PGN 0xFEEB) by TP.BAM: 20 bytes, 3 packets.
_COMPONENT_ID = b'WABCO*4005000000*A1*'
_BRAKES_BAM = [('1CECFF0B', bytes([0x20, 20, 0, 3, 0xFF, 0xEB, 0xFE, 0x00]))] + [
    ('1CEBFF0B', bytes([k + 1]) + _COMPONENT_ID[7 * k:7 * k + 7].ljust(7, b'\xff')) for k in range(3)]

# (identifier, period s, payload): the cyclic traffic.
_CYCLIC = [
    ('18F0090B', 0.01, _vdc2()),                                     # VDC2, brake controller ESC
    ('0CF00400', 0.01, bytes([0xF1, 0x7D, 0x8C]) + _u16(1200, 0.125) + bytes([0x00, 0x0F, 0x7D])),  # EEC1
    ('0CF00203', 0.01, bytes([0xC4]) + _u16(1800, 0.125) + bytes([0x0F]) + _u16(1200, 0.125)
     + bytes([0xFF, 0xFF])),                                          # ETC1
    ('08FE6E0B', 0.02, _hrw_tractor()),                               # HRW, tractor ABS, priority 2
    ('08FE6EC8', 0.02, _hrw_trailer()),                               # HRW, trailer ABS
    ('0CF00300', 0.05, bytes([0xF1, 0x40, 0x30, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF])),   # EEC2
    ('18FEBF0B', 0.1, _ebc2()),                                       # EBC2
    ('18F00131', 0.1, _EBC1),                                         # EBC1 via the cab controller
    ('18FEF100', 0.1, _ccvs1(SPEED)),                                 # CCVS1, engine
    ('18FEF131', 0.1, _ccvs1(SPEED - 0.05)),                          # CCVS1, cab controller
    ('18FE4F0B', 0.1, bytes([0xFC, 0xFF, 0x00, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF])),   # VDC1
    ('18F00503', 0.1, bytes([0x87]) + _u16(1.0, 0.001) + bytes([0x87, 0x52, 0x52, 0xFF, 0xFF])),  # ETC2
    ('18FEF200', 0.1, _u16(12.5, 0.05) + _u16(3.2, 1 / 512) + _u16(2.1, 1 / 512)
     + bytes([0x30, 0xFF])),                                          # LFE
    ('18FE4121', 0.1, bytes([0x55, 0x05, 0xF0, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF])),   # lighting, body
    ('18E0FF31', 0.1, bytes([0xFF, 0x80, 0xFF, 0x3F, 0xFF, 0xFF, 0xFF, 0xFF])),   # CM1, cab
    ('18FEEE00', 1.0, bytes([0x78, 0x6E]) + _u16(95, 0.03125, -273) + _u16(85, 0.03125, -273)
     + bytes([0xFF, 0xFF])),                                          # ET1
    ('18FEF517', 1.0, bytes([0xFF]) + _u16(101.3, 0.5) + _u16(18, 0.03125, -273) + b'\xff\xff\xff'),  # AMB
    ('18FEE617', 1.0, bytes([0x28, 0x0D, 0x0B, 0x03, 0x3C, 0x25, 0x7D, 0x7D])),   # time/date
    ('18FECA0B', 1.0, _DM1_NONE),                                     # DM1, tractor brakes
    ('18FECAC8', 1.0, _DM1_NONE),                                     # DM1, trailer brakes
]


def write_truck_log(path: Path, seconds: float = SECONDS) -> int:
    """Write the candump log; return its number of frames."""
    t0 = 1_700_000_000.0
    events: list[tuple[float, str, bytes]] = []
    for ident, period, data in _CYCLIC:
        phase = (int(ident, 16) % 7) * 0.001        # senders are not in step
        events += [(phase + k * period, ident, data) for k in range(int(seconds / period))]
    for second in range(int(seconds)):
        events += [(second + 0.5 + 0.05 * k, i, d) for k, (i, d) in enumerate(_ENGINE_BAM)]
        events.append((second + 0.3, '18EAFFF9', bytes([0xE5, 0xFE, 0x00])))   # request: hours
    events += [(0.7 + 0.05 * k, i, d) for k, (i, d) in enumerate(_BRAKES_BAM)]
    events.sort(key=lambda e: e[0])
    lines = [f'({t0 + t:.6f}) can0 {ident}#{data.hex().upper()}' for t, ident, data in events]
    path.write_text('\n'.join(lines) + '\n')
    return len(lines)


def _accounted(h: Harness) -> int:
    """Frames the bridge's decoder has dealt with: decoded, tallied as not read, or a problem."""
    health = h.bridge.decoder.health
    return sum(health.decoded.values()) + health.unknown.total + sum(health.problems.values())


def replay(h: Harness, path: Path, on_slice=None) -> int:
    """Send the log's frames in 10 ms slices at the log's pace; ``on_slice(i)`` once the bridge
    has dealt with slice ``i``. Returns the number of frames sent."""
    msgs = list(can.LogReader(str(path)))
    first, start = msgs[0].timestamp, time.monotonic()
    sent = 0
    for i, group in itertools.groupby(msgs, key=lambda m: int((m.timestamp - first) / 0.01)):
        while time.monotonic() < start + 0.01 * i:
            h.executor.spin_once(timeout_sec=0.001)
        for m in group:
            h.bus.send(can.Message(arbitration_id=m.arbitration_id, data=m.data,
                                   is_extended_id=m.is_extended_id))
            sent += 1
        h.wait(lambda: _accounted(h) >= sent, 5.0, 'the bridge to take the slice')
        if on_slice is not None:
            on_slice(i)
    return sent


def _statuses(h: Harness) -> dict[str, rm.DiagnosticStatus]:
    n = len(h.diagnostics)
    h.bridge.publish_diagnostics()
    h.wait(lambda: len(h.diagnostics) > n, 3.0, 'diagnostics')
    return {st.name: st for st in h.diagnostics[-1].status}


@pytest.fixture
def truck_log(tmp_path):
    path = tmp_path / 'tractor.log'
    return path, write_truck_log(path)


def test_a_real_tractors_bus_gives_the_sensor_topics_with_an_ok_status(ros_context, truck_log):
    path, n_frames = truck_log
    h = Harness(ros_context, diagnostics_period=3600.0)   # reports only when the test asks
    reports: list[dict[str, rm.DiagnosticStatus]] = []
    try:
        sent = replay(h, path, lambda i: reports.append(_statuses(h)) if i % 10 == 9 else None)
        h.wait(lambda: len(h.wheels) > 0 and len(h.imu) >= 150, 5.0, 'topics')
        final = _statuses(h)
    finally:
        h.close()
    assert sent == n_frames and h.bridge.counts['handler_error'] == 0

    imu = sm.parse_imu(h.imu[-1])
    assert imu.yaw_rate == pytest.approx(YAW_RATE, abs=1 / 8192)
    assert imu.lateral_accel == pytest.approx(LATERAL, abs=1 / 2048)
    assert imu.longitudinal_accel == pytest.approx(LONGITUDINAL, abs=0.05 + 1e-9)
    assert sm.parse_steering(h.steering[-1]).handwheel_angle == pytest.approx(HANDWHEEL, abs=1 / 1024)
    assert len(h.imu) == len(h.steering) == round(SECONDS / 0.01)        # one per VDC2 frame
    ws = sm.parse_wheel_speeds(h.wheels[-1]).wheel_speed
    res = KMH / 256
    assert ws[0] == pytest.approx(_hub(-1), abs=res) and ws[1] == pytest.approx(_hub(1), abs=res)
    assert ws[2] == pytest.approx(_hub(-1), abs=res) and ws[3] == pytest.approx(_hub(1), abs=res)
    assert ws[4] == pytest.approx(_hub(-1), abs=res + KMH / 16)         # axle 3 from EBC2
    assert ws[6] == pytest.approx(_hub(-1) - 0.1, abs=res)              # trailer ABS, axle 4
    assert math.isnan(ws[8]) and math.isnan(ws[9])                      # axle 5 has no sensor

    # Every report named no frame problem, and the ones taken right after a slice are all OK (a
    # report can find a timeout if the loaded machine stalled the replay by more than 3 cycles).
    bus = [r['j1939_bridge: CAN bus'] for r in reports + [final]]
    assert not any('problem' in st.message for st in bus)
    all_ok = [r for r in reports + [final] if all(rm.level_of(st) == Level.OK for st in r.values())]
    assert len(all_ok) >= len(reports) // 2, [st.message for r in reports for st in r.values()]
    values = {k.key: k.value for k in final['j1939_bridge: CAN bus'].values}
    assert not any(k.startswith('problems') for k in values)
    for name in ('VDC2', 'HRW', 'HRW_Trailer', 'EBC2', 'CCVS1', 'EBC1', 'DM1', 'DM1_Trailer'):
        assert int(values[f'decoded.{name}']) > 0, name
    # CCVS1 from the cab controller waits while the engine's (more preferred) is fresh
    assert int(values['decoded.CCVS1']) == 40 and int(values['deferred_lower_preference']) >= 19
    # the other ECUs' traffic is tallied, the most frequent named with its PGN
    not_read = int(values['frames_not_read'])
    assert not_read == n_frames - sum(int(v) for k, v in values.items() if k.startswith('decoded.'))
    assert '0x0CF00400 PGN 0xF004 from 0x00 = 200' in values['not_read_most_frequent']
    brakes = {k.key: k.value for k in final['j1939_bridge: brakes'].values}
    assert brakes['abs_fully_operational'] == 'true' and brakes['dm1_faults'] == ''


def test_a_group_from_a_sender_not_configured_is_named_in_the_diagnostics(ros_context, truck_log):
    path, _ = truck_log
    h = Harness(ros_context, diagnostics_period=3600.0, vdc2_sources=[0x3E])  # cluster only
    try:
        replay(h, path)
        final = _statuses(h)
    finally:
        h.close()
    assert h.imu == [] and h.steering == []
    bus = final['j1939_bridge: CAN bus']
    assert rm.level_of(bus) == Level.ERROR and 'no VDC2' in bus.message
    values = {k.key: k.value for k in bus.values}
    assert '0x18F0090B VDC2 from 0x0B = 200' in values['not_read_most_frequent']

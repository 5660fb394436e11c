"""j1939_bridge on an in-process virtual CAN bus: J1939 frames in, sensor topics and diagnostics out.

Frames are built with the project's J1939Encoder (the same layouts a real cluster / ABS would send)
and sent from a second python-can bus on the same virtual channel; the test spins the bridge and a
listener node on one SingleThreadedExecutor. The assembler rules (HRW > EBC2 > CCVS1, saturation,
freshness) are also checked without ROS.
"""
from __future__ import annotations

import math
import time
import uuid
from typing import Callable

import can
import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from jackknife_ros import ros_messages as rm
from jackknife_ros import sensor_messages as sm
from jackknife_ros.can.encoder import J1939Encoder
from jackknife_ros.can.groups import Ccvs1, Decoded, Ebc2, Hrw, Vdc2
from jackknife_ros.can.ids import KMH, SA_TRACTOR_ABS, SA_TRAILER_ABS, group_key, pack_id
from jackknife_ros.can.sensors import EBC2_RELATIVE_LIMIT, J1939SensorAssembler
from jackknife_ros.nodes.j1939_bridge import J1939BridgeNode, main
from jackknife_ros.observer.sensor_assembly import ImuSample, Level, SteeringSample, WheelSpeedSample

NAN = math.nan
# Resolutions on the bus (can.md): yaw 1/8192 rad/s, lateral 1/2048 m/s², longitudinal 0.1 m/s²,
# steering 1/1024 rad, HRW 1/256 km/h, EBC2 relative 1/16 km/h.
YAW_RES, AY_RES, AX_RES, SWA_RES = 1 / 8192, 1 / 2048, 0.1, 1 / 1024
HRW_RES, EBC2_RES = KMH / 256, KMH / 16


class Harness:
    def __init__(self, ctx, **params) -> None:
        self.channel = f'bridge-test-{uuid.uuid4().hex[:8]}'
        params = {'can_interface': 'virtual', 'can_channel': self.channel,
                  'diagnostics_period': 0.1, **params}
        self.bridge = J1939BridgeNode(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        self.node = Node('bridge_test_listener', context=ctx)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.bridge)
        self.executor.add_node(self.node)
        self.imu: list = []
        self.steering: list = []
        self.wheels: list = []
        self.diagnostics: list = []
        n = self.node
        n.create_subscription(rm.Imu, rm.IMU_TOPIC, self.imu.append, rm.SENSOR_QOS)
        n.create_subscription(rm.JointState, rm.STEERING_TOPIC, self.steering.append, rm.SENSOR_QOS)
        n.create_subscription(rm.JointState, rm.WHEEL_SPEEDS_TOPIC, self.wheels.append, rm.SENSOR_QOS)
        n.create_subscription(rm.DiagnosticArray, rm.DIAGNOSTICS_TOPIC, self.diagnostics.append,
                              rm.DIAGNOSTICS_QOS)
        self.bus = can.Bus(interface='virtual', channel=self.channel)
        self.enc = J1939Encoder()
        self.wait(lambda: self.bridge.imu_pub.get_subscription_count() > 0
                  and self.bridge.wheel_pub.get_subscription_count() > 0, 5.0, 'discovery')

    def send(self, msgs) -> None:
        for m in ([msgs] if isinstance(msgs, can.Message) else msgs):
            self.bus.send(m)

    def wait(self, cond: Callable[[], bool], timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                raise AssertionError(f'timed out waiting for {what}')
            self.executor.spin_once(timeout_sec=0.005)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)

    def status(self, name: str):
        for arr in reversed(self.diagnostics):
            for st in arr.status:
                if st.name == name:
                    return st
        return None

    def bus_values(self) -> dict[str, str]:
        st = self.status('j1939_bridge: CAN bus')
        return {k.key: k.value for k in st.values} if st is not None else {}

    def close(self) -> None:
        self.bus.shutdown()
        self.executor.shutdown()
        self.node.destroy_node()
        self.bridge.destroy_node()


@pytest.fixture
def harness(ros_context):
    h = Harness(ros_context)
    yield h
    h.close()


def _vdc2(h: Harness, swa=0.75, yaw=0.1, ay=2.0, ax=-1.5):
    return h.enc.encode_vdc2(swa, yaw, ay, ax)


# --------------------------------------------------------------------------------------------------
def test_valid_frames_become_sensor_topics_in_si(harness):
    h = harness
    h.send(_vdc2(h))
    h.send(h.enc.encode_hrw(SA_TRACTOR_ABS, 20.0, 20.2, 19.8, 19.9))
    h.send(h.enc.encode_hrw(SA_TRAILER_ABS, 19.5, 19.6))
    # EBC2: front axle 20.1, rear axle 2 (L3/R3) 0.3 m/s slower than the front axle
    h.send(h.enc.encode_ebc2(20.1, [-0.1, 0.1, -0.3, -0.2, -0.3, -0.35]))
    h.wait(lambda: len(h.imu) >= 1 and len(h.steering) >= 1 and len(h.wheels) >= 3, 5.0, 'topics')

    imu = sm.parse_imu(h.imu[-1])
    assert imu.yaw_rate == pytest.approx(0.1, abs=YAW_RES)
    assert imu.lateral_accel == pytest.approx(2.0, abs=AY_RES)
    assert imu.longitudinal_accel == pytest.approx(-1.5, abs=AX_RES / 2 + 1e-9)
    assert h.imu[-1].orientation_covariance[0] == -1.0
    assert sm.parse_steering(h.steering[-1]).handwheel_angle == pytest.approx(0.75, abs=SWA_RES)
    # stamped with the receiving node's clock
    now = h.bridge.get_clock().now().nanoseconds * 1e-9
    assert 0 <= now - imu.stamp < 5.0

    ws = sm.parse_wheel_speeds(h.wheels[-1]).wheel_speed
    for hub, v in zip(range(4), (20.0, 20.2, 19.8, 19.9)):   # HRW has priority over EBC2
        assert ws[hub] == pytest.approx(v, abs=HRW_RES)
    assert ws[6] == pytest.approx(19.5, abs=HRW_RES) and ws[7] == pytest.approx(19.6, abs=HRW_RES)
    assert ws[4] == pytest.approx(19.8, abs=HRW_RES + EBC2_RES)   # L3 only from EBC2
    assert ws[5] == pytest.approx(19.75, abs=HRW_RES + EBC2_RES)
    assert math.isnan(ws[8]) and math.isnan(ws[9])               # no sensor on axle 5
    m = h.wheels[-1]
    assert len(m.name) == len(m.position) == len(m.velocity) == len(m.effort) == 10

    h.wait(lambda: int(h.bus_values().get('decoded.VDC2', 0)) >= 1, 3.0, 'diagnostics')
    v = h.bus_values()
    assert v['decoded.HRW'] == '1' and v['decoded.HRW_Trailer'] == '1' and v['decoded.EBC2'] == '1'
    assert h.bridge.counts['handler_error'] == 0


def test_malformed_frames_are_counted_and_never_become_numbers(harness):
    h = harness
    good = _vdc2(h)[0]
    short = can.Message(arbitration_id=good.arbitration_id, data=bytes(good.data[:7]), is_extended_id=True)
    reserved = bytearray(good.data)
    reserved[3:5] = (0xFB00).to_bytes(2, 'little')             # yaw rate in the reserved range
    reserved_yaw = can.Message(arbitration_id=good.arbitration_id, data=bytes(reserved), is_extended_id=True)
    not_available = h.enc.encode_vdc2(0.5, None, 1.0, 0.0)    # yaw rate "not available" (0xFFFF)
    error_value = h.enc.encode_vdc2(0.5, 0.05, NAN, 0.0)      # lateral accel "error" (0xFExx)
    h.send([short, reserved_yaw])
    h.send(not_available + error_value)
    h.send(_vdc2(h, yaw=0.2))                                  # and the bus goes on
    h.wait(lambda: len(h.imu) >= 4, 5.0, 'imu messages')
    h.wait(lambda: int(h.bus_values().get('decoded.VDC2', 0)) >= 4, 3.0, 'diagnostics')

    res, na, err, ok = (sm.parse_imu(m) for m in h.imu[-4:])
    assert math.isnan(res.yaw_rate) and math.isfinite(res.lateral_accel)
    assert math.isnan(na.yaw_rate) and na.lateral_accel == pytest.approx(1.0, abs=AY_RES)
    assert math.isnan(err.lateral_accel) and err.yaw_rate == pytest.approx(0.05, abs=YAW_RES)
    assert ok.yaw_rate == pytest.approx(0.2, abs=YAW_RES) and math.isfinite(ok.lateral_accel)
    assert len(h.imu) == 4                       # the short frame published nothing

    v = h.bus_values()
    assert v['problems.wrong_dlc'] == '1' and v['problems.reserved_value'] == '1'
    assert v['problems.not_available'] == '1' and v['problems.error_value'] == '1'
    assert 'wrong_dlc=1' in v['problems_by_frame.VDC2']
    # the first report after they arrived named the faults (not the legal "not available"), at WARN
    # or worse (ERROR once VDC2 stopped)
    reports = [st for arr in h.diagnostics for st in arr.status
               if st.name == 'j1939_bridge: CAN bus' and 'frame problem' in st.message]
    assert reports and all(rm.level_of(st) >= Level.WARN for st in reports)
    assert 'wrong_dlc=1' in reports[0].message and 'not_available' not in reports[0].message
    assert h.bridge.counts['handler_error'] == 0


def test_traffic_the_bridge_does_not_read_is_tallied_not_a_problem(harness):
    h = harness
    good = _vdc2(h)[0]
    foreign = [can.Message(arbitration_id=pack_id(6, 0xFEE6, 0xEE), data=bytes(8), is_extended_id=True),
               can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False),
               can.Message(arbitration_id=good.arbitration_id, is_remote_frame=True, dlc=8,
                           is_extended_id=True),
               h.enc.encode_brake_demand(300e3, True)[0]]          # plant I/O: not the bridge's
    for _ in range(5):
        h.send(_vdc2(h))
        h.send(foreign)
        h.spin(0.005)
    h.wait(lambda: int(h.bus_values().get('frames_not_read', 0)) >= 20, 3.0, 'diagnostics')
    v = h.bus_values()
    assert v['frames_not_read'] == '20' and not any(k.startswith('problems') for k in v)
    assert '0x18FEE6EE PGN 0xFEE6 from 0xEE = 5' in v['not_read_most_frequent']
    assert 'BrakeDemand from 0xFC = 5' in v['not_read_most_frequent']
    reports = [st for arr in h.diagnostics for st in arr.status if st.name == 'j1939_bridge: CAN bus'
               and int({k.key: k.value for k in st.values}['frames_not_read']) > 0]
    assert reports and not any('problem' in st.message for st in reports)


def test_vdc2_timeout_is_reported_as_an_error(harness):
    h = harness
    for _ in range(3):
        h.send(_vdc2(h))
        h.spin(0.005)
    h.wait(lambda: len(h.imu) >= 3, 5.0, 'imu')
    # 3 missed 10 ms cycles = 30 ms; wait well past it and for a diagnostics period
    h.spin(0.25)
    st = h.status('j1939_bridge: CAN bus')
    assert rm.level_of(st) == Level.ERROR and 'VDC2' in st.message
    assert 'VDC2' in {k.key: k.value for k in st.values}['stale_frames']
    assert rm.level_of(h.status('j1939_bridge: wheel speeds')) == Level.ERROR   # none ever came


def test_bad_interface_and_unavailable_socketcan_exit_with_error(capsys):
    import threading

    import rclpy
    guard = threading.Timer(10.0, rclpy.try_shutdown)   # never hang if a bus did open
    guard.start()
    try:
        assert main(['j1939_bridge', '--ros-args', '-p', 'can_interface:=carrier_pigeon']) == 1
        assert 'can_interface' in capsys.readouterr().err
        code = main(['j1939_bridge', '--ros-args', '-p', 'can_interface:=socketcan',
                     '-p', 'can_channel:=vcan_missing_42'])
    finally:
        guard.cancel()
    assert code == 1
    assert 'vcan_missing_42' in capsys.readouterr().err


def test_bad_source_addresses_exit_with_one_clear_line(capsys):
    assert main(['j1939_bridge', '--ros-args', '-p', 'vdc2_sources:=[62, 254]']) == 1
    err = capsys.readouterr().err
    assert "parameter 'vdc2_sources'" in err and '[0, 253], got 254' in err and 'Traceback' not in err
    assert main(['j1939_bridge', '--ros-args', '-p', 'hrw_sources:=[200]']) == 1
    assert 'both HRW and HRW_Trailer' in capsys.readouterr().err


def test_a_group_is_read_from_the_configured_sender_at_any_priority(ros_context):
    h = Harness(ros_context, vdc2_sources=[0x27], ccvs1_sources=[0x31])
    try:
        vdc2 = _vdc2(h, yaw=0.3)[0]
        ccvs1 = h.enc.encode_ccvs1(17.0)[0]
        moved = [can.Message(arbitration_id=(2 << 26) | group_key(vdc2.arbitration_id) | 0x27,
                             data=vdc2.data, is_extended_id=True),
                 can.Message(arbitration_id=(7 << 26) | group_key(ccvs1.arbitration_id) | 0x31,
                             data=ccvs1.data, is_extended_id=True)]
        h.send([vdc2] + moved)            # VDC2 from the cluster 0x3E is no longer read
        h.wait(lambda: len(h.imu) >= 1 and len(h.wheels) >= 1, 5.0, 'topics')
        h.spin(0.05)
    finally:
        h.close()
    assert len(h.imu) == 1 and sm.parse_imu(h.imu[0]).yaw_rate == pytest.approx(0.3, abs=YAW_RES)
    assert sm.parse_wheel_speeds(h.wheels[-1]).wheel_speed[0] == pytest.approx(17.0, abs=HRW_RES)
    assert h.bridge.decoder.health.unknown.total == 1


# --------------------------------------------------------------------------------------------------
# the message-free assembler

_NAMES = {Ebc2: 'EBC2', Hrw: 'HRW', Vdc2: 'VDC2', Ccvs1: 'CCVS1'}


def _dec(value, source: int = SA_TRACTOR_ABS) -> Decoded:
    return Decoded(_NAMES[type(value)], source, 0, 0.0, value)


def test_assembler_priorities_and_freshness():
    a = J1939SensorAssembler()
    a.update(_dec(Ebc2(20.0, (0.1, -0.1, 0.0, 0.0, -0.2, -0.2))), now=0.0)
    s = a.update(_dec(Hrw(SA_TRACTOR_ABS, 21.0, 21.0, 21.0, 21.0)), now=0.01)[0]
    assert s.wheel_speed[:4] == (21.0,) * 4 and s.wheel_speed[4] == pytest.approx(19.8)
    assert a.wheel_source[:6] == ['HRW'] * 4 + ['EBC2'] * 2
    # HRW stale after 3 × 20 ms: EBC2 takes over (fresh for 3 × 100 ms)
    s = a.wheel_sample(0.1)
    assert a.wheel_source[:4] == ['EBC2'] * 4 and s.wheel_speed[0] == pytest.approx(20.1)
    # everything stale: nan, no made-up value
    s = a.wheel_sample(1.0)
    assert all(math.isnan(x) for x in s.wheel_speed) and not any(a.wheel_source)


def test_assembler_drops_saturated_ebc2_and_not_available_values():
    a = J1939SensorAssembler()
    s = a.update(_dec(Ebc2(15.0, (-EBC2_RELATIVE_LIMIT, 0.0, None, 0.0, EBC2_RELATIVE_LIMIT, 0.0))), 0.0)[0]
    assert math.isnan(s.wheel_speed[0]) and math.isnan(s.wheel_speed[4])   # saturated (locked?)
    assert math.isnan(s.wheel_speed[2])                                    # not available
    assert s.wheel_speed[1] == 15.0 and a.ebc2_saturated == 2
    imu, steer = a.update(_dec(Vdc2(None, 0.1, None, -1.0)), 0.0)
    assert isinstance(imu, ImuSample) and isinstance(steer, SteeringSample)
    assert math.isnan(steer.handwheel_angle) and math.isnan(imu.lateral_accel) and imu.yaw_rate == 0.1


def test_ccvs1_is_only_a_fallback():
    a = J1939SensorAssembler()
    out = a.update(_dec(Ccvs1(12.0)), 0.0)
    assert len(out) == 1 and isinstance(out[0], WheelSpeedSample)
    assert out[0].wheel_speed[:2] == (12.0, 12.0) and a.wheel_source[:2] == ['CCVS1'] * 2
    assert all(math.isnan(x) for x in out[0].wheel_speed[2:])
    a.update(_dec(Hrw(SA_TRACTOR_ABS, 11.0, 11.0, 11.0, 11.0)), 0.01)
    assert a.update(_dec(Ccvs1(12.0)), 0.02) == []          # wheel speeds fresh: not used
    assert a.wheel_sample(0.02).wheel_speed[0] == 11.0
    b = J1939SensorAssembler(ccvs1_fallback=False)
    assert b.update(_dec(Ccvs1(12.0)), 0.0) == []


def test_bridge_feeds_the_observer_under_the_events_executor(ros_context):
    """The observer runs unchanged on J1939 data: bridge + ekf_observer on rclpy's EventsExecutor
    (which has no guard conditions: the bridge publishes from the CAN thread). A steady left turn on
    the bus gives a finite, steady hitch estimate of the sign a left turn has (γ < 0)."""
    from rclpy.experimental import EventsExecutor

    from jackknife_ros.nodes.ekf_observer import EkfObserverNode

    channel = f'bridge-events-{uuid.uuid4().hex[:8]}'
    bridge = J1939BridgeNode(context=ros_context, parameter_overrides=[
        Parameter('can_channel', value=channel)])
    observer = EkfObserverNode(context=ros_context, parameter_overrides=[Parameter('rate', value=100.0)])
    listener = Node('events_listener', context=ros_context)
    hitch: list = []
    listener.create_subscription(rm.JointState, rm.HITCH_TOPIC, hitch.append, rm.HITCH_QOS)
    ex = EventsExecutor(context=ros_context)
    for n in (bridge, observer, listener):
        ex.add_node(n)
    bus = can.Bus(interface='virtual', channel=channel)
    enc = J1939Encoder()
    p = observer.vehicle
    u = 15.0
    r = 0.12                                     # rad/s, left turn (radius 125 m)
    hw = p.steering_ratio * p.tractor_wheelbase * r / u
    ys, yd = 0.5 * p.tires.track_steer, 0.5 * p.tires.track_dual
    # A real sensor cluster's signals carry noise above the J1939 resolution; bit-identical values
    # for 0.3 s are a stuck sensor to the observer.
    rng = np.random.default_rng(4)
    nz = lambda s: float(s * rng.standard_normal())           # noqa: E731
    try:
        # At least 3 s of traffic, longer if a loaded machine slows the observer's timer down.
        start = time.monotonic()
        k = 0
        def running() -> bool:
            elapsed = time.monotonic() - start
            return elapsed < 3.0 or (observer.steps <= 200 and elapsed < 30.0)

        while running():
            bus.send(enc.encode_vdc2(hw + nz(0.005), r + nz(0.003), u * r + nz(0.05), nz(0.05))[0])
            if k % 2 == 0:
                bus.send(enc.encode_hrw(SA_TRACTOR_ABS, u - ys * r + nz(0.02), u + ys * r + nz(0.02),
                                        u - yd * r + nz(0.02), u + yd * r + nz(0.02))[0])
            k += 1
            t1 = time.monotonic() + 0.01
            while time.monotonic() < t1:
                ex.spin_once(timeout_sec=0.002)
    finally:
        bus.shutdown()
        ex.shutdown()
        listener.destroy_node()
        observer.destroy_node()
        bridge.destroy_node()
    assert observer.steps > 100 and bridge.counts['imu_published'] > 100
    est = [rm.parse_hitch(m) for m in hitch]
    last = est[-20:]
    assert all(math.isfinite(x.hitch_angle) for x in last)
    # The observer's timer and the bus run on separate wall clocks: on a loaded machine the last step
    # may find no sample newer than the previous one and only predict; it must never fall back further.
    assert observer.last_output.mode in ('dynamic', 'predict_only')
    # steady left turn: trailer swings right relative to the tractor, γ < 0, and holds still
    assert all(x.hitch_angle < -0.01 for x in last)
    # near the no-slip steady state γ = r (e − f) / u (slip angles change it by some per cent)
    e, f = p.tractor_wheelbase - p.c, p.trailer_wheelbase
    assert last[-1].hitch_angle == pytest.approx(r * (e - f) / u, rel=0.3)
    assert max(x.hitch_angle for x in last) - min(x.hitch_angle for x in last) < 0.01
    assert observer.counts['callback_error'] == 0 and bridge.counts['handler_error'] == 0

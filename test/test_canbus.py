"""CAN transports: virtual end to end, own-frame dropping, bounded queues and send timeouts, logging
that python-can reads back, udp_multicast between two processes."""
from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import can
import pytest
from conftest import REPO

from jackknife_ros.can import transport as canbus
from jackknife_ros.can.decoder import J1939Decoder
from jackknife_ros.can.encoder import J1939Encoder
from jackknife_ros.can.groups import BrakeDemand, ModulatorCommand, ModulatorMode, WheelSpeeds
from jackknife_ros.can.ids import SA_PLANT, SA_TRACTOR_ABS, SA_TRAILER_ABS, SA_VDC
from jackknife_ros.can.transport import CanBusError, CanEndpoint, open_bus


def _channel() -> str:
    return f'test-{uuid.uuid4().hex}'


def _port() -> int:
    # Other test runs may share this host: keep away from the default port and from each other.
    return random.Random(os.getpid() ^ time.monotonic_ns()).randrange(44000, 49000)


def _wait_for(pred, timeout: float = 2.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.005)
    return pred()


def test_virtual_end_to_end_between_plant_and_abs():
    ch = _channel()
    enc_plant, enc_abs = J1939Encoder(), J1939Encoder()
    dec_plant, dec_abs = J1939Decoder(), J1939Decoder()
    with CanEndpoint('virtual', ch, own_addresses={SA_PLANT, SA_VDC}) as plant, \
            CanEndpoint('virtual', ch, own_addresses={SA_TRACTOR_ABS}) as abs_node:
        speeds = [12.5 + 0.1 * i for i in range(10)]
        assert plant.send(enc_plant.encode_wheel_speeds(speeds)
                          + enc_plant.encode_brake_demand(4.5e5, True)) == 4
        assert _wait_for(lambda: abs_node.stats.received == 4)
        got = {}
        demand = None
        for m in abs_node.drain():
            d = dec_abs.decode(m, now=0.0)
            if isinstance(d.value, WheelSpeeds):
                got.update(zip(d.value.hubs, d.value.speed))
            elif isinstance(d.value, BrakeDemand):
                demand = d.value
        assert [got[h] for h in range(10)] == pytest.approx(speeds, abs=1e-3)
        assert demand == BrakeDemand(pytest.approx(4.5e5, abs=10.0), True)
        abs_node.send(enc_abs.encode_modulator_command(
            SA_TRACTOR_ABS, [ModulatorMode.DUMP, ModulatorMode.HOLD, ModulatorMode.BUILD,
                             ModulatorMode.BUILD], [True, True, False, False]))
        m = plant.receive(timeout=2.0)
        assert m is not None
        v = dec_plant.decode(m, now=0.0).value
        assert isinstance(v, ModulatorCommand) and v.modes[0] is ModulatorMode.DUMP
        assert plant.stats.received == 1 and abs_node.stats.sent == 1
        assert can.Notifier.find_instances(plant.bus) == (plant.notifier,)


def test_own_frames_are_dropped_by_source_address():
    ch = _channel()
    enc = J1939Encoder()
    with CanEndpoint('virtual', ch, own_addresses={SA_PLANT}, receive_own_messages=True) as plant, \
            CanEndpoint('virtual', ch, own_addresses={SA_TRAILER_ABS}) as trailer:
        plant.send(enc.encode_wheel_speeds([1.0] * 10))
        trailer.send(enc.encode_hrw(SA_TRAILER_ABS, 1.0, 1.0))
        assert _wait_for(lambda: plant.stats.own_dropped == 3 and plant.stats.received == 1)
        assert [m.arbitration_id & 0xFF for m in plant.drain()] == [SA_TRAILER_ABS]
        assert _wait_for(lambda: trailer.stats.received == 3)
        assert trailer.stats.own_dropped == 0


def test_callback_mode_and_a_failing_callback_does_not_stop_the_reader():
    ch = _channel()
    seen = []

    def callback(msg):
        seen.append(msg.arbitration_id)
        if len(seen) == 1:
            raise RuntimeError('node bug')

    enc = J1939Encoder()
    with CanEndpoint('virtual', ch, on_message=callback) as rx, CanEndpoint('virtual', ch) as tx:
        tx.send(enc.encode_ccvs1(10.0) + enc.encode_ccvs1(11.0))
        assert _wait_for(lambda: len(seen) == 2)
        assert rx.stats.callback_errors == 1 and rx.drain() == []


def test_bounded_queue_keeps_the_newest_frames():
    ch = _channel()
    enc = J1939Encoder()
    with CanEndpoint('virtual', ch, queue_size=5) as rx, CanEndpoint('virtual', ch) as tx:
        frames = [enc.encode_ccvs1(float(i))[0] for i in range(20)]
        assert tx.send(frames) == 20
        assert _wait_for(lambda: rx.stats.received == 20)
        assert rx.stats.queue_overflow == 15
        assert [bytes(m.data) for m in rx.drain()] == [bytes(m.data) for m in frames[-5:]]


def test_send_timeout_on_a_full_virtual_queue_is_counted_not_raised():
    ch = _channel()
    stalled = can.Bus(interface='virtual', channel=ch, rx_queue_size=1)  # nobody reads it
    try:
        with CanEndpoint('virtual', ch, send_timeout=0.02) as tx:
            enc = J1939Encoder()
            t0 = time.monotonic()
            sent = tx.send([enc.encode_ccvs1(1.0)[0], enc.encode_ccvs1(2.0)[0],
                            enc.encode_ccvs1(3.0)[0]])
            assert time.monotonic() - t0 < 1.0   # bounded by the send timeout, no deadlock
            assert sent == 1 and tx.stats.send_errors == {'CanOperationError': 2}
        assert tx.closed
        assert tx.send(enc.encode_ccvs1(4.0)) == 0                   # closed: counted, no raise
        assert tx.stats.send_errors['closed'] == 1
        assert tx.receive(timeout=1.0) is None
    finally:
        stalled.shutdown()


def test_receive_waits_for_a_frame_from_another_thread():
    ch = _channel()
    enc = J1939Encoder()
    with CanEndpoint('virtual', ch) as rx, CanEndpoint('virtual', ch) as tx:
        timer = threading.Timer(0.05, lambda: tx.send(enc.encode_vdc2(0.1, 0.0, 0.0, 0.0)))
        timer.start()
        msg = rx.receive(timeout=2.0)
        timer.join()
        assert msg is not None and msg.arbitration_id == 0x18F0093E
        assert rx.receive(timeout=0.0) is None


@pytest.mark.parametrize('suffix', ['.log', '.blf'])
def test_log_file_reads_back_with_python_can(tmp_path, suffix):
    ch = _channel()
    path = tmp_path / f'bus{suffix}'
    enc = J1939Encoder()
    with CanEndpoint('virtual', ch, own_addresses={SA_PLANT}, log_path=path) as plant, \
            CanEndpoint('virtual', ch, own_addresses={SA_TRACTOR_ABS}) as abs_node:
        out = enc.encode_wheel_speeds([3.0] * 10) + enc.encode_brake_demand(1e5, True)
        plant.send(out)
        back = enc.encode_modulator_command(SA_TRACTOR_ABS, [ModulatorMode.HOLD] * 4, [True] * 4)
        abs_node.send(back)
        assert _wait_for(lambda: plant.stats.received == 1)
    logged = list(can.LogReader(str(path)))
    assert [(m.arbitration_id, bytes(m.data)) for m in logged] == \
        [(m.arbitration_id, bytes(m.data)) for m in out + back]
    assert all(m.is_extended_id for m in logged)
    # and they decode again
    dec = J1939Decoder()
    assert all(dec.decode(m, 0.0) is not None for m in logged)


@pytest.mark.parametrize('suffix', ['.blf', '.asc'])
def test_a_channel_name_ending_in_a_long_number_loses_no_logged_frame(tmp_path, suffix):
    """BLF and ASC store a channel number taken from the name's trailing digits: a UUID-named
    virtual bus ending in nine digits overflowed it, and the received frame was silently dropped
    (about one test run in ten, the random channel name decided)."""
    ch = 'test-abcdef123456789'
    path = tmp_path / f'bus{suffix}'
    enc = J1939Encoder()
    with CanEndpoint('virtual', ch, own_addresses={SA_PLANT}, log_path=path) as plant, \
            CanEndpoint('virtual', ch, own_addresses={SA_TRACTOR_ABS}) as abs_node:
        out = enc.encode_wheel_speeds([3.0] * 10)
        plant.send(out)
        back = enc.encode_modulator_command(SA_TRACTOR_ABS, [ModulatorMode.HOLD] * 4, [True] * 4)
        abs_node.send(back)
        assert _wait_for(lambda: plant.stats.received == 1)
    assert plant.stats.log_errors == 0
    logged = list(can.LogReader(str(path)))
    assert [(m.arbitration_id, bytes(m.data)) for m in logged] == \
        [(m.arbitration_id, bytes(m.data)) for m in out + back]


def test_bad_log_suffix_and_interfaces_give_clear_errors(tmp_path):
    with pytest.raises(ValueError, match='log format'):
        CanEndpoint('virtual', _channel(), log_path=tmp_path / 'x.txt')
    with pytest.raises(ValueError, match='unknown CAN interface'):
        open_bus('kvaser', '0')
    with pytest.raises(ValueError, match='rx_queue_size'):
        open_bus('virtual', _channel(), rx_queue_size=0)
    with pytest.raises(CanBusError, match="'udp_multicast' channel 'not-a-group'"):
        open_bus('udp_multicast', 'not-a-group', port=_port())
    with pytest.raises(ValueError, match='source address'):
        CanEndpoint('virtual', _channel(), own_addresses={0xFF})


@pytest.mark.skipif(Path('/sys/class/net/vcan0').exists(), reason='vcan0 exists on this host')
def test_socketcan_without_vcan_says_how_to_set_it_up():
    with pytest.raises(CanBusError, match='modprobe vcan'):
        open_bus('socketcan', 'vcan0')


def test_udp_default_group_is_ipv6_with_ipv4_fallback(monkeypatch):
    port = _port()
    bus = open_bus('udp_multicast', port=port)
    try:
        assert canbus.DEFAULT_UDP_GROUP in bus.channel_info
    finally:
        bus.shutdown()
    class NoIpv6(canbus.BatchingUdpMulticastBus):
        def __init__(self, *args, channel=None, **kwargs):
            if ':' in str(channel):
                raise can.CanInitializationError('could not connect to a multicast IP network')
            super().__init__(*args, channel=channel, **kwargs)

    monkeypatch.setattr(canbus, 'BatchingUdpMulticastBus', NoIpv6)
    bus = open_bus('udp_multicast', port=port)
    try:
        assert canbus.FALLBACK_UDP_GROUP_IPV4 in bus.channel_info
    finally:
        bus.shutdown()


def test_udp_multicast_in_one_process_drops_own_frames():
    port = _port()
    enc = J1939Encoder()
    with CanEndpoint('udp_multicast', port=port, own_addresses={SA_PLANT}) as plant, \
            CanEndpoint('udp_multicast', port=port, own_addresses={SA_TRAILER_ABS}) as trailer:
        for _ in range(5):
            plant.send(enc.encode_brake_demand(2e5, True))
            time.sleep(0.005)
        assert _wait_for(lambda: trailer.stats.received == 5 and plant.stats.own_dropped == 5)
        assert plant.stats.received == 0 and plant.drain() == []
        assert {m.arbitration_id & 0xFF for m in trailer.drain()} == {SA_PLANT}


def _frames(n: int, sa: int = SA_PLANT) -> list[can.Message]:
    return [can.Message(arbitration_id=0x18FF0000 | sa, data=bytes([i % 256, i // 256, 0, 0, 0, 0, 0, i % 7]),
                        is_extended_id=True) for i in range(n)]


def test_udp_multicast_sends_a_batch_in_one_datagram_and_reads_both_forms():
    port = _port()
    with CanEndpoint('udp_multicast', port=port, own_addresses={SA_PLANT}) as tx, \
            CanEndpoint('udp_multicast', port=port, own_addresses={SA_TRACTOR_ABS}) as rx:
        packed = tx.bus.datagrams(_frames(9))
        assert [n for _, n in packed] == [9]
        # Larger batches split at python-can's receive buffer, in order, nothing lost.
        big = tx.bus.datagrams(_frames(60))
        assert len(big) > 1 and sum(n for _, n in big) == 60
        assert all(len(data) <= canbus.BatchingUdpMulticastBus.MAX_DATAGRAM for data, _ in big)
        assert tx.send(_frames(60)) == 60
        # A stock python-can sender (one frame per datagram) is read as well.
        stock = can.Bus(interface='udp_multicast', channel=canbus.DEFAULT_UDP_GROUP, port=port)
        try:
            stock.send(_frames(1)[0])
        finally:
            stock.shutdown()
        assert _wait_for(lambda: rx.stats.received == 61 and tx.stats.own_dropped == 61)
        got = rx.drain()
        assert [bytes(m.data) for m in got] == [bytes(m.data) for m in _frames(60) + _frames(1)]
        assert tx.stats.received == 0 and tx.stats.sent == 60


def test_udp_multicast_without_batching_stock_python_can_reads_every_frame():
    port = _port()
    stock = can.Bus(interface='udp_multicast', channel=canbus.DEFAULT_UDP_GROUP, port=port)
    try:
        with CanEndpoint('udp_multicast', port=port, own_addresses={SA_PLANT}, batch=False) as tx:
            assert tx.send(_frames(5)) == 5
            got = [stock.recv(timeout=2.0) for _ in range(5)]
    finally:
        stock.shutdown()
    assert [bytes(m.data) for m in got] == [bytes(m.data) for m in _frames(5)]


def test_the_virtual_bus_shares_its_channel_with_stock_python_can_and_copies_as_it_does():
    ch = _channel()
    frame = _frames(1)[0]
    ours = open_bus('virtual', ch, receive_own_messages=True)
    stock = can.Bus(interface='virtual', channel=ch)
    try:
        ours.send(frame)
        got, echo = stock.recv(timeout=1.0), ours.recv(timeout=1.0)
        stock.send(frame)
        back = ours.recv(timeout=1.0)
    finally:
        ours.shutdown()
        stock.shutdown()
    reference = can.Message(timestamp=got.timestamp, arbitration_id=frame.arbitration_id, is_extended_id=True,
                            data=frame.data, channel=ch, is_rx=True)
    for m in (got, back):
        assert m.equals(reference, timestamp_delta=None) and m.is_rx
    assert back.timestamp >= got.timestamp
    assert echo.equals(reference, timestamp_delta=None, check_direction=False) and not echo.is_rx
    # Each receiver has its own frame: changing one changes neither the sender's nor another's.
    got.data[0] ^= 0xFF
    assert echo.data == frame.data == back.data and got.data != frame.data


def test_polled_virtual_endpoint_takes_frames_in_its_owners_thread():
    ch = _channel()
    wakes, got = [], []
    with CanEndpoint('virtual', ch, on_message=lambda m: got.append((m, threading.get_ident())),
                     wake=lambda: wakes.append(threading.get_ident())) as polled, \
            CanEndpoint('virtual', ch, own_addresses={SA_TRACTOR_ABS}) as threaded:
        assert polled.notifier is None
        polled.send(_frames(3))                       # its own send does not wake it
        assert wakes == [] and _wait_for(lambda: threaded.stats.received == 3)
        threaded.send(_frames(4, SA_TRACTOR_ABS))
        assert wakes == [threading.get_ident()] and got == []    # woken, nothing taken yet
        assert polled.poll() == 4
        assert [bytes(m.data) for m, _ in got] == [bytes(m.data) for m in _frames(4, SA_TRACTOR_ABS)]
        assert {tid for _, tid in got} == {threading.get_ident()}
        assert polled.poll() == 0
    with pytest.raises(ValueError, match='virtual'):
        CanEndpoint('udp_multicast', port=_port(), wake=lambda: None)


CHILD = r'''
import json, sys, time
from jackknife_ros.can.transport import CanEndpoint
from jackknife_ros.can.decoder import J1939Decoder
from jackknife_ros.can.encoder import J1939Encoder
from jackknife_ros.can.groups import BrakeDemand, ModulatorMode
from jackknife_ros.can.ids import SA_TRACTOR_ABS
enc, dec = J1939Encoder(), J1939Decoder()
demands, after, sources = 0, 0, set()
with CanEndpoint('udp_multicast', port=int(sys.argv[1]), own_addresses={SA_TRACTOR_ABS}) as ep:
    end = time.monotonic() + 10.0
    while time.monotonic() < end and after < 20:
        ep.send(enc.encode_modulator_command(SA_TRACTOR_ABS, [ModulatorMode.DUMP] * 4, [True] * 4))
        for m in ep.drain():
            sources.add(m.arbitration_id & 0xFF)
            d = dec.decode(m, time.monotonic())
            demands += d is not None and isinstance(d.value, BrakeDemand)
        after += demands >= 20
        time.sleep(0.01)
    time.sleep(0.05)
    print(json.dumps({'demands': demands, 'sources': sorted(sources), 'stats': ep.stats.as_dict(),
                      'problems': dict(dec.health.problems)}))
'''


def test_udp_multicast_between_two_processes():
    port = _port()
    enc, dec = J1939Encoder(), J1939Decoder()
    commands, sources = 0, set()
    with CanEndpoint('udp_multicast', port=port, own_addresses={SA_PLANT}) as plant:
        child = subprocess.Popen([sys.executable, '-c', CHILD, str(port)], cwd=REPO,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            end = time.monotonic() + 20.0
            while child.poll() is None and time.monotonic() < end:
                plant.send(enc.encode_brake_demand(3e5, True))
                for m in plant.drain():
                    sources.add(m.arbitration_id & 0xFF)
                    d = dec.decode(m, time.monotonic())
                    commands += d is not None and isinstance(d.value, ModulatorCommand)
                time.sleep(0.01)
            out, err = child.communicate(timeout=10)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
        for m in plant.drain():
            sources.add(m.arbitration_id & 0xFF)
    assert child.returncode == 0, err
    report = json.loads(out.strip().splitlines()[-1])
    # each side got the other's frames, intact, and never its own
    assert report['demands'] >= 20 and report['sources'] == [SA_PLANT]
    assert report['problems'].get('bad_checksum', 0) == 0
    assert report['stats']['own_dropped'] > 0 and report['stats']['send_errors'] == {}
    assert commands >= 20 and sources == {SA_TRACTOR_ABS}
    assert plant.stats.own_dropped > 0
    assert dec.health.problems.get('bad_checksum', 0) == 0

"""mcap_recorder and bag_player in a launch-free graph: record from live publishers, read the bag
with three readers (ours, mcap with mcap_ros2's decoder, rosbags), play it back into the graph
(same bytes, recorded QoS, /clock, rate, offset, topic filter, loop), damaged bags, and the
recorder as a process stopped by SIGINT/SIGTERM or killed."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _bag_support import frames_equal, plain, plain_like
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.serialization import deserialize_message

from jackknife_ros.bag import BagReader, BagUnreadableError, type_hash
from jackknife_ros.nodes.bag_player import BagPlayer
from jackknife_ros.nodes.mcap_recorder import McapRecorder

REPO = Path(__file__).resolve().parent.parent
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
N = 40          # messages per sensor topic
PERIOD = 0.01   # s between them


def _imu(k):
    from sensor_msgs.msg import Imu
    m = Imu()
    m.header.stamp.sec, m.header.stamp.nanosec = 100 + k // 100, (k % 100) * 10_000_000
    m.header.frame_id = 'imu_link'
    m.angular_velocity.z = 0.01 * k
    m.linear_acceleration.x, m.linear_acceleration.y = -1.5, 0.25 * k
    m.orientation_covariance[0] = -1.0
    return m


def _steering(k):
    from sensor_msgs.msg import JointState
    m = JointState(name=['handwheel'], position=[0.02 * k], velocity=[0.0], effort=[0.0])
    m.header.stamp.sec = 100 + k
    return m


def _warning(k):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    return DiagnosticArray(status=[DiagnosticStatus(
        level=DiagnosticStatus.WARN, name='jackknife', message=f'caution {k}',
        values=[KeyValue(key='time_to_limit', value=f'{1.0 / (k + 1):.3f}')])])


def _spin_until(executor, cond, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        executor.spin_once(timeout_sec=0.01)
    return cond()


@pytest.fixture
def recorded(ros_context, tmp_path):
    """Record /vehicle/imu (sensor QoS), /vehicle/steering (sensor QoS), /jackknife/warning
    (latched) and /brakes/state (appears after the recorder started) from one publisher node."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Imu, JointState
    ex = SingleThreadedExecutor(context=ros_context)
    src = Node('source', context=ros_context)
    pubs = {'/vehicle/imu': src.create_publisher(Imu, '/vehicle/imu', qos_profile_sensor_data),
            '/vehicle/steering': src.create_publisher(JointState, '/vehicle/steering',
                                                      qos_profile_sensor_data),
            '/jackknife/warning': src.create_publisher(DiagnosticArray, '/jackknife/warning',
                                                       LATCHED)}
    out = tmp_path / 'run1'
    rec = McapRecorder(context=ros_context, parameter_overrides=[
        Parameter('output', value=str(out)), Parameter('discovery_period', value=0.05),
        Parameter('chunk_size', value=4096)])
    ex.add_node(src)
    ex.add_node(rec)
    assert _spin_until(ex, lambda: set(rec.counts) == set(pubs) and all(
        p.get_subscription_count() >= 1 for p in pubs.values()))
    late = src.create_publisher(JointState, '/brakes/state', 10)
    assert _spin_until(ex, lambda: '/brakes/state' in rec.counts and
                       late.get_subscription_count() >= 1)
    _spin_until(ex, lambda: False, 0.3)      # let the best-effort readers match both ways
    sent = {t: [] for t in (*pubs, '/brakes/state')}
    for k in range(N):
        for topic, make in (('/vehicle/imu', _imu), ('/vehicle/steering', _steering)):
            msg = make(k)
            pubs[topic].publish(msg)
            sent[topic].append(msg)
        if k % 10 == 0:
            msg = _warning(k)
            pubs['/jackknife/warning'].publish(msg)
            sent['/jackknife/warning'].append(msg)
            msg = _steering(-k)
            late.publish(msg)
            sent['/brakes/state'].append(msg)
        _spin_until(ex, lambda: False, PERIOD)
    assert _spin_until(ex, lambda: all(rec.counts[t] == len(m) for t, m in sent.items()),
                       timeout=5.0), (rec.counts, {t: len(m) for t, m in sent.items()})
    rec.destroy_node()
    src.destroy_node()
    ex.shutdown()
    return rec.path, sent


def test_recorder_writes_every_message_with_type_qos_and_hash(recorded):
    path, sent = recorded
    assert path.parent.joinpath('metadata.yaml').is_file()
    with BagReader(path.parent) as r:
        assert r.recovery.complete
        assert {t: r.topics[t].message_count for t in sent} == {t: len(m) for t, m in sent.items()}
        for topic, msgs in sent.items():
            info = r.topics[topic]
            want_type = type(msgs[0]).__module__.split('.')[0] + '/msg/' + type(msgs[0]).__name__
            assert info.msg_type == want_type
            assert info.type_hash == type_hash(want_type)
            got = [deserialize_message(m.data, type(msgs[0])) for m in r.messages(topic)]
            assert [plain(g) for g in got] == [plain(m) for m in msgs], topic
        assert '- history: unknown' in r.topics['/vehicle/imu'].offered_qos_profiles
        assert 'reliability: best_effort' in r.topics['/vehicle/imu'].offered_qos_profiles
        warn_qos = r.topics['/jackknife/warning'].offered_qos_profiles
        assert 'reliability: reliable' in warn_qos and 'durability: transient_local' in warn_qos
        times = [m.log_time_ns for m in r.messages()]
        assert times == sorted(times) and times[-1] - times[0] >= (N - 1) * PERIOD * 1e9 * 0.9


def test_recorded_bag_is_read_by_mcap_ros2_and_rosbags(recorded):
    path, sent = recorded
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    got = {}
    with open(path, 'rb') as f:
        for _, channel, _, ros_msg in make_reader(
                f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            got.setdefault(channel.topic, []).append(ros_msg)
    for topic, msgs in sent.items():
        assert [plain_like(w, g) for w, g in zip(msgs, got[topic])] == [plain(w) for w in msgs]
    from rosbags.highlevel import AnyReader
    with AnyReader([path.parent]) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        imu = [r.deserialize(raw, c.msgtype) for c, _, raw in
               r.messages(connections=[c for c in r.connections if c.topic == '/vehicle/imu'])]
    assert counts == {t: len(m) for t, m in sent.items()}
    assert [plain_like(w, g) for w, g in zip(sent['/vehicle/imu'], imu)] == \
        [plain(w) for w in sent['/vehicle/imu']]


class _Sink:
    """Raw subscriptions (bytes) on the played topics, plus /clock and the player's diagnostics."""

    def __init__(self, node, topics):
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock

        from jackknife_ros.nodes.mcap_recorder import message_class
        self.got = {t: [] for t in topics}
        self.clock = []
        self.diag = []
        for t, msg_type in topics.items():
            # The latched topic's durability, but a deep queue: at 5x playback a warning follows
            # the last one by 20 ms, and on a loaded machine a depth-1 reader lost one in between.
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL) if t == '/jackknife/warning' \
                else QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
            node.create_subscription(message_class(msg_type), t,
                                     lambda d, t=t: self.got[t].append(d), qos, raw=True)
        node.create_subscription(Clock, '/clock',
                                 lambda m: self.clock.append(m.clock.sec * 10**9 + m.clock.nanosec),
                                 100)
        node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: self.diag.extend(
            s for s in m.status if s.name == 'bag_player'), 10)


def _play(ros_context, bag, sink_topics, timeout=15.0, **params):
    ex = SingleThreadedExecutor(context=ros_context)
    sink_node = Node('sink', context=ros_context)
    sink = _Sink(sink_node, sink_topics)
    ex.add_node(sink_node)
    overrides = [Parameter('bag', value=str(bag)), Parameter('delay', value=1.0)]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    t0 = time.monotonic()
    player = BagPlayer(context=ros_context, parameter_overrides=overrides)
    ex.add_node(player)
    try:
        assert _spin_until(ex, player.finished.is_set, timeout)
        _spin_until(ex, lambda: False, 0.3)          # the last messages in flight
        wall = time.monotonic() - t0
        qos = {t: player.get_publishers_info_by_topic(t)[0].qos_profile for t in player.topics}
        return player, sink, wall, qos
    finally:
        player.destroy_node()
        sink_node.destroy_node()
        ex.shutdown()


def _types(path):
    with BagReader(path) as r:
        return {t: i.msg_type for t, i in r.topics.items()}


def test_player_republishes_identical_bytes_with_recorded_qos_and_clock(recorded, ros_context):
    path, sent = recorded
    player, sink, wall, qos = _play(ros_context, path, _types(path))
    with BagReader(path) as r:
        want = {t: [m.data for m in r.messages(t)] for t in r.topics}
        start, end = r.start_time_ns, r.end_time_ns
    assert player.published == sum(len(v) for v in want.values())
    for t in want:
        assert sink.got[t] == want[t], t
    assert qos['/vehicle/imu'].reliability == ReliabilityPolicy.BEST_EFFORT
    assert qos['/vehicle/imu'].durability == DurabilityPolicy.VOLATILE
    assert qos['/jackknife/warning'].reliability == ReliabilityPolicy.RELIABLE
    assert qos['/jackknife/warning'].durability == DurabilityPolicy.TRANSIENT_LOCAL
    # /clock: monotonic bag time from the first to the last log time.
    assert sink.clock == sorted(sink.clock) and len(set(sink.clock)) == len(sink.clock)
    assert sink.clock[0] == start and sink.clock[-1] == end
    # Timing: never faster than the recording (the delay of 1 s comes on top).
    assert wall >= 1.0 + (end - start) / 1e9 * 0.95
    from diagnostic_msgs.msg import DiagnosticStatus
    assert sink.diag and sink.diag[-1].level == DiagnosticStatus.OK
    assert sink.diag[-1].message == 'bag complete'


def test_player_rate_offset_topic_filter_and_loop(recorded, ros_context):
    path, _ = recorded
    with BagReader(path) as r:
        start, end = r.start_time_ns, r.end_time_ns
        offset = (end - start) / 2 / 1e9
        want = [m.data for m in r.messages('/vehicle/imu', start_ns=start + int(offset * 1e9))]
    player, sink, wall, _ = _play(ros_context, path, {'/vehicle/imu': 'sensor_msgs/msg/Imu'},
                                  rate=4.0, start_offset=offset, topics=['/vehicle/imu'])
    assert player.topics == ('/vehicle/imu',)
    assert 0 < len(want) < N
    assert sink.got['/vehicle/imu'] == want
    assert sink.clock[0] == start + int(round(offset * 1e9))
    assert wall >= 1.0 + (end - start - offset * 1e9) / 1e9 / 4.0 * 0.95

    ex = SingleThreadedExecutor(context=ros_context)
    sink_node = Node('sink2', context=ros_context)
    sink = _Sink(sink_node, {'/vehicle/steering': 'sensor_msgs/msg/JointState'})
    ex.add_node(sink_node)
    player = BagPlayer(context=ros_context, parameter_overrides=[
        Parameter('bag', value=str(path)), Parameter('delay', value=1.0),
        Parameter('rate', value=10.0), Parameter('loop', value=True),
        Parameter('topics', value=['/vehicle/steering'])])
    ex.add_node(player)
    try:
        assert _spin_until(ex, lambda: player.passes >= 3, 15.0)
        assert not player.finished.is_set()
    finally:
        player.destroy_node()
    _spin_until(ex, lambda: False, 0.2)
    got = sink.got['/vehicle/steering']
    assert len(got) >= 3 * N and got[:N] == got[N:2 * N]
    # Each pass restarts the clock at the bag start.
    assert sink.clock.count(start) >= 3
    sink_node.destroy_node()
    ex.shutdown()


@pytest.mark.parametrize('fraction', [0.97, 0.75, 0.5, 0.3, 0.05])
def test_player_plays_what_a_truncated_bag_holds_and_reports_it(recorded, ros_context, tmp_path,
                                                                fraction):
    path, _ = recorded
    data = path.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:int(len(data) * fraction)])
    try:
        r = BagReader(cut)
    except BagUnreadableError:
        assert fraction <= 0.05
        with pytest.raises(BagUnreadableError):
            BagPlayer(context=ros_context, parameter_overrides=[Parameter('bag', value=str(cut))])
        return
    with r:
        want = {t: [m.data for m in r.messages(t)] for t in r.topics}
        assert not r.recovery.complete
    player, sink, _, _ = _play(ros_context, cut, _types(cut), rate=5.0)
    for t, w in want.items():
        assert sink.got[t] == w, t
    assert player.published == sum(map(len, want.values()))
    from diagnostic_msgs.msg import DiagnosticStatus
    if player.published == 0:          # only the topic records survived
        assert player.empty and sink.diag[-1].level == DiagnosticStatus.ERROR
        assert 'no message could be recovered' in sink.diag[-1].message
        return
    assert sink.diag and all(s.level == DiagnosticStatus.WARN for s in sink.diag)
    kv = {v.key: v.value for v in sink.diag[-1].values}
    assert kv['complete'] == 'false' and int(kv['messages_published']) == player.published
    assert 'damaged or truncated' in sink.diag[-1].message


def _env(ros_context):
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(ros_context.get_domain_id())
    env['PYTHONPATH'] = str(REPO) + os.pathsep + env.get('PYTHONPATH', '')
    return env


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_recorder_process_closes_a_valid_bag_on_signal(ros_context, tmp_path, sig):
    """SIGINT/SIGTERM: a complete bag. SIGKILL (no chance to close): a bag without summary that
    still gives back every message the recorder had flushed."""
    from std_msgs.msg import String
    out = tmp_path / 'sigbag'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'jackknife_ros.nodes.mcap_recorder', '--ros-args',
         '-p', f'output:={out}', '-p', "topics:=['/chatter']", '-p', 'flush_interval:=0.2',
         '-p', 'discovery_period:=0.05'],
        env=_env(ros_context), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    node = Node('talker', context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    try:
        pub = node.create_publisher(String, '/chatter', QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE))
        assert _spin_until(ex, lambda: pub.get_subscription_count() >= 1, 20.0), 'no recorder'
        n = 150
        for k in range(n):
            pub.publish(String(data=f'message {k}'))
        from rclpy.duration import Duration
        assert pub.wait_for_all_acked(Duration(seconds=5))
        mcap = out / 'sigbag_0.mcap'

        def on_disk():   # the open bag, read through recovery, has every message
            try:
                with BagReader(mcap) as r:
                    return r.message_count == n
            except Exception:   # noqa: BLE001 - not written yet
                return False
        assert _spin_until(ex, on_disk, 10.0)
        proc.send_signal(sig)
        output, _ = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        node.destroy_node()
        ex.shutdown()
    killed = sig == signal.SIGKILL
    assert proc.returncode == (-signal.SIGKILL if killed else 0), output
    assert killed or 'bag closed: 150 messages' in output
    with BagReader(out) as r:
        assert r.recovery.complete == r.recovery.summary_found == (not killed)
        assert [deserialize_message(m.data, String).data for m in r.messages()] == \
            [f'message {k}' for k in range(n)]
    assert (out / 'metadata.yaml').is_file() != killed


def test_player_process_exits_with_a_clear_error_on_an_unreadable_bag(ros_context, tmp_path):
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'\x89MCAP0\r\n' + b'\x00' * 7)
    proc = subprocess.run(
        [sys.executable, '-m', 'jackknife_ros.nodes.bag_player', '--ros-args', '-p', f'bag:={junk}'],
        env=_env(ros_context), capture_output=True, text=True, timeout=30)
    assert proc.returncode == 1
    assert 'nothing recoverable' in proc.stderr + proc.stdout


def test_sensor_topics_recorded_live_replay_into_the_same_frames(ros_context, tmp_path,
                                                                  half_gvw):
    """Frames published with ros_messages' layouts and QoS, recorded by the node, come back from
    the bag through replay.py (no rclpy there) as the same frames, and the observer runs on them."""
    import numpy as np
    from sensor_msgs.msg import Imu, JointState

    import jackknife_ros.ros_messages as rm
    from jackknife_ros.bag.sensor_bag import read_sensor_bag
    from jackknife_ros.evaluation.replay import replay_observer
    from jackknife_ros.evaluation.scoring import make_frames, scenario_library, simulate_truth
    run = simulate_truth(scenario_library(half_gvw)['step_2deg_60kph'], half_gvw)
    frames = make_frames(run)[:150]
    ex = SingleThreadedExecutor(context=ros_context)
    src = Node('plant_like', context=ros_context)
    pubs = [src.create_publisher(Imu, rm.IMU_TOPIC, rm.SENSOR_QOS),
            src.create_publisher(JointState, rm.STEERING_TOPIC, rm.SENSOR_QOS),
            src.create_publisher(JointState, rm.WHEEL_SPEEDS_TOPIC, rm.SENSOR_QOS)]
    rec = McapRecorder(context=ros_context, parameter_overrides=[
        Parameter('output', value=str(tmp_path / 'live')),
        Parameter('discovery_period', value=0.05)])
    ex.add_node(src)
    ex.add_node(rec)
    try:
        assert _spin_until(ex, lambda: len(rec.counts) == 3 and all(
            p.get_subscription_count() for p in pubs))
        _spin_until(ex, lambda: False, 0.3)
        for f in frames:
            imu, steering, wheels = rm.frame_messages(f)
            # Steering and wheels first, as a plant publishing one instant's sensor set would.
            pubs[1].publish(steering)
            pubs[2].publish(wheels)
            pubs[0].publish(imu)
            _spin_until(ex, lambda: False, 0.002)
        assert _spin_until(ex, lambda: sum(rec.counts.values()) == 3 * len(frames), 5.0), \
            rec.counts
    finally:
        rec.destroy_node()
        src.destroy_node()
        ex.shutdown()
    sb = read_sensor_bag(rec.path)
    assert not sb.problems and len(sb.frames) == len(frames)
    assert all(frames_equal(a, b, 1e-9) for a, b in zip(sb.frames, frames))
    res = replay_observer(rec.path, half_gvw)
    assert np.isfinite(res.hitch_angle[-50:]).all()

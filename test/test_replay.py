"""Offline replay (no ROS): SensorFrames → bag → SensorFrames, the observer over a bag, damaged
bags, malformed messages, and the ``jackknife bag info`` / ``jackknife replay`` commands."""
from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
from _bag_support import frames_equal

from jackknife_ros.bag import BagError, BagReader, BagWriter, OfferedQos, message_definition
from jackknife_ros import topics
from jackknife_ros.bag.sensor_bag import (
    IMU_TYPE,
    JOINT_STATE_TYPE,
    ReplayError,
    TruthTrack,
    imu_cdr,
    joint_state_cdr,
    read_sensor_bag,
    write_sensor_bag,
)
from jackknife_ros.cli import main as cli_main
from jackknife_ros.evaluation.replay import replay_observer
from jackknife_ros.evaluation.scoring import SensorNoise, make_frames, scenario_library, simulate_truth
from jackknife_ros.observer.config import load_observer_config
from jackknife_ros.observer.ekf import HitchObserver
from jackknife_ros.observer.sensor_frame import HUB_NAMES, SensorFrame

T0 = 5.0   # s; keeps stale stamps (t - 0.2 s) positive, as a ROS Time must be


def _shift(frames, dt):
    for f in frames:
        f.t += dt
        f.imu_stamp += dt
        f.steering_stamp += dt
        f.wheel_speed_stamp += dt
    return frames


@pytest.fixture(scope='module')
def run(half_gvw_module):
    return simulate_truth(scenario_library(half_gvw_module)['locked_drive_jackknife_mu03'],
                          half_gvw_module)


@pytest.fixture(scope='module')
def half_gvw_module():
    from jackknife_ros.vehicle.params import load_vehicle
    return load_vehicle('half_gvw')


@pytest.fixture(scope='module')
def clean_frames(run):
    return _shift(make_frames(run, SensorNoise(seed=3)), T0)


@pytest.fixture(scope='module')
def faulty_frames(run):
    noise = SensorNoise(seed=4, nan_prob=0.05, stale_prob=0.05, dropout_prob=0.05,
                        outlier_prob=0.02)
    return _shift(make_frames(run, noise), T0)


@pytest.fixture(scope='module')
def truth(run):
    return TruthTrack(run.t[::5] + T0, run.gamma[::5], run.q[::5])


@pytest.fixture(scope='module')
def bag(clean_frames, truth, tmp_path_factory):
    # Small chunks, so that a cut file has whole chunks before the cut as well as a cut one.
    return write_sensor_bag(tmp_path_factory.mktemp('replay') / 'run.mcap', clean_frames, truth,
                            chunk_size=16 * 1024)


def _assert_same_frames(got, want, tol=1e-9):
    assert len(got) == len(want)
    for i, (a, b) in enumerate(zip(got, want)):
        assert frames_equal(a, b, tol), (i, a, b)


def test_round_trip_header_time_reproduces_every_frame(bag, clean_frames, truth):
    sb = read_sensor_bag(bag)
    assert sb.recovery.complete and not sb.problems
    assert sb.counts == {topics.IMU_TOPIC: len(clean_frames), topics.STEERING_TOPIC: len(clean_frames),
                         topics.WHEEL_SPEEDS_TOPIC: len(clean_frames),
                         topics.TRUTH_HITCH_TOPIC: truth.t.size}
    _assert_same_frames(sb.frames, clean_frames)
    # Values are float64 in the messages: bit-exact, not merely close.
    assert sb.frames[100].yaw_rate == clean_frames[100].yaw_rate
    np.testing.assert_allclose(sb.truth.t, truth.t, atol=1e-9, rtol=0)
    np.testing.assert_array_equal(sb.truth.hitch_angle, truth.hitch_angle)
    np.testing.assert_array_equal(sb.truth.hitch_rate, truth.hitch_rate)


def test_round_trip_log_time_keeps_nan_inf_and_stale_stamps(faulty_frames, tmp_path):
    assert any(f.imu_stamp < f.t - 0.1 for f in faulty_frames)          # the faults are there
    assert any(math.isinf(f.yaw_rate) or math.isinf(f.handwheel_angle) for f in faulty_frames)
    assert any(math.isnan(f.lateral_accel) for f in faulty_frames)
    p = write_sensor_bag(tmp_path / 'faulty.mcap', faulty_frames)
    sb = read_sensor_bag(p, time_source='log')
    assert sb.truth is None
    _assert_same_frames(sb.frames, faulty_frames)
    # Header time uses the IMU stamp as the frame time: a stale IMU sample gets its own (older)
    # time, which the observer then refuses as not advancing.
    hb = read_sensor_bag(p, time_source='header')
    stale = [i for i, f in enumerate(faulty_frames) if f.imu_stamp < f.t - 0.1]
    assert all(math.isclose(hb.frames[j].t, hb.frames[j].imu_stamp) for j in range(len(hb.frames)))
    assert {round(hb.frames[j].t, 6) for j in range(len(hb.frames))} >= \
        {round(faulty_frames[i].imu_stamp, 6) for i in stale}


def test_encoder_output_is_what_mcap_ros2_and_rosbags_decode(bag, clean_frames):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(bag, 'rb') as fh:
        imu = [m.decoded_message for m in make_reader(
            fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics.IMU_TOPIC)]
    assert len(imu) == len(clean_frames)
    f = clean_frames[321]
    m = imu[321]
    assert (m.angular_velocity.z, m.linear_acceleration.y, m.linear_acceleration.x) == \
        (f.yaw_rate, f.lateral_accel, f.longitudinal_accel)
    assert m.orientation_covariance[0] == -1.0     # orientation marked unknown (REP 145)
    from rosbags.highlevel import AnyReader
    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic == topics.WHEEL_SPEEDS_TOPIC]
        msgs = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages(connections=conns)]
    assert list(msgs[321].name) == list(HUB_NAMES)
    np.testing.assert_array_equal(np.asarray(msgs[321].velocity), clean_frames[321].wheel_speed)


def test_replay_observer_equals_running_the_observer_on_the_frames(bag, clean_frames, truth,
                                                                   half_gvw_module):
    cfg = load_observer_config()
    res = replay_observer(bag, half_gvw_module, cfg)
    obs = HitchObserver(half_gvw_module, cfg)
    direct = [obs.step(f) for f in clean_frames]
    # Same inputs; the frame times went through whole ns, so dt differs in the last bits only.
    np.testing.assert_allclose(res.hitch_angle, [o.hitch_angle for o in direct], rtol=1e-9,
                               atol=1e-12)
    np.testing.assert_array_equal(res.warning, [int(o.warning) for o in direct])
    # RMS error against the recorded truth equals the one computed from the simulation directly.
    tg = np.interp([f.t for f in clean_frames], truth.t, truth.hitch_angle)
    e = np.array([o.hitch_angle for o in direct]) - tg
    e = e[np.isfinite(e)]
    s = res.summary()
    assert s['hitch_angle_rms_error_deg'] == pytest.approx(np.degrees(np.sqrt(np.mean(e * e))),
                                                           rel=1e-9)
    assert s['truth'] and s['frames'] == len(clean_frames)
    assert s['true_max_abs_hitch_angle_deg'] > 8.0        # the scenario does jackknife
    first = np.flatnonzero(res.warning >= 2)
    assert s['first_warning_t'] == (float(res.t[first[0]]) if first.size else None)
    json.dumps(s)


def sensor_writer(path) -> BagWriter:
    """A bag writer with the observer's three sensor topics added."""
    w = BagWriter(path)
    for topic, msg_type in ((topics.IMU_TOPIC, IMU_TYPE), (topics.STEERING_TOPIC, JOINT_STATE_TYPE),
                            (topics.WHEEL_SPEEDS_TOPIC, JOINT_STATE_TYPE)):
        w.add_topic(topic, msg_type, OfferedQos())
    return w


def test_imu_sent_before_steering_of_the_same_instant_still_forms_one_frame(clean_frames,
                                                                           tmp_path):
    """Order on the wire must not matter for header time: ties put steering/wheels first."""
    frames = clean_frames[:50]
    p = tmp_path / 'imu_first.mcap'
    with sensor_writer(p) as w:
        for f in frames:
            ns = int(round(f.t * 1e9))
            w.write(topics.IMU_TOPIC, imu_cdr(ns, {
                'angular_velocity.z': f.yaw_rate, 'linear_acceleration.x': f.longitudinal_accel,
                'linear_acceleration.y': f.lateral_accel}), ns)
            w.write(topics.STEERING_TOPIC, joint_state_cdr(ns, ['handwheel'], [f.handwheel_angle]),
                    ns + 1000)
            w.write(topics.WHEEL_SPEEDS_TOPIC, joint_state_cdr(ns, HUB_NAMES, (),
                                                               f.wheel_speed), ns + 2000)
    got = read_sensor_bag(p).frames
    assert [g.handwheel_angle for g in got] == [f.handwheel_angle for f in frames]
    np.testing.assert_array_equal(got[7].wheel_speed, frames[7].wheel_speed)
    # By receive time the IMU came first, so each frame has the previous instant's steering.
    lg = read_sensor_bag(p, time_source='log').frames
    assert math.isnan(lg[0].handwheel_angle)
    assert [g.handwheel_angle for g in lg[1:]] == [f.handwheel_angle for f in frames[:-1]]
    # Header time in the order received: what an IMU-triggered node saw live.
    rc = read_sensor_bag(p, order='receive').frames
    assert [g.t for g in rc] == [g.t for g in got]
    assert [g.handwheel_angle for g in rc[1:]] == [f.handwheel_angle for f in frames[:-1]]


def _bag_with(tmp_path, name, steering=None, wheels=None, imu_raw=None, n=5):
    p = tmp_path / name
    with sensor_writer(p) as w:
        for k in range(n):
            ns = 10**9 + k * 10**7
            if steering is not None:
                w.write(topics.STEERING_TOPIC, joint_state_cdr(ns, **steering), ns)
            if wheels is not None:
                w.write(topics.WHEEL_SPEEDS_TOPIC, joint_state_cdr(ns, **wheels), ns)
            w.write(topics.IMU_TOPIC, imu_raw if (imu_raw is not None and k == 2) else imu_cdr(
                ns, {'angular_velocity.z': 0.1}), ns)
    return p


def test_malformed_messages_are_counted_and_do_not_replace_the_newest_sample(tmp_path):
    p = _bag_with(tmp_path, 'bad.mcap', steering={'name': ['steer'], 'position': [0.3]},
                  wheels={'name': ['L1', 'R1'], 'velocity': [10.0]},
                  imu_raw=b'\x00\x01\x00\x00\x07')
    sb = read_sensor_bag(p)
    assert len(sb.frames) == 4                 # the undecodable IMU message forms no frame
    # Never a usable steering / wheel message: nan values with nan stamps ("never received").
    assert all(math.isnan(f.handwheel_angle) and math.isnan(f.steering_stamp) for f in sb.frames)
    assert all(np.isnan(f.wheel_speed).all() and math.isnan(f.wheel_speed_stamp)
               for f in sb.frames)
    assert all(f.yaw_rate == 0.1 for f in sb.frames)
    assert sb.problems[f'{topics.IMU_TOPIC}: message does not decode'] == 1
    assert sb.problems[f"{topics.STEERING_TOPIC}: steering: no 'handwheel' joint in ['steer']"] == 5
    assert sb.problems[f'{topics.WHEEL_SPEEDS_TOPIC}: wheel speeds: 2 names but 1 velocity '
                       f'values'] == 5


def test_a_rejected_message_keeps_the_previous_sample_with_its_stamp(clean_frames, tmp_path):
    frames = clean_frames[:6]
    p = write_sensor_bag(tmp_path / 'ok.mcap', frames)
    with BagReader(p) as r:
        msgs = list(r.messages())
    q = tmp_path / 'one_bad.mcap'
    with sensor_writer(q) as w:
        for m in msgs:
            data = m.data
            if m.topic == topics.WHEEL_SPEEDS_TOPIC and m.log_time_ns == msgs[-1].log_time_ns:
                data = joint_state_cdr(0, ['L1', 'L1'], velocity=[1.0, 2.0])   # duplicate
            w.write(m.topic, data, m.log_time_ns)
    sb = read_sensor_bag(q)
    assert sum(sb.problems.values()) == 1
    _assert_same_frames(sb.frames[:5], frames[:5])
    last = sb.frames[5]
    np.testing.assert_array_equal(last.wheel_speed, frames[4].wheel_speed)
    assert last.wheel_speed_stamp == pytest.approx(frames[4].wheel_speed_stamp, abs=1e-9)
    assert last.handwheel_angle == frames[5].handwheel_angle


def test_joint_state_layout_rules_match_ros_messages(tmp_path):
    # Without names the arrays do not match ``name``: rejected, as the live node rejects them.
    p = _bag_with(tmp_path, 'noname.mcap', steering={'name': [], 'position': [0.25]},
                  wheels={'name': [], 'velocity': [float(i) for i in range(10)]})
    sb = read_sensor_bag(p)
    assert sum(sb.problems.values()) == 10
    assert math.isnan(sb.frames[-1].handwheel_angle)
    # Named, partial wheel set: named hubs filled, the rest nan, no complaint.
    p2 = _bag_with(tmp_path, 'partial.mcap', wheels={'name': ['R2', 'L1'], 'velocity': [3.0, 4.0]})
    sb2 = read_sensor_bag(p2)
    assert not sb2.problems
    ws = sb2.frames[-1].wheel_speed
    assert ws[HUB_NAMES.index('R2')] == 3.0 and ws[HUB_NAMES.index('L1')] == 4.0
    assert np.isnan(ws).sum() == 8
    # Unknown hub names reject the whole message.
    p3 = _bag_with(tmp_path, 'unknown.mcap', wheels={'name': ['L1', 'X9'], 'velocity': [3.0, 4.0]})
    sb3 = read_sensor_bag(p3)
    assert sum(v for k, v in sb3.problems.items() if 'unknown hub names' in k) == 5


def test_layout_reads_what_ros_messages_writes():
    """The rclpy-free parsers the replay uses read the messages the ROS-side conversions build."""
    from rclpy.serialization import serialize_message

    from jackknife_ros import ros_messages as rm
    from jackknife_ros.bag import decode
    f = SensorFrame(t=3.0, yaw_rate=0.1, lateral_accel=-0.5, longitudinal_accel=-2.0,
                    imu_stamp=2.99, handwheel_angle=0.7, steering_stamp=2.98,
                    wheel_speed=np.arange(10.0) + 0.5, wheel_speed_stamp=2.97)
    imu, steering, wheels = rm.frame_messages(f)
    # Bytes made by rclpy from ros_messages, read by the replay's parsers (no rclpy there).
    from jackknife_ros.sensor_messages import parse_imu, parse_steering, parse_wheel_speeds
    d_imu = parse_imu(decode(IMU_TYPE, serialize_message(imu)))
    assert (d_imu.yaw_rate, d_imu.lateral_accel, d_imu.longitudinal_accel) == (0.1, -0.5, -2.0)
    assert parse_steering(decode(JOINT_STATE_TYPE,
                                 serialize_message(steering))).handwheel_angle == 0.7
    assert parse_wheel_speeds(decode(JOINT_STATE_TYPE, serialize_message(wheels))
                              ).wheel_speed == tuple(np.arange(10.0) + 0.5)


def test_written_messages_are_byte_identical_to_the_ros_side_conversions(tmp_path):
    """write_sensor_bag (rosbags' serializer, no rclpy) makes the CDR that rclpy makes of
    ros_messages.frame_messages, so a synthetic bag looks like a recorded one. (Byte for byte except
    alignment padding, whose content Fast CDR leaves unspecified.)"""
    from rclpy.serialization import serialize_message

    from jackknife_ros import ros_messages as rm
    f = SensorFrame(t=3.0, yaw_rate=0.1, lateral_accel=-0.5, longitudinal_accel=math.nan,
                    imu_stamp=2.99, handwheel_angle=0.7, steering_stamp=2.98,
                    wheel_speed=np.r_[np.arange(4.0), [math.nan] * 6], wheel_speed_stamp=2.97)
    p = write_sensor_bag(tmp_path / 'one.mcap', [f])
    with BagReader(p) as r:
        got = {m.topic: m.data for m in r.messages()}
    from jackknife_ros.bag import decode
    for topic, msg in zip((topics.IMU_TOPIC, topics.STEERING_TOPIC, topics.WHEEL_SPEEDS_TOPIC),
                          rm.frame_messages(f)):
        ref = serialize_message(msg)
        assert len(got[topic]) == len(ref), topic
        msg_type = IMU_TYPE if topic == topics.IMU_TOPIC else JOINT_STATE_TYPE
        # repr spells nan as nan, so equal reprs mean equal fields, nan included.
        assert repr(decode(msg_type, got[topic])) == repr(decode(msg_type, ref)), topic


def test_bag_without_imu_or_with_a_wrong_type_is_a_clear_error(tmp_path):
    p = tmp_path / 'noimu.mcap'
    with BagWriter(p) as w:
        w.add_topic('/other', 'sensor_msgs/msg/JointState', OfferedQos())
    with pytest.raises(ReplayError, match='no /vehicle/imu'):
        read_sensor_bag(p)
    p2 = tmp_path / 'wrongtype.mcap'
    with BagWriter(p2) as w:
        w.add_topic(topics.IMU_TOPIC, 'sensor_msgs/msg/JointState', OfferedQos())
    with pytest.raises(ReplayError, match='has type sensor_msgs/msg/JointState'):
        read_sensor_bag(p2)
    with pytest.raises(ReplayError, match='time_source'):
        read_sensor_bag(p2, time_source='wall')
    with pytest.raises(ReplayError, match='order'):
        read_sensor_bag(p2, order='random')


def test_write_refuses_stamps_a_ros_time_cannot_hold(tmp_path):
    f = SensorFrame(t=1.0, imu_stamp=math.nan, steering_stamp=1.0, wheel_speed_stamp=1.0)
    with pytest.raises(ReplayError, match='imu_stamp'):
        write_sensor_bag(tmp_path / 'x.mcap', [f])


@pytest.mark.parametrize('fraction', [0.999, 0.9, 0.63, 0.37, 0.1, 0.01])
def test_truncated_bag_replays_a_prefix_and_says_so(bag, clean_frames, tmp_path, fraction,
                                                    half_gvw_module):
    size = bag.stat().st_size
    cut = tmp_path / 'cut.mcap'
    with open(bag, 'rb') as src, open(cut, 'wb') as dst:
        dst.write(src.read(int(size * fraction)))
    try:
        sb = read_sensor_bag(cut)
    except BagError as exc:                   # only acceptable when nothing at all is left
        assert fraction <= 0.01, exc
        return
    assert not sb.recovery.complete
    k = len(sb.frames)
    assert sb.recovery.chunks_read >= 1 or sb.recovery.truncated
    if fraction < 0.99:                       # (0.999 cuts the summary only: every message is left)
        assert k < len(clean_frames)
    assert k > 0.8 * fraction * len(clean_frames)
    # What was recovered is exactly the start of the run: each instant's IMU message is written
    # after its steering and wheel speeds, so a surviving IMU message has its inputs too.
    _assert_same_frames(sb.frames, clean_frames[:k])
    res = replay_observer(cut, half_gvw_module)
    s = res.summary()
    assert s['recovery']['complete'] is False and s['frames'] == k and s['partial'] is True
    if fraction < 0.99:                       # the rest of the recording, from the cut on, is lost
        after, before = s['lost_time_ranges_s'][-1]
        assert before is None and after == pytest.approx(sb.frames[-1].t - clean_frames[0].t,
                                                         abs=0.05)


def test_cli_bag_info_and_replay_json(bag, clean_frames, capsys, tmp_path):
    assert cli_main(['bag', 'info', str(bag), '--json']) == 0
    info = json.loads(capsys.readouterr().out)
    assert info['topics'][topics.IMU_TOPIC]['message_count'] == len(clean_frames)
    assert info['topics'][topics.IMU_TOPIC]['offered_qos_profiles'][0]['reliability'] == \
        'best_effort'
    assert info['recovery']['complete'] is True
    assert info['duration_s'] == pytest.approx(clean_frames[-1].t - clean_frames[0].t, abs=1e-6)
    with BagReader(bag) as r:
        assert info['message_count'] == r.message_count

    assert cli_main(['replay', str(bag), '--vehicle-model', 'half_gvw', '--json']) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep['vehicle'] == 'half_gvw' and rep['frames'] == len(clean_frames)
    direct = replay_observer(bag, 'half_gvw').summary()
    assert rep['hitch_angle_rms_error_deg'] == pytest.approx(direct['hitch_angle_rms_error_deg'],
                                                             rel=1e-12)
    assert rep['first_warning_t'] == direct['first_warning_t']

    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap file at all')
    assert cli_main(['bag', 'info', str(junk), '--json']) == 2
    assert 'MCAP' in json.loads(capsys.readouterr().out)['error']
    assert cli_main(['replay', str(junk), '--json']) == 2
    assert 'error' in json.loads(capsys.readouterr().out)
    assert cli_main(['replay', str(bag), '--vehicle-model', str(tmp_path / 'nope.yaml'),
                     '--json']) == 2
    capsys.readouterr()


def test_cli_replay_reads_a_bag_directory(bag, tmp_path, capsys):
    d = tmp_path / 'bagdir'
    d.mkdir()
    shutil.copy(bag, d / 'bagdir_0.mcap')
    assert cli_main(['bag', 'info', str(d), '--json']) == 0
    assert json.loads(capsys.readouterr().out)['path'].endswith('bagdir_0.mcap')


def test_a_damaged_message_definition_is_one_clean_error(clean_frames, tmp_path, capsys):
    """Every IMU message of a bag whose stored Imu definition does not parse: one line, exit 2,
    not the parser's complaint once per message."""
    p = tmp_path / 'baddef.mcap'
    enc, text = message_definition(IMU_TYPE)
    with BagWriter(p) as w:
        w.add_topic(topics.IMU_TOPIC, IMU_TYPE, OfferedQos(),
                    definition=(enc, text.replace('float64[9] orientation_covariance',
                                                  'flo@t64[9] orientation_covariance')))
        for f in clean_frames[:200]:
            ns = int(round(f.t * 1e9))
            w.write(topics.IMU_TOPIC, imu_cdr(ns, {'angular_velocity.z': f.yaw_rate}), ns)
    with pytest.raises(ReplayError, match='definition of sensor_msgs/msg/Imu does not parse'):
        read_sensor_bag(p)
    capsys.readouterr()
    assert cli_main(['replay', str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'does not parse' in err[0] and str(p) in err[0], err

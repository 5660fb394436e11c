"""Offered QoS in rosbag2's Jazzy (metadata v9) form, and what a recorder gets from rclpy."""
from __future__ import annotations

import time

import pytest
import yaml

from jackknife_ros.bag import INFINITE_NS, BagWriteError, OfferedQos, type_hash
from jackknife_ros.bag.qos import qos_yaml

INF = '''    sec: 9223372036
    nsec: 854775807'''

# rosbag2 (Jazzy) channel metadata for a default rclpy publisher seen through discovery.
DEFAULT_TEXT = f'''- history: unknown
  depth: 0
  reliability: reliable
  durability: volatile
  deadline:
{INF}
  lifespan:
{INF}
  liveliness: automatic
  liveliness_lease_duration:
{INF}
  avoid_ros_namespace_conventions: false'''


def test_default_profile_text_is_rosbag2s():
    assert qos_yaml([OfferedQos()]) == DEFAULT_TEXT
    assert qos_yaml([]) == '[]'


def test_two_profiles_and_finite_durations():
    text = qos_yaml([OfferedQos(), OfferedQos(history='keep_last', depth=5,
                                              reliability='best_effort',
                                              durability='transient_local',
                                              deadline_ns=1_500_000_000)])
    doc = yaml.safe_load(text)
    assert len(doc) == 2
    assert doc[1] == {'history': 'keep_last', 'depth': 5, 'reliability': 'best_effort',
                      'durability': 'transient_local',
                      'deadline': {'sec': 1, 'nsec': 500_000_000},
                      'lifespan': {'sec': 9223372036, 'nsec': 854775807},
                      'liveliness': 'automatic',
                      'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
                      'avoid_ros_namespace_conventions': False}
    # rosbags' rosbag2 parser reads the same text (an independent implementation).
    from rosbags.rosbag2.metadata import parse_qos
    parsed = parse_qos(text)
    assert parsed[1].depth == 5 and parsed[1].reliability.name == 'BEST_EFFORT'
    assert parsed[1].deadline.sec == 1 and parsed[1].deadline.nsec == 500_000_000


@pytest.mark.parametrize('kwargs', [dict(history='keep_some'), dict(reliability=7),
                                    dict(depth=-1), dict(deadline_ns=-5),
                                    dict(lifespan_ns=2**63), dict(liveliness='manual_by_node'),
                                    dict(avoid_ros_namespace_conventions='no')])
def test_invalid_profiles_are_rejected(kwargs):
    with pytest.raises(BagWriteError):
        OfferedQos(**kwargs)


def test_profile_from_rclpy_endpoint_info_and_type_hash(ros_context):
    """What mcap_recorder will do: take the publisher's QoS and type hash from discovery."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu

    node = rclpy.create_node('qos_probe', context=ros_context)
    try:
        node.create_publisher(Imu, '/imu', 10)
        node.create_publisher(Imu, '/latched', QoSProfile(
            depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        deadline = time.monotonic() + 5.0
        infos = {}
        while time.monotonic() < deadline and len(infos) < 2:
            infos = {t: node.get_publishers_info_by_topic(t) for t in ('/imu', '/latched')}
            infos = {t: v for t, v in infos.items() if v}
            time.sleep(0.05)
        assert set(infos) == {'/imu', '/latched'}
        imu = infos['/imu'][0]
        assert qos_yaml([OfferedQos.from_profile(imu.qos_profile)]) == DEFAULT_TEXT
        assert str(imu.topic_type_hash) == type_hash('sensor_msgs/msg/Imu')
        latched = OfferedQos.from_profile(infos['/latched'][0].qos_profile)
        assert (latched.reliability, latched.durability) == ('best_effort', 'transient_local')
        assert latched.deadline_ns == INFINITE_NS
        # A QoSProfile object itself (not from discovery) keeps its history and depth.
        own = OfferedQos.from_profile(QoSProfile(depth=7))
        assert (own.history, own.depth) == ('keep_last', 7)
    finally:
        node.destroy_node()

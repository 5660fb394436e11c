"""QoS adaptation and playback timing of the recorder/player (pure Python, no ROS)."""
from __future__ import annotations

import pytest

from jackknife_ros.bag import INFINITE_NS, OfferedQos
from jackknife_ros.bag.playback import (
    PlaybackError,
    PlaybackTiming,
    parse_offered_qos,
    playback_qos,
    recording_qos,
)
from jackknife_ros.bag.qos import qos_yaml

SENSOR = OfferedQos(reliability='best_effort', durability='volatile')
LATCHED = OfferedQos(history='keep_last', depth=1, reliability='reliable',
                     durability='transient_local', deadline_ns=250_000_000)


def test_offered_qos_yaml_parses_back_to_the_same_profiles():
    profiles = [SENSOR, LATCHED, OfferedQos(lifespan_ns=1_500_000_000, liveliness='manual_by_topic',
                                            liveliness_lease_duration_ns=3)]
    assert parse_offered_qos(qos_yaml(profiles)) == profiles
    assert parse_offered_qos('') == [] and parse_offered_qos('  \n') == []


@pytest.mark.parametrize('text', ['[unclosed', '{a: 1}', '- 3', '- {deadline: 7}',
                                  '- {reliability: sometimes}', '- {depth: -1}'])
def test_damaged_offered_qos_is_a_clear_error(text):
    with pytest.raises(PlaybackError, match='offered_qos_profiles'):
        parse_offered_qos(text)


def test_player_offers_what_agreeing_publishers_offered():
    c = playback_qos([LATCHED, LATCHED])
    assert (c.reliability, c.durability, c.depth, c.deadline_ns) == \
        ('reliable', 'transient_local', 1, 250_000_000)
    # Discovery gives no history: the default depth is used.
    c = playback_qos([SENSOR], default_depth=7)
    assert (c.reliability, c.durability, c.depth) == ('best_effort', 'volatile', 7)


def test_player_offers_the_least_demanding_of_disagreeing_publishers():
    c = playback_qos([LATCHED, SENSOR])
    assert (c.reliability, c.durability, c.deadline_ns) == ('best_effort', 'volatile', INFINITE_NS)
    unknown = OfferedQos(reliability='unknown', durability='unknown')
    c = playback_qos([unknown])
    assert (c.reliability, c.durability) == ('reliable', 'volatile')
    assert playback_qos([]).reliability == 'reliable'
    with pytest.raises(PlaybackError):
        playback_qos([], default_depth=0)


def test_recorder_subscribes_so_that_every_publisher_matches():
    assert recording_qos([LATCHED], 50).durability == 'transient_local'
    c = recording_qos([LATCHED, SENSOR], 50)
    assert (c.reliability, c.durability, c.depth) == ('best_effort', 'volatile', 50)
    assert recording_qos([LATCHED, OfferedQos()], 5).reliability == 'reliable'
    assert recording_qos([], 5).reliability == 'best_effort'


def test_timing_maps_log_time_to_wall_time_and_back():
    t = PlaybackTiming(bag_start_ns=10_000_000_000, start_offset_s=2.0, rate=4.0)
    assert t.first_ns == 12_000_000_000
    assert t.due_s(12_000_000_000) == 0.0
    assert t.due_s(20_000_000_000) == pytest.approx(2.0)        # 8 s of bag at 4x
    assert t.bag_time_ns(2.0) == 20_000_000_000
    assert t.bag_time_ns(t.due_s(15_500_000_000)) == 15_500_000_000


@pytest.mark.parametrize('rate, offset', [(0.0, 0.0), (-1.0, 0.0), (float('nan'), 0.0),
                                          (float('inf'), 0.0), (1.0, -0.5), (1.0, float('nan'))])
def test_timing_rejects_impossible_rates_and_offsets(rate, offset):
    with pytest.raises(PlaybackError):
        PlaybackTiming(0, offset, rate)

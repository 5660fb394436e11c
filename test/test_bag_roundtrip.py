"""Round trip of real ROS 2 messages (serialized by rclpy) through BagWriter, read back by three
independent readers: jackknife_ros.bag.BagReader, mcap with mcap_ros2's decoder, and rosbags.
Every field of every message must come back as it was, with its topic, type and times."""
from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml
from _bag_support import SOURCES, plain, plain_like, sample_stream, write_bag

from jackknife_ros.bag import BagReader, decode, message_definition, type_hash
from jackknife_ros.bag.qos import OfferedQos, qos_yaml


@pytest.fixture(scope='module')
def stream():
    return sample_stream()


@pytest.fixture(scope='module', params=['zstd', 'lz4', None])
def bag(request, stream, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp(f'rt_{request.param}') / 'run.mcap'
    # Small chunks so that the stream spans many chunks and chunk boundaries are exercised.
    return write_bag(path, stream, compression=request.param, chunk_size=2048)


def test_own_reader_returns_every_message_in_order_with_exact_bytes(bag, stream):
    with BagReader(bag) as r:
        got = list(r.messages())
        assert r.recovery.complete and r.recovery.summary_found
        assert r.message_count == len(stream)
        assert (r.start_time_ns, r.end_time_ns) == (stream[0].log_time_ns, stream[-1].log_time_ns)
        assert [(m.topic, m.msg_type, m.data, m.log_time_ns) for m in got] == \
            [(w.topic, w.msg_type, w.data, w.log_time_ns) for w in stream]
        for m, w in zip(got, stream):
            assert plain_like(w.msg, r.decode(m)) == plain(w.msg), w.topic


def test_own_reader_topics_match_what_was_declared(bag, stream):
    with BagReader(bag) as r:
        assert r.profile == 'ros2'
        assert r.library.startswith('jackknife_ros.bag ')
        assert set(r.topics) == {s[0] for s in SOURCES}
        for topic, msg_type, *_ in SOURCES:
            info = r.topics[topic]
            assert info.msg_type == msg_type
            assert info.message_count == sum(1 for w in stream if w.topic == topic)
            assert info.serialization_format == 'cdr'
            assert info.type_hash == type_hash(msg_type)
            assert info.schema_encoding == 'ros2msg'
            assert info.schema_text == message_definition(msg_type)[1]
            assert info.offered_qos_profiles == qos_yaml([OfferedQos(history='keep_last',
                                                                     depth=10)])


def test_mcap_ros2_decoder_decodes_every_field_and_time(bag, stream):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(bag, 'rb') as f:
        got = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    assert len(got) == len(stream)
    # mcap reads in log-time order too; ties keep file order.
    for (schema, channel, message, ros_msg), w in zip(got, stream):
        assert channel.topic == w.topic
        assert schema.name == w.msg_type
        assert message.log_time == w.log_time_ns
        assert message.publish_time == w.publish_time_ns
        assert plain_like(w.msg, ros_msg) == plain(w.msg), w.topic


def test_mcap_library_validates_crcs_and_sees_rosbag2_channel_metadata(bag, stream):
    from mcap.reader import make_reader
    with open(bag, 'rb') as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert reader.get_header().profile == 'ros2'
        assert summary.statistics.message_count == len(stream)
        assert summary.statistics.chunk_count >= 5
        for ch in summary.channels.values():
            assert ch.message_encoding == 'cdr'
            assert set(ch.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
            assert ch.metadata['topic_type_hash'].startswith('RIHS01_')
        for s in summary.schemas.values():
            assert s.encoding == 'ros2msg'
        assert len(list(reader.iter_messages())) == len(stream)
        meta = list(reader.iter_metadata())
    assert [m.name for m in meta] == ['rosbag2']
    info = yaml.safe_load(meta[0].metadata['serialized_metadata'])
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['message_count'] == len(stream)
    assert info['relative_file_paths'] == [bag.name]
    assert info['starting_time']['nanoseconds_since_epoch'] == stream[0].log_time_ns
    assert info['duration']['nanoseconds'] == stream[-1].log_time_ns - stream[0].log_time_ns
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert counts == {s[0]: sum(1 for w in stream if w.topic == s[0]) for s in SOURCES}


def _rosbags_messages(paths):
    from rosbags.highlevel import AnyReader
    out = []
    with AnyReader(paths) as r:
        for conn, t, raw in r.messages():
            out.append((conn.topic, conn.msgtype, t, r.deserialize(raw, conn.msgtype)))
        counts = {c.topic: c.msgcount for c in r.connections}
    return out, counts


def test_rosbags_reads_the_single_mcap_file(bag, stream):
    got, counts = _rosbags_messages([bag])
    assert counts == {s[0]: sum(1 for w in stream if w.topic == s[0]) for s in SOURCES}
    assert len(got) == len(stream)
    for (topic, msg_type, t, msg), w in zip(got, stream):
        assert (topic, msg_type, t) == (w.topic, w.msg_type, w.log_time_ns)
        assert plain_like(w.msg, msg) == plain(w.msg), topic


def test_rosbags_reads_the_bag_directory_with_metadata_yaml(stream, tmp_path):
    bag_dir = tmp_path / 'run1'
    bag_dir.mkdir()
    write_bag(bag_dir / 'run1_0.mcap', stream, metadata_yaml=True)
    doc = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())
    info = doc['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == ['run1_0.mcap']
    qos = info['topics_with_message_count'][0]['topic_metadata']['offered_qos_profiles']
    assert qos[0]['history'] == 'keep_last' and qos[0]['depth'] == 10
    got, _ = _rosbags_messages([bag_dir])
    assert [(t, ty, ts) for t, ty, ts, _ in got] == \
        [(w.topic, w.msg_type, w.log_time_ns) for w in stream]
    from rosbags.rosbag2 import Reader
    with Reader(bag_dir) as r:
        assert r.message_count == len(stream)
        qos_read = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    assert qos_read['/imu'][0].depth == 10
    # Our reader opens the directory too.
    with BagReader(bag_dir) as r:
        assert r.path == bag_dir / 'run1_0.mcap' and r.message_count == len(stream)


def test_module_decode_uses_installed_definitions(stream):
    for w in stream[:20]:
        assert plain_like(w.msg, decode(w.msg_type, w.data)) == plain(w.msg)


@pytest.mark.parametrize('option, value, problem', [
    ('chunk_size', 0, 'integer ≥ 1'), ('chunk_size', True, 'integer'), ('chunk_size', 1.5, 'integer'),
    ('chunk_duration_s', math.inf, 'finite'), ('chunk_duration_s', 0.0, 'positive'),
    ('flush_interval_s', math.nan, 'finite'), ('flush_interval_s', 'soon', 'positive number'),
    ('compression', 'gzip', "'zstd', 'lz4' or None"),
])
def test_writer_options_are_checked_before_a_file_is_made(tmp_path, option, value, problem):
    from jackknife_ros.bag import BagWriteError, BagWriter
    with pytest.raises(BagWriteError, match=option) as exc:
        BagWriter(tmp_path / 'w.mcap', **{option: value})
    assert problem in str(exc.value) and not (tmp_path / 'w.mcap').exists()


def test_writer_misuse_is_a_clear_error_and_the_file_stays_valid(tmp_path):
    from jackknife_ros.bag import BagWriteError, BagWriter
    p = tmp_path / 'w.mcap'
    with BagWriter(p, chunk_size=4096) as w:
        w.add_topic('/imu', 'sensor_msgs/msg/Imu', OfferedQos())
        for bad in (-1, 2**64, 1.5, True, None):
            with pytest.raises(BagWriteError, match='log_time_ns'):
                w.write('/imu', b'\x00\x01\x00\x00', bad)
        with pytest.raises(BagWriteError, match='was not added'):
            w.write('/nope', b'\x00\x01\x00\x00', 1)
        with pytest.raises(BagWriteError, match='already added'):
            w.add_topic('/imu', 'sensor_msgs/msg/JointState', OfferedQos())
        # 20 s at 100 Hz, every 40th message large: chunks end on the library's size limit and
        # on the 0.25 s bound.
        for k in range(2000):
            w.write('/imu', bytes(3000 if k % 40 == 0 else 64), 10**9 + k * 10**7)
    with pytest.raises(BagWriteError, match='closed'):
        w.write('/imu', b'\x00\x01\x00\x00', 1)
    with pytest.raises(BagWriteError, match='cannot create'):
        BagWriter(p)                                     # never overwrites by accident
    from mcap.reader import make_reader
    with open(p, 'rb') as f:
        spans = [(c.message_end_time - c.message_start_time, c.uncompressed_size)
                 for c in make_reader(f).get_summary().chunk_indexes]
    assert len(spans) >= 80 and all(span <= 250_000_000 for span, _ in spans)
    # One message record past the limit at most (the first chunk also holds the schema).
    assert all(size <= 4096 + 3031 for _, size in spans[1:])
    assert any(size > 4096 for _, size in spans) and any(span == 250_000_000 for span, _ in spans)
    with BagReader(p) as r:
        assert r.message_count == 2000 and r.verify().status == 'complete'
    BagWriter(p, overwrite=True).close()
    with BagReader(p) as r:
        assert r.message_count == 0 and r.verify().status == 'complete'


def _unchunked(path: Path, stream, data_crc: bool) -> bytes:
    """The stream as another writer may store it: MCAP without chunks (records in the data section)."""
    from mcap.writer import Writer
    with open(path, 'wb') as f:
        w = Writer(f, use_chunking=False, enable_data_crcs=data_crc)
        w.start('ros2', 'test')
        channels = {}
        for topic, msg_type, *_ in SOURCES:
            encoding, text = message_definition(msg_type)
            channels[topic] = w.register_channel(topic, 'cdr', w.register_schema(msg_type, encoding, text.encode()))
        for s in stream:
            w.add_message(channels[s.topic], s.log_time_ns, s.data, s.publish_time_ns)
        w.finish()
    return path.read_bytes()


@pytest.mark.parametrize('data_crc', [True, False])
def test_a_file_without_chunks_is_read_whole_and_when_cut(stream, tmp_path, data_crc):
    data = _unchunked(tmp_path / 'flat.mcap', stream, data_crc)
    with BagReader(tmp_path / 'flat.mcap') as r:
        got = [(m.topic, m.data, m.log_time_ns) for m in r.messages()]
        # Without a data-section CRC nothing checks the records outside chunks: not called complete.
        assert r.verify().status == ('complete' if data_crc else 'unverified')
        assert r.message_count == len(stream)
    assert got == [(s.topic, s.data, s.log_time_ns) for s in stream]
    # Cut in mid-file (no summary): every record before the cut is kept, and the loss is reported.
    (tmp_path / 'cut.mcap').write_bytes(data[:len(data) // 2])
    with BagReader(tmp_path / 'cut.mcap') as r:
        kept = [(m.topic, m.data, m.log_time_ns) for m in r.messages()]
        assert r.recovery.status == 'partial' and r.recovery.truncated
    assert 0.3 * len(stream) < len(kept) < len(stream) and kept == got[:len(kept)]

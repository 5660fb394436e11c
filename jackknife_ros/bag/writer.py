"""rosbag2-compatible MCAP writer on top of ``mcap.writer.Writer``.

The file is what ``ros2 bag record -s mcap`` (Jazzy) writes: profile ``ros2``, one ``ros2msg``
schema per type, one ``cdr`` channel per topic with ``offered_qos_profiles`` and
``topic_type_hash`` metadata, and at close a ``rosbag2`` metadata record. Unlike rosbag2's
defaults, so that damage is detected and costs little, chunks are zstd-compressed with CRCs,
``DataEnd`` carries the data-section CRC, and a chunk spans at most ``chunk_duration_s`` of log time.

Crash behaviour: a chunk is also written once it is ``flush_interval_s`` old (checked on each write;
call :meth:`BagWriter.flush` from a timer if messages may stop), and every write is handed to the OS
at once, so ``kill -9`` leaves a file from which :class:`~jackknife_ros.bag.reader.BagReader`
recovers every chunk written and the complete messages of a cut one. Only ``close()`` fsyncs.
"""
from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from jackknife_ros import __version__
from jackknife_ros.bag.definitions import ENCODING_MSG, full_text, split_type_name
from jackknife_ros.bag.definitions import type_hash as lookup_hash
from jackknife_ros.bag.errors import BagError, BagWriteError
from jackknife_ros.bag.qos import OfferedQos, as_profiles, dump, qos_yaml
from jackknife_ros.common.numbers import number_problem

PROFILE = 'ros2'
#: rosbag2 metadata format version of Jazzy (offered QoS as a list, policies as names).
METADATA_VERSION = 9
LIBRARY = f'jackknife_ros.bag {__version__} ({LIBRARY_IDENTIFIER})'
MESSAGE_ENCODING = 'cdr'
_COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                None: CompressionType.NONE}


@dataclass
class _Topic:
    name: str
    msg_type: str
    channel_id: int
    profiles: list[OfferedQos]
    type_hash: str
    count: int = 0


def _check_time(name: str, value: Any) -> int:
    if isinstance(value, bool) or not hasattr(value, '__index__') \
            or not 0 <= value.__index__() < 2**64:
        raise BagWriteError(f'{name} must be an integer number of ns in 0..2**64-1, '
                            f'got {value!r}')
    return value.__index__()


class BagWriter:
    """Write ROS 2 messages (already CDR-serialized) to a rosbag2-compatible ``.mcap`` file.

    :param path: the ``.mcap`` file to create. An existing file is an error unless ``overwrite``.
    :param chunk_size: uncompressed bytes per chunk at most.
    :param chunk_duration_s: log-time span of a chunk at most, s.
    :param compression: ``'zstd'``, ``'lz4'`` or ``None``.
    :param flush_interval_s: a chunk is also written once it is this old (wall time), bounding what a
        crash loses; ``None``: never.
    :param metadata_yaml: also write rosbag2's ``metadata.yaml`` next to the file at close, making
        the directory a rosbag2 bag directory. Use only with one ``.mcap`` per directory.

    Thread-safe: ``write`` may be called from several threads. ``close`` is idempotent.
    """

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int = 256 * 1024,
                 chunk_duration_s: float = 0.25, compression: str | None = 'zstd',
                 flush_interval_s: float | None = 1.0, overwrite: bool = False,
                 metadata_yaml: bool = False) -> None:
        for name, value, bounds in (('chunk_size', chunk_size, {'ge': 1, 'integer': True, 'unit': 'bytes'}),
                                    ('chunk_duration_s', chunk_duration_s, {'gt': 0, 'unit': 's'}),
                                    ('flush_interval_s', 1 if flush_interval_s is None else flush_interval_s,
                                     {'gt': 0, 'unit': 's'})):
            problem = number_problem(value, **bounds)
            if problem:
                raise BagWriteError(f'{name} {problem}')
        if compression not in _COMPRESSION:
            raise BagWriteError(f"compression must be 'zstd', 'lz4' or None, got {compression!r}")
        self.path = Path(path)
        self.flush_interval_s = flush_interval_s
        self.metadata_yaml = metadata_yaml
        self._chunk_span_ns = int(chunk_duration_s * 1e9)
        try:
            self._file = open(self.path, 'wb' if overwrite else 'xb')  # noqa: SIM115 - close()
        except OSError as exc:
            raise BagWriteError(f'{self.path}: cannot create: {exc.strerror or exc}') from None
        self._mcap = Writer(self._file, chunk_size=chunk_size,
                            compression=_COMPRESSION[compression], enable_data_crcs=True)
        self._lock = threading.Lock()
        self._closed = False
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._times: tuple[int, int] | None = None   # first and last log time written
        self.message_count = 0
        # The open chunk: its earliest and latest log time and the wall time it was opened.
        self._chunk: tuple[int, int, float] | None = None
        try:
            self._call(self._mcap.start, PROFILE, LIBRARY)
        except BagError:
            self._file.close()
            raise

    def add_topic(self, name: str, msg_type: str, qos: Any, *, type_hash: str | None = None,
                  definition: tuple[str, str] | None = None) -> None:
        """Declare a topic before writing to it.

        :param name: topic name, e.g. ``'/imu/data'``.
        :param msg_type: ``'sensor_msgs/msg/Imu'``.
        :param qos: the offered QoS: an :class:`OfferedQos`, an rclpy ``QoSProfile`` (e.g. from
            ``node.get_publishers_info_by_topic(name)[i].qos_profile``), or a list of them
            (one per publisher). An empty list records "unknown".
        :param type_hash: ``RIHS01_…``; default: looked up in the type's rosidl ``.json``. A recorder
            should pass ``str(endpoint.topic_type_hash)`` of the publisher it records.
        :param definition: ``(encoding, text)`` schema for a type whose ``.msg`` is not installed;
            default: built from the installed definitions as rosbag2 does.

        Adding a topic again with the same type does nothing; with another type is an error.
        """
        if not isinstance(name, str) or not name:
            raise BagWriteError(f'topic name must be a non-empty string, got {name!r}')
        split_type_name(msg_type)
        profiles = as_profiles(qos)
        hash_text = lookup_hash(msg_type) if type_hash is None else str(type_hash)
        encoding, text = full_text(msg_type) if definition is None else definition
        with self._lock:
            self._check_open()
            known = self._topics.get(name)
            if known is not None:
                if known.msg_type != msg_type:
                    raise BagWriteError(f'topic {name} already added with type {known.msg_type}, '
                                        f'not {msg_type}')
                return
            if len(self._topics) >= 0xFFFF:
                raise BagWriteError('an MCAP file holds at most 65535 topics')
            if msg_type not in self._schemas:
                self._schemas[msg_type] = self._call(self._mcap.register_schema, msg_type,
                                                     encoding or ENCODING_MSG, text.encode())
            channel_id = self._call(self._mcap.register_channel, name, MESSAGE_ENCODING,
                                    self._schemas[msg_type],
                                    {'offered_qos_profiles': qos_yaml(profiles),
                                     'topic_type_hash': hash_text})
            self._topics[name] = _Topic(name, msg_type, channel_id, profiles, hash_text)

    def write(self, topic: str, serialized_cdr: bytes | bytearray | memoryview,
              log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one message.

        :param topic: a topic added with :meth:`add_topic`.
        :param serialized_cdr: the message as CDR bytes (``rclpy`` ``raw=True`` subscription data or
            ``rclpy.serialization.serialize_message``).
        :param log_time_ns: receive time, ns since the epoch of the clock in use (rosbag2:
            ``recv_timestamp``); readers order messages by it.
        :param publish_time_ns: send time, ns; default ``log_time_ns``.
        """
        log = _check_time('log_time_ns', log_time_ns)
        pub = log if publish_time_ns is None else _check_time('publish_time_ns', publish_time_ns)
        if not isinstance(serialized_cdr, (bytes, bytearray, memoryview)):
            raise BagWriteError(f'serialized_cdr must be bytes, got {type(serialized_cdr).__name__}')
        with self._lock:
            self._check_open()
            t = self._topics.get(topic)
            if t is None:
                raise BagWriteError(f'topic {topic!r} was not added (add_topic first); known: '
                                    f'{sorted(self._topics)}')
            now = time.monotonic()
            first, last, opened = self._chunk or (log, log, now)
            if max(last, log) - min(first, log) > self._chunk_span_ns or (
                    self.flush_interval_s is not None and now - opened >= self.flush_interval_s):
                self._write_chunk()
                first, last, opened = log, log, now
            t.count += 1
            before = self._file.tell()
            self._call(self._mcap.add_message, t.channel_id, log, bytes(serialized_cdr), pub,
                       t.count & 0xFFFFFFFF)
            # The library writes a chunk by itself once it reaches chunk_size.
            self._chunk = (min(first, log), max(last, log), opened) \
                if self._file.tell() == before else None
            self.message_count += 1
            self._times = (min(self._times[0], log), max(self._times[1], log)) \
                if self._times else (log, log)

    def flush(self) -> None:
        """Write the open chunk now (if it holds messages), so that a crash cannot lose it."""
        with self._lock:
            self._check_open()
            self._write_chunk()

    # Idempotent under the lock: the shape of every lock-guarded shutdown (alike by design).
    def close(self) -> None:
        """Finish the file (last chunk, metadata, summary, footer), fsync and close. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._write_chunk()
                meta = self._bag_metadata()
                self._call(self._mcap.add_metadata, 'rosbag2', {'serialized_metadata': dump(meta)})
                self._call(self._mcap.finish)
                os.fsync(self._file.fileno())
                if self.metadata_yaml:
                    target = self.path.parent / 'metadata.yaml'
                    tmp = target.with_name('.metadata.yaml.tmp')
                    tmp.write_text(dump({'rosbag2_bagfile_information': meta}) + '\n',
                                   encoding='utf-8')
                    os.replace(tmp, target)
            except OSError as exc:
                raise BagWriteError(f'{self.path}: cannot finish: {exc.strerror or exc}') from None
            finally:
                try:
                    self._file.close()
                except OSError:
                    pass

    # The closable-resource protocol (closed, context manager), the same in each such class.
    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check_open(self) -> None:
        if self._closed:
            raise BagWriteError(f'{self.path}: writer is closed')

    def _call(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Call into ``mcap.writer.Writer`` (whose only failure here is the file write), then hand
        what it wrote to the OS, so that it survives a crash of this process."""
        try:
            result = fn(*args)
            self._file.flush()
            return result
        except OSError as exc:
            raise BagWriteError(f'{self.path}: write failed: {exc.strerror or exc}') from None

    def _write_chunk(self) -> None:
        if self._chunk is not None:
            self._call(self._mcap.flush)
            self._chunk = None

    def _bag_metadata(self) -> dict[str, Any]:
        """rosbag2 ``BagMetadata`` (version 9) of this single-file MCAP bag."""
        start, end = self._times or (0, 0)
        duration = {'nanoseconds': end - start}
        starting = {'nanoseconds_since_epoch': start}
        return {
            'version': METADATA_VERSION, 'storage_identifier': 'mcap', 'duration': duration,
            'starting_time': starting, 'message_count': self.message_count,
            'topics_with_message_count': [
                {'topic_metadata': {'name': t.name, 'type': t.msg_type,
                                    'serialization_format': MESSAGE_ENCODING,
                                    'offered_qos_profiles': [p.as_dict() for p in t.profiles],
                                    'type_description_hash': t.type_hash},
                 'message_count': t.count} for t in self._topics.values()],
            'compression_format': '', 'compression_mode': '',
            'relative_file_paths': [self.path.name],
            'files': [{'path': self.path.name, 'starting_time': starting, 'duration': duration,
                       'message_count': self.message_count}],
            'custom_data': None, 'ros_distro': os.environ.get('ROS_DISTRO') or 'jazzy',
        }

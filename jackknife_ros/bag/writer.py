"""rosbag2-compatible MCAP writer.

The file is what ``ros2 bag record -s mcap`` (Jazzy) writes: profile ``ros2``; one schema per type
(encoding ``ros2msg``, the ``.msg`` text with its dependencies as rosbag2 concatenates them); one
channel per topic (message encoding ``cdr``, metadata ``offered_qos_profiles`` and
``topic_type_hash``); chunked messages with message indexes; at close a ``rosbag2`` metadata record
(``serialized_metadata``: the bag metadata YAML), then the summary (schemas, channels, statistics,
chunk and metadata indexes, summary offsets) and the footer. Deliberate differences from rosbag2's
defaults: chunks are zstd-compressed and carry a CRC (rosbag2: none and none), so that a reader can
tell a damaged chunk from a good one; the header's library string names this module.

Each message's sequence field is a per-topic counter from 1, so a gap shows a lost message.

Crash behaviour: schemas and channels are written outside chunks as soon as a topic is added, and
each chunk is written with its message indexes as soon as it is full (``chunk_size`` bytes) or
``flush_interval_s`` old, straight to the OS (no user-space buffer). So:

* ``close()`` (also on SIGINT/SIGTERM through :meth:`BagWriter.close_on_signals`): a complete file.
* ``kill -9`` or a crash: the file has no summary; :class:`~jackknife_ros.bag.reader.BagReader`
  recovers every chunk written so far, losing at most the open chunk (≤ ``chunk_size`` bytes of
  messages, ≤ ``flush_interval_s`` of wall time). A kill in the middle of writing a chunk leaves a
  cut record at the end, which the reader reports and skips.
* Power loss: only data the OS had flushed survives; ``close()`` fsyncs, chunks are not fsynced.
"""
from __future__ import annotations

import os
import signal
import struct
import sys
import threading
import time
import zlib
from array import array
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any, Callable, Iterable, Iterator

from jackknife_ros import __version__
from jackknife_ros.bag import mcap_format as fmt
from jackknife_ros.bag.definitions import full_text, split_type_name
from jackknife_ros.bag.definitions import type_hash as lookup_hash
from jackknife_ros.bag.errors import BagError, BagWriteError
from jackknife_ros.bag.qos import OfferedQos, as_profiles, qos_yaml
from jackknife_ros.bag.rosbag2_yaml import bag_metadata, dump

PROFILE = 'ros2'
LIBRARY = f'jackknife_ros.bag {__version__}'
MESSAGE_ENCODING = 'cdr'
_U64_MAX = 2**64 - 1
_LITTLE = sys.byteorder == 'little'


@dataclass
class _Topic:
    name: str
    msg_type: str
    channel_id: int
    profiles: list[OfferedQos]
    type_hash: str
    count: int = 0


@dataclass
class _Chunk:
    """The chunk being filled: its records and per-channel (log time, offset) message index."""

    records: bytearray = field(default_factory=bytearray)
    index: dict[int, array] = field(default_factory=dict)
    start: int = _U64_MAX
    end: int = 0
    count: int = 0
    opened_at: float = 0.0
    unordered: bool = False


def _check_time(name: str, value: Any) -> int:
    if type(value) is not int:
        if isinstance(value, bool) or not hasattr(value, '__index__'):
            raise BagWriteError(f'{name} must be an integer number of ns, got {value!r}')
        value = value.__index__()
    if not 0 <= value <= _U64_MAX:
        raise BagWriteError(f'{name} = {value} ns is outside 0..2**64-1')
    return value


class BagWriter:
    """Write ROS 2 messages (already CDR-serialized) to a rosbag2-compatible ``.mcap`` file.

    Args:
        path: the ``.mcap`` file to create. An existing file is an error unless ``overwrite``.
        chunk_size: uncompressed bytes of messages per chunk; a chunk is written when it is full.
            Small chunks bound what a crash loses; 256 KiB costs nothing measurable in size.
        compression: ``'zstd'``, ``'lz4'`` or ``None``.
        flush_interval_s: a chunk is also written once it is this old (wall time, checked on each
            write; call :meth:`flush` from a timer if messages may stop coming). ``None``: never.
        metadata_yaml: also write rosbag2's ``metadata.yaml`` next to the file at close, making
            the directory a rosbag2 bag directory. Use only with one ``.mcap`` per directory.
        ros_distro: stored in the bag metadata (default ``$ROS_DISTRO`` or ``jazzy``).

    Thread-safe: ``write`` may be called from several threads. ``close`` is idempotent.
    """

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int = 256 * 1024,
                 compression: str | None = 'zstd', flush_interval_s: float | None = 1.0,
                 overwrite: bool = False, metadata_yaml: bool = False,
                 ros_distro: str | None = None) -> None:
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
            raise BagWriteError(f'chunk_size must be a positive integer of bytes, got {chunk_size!r}')
        if compression not in (None, 'zstd', 'lz4'):
            raise BagWriteError(f"compression must be 'zstd', 'lz4' or None, got {compression!r}")
        if flush_interval_s is not None and not (flush_interval_s > 0):
            raise BagWriteError(f'flush_interval_s must be > 0 s or None, got {flush_interval_s!r}')
        self.path = Path(path)
        self.chunk_size = chunk_size
        self.compression = compression or ''
        self.flush_interval_s = flush_interval_s
        self.metadata_yaml = metadata_yaml
        self.ros_distro = ros_distro or os.environ.get('ROS_DISTRO') or 'jazzy'
        self._compress = self._compressor(self.compression)

        flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
        try:
            self._fd: int | None = os.open(self.path, flags | getattr(os, 'O_CLOEXEC', 0), 0o644)
        except OSError as exc:
            raise BagWriteError(f'{self.path}: cannot create: {exc.strerror or exc}') from None
        self._pos = 0
        self._lock = threading.Lock()
        self._owner: int | None = None
        self._closed = False
        self._closed_by_signal = False
        #: Messages passed to write() after a signal closed the bag (not recorded).
        self.dropped_after_close = 0
        self._schemas: dict[str, int] = {}
        self._schema_records: list[bytes] = []
        self._channel_records: list[bytes] = []
        self._topics: dict[str, _Topic] = {}
        self._chunk = _Chunk()
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._message_count = 0
        self._start = _U64_MAX
        self._end = 0
        try:
            self._out(fmt.MAGIC + fmt.header_record(PROFILE, LIBRARY))
        except BagError:
            self._abandon()
            raise

    # ------------------------------------------------------------------------------ public --

    def add_topic(self, name: str, msg_type: str, qos: Any, *, type_hash: str | None = None,
                  definition: tuple[str, str] | None = None) -> None:
        """Declare a topic before writing to it.

        Args:
            name: topic name, e.g. ``'/imu/data'``.
            msg_type: ``'sensor_msgs/msg/Imu'``.
            qos: the offered QoS: an :class:`OfferedQos`, an rclpy ``QoSProfile`` (e.g. from
                ``node.get_publishers_info_by_topic(name)[i].qos_profile``), or a list of them
                (one per publisher). An empty list records "unknown".
            type_hash: ``RIHS01_…``; default: looked up in the type's rosidl ``.json``. A recorder
                should pass ``str(endpoint.topic_type_hash)`` of the publisher it records.
            definition: ``(encoding, text)`` schema for a type whose ``.msg`` is not installed;
                default: built from the installed definitions as rosbag2 does.

        Adding a topic again with the same type does nothing; with another type is an error.
        """
        if not isinstance(name, str) or not name:
            raise BagWriteError(f'topic name must be a non-empty string, got {name!r}')
        split_type_name(msg_type)
        profiles = as_profiles(qos)
        hash_text = lookup_hash(msg_type) if type_hash is None else str(type_hash)
        if definition is None:
            encoding, text = full_text(msg_type)
        else:
            encoding, text = definition
        with self._locked():
            self._check_open()
            known = self._topics.get(name)
            if known is not None:
                if known.msg_type != msg_type:
                    raise BagWriteError(f'topic {name} already added with type {known.msg_type}, '
                                        f'not {msg_type}')
                return
            schema_id = self._schemas.get(msg_type)
            records = b''
            if schema_id is None:
                schema_id = len(self._schemas) + 1
                rec = fmt.schema_record(schema_id, msg_type, encoding, text.encode('utf-8'))
                records += rec
                self._schema_records.append(rec)
            channel_id = len(self._topics) + 1
            if channel_id > 0xFFFF:
                raise BagWriteError('an MCAP file holds at most 65535 topics')
            chan = fmt.channel_record(channel_id, schema_id, name, MESSAGE_ENCODING,
                                      {'offered_qos_profiles': qos_yaml(profiles),
                                       'topic_type_hash': hash_text})
            self._out(records + chan)
            self._schemas[msg_type] = schema_id
            self._channel_records.append(chan)
            self._topics[name] = _Topic(name, msg_type, channel_id, profiles, hash_text)

    def write(self, topic: str, serialized_cdr: bytes | bytearray | memoryview,
              log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one message.

        Args:
            topic: a topic added with :meth:`add_topic`.
            serialized_cdr: the message as CDR bytes (``rclpy`` ``raw=True`` subscription data or
                ``rclpy.serialization.serialize_message``).
            log_time_ns: receive time, ns since the epoch of the clock in use (rosbag2:
                ``recv_timestamp``); readers order messages by it.
            publish_time_ns: send time, ns; default ``log_time_ns``.
        """
        if self._closed_by_signal:
            self.dropped_after_close += 1
            return
        log = _check_time('log_time_ns', log_time_ns)
        pub = log if publish_time_ns is None else _check_time('publish_time_ns', publish_time_ns)
        if not isinstance(serialized_cdr, (bytes, bytearray)):
            if not isinstance(serialized_cdr, memoryview):
                raise BagWriteError(
                    f'serialized_cdr must be bytes, got {type(serialized_cdr).__name__}')
            serialized_cdr = serialized_cdr.tobytes()
        lock = self._lock
        lock.acquire()
        try:
            self._owner = threading.get_ident()
            self._check_open()
            t = self._topics.get(topic)
            if t is None:
                raise BagWriteError(f'topic {topic!r} was not added (add_topic first); known: '
                                    f'{sorted(self._topics)}')
            t.count += 1
            c = self._chunk
            if c.count == 0:
                c.opened_at = time.monotonic()
            offset = len(c.records)
            c.records += fmt.MESSAGE_PREFIX.pack(fmt.OP_MESSAGE, 22 + len(serialized_cdr),
                                                 t.channel_id, t.count & 0xFFFFFFFF, log, pub)
            c.records += serialized_cdr
            idx = c.index.get(t.channel_id)
            if idx is None:
                idx = c.index[t.channel_id] = array('Q')
            elif idx[-2] > log:
                c.unordered = True
            idx.append(log)
            idx.append(offset)
            c.count += 1
            c.start = min(c.start, log)
            c.end = max(c.end, log)
            self._message_count += 1
            self._start = min(self._start, log)
            self._end = max(self._end, log)
            if len(c.records) >= self.chunk_size or (
                    self.flush_interval_s is not None
                    and time.monotonic() - c.opened_at >= self.flush_interval_s):
                self._write_chunk()
        finally:
            self._owner = None
            lock.release()

    def flush(self) -> None:
        """Write the open chunk now (if it holds messages), so that a crash cannot lose it."""
        with self._locked():
            self._check_open()
            self._write_chunk()

    def close(self) -> None:
        """Finish the file (last chunk, metadata, summary, footer), fsync and close. Idempotent."""
        if self._owner == threading.get_ident():
            raise BagWriteError('close() called from inside write() on the same thread')
        with self._locked():
            self._close_locked()

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return self._message_count

    @property
    def topics(self) -> dict[str, str]:
        """Topic name → message type, for the topics added so far."""
        return {n: t.msg_type for n, t in self._topics.items()}

    def close_on_signals(self, signals: Iterable[int] = (signal.SIGINT, signal.SIGTERM)) -> None:
        """Close the bag when one of ``signals`` arrives, then let the signal take its course.

        Installs a handler (main thread only, as Python requires) that finishes the file and then
        calls the handler that was installed before (e.g. rclpy's, or Python's SIGINT →
        ``KeyboardInterrupt``), or, if that was the default action, re-raises the signal with the
        default action so the process ends with the usual status. A signal that interrupts
        :meth:`write` on the main thread is handled right after that write completes, so no
        message is half-written. Call it after ``rclpy.init()`` so that rclpy's handler is chained.
        """
        for signum in signals:
            previous = signal.getsignal(signum)
            signal.signal(signum, self._make_handler(previous))

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------------------- internals --

    @contextmanager
    def _locked(self) -> Iterator[None]:
        with self._lock:
            self._owner = threading.get_ident()
            try:
                yield
            finally:
                self._owner = None

    def _check_open(self) -> None:
        if self._closed:
            raise BagWriteError(f'{self.path}: writer is closed')

    @staticmethod
    def _compressor(name: str) -> Callable[[bytes], bytes]:
        if name == 'zstd':
            import zstandard
            return zstandard.ZstdCompressor(level=3).compress
        if name == 'lz4':
            import lz4.frame
            return lz4.frame.compress
        return bytes

    def _out(self, data: bytes) -> None:
        if self._fd is None:
            raise BagWriteError(f'{self.path}: file is closed')
        view = memoryview(data)
        try:
            while view:
                n = os.write(self._fd, view)
                view = view[n:]
                self._pos += n
        except OSError as exc:
            raise BagWriteError(f'{self.path}: write failed: {exc.strerror or exc}') from None

    def _write_chunk(self) -> None:
        c = self._chunk
        if c.count == 0:
            return
        records = bytes(c.records)
        compressed = self._compress(records)
        chunk = fmt.chunk_record(c.start, c.end, records, self.compression, compressed)
        chunk_offset = self._pos
        index_start = chunk_offset + len(chunk)
        offsets: dict[int, int] = {}
        parts = [chunk]
        pos = index_start
        for channel_id, entries in c.index.items():
            if c.unordered:
                pairs = sorted(zip(entries[0::2], entries[1::2]))
                entries = array('Q', [v for pair in pairs for v in pair])
            if not _LITTLE:
                entries = array('Q', entries)
                entries.byteswap()
            rec = fmt.message_index_record(channel_id, entries.tobytes())
            offsets[channel_id] = pos
            pos += len(rec)
            parts.append(rec)
        self._out(b''.join(parts))
        self._chunk_indexes.append(fmt.chunk_index_record(
            c.start, c.end, chunk_offset, len(chunk), offsets, pos - index_start,
            self.compression, len(compressed), len(records)))
        self._chunk = _Chunk()

    def _close_locked(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._write_chunk()
            meta = self._bag_metadata()
            rec = fmt.metadata_record('rosbag2', {'serialized_metadata': dump(meta)})
            self._metadata_indexes.append(fmt.metadata_index_record(self._pos, len(rec), 'rosbag2'))
            self._out(rec)
            self._out(fmt.data_end_record(0))
            self._out(self._summary())
            os.fsync(self._fd)  # type: ignore[arg-type]
            if self.metadata_yaml:
                self._write_metadata_yaml(meta)
        except OSError as exc:
            raise BagWriteError(f'{self.path}: cannot finish: {exc.strerror or exc}') from None
        finally:
            self._abandon()

    def _abandon(self) -> None:
        self._closed = True
        if self._fd is not None:
            fd, self._fd = self._fd, None
            try:
                os.close(fd)
            except OSError:
                pass

    def _summary(self) -> bytes:
        summary_start = self._pos
        groups: list[tuple[int, bytes]] = [
            (fmt.OP_SCHEMA, b''.join(self._schema_records)),
            (fmt.OP_CHANNEL, b''.join(self._channel_records)),
            (fmt.OP_STATISTICS, fmt.statistics_record(
                self._message_count, len(self._schema_records), len(self._channel_records),
                len(self._metadata_indexes), len(self._chunk_indexes),
                self._start if self._message_count else 0, self._end,
                {t.channel_id: t.count for t in self._topics.values() if t.count})),
            (fmt.OP_CHUNK_INDEX, b''.join(self._chunk_indexes)),
            (fmt.OP_METADATA_INDEX, b''.join(self._metadata_indexes)),
        ]
        body = bytearray()
        offsets = bytearray()
        for opcode, data in groups:
            if data:
                offsets += fmt.summary_offset_record(opcode, summary_start + len(body), len(data))
                body += data
        offset_start = summary_start + len(body)
        body += offsets
        footer_prefix = struct.pack('<BQQQ', fmt.OP_FOOTER, 20, summary_start, offset_start)
        crc = zlib.crc32(footer_prefix, zlib.crc32(body))
        return bytes(body) + fmt.footer_record(summary_start, offset_start, crc) + fmt.MAGIC

    def _bag_metadata(self) -> dict[str, Any]:
        return bag_metadata(
            file_name=self.path.name,
            start_ns=self._start if self._message_count else 0,
            end_ns=self._end if self._message_count else 0,
            message_count=self._message_count,
            topics=[{'name': t.name, 'type': t.msg_type, 'serialization_format': MESSAGE_ENCODING,
                     'offered_qos_profiles': [p.as_dict() for p in t.profiles],
                     'type_description_hash': t.type_hash, 'message_count': t.count}
                    for t in self._topics.values()],
            ros_distro=self.ros_distro)

    def _write_metadata_yaml(self, meta: dict[str, Any]) -> None:
        target = self.path.parent / 'metadata.yaml'
        tmp = target.with_name('.metadata.yaml.tmp')
        tmp.write_text(dump({'rosbag2_bagfile_information': meta}) + '\n', encoding='utf-8')
        os.replace(tmp, target)

    def _make_handler(self, previous: Any) -> Callable[[int, FrameType | None], None]:
        def handler(sig: int, frame: FrameType | None) -> None:
            # Restore first: a second signal gets the previous behaviour (e.g. a second Ctrl-C).
            signal.signal(sig, previous if previous is not None else signal.SIG_DFL)
            self._closed_by_signal = True
            if self._lock.acquire(blocking=False):
                try:
                    self._owner = threading.get_ident()
                    self._close_locked()
                except BagError as exc:
                    print(f'jackknife_ros.bag: {exc}', file=sys.stderr)
                finally:
                    self._owner = None
                    self._lock.release()
                _chain(sig, frame, previous)
                return
            # The lock is held, possibly by this (main) thread interrupted inside write(): close
            # from a helper thread once that write is done, then re-deliver the signal.
            def close_then_resignal() -> None:
                try:
                    self.close()
                except BagError as exc:
                    print(f'jackknife_ros.bag: {exc}', file=sys.stderr)
                finally:
                    if previous != signal.SIG_IGN:
                        os.kill(os.getpid(), sig)
            threading.Thread(target=close_then_resignal, name='bag-close-on-signal',
                             daemon=False).start()
        return handler


def _chain(signum: int, frame: FrameType | None, previous: Any) -> None:
    """Hand the signal on to what was installed before our handler (already re-installed)."""
    if callable(previous):
        previous(signum, frame)
    elif previous != signal.SIG_IGN:
        # SIG_DFL, or a handler installed outside Python (None): default action, e.g. terminate.
        os.kill(os.getpid(), signum)

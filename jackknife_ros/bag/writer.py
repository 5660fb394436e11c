"""rosbag2-compatible MCAP writer on top of ``mcap.writer.Writer``.

The file is what ``ros2 bag record -s mcap`` (Jazzy) writes: profile ``ros2``; one schema per type
(encoding ``ros2msg``, the ``.msg`` text with its dependencies as rosbag2 concatenates them); one
channel per topic (message encoding ``cdr``, metadata ``offered_qos_profiles`` and
``topic_type_hash``); chunks with message indexes; at close a ``rosbag2`` metadata record
(``serialized_metadata``: the bag metadata YAML), then the summary and the footer. The ``mcap``
library writes the records, indexes, statistics and summary; this module adds what rosbag2 adds and
decides where chunks end. Deliberate differences from rosbag2's defaults: chunks are
zstd-compressed and carry a CRC (rosbag2: none and none), so that a reader can tell a damaged chunk
from a good one, and they are short, so that damage costs little.

Each message's sequence field is a per-topic counter from 1, so a gap shows a lost message.

Chunk boundaries, the two guarantees of this writer:

* **Damage**: a chunk never spans more than ``chunk_duration_s`` of log time (and never holds more
  than ``chunk_size`` bytes), so one damaged byte costs at most that much of the recording.
* **Crash**: a chunk is also written once it is ``flush_interval_s`` old (wall time, checked on each
  write; call :meth:`BagWriter.flush` from a timer if messages may stop coming), straight to the OS
  (no user-space buffer). ``kill -9`` leaves a file without summary from which
  :class:`~jackknife_ros.bag.reader.BagReader` recovers every chunk written, losing at most the open
  chunk; a kill inside a chunk write leaves a cut record whose complete messages are kept.
  ``close()`` (also on SIGINT/SIGTERM through :meth:`BagWriter.close_on_signals`) leaves a
  complete file and fsyncs it; chunks are not fsynced, so power loss keeps what the OS had flushed.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any, Callable, Iterable, Iterator

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from jackknife_ros import __version__
from jackknife_ros.bag.definitions import ENCODING_MSG, full_text, split_type_name
from jackknife_ros.bag.definitions import type_hash as lookup_hash
from jackknife_ros.bag.errors import BagError, BagWriteError
from jackknife_ros.bag.qos import OfferedQos, as_profiles, qos_yaml
from jackknife_ros.bag.rosbag2_yaml import bag_metadata, dump

PROFILE = 'ros2'
LIBRARY = f'jackknife_ros.bag {__version__} ({LIBRARY_IDENTIFIER})'
MESSAGE_ENCODING = 'cdr'
_U64_MAX = 2**64 - 1
_NS = 1_000_000_000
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


class _FdStream:
    """The byte sink handed to ``mcap.writer.Writer``: every write goes straight to the OS, so
    what the library has written survives a crash of this process."""

    def __init__(self, fd: int) -> None:
        self.fd, self.pos = fd, 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self.fd, view)
            view = view[n:]
            self.pos += n
        return len(data)

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        """Nothing is buffered here (``mcap`` calls it after each explicit flush)."""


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
        chunk_size: uncompressed bytes of messages per chunk at most.
        chunk_duration_s: log-time span of a chunk at most, s: what one damaged byte can cost.
        compression: ``'zstd'``, ``'lz4'`` or ``None``.
        flush_interval_s: a chunk is also written once it is this old (wall time), bounding what a
            crash loses; ``None``: never.
        metadata_yaml: also write rosbag2's ``metadata.yaml`` next to the file at close, making
            the directory a rosbag2 bag directory. Use only with one ``.mcap`` per directory.
        ros_distro: stored in the bag metadata (default ``$ROS_DISTRO`` or ``jazzy``).

    Thread-safe: ``write`` may be called from several threads. ``close`` is idempotent.
    """

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int = 256 * 1024,
                 chunk_duration_s: float = 0.25, compression: str | None = 'zstd',
                 flush_interval_s: float | None = 1.0, overwrite: bool = False,
                 metadata_yaml: bool = False, ros_distro: str | None = None) -> None:
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
            raise BagWriteError(f'chunk_size must be a positive integer of bytes, got {chunk_size!r}')
        if not (isinstance(chunk_duration_s, (int, float)) and chunk_duration_s > 0):
            raise BagWriteError(f'chunk_duration_s must be > 0 s, got {chunk_duration_s!r}')
        if compression not in _COMPRESSION:
            raise BagWriteError(f"compression must be 'zstd', 'lz4' or None, got {compression!r}")
        if flush_interval_s is not None and not (flush_interval_s > 0):
            raise BagWriteError(f'flush_interval_s must be > 0 s or None, got {flush_interval_s!r}')
        self.path = Path(path)
        self.flush_interval_s = flush_interval_s
        self.metadata_yaml = metadata_yaml
        self.ros_distro = ros_distro or os.environ.get('ROS_DISTRO') or 'jazzy'
        self._chunk_span_ns = int(chunk_duration_s * _NS)
        flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
        try:
            fd = os.open(self.path, flags | getattr(os, 'O_CLOEXEC', 0), 0o644)
        except OSError as exc:
            raise BagWriteError(f'{self.path}: cannot create: {exc.strerror or exc}') from None
        self._stream: _FdStream | None = _FdStream(fd)
        self._mcap = Writer(self._stream, chunk_size=chunk_size,
                            compression=_COMPRESSION[compression])
        self._lock = threading.Lock()
        self._owner: int | None = None
        self._closed = False
        self._closed_by_signal = False
        #: Messages passed to write() after a signal closed the bag (not recorded).
        self.dropped_after_close = 0
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._message_count = 0
        self._start = _U64_MAX
        self._end = 0
        # The open chunk: first/last log time and wall time of its first message (None: empty).
        self._chunk: tuple[int, int, float] | None = None
        try:
            self._library_call(self._mcap.start, PROFILE, LIBRARY)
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
        encoding, text = full_text(msg_type) if definition is None else definition
        with self._locked():
            self._check_open()
            known = self._topics.get(name)
            if known is not None:
                if known.msg_type != msg_type:
                    raise BagWriteError(f'topic {name} already added with type {known.msg_type}, '
                                        f'not {msg_type}')
                return
            if len(self._topics) >= 0xFFFF:
                raise BagWriteError('an MCAP file holds at most 65535 topics')
            schema_id = self._schemas.get(msg_type)
            if schema_id is None:
                schema_id = self._library_call(self._mcap.register_schema, msg_type,
                                               encoding or ENCODING_MSG, text.encode('utf-8'))
                self._schemas[msg_type] = schema_id
            channel_id = self._library_call(
                self._mcap.register_channel, name, MESSAGE_ENCODING, schema_id,
                {'offered_qos_profiles': qos_yaml(profiles), 'topic_type_hash': hash_text})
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
        if isinstance(serialized_cdr, memoryview):
            serialized_cdr = serialized_cdr.tobytes()
        elif not isinstance(serialized_cdr, (bytes, bytearray)):
            raise BagWriteError(f'serialized_cdr must be bytes, got {type(serialized_cdr).__name__}')
        with self._locked():
            self._check_open()
            t = self._topics.get(topic)
            if t is None:
                raise BagWriteError(f'topic {topic!r} was not added (add_topic first); known: '
                                    f'{sorted(self._topics)}')
            now = time.monotonic()
            if self._chunk is not None:
                first, last, opened = self._chunk
                if (max(last, log) - min(first, log) > self._chunk_span_ns
                        or (self.flush_interval_s is not None
                            and now - opened >= self.flush_interval_s)):
                    self._write_chunk()
            t.count += 1
            before = self._stream.pos  # type: ignore[union-attr]
            self._library_call(self._mcap.add_message, t.channel_id, log, bytes(serialized_cdr),
                               pub, t.count & 0xFFFFFFFF)
            if self._stream.pos != before:  # type: ignore[union-attr]
                self._chunk = None      # the library wrote the chunk: it reached chunk_size
            elif self._chunk is None:
                self._chunk = (log, log, now)
            else:
                first, last, opened = self._chunk
                self._chunk = (min(first, log), max(last, log), opened)
            self._message_count += 1
            self._start = min(self._start, log)
            self._end = max(self._end, log)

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

    def _library_call(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Call into ``mcap.writer.Writer``, whose only failure here is the file write."""
        try:
            return fn(*args)
        except OSError as exc:
            raise BagWriteError(f'{self.path}: write failed: {exc.strerror or exc}') from None

    def _write_chunk(self) -> None:
        if self._chunk is not None:
            self._library_call(self._mcap.flush)
            self._chunk = None

    def _close_locked(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._write_chunk()
            meta = self._bag_metadata()
            self._library_call(self._mcap.add_metadata, 'rosbag2',
                               {'serialized_metadata': dump(meta)})
            self._library_call(self._mcap.finish)
            os.fsync(self._stream.fd)  # type: ignore[union-attr]
            if self.metadata_yaml:
                self._write_metadata_yaml(meta)
        except OSError as exc:
            raise BagWriteError(f'{self.path}: cannot finish: {exc.strerror or exc}') from None
        finally:
            self._abandon()

    def _abandon(self) -> None:
        self._closed = True
        if self._stream is not None:
            fd, self._stream = self._stream.fd, None
            try:
                os.close(fd)
            except OSError:
                pass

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

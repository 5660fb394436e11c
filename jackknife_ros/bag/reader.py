"""MCAP bag reader for rosbag2 files, on top of ``mcap.reader``, tolerant of damaged files.

A file with an intact (CRC-checked) footer and summary is read through the library's summary;
each chunk is checked as it is read, and a damaged one is skipped and reported in
:attr:`BagReader.recovery`. :meth:`BagReader.verify` checks every chunk and the data-section CRC. A
file without a usable summary is scanned by :mod:`jackknife_ros.bag.salvage`. Messages come in
log-time order (ties in file order).
"""
from __future__ import annotations

import heapq
import mmap
import os
import struct
import warnings
import zlib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Iterable, Iterator, NamedTuple

from mcap.reader import SeekingReader
from mcap.records import Message
from mcap.summary import Summary
from mcap.writer import MCAP0_MAGIC

from jackknife_ros.bag import salvage
from jackknife_ros.bag.errors import BagError, BagUnreadableError
from jackknife_ros.bag.salvage import Damaged, RecoveryReport, Segment

_MAGIC = len(MCAP0_MAGIC)
_FOOTER = struct.Struct('<BQQQI')      # opcode, length, summary start, summary offsets, CRC
_DATA_END = struct.Struct('<BQI')      # opcode, length, data section CRC


class BagMessage(NamedTuple):
    """One recorded message: CDR bytes and the receive (log) time in ns."""

    topic: str
    msg_type: str
    data: bytes
    log_time_ns: int


@dataclass(frozen=True)
class TopicInfo:
    """What the bag says about one topic."""

    name: str
    msg_type: str
    message_count: int
    serialization_format: str   # 'cdr'
    offered_qos_profiles: str   # rosbag2 YAML text from the channel metadata ('' if absent)
    type_hash: str              # 'RIHS01_…' ('' if absent)
    schema_encoding: str        # 'ros2msg' / 'ros2idl'
    schema_text: str


class BagReader:
    """Read a rosbag2 MCAP file (or a rosbag2 directory holding one ``.mcap``).

    Attributes:
        path: the ``.mcap`` file read.
        profile, library: from the MCAP header.
        topics: topic name → :class:`TopicInfo`.
        message_count: messages in the file (readable ones, for a recovered file).
        start_time_ns, end_time_ns: first and last log time, ns (``None`` when empty).
        recovery: :class:`~jackknife_ros.bag.RecoveryReport`.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = bag_file(Path(path))
        try:
            self._file = open(self.path, 'rb')  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise BagUnreadableError(f'{self.path}: cannot open: {exc.strerror or exc}') from None
        self._buf: Any = None
        try:
            size = os.fstat(self._file.fileno()).st_size
            if size < _MAGIC:
                raise BagUnreadableError(f'{self.path}: {size} bytes, not an MCAP file'
                                         f'{" (empty)" if size == 0 else ""}')
            self._buf = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
            if self._buf[:_MAGIC] != MCAP0_MAGIC:
                raise BagUnreadableError(f'{self.path}: does not start with the MCAP magic')
            self._open(size)
        except BaseException:
            self.close()
            raise

    def messages(self, topics: str | Iterable[str] | None = None,
                 start_ns: int | None = None) -> Iterator[BagMessage]:
        """Messages in log-time order.

        :param topics: a topic name or names to read (default all); an unknown name is an error.
        :param start_ns: first log time to include, ns (inclusive).
        """
        if self._buf is None:
            raise BagError(f'{self.path}: reader is closed')
        want: frozenset[int] | None = None
        if topics is not None:
            names = {topics} if isinstance(topics, str) else set(topics)
            unknown = names - set(self.topics)
            if unknown:
                raise BagError(f'{self.path}: no topic {sorted(unknown)}; the bag has '
                               f'{sorted(self.topics)}')
            want = frozenset(c.id for c in self._channels.values() if c.topic in names)
        t0 = 0 if start_ns is None else int(start_ns)
        selected = [s for s in self._segments if s.end_ns >= t0
                    and (want is None or s.channels is None or not s.channels.isdisjoint(want))]
        return self._merge(selected, want, t0)

    def verify(self) -> RecoveryReport:
        """Check every chunk not checked yet (damaged ones are skipped from then on) and, for a
        file with a summary, the data-section CRC; returns :attr:`recovery`."""
        rep = self.recovery
        for seg in self._segments:
            if not seg.verified and seg.offset not in self._bad:
                self._records(seg)
        if rep.summary_found and not rep.verified:
            at = self._summary_start - _DATA_END.size
            op, length, crc = _DATA_END.unpack_from(self._buf, at) if at > _MAGIC else (0, 0, 0)
            if (op, length) != (0x0F, 4) or (crc and _crc32(self._buf, 0, at) != crc):
                rep.complete = False
                rep.problems.append('data section CRC mismatch' + (
                    '' if self._bad else ': damage outside the chunks'))
            elif not crc:
                rep.unchecked.append('the file has no data-section CRC: bytes outside the chunks '
                                     'were not checked')
        rep.verified = True
        return rep

    def decode(self, message: BagMessage) -> Any:
        """Decode a message's CDR bytes with the schema stored in this bag (attribute access)."""
        from jackknife_ros.bag.decode import decode
        info = self.topics.get(message.topic)
        if info is None:
            raise BagError(f'{self.path}: no topic {message.topic!r}')
        return decode(info.msg_type, message.data, schema_text=info.schema_text,
                      schema_encoding=info.schema_encoding)

    def close(self) -> None:
        if self._buf is not None:
            self._buf.close()
            self._buf = None
        self._file.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------------------- opening --

    def _open(self, size: int) -> None:
        self.profile = self.library = ''
        rep = self.recovery = RecoveryReport()
        self._bad: set[int] = set()
        self._times: tuple[int, int] | None = None
        lib = SeekingReader(self._file)
        try:
            header = lib.get_header()
            self.profile, self.library = header.profile, header.library
        except Exception as exc:  # noqa: BLE001 - any parse failure of damaged bytes
            rep.problems.append(f'header unreadable ({type(exc).__name__}: {exc})')
        self._summary_start, summary = self._read_summary(lib, size)
        if summary is not None:
            rep.summary_found = True
            self._schemas, self._channels = dict(summary.schemas), dict(summary.channels)
            self._segments = [Segment('chunk', c.chunk_start_offset,
                                      c.chunk_start_offset + c.chunk_length, c.message_start_time,
                                      c.message_end_time, frozenset(c.message_index_offsets) or None,
                                      _indexed_count(c.message_index_offsets, c.message_index_length))
                              for c in summary.chunk_indexes]
            stats = summary.statistics
            self._counts = dict(stats.channel_message_counts)
            rep.chunks_read, rep.messages_recovered = len(self._segments), stats.message_count
            if stats.message_count:
                self._times = (stats.message_start_time, stats.message_end_time)
                if not self._segments:          # an unchunked file
                    self._segments = salvage.scan(self._buf, _MAGIC, self._summary_start,
                                                  rep).segments
        else:
            found = salvage.scan(self._buf, _MAGIC, size, rep)
            self._segments, self._counts = found.segments, found.counts
            self._schemas, self._channels = found.schemas, found.channels
            self._orphans_from_summary(size)
            if not self._channels and not self._segments:
                raise BagUnreadableError(f'{self.path}: nothing recoverable: {rep}')
            rep.messages_recovered = sum(n for c, n in self._counts.items() if c in self._channels)
        self._make_topics()

    def _read_summary(self, lib: SeekingReader, size: int) -> tuple[int, Summary | None]:
        """``(summary start or 0, the summary)`` through the library once the footer and the
        summary CRC check out; else the summary is None and the report says what is wrong."""
        buf, at = self._buf, size - _MAGIC - _FOOTER.size
        start, problem = 0, None
        if at < _MAGIC or buf[size - _MAGIC:] != MCAP0_MAGIC:
            problem = 'no footer at the end of the file (not closed, cut short, or bytes appended)'
        else:
            op, length, start, _, crc = _FOOTER.unpack_from(buf, at)
            if (op, length) != (0x02, 20) or not _MAGIC < start <= at:
                start, problem = 0, 'no footer record before the end magic, or no summary'
            elif crc and _crc32(buf, start, at + _FOOTER.size - 4) != crc:
                problem = 'summary CRC mismatch (summary damaged)'
        try:
            summary = None if problem else lib.get_summary()
            if problem is None and (summary is None or summary.statistics is None):
                raise ValueError('no statistics record')
        except Exception as exc:  # noqa: BLE001 - any parse failure of damaged bytes
            problem = f'summary unreadable ({type(exc).__name__}: {exc})'
        for c in summary.chunk_indexes if problem is None else ():
            if not _MAGIC < c.chunk_start_offset <= c.chunk_start_offset + c.chunk_length <= start:
                problem = f'chunk index points outside the data section ({c.chunk_start_offset})'
        if problem is None:
            return start, summary
        self.recovery.complete = False
        self.recovery.problems.insert(0, problem)
        return start, None

    def _orphans_from_summary(self, size: int) -> None:
        """Messages whose channel record was in a damaged chunk: take the channel (and schema)
        from the summary even though its CRC failed, and say so; left out if it is not there."""
        rep = self.recovery
        orphans = set(self._counts) - set(self._channels)
        if orphans and self._summary_start:
            found = salvage.scan(self._buf, self._summary_start, size - _MAGIC - _FOOTER.size,
                                 RecoveryReport())
            for cid in sorted(orphans & set(found.channels)):
                channel = self._channels[cid] = found.channels[cid]
                if channel.schema_id in found.schemas:
                    self._schemas.setdefault(channel.schema_id, found.schemas[channel.schema_id])
                rep.problems.append(f'channel {cid} ({channel.topic}) taken from the damaged '
                                    f'summary: its own record was in a damaged chunk')
        if orphans - set(self._channels):
            rep.problems.append(f'messages on channels {sorted(orphans - set(self._channels))}, '
                                f'whose channel records are lost, left out')

    def _make_topics(self) -> None:
        self.topics: dict[str, TopicInfo] = {}
        for cid, c in sorted(self._channels.items()):
            count = self._counts.get(cid, 0)
            if c.topic in self.topics:        # two channels of one topic: one entry
                prev = self.topics[c.topic]
                self.topics[c.topic] = replace(prev, message_count=prev.message_count + count)
                continue
            schema = self._schemas.get(c.schema_id)
            if schema is None:
                self.recovery.problems.append(f'topic {c.topic}: schema {c.schema_id} missing')
            self.topics[c.topic] = TopicInfo(
                name=c.topic, msg_type=schema.name if schema else '', message_count=count,
                serialization_format=c.message_encoding,
                offered_qos_profiles=c.metadata.get('offered_qos_profiles', ''),
                type_hash=c.metadata.get('topic_type_hash', ''),
                schema_encoding=schema.encoding if schema else '',
                schema_text=schema.data.decode('utf-8', 'replace') if schema else '')
        self._topic_of = {cid: (c.topic, self.topics[c.topic].msg_type)
                          for cid, c in self._channels.items()}
        self.message_count = self.recovery.messages_recovered
        spans = [(s.start_ns, s.end_ns) for s in self._segments if s.count != 0]
        self.start_time_ns, self.end_time_ns = self._times or (
            (min(a for a, _ in spans), max(b for _, b in spans)) if spans else (None, None))

    # ----------------------------------------------------------------------------- iteration --

    def _records(self, seg: Segment) -> list[Any]:
        """The segment's records; an empty list (and the chunk marked bad) if it is damaged."""
        try:
            records = salvage.segment_records(self._buf, seg)
        except Damaged as exc:
            self._mark_bad(seg, str(exc))
            return []
        seg.verified = True
        return records

    def _merge(self, segments: list[Segment], want: frozenset[int] | None,
               t0: int) -> Iterator[BagMessage]:
        """Merge the segments' messages by log time, decompressing a segment only when the
        messages before its start have been yielded (memory holds a few chunks, not the file).
        A message waits until no later segment can hold an earlier (or equal) log time."""
        heap: list[tuple[int, int, int, Message]] = []
        for seg in sorted(segments, key=lambda s: (s.start_ns, s.offset)) + [None]:
            while heap and (seg is None or heap[0][0] < seg.start_ns):
                log, _, _, m = heapq.heappop(heap)
                yield BagMessage(*self._topic_of[m.channel_id], m.data, log)
            if seg is not None and seg.offset not in self._bad:
                for i, r in enumerate(self._records(seg)):
                    if isinstance(r, Message) and r.channel_id in self._topic_of and \
                            r.log_time >= t0 and (want is None or r.channel_id in want):
                        heapq.heappush(heap, (r.log_time, seg.offset, i, r))

    def _mark_bad(self, seg: Segment, why: str) -> None:
        """A chunk turned out damaged: skip it from now on and say so."""
        self._bad.add(seg.offset)
        rep = self.recovery
        rep.lose([(seg.start_ns, seg.end_ns)], seg.count)
        rep.chunks_skipped += 1
        rep.bytes_skipped += seg.end - seg.offset
        rep.messages_recovered -= seg.count or 0
        rep.problems.append(f'chunk at {seg.offset}: {why}; skipped '
                            f'({"unknown number of" if seg.count is None else seg.count} messages)')
        warnings.warn(f'{self.path}: damaged chunk at {seg.offset} skipped ({why})',
                      RuntimeWarning, stacklevel=4)


def bag_file(path: Path) -> Path:
    """A rosbag2 bag directory → its single ``.mcap`` file (from ``metadata.yaml`` if there is one);
    a file → itself."""
    if not path.is_dir():
        return path
    meta = path / 'metadata.yaml'
    if meta.is_file():
        from jackknife_ros.common.yamlio import YamlError, read_yaml
        try:
            doc = read_yaml(meta)
            files = [path / str(r) for r in doc['rosbag2_bagfile_information']['relative_file_paths']]
        except (YamlError, KeyError, TypeError) as exc:
            raise BagUnreadableError(f'{meta}: not rosbag2 metadata ({exc})') from None
    else:
        files = sorted(path.glob('*.mcap'))
    if len(files) != 1:
        raise BagError(f'{path}: a bag directory with {len(files)} files '
                       f'({", ".join(f.name for f in files) or "none"}); open one .mcap file')
    return files[0]


def _indexed_count(offsets: dict[int, int], length: int) -> int | None:
    """Messages in a chunk from its message indexes' total length: each is a 15-byte record
    (opcode, length, channel, array length) plus 16 bytes per message; None without indexes."""
    entries, rest = divmod(length - 15 * len(offsets), 16)
    return entries if offsets and not rest and entries >= 0 else None


def _crc32(buf: Any, start: int, end: int) -> int:
    """CRC-32 of ``buf[start:end]`` without copying it (a bag may be larger than memory)."""
    with memoryview(buf) as view, view[start:end] as part:
        return zlib.crc32(part)

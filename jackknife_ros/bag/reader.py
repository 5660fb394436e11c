"""MCAP bag reader for rosbag2 files, on top of ``mcap.reader``, tolerant of damaged files.

A file whose footer and summary are intact (CRC-checked) is read through the summary that
``mcap.reader`` parses: opening reads the summary only, and iterating decompresses just the chunks
that overlap the requested time range and topics. Each chunk is checked (decompression, CRC) as it
is read; a damaged one is skipped, and its time span and message count (from the indexes) go into
:attr:`BagReader.recovery`. :meth:`BagReader.verify` checks every chunk up front, so that a file is
called complete only when all of it reads back.

A file without a usable summary (recorder killed, copy cut short, bytes damaged or appended) is
scanned by :mod:`jackknife_ros.bag.salvage`: every intact chunk is kept, damaged bytes are skipped
up to the next intact chunk, and a chunk cut by the end of the file gives up its complete messages.
A file with nothing recoverable raises :class:`~jackknife_ros.bag.errors.BagUnreadableError`.

Messages come in log-time order (ties in file order), as
``BagMessage(topic, msg_type, data, log_time_ns)``.
"""
from __future__ import annotations

import heapq
import io
import mmap
import os
import struct
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, NamedTuple

from mcap.data_stream import ReadDataStream
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, MessageIndex, Schema
from mcap.writer import MCAP0_MAGIC

from jackknife_ros.bag import salvage
from jackknife_ros.bag.errors import BagError, BagUnreadableError
from jackknife_ros.bag.salvage import Damaged, Segment

_NO_END = 2**64
_FOOTER = struct.Struct('<BQQQI')     # opcode, length, summary start, summary offset start, crc
_FOOTER_AT = len(MCAP0_MAGIC) + _FOOTER.size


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


@dataclass
class RecoveryReport:
    """How much of the file could be read.

    ``complete``: the file had a valid summary and no damaged data was met. Through a summary,
    chunks are checked as they are read (all of them by :meth:`BagReader.verify`, then
    ``verified``); a damaged one is skipped and added here, and ``complete`` becomes false.
    ``lost_ranges``: log-time intervals ``(after_ns, before_ns)`` in which messages may be missing
    (``None``: open end, e.g. the unknown rest of a cut recording).
    """

    complete: bool = True
    summary_found: bool = False
    verified: bool = False           # every chunk was decompressed and CRC-checked
    truncated: bool = False          # the file ends inside a record
    messages_recovered: int = 0      # messages that can be read
    chunks_read: int = 0             # intact chunks (scan), or chunks in the index (summary)
    chunks_skipped: int = 0          # damaged chunks left out
    bytes_skipped: int = 0           # bytes of the file not read as intact records
    messages_lost: int | None = 0    # known lost messages (None: some loss of unknown size)
    lost_ranges: list[tuple[int | None, int | None]] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def partial(self) -> bool:
        """Data may be missing: the file is damaged, cut or was never closed."""
        return not self.complete

    @property
    def status(self) -> str:
        """``complete`` (intact and verified), ``unverified`` (intact summary, chunks not all
        checked) or ``partial`` (damaged, cut or never closed: data may be missing)."""
        if not self.complete:
            return 'partial'
        return 'complete' if self.verified else 'unverified'

    def lost_ranges_s(self, origin_ns: int | None) -> list[list[float | None]]:
        """:attr:`lost_ranges` as ``[after_s, before_s]``, seconds after ``origin_ns`` (the bag's
        first log time); ``None`` for an open end."""
        def sec(ns: int | None) -> float | None:
            return None if ns is None or origin_ns is None else (ns - origin_ns) / 1e9
        return [[sec(a), sec(b)] for a, b in self.lost_ranges]

    def as_dict(self, origin_ns: int | None = None) -> dict[str, Any]:
        """The report as a JSON-able mapping (lost ranges in s after ``origin_ns``)."""
        return {'status': self.status, 'complete': self.complete,
                'summary_found': self.summary_found, 'verified': self.verified,
                'truncated': self.truncated, 'messages_recovered': self.messages_recovered,
                'messages_lost': self.messages_lost, 'chunks_read': self.chunks_read,
                'chunks_skipped': self.chunks_skipped, 'bytes_skipped': self.bytes_skipped,
                'lost_time_ranges_s': self.lost_ranges_s(origin_ns),
                'problems': list(self.problems)}

    def __str__(self) -> str:
        lost = '?' if self.messages_lost is None else self.messages_lost
        text = (f'{self.status}: {self.messages_recovered} messages readable, {lost} known lost, '
                f'{self.chunks_skipped} chunks and {self.bytes_skipped} bytes skipped'
                f'{", file truncated" if self.truncated else ""}'
                f'{"" if self.summary_found else ", no summary (scanned)"}')
        return text + ''.join(f'\n  - {p}' for p in self.problems)


class BagReader:
    """Read a rosbag2 MCAP file (or a rosbag2 directory holding one ``.mcap``).

    Attributes:
        path: the ``.mcap`` file read.
        profile, library: from the MCAP header.
        topics: topic name → :class:`TopicInfo`.
        message_count: messages in the file (readable ones, for a recovered file).
        start_time_ns, end_time_ns: first and last log time, ns (``None`` when empty).
        metadata: MCAP metadata records, name → key/value map (rosbag2 writes ``rosbag2``).
        recovery: :class:`RecoveryReport`.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = _resolve(Path(path))
        try:
            self._file = open(self.path, 'rb')  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise BagUnreadableError(f'{self.path}: cannot open: {exc.strerror or exc}') from None
        self._buf: Any = None
        try:
            self._size = os.fstat(self._file.fileno()).st_size
            if self._size < len(MCAP0_MAGIC):
                raise BagUnreadableError(f'{self.path}: {self._size} bytes, not an MCAP file'
                                         f'{" (empty)" if self._size == 0 else ""}')
            self._buf = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
            if self._buf[:len(MCAP0_MAGIC)] != MCAP0_MAGIC:
                raise BagUnreadableError(f'{self.path}: does not start with the MCAP magic')
            self._open()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------------------ public --

    def messages(self, topics: str | Iterable[str] | None = None, start_ns: int | None = None,
                 end_ns: int | None = None) -> Iterator[BagMessage]:
        """Messages in log-time order.

        Args:
            topics: a topic name or names to read (default all); an unknown name is an error.
            start_ns: first log time to include, ns (inclusive).
            end_ns: log time to stop at, ns (exclusive).
        """
        if self._buf is None:
            raise BagError(f'{self.path}: reader is closed')
        if isinstance(topics, str):
            topics = [topics]
        want: frozenset[int] | None = None
        if topics is not None:
            names = set(topics)
            unknown = names - set(self.topics)
            if unknown:
                raise BagError(f'{self.path}: no topic {sorted(unknown)}; the bag has '
                               f'{sorted(self.topics)}')
            want = frozenset(c.id for c in self._channels.values() if c.topic in names)
        t0 = 0 if start_ns is None else int(start_ns)
        t1 = _NO_END if end_ns is None else int(end_ns)
        selected = [s for s in self._segments
                    if s.offset not in self._bad and s.end_ns >= t0 and s.start_ns < t1
                    and (want is None or s.channels is None or not s.channels.isdisjoint(want))]
        return self._merge(selected, want, t0, t1)

    def __iter__(self) -> Iterator[BagMessage]:
        return self.messages()

    def verify(self) -> RecoveryReport:
        """Decompress and CRC-check every chunk not checked yet; damaged ones are skipped from
        then on and reported. Returns :attr:`recovery` (``verified`` set)."""
        for seg in self._segments:
            if not seg.verified and seg.offset not in self._bad:
                try:
                    self._records(seg)
                except Damaged as exc:
                    self._mark_bad(seg, str(exc))
        self.recovery.verified = True
        return self.recovery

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

    def _open(self) -> None:
        self.profile = self.library = ''
        self.metadata: dict[str, dict[str, str]] = {}
        self.recovery = RecoveryReport()
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._segments: list[Segment] = []
        self._bad: set[int] = set()
        self._counts: dict[int, int] = {}
        self._index_offsets: dict[int, dict[int, int]] = {}
        self._stats_times: tuple[int, int] | None = None
        lib = SeekingReader(self._file)
        try:
            header = lib.get_header()
            self.profile, self.library = header.profile, header.library
        except Exception as exc:  # noqa: BLE001 - any parse failure of damaged bytes
            self.recovery.problems.append(f'header unreadable ({type(exc).__name__}: {exc})')
        summary_start, problem = self._read_summary(lib)
        if problem is None:
            self.recovery.summary_found = True
            if not self._segments and self.recovery.messages_recovered:
                self._adopt_scan(salvage.scan(self._buf, len(MCAP0_MAGIC), summary_start))
                self._count_recovered()
        else:
            self.recovery.complete = False
            self.recovery.problems.insert(0, problem)
            self._adopt_scan(salvage.scan(self._buf, len(MCAP0_MAGIC), self._size))
            self._channels_from_damaged_summary(summary_start)
            self._count_recovered()
            if not self._channels and not self._segments:
                raise BagUnreadableError(f'{self.path}: nothing recoverable: {self.recovery}')
        self._make_topics()

    def _read_summary(self, lib: SeekingReader) -> tuple[int, str | None]:
        """Load the summary through the library after checking the footer and the summary CRC;
        ``(summary start or 0, what is wrong with it or None)``."""
        buf, size = self._buf, self._size
        at = size - _FOOTER_AT
        if at < len(MCAP0_MAGIC) or buf[size - len(MCAP0_MAGIC):] != MCAP0_MAGIC:
            return 0, 'no footer at the end of the file (not closed, cut short, or bytes appended)'
        op, length, start, _, crc = _FOOTER.unpack_from(buf, at)
        if op != 0x02 or length != 20:
            return 0, 'no footer record before the end magic'
        if start == 0:
            return 0, 'the file has no summary section'
        if not len(MCAP0_MAGIC) < start <= at:
            return 0, f'footer points to a summary at {start}, outside the file'
        if crc and zlib.crc32(buf[start:at + _FOOTER.size - 4]) != crc:
            return start, 'summary CRC mismatch (summary damaged)'
        try:
            summary = lib.get_summary()
        except Exception as exc:  # noqa: BLE001 - any parse failure of damaged bytes
            return start, f'summary unreadable ({type(exc).__name__}: {exc})'
        stats = summary.statistics if summary is not None else None
        if stats is None:
            return start, 'summary has no statistics record'
        for ci in summary.chunk_indexes:
            if not len(MCAP0_MAGIC) < ci.chunk_start_offset <= \
                    ci.chunk_start_offset + ci.chunk_length <= start:
                return start, f'chunk index points outside the data section ({ci.chunk_start_offset})'
        self._schemas, self._channels = dict(summary.schemas), dict(summary.channels)
        self._segments = [Segment('chunk', ci.chunk_start_offset,
                                  ci.chunk_start_offset + ci.chunk_length, ci.message_start_time,
                                  ci.message_end_time, frozenset(ci.message_index_offsets) or None)
                          for ci in summary.chunk_indexes]
        self._index_offsets = {ci.chunk_start_offset: ci.message_index_offsets
                               for ci in summary.chunk_indexes}
        self._counts = dict(stats.channel_message_counts)
        self.recovery.messages_recovered = stats.message_count
        self.recovery.chunks_read = len(self._segments)
        if stats.message_count:
            self._stats_times = (stats.message_start_time, stats.message_end_time)
        try:
            self.metadata = {m.name: m.metadata for m in lib.iter_metadata()}
        except Exception as exc:  # noqa: BLE001 - any parse failure of damaged bytes
            self.recovery.problems.append(f'metadata unreadable ({type(exc).__name__}: {exc})')
        return start, None

    def _adopt_scan(self, found: salvage.Scan) -> None:
        """Take what a scan found; reading messages then goes through its segments."""
        rep = self.recovery
        self._segments = found.segments
        for sid, s in found.schemas.items():
            self._schemas.setdefault(sid, s)
        for cid, c in found.channels.items():
            self._channels.setdefault(cid, c)
        self.metadata = {**found.metadata, **self.metadata}
        rep.problems += found.problems
        if found.unchecked_chunks:
            rep.problems.append(f'{found.unchecked_chunks} chunks carry no CRC: damage inside '
                                f'them cannot always be detected')
        rep.truncated |= found.truncated
        rep.bytes_skipped += found.bytes_skipped
        rep.chunks_read = sum(s.kind == 'chunk' for s in found.segments)
        rep.chunks_skipped += len(found.damage_at) + sum(s.kind == 'cut' for s in found.segments)
        rep.verified = True
        damaged = bool(found.damage_at) or found.truncated or not found.reached_end
        if damaged:
            rep.complete = False
            rep.messages_lost = None
            rep.lost_ranges += _gaps(found)
        self._counts = found.counts

    def _count_recovered(self) -> None:
        """Messages readable after a scan: those on channels whose records were found."""
        rep = self.recovery
        lost = sorted(set(self._counts) - set(self._channels))
        if lost:
            rep.problems.append(f'messages on channels {lost}, whose channel records are lost, '
                                f'left out')
            rep.complete = False
            rep.messages_lost = None
        rep.messages_recovered = sum(n for cid, n in self._counts.items() if cid in self._channels)

    def _channels_from_damaged_summary(self, start: int) -> None:
        """A damaged summary still holds channel and schema records; use those that parse, for
        channels whose own records (inside chunks) were lost with a damaged chunk."""
        missing = set(self._counts) - set(self._channels)
        if not missing or not start:
            return
        found = salvage.scan(self._buf, start, self._size - _FOOTER_AT)
        used = sorted(cid for cid in missing if cid in found.channels)
        for cid in used:
            self._channels[cid] = found.channels[cid]
            sid = found.channels[cid].schema_id
            if sid in found.schemas:
                self._schemas.setdefault(sid, found.schemas[sid])
        if used:
            self.recovery.problems.append(f'channels {used} taken from the damaged summary '
                                          f'(their own records were in a damaged chunk)')

    def _make_topics(self) -> None:
        topics: dict[str, TopicInfo] = {}
        for cid, c in sorted(self._channels.items()):
            schema = self._schemas.get(c.schema_id)
            count = self._counts.get(cid, 0)
            prev = topics.get(c.topic)
            if prev is not None:
                topics[c.topic] = TopicInfo(**{**prev.__dict__,
                                               'message_count': prev.message_count + count})
                continue
            if schema is None:
                self.recovery.problems.append(f'topic {c.topic}: schema {c.schema_id} missing')
            topics[c.topic] = TopicInfo(
                name=c.topic, msg_type=schema.name if schema else '', message_count=count,
                serialization_format=c.message_encoding,
                offered_qos_profiles=c.metadata.get('offered_qos_profiles', ''),
                type_hash=c.metadata.get('topic_type_hash', ''),
                schema_encoding=schema.encoding if schema else '',
                schema_text=schema.data.decode('utf-8', 'replace') if schema else '')
        self.topics = topics
        self._topic_of = {cid: c.topic for cid, c in self._channels.items()}
        self._type_of = {cid: topics[c.topic].msg_type for cid, c in self._channels.items()}
        self.message_count = self.recovery.messages_recovered
        spans = [(s.start_ns, s.end_ns) for s in self._segments if s.count != 0]
        if self._stats_times is not None:
            self.start_time_ns, self.end_time_ns = self._stats_times
        elif spans:
            self.start_time_ns = min(a for a, _ in spans)
            self.end_time_ns = max(b for _, b in spans)
        else:
            self.start_time_ns = self.end_time_ns = None

    # ----------------------------------------------------------------------------- iteration --

    def _records(self, seg: Segment) -> list[Any]:
        records = salvage.segment_records(self._buf, seg)
        seg.verified = seg.kind == 'chunk'
        return records

    def _load(self, seg: Segment, want: frozenset[int] | None, t0: int,
              t1: int) -> list[tuple[int, int, int, bytes]]:
        """(log time, index, channel id, data) of the wanted messages of one segment, sorted."""
        out = []
        channels = self._channels
        for i, r in enumerate(self._records(seg)):
            # A message on a channel never defined was reported as lost when opening.
            if isinstance(r, Message) and r.channel_id in channels and \
                    (want is None or r.channel_id in want) and t0 <= r.log_time < t1:
                out.append((r.log_time, i, r.channel_id, r.data))
        out.sort(key=lambda m: (m[0], m[1]))
        return out

    def _merge(self, segments: list[Segment], want: frozenset[int] | None, t0: int,
               t1: int) -> Iterator[BagMessage]:
        segments = sorted(segments, key=lambda s: (s.start_ns, s.offset))
        heap: list[tuple[int, int, int, list[tuple[int, int, int, bytes]]]] = []
        i = 0
        while True:
            while i < len(segments) and (not heap or segments[i].start_ns <= heap[0][0]):
                seg = segments[i]
                i += 1
                if seg.offset in self._bad:
                    continue
                try:
                    msgs = self._load(seg, want, t0, t1)
                except Damaged as exc:
                    self._mark_bad(seg, str(exc))
                    continue
                if msgs:
                    heapq.heappush(heap, (msgs[0][0], seg.offset, 0, msgs))
            if not heap:
                self.recovery.verified |= all(s.verified or s.offset in self._bad
                                              for s in self._segments)
                return
            log, rank, j, msgs = heap[0]
            _, _, cid, data = msgs[j]
            if j + 1 < len(msgs):
                heapq.heapreplace(heap, (msgs[j + 1][0], rank, j + 1, msgs))
            else:
                heapq.heappop(heap)
            yield BagMessage(self._topic_of[cid], self._type_of[cid], data, log)

    def _mark_bad(self, seg: Segment, why: str) -> None:
        """A chunk listed in the summary turned out damaged: skip it and say so."""
        self._bad.add(seg.offset)
        rep = self.recovery
        rep.complete = False
        rep.chunks_skipped += 1
        rep.bytes_skipped += seg.end - seg.offset
        rep.lost_ranges.append((seg.start_ns, seg.end_ns))
        lost = self._indexed_count(seg)
        if lost is None:
            rep.messages_lost = None
        else:
            rep.messages_recovered -= lost
            if rep.messages_lost is not None:
                rep.messages_lost += lost
        rep.problems.append(f'chunk at {seg.offset}: {why}; skipped '
                            f'({"unknown number of" if lost is None else lost} messages)')
        warnings.warn(f'{self.path}: damaged chunk at {seg.offset} skipped ({why})',
                      RuntimeWarning, stacklevel=3)

    def _indexed_count(self, seg: Segment) -> int | None:
        """Messages in a chunk according to its message index records, if they are readable."""
        offsets = self._index_offsets.get(seg.offset)
        if not offsets:
            return None
        total = 0
        try:
            for offset in offsets.values():
                op, length = struct.unpack_from('<BQ', self._buf, offset)
                if op != 0x07 or offset + 9 + length > self._size:
                    return None
                body = io.BytesIO(self._buf[offset + 9:offset + 9 + length])
                total += len(MessageIndex.read(ReadDataStream(body)).records)
        except Exception:  # noqa: BLE001 - a damaged index: the count is unknown
            return None
        return total


def _gaps(found: salvage.Scan) -> list[tuple[int | None, int | None]]:
    """Log-time intervals between the intact segments on either side of each damage (and after
    the last one when the data section's end was not reached)."""
    kept = sorted((s for s in found.segments if s.count), key=lambda s: s.offset)
    gaps: list[tuple[int | None, int | None]] = []
    for pos in found.damage_at:
        before = [s.end_ns for s in kept if s.end <= pos]
        after = [s.start_ns for s in kept if s.offset > pos]
        gap = (max(before) if before else None, min(after) if after else None)
        if gap not in gaps:
            gaps.append(gap)
    if not found.reached_end:
        tail = (max(s.end_ns for s in kept) if kept else None, None)
        if tail not in gaps:
            gaps.append(tail)
    return gaps


def _resolve(path: Path) -> Path:
    """A rosbag2 bag directory → its single ``.mcap`` file; a file → itself."""
    if not path.is_dir():
        return path
    files: list[Path] = []
    meta = path / 'metadata.yaml'
    if meta.is_file():
        from jackknife_ros.common.yamlio import YamlError, read_yaml
        try:
            doc = read_yaml(meta)
            rel = doc['rosbag2_bagfile_information']['relative_file_paths']
            files = [path / str(r) for r in rel]
        except (YamlError, KeyError, TypeError) as exc:
            raise BagUnreadableError(f'{meta}: not rosbag2 metadata ({exc})') from None
    else:
        files = sorted(path.glob('*.mcap'))
    if len(files) != 1:
        raise BagError(f'{path}: a bag directory with {len(files)} files '
                       f'({", ".join(f.name for f in files) or "none"}); open one .mcap file')
    return files[0]

"""MCAP bag reader for rosbag2 files, tolerant of truncated and damaged files.

A complete file is read through its summary (chunk indexes, statistics): opening costs one read of
the summary, and iterating decompresses only the chunks that overlap the requested time range and
topics. A file without a usable summary (recorder killed, copy cut short, summary damaged) is
scanned record by record instead: every chunk is checked (decompression, CRC when the writer stored
one, every record inside within bounds) and kept or skipped as a whole, damaged bytes are skipped by
searching forward for the next valid chunk, and a chunk cut by the end of the file yields the
complete messages it still holds. :attr:`BagReader.recovery` says what was found and what was lost.
A file with nothing recoverable raises :class:`~jackknife_ros.bag.errors.BagUnreadableError`.

Messages come in log-time order (ties in file order), as
``BagMessage(topic, msg_type, data, log_time_ns)``.
"""
from __future__ import annotations

import heapq
import mmap
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, NamedTuple

from jackknife_ros.bag import mcap_format as fmt
from jackknife_ros.bag.errors import BagError, BagUnreadableError
from jackknife_ros.bag.mcap_format import Malformed

_NO_END = 2**64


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

    ``complete`` is true when the file had a valid summary and no damaged data was met. For a file
    read through its summary, chunks are checked as they are read: a damaged one found while
    iterating is skipped and added here (and ``complete`` becomes false).
    """

    complete: bool = True
    summary_found: bool = False
    truncated: bool = False          # the file ends inside a record
    messages_recovered: int = 0      # messages that can be read
    chunks_read: int = 0             # intact chunks (scan), or chunks in the index (summary)
    chunks_skipped: int = 0          # damaged chunks left out
    bytes_skipped: int = 0           # bytes of the file not read as intact records
    messages_lost: int | None = 0    # known lost messages (None: some loss of unknown size)
    problems: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        state = 'complete' if self.complete else 'INCOMPLETE'
        lost = '?' if self.messages_lost is None else self.messages_lost
        text = (f'{state}: {self.messages_recovered} messages readable, {lost} known lost, '
                f'{self.chunks_skipped} chunks and {self.bytes_skipped} bytes skipped'
                f'{", file truncated" if self.truncated else ""}'
                f'{"" if self.summary_found else ", no summary (scanned)"}')
        return text + ''.join(f'\n  - {p}' for p in self.problems)


@dataclass
class _Segment:
    """A run of messages to read: a chunk record, a cut final chunk, or loose message records."""

    kind: str          # 'chunk' | 'partial' | 'loose'
    offset: int        # file offset of the first record
    end: int           # file offset just past the last record (partial: end of file)
    start_ns: int
    end_ns: int
    channels: frozenset[int] | None = None   # channel ids inside, None if unknown
    count: int | None = None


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
            if self._size < len(fmt.MAGIC):
                raise BagUnreadableError(f'{self.path}: {self._size} bytes, not an MCAP file'
                                         f'{" (empty)" if self._size == 0 else ""}')
            self._buf = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
            if self._buf[:len(fmt.MAGIC)] != fmt.MAGIC:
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
        self.profile = ''
        self.library = ''
        self.metadata: dict[str, dict[str, str]] = {}
        self.recovery = RecoveryReport()
        self._schemas: dict[int, fmt.Schema] = {}
        self._channels: dict[int, fmt.Channel] = {}
        self._segments: list[_Segment] = []
        self._bad: set[int] = set()
        self._counts: dict[int, int] = {}
        self._index_offsets: dict[int, dict[int, int]] = {}
        self._data_start = len(fmt.MAGIC)
        try:
            op, b0, b1 = fmt.record_at(self._buf, self._data_start, self._size)
            if op != fmt.OP_HEADER:
                raise Malformed(f'first record has opcode 0x{op:02x}, not a header')
            self.profile, self.library = fmt.parse_header(self._buf, b0, b1)
            self._data_start = b1
        except Malformed as exc:
            self.recovery.problems.append(f'header unreadable ({exc})')
        summary_problem = self._read_summary()
        if summary_problem is None:
            self.recovery.summary_found = True
        else:
            self.recovery.complete = False
            self.recovery.problems.insert(0, summary_problem)
            self._scan()
            if not self._channels and not self._segments:
                raise BagUnreadableError(f'{self.path}: nothing recoverable: {self.recovery}')
        self._make_topics()

    def _read_summary(self) -> str | None:
        """Load the summary; a description of what is wrong with it, or None when usable."""
        buf, size = self._buf, self._size
        footer_pos = size - len(fmt.MAGIC) - fmt.FOOTER_LEN
        if footer_pos < self._data_start or buf[size - len(fmt.MAGIC):] != fmt.MAGIC:
            return 'no footer (file not closed, or cut short)'
        try:
            op, b0, b1 = fmt.record_at(buf, footer_pos, size - len(fmt.MAGIC))
            if op != fmt.OP_FOOTER:
                raise Malformed('no footer record before the end magic')
            summary_start, _, crc = fmt.parse_footer(buf, b0, b1)
            if summary_start == 0:
                return 'the file has no summary section'
            if not self._data_start <= summary_start <= footer_pos:
                raise Malformed(f'summary start {summary_start} outside the file')
            if crc:
                import zlib
                if zlib.crc32(buf[summary_start:footer_pos + 9 + 16]) != crc:
                    raise Malformed('summary CRC mismatch')
            schemas: dict[int, fmt.Schema] = {}
            channels: dict[int, fmt.Channel] = {}
            stats = None
            segments: list[_Segment] = []
            meta_index: list[tuple[int, int, str]] = []
            pos = summary_start
            while pos < footer_pos:
                op, b0, b1 = fmt.record_at(buf, pos, footer_pos)
                if op == fmt.OP_SCHEMA:
                    s = fmt.parse_schema(buf, b0, b1)
                    schemas[s.id] = s
                elif op == fmt.OP_CHANNEL:
                    c = fmt.parse_channel(buf, b0, b1)
                    channels[c.id] = c
                elif op == fmt.OP_STATISTICS:
                    stats = fmt.parse_statistics(buf, b0, b1)
                elif op == fmt.OP_CHUNK_INDEX:
                    ci = fmt.parse_chunk_index(buf, b0, b1)
                    if not (self._data_start <= ci.chunk_offset
                            and ci.chunk_offset + ci.chunk_length <= summary_start):
                        raise Malformed(f'chunk index points outside the data section '
                                        f'({ci.chunk_offset}+{ci.chunk_length})')
                    segments.append(_Segment('chunk', ci.chunk_offset,
                                             ci.chunk_offset + ci.chunk_length, ci.start, ci.end,
                                             frozenset(ci.index_offsets) or None))
                    self._index_offsets[ci.chunk_offset] = ci.index_offsets
                elif op == fmt.OP_METADATA_INDEX:
                    meta_index.append(fmt.parse_metadata_index(buf, b0, b1))
                pos = b1
            if stats is None:
                return 'summary has no statistics record'
            if stats.message_count and not segments:
                return 'summary has no chunk index (unchunked file)'
        except Malformed as exc:
            return f'summary unreadable ({exc})'
        self._schemas, self._channels, self._segments = schemas, channels, segments
        self._counts = dict(stats.channel_counts)
        self.recovery.messages_recovered = stats.message_count
        self.recovery.chunks_read = len(segments)
        self._stats_times = (stats.start, stats.end) if stats.message_count else None
        for offset, length, name in meta_index:
            try:
                op, b0, b1 = fmt.record_at(buf, offset, min(offset + length, size))
                if op != fmt.OP_METADATA:
                    raise Malformed(f'opcode 0x{op:02x}')
                key, values = fmt.parse_metadata(buf, b0, b1)
                self.metadata[key] = values
            except Malformed as exc:
                self.recovery.problems.append(f'metadata record {name!r} at {offset} '
                                              f'unreadable ({exc})')
        return None

    def _scan(self) -> None:
        """Read the data section record by record, keeping every intact message."""
        buf, size, rep = self._buf, self._size, self.recovery
        self._stats_times = None
        loose: _Segment | None = None
        pos = self._data_start
        if rep.problems and rep.problems[-1].startswith('header unreadable'):
            pos = self._resync(pos)
        while pos < size:
            try:
                op, b0, b1 = fmt.record_at(buf, pos, size)
            except Malformed as exc:
                if not self._salvage_tail(pos):
                    pos = self._skip_damage(pos, str(exc))
                    continue
                break
            if op == fmt.OP_MESSAGE and b1 - b0 >= fmt.MESSAGE_FIXED.size:
                cid, _, log, _ = fmt.MESSAGE_FIXED.unpack_from(buf, b0)
                if self._attribute({cid: 1}, f'message at {pos}'):
                    if loose is None:
                        loose = _Segment('loose', pos, b1, log, log, set(), 0)
                        self._segments.append(loose)
                    loose.end, loose.count = b1, (loose.count or 0) + 1
                    loose.start_ns, loose.end_ns = min(loose.start_ns, log), max(loose.end_ns, log)
                    loose.channels.add(cid)  # type: ignore[union-attr]
                pos = b1
                continue
            loose = None
            if op in (fmt.OP_DATA_END, fmt.OP_FOOTER):
                break
            try:
                if op == fmt.OP_CHUNK:
                    self._scan_chunk(pos, b0, b1)
                elif op == fmt.OP_SCHEMA:
                    self._add_schema(fmt.parse_schema(buf, b0, b1))
                elif op == fmt.OP_CHANNEL:
                    self._add_channel(fmt.parse_channel(buf, b0, b1))
                elif op == fmt.OP_METADATA:
                    key, values = fmt.parse_metadata(buf, b0, b1)
                    self.metadata[key] = values
                elif op == fmt.OP_MESSAGE or (op not in fmt.KNOWN_OPCODES and op < 0x80):
                    raise Malformed(f'opcode 0x{op:02x} record of {b1 - b0} bytes')
            except Malformed as exc:
                if op == fmt.OP_CHUNK and self._next_record_plausible(b1):
                    # Intact framing, damaged content: lose this chunk only.
                    rep.chunks_skipped += 1
                    rep.bytes_skipped += b1 - pos
                    rep.messages_lost = None
                    rep.problems.append(f'chunk at {pos}: {exc}; skipped')
                    pos = b1
                else:
                    pos = self._skip_damage(pos, str(exc))
                continue
            pos = b1
        for seg in self._segments:
            seg.channels = frozenset(seg.channels or ())
        rep.messages_recovered = sum(s.count or 0 for s in self._segments)
        rep.chunks_read = sum(1 for s in self._segments if s.kind == 'chunk')

    def _attribute(self, counts: dict[int, int], where: str) -> bool:
        """Add per-channel message counts; messages on unknown channels count as lost.
        True if any message was attributed."""
        rep = self.recovery
        any_known = False
        for cid, n in counts.items():
            if cid in self._channels:
                self._counts[cid] = self._counts.get(cid, 0) + n
                any_known = True
            else:
                if rep.messages_lost is not None:
                    rep.messages_lost += n
                rep.problems.append(f'{where}: {n} messages on channel {cid}, whose channel '
                                    f'record is missing; left out')
        return any_known

    def _scan_chunk(self, pos: int, b0: int, b1: int) -> None:
        chunk = fmt.parse_chunk(self._buf, b0, b1)
        self._add_chunk_segment('chunk', pos, b1, fmt.decompress(chunk, self._buf), partial=False)

    def _add_chunk_segment(self, kind: str, pos: int, end: int, data: bytes,
                           partial: bool) -> int:
        """Register a chunk's schemas/channels and add its messages as a segment; returns the
        number of messages attributed."""
        counts: dict[int, int] = {}
        t0, t1 = _NO_END, 0
        for cid, log in self._chunk_messages(data, partial):
            if cid in self._channels:
                t0, t1 = min(t0, log), max(t1, log)
            counts[cid] = counts.get(cid, 0) + 1
        if not self._attribute(counts, f'chunk at {pos}'):
            return 0
        n = sum(v for k, v in counts.items() if k in self._channels)
        self._segments.append(_Segment(kind, pos, end, t0, t1,
                                       {k for k in counts if k in self._channels}, n))
        return n

    def _chunk_messages(self, data: bytes, partial: bool) -> list[tuple[int, int]]:
        """(channel id, log time) of each message in decompressed chunk records; registers the
        schemas and channels found there. Damage raises :class:`Malformed`, or with ``partial``
        (a chunk cut by the end of the file) ends the list there."""
        msgs: list[tuple[int, int]] = []
        pos, n = 0, len(data)
        fixed = fmt.MESSAGE_FIXED.unpack_from
        while pos < n:
            try:
                op, b0, b1 = fmt.record_at(data, pos, n)
                if op == fmt.OP_MESSAGE:
                    if b1 - b0 < fmt.MESSAGE_FIXED.size:
                        raise Malformed(f'message record of {b1 - b0} bytes')
                    cid, _, log, _ = fixed(data, b0)
                    msgs.append((cid, log))
                elif op == fmt.OP_SCHEMA:
                    self._add_schema(fmt.parse_schema(data, b0, b1))
                elif op == fmt.OP_CHANNEL:
                    self._add_channel(fmt.parse_channel(data, b0, b1))
                elif op not in fmt.KNOWN_OPCODES and op < 0x80:
                    raise Malformed(f'opcode 0x{op:02x} inside a chunk')
            except Malformed:
                if partial:
                    break
                raise
            pos = b1
        return msgs

    def _add_schema(self, s: fmt.Schema) -> None:
        self._schemas.setdefault(s.id, s)

    def _add_channel(self, c: fmt.Channel) -> None:
        self._channels.setdefault(c.id, c)

    def _next_record_plausible(self, pos: int) -> bool:
        """Whether a well-framed MCAP record (or the end of the file) starts at ``pos``."""
        if pos == self._size:
            return True
        try:
            op, _, _ = fmt.record_at(self._buf, pos, self._size)
        except Malformed:
            return False
        return op in fmt.KNOWN_OPCODES and op != fmt.OP_HEADER

    def _skip_damage(self, pos: int, why: str) -> int:
        """Skip damaged bytes at ``pos`` up to the next intact record (or the end)."""
        nxt = self._resync(pos + 1)
        rep = self.recovery
        rep.bytes_skipped += nxt - pos
        rep.messages_lost = None
        where = 'the end of the file' if nxt >= self._size else str(nxt)
        rep.problems.append(f'damaged data at {pos} ({why}); skipped to {where}')
        if nxt >= self._size:
            rep.truncated = True
        return nxt

    def _resync(self, start: int) -> int:
        """Offset of the next intact chunk, schema or channel record at or after ``start``, or
        the file size when there is none."""
        buf, size = self._buf, self._size
        pos = start
        while pos < size:
            found = [p for p in (buf.find(bytes((op,)), pos) for op in
                                 (fmt.OP_CHUNK, fmt.OP_SCHEMA, fmt.OP_CHANNEL)) if p >= 0]
            if not found:
                return size
            pos = min(found)
            if self._intact_at(pos):
                return pos
            pos += 1
        return size

    def _intact_at(self, pos: int) -> bool:
        """Whether an intact record starts at ``pos`` (chunks are decompressed and checked)."""
        buf = self._buf
        try:
            op, b0, b1 = fmt.record_at(buf, pos, self._size)
            if op == fmt.OP_CHUNK:
                chunk = fmt.parse_chunk(buf, b0, b1)
                if chunk.compression not in fmt.COMPRESSIONS or chunk.start > chunk.end:
                    return False
                data = fmt.decompress(chunk, buf)
                saved = dict(self._schemas), dict(self._channels)
                try:
                    self._chunk_messages(data, partial=False)
                finally:
                    self._schemas, self._channels = saved
                return True
            if op == fmt.OP_SCHEMA:
                fmt.parse_schema(buf, b0, b1)
                return self._next_record_plausible(b1)
            if op == fmt.OP_CHANNEL:
                fmt.parse_channel(buf, b0, b1)
                return self._next_record_plausible(b1)
        except Malformed:
            return False
        return False

    def _salvage_tail(self, pos: int) -> bool:
        """A record cut by the end of the file: if it is a chunk, keep its complete messages.
        True when ``pos`` is the last (cut) record and has been accounted for."""
        buf, size, rep = self._buf, self._size, self.recovery
        kept = None
        if pos + 9 <= size:
            op, length = fmt.RECORD_PREFIX.unpack_from(buf, pos)
            if op != fmt.OP_CHUNK:
                return False
            try:
                chunk = _cut_chunk_header(buf, pos + 9, size, pos + 9 + length)
                data = fmt.decompress(chunk, buf, partial=True)
            except Malformed:
                return False
            kept = self._add_chunk_segment('partial', pos, size, data, partial=True)
            rep.chunks_skipped += 1
        rep.truncated = True
        rep.bytes_skipped += size - pos
        rep.messages_lost = None
        rep.problems.append(f'file ends inside a record at {pos}' + (
            '' if kept is None else f' (a chunk; {kept} complete messages kept)'))
        return True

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
        self._type_of = {cid: topics[c.topic].msg_type for cid, c in self._channels.items()}
        self.message_count = self.recovery.messages_recovered
        if self._stats_times is not None:
            self.start_time_ns, self.end_time_ns = self._stats_times
        elif self._segments:
            self.start_time_ns = min(s.start_ns for s in self._segments)
            self.end_time_ns = max(s.end_ns for s in self._segments)
        else:
            self.start_time_ns = self.end_time_ns = None

    # ----------------------------------------------------------------------------- iteration --

    def _load(self, seg: _Segment, want: frozenset[int] | None, t0: int,
              t1: int) -> list[tuple[int, int, int, bytes]]:
        """(log time, offset, channel id, data) of the wanted messages of one segment, sorted."""
        buf = self._buf
        partial = seg.kind == 'partial'
        if seg.kind == 'loose':
            data, pos, end = buf, seg.offset, seg.end
        else:
            op, length = fmt.RECORD_PREFIX.unpack_from(buf, seg.offset)
            if op != fmt.OP_CHUNK:
                raise Malformed(f'record at {seg.offset} is not a chunk (opcode 0x{op:02x})')
            if partial:
                chunk = _cut_chunk_header(buf, seg.offset + 9, self._size,
                                          seg.offset + 9 + length)
            else:
                _, b0, b1 = fmt.record_at(buf, seg.offset, self._size)
                chunk = fmt.parse_chunk(buf, b0, b1)
            data = fmt.decompress(chunk, buf, partial=partial)
            pos, end = 0, len(data)
        out: list[tuple[int, int, int, bytes]] = []
        channels = self._channels
        fixed = fmt.MESSAGE_FIXED.unpack_from
        prefix = fmt.RECORD_PREFIX.unpack_from
        while pos < end:
            if pos + 9 > end:
                if partial:
                    break
                raise Malformed(f'record prefix cut at {pos}')
            op, length = prefix(data, pos)
            body = pos + 9
            nxt = body + length
            if nxt > end:
                if partial:
                    break
                raise Malformed(f'record at {pos} runs past its chunk')
            if op == fmt.OP_MESSAGE:
                if length < 22:
                    raise Malformed(f'message record of {length} bytes')
                cid, _, log, _ = fixed(data, body)
                # A message on a channel never defined was reported as lost when scanning.
                if cid in channels and (want is None or cid in want) and t0 <= log < t1:
                    out.append((log, pos, cid, data[body + 22:nxt]))
            elif op == fmt.OP_SCHEMA:
                self._add_schema(fmt.parse_schema(data, body, nxt))
            elif op == fmt.OP_CHANNEL:
                self._add_channel(fmt.parse_channel(data, body, nxt))
            pos = nxt
        out.sort(key=_log_and_offset)
        return out

    def _merge(self, segments: list[_Segment], want: frozenset[int] | None, t0: int,
               t1: int) -> Iterator[BagMessage]:
        segments = sorted(segments, key=lambda s: (s.start_ns, s.offset))
        topic_of = {cid: c.topic for cid, c in self._channels.items()}
        type_of = self._type_of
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
                except Malformed as exc:
                    self._mark_bad(seg, str(exc))
                    continue
                if msgs:
                    heapq.heappush(heap, (msgs[0][0], seg.offset, 0, msgs))
            if not heap:
                return
            log, rank, j, msgs = heap[0]
            _, _, cid, data = msgs[j]
            if j + 1 < len(msgs):
                heapq.heapreplace(heap, (msgs[j + 1][0], rank, j + 1, msgs))
            else:
                heapq.heappop(heap)
            topic = topic_of.get(cid)
            if topic is None:
                topic = topic_of[cid] = self._channels[cid].topic
            yield BagMessage(topic, type_of.get(cid, ''), data, log)

    def _mark_bad(self, seg: _Segment, why: str) -> None:
        """A chunk listed in the summary turned out damaged: skip it and say so."""
        self._bad.add(seg.offset)
        rep = self.recovery
        rep.complete = False
        rep.chunks_skipped += 1
        rep.bytes_skipped += seg.end - seg.offset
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

    def _indexed_count(self, seg: _Segment) -> int | None:
        """Messages in a chunk according to its message index records, if they are readable."""
        offsets = self._index_offsets.get(seg.offset)
        if not offsets:
            return None
        total = 0
        try:
            for offset in offsets.values():
                op, b0, b1 = fmt.record_at(self._buf, offset, self._size)
                if op != fmt.OP_MESSAGE_INDEX:
                    return None
                total += len(fmt.parse_message_index(self._buf, b0, b1)[1])
        except Malformed:
            return None
        return total


def _log_and_offset(m: tuple[int, int, int, bytes]) -> tuple[int, int]:
    return m[0], m[1]


def _cut_chunk_header(buf: Any, b0: int, size: int, declared_end: int) -> fmt.ChunkHeader:
    """Header of a chunk record that runs past the end of the file; its data is cut at ``size``."""
    head = fmt.parse_chunk_head(buf, b0, size)
    if head.data_start + head.data_len != declared_end or head.compression not in \
            fmt.COMPRESSIONS or head.start > head.end:
        raise Malformed('header of the cut chunk is inconsistent')
    head.data_len = size - head.data_start
    return head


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

"""What the ``mcap`` library does not do: read a damaged file chunk by chunk, and say what it cost.

``mcap.reader`` stops at the first damaged record. Here each chunk is checked on its own (the
library's ``breakup_chunk`` decompresses it and checks its CRC), so a bad chunk costs that chunk
only; after damage the next intact chunk is found in linear time; and a chunk cut by the end of the
file (a killed recorder) gives up its complete messages. The library parses the records; this
module frames them and keeps the :class:`RecoveryReport`.
"""
from __future__ import annotations

import io
import struct
from dataclasses import asdict, dataclass, field
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk

_PREFIX = struct.Struct('<BQ')              # opcode, record length
_CHUNK_FIXED = struct.Struct('<QQQII')      # start, end, uncompressed size, CRC, name length
_KNOWN = frozenset(int(op) for op in Opcode)
_COMPRESSIONS = {0: b'', 3: b'lz4', 4: b'zstd'}
#: A larger uncompressed size is taken as a damaged field (writers use kB to a few MB).
_MAX_CHUNK_SIZE = 1 << 32

Range = tuple[int | None, int | None]


class Damaged(ValueError):
    """A record does not decode within its bounds (the reader reports it)."""


@dataclass
class RecoveryReport:
    """How much of the file could be read.

    ``complete``: the file had a valid summary and no damage was met (chunks are checked as they
    are read; :meth:`~jackknife_ros.bag.BagReader.verify` checks all of them and the data-section
    CRC, and sets ``verified``). ``lost_ranges``: log-time intervals ``(after_ns, before_ns)`` in
    which messages may be missing (``None``: an open end, e.g. the unknown rest of a cut recording).
    ``unchecked``: what the file gives no means to check (then the status stays ``unverified``).
    """

    complete: bool = True
    summary_found: bool = False
    verified: bool = False
    truncated: bool = False          # the file ends inside a record
    messages_recovered: int = 0      # messages that can be read
    chunks_read: int = 0             # intact chunks (scan), or chunks in the index (summary)
    chunks_skipped: int = 0          # damaged chunks left out
    bytes_skipped: int = 0           # bytes of the file not read as intact records
    messages_lost: int | None = 0    # known lost messages (None: some loss of unknown size)
    lost_ranges: list[Range] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    unchecked: list[str] = field(default_factory=list)

    @property
    def partial(self) -> bool:
        """Data may be missing: the file is damaged, cut or was never closed."""
        return not self.complete

    @property
    def status(self) -> str:
        """``complete`` (every byte checked), ``unverified`` (no damage met, but not all checked)
        or ``partial`` (damaged, cut or never closed: data may be missing)."""
        if self.partial:
            return 'partial'
        return 'complete' if self.verified and not self.unchecked else 'unverified'

    def lose(self, ranges: list[Range], messages: int | None) -> None:
        """Note a loss: messages may be missing in ``ranges``; ``messages`` of them (None: unknown)."""
        self.complete = False
        for r in ranges:
            if r not in self.lost_ranges:
                self.lost_ranges.append(r)
        self.messages_lost = None if messages is None or self.messages_lost is None \
            else self.messages_lost + messages

    def lost_ranges_s(self, origin_ns: int | None) -> list[list[float | None]]:
        """:attr:`lost_ranges` in s after ``origin_ns`` (the bag's first log time)."""
        def sec(ns: int | None) -> float | None:
            return None if ns is None or origin_ns is None else (ns - origin_ns) / 1e9
        return [[sec(a), sec(b)] for a, b in self.lost_ranges]

    def as_dict(self, origin_ns: int | None = None) -> dict[str, Any]:
        """JSON-able, with the status and the lost ranges in s after ``origin_ns``."""
        return {'status': self.status, **asdict(self),
                'lost_time_ranges_s': self.lost_ranges_s(origin_ns)}

    def __str__(self) -> str:
        lost = '?' if self.messages_lost is None else self.messages_lost
        text = (f'{self.status}: {self.messages_recovered} messages readable, {lost} known lost, '
                f'{self.chunks_skipped} chunks and {self.bytes_skipped} bytes skipped'
                f'{", file truncated" if self.truncated else ""}'
                f'{"" if self.summary_found else ", no summary (scanned)"}')
        return text + ''.join(f'\n  - {p}' for p in self.problems)


@dataclass
class Segment:
    """Records to read: a ``chunk``, a chunk ``cut`` by the end of the file, or ``loose`` records
    outside chunks. File offsets; the messages' log times, ns."""

    kind: str
    offset: int
    end: int
    start_ns: int
    end_ns: int
    channels: frozenset[int] | None = None   # channel ids of its messages, None if unknown
    count: int | None = None                 # its messages, None if unknown
    verified: bool = False                   # read back intact


@dataclass
class Scan:
    """What a scan of the data section found."""

    segments: list[Segment] = field(default_factory=list)
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)   # messages kept per channel id


def _chunk_head(buf: Any, pos: int, size: int) -> tuple[int, int] | None:
    """``(data_start, declared_end)`` if a self-consistent chunk header starts at ``pos``, else
    None. O(1), cheapest tests first: resynchronisation tries it at every candidate byte."""
    if pos + 9 + _CHUNK_FIXED.size > size or buf[pos] != Opcode.CHUNK:
        return None
    length = _PREFIX.unpack_from(buf, pos)[1]
    t0, t1, usize, _, name_len = _CHUNK_FIXED.unpack_from(buf, pos + 9)
    name = _COMPRESSIONS.get(name_len)
    if length > 2 * _MAX_CHUNK_SIZE or name is None or t0 > t1 or usize > _MAX_CHUNK_SIZE:
        return None
    name_at = pos + 9 + _CHUNK_FIXED.size
    data_start = name_at + name_len + 8
    if data_start > size or bytes(buf[name_at:name_at + name_len]) != name or \
            struct.unpack_from('<Q', buf, data_start - 8)[0] != pos + 9 + length - data_start:
        return None
    return data_start, pos + 9 + length


def _records(data: bytes) -> list[Any]:
    """Schemas, channels and messages of uncompressed records (the library's parsers)."""
    return breakup_chunk(Chunk(compression='', data=data, message_start_time=0,
                               message_end_time=0, uncompressed_crc=0,
                               uncompressed_size=len(data)))


def _chunk_records(buf: Any, pos: int, end: int) -> list[Any]:
    """Records of the chunk record at ``buf[pos:end]``; :class:`Damaged` if its header does not
    agree with itself and ``end``, or it does not decompress, fails its CRC (when it has one) or
    does not parse."""
    head = _chunk_head(buf, pos, end)
    if head is None or head[1] != end:
        raise Damaged('chunk header fields disagree')
    try:
        chunk = Chunk.read(ReadDataStream(io.BytesIO(buf[pos + 9:end])))
        return breakup_chunk(chunk, validate_crc=True)
    except Exception as exc:  # noqa: BLE001 - the codecs and parsers raise many unrelated types
        raise Damaged(f'chunk does not decode ({type(exc).__name__}: {exc})') from None


def _cut_chunk_records(buf: Any, pos: int, size: int) -> list[Any]:
    """The complete records of a chunk cut by the end of the file at ``size``: its compressed
    prefix decompressed as far as it goes (unchecked: the CRC covers the whole chunk)."""
    head = _chunk_head(buf, pos, size)
    if head is None or head[1] <= size:
        raise Damaged('no consistent chunk header before the end of the file')
    name, raw = bytes(buf[pos + 9 + _CHUNK_FIXED.size:head[0] - 8]), bytes(buf[head[0]:size])
    try:
        if name == b'zstd':
            import zstandard
            raw = zstandard.ZstdDecompressor().decompressobj().decompress(raw)
        elif name == b'lz4':
            import lz4.frame
            raw = lz4.frame.LZ4FrameDecompressor().decompress(raw)
        complete = 0
        while complete + 9 <= len(raw) and complete + 9 + _PREFIX.unpack_from(
                raw, complete)[1] <= len(raw):
            complete += 9 + _PREFIX.unpack_from(raw, complete)[1]
        return _records(raw[:complete])
    except Exception as exc:  # noqa: BLE001 - any codec or parser failure: nothing to salvage
        raise Damaged(f'cut chunk does not decode ({type(exc).__name__}: {exc})') from None


def segment_records(buf: Any, seg: Segment) -> list[Any]:
    """Records of one segment, decoded (and chunks checked) anew each time; :class:`Damaged`."""
    if seg.kind == 'chunk':
        return _chunk_records(buf, seg.offset, seg.end)
    if seg.kind == 'cut':
        return _cut_chunk_records(buf, seg.offset, seg.end)
    return _records(bytes(buf[seg.offset:seg.end]))


class _Scanner:
    """One pass over the data section; see :func:`scan`."""

    def __init__(self, buf: Any, size: int, start: int, report: RecoveryReport) -> None:
        self.buf, self.size, self.rep, self.out = buf, size, report, Scan()
        # Resynchronisation never looks before the floor, where every chunk header has been
        # tried; the floor only moves forward, which keeps the scan linear in the file size.
        self.floor = start
        self.read_bytes = 0
        self.damage_at: list[int] = []     # offsets where bytes were skipped

    def keep(self, kind: str, pos: int, end: int, records: list[Any]) -> None:
        msgs = [r for r in records if isinstance(r, Message)]
        for r in records:
            if isinstance(r, Schema):
                self.out.schemas.setdefault(r.id, r)
            elif isinstance(r, Channel):
                self.out.channels.setdefault(r.id, r)
        for m in msgs:
            self.out.counts[m.channel_id] = self.out.counts.get(m.channel_id, 0) + 1
        times = [m.log_time for m in msgs] or [0]
        ids = frozenset(m.channel_id for m in msgs)
        segs = self.out.segments
        if kind == 'loose' and segs and segs[-1].kind == 'loose' and segs[-1].end == pos:
            last = segs[-1]              # one segment per run of loose records, begun by a message
            last.end, last.count = end, (last.count or 0) + len(msgs)
            if msgs:
                last.start_ns, last.end_ns = min(last.start_ns, *times), max(last.end_ns, *times)
                last.channels = (last.channels or frozenset()) | ids
        elif msgs or kind != 'loose':
            segs.append(Segment(kind, pos, end, min(times), max(times), ids, len(msgs),
                                kind == 'chunk'))
        self.read_bytes += (end - pos) * (kind != 'cut')

    def damage(self, pos: int, why: str) -> int:
        """Note damage at ``pos``; the offset of the next chunk header to try (or the size)."""
        self.damage_at.append(pos)
        nxt = self.buf.find(b'\x06', self.floor, self.size)
        while nxt >= 0 and _chunk_head(self.buf, nxt, self.size) is None:
            nxt = self.buf.find(b'\x06', nxt + 1, self.size)
        nxt = self.size if nxt < 0 else nxt
        self.floor = nxt + 1
        self.rep.problems.append(f'damaged data at {pos} ({why}); next intact chunk tried at '
                                 f'{"the end of the file" if nxt >= self.size else nxt}')
        return nxt

    def step(self, op: int, pos: int, end: int) -> None:
        """Read the in-bounds record at ``pos``; raises on damage."""
        if op == Opcode.CHUNK:
            self.floor = max(self.floor, pos + 1)
            self.keep('chunk', pos, end, _chunk_records(self.buf, pos, end))
            self.floor = end
        elif op in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
            self.keep('loose', pos, end, _records(bytes(self.buf[pos:end])))
        elif op in _KNOWN:
            self.read_bytes += end - pos
        else:
            raise Damaged(f'unknown opcode 0x{op:02x}')

    def run(self, pos: int) -> bool:
        """Scan from ``pos``; whether the data section's end (``DataEnd``) was reached."""
        buf, size, rep, start = self.buf, self.size, self.rep, pos
        reached_end = False
        while pos < size:
            if pos + 9 > size:
                rep.truncated = True
                rep.problems.append(f'file ends inside a record prefix at {pos}')
                break
            op, length = _PREFIX.unpack_from(buf, pos)
            end = pos + 9 + length
            if op == Opcode.DATA_END and end <= size:
                reached_end = True
                break
            if end > size and _chunk_head(buf, pos, size) is not None:
                rep.truncated = True     # a chunk whose header agrees with itself, cut short
                try:
                    self.keep('cut', pos, size, _cut_chunk_records(buf, pos, size))
                    rep.problems.append(f'file ends inside a chunk at {pos}; its '
                                        f'{self.out.segments[-1].count} complete messages kept')
                except Damaged as exc:
                    rep.problems.append(f'file ends inside a chunk at {pos} ({exc})')
                pos = size
                break
            try:
                if end > size:           # cut, or a damaged length: is there a chunk after it?
                    raise Damaged('record runs past the end of the file')
                self.step(op, pos, end)
                pos = end
            except Exception as exc:  # noqa: BLE001 - Damaged, or a library parser on bad bytes
                why = str(exc) if isinstance(exc, Damaged) else f'{type(exc).__name__}: {exc}'
                pos = self.damage(pos, why)
                rep.truncated |= end > size and pos >= size
        rep.bytes_skipped += max(0, pos - start - self.read_bytes)
        return reached_end

    def gaps(self, reached_end: bool) -> list[Range]:
        """Log-time intervals between the intact segments on either side of each damage (and
        after the last one when the data section's end was not reached)."""
        segs = self.out.segments
        kept = [s for s in segs if s.count]
        ends = self.damage_at + ([] if reached_end else [segs[-1].end if segs else 0])
        return [(max((s.end_ns for s in kept if s.end <= pos), default=None),
                 min((s.start_ns for s in kept if s.offset > pos), default=None)) for pos in ends]


def scan(buf: Any, start: int, size: int, report: RecoveryReport) -> Scan:
    """Read ``buf[start:size]`` record by record up to the data section's end, keeping every
    intact chunk and skipping damaged bytes; what that cost goes into ``report``."""
    scanner = _Scanner(buf, size, start, report)
    reached_end = scanner.run(start)
    segs = scanner.out.segments
    report.chunks_read = sum(s.kind == 'chunk' for s in segs)
    report.chunks_skipped += len(scanner.damage_at) + sum(s.kind == 'cut' for s in segs)
    if scanner.damage_at or report.truncated or not reached_end:
        report.lose(scanner.gaps(reached_end), None)
    return scanner.out

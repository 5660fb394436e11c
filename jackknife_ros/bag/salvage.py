"""What the ``mcap`` library does not do: read a damaged file chunk by chunk.

``mcap.reader`` reads intact files and stops at the first damaged record. Here every chunk is
checked on its own (decompression and CRC by the library's ``breakup_chunk``), so one bad chunk
costs that chunk only; after damage the next intact chunk is found in linear time; and a chunk cut
by the end of the file (a killed recorder) gives up the complete messages it holds. Records are
parsed by the library's record classes; this module only frames them. Internal to the bag module.
"""
from __future__ import annotations

import io
import struct
from dataclasses import dataclass, field
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk

_PREFIX = struct.Struct('<BQ')              # opcode, record length
_CHUNK_FIXED = struct.Struct('<QQQII')      # start, end, uncompressed size, crc, name length
_RECORDS_LEN = struct.Struct('<Q')
_KNOWN = frozenset(int(op) for op in Opcode)
_COMPRESSIONS = {0: b'', 3: b'lz4', 4: b'zstd'}
#: Larger uncompressed sizes are taken as a damaged size field (writers use kB to a few MB).
_MAX_CHUNK_SIZE = 1 << 32


class Damaged(ValueError):
    """A record does not decode within its bounds (internal; the reader reports it)."""


@dataclass
class Segment:
    """A run of records to read: a chunk, a chunk cut by the end of the file, or records outside
    chunks (``loose``). Offsets are file positions; times are the messages' log times, ns."""

    kind: str                                # 'chunk' | 'cut' | 'loose'
    offset: int
    end: int
    start_ns: int
    end_ns: int
    channels: frozenset[int] | None = None   # channel ids of its messages, None if unknown
    count: int | None = None                 # messages in it, None if unknown
    verified: bool = False                   # decompressed and CRC-checked


@dataclass
class Scan:
    """What a record-by-record scan of the data section found."""

    segments: list[Segment] = field(default_factory=list)
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)   # messages kept per channel id
    problems: list[str] = field(default_factory=list)
    damage_at: list[int] = field(default_factory=list)   # file offsets where data was skipped
    bytes_skipped: int = 0
    truncated: bool = False      # the file ends inside a record
    reached_end: bool = False    # the data section's end (DataEnd or footer) was read


def _chunk_head(buf: Any, pos: int, size: int) -> tuple[int, int, int, int] | None:
    """``(start_ns, end_ns, data_start, declared_end)`` if a plausible chunk header starts at
    ``pos``, else None. O(1), cheapest tests first: resynchronisation tries every candidate byte."""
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
            _RECORDS_LEN.unpack_from(buf, data_start - 8)[0] != pos + 9 + length - data_start:
        return None
    return t0, t1, data_start, pos + 9 + length


def _records(data: bytes) -> list[Any]:
    """Schemas, channels and messages in a run of uncompressed records (library parsers)."""
    return breakup_chunk(Chunk(compression='', data=data, message_start_time=0,
                               message_end_time=0, uncompressed_crc=0,
                               uncompressed_size=len(data)))


def chunk_records(buf: Any, pos: int, end: int) -> list[Any]:
    """Records of the intact chunk record at ``buf[pos:end]``; :class:`Damaged` if it does not
    decompress, fails its CRC (when the writer stored one) or does not parse."""
    try:
        chunk = Chunk.read(ReadDataStream(io.BytesIO(buf[pos + 9:end])))
        if len(chunk.data) + 9 + _CHUNK_FIXED.size + len(chunk.compression) + 8 != end - pos:
            raise Damaged('chunk length fields disagree')
        if chunk.uncompressed_size > _MAX_CHUNK_SIZE:
            raise Damaged(f'chunk claims {chunk.uncompressed_size} uncompressed bytes')
        return breakup_chunk(chunk, validate_crc=True)
    except Damaged:
        raise
    except Exception as exc:  # noqa: BLE001 - the codecs and parsers raise many unrelated types
        raise Damaged(f'chunk does not decode ({type(exc).__name__}: {exc})') from None


def cut_chunk_records(buf: Any, pos: int, size: int) -> list[Any]:
    """The complete records of a chunk whose record is cut by the end of the file at ``size``:
    the compressed prefix is decompressed as far as it goes (the CRC covers the whole chunk, so
    what is kept is unchecked). :class:`Damaged` if the cut header is not consistent."""
    head = _chunk_head(buf, pos, size)
    if head is None or head[3] <= size:
        raise Damaged('no consistent chunk header before the end of the file')
    name = bytes(buf[pos + 9 + _CHUNK_FIXED.size:head[2] - 8])
    raw = bytes(buf[head[2]:size])
    try:
        if name == b'zstd':
            import zstandard
            data = zstandard.ZstdDecompressor().decompressobj().decompress(raw)
        elif name == b'lz4':
            import lz4.frame
            data = lz4.frame.LZ4FrameDecompressor().decompress(raw)
        else:
            data = raw
    except Exception as exc:  # noqa: BLE001 - any codec failure: nothing to salvage
        raise Damaged(f'cut chunk does not decompress ({exc})') from None
    complete = 0
    while complete + 9 <= len(data):
        nxt = complete + 9 + _PREFIX.unpack_from(data, complete)[1]
        if nxt > len(data):
            break
        complete = nxt
    try:
        return _records(data[:complete])
    except Exception as exc:  # noqa: BLE001 - damaged records inside the cut chunk
        raise Damaged(f'cut chunk records do not parse ({exc})') from None


def segment_records(buf: Any, seg: Segment) -> list[Any]:
    """Records of one segment (decoded anew each time; chunks are verified again)."""
    if seg.kind == 'chunk':
        return chunk_records(buf, seg.offset, seg.end)
    if seg.kind == 'cut':
        return cut_chunk_records(buf, seg.offset, seg.end)
    return _records(bytes(buf[seg.offset:seg.end]))


def _message_span(records: list[Any]) -> tuple[int, int, frozenset[int], int]:
    times = [r.log_time for r in records if isinstance(r, Message)]
    ids = frozenset(r.channel_id for r in records if isinstance(r, Message))
    return (min(times, default=0), max(times, default=0), ids, len(times))


class _Scanner:
    """One pass over the data section; see :func:`scan`."""

    def __init__(self, buf: Any, size: int) -> None:
        self.buf, self.size, self.out = buf, size, Scan()
        # Resynchronisation never looks before the floor: every chunk header before it has been
        # tried already. It only moves forward, which keeps the whole scan linear in the size.
        self.floor = 0
        self.read_bytes = 0

    def keep(self, kind: str, pos: int, end: int, records: list[Any], verified: bool) -> None:
        counts = self.out.counts
        for r in records:
            if isinstance(r, Message):
                counts[r.channel_id] = counts.get(r.channel_id, 0) + 1
            elif isinstance(r, Schema):
                self.out.schemas.setdefault(r.id, r)
            elif isinstance(r, Channel):
                self.out.channels.setdefault(r.id, r)
        t0, t1, ids, n = _message_span(records)
        segs = self.out.segments
        if kind == 'loose' and segs and segs[-1].kind == 'loose' and segs[-1].end == pos:
            last = segs[-1]
            if n:
                last.start_ns = min(last.start_ns, t0) if last.count else t0
                last.end_ns = max(last.end_ns, t1)
            last.end, last.count = end, (last.count or 0) + n
            last.channels = (last.channels or frozenset()) | ids
        elif n or kind != 'loose':
            segs.append(Segment(kind, pos, end, t0, t1, ids, n, verified))
        if kind != 'cut':
            self.read_bytes += end - pos

    def damage(self, pos: int, why: str) -> int:
        """Record damage at ``pos``; the offset of the next chunk header to try (or the size)."""
        self.out.damage_at.append(pos)
        nxt = self.buf.find(b'\x06', self.floor, self.size)
        while 0 <= nxt and _chunk_head(self.buf, nxt, self.size) is None:
            nxt = self.buf.find(b'\x06', nxt + 1, self.size)
        nxt = self.size if nxt < 0 else nxt
        self.floor = nxt + 1
        where = 'the end of the file' if nxt >= self.size else str(nxt)
        self.out.problems.append(f'damaged data at {pos} ({why}); next intact chunk tried at '
                                 f'{where}')
        return nxt

    def cut(self, pos: int) -> None:
        """The file ends inside the chunk at ``pos``: keep its complete messages."""
        self.out.truncated = True
        try:
            records = cut_chunk_records(self.buf, pos, self.size)
        except Damaged as exc:
            self.out.problems.append(f'file ends inside a chunk at {pos} ({exc})')
            return
        self.keep('cut', pos, self.size, records, False)
        self.out.problems.append(f'file ends inside a chunk at {pos}; its '
                                 f'{self.out.segments[-1].count} complete messages kept')

    def step(self, op: int, pos: int, end: int) -> None:
        """Read the in-bounds record at ``pos``; raises on damage."""
        buf, out = self.buf, self.out
        if op == Opcode.CHUNK:
            self.floor = max(self.floor, pos + 1)
            self.keep('chunk', pos, end, chunk_records(buf, pos, end), True)
            self.floor = end
        elif op in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
            self.keep('loose', pos, end, _records(bytes(buf[pos:end])), False)
        elif op in _KNOWN:
            self.read_bytes += end - pos
        else:
            raise Damaged(f'unknown opcode 0x{op:02x}')

    def run(self, start: int) -> Scan:
        buf, size, out = self.buf, self.size, self.out
        self.floor = pos = start
        while pos < size:
            if pos + 9 > size:
                out.truncated = True
                out.problems.append(f'file ends inside a record prefix at {pos}')
                break
            op, length = _PREFIX.unpack_from(buf, pos)
            end = pos + 9 + length
            if op in (Opcode.DATA_END, Opcode.FOOTER) and end <= size:
                out.reached_end = True
                break
            if end > size:
                # A chunk whose header agrees with itself was cut by the end of the file; other
                # records may be cut too, or carry a damaged length: look for a chunk after it.
                if _chunk_head(buf, pos, size) is not None:
                    self.cut(pos)
                    pos = size
                    break
                pos = self.damage(pos, 'record runs past the end of the file')
                out.truncated |= pos >= size
                continue
            try:
                self.step(op, pos, end)
            except Exception as exc:  # noqa: BLE001 - Damaged, or a library parser on bad bytes
                why = str(exc) if isinstance(exc, Damaged) else f'{type(exc).__name__}: {exc}'
                pos = self.damage(pos, why)
                continue
            pos = end
        out.bytes_skipped = max(0, pos - start - self.read_bytes)
        return out


def scan(buf: Any, start: int, size: int) -> Scan:
    """Read ``buf[start:size]`` (the data section onwards) record by record, keeping every
    intact chunk and skipping damaged bytes; stops at the data section's end."""
    return _Scanner(buf, size).run(start)

"""What the ``mcap`` library does not do: read a damaged file chunk by chunk.

``mcap.reader`` stops at the first damaged record. Here each chunk is checked on its own (the
library's ``breakup_chunk`` decompresses it and checks its CRC), so a bad chunk costs that chunk
only; after damage the next intact chunk is found in linear time; and a chunk cut by the end of the
file (a killed recorder) gives up its complete messages. The library parses the records; this
module frames them. Internal to the bag module.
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
_CHUNK_FIXED = struct.Struct('<QQQII')      # start, end, uncompressed size, CRC, name length
_KNOWN = frozenset(int(op) for op in Opcode)
_COMPRESSIONS = {0: b'', 3: b'lz4', 4: b'zstd'}
#: A larger uncompressed size is taken as a damaged field (writers use kB to a few MB).
_MAX_CHUNK_SIZE = 1 << 32


class Damaged(ValueError):
    """A record does not decode within its bounds (the reader reports it)."""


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
    problems: list[str] = field(default_factory=list)
    damage_at: list[int] = field(default_factory=list)     # offsets where bytes were skipped
    bytes_skipped: int = 0
    truncated: bool = False      # the file ends inside a record
    reached_end: bool = False    # the data section's end (DataEnd) was read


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


def chunk_records(buf: Any, pos: int, end: int) -> list[Any]:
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


def cut_chunk_records(buf: Any, pos: int, size: int) -> list[Any]:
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
    """Records of one segment, decoded (and chunks checked) anew each time."""
    if seg.kind == 'chunk':
        return chunk_records(buf, seg.offset, seg.end)
    if seg.kind == 'cut':
        return cut_chunk_records(buf, seg.offset, seg.end)
    return _records(bytes(buf[seg.offset:seg.end]))


class _Scanner:
    """One pass over the data section; see :func:`scan`."""

    def __init__(self, buf: Any, size: int, start: int) -> None:
        self.buf, self.size, self.out = buf, size, Scan()
        # Resynchronisation never looks before the floor, where every chunk header has been
        # tried; the floor only moves forward, which keeps the scan linear in the file size.
        self.floor = start
        self.read_bytes = 0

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
        seg = Segment(kind, pos, end, min(times), max(times),
                      frozenset(m.channel_id for m in msgs), len(msgs), kind == 'chunk')
        segs = self.out.segments
        if kind == 'loose' and segs and segs[-1].kind == 'loose' and segs[-1].end == pos:
            last = segs[-1]              # one segment per run of loose records
            if msgs:
                last.start_ns = min(last.start_ns, seg.start_ns) if last.count else seg.start_ns
                last.end_ns = max(last.end_ns, seg.end_ns)
            last.end, last.count = end, (last.count or 0) + len(msgs)
            last.channels = (last.channels or frozenset()) | seg.channels  # type: ignore[operator]
        elif msgs or kind != 'loose':
            segs.append(seg)
        self.read_bytes += (end - pos) * (kind != 'cut')

    def damage(self, pos: int, why: str) -> int:
        """Note damage at ``pos``; the offset of the next chunk header to try (or the size)."""
        self.out.damage_at.append(pos)
        nxt = self.buf.find(b'\x06', self.floor, self.size)
        while nxt >= 0 and _chunk_head(self.buf, nxt, self.size) is None:
            nxt = self.buf.find(b'\x06', nxt + 1, self.size)
        nxt = self.size if nxt < 0 else nxt
        self.floor = nxt + 1
        self.out.problems.append(f'damaged data at {pos} ({why}); next intact chunk tried at '
                                 f'{"the end of the file" if nxt >= self.size else nxt}')
        return nxt

    def step(self, op: int, pos: int, end: int) -> None:
        """Read the in-bounds record at ``pos``; raises on damage."""
        if op == Opcode.CHUNK:
            self.floor = max(self.floor, pos + 1)
            self.keep('chunk', pos, end, chunk_records(self.buf, pos, end))
            self.floor = end
        elif op in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
            self.keep('loose', pos, end, _records(bytes(self.buf[pos:end])))
        elif op in _KNOWN:
            self.read_bytes += end - pos
        else:
            raise Damaged(f'unknown opcode 0x{op:02x}')

    def run(self, pos: int) -> Scan:
        buf, size, out, start = self.buf, self.size, self.out, pos
        while pos < size:
            if pos + 9 > size:
                out.truncated = True
                out.problems.append(f'file ends inside a record prefix at {pos}')
                break
            op, length = _PREFIX.unpack_from(buf, pos)
            end = pos + 9 + length
            if op == Opcode.DATA_END and end <= size:
                out.reached_end = True
                break
            if end > size and _chunk_head(buf, pos, size) is not None:
                out.truncated = True     # a chunk whose header agrees with itself, cut short
                try:
                    self.keep('cut', pos, size, cut_chunk_records(buf, pos, size))
                    out.problems.append(f'file ends inside a chunk at {pos}; its '
                                        f'{out.segments[-1].count} complete messages kept')
                except Damaged as exc:
                    out.problems.append(f'file ends inside a chunk at {pos} ({exc})')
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
                out.truncated |= end > size and pos >= size
        out.bytes_skipped = max(0, pos - start - self.read_bytes)
        return out


def scan(buf: Any, start: int, size: int) -> Scan:
    """Read ``buf[start:size]`` record by record up to the data section's end, keeping every
    intact chunk and skipping damaged bytes."""
    return _Scanner(buf, size, start).run(start)

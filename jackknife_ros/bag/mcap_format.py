"""MCAP records (spec: mcap.dev/spec, format version 0): encoding for the writer, bounds-checked
decoding for the reader. Internal to the bag module.

Every parser takes ``(buf, start, end)`` over a bytes-like buffer (``bytes``, ``mmap``) and raises
:class:`Malformed` instead of reading past ``end``, so that damaged input can never crash a reader
or make it loop.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from typing import Any

MAGIC = b'\x89MCAP0\r\n'

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F
KNOWN_OPCODES = frozenset(range(OP_HEADER, OP_DATA_END + 1))

RECORD_PREFIX = struct.Struct('<BQ')            # opcode, content length
MESSAGE_FIXED = struct.Struct('<HIQQ')          # channel id, sequence, log time, publish time
MESSAGE_PREFIX = struct.Struct('<BQHIQQ')       # record prefix + MESSAGE_FIXED
CHUNK_TIMES = struct.Struct('<QQQI')            # start, end, uncompressed size, uncompressed crc
FOOTER_LEN = 1 + 8 + 20                         # footer record incl. prefix
COMPRESSIONS = ('', 'zstd', 'lz4')
#: Larger chunks are taken as a damaged size field (writers use kB to a few MB).
MAX_CHUNK_SIZE = 1 << 32

_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_ID_OFFSET = struct.Struct('<HQ')
_TIME_OFFSET = struct.Struct('<QQ')


class Malformed(ValueError):
    """A record does not parse within its bounds (internal; the reader turns it into a report)."""


# ---------------------------------------------------------------------------------- encoding --

def pack_string(value: str) -> bytes:
    raw = value.encode('utf-8')
    return _U32.pack(len(raw)) + raw


def pack_str_map(mapping: dict[str, str]) -> bytes:
    body = b''.join(pack_string(k) + pack_string(v) for k, v in sorted(mapping.items()))
    return _U32.pack(len(body)) + body


def record(opcode: int, body: bytes) -> bytes:
    return RECORD_PREFIX.pack(opcode, len(body)) + body


def header_record(profile: str, library: str) -> bytes:
    return record(OP_HEADER, pack_string(profile) + pack_string(library))


def schema_record(schema_id: int, name: str, encoding: str, data: bytes) -> bytes:
    return record(OP_SCHEMA, _U16.pack(schema_id) + pack_string(name) + pack_string(encoding)
                  + _U32.pack(len(data)) + data)


def channel_record(channel_id: int, schema_id: int, topic: str, message_encoding: str,
                   metadata: dict[str, str]) -> bytes:
    return record(OP_CHANNEL, _U16.pack(channel_id) + _U16.pack(schema_id) + pack_string(topic)
                  + pack_string(message_encoding) + pack_str_map(metadata))


def chunk_record(start: int, end: int, uncompressed: bytes, compression: str,
                 compressed: bytes) -> bytes:
    body = (CHUNK_TIMES.pack(start, end, len(uncompressed), zlib.crc32(uncompressed))
            + pack_string(compression) + _U64.pack(len(compressed)))
    return RECORD_PREFIX.pack(OP_CHUNK, len(body) + len(compressed)) + body + compressed


def message_index_record(channel_id: int, entries: bytes) -> bytes:
    """``entries``: packed little-endian (log_time u64, offset u64) pairs."""
    return record(OP_MESSAGE_INDEX, _U16.pack(channel_id) + _U32.pack(len(entries)) + entries)


def chunk_index_record(start: int, end: int, chunk_offset: int, chunk_length: int,
                       index_offsets: dict[int, int], index_length: int, compression: str,
                       compressed_size: int, uncompressed_size: int) -> bytes:
    offsets = b''.join(_ID_OFFSET.pack(k, v) for k, v in sorted(index_offsets.items()))
    return record(OP_CHUNK_INDEX,
                  struct.pack('<QQQQ', start, end, chunk_offset, chunk_length)
                  + _U32.pack(len(offsets)) + offsets + _U64.pack(index_length)
                  + pack_string(compression) + struct.pack('<QQ', compressed_size,
                                                           uncompressed_size))


def statistics_record(message_count: int, schema_count: int, channel_count: int,
                      metadata_count: int, chunk_count: int, start: int, end: int,
                      channel_counts: dict[int, int]) -> bytes:
    counts = b''.join(_ID_OFFSET.pack(k, v) for k, v in sorted(channel_counts.items()))
    return record(OP_STATISTICS,
                  struct.pack('<QHIIIIQQ', message_count, schema_count, channel_count, 0,
                              metadata_count, chunk_count, start, end)
                  + _U32.pack(len(counts)) + counts)


def metadata_record(name: str, mapping: dict[str, str]) -> bytes:
    return record(OP_METADATA, pack_string(name) + pack_str_map(mapping))


def metadata_index_record(offset: int, length: int, name: str) -> bytes:
    return record(OP_METADATA_INDEX, struct.pack('<QQ', offset, length) + pack_string(name))


def summary_offset_record(opcode: int, start: int, length: int) -> bytes:
    return record(OP_SUMMARY_OFFSET, struct.pack('<BQQ', opcode, start, length))


def data_end_record(crc: int = 0) -> bytes:
    return record(OP_DATA_END, _U32.pack(crc))


def footer_record(summary_start: int, summary_offset_start: int, summary_crc: int) -> bytes:
    return record(OP_FOOTER, struct.pack('<QQI', summary_start, summary_offset_start,
                                         summary_crc))


# ---------------------------------------------------------------------------------- decoding --

@dataclass
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class ChunkHeader:
    start: int
    end: int
    uncompressed_size: int
    uncompressed_crc: int
    compression: str
    data_start: int     # absolute position of the compressed records in the buffer
    data_len: int


@dataclass
class ChunkIndex:
    start: int
    end: int
    chunk_offset: int
    chunk_length: int
    index_offsets: dict[int, int]
    index_length: int
    compression: str
    compressed_size: int
    uncompressed_size: int


@dataclass
class Statistics:
    message_count: int
    schema_count: int
    channel_count: int
    attachment_count: int
    metadata_count: int
    chunk_count: int
    start: int
    end: int
    channel_counts: dict[int, int] = field(default_factory=dict)


class _Cursor:
    """Sequential bounds-checked reads over ``buf[pos:end]``."""

    __slots__ = ('buf', 'pos', 'end')

    def __init__(self, buf: Any, pos: int, end: int) -> None:
        self.buf, self.pos, self.end = buf, pos, end

    def _take(self, n: int) -> int:
        p = self.pos
        if n < 0 or p + n > self.end:
            raise Malformed(f'field of {n} bytes at {p} runs past the record end {self.end}')
        self.pos = p + n
        return p

    def u8(self) -> int:
        return self.buf[self._take(1)]

    def u16(self) -> int:
        return _U16.unpack_from(self.buf, self._take(2))[0]

    def u32(self) -> int:
        return _U32.unpack_from(self.buf, self._take(4))[0]

    def u64(self) -> int:
        return _U64.unpack_from(self.buf, self._take(8))[0]

    def raw(self, n: int) -> bytes:
        p = self._take(n)
        return bytes(self.buf[p:p + n])

    def string(self) -> str:
        try:
            return self.raw(self.u32()).decode('utf-8')
        except UnicodeDecodeError as exc:
            raise Malformed(f'string is not UTF-8: {exc}') from None

    def str_map(self) -> dict[str, str]:
        n = self.u32()
        sub = _Cursor(self.buf, self._take(n), self.pos)
        out: dict[str, str] = {}
        while sub.pos < sub.end:
            key = sub.string()
            out[key] = sub.string()
        return out

    def pairs(self, fmt: struct.Struct) -> list[tuple[int, int]]:
        n = self.u32()
        if n % fmt.size:
            raise Malformed(f'map of {n} bytes is not a whole number of {fmt.size}-byte entries')
        p = self._take(n)
        return [fmt.unpack_from(self.buf, p + i) for i in range(0, n, fmt.size)]


def record_at(buf: Any, pos: int, end: int) -> tuple[int, int, int]:
    """``(opcode, body_start, body_end)`` of the record at ``pos``; :class:`Malformed` if cut."""
    if pos + 9 > end:
        raise Malformed(f'record prefix at {pos} cut by the end at {end}')
    op, length = RECORD_PREFIX.unpack_from(buf, pos)
    body = pos + 9
    if length > end - body:
        raise Malformed(f'record (opcode 0x{op:02x}) at {pos} of {length} bytes runs past {end}')
    return op, body, body + length


def parse_header(buf: Any, start: int, end: int) -> tuple[str, str]:
    c = _Cursor(buf, start, end)
    return c.string(), c.string()


def parse_schema(buf: Any, start: int, end: int) -> Schema:
    c = _Cursor(buf, start, end)
    sid, name, enc = c.u16(), c.string(), c.string()
    return Schema(sid, name, enc, c.raw(c.u32()))


def parse_channel(buf: Any, start: int, end: int) -> Channel:
    c = _Cursor(buf, start, end)
    cid, sid, topic, enc = c.u16(), c.u16(), c.string(), c.string()
    return Channel(cid, sid, topic, enc, c.str_map())


def parse_chunk_head(buf: Any, start: int, limit: int) -> ChunkHeader:
    """A chunk's fixed fields, read within ``limit``; ``data_len`` as the record declares it."""
    c = _Cursor(buf, start, limit)
    t0, t1, size, crc = c.u64(), c.u64(), c.u64(), c.u32()
    n = c.u32()
    if n > 16:
        raise Malformed(f'chunk compression name of {n} bytes')
    compression = c.raw(n).decode('ascii', 'replace')
    data_len = c.u64()
    return ChunkHeader(t0, t1, size, crc, compression, c.pos, data_len)


def parse_chunk(buf: Any, start: int, end: int) -> ChunkHeader:
    head = parse_chunk_head(buf, start, end)
    if head.data_start + head.data_len != end:
        raise Malformed(f'chunk records length {head.data_len} does not fill the chunk record')
    return head


def parse_chunk_index(buf: Any, start: int, end: int) -> ChunkIndex:
    c = _Cursor(buf, start, end)
    t0, t1, off, length = c.u64(), c.u64(), c.u64(), c.u64()
    offsets = dict(c.pairs(_ID_OFFSET))
    index_length = c.u64()
    compression = c.string()
    return ChunkIndex(t0, t1, off, length, offsets, index_length, compression, c.u64(), c.u64())


def parse_statistics(buf: Any, start: int, end: int) -> Statistics:
    c = _Cursor(buf, start, end)
    values = (c.u64(), c.u16(), c.u32(), c.u32(), c.u32(), c.u32(), c.u64(), c.u64())
    return Statistics(*values, channel_counts=dict(c.pairs(_ID_OFFSET)))


def parse_metadata(buf: Any, start: int, end: int) -> tuple[str, dict[str, str]]:
    c = _Cursor(buf, start, end)
    return c.string(), c.str_map()


def parse_metadata_index(buf: Any, start: int, end: int) -> tuple[int, int, str]:
    c = _Cursor(buf, start, end)
    return c.u64(), c.u64(), c.string()


def parse_message_index(buf: Any, start: int, end: int) -> tuple[int, list[tuple[int, int]]]:
    c = _Cursor(buf, start, end)
    return c.u16(), c.pairs(_TIME_OFFSET)


def parse_footer(buf: Any, start: int, end: int) -> tuple[int, int, int]:
    c = _Cursor(buf, start, end)
    return c.u64(), c.u64(), c.u32()


def decompress(chunk: ChunkHeader, buf: Any, *, partial: bool = False) -> bytes:
    """The chunk's records, decompressed and (when the writer stored one) CRC-checked.

    With ``partial`` the compressed data may be cut short (a truncated file): whatever prefix
    decodes is returned, unchecked, since the CRC covers the whole chunk.
    """
    if chunk.uncompressed_size > MAX_CHUNK_SIZE:
        raise Malformed(f'chunk claims {chunk.uncompressed_size} uncompressed bytes')
    if chunk.compression == '' and chunk.uncompressed_size != chunk.data_len and not partial:
        raise Malformed('uncompressed chunk whose size fields disagree')
    raw = buf[chunk.data_start:chunk.data_start + chunk.data_len]
    try:
        if chunk.compression == '':
            out = bytes(raw)
        elif chunk.compression == 'zstd':
            import zstandard
            if partial:
                out = zstandard.ZstdDecompressor().decompressobj().decompress(bytes(raw))
            else:
                out = zstandard.ZstdDecompressor().decompress(
                    bytes(raw), max_output_size=chunk.uncompressed_size)
        elif chunk.compression == 'lz4':
            import lz4.frame
            if partial:
                out = lz4.frame.LZ4FrameDecompressor().decompress(bytes(raw))
            else:
                out = lz4.frame.decompress(bytes(raw))
        else:
            raise Malformed(f'unsupported chunk compression {chunk.compression!r}')
    except Malformed:
        raise
    except Exception as exc:  # noqa: BLE001 - any codec failure means a damaged chunk
        raise Malformed(f'{chunk.compression} decompression failed: {exc}') from None
    if partial:
        return out[:chunk.uncompressed_size]
    if len(out) != chunk.uncompressed_size:
        raise Malformed(f'chunk decompressed to {len(out)} bytes, header says '
                        f'{chunk.uncompressed_size}')
    if chunk.uncompressed_crc and zlib.crc32(out) != chunk.uncompressed_crc:
        raise Malformed('chunk CRC mismatch')
    return out

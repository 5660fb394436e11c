"""Damaged copies of a recorded bag (the sample jackknife run, recorded by ``mcap_recorder`` in the
node graph): cut at 10/50/90/99 %, 20 flipped bytes, a zeroed 4 KiB block, garbage appended.

Each copy keeps at least the messages of every chunk the damage did not touch, ``bag info`` does not
call it complete, and ``bag info``, ``replay`` and ``evaluate BAG`` exit with status 3 (partial)
naming the lost time ranges. One bad byte costs one chunk, at most 0.25 s of the recording."""
from __future__ import annotations

import io
import json
import random
from collections import Counter
from pathlib import Path

import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from jackknife_ros.bag import BagReader
from jackknife_ros.cli import EXIT_PARTIAL
from jackknife_ros.cli import main as cli_main

BAG = next((Path(__file__).resolve().parents[1] / 'bags'
            / 'bit-empty-mu030-tractoroff-drum-half-seed0').glob('*.mcap'))
ORIGINAL = BAG.read_bytes()
SIZE = len(ORIGINAL)


def _chunks() -> list[tuple[int, int, Counter]]:
    """(offset, end, messages) of every chunk of the intact bag, read with the mcap library."""
    with open(BAG, 'rb') as f:
        summary = make_reader(f).get_summary()
    topic = {cid: c.topic for cid, c in summary.channels.items()}
    out = []
    for ci in summary.chunk_indexes:
        start, end = ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length
        chunk = Chunk.read(ReadDataStream(io.BytesIO(ORIGINAL[start + 9:end])))
        out.append((start, end, Counter((topic[r.channel_id], r.log_time, r.data)
                                        for r in breakup_chunk(chunk) if isinstance(r, Message))))
    return out


CHUNKS = _chunks()


def _flip(n: int, seed: int) -> tuple[bytes, list[int]]:
    rng = random.Random(seed)
    data = bytearray(ORIGINAL)
    where = rng.sample(range(SIZE), n)
    for p in where:
        data[p] ^= 1 << rng.randrange(8)
    return bytes(data), where


def _damage(kind: str) -> tuple[bytes, list[tuple[int, int]]]:
    """The damaged copy and the byte ranges of the original it lost or altered."""
    if kind.startswith('cut'):
        cut = int(SIZE * int(kind[3:]) / 100)
        return ORIGINAL[:cut], [(cut, SIZE)]
    if kind == 'flip20':
        data, where = _flip(20, seed=2024)
        return data, [(p, p + 1) for p in where]
    if kind == 'zero4k':
        at = int(SIZE * 0.4)
        return ORIGINAL[:at] + bytes(4096) + ORIGINAL[at + 4096:], [(at, at + 4096)]
    assert kind == 'garbage'
    return ORIGINAL + random.Random(7).randbytes(4096), []


def _untouched_messages(touched: list[tuple[int, int]]) -> Counter:
    keep: Counter = Counter()
    for start, end, msgs in CHUNKS:
        if not any(a < end and start < b for a, b in touched):
            keep += msgs
    return keep


def _read_all(path: Path) -> tuple[Counter, BagReader]:
    with BagReader(path) as r:
        got = Counter((m.topic, m.log_time_ns, m.data) for m in r.messages())
        r.verify()
    return got, r


def _cli(capsys, *argv: str) -> tuple[int, dict]:
    status = cli_main([*argv, '--json'])
    return status, json.loads(capsys.readouterr().out)


KINDS = ['cut10', 'cut50', 'cut90', 'cut99', 'flip20', 'zero4k', 'garbage']


@pytest.fixture(scope='module')
def damaged(tmp_path_factory) -> dict[str, tuple[Path, list[tuple[int, int]]]]:
    out = {}
    for kind in KINDS:
        data, touched = _damage(kind)
        path = tmp_path_factory.mktemp(kind) / f'{kind}.mcap'
        path.write_bytes(data)
        out[kind] = (path, touched)
    return out


def test_the_recorded_bag_is_complete_and_its_chunks_span_at_most_a_quarter_second(capsys):
    status, info = _cli(capsys, 'bag', 'info', str(BAG))
    assert status == 0 and info['status'] == 'complete' and not info['partial']
    with open(BAG, 'rb') as f:
        spans = [c.message_end_time - c.message_start_time
                 for c in make_reader(f).get_summary().chunk_indexes]
    assert len(spans) > 20 and max(spans) <= 250_000_000
    # Without checking the chunks, an intact summary is only "unverified", never "complete".
    status, quick = _cli(capsys, 'bag', 'info', str(BAG), '--quick')
    assert status == 0 and quick['status'] == 'unverified'


@pytest.mark.parametrize('kind', KINDS)
def test_a_damaged_copy_keeps_every_untouched_chunk_and_says_partial(damaged, kind, capsys):
    path, touched = damaged[kind]
    got, reader = _read_all(path)
    want = _untouched_messages(touched)
    assert want and not want - got, f'{sum((want - got).values())} messages of intact chunks lost'
    # Whatever was read is what was recorded: damage never yields invented messages.
    assert not got - sum((m for _, _, m in CHUNKS), Counter())
    assert reader.recovery.partial and reader.recovery.status == 'partial'

    status, info = _cli(capsys, 'bag', 'info', str(path))
    assert status == EXIT_PARTIAL and info['status'] == 'partial' and info['partial']
    status, rep = _cli(capsys, 'replay', str(path), '--vehicle-model', 'empty')
    assert status == EXIT_PARTIAL and rep['partial'] is True
    lost = rep['lost_time_ranges_s']
    if sum(want.values()) < sum(sum(m.values()) for _, _, m in CHUNKS):
        assert lost, 'data was lost, so a lost time range must be named'
    for after, before in lost:
        assert after is None or before is None or after <= before


def test_evaluate_of_a_damaged_bag_exits_partial_and_names_the_lost_ranges(damaged, capsys):
    status, out = _cli(capsys, 'evaluate', str(damaged['zero4k'][0]))
    assert status == EXIT_PARTIAL and out['partial'] is True
    assert out['run']['lost_time_ranges_s'] and out['observer']
    status, intact = _cli(capsys, 'evaluate', str(BAG))
    assert status == 0 and intact['partial'] is False


def _chunk_data_byte(i: int) -> int:
    """An offset inside the compressed records of chunk ``i`` (past its header)."""
    start, end, _ = CHUNKS[i]
    return (start + 64 + end) // 2


@pytest.mark.parametrize('summary_kept', [True, False])
def test_one_bad_byte_costs_one_chunk_at_most_a_quarter_second(tmp_path, summary_kept):
    i = len(CHUNKS) // 2
    data = bytearray(ORIGINAL)
    data[_chunk_data_byte(i)] ^= 0x40
    if not summary_kept:         # as a killed recorder leaves it: no summary to lean on
        data = data[:CHUNKS[-1][1]]
    path = tmp_path / 'one_byte.mcap'
    path.write_bytes(bytes(data))
    got, reader = _read_all(path)
    lost = sum((m for _, _, m in CHUNKS), Counter()) - got
    assert lost == CHUNKS[i][2]
    times = sorted(t for _, t, _ in got)
    ((after, before),) = [r for r in reader.recovery.lost_ranges if r[1] is not None]
    lost_times = [t for _, t, _ in lost.elements()]
    assert (after is None or after <= min(lost_times)) and max(lost_times) <= before
    if summary_kept:             # the chunk index gives the chunk's own span
        assert before - after <= 250_000_000
    else:                        # bounded by the neighbouring chunks' messages
        assert after == max(t for t in times if t < min(lost_times))
        assert before == min(t for t in times if t > max(lost_times))


def test_a_long_damaged_run_is_skipped_up_to_the_next_intact_chunk(tmp_path):
    """512 KiB of chunk opcodes (every byte a candidate header) between two chunks; the reader
    finds the next chunk (in linear time: bench/bench_bag.py times it) and keeps everything."""
    start, end, _ = CHUNKS[3]
    path = tmp_path / 'run.mcap'
    path.write_bytes(ORIGINAL[:end] + b'\x06' * (512 * 1024) + ORIGINAL[end:])
    got, reader = _read_all(path)
    assert got == sum((m for _, _, m in CHUNKS), Counter())
    assert reader.recovery.partial and reader.recovery.bytes_skipped >= 512 * 1024


def test_channels_defined_in_a_damaged_chunk_come_from_the_damaged_summary(tmp_path):
    """The first chunk holds the channel records of the topics recorded from the start; with it
    and the summary both damaged, the other chunks' messages are still attributed to their
    topics (the summary's channel records parse, though its CRC fails)."""
    data = bytearray(ORIGINAL)
    data[_chunk_data_byte(0)] ^= 0x40
    data[SIZE - 8 - 29 - 1] ^= 0x01          # last byte of the summary, before the footer
    path = tmp_path / 'first_chunk_and_summary.mcap'
    path.write_bytes(bytes(data))
    got, reader = _read_all(path)
    assert got == sum((m for _, _, m in CHUNKS[1:]), Counter())
    assert any('taken from the damaged summary' in p for p in reader.recovery.problems)

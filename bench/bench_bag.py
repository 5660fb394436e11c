"""Cost of resynchronising after damage: a run of N KiB of damaged bytes between two chunks.

A file made of the sample jackknife bag's first two chunks with N KiB inserted between them and no
summary, so that the reader scans it and must find the second chunk after the run. Two kinds of
run: bytes 0x06 (every byte looks like the start of a chunk record: the worst case) and random
bytes. Reported per size: the CPU time (of this process, so that other load on the machine
matters less) to open the file and read its messages, the extra time over the same file without
the run measured in the same process, and the ratio of the extra time to that of the first size —
8 at 512 KiB against 64 KiB when resynchronisation is linear in the damaged length (64 if
quadratic). Prints a table and a JSON line; no assertions (tests never time anything).

    .venv/bin/python bench/bench_bag.py [--sizes 64 128 256 512] [--repeat 5]
"""
from __future__ import annotations

import argparse
import json
import random
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader

from jackknife_ros.bag import BagReader

BAG = next((Path(__file__).resolve().parents[1] / 'bags'
            / 'bit-empty-mu030-tractoroff-drum-half-seed0').glob('*.mcap'))


def _read_s(path: Path, repeat: int) -> float:
    def once() -> float:
        t0 = time.process_time()
        with BagReader(path) as r:
            sum(1 for _ in r.messages())
        return time.process_time() - t0
    return min(once() for _ in range(repeat))      # the least disturbed by other load


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--sizes', type=int, nargs='+', default=[64, 128, 256, 512], help='KiB')
    ap.add_argument('--repeat', type=int, default=5)
    args = ap.parse_args()
    data = BAG.read_bytes()
    with open(BAG, 'rb') as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    at = chunks[1].chunk_start_offset
    end = at + chunks[1].chunk_length
    rng = random.Random(1)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        base_path = Path(tmp) / 'base.mcap'
        base_path.write_bytes(data[:end])
        base = _read_s(base_path, args.repeat)
        for kind in ('0x06', 'random'):
            first = None
            for kib in args.sizes:
                run = b'\x06' * (kib * 1024) if kind == '0x06' else rng.randbytes(kib * 1024)
                path = Path(tmp) / f'{kind}_{kib}.mcap'
                path.write_bytes(data[:at] + run + data[at:end])
                total = _read_s(path, args.repeat)
                extra = max(total - base, 1e-9)
                first = first or extra
                rows.append({'run': kind, 'kib': kib, 'read_s': total, 'extra_s': extra,
                             'extra_vs_first': extra / first,
                             'linear_would_be': kib / args.sizes[0]})
    print(f'two chunks, no summary, no damage: {base * 1e3:.1f} ms CPU')
    print(f'{"run":7s} {"KiB":>5s} {"read ms":>8s} {"extra ms":>9s} {"extra ×":>8s} {"linear ×":>9s}')
    for r in rows:
        print(f'{r["run"]:7s} {r["kib"]:5d} {r["read_s"] * 1e3:8.1f} {r["extra_s"] * 1e3:9.1f} '
              f'{r["extra_vs_first"]:8.1f} {r["linear_would_be"]:9.1f}')
    print(json.dumps({'baseline_read_s': base, 'rows': rows}))


if __name__ == '__main__':
    main()

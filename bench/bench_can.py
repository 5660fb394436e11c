"""Cost of the J1939 layer per 10 ms control period, against plain cantools in the same run.

The frame set is everything the bus carries every 10 ms (can.md): 3 wheel-speed frames, brake
demand, 2 modulator commands, 5 applied-brake frames and VDC2 — 12 frames. Baselines: cantools
``Database.decode_message`` (scaled, choices) and ``Message.encode`` (scaled, padded) of the same
frames; ours adds screening, SI conversion, checksums, counters, health bookkeeping and the
dataclasses. Prints a table and a JSON line; no assertions (tests never time anything).

    .venv/bin/python bench/bench_can.py [--repeat 7] [--loops 300]
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from typing import Callable

from jackknife_ros.can.database import load_database
from jackknife_ros.can.decoder import J1939Decoder
from jackknife_ros.can.encoder import J1939Encoder
from jackknife_ros.can.groups import ModulatorMode
from jackknife_ros.can.ids import SA_TRACTOR_ABS, SA_TRAILER_ABS

PERIOD = 0.010  # s


def _our_encode(enc: J1939Encoder) -> list:
    return (enc.encode_wheel_speeds([20.0 + 0.1 * i for i in range(10)])
            + enc.encode_brake_demand(3.4e5, True)
            + enc.encode_modulator_command(SA_TRACTOR_ABS, [ModulatorMode.HOLD] * 4, [True] * 4)
            + enc.encode_modulator_command(SA_TRAILER_ABS, [ModulatorMode.DUMP] * 2, [True] * 2)
            + enc.encode_applied_brakes([3.0e5] * 10, [9000.0] * 10)
            + enc.encode_vdc2(0.8, 0.12, 1.9, -3.5))


def _time(fn: Callable[[], object], loops: int, repeat: int) -> float:
    """Median over ``repeat`` runs of the mean time of one call, s."""
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(loops):
            fn()
        runs.append((time.perf_counter() - t0) / loops)
    return statistics.median(runs)


def main() -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeat', type=int, default=7)
    ap.add_argument('--loops', type=int, default=300)
    args = ap.parse_args()

    database = load_database()
    db = database.db
    enc = J1939Encoder(database)
    frames = _our_encode(enc)
    raw = [(m.arbitration_id, bytes(m.data)) for m in frames]
    messages = [db.get_message_by_frame_id(i) for i, _ in raw]
    physical = [db.decode_message(i, d) for i, d in raw]   # what plain cantools would encode from

    def cantools_decode() -> None:
        for i, d in raw:
            db.decode_message(i, d)

    def cantools_encode() -> None:
        for m, values in zip(messages, physical):
            m.encode(values, padding=True)

    def cantools_both() -> None:
        for m, values, (i, _) in zip(messages, physical, raw):
            db.decode_message(i, m.encode(values, padding=True))

    t_now = [0.0]
    dec = J1939Decoder(database)

    def our_decode() -> None:
        # The same frames every call: step time by more than 3 periods so that the rolling
        # counter check restarts and the frames are decoded in full, not rejected as repeats.
        t_now[0] += 1.0
        for m in frames:
            dec.decode(m, t_now[0])

    enc_alone = J1939Encoder(database)  # its counters run ahead; keep them away from `dec`

    def our_encode() -> None:
        _our_encode(enc_alone)

    def our_both() -> None:
        t_now[0] += PERIOD
        for m in _our_encode(enc):
            dec.decode(m, t_now[0])

    rows = [
        ('cantools decode', _time(cantools_decode, args.loops, args.repeat)),
        ('j1939 decode', _time(our_decode, args.loops, args.repeat)),
        ('cantools encode', _time(cantools_encode, args.loops, args.repeat)),
        ('j1939 encode', _time(our_encode, args.loops, args.repeat)),
        ('cantools encode+decode', _time(cantools_both, args.loops, args.repeat)),
        ('j1939 encode+decode', _time(our_both, args.loops, args.repeat)),
    ]
    base = {'decode': rows[0][1], 'encode': rows[2][1], 'encode+decode': rows[4][1]}
    print(f'frame set: {len(frames)} frames per {PERIOD * 1e3:.0f} ms control period')
    print(f'{"path":26s} {"per period":>12s} {"per frame":>10s} {"vs cantools":>12s} '
          f'{"% of 10 ms":>10s}')
    result = {'frames_per_period': len(frames), 'rows': []}
    for name, t in rows:
        kind = name.split(' ', 1)[1]
        ratio = t / base[kind]
        print(f'{name:26s} {t * 1e6:10.1f} us {t / len(frames) * 1e6:7.2f} us {ratio:11.2f}x '
              f'{t / PERIOD * 100:9.2f}%')
        result['rows'].append({'path': name, 'seconds_per_period': t, 'ratio_vs_cantools': ratio})
    problems = dict(dec.health.problems)
    print(f'decoder problems during the run (expected none): {problems or "none"}')
    result['decoder_problems'] = problems
    print(json.dumps(result))
    return result


if __name__ == '__main__':
    main()

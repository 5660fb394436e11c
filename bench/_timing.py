"""Small timing helpers shared by the benchmark scripts (no test ever asserts on these numbers)."""
from __future__ import annotations

import json
import statistics
import time
from typing import Callable


def time_call(fn: Callable[[], object], repeat: int = 2000, warmup: int = 200) -> dict[str, float]:
    """Median, p99 and mean of single calls, in microseconds."""
    for _ in range(warmup):
        fn()
    samples = []
    clock = time.perf_counter_ns
    for _ in range(repeat):
        t0 = clock()
        fn()
        samples.append((clock() - t0) / 1000.0)
    return sample_stats(samples)


def sample_stats(samples_us: list[float]) -> dict[str, float]:
    """Median, p99 and mean of call times in microseconds."""
    samples = sorted(samples_us)
    return {'median_us': statistics.median(samples),
            'p99_us': samples[min(len(samples) - 1, int(0.99 * len(samples)))],
            'mean_us': statistics.fmean(samples)}


def print_table(rows: list[tuple[str, dict[str, float]]], baseline: str) -> None:
    base = dict(rows)[baseline]['median_us']
    print(f'{"case":44s} {"median µs":>10s} {"p99 µs":>9s} {"× vs " + baseline:>18s}')
    for name, r in rows:
        print(f'{name:44s} {r["median_us"]:10.2f} {r["p99_us"]:9.2f} {base / r["median_us"]:18.1f}')


def report(bench: str, rows: list[tuple[str, dict[str, float]]], baseline: str) -> dict[str, dict[str, float]]:
    """Print the table (ratios against ``baseline``) and one JSON line ``{bench, results}``; returns
    the results by case."""
    print_table(rows, baseline)
    result = dict(rows)
    print(json.dumps({'bench': bench, 'results': result}))
    return result

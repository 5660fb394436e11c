"""Wall time and real-time factor of the studies (no assertions; tests never time anything).

Baseline, measured in the same run: a few matrix scenarios simulated serially in this process
(per-run wall time and real-time factor of one core). Then the whole brake-in-turn matrix through
``run_study`` with ``--jobs`` workers, figures included, and its speed-up over the serial estimate
(48 × baseline per-run time). Optionally the detection study with ``--detection-runs`` Monte-Carlo
runs (needs ``jackknife_ros.evaluation.scoring.observer_block``).

    .venv/bin/python bench/bench_studies.py [--jobs 2] [--out /tmp/bench-studies] [--detection-runs 0]

Real-time factor = simulated seconds / wall seconds. The issue's target: the matrix in ≤ 5 min on
the 2-core build machine.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from jackknife_ros.studies import brake_in_turn as bit
from jackknife_ros.studies.tasks import Task

BASELINE = ('bit-empty-mu030-abson-drum-full', 'bit-half-mu055-absoff-disc-half',
            'bit-empty-mu055-tractoroff-drum-full', 'bit-half-mu030-abson-disc-full')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--jobs', type=int, default=2)
    ap.add_argument('--out', type=Path, default=None, help='output directory (default: a temporary one)')
    ap.add_argument('--detection-runs', type=int, default=0, help='also time the detection study with this many MC runs (a quarter training, the rest held out)')
    ap.add_argument('--no-figures', action='store_true')
    a = ap.parse_args()
    out = a.out or Path(tempfile.mkdtemp(prefix='bench-studies-'))

    # Warm-up (numba cache load, config parsing) outside the timed region.
    bit.run_matrix_task(Task('step-1deg', overrides=(('duration', 1.0),)))
    t0 = time.perf_counter()
    sim_s = 0.0
    for n in BASELINE:
        o = bit.run_matrix_task(Task(n))
        sim_s += o.extra['sim_s']
    base_wall = time.perf_counter() - t0
    per_run = base_wall / len(BASELINE)

    info = bit.run_study(out / 'brake-in-turn', jobs=a.jobs, progress=False, figures=not a.no_figures)
    serial_estimate = per_run * info['runs']
    rows = [('serial baseline (per run)', per_run, sim_s / base_wall, 1.0),
            (f'matrix simulations, {a.jobs} jobs', info['simulation_wall_s'], info['real_time_factor'],
             serial_estimate / info['simulation_wall_s']),
            (f'matrix incl. figures, {a.jobs} jobs', info['wall_s'], info['simulated_s'] / info['wall_s'],
             serial_estimate / info['wall_s'])]
    result = {'baseline_runs': len(BASELINE), 'baseline_per_run_s': per_run, 'baseline_rtf': sim_s / base_wall,
              'matrix_runs': info['runs'], 'matrix_wall_s': info['wall_s'],
              'matrix_simulation_wall_s': info['simulation_wall_s'], 'matrix_figures_wall_s': info['figures_wall_s'],
              'matrix_simulated_s': info['simulated_s'], 'matrix_rtf': info['real_time_factor'],
              'jobs': a.jobs, 'out': str(out)}
    if a.detection_runs:
        from jackknife_ros.studies import detection as det
        from jackknife_ros.studies.detection_config import DetectionStudyConfig
        cfg = DetectionStudyConfig(train_runs=a.detection_runs // 4, test_runs=a.detection_runs - a.detection_runs // 4)
        d = det.run_study(out / 'detection', jobs=a.jobs, cfg=cfg, progress=False, figures=not a.no_figures)
        rows.append((f'detection ({d["runs"]} runs + sensitivity), {a.jobs} jobs', d['wall_s'],
                     d['real_time_factor'], float('nan')))
        result.update({'detection_runs': d['runs'], 'detection_wall_s': d['wall_s'],
                       'detection_rtf': d['real_time_factor']})
    print(f'{"case":48s} {"wall s":>9s} {"RTF":>7s} {"× vs serial":>12s}')
    for name, wall, rtf, speed in rows:
        print(f'{name:48s} {wall:9.2f} {rtf:7.2f} {speed:12.2f}')
    print(json.dumps(result))


if __name__ == '__main__':
    main()

"""Plant simulator speed: per-step costs and the real-time factor of whole scenarios.

Baselines measured in the same run: the plant's derivative+RK4 step without numba (the pure-Python
path of the very same functions, in a subprocess with JACKKNIFE_NO_NUMBA=1), and the brake system's
step, so the table shows where a scenario's time goes. Real-time factor = simulated seconds / wall
seconds on one core (the issue asks ≥ 20× for a 10 s scenario with brakes, both ABS and the driver).

    .venv/bin/python bench/bench_plant.py
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table, time_call  # noqa: E402

from sim_nodes.brakes.config import load_brake_config  # noqa: E402

from sim_nodes.brakes.system import BrakeSystem  # noqa: E402
from sim_nodes.scenarios import get_scenario  # noqa: E402
from sim_nodes.simulation import ScenarioRun, simulate  # noqa: E402

_PURE = r'''
import json, sys
sys.path.insert(0, sys.argv[1])
from _timing import time_call
from sim_nodes.scenarios import get_scenario
from sim_nodes.simulation import ScenarioRun
import numpy as np
run = ScenarioRun(get_scenario('bit-half-mu055-abson-drum-full'), record_frames=False)
run.begin_period()
z = np.zeros(10)
print(json.dumps(time_call(lambda: run.step(z), repeat=300, warmup=20)))
'''


def plant_step_rows() -> list[tuple[str, dict[str, float]]]:
    sc = get_scenario('bit-half-mu055-abson-drum-full')
    run = ScenarioRun(sc, record_frames=False)
    run.begin_period()
    zero = np.zeros(10)
    rows = [('plant RK4 step (numba)', time_call(lambda: run.step(zero), repeat=5000))]
    brakes = BrakeSystem(load_brake_config(sc.brakes), run.vehicle, 'on', 'on', run.cfg.dt)
    omega = run.plant.omega.copy()
    for _ in range(300):   # an applied, ABS-active brake: the expensive case
        brakes.step(6.9e5, omega * 0.8, omega)
    rows.append(('brake system step (braking, ABS on)', time_call(lambda: brakes.step(6.9e5, omega * 0.8, omega))))
    rows.append(('driver + sensors + records (per 10 ms period)', time_call(lambda: _period(run), repeat=500)))
    proc = subprocess.run([sys.executable, '-c', _PURE, str(Path(__file__).resolve().parent)],
                          env=dict(os.environ, JACKKNIFE_NO_NUMBA='1'), capture_output=True, text=True)
    if proc.returncode == 0:
        rows.insert(0, ('plant RK4 step (pure Python, baseline)', json.loads(proc.stdout)))
    else:
        print('pure-Python baseline failed:', proc.stderr.strip().splitlines()[-1:], file=sys.stderr)
    return rows


def _period(run: ScenarioRun) -> None:
    if run.begin_period() is None:   # keep the run alive for the timing loop
        run.finished = False
        run.k = 0


def scenario_rtf(names: list[str]) -> None:
    print(f'\n{"scenario":38s} {"sim s":>6s} {"wall s":>7s} {"RTF":>6s}')
    for name in names:
        sc = get_scenario(name)
        simulate(replace(sc, duration=0.5), record_frames=False)   # compile / warm caches
        t0 = time.perf_counter()
        res = simulate(sc)
        wall = time.perf_counter() - t0
        sim_s = res.summary['duration_s']
        print(f'{name:38s} {sim_s:6.1f} {wall:7.2f} {sim_s / wall:6.1f}')


if __name__ == '__main__':
    rows = plant_step_rows()
    base = rows[0][0]
    print_table(rows, base)
    scenario_rtf(['dlc-curve', 'bit-half-mu055-abson-drum-full', 'bit-half-mu055-absoff-drum-full',
                  'bit-empty-mu030-abson-disc-half', 'step-2deg'])

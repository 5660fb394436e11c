"""Plant simulator speed: per-step and per-period costs and the real-time factor of whole scenarios.

Baselines measured in the same run: the plant's derivative+RK4 step without numba (the pure-Python
path of the very same functions, in a subprocess with JACKKNIFE_NO_NUMBA=1); for the per-period
costs and the scenarios, the simulator's reference path (``simulate(..., reference=True)``: the
plain-Python ABS ECUs, one brake-system and one plant call per 1 ms step, the driver, numpy lane
and friction look-ups, records and sensors on the Python objects), which the default path (batches
of whole periods in one compiled call, sim_nodes.compiled_period; one period's world and steps in
two calls where Python must act between them) reproduces to the last bit
(test/test_simulation_fast_path.py). The per-period rows time those two calls. Real-time factor =
simulated seconds / wall seconds on one core; each scenario runs alternately on both paths and the best of
``--repeat`` runs counts, so that a neighbour's burst on a shared machine hits both alike. Both
paths share the per-process caches (YAML files parsed and configurations built once, the lane
geometry and the contact angle computed once), so the ratio is the per-period speed-up alone.

    .venv/bin/python bench/bench_plant.py [--repeat N] [--json]
"""
from __future__ import annotations

import argparse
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
from sim_nodes.simulation import ScenarioRun, new_brake_system, simulate  # noqa: E402
from sim_nodes.substeps import run_substeps  # noqa: E402

SCENARIOS = ['dlc-curve', 'bit-half-mu055-abson-drum-full', 'bit-half-mu055-absoff-drum-full',
             'bit-empty-mu030-abson-disc-half', 'step-2deg']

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
    proc = subprocess.run([sys.executable, '-c', _PURE, str(Path(__file__).resolve().parent)],
                          env=dict(os.environ, JACKKNIFE_NO_NUMBA='1'), capture_output=True, text=True)
    if proc.returncode == 0:
        rows.insert(0, ('plant RK4 step (pure Python, baseline)', json.loads(proc.stdout)))
    else:
        print('pure-Python baseline failed:', proc.stderr.strip().splitlines()[-1:], file=sys.stderr)
    return rows


def _braking_run(reference: bool) -> tuple[ScenarioRun, BrakeSystem]:
    """A run 4 s into a braked turn (brakes applied, ABS cycling), on either path."""
    run = ScenarioRun(get_scenario('bit-half-mu055-abson-drum-full'), record_frames=False, reference=reference)
    brakes = new_brake_system(run)
    while run.k < 400:
        cmd = run.begin_period(brakes)
        for _ in range(run.substeps):
            run.step(brakes.step(cmd.treadle, run.abs_wheel_speeds(), run.plant.omega))
        run.end_period()
    return run, brakes


def period_rows() -> list[tuple[str, dict[str, float]]]:
    """Per 10 ms period: driver + sensors + records, and the ten brake + plant steps, on both paths
    (timed on a copy of one braking state, restored for every call)."""
    rows = []
    for reference in (True, False):
        run, brakes = _braking_run(reference)
        label = 'reference' if reference else 'fast'
        plant, cmd = run.plant, run.command
        y0, k0, t0 = plant.y.copy(), run.k, plant.t

        def glue() -> None:
            run.k = k0
            run.begin_period(brakes)

        def steps() -> None:
            plant.y[:] = y0
            if reference:
                for _ in range(run.substeps):
                    run.step(brakes.step(cmd.treadle, run.abs_wheel_speeds(), plant.omega))
            else:
                run_substeps(plant, brakes, run.substeps, cmd.steer, cmd.treadle, cmd.drive, run.lost_hub, run.lost_from)

        rows.append((f'driver + sensors + records ({label})', time_call(glue, repeat=400, warmup=20)))
        run.command, plant.t = cmd, t0
        rows.append((f'10 brake + plant steps, ABS ({label})', time_call(steps, repeat=400, warmup=20)))
    return rows


def scenario_rtf(names: list[str], repeat: int) -> dict[str, dict[str, float]]:
    print(f'\n{"scenario":38s} {"sim s":>6s} {"ref wall s":>10s} {"ref RTF":>8s} {"wall s":>7s} {"RTF":>6s} '
          f'{"× vs ref":>8s}')
    out = {}
    for name in names:
        sc = get_scenario(name)
        for reference in (True, False):   # compile, warm caches
            simulate(replace(sc, duration=0.5), record_frames=False, reference=reference)
        best = {True: float('inf'), False: float('inf')}
        for _ in range(repeat):
            for reference in (True, False):
                t0 = time.perf_counter()
                res = simulate(sc, reference=reference)
                best[reference] = min(best[reference], time.perf_counter() - t0)
        sim_s = res.summary['duration_s']
        ref_rtf, rtf = sim_s / best[True], sim_s / best[False]
        out[name] = {'sim_s': sim_s, 'reference_real_time_factor': ref_rtf, 'real_time_factor': rtf,
                     'ratio': rtf / ref_rtf}
        print(f'{name:38s} {sim_s:6.1f} {best[True]:10.2f} {ref_rtf:8.1f} {best[False]:7.2f} {rtf:6.1f} '
              f'{rtf / ref_rtf:8.2f}')
    return out


if __name__ == '__main__':
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeat', type=int, default=3, help='runs of each scenario on each path (best counts)')
    ap.add_argument('--json', action='store_true', help='print one JSON object at the end')
    args = ap.parse_args()
    rows = plant_step_rows()
    print_table(rows, rows[0][0])
    periods = period_rows()
    print()
    print_table(periods, periods[0][0])
    scen = scenario_rtf(SCENARIOS, args.repeat)
    if args.json:
        print(json.dumps({'bench': 'plant', 'steps': dict(rows), 'periods': dict(periods), 'scenarios': scen}))

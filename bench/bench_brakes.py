"""Cost of one 1 ms step of the brake system (pneumatics, torque, both ABS ECUs).

Cases, all measured in this run (ratios against the numpy reference's braking step):

* ``numpy reference`` — the per-step code as it was before the compiled kernels
  (test/_brake_reference.py: numpy on (10,) arrays), same ABS ECUs; the baseline.
* ``compiled`` — :class:`BrakeSystem` as it is: the actuation's per-step arithmetic in the
  numba kernels of sim_nodes/brakes/torque.py and sim_nodes/brakes/pneumatics.py.
* ``idle`` with and without the idle skip (before the first application, most of a scenario).
* ``braking stop replay`` — a recorded wet-road ABS stop replayed step by step (wheel speeds of
  a real ABS stop): the steps that dominate a braked run. Its median is a step between ABS
  control ticks; the mean includes the ticks (every 10 ms per ECU).
* ``pure-Python kernels`` — the same kernels interpreted (JACKKNIFE_NO_NUMBA=1, subprocess).
* ``naive per-hub python loop`` — chamber and play updates as a per-hub Python loop (no ABS).

Run: ``.venv/bin/python bench/bench_brakes.py``. No assertion on wall-clock time.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE.parent / 'test'))

from _timing import print_table, time_call  # noqa: E402

from jackknife_ros.common.paths import config_dir  # noqa: E402
from jackknife_ros.vehicle.params import load_vehicle  # noqa: E402
from sim_nodes.brakes.straight_stop import simulate_stop  # noqa: E402
from sim_nodes.brakes.config import load_brake_config  # noqa: E402
from sim_nodes.brakes.system import BrakeSystem  # noqa: E402
from sim_nodes.brakes.torque import PA_PER_PSI  # noqa: E402

BASELINE = 'numpy reference, braking stop replay'


def stop_record() -> tuple[np.ndarray, np.ndarray]:
    v = load_vehicle(config_dir() / 'vehicle_half_gvw.yaml')
    rec = simulate_stop(v, load_brake_config('air_drum'), 'on', 'on', mu=0.4, speed=30 * 0.44704,
                        record=True).series
    return np.asarray(rec['omega']), np.asarray(rec['demand'])


def replay(bs, omega: np.ndarray, demand: np.ndarray):
    n = len(demand)
    k = [0]

    def step():
        i = k[0]
        bs.step(float(demand[i]), omega[i], omega[i])
        k[0] = i + 1 if i + 1 < n else 0
        if k[0] == 0:
            bs.reset()
    return step


_PURE = r'''
import json, sys
sys.path[:0] = sys.argv[1:]
from bench_brakes import pure_python_rows
print(json.dumps(pure_python_rows()))
'''


def pure_python_rows() -> dict[str, dict[str, float]]:
    """Run in the JACKKNIFE_NO_NUMBA=1 subprocess: the same kernels interpreted."""
    v = load_vehicle(config_dir() / 'vehicle_half_gvw.yaml')
    omega, demand = stop_record()
    bs = BrakeSystem(load_brake_config('air_drum'), v, 'on', 'on', 1e-3)
    return {'pure-Python kernels, braking stop replay': time_call(replay(bs, omega, demand), repeat=3000)}


def main() -> None:
    from _brake_reference import reference_brake_system

    v = load_vehicle(config_dir() / 'vehicle_half_gvw.yaml')
    cfg = load_brake_config('air_drum')
    omega, demand = stop_record()
    w = np.full(10, 20.0)

    def system(reference: bool, skip_idle: bool):
        bs = (reference_brake_system if reference else BrakeSystem)(cfg, v, 'on', 'on', 1e-3)
        bs.actuation.skip_idle = skip_idle
        return bs

    ref_idle, new_idle, new_skip = system(True, False), system(False, False), system(False, True)
    ref_brake, new_brake = system(True, True), system(False, True)

    # Naive per-hub loop: chamber lag + quadratic torque + play, one hub at a time.
    a = -math.expm1(-1e-3 / 0.212)
    c = cfg.hub_coefficients()[:, :, 2]
    pc = [0.0] * 10
    tq = [0.0] * 10
    half = 0.5 * cfg.hub_hysteresis()

    def naive():
        for h in range(10):
            pc[h] += a * (100 * PA_PER_PSI - pc[h])
            p = pc[h]
            ts = max((c[h, 0] * p + c[h, 1]) * p + c[h, 2], 0.0)
            tq[h] = min(max(tq[h], ts - half[h]), ts + min(half[h], ts))

    rows = [
        ('numpy reference, idle (no skip)', time_call(lambda: ref_idle.step(0.0, w, w), repeat=20000)),
        (BASELINE, time_call(replay(ref_brake, omega, demand), repeat=20000)),
        ('compiled, idle (no skip)', time_call(lambda: new_idle.step(0.0, w, w), repeat=20000)),
        ('compiled, idle skip before first application', time_call(lambda: new_skip.step(0.0, w, w), repeat=20000)),
        ('compiled, braking stop replay', time_call(replay(new_brake, omega, demand), repeat=20000)),
        ('naive per-hub python loop (no ABS)', time_call(naive, repeat=20000)),
    ]
    proc = subprocess.run([sys.executable, '-c', _PURE, str(HERE), str(HERE.parent), str(HERE.parent / 'test')],
                          env=dict(os.environ, JACKKNIFE_NO_NUMBA='1'), capture_output=True, text=True)
    if proc.returncode == 0:
        rows[5:5] = list(json.loads(proc.stdout).items())
    else:
        print('pure-Python run failed:', proc.stderr.strip().splitlines()[-1:], file=sys.stderr)

    print_table(rows, baseline=BASELINE)
    # The mean includes the ABS control ticks (both ECUs every 10 ms), which the median skips.
    r = dict(rows)
    print('\nmean µs, braking stop replay: ' + ', '.join(
        f'{name.split(",")[0]} {r[name]["mean_us"]:.2f}' for name in r if 'braking' in name))


if __name__ == '__main__':
    main()

"""Cost of one 1 ms step of the brake system (pneumatics, torque, both ABS ECUs).

Cases, all measured in this run:

* ``reference (no idle skip)`` — the baseline: :class:`BrakeSystem` with the idle skip off.
* ``idle (before the first application)`` — the skip on, treadle at zero (most of a scenario).
* ``braking, ABS cycling`` — a recorded wet-road stop replayed step by step (wheel speeds of a
  real ABS stop), the steps that dominate a braked run.
* ``naive per-hub python loop`` — the issue's comparison: the same chamber and play updates
  written as a per-hub Python loop (no ABS), to show what vectorisation buys.

Run: ``.venv/bin/python bench/bench_brakes.py``. No assertion on wall-clock time.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from _timing import print_table, time_call  # noqa: E402

from jackknife_ros.params import load_vehicle  # noqa: E402
from jackknife_ros.paths import config_dir  # noqa: E402
from sim_nodes.brake_system import BrakeSystem, load_brake_config  # noqa: E402
from sim_nodes.brake_torque import PA_PER_PSI  # noqa: E402
from sim_nodes.straight_stop import simulate_stop  # noqa: E402


def main() -> None:
    v = load_vehicle(config_dir() / 'vehicle_half_gvw.yaml')
    cfg = load_brake_config('air_drum')
    rec = simulate_stop(v, cfg, 'on', 'on', mu=0.4, speed=30 * 0.44704, record=True).series
    omega, demand = rec['omega'], rec['demand']
    n = len(demand)

    def replay(bs: BrakeSystem):
        k = [0]

        def step():
            i = k[0]
            bs.step(float(demand[i]), omega[i], omega[i])
            k[0] = i + 1 if i + 1 < n else 0
            if k[0] == 0:
                bs.reset()
        return step

    ref = BrakeSystem(cfg, v, 'on', 'on', 1e-3)
    ref.actuation.skip_idle = False
    fast = BrakeSystem(cfg, v, 'on', 'on', 1e-3)
    w = np.full(10, 20.0)
    idle_ref = BrakeSystem(cfg, v, 'on', 'on', 1e-3)
    idle_ref.actuation.skip_idle = False
    idle = BrakeSystem(cfg, v, 'on', 'on', 1e-3)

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
        ('reference, idle (no skip)', time_call(lambda: idle_ref.step(0.0, w, w), repeat=20000)),
        ('idle skip, before first application', time_call(lambda: idle.step(0.0, w, w), repeat=20000)),
        ('reference, braking stop replay', time_call(replay(ref), repeat=20000)),
        ('idle skip, braking stop replay', time_call(replay(fast), repeat=20000)),
        ('naive per-hub python loop (no ABS)', time_call(naive, repeat=20000)),
    ]
    print_table(rows, baseline='reference, idle (no skip)')


if __name__ == '__main__':
    main()

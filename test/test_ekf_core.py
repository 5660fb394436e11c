"""The EKF's numeric core (jackknife_ros.observer.kernels) compiled by numba and run as plain Python
(``JACKKNIFE_NO_NUMBA=1``) gives the same observer outputs on a recorded run.

The interpreted run happens in a subprocess (the switch is read at import). The run is a synthetic
locked-drive-axle jackknife on μ 0.55 with sensor noise, so that the EKF's predict/update, the
covariance cap, the warning's model prediction with the slip trend and the CAUTION/WARNING
transitions are all exercised.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jackknife_ros.common.jit import HAVE_NUMBA
from jackknife_ros.observer import kernels as ekf_core

ROOT = Path(__file__).resolve().parent.parent

_SCRIPT = r'''
import json, math, sys
from jackknife_ros.evaluation import scoring as ev
from jackknife_ros.observer.ekf import HitchObserver
from jackknife_ros.observer.config import load_observer_config
from jackknife_ros.common.jit import HAVE_NUMBA
from jackknife_ros.vehicle.params import load_vehicle
p = load_vehicle('half_gvw')
tr = ev.simulate_truth(ev.scenario_library(p)['locked_drive_jackknife_mu055'], p)
frames = ev.make_frames(tr, ev.SensorNoise(seed=3))
obs = HitchObserver(p, load_observer_config())
rows = []
for f in frames:
    o = obs.step(f)
    rows.append([o.t, o.hitch_angle, o.hitch_rate, o.hitch_angle_std, o.hitch_rate_std, o.lateral_velocity,
                 o.yaw_rate_est, o.hitch_accel, o.nis, *o.tire_forces, o.time_to_limit, int(o.warning),
                 o.status])
json.dump({'numba': HAVE_NUMBA, 'rows': [[None if isinstance(v, float) and not math.isfinite(v) and v != math.inf
                                          else ('inf' if v == math.inf else v) for v in r] for r in rows]},
          sys.stdout)
'''


def _run(no_numba: bool) -> tuple[bool, np.ndarray]:
    env = dict(os.environ)
    env['JACKKNIFE_NO_NUMBA'] = '1' if no_numba else '0'
    out = subprocess.run([sys.executable, '-c', _SCRIPT], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=300, check=True)
    data = json.loads(out.stdout)
    rows = [[math.nan if v is None else (math.inf if v == 'inf' else v) for v in r] for r in data['rows']]
    return data['numba'], np.array(rows, dtype=float)


@pytest.mark.skipif(not HAVE_NUMBA, reason='numba not installed: only the interpreted path exists')
def test_compiled_and_interpreted_core_give_the_same_outputs():
    compiled, a = _run(no_numba=False)
    interpreted, b = _run(no_numba=True)
    assert compiled and not interpreted
    assert a.shape == b.shape and a.shape[0] > 500
    # Warning levels, status bits and the finite/non-finite pattern agree exactly ...
    assert np.array_equal(a[:, -2:], b[:, -2:])
    assert np.array_equal(np.isfinite(a), np.isfinite(b))
    # ... and the numbers to rounding (no fastmath; the same C library transcendental functions).
    fin = np.isfinite(a)
    np.testing.assert_allclose(a[fin], b[fin], rtol=1e-12, atol=1e-12)
    # The run really exercised the warning's prediction and escalation.
    assert (a[:, -2] == 2).any() and (a[:, -2] == 1).any()


def test_kernels_accept_both_containers():
    # The constants and tire bases go to the kernels as arrays (numba) or tuples (Python); both
    # containers give the same step.
    from jackknife_ros.observer.config import load_observer_config
    from jackknife_ros.observer.ekf import HitchObserver
    from jackknife_ros.vehicle.params import load_vehicle
    obs = HitchObserver(load_vehicle('half_gvw'), load_observer_config())
    base = obs.tires._refresh(0.0, 1.0) or obs.tires._base
    consts = tuple(float(v) for v in obs._consts)
    x = (0.1, 0.05, 0.01, -0.02)
    P = (0.09, 0.0, 0.0, 0.0, 9e-4, 0.0, 0.0, 9e-4, 0.0, 2.5e-3)
    args = (-0.05, -0.1, -0.1, 0.0, 0.0, 0.55 / 0.95, 1.0, 0.01, 0.02, 20.0)
    r1 = ekf_core.ekf_step(x, P, base, *args, consts, True, 0.05, True, 1.0, True, 0.06)
    r2 = ekf_core.ekf_step(x, P, np.array(base), *args, np.array(consts), True, 0.05, True, 1.0, True, 0.06)
    assert r1 == r2
    assert r1[3] and r1[5] and r1[7] and r1[8]   # all three measurements accepted, P positive definite

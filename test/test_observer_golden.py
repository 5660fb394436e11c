"""Golden outputs: the observer over the committed sample bags (a tractor-ABS-failed jackknife, a
stable ABS stop in the curve), the stable one with injected sensor faults and the jackknife one with
damaged frames, every output of every step against the values stored in
``test/data/observer_golden.npz`` (floats to 1e-12, status bits, levels and texts exactly).

The stored values are what ``HitchObserver.step`` gave before the step-time work of issue #10
(commit 7de7ed1): a faster step must not change a single output. A change of the observer's
behaviour that is meant regenerates them, said in its commit::

    .venv/bin/python test/test_observer_golden.py --write
"""
from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = ROOT / 'test' / 'data' / 'observer_golden.npz'
BAGS = ROOT / 'bags'
#: Output fields stored as numbers, the tire forces as five more columns.
NUMBERS = ('t', 'hitch_angle', 'hitch_rate', 'hitch_angle_std', 'hitch_rate_std', 'lateral_velocity', 'yaw_rate_est',
           'hitch_accel', 'speed', 'steer', 'nis', 'time_to_limit', 'friction', 'friction_std', 'trailer_mass',
           'trailer_mass_std')
INTEGERS = ('nis_dof', 'status', 'warning')
TEXTS = ('mode', 'diagnostic', 'disarm_reason', 'cause')


def _runs() -> dict:
    """``{name: (vehicle name, frames)}``."""
    from jackknife_ros.evaluation.fault_injection import InjectedFault, inject_faults
    from jackknife_ros.evaluation.replay import read_sensor_bag
    jackknife = read_sensor_bag(BAGS / 'bit-empty-mu030-tractoroff-drum-half-seed0').frames
    stable = read_sensor_bag(BAGS / 'bit-half-mu055-abson-drum-full-seed0').frames
    faults = (InjectedFault('yaw_rate', 'stuck', 1.0, 1.0), InjectedFault('wheel:L3', 'dropout', 0.5, 2.0),
              InjectedFault('handwheel_angle', 'wrong_sign', 2.5, 1.0),
              InjectedFault('lateral_accel', 'spike', 4.0, 1.0, 6.0, 0.2),
              InjectedFault('wheels:trailer', 'zero', 5.5, 1.0),
              InjectedFault('longitudinal_accel', 'noise', 3.0, 3.0, 0.5))
    damaged = [dataclasses.replace(f) for f in jackknife[:200] + jackknife[260:660]]   # a 0.6 s gap
    damaged[300] = dataclasses.replace(damaged[300], t=damaged[299].t)              # time not advancing
    damaged[350] = dataclasses.replace(damaged[350], yaw_rate=math.nan, wheel_speed=None)
    damaged[351] = dataclasses.replace(damaged[351], handwheel_angle='x', imu_stamp=None)
    return {'jackknife': ('empty', jackknife), 'stable': ('half_gvw', stable),
            'stable_faults': ('half_gvw', inject_faults(stable, faults, seed=2)), 'jackknife_damaged': ('empty', damaged)}


def _outputs(vehicle: str, frames: list) -> dict[str, np.ndarray]:
    from jackknife_ros.observer.config import load_observer_config
    from jackknife_ros.observer.ekf import HitchObserver
    from jackknife_ros.vehicle.params import load_vehicle
    obs = HitchObserver(load_vehicle(vehicle), load_observer_config())
    outs = [obs.step(f) for f in frames]
    cols = {name: np.array([getattr(o, name) for o in outs], dtype=float) for name in NUMBERS}
    cols['tire_forces'] = np.array([o.tire_forces for o in outs], dtype=float)
    cols.update({name: np.array([int(getattr(o, name)) for o in outs], dtype=np.int64) for name in INTEGERS})
    cols.update({name: np.array([getattr(o, name) for o in outs], dtype=str) for name in TEXTS})
    cols['sensor_faults'] = np.array(['; '.join(r.text for r in o.sensor_faults) for o in outs], dtype=str)
    return cols


def _write() -> None:
    data = {f'{run}/{key}': value for run, (vehicle, frames) in _runs().items()
            for key, value in _outputs(vehicle, frames).items()}
    GOLDEN.parent.mkdir(exist_ok=True)
    np.savez_compressed(GOLDEN, **data)


def test_every_output_matches_the_stored_golden_values():
    stored = np.load(GOLDEN)
    runs = _runs()
    assert sorted({k.split('/')[0] for k in stored.files}) == sorted(runs)
    for run, (vehicle, frames) in runs.items():
        got = _outputs(vehicle, frames)
        assert set(got) == {k.split('/')[1] for k in stored.files if k.startswith(run + '/')}
        for key, value in got.items():
            want = stored[f'{run}/{key}']
            assert value.shape == want.shape, (run, key)
            if value.dtype.kind == 'f':
                assert np.array_equal(np.isnan(value), np.isnan(want)), (run, key)
                np.testing.assert_allclose(value, want, rtol=1e-12, atol=1e-12, err_msg=f'{run}/{key}')
            else:
                bad = np.flatnonzero(value != want)
                assert bad.size == 0, (run, key, bad[:5], value[bad[:3]], want[bad[:3]])


def test_the_stored_runs_cover_what_the_step_does():
    # Levels, causes, modes and the fault and damage flags the golden comparison rests on.
    from jackknife_ros.observer.output import ObserverStatus as S
    stored = np.load(GOLDEN)
    jk = stored['jackknife/warning']
    assert (jk == 1).any() and (jk == 2).any() and (stored['jackknife/cause'] == 'tractor_jackknife').any()
    assert np.isfinite(stored['jackknife/time_to_limit']).any()
    assert (stored['stable/warning'] == 0).all()
    seen = 0
    for run in ('stable_faults', 'jackknife_damaged'):
        for s in stored[f'{run}/status']:
            seen |= int(s)
    for bit in (S.YAW_RATE_FAULT, S.HANDWHEEL_FAULT, S.WHEEL_SPEED_FAULT, S.LATERAL_ACCEL_FAULT, S.TIME_GAP,
                S.TIME_INVALID, S.REINITIALISED, S.YAW_RATE_MISSING):
        assert seen & bit, bit.name
    assert (stored['stable_faults/sensor_faults'] != '').any()


if __name__ == '__main__':
    if sys.argv[1:] == ['--write']:
        _write()
    else:
        sys.exit('usage: test_observer_golden.py --write   (regenerates test/data/observer_golden.npz)')

"""``jackknife warmup --fresh`` empties numba's on-disk cache (sim_nodes.warmup.clear_kernel_cache):
numba keys a cached kernel to its own source file, so a kernel that compiled in another module's
function keeps stale code after that module is edited."""
from __future__ import annotations

from pathlib import Path

from sim_nodes.warmup import clear_kernel_cache


def test_clear_kernel_cache_removes_numba_index_and_code_files_only(tmp_path: Path) -> None:
    cache = tmp_path / 'pkg' / 'sub' / '__pycache__'
    cache.mkdir(parents=True)
    stale = [cache / 'abs_kernel.tick-120.py311.nbi', cache / 'abs_kernel.tick-120.py311.1.nbc',
             tmp_path / 'pkg' / '__pycache__' / 'step_kernel.step-40.py311.nbi']
    stale[2].parent.mkdir()
    kept = [cache / 'abs_kernel.cpython-311.pyc', tmp_path / 'pkg' / 'sub' / 'abs_kernel.py']
    for f in stale + kept:
        f.write_bytes(b'x')
    assert clear_kernel_cache([tmp_path / 'pkg']) == 3
    assert not any(f.exists() for f in stale)
    assert all(f.exists() for f in kept)
    assert clear_kernel_cache([tmp_path / 'pkg']) == 0


def test_the_observer_warm_up_loads_both_prediction_kernels() -> None:
    # They run only on a rig in trouble (diverging, or a failed ABS braked hard); compiled there,
    # the first such moment of a node's life cost 2.3 s.
    from jackknife_ros.observer import kernels
    from jackknife_ros.observer.config import load_observer_config
    from jackknife_ros.observer.ekf import warm_observer
    from jackknife_ros.vehicle.params import load_vehicle

    calls = {'predict_time_to_limit': 0, 'predict_brake_risk': 0}
    originals = {name: getattr(kernels, name) for name in calls}

    def counting(name):
        def call(*args):
            calls[name] += 1
            return originals[name](*args)
        return call
    try:
        for name in calls:
            setattr(kernels, name, counting(name))
        warm_observer(load_vehicle('half_gvw'), load_observer_config())
    finally:
        for name, fn in originals.items():
            setattr(kernels, name, fn)
    assert all(n > 0 for n in calls.values()), calls

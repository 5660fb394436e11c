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

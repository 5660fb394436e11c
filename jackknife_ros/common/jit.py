"""Optional numba acceleration for the inner loops (plant derivative, load-transfer kernels).

The plant's derivative and integrator are written in the subset of Python that numba compiles
(scalars, loops, numpy arrays). With numba installed they run compiled; without it, or with
``JACKKNIFE_NO_NUMBA=1``, the very same functions run as plain Python (about 100× slower, same
results to rounding). Tests run both paths on a short scenario.
"""
from __future__ import annotations

import os
from typing import Any, Callable

_DISABLED = os.environ.get('JACKKNIFE_NO_NUMBA', '') not in ('', '0')

try:
    if _DISABLED:
        raise ImportError('disabled by JACKKNIFE_NO_NUMBA')
    import numba as _numba
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - depends on the environment
    _numba = None
    HAVE_NUMBA = False


def njit(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Compile ``fn`` with numba (nopython, cached on disk) when available, else return it as is.

    ``fastmath`` stays off so that compiled and interpreted runs agree to rounding and results are
    reproducible across machines.
    """
    if not HAVE_NUMBA:
        return fn
    return _numba.njit(cache=True, fastmath=False)(fn)

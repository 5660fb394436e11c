"""The observer's 4×4 covariance of ``[v, r, q, γ]``, packed as its upper triangle
``(p00 p01 p02 p03 p11 p12 p13 p22 p23 p33)`` (the compiled kernels' layout): unpacking, the
diagonal, repair of a matrix rounding has made indefinite, and the variance caps."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from jackknife_ros.common.jit import njit

_IDX = ((0, 0), (0, 1), (0, 2), (0, 3), (1, 1), (1, 2), (1, 3), (2, 2), (2, 3), (3, 3))


def diagonal(d: Sequence[float]) -> tuple:
    """The packed covariance with variances ``d`` and no correlation."""
    return (d[0], 0.0, 0.0, 0.0, d[1], 0.0, 0.0, d[2], 0.0, d[3])


def unpack(P: Sequence[float]) -> np.ndarray:
    """The full symmetric 4×4 matrix of a packed covariance."""
    p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = P
    return np.array([[p00, p01, p02, p03], [p01, p11, p12, p13], [p02, p12, p22, p23], [p03, p13, p23, p33]])


def repair(P: tuple, floor: Sequence[float]) -> tuple:
    """Nearest-ish positive definite matrix: clip the eigenvalues of the symmetric part at a small
    fraction of the initial variances ``floor``; the diagonal of ``floor`` if P is not finite."""
    M = unpack(P)
    if not np.all(np.isfinite(M)):
        return diagonal(floor)
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    eps = 1e-9 * min(floor)
    w = np.maximum(w, eps)
    R = (V * w) @ V.T
    return tuple(R[i, j] for i, j in _IDX)


@njit
def cap(P: tuple, pmax: Sequence[float]) -> tuple[tuple, bool]:
    """Scale rows and columns so that no variance exceeds its maximum (keeps P positive definite);
    returns the covariance and whether it was capped. Compiled: it runs inside the EKF step."""
    d0, d1, d2, d3 = P[0], P[4], P[7], P[9]
    m0, m1, m2, m3 = pmax[0], pmax[1], pmax[2], pmax[3]
    if d0 <= m0 and d1 <= m1 and d2 <= m2 and d3 <= m3:
        return P, False
    s0 = math.sqrt(m0 / d0) if d0 > m0 else 1.0
    s1 = math.sqrt(m1 / d1) if d1 > m1 else 1.0
    s2 = math.sqrt(m2 / d2) if d2 > m2 else 1.0
    s3 = math.sqrt(m3 / d3) if d3 > m3 else 1.0
    return (P[0] * s0 * s0, P[1] * s0 * s1, P[2] * s0 * s2, P[3] * s0 * s3, P[4] * s1 * s1, P[5] * s1 * s2,
            P[6] * s1 * s3, P[7] * s2 * s2, P[8] * s2 * s3, P[9] * s3 * s3), True

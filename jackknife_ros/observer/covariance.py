"""The observer's 4×4 covariance of ``[v, r, q, γ]``, packed as its upper triangle
``(p00 p01 p02 p03 p11 p12 p13 p22 p23 p33)`` (the compiled kernels' layout): unpacking, the
diagonal, repair of a matrix rounding has made indefinite, and the variance caps."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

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


def cap(P: tuple, pmax: Sequence[float]) -> tuple[tuple, bool]:
    """Scale rows and columns so that no variance exceeds its maximum (keeps P positive definite);
    returns the covariance and whether it was capped."""
    d = (P[0], P[4], P[7], P[9])
    if d[0] <= pmax[0] and d[1] <= pmax[1] and d[2] <= pmax[2] and d[3] <= pmax[3]:
        return P, False
    s = [math.sqrt(mi / di) if di > mi else 1.0 for di, mi in zip(d, pmax)]
    return tuple(p * s[i] * s[j] for p, (i, j) in zip(P, _IDX)), True

"""The road: lane centreline geometry and surface friction (spec ``models.md`` §7, §9).

A :class:`LanePath` is a densely sampled centreline (x, y, heading, curvature against arc length s)
built from straight and constant-radius segments, optionally with a lateral offset profile (a lane
change). :class:`FrictionField` gives μ along the road: a mean per scenario plus a seeded, smooth
variation defined over **road distance** (not time, so it stays well defined as the truck slows),
and optionally a different mean on the left and right wheel tracks (split-μ).
"""
from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import numpy as np

from jackknife_ros.common.jit import njit


@dataclass(frozen=True)
class Segment:
    """A centreline piece: ``length`` in m; ``radius`` in m (0 = straight; > 0 turns left).

    ``spiral``: a clothoid transition whose curvature changes linearly along the segment from the
    previous segment's curvature to ``1/radius`` (0 for a straight), as highway curves are built so
    that the steering a driver needs grows smoothly instead of in a step."""

    length: float
    radius: float = 0.0
    spiral: bool = False


@njit
def _nearest_sample(px: np.ndarray, py: np.ndarray, lo: int, hi: int, x: float, y: float) -> int:
    """Index in ``[lo, hi)`` of the centreline sample closest to (x, y); the first of equals, as
    ``np.argmin`` of the squared distances."""
    best = lo
    best_d = math.inf
    for i in range(lo, hi):
        dx = px[i] - x
        dy = py[i] - y
        d = dx * dx + dy * dy
        if d < best_d:
            best_d = d
            best = i
    return best


@njit
def project_on_polyline(ps: np.ndarray, px: np.ndarray, py: np.ndarray, hint: int, x: float,
                        y: float) -> tuple[float, float, int]:
    """:meth:`LanePath.project` of a finite point, compiled: (arc length m, signed lateral offset
    m, index of the closest sample: the next search's hint). The same arithmetic in the same order
    as the numpy method, so the answers are equal to the last bit."""
    n = ps.shape[0]
    lo = max(0, hint - 50)
    hi = min(n, hint + 400)
    j = _nearest_sample(px, py, lo, hi, x, y)
    if (j == lo or j == hi - 1) and 0 < j < n - 1:
        j = _nearest_sample(px, py, 0, n, x, y)
    best_s, best_e, best_d = ps[j], 0.0, math.inf
    for k in range(j - 1, j + 1):
        if k < 0 or k >= n - 1:
            continue
        ax, ay = px[k], py[k]
        vx, vy = px[k + 1] - ax, py[k + 1] - ay
        L2 = vx * vx + vy * vy
        t = min(max(((x - ax) * vx + (y - ay) * vy) / L2, 0.0), 1.0)
        qx, qy = ax + t * vx, ay + t * vy
        dist = (x - qx) ** 2 + (y - qy) ** 2
        if dist < best_d:
            best_d = dist
            best_s = ps[k] + t * (ps[k + 1] - ps[k])
            best_e = (vx * (y - ay) - vy * (x - ax)) / math.sqrt(L2)
    return best_s, best_e, j


@lru_cache(maxsize=64)
def _centreline(segments: tuple[Segment, ...], ds: float, offset: 'LateralOffset | None') -> tuple:
    """The sampled centreline of :class:`LanePath` (s, x, y, heading, curvature as read-only
    arrays, then as lists), once per geometry and process: every run of a study drives the same
    few roads."""
    if not segments:
        raise ValueError('a path needs at least one segment')
    s_list, k_list = [0.0], []
    k_prev = 0.0
    for seg in segments:
        if not seg.length > 0:
            raise ValueError(f'segment length must be positive, got {seg.length}')
        n = max(1, int(math.ceil(seg.length / ds)))
        kappa = 0.0 if seg.radius == 0 else 1.0 / seg.radius
        for j in range(n):
            s_list.append(s_list[-1] + seg.length / n)
            # Midpoint curvature of each sub-step: a clothoid to within O(ds²).
            k_list.append(k_prev + (kappa - k_prev) * (j + 0.5) / n if seg.spiral else kappa)
        k_prev = kappa
    s = np.array(s_list)
    kap = np.array(k_list + [k_list[-1]])
    step = np.diff(s)
    heading = np.concatenate([[0.0], np.cumsum(kap[:-1] * step)])
    # Exact integration of a piecewise-constant curvature (arcs and lines).
    x = np.zeros_like(s)
    y = np.zeros_like(s)
    for i in range(len(step)):
        h0, k, L = heading[i], kap[i], step[i]
        if abs(k) < 1e-12:
            x[i + 1] = x[i] + L * math.cos(h0)
            y[i + 1] = y[i] + L * math.sin(h0)
        else:
            x[i + 1] = x[i] + (math.sin(h0 + k * L) - math.sin(h0)) / k
            y[i + 1] = y[i] - (math.cos(h0 + k * L) - math.cos(h0)) / k
    if offset is not None:
        e = offset.offset(s)
        de = np.gradient(e, s)
        nx, ny = -np.sin(heading), np.cos(heading)
        x = x + e * nx
        y = y + e * ny
        heading = heading + np.arctan(de)
        dx, dy = np.gradient(x, s), np.gradient(y, s)
        ddx, ddy = np.gradient(dx, s), np.gradient(dy, s)
        kap = (dx * ddy - dy * ddx) / np.maximum((dx * dx + dy * dy) ** 1.5, 1e-12)
    arrays = (s, x, y, heading, kap)
    for a in arrays:
        a.setflags(write=False)     # shared by every path of this geometry
    # Plain lists for the scalar lookups the driver and plant make every period (numpy's
    # per-call overhead is larger than the work).
    return arrays + tuple(a.tolist() for a in arrays)


class LanePath:
    """Lane centreline sampled every ``ds`` metres, starting at the origin heading along +x.

    ``reference``: answer :meth:`project` with the numpy search instead of the compiled one (the
    simulator's reference path; the answers are the same)."""

    def __init__(self, segments: Sequence[Segment], ds: float = 0.2,
                 offset: 'LateralOffset | None' = None, reference: bool = False) -> None:
        self.reference = reference
        geometry = _centreline(tuple(segments), float(ds), offset)
        self.s, self.x, self.y, self.heading, self.curvature = geometry[:5]
        self._sl, self._xl, self._yl, self._hl, self._kl = geometry[5:]
        self.length = float(self.s[-1])
        self._hint = 0

    def __deepcopy__(self, memo: dict) -> 'LanePath':
        # The geometry is read-only and shared; a copy has its own search hint.
        copy = object.__new__(LanePath)
        copy.__dict__.update(self.__dict__)
        return copy

    def point(self, s: float) -> tuple[float, float, float, float]:
        """(x, y, heading, curvature) at arc length ``s`` (clamped to the path), interpolated."""
        s = min(max(float(s), 0.0), self.length)
        sl = self._sl
        i = min(bisect_left(sl, s) - 1, len(sl) - 2)
        i = max(i, 0)
        w = (s - sl[i]) / (sl[i + 1] - sl[i])
        x, y, h = self._xl, self._yl, self._hl
        return (x[i] + w * (x[i + 1] - x[i]), y[i] + w * (y[i + 1] - y[i]),
                h[i] + w * (h[i + 1] - h[i]), self._kl[i])

    def project(self, x: float, y: float) -> tuple[float, float]:
        """Arc length of the closest centreline point and the signed lateral offset (left +), m.

        Searches near the previous answer first (the vehicle moves along the path), then globally.
        """
        if not self.reference and math.isfinite(x) and math.isfinite(y):
            s, e, self._hint = project_on_polyline(self.s, self.x, self.y, self._hint, x, y)
            return s, e
        n = len(self.s)
        lo = max(0, self._hint - 50)
        hi = min(n, self._hint + 400)
        d2 = (self.x[lo:hi] - x) ** 2 + (self.y[lo:hi] - y) ** 2
        j = int(np.argmin(d2)) + lo
        if j in (lo, hi - 1) and 0 < j < n - 1:
            d2 = (self.x - x) ** 2 + (self.y - y) ** 2
            j = int(np.argmin(d2))
        self._hint = j
        # Refine on the neighbouring segment.
        best_s, best_e, best_d = float(self.s[j]), 0.0, float('inf')
        for k in (j - 1, j):
            if k < 0 or k >= n - 1:
                continue
            ax, ay = self.x[k], self.y[k]
            bx, by = self.x[k + 1], self.y[k + 1]
            vx, vy = bx - ax, by - ay
            L2 = vx * vx + vy * vy
            t = min(max(((x - ax) * vx + (y - ay) * vy) / L2, 0.0), 1.0)
            px, py = ax + t * vx, ay + t * vy
            dist = (x - px) ** 2 + (y - py) ** 2
            if dist < best_d:
                L = math.sqrt(L2)
                best_d = dist
                best_s = float(self.s[k] + t * (self.s[k + 1] - self.s[k]))
                best_e = float((vx * (y - ay) - vy * (x - ax)) / L)
        return best_s, best_e


@dataclass(frozen=True)
class LateralOffset:
    """A lane-change path deviation, out and back: ``e(s) = amplitude·sin²(π (s − start)/length)``
    inside the window, zero outside (positive amplitude = towards the left of the lane).

    The spec's "1.4 m half-sine deviation" taken literally, ``A·sin(π s'/L)``, has a slope kink at
    both ends, i.e. a curvature impulse no driver could follow; the squared sine has the same peak
    and length with continuous slope and curvature, so the test measures the rig, not the kink.
    """

    start: float
    length: float
    amplitude: float

    def offset(self, s: np.ndarray) -> np.ndarray:
        phase = (np.asarray(s, dtype=float) - self.start) / self.length
        inside = (phase >= 0) & (phase <= 1)
        return np.where(inside, self.amplitude * np.sin(np.pi * np.clip(phase, 0, 1)) ** 2, 0.0)


@njit
def friction_at(s: np.ndarray, side: np.ndarray, start: float, grid: float, var_left: np.ndarray,
                var_right: np.ndarray, mean_left: float, mean_right: float, out: np.ndarray) -> bool:
    """:meth:`FrictionField.mu` of 1-D ``s`` and ``side`` into ``out``, compiled; the numpy
    method's arithmetic element by element, so the answers are equal to the last bit. False (and
    ``out`` unfinished) when a distance is not finite: the numpy method answers that one."""
    last = var_left.shape[0] - 2
    for i in range(s.shape[0]):
        if not math.isfinite(s[i]):
            return False
        idx = (s[i] - start) / grid
        i0 = min(max(int(math.floor(idx)), 0), last)
        w = min(max(idx - i0, 0.0), 1.0)
        if side[i] == 0:
            mu = mean_left * (1 + (var_left[i0] * (1 - w) + var_left[i0 + 1] * w))
        else:
            mu = mean_right * (1 + (var_right[i0] * (1 - w) + var_right[i0 + 1] * w))
        out[i] = mu if mu >= 0.05 else 0.05
    return True


class FrictionField:
    """Surface friction along the road, per wheel track.

    ``mu(s) = mean·(1 + variation(s))`` with ``variation`` a seeded band-limited random profile over
    distance: Gaussian noise on a ``grid`` (m) filtered by a moving average of ``correlation`` m,
    scaled to a standard deviation of ``relative_std``. ``split`` gives the right track's mean
    (``None``: same as the left, i.e. uniform surface).
    """

    def __init__(self, mean: float, *, relative_std: float = 0.03, correlation: float = 5.0,
                 length: float = 2000.0, seed: int = 0, split_right_mean: float | None = None,
                 grid: float = 0.5, start: float = -100.0, reference: bool = False) -> None:
        #: Answer :meth:`mu` with numpy instead of the compiled kernel (the same numbers).
        self.reference = reference
        if not 0.0 < mean <= 1.5:
            raise ValueError(f'mean friction must be in (0, 1.5], got {mean}')
        self.mean_left = float(mean)
        self.mean_right = float(mean if split_right_mean is None else split_right_mean)
        self.grid = grid
        self.start = start
        n = int(math.ceil((length - start) / grid)) + 1
        rng = np.random.default_rng(seed)
        width = max(1, int(round(correlation / grid)))
        kernel = np.ones(width) / width
        profiles = []
        for _ in range(2):
            raw = rng.standard_normal(n + width)
            smooth = np.convolve(raw, kernel, mode='valid')[:n]
            std = smooth.std()
            profiles.append(relative_std * smooth / std if std > 0 and relative_std > 0 else 0 * smooth)
        self._var_left, self._var_right = profiles
        self._n = n

    def mu(self, s: np.ndarray, side: np.ndarray) -> np.ndarray:
        """μ at road distances ``s`` (m) on tracks ``side`` (0 left, 1 right); never below 0.05."""
        if not self.reference and isinstance(s, np.ndarray) and isinstance(side, np.ndarray) \
                and s.ndim == 1 and s.shape == side.shape and s.dtype == np.float64:
            out = np.empty(s.shape[0])
            if friction_at(s, side, self.start, self.grid, self._var_left, self._var_right, self.mean_left,
                           self.mean_right, out):
                return out
        idx = (np.asarray(s, dtype=float) - self.start) / self.grid
        i0 = np.clip(np.floor(idx).astype(int), 0, self._n - 2)
        w = np.clip(idx - i0, 0.0, 1.0)
        left = self._var_left[i0] * (1 - w) + self._var_left[i0 + 1] * w
        right = self._var_right[i0] * (1 - w) + self._var_right[i0 + 1] * w
        side = np.asarray(side)
        out = np.where(side == 0, self.mean_left * (1 + left), self.mean_right * (1 + right))
        return np.maximum(out, 0.05)

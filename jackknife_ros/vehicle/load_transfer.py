"""Quasi-static vertical tire loads from measured accelerations (spec ``models.md`` §1.3, §2).

Used by the observer (loads from the measured tractor accelerations, instead of the source's hand-
tuned per-axle scale factors) and by the plant (loads from each unit's own accelerations and the
kingpin force). The model is rigid and quasi-static:

* Pitch: moments of weight, d'Alembert forces at the CG heights and the kingpin force, with each
  tandem load-equalising (both axles of a tandem carry the same load).
* Roll: each axle's lateral load transfer is its share of the unit's roll moment, i.e. the load it
  carries times ``ay·h/(g·track)``. The tractor axles carry part of the trailer through the fifth
  wheel, and that part transfers with the trailer's CG height (a plate fifth wheel couples roll).

Suspension roll compliance, roll-centre heights and tandem inter-axle transfer are not modelled;
they change the split between axles, not the totals.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jackknife_ros.common.jit import njit
from jackknife_ros.vehicle.params import GRAVITY, VehicleParams


@dataclass(frozen=True)
class TireLoads:
    """Vertical loads, N. ``side[i] = (left, right)`` per axle; ``lifted`` marks a side at zero load."""

    side: np.ndarray          # (5, 2)
    lifted: np.ndarray        # (5, 2) bool
    kingpin: float            # vertical kingpin load, N

    @property
    def axle(self) -> np.ndarray:
        return self.side.sum(axis=1)


def load_geometry(p: VehicleParams) -> np.ndarray:
    """Pack what the load-transfer kernels need into a float array (numba-friendly).

    Order: m1, m2, a, c, d, tractor wheelbase, trailer wheelbase, CG heights (tractor, trailer),
    kingpin height, steer track, dual track, g.
    """
    hs = p.heights
    return np.array([p.m1, p.m2, p.a, p.c, p.d, p.tractor_wheelbase, p.trailer_wheelbase,
                     hs.cg_tractor, hs.cg_trailer, hs.kingpin, p.tires.track_steer, p.tires.track_dual,
                     GRAVITY])


@njit
def pitch_kernel(geo: np.ndarray, ax1: float, ax2: float,
                 kingpin_fx: float) -> tuple[float, float, float, float]:
    """(steer axle, drive tandem, trailer tandem) loads and the kingpin load, N — scalar code.

    Trailer: moments about the kingpin (its brake forces act ``hk`` below it). Tractor: moments
    about the steer-axle contact point.
    """
    m1, m2, a, c, d, bt, ft, h1, h2, hk, g = (geo[0], geo[1], geo[2], geo[3], geo[4], geo[5],
                                              geo[6], geo[7], geo[8], geo[9], geo[12])
    w_trailer = (m2 * g * d + m2 * ax2 * h2 - hk * kingpin_fx) / ft
    kz = m2 * g - w_trailer
    w_drive = (m1 * g * a + kz * c + m1 * ax1 * h1 + kingpin_fx * hk) / bt
    w_steer = m1 * g + kz - w_drive
    return w_steer, w_drive, w_trailer, kz


@njit
def hub_loads_kernel(geo: np.ndarray, ax1: float, ay1: float, ax2: float, ay2: float,
                     kingpin_fx: float, out: np.ndarray) -> float:
    """Fill ``out`` (10,) with side loads in hub order L1 R1 … L5 R5; return the kingpin load.

    Scalar code so that the plant can compile it with numba; :func:`tire_loads` is the readable
    entry point. A lifted side (load ≤ 0) is set to zero and its axle's load moves to the other side.
    """
    w_steer, w_drive, w_trailer, kz = pitch_kernel(geo, ax1, ax2, kingpin_fx)
    c, bt, h1, h2, t1, t2, g = geo[3], geo[5], geo[7], geo[8], geo[10], geo[11], geo[12]
    # The tractor axles carry the kingpin load in its static split; that part rolls with the
    # trailer's CG height (plate fifth wheel).
    kp_front = kz * (bt - c) / bt
    kp_drive = 0.5 * (kz - kp_front)
    for axle in range(5):
        if axle == 0:
            total, kp, track = w_steer, kp_front, t1
        elif axle < 3:
            total, kp, track = 0.5 * w_drive, kp_drive, t2
        else:
            total, kp, track = 0.5 * w_trailer, 0.0, t2
        if axle < 3:
            dw = ((total - kp) * ay1 * h1 + kp * ay2 * h2) / (g * track)
        else:
            dw = total * ay2 * h2 / (g * track)
        left = 0.5 * total - dw
        right = 0.5 * total + dw
        if left <= 0.0:
            left, right = 0.0, total
        elif right <= 0.0:
            left, right = total, 0.0
        out[2 * axle] = left
        out[2 * axle + 1] = right
    return kz


def axle_loads_pitch(p: VehicleParams, ax1: float, ax2: float | None = None,
                     kingpin_fx: float = 0.0) -> tuple[np.ndarray, float]:
    """Axle loads (5,) and kingpin vertical load after longitudinal transfer, N.

    ``ax1``, ``ax2``: longitudinal accelerations of tractor and trailer CG (m/s², negative braking);
    ``ax2`` defaults to ``ax1``. ``kingpin_fx``: longitudinal force the tractor applies to the
    trailer at the kingpin (N, positive forward). The observer does not know it and leaves it 0,
    which is exact when each unit's brakes decelerate its own mass.
    """
    w_steer, w_drive, w_trailer, kz = pitch_kernel(load_geometry(p), ax1, ax1 if ax2 is None else ax2,
                                                   kingpin_fx)
    loads = np.array([w_steer, 0.5 * w_drive, 0.5 * w_drive, 0.5 * w_trailer, 0.5 * w_trailer])
    return loads, float(kz)


def tire_loads(p: VehicleParams, ax1: float, ay1: float, ax2: float | None = None,
               ay2: float | None = None, kingpin_fx: float = 0.0) -> TireLoads:
    """Left/right loads per axle after longitudinal and lateral transfer (ISO: ``ay > 0`` leftward
    acceleration, which loads the right-hand tires). ``ax2``/``ay2`` default to the tractor's."""
    out = np.empty(10)
    kz = hub_loads_kernel(load_geometry(p), ax1, ay1, ax1 if ax2 is None else ax2,
                          ay1 if ay2 is None else ay2, kingpin_fx, out)
    side = out.reshape(5, 2)
    return TireLoads(side=side, lifted=side <= 0.0, kingpin=kz)

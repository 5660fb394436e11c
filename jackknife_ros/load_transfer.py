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

from jackknife_ros.params import GRAVITY, VehicleParams


@dataclass(frozen=True)
class TireLoads:
    """Vertical loads, N. ``side[i] = (left, right)`` per axle; ``lifted`` marks a side at zero load."""

    side: np.ndarray          # (5, 2)
    lifted: np.ndarray        # (5, 2) bool
    kingpin: float            # vertical kingpin load, N

    @property
    def axle(self) -> np.ndarray:
        return self.side.sum(axis=1)


def axle_loads_pitch(p: VehicleParams, ax1: float, ax2: float | None = None,
                     kingpin_fx: float = 0.0) -> tuple[np.ndarray, float]:
    """Axle loads (5,) and kingpin vertical load after longitudinal transfer, N.

    ``ax1``, ``ax2``: longitudinal accelerations of tractor and trailer CG (m/s², negative braking);
    ``ax2`` defaults to ``ax1``. ``kingpin_fx``: longitudinal force the tractor applies to the
    trailer at the kingpin (N, positive forward). The observer does not know it and leaves it 0,
    which is exact when each unit's brakes decelerate its own mass.
    """
    g = GRAVITY
    if ax2 is None:
        ax2 = ax1
    hs = p.heights
    ft = p.trailer_wheelbase
    bt = p.tractor_wheelbase
    # Trailer, moments about the kingpin: the brake forces act hk below it.
    w_trailer = (p.m2 * g * p.d + p.m2 * ax2 * hs.cg_trailer - hs.kingpin * kingpin_fx) / ft
    kz = p.m2 * g - w_trailer
    # Tractor, moments about the steer-axle contact point.
    w_drive = (p.m1 * g * p.a + kz * p.c + p.m1 * ax1 * hs.cg_tractor + kingpin_fx * hs.kingpin) / bt
    w_steer = p.m1 * g + kz - w_drive
    loads = np.array([w_steer, 0.5 * w_drive, 0.5 * w_drive, 0.5 * w_trailer, 0.5 * w_trailer])
    return loads, float(kz)


def tire_loads(p: VehicleParams, ax1: float, ay1: float, ax2: float | None = None,
               ay2: float | None = None, kingpin_fx: float = 0.0) -> TireLoads:
    """Left/right loads per axle after longitudinal and lateral transfer (ISO: ``ay > 0`` leftward
    acceleration, which loads the right-hand tires)."""
    g = GRAVITY
    if ay2 is None:
        ay2 = ay1
    axle, kz = axle_loads_pitch(p, ax1, ax2, kingpin_fx)
    hs = p.heights
    tracks = np.array([p.tires.track_steer] + [p.tires.track_dual] * 4)
    # Share of each tractor axle that is the kingpin load (static split of the kingpin load).
    bt = p.tractor_wheelbase
    kp_front = kz * (bt - p.c) / bt
    kp_drive = 0.5 * (kz - kp_front)
    kp_share = np.array([kp_front, kp_drive, kp_drive, 0.0, 0.0])
    own = axle - kp_share
    h_own = np.array([hs.cg_tractor] * 3 + [hs.cg_trailer] * 2)
    ay_own = np.array([ay1] * 3 + [ay2] * 2)
    dW = (own * ay_own * h_own + kp_share * ay2 * hs.cg_trailer) / (g * tracks)
    left = 0.5 * axle - dW
    right = 0.5 * axle + dW
    side = np.stack([left, right], axis=1)
    lifted = side <= 0.0
    if lifted.any():
        # A lifted side carries nothing; its share moves to the other side of the axle.
        side = np.where(lifted, 0.0, side)
        side = np.where(lifted[:, ::-1], axle[:, None], side)
    return TireLoads(side=side, lifted=lifted, kingpin=kz)

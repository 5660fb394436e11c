"""Longitudinal tire force coefficient versus slip ratio: a normalised Magic-Formula shape.

``μx(κ) = sin(C·atan(B·κ − E·(B·κ − atan(B·κ))))`` (Pacejka's longitudinal shape with D = 1), so
``Fx = μ·Fz·μx(κ)``: the curve peaks at exactly 1 at ``|κ| = peak_slip``, falls toward the locked-
wheel (sliding) value ``μx(−1) = −sliding_ratio``, and is odd (``κ < 0`` braking gives ``μx < 0``,
a force opposing forward motion). B, C, E are solved from three targets (**assumption**, typical
of a truck tire; ``config/brakes.yaml`` ``longitudinal_tire``, read by
:mod:`sim_nodes.brakes.config`):

* ``peak_slip`` = 0.16 (spec: near 15–20 %),
* ``sliding_ratio`` = 0.75 (locked wheel / peak, typical wet-road truck tire),
* ``slip_stiffness`` = 20 (``dμx/dκ`` at 0, i.e. ``Cx = 20·μ·Fz`` per unit slip).

Solution: B = 12.04, C = 1.661, E = 0.648. Values: μx(5 %) = 0.75, μx(10 %) = 0.96,
μx(20 %) = 0.99, μx(50 %) = 0.87, μx(100 %) = 0.75.
Scaling the whole curve by μ also scales the slip stiffness with μ (the spec's form). It is the
tire of the straight stop and the one the ABS thresholds are drawn from
(:func:`slip_at_force_fraction`); the plant uses its own curve (``plant.yaml``) with combined slip.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator

import numpy as np
from numpy.typing import ArrayLike

from jackknife_ros.common.config import Config, setting


@dataclass(frozen=True)
class LongitudinalCurve:
    """Magic-Formula shape parameters (dimensionless) and the targets they were solved from."""

    B: float
    C: float
    E: float
    peak_slip: float
    sliding_ratio: float
    slip_stiffness: float

    @classmethod
    def from_targets(cls, peak_slip: float, sliding_ratio: float, slip_stiffness: float) -> 'LongitudinalCurve':
        """Solve B, C, E so that the peak (= 1) lies at ``peak_slip``, ``μx(1) = sliding_ratio`` and
        ``μx'(0) = slip_stiffness``. Raises ``ValueError`` for targets no well-shaped curve meets."""
        from scipy.optimize import fsolve

        if not (0.0 < peak_slip < 1.0 and 0.0 < sliding_ratio < 1.0 and slip_stiffness > 0):
            raise ValueError(f'need 0 < peak_slip < 1, 0 < sliding_ratio < 1, slip_stiffness > 0; got '
                             f'{peak_slip}, {sliding_ratio}, {slip_stiffness}')

        def residual(x):
            B, C, E = x
            xp = B * peak_slip
            return [C * math.atan(xp - E * (xp - math.atan(xp))) - math.pi / 2,
                    math.sin(C * math.atan(B - E * (B - math.atan(B)))) - sliding_ratio,
                    B * C - slip_stiffness]

        guess = [slip_stiffness / 1.6, 1.6, 0.0]
        sol, info, ok, _ = fsolve(residual, guess, full_output=True, xtol=1e-13)
        B, C, E = (float(v) for v in sol)
        curve = cls(B, C, E, peak_slip, sliding_ratio, slip_stiffness)
        if ok != 1 or max(abs(r) for r in residual(sol)) > 1e-9 or not (B > 0 and 1 < C < 2 and E < 1):
            raise ValueError(f'no well-shaped curve for peak_slip={peak_slip}, sliding_ratio='
                             f'{sliding_ratio}, slip_stiffness={slip_stiffness}')
        k = np.linspace(0.0, 1.0, 2001)
        y = longitudinal_force_coefficient(k, curve)
        rising, falling = y[k <= peak_slip], y[k >= peak_slip]
        if np.any(np.diff(rising) < 0) or np.any(np.diff(falling) > 1e-12):
            raise ValueError(f'targets give a curve with more than one peak on 0..1: {curve}')
        return curve


def magic_formula_terms(kappa, B: float, C: float, E: float):
    """``x = B·κ``, the magic formula's ``xe = x − E·(x − atan x)`` and ``φ = C·atan(xe)``, with
    ``μx = sin φ``: the terms the coefficient and its slope share. Scalars or arrays; numpy code
    that numba compiles as it is (the straight stop's hub kernel)."""
    x = B * kappa
    xe = x - E * (x - np.arctan(x))
    return x, xe, C * np.arctan(xe)


def magic_formula_slope(B: float, C: float, E: float, x, xe, phi):
    """``dμx/dκ`` from the terms of :func:`magic_formula_terms`."""
    dxe = B * (1.0 - E * (1.0 - 1.0 / (1.0 + x * x)))
    return np.cos(phi) * C / (1.0 + xe * xe) * dxe


def longitudinal_force_coefficient(kappa: ArrayLike, curve: LongitudinalCurve | None = None):
    """Normalised longitudinal force coefficient ``μx(κ)`` (peak ±1 at ``±peak_slip``); ``κ`` is the
    slip ratio ``(r·ω − Vx)/Vx`` (−1 locked). Scalar in, float out; array in, array out."""
    c = curve or DEFAULT_CURVE
    y = np.sin(magic_formula_terms(np.asarray(kappa, dtype=float), c.B, c.C, c.E)[2])
    return float(y) if np.ndim(y) == 0 else y


def longitudinal_force_coefficient_derivative(kappa: ArrayLike, curve: LongitudinalCurve | None = None):
    """``dμx/dκ``; positive below the peak slip, negative beyond it."""
    c = curve or DEFAULT_CURVE
    d = magic_formula_slope(c.B, c.C, c.E, *magic_formula_terms(np.asarray(kappa, dtype=float), c.B, c.C, c.E))
    return float(d) if np.ndim(d) == 0 else d


def slip_at_force_fraction(fraction: float, curve: LongitudinalCurve | None = None) -> float:
    """|κ| on the rising (stable) side where ``μx`` reaches ``fraction`` of its peak (0 < fraction ≤ 1;
    1 gives the peak slip). Raises ``ValueError`` outside that range."""
    from scipy.optimize import brentq

    c = curve or DEFAULT_CURVE
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f'force fraction must be in (0, 1], got {fraction!r}')
    if fraction == 1.0:
        return c.peak_slip
    return float(brentq(lambda k: longitudinal_force_coefficient(k, c) - fraction, 0.0, c.peak_slip,
                        xtol=1e-12))


@dataclass(frozen=True)
class CurveTargets(Config):
    """The three targets the curve is solved from (``longitudinal_tire`` in ``config/brakes.yaml``)."""

    peak_slip: float = setting(0.16, '', '|κ| at the force peak (spec: near 15-20 %)', gt=0, lt=1)
    sliding_ratio: float = setting(0.75, '', 'μx of the locked wheel (κ = −1) over the peak μx', gt=0, lt=1)
    slip_stiffness: float = setting(20.0, '', 'dμx/dκ at κ = 0 (normalised longitudinal stiffness)', gt=0)

    def curve(self) -> LongitudinalCurve:
        """The curve through the targets (``ValueError`` where no well-shaped curve meets them)."""
        return LongitudinalCurve.from_targets(self.peak_slip, self.sliding_ratio, self.slip_stiffness)

    def relation_problems(self) -> Iterator[tuple[str, str]]:
        try:
            self.curve()
        except ValueError as exc:
            yield 'peak_slip', str(exc)


#: The curve of the declared targets, solved once at import (a few ms).
DEFAULT_CURVE = CurveTargets().curve()

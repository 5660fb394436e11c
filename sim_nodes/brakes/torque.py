"""Brake torque per hub from chamber pressure: Dunn 2003 fits, application-speed latch, hysteresis.

Spec ``models.md`` §4 (Dunn 2003 eqs. 2.4–2.6, 3.3–3.5, Tables 2.4–2.7 and 3.1). The published
fits give torque in ft·lb from chamber pressure in psi and the hub speed at application in mph:

* ``0 ≤ Pc ≤ Ppo`` (push-out): ``Tb = 0``;
* ``Ppo < Pc ≤ P0`` (low-pressure line): ``Tb = Tb(P0)·Pc/P0``, the line through the origin that
  meets the quadratic at ``P0`` (so the torque jumps from 0 to ``0.35·Tb(P0)`` at push-out, as
  the spec states the source's model);
* ``P0 < Pc ≤ Pres``: ``Tb = C2·Pc² + C1·Pc + C0`` with ``Ci = ci2·V² + ci1·V + ci0``.

Everything at this module's boundary is SI (Pa, m/s of wheel surface speed, N·m). The fit
coefficients are converted to SI once, when a :class:`BrakeTorqueFit` is made, so the per-step
code does no unit conversion.

Application-speed latch: the coefficients ``Ci`` are recomputed only while ``Pc ≤ Ppo``; once the
chamber passes push-out they keep the speed of that application (the speed is clamped to the
fitted 20–60 mph range first).

Hysteresis: a play (backlash) element between the static torque ``Ts`` and the applied torque
``Ta`` with total width ``w`` (Table 3.1): ``Ta`` stays inside ``[Ts − w/2, Ts + w/2]`` and only
moves when pushed by an edge, so on a slow pressure cycle the falling branch lies ``w`` above the
rising one. The plain play element would leave ``w/2`` of torque on a released brake; here the
upper edge is ``Ts + min(w/2, Ts)``, which pins ``Ta`` to zero when ``Ts`` returns to zero and
changes nothing once ``Ts ≥ w/2`` (**decision**: a released brake carries no torque).

:meth:`BrakeTorqueBank.step` runs :func:`torque_bank_step`, a scalar loop over preallocated arrays
compiled with numba where available (:mod:`jackknife_ros.common.jit`; without numba the same function
runs as Python): on ten hubs the numpy version's per-call overhead and temporaries cost several
times the arithmetic. It computes exactly what the array functions below describe.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator

import numpy as np
from numpy.typing import ArrayLike

from jackknife_ros.common.config import Config, setting
from jackknife_ros.common.jit import njit

PA_PER_PSI = 6894.757293168361
NM_PER_FTLB = 1.3558179483314004
MPS_PER_MPH = 0.44704


@dataclass(frozen=True)
class PressureLimits(Config):
    """Pressure regions of the torque fit (Pa) and the fitted speed range (m/s, wheel surface):
    ``pressure`` of ``brakes.yaml`` (spec 4)."""

    # Declarative settings table, one `setting` per value: rows alike by design, not copy-paste.
    pushout: float = setting(7.0, 'psi', 'Ppo, push-out pressure: no torque below it (Dunn 2003 eq. 2.4)',
                             key='pushout_psi', ge=0, scale=PA_PER_PSI)
    linear_limit: float = setting(20.0, 'psi', 'P0, end of the low-pressure straight line (eq. 2.5)',
                                  key='linear_limit_psi', gt=0, scale=PA_PER_PSI)
    reservoir: float = setting(110.0, 'psi', 'Pres, chamber pressure saturation (spec 4, "about 110 psi")',
                               key='reservoir_psi', gt=0, scale=PA_PER_PSI)
    speed_range: tuple[float, float] = setting((20.0, 60.0), 'mph', 'application speed clamped to the fitted '
                                               'range [min, max]', key='fit_speed_range_mph', gt=0,
                                               scale=MPS_PER_MPH)

    @property
    def speed_min(self) -> float:
        return self.speed_range[0]

    @property
    def speed_max(self) -> float:
        return self.speed_range[1]

    def relation_problems(self) -> Iterator[tuple[str, str]]:
        psi = (self.pushout / PA_PER_PSI, self.linear_limit / PA_PER_PSI, self.reservoir / PA_PER_PSI)
        if not psi[0] < psi[1] < psi[2]:
            yield 'pushout_psi', 'need pushout < linear_limit < reservoir, got {:g}, {:g}, {:g} psi'.format(*psi)
        if not self.speed_min < self.speed_max:
            yield 'fit_speed_range_mph', 'min must be below max'

    def __post_init__(self) -> None:
        self.validate()     # built in code, checked as if read from a file


@dataclass(frozen=True)
class BrakeTorqueFit:
    """One brake's quadratic-in-pressure, quadratic-in-speed torque fit.

    ``coeffs_us`` is the published 3×3 table in its own units: rows ``C2, C1, C0``, columns
    ``[V², V, 1]`` with V in mph, P in psi and torque in ft·lb. ``coeffs_si`` is the same fit with
    V in m/s, P in Pa and torque in N·m.
    """

    name: str
    coeffs_us: np.ndarray
    source: str = ''

    def __post_init__(self) -> None:
        k = np.asarray(self.coeffs_us, dtype=float)
        if k.shape != (3, 3) or not np.all(np.isfinite(k)):
            raise ValueError(f'{self.name}: coefficients must be a finite 3×3 table, got shape {k.shape}')
        k.setflags(write=False)
        object.__setattr__(self, 'coeffs_us', k)

    @property
    def coeffs_si(self) -> np.ndarray:
        p_scale = np.array([PA_PER_PSI ** -2, PA_PER_PSI ** -1, 1.0])[:, None]   # rows: P², P, 1
        v_scale = np.array([MPS_PER_MPH ** -2, MPS_PER_MPH ** -1, 1.0])[None, :]  # cols: V², V, 1
        return NM_PER_FTLB * self.coeffs_us * p_scale * v_scale


def pressure_coefficients(coeffs_si: np.ndarray, speed: ArrayLike) -> np.ndarray:
    """``[C2, C1, C0]`` (SI) at wheel surface speed ``speed`` (m/s, not clamped here).

    ``coeffs_si``: (3, 3) or (N, 3, 3); ``speed``: scalar or (N,). Returns (..., 3).
    """
    v = np.asarray(speed, dtype=float)
    k = np.asarray(coeffs_si)
    return k[..., 0] * (v * v)[..., None] + k[..., 1] * v[..., None] + k[..., 2]


def static_torque_from_coefficients(pressure: ArrayLike, c: np.ndarray,
                                    limits: PressureLimits) -> np.ndarray:
    """Static brake torque (N·m, ≥ 0) at chamber pressure ``pressure`` (Pa) for coefficients ``c``.

    The pressure is saturated at the reservoir pressure; ``c`` is (..., 3) from
    :func:`pressure_coefficients`.
    """
    p = np.minimum(np.asarray(pressure, dtype=float), limits.reservoir)
    c2, c1, c0 = c[..., 0], c[..., 1], c[..., 2]
    p0 = limits.linear_limit
    t_p0 = (c2 * p0 + c1) * p0 + c0
    quad = (c2 * p + c1) * p + c0
    line = t_p0 * (p / p0)
    t = np.where(p > p0, quad, np.where(p > limits.pushout, line, 0.0))
    return np.maximum(t, 0.0)


def static_brake_torque(pressure: ArrayLike, application_speed: ArrayLike, fit: BrakeTorqueFit,
                        limits: PressureLimits) -> np.ndarray:
    """Static torque (N·m) of brake ``fit`` at chamber ``pressure`` (Pa), applied at ``application_speed``.

    ``application_speed`` is the wheel surface speed (m/s) when the chamber passed push-out; it is
    clamped to the fitted range. No latch and no hysteresis: see :class:`BrakeTorqueBank`.
    """
    v = np.clip(np.abs(np.asarray(application_speed, dtype=float)), limits.speed_min, limits.speed_max)
    return static_torque_from_coefficients(pressure, pressure_coefficients(fit.coeffs_si, v), limits)


def play(previous: ArrayLike, static: ArrayLike, half_width: ArrayLike) -> np.ndarray:
    """One update of the play (backlash) element: applied torque from the static torque, N·m.

    The output keeps its previous value while it lies within ``[static − h, static + min(h, static)]``
    and is dragged along by whichever edge it leaves; see the module docstring for the upper edge.
    """
    s = np.asarray(static, dtype=float)
    h = np.asarray(half_width, dtype=float)
    lower = s - h
    upper = s + np.minimum(h, s)
    return np.minimum(np.maximum(np.asarray(previous, dtype=float), lower), upper)


@njit
def _maximum(a: float, b: float) -> float:
    # np.maximum's rule: a NaN in either argument propagates.
    return a if (a >= b or a != a) else b


@njit
def _minimum(a: float, b: float) -> float:
    return a if (a <= b or a != a) else b


@njit
def torque_bank_step(pressure: np.ndarray, wheel_speed: np.ndarray, speed_scale: float,
                     first: bool, k: np.ndarray, coef: np.ndarray, half: np.ndarray,
                     application_speed: np.ndarray, static: np.ndarray, torque: np.ndarray,
                     pushout: float, linear_limit: float, reservoir: float, speed_min: float,
                     speed_max: float) -> int:
    """One step of :class:`BrakeTorqueBank`, in place; returns 0, or 1 (and changes nothing) when
    a hub that takes its application speed has a non-finite speed.

    ``pressure`` (N,) Pa; ``wheel_speed`` (N,) hub speeds, times ``speed_scale`` m/s; ``first``:
    the first step after a reset (every hub takes its speed). ``k``: (N, 3, 3) SI fits; ``coef``:
    (N, 4) ``C2, C1, C0`` at the latched speed and the low-pressure slope ``Tb(P0)/P0``, kept in
    step with ``application_speed`` (m/s). ``half``: (N,) half play widths, N·m. ``static``,
    ``torque``: static and applied torque, N·m.
    """
    n = pressure.shape[0]
    all_below = True
    for i in range(n):
        below = _minimum(pressure[i], reservoir) <= pushout
        if not below:
            all_below = False
        if (below or first) and not math.isfinite(abs(wheel_speed[i]) * speed_scale):
            return 1
    for i in range(n):
        if _minimum(pressure[i], reservoir) <= pushout or first:
            # Application-speed latch: clamp to the fitted range, refresh the coefficients.
            v = min(max(abs(wheel_speed[i]) * speed_scale, speed_min), speed_max)
            application_speed[i] = v
            c2 = k[i, 0, 0] * (v * v) + k[i, 0, 1] * v + k[i, 0, 2]
            c1 = k[i, 1, 0] * (v * v) + k[i, 1, 1] * v + k[i, 1, 2]
            c0 = k[i, 2, 0] * (v * v) + k[i, 2, 1] * v + k[i, 2, 2]
            coef[i, 0] = c2
            coef[i, 1] = c1
            coef[i, 2] = c0
            coef[i, 3] = ((c2 * linear_limit + c1) * linear_limit + c0) / linear_limit
    if all_below:
        # Every brake released: no torque, and the play element collapses to zero.
        for i in range(n):
            static[i] = 0.0
            torque[i] = 0.0
        return 0
    for i in range(n):
        p = _minimum(pressure[i], reservoir)
        if p <= pushout:
            ts = 0.0
        elif p > linear_limit:
            ts = _maximum((coef[i, 0] * p + coef[i, 1]) * p + coef[i, 2], 0.0)
        else:
            ts = _maximum(coef[i, 3] * p, 0.0)
        static[i] = ts
        h = half[i]
        torque[i] = _minimum(_maximum(torque[i], ts - h), ts + _minimum(h, ts))
    return 0


class BrakeTorqueBank:
    """Applied torque of N brakes with the application-speed latch and hysteresis, stepped in time.

    ``coeffs_si``: (N, 3, 3) per-hub fits (:attr:`BrakeTorqueFit.coeffs_si`); ``hysteresis_width``:
    (N,) total play widths, N·m. ``speed_scale`` multiplies the speeds given to :meth:`step` to
    make wheel surface speeds: 1 for m/s, the rolling radius (m) for hub angular speeds (rad/s).
    State: the latched application speed (m/s) and the applied torque.
    """

    def __init__(self, coeffs_si: np.ndarray, hysteresis_width: ArrayLike, limits: PressureLimits,
                 speed_scale: float = 1.0) -> None:
        self._k = np.array(coeffs_si, dtype=float)
        if self._k.ndim != 3 or self._k.shape[1:] != (3, 3):
            raise ValueError(f'coeffs_si must be (N, 3, 3), got {self._k.shape}')
        n = self._k.shape[0]
        w = np.broadcast_to(np.asarray(hysteresis_width, dtype=float), (n,))
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError('hysteresis widths must be finite and non-negative')
        self.n = n
        self.limits = limits
        self.speed_scale = float(speed_scale)
        self._half = 0.5 * w.copy()
        self._coef = np.zeros((n, 4))
        self.reset()

    def reset(self) -> None:
        """Released brakes; application speed at the bottom of the fitted range."""
        self.application_speed = np.full(self.n, self.limits.speed_min)
        self.static_torque = np.zeros(self.n)
        self.torque = np.zeros(self.n)
        c = pressure_coefficients(self._k, self.application_speed)
        p0 = self.limits.linear_limit
        self._coef[:, :3] = c
        # Slope of the low-pressure line, Tb(P0)/P0.
        self._coef[:, 3] = ((c[:, 0] * p0 + c[:, 1]) * p0 + c[:, 2]) / p0
        # The first step takes every hub's speed, whatever its pressure (no earlier application).
        self._fresh = True

    def step(self, chamber_pressure: np.ndarray, wheel_speed: np.ndarray) -> np.ndarray:
        """Advance one step: applied torque magnitude (N,) in N·m, ≥ 0.

        ``chamber_pressure`` (N,) Pa; ``wheel_speed`` (N,) hub speed (times ``speed_scale``: m/s),
        used only for the latch (hubs at or below push-out take the current, clamped speed; a
        non-finite speed there is an error). The returned array is the bank's own state; copy it
        to keep it (:attr:`static_torque` too).
        """
        p = np.asarray(chamber_pressure, dtype=float)
        v = np.asarray(wheel_speed, dtype=float)
        if p.shape != (self.n,) or v.shape != (self.n,):
            raise ValueError(f'need ({self.n},) pressures and speeds, got {p.shape} and {v.shape}')
        first = self._fresh
        self._fresh = False
        if torque_bank_step(p, v, self.speed_scale, first, *self.kernel_arguments()):
            raise bad_hub_speed(wheel_speed)
        return self.torque

    @property
    def fresh(self) -> bool:
        """True until the first step after a reset (that step latches every hub's speed)."""
        return self._fresh

    @fresh.setter
    def fresh(self, value: bool) -> None:
        self._fresh = bool(value)

    def kernel_arguments(self) -> tuple:
        """The arguments of :func:`torque_bank_step` after ``first``: this bank's state and
        parameters (arrays changed in place by the kernel)."""
        lim = self.limits
        return (self._k, self._coef, self._half, self.application_speed, self.static_torque, self.torque,
                lim.pushout, lim.linear_limit, lim.reservoir, lim.speed_min, lim.speed_max)


def bad_hub_speed(wheel_speed: ArrayLike) -> ValueError:
    """The error of a step whose hub taking its application speed spins at a non-finite rate."""
    return ValueError(f'hub speed must be finite where the brake is applied, got {wheel_speed}')

"""Pneumatic dynamics of the air brakes: treadle valve, transport delays, modulators, chambers.

Spec ``models.md`` §5 (Dunn 2003 §3.5–3.6, 3.9, Tables 3.1–3.2). All pressures in Pa, times in s.

* Treadle (control line at the treadle valve): ``τ·Ṗt = Pref − Pt``, ``τ`` rising or falling.
* Transport delay from the treadle valve to each modulator: a whole number of steps.
* Modulator: BUILD lets the chamber follow the delayed control pressure, HOLD closes the chamber
  (it may still follow a *falling* control pressure down: the chamber is never above the
  driver's demand), DUMP and FAULT exhaust it. A modulator never raises pressure above the
  delayed demand.
* Chamber: ``τ·Ṗc = Pcmd − Pc`` with ``τ`` from the chamber's state: filling (rising while
  ``Pc ≤ Ppo``), rising, falling (Table 3.2).

Both first-order elements are integrated exactly for an input held over the step (zero-order
hold), so a step response matches the continuous solution at every sample; the switch from the
filling to the rising time constant at push-out is placed at the exact crossing time inside the
step. Delays are exact to the step size (a delay that is not a whole number of steps is rounded
to the nearest step; :attr:`DelayLine.delay_steps` reports what is used).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike


class ModulatorMode(IntEnum):
    """Command to one ABS modulator channel (spec §6 truth table)."""

    BUILD = 1
    HOLD = 0
    DUMP = -1
    FAULT = -2   # inconsistent controller inputs: exhaust, as DUMP


# Plain ints for the per-step code: comparing arrays against enum members goes through the enum
# machinery every call.
_BUILD, _HOLD = int(ModulatorMode.BUILD), int(ModulatorMode.HOLD)

def first_order_factor(dt: float, tau: float) -> float:
    """Fraction of the gap a first-order lag closes in ``dt`` with the input held: ``1 − e^(−dt/τ)``."""
    if tau < 0 or not math.isfinite(tau):
        raise ValueError(f'time constant must be finite and non-negative, got {tau!r}')
    return 1.0 if tau == 0.0 else -math.expm1(-dt / tau)


@dataclass(frozen=True)
class ChamberParams:
    """Brake chamber time constants, s (Table 3.2)."""

    tau_filling: float
    tau_rising: float
    tau_falling: float

    def __post_init__(self) -> None:
        for k in ('tau_filling', 'tau_rising', 'tau_falling'):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f'{k} must be positive, got {v!r}')


class TreadleValve:
    """First-order control-line pressure behind the treadle valve (rising and falling time constants)."""

    def __init__(self, tau_rising: float, tau_falling: float, dt: float) -> None:
        self.tau_rising = tau_rising
        self.tau_falling = tau_falling
        self.dt = dt
        self._a_rise = first_order_factor(dt, tau_rising)
        self._a_fall = first_order_factor(dt, tau_falling)
        self.pressure = 0.0

    def reset(self, pressure: float = 0.0) -> None:
        self.pressure = float(pressure)

    def step(self, reference: float) -> float:
        """Advance one step with the driver's reference pressure held; returns the control pressure."""
        p = self.pressure
        a = self._a_rise if reference > p else self._a_fall
        p += a * (reference - p)
        self.pressure = p
        return p


class DelayLine:
    """Pure transport delays of one scalar signal, read at several delays (ring buffer).

    Call :meth:`push` once per step with the newest value, then :meth:`read` gives, for each
    configured delay, the value pushed that many steps ago (before anything was pushed, ``initial``).
    """

    def __init__(self, delays: ArrayLike, dt: float, initial: float = 0.0) -> None:
        d = np.atleast_1d(np.asarray(delays, dtype=float))
        if np.any(~np.isfinite(d)) or np.any(d < 0):
            raise ValueError(f'delays must be finite and non-negative, got {d.tolist()}')
        self.delay_steps = tuple(int(round(x / dt)) for x in d)
        self.dt = dt
        self._n = max(self.delay_steps) + 1
        self._initial = float(initial)
        self.reset()

    @property
    def delays(self) -> tuple[float, ...]:
        """Delays actually applied, s."""
        return tuple(k * self.dt for k in self.delay_steps)

    def reset(self) -> None:
        self._buf = [self._initial] * self._n
        self._head = 0

    def push(self, value: float) -> None:
        self._head = (self._head + 1) % self._n
        self._buf[self._head] = value

    def read(self) -> list[float]:
        buf, head, n = self._buf, self._head, self._n
        return [buf[(head - k) % n] for k in self.delay_steps]


def modulator_target(mode: np.ndarray, demand: np.ndarray, chamber: np.ndarray) -> np.ndarray:
    """Chamber command pressure behind each modulator, Pa.

    ``mode``: per-hub :class:`ModulatorMode` values; ``demand``: delayed control pressure at each
    modulator; ``chamber``: present chamber pressure. BUILD → demand, HOLD → ``min(chamber,
    demand)``, DUMP/FAULT → 0.
    """
    return np.where(mode > 0, demand,
                    np.where(mode == _HOLD, np.minimum(chamber, demand), 0.0))


class ChamberBank:
    """N brake chambers, each a first-order lag whose time constant depends on its state."""

    def __init__(self, params: list[ChamberParams], pushout: float, dt: float) -> None:
        self.n = len(params)
        self.dt = dt
        self.pushout = float(pushout)
        self._tau_fill = np.array([c.tau_filling for c in params])
        self._tau_rise = np.array([c.tau_rising for c in params])
        self._a_fill = -np.expm1(-dt / self._tau_fill)
        self._a_rise = -np.expm1(-dt / self._tau_rise)
        self._a_fall = -np.expm1(-dt / np.array([c.tau_falling for c in params]))
        self.reset()

    def reset(self) -> None:
        self.pressure = np.zeros(self.n)

    def step(self, target: np.ndarray) -> np.ndarray:
        """Advance one step with command ``target`` (N,) Pa held; returns the chamber pressure (state)."""
        pc = self.pressure
        rising = target > pc
        filling = rising & (pc <= self.pushout)
        alpha = np.where(rising, np.where(filling, self._a_fill, self._a_rise), self._a_fall)
        new = pc + alpha * (target - pc)
        crossed = filling & (new > self.pushout)
        if crossed.any():
            # Switch from τ_filling to τ_rising at the exact push-out crossing inside the step.
            i = np.flatnonzero(crossed)
            tgt, p_old = target[i], pc[i]
            t_cross = self._tau_fill[i] * np.log((tgt - p_old) / (tgt - self.pushout))
            new[i] = tgt - (tgt - self.pushout) * np.exp(-(self.dt - t_cross) / self._tau_rise[i])
        self.pressure = new
        return new


#: Axle position of each hub L1 R1 L2 R2 L3 R3 L4 R4 L5 R5 (spec §0).
HUB_POSITION = ('steer', 'steer', 'drive', 'drive', 'drive', 'drive',
                'trailer', 'trailer', 'trailer', 'trailer')
POSITIONS = ('steer', 'drive', 'trailer')
_SLICES = {'steer': slice(0, 2), 'drive': slice(2, 6), 'trailer': slice(6, 10)}
N_HUBS = 10


class AirBrakePneumatics:
    """Treadle valve → transport delays → modulators → chambers for the ten hubs.

    ``tractor_control``: ``'pneumatic'`` (the tractor modulators see the treadle's control line,
    delayed) or ``'ecbs'`` (electronic: the tractor modulators see the driver's reference itself,
    delayed by the tractor delays, which Table 3.1 puts at zero). The trailer always sees the
    pneumatic control line with its own delay. ``delays``: per position, s. ``chambers``: per
    position :class:`ChamberParams`. ``reservoir``: the reference is saturated at it, Pa.
    """

    def __init__(self, treadle_tau_rising: float, treadle_tau_falling: float,
                 chambers: dict[str, ChamberParams], delays: dict[str, float],
                 tractor_control: str, pushout: float, reservoir: float, dt: float) -> None:
        if tractor_control not in ('pneumatic', 'ecbs'):
            raise ValueError(f"tractor_control must be 'pneumatic' or 'ecbs', got {tractor_control!r}")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f'dt must be positive, got {dt!r}')
        self.dt = dt
        self.tractor_control = tractor_control
        self.reservoir = float(reservoir)
        self.treadle = TreadleValve(treadle_tau_rising, treadle_tau_falling, dt)
        self.chambers = ChamberBank([chambers[p] for p in HUB_POSITION], pushout, dt)
        if tractor_control == 'pneumatic':
            self._line = DelayLine([delays['steer'], delays['drive'], delays['trailer']], dt)
            self._ecbs_line = None
        else:
            self._line = DelayLine([delays['trailer']], dt)
            self._ecbs_line = DelayLine([delays['steer'], delays['drive']], dt)
        self.modulator_supply = np.zeros(N_HUBS)
        self.reset()

    @property
    def delay_steps(self) -> dict[str, int]:
        """Transport delay per position actually applied, in steps."""
        if self._ecbs_line is None:
            return dict(zip(POSITIONS, self._line.delay_steps))
        return {'steer': self._ecbs_line.delay_steps[0], 'drive': self._ecbs_line.delay_steps[1],
                'trailer': self._line.delay_steps[0]}

    def reset(self) -> None:
        self.treadle.reset()
        self._line.reset()
        if self._ecbs_line is not None:
            self._ecbs_line.reset()
        self.chambers.reset()
        self.modulator_supply.fill(0.0)
        self.reference = 0.0

    @property
    def control_pressure(self) -> float:
        """Control-line pressure at the treadle valve, Pa."""
        return self.treadle.pressure

    @property
    def chamber_pressure(self) -> np.ndarray:
        return self.chambers.pressure

    def step(self, reference: float, hub_mode: np.ndarray | None) -> np.ndarray:
        """Advance one step; returns the chamber pressures (10,) Pa (the bank's state).

        ``reference``: the driver's reference (treadle demand) pressure, Pa, held over the step;
        clipped to ``[0, reservoir]``. ``hub_mode``: per-hub :class:`ModulatorMode` values, or
        ``None`` when every modulator builds (the common case, cheaper).
        """
        ref = min(max(reference, 0.0), self.reservoir)
        self.reference = ref
        # Each modulator sees the control pressure of `delay` steps ago; the newest sample is the
        # control pressure at the start of this step (zero-order hold over the step).
        self._line.push(self.treadle.pressure)
        supply = self.modulator_supply
        if self._ecbs_line is None:
            s, d, t = self._line.read()
        else:
            self._ecbs_line.push(ref)
            s, d = self._ecbs_line.read()
            t = self._line.read()[0]
        supply[0:2] = s
        supply[2:6] = d
        supply[6:10] = t
        self.treadle.step(ref)
        if hub_mode is None:
            target = supply
        else:
            target = modulator_target(hub_mode, supply, self.chambers.pressure)
        return self.chambers.step(target)

"""Pneumatic dynamics of the air brakes: treadle valve, transport delays, modulators, chambers.

Spec ``models.md`` §5 (Dunn 2003 §3.5–3.6, 3.9, Tables 3.1–3.2). All pressures in Pa, times in s.

* Treadle (control line at the treadle valve): ``τ·Ṗt = Pref − Pt``, ``τ`` rising or falling.
* Transport delay from the treadle valve to each modulator: a whole number of steps.
* Modulator: BUILD lets the chamber follow the delayed control pressure, HOLD closes the chamber
  (it may still follow a *falling* control pressure down: the chamber is never above the
  driver's demand), DUMP and FAULT exhaust it. A modulator never raises pressure above the
  delayed demand.
* Stability intervention (:mod:`sim_nodes.brakes.arbitration`): a pressure limit per tractor hub
  at its modulator (electrically commanded, no transport delay) and one on the trailer control
  line at the tractor's trailer control valve (it travels the trailer delay like the driver's
  demand). Both bound the modulator's target from above only, so ABS HOLD and DUMP still act.
* Chamber: ``τ·Ṗc = Pcmd − Pc`` with ``τ`` from the chamber's state: filling (rising while
  ``Pc ≤ Ppo``), rising, falling (Table 3.2).

Both first-order elements are integrated exactly for an input held over the step (zero-order
hold), so a step response matches the continuous solution at every sample; the switch from the
filling to the rising time constant at push-out is placed at the exact crossing time inside the
step. Delays are exact to the step size (a delay that is not a whole number of steps is rounded
to the nearest step; :attr:`DelayLine.delay_steps` reports what is used).

The per-step arithmetic (:func:`chamber_step`, :func:`pneumatics_step`) is written as scalar loops
over preallocated arrays and compiled with numba where available (:mod:`jackknife_ros.common.jit`): on
ten hubs, numpy's per-call overhead and temporaries cost several times the arithmetic. Without
numba the very same functions run as plain Python (slower, same results).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike

from jackknife_ros.common.config import Config, required, setting
from jackknife_ros.common.jit import njit


class ValveCommand(IntEnum):
    """What one ABS modulator valve does to its chambers (spec §6 truth table values).

    Not the bus's ``jackknife_ros.can`` ``ValveCommand`` (BUILD 0, HOLD 1, DUMP 2): the two are
    converted in one place, :mod:`sim_nodes.can_link`.
    """

    BUILD = 1
    HOLD = 0
    DUMP = -1
    FAULT = -2   # inconsistent controller inputs: exhaust, as DUMP


# Plain ints for the per-step code: comparing arrays against enum members goes through the enum
# machinery every call.
_BUILD, _HOLD = int(ValveCommand.BUILD), int(ValveCommand.HOLD)

def first_order_factor(dt: float, tau: float) -> float:
    """Fraction of the gap a first-order lag closes in ``dt`` with the input held: ``1 − e^(−dt/τ)``."""
    if tau < 0 or not math.isfinite(tau):
        raise ValueError(f'time constant must be finite and non-negative, got {tau!r}')
    return 1.0 if tau == 0.0 else -math.expm1(-dt / tau)


@dataclass(frozen=True)
class ChamberParams(Config):
    """Brake chamber time constants, s (Table 3.2): one ``chambers.<chamber>`` of ``brakes.yaml``."""

    tau_filling: float = required('s', 'time constant while filling (rising, Pc ≤ push-out)', key='tau_filling_s',
                                  gt=0)
    tau_rising: float = required('s', 'time constant of a rising pressure above push-out', key='tau_rising_s', gt=0)
    tau_falling: float = required('s', 'time constant of a falling pressure', key='tau_falling_s', gt=0)

    def __post_init__(self) -> None:
        self.validate()     # built in code, checked as if read from a file


@dataclass(frozen=True)
class TreadleTimes(Config):
    """Time constants of the control line at the treadle valve, s (spec 5; Dunn 2003 §3.5)."""

    tau_rising: float = setting(0.110, 's', 'τ of a rising control pressure (τ·Ṗ = Pref − P)', key='tau_rising_s',
                                gt=0)
    tau_falling: float = setting(0.060, 's', 'τ of a falling control pressure', key='tau_falling_s', gt=0)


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

    ``mode``: per-hub :class:`ValveCommand` values; ``demand``: delayed control pressure at each
    modulator; ``chamber``: present chamber pressure. BUILD → demand, HOLD → ``min(chamber,
    demand)``, DUMP/FAULT → 0.
    """
    return np.where(mode > 0, demand,
                    np.where(mode == _HOLD, np.minimum(chamber, demand), 0.0))


@njit
def chamber_update(p: float, target: float, a_fill: float, a_rise: float, a_fall: float,
                   tau_fill: float, tau_rise: float, pushout: float, dt: float) -> float:
    """Chamber pressure (Pa) one step after ``p`` with command ``target`` (Pa) held over ``dt`` (s).

    ``a_*``: the factors ``1 − e^(−dt/τ)`` of the filling, rising and falling time constants;
    ``tau_fill``, ``tau_rise``: s, for the push-out crossing.
    """
    if target > p:
        if p <= pushout:
            new = p + a_fill * (target - p)
            if new > pushout:
                # Switch from τ_filling to τ_rising at the exact push-out crossing inside the step.
                t_cross = tau_fill * math.log((target - p) / (target - pushout))
                new = target - (target - pushout) * math.exp(-(dt - t_cross) / tau_rise)
            return new
        return p + a_rise * (target - p)
    # Falling or steady (a NaN command also lands here, as with array comparisons).
    return p + a_fall * (target - p)


@njit
def chamber_step(target: np.ndarray, pc: np.ndarray, a_fill: np.ndarray, a_rise: np.ndarray,
                 a_fall: np.ndarray, tau_fill: np.ndarray, tau_rise: np.ndarray, pushout: float,
                 dt: float) -> None:
    """One step of N chambers in place: ``pc`` (Pa) towards ``target`` (Pa); see :func:`chamber_update`."""
    for i in range(pc.shape[0]):
        pc[i] = chamber_update(pc[i], target[i], a_fill[i], a_rise[i], a_fall[i], tau_fill[i],
                               tau_rise[i], pushout, dt)


@njit
def pneumatics_step(reference: float, treadle_pressure: float, treadle_a_rise: float,
                    treadle_a_fall: float, ring: np.ndarray, head: np.ndarray, hub_line: np.ndarray,
                    hub_delay: np.ndarray, supply: np.ndarray, hub_mode: np.ndarray, pc: np.ndarray,
                    a_fill: np.ndarray, a_rise: np.ndarray, a_fall: np.ndarray,
                    tau_fill: np.ndarray, tau_rise: np.ndarray, pushout: float, dt: float,
                    hub_cap: np.ndarray, trailer_line_cap: float) -> float:
    """One step of the transport delays, modulators and chambers, in place; returns the treadle
    (control-line) pressure at the end of the step, Pa.

    ``reference``: the driver's reference pressure (already clipped), Pa; ``treadle_pressure``:
    the control pressure at the start of the step. ``ring``: (3, n) delay buffer of the control
    line (row 0), of the reference (row 1, electronic tractor control) and of the trailer control
    line (row 2: the control line limited to ``trailer_line_cap`` at the tractor's trailer control
    valve), the newest sample at ``head[0]``; hub ``h`` reads row ``hub_line[h]``, ``hub_delay[h]``
    (< n) steps back, into ``supply[h]``. ``hub_cap``: per-hub pressure limit of a stability
    intervention at the modulator, Pa (``inf``: none); it bounds BUILD and HOLD targets, so the
    ABS's HOLD and DUMP still act below it. ``hub_mode``: per-hub :class:`ValveCommand` values
    (BUILD → the supply,
    HOLD → ``min(chamber, supply)``, DUMP/FAULT → 0, as :func:`modulator_target`). ``pc``: the
    chamber pressures; the rest as in :func:`chamber_update`.
    """
    n = ring.shape[1]
    k = head[0] + 1
    if k == n:
        k = 0
    head[0] = k
    # Newest samples: the control pressure at the start of this step (zero-order hold over the
    # step) and the reference itself.
    ring[0, k] = treadle_pressure
    ring[1, k] = reference
    ring[2, k] = treadle_pressure if treadle_pressure <= trailer_line_cap else trailer_line_cap
    for h in range(pc.shape[0]):
        j = k - hub_delay[h]
        if j < 0:
            j += n
        d = ring[hub_line[h], j]
        supply[h] = d
        m = hub_mode[h]
        if m > 0:
            tgt = d
        elif m == 0:
            c = pc[h]
            tgt = c if (c <= d or c != c) else d      # np.minimum: a NaN propagates
        else:
            tgt = 0.0
        if tgt > hub_cap[h]:
            tgt = hub_cap[h]
        pc[h] = chamber_update(pc[h], tgt, a_fill[h], a_rise[h], a_fall[h], tau_fill[h],
                               tau_rise[h], pushout, dt)
    a = treadle_a_rise if reference > treadle_pressure else treadle_a_fall
    return treadle_pressure + a * (reference - treadle_pressure)


class ChamberBank:
    """N brake chambers, each a first-order lag whose time constant depends on its state."""

    def __init__(self, params: list[ChamberParams], pushout: float, dt: float) -> None:
        self.n = len(params)
        self.dt = dt
        self.pushout = float(pushout)
        self._tau_fill = np.array([c.tau_filling for c in params], dtype=float)
        self._tau_rise = np.array([c.tau_rising for c in params], dtype=float)
        self._a_fill = -np.expm1(-dt / self._tau_fill)
        self._a_rise = -np.expm1(-dt / self._tau_rise)
        self._a_fall = -np.expm1(-dt / np.array([c.tau_falling for c in params]))
        self.reset()

    def reset(self) -> None:
        self.pressure = np.zeros(self.n)

    def step(self, target: ArrayLike) -> np.ndarray:
        """Advance one step with command ``target`` (N,) Pa held; returns the chamber pressure.

        The returned array is the bank's state, updated in place every step: copy it to keep it.
        """
        t = np.asarray(target, dtype=float)
        if t.shape != (self.n,):
            raise ValueError(f'target must have shape ({self.n},), got {t.shape}')
        chamber_step(t, self.pressure, self._a_fill, self._a_rise, self._a_fall, self._tau_fill,
                     self._tau_rise, self.pushout, self.dt)
        return self.pressure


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
        # Delay rounding as DelayLine does it. The delayed signals share one ring buffer: row 0
        # the control line at the treadle valve, row 1 the reference (electronic tractor
        # control), row 2 the trailer control line (the control line through the tractor's
        # trailer control valve, which a stability intervention may limit); each hub reads its
        # row at its position's delay.
        steps = DelayLine([delays[p] for p in POSITIONS], dt).delay_steps
        self._delay_steps = dict(zip(POSITIONS, steps))
        ecbs_hub = tractor_control == 'ecbs'
        self._hub_line = np.array([2 if p == 'trailer' else (1 if ecbs_hub else 0) for p in HUB_POSITION],
                                  dtype=np.int64)
        self._hub_delay = np.array([self._delay_steps[p] for p in HUB_POSITION], dtype=np.int64)
        self._ring = np.zeros((3, max(steps) + 1))
        self._head = np.zeros(1, dtype=np.int64)
        self._all_build = np.full(N_HUBS, _BUILD, dtype=np.int8)
        self.modulator_supply = np.zeros(N_HUBS)
        #: Stability-intervention limits (Pa, ``inf`` = none), set by the brake arbitration: per
        #: hub at the tractor's modulators, and on the trailer control line at the tractor (it
        #: reaches the trailer's modulators with the trailer transport delay).
        self.hub_cap = np.full(N_HUBS, math.inf)
        self.trailer_line_cap = math.inf
        self.reset()

    @property
    def delay_steps(self) -> dict[str, int]:
        """Transport delay per position actually applied, in steps."""
        return dict(self._delay_steps)

    def reset(self) -> None:
        self.treadle.reset()
        self._ring.fill(0.0)         # before anything was pushed every delayed value is 0
        self._head[0] = 0
        self.chambers.reset()
        self.modulator_supply.fill(0.0)
        self.hub_cap.fill(math.inf)
        self.trailer_line_cap = math.inf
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
        clipped to ``[0, reservoir]``. ``hub_mode``: per-hub :class:`ValveCommand` values, or
        ``None`` when every modulator builds (the common case, cheaper).
        """
        ref = self.clip_reference(reference)
        self.reference = ref
        # Each modulator sees the control pressure (or, electronic, the reference) of `delay`
        # steps ago; see pneumatics_step.
        modes = self._all_build if hub_mode is None else hub_mode
        self.treadle.pressure = pneumatics_step(ref, self.treadle.pressure, *self.kernel_arguments(modes))
        return self.chambers.pressure

    def clip_reference(self, reference: float) -> float:
        """The reference pressure the pneumatics act on, Pa: ``reference`` within [0, reservoir]."""
        return min(max(reference, 0.0), self.reservoir)

    def kernel_arguments(self, hub_mode: np.ndarray) -> tuple:
        """The arguments of :func:`pneumatics_step` after the reference and treadle pressure: this
        bank's state and parameters (arrays changed in place by the kernel), for per-hub modes
        ``hub_mode``."""
        tv, ch = self.treadle, self.chambers
        return (tv._a_rise, tv._a_fall, self._ring, self._head, self._hub_line, self._hub_delay,
                self.modulator_supply, hub_mode, ch.pressure, ch._a_fill, ch._a_rise, ch._a_fall,
                ch._tau_fill, ch._tau_rise, ch.pushout, self.dt, self.hub_cap, self.trailer_line_cap)

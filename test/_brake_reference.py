"""The brake actuation's per-step code as it was before the compiled kernels (numpy on (10,) arrays).

Kept as the reference the compiled/scalar paths are pinned against (test_brake_kernels.py) and
as the baseline of bench/bench_brakes.py. The logic is the pre-kernel implementation of
``BrakeTorqueBank.step``, ``ChamberBank.step``, ``AirBrakePneumatics.step`` (with
``DelayLine`` and ``modulator_target``) and ``BrakeActuation.step`` (commit fd0b951); the
configuration (time constants, delays, fits) is taken from the live objects, so only the
stepping differs.
"""
from __future__ import annotations

import math

import numpy as np

from sim_nodes.brakes.config import BrakeConfig
from sim_nodes.brakes.pneumatics import AirBrakePneumatics, DelayLine, ValveCommand, modulator_target
from sim_nodes.brakes.system import HUB_CHANNEL, BrakeActuation, BrakeSystem
from sim_nodes.brakes.torque import BrakeTorqueBank, pressure_coefficients

_BUILD = int(ValveCommand.BUILD)


class ReferenceTorqueBank:
    """Latch + static torque + play, numpy on arrays (the pre-kernel BrakeTorqueBank.step)."""

    def __init__(self, bank: BrakeTorqueBank) -> None:
        self.n = bank.n
        self.limits = bank.limits
        self.speed_scale = bank.speed_scale
        self._k = bank._k.copy()
        self._half = bank._half.copy()
        self._p0 = bank.limits.linear_limit
        self._ppo = bank.limits.pushout
        self._pres = bank.limits.reservoir
        self.reset()

    def reset(self) -> None:
        self.application_speed = np.full(self.n, self.limits.speed_min)
        self.static_torque = np.zeros(self.n)
        self.torque = np.zeros(self.n)
        self._update_coefficients()
        self._fresh = True
        self._stale = False

    def _update_coefficients(self) -> None:
        c = pressure_coefficients(self._k, self.application_speed)
        self._c2 = c[:, 0].copy()
        self._c1 = c[:, 1].copy()
        self._c0 = c[:, 2].copy()
        p0 = self._p0
        self._k_line = ((self._c2 * p0 + self._c1) * p0 + self._c0) / p0

    def step(self, chamber_pressure: np.ndarray, wheel_speed: np.ndarray) -> np.ndarray:
        p = np.minimum(chamber_pressure, self._pres)
        below = p <= self._ppo
        if self._fresh:
            self._fresh = False
            below_or_first = np.ones(self.n, dtype=bool)
        else:
            below_or_first = below
        if below_or_first.any():
            v = np.abs(wheel_speed) * self.speed_scale
            if not np.isfinite(v[below_or_first]).all():
                raise ValueError(f'hub speed must be finite where the brake is applied, got {wheel_speed}')
            np.clip(v, self.limits.speed_min, self.limits.speed_max, out=v)
            np.copyto(self.application_speed, v, where=below_or_first)
            self._stale = True
            if below.all():
                self.static_torque.fill(0.0)
                self.torque.fill(0.0)
                return self.torque
        if self._stale:
            self._update_coefficients()
            self._stale = False
        quad = (self._c2 * p + self._c1) * p + self._c0
        ts = np.where(p > self._p0, quad, self._k_line * p)
        ts[below] = 0.0
        np.maximum(ts, 0.0, out=ts)
        self.static_torque = ts
        h = self._half
        np.maximum(self.torque, ts - h, out=self.torque)
        np.minimum(self.torque, ts + np.minimum(h, ts), out=self.torque)
        return self.torque


def reference_chamber_step(pc: np.ndarray, target: np.ndarray, a_fill: np.ndarray, a_rise: np.ndarray,
                           a_fall: np.ndarray, tau_fill: np.ndarray, tau_rise: np.ndarray,
                           pushout: float, dt: float) -> np.ndarray:
    """The pre-kernel ChamberBank.step: returns the new pressures (a new array)."""
    rising = target > pc
    filling = rising & (pc <= pushout)
    alpha = np.where(rising, np.where(filling, a_fill, a_rise), a_fall)
    new = pc + alpha * (target - pc)
    crossed = filling & (new > pushout)
    if crossed.any():
        i = np.flatnonzero(crossed)
        tgt, p_old = target[i], pc[i]
        t_cross = tau_fill[i] * np.log((tgt - p_old) / (tgt - pushout))
        new[i] = tgt - (tgt - pushout) * np.exp(-(dt - t_cross) / tau_rise[i])
    return new


class ReferencePneumatics:
    """Treadle → DelayLine(s) → modulator_target → chambers (the pre-kernel AirBrakePneumatics.step)."""

    def __init__(self, pn: AirBrakePneumatics) -> None:
        self.dt = pn.dt
        self.reservoir = pn.reservoir
        tv = pn.treadle
        self._a_rise, self._a_fall = tv._a_rise, tv._a_fall
        ch = pn.chambers
        self._ch = (ch._a_fill.copy(), ch._a_rise.copy(), ch._a_fall.copy(), ch._tau_fill.copy(),
                    ch._tau_rise.copy(), ch.pushout, ch.dt)
        s = pn.delay_steps
        d = {k: v * pn.dt for k, v in s.items()}
        if pn.tractor_control == 'pneumatic':
            self._line = DelayLine([d['steer'], d['drive'], d['trailer']], pn.dt)
            self._ecbs_line = None
        else:
            self._line = DelayLine([d['trailer']], pn.dt)
            self._ecbs_line = DelayLine([d['steer'], d['drive']], pn.dt)
        self.modulator_supply = np.zeros(10)
        self.reset()

    def reset(self) -> None:
        self.control_pressure = 0.0
        self._line.reset()
        if self._ecbs_line is not None:
            self._ecbs_line.reset()
        self.chamber_pressure = np.zeros(10)
        self.modulator_supply.fill(0.0)

    def step(self, reference: float, hub_mode: np.ndarray | None) -> np.ndarray:
        ref = min(max(reference, 0.0), self.reservoir)
        self._line.push(self.control_pressure)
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
        p = self.control_pressure
        a = self._a_rise if ref > p else self._a_fall
        self.control_pressure = p + a * (ref - p)
        target = supply if hub_mode is None else modulator_target(hub_mode, supply, self.chamber_pressure)
        self.chamber_pressure = reference_chamber_step(self.chamber_pressure, target, *self._ch)
        return self.chamber_pressure


class ReferenceActuation(BrakeActuation):
    """BrakeActuation with the reference banks and the pre-kernel ``step``; construction, ``reset``
    and the readable state are BrakeActuation's own."""

    def __init__(self, config: BrakeConfig, rolling_radius: float, dt: float = 1e-3) -> None:
        super().__init__(config, rolling_radius, dt)
        self.pneumatics = ReferencePneumatics(self.pneumatics)
        self.torque_bank = ReferenceTorqueBank(self.torque_bank)

    def step(self, treadle_demand: float, channel_modes: np.ndarray | None,
             hub_speed_true: np.ndarray) -> np.ndarray:
        if not math.isfinite(treadle_demand):
            raise ValueError(f'treadle demand must be finite, got {treadle_demand!r}')
        if self._pristine:
            if treadle_demand <= 0.0 and self.skip_idle:
                return self.torque_bank.torque
            self._pristine = False
        if channel_modes is None or channel_modes.min() == _BUILD:
            hub_mode = None
            self.hub_mode.fill(_BUILD)
        else:
            hub_mode = self.hub_mode
            np.take(channel_modes, HUB_CHANNEL, out=hub_mode)
        pc = self.pneumatics.step(treadle_demand, hub_mode)
        return self.torque_bank.step(pc, hub_speed_true)


def reference_brake_system(*args, **kwargs) -> BrakeSystem:
    """A BrakeSystem (same ABS ECUs) whose actuation is :class:`ReferenceActuation`."""
    bs = BrakeSystem(*args, **kwargs)
    bs.actuation = ReferenceActuation(bs.config, bs.vehicle.tires.rolling_radius, bs.dt)
    return bs

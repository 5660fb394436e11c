"""Sensor faults injected into a recorded or simulated stream of :class:`SensorFrame` (no ROS).

The observer's fault-tolerance tests and studies run a clean sensor stream through
:func:`inject_faults` and compare the observer's output with the output on the clean stream and with
the truth. A fault is one :class:`InjectedFault`: a channel, a kind, when it starts and how long it
lasts. Channels are the observer's inputs: ``yaw_rate``, ``lateral_accel``,
``longitudinal_accel``, ``handwheel_angle`` and wheel speeds, addressed per hub (``wheel:L4``),
per axle (``axle:2``: both hubs of axle 2) or per group (``wheels:drive`` axles 2–3,
``wheels:trailer`` axles 4–5, ``wheels:all``).

Kinds (``magnitude`` in the channel's SI unit, m/s for wheel speeds):

``stuck``      the value measured at the fault start, frozen (``magnitude`` given: frozen there)
``zero``       reads 0
``spike``      ``magnitude`` added in one frame every ``period`` s
``noise``      white noise of standard deviation ``magnitude`` added to every frame
``dropout``    not available (``nan``)
``bias``       ``magnitude`` added
``wrong_sign`` the value negated

A fault changes only the channel's value, never its time stamp: a stuck sensor that keeps sending
fresh frames is the hard case (a stale stamp the observer already rejects).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Iterable, Sequence

import numpy as np

from jackknife_ros.observer.sensor_frame import HUB_NAMES, SensorFrame

SCALAR_CHANNELS = ('yaw_rate', 'lateral_accel', 'longitudinal_accel', 'handwheel_angle')
FAULT_KINDS = ('stuck', 'zero', 'spike', 'noise', 'dropout', 'bias', 'wrong_sign')
#: Wheel-speed channel groups, by hub index (spec §0 hub order).
WHEEL_GROUPS = {'wheels:drive': (2, 3, 4, 5), 'wheels:trailer': (6, 7, 8, 9), 'wheels:all': tuple(range(10))}


def channel_hubs(channel: str) -> tuple[int, ...]:
    """Hub indices a wheel-speed channel name addresses (``()`` for the scalar channels).

    :raises ValueError: an unknown channel name.
    """
    if channel in SCALAR_CHANNELS:
        return ()
    if channel in WHEEL_GROUPS:
        return WHEEL_GROUPS[channel]
    kind, _, rest = channel.partition(':')
    if kind == 'wheel' and rest in HUB_NAMES:
        return (HUB_NAMES.index(rest),)
    if kind == 'axle' and rest in ('1', '2', '3', '4', '5'):
        a = int(rest) - 1
        return (2 * a, 2 * a + 1)
    raise ValueError(f'unknown sensor channel {channel!r} (scalar: {", ".join(SCALAR_CHANNELS)}; wheels: '
                     f'wheel:L1…R5, axle:1…5, {", ".join(WHEEL_GROUPS)})')


@dataclass(frozen=True)
class InjectedFault:
    """One fault on one channel (see the module docstring). Times in s, ``duration`` may be ``inf``."""

    channel: str
    kind: str
    start: float
    duration: float
    magnitude: float = math.nan
    period: float = 0.1

    def __post_init__(self) -> None:
        channel_hubs(self.channel)
        if self.kind not in FAULT_KINDS:
            raise ValueError(f'unknown fault kind {self.kind!r} (allowed: {", ".join(FAULT_KINDS)})')
        if not (math.isfinite(self.start) and self.duration > 0):
            raise ValueError(f'fault needs a finite start and a positive duration, got {self.start}, {self.duration}')
        if self.kind in ('spike', 'noise', 'bias') and not math.isfinite(self.magnitude):
            raise ValueError(f'a {self.kind} fault needs a finite magnitude')
        if self.kind == 'spike' and not self.period > 0:
            raise ValueError('a spike fault needs a positive period')

    @property
    def end(self) -> float:
        return self.start + self.duration

    def active(self, t: float) -> bool:
        return self.start <= t < self.end

    @property
    def label(self) -> str:
        m = '' if math.isnan(self.magnitude) else f' {self.magnitude:g}'
        return f'{self.channel} {self.kind}{m}'


def _faulty(kind: str, value: float, held: float, magnitude: float, spike_now: bool,
            noise: float) -> float:
    if math.isnan(value):
        return value      # a sensor that is not there (a hub without one) cannot fail
    if kind == 'stuck':
        return held
    if kind == 'zero':
        return 0.0
    if kind == 'spike':
        return value + magnitude if spike_now else value
    if kind == 'noise':
        return value + noise
    if kind == 'dropout':
        return math.nan
    if kind == 'bias':
        return value + magnitude
    return -value   # wrong_sign


def inject_faults(frames: Sequence[SensorFrame], faults: Iterable[InjectedFault],
                  seed: int = 0) -> list[SensorFrame]:
    """Copies of ``frames`` with ``faults`` applied (the input is not modified). Reproducible for a
    given ``seed`` (noise faults)."""
    faults = tuple(faults)
    rng = np.random.default_rng(seed)
    held: dict[tuple[int, int], float] = {}
    next_spike = [ft.start for ft in faults]
    out: list[SensorFrame] = []
    for f in frames:
        t = f.t
        active = [(i, ft) for i, ft in enumerate(faults) if ft.active(t)]
        if not active:
            out.append(f)
            continue
        g = replace(f, wheel_speed=np.array(f.wheel_speed, dtype=float, copy=True))
        for i, ft in active:
            spike_now = ft.kind == 'spike' and t >= next_spike[i] - 1e-9
            if spike_now:
                next_spike[i] += ft.period * (math.floor((t - next_spike[i]) / ft.period + 1e-9) + 1)
            if ft.channel in SCALAR_CHANNELS:
                value = getattr(g, ft.channel)
                key = (i, -1)
                if key not in held:
                    held[key] = value if math.isnan(ft.magnitude) or ft.kind != 'stuck' else ft.magnitude
                noise = float(rng.standard_normal()) * ft.magnitude if ft.kind == 'noise' else 0.0
                setattr(g, ft.channel, _faulty(ft.kind, value, held[key], ft.magnitude, spike_now, noise))
            else:
                for h in channel_hubs(ft.channel):
                    value = float(g.wheel_speed[h])
                    key = (i, h)
                    if key not in held:
                        held[key] = value if math.isnan(ft.magnitude) or ft.kind != 'stuck' else ft.magnitude
                    noise = float(rng.standard_normal()) * ft.magnitude if ft.kind == 'noise' else 0.0
                    g.wheel_speed[h] = _faulty(ft.kind, value, held[key], ft.magnitude, spike_now, noise)
        out.append(g)
    return out

"""Wall-clock bookkeeping of the plant's realtime schedule, without ROS.

The realtime plant runs one control period per ``period`` (10 ms) on a fixed wall-clock grid
``t0 + k·period``. Budget of one period (what each party may use; :data:`BUDGET`):

=============================  ======  =====================================================
from the slot start            ms      what happens
=============================  ======  =====================================================
0 … ``plant_frames``           2       plant: deadline check of the previous period, driver,
                                       sensors, sensor topics, the period's frames on the bus
… ``brake_answer``             +5      brake node: demand received, ten 1 ms brake steps,
                                       the answer on the bus; plant: answer decoded
… ``deadline``                 10      the next slot: an answer still incomplete is a
                                       *deadline miss* (last torque held); a modulator
                                       command for an earlier period is a *late answer*
=============================  ======  =====================================================

The 3 ms between ``brake_answer`` and the deadline are scheduling slack for a loaded machine.
:class:`PeriodClock` places each tick on the grid (how late it came, slots skipped when a tick
came more than a period late) and :class:`Window` keeps recent samples for percentiles.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class Budget:
    """Offsets from the slot start, s: the plant's frames out, the brake answer in, the deadline."""

    plant_frames: float
    brake_answer: float
    deadline: float


#: The budget of a 10 ms period (module docstring).
BUDGET = Budget(plant_frames=0.002, brake_answer=0.007, deadline=0.010)


class Window:
    """The newest ``size`` samples of a quantity (e.g. seconds) and its maximum over the whole run."""

    def __init__(self, size: int = 1000) -> None:
        self._samples: deque[float] = deque(maxlen=size)
        self.count = 0
        self.maximum = -math.inf

    def add(self, x: float) -> None:
        self._samples.append(x)
        self.count += 1
        if x > self.maximum:
            self.maximum = x

    def quantile(self, q: float) -> float:
        """Nearest-rank ``q`` quantile (0..1) of the kept samples; NaN when there are none."""
        if not self._samples:
            return math.nan
        s = sorted(self._samples)
        return s[min(len(s) - 1, max(0, math.ceil(q * len(s)) - 1))]

    def summary(self, name: str, scale: float = 1e3, unit: str = 'ms') -> dict[str, float]:
        """``{name_p50_ms, name_p99_ms, name_max_ms}`` (scaled by ``scale``)."""
        top = self.maximum if self.count else math.nan
        return {f'{name}_p50_{unit}': self.quantile(0.5) * scale,
                f'{name}_p99_{unit}': self.quantile(0.99) * scale,
                f'{name}_max_{unit}': top * scale}


class PeriodClock:
    """The fixed wall-clock grid of a realtime loop.

    :meth:`start` sets slot 0 at ``now``; :meth:`tick` takes the wall time of each following
    timer call, records how late it came against its slot (:attr:`lateness`) and returns how
    many slots were skipped (a tick more than one period late: the loop fell behind the wall
    clock, counted in :attr:`overruns`).
    """

    def __init__(self, period: float) -> None:
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f'period must be positive, got {period!r}')
        self.period = float(period)
        self.t0 = math.nan
        self.slot = 0
        self.overruns = 0
        self.lateness = Window()

    def start(self, now: float) -> None:
        self.t0 = now
        self.slot = 0

    def slot_start(self, slot: int | None = None) -> float:
        """Wall time of ``slot`` (default the current one), s."""
        return self.t0 + (self.slot if slot is None else slot) * self.period

    def tick(self, now: float) -> int:
        # A tick a hair early (timer rounding) belongs to the slot it was meant for.
        slot = max(self.slot + 1, int(math.floor((now - self.t0) / self.period + 1e-6)))
        skipped = slot - self.slot - 1
        self.overruns += skipped
        self.slot = slot
        self.lateness.add(max(0.0, now - self.slot_start()))
        return skipped

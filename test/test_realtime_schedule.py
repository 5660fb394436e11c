"""The realtime plant's wall-clock bookkeeping (sim_nodes.realtime): ticks placed on the fixed grid,
late ticks measured, skipped slots counted; windowed quantiles."""
from __future__ import annotations

import math

import pytest

from sim_nodes.realtime import BUDGET, PeriodClock, Window


def test_ticks_are_placed_on_the_grid_and_skipped_slots_are_overruns():
    clock = PeriodClock(0.01)
    clock.start(100.0)
    assert clock.tick(100.0101) == 0 and clock.slot == 1          # 0.1 ms late
    assert clock.tick(100.0199999) == 0 and clock.slot == 2       # a hair early: its own slot
    assert clock.tick(100.0445) == 1 and clock.slot == 4          # more than a period late: slot 3 skipped
    assert clock.tick(100.0502) == 0 and clock.slot == 5
    assert clock.overruns == 1
    assert clock.slot_start() == pytest.approx(100.05)
    assert clock.lateness.quantile(0.5) == pytest.approx(0.0001, abs=1e-9)     # of 0.1, 0, 4.5, 0.2 ms
    assert clock.lateness.maximum == pytest.approx(0.0045, abs=1e-9)
    with pytest.raises(ValueError):
        PeriodClock(0.0)


def test_window_quantiles_keep_the_newest_samples_and_the_run_maximum():
    w = Window(size=4)
    assert math.isnan(w.quantile(0.5))
    for x in (9.0, 1.0, 2.0, 3.0, 4.0):
        w.add(x)
    assert w.count == 5 and w.maximum == 9.0              # the maximum outlives the window
    assert w.quantile(0.5) == 2.0 and w.quantile(0.99) == 4.0 and w.quantile(0.0) == 1.0
    assert w.summary('lag') == {'lag_p50_ms': 2000.0, 'lag_p99_ms': 4000.0, 'lag_max_ms': 9000.0}


def test_budget_leaves_slack_before_the_deadline():
    assert 0 < BUDGET.plant_frames < BUDGET.brake_answer < BUDGET.deadline == 0.01

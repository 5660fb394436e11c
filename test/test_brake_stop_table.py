"""The straight-stop matrix of docs/brakes.md (sim_nodes.brakes.stop_table) as physical statements:
every load (empty, half GVW, GVW) × brake system × surface, both ECUs on and off (issue 15)."""
from __future__ import annotations

import math

import pytest

from jackknife_ros.vehicle.params import GRAVITY, load_vehicle
from sim_nodes.brakes.config import load_brake_config
from sim_nodes.brakes.stop_table import (
    BRAKES,
    FMVSS121_LIMIT_M,
    LOADS,
    SURFACES,
    matrix_markdown,
    stop_cell,
    stop_matrix,
)

pytestmark = pytest.mark.slow     # 36 stops, about a minute and a half

#: UN ECE R13 Annex 13: an ABS uses at least 75 % of the adhesion (ε = z_AL / k_M ≥ 0.75).
MIN_ADHESION_UTILISATION = 0.75
CONFIGS = {n: load_brake_config(n) for n in BRAKES}


@pytest.fixture(scope='module')
def matrix():
    cells = stop_matrix({n: load_vehicle(n) for n in LOADS}, CONFIGS)
    return {(c.vehicle, c.brakes, c.mu, c.abs_mode): c for c in cells}


def _pairs(matrix):
    for (veh, brk, mu, mode), on in matrix.items():
        if mode == 'on':
            yield veh, brk, mu, on, matrix[(veh, brk, mu, 'off')]


def test_abs_is_never_longer_than_locked_wheels_and_shorter_on_low_friction(matrix):
    for veh, brk, mu, on, off in _pairs(matrix):
        case = (veh, brk, mu)
        assert on.stopping_distance_m <= 1.03 * off.stopping_distance_m, case
        if mu < 0.5:
            assert on.stopping_distance_m < off.stopping_distance_m, case


def test_dry_stops_from_60_mph_meet_fmvss_121(matrix):
    mu, mph = SURFACES[0]
    assert mph == 60.0
    for veh in LOADS:
        for brk in BRAKES:
            assert matrix[(veh, brk, mu, 'on')].stopping_distance_m <= FMVSS121_LIMIT_M[veh], (veh, brk)


def test_abs_uses_the_adhesion_where_the_road_limits_the_stop(matrix):
    # On wet and snow every brake can exceed the road's grip, so the deceleration measures the ABS:
    # MFDD ≥ ε·μ·g, and (friction limit) never above μ·g.
    for veh, brk, mu, on, _ in _pairs(matrix):
        if mu < 0.5:
            assert MIN_ADHESION_UTILISATION * mu * GRAVITY <= on.mfdd_mps2 <= mu * GRAVITY, (veh, brk, mu)


def test_no_controlled_wheel_locks_and_locked_wheels_do(matrix):
    # While an ECU controls (reference above its cut-out), none of its wheels stays at |κ| ≥ 95 %
    # longer than a small part of one ABS cycle (2–5 Hz: 200–500 ms); without ABS they slide.
    for veh, brk, mu, on, off in _pairs(matrix):
        assert on.longest_controlled_lock_s <= 0.05, (veh, brk, mu, on.locked_wheel)
        if mu < 0.5:
            assert off.longest_controlled_lock_s > 1.0, (veh, brk, mu)


def test_mean_slip_of_each_controlled_axle_is_on_the_stable_side(matrix):
    peak = CONFIGS['air_drum'].tire_curve.peak_slip
    for veh, brk, mu, on, _ in _pairs(matrix):
        for axle, slip in on.axle_mean_slip.items():
            if not math.isnan(slip):          # NaN: that channel never had to cycle
                assert 0.0 < slip < peak, (veh, brk, mu, axle)


def test_trailer_reference_never_runs_above_the_vehicle(matrix):
    for veh, brk, mu, on, _ in _pairs(matrix):
        assert on.reference_excess['trailer'] <= 0.02, (veh, brk, mu)
        assert on.reference_excess['tractor'] <= 0.02, (veh, brk, mu)


def test_matrix_markdown_has_a_row_per_case(matrix):
    text = matrix_markdown(list(matrix.values()), CONFIGS['air_drum'].tire_curve.peak_slip)
    rows = [line for line in text.splitlines() if line.startswith('| empty') or line.startswith('| gvw')]
    assert len(rows) == 2 * 2 * len(BRAKES) * len(SURFACES)
    with pytest.raises(KeyError):
        matrix_markdown([stop_cell(load_vehicle('empty'), CONFIGS['air_drum'], 0.2, 30.0, 'on')], 0.16)

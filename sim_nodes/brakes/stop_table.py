"""The straight-stop matrix of ``docs/brakes.md``: every load × brake system × surface, ABS on and off.

Each cell is one :func:`~sim_nodes.brakes.straight_stop.simulate_stop` (full treadle, 100 psi in
0.3 s) and reports what issue 15 asks of the ABS, measured on the run's own time series:

* stopping distance, mean fully developed deceleration (MFDD) and the **adhesion utilisation**
  ``ε = MFDD / (μ·g)`` (UN ECE R13 Annex 13 calls the ratio of braking rate with ABS to the
  available adhesion ε and asks ε ≥ 0.75);
* per controlled axle, the mean slip while its channel is in an ABS cycle (to compare with the
  tire curve's peak slip: below it is the stable side);
* the longest lock (``κ ≤ −0.95``) of any wheel while its ECU controls it (reference above the
  ECU's cut-out speed: below it the driver's pressure passes by design);
* how far each ECU's reference speed runs above the true speed after the first
  :data:`REFERENCE_GRACE_S` of the stop while it controls (the trailer ECU's must stay within 2 %).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from jackknife_ros.vehicle.params import GRAVITY, VehicleParams
from sim_nodes.brakes.abs_controller import WHEEL_NAMES
from sim_nodes.brakes.config import BrakeConfig
from sim_nodes.brakes.straight_stop import AXLE_LABELS, LOCK_SLIP, simulate_stop

MPS_PER_MPH = 0.44704
#: Surfaces of the matrix: (μ, initial speed mph). Dry at 60 mph (FMVSS 121's stopping-distance
#: speed), wet and snow at 30 mph (issue 15).
SURFACES = ((0.9, 60.0), (0.4, 30.0), (0.2, 30.0))
LOADS = ('empty', 'half_gvw', 'gvw')
BRAKES = ('air_drum', 'ecbs_disc')
#: FMVSS 121 S5.3.1 truck-tractor stopping distances from 60 mph: lightly loaded 235 ft, loaded
#: 250 ft (issue 15 applies the loaded one to half GVW and GVW).
FMVSS121_LIMIT_M = {'empty': 235 * 0.3048, 'half_gvw': 250 * 0.3048, 'gvw': 250 * 0.3048}
REFERENCE_GRACE_S = 0.2
#: Hub indices of each ECU (tractor L1 … R3, trailer L4 … R5).
ECU_HUBS = {'tractor': np.arange(0, 6), 'trailer': np.arange(6, 10)}


@dataclass(frozen=True)
class StopCell:
    """One cell of the matrix (SI, slips as |κ| fractions)."""

    vehicle: str
    brakes: str
    mu: float
    speed_mph: float
    abs_mode: str
    stopping_distance_m: float
    mfdd_mps2: float
    adhesion_utilisation: float
    axle_mean_slip: dict[str, float]      # per axle, while its channel cycles (NaN: never did)
    longest_controlled_lock_s: float
    locked_wheel: str | None
    reference_excess: dict[str, float]    # per ECU, max (vref − V)/V after the grace time
    cycle_hz: dict[str, float]            # per channel

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def stop_cell(vehicle: VehicleParams, brakes: BrakeConfig, mu: float, speed_mph: float,
              abs_mode: str) -> StopCell:
    """Run one stop with both ECUs in ``abs_mode`` and measure it (see the module docstring)."""
    r = simulate_stop(vehicle, brakes, abs_mode, abs_mode, mu=mu, speed=speed_mph * MPS_PER_MPH,
                      record=True)
    s = r.series
    t, v, kappa, vref = s['t'], s['speed'], s['slip'], s['reference_speed']
    lock, wheel = 0.0, None
    excess: dict[str, float] = {}
    for u, (ecu, hubs) in enumerate(ECU_HUBS.items()):
        cut_out = (brakes.abs_tractor, brakes.abs_trailer)[u].min_speed
        controlling = (vref[:, u] > cut_out) & (v > 0)
        if abs_mode == 'off':
            excess[ecu] = math.nan
        else:
            late = controlling & (t >= REFERENCE_GRACE_S)
            excess[ecu] = float(np.max((vref[late, u] - v[late]) / v[late])) if late.any() else math.nan
        gate = controlling if abs_mode != 'off' else v > cut_out
        for h in hubs:
            run = _longest_run(gate & (kappa[:, h] <= LOCK_SLIP)) * r.settings['dt_s']
            if run > lock:
                lock, wheel = run, WHEEL_NAMES[h]
    return StopCell(
        vehicle=vehicle.name, brakes=brakes.name, mu=mu, speed_mph=speed_mph, abs_mode=abs_mode,
        stopping_distance_m=r.stopping_distance_m, mfdd_mps2=r.mfdd_mps2,
        adhesion_utilisation=r.mfdd_mps2 / (mu * GRAVITY),
        axle_mean_slip={a: r.axle_slip[a]['mean_slip_in_abs_cycle'] for a in AXLE_LABELS},
        longest_controlled_lock_s=lock, locked_wheel=wheel, reference_excess=excess,
        cycle_hz={name: ch['cycle_hz'] for name, ch in r.channels.items()})


def _longest_run(mask: np.ndarray) -> int:
    """Length of the longest run of True in ``mask`` (samples)."""
    if not mask.any():
        return 0
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.view(np.int8), [0]))))
    return int(np.max(edges[1::2] - edges[::2]))


def stop_matrix(vehicles: dict[str, VehicleParams], brakes: dict[str, BrakeConfig],
                surfaces=SURFACES, modes=('on', 'off'), progress=None) -> list[StopCell]:
    """Every combination, in the order vehicle, brake system, surface, ABS mode. ``progress``:
    optional callable given each finished cell."""
    cells = []
    for vp in vehicles.values():
        for bc in brakes.values():
            for mu, mph in surfaces:
                for mode in modes:
                    cells.append(stop_cell(vp, bc, mu, mph, mode))
                    if progress is not None:
                        progress(cells[-1])
    return cells


def _pct(x: float) -> str:
    return '—' if x != x else f'{100 * x:.1f}'


def matrix_markdown(cells: list[StopCell], peak_slip: float) -> str:
    """The tables of ``docs/brakes.md`` for a matrix with ABS on and off in every cell."""
    by = {(c.vehicle, c.brakes, c.mu, c.abs_mode): c for c in cells}
    keys = list(dict.fromkeys((c.vehicle, c.brakes, c.mu, c.speed_mph) for c in cells))
    head = ('| vehicle | brakes | μ | from | ABS on, m | ABS off, m | on/off | FMVSS 121 | MFDD, g | ε | '
            'longest lock on / off, s | ref. above true, tractor / trailer, % |')
    out = [head, '|' + '---|' * (head.count('|') - 1)]
    for veh, brk, mu, mph in keys:
        on, off = by[(veh, brk, mu, 'on')], by[(veh, brk, mu, 'off')]
        limit = f'{FMVSS121_LIMIT_M[veh]:.1f} m' if mu == SURFACES[0][0] and veh in FMVSS121_LIMIT_M else ''
        out.append(
            f'| {veh} | {brk} | {mu:g} | {mph:g} mph | {on.stopping_distance_m:.1f} | '
            f'{off.stopping_distance_m:.1f} | {on.stopping_distance_m / off.stopping_distance_m:.3f} | '
            f'{limit} | {on.mfdd_mps2 / GRAVITY:.3f} | {on.adhesion_utilisation:.2f} | '
            f'{on.longest_controlled_lock_s:.3f} / {off.longest_controlled_lock_s:.2f} | '
            f'{_pct(on.reference_excess["tractor"])} / {_pct(on.reference_excess["trailer"])} |')
    out += ['', f'Mean slip of each axle while its channel is in an ABS cycle, % (ABS on; the tire '
                 f'curve peaks at {100 * peak_slip:.0f} %, below it is the stable side; — : the '
                 f'channel never cycled, its brakes could not reach the peak):', '']
    head2 = '| vehicle | brakes | μ | ' + ' | '.join(a.replace('_', ' ') for a in AXLE_LABELS) + ' |'
    out += [head2, '|' + '---|' * (head2.count('|') - 1)]
    for veh, brk, mu, _ in keys:
        on = by[(veh, brk, mu, 'on')]
        out.append(f'| {veh} | {brk} | {mu:g} | '
                   + ' | '.join(_pct(on.axle_mean_slip[a]) for a in AXLE_LABELS) + ' |')
    return '\n'.join(out) + '\n'

"""A whole driver period of the in-process simulator in one compiled call.

Where nothing from outside acts between a period's sensor frame and its steps (no intervention),
:func:`run_compiled_periods` replaces, in :func:`sim_nodes.simulation.run_periods`, the period's
two compiled calls (:func:`~sim_nodes.period_kernel.period_world` for the driver, road, records
and sensors; :func:`~sim_nodes.substeps.brake_plant_steps` for the ECU ticks, brake and plant
steps) and the Python between them by :func:`world_and_steps`, which runs both back to back when
the period does not end the run (:func:`period_ends`: the end conditions of
:meth:`ScenarioRun._close_period <sim_nodes.simulation.ScenarioRun._close_period>`, which still
decides the events and the end reason). Same functions, same order, same numbers
(``test/test_simulation_fast_path.py``).
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable

import numpy as np

from jackknife_ros.common.jit import njit
from sim_nodes.brakes.abs_kernel import _pmax, _pmin, ecu_flags
from sim_nodes.period_kernel import R_LANE_OFFSET, period_world
from sim_nodes.plant.dynamics import IGAM, IOMEGA, IU
from sim_nodes.substeps import after_steps, batches, brake_plant_steps, run_substeps, steps_head, steps_tail

if TYPE_CHECKING:
    from sim_nodes.brakes.system import BrakeSystem
    from sim_nodes.interventions import Intervention
    from sim_nodes.simulation import ScenarioRun

#: A lane-following run ends once the tractor CG is this far from the lane centre, m.
LEFT_ROAD_M = 25.0


@njit
def period_ends(k: int, y: np.ndarray, rec: np.ndarray, contact_angle: float, braked: bool, min_speed: float,
                closed_loop: bool, n_out: int) -> bool:
    """Whether period ``k`` ends the run: the bodies touch, a braked rig has stopped, a
    lane-following one has left the road, or the run is over."""
    return (abs(y[IGAM]) >= contact_angle or (braked and y[IU] < min_speed)
            or (closed_loop and abs(rec[R_LANE_OFFSET, k]) > LEFT_ROAD_M) or k == n_out)


def _parameters(fn: Callable) -> list[str]:
    code = getattr(fn, 'py_func', fn).__code__
    return list(code.co_varnames[:code.co_argcount])


_STEPS = _parameters(brake_plant_steps)
#: How :func:`world_and_steps`' trailing arguments split: :func:`period_world`'s, then
#: :func:`brake_plant_steps`' before its reference pressure, between its idle flag and the steer,
#: and after the steer (constants, so the compiled slices are fixed).
N_WORLD = len(_parameters(period_world))
N_HEAD = _STEPS.index('reference')
N_TAIL = _STEPS.index('steer') - _STEPS.index('idle') - 1
N_AFTER = len(_STEPS) - _STEPS.index('steer') - 1
_HEAD_END = N_WORLD + N_HEAD
_TAIL_END = _HEAD_END + N_TAIL
_AFTER_END = _TAIL_END + N_AFTER


@njit
def world_and_steps(chamber_pressure: np.ndarray, torque: np.ndarray, rec: np.ndarray, hub: np.ndarray,
                    tractor_i: np.ndarray, tractor_c: np.ndarray, trailer_i: np.ndarray, trailer_c: np.ndarray,
                    contact_angle: float, braked: bool, min_speed: float, closed_loop: bool, n_out: int,
                    may_idle: bool, reservoir: float, period: float, *args):
    """One period: :func:`period_world`, the brake system's chamber pressures and torques
    recorded, both ECUs' flags taken for the brake status, and unless the period ends the run
    (:func:`period_ends`) or its treadle demand is not finite, :func:`brake_plant_steps` and the
    distance travelled over the period.

    ``args``: the arguments of :func:`period_world` (``N_WORLD``), then those of
    :func:`brake_plant_steps` but the reference pressure, the idle flag and the steer, which this
    computes (``N_HEAD``, ``N_TAIL``, ``N_AFTER``: the arguments before, between and after).
    ``may_idle``: the actuation has never been applied (and may skip idle steps); ``reservoir``:
    the treadle reference's limit, Pa; ``period``: the driver period, s. Returns (world done,
    the world's outputs (steer … hand wheel), tractor failed, tractor active, trailer failed,
    trailer active, stepped, idle, reference, then :func:`brake_plant_steps`' returns, distance
    travelled m); flat arguments keep the call's own cost low (tuples are typed in Python)."""
    world = args[:N_WORLD]
    head = args[N_WORLD:_HEAD_END]
    tail = args[_HEAD_END:_TAIL_END]
    after = args[_TAIL_END:_AFTER_END]
    out = period_world(*world)
    k, travelled = world[0], world[2]
    done, steer, treadle, heading_error, lane_k, lifted, yaw_s, ay_s, ax_s, hw_s = out
    failed_tr, active_tr = ecu_flags(tractor_i, tractor_c)
    failed_tl, active_tl = ecu_flags(trailer_i, trailer_c)
    y = tail[-1]
    stepped, idle, reference = False, False, 0.0
    ran, pressure, fresh, kingpin, plant_t, synced_tr, synced_tl = 0, tail[0], tail[1], after[-2], head[-1], \
        head[9], head[10]
    if done:
        hub[0, k] = chamber_pressure
        hub[1, k] = torque
        if math.isfinite(treadle) and not period_ends(k, y, rec, contact_angle, braked, min_speed, closed_loop,
                                                      n_out):
            stepped = True
            idle = may_idle and treadle <= 0.0
            reference = _pmin(_pmax(treadle, 0.0), reservoir)
            ran, pressure, fresh, kingpin, plant_t, synced_tr, synced_tl = brake_plant_steps(
                *head, reference, idle, *tail, steer, *after)
            if ran == head[0]:
                travelled += y[IU] * period
    return (done, steer, treadle, heading_error, lane_k, lifted, yaw_s, ay_s, ax_s, hw_s, failed_tr, active_tr,
            failed_tl, active_tl, stepped, idle, reference, ran, pressure, fresh, kingpin, plant_t, synced_tr,
            synced_tl, travelled)


#: :func:`world_and_steps`' own arguments, before those it passes on.
N_FIXED = len(_parameters(world_and_steps))


def compiles(run: 'ScenarioRun', brakes: 'BrakeSystem', intervention: 'Intervention | None') -> bool:
    """Whether :func:`run_compiled_periods` can run this pair: no intervention, the compiled world
    and the compiled steps."""
    return intervention is None and run._period is not None and batches(run.plant, brakes)


def run_compiled_periods(run: 'ScenarioRun', brakes: 'BrakeSystem',
                         until: Callable[['ScenarioRun'], bool] | None = None) -> bool:
    """:func:`~sim_nodes.simulation.run_periods` without an intervention, one compiled call per
    period (a period the compiled world declines takes the two-call path)."""
    from sim_nodes.simulation import ecu_status

    plant, act, state = run.plant, brakes.actuation, run._period
    tr, tl = brakes.tractor_abs, brakes.trailer_abs
    limits = brakes.config.limits
    while until is None or not until(run):
        if run.finished:
            return True
        t = run._start_period()
        out = world_and_steps(
            brakes.chamber_pressure, brakes.torque, run._rec, run._hub, tr.blocks[1], tr.blocks[2], tl.blocks[1],
            tl.blocks[2], plant.contact_angle, run.events['brake_time'] is not None, run.cfg.min_speed,
            run.closed_loop, run.n_out, act._pristine and act.skip_idle, act.pneumatics.reservoir,
            run.cfg.driver_period, *state.world_arguments(run, t),
            *steps_head(plant, brakes, run.substeps, run.lost_hub, run.lost_from), *steps_tail(plant, brakes),
            run._drive, *plant.kernel_arguments(), plant.kingpin_load, IOMEGA)
        if not out[0]:                   # a plant state the compiled world declines
            cmd = run._close_period(t, *run._world(t, brakes))
            if cmd is None:
                return True
            run_substeps(plant, brakes, run.substeps, cmd.steer, cmd.treadle, cmd.drive, run.lost_hub, run.lost_from)
            run.end_period()
            continue
        (_, steer, treadle, heading_error, lane_k, lifted, yaw_s, ay_s, ax_s, hw_s, failed_tr, active_tr,
         failed_tl, active_tl, stepped, idle, reference, *steps, travelled) = out
        demand = min(max(float(treadle) / limits.reservoir, 0.0), 1.0)
        status = demand, ecu_status(tr.mode, failed_tr, active_tr), ecu_status(tl.mode, failed_tl, active_tl)
        run.frame = run.sensors.frame(t, yaw_s, ay_s, ax_s, hw_s, state.wheel_out.copy(), status)
        run._last_steer = steer
        cmd = run._close_period(t, steer, treadle, heading_error, lane_k, lifted)
        if not stepped:
            if cmd is not None:
                act.idle(treadle)         # a demand that is not finite: refused as the reference does
                raise RuntimeError('compiled period ended the run where the run goes on')
            return True
        if cmd is None:
            raise RuntimeError('compiled period stepped a run that has ended')
        if act._pristine and not idle:
            act._pristine = False
        after_steps(plant, brakes, run.substeps, idle, reference, *steps)
        run._travelled = travelled
    return False

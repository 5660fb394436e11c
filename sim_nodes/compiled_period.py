"""Whole driver periods of the in-process simulator, many in one compiled call.

Where nothing from outside acts between a period's sensor frame and its steps (no intervention),
:func:`run_compiled_periods` replaces, in :func:`sim_nodes.simulation.run_periods`, each period's
two compiled calls (:func:`~sim_nodes.period_kernel.period_world` for the driver, road, records
and sensors; :func:`~sim_nodes.substeps.brake_plant_steps` for the ECU ticks, brake and plant
steps) and the Python around them by :func:`run_batch`, which runs period after period for as
long as no period needs Python: one where the brakes are applied, one with an event or the end of
the run (:func:`period_ends`: the end conditions of :meth:`ScenarioRun._close_period
<sim_nodes.simulation.ScenarioRun._close_period>`, which still decides the events and the end
reason), one the compiled world declines. Those run on the Python path; the sensor frames of the
batch are built afterwards. Same functions, same order, same numbers
(``test/test_simulation_fast_path.py``).
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable

import numpy as np

from jackknife_ros.common.jit import njit
from sim_nodes.brakes.abs_kernel import py_max, py_min, ecu_flags
from sim_nodes.brakes.torque import bad_hub_speed
from sim_nodes.period_kernel import R_LANE_OFFSET, S_FIRST_STEER, period_world
from sim_nodes.plant.dynamics import IGAM, IOMEGA, IU
from sim_nodes.substeps import batches, brake_plant_steps, run_substeps, steps_head, steps_tail

if TYPE_CHECKING:
    from jackknife_ros.observer.sensor_frame import SensorFrame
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
#: How :func:`run_batch`'s trailing arguments split: :func:`period_world`'s, then
#: :func:`brake_plant_steps`' before its reference pressure, between its idle flag and the steer,
#: and after the steer (constants, so the compiled slices are fixed).
N_WORLD = len(_parameters(period_world))
N_HEAD = _STEPS.index('reference')
N_TAIL = _STEPS.index('steer') - _STEPS.index('idle') - 1
N_AFTER = len(_STEPS) - _STEPS.index('steer') - 1
_WORLD_REST = N_WORLD - 5
_HEAD_END = _WORLD_REST + N_HEAD
_TAIL_END = _HEAD_END + N_TAIL
_AFTER_END = _TAIL_END + N_AFTER


# What stopped a batch (run_batch's first return): every period asked for done; the random
# numbers drawn ahead are used up; the period after the last done must start in Python (a brake
# trigger, a plant state the compiled world declines); its world is done but Python must close it
# (an event, the end of the run, a demand that is not finite); its steps stopped on a non-finite
# hub speed.
DONE, NEED_DRAWS, START_IN_PYTHON, CLOSE_IN_PYTHON, STEPS_FAILED = range(5)
# A period's row of run_batch's outputs: the sensed yaw rate, lateral and longitudinal
# acceleration, hand wheel, ten wheel speeds, then the treadle demand, both ECUs' flags (failed,
# active), steer, heading error, lane curvature, a wheel lifted.
O_YAW, O_AY, O_AX, O_HANDWHEEL, O_WHEELS = 0, 1, 2, 3, 4
O_TREADLE = O_WHEELS + 10
O_FAILED_TR, O_ACTIVE_TR, O_FAILED_TL, O_ACTIVE_TL, O_STEER, O_HEADING_ERROR, O_LANE_K, O_LIFTED = \
    range(O_TREADLE + 1, O_TREADLE + 9)
N_OUT = O_LIFTED + 1


@njit
def run_batch(n_periods: int, first_k: int, n_out: int, period: float, travelled: float, last_steer: float,
              pristine: bool, skip_idle: bool, trigger_pending: bool, brake_at: float, after_steer: bool,
              after_value: float, yaw_out_since: float, yaw_out_seen: bool, lifted_seen: bool, braked: bool,
              closed_loop: bool, contact_angle: float, min_speed: float, yaw_out: float, yaw_out_time: float,
              reservoir: float, per_period: int,
              draws: np.ndarray, at: np.ndarray, ds: np.ndarray, wheel_out: np.ndarray,
              chamber_pressure: np.ndarray, torque: np.ndarray, rec: np.ndarray, hub: np.ndarray,
              tractor_i: np.ndarray, tractor_c: np.ndarray, trailer_i: np.ndarray, trailer_c: np.ndarray,
              out: np.ndarray, *args):
    """Up to ``n_periods`` whole periods from period ``first_k``, each :func:`period_world`, the
    brake system's chamber pressures and torques recorded, both ECUs' flags, then
    :func:`brake_plant_steps` and the distance travelled, as long as nothing needs Python:
    ScenarioRun's brake trigger (``trigger_pending``: the treadle not yet applied; ``brake_at``,
    s, NaN: none; ``after_steer``, ``after_value``: applied that long after the first steering),
    an event (a wheel lifting first, ``lifted_seen``; a yaw-out: turned into the curve beyond
    ``yaw_out`` rad for ``yaw_out_time`` s, watched since ``yaw_out_since`` s, NaN: not turned in,
    ``yaw_out_seen``: reported before), the end of the run (:func:`period_ends`), random numbers to draw, a plant
    state the compiled world declines. ``out`` (n_periods, N_OUT) receives each period's row.

    ``args``: the arguments of :func:`period_world` after its first five (``N_WORLD - 5``), then
    those of :func:`brake_plant_steps` before its reference (``N_HEAD``), between its idle flag
    and its steer (``N_TAIL``) and after (``N_AFTER``), as they stand at ``first_k``. ``pristine``,
    ``skip_idle``: the actuation's idle state; ``reservoir``: the treadle reference's limit, Pa;
    ``period``: the driver period, s. Flat arguments keep the call's own cost low (tuples are
    typed in Python).

    Returns (what stopped it, periods done, distance travelled m, last steer rad, yaw-out watch
    since s, pristine, the actuation applied in the batch, its last reference Pa, then
    :func:`brake_plant_steps`' last returns but the step count: treadle pressure, fresh, kingpin
    load, plant time, synced ticks, and the brake steps done).
    """
    world_rest = args[:_WORLD_REST]
    head = args[_WORLD_REST:_HEAD_END]
    tail = args[_HEAD_END:_TAIL_END]
    after = args[_TAIL_END:_AFTER_END]
    steps, synced_tr, synced_tl, plant_t = head[1], head[9], head[10], head[-1]
    pressure, fresh, kingpin = tail[0], tail[1], after[-2]
    y = tail[-1]
    reference = 0.0
    applied = False
    code = DONE
    done = 0
    for j in range(n_periods):
        k = first_k + j
        t = k * period
        if trigger_pending:
            first_steer = ds[S_FIRST_STEER]
            if (brake_at == brake_at and t >= brake_at - 1e-9) or \
                    (after_steer and first_steer == first_steer and t >= first_steer + after_value - 1e-9):
                code = START_IN_PYTHON
                break
        if at[0] + per_period > draws.shape[0]:
            code = NEED_DRAWS
            break
        world = period_world(k, t, travelled, last_steer, kingpin, *world_rest)
        if not world[0]:
            code = START_IN_PYTHON
            break
        _, steer, treadle, heading_error, lane_k, lifted, yaw_s, ay_s, ax_s, hw_s = world
        row = out[j]
        row[O_YAW], row[O_AY], row[O_AX], row[O_HANDWHEEL] = yaw_s, ay_s, ax_s, hw_s
        row[O_WHEELS:O_WHEELS + 10] = wheel_out
        row[O_TREADLE], row[O_STEER], row[O_HEADING_ERROR], row[O_LANE_K] = treadle, steer, heading_error, lane_k
        row[O_LIFTED] = lifted
        row[O_FAILED_TR], row[O_ACTIVE_TR] = ecu_flags(tractor_i, tractor_c)
        row[O_FAILED_TL], row[O_ACTIVE_TL] = ecu_flags(trailer_i, trailer_c)
        hub[0, k] = chamber_pressure
        hub[1, k] = torque
        into_turn = heading_error * math.copysign(1.0, lane_k) if abs(lane_k) > 1e-6 else abs(heading_error)
        yaw_out_event = False
        if closed_loop and into_turn > yaw_out:
            since = t if yaw_out_since != yaw_out_since else yaw_out_since
            yaw_out_event = t - since >= yaw_out_time and not yaw_out_seen
        else:
            since = math.nan
        if (lifted and not lifted_seen) or yaw_out_event or not math.isfinite(treadle) \
                or period_ends(k, y, rec, contact_angle, braked, min_speed, closed_loop, n_out):
            code = CLOSE_IN_PYTHON
            break
        yaw_out_since = since
        idle = False
        if pristine:
            if treadle <= 0.0 and skip_idle:
                idle = True
            else:
                pristine = False
        period_reference = py_min(py_max(treadle, 0.0), reservoir)
        ran, pressure_now, fresh_now, kingpin, plant_t, synced_tr, synced_tl = brake_plant_steps(
            head[0], steps, *head[2:9], synced_tr, synced_tl, *head[11:14], plant_t, period_reference, idle,
            pressure, fresh, *tail[2:], steer, *after[:9], kingpin, after[10])
        steps += ran
        if not idle:
            reference, pressure, fresh, applied = period_reference, pressure_now, fresh_now, True
        last_steer = steer
        if ran < head[0]:
            code = STEPS_FAILED
            break
        travelled += y[IU] * period
        done += 1
    return (code, done, travelled, last_steer, yaw_out_since, pristine, applied, reference, pressure, fresh,
            kingpin, plant_t, synced_tr, synced_tl, steps)


#: :func:`run_batch`'s own arguments, before those it passes on.
N_FIXED = len(_parameters(run_batch))


def compiles(run: 'ScenarioRun', brakes: 'BrakeSystem', intervention: 'Intervention | None') -> bool:
    """Whether :func:`run_compiled_periods` can run this pair: no intervention, the compiled world
    and the compiled steps."""
    return intervention is None and run._period is not None and batches(run.plant, brakes)


def run_compiled_periods(run: 'ScenarioRun', brakes: 'BrakeSystem',
                         until: Callable[['ScenarioRun'], bool] | None = None) -> bool:
    """:func:`~sim_nodes.simulation.run_periods` without an intervention: batches of periods in
    one compiled call each (one period per call when ``until`` is asked at every boundary)."""
    from sim_nodes.simulation import YAW_OUT_DEG, YAW_OUT_TIME, PeriodCommand, ecu_status

    def frame(t: float, row: np.ndarray) -> 'SensorFrame':
        demand = min(max(float(row[O_TREADLE]) / brakes.config.limits.reservoir, 0.0), 1.0)
        status = (demand, ecu_status(tr.mode, bool(row[O_FAILED_TR]), bool(row[O_ACTIVE_TR])),
                  ecu_status(tl.mode, bool(row[O_FAILED_TL]), bool(row[O_ACTIVE_TL])))
        return run.sensors.frame(t, float(row[O_YAW]), float(row[O_AY]), float(row[O_AX]),
                                 float(row[O_HANDWHEEL]), row[O_WHEELS:O_WHEELS + 10], status)

    plant, act, state = run.plant, brakes.actuation, run._period
    pneu, bank = act.pneumatics, act.torque_bank
    tr, tl = brakes.tractor_abs, brakes.trailer_abs
    sc, ev, treadle = run.scenario, run.events, run.treadle
    period = float(run.cfg.driver_period)
    yaw_out = math.radians(YAW_OUT_DEG)
    while until is None or not until(run):
        if run.finished:
            return True
        state.ensure_draws(run)
        first_k = run.k + 1
        n = 1 if until is not None else run.n_out - run.k
        rows = np.empty((n, N_OUT))
        code, done, travelled, last_steer, yaw_out_since, pristine, applied, reference, pressure, fresh, kingpin, \
            plant_t, ticks_tr, ticks_tl, steps = run_batch(
                n, first_k, run.n_out, period, float(run._travelled), float(run._last_steer), bool(act._pristine),
                bool(act.skip_idle), treadle is not None and treadle.applied_at is None,
                math.nan if run.brake_at is None else float(run.brake_at),
                sc.braking is not None and sc.braking.trigger == 'after_steer',
                float(sc.braking.value) if sc.braking is not None else 0.0,
                math.nan if run._yaw_out_since is None else float(run._yaw_out_since), ev['yaw_out_time'] is not None,
                ev['lifted_wheel_time'] is not None, ev['brake_time'] is not None, run.closed_loop,
                float(plant.contact_angle), float(run.cfg.min_speed), yaw_out, float(YAW_OUT_TIME),
                float(pneu.reservoir),
                state.per_period, state.draws, state.at, state.ds, state.wheel_out, brakes.chamber_pressure,
                brakes.torque, run._rec, run._hub, tr.blocks[1], tr.blocks[2], tl.blocks[1], tl.blocks[2], rows,
                *state.world_rest(run), *steps_head(plant, brakes, run.substeps, run.lost_hub, run.lost_from),
                *steps_tail(plant, brakes), run._drive, *plant.kernel_arguments(), float(plant.kingpin_load), IOMEGA)
        state.sync(run)
        act._pristine = pristine
        if applied:
            pneu.reference, pneu.treadle.pressure, bank.fresh = reference, pressure, fresh
        plant.kingpin_load, plant.t = kingpin, plant_t
        brakes.steps, brakes._ticks = steps, (int(ticks_tr), int(ticks_tl))
        run._travelled, run._last_steer = travelled, last_steer
        run._yaw_out_since = None if yaw_out_since != yaw_out_since else yaw_out_since
        frames = range(done) if run.record_frames else range(max(done - 1, 0), done)
        for j in frames:
            run.frame = frame((first_k + j) * period, rows[j])
            if run.record_frames:
                run.frames.append(run.frame)
        if done:
            run.k = first_k + done - 1
            row = rows[done - 1]
            run.command = PeriodCommand(run.k * period, row[O_STEER], row[O_TREADLE], run._drive)
        if code == DONE or code == NEED_DRAWS:
            continue
        if code == START_IN_PYTHON:
            cmd = run.begin_period(brakes)
        else:                              # the world is done: Python closes the period
            t = run._start_period()
            row = rows[done]
            run.frame = frame(t, row)
            cmd = run._close_period(t, row[O_STEER], row[O_TREADLE], row[O_HEADING_ERROR], row[O_LANE_K],
                                    bool(row[O_LIFTED]))
            if code == STEPS_FAILED:
                raise bad_hub_speed(plant.omega)
        if cmd is None:
            return True
        run_substeps(plant, brakes, run.substeps, cmd.steer, cmd.treadle, cmd.drive, run.lost_hub, run.lost_from)
        run.end_period()
    return False


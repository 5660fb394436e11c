"""A driver period's integration steps, the ABS ECU ticks among them, in one compiled call.

Each step is what :meth:`BrakeSystem.step <sim_nodes.brakes.system.BrakeSystem.step>` and
:meth:`TruckPlant.step <sim_nodes.plant.truck.TruckPlant.step>` do one call at a time: both ECUs
where a control tick is due (the compiled ECU of :mod:`sim_nodes.brakes.abs_kernel`), the treadle
valve, transport delays, chambers and brake torque
(:func:`~sim_nodes.brakes.pneumatics.pneumatics_step`, :func:`~sim_nodes.brakes.torque.torque_bank_step`)
and the plant's RK4 step (:func:`~sim_nodes.plant.dynamics.plant_step`). Running them in one loop
removes the Python glue around each 1 ms step and changes no number: the same functions run in the
same order on the same arrays.

:func:`run_substeps` is the fast path of :func:`sim_nodes.simulation.run_periods` (and
:mod:`sim_nodes.compiled_period` calls :func:`brake_plant_steps` inside its periods); the loop of
one :meth:`BrakeSystem.step` (plain-Python ECUs) and one :meth:`ScenarioRun.step` per step stays
the reference it is pinned against (``test/test_simulation_fast_path.py``).
"""
from __future__ import annotations

import numpy as np

from jackknife_ros.common.jit import njit
from sim_nodes.brakes.abs_kernel import C_TICKS, CompiledAbsController, ecu_due, ecu_update, ecu_views
from sim_nodes.brakes.pneumatics import N_HUBS, pneumatics_step
from sim_nodes.brakes.system import HUB_CHANNEL, BrakeActuation, BrakeSystem, hub_modes_from_channels
from sim_nodes.brakes.torque import bad_hub_speed, torque_bank_step
from sim_nodes.plant.dynamics import IOMEGA, plant_step
from sim_nodes.plant.truck import TruckPlant

@njit
def brake_plant_steps(n: int, steps: int, brake_dt: float, tractor_f: np.ndarray, tractor_i: np.ndarray,
                      tractor_c: np.ndarray, trailer_f: np.ndarray, trailer_i: np.ndarray, trailer_c: np.ndarray,
                      synced_tractor: int, synced_trailer: int, wheel_speed: np.ndarray,
                      lost_hub: np.ndarray, lost_from: np.ndarray, plant_t: float, reference: float,
                      idle: bool, treadle_pressure: float, fresh: bool,
                      modulator_mode: np.ndarray, hub_channel: np.ndarray, treadle_a_rise: float,
                      treadle_a_fall: float, ring: np.ndarray, head: np.ndarray, hub_line: np.ndarray,
                      hub_delay: np.ndarray, supply: np.ndarray, hub_mode: np.ndarray, pc: np.ndarray,
                      a_fill: np.ndarray, a_rise: np.ndarray, a_fall: np.ndarray, tau_fill: np.ndarray,
                      tau_rise: np.ndarray, pushout: float, dt: float, hub_cap: np.ndarray,
                      trailer_line_cap: float, speed_scale: float, k: np.ndarray, coef: np.ndarray,
                      half: np.ndarray, application_speed: np.ndarray, static: np.ndarray,
                      torque: np.ndarray, torque_pushout: float, linear_limit: float, reservoir: float,
                      speed_min: float, speed_max: float, y: np.ndarray, steer: float, drive: np.ndarray,
                      mu: np.ndarray, prm: np.ndarray, geo: np.ndarray, fits: np.ndarray,
                      load_n: np.ndarray, shape: np.ndarray, aux: np.ndarray, work: np.ndarray,
                      kingpin_load: float, omega_at: int) -> tuple[int, float, bool, float, float, int, int]:
    """``n`` steps of ``dt`` (the brakes' ``brake_dt``) from brake step ``steps``: both ECUs
    (their blocks ``tractor_*``, ``trailer_*``) where a tick is due, the brake actuation, then the
    plant.

    At a due tick the ECUs see ``wheel_speed``: the hub spins with the ``lost_hub`` signals NaN
    from plant time ``lost_from`` on (s); their commands reach ``modulator_mode`` when either has
    ticked since the ticks ``synced_*`` (as :meth:`BrakeSystem.update_controllers`).
    ``reference``: the clipped treadle demand, Pa. ``idle``: the actuation has never been applied
    and the demand is zero, so every pressure and torque stays exactly 0 and the actuation is
    skipped (as :meth:`BrakeActuation.step` does). ``treadle_pressure``: the control-line pressure
    at the start, Pa; ``fresh``: the torque bank's first-step flag; ``plant_t``, ``kingpin_load``:
    the plant's time (s) and kingpin load (N). The arrays are the actuation's and the plant's own
    state and parameters, as the single-step kernels take them and change them in place;
    ``omega_at``: index of the hub spins in ``y``.

    Returns (steps done, treadle pressure, fresh, kingpin load, plant time, synced ticks of both
    ECUs). Fewer than ``n`` steps are done only when a hub taking its application speed spins at
    a non-finite rate: that step's ECU ticks and actuation have run, its plant step has not (the
    reference raises at the same point).
    """
    omega = y[omega_at:omega_at + hub_mode.shape[0]]
    if not idle:
        hub_modes_from_channels(modulator_mode, hub_channel, hub_mode)
    for i in range(n):
        t = (steps + i) * brake_dt
        if ecu_due(tractor_f, t) or ecu_due(trailer_f, t):
            wheel_speed[:] = omega
            for h in range(lost_hub.shape[0]):
                if plant_t >= lost_from[h]:
                    wheel_speed[lost_hub[h]] = np.nan
            ecu_update(tractor_f, tractor_i, tractor_c, t, wheel_speed, 0)
            ecu_update(trailer_f, trailer_i, trailer_c, t, wheel_speed, 6)
            tractor, trailer = ecu_views(tractor_f, tractor_i, tractor_c), ecu_views(trailer_f, trailer_i, trailer_c)
            ticks_tractor, ticks_trailer = tractor.cnt[C_TICKS], trailer.cnt[C_TICKS]
            if ticks_tractor != synced_tractor or ticks_trailer != synced_trailer:
                synced_tractor, synced_trailer = ticks_tractor, ticks_trailer
                modulator_mode[0:4] = tractor.commands
                modulator_mode[4:6] = trailer.commands
                if not idle:
                    hub_modes_from_channels(modulator_mode, hub_channel, hub_mode)
        if not idle:
            treadle_pressure = pneumatics_step(reference, treadle_pressure, treadle_a_rise, treadle_a_fall,
                                               ring, head, hub_line, hub_delay, supply, hub_mode, pc,
                                               a_fill, a_rise, a_fall, tau_fill, tau_rise, pushout, dt,
                                               hub_cap, trailer_line_cap)
            first = fresh
            fresh = False
            if torque_bank_step(pc, omega, speed_scale, first, k, coef, half, application_speed, static,
                                torque, torque_pushout, linear_limit, reservoir, speed_min, speed_max):
                return i, treadle_pressure, fresh, kingpin_load, plant_t, synced_tractor, synced_trailer
        kingpin_load = plant_step(y, dt, steer, torque, drive, mu, prm, geo, fits, load_n, shape, aux, work)
        plant_t += dt
    return n, treadle_pressure, fresh, kingpin_load, plant_t, synced_tractor, synced_trailer


def batches(plant: TruckPlant, brakes: object) -> bool:
    """Whether :func:`run_substeps` can step this pair: a :class:`BrakeSystem` with its own
    :class:`BrakeActuation` (not a stand-in), compiled ECUs and no stability arbitration (whose
    requests are evaluated every step in Python), on the plant's step."""
    return (type(brakes) is BrakeSystem and type(brakes.actuation) is BrakeActuation
            and type(brakes.tractor_abs) is CompiledAbsController
            and type(brakes.trailer_abs) is CompiledAbsController
            and brakes.arbitration is None and brakes.dt == plant.dt)


def run_substeps(plant: TruckPlant, brakes: BrakeSystem, steps: int, steer: float, treadle: float,
                 drive: np.ndarray, lost_hub: np.ndarray, lost_from: np.ndarray) -> None:
    """Advance ``plant`` and ``brakes`` (compiled ECUs, no stability arbitration) by ``steps``
    steps of their common ``dt`` with road-wheel steer (rad), treadle demand (Pa) and drive torque
    per hub (N·m) held: what ``steps`` calls of :meth:`BrakeSystem.step` and
    :meth:`TruckPlant.step` do, the ECUs presented the hub spins (rad/s) with hubs ``lost_hub``
    NaN from plant time ``lost_from`` (s) on, at the steps where they compute."""
    act = brakes.actuation
    idle = act.idle(treadle)
    reference = act.pneumatics.clip_reference(treadle)
    ran, pressure, fresh, kingpin, plant_t, ticks_tr, ticks_tl = brake_plant_steps(
        *steps_head(plant, brakes, steps, lost_hub, lost_from), float(reference), idle,
        *steps_tail(plant, brakes), float(steer), drive, *plant.kernel_arguments(), float(plant.kingpin_load),
        IOMEGA)
    after_steps(plant, brakes, steps, idle, reference, ran, pressure, fresh, kingpin, plant_t, ticks_tr, ticks_tl)


def steps_head(plant: TruckPlant, brakes: BrakeSystem, steps: int, lost_hub: np.ndarray,
               lost_from: np.ndarray) -> tuple:
    """The arguments of :func:`brake_plant_steps` before the reference pressure (scalars of
    fixed types: one compiled version serves every run)."""
    tr, tl = brakes.tractor_abs, brakes.trailer_abs
    return (int(steps), int(brakes.steps), float(brakes.dt), *tr.blocks, *tl.blocks, int(brakes._ticks[0]),
            int(brakes._ticks[1]), np.empty(N_HUBS), lost_hub, lost_from, float(plant.t))


def steps_tail(plant: TruckPlant, brakes: BrakeSystem) -> tuple:
    """The arguments of :func:`brake_plant_steps` from the treadle pressure to the plant state."""
    act = brakes.actuation
    pneu, bank = act.pneumatics, act.torque_bank
    return (float(pneu.treadle.pressure), bool(bank.fresh), brakes.modulator_mode, HUB_CHANNEL,
            *pneu.kernel_arguments(act.hub_mode), float(bank.speed_scale), *bank.kernel_arguments(), plant.y)


def after_steps(plant: TruckPlant, brakes: BrakeSystem, steps: int, idle: bool, reference: float, ran: int,
                pressure: float, fresh: bool, kingpin: float, plant_t: float, ticks_tractor: int,
                ticks_trailer: int) -> None:
    """Take what :func:`brake_plant_steps` returned into ``plant`` and ``brakes``; raise as the
    reference does when fewer than ``steps`` steps were done."""
    if not idle:
        pneu, bank = brakes.actuation.pneumatics, brakes.actuation.torque_bank
        pneu.reference = reference
        pneu.treadle.pressure = pressure
        bank.fresh = fresh
    plant.kingpin_load = kingpin
    plant.t = plant_t
    brakes.steps += ran
    brakes._ticks = (int(ticks_tractor), int(ticks_trailer))
    if ran < steps:
        raise bad_hub_speed(plant.omega)

"""The integration steps between two ABS control ticks, in one compiled call.

Between ticks neither ECU changes its modulator commands, so a step is pure arithmetic on arrays:
the treadle valve, transport delays, chambers and brake torque
(:func:`~sim_nodes.brakes.pneumatics.pneumatics_step`, :func:`~sim_nodes.brakes.torque.torque_bank_step`)
and the plant's RK4 step (:func:`~sim_nodes.plant.dynamics.plant_step`), the very kernels
:meth:`BrakeSystem.step <sim_nodes.brakes.system.BrakeSystem.step>` and
:meth:`TruckPlant.step <sim_nodes.plant.truck.TruckPlant.step>` call one step at a time. Running
them in one loop removes the Python glue around each 1 ms step and changes no number: the same
functions run in the same order on the same arrays.

:func:`run_substeps` is the fast path of :func:`sim_nodes.simulation.run_periods`; that loop, one
:meth:`BrakeSystem.step` and one :meth:`ScenarioRun.step` per step, stays the reference it is
pinned against (``test/test_simulation_fast_path.py``).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from jackknife_ros.common.jit import njit
from sim_nodes.brakes.pneumatics import pneumatics_step
from sim_nodes.brakes.system import HUB_CHANNEL, BrakeActuation, BrakeSystem, hub_modes_from_channels
from sim_nodes.brakes.torque import bad_hub_speed, torque_bank_step
from sim_nodes.plant.dynamics import IOMEGA, plant_step
from sim_nodes.plant.truck import TruckPlant

@njit
def brake_plant_steps(n: int, reference: float, idle: bool, treadle_pressure: float, fresh: bool,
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
                      kingpin_load: float, omega_at: int) -> tuple[int, float, bool, float]:
    """``n`` steps of ``dt``: brake actuation with the modulator commands held, then the plant.

    ``reference``: the clipped treadle demand, Pa. ``idle``: the actuation has never been applied
    and the demand is zero, so every pressure and torque stays exactly 0 and the actuation is
    skipped (as :meth:`BrakeActuation.step` does). ``treadle_pressure``: the control-line pressure
    at the start, Pa; ``fresh``: the torque bank's first-step flag; ``kingpin_load``: the plant's,
    N. The arrays are the actuation's and the plant's own state and parameters, as the single-step
    kernels take them and change them in place; ``omega_at``: index of the hub spins in ``y``.

    Returns (steps done, treadle pressure, fresh, kingpin load). Fewer than ``n`` steps are done
    only when a hub taking its application speed spins at a non-finite rate: that step's
    actuation has run, its plant step has not (the reference raises at the same point).
    """
    omega = y[omega_at:omega_at + hub_mode.shape[0]]
    if not idle:
        hub_modes_from_channels(modulator_mode, hub_channel, hub_mode)
    for i in range(n):
        if not idle:
            treadle_pressure = pneumatics_step(reference, treadle_pressure, treadle_a_rise, treadle_a_fall,
                                               ring, head, hub_line, hub_delay, supply, hub_mode, pc,
                                               a_fill, a_rise, a_fall, tau_fill, tau_rise, pushout, dt,
                                               hub_cap, trailer_line_cap)
            first = fresh
            fresh = False
            if torque_bank_step(pc, omega, speed_scale, first, k, coef, half, application_speed, static,
                                torque, torque_pushout, linear_limit, reservoir, speed_min, speed_max):
                return i, treadle_pressure, fresh, kingpin_load
        kingpin_load = plant_step(y, dt, steer, torque, drive, mu, prm, geo, fits, load_n, shape, aux, work)
    return n, treadle_pressure, fresh, kingpin_load


def batches(plant: TruckPlant, brakes: object) -> bool:
    """Whether :func:`run_substeps` can step this pair: a :class:`BrakeSystem` with its own
    :class:`BrakeActuation` (not a stand-in) and without stability arbitration (whose requests are
    evaluated every step in Python), on the plant's step."""
    return (type(brakes) is BrakeSystem and type(brakes.actuation) is BrakeActuation
            and brakes.arbitration is None and brakes.dt == plant.dt)


def run_substeps(plant: TruckPlant, brakes: BrakeSystem, steps: int, steer: float, treadle: float,
                 drive: np.ndarray, abs_wheel_speeds: Callable[[], np.ndarray]) -> None:
    """Advance ``plant`` and ``brakes`` (no stability arbitration) by ``steps`` steps of their
    common ``dt`` with road-wheel steer (rad), treadle demand (Pa) and drive torque per hub
    (N·m) held: what ``steps`` calls of :meth:`BrakeSystem.step` and :meth:`TruckPlant.step` do,
    the ECUs presented ``abs_wheel_speeds()`` (rad/s) at the steps where they compute."""
    act = brakes.actuation
    pneu, bank = act.pneumatics, act.torque_bank
    idle = act.idle(treadle)
    reference = pneu.clip_reference(treadle)
    done = 0
    while done < steps:
        if brakes.controllers_due():
            brakes.update_controllers(abs_wheel_speeds())
        n = 1
        while done + n < steps and not brakes.controllers_due(n):
            n += 1
        ran, pressure, fresh, kingpin = brake_plant_steps(
            n, reference, idle, pneu.treadle.pressure, bank.fresh, brakes.modulator_mode, HUB_CHANNEL,
            *pneu.kernel_arguments(act.hub_mode), bank.speed_scale, *bank.kernel_arguments(), plant.y, steer,
            drive, *plant.kernel_arguments(), plant.kingpin_load, IOMEGA)
        if not idle:
            pneu.reference = reference
            pneu.treadle.pressure = pressure
            bank.fresh = fresh
        plant.kingpin_load = kingpin
        brakes.steps += ran
        for _ in range(ran):
            plant.t += plant.dt
        if ran < n:
            raise bad_hub_speed(plant.omega)
        done += n

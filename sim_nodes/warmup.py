"""Load (or compile) the simulator's numba kernels before a run needs them.

numba compiles a kernel on its first call and caches it on disk; even from the cache, the first
call in a process costs about a second (numba's own start-up plus loading). A node that does that
inside its first control period misses a hundred realtime deadlines, and a first scenario run
pays tens of seconds of compilation. So the nodes call these functions while they are built, and
``jackknife warmup`` (run by ``make venv``) fills the cache at install.

Each function runs a throwaway copy of the real object through the code paths a run takes
(braking with the ABS cycling; a plant period), so every kernel those paths reach is loaded.

numba keys each cached kernel to its own source file only. A kernel that compiled in a function
from another module (the compiled periods call the ABS ECU, the observer step calls the input
kernels) keeps that function's old machine code after the other module is edited, with no error:
after editing kernel code, ``jackknife warmup --fresh`` (:func:`clear_kernel_cache`) empties the
cache first. A fresh install is not affected.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Iterable

import numpy as np

from jackknife_ros.vehicle.params import VehicleParams
from sim_nodes.brakes.system import BrakeConfig, BrakeSystem

#: Treadle pressure of the warm-up stop, Pa (a full application).
_TREADLE = 6.9e5


def warm_brakes(config: BrakeConfig, vehicle: VehicleParams, tractor_abs: str = 'on',
                trailer_abs: str = 'on', dt: float = 1e-3, compiled_abs: bool = False) -> None:
    """A throwaway :class:`BrakeSystem` (``compiled_abs``: with the compiled ECUs) through a full
    application on wheels that lock (ABS cycling where it is on): 0.4 s of steps of ``dt``."""
    brakes = BrakeSystem(config, vehicle, tractor_abs, trailer_abs, dt, compiled_abs)
    v = 20.0 / vehicle.tires.rolling_radius                  # rad/s at 20 m/s
    true = np.full(10, v)
    for i in range(int(round(0.4 / dt))):
        sensed = true * max(0.0, 1.0 - 4.0 * i * dt)          # wheels decelerating into a lock
        brakes.step(_TREADLE, sensed, true)


def warm_plant(scenario_name: str = 'bit-half-mu055-abson-drum-full') -> None:
    """A throwaway :class:`~sim_nodes.simulation.ScenarioRun` of the scenario, one braked period."""
    from sim_nodes.scenarios import get_scenario
    from sim_nodes.simulation import ScenarioRun

    run = ScenarioRun(replace(get_scenario(scenario_name), duration=0.05), record_frames=True)
    torque = np.full(10, 1000.0)
    while run.begin_period() is not None:
        for _ in range(run.substeps):
            run.step(torque)
        run.end_period()
    run.finish()


def warm_simulator(scenario_name: str = 'bit-half-mu055-abson-drum-full') -> None:
    """Throwaway in-process runs of the scenario: period by period through the compiled world and
    the batched brake + plant steps (:func:`~sim_nodes.substeps.run_substeps`), braked from the
    start; then in batches of compiled periods (:mod:`sim_nodes.compiled_period`)."""
    from sim_nodes.scenarios import get_scenario
    from sim_nodes.simulation import ScenarioRun, new_brake_system, simulate
    from sim_nodes.substeps import run_substeps

    short = replace(get_scenario(scenario_name), duration=0.05)
    run = ScenarioRun(short, record_frames=False)
    brakes = new_brake_system(run)
    while (cmd := run.begin_period(brakes)) is not None:
        run_substeps(run.plant, brakes, run.substeps, cmd.steer, _TREADLE, cmd.drive, run.lost_hub, run.lost_from)
        run.end_period()
    simulate(short)


def clear_kernel_cache(roots: Iterable[Path] | None = None) -> int:
    """Delete numba's on-disk cache files (``*.nbi`` index, ``*.nbc`` code) under ``roots``
    (default: the ``jackknife_ros`` and ``sim_nodes`` packages); returns how many were removed."""
    if roots is None:
        import jackknife_ros
        import sim_nodes
        roots = [Path(jackknife_ros.__file__).parent, Path(sim_nodes.__file__).parent]
    removed = 0
    for root in roots:
        for pattern in ('*.nbi', '*.nbc'):
            for f in Path(root).rglob(pattern):
                f.unlink(missing_ok=True)
                removed += 1
    return removed


def warm_all() -> float:
    """Load or compile every numba kernel a scenario, the nodes or the observer use (both brake
    kinds, every ABS mode, a plant period, the simulator's batched steps, an observer step);
    returns the seconds it took."""
    import time

    from jackknife_ros.observer.config import load_observer_config
    from jackknife_ros.observer.ekf import warm_observer
    from jackknife_ros.vehicle.params import load_vehicle
    from sim_nodes.brakes.config import load_brake_config

    t0 = time.perf_counter()
    vehicle = load_vehicle('half_gvw')
    for brakes in ('air_drum', 'ecbs_disc'):
        for abs_mode in ('on', 'slow', 'off'):
            for compiled_abs in (False, True):
                warm_brakes(load_brake_config(brakes), vehicle, abs_mode, abs_mode, compiled_abs=compiled_abs)
    warm_plant()
    warm_simulator()
    warm_observer(vehicle, load_observer_config('observer'))
    return time.perf_counter() - t0

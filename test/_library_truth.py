"""The half-GVW vehicle and the synthetic truth runs of the evaluation's scenario library, each made
once per test session (the evaluation and the baseline tests use the same runs)."""
from __future__ import annotations

from functools import lru_cache

from jackknife_ros.evaluation import scoring as ev
from jackknife_ros.vehicle.params import VehicleParams, load_vehicle


@lru_cache(maxsize=None)
def half_gvw() -> VehicleParams:
    return load_vehicle('half_gvw')


@lru_cache(maxsize=None)
def library_truth(name: str) -> ev.TruthRun:
    """The nonlinear truth of ``name`` in :func:`jackknife_ros.evaluation.scoring.scenario_library`."""
    return ev.simulate_truth(ev.scenario_library(half_gvw())[name], half_gvw())

"""What a study's fork server loads once, before it forks the worker processes.

Workers are forked from a fresh interpreter (see :func:`~jackknife_ros.studies.executors.mp_context`),
not from the caller, so they do not inherit the caller's loaded kernels. Importing the study
modules and loading every numba kernel here, once per fork server, gives each worker what a
forked-from-the-caller worker used to have: no per-worker import or kernel load (about a second
each, paid again for every pool a process opens).
"""
from __future__ import annotations

import warnings

import jackknife_ros.studies.brake_in_turn  # noqa: F401 - loaded for the workers
import jackknife_ros.studies.detection  # noqa: F401
import jackknife_ros.studies.mitigation  # noqa: F401

try:
    from sim_nodes.warmup import warm_all

    warm_all()
except Exception as exc:  # noqa: BLE001 - a worker then loads kernels itself; the study still runs
    warnings.warn(f'study worker warm-up failed ({type(exc).__name__}: {exc}); workers load kernels '
                  'on first use', RuntimeWarning, stacklevel=1)

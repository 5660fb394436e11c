"""Interventions: something that changes a running scenario's commands from a chosen time on.

The in-process simulator calls an intervention once per driver period (100 Hz), after the driver
and the scenario have made the period's :class:`~sim_nodes.simulation.PeriodCommand` and before the
brake system and the plant are stepped with it::

    command = intervention(run, brakes, command)

``run``
    the :class:`~sim_nodes.simulation.ScenarioRun`. What an on-board controller may read:
    ``run.frame`` (this period's :class:`~jackknife_ros.observer.sensor_frame.SensorFrame`, what the
    observer receives), ``run.vehicle``, ``run.scenario``, ``run.cfg.driver_period``. ``run.plant``
    is the truth: reading it is cheating for a controller (fine for an ideal-actuator study).
``brakes``
    the :class:`~sim_nodes.brakes.system.BrakeSystem` about to be stepped with ``command.treadle``
    for this period's integration steps (an intervention that acts through the brakes, such as a
    stability controller's axle-group request, talks to it here).
``command``
    the period's command (``t`` s, ``steer`` rad, ``treadle`` Pa, ``drive`` (10,) N·m). The
    intervention returns the command to apply: the same object or a changed copy
    (:func:`dataclasses.replace`); it must not modify ``command.drive`` in place.

Every intervention has a start time ``t_on`` (s, ``math.inf``: never): before it, it must leave the
command unchanged (it may observe, e.g. run its own observer on ``run.frame``); from it on, it acts.
``t_on`` may be changed until the run reaches it — the point-of-no-return bisection
(:mod:`jackknife_ros.evaluation.no_return`) runs one instance with ``t_on = inf`` up to a snapshot,
copies the whole run (``copy.deepcopy`` of run, brakes and intervention: keep the state copyable)
and sets ``t_on`` on the copy. So an intervention's behaviour before ``t_on`` must not depend on
``t_on``.

A *family* is anything that builds an intervention from no arguments with ``t_on = inf``: a class
is the natural one. :data:`INTERVENTIONS` names the families ``jackknife no-return --intervention``
and the studies know, as ``'module:attribute'`` paths imported on first use (so a family can live
in any module, e.g. the stability controller's, without an import cycle); ``--intervention
module:attribute`` reaches any other family. The first line of the family's docstring is its
description.
"""
from __future__ import annotations

import importlib
import math
from dataclasses import replace
from typing import TYPE_CHECKING, Callable, Protocol, runtime_checkable

if TYPE_CHECKING:
    from sim_nodes.brakes.system import BrakeSystem
    from sim_nodes.simulation import PeriodCommand, ScenarioRun


@runtime_checkable
class Intervention(Protocol):
    """Changes a run's commands from ``t_on`` (s) on; see the module docstring."""

    t_on: float

    def __call__(self, run: 'ScenarioRun', brakes: 'BrakeSystem', command: 'PeriodCommand') -> 'PeriodCommand':
        ...


InterventionFamily = Callable[[], Intervention]


class BrakeRelease:
    """The driver releases the brake pedal at t_on: treadle demand 0 from then on.

    Only the demand changes: the treadle valve, the transport delays, the relay valves and the
    chambers exhaust as the brake system models them, so the brake torque decays over a few
    hundred milliseconds. The driver keeps steering and does not accelerate again.
    """

    def __init__(self) -> None:
        self.t_on = math.inf

    def __call__(self, run: 'ScenarioRun', brakes: 'BrakeSystem', command: 'PeriodCommand') -> 'PeriodCommand':
        if command.t < self.t_on - 1e-9:
            return command
        if run.treadle is not None:
            run.treadle.release_at(self.t_on)      # the driver's own pedal, from now on
        return command if command.treadle == 0.0 else replace(command, treadle=0.0)


#: Known families by name → ``'module:attribute'``.
INTERVENTIONS: dict[str, str] = {
    'release': 'sim_nodes.interventions:BrakeRelease',
}


def resolve_family(name: str) -> InterventionFamily:
    """The family ``name`` (a key of :data:`INTERVENTIONS` or ``'module:attribute'``).

    Raises ``ValueError`` with one clear line for an unknown name, a missing module or attribute, or
    something that does not build an :class:`Intervention`.
    """
    path = INTERVENTIONS.get(name, name)
    if ':' not in path:
        raise ValueError(f'unknown intervention {name!r} (known: {", ".join(INTERVENTIONS)}; '
                         'or give module:attribute)')
    module, _, attr = path.partition(':')
    try:
        family = getattr(importlib.import_module(module), attr)
    except ImportError as exc:
        raise ValueError(f'intervention {name!r}: cannot import {module!r}: {exc}') from None
    except AttributeError:
        raise ValueError(f'intervention {name!r}: module {module!r} has no {attr!r}') from None
    if not callable(family):
        raise ValueError(f'intervention {name!r}: {path} is not callable')
    return family


def describe(family: InterventionFamily) -> str:
    """First docstring line of a family (its one-line description)."""
    doc = (getattr(family, '__doc__', None) or '').strip()
    return doc.splitlines()[0] if doc else getattr(family, '__name__', repr(family))


def build(family: InterventionFamily, name: str = '') -> Intervention:
    """A fresh intervention of ``family`` (``t_on = inf``); ``ValueError`` if it is not one."""
    iv = family()
    if not isinstance(iv, Intervention) or not math.isinf(getattr(iv, 't_on', 0.0)):
        raise ValueError(f'intervention {name or family!r} must build a callable with t_on = inf '
                         '(sim_nodes.interventions.Intervention)')
    return iv

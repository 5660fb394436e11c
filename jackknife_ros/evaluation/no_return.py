"""Point of no return: the latest time at which an intervention still ends a run ``stable``.

For a run that ends near-jackknife or jackknife, an intervention family
(:mod:`sim_nodes.interventions`; ``release``: the driver's brake demand drops to zero and the air
brakes exhaust as modelled) is started at a time ``t`` and the run is simulated on. The outcome
(:func:`sim_nodes.simulation.summarise`) as a function of ``t`` is assumed to be *stable* from the
lower bracket up to the point of no return and *not stable* after it. The bracket:

* lower end ``t_lo``: the brake application (the start of the run when it does not brake). An
  intervention there must save the run, else there is no point of no return to find;
* upper end ``t_hi``: the moment the run without intervention sealed its outcome
  (:meth:`~sim_nodes.simulation.ScenarioRun.unstable_so_far`): an intervention from then on cannot
  undo a sample that is already past the near-jackknife articulation, so ``t_hi`` is not stable by
  construction and needs no run.

Bisection over driver periods (10 ms) then gives ``no_return_t``, stable, with ``no_return_t +
period`` not stable: the resolution is one driver period. The monotonicity the bisection assumes is
checked, not trusted: ``probes`` evenly spaced times on each side are run too and any probe whose
outcome contradicts the assumption is reported (``monotonic: false``); the answer is then *a*
crossing of the outcome, not necessarily the latest.

Every trial starts from a copy of the run taken at the latest time known to be stable (the trials
share their past), and stops as soon as its outcome is sealed, so a bisection costs a few run
lengths, not one per trial.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from jackknife_ros.common.numbers import number_problem
from sim_nodes.interventions import InterventionFamily, build, describe, resolve_family
from sim_nodes.scenarios import Scenario
from sim_nodes.simulation import ScenarioRun, new_brake_system, run_periods

STATUS_FOUND = 'found'
STATUS_STABLE = 'stable_anyway'
STATUS_NOT_SAVED = 'not_saved'


def bisect_latest(stable_at: Callable[[int], bool], k_lo: int, k_hi: int) -> int:
    """The latest ``k`` in ``[k_lo, k_hi)`` with ``stable_at(k)``, assuming ``stable_at(k_lo)`` and
    not ``stable_at(k_hi)`` and a single change in between; ``stable_at`` is called only strictly
    inside the bracket."""
    if not k_lo < k_hi:
        raise ValueError(f'empty bracket [{k_lo}, {k_hi})')
    while k_hi - k_lo > 1:
        mid = (k_lo + k_hi) // 2
        if stable_at(mid):
            k_lo = mid
        else:
            k_hi = mid
    return k_lo


def probe_points(k_a: int, k_b: int, n: int) -> list[int]:
    """Up to ``n`` distinct integers evenly spaced strictly inside ``(k_a, k_b)``."""
    if n <= 0 or k_b - k_a < 2:
        return []
    pts = {k_a + round((k_b - k_a) * (i + 1) / (n + 1)) for i in range(n)}
    return sorted(k for k in pts if k_a < k < k_b)


def check_monotonic(stable_at: Callable[[int], bool], k_start: int, k_found: int, k_sealed: int,
                    n: int) -> list[dict[str, Any]]:
    """Probe ``n`` points on each side of the found change ``k_found → k_found + 1``: those in
    ``(k_start, k_found)`` must be stable, those in ``(k_found + 1, k_sealed)`` not. Returns the
    probes as ``{'k', 'stable', 'expected'}``."""
    out = []
    for k in probe_points(k_start, k_found, n):
        out.append({'k': k, 'stable': bool(stable_at(k)), 'expected': True})
    for k in probe_points(k_found + 1, k_sealed, n):
        out.append({'k': k, 'stable': bool(stable_at(k)), 'expected': False})
    return out


#: A trial whose brakes have released completely and whose articulation has settled (within
#: SETTLED_EXCESS_DEG of the lane's slip-free articulation, hitch rate within SETTLED_RATE_DEG_S) for
#: SETTLED_TIME is counted stable without running to the end: it is then an unbraked rig, slower
#: than its stable entry, following its lane. The bisection's answer is confirmed by a full run.
SETTLED_EXCESS_DEG = 4.0
SETTLED_RATE_DEG_S = 4.0
SETTLED_TIME = 1.0


@dataclass
class _Snapshot:
    k: int                      # the next period to begin
    state: Any                  # (run, brakes, intervention), never stepped itself


class _Trials:
    """Runs of one scenario with the intervention started at period ``k``, each continued from the
    latest stable snapshot at or before ``k``; ``settle`` allows the settled shortcut."""

    def __init__(self, base: _Snapshot, settle: bool = True) -> None:
        self.snapshots = [base]
        self.settle = settle
        self.count = 0
        self.outcomes: dict[int, bool] = {}

    def stable_at(self, k: int) -> bool:
        if k in self.outcomes:
            return self.outcomes[k]
        start = max((s for s in self.snapshots if s.k <= k), key=lambda s: s.k)
        run, brakes, iv = copy.deepcopy(start.state)
        self.count += 1
        at_k = None
        if start.k < k and not run_periods(run, brakes, iv, until=lambda r: r.k + 1 >= k):
            at_k = _Snapshot(k, copy.deepcopy((run, brakes, iv)))
        iv.t_on = k * run.cfg.driver_period
        verdict: list[bool] = []
        since = [math.inf]

        def stop(r: ScenarioRun) -> bool:
            if r.unstable_so_far():
                verdict.append(False)
            elif self.settle and r.k >= k and _settled(r, brakes):
                since[0] = min(since[0], r.k * r.cfg.driver_period)
                if r.k * r.cfg.driver_period - since[0] >= SETTLED_TIME - 1e-9:
                    verdict.append(True)
            else:
                since[0] = math.inf
            return bool(verdict)
        if run_periods(run, brakes, iv, until=stop):
            verdict.append(run.finish().summary['outcome'] == 'stable')
        stable = verdict[0]
        if stable and at_k is not None:
            self.snapshots.append(at_k)
        self.outcomes[k] = stable
        return stable


def _settled(run: ScenarioRun, brakes: Any) -> bool:
    k = run.k
    excess = run.rec['hitch_angle'][k] - run.rec['kinematic_hitch_angle'][k]
    return (float(np.max(brakes.torque)) < 1.0 and abs(math.degrees(excess)) < SETTLED_EXCESS_DEG
            and abs(math.degrees(run.rec['hitch_rate'][k])) < SETTLED_RATE_DEG_S)


def _reference(sc: Scenario, seed: int, family: InterventionFamily, name: str, plant_cfg, vehicle):
    """The run with the intervention never started: its result, the brake period and the period at
    which its outcome was sealed (None when it stays stable)."""
    run = ScenarioRun(sc, seed, plant_cfg, vehicle, record_frames=False)
    brakes = new_brake_system(run)
    sealed: list[int] = []

    def mark(r: ScenarioRun) -> bool:
        if not sealed and r.unstable_so_far():
            sealed.append(r.k)
        return False
    run_periods(run, brakes, build(family, name), until=mark)
    return run, run.finish(brakes.faults), (sealed[0] if sealed else None)


def find_no_return(sc: Scenario, seed: int = 0, intervention: str | InterventionFamily = 'release',
                   probes: int = 2, plant_cfg: Any = None, vehicle: Any = None) -> dict[str, Any]:
    """Bisect the point of no return of ``sc`` for ``intervention`` (a name of
    :data:`sim_nodes.interventions.INTERVENTIONS`, ``'module:attribute'``, or a family).

    Returns a JSON-able dict: ``status`` (``found`` | ``stable_anyway`` | ``not_saved``) and
    ``message``; the run without intervention (``outcome``, ``brake_t``, ``box_exit_t``,
    ``sealed_t``); ``no_return_t`` (s, None unless found), ``window_s`` (no_return_t − t_lo),
    ``resolution_s``, ``monotonic`` and the ``probes``; ``trials`` (runs made).
    """
    for option, value in (('--seed', seed), ('--probes', probes)):
        problem = number_problem(value, ge=0, integer=True)
        if problem:
            raise ValueError(f'{option} {problem}')
    name = intervention if isinstance(intervention, str) else getattr(intervention, '__name__', repr(intervention))
    family = resolve_family(intervention) if isinstance(intervention, str) else intervention
    run0, ref, k_sealed = _reference(sc, seed, family, name, plant_cfg, vehicle)
    dt = run0.cfg.driver_period

    def at(k: int) -> float:
        return round(k * dt, 6)
    brake_t = ref.events['brake_time']
    out: dict[str, Any] = {
        'scenario': sc.name, 'source': sc.source, 'seed': seed, 'intervention': name,
        'intervention_description': describe(family), 'outcome': ref.summary['outcome'],
        'max_excess_hitch_deg': ref.summary['max_excess_hitch_deg'], 'brake_t': brake_t,
        'box_exit_t': _box_exit(ref), 'sealed_t': None if k_sealed is None else at(k_sealed),
        'no_return_t': None, 'window_s': None, 'resolution_s': dt, 'monotonic': None, 'probes': [], 'trials': 0,
    }
    if ref.summary['outcome'] == 'stable':
        out.update(status=STATUS_STABLE, message='the run ends stable without any intervention: '
                                                 'there is no point of no return')
        return out
    k_start = int(round(brake_t / dt)) if brake_t is not None else 0
    lo_label = 'the brake application' if brake_t is not None else 'the start of the run (it never brakes)'
    base = ScenarioRun(sc, seed, plant_cfg, vehicle, record_frames=False)
    state = (base, new_brake_system(base), build(family, name))
    run_periods(*state, until=lambda r: r.k + 1 >= k_start)
    trials = shortcut = _Trials(_Snapshot(k_start, state))
    if k_sealed is None or k_sealed <= k_start or not trials.stable_at(k_start):
        out.update(status=STATUS_NOT_SAVED, trials=trials.count, t_lo=at(k_start),
                   message=f'even the intervention at {lo_label} (t = {at(k_start):.2f} s) does not end the run '
                           f'stable: no point of no return')
        return out
    k_found = bisect_latest(trials.stable_at, k_start, k_sealed)
    # The settled shortcut is an argument, not a proof: the answer is confirmed by a full run, and
    # found again without the shortcut if the full run disagrees.
    full = _Trials(_Snapshot(k_start, state), settle=False)
    confirmed = full.stable_at(k_found)
    if not confirmed:
        trials = full
        k_found = bisect_latest(trials.stable_at, k_start, k_found)
    checks = check_monotonic(trials.stable_at, k_start, k_found, k_sealed, probes)
    bad = [c for c in checks if c['stable'] != c['expected']]
    out.update(status=STATUS_FOUND, no_return_t=at(k_found), window_s=at(k_found - k_start), t_lo=at(k_start),
               monotonic=not bad, trials=shortcut.count + full.count,
               settled_shortcut_confirmed=confirmed,
               probes=[{'t': at(c['k']), 'stable': c['stable'], 'expected_stable': c['expected']} for c in checks])
    msg = (f'the intervention saves the run when started by {at(k_found):.2f} s, not from '
           f'{at(k_found + 1):.2f} s on: {at(k_found - k_start):.2f} s after {lo_label}')
    if bad:
        msg += ('; NOT monotonic: probes at ' + ', '.join(f'{at(c["k"]):.2f} s' for c in bad) +
                ' contradict a single change, so this is a change of outcome, not necessarily the latest')
    out['message'] = msg
    return out


def _box_exit(res: Any) -> float | None:
    """True box exit of a finished run, with the warning's box and arming speed."""
    from jackknife_ros.evaluation.scoring import box_exit_time
    from jackknife_ros.observer.config import load_observer_config

    w = load_observer_config().warning
    s = res.series
    return box_exit_time(res.t, s['hitch_angle'], s['hitch_rate'], w.hitch_angle_limit, w.hitch_rate_limit,
                         s['speed'], w.arm_speed)

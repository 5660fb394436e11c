"""Does the stability controller save the truck? Every run without and with mitigation.

Runs (``jackknife study mitigation``):

* the fixed runs: the 48-run brake-in-turn matrix and the unbraked manoeuvres of the detection study
  (double lane changes, linear-range sine/ramp/steps, yard turn: stable without mitigation, so any
  intervention there is a false one);
* Monte-Carlo runs drawn exactly as the detection study draws them
  (:func:`jackknife_ros.studies.detection.monte_carlo_tasks`: payload, μ, speed, driver, sensor
  errors; the observer and the controller assume the nominal vehicle and μ), split into *training*
  runs (the controller's tuning in ``config/stability.yaml`` was chosen on these and the matrix)
  and *held-out* runs (reported, never tuned on).

Each run is simulated three times with the same seed: without mitigation, with the stability
controller (:class:`~jackknife_ros.mitigation.in_process.StabilityIntervention`, armed from the
start), and — when the run does not end stable without mitigation — the same manoeuvre with both ABS
working, the reference of the stopping-distance target. A run is *saved* when it jackknifes or
near-jackknifes without mitigation and ends stable with it.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from jackknife_ros.studies import detection_stats as st
from jackknife_ros.studies import observer as obs
from jackknife_ros.studies.detection import fixed_names, monte_carlo_tasks
from jackknife_ros.studies.detection_config import SPLITS, DetectionStudyConfig
from jackknife_ros.studies.executors import run_study_tasks
from jackknife_ros.studies.tables import write_csv
from jackknife_ros.studies.tasks import Task, TaskOutput, build_scenario, check_seed, scenario_tasks

#: Saved-run stop at most this × the both-ABS-on stop (issue #11 target).
STOP_RATIO_TARGET = 1.15
#: Share of the jackknife / near-jackknife runs to be saved (issue #11 target).
SAVED_TARGET = 0.8
TRACE_STEP = 2
CSV_FIRST = ('run_id', 'split', 'group', 'scenario', 'seed', 'payload_factor', 'mu', 'abs_both_on', 'outcome_off', 'outcome_on',
             'saved', 'intervened', 'first_intervention_s', 'active_s', 'xbr_s', 'causes', 'releases',
             'max_hitch_excess_off_deg', 'max_hitch_excess_on_deg', 'stop_off_m', 'stop_on_m', 'stop_abs_on_m',
             'stop_ratio', 'lane_excursion_off', 'lane_excursion_on', 'max_lane_offset_off_m',
             'max_lane_offset_on_m', 'end_off', 'end_on', 'error')


def make_tasks(seed: int = 0, cfg: DetectionStudyConfig = DetectionStudyConfig(train_runs=160, test_runs=80),
               only: str | None = None, max_duration: float | None = None) -> list[Task]:
    """Fixed runs, then the training and held-out Monte-Carlo runs (brake-in-turn bases only: an
    unbraked manoeuvre gives the brakes nothing to act on, and the fixed manoeuvres cover them)."""
    tasks = scenario_tasks(fixed_names(), seed, only, max_duration, lambda n: (
        ('split', 'fixed'), ('group', 'matrix' if n.startswith('bit-') else 'manoeuvre'), ('payload_factor', 1.0)))
    braking = [t.scenario for t in tasks if t.scenario.startswith('bit-')]
    if braking:
        mc = DetectionStudyConfig(**{**cfg.as_dict(), 'manoeuvre_share': 0.0, 'manoeuvre_bases': ()})
        for split in SPLITS:
            tasks += [Task(t.scenario, t.seed, t.overrides, t.params + (('group', 'mc'),), t.run_id)
                      for t in monte_carlo_tasks(split, braking, mc, seed, max_duration)]
    return tasks


def _excess_deg(series: Mapping[str, np.ndarray]) -> float:
    """Peak articulation beyond the lane's own (the outcome label's measure), deg."""
    x = np.asarray(series['hitch_angle']) - np.asarray(series['kinematic_hitch_angle'])
    x = x[np.isfinite(x)]
    return float(np.degrees(np.max(np.abs(x)))) if x.size else math.nan


def _traces(res: Any) -> dict[str, np.ndarray]:
    sl = slice(None, None, TRACE_STEP)
    return {k: np.asarray(v)[sl].astype(np.float32) for k, v in
            (('t', res.t), ('hitch_angle', res.series['hitch_angle']), ('hitch_rate', res.series['hitch_rate']))}


def run_mitigation_task(task: Task) -> TaskOutput:
    """One run without and with mitigation (and with both ABS on when it is not stable)."""
    from jackknife_ros.evaluation.scoring import scale_trailer_payload
    from jackknife_ros.mitigation.in_process import StabilityIntervention
    from jackknife_ros.vehicle.params import load_vehicle
    from sim_nodes.simulation import simulate

    p = task.param
    sc = build_scenario(task.scenario, task.overrides)
    nominal = load_vehicle(sc.vehicle)
    payload = float(p.get('payload_factor', 1.0))
    truth = nominal if payload == 1.0 else scale_trailer_payload(nominal, payload)
    nominal_mu = build_scenario(task.scenario).road.mu
    t0 = time.perf_counter()
    off = simulate(sc, seed=task.seed, vehicle=truth, record_frames=False)
    iv = StabilityIntervention(vehicle=nominal, friction=nominal_mu, observer_config=obs.default_config(sc.brakes),
                               t_on=0.0)
    on = simulate(sc, seed=task.seed, vehicle=truth, record_frames=False, intervention=iv)
    so, sn = off.summary, on.summary
    ref_stop = None
    if so['outcome'] != 'stable' and sc.braking is not None:
        ref_sc = build_scenario(task.scenario, task.overrides + (('abs.tractor', 'on'), ('abs.trailer', 'on')))
        ref_stop = simulate(ref_sc, seed=task.seed, vehicle=truth, record_frames=False).summary['stopping_distance_m']
    rep = iv.report()
    saved = so['outcome'] in st.POSITIVE_OUTCOMES and sn['outcome'] == 'stable'
    row: dict[str, Any] = {
        'run_id': task.run_id, 'split': p.get('split'), 'group': p.get('group'), 'scenario': sc.name,
        'seed': task.seed, 'payload_factor': payload, 'mu': sc.road.mu,
        'abs_both_on': sc.tractor_abs == 'on' and sc.trailer_abs == 'on',
        'outcome_off': so['outcome'], 'outcome_on': sn['outcome'], 'saved': saved,
        'intervened': rep['intervened'], 'first_intervention_s': rep['first_t'], 'active_s': rep['active_s'],
        'xbr_s': rep['xbr_s'],
        'causes': ' '.join(f'{k}:{v}' for k, v in sorted(rep['causes'].items())),
        'releases': ' '.join(f'{k}:{v}' for k, v in sorted(rep['releases'].items())),
        'max_hitch_excess_off_deg': _excess_deg(off.series), 'max_hitch_excess_on_deg': _excess_deg(on.series),
        'stop_off_m': so['stopping_distance_m'], 'stop_on_m': sn['stopping_distance_m'], 'stop_abs_on_m': ref_stop,
        'stop_ratio': (sn['stopping_distance_m'] / ref_stop) if (saved and ref_stop and sn['stopping_distance_m'])
        else None,
        'lane_excursion_off': so['lane_excursion'], 'lane_excursion_on': sn['lane_excursion'],
        'max_lane_offset_off_m': so['max_lane_offset_m'], 'max_lane_offset_on_m': sn['max_lane_offset_m'],
        'end_off': so['end_reason'], 'end_on': sn['end_reason'],
    }
    traces = {f'{k}_off': v for k, v in _traces(off).items()}
    traces.update({f'{k}_on': v for k, v in _traces(on).items()})
    return TaskOutput(rows=[row], traces=traces,
                      extra={'wall_s': time.perf_counter() - t0, 'sim_s': float(off.t[-1] + on.t[-1])})


# --------------------------------------------------------------------------------------------------
# Summary
# --------------------------------------------------------------------------------------------------
def _rate(k: int, n: int) -> dict[str, Any]:
    return {'k': k, 'n': n, 'rate': k / n if n else None, 'ci95': st.wilson_interval(k, n)}


def set_summary(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The issue's measures on one set of rows."""
    ok = [r for r in rows if not r.get('error')]
    unstable = [r for r in ok if r['outcome_off'] in st.POSITIVE_OUTCOMES]
    stable = [r for r in ok if r['outcome_off'] == 'stable']
    # The runs the issue wants left alone: stable with both ABS working (or no braking at all). A
    # stable run with a failed ABS has a locked group the controller is meant to act on.
    healthy = [r for r in stable if r['abs_both_on']]
    failed_abs = [r for r in stable if not r['abs_both_on']]
    saved = [r for r in unstable if r['saved']]
    ratios = st.fin([r['stop_ratio'] for r in saved])
    worse = [r for r in stable if r['outcome_on'] != 'stable']

    def delta(key: str, subset: Sequence[Mapping[str, Any]]) -> float | None:
        return st.mean(st.fin([r[f'{key}_on_deg'] - r[f'{key}_off_deg'] for r in subset]))

    stop_change = st.fin([r['stop_on_m'] / r['stop_off_m'] - 1.0 for r in stable
                          if r['intervened'] and r['stop_on_m'] and r['stop_off_m']])
    return {
        'runs': len(ok), 'failed': [r['run_id'] for r in rows if r.get('error')],
        'jackknife_off': sum(r['outcome_off'] == 'jackknife' for r in ok),
        'near_off': sum(r['outcome_off'] == 'near_jackknife' for r in ok),
        'jackknife_on': sum(r['outcome_on'] == 'jackknife' for r in ok),
        'near_on': sum(r['outcome_on'] == 'near_jackknife' for r in ok),
        'saved': _rate(len(saved), len(unstable)),
        'interventions_on_stable': _rate(sum(bool(r['intervened']) for r in healthy), len(healthy)),
        'interventions_on_stable_failed_abs': _rate(sum(bool(r['intervened']) for r in failed_abs), len(failed_abs)),
        'made_worse': [r['run_id'] for r in worse],
        'stop_change_stable_intervened': st.mean(stop_change),
        'stop_ratio_median': st.pct(ratios, 50), 'stop_ratio_max': max(ratios) if ratios else None,
        'stop_ratio_within_target': _rate(sum(x <= STOP_RATIO_TARGET for x in ratios), len(ratios)),
        'hitch_excess_change_unstable_deg': delta('max_hitch_excess', unstable),
        'lane_excursions_unstable': (sum(bool(r['lane_excursion_off']) for r in unstable),
                                     sum(bool(r['lane_excursion_on']) for r in unstable)),
        'left_road_on': [r['run_id'] for r in ok if r['end_on'] == 'left_road' and r['end_off'] != 'left_road'],
    }


def summarise(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    sets = {'matrix': [r for r in rows if r['split'] == 'fixed' and r['group'] == 'matrix'],
            'manoeuvres': [r for r in rows if r['split'] == 'fixed' and r['group'] == 'manoeuvre'],
            'training': [r for r in rows if r['split'] == 'train'],
            'held_out': [r for r in rows if r['split'] == 'test']}
    return {k: set_summary(v) for k, v in sets.items() if v}


def run_study(out: Path, jobs: int = 1, seed: int = 0,
              cfg: DetectionStudyConfig = DetectionStudyConfig(train_runs=160, test_runs=80), only: str | None = None,
              executor: str = 'pool', address: str | None = None, progress: bool = True, figures: bool = True,
              max_duration: float | None = None) -> dict[str, Any]:
    """Run the mitigation study and write ``mitigation.csv``, ``mitigation.md``, ``mitigation_run.json``
    and the figures to ``out``; returns a JSON-able summary."""
    from jackknife_ros.studies import mitigation_report as rep

    check_seed(seed)
    tasks = make_tasks(seed, cfg, only, max_duration)
    out = Path(out)
    run = run_study_tasks(run_mitigation_task, tasks, out, 'mitigation', jobs=jobs, executor=executor,
                          progress=progress, address=address)
    rows = run.rows
    write_csv(out / 'mitigation.csv', rows, CSV_FIRST)
    summary = summarise(rows)
    fig_paths = rep.draw_figures(rows, run.traces, out) if figures else []
    (out / 'mitigation.md').write_text(rep.render_markdown(rows, summary, seed, cfg, fig_paths, only),
                                       encoding='utf-8')
    info = {'study': 'mitigation', 'runs': len(rows), 'seed': seed, 'train_runs': cfg.train_runs,
            'test_runs': cfg.test_runs, 'only': only, 'jobs': jobs, 'executor': executor,
            'wall_s': run.wall_s(), 'run_wall_s': run.run_wall_s, 'simulated_s': run.simulated_s,
            'real_time_factor': run.real_time_factor,
            'files': ['mitigation.csv', 'mitigation.md', 'mitigation_run.json'] + fig_paths, 'out': str(out),
            'summary': summary}
    (out / 'mitigation_run.json').write_text(json.dumps(info, indent=1, sort_keys=True) + '\n', encoding='utf-8')
    return info

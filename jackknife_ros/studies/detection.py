"""Jackknife-detection study: the hitch observer and its two baselines over simulated runs.

Runs (all through :func:`sim_nodes.simulation.simulate` and the observer evaluation
:func:`jackknife_ros.studies.observer.observer_block`):

* **fixed** — every brake-in-turn matrix run, ``dlc-curve``, the linear-range tests (``sine-2deg``,
  ``ramp-4p5deg``, ``step-1..4deg``) and ``yard-turn``. The observer is *informed*: it assumes the
  simulated vehicle and the scenario's nominal μ.
* **Monte Carlo** (``runs``, ≥ 200 by default) — a base drawn from the matrix runs and
  ``dlc-curve``, with trailer payload (mass × 0.6–1.4 on the half-GVW rig, × 1.0–1.5 on the empty
  one), μ (× 0.75–1.25 of nominal), entry speed (× 0.9–1.08), sensor noise (yaw-rate, lateral-
  acceleration and hand-wheel noise × 0.5–2) and biases (yaw rate σ 0.25 deg/s, lateral
  acceleration σ 0.1 m/s², hand wheel σ 1°) drawn from ``numpy.random.default_rng([seed, i])``; the
  observer is *uninformed*: it assumes the base scenario's nominal vehicle and μ, so the drawn
  payload and μ are model errors it does not know about, like the sensor errors.
* **sensitivity** — the half-GVW full-treadle matrix runs and ``dlc-curve`` once each, the observer
  run again assuming a wrong trailer payload (× 0.5 … 1.5) or a wrong μ (0.30 … 0.90).

Definitions (from the observer block): *box exit* — the true (γ, dγ/dt) leaves the ±8°, ±8°/s box
while the warning is armed; *stable run* — no box exit; *lead time* — box exit − first CAUTION (or
WARNING), > 0 is early; *false alarm* — any CAUTION/WARNING on a stable run. *Jackknife runs* are
those the plant labels ``jackknife`` (|γ| > 60°, contact or yaw-out). The ROC-like sweep varies the
CAUTION threshold ``caution_time_to_limit`` of the EKF: detection rate = box-exit runs with a first
alarm no later than the exit, false-alarm rate = stable runs with any alarm.

Outputs: ``detection.csv`` (one row per fixed/MC run), ``detection_sensitivity.csv``,
``detection_roc.csv``, ``detection.md`` and ``figures/`` (lead-time histogram, ROC-like curve,
annotated phase planes); ``detection_run.json`` holds the timing.
"""
from __future__ import annotations

import json
import math
import time
from collections import defaultdict
from dataclasses import replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from jackknife_ros.studies import observer as obs
from jackknife_ros.studies.brake_in_turn import matrix_names
from jackknife_ros.studies.executors import run_tasks
from jackknife_ros.studies.tables import md_table, num, write_csv
from jackknife_ros.studies.tasks import (
    StudyError,
    Task,
    TaskOutput,
    build_scenario,
    check_max_duration,
    duration_override,
    scenario_names,
    select,
)
from sim_nodes.world.sensors import SensorConfig

DEG = 180.0 / math.pi
MANOEUVRES = ('dlc-curve',)
LINEAR = ('sine-2deg', 'ramp-4p5deg', 'step-1deg', 'step-2deg', 'step-3deg', 'step-4deg')
YARD = ('yard-turn',)
DEFAULT_RUNS = 200
#: CAUTION thresholds (caution_time_to_limit, s) of the ROC-like sweep.
THRESHOLDS = (0.25, 0.5, 1.0, 1.5, 2.0, 2.5)
PAYLOAD_FACTORS = (0.5, 0.75, 1.25, 1.5)
ASSUMED_MU = (0.30, 0.45, 0.55, 0.70, 0.90)
#: Sensor defaults of sim_nodes.world.sensors.SensorConfig that the Monte Carlo noise scale multiplies.
NOISE_DEFAULTS = {ch: getattr(SensorConfig(), ch).noise_std for ch in ('yaw_rate', 'lateral_accel', 'handwheel')}
TRACE_STEP = 2
EST_FIELDS = {'hitch_angle_rms_error_deg': 'rms_deg', 'hitch_angle_max_error_deg': 'max_err_deg',
              'hitch_angle_rms_error_small_deg': 'rms_small_deg', 'hitch_rate_rms_error_deg_s': 'rate_rms_deg_s',
              'estimate_available_fraction': 'available', 'first_caution_t': 'caution_t',
              'first_warning_t': 'warning_t', 'lead_time_s': 'lead_s', 'warning_lead_time_s': 'warning_lead_s',
              'false_alarm': 'false_alarm'}
CSV_FIRST = ('run_id', 'group', 'scenario', 'seed', 'informed', 'payload_factor', 'mu', 'observer_mu',
             'speed_kph', 'noise_scale', 'yaw_rate_bias_deg_s', 'lateral_accel_bias', 'handwheel_bias_deg',
             'outcome', 'max_abs_hitch_deg', 'true_box_exit_t', 'stable', 'error')


# --------------------------------------------------------------------------------------------------
# Tasks
# --------------------------------------------------------------------------------------------------
def _group_of(name: str) -> str:
    if name.startswith('bit-'):
        return 'matrix'
    if name in LINEAR:
        return 'linear'
    if name in YARD:
        return 'yard'
    return 'manoeuvre'


def fixed_names() -> list[str]:
    have = set(scenario_names())
    missing = [n for n in MANOEUVRES + LINEAR + YARD if n not in have]
    if missing:
        raise StudyError(f'scenarios missing from config/scenarios: {", ".join(missing)}')
    return matrix_names() + list(MANOEUVRES + LINEAR + YARD)


def monte_carlo_tasks(bases: Sequence[str], runs: int, seed: int, max_duration: float | None,
                      thresholds: Sequence[float]) -> list[Task]:
    """``runs`` seeded variations; run ``i`` depends only on (seed, i), not on ``runs``."""
    tasks = []
    for i in range(runs):
        rng = np.random.default_rng([seed, 7, i])
        base = bases[int(rng.integers(len(bases)))]
        sc = build_scenario(base)
        lo, hi = (1.0, 1.5) if sc.vehicle == 'empty' else (0.6, 1.4)
        payload = float(rng.uniform(lo, hi))
        mu = float(np.clip(sc.road.mu * rng.uniform(0.75, 1.25), 0.15, 1.2))
        speed = float(sc.speed * 3.6 * rng.uniform(0.9, 1.08))
        noise = float(rng.uniform(0.5, 2.0))
        b_r = float(rng.normal(0.0, 0.25))      # deg/s
        b_ay = float(rng.normal(0.0, 0.1))      # m/s²
        b_hw = float(rng.normal(0.0, 1.0))      # deg of hand wheel
        ov: list[tuple[str, Any]] = [('road.mu', round(mu, 6)), ('speed_kph', round(speed, 4))]
        for ch, std in NOISE_DEFAULTS.items():
            ov.append((f'sensors.{ch}.noise_std', float(std * noise)))
        ov += [('sensors.yaw_rate.bias', math.radians(b_r)), ('sensors.lateral_accel.bias', b_ay),
               ('sensors.handwheel.bias', math.radians(b_hw))]
        ov += list(duration_override(base, max_duration))
        tasks.append(Task(scenario=base, seed=seed * 100003 + 1 + i, overrides=tuple(ov), run_id=f'mc{i:04d}-{base}',
                          params=(('kind', 'run'), ('group', 'mc'), ('payload_factor', round(payload, 6)),
                                  ('informed', False), ('observer_mu', sc.road.mu),
                                  ('noise_scale', noise), ('yaw_rate_bias_deg_s', b_r),
                                  ('lateral_accel_bias', b_ay), ('handwheel_bias_deg', b_hw),
                                  ('thresholds', tuple(thresholds)))))
    return tasks


def make_tasks(seed: int = 0, runs: int = DEFAULT_RUNS, only: str | None = None,
               max_duration: float | None = None, thresholds: Sequence[float] = THRESHOLDS,
               sensitivity: bool = True) -> list[Task]:
    """Fixed runs, then Monte-Carlo runs, then sensitivity runs (this order is the table order)."""
    check_max_duration(max_duration)
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 0:
        raise StudyError(f'--runs must be a non-negative integer, got {runs!r}')
    for thr in thresholds:
        if not (isinstance(thr, (int, float)) and math.isfinite(thr) and thr > 0):
            raise StudyError(f'warning thresholds must be positive seconds, got {thr!r}')
    names = select(fixed_names(), only)
    tasks = []
    for n in names:
        sc = build_scenario(n)
        tasks.append(Task(scenario=n, seed=seed, overrides=duration_override(n, max_duration),
                          params=(('kind', 'run'), ('group', _group_of(n)), ('payload_factor', 1.0),
                                  ('informed', True), ('observer_mu', sc.road.mu),
                                  ('thresholds', tuple(thresholds)))))
    bases = [n for n in names if n.startswith('bit-') or n in MANOEUVRES]
    if runs and not bases:
        raise StudyError('the Monte-Carlo runs need at least one brake-in-turn or dlc-curve scenario in --only')
    tasks += monte_carlo_tasks(bases, runs, seed, max_duration, thresholds) if runs else []
    if sensitivity:
        sens = [n for n in names if (n.startswith('bit-half-') and n.endswith('-full')) or n in MANOEUVRES]
        for n in sens:
            tasks.append(Task(scenario=n, seed=seed, overrides=duration_override(n, max_duration),
                              run_id=f'sens-{n}', params=(('kind', 'sensitivity'),)))
    return tasks


# --------------------------------------------------------------------------------------------------
# Task function
# --------------------------------------------------------------------------------------------------
def _flatten(block: Mapping[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {'true_box_exit_t': block['true_box_exit_t'], 'stable': bool(block['stable'])}
    for est in _est_order(block['estimators']):
        m = block['estimators'][est]
        for k, short in EST_FIELDS.items():
            row[f'{est}_{short}'] = m.get(k)
    return row


def _est_order(names: Any) -> list[str]:
    order = {'ekf': 0, 'kinematic': 1, 'linear_kf': 2}
    return sorted(names, key=lambda n: (order.get(n, 9), n))


def _with_threshold(cfg: Any, thr: float) -> Any:
    w = cfg.warning
    rel = max(w.caution_release_time_to_limit, thr)
    return replace(cfg, warning=replace(w, caution_time_to_limit=thr, caution_release_time_to_limit=rel,
                                        prediction_horizon=max(w.prediction_horizon, rel)))


def _simulate(task: Task, payload: float):
    from jackknife_ros.evaluation.scoring import scale_trailer_payload
    from jackknife_ros.vehicle.params import load_vehicle
    from sim_nodes.simulation import simulate

    sc = build_scenario(task.scenario, task.overrides)
    nominal = load_vehicle(sc.vehicle)
    truth = nominal if payload == 1.0 else scale_trailer_payload(nominal, payload)
    res = simulate(sc, seed=task.seed, vehicle=truth, record_frames=True)
    return sc, nominal, truth, res


def run_detection_task(task: Task) -> TaskOutput:
    """One simulated run through the observer evaluation (kind ``run``), or one run with the observer
    re-run under wrong payload and μ assumptions (kind ``sensitivity``)."""
    p = task.param
    if p.get('kind') == 'sensitivity':
        return _run_sensitivity(task)
    t0 = time.perf_counter()
    payload = float(p.get('payload_factor', 1.0))
    sc, nominal, truth, res = _simulate(task, payload)
    t_sim = time.perf_counter() - t0
    cfg0 = obs.default_config()
    cfg = replace(cfg0, friction=float(p['observer_mu']))
    p_obs = truth if p.get('informed', True) else nominal
    g, q = res.series['hitch_angle'], res.series['hitch_rate']
    u = res.series['speed']
    block = obs.observer_block(res.frames, res.t, g, q, p_obs, config=cfg, truth_speed=u)
    row: dict[str, Any] = {
        'run_id': task.run_id, 'group': p.get('group'), 'scenario': sc.name, 'seed': task.seed,
        'informed': bool(p.get('informed', True)), 'payload_factor': payload, 'mu': sc.road.mu,
        'observer_mu': cfg.friction, 'speed_kph': sc.speed * 3.6,
        'noise_scale': p.get('noise_scale', 1.0), 'yaw_rate_bias_deg_s': p.get('yaw_rate_bias_deg_s', 0.0),
        'lateral_accel_bias': p.get('lateral_accel_bias', 0.0), 'handwheel_bias_deg': p.get('handwheel_bias_deg', 0.0),
        'outcome': res.summary['outcome'], 'max_abs_hitch_deg': res.summary['max_abs_hitch_deg'],
        'duration_s': res.summary['duration_s'], 'end_reason': res.summary['end_reason'],
    }
    row.update(_flatten(block))
    base_thr = cfg.warning.caution_time_to_limit
    for thr in p.get('thresholds', ()):
        if abs(thr - base_thr) < 1e-12 and 'ekf' in block['estimators']:
            ct = block['estimators']['ekf']['first_caution_t']
        else:
            b = obs.observer_block(res.frames, res.t, g, q, p_obs, config=_with_threshold(cfg, thr),
                                   estimators=('ekf',), truth_speed=u)
            ct = b['estimators']['ekf']['first_caution_t']
        row[f'roc_ekf_alarm_t_{thr:g}s'] = ct
    sl = slice(None, None, TRACE_STEP)
    traces = {'t': res.t[sl].astype(np.float32), 'hitch_angle': np.asarray(g)[sl].astype(np.float32),
              'hitch_rate': np.asarray(q)[sl].astype(np.float32)}
    return TaskOutput(rows=[row], traces=traces,
                      extra={'sim_s': float(res.t[-1]), 'wall_s': time.perf_counter() - t0, 'sim_wall_s': t_sim})


def _run_sensitivity(task: Task) -> TaskOutput:
    from jackknife_ros.evaluation.scoring import scale_trailer_payload

    t0 = time.perf_counter()
    sc, nominal, truth, res = _simulate(task, 1.0)
    cfg0 = replace(obs.default_config(), friction=sc.road.mu)
    g, q, u = res.series['hitch_angle'], res.series['hitch_rate'], res.series['speed']
    variants: list[tuple[str, float, Any, Any]] = [('reference', 1.0, truth, cfg0)]
    variants += [('payload', f, scale_trailer_payload(truth, f), cfg0) for f in PAYLOAD_FACTORS]
    variants += [('mu', m, truth, replace(cfg0, friction=m)) for m in ASSUMED_MU]
    rows = []
    for kind, value, p_obs, cfg in variants:
        block = obs.observer_block(res.frames, res.t, g, q, p_obs, config=cfg, truth_speed=u)
        row = {'run_id': f'{task.run_id}-{kind}-{value:g}', 'scenario': sc.name, 'seed': task.seed,
               'assumption': kind, 'assumed': value, 'true_mu': sc.road.mu,
               'observer_mu': cfg.friction, 'observer_payload_factor': value if kind == 'payload' else 1.0,
               'outcome': res.summary['outcome'], 'max_abs_hitch_deg': res.summary['max_abs_hitch_deg']}
        row.update(_flatten(block))
        rows.append(row)
    return TaskOutput(rows=rows, extra={'sim_s': float(res.t[-1]), 'wall_s': time.perf_counter() - t0,
                                        'kind': 'sensitivity'})


# --------------------------------------------------------------------------------------------------
# Aggregation
# --------------------------------------------------------------------------------------------------
def estimators_in(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    names = {k[:-len('_rms_deg')] for r in rows for k in r if k.endswith('_rms_deg') and not k.startswith('roc_')}
    return _est_order(names)


def _ok(rows: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    return [r for r in rows if not r.get('error') and 'stable' in r]


def _fin(xs: Sequence[Any]) -> list[float]:
    return [float(x) for x in xs if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)]


def _pct(xs: Sequence[float], p: float) -> float | None:
    return float(np.percentile(xs, p)) if xs else None


def lead_stats(rows: Sequence[Mapping[str, Any]], est: str) -> dict[str, Any]:
    """Lead time of ``est`` over ``rows`` (normally the jackknife runs)."""
    leads = [r.get(f'{est}_lead_s') for r in rows]
    vals = _fin(leads)
    return {'runs': len(rows), 'alarmed': len(vals), 'early': sum(v > 0 for v in vals),
            'missed': len(rows) - len(vals),
            'median_s': _pct(vals, 50), 'p10_s': _pct(vals, 10), 'p90_s': _pct(vals, 90),
            'min_s': min(vals) if vals else None, 'mean_s': float(np.mean(vals)) if vals else None}


def false_alarm_stats(rows: Sequence[Mapping[str, Any]], est: str) -> dict[str, Any]:
    stable = [r for r in rows if r.get('stable')]
    fa = sum(bool(r.get(f'{est}_false_alarm')) for r in stable)
    return {'stable_runs': len(stable), 'false_alarms': fa, 'rate': fa / len(stable) if stable else None}


def error_stats(rows: Sequence[Mapping[str, Any]], est: str) -> dict[str, Any]:
    rms = _fin([r.get(f'{est}_rms_deg') for r in rows])
    small = _fin([r.get(f'{est}_rms_small_deg') for r in rows])
    return {'runs': len(rms), 'median_rms_deg': _pct(rms, 50), 'p95_rms_deg': _pct(rms, 95),
            'median_rms_small_deg': _pct(small, 50), 'p95_rms_small_deg': _pct(small, 95)}


def roc_points(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Detection and false-alarm rates of the EKF per CAUTION threshold."""
    ok = _ok(rows)
    thr_keys = sorted({k for r in ok for k in r if k.startswith('roc_ekf_alarm_t_')},
                      key=lambda k: float(k[len('roc_ekf_alarm_t_'):-1]))
    pos = [r for r in ok if r.get('true_box_exit_t') is not None]
    neg = [r for r in ok if r.get('stable')]
    pts = []
    for k in thr_keys:
        det = sum(1 for r in pos if r.get(k) is not None and r[k] <= r['true_box_exit_t'] + 1e-9)
        fa = sum(1 for r in neg if r.get(k) is not None)
        leads = [r['true_box_exit_t'] - r[k] for r in pos if r.get(k) is not None]
        pts.append({'threshold_s': float(k[len('roc_ekf_alarm_t_'):-1]), 'positives': len(pos), 'detected': det,
                    'detection_rate': det / len(pos) if pos else None, 'stable_runs': len(neg),
                    'false_alarms': fa, 'false_alarm_rate': fa / len(neg) if neg else None,
                    'median_lead_s': _pct(leads, 50)})
    return pts


def sensitivity_table(rows: Sequence[Mapping[str, Any]], kind: str) -> list[dict[str, Any]]:
    """Per assumption (payload: assumed factor, the reference run being 1×; μ: true and assumed μ):
    mean hitch RMS error, early detections, mean lead time and false alarms per estimator."""
    ok = [r for r in rows if not r.get('error')]
    by_val: dict[tuple, list] = defaultdict(list)
    for r in ok:
        if kind == 'payload' and r.get('assumption') in ('payload', 'reference'):
            by_val[(float(r['assumed']),)].append(r)
        elif kind == 'mu' and r.get('assumption') == 'mu':
            by_val[(float(r['true_mu']), float(r['assumed']))].append(r)
    out = []
    for key in sorted(by_val):
        rs = by_val[key]
        ent: dict[str, Any] = {'assumed': key[-1], 'runs': len(rs)}
        if kind == 'mu':
            ent['true_mu'] = key[0]
        pos = [r for r in rs if r.get('true_box_exit_t') is not None]
        st = [r for r in rs if r.get('stable')]
        for est in estimators_in(rs):
            ent[f'{est}_mean_rms_deg'] = _mean(_fin([r.get(f'{est}_rms_deg') for r in rs]))
            ent[f'{est}_early'] = sum(1 for r in pos if (r.get(f'{est}_lead_s') or -1.0) > 0)
            ent[f'{est}_positives'] = len(pos)
            ent[f'{est}_mean_lead_s'] = _mean(_fin([r.get(f'{est}_lead_s') for r in pos]))
            ent[f'{est}_false_alarms'] = sum(bool(r.get(f'{est}_false_alarm')) for r in st)
            ent[f'{est}_stable'] = len(st)
        out.append(ent)
    return out


def _mean(xs: Sequence[float]) -> float | None:
    return float(np.mean(xs)) if xs else None


def summarise(rows: Sequence[Mapping[str, Any]], sens_rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    ok = _ok(rows)
    ests = estimators_in(ok)
    jk = [r for r in ok if r.get('outcome') == 'jackknife']
    pos = [r for r in ok if r.get('true_box_exit_t') is not None]
    out: dict[str, Any] = {
        'runs': len(rows), 'completed': len(ok), 'failed': [r['run_id'] for r in rows if r.get('error')],
        'jackknife_runs': len(jk), 'box_exit_runs': len(pos), 'stable_runs': sum(bool(r.get('stable')) for r in ok),
        'estimators': {},
    }
    for est in ests:
        out['estimators'][est] = {'lead_time_jackknife': lead_stats(jk, est), 'lead_time_box_exit': lead_stats(pos, est),
                                  'false_alarm': false_alarm_stats(ok, est), 'hitch_error': error_stats(ok, est)}
    out['roc'] = roc_points(rows)
    out['sensitivity'] = {'payload': sensitivity_table(sens_rows, 'payload'), 'mu': sensitivity_table(sens_rows, 'mu')}
    return out


# --------------------------------------------------------------------------------------------------
# Markdown
# --------------------------------------------------------------------------------------------------
EST_LABEL = {'ekf': 'EKF', 'kinematic': 'kinematic baseline', 'linear_kf': 'linear-KF baseline'}


def _frac(a: int, b: int) -> str:
    return f'{a}/{b}' if b else '—'


def headline(s: Mapping[str, Any]) -> list[str]:
    """Bullet sentences generated from the summary."""
    lines = []
    ests = list(s['estimators'])
    if not ests:
        return ['No completed runs: no results.']
    lines.append(f'{s["completed"]} runs completed ({s["jackknife_runs"]} jackknife, {s["box_exit_runs"]} leave the '
                 f'±8°/±8°/s box, {s["stable_runs"]} stay inside it).')
    for est in ests:
        e = s['estimators'][est]
        lj, fa, er = e['lead_time_jackknife'], e['false_alarm'], e['hitch_error']
        lines.append(
            f'{EST_LABEL.get(est, est)}: early alarm on {_frac(lj["early"], lj["runs"])} jackknife runs (median lead '
            f'{num(lj["median_s"], 2, " s")}, 10th percentile {num(lj["p10_s"], 2, " s")}, {lj["missed"]} never '
            f'alarmed); false alarms on {_frac(fa["false_alarms"], fa["stable_runs"])} stable runs; median hitch-angle '
            f'RMS error {num(er["median_rms_deg"], 2, "°")} (95th percentile {num(er["p95_rms_deg"], 2, "°")}).')
    if len(ests) > 1 and 'ekf' in ests:
        e = s['estimators']['ekf']
        others = [o for o in ests if o != 'ekf']
        med = {o: s['estimators'][o]['hitch_error']['median_rms_deg'] for o in ests}
        if all(med[o] is not None for o in ests):
            better = [EST_LABEL.get(o, o) for o in others if med['ekf'] < med[o]]
            vals = ', '.join(f'{EST_LABEL.get(o, o)} {med[o]:.2f}°' for o in ests)
            if len(better) == len(others):
                verdict = 'lower than both baselines\''
            elif better:
                verdict = f'lower than the {", ".join(better)}\'s only'
            else:
                verdict = 'not lower than either baseline\'s'
            lines.append(f'Median hitch-angle RMS error: the EKF\'s is {verdict} ({vals}).')
    return lines


def render_markdown(rows: Sequence[Mapping[str, Any]], sens_rows: Sequence[Mapping[str, Any]], summary: Mapping[str, Any],
                    seed: int, runs: int, figures: Sequence[str] = (), selection: str | None = None) -> str:
    ests = list(summary['estimators'])
    lines = ['# Jackknife detection study', '',
             f'Generated by `jackknife study detection --seed {seed} --runs {runs}'
             + (f' --only {selection!r}' if selection else '') + '`. Box: ±8° hitch angle, ±8°/s hitch rate. '
             'Lead time = true box exit − first CAUTION (or WARNING); > 0 is early. Fixed runs: observer informed of '
             'the vehicle and nominal μ; Monte-Carlo runs: observer assumes the base scenario\'s nominal vehicle and '
             'μ while payload, μ, speed and sensor errors vary.', '', '## Summary', '']
    lines += [f'- {t}' for t in headline(summary)]
    if ests:
        lines += ['', '## Lead time on jackknife runs', '']
        body = []
        for est in ests:
            l = summary['estimators'][est]['lead_time_jackknife']
            b = summary['estimators'][est]['lead_time_box_exit']
            body.append([EST_LABEL.get(est, est), _frac(l['early'], l['runs']), str(l['missed']), num(l['median_s'], 2),
                         num(l['p10_s'], 2), num(l['p90_s'], 2), num(l['min_s'], 2), _frac(b['early'], b['runs']),
                         num(b['median_s'], 2)])
        lines.append(md_table(['estimator', 'early / jackknife runs', 'never alarmed', 'median lead (s)', 'p10 (s)',
                               'p90 (s)', 'min (s)', 'early / box-exit runs', 'median lead, box exit (s)'], body))
        lines += ['', '## False alarms and hitch-angle error', '']
        body = []
        for est in ests:
            f = summary['estimators'][est]['false_alarm']
            e = summary['estimators'][est]['hitch_error']
            body.append([EST_LABEL.get(est, est), _frac(f['false_alarms'], f['stable_runs']),
                         num(f['rate'] * 100 if f['rate'] is not None else None, 1, ' %'),
                         num(e['median_rms_deg'], 2), num(e['p95_rms_deg'], 2), num(e['median_rms_small_deg'], 2),
                         num(e['p95_rms_small_deg'], 2)])
        lines.append(md_table(['estimator', 'false alarms / stable runs', 'rate', 'median RMS γ error (deg)',
                               'p95 RMS (deg)', 'median RMS, |γ| < 10° (deg)', 'p95, |γ| < 10° (deg)'], body))
        lines += ['', '## By group', '']
        groups = defaultdict(list)
        for r in _ok(rows):
            groups[r.get('group')].append(r)
        body = []
        for g in ('matrix', 'manoeuvre', 'linear', 'yard', 'mc'):
            rs = groups.get(g)
            if not rs:
                continue
            cells = [g, str(len(rs)), str(sum(r.get('outcome') == 'jackknife' for r in rs)),
                     str(sum(bool(r.get('stable')) for r in rs))]
            for est in ests:
                jk = [r for r in rs if r.get('outcome') == 'jackknife']
                ls = lead_stats(jk, est)
                fa = false_alarm_stats(rs, est)
                er = error_stats(rs, est)
                cells += [_frac(ls['early'], ls['runs']), _frac(fa['false_alarms'], fa['stable_runs']),
                          num(er['median_rms_deg'], 2)]
            body.append(cells)
        header = ['group', 'runs', 'jackknife', 'stable']
        for est in ests:
            lab = EST_LABEL.get(est, est).split()[0]
            header += [f'{lab} early', f'{lab} false alarms', f'{lab} median RMS (deg)']
        lines.append(md_table(header, body))
        lines += ['', '## Fixed runs', '']
        body = []
        for r in rows:
            if r.get('group') == 'mc':
                continue
            if r.get('error'):
                body.append([r['run_id'], 'error: ' + str(r['error'])[:50]] + ['—'] * (2 + 3 * len(ests)))
                continue
            cells = [r['run_id'], r['outcome'], num(r['max_abs_hitch_deg'], 1), num(r['true_box_exit_t'], 2)]
            for est in ests:
                cells += [num(r.get(f'{est}_caution_t'), 2), num(r.get(f'{est}_lead_s'), 2), num(r.get(f'{est}_rms_deg'), 2)]
            body.append(cells)
        header = ['run', 'outcome', 'max |γ| (deg)', 'box exit (s)']
        for est in ests:
            lab = EST_LABEL.get(est, est).split()[0]
            header += [f'{lab} 1st alarm (s)', f'{lab} lead (s)', f'{lab} RMS (deg)']
        lines.append(md_table(header, body))
    for kind, title, unit in (('payload', 'Wrong payload (observer trailer mass × assumed, truth nominal)', '×'),
                              ('mu', 'Wrong μ (observer friction assumed, per true nominal μ)', '')):
        tab = summary['sensitivity'][kind]
        if not tab:
            continue
        lines += ['', f'## {title}', '']
        ests_s = [e for e in ests if any(f'{e}_mean_rms_deg' in t for t in tab)] or \
            sorted({k[:-len('_mean_rms_deg')] for t in tab for k in t if k.endswith('_mean_rms_deg')})
        header = (['true μ'] if kind == 'mu' else []) + ['assumed', 'runs']
        for est in ests_s:
            lab = EST_LABEL.get(est, est).split()[0]
            header += [f'{lab} mean RMS (deg)', f'{lab} early', f'{lab} mean lead (s)', f'{lab} false alarms']
        body = []
        for t in tab:
            a = t['assumed']
            cells = ([f"{t['true_mu']:g}"] if kind == 'mu' else []) + [f'{a:g}{unit}', str(t['runs'])]
            for est in ests_s:
                cells += [num(t.get(f'{est}_mean_rms_deg'), 2), _frac(t.get(f'{est}_early', 0), t.get(f'{est}_positives', 0)),
                          num(t.get(f'{est}_mean_lead_s'), 2), _frac(t.get(f'{est}_false_alarms', 0), t.get(f'{est}_stable', 0))]
            body.append(cells)
        lines.append(md_table(header, body))
    if summary['roc']:
        lines += ['', '## Warning threshold sweep (EKF, CAUTION time-to-limit)', '']
        body = [[f'{p["threshold_s"]:g}', _frac(p['detected'], p['positives']), num(p['detection_rate'], 3),
                 num(p['median_lead_s'], 2), _frac(p['false_alarms'], p['stable_runs']), num(p['false_alarm_rate'], 3)]
                for p in summary['roc']]
        lines.append(md_table(['threshold (s)', 'detected / box-exit runs', 'detection rate', 'median lead (s)',
                               'false alarms / stable runs', 'false-alarm rate'], body))
    if summary['failed']:
        lines += ['', f'**{len(summary["failed"])} run(s) failed**: ' + ', '.join(summary['failed'])]
    if figures:
        lines += ['', '## Figures', ''] + [f'- [{Path(p).name}]({p})' for p in figures]
    return '\n'.join(lines) + '\n'


# --------------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------------
def draw_figures(rows: Sequence[Mapping[str, Any]], traces: Sequence[Mapping[str, Any] | None],
                 summary: Mapping[str, Any], out: Path, max_planes: int = 6) -> list[str]:
    from jackknife_ros.studies import figures as F

    fig = out / 'figures'
    ok = _ok(rows)
    ests = list(summary['estimators'])
    paths = []
    jk = [r for r in ok if r.get('outcome') == 'jackknife']
    paths.append(F.lead_time_histogram({EST_LABEL.get(e, e): [r.get(f'{e}_lead_s') for r in jk] for e in ests},
                                       fig / 'lead-time-histogram.png',
                                       f'CAUTION lead time on {len(jk)} jackknife runs'))
    if summary['roc']:
        paths.append(F.roc_curve(summary['roc'], fig / 'roc-threshold.png',
                                 'EKF detection vs false alarms over the CAUTION time-to-limit threshold'))
    # Annotated phase planes: the fixed jackknife runs with the largest articulation, then the
    # unbraked manoeuvres (where an alarm would be false).
    fixed = [(r, tr) for r, tr in zip(rows, traces) if tr is not None and r in ok and r.get('group') != 'mc']
    chosen = sorted([x for x in fixed if x[0].get('true_box_exit_t') is not None],
                    key=lambda x: -x[0]['max_abs_hitch_deg'])[:max(1, max_planes - 2)]
    chosen += [x for x in fixed if x[0].get('group') in ('manoeuvre', 'yard')][:max_planes - len(chosen)]
    if chosen:
        runs = []
        for r, tr in chosen:
            marks: dict[str, Any] = {'exit': r.get('true_box_exit_t')}
            for e in ests:
                marks[f'{e}_caution'] = r.get(f'{e}_caution_t')
                marks[f'{e}_warning'] = r.get(f'{e}_warning_t')
            runs.append((f'{r["run_id"]} ({r["outcome"]})', tr, marks))
        paths.append(F.annotated_phase_planes(runs, fig / 'phase-planes-annotated.png',
                                              'True hitch phase plane: first CAUTION (○) and WARNING (▲) of each '
                                              'estimator, true box exit (✕)'))
    return sorted(str(Path(p).relative_to(out)) for p in paths)


# --------------------------------------------------------------------------------------------------
# Study
# --------------------------------------------------------------------------------------------------
def run_study(out: Path, jobs: int = 1, seed: int = 0, runs: int = DEFAULT_RUNS, only: str | None = None,
              executor: str = 'pool', address: str | None = None, progress: bool = True, figures: bool = True,
              max_duration: float | None = None, thresholds: Sequence[float] = THRESHOLDS,
              sensitivity: bool = True) -> dict[str, Any]:
    """Run the detection study and write its outputs to ``out``; returns a JSON-able summary."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise StudyError(f'--seed must be a non-negative integer, got {seed!r}')
    obs.default_config()           # fail early, in the parent, on a bad observer.yaml
    tasks = make_tasks(seed, runs, only, max_duration, thresholds, sensitivity)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    outputs = run_tasks(run_detection_task, tasks, jobs=jobs, executor=executor, progress=progress,
                        desc='detection', address=address)
    t_run = time.perf_counter() - t0
    main_rows, main_traces, sens_rows = [], [], []
    for t, o in zip(tasks, outputs):
        if t.param.get('kind') == 'sensitivity':
            sens_rows += o.rows
        else:
            main_rows += o.rows
            main_traces.append(o.traces)
    write_csv(out / 'detection.csv', main_rows, CSV_FIRST)
    write_csv(out / 'detection_sensitivity.csv', sens_rows, ('run_id', 'scenario', 'assumption', 'assumed'))
    summary = summarise(main_rows, sens_rows)
    write_csv(out / 'detection_roc.csv', summary['roc'])
    fig_paths = draw_figures(main_rows, main_traces, summary, out) if figures and summary['estimators'] else []
    (out / 'detection.md').write_text(render_markdown(main_rows, sens_rows, summary, seed, runs, fig_paths, only),
                                      encoding='utf-8')
    wall = time.perf_counter() - t0
    sim_s = sum(o.extra.get('sim_s', 0.0) for o in outputs)
    info = {'study': 'detection', 'runs': len(main_rows), 'sensitivity_rows': len(sens_rows), 'seed': seed,
            'monte_carlo_runs': runs, 'only': only, 'jobs': jobs, 'executor': executor,
            'failed': summary['failed'] + [r['run_id'] for r in sens_rows if r.get('error')],
            'wall_s': wall, 'run_wall_s': t_run, 'simulated_s': sim_s,
            'real_time_factor': sim_s / t_run if t_run > 0 else None,
            'files': ['detection.csv', 'detection_sensitivity.csv', 'detection_roc.csv', 'detection.md',
                      'detection_run.json'] + fig_paths,
            'out': str(out)}
    (out / 'detection_run.json').write_text(json.dumps(info, indent=1, sort_keys=True) + '\n', encoding='utf-8')
    info['summary'] = {k: v for k, v in summary.items() if k != 'sensitivity'}
    info['headline'] = headline(summary)
    return info

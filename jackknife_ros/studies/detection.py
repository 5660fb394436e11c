"""Jackknife-detection study: the hitch observer and its two baselines over simulated runs.

Runs (all through :func:`sim_nodes.simulation.simulate` and the observer evaluation
:func:`jackknife_ros.studies.observer.observer_block`):

* **fixed** — every brake-in-turn matrix run, ``dlc-curve`` and ``dlc-curve-abrupt``, the
  linear-range tests (``sine-2deg``, ``ramp-4p5deg``, ``step-1..4deg``) and ``yard-turn``. The
  observer is *informed*: it assumes the simulated vehicle and the scenario's nominal μ.
* **Monte Carlo** — a *training* and a *held-out* split (:mod:`.detection_config`): unbraked
  manoeuvres (the lane change in the curve, its amplitude, length and place drawn) and brake-in-turn
  matrix runs, with the driver (preview, lag, gain), payload, μ, speed and sensor errors drawn. The
  observer is *uninformed*: it assumes the base scenario's nominal vehicle and μ.
* **sensitivity** — the half-GVW full-treadle matrix runs and ``dlc-curve`` once each, the observer
  run again assuming a wrong trailer payload (× 0.5 … 1.5) or a wrong μ (0.30 … 0.90).

Definitions. *Box*: |γ| ≤ 8°, |dγ/dt| ≤ 8°/s while the warning is armed. *Positive run*: the plant
labels it ``near_jackknife`` or ``jackknife``. *Stable run* (for false alarms): the plant labels it
``stable`` — it may leave the box and recover. *False alarm*: an alarm episode (CAUTION or WARNING,
from raise to release) during which the true state stays inside the box; a stable run with one
counts once. An alarm while a recovering run is outside the box is borne out by the box definition
and is not false; it is counted apart (``alarmed``) as what a driver would see. *Lead time*: true box
exit − start of the alarm episode active at (or, if none, first after) the exit. *Point of no
return*: the latest brake release that still ends the run stable (:mod:`jackknife_ros.evaluation.no_return`,
10 ms). *Actionable margin*: point of no return − the actionable alarm, the first alarm episode still
on at or after the brake application (an alarm raised before it counts from the application: there
is nothing to release earlier). *Inflection to limit* (the source's measure, on the truth): true box
exit − start of the last stretch before it during which the articulation beyond the lane's
slip-free one moves away from zero ever faster (the phase trajectory's change of inflection).

Outputs: ``detection.csv`` (one row per fixed/MC run), ``detection_sensitivity.csv``,
``detection_roc.csv``, ``detection.md`` and ``figures/``; ``detection_run.json`` holds the timing
and the held-out summary (``false_alarm_rate`` with its Wilson 95 % bounds).
"""
from __future__ import annotations

import fnmatch
import json
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from jackknife_ros.evaluation.scoring import outside_box
from jackknife_ros.studies import detection_stats as st
from jackknife_ros.studies import observer as obs
from jackknife_ros.studies.brake_in_turn import matrix_names
from jackknife_ros.studies.detection_config import END_WINDOW_S, SPLITS, DetectionStudyConfig, stream
from jackknife_ros.studies.executors import run_study_tasks
from jackknife_ros.studies.tables import write_csv
from jackknife_ros.studies.tasks import StudyError, Task, TaskOutput, build_scenario, check_seed, duration_override, \
    scenario_names, scenario_tasks
from sim_nodes.world.sensors import SensorConfig

MANOEUVRES = ('dlc-curve', 'dlc-curve-abrupt')
LINEAR = ('sine-2deg', 'ramp-4p5deg', 'step-1deg', 'step-2deg', 'step-3deg', 'step-4deg')
YARD = ('yard-turn',)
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
CSV_FIRST = ('run_id', 'split', 'group', 'base_kind', 'scenario', 'seed', 'informed', 'payload_factor', 'mu',
             'observer_mu', 'speed_kph', 'preview_time', 'lag', 'steer_gain', 'lane_change_amplitude',
             'noise_scale', 'yaw_rate_bias_deg_s', 'lateral_accel_bias', 'handwheel_bias_deg', 'outcome',
             'max_abs_hitch_deg', 'true_box_exit_t', 'stable', 'brake_t', 'no_return_t', 'no_return_status',
             'inflection_to_limit_s', 'error')
#: The inflection measure: smoothing of the truth's articulation derivatives (s), and the hitch
#: acceleration (rad/s²) that counts as accelerating away (below it the articulation merely drifts
#: with the curve entry and the brake's first pitch).
INFLECTION_SMOOTHING = 0.05
INFLECTION_MIN_ACCEL = math.radians(2.0)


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


def monte_carlo_tasks(split: str, braking_bases: Sequence[str], cfg: DetectionStudyConfig, seed: int,
                      max_duration: float | None) -> list[Task]:
    """The runs of one split; run ``i`` depends only on (seed, split, i), not on the split's size."""
    tasks = []
    manoeuvres = list(cfg.manoeuvre_bases)
    for i in range(cfg.runs(split)):
        ss = np.random.SeedSequence([seed, 7, stream(split), i])
        rng = np.random.default_rng(ss)
        take_manoeuvre = bool(manoeuvres) and (not braking_bases or rng.uniform() < cfg.manoeuvre_share)
        pool = manoeuvres if take_manoeuvre else list(braking_bases)
        base = pool[int(rng.integers(len(pool)))]
        sc = build_scenario(base)
        payload = float(rng.uniform(*(cfg.payload_empty if sc.vehicle == 'empty' else cfg.payload_half_gvw)))
        mu = float(np.clip(sc.road.mu * rng.uniform(*cfg.mu_scale), 0.15, 1.2))
        speed = float(sc.speed * 3.6 * rng.uniform(*cfg.speed_scale))
        noise = float(rng.uniform(*cfg.noise_scale))
        b_r = float(rng.normal(0.0, cfg.yaw_rate_bias_std_deg_s))
        b_ay = float(rng.normal(0.0, cfg.lateral_accel_bias_std))
        b_hw = float(rng.normal(0.0, cfg.handwheel_bias_std_deg))
        drv = {'preview_time': float(rng.uniform(*cfg.preview_time)), 'lag': float(rng.uniform(*cfg.lag)),
               'steer_gain': float(rng.uniform(*cfg.steer_gain))}
        ov: list[tuple[str, Any]] = [('road.mu', round(mu, 6)), ('speed_kph', round(speed, 4))]
        ov += [(f'driver.{k}', round(v, 6)) for k, v in drv.items()]
        amp = None
        if take_manoeuvre and sc.road.lane_change is not None:
            amp = float(rng.uniform(*cfg.lane_change_amplitude)) * (1.0 if rng.uniform() < 0.5 else -1.0)
            ov += [('road.lane_change.amplitude', round(amp, 6)),
                   ('road.lane_change.length', round(float(rng.uniform(*cfg.lane_change_length)), 4)),
                   ('road.lane_change.start', round(float(rng.uniform(*cfg.lane_change_start)), 4))]
        for ch, std in NOISE_DEFAULTS.items():
            ov.append((f'sensors.{ch}.noise_std', float(std * noise)))
        ov += [('sensors.yaw_rate.bias', math.radians(b_r)), ('sensors.lateral_accel.bias', b_ay),
               ('sensors.handwheel.bias', math.radians(b_hw))]
        ov += list(duration_override(base, max_duration))
        sim_seed = int(ss.generate_state(1)[0])
        no_return = split == 'test' or cfg.no_return_on_training
        tasks.append(Task(scenario=base, seed=sim_seed, overrides=tuple(ov), run_id=f'{split}{i:04d}-{base}',
                          params=(('kind', 'run'), ('split', split), ('group', 'mc'),
                                  ('base_kind', 'manoeuvre' if take_manoeuvre else 'braking'),
                                  ('payload_factor', round(payload, 6)), ('informed', False),
                                  ('observer_mu', sc.road.mu), ('noise_scale', noise), ('yaw_rate_bias_deg_s', b_r),
                                  ('lateral_accel_bias', b_ay), ('handwheel_bias_deg', b_hw),
                                  ('preview_time', drv['preview_time']), ('lag', drv['lag']),
                                  ('steer_gain', drv['steer_gain']), ('lane_change_amplitude', amp),
                                  ('thresholds', tuple(cfg.thresholds)), ('no_return', no_return))))
    return tasks


def make_tasks(seed: int = 0, cfg: DetectionStudyConfig = DetectionStudyConfig(), only: str | None = None,
               max_duration: float | None = None, sensitivity: bool = True) -> list[Task]:
    """Fixed runs, training runs, held-out runs, then sensitivity runs (this order is the table order)."""
    tasks = scenario_tasks(fixed_names(), seed, only, max_duration, lambda n: (
        ('kind', 'run'), ('split', 'fixed'), ('group', _group_of(n)), ('payload_factor', 1.0), ('informed', True),
        ('observer_mu', build_scenario(n).road.mu), ('thresholds', tuple(cfg.thresholds)), ('no_return', True)))
    names = [t.scenario for t in tasks]
    braking = [n for n in names if n.startswith('bit-')]
    if only:
        globs = [g.strip() for g in only.split(',') if g.strip()]
        cfg = replace(cfg, manoeuvre_bases=tuple(n for n in cfg.manoeuvre_bases
                                                 if any(fnmatch.fnmatchcase(n, g) for g in globs)))
    if (cfg.train_runs or cfg.test_runs) and not braking and not cfg.manoeuvre_bases:
        raise StudyError('the Monte-Carlo runs need at least one brake-in-turn or manoeuvre base scenario in --only')
    for split in SPLITS:
        tasks += monte_carlo_tasks(split, braking, cfg, seed, max_duration)
    if sensitivity:
        sens = [n for n in names if (n.startswith('bit-half-') and n.endswith('-full')) or n == 'dlc-curve']
        for n in sens:
            tasks.append(Task(scenario=n, seed=seed, overrides=duration_override(n, max_duration),
                              run_id=f'sens-{n}', params=(('kind', 'sensitivity'),)))
    return tasks


# --------------------------------------------------------------------------------------------------
# Task function
# --------------------------------------------------------------------------------------------------
def actionable_alarm_t(episodes: Sequence[Mapping[str, Any]], t_from: float) -> float | None:
    """When an alarm first asks for action at or after ``t_from`` (s): the start of the first episode
    still on then, no earlier than ``t_from``; None without one."""
    for ep in episodes:
        if ep['end'] >= t_from - 1e-9:
            return max(float(ep['start']), t_from)
    return None


def _margin(m: Mapping[str, Any], no_return_t: float | None, t_from: float) -> float | None:
    if no_return_t is None:
        return None
    alarm = actionable_alarm_t(m.get('alarm_episodes') or [], t_from)
    return None if alarm is None else no_return_t - alarm


def inflection_time(t: np.ndarray, excess: np.ndarray, exit_t: float | None) -> float | None:
    """Start of the last stretch before ``exit_t`` during which the articulation beyond the lane's
    (``excess`` e, rad) moves away from zero and speeds up doing so (e·ė > 0, ė·ë > 0,
    |ë| ≥ INFLECTION_MIN_ACCEL; derivatives smoothed over INFLECTION_SMOOTHING): the phase-plane
    trajectory's turn from bending back to diverging. None when it is not diverging at the exit."""
    if exit_t is None or t.size < 5:
        return None
    dt = float(t[1] - t[0])
    k = max(1, int(round(INFLECTION_SMOOTHING / dt)))
    kernel = np.ones(k) / k
    e = np.nan_to_num(np.asarray(excess, dtype=float))
    rate = np.convolve(np.gradient(e, dt), kernel, mode='same')
    acc = np.convolve(np.gradient(rate, dt), kernel, mode='same')
    away = (e * rate > 0) & (rate * acc > 0) & (np.abs(acc) >= INFLECTION_MIN_ACCEL)
    i = int(np.searchsorted(t, exit_t - 1e-9))
    if i >= t.size or not away[i]:
        return None
    while i > 0 and away[i - 1]:
        i -= 1
    return float(t[i])


def _flatten(block: Mapping[str, Any], no_return_t: float | None, t_from: float) -> dict[str, Any]:
    row: dict[str, Any] = {'true_box_exit_t': block['true_box_exit_t'], 'stable': bool(block['stable'])}
    for est in st.est_order(block['estimators']):
        m = block['estimators'][est]
        for k, short in EST_FIELDS.items():
            row[f'{est}_{short}'] = m.get(k)
        row[f'{est}_alarmed'] = m.get('first_caution_t') is not None or m.get('first_warning_t') is not None
        row[f'{est}_margin_s'] = _margin(m, no_return_t, t_from)
    return row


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


def _no_return(sc: Any, task: Task, truth: Any, outcome: str) -> dict[str, Any]:
    from jackknife_ros.evaluation.no_return import find_no_return
    if outcome not in st.POSITIVE_OUTCOMES or not task.param.get('no_return'):
        return {'no_return_t': None, 'no_return_status': None}
    r = find_no_return(sc, task.seed, 'release', probes=0, vehicle=truth)
    return {'no_return_t': r['no_return_t'], 'no_return_status': r['status'], 'no_return_trials': r['trials']}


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
    cfg = replace(obs.default_config(sc.brakes), friction=float(p['observer_mu']))
    p_obs = truth if p.get('informed', True) else nominal
    s = res.series
    g, q, u = s['hitch_angle'], s['hitch_rate'], s['speed']
    nr = _no_return(sc, task, truth, res.summary['outcome'])
    brake_t = res.events['brake_time']
    t_from = brake_t if brake_t is not None else 0.0
    block = obs.observer_block(res.frames, res.t, g, q, p_obs, config=cfg, truth_speed=u)
    row: dict[str, Any] = {
        'run_id': task.run_id, 'split': p.get('split'), 'group': p.get('group'), 'base_kind': p.get('base_kind'),
        'scenario': sc.name, 'seed': task.seed, 'informed': bool(p.get('informed', True)), 'payload_factor': payload,
        'mu': sc.road.mu, 'observer_mu': cfg.friction, 'speed_kph': sc.speed * 3.6,
        **{k: p.get(k) for k in ('preview_time', 'lag', 'steer_gain', 'lane_change_amplitude')},
        'noise_scale': p.get('noise_scale', 1.0), 'yaw_rate_bias_deg_s': p.get('yaw_rate_bias_deg_s', 0.0),
        'lateral_accel_bias': p.get('lateral_accel_bias', 0.0), 'handwheel_bias_deg': p.get('handwheel_bias_deg', 0.0),
        'outcome': res.summary['outcome'], 'max_abs_hitch_deg': res.summary['max_abs_hitch_deg'],
        'duration_s': res.summary['duration_s'], 'end_reason': res.summary['end_reason'], 'brake_t': brake_t, **nr,
    }
    row.update(_flatten(block, nr['no_return_t'], t_from))
    # A run the plant calls stable may still be swinging out of the box when it ends: say so, the
    # label is only as good as the run is long (armed speeds only: a stop's walking-speed end may
    # articulate freely).
    wc = cfg.warning
    outside = outside_box(g, q, wc.hitch_angle_limit, wc.hitch_rate_limit, u, wc.arm_speed)
    row['outside_box_at_end'] = bool(np.any(outside[res.t >= res.t[-1] - END_WINDOW_S]))
    t_infl = inflection_time(res.t, g - s['kinematic_hitch_angle'], block['true_box_exit_t'])
    row['inflection_to_limit_s'] = None if t_infl is None else block['true_box_exit_t'] - t_infl
    base_thr = cfg.warning.caution_time_to_limit
    for thr in p.get('thresholds', ()):
        if abs(thr - base_thr) < 1e-12 and 'ekf' in block['estimators']:
            m = block['estimators']['ekf']
        else:
            m = obs.observer_block(res.frames, res.t, g, q, p_obs, config=_with_threshold(cfg, thr),
                                   estimators=('ekf',), truth_speed=u)['estimators']['ekf']
        row[f'roc_ekf_lead_s_{thr:g}s'] = m['lead_time_s']
        row[f'roc_ekf_false_alarm_{thr:g}s'] = bool(m['false_alarm'])
        row[f'roc_ekf_margin_s_{thr:g}s'] = _margin(m, nr['no_return_t'], t_from)
    sl = slice(None, None, TRACE_STEP)
    traces = {'t': res.t[sl].astype(np.float32), 'hitch_angle': np.asarray(g)[sl].astype(np.float32),
              'hitch_rate': np.asarray(q)[sl].astype(np.float32)}
    return TaskOutput(rows=[row], traces=traces,
                      extra={'sim_s': float(res.t[-1]), 'wall_s': time.perf_counter() - t0, 'sim_wall_s': t_sim})


def _run_sensitivity(task: Task) -> TaskOutput:
    from jackknife_ros.evaluation.scoring import scale_trailer_payload

    t0 = time.perf_counter()
    sc, nominal, truth, res = _simulate(task, 1.0)
    cfg0 = replace(obs.default_config(sc.brakes), friction=sc.road.mu)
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
        row.update(_flatten(block, None, 0.0))
        rows.append(row)
    return TaskOutput(rows=rows, extra={'sim_s': float(res.t[-1]), 'wall_s': time.perf_counter() - t0,
                                        'kind': 'sensitivity'})


# --------------------------------------------------------------------------------------------------
# Study
# --------------------------------------------------------------------------------------------------
def summarise(rows: Sequence[Mapping[str, Any]], sens_rows: Sequence[Mapping[str, Any]],
              cfg: DetectionStudyConfig = DetectionStudyConfig()) -> dict[str, Any]:
    """Per set (``held_out``, ``fixed``, ``training``) the statistics of :func:`detection_stats.set_summary`,
    the threshold sweep on training and held-out runs, the threshold chosen on training and the
    sensitivity tables."""
    ok = st.ok_rows(rows)
    ests = st.estimators_in(ok)
    by = {name: [r for r in rows if r.get('split') == split]
          for name, split in (('held_out', 'test'), ('fixed', 'fixed'), ('training', 'train'))}
    out: dict[str, Any] = {'runs': len(rows), 'completed': len(ok), 'estimators': ests,
                           'failed': [r['run_id'] for r in rows if r.get('error')]}
    for name, rs in by.items():
        out[name] = st.set_summary(rs, ests, cfg.margin_target)
    train_pts = st.roc_points(by['training'], cfg.margin_target)
    chosen, why = st.select_threshold(train_pts, cfg.false_alarm_target, cfg.false_alarm_upper_target)
    out['roc'] = {'training': train_pts, 'held_out': st.roc_points(by['held_out'], cfg.margin_target)}
    out['selected_threshold'] = {'threshold_s': chosen, 'reason': why,
                                 'held_out': None if chosen is None else
                                 st.at_threshold(by['held_out'], chosen, cfg.margin_target)}
    out['sensitivity'] = {'payload': st.sensitivity_table(sens_rows, 'payload'),
                          'mu': st.sensitivity_table(sens_rows, 'mu')}
    return out


def held_out_record(summary: Mapping[str, Any], est: str = 'ekf') -> dict[str, Any]:
    """The held-out summary ``detection_run.json`` carries: false-alarm rate with its bounds, the
    actionable margin and the early alarms on jackknife runs, for ``est`` and (``estimators``) every
    estimator."""
    ho = summary['held_out']

    def one(e: str) -> dict[str, Any]:
        x = ho['estimators'][e]
        fa, mg, ld = x['false_alarm'], x['margin'], x['lead_time_jackknife']
        return {'stable_runs': fa['stable_runs'], 'false_alarms': fa['false_alarms'],
                'false_alarm_rate': fa['rate'], 'false_alarm_rate_ci95_low': fa['ci95_low'],
                'false_alarm_rate_ci95_high': fa['ci95_high'], 'margin_runs': mg['runs'],
                'margin_median_s': mg['median_s'], 'margin_share_at_least_target': mg['share_at_least_target'],
                'jackknife_runs': ld['runs'], 'early_alarms_jackknife': ld['early']}
    rec: dict[str, Any] = {'ci_method': st.CI_METHOD, 'runs': ho['completed'], 'estimator': est}
    if est in ho['estimators']:
        rec.update(one(est))
    rec['estimators'] = {e: one(e) for e in ho['estimators']}
    return rec


def run_study(out: Path, jobs: int = 1, seed: int = 0, cfg: DetectionStudyConfig = DetectionStudyConfig(),
              only: str | None = None, executor: str = 'pool', address: str | None = None, progress: bool = True,
              figures: bool = True, max_duration: float | None = None, sensitivity: bool = True) -> dict[str, Any]:
    """Run the detection study and write its outputs to ``out``; returns a JSON-able summary."""
    from jackknife_ros.studies import detection_report as rep

    check_seed(seed)
    obs.default_config()           # fail early, in the parent, on a bad observer.yaml
    tasks = make_tasks(seed, cfg, only, max_duration, sensitivity)
    out = Path(out)
    run = run_study_tasks(run_detection_task, tasks, out, 'detection', jobs=jobs, executor=executor,
                          progress=progress, address=address)
    main_rows, main_traces, sens_rows = [], [], []
    for t, o in zip(tasks, run.outputs):
        if t.param.get('kind') == 'sensitivity':
            sens_rows += o.rows
        else:
            main_rows += o.rows
            main_traces.append(o.traces)
    write_csv(out / 'detection.csv', main_rows, CSV_FIRST)
    write_csv(out / 'detection_sensitivity.csv', sens_rows, ('run_id', 'scenario', 'assumption', 'assumed'))
    summary = summarise(main_rows, sens_rows, cfg)
    write_csv(out / 'detection_roc.csv', [{'split': k, **p} for k in ('training', 'held_out')
                                          for p in summary['roc'][k]])
    fig_paths = rep.draw_figures(main_rows, main_traces, summary, out) if figures and summary['estimators'] else []
    (out / 'detection.md').write_text(rep.render_markdown(main_rows, summary, seed, cfg, fig_paths, only),
                                      encoding='utf-8')
    info = {'study': 'detection', 'runs': len(main_rows), 'sensitivity_rows': len(sens_rows), 'seed': seed,
            'train_runs': cfg.train_runs, 'test_runs': cfg.test_runs, 'only': only, 'jobs': jobs, 'executor': executor,
            'failed': summary['failed'] + [r['run_id'] for r in sens_rows if r.get('error')],
            'wall_s': run.wall_s(), 'run_wall_s': run.run_wall_s, 'simulated_s': run.simulated_s,
            'real_time_factor': run.real_time_factor,
            'held_out': held_out_record(summary), 'selected_threshold': summary['selected_threshold'],
            'files': ['detection.csv', 'detection_sensitivity.csv', 'detection_roc.csv', 'detection.md',
                      'detection_run.json'] + fig_paths,
            'out': str(out)}
    (out / 'detection_run.json').write_text(json.dumps(info, indent=1, sort_keys=True) + '\n', encoding='utf-8')
    info['summary'] = {k: v for k, v in summary.items() if k != 'sensitivity'}
    info['headline'] = rep.headline(summary, cfg)
    return info

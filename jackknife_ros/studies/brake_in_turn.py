"""The brake-in-turn matrix of Dunn 2003 Ch. 4 (spec ``models.md`` §9), as one reproducible study.

48 runs: 2 loads × 2 surfaces × {ABS both on, both off, tractor off / trailer on} × {air-drum,
ECBS-disc tractor} × {full, half treadle}, the ``bit-*`` scenarios of
``config/scenarios/brake_in_turn.yaml``. Phase I (ABS on / off) brakes 1.0 s after the initial
steering input, Phase II (tractor ABS off) when the rig reaches 95 % of its unbraked peak lateral
acceleration.

Outputs in ``out``: ``results.csv`` (one row per run), ``results.md`` (findings generated from the
numbers, one table per phase laid out load × μ × treadle against brakes × ABS, cells = peak tractor
yaw rate and outcome, then every run), ``figures/runs/<run>.png`` (hitch phase plane and time traces
per run), ``figures/grid-<load>-<mu>-<treadle>.png`` (phase-plane grids like the source's Figs.
4.7/4.8) and ``results_run.json`` (wall time and real-time factor; kept out of the tables so that the
same seed gives byte-identical tables).

Sign conventions (``sim_nodes/plant/dynamics.py``): the hitch angle γ is trailer heading minus
tractor heading (ψ₂ = ψ₁ + γ), so the trailer yaw rate is r₂ = r₁ + dγ/dt. Side slip of a unit is
atan(lateral / forward velocity of its CG in its own frame).
"""
from __future__ import annotations

import json
import math
import time
from collections import defaultdict
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from jackknife_ros.studies.executors import run_study_tasks
from jackknife_ros.studies.tables import md_table, num, write_csv
from jackknife_ros.studies.tasks import StudyError, Task, TaskOutput, build_scenario, check_seed, scenario_names, \
    scenario_tasks

PREFIX = 'bit-'
SEVERITY = {'stable': 0, 'near_jackknife': 1, 'jackknife': 2}
LOAD_LABEL = {'empty': 'empty', 'half': 'half GVW'}
MU_LABEL = {'mu030': 'μ 0.30', 'mu055': 'μ 0.55'}
ABS_LABEL = {'abson': 'ABS on', 'absoff': 'ABS off', 'tractoroff': 'tractor ABS off'}
BRAKES_LABEL = {'drum': 'air-drum', 'disc': 'ECBS-disc'}
TREADLE_LABEL = {'full': 'full treadle', 'half': 'half treadle'}
OUTCOME_LABEL = {'stable': 'stable', 'near_jackknife': 'near-JK', 'jackknife': '**JACKKNIFE**'}
#: Trace decimation for figures: every 2nd 100 Hz sample (50 Hz).
TRACE_STEP = 2

CSV_FIRST = ('run_id', 'scenario', 'phase', 'load', 'mu_case', 'abs', 'brakes', 'treadle', 'seed', 'mu',
             'entry_speed_kph', 'first_steer_time_s', 'brake_time_s', 'max_yaw_rate_deg_s',
             'max_trailer_yaw_rate_deg_s', 'max_abs_hitch_deg', 'max_abs_hitch_rate_deg_s',
             'max_abs_tractor_sideslip_deg', 'max_abs_trailer_sideslip_deg', 'outcome', 'instability',
             'lane_excursion', 'max_lane_offset_m', 'stopping_distance_m', 'end_reason', 'duration_s',
             'final_speed_kph', 'lifted_wheel_time_s', 'error')


def matrix_names() -> list[str]:
    """The matrix scenario names in file order (load, μ, ABS, brakes, treadle)."""
    return [n for n in scenario_names() if n.startswith(PREFIX)]


def make_tasks(seed: int = 0, only: str | None = None, max_duration: float | None = None) -> list[Task]:
    """One task per selected matrix scenario; ``max_duration`` shortens runs (smoke tests only)."""
    names = matrix_names()
    if not names:
        raise StudyError(f'no {PREFIX}* scenarios in config/scenarios (brake_in_turn.yaml missing?)')
    return scenario_tasks(names, seed, only, max_duration)


def axes_of(tags: Sequence[str]) -> dict[str, str]:
    """Matrix axis labels from a scenario's ``axis=label`` tags."""
    return dict(t.split('=', 1) for t in tags if '=' in t)


def unit_kinematics(series: Mapping[str, np.ndarray], h: float, d: float) -> dict[str, np.ndarray]:
    """Trailer yaw rate (rad/s) and both units' CG side-slip angles (rad) from the plant series.

    The kingpin moves with (u, v − h·r₁) in the tractor frame; in the trailer frame (rotated by γ)
    the trailer CG, d behind the kingpin, moves with u₂ = u cosγ + (v − h r₁) sinγ and
    v₂ = −u sinγ + (v − h r₁) cosγ − d r₂.
    """
    u = np.asarray(series['speed'])
    v = np.asarray(series['lateral_velocity'])
    r1 = np.asarray(series['yaw_rate'])
    q = np.asarray(series['hitch_rate'])
    g = np.asarray(series['hitch_angle'])
    r2 = r1 + q
    vk = v - h * r1
    u2 = u * np.cos(g) + vk * np.sin(g)
    v2 = -u * np.sin(g) + vk * np.cos(g) - d * r2
    with np.errstate(invalid='ignore', divide='ignore'):
        beta1 = np.arctan2(v, np.maximum(np.abs(u), 0.5))
        beta2 = np.arctan2(v2, np.maximum(np.abs(u2), 0.5))
    return {'trailer_yaw_rate': r2, 'tractor_sideslip': beta1, 'trailer_sideslip': beta2}


def _nanmax_abs(x: np.ndarray) -> float | None:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.max(np.abs(x))) if x.size else None


def run_matrix_task(task: Task) -> TaskOutput:
    """Simulate one matrix run; the row holds the summary plus peak trailer yaw rate, hitch rate and
    side slips; the traces (50 Hz, float32) feed the figures."""
    from sim_nodes.simulation import simulate

    sc = build_scenario(task.scenario, task.overrides)
    t0 = time.perf_counter()
    res = simulate(sc, seed=task.seed, record_frames=False)
    wall = time.perf_counter() - t0
    s = res.series
    kin = unit_kinematics(s, res.vehicle.h, res.vehicle.d)
    ax = axes_of(sc.tags)
    summ = res.summary
    deg = 180.0 / math.pi
    row: dict[str, Any] = {
        'run_id': task.run_id, 'scenario': sc.name,
        'phase': 'II' if (sc.braking is not None and sc.braking.trigger == 'peak_lateral_accel') else 'I',
        'load': ax.get('load'), 'mu_case': ax.get('mu'), 'abs': ax.get('abs'), 'brakes': ax.get('brakes'),
        'treadle': ax.get('treadle'), 'seed': task.seed, 'mu': sc.road.mu,
        'entry_speed_kph': summ['entry_speed_kph'],
        'first_steer_time_s': summ['first_steer_time_s'], 'brake_time_s': summ['brake_time_s'],
        'max_yaw_rate_deg_s': summ['max_yaw_rate_deg_s'],
        'max_trailer_yaw_rate_deg_s': _scale(_nanmax_abs(kin['trailer_yaw_rate']), deg),
        'max_abs_hitch_deg': summ['max_abs_hitch_deg'],
        'max_abs_hitch_rate_deg_s': _scale(_nanmax_abs(s['hitch_rate']), deg),
        'max_abs_tractor_sideslip_deg': _scale(_nanmax_abs(kin['tractor_sideslip']), deg),
        'max_abs_trailer_sideslip_deg': _scale(_nanmax_abs(kin['trailer_sideslip']), deg),
        'outcome': summ['outcome'], 'instability': summ['instability'],
        'lane_excursion': summ['lane_excursion'], 'max_lane_offset_m': summ['max_lane_offset_m'],
        'stopping_distance_m': summ['stopping_distance_m'], 'end_reason': summ['end_reason'],
        'duration_s': summ['duration_s'], 'final_speed_kph': summ['final_speed_kph'],
        'lifted_wheel_time_s': summ['lifted_wheel_time_s'],
    }
    for k, v in task.overrides:
        row[f'override.{k}'] = v
    sl = slice(None, None, TRACE_STEP)
    traces = {'t': res.t[sl].astype(np.float32)}
    for k in ('hitch_angle', 'hitch_rate', 'yaw_rate', 'speed', 'treadle', 'lateral_accel'):
        traces[k] = np.asarray(s[k])[sl].astype(np.float32)
    for k, v in kin.items():
        traces[k] = v[sl].astype(np.float32)
    return TaskOutput(rows=[row], traces=traces, extra={'wall_s': wall, 'sim_s': float(res.t[-1])})


def _scale(v: float | None, k: float) -> float | None:
    return None if v is None else v * k


# --------------------------------------------------------------------------------------------------
# Findings (text generated from the rows)
# --------------------------------------------------------------------------------------------------
def _ok(rows: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    return [r for r in rows if not r.get('error') and r.get('outcome') in SEVERITY]


def _mean(xs: Sequence[float | None]) -> float | None:
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return sum(xs) / len(xs) if xs else None


def _outcome_counts(rows: Sequence[Mapping[str, Any]]) -> str:
    n = len(rows)
    jk = sum(r['outcome'] == 'jackknife' for r in rows)
    nj = sum(r['outcome'] == 'near_jackknife' for r in rows)
    return f'{jk}/{n} jackknife, {nj}/{n} near-jackknife'


def findings(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The three questions of the issue, answered from the numbers. Returns ``{'text': [bullets],
    'ecbs': {...}, 'abs': {...}, 'load_mu': {...}}`` (the dicts hold the numbers behind the text)."""
    ok = _ok(rows)
    out: dict[str, Any] = {'text': []}
    text: list[str] = out['text']
    if not ok:
        text.append('No successful runs: no findings.')
        return out

    # --- ECBS-disc against air-drum on matched runs ---------------------------------------------
    by_key: dict[tuple, dict[str, Mapping[str, Any]]] = defaultdict(dict)
    for r in ok:
        by_key[(r['load'], r['mu_case'], r['abs'], r['treadle'])][r['brakes']] = r
    pairs = [(k, v['drum'], v['disc']) for k, v in by_key.items() if 'drum' in v and 'disc' in v]
    if pairs:
        better = sum(SEVERITY[c['outcome']] < SEVERITY[a['outcome']] for _, a, c in pairs)
        worse = sum(SEVERITY[c['outcome']] > SEVERITY[a['outcome']] for _, a, c in pairs)
        dyaw = [c['max_yaw_rate_deg_s'] - a['max_yaw_rate_deg_s'] for _, a, c in pairs]
        dgam = [c['max_abs_hitch_deg'] - a['max_abs_hitch_deg'] for _, a, c in pairs]
        jk_drum = sum(a['outcome'] == 'jackknife' for _, a, _ in pairs)
        jk_disc = sum(c['outcome'] == 'jackknife' for _, _, c in pairs)
        big = max(pairs, key=lambda p: abs(p[2]['max_abs_hitch_deg'] - p[1]['max_abs_hitch_deg']))
        out['ecbs'] = {'pairs': len(pairs), 'outcome_better': better, 'outcome_worse': worse,
                       'jackknife_drum': jk_drum, 'jackknife_disc': jk_disc,
                       'mean_delta_yaw_rate_deg_s': _mean(dyaw), 'mean_delta_hitch_deg': _mean(dgam),
                       'min_delta_hitch_deg': min(dgam), 'max_delta_hitch_deg': max(dgam)}
        changes = 'changes' if (better or worse) else 'does not change'
        k = big[0]
        text.append(
            f'**ECBS-disc vs air-drum tractor** ({len(pairs)} matched pairs): the disc tractor {changes} the '
            f'outcome class — better in {better}, worse in {worse}, unchanged in {len(pairs) - better - worse} '
            f'(jackknifes: {jk_drum} with drums, {jk_disc} with discs). Peak tractor yaw rate changes by '
            f'{num(_mean(dyaw), 1)} deg/s on average (range {num(min(dyaw), 1)} to {num(max(dyaw), 1)}), peak '
            f'articulation by {num(_mean(dgam), 1)}° (range {num(min(dgam), 1)} to {num(max(dgam), 1)}); the '
            f'largest articulation change is {LOAD_LABEL.get(k[0], k[0])}, {MU_LABEL.get(k[1], k[1])}, '
            f'{ABS_LABEL.get(k[2], k[2])}, {TREADLE_LABEL.get(k[3], k[3])} '
            f'({num(big[1]["max_abs_hitch_deg"], 1)}° → {num(big[2]["max_abs_hitch_deg"], 1)}°).')
    else:
        text.append('**ECBS-disc vs air-drum**: no matched drum/disc pair in this selection.')

    # --- ABS failure modes -----------------------------------------------------------------------
    per_abs: dict[str, list] = defaultdict(list)
    for r in ok:
        per_abs[r['abs']].append(r)
    stats = {}
    for a, rs in per_abs.items():
        n = len(rs)
        stats[a] = {'runs': n, 'jackknife': sum(r['outcome'] == 'jackknife' for r in rs),
                    'near_jackknife': sum(r['outcome'] == 'near_jackknife' for r in rs),
                    'mean_severity': sum(SEVERITY[r['outcome']] for r in rs) / n,
                    'mean_max_yaw_rate_deg_s': _mean([r['max_yaw_rate_deg_s'] for r in rs]),
                    'mean_max_abs_hitch_deg': _mean([r['max_abs_hitch_deg'] for r in rs])}
    out['abs'] = stats
    parts = [f'{ABS_LABEL.get(a, a)}: {_outcome_counts(per_abs[a])}, mean peak articulation '
             f'{num(s["mean_max_abs_hitch_deg"], 1)}°, mean peak yaw rate {num(s["mean_max_yaw_rate_deg_s"], 1)} deg/s'
             for a, s in sorted(stats.items(), key=lambda kv: list(ABS_LABEL).index(kv[0]) if kv[0] in ABS_LABEL else 9)]
    failures = {a: s for a, s in stats.items() if a != 'abson'}
    if failures:
        worst = max(failures, key=lambda a: (failures[a]['mean_severity'], failures[a]['jackknife'] / failures[a]['runs'],
                                             failures[a]['mean_max_abs_hitch_deg'] or 0.0))
        out['abs']['most_dangerous'] = worst
        base = stats.get('abson')
        cmp = ''
        if base is not None:
            cmp = (f' (ABS on: mean outcome severity {base["mean_severity"]:.2f} against '
                   f'{failures[worst]["mean_severity"]:.2f})')
        timing = (' Note that the tractor-off runs brake later (Phase II, near peak lateral acceleration), '
                  'so phase and ABS state are confounded as in the source.' if 'tractoroff' in stats else '')
        text.append(f'**Most dangerous ABS failure mode: {ABS_LABEL.get(worst, worst)}**{cmp}. '
                    + '; '.join(parts) + '.' + timing)
    else:
        text.append('**ABS failure modes**: only ABS-on runs in this selection. ' + '; '.join(parts) + '.')

    # --- worst load / μ --------------------------------------------------------------------------
    per_lm: dict[tuple, list] = defaultdict(list)
    for r in ok:
        per_lm[(r['load'], r['mu_case'])].append(r)
    lm = {}
    for k, rs in per_lm.items():
        lm[k] = {'runs': len(rs), 'mean_severity': sum(SEVERITY[r['outcome']] for r in rs) / len(rs),
                 'jackknife': sum(r['outcome'] == 'jackknife' for r in rs),
                 'mean_max_abs_hitch_deg': _mean([r['max_abs_hitch_deg'] for r in rs]),
                 'mean_max_yaw_rate_deg_s': _mean([r['max_yaw_rate_deg_s'] for r in rs])}
    worst_lm = max(lm, key=lambda k: (lm[k]['mean_severity'], lm[k]['mean_max_abs_hitch_deg'] or 0.0))
    out['load_mu'] = {f'{k[0]}-{k[1]}': v for k, v in lm.items()}
    out['load_mu']['worst'] = f'{worst_lm[0]}-{worst_lm[1]}'
    ranking = sorted(lm, key=lambda k: (-lm[k]['mean_severity'], -(lm[k]['mean_max_abs_hitch_deg'] or 0.0)))
    text.append(
        f'**Worst load/μ: {LOAD_LABEL.get(worst_lm[0], worst_lm[0])}, {MU_LABEL.get(worst_lm[1], worst_lm[1])}** — '
        + '; '.join(f'{LOAD_LABEL.get(k[0], k[0])} {MU_LABEL.get(k[1], k[1])}: {_outcome_counts(per_lm[k])}, mean peak '
                    f'articulation {num(lm[k]["mean_max_abs_hitch_deg"], 1)}°' for k in ranking) + '.')
    errs = [r for r in rows if r.get('error')]
    if errs:
        text.append(f'**{len(errs)} run(s) failed** and are left out of the findings: '
                    + ', '.join(r['run_id'] for r in errs) + '.')
    return out


# --------------------------------------------------------------------------------------------------
# Markdown
# --------------------------------------------------------------------------------------------------
def _cell(r: Mapping[str, Any] | None) -> str:
    if r is None:
        return '—'
    if r.get('error'):
        return 'error'
    return f'{num(r["max_yaw_rate_deg_s"], 1)} · {OUTCOME_LABEL.get(r["outcome"], r["outcome"])}'


def phase_tables(rows: Sequence[Mapping[str, Any]]) -> dict[str, str]:
    """One Markdown table per phase: rows load × μ × treadle, columns brakes × ABS state; a cell is
    the peak tractor yaw rate (deg/s) and the outcome."""
    index = {(r.get('load'), r.get('mu_case'), r.get('treadle'), r.get('brakes'), r.get('abs')): r for r in rows}
    tables = {}
    for phase, abs_states in (('I', ('abson', 'absoff')), ('II', ('tractoroff',))):
        if not any(r.get('abs') in abs_states for r in rows):
            continue
        cols = [(b, a) for b in BRAKES_LABEL for a in abs_states]
        header = ['load', 'μ', 'treadle'] + [f'{BRAKES_LABEL[b]}, {ABS_LABEL[a]}' for b, a in cols]
        body = []
        for load in LOAD_LABEL:
            for mu in MU_LABEL:
                for tr in TREADLE_LABEL:
                    cells = [index.get((load, mu, tr, b, a)) for b, a in cols]
                    if all(c is None for c in cells):
                        continue
                    body.append([LOAD_LABEL[load], MU_LABEL[mu].split()[1], tr] + [_cell(c) for c in cells])
        tables[phase] = md_table(header, body, 'lll' + 'r' * len(cols))
    return tables


def all_runs_table(rows: Sequence[Mapping[str, Any]]) -> str:
    header = ['run', 'entry km/h', 'brake t (s)', 'max r₁ (deg/s)', 'max r₂ (deg/s)', 'max |γ| (deg)',
              'max |dγ/dt| (deg/s)', 'max |β₁| (deg)', 'outcome', 'instability', 'lane exc.', 'stop dist (m)']
    body = []
    for r in rows:
        if r.get('error'):
            body.append([r['run_id']] + ['—'] * 7 + ['error', r['error'][:60], '—', '—'])
            continue
        body.append([r['run_id'], num(r['entry_speed_kph'], 1), num(r['brake_time_s'], 2),
                     num(r['max_yaw_rate_deg_s'], 1), num(r['max_trailer_yaw_rate_deg_s'], 1),
                     num(r['max_abs_hitch_deg'], 1), num(r['max_abs_hitch_rate_deg_s'], 1),
                     num(r['max_abs_tractor_sideslip_deg'], 1), r['outcome'], r['instability'],
                     'yes' if r['lane_excursion'] else 'no', num(r['stopping_distance_m'], 1)])
    return md_table(header, body, 'l' + 'r' * 7 + 'llcr')


def _limits() -> tuple[float, float]:
    from sim_nodes.simulation import JACKKNIFE_DEG, NEAR_JACKKNIFE_DEG
    return NEAR_JACKKNIFE_DEG, JACKKNIFE_DEG


def render_markdown(rows: Sequence[Mapping[str, Any]], seed: int, figures: Sequence[str] = (),
                    selection: str | None = None) -> str:
    """``results.md``: deterministic for given rows (no timing, no dates)."""
    f = findings(rows)
    tabs = phase_tables(rows)
    n_ok = len(_ok(rows))
    lines = ['# Brake-in-turn matrix (Dunn 2003 Ch. 4)', '',
             f'Generated by `jackknife study brake-in-turn --seed {seed}'
             + (f' --only {selection!r}' if selection else '') + '` from the in-process simulator: '
             f'{len(rows)} runs ({n_ok} completed), 152.4 m curve, entry speeds of spec §9 Table 4.2. '
             'Cells: peak tractor yaw rate (deg/s) · outcome as the simulator labels it '
             f'(near-JK: articulation beyond the lane\'s kinematic hitch angle > {_limits()[0]:g}°, JACKKNIFE: '
             f'> {_limits()[1]:g}°, hitch contact or yaw-out; `sim_nodes.simulation.summarise`).', '',
             '## Findings', '']
    lines += [f'- {t}' for t in f['text']]
    if 'I' in tabs:
        lines += ['', '## Phase I — brakes 1.0 s after the initial steering input', '', tabs['I']]
    if 'II' in tabs:
        lines += ['', '## Phase II — brakes at 95 % of the unbraked peak lateral acceleration '
                  '(tractor ABS off, trailer ABS on)', '', tabs['II']]
    lines += ['', '## All runs', '',
              'r₁ tractor and r₂ trailer yaw rate (r₂ = r₁ + dγ/dt), γ hitch angle, β₁ tractor side slip.', '',
              all_runs_table(rows)]
    if figures:
        lines += ['', '## Figures', ''] + [f'- [{Path(p).name}]({p})' for p in figures]
    return '\n'.join(lines) + '\n'


# --------------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------------
def _draw_run(args: tuple) -> str:
    from jackknife_ros.studies.figures import run_figure
    traces, title, path, tb = args
    return str(run_figure(traces, title, Path(path), tb))


def _draw_grid(args: tuple) -> str:
    from jackknife_ros.studies.figures import phase_grid
    runs, title, path = args
    return str(phase_grid(runs, title, Path(path)))


def draw_figures(rows: Sequence[Mapping[str, Any]], traces: Sequence[Mapping[str, Any] | None], out: Path,
                 jobs: int = 1, per_run: bool = True) -> list[str]:
    """Per-run figures and the phase-plane grids; returns paths relative to ``out``, sorted."""
    fig_dir = out / 'figures'
    jobs_run = []
    if per_run:
        for r, tr in zip(rows, traces):
            if tr is None or r.get('error'):
                continue
            title = (f'{r["run_id"]}: {LOAD_LABEL.get(r["load"])}, {MU_LABEL.get(r["mu_case"])}, '
                     f'{BRAKES_LABEL.get(r["brakes"])}, {ABS_LABEL.get(r["abs"])}, {TREADLE_LABEL.get(r["treadle"])} '
                     f'— peak r₁ {num(r["max_yaw_rate_deg_s"], 1)} deg/s, |γ| {num(r["max_abs_hitch_deg"], 1)}°, '
                     f'{r["outcome"]}')
            jobs_run.append((tr, title, str(fig_dir / 'runs' / f'{r["run_id"]}.png'), r['brake_time_s']))
    groups: dict[tuple, list] = defaultdict(list)
    for r, tr in zip(rows, traces):
        if tr is None or r.get('error'):
            continue
        label = f'{BRAKES_LABEL.get(r["brakes"])}\n{ABS_LABEL.get(r["abs"])}\n{r["outcome"]}'
        groups[(r['load'], r['mu_case'], r['treadle'])].append((label, tr, r['brake_time_s']))
    jobs_grid = []
    for (load, mu, tr), runs in sorted(groups.items()):
        title = (f'Brake in turn, {LOAD_LABEL.get(load)}, {MU_LABEL.get(mu)}, {TREADLE_LABEL.get(tr)}: hitch phase '
                 'plane, side slip and yaw rates of both units (cf. Dunn 2003 Figs. 4.7/4.8)')
        jobs_grid.append((runs, title, str(fig_dir / f'grid-{load}-{mu}-{tr}.png')))
    paths: list[str] = []
    if jobs > 1 and len(jobs_run) + len(jobs_grid) > 1:
        import concurrent.futures as cf

        from jackknife_ros.studies.executors import mp_context
        with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=mp_context()) as pool:
            paths += list(pool.map(_draw_grid, jobs_grid))
            paths += list(pool.map(_draw_run, jobs_run, chunksize=4))
    else:
        paths += [_draw_grid(j) for j in jobs_grid]
        paths += [_draw_run(j) for j in jobs_run]
    return sorted(str(Path(p).relative_to(out)) for p in paths)


# --------------------------------------------------------------------------------------------------
# Study
# --------------------------------------------------------------------------------------------------
def run_study(out: Path, jobs: int = 1, seed: int = 0, only: str | None = None, executor: str = 'pool',
              address: str | None = None, progress: bool = True, figures: bool = True,
              per_run_figures: bool = True, max_duration: float | None = None) -> dict[str, Any]:
    """Run the matrix and write every output to ``out``; returns a JSON-able summary (wall time,
    real-time factor = simulated seconds / wall seconds, outcome counts, findings, file list)."""
    check_seed(seed)
    out = Path(out)
    tasks = make_tasks(seed, only, max_duration)
    run = run_study_tasks(run_matrix_task, tasks, out, 'brake-in-turn', jobs=jobs, executor=executor,
                          progress=progress, address=address)
    rows = run.rows
    write_csv(out / 'results.csv', rows, CSV_FIRST)
    fig_paths: list[str] = []
    if figures:
        fig_paths = draw_figures(rows, run.traces, out, jobs=jobs if executor == 'pool' else 1,
                                 per_run=per_run_figures)
    grid_figs = [p for p in fig_paths if '/grid-' in p or p.startswith('figures/grid-')]
    md = render_markdown(rows, seed, grid_figs + (['figures/runs/'] if per_run_figures and figures else []), only)
    (out / 'results.md').write_text(md, encoding='utf-8')
    wall, t_sim, sim_s = run.wall_s(), run.run_wall_s, run.simulated_s
    task_wall = sum(o.extra.get('wall_s', 0.0) for o in run.outputs)
    ok = _ok(rows)
    info = {
        'study': 'brake-in-turn', 'runs': len(rows), 'completed': len(ok),
        'failed': [r['run_id'] for r in rows if r.get('error')],
        'seed': seed, 'only': only, 'jobs': jobs, 'executor': executor,
        'wall_s': wall, 'simulation_wall_s': t_sim, 'figures_wall_s': wall - t_sim,
        'simulated_s': sim_s,
        'real_time_factor': run.real_time_factor,
        'per_worker_real_time_factor': sim_s / task_wall if task_wall > 0 else None,
        'outcomes': {k: sum(r['outcome'] == k for r in ok) for k in SEVERITY},
        'findings': findings(rows)['text'],
        'files': ['results.csv', 'results.md', 'results_run.json'] + fig_paths,
        'out': str(out),
    }
    (out / 'results_run.json').write_text(json.dumps({k: v for k, v in info.items() if k != 'findings'}, indent=1,
                                                  sort_keys=True) + '\n', encoding='utf-8')
    return info

"""docs/detection.md and the detection study's figures, generated from its rows and summary
(:func:`jackknife_ros.studies.detection.summarise`)."""
from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any, Mapping, Sequence

from jackknife_ros.studies import detection_stats as st
from jackknife_ros.studies.detection_config import END_WINDOW_S, DetectionStudyConfig, describe
from jackknife_ros.studies.tables import md_table, num

EST_LABEL = {'ekf': 'EKF', 'kinematic': 'kinematic baseline', 'linear_kf': 'linear-KF baseline'}

DEFINITIONS = [
    '**Box**: |γ| ≤ 8°, |dγ/dt| ≤ 8°/s, while the warning is armed. **Positive run**: the plant ends it '
    '`near_jackknife` or `jackknife`. **Stable run**: the plant ends it `stable` — it may leave the box and '
    'recover; every run lasts long enough after its manoeuvre for the rig to settle or lose control.',
    '**False alarm**: an alarm episode (CAUTION or WARNING, from raise to release) during which the true state '
    'stays inside the box. A stable run with one counts once; the rate is over the stable runs, with a '
    f'{st.CI_METHOD}. An alarm while a recovering run is outside the box is what the box asks for and not '
    'false; such runs are counted apart ("alarmed") as what a driver would be shown on a run that recovers '
    'by itself.',
    '**Lead time**: true box exit − start of the alarm episode active at (or, if none, first after) the exit; '
    '> 0 is early.',
    '**Point of no return**: the latest time at which the driver\'s brake release (demand to zero, the air '
    'brakes exhausting as modelled) still ends the run stable, bisected to 10 ms '
    '(`jackknife no-return`). **Actionable margin**: point of no return − the first alarm still on at or after '
    'the brake application (an alarm raised before it counts from the application). **Window**: point of no '
    'return − brake application, the margin an alarm at the brake application would give.',
    '**Inflection to limit** (the source\'s measure, on the truth): true box exit − start of the last stretch '
    'before it during which the articulation beyond the lane\'s slip-free one moves away from zero ever faster '
    '(hitch acceleration ≥ 2°/s² outward): the phase trajectory\'s change of inflection.',
]


def _frac(a: int, b: int) -> str:
    return f'{a}/{b}' if b else '—'


def _pct(x: float | None) -> str:
    return num(None if x is None else 100 * x, 1, ' %')


def _ci(f: Mapping[str, Any]) -> str:
    if f['ci95_low'] is None:
        return '—'
    return f'{100 * f["ci95_low"]:.1f}–{100 * f["ci95_high"]:.1f} %'


def headline(s: Mapping[str, Any], cfg: DetectionStudyConfig) -> list[str]:
    """Bullet sentences generated from the held-out summary."""
    ho = s['held_out']
    if not s['estimators'] or not ho['completed']:
        return ['No completed held-out runs: no results.']
    lines = [f'Held-out set: {ho["completed"]} runs ({ho["jackknife_runs"]} jackknife, {ho["near_jackknife_runs"]} '
             f'near-jackknife, {ho["stable_outcome_runs"]} stable of which {ho["stable_outcome_runs"] - ho["in_box_runs"]} '
             f'leave the box and recover).']
    w = ho['window']
    if w['windows']:
        lines.append(f'Brake application → point of no return: median {num(w["window_median_s"], 2, " s")} '
                     f'({num(w["window_min_s"], 2)}–{num(w["window_max_s"], 2)} s) on {w["windows"]} positive runs; '
                     f'the truth\'s inflection → box exit: median {num(w["inflection_to_limit_median_s"], 2, " s")} '
                     f'({w["inflection_runs"]} runs).')
    for est in s['estimators']:
        e = ho['estimators'][est]
        m, fa, lj = e['margin'], e['false_alarm'], e['lead_time_jackknife']
        lines.append(
            f'{EST_LABEL.get(est, est)}: actionable margin ≥ {cfg.margin_target:g} s on '
            f'{_frac(m["at_least_target"], m["runs"])} positive runs (median {num(m["median_s"], 2, " s")}, '
            f'{m["missed"]} never alarmed); early alarm on {_frac(lj["early"], lj["runs"])} jackknife runs (median '
            f'box-exit lead {num(lj["median_s"], 2, " s")}); false alarms on {_frac(fa["false_alarms"], fa["stable_runs"])} '
            f'stable runs ({_pct(fa["rate"])}, 95 % CI {_ci(fa)}).')
    sel = s['selected_threshold']
    if sel['threshold_s'] is not None and sel['held_out']:
        h = sel['held_out']
        lines.append(f'CAUTION threshold chosen on the training runs: {sel["threshold_s"]:g} s ({sel["reason"]}); '
                     f'held out, it detects {_frac(h["detected"], h["positives"])} positive runs before the box exit '
                     f'with false alarms on {_frac(h["false_alarms"], h["stable_runs"])} stable runs.')
    return lines


def _margin_table(sm: Mapping[str, Any], ests: Sequence[str], target: float) -> str:
    body = []
    for est in ests:
        m = sm['estimators'][est]['margin']
        lj = sm['estimators'][est]['lead_time_jackknife']
        body.append([EST_LABEL.get(est, est), str(m['runs']), str(m['missed']),
                     _frac(m['at_least_target'], m['runs']), num(m['median_s'], 2), num(m['p10_s'], 2),
                     num(m['min_s'], 2), _frac(lj['early'], lj['runs']), num(lj['median_s'], 2)])
    return md_table(['estimator', 'positive runs with a point of no return', 'never alarmed',
                     f'margin ≥ {target:g} s', 'median margin (s)', 'p10 (s)', 'min (s)', 'early / jackknife runs',
                     'median box-exit lead (s)'], body)


def _false_alarm_table(sm: Mapping[str, Any], ests: Sequence[str]) -> str:
    body = []
    for est in ests:
        f = sm['estimators'][est]['false_alarm']
        e = sm['estimators'][est]['hitch_error']
        body.append([EST_LABEL.get(est, est), _frac(f['false_alarms'], f['stable_runs']), _pct(f['rate']), _ci(f),
                     _frac(f['in_box_false_alarms'], f['in_box_runs']),
                     _frac(f['recovering_false_alarms'], f['recovering_runs']),
                     _frac(f['recovering_alarmed'], f['recovering_runs']),
                     num(e['median_rms_small_deg'], 2), num(e['p95_rms_small_deg'], 2),
                     '–'.join(num(x, 2) for x in e['p95_rms_small_ci95_deg']) if e.get('p95_rms_small_ci95_deg')
                     else '—'])
    return md_table(['estimator', 'false alarms / stable runs', 'rate', '95 % CI (Wilson)', 'in the box',
                     'leave the box and recover', 'recovering runs alarmed (borne out)',
                     'median RMS γ error, |γ| < 10° (deg)', 'p95 (deg)', 'p95: 95 % CI (order statistics)'], body)


def _group_table(rows: Sequence[Mapping[str, Any]], ests: Sequence[str]) -> str:
    groups = defaultdict(list)
    for r in st.ok_rows(rows):
        key = r.get('group') if r.get('group') != 'mc' else f'mc {r.get("split")} {r.get("base_kind")}'
        groups[key].append(r)
    body = []
    for g in sorted(groups, key=lambda k: (k.startswith('mc'), k)):
        rs = groups[g]
        jk = [r for r in rs if r.get('outcome') == 'jackknife']
        cells = [g, str(len(rs)), str(sum(st.positive(r) for r in rs)), str(sum(r.get('outcome') == 'stable' for r in rs)),
                 str(sum(r.get('outcome') == 'stable' and not r.get('stable') for r in rs)),
                 str(sum(r.get('outcome') == 'stable' and bool(r.get('outside_box_at_end')) for r in rs))]
        for est in ests:
            fa = st.false_alarm_stats(rs, est)
            cells += [_frac(fa['false_alarms'], fa['stable_runs'])]
        # Early alarms per group: the lane-change jackknifes (a driver's growing swing, first box exit
        # at a swing peak) and the braked ones are different problems and must not hide each other.
        cells += [_frac(st.lead_stats(jk, est)['early'], len(jk)) for est in ests]
        body.append(cells)
    short = [EST_LABEL.get(e, e).split()[0] for e in ests]
    return md_table(['group', 'runs', 'positive', 'stable', 'stable, left the box',
                     f'stable, out of the box in the last {END_WINDOW_S:g} s'] +
                    [f'{e} false alarms' for e in short] + [f'{e} early / jackknife runs' for e in short], body)


def _fixed_table(rows: Sequence[Mapping[str, Any]], ests: Sequence[str]) -> str:
    body = []
    for r in rows:
        if r.get('split') != 'fixed':
            continue
        if r.get('error'):
            body.append([r['run_id'], 'error: ' + str(r['error'])[:50]] + ['—'] * (5 + 4 * len(ests)))
            continue
        win = (r['no_return_t'] - r['brake_t']) if r.get('no_return_t') is not None and r.get('brake_t') is not None \
            else None
        cells = [r['run_id'], r['outcome'], num(r['max_abs_hitch_deg'], 1), num(r['true_box_exit_t'], 2),
                 num(r.get('brake_t'), 2), num(r.get('no_return_t'), 2), num(win, 2)]
        for est in ests:
            cells += [num(r.get(f'{est}_caution_t'), 2), num(r.get(f'{est}_lead_s'), 2), num(r.get(f'{est}_margin_s'), 2),
                      'yes' if r.get(f'{est}_false_alarm') else '']
        body.append(cells)
    header = ['run', 'outcome', 'max |γ| (deg)', 'box exit (s)', 'brakes (s)', 'no return (s)', 'window (s)']
    for est in ests:
        lab = EST_LABEL.get(est, est).split()[0]
        header += [f'{lab} 1st alarm (s)', f'{lab} lead (s)', f'{lab} margin (s)', f'{lab} false alarm']
    return md_table(header, body)


def _sweep_table(s: Mapping[str, Any]) -> str:
    held = {p['threshold_s']: p for p in s['roc']['held_out']}
    chosen = s['selected_threshold']['threshold_s']
    body = []
    for p in s['roc']['training']:
        h = held.get(p['threshold_s'])
        mark = ' (chosen)' if chosen is not None and abs(p['threshold_s'] - chosen) < 1e-12 else ''
        body.append([f'{p["threshold_s"]:g}{mark}', _frac(p['detected'], p['positives']),
                     _frac(p['false_alarms'], p['stable_runs']), _pct(p['false_alarm_ci95_high']),
                     _frac(h['detected'], h['positives']) if h else '—',
                     _frac(h['false_alarms'], h['stable_runs']) if h else '—',
                     num(h['median_margin_s'], 2) if h else '—'])
    return md_table(['threshold (s)', 'training: early / positive', 'training: false alarms / stable',
                     'training: upper 95 % bound', 'held out: early / positive', 'held out: false alarms / stable',
                     'held out: median margin (s)'], body)


def _sensitivity(summary: Mapping[str, Any], ests: Sequence[str]) -> list[str]:
    lines: list[str] = []
    for kind, title, unit in (('payload', 'Wrong payload (observer trailer mass × assumed, truth nominal)', '×'),
                              ('mu', 'Wrong μ (observer friction assumed, per true nominal μ)', '')):
        tab = summary['sensitivity'][kind]
        if not tab:
            continue
        lines += ['', f'## {title}', '']
        ests_s = [e for e in ests if any(f'{e}_mean_rms_deg' in t for t in tab)]
        header = (['true μ'] if kind == 'mu' else []) + ['assumed', 'runs']
        for est in ests_s:
            lab = EST_LABEL.get(est, est).split()[0]
            header += [f'{lab} mean RMS (deg)', f'{lab} early', f'{lab} mean lead (s)', f'{lab} false alarms']
        body = []
        for t in tab:
            cells = ([f"{t['true_mu']:g}"] if kind == 'mu' else []) + [f'{t["assumed"]:g}{unit}', str(t['runs'])]
            for est in ests_s:
                cells += [num(t.get(f'{est}_mean_rms_deg'), 2), _frac(t.get(f'{est}_early', 0), t.get(f'{est}_positives', 0)),
                          num(t.get(f'{est}_mean_lead_s'), 2), _frac(t.get(f'{est}_false_alarms', 0), t.get(f'{est}_stable', 0))]
            body.append(cells)
        lines.append(md_table(header, body))
    return lines


def render_markdown(rows: Sequence[Mapping[str, Any]], summary: Mapping[str, Any], seed: int,
                    cfg: DetectionStudyConfig, figures: Sequence[str] = (), selection: str | None = None) -> str:
    ests = list(summary['estimators'])
    cmd = (f'jackknife study detection --seed {seed} --train-runs {cfg.train_runs} --test-runs {cfg.test_runs}'
           + (f' --only {selection!r}' if selection else ''))
    lines = ['# Jackknife detection study', '', f'Generated by `{cmd}`. Fixed runs: the observer is informed of the '
             'vehicle and nominal μ; Monte-Carlo runs: it assumes the base scenario\'s nominal vehicle and μ while '
             'payload, μ, speed, driver and sensor errors vary.', '', '## Definitions and split', '']
    lines += [f'- {t}' for t in DEFINITIONS + describe(cfg, seed)]
    lines += ['', '## Summary (held-out runs)', ''] + [f'- {t}' for t in headline(summary, cfg)]
    if ests:
        for key, title in (('held_out', 'held-out runs'), ('fixed', 'fixed runs')):
            sm = summary[key]
            if not sm['completed']:
                continue
            lines += ['', f'## Actionable margin and lead time, {title}', '', _margin_table(sm, ests, cfg.margin_target)]
            lines += ['', f'## False alarms and hitch-angle error, {title}', '', _false_alarm_table(sm, ests)]
        lines += ['', '## By group', '', _group_table(rows, ests)]
        if summary['roc']['training']:
            lines += ['', '## CAUTION threshold (EKF `caution_time_to_limit`): chosen on training, checked held out', '',
                      _sweep_table(summary), '', f'Chosen: {num(summary["selected_threshold"]["threshold_s"], 2, " s")} — '
                      f'{summary["selected_threshold"]["reason"]}. The shipped configuration (`config/observer.yaml`) is '
                      'what every other table reports.']
        lines += ['', '## Fixed runs', '', _fixed_table(rows, ests)]
    lines += _sensitivity(summary, ests)
    tr = summary['training']
    lines += ['', f'Training runs (used only for the choice above): {tr["completed"]} completed, '
              f'{tr["jackknife_runs"] + tr["near_jackknife_runs"]} positive, {tr["stable_outcome_runs"]} stable.']
    if summary['failed']:
        lines += ['', f'**{len(summary["failed"])} run(s) failed**: ' + ', '.join(summary['failed'])]
    if figures:
        lines += ['', '## Figures', ''] + [f'- [{Path(p).name}]({p})' for p in figures]
    return '\n'.join(lines) + '\n'


def draw_figures(rows: Sequence[Mapping[str, Any]], traces: Sequence[Mapping[str, Any] | None],
                 summary: Mapping[str, Any], out: Path, max_planes: int = 6) -> list[str]:
    from jackknife_ros.studies import figures as F

    fig = out / 'figures'
    ok = st.ok_rows(rows)
    ests = list(summary['estimators'])
    held = [r for r in ok if r.get('split') == 'test']
    paths = []
    jk = [r for r in held if r.get('outcome') == 'jackknife']
    paths.append(F.lead_time_histogram({EST_LABEL.get(e, e): [r.get(f'{e}_lead_s') for r in jk] for e in ests},
                                       fig / 'lead-time-histogram.png',
                                       f'CAUTION lead time on {len(jk)} held-out jackknife runs'))
    pos = [r for r in held if st.positive(r) and r.get('no_return_t') is not None]
    paths.append(F.lead_time_histogram({EST_LABEL.get(e, e): [r.get(f'{e}_margin_s') for r in pos] for e in ests},
                                       fig / 'margin-histogram.png',
                                       f'Actionable margin on {len(pos)} held-out positive runs',
                                       xlabel='point of no return (brake release) − alarm (s)', mark=0.2))
    if summary['roc']['held_out']:
        paths.append(F.roc_curve(summary['roc']['held_out'], fig / 'roc-threshold.png',
                                 'EKF, held-out runs: detection vs false alarms over the CAUTION threshold'))
    # Annotated phase planes: the fixed positive runs with the largest articulation, then the
    # unbraked manoeuvres (where an alarm would be false unless the box is left).
    fixed = [(r, tr) for r, tr in zip(rows, traces) if tr is not None and r in ok and r.get('split') == 'fixed']
    chosen = sorted([x for x in fixed if st.positive(x[0])], key=lambda x: -x[0]['max_abs_hitch_deg'])
    chosen = chosen[:max(1, max_planes - 2)]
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

"""The mitigation study's ``mitigation.md`` and figures, generated from its rows and summary."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

from jackknife_ros.studies.detection_config import DetectionStudyConfig
from jackknife_ros.studies.detection_stats import POSITIVE_OUTCOMES
from jackknife_ros.studies.mitigation import SAVED_TARGET, STOP_RATIO_TARGET
from jackknife_ros.studies.tables import md_table, num

SET_LABEL = {'matrix': 'brake-in-turn matrix (48 fixed runs)', 'manoeuvres': 'unbraked manoeuvres (fixed)',
             'training': 'Monte-Carlo training runs', 'held_out': 'Monte-Carlo held-out runs'}
OUTCOME = {'stable': 'stable', 'near_jackknife': 'near-JK', 'jackknife': 'JACKKNIFE'}
#: How the controller answers each instability and why (the physics in
#: :mod:`jackknife_ros.mitigation.strategy`); the tuning is ``config/stability.yaml``.
STRATEGY = (
    '**Strategy.** Every axle group whose ABS is not fully operational gets a slip controller of its '
    'own through the brake arbitration: a wheel that locks releases its group, which is re-applied, '
    'once its wheels roll, at a limit below the pressure at which it broke away; the limit rises while '
    "the group's worst wheel slips less than the tire's peak and falls beyond it, so a failed-ABS group "
    'brakes near what the road carries instead of sliding (a sliding tire keeps little lateral force). '
    "While the observer warns, the warned instability's group — drive tandem for a tractor jackknife, "
    'trailer for a trailer swing, steer axle for a plough-out — is released on weaker slip evidence, '
    'and until the hitch state has been back in the safe region for a while it brakes more only while '
    "its wheels slip well below the tire's peak (the friction ellipse: there a tire keeps nearly all of "
    'its lateral force), then it is handed back to the driver. A failed-ABS steer axle is eased only '
    'while the drive tandem truly rolls (worst wheel within 4 % slip): front lateral force with a '
    'sliding rear spins the tractor, and a locked front cannot. With the trailer ABS working, a '
    'tractor instability is also answered by an XBR that brakes the trailer at its ABS limit: a braked '
    'trailer pulls back on the kingpin and stretches the rig, and it gives back stopping distance. '
    'A trailer without an ABS ECU reports no DM1 fault; EBC1 then carries its status as not available '
    '(SPN 1836), which counts as not operational. A group whose ABS works is never acted on (the 2S/2M '
    'trailer ABS included, although its unsensed axle may slide), so a run with both ABS working is '
    'left alone.')


def _pct(r: Mapping[str, Any]) -> str:
    if not r['n']:
        return '–'
    ci = r['ci95']
    return f'{r["k"]}/{r["n"]} ({r["rate"]:.0%}; 95 % CI {ci[0]:.0%}–{ci[1]:.0%})' if ci else f'{r["k"]}/{r["n"]}'


def summary_table(summary: Mapping[str, Any]) -> str:
    body = []
    for key, s in summary.items():
        body.append([SET_LABEL[key], s['runs'], f'{s["jackknife_off"]} / {s["near_off"]}',
                     f'{s["jackknife_on"]} / {s["near_on"]}', _pct(s['saved']), _pct(s['interventions_on_stable']),
                     _pct(s['interventions_on_stable_failed_abs']),
                     len(s['made_worse']), num(s['stop_ratio_median'], 2), num(s['stop_ratio_max'], 2),
                     _pct(s['stop_ratio_within_target']), num(s['hitch_excess_change_unstable_deg'], 1),
                     '{} → {}'.format(*s['lane_excursions_unstable'])])
    return md_table(['set', 'runs', 'JK / near off', 'JK / near on', 'saved', 'intervened on stable runs, both ABS on',
                     'intervened on stable runs, an ABS failed',
                     'stable made unstable', 'stop ratio median', 'stop ratio max',
                     f'stop ratio ≤ {STOP_RATIO_TARGET:g}', 'Δ peak articulation (unstable runs, °)',
                     'lane excursions (unstable runs)'], body)


def run_table(rows: Sequence[Mapping[str, Any]]) -> str:
    body = []
    for r in rows:
        body.append([r['run_id'], OUTCOME.get(r['outcome_off'], r['outcome_off']),
                     OUTCOME.get(r['outcome_on'], r['outcome_on']), num(r['max_hitch_excess_off_deg'], 1),
                     num(r['max_hitch_excess_on_deg'], 1), num(r['stop_off_m'], 1), num(r['stop_on_m'], 1),
                     num(r['stop_abs_on_m'], 1), num(r['stop_ratio'], 2), num(r['first_intervention_s'], 2),
                     r['releases'] or '–', r['end_on']])
    return md_table(['run', 'off', 'on', 'peak excess off (°)', 'on (°)', 'stop off (m)', 'stop on (m)',
                     'stop both ABS on (m)', 'ratio', 'first intervention (s)', 'releases per group', 'end (on)'],
                    body)


def render_markdown(rows: Sequence[Mapping[str, Any]], summary: Mapping[str, Any], seed: int,
                    cfg: DetectionStudyConfig, figures: Sequence[str], only: str | None) -> str:
    sel = f' --only "{only}"' if only else ''
    lines = ['# Mitigation study: the stability controller acting through the brakes', '',
             f'Generated by `jackknife study mitigation --seed {seed} --train-runs {cfg.train_runs} --test-runs '
             f'{cfg.test_runs}{sel}`. Every run is simulated without and with the stability controller '
             '(observer → `StabilityController` → XBR/axle-group frames → brake arbitration, in process; '
             '`jackknife_ros/mitigation`), and, when it does not end stable without it, with both ABS working '
             '(the reference of the stopping-distance target). Outcomes as in the brake-in-turn study: '
             'jackknife, near-jackknife (articulation beyond the lane\'s own by more than 15°), stable.', '',
             '**Split.** The Monte-Carlo runs are drawn as the detection study draws them (brake-in-turn bases '
             'only; payload, μ, speed, driver and sensor errors vary; the observer and the controller assume '
             'the nominal vehicle and μ). The controller\'s tuning (`config/stability.yaml`) was chosen on the '
             'matrix and the training runs; no setting was chosen on the held-out runs. One held-out run of an '
             'earlier version was looked at: it showed a strategy branch (answering a trailer swing on a working '
             '2S/2M trailer ABS) acting on two stable runs with both ABS working, and that branch was removed, '
             'so the held-out figures are not blind to that one choice. The held-out table of that earlier '
             'version (which runs were not saved) was also seen before `steer_ease_drive_slip` was chosen; the '
             'value was chosen on the training runs and the matrix alone (`config/stability.yaml` lists them).', '',
             f'**Targets (issue #11).** ≥ {SAVED_TARGET:.0%} of the jackknife / near-jackknife runs saved; no '
             'intervention on runs that are stable without it with both ABS working (a stable run with a failed '
             'ABS has locked wheels the controller is meant to release; those interventions are counted '
             f'apart, with their stopping-distance change); a saved run stops within {STOP_RATIO_TARGET:g} × '
             'the same manoeuvre with both ABS working.', '', STRATEGY, '', '## Summary', '',
             summary_table(summary), '']
    for key, s in summary.items():
        if s['made_worse'] or s['left_road_on'] or s['failed']:
            lines.append(f'- {SET_LABEL[key]}: made unstable by the controller: {", ".join(s["made_worse"]) or "none"}; '
                         f'left the road only with it: {", ".join(s["left_road_on"]) or "none"}; '
                         f'failed runs: {", ".join(s["failed"]) or "none"}.')
        if s['stop_change_stable_intervened'] is not None:
            lines.append(f'- {SET_LABEL[key]}: stable runs with an intervention stop '
                         f'{s["stop_change_stable_intervened"]:+.1%} longer on average.')
    lines += ['', '## Runs that do not end stable without mitigation (fixed and held-out)', '',
              run_table([r for r in rows if r['split'] in ('fixed', 'test') and r['outcome_off'] in POSITIVE_OUTCOMES]),
              '', '## Interventions on runs stable without mitigation', '']
    false_ones = [r for r in rows if r['outcome_off'] == 'stable' and r['intervened']]
    lines += [run_table(false_ones) if false_ones else 'None.', '']
    if figures:
        lines += ['## Figures', '']
        lines += [f'![{Path(f).stem}]({f})' for f in figures]
        lines.append('')
    lines += ['Every row: `mitigation.csv`. Machine and wall time: `mitigation_run.json`.', '']
    return '\n'.join(lines)


def draw_figures(rows: Sequence[Mapping[str, Any]], traces: Sequence[Mapping[str, Any] | None],
                 out: Path) -> list[str]:
    """Phase planes without and with mitigation of the matrix runs that are not stable without it."""
    from jackknife_ros.studies.figures import _figure, _save, phase_plane

    pick = [(r, tr) for r, tr in zip(rows, traces) if tr and r['split'] == 'fixed' and r['group'] == 'matrix'
            and r['outcome_off'] in POSITIVE_OUTCOMES]
    if not pick:
        return []
    cols = 4
    n = (len(pick) + cols - 1) // cols
    fig = _figure(3.2 * cols, 2.8 * n + 0.6)
    axes = fig.subplots(n, cols, squeeze=False)
    for i, (r, tr) in enumerate(pick):
        ax = axes[i // cols][i % cols]
        for suffix, color, label in (('off', 'C3', 'without'), ('on', 'C0', 'with mitigation')):
            phase_plane(ax, {k[:-len(suffix) - 1]: v for k, v in tr.items() if k.endswith('_' + suffix)},
                        color=color, label=label)
        ax.set_title(r['run_id'].removeprefix('bit-'), fontsize=7)
        ax.tick_params(labelsize=6)
        ax.set_xlabel('γ (deg)', fontsize=7)
        ax.set_ylabel('dγ/dt (deg/s)', fontsize=7)
        if i == 0:
            ax.legend(fontsize=6, loc='best')
    for j in range(len(pick), n * cols):
        axes[j // cols][j % cols].axis('off')
    fig.suptitle('Hitch phase planes without (red) and with (blue) mitigation', fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.98))
    path = out / 'figures' / 'mitigation-phase-planes.png'
    _save(fig, path)
    return [str(path.relative_to(out))]

"""Write the README's headline results from the studies' output files, so that no number there is
typed by hand.

    python docs/gen_readme_results.py          # rewrite README.md in place
    python docs/gen_readme_results.py --check  # exit 1 if README.md is not up to date

Each block sits between ``<!-- results:NAME -->`` and ``<!-- /results:NAME -->``; everything
outside the markers is left alone. The sources are what ``make study`` writes: ``docs/brakes.json``
(``jackknife brake-report``), ``docs/results.csv`` (``jackknife study brake-in-turn``),
``docs/detection_run.json`` (``jackknife study detection``) and ``docs/mitigation_run.json``
(``jackknife study mitigation``). ``test/test_readme_results.py`` runs
the check.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
import textwrap
from pathlib import Path
from typing import Any, Callable

DOCS = Path(__file__).resolve().parent
README = DOCS.parent / 'README.md'

#: FMVSS 121 S5.3.1 stopping-distance limits of a truck tractor from 60 mph, m.
_FMVSS = {'empty': 71.6, 'half_gvw': 76.2, 'gvw': 76.2}


def _read_json(name: str) -> Any:
    return json.loads((DOCS / name).read_text(encoding='utf-8'))


def _read_csv(name: str) -> list[dict[str, str]]:
    with (DOCS / name).open(encoding='utf-8', newline='') as f:
        return list(csv.DictReader(f))


def _pct(x: float) -> str:
    return f'{100.0 * x:.1f} %'


def brakes_block() -> str:
    """The straight-stop matrix: FMVSS stops, ABS against locked wheels, locks, slip, reference."""
    cells = _read_json('brakes.json')['cells']
    key = {(c['vehicle'], c['brakes'], c['mu'], c['speed_mph'], c['abs_mode']): c for c in cells}
    ratios, dry = [], []
    for (veh, brk, mu, mph, mode), c in key.items():
        if mode != 'on':
            continue
        off = key.get((veh, brk, mu, mph, 'off'))
        if off is not None:
            ratios.append((c['stopping_distance_m'] / off['stopping_distance_m'], veh, brk, mu))
        if mph == 60:
            dry.append((c['stopping_distance_m'], veh, brk))
    worst = max(ratios)
    low_mu = [r for r in ratios if r[3] < 0.9]
    on = [c for c in cells if c['abs_mode'] == 'on']
    lock = max(c['longest_controlled_lock_s'] for c in on)
    slips = [v for c in on for v in c['axle_mean_slip'].values() if v is not None and math.isfinite(v)]
    excess = max(v for c in on for v in c['reference_excess'].values() if v is not None and math.isfinite(v))
    within = all(d <= _FMVSS[v] for d, v, _ in dry)
    lines = [
        f'* Straight stops ([`docs/brakes.md`](docs/brakes.md), {len(cells)} stops: every load and brake '
        'system on dry, wet and snow, ABS on and off). ABS-on dry stops from 60 mph: '
        + ', '.join(f'{v} {b} {d:.1f} m' for d, v, b in sorted(dry, key=lambda r: (r[1], r[2])))
        + (' — all within' if within else ' — not all within') + ' FMVSS 121 (empty 71.6 m, loaded 76.2 m).',
        f'  ABS against locked wheels: at most {_pct(worst[0] - 1.0)} longer ({worst[1]}, {worst[2]}, μ '
        f'{worst[3]:g}); on μ 0.4 and 0.2 {min(r[0] for r in low_mu):.2f}–{max(r[0] for r in low_mu):.2f} of '
        'the locked-wheel distance.',
        f'  Longest lock of a controlled wheel {1000.0 * lock:.0f} ms; mean slip of a cycling axle '
        f'{_pct(min(slips))}–{_pct(max(slips))} (tire peak 16 %); ECU reference speed at most '
        f'{_pct(excess)} above the true speed after the first 0.2 s.',
    ]
    return ' '.join(x.strip() for x in lines)


def brake_in_turn_block() -> str:
    """Outcome counts of the 48-run matrix per ABS state."""
    rows = _read_csv('results.csv')
    names = {'abson': 'both ABS working', 'absoff': 'both ABS off', 'tractoroff': 'tractor ABS failed (Phase II)'}
    parts = []
    for abs_state, label in names.items():
        sel = [r for r in rows if r['abs'] == abs_state]
        jk = sum(r['outcome'] == 'jackknife' for r in sel)
        near = sum(r['outcome'] == 'near_jackknife' for r in sel)
        peak = [float(r['max_abs_hitch_deg']) for r in sel]
        parts.append(f'{label}: {jk} of {len(sel)} jackknife, {near} near-jackknife (peak articulation '
                     f'{min(peak):.1f}–{max(peak):.1f}°)')
    pairs = {}
    for r in rows:
        pairs.setdefault((r['load'], r['mu_case'], r['abs'], r['treadle']), {})[r['brakes']] = r['outcome']
    rank = {'stable': 0, 'near_jackknife': 1, 'jackknife': 2}
    matched = [p for p in pairs.values() if {'drum', 'disc'} <= set(p)]
    better = sum(rank[p['disc']] < rank[p['drum']] for p in matched)
    worse = sum(rank[p['disc']] > rank[p['drum']] for p in matched)
    return (f'* Brake-in-turn matrix ([`docs/results.md`](docs/results.md), {len(rows)} runs): '
            + '; '.join(parts) + f'. The ECBS-disc tractor improves the outcome class in {better} of '
            f'{len(matched)} matched pairs (worse in {worse}).')


def detection_block() -> str:
    """The detection study's held-out summary: false alarms with their interval, actionable margin."""
    info = _read_json('detection_run.json')
    ho = info['held_out']
    est = ho['estimators']

    def fa(e: str) -> str:
        x = est[e]
        return (f'{x["false_alarms"]} of {x["stable_runs"]} stable runs ({_pct(x["false_alarm_rate"])}; '
                f'{ho["ci_method"]}: {_pct(x["false_alarm_rate_ci95_low"])}–'
                f'{_pct(x["false_alarm_rate_ci95_high"])})')
    ekf = est[ho['estimator']]
    margin = ('no positive run with a point of no return' if not ekf['margin_runs'] else
              f'actionable margin (point of no return − first alarm) median {ekf["margin_median_s"]:.2f} s, '
              f'≥ 0.2 s on {_pct(ekf["margin_share_at_least_target"])} of {ekf["margin_runs"]} runs')
    margin += (f'; an alarm before the true box exit on {ekf["early_alarms_jackknife"]} of '
               f'{ekf["jackknife_runs"]} jackknife runs')
    others = [e for e in est if e != ho['estimator']]
    text = (f'* Detection study ([`docs/detection.md`](docs/detection.md); thresholds chosen on '
            f'{info["train_runs"]} training runs, reported on {ho["runs"]} held-out runs): EKF false alarms on '
            f'{fa(ho["estimator"])}; {margin}.')
    if others:
        text += ' Baselines: ' + '; '.join(f'{e} false alarms on {fa(e)}' for e in others) + '.'
    return text


def mitigation_block() -> str:
    """The mitigation study: saved share, false interventions and stop ratio, matrix and held-out."""
    info = _read_json('mitigation_run.json')
    summ = info['summary']

    def part(key: str, label: str) -> str:
        s = summ[key]
        saved, false = s['saved'], s['interventions_on_stable']
        within = s['stop_ratio_within_target']
        text = (f'{label}: {saved["k"]} of {saved["n"]} jackknife / near-jackknife runs end stable, '
                f'{false["k"]} of {false["n"]} stable runs with both ABS working see an intervention, '
                f'{len(s["made_worse"])} stable run{"" if len(s["made_worse"]) == 1 else "s"} made unstable')
        if s['stop_ratio_median'] is not None:
            text += (f'; a saved run stops {s["stop_ratio_median"]:.2f}× (median, at most '
                     f'{s["stop_ratio_max"]:.2f}×) the same manoeuvre with both ABS working, within 1.15× on '
                     f'{within["k"]} of {within["n"]}')
        return text
    parts = [part(k, lbl) for k, lbl in (('matrix', 'matrix'), ('held_out', f'{info["test_runs"]} held-out '
                                                                   'Monte-Carlo runs')) if k in summ]
    return (f'* Mitigation study ([`docs/mitigation.md`](docs/mitigation.md); the stability controller tuned '
            f'on the matrix and {info["train_runs"]} training runs): ' + '; '.join(parts) + '.')


BLOCKS: dict[str, Callable[[], str]] = {'brakes': brakes_block, 'brake-in-turn': brake_in_turn_block,
                                        'detection': detection_block, 'mitigation': mitigation_block}


def render(text: str) -> str:
    """``text`` with every results block regenerated (a block whose source file is missing, or was
    written by an older study without the fields used, is left as it is)."""
    for name, make in BLOCKS.items():
        pat = re.compile(rf'(<!-- results:{re.escape(name)} -->\n)(.*?)(<!-- /results:{re.escape(name)} -->)',
                         re.S)
        if not pat.search(text):
            continue
        try:
            body = textwrap.fill(make(), width=100, subsequent_indent='  ', break_long_words=False,
                                 break_on_hyphens=False) + '\n'
        except (FileNotFoundError, KeyError):
            continue        # that study has not written this output yet: the block stays
        text = pat.sub(lambda m: m.group(1) + body + m.group(3), text)
    return text


# The same --check/rewrite main as the other docs generator, deliberately: each script runs
# alone by path (and through runpy in the tests), so they share no module.
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--check', action='store_true', help='exit 1 if README.md is not up to date')
    a = ap.parse_args(argv)
    text = README.read_text(encoding='utf-8')
    new = render(text)
    if a.check:
        if new != text:
            print('README.md results are stale: run python docs/gen_readme_results.py', file=sys.stderr)
            return 1
        return 0
    README.write_text(new, encoding='utf-8')
    return 0


if __name__ == '__main__':
    sys.exit(main())

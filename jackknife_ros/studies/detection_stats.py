"""Aggregation of the detection study's rows: lead time, actionable margin, false alarms with their
confidence interval, the threshold sweep and the threshold choice, the sensitivity tables.

Row vocabulary (one row per run, :mod:`jackknife_ros.studies.detection`): ``split`` (``fixed``,
``train``, ``test``), ``outcome`` (the plant's), ``stable`` (the truth never left the box),
``true_box_exit_t``, ``no_return_t`` (brake release, bisected), ``brake_t`` and per estimator
``{est}_lead_s``, ``{est}_margin_s``, ``{est}_false_alarm``, ``{est}_alarmed``; per sweep threshold
``roc_ekf_lead_s_{thr}s``, ``roc_ekf_false_alarm_{thr}s``, ``roc_ekf_margin_s_{thr}s``.
"""
from __future__ import annotations

import math
from collections import defaultdict
from typing import Any, Mapping, Sequence

import numpy as np

#: Standard normal quantile of a two-sided 95 % interval.
Z95 = 1.959963984540054
CI_METHOD = 'Wilson score interval, 95 %'
POSITIVE_OUTCOMES = ('near_jackknife', 'jackknife')


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float] | None:
    """Wilson score interval of a binomial proportion k/n (None for n = 0). Unlike the normal
    approximation it stays inside [0, 1] and is not degenerate at k = 0, where a false-alarm rate
    lives."""
    if n <= 0:
        return None
    if not 0 <= k <= n:
        raise ValueError(f'need 0 ≤ k ≤ n, got k={k}, n={n}')
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # The bounds are exactly 0 at k = 0 and 1 at k = n; say so rather than leave rounding residue.
    return (0.0 if k == 0 else max(0.0, centre - half)), (1.0 if k == n else min(1.0, centre + half))


def percentile_interval(xs: Sequence[float], p: float, conf: float = 0.95) -> tuple[float, float] | None:
    """Distribution-free ``conf`` interval of the ``p``-th percentile (0–100) from order statistics:
    the number of samples below the true percentile is binomial (n, p/100), so the order statistics
    at that binomial's (1 − conf)/2 and (1 + conf)/2 quantiles bracket it with about ``conf``
    coverage (Hahn & Meeker). None when too few samples give a two-sided interval."""
    from scipy.stats import binom

    v = sorted(fin(xs))
    n = len(v)
    if n == 0:
        return None
    a = (1.0 - conf) / 2.0
    lo = int(binom.ppf(a, n, p / 100.0))
    hi = int(binom.ppf(1.0 - a, n, p / 100.0)) + 1
    if lo < 1 or hi > n:
        return None
    return v[lo - 1], v[hi - 1]


def ok_rows(rows: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    return [r for r in rows if not r.get('error') and 'stable' in r]


def fin(xs: Sequence[Any]) -> list[float]:
    return [float(x) for x in xs if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)]


def pct(xs: Sequence[float], p: float) -> float | None:
    return float(np.percentile(xs, p)) if xs else None


def mean(xs: Sequence[float]) -> float | None:
    return float(np.mean(xs)) if xs else None


def est_order(names: Any) -> list[str]:
    order = {'ekf': 0, 'kinematic': 1, 'linear_kf': 2}
    return sorted(names, key=lambda n: (order.get(n, 9), n))


def estimators_in(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    names = {k[:-len('_rms_deg')] for r in rows for k in r if k.endswith('_rms_deg') and not k.startswith('roc_')}
    return est_order(names)


def positive(r: Mapping[str, Any]) -> bool:
    """A run that ends near-jackknife or jackknife."""
    return r.get('outcome') in POSITIVE_OUTCOMES


def lead_stats(rows: Sequence[Mapping[str, Any]], est: str) -> dict[str, Any]:
    """Box-exit lead time of ``est`` over ``rows`` (normally the jackknife runs)."""
    vals = fin([r.get(f'{est}_lead_s') for r in rows])
    return {'runs': len(rows), 'alarmed': len(vals), 'early': sum(v > 0 for v in vals),
            'missed': len(rows) - len(vals),
            'median_s': pct(vals, 50), 'p10_s': pct(vals, 10), 'p90_s': pct(vals, 90),
            'min_s': min(vals) if vals else None, 'mean_s': mean(vals)}


def margin_stats(rows: Sequence[Mapping[str, Any]], est: str, target: float) -> dict[str, Any]:
    """Actionable margin (point of no return − alarm) of ``est`` over the positive runs of ``rows``
    that have a point of no return; runs without an alarm count as missed (no margin)."""
    pos = [r for r in rows if positive(r)]
    have = [r for r in pos if r.get('no_return_t') is not None]
    vals = fin([r.get(f'{est}_margin_s') for r in have])
    n = len(have)
    enough = sum(v >= target - 1e-9 for v in vals)
    return {'positive_runs': len(pos), 'runs': n, 'no_point_of_no_return': len(pos) - n,
            'alarmed': len(vals), 'missed': n - len(vals), 'at_least_target': enough,
            'share_at_least_target': enough / n if n else None, 'target_s': target,
            'positive_margin': sum(v > 0 for v in vals),
            'median_s': pct(vals, 50), 'p10_s': pct(vals, 10), 'p90_s': pct(vals, 90),
            'min_s': min(vals) if vals else None}


def window_stats(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per positive run: brake application → point of no return, and the truth's inflection →
    box exit (the source's measure)."""
    pos = [r for r in rows if positive(r)]
    win = fin([r['no_return_t'] - r['brake_t'] for r in pos
               if r.get('no_return_t') is not None and r.get('brake_t') is not None])
    infl = fin([r.get('inflection_to_limit_s') for r in pos])
    return {'windows': len(win), 'window_median_s': pct(win, 50), 'window_min_s': min(win) if win else None,
            'window_max_s': max(win) if win else None, 'inflection_runs': len(infl),
            'inflection_to_limit_median_s': pct(infl, 50), 'inflection_to_limit_p10_s': pct(infl, 10)}


def false_alarm_stats(rows: Sequence[Mapping[str, Any]], est: str) -> dict[str, Any]:
    """False alarms of ``est`` on the runs whose plant outcome is ``stable``: a run counts once if it
    has any alarm episode during which the truth stayed inside the box. Split into runs that stay in
    the box and runs that leave it and recover (where an alarm during the excursion is borne out:
    ``alarmed`` counts every alarm there)."""
    neg = [r for r in rows if r.get('outcome') == 'stable']
    fa = sum(bool(r.get(f'{est}_false_alarm')) for r in neg)
    inbox = [r for r in neg if r.get('stable')]
    rec = [r for r in neg if not r.get('stable')]
    ci = wilson_interval(fa, len(neg))
    return {'stable_runs': len(neg), 'false_alarms': fa, 'rate': fa / len(neg) if neg else None,
            'ci95_low': ci[0] if ci else None, 'ci95_high': ci[1] if ci else None,
            'in_box_runs': len(inbox), 'in_box_false_alarms': sum(bool(r.get(f'{est}_false_alarm')) for r in inbox),
            'recovering_runs': len(rec), 'recovering_false_alarms': sum(bool(r.get(f'{est}_false_alarm')) for r in rec),
            'recovering_alarmed': sum(bool(r.get(f'{est}_alarmed')) for r in rec)}


def error_stats(rows: Sequence[Mapping[str, Any]], est: str) -> dict[str, Any]:
    rms = fin([r.get(f'{est}_rms_deg') for r in rows])
    small = fin([r.get(f'{est}_rms_small_deg') for r in rows])
    ci = percentile_interval(small, 95)
    return {'runs': len(rms), 'median_rms_deg': pct(rms, 50), 'p95_rms_deg': pct(rms, 95),
            'median_rms_small_deg': pct(small, 50), 'p95_rms_small_deg': pct(small, 95),
            'p95_rms_small_ci95_deg': list(ci) if ci else None}


def sweep_thresholds(rows: Sequence[Mapping[str, Any]]) -> list[float]:
    keys = {k for r in rows for k in r if k.startswith('roc_ekf_lead_s_')}
    return sorted(float(k[len('roc_ekf_lead_s_'):-1]) for k in keys)


def roc_points(rows: Sequence[Mapping[str, Any]], margin_target: float = 0.2) -> list[dict[str, Any]]:
    """Per swept EKF threshold over ``rows``: early detections on the positive runs (counted alarm
    before the box exit), false alarms on the stable-outcome runs (with the Wilson bounds) and the
    actionable margin where a point of no return is known."""
    ok = ok_rows(rows)
    pos = [r for r in ok if positive(r) and r.get('true_box_exit_t') is not None]
    neg = [r for r in ok if r.get('outcome') == 'stable']
    pts = []
    for thr in sweep_thresholds(ok):
        tag = f'{thr:g}s'
        leads = fin([r.get(f'roc_ekf_lead_s_{tag}') for r in pos])
        det = sum(v > 0 for v in leads)
        fa = sum(bool(r.get(f'roc_ekf_false_alarm_{tag}')) for r in neg)
        ci = wilson_interval(fa, len(neg))
        margins = fin([r.get(f'roc_ekf_margin_s_{tag}') for r in pos if r.get('no_return_t') is not None])
        n_m = sum(1 for r in pos if r.get('no_return_t') is not None)
        pts.append({'threshold_s': thr, 'positives': len(pos), 'detected': det,
                    'detection_rate': det / len(pos) if pos else None, 'median_lead_s': pct(leads, 50),
                    'stable_runs': len(neg), 'false_alarms': fa, 'false_alarm_rate': fa / len(neg) if neg else None,
                    'false_alarm_ci95_high': ci[1] if ci else None,
                    'margin_runs': n_m, 'median_margin_s': pct(margins, 50),
                    'margin_at_least_target': sum(v >= margin_target - 1e-9 for v in margins)})
    return pts


def select_threshold(points: Sequence[Mapping[str, Any]], fa_target: float, upper_target: float
                     ) -> tuple[float | None, str]:
    """The CAUTION threshold the rule of :class:`DetectionStudyConfig` picks from the training points,
    and why. Ties go to the longer threshold: the earlier alarm, at the same training evidence."""
    usable = [p for p in points if p['false_alarm_rate'] is not None]
    if not usable:
        return None, 'no training runs: nothing to choose on'
    ok = [p for p in usable if p['false_alarm_rate'] <= fa_target + 1e-12
          and (p['false_alarm_ci95_high'] or 0.0) <= upper_target + 1e-12]
    if ok:
        best = max(ok, key=lambda p: (p['detected'], -p['false_alarms'], p['threshold_s']))
        return best['threshold_s'], (f'meets the training false-alarm target (≤ {fa_target:.0%}, upper bound '
                                     f'≤ {upper_target:.0%}) with the most early detections')
    best = min(usable, key=lambda p: (p['false_alarms'], -p['detected'], -p['threshold_s']))
    return best['threshold_s'], (f'no threshold meets the training false-alarm target (≤ {fa_target:.0%}, '
                                 f'upper bound ≤ {upper_target:.0%}): the one with the fewest false alarms')


def at_threshold(rows: Sequence[Mapping[str, Any]], thr: float, margin_target: float) -> dict[str, Any] | None:
    """The held-out sweep point of threshold ``thr``."""
    for p in roc_points(rows, margin_target):
        if abs(p['threshold_s'] - thr) < 1e-12:
            return p
    return None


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
        st = [r for r in rs if r.get('outcome') == 'stable']
        for est in estimators_in(rs):
            ent[f'{est}_mean_rms_deg'] = mean(fin([r.get(f'{est}_rms_deg') for r in rs]))
            ent[f'{est}_early'] = sum(1 for r in pos if (r.get(f'{est}_lead_s') or -1.0) > 0)
            ent[f'{est}_positives'] = len(pos)
            ent[f'{est}_mean_lead_s'] = mean(fin([r.get(f'{est}_lead_s') for r in pos]))
            ent[f'{est}_false_alarms'] = sum(bool(r.get(f'{est}_false_alarm')) for r in st)
            ent[f'{est}_stable'] = len(st)
        out.append(ent)
    return out


def set_summary(rows: Sequence[Mapping[str, Any]], ests: Sequence[str], margin_target: float) -> dict[str, Any]:
    """Counts and per-estimator statistics of one set of runs (held-out, fixed, training)."""
    ok = ok_rows(rows)
    jk = [r for r in ok if r.get('outcome') == 'jackknife']
    out: dict[str, Any] = {
        'runs': len(rows), 'completed': len(ok), 'jackknife_runs': len(jk),
        'near_jackknife_runs': sum(r.get('outcome') == 'near_jackknife' for r in ok),
        'stable_outcome_runs': sum(r.get('outcome') == 'stable' for r in ok),
        'box_exit_runs': sum(r.get('true_box_exit_t') is not None for r in ok),
        'in_box_runs': sum(bool(r.get('stable')) for r in ok),
        'window': window_stats(ok), 'estimators': {},
    }
    for est in ests:
        out['estimators'][est] = {'lead_time_jackknife': lead_stats(jk, est),
                                  'margin': margin_stats(ok, est, margin_target),
                                  'false_alarm': false_alarm_stats(ok, est), 'hitch_error': error_stats(ok, est)}
    return out

"""Study figures (matplotlib, Agg canvas, no pyplot state): hitch phase planes, time traces, the
phase-plane grid of Dunn 2003 Figs. 4.7/4.8, and the detection study's plots.

Traces are dicts of equal-length arrays in SI units (rad, rad/s, m/s, s) as the task functions
return them; the plots show degrees. Every function writes one PNG and returns its path.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

DEG = 180.0 / math.pi
#: The source's "loss-of-control" box on the hitch phase plane, deg and deg/s (spec §8).
BOX_DEG = 8.0


def _figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(w, h), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Fixed metadata so that the same data give the same file.
    fig.savefig(path, format='png', metadata={'Software': None})
    return path


def _box(ax, gamma_lim: float = BOX_DEG, rate_lim: float = BOX_DEG) -> None:
    ax.plot([-gamma_lim, gamma_lim, gamma_lim, -gamma_lim, -gamma_lim],
            [-rate_lim, -rate_lim, rate_lim, rate_lim, -rate_lim], color='0.45', lw=0.8, ls='--')
    ax.axhline(0, color='0.8', lw=0.5)
    ax.axvline(0, color='0.8', lw=0.5)


def _mark_time(ax, tr: Mapping[str, Any], t_mark: float | None, x: str, y: str, style: dict, label: str) -> None:
    if t_mark is None:
        return
    t = np.asarray(tr['t'])
    if not t.size or t_mark < t[0] or t_mark > t[-1]:
        return
    i = int(np.clip(np.searchsorted(t, t_mark), 0, t.size - 1))
    ax.plot([np.asarray(tr[x])[i] * DEG], [np.asarray(tr[y])[i] * DEG], linestyle='none', label=label, **style)


def phase_plane(ax, tr: Mapping[str, Any], brake_time: float | None = None, color: str = 'C0',
                label: str | None = None) -> None:
    """Hitch angle (x, deg) against hitch rate (y, deg/s), the ±8° box, start and brake markers."""
    g = np.asarray(tr['hitch_angle']) * DEG
    q = np.asarray(tr['hitch_rate']) * DEG
    _box(ax)
    ax.plot(g, q, color=color, lw=1.1, label=label)
    if g.size:
        ax.plot(g[:1], q[:1], 'o', color=color, ms=3)
        ax.plot(g[-1:], q[-1:], 's', color=color, ms=3)
    _mark_time(ax, tr, brake_time, 'hitch_angle', 'hitch_rate', {'marker': 'v', 'color': 'k', 'ms': 5}, None)
    ax.set_xlabel('hitch angle γ (deg)')
    ax.set_ylabel('hitch rate (deg/s)')


def run_figure(tr: Mapping[str, Any], title: str, path: Path, brake_time: float | None = None) -> Path:
    """One run: hitch phase plane (left) and time traces (right: hitch angle and rate, yaw rates of
    both units, speed and treadle pressure)."""
    fig = _figure(11.0, 5.8)
    gs = fig.add_gridspec(3, 2, width_ratios=(1.0, 1.35), hspace=0.35, wspace=0.25)
    ax = fig.add_subplot(gs[:, 0])
    phase_plane(ax, tr, brake_time)
    ax.set_title('hitch phase plane (▼ brake, ■ end)', fontsize=9)
    t = np.asarray(tr['t'])
    a1 = fig.add_subplot(gs[0, 1])
    a1.plot(t, np.asarray(tr['hitch_angle']) * DEG, label='γ (deg)')
    a1.plot(t, np.asarray(tr['hitch_rate']) * DEG, label='dγ/dt (deg/s)')
    a1.legend(fontsize=7, loc='best')
    a2 = fig.add_subplot(gs[1, 1], sharex=a1)
    a2.plot(t, np.asarray(tr['yaw_rate']) * DEG, label='tractor r₁')
    a2.plot(t, np.asarray(tr['trailer_yaw_rate']) * DEG, label='trailer r₂ = r₁ + dγ/dt')
    a2.set_ylabel('deg/s', fontsize=8)
    a2.legend(fontsize=7, loc='best')
    a3 = fig.add_subplot(gs[2, 1], sharex=a1)
    a3.plot(t, np.asarray(tr['speed']) * 3.6, label='speed (km/h)')
    if 'treadle' in tr:
        a3.plot(t, np.asarray(tr['treadle']) / 6894.757293168, label='treadle (psi)')
    a3.set_xlabel('time (s)')
    a3.legend(fontsize=7, loc='best')
    for a in (a1, a2, a3):
        a.grid(alpha=0.3)
        if brake_time is not None:
            a.axvline(brake_time, color='k', lw=0.6, ls=':')
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def phase_grid(runs: Sequence[tuple[str, Mapping[str, Any], float | None]], title: str, path: Path) -> Path:
    """Dunn 2003 Figs. 4.7/4.8 style: one row per run, columns hitch phase plane, side-slip angles of
    both units and yaw rates of both units against time. ``runs``: (label, traces, brake time)."""
    n = max(1, len(runs))
    fig = _figure(12.0, 2.3 * n + 0.8)
    axes = fig.subplots(n, 3, squeeze=False)
    for i, (label, tr, tb) in enumerate(runs):
        a0, a1, a2 = axes[i]
        phase_plane(a0, tr, tb)
        a0.set_ylabel(f'{label}\nrate (deg/s)', fontsize=8)
        t = np.asarray(tr['t'])
        a1.plot(t, np.asarray(tr['tractor_sideslip']) * DEG, label='tractor β₁')
        a1.plot(t, np.asarray(tr['trailer_sideslip']) * DEG, label='trailer β₂')
        a1.set_ylabel('side slip (deg)', fontsize=8)
        a2.plot(t, np.asarray(tr['yaw_rate']) * DEG, label='tractor r₁')
        a2.plot(t, np.asarray(tr['trailer_yaw_rate']) * DEG, label='trailer r₂')
        a2.set_ylabel('yaw rate (deg/s)', fontsize=8)
        for a in (a1, a2):
            a.grid(alpha=0.3)
            if tb is not None:
                a.axvline(tb, color='k', lw=0.6, ls=':')
        if i == 0:
            a1.legend(fontsize=7, loc='best')
            a2.legend(fontsize=7, loc='best')
        if i < n - 1:
            for a in (a0, a1, a2):
                a.set_xlabel('')
        else:
            a1.set_xlabel('time (s)')
            a2.set_xlabel('time (s)')
        for a in (a0, a1, a2):
            a.tick_params(labelsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return _save(fig, path)


# --------------------------------------------------------------------------------------------------
# Detection study
# --------------------------------------------------------------------------------------------------
def lead_time_histogram(lead: Mapping[str, Sequence[float]], path: Path, title: str,
                        xlabel: str = 'lead time: true box exit − first CAUTION (s); > 0 is early',
                        mark: float | None = None) -> Path:
    """Histogram of times (s) per estimator — by default CAUTION lead times (true box exit − first
    CAUTION); ``mark`` draws a dashed target line."""
    fig = _figure(7.5, 4.2)
    ax = fig.add_subplot(1, 1, 1)
    vals = [np.asarray([v for v in vs if v is not None and math.isfinite(v)]) for vs in lead.values()]
    allv = np.concatenate(vals) if vals and any(v.size for v in vals) else np.zeros(0)
    lo, hi = (float(allv.min()), float(allv.max())) if allv.size else (-1.0, 1.0)
    if hi - lo < 0.2:
        lo, hi = lo - 0.1, hi + 0.1
    bins = np.linspace(lo, hi, 21)
    for (name, _), v in zip(lead.items(), vals):
        ax.hist(v, bins=bins, histtype='step', lw=1.5, label=f'{name} (n={v.size})')
    ax.axvline(0, color='k', lw=0.7)
    if mark is not None:
        ax.axvline(mark, color='k', lw=0.7, ls='--')
    ax.set_xlabel(xlabel)
    ax.set_ylabel('runs')
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def roc_curve(points: Sequence[Mapping[str, Any]], path: Path, title: str) -> Path:
    """Detection rate against false-alarm rate, one point per warning threshold (labelled)."""
    fig = _figure(6.0, 5.0)
    ax = fig.add_subplot(1, 1, 1)
    fpr = [p['false_alarm_rate'] for p in points]
    tpr = [p['detection_rate'] for p in points]
    ax.plot(fpr, tpr, 'o-', color='C0')
    for p in points:
        if p['false_alarm_rate'] is None or p['detection_rate'] is None:
            continue
        ax.annotate(f"{p['threshold_s']:g} s", (p['false_alarm_rate'], p['detection_rate']), fontsize=7,
                    textcoords='offset points', xytext=(4, -9))
    ax.plot([0, 1], [0, 1], color='0.8', lw=0.6, ls=':')
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel('false-alarm rate (stable runs with an alarm the truth never bears out)')
    ax.set_ylabel('detection rate (jackknife / near-jackknife runs warned before the box exit)')
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def annotated_phase_planes(runs: Sequence[tuple[str, Mapping[str, Any], Mapping[str, float | None]]],
                           path: Path, title: str) -> Path:
    """True hitch phase planes with the first CAUTION and WARNING of each estimator and the true box
    exit marked. ``runs``: (label, traces, {'exit': t, 'ekf_caution': t, 'ekf_warning': t, …})."""
    n = max(1, len(runs))
    cols = min(3, n)
    rows = int(math.ceil(n / cols))
    fig = _figure(4.4 * cols, 3.9 * rows + 0.5)
    axes = np.atleast_2d(fig.subplots(rows, cols, squeeze=False))
    styles = {'ekf': 'C0', 'kinematic': 'C2', 'linear_kf': 'C4'}
    for k, (label, tr, marks) in enumerate(runs):
        ax = axes[k // cols][k % cols]
        phase_plane(ax, tr, None, color='0.3')
        _mark_time(ax, tr, marks.get('exit'), 'hitch_angle', 'hitch_rate',
                   {'marker': 'X', 'color': 'r', 'ms': 9}, 'true box exit')
        for key, t_mark in sorted(marks.items()):
            if key == 'exit' or t_mark is None:
                continue
            est, level = key.rsplit('_', 1)
            c = styles.get(est, 'C1')
            style = {'marker': 'o' if level == 'caution' else '^', 'ms': 7, 'mfc': 'none' if level == 'caution' else c,
                     'mec': c, 'color': c}
            _mark_time(ax, tr, t_mark, 'hitch_angle', 'hitch_rate', style, f'{est} {level.upper()}')
        ax.set_title(label, fontsize=8)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6, loc='best')
        ax.tick_params(labelsize=7)
    for k in range(n, rows * cols):
        axes[k // cols][k % cols].set_visible(False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return _save(fig, path)

"""``jackknife demo``: the product end to end (what ``make demo`` runs).

Each run:

1. The ROS 2 node graph in one process, in lockstep: ``truck_plant`` and ``brake_controller``
   exchanging J1939-like frames over python-can's ``virtual`` bus, ``ekf_observer`` on the sensor
   topics, ``mcap_recorder`` writing every topic to a rosbag2-compatible MCAP bag; with mitigation
   also ``stability_controller``, whose XBR and axle-group frames the brake controller arbitrates.
2. The bag replayed offline through the same observer code and scored against the recorded truth
   (hitch-angle error, CAUTION/WARNING times, lead time before the true box exit).
3. The same scenario in-process (brakes stepped directly, no ROS, no CAN; the same stability
   controller and arbitration with mitigation) for comparison.

By default three runs: a jackknife (half-GVW trailer braking in the 152.4 m curve on a dry road, both
ABS failed, half treadle) without and with mitigation — the warning, then the warning acting through
the brakes — and a stable brake-in-turn with both ABS working and mitigation on, where warning and
controller must stay quiet. Each run leaves its bag and an annotated hitch phase-plane PNG under
``--out``.
"""
from __future__ import annotations

import argparse
import shutil
from pathlib import Path
from typing import Any

from jackknife_ros.cli import SEED, CommandError, add_json_flag

JACKKNIFE_SCENARIO = 'bit-half-mu055-absoff-drum-half'
STABLE_SCENARIO = 'bit-half-mu055-abson-drum-full'
#: (scenario, mitigation) of the default runs.
DEFAULT_RUNS = ((JACKKNIFE_SCENARIO, False), (JACKKNIFE_SCENARIO, True), (STABLE_SCENARIO, True))
MITIGATION_CHOICES = {'off': (False,), 'on': (True,), 'both': (False, True)}


def _estimator(block: dict[str, Any], name: str = 'ekf') -> dict[str, Any]:
    e = block['estimators'][name]
    keys = ('first_caution_t', 'first_warning_t', 'lead_time_s', 'false_alarm',
            'hitch_angle_rms_error_deg', 'hitch_angle_rms_error_small_deg')
    return {k: e.get(k) for k in keys}


def demo_runs(scenarios: list[str] | None, mitigation: str = 'both') -> tuple[tuple[str, bool], ...]:
    """The (scenario, mitigation) runs: the defaults, or each named scenario per ``mitigation``
    (``off``, ``on``, ``both``)."""
    if not scenarios:
        return DEFAULT_RUNS
    return tuple((name, m) for name in scenarios for m in MITIGATION_CHOICES[mitigation])


def run_demo(runs: tuple[tuple[str, bool], ...] = DEFAULT_RUNS, seed: int = 0, out: str = 'demo_output',
             keep: bool = False) -> dict[str, Any]:
    """Every run through the node graph, its bag replayed offline, and the in-process run."""
    return {'runs': [_demo_one(name, mitigation, seed, Path(out), keep) for name, mitigation in runs],
            'out': str(out)}


def _demo_one(scenario: str, mitigation: bool, seed: int, out: Path, keep: bool) -> dict[str, Any]:
    from jackknife_ros.cli.observer_cmds import evaluate
    from jackknife_ros.cli.sim_cmds import run_sim, scenario_ref
    from sim_nodes.graph import run_graph

    sc = scenario_ref(scenario)
    label = f'{scenario}-seed{seed}-mitigation-{"on" if mitigation else "off"}'
    bag = out / label
    if bag.exists():
        if keep:
            raise CommandError(f'{bag} exists (drop --keep to replace it)')
        if not (bag / 'metadata.yaml').exists() and any(bag.iterdir()):
            raise CommandError(f'{bag} exists and is not a bag this demo wrote; not replacing it')
        shutil.rmtree(bag)
    bag.parent.mkdir(parents=True, exist_ok=True)

    live = run_graph(scenario, seed, observer=True, mitigation=mitigation, record_to=bag)
    if live.summary.get('end_reason') == 'interrupted':
        raise CommandError(f'the node graph did not finish {scenario!r} (see the log above)')
    offline = evaluate(bag=str(bag), vehicle_model=sc.vehicle)
    direct = run_sim(scenario, seed, observer=False, mitigation=mitigation)
    obs = offline['observer']
    title = f'{scenario}, mitigation {"on" if mitigation else "off"}'
    png = _phase_plane_png(bag, obs, out / f'{label}-phase-plane.png', title)

    keys = ('outcome', 'instability', 'max_abs_hitch_deg', 'max_yaw_rate_deg_s', 'stopping_distance_m',
            'end_reason', 'duration_s')
    return {
        'scenario': scenario, 'mitigation': mitigation, 'description': sc.description, 'seed': seed,
        'bag': str(bag), 'phase_plane_png': str(png),
        'node_graph': {
            'plant': {k: live.summary.get(k) for k in keys},
            'first_caution_t': live.first('CAUTION'), 'first_warning_t': live.first('WARNING'),
            'observer_steps': live.observer_steps, 'wall_time_s': live.wall_time,
            'brake_link': live.brake_link, 'intervention': _intervention(live.mitigation) if mitigation else None,
        },
        'bag_replay': {
            'true_box_exit_t': obs.get('true_box_exit_t'),
            'ekf': _estimator(obs, 'ekf'),
            'kinematic_baseline': _estimator(obs, 'kinematic'),
            'linear_kf_baseline': _estimator(obs, 'linear_kf'),
            'recovery': offline['run'].get('recovery'),
        },
        'in_process': {**{k: direct.get(k) for k in keys},
                       'intervention': _intervention(direct['mitigation']) if mitigation else None},
    }


def _intervention(report: dict[str, Any]) -> dict[str, Any]:
    """What the stability controller did in a run (its report, without the receiver's counts)."""
    return {k: report.get(k) for k in ('intervened', 'first_t', 'active_s', 'xbr_s', 'releases')}


def _phase_plane_png(bag: Path, obs: dict[str, Any], path: Path, title: str) -> Path:
    """The true hitch phase plane from the bag's /truth/hitch, with the true box exit and each
    estimator's first CAUTION and WARNING marked."""
    from jackknife_ros.bag.sensor_bag import read_sensor_bag
    from jackknife_ros.studies.figures import annotated_phase_planes

    truth = read_sensor_bag(bag).truth
    tr = {'t': truth.t, 'hitch_angle': truth.hitch_angle, 'hitch_rate': truth.hitch_rate}
    marks: dict[str, float | None] = {'exit': obs.get('true_box_exit_t')}
    for est, e in obs['estimators'].items():
        marks[f'{est}_caution'] = e.get('first_caution_t')
        marks[f'{est}_warning'] = e.get('first_warning_t')
    return annotated_phase_planes([(title, tr, marks)], path, 'hitch phase plane (truth) with the warnings')


def _text(result: dict[str, Any]) -> str:
    def t(x: Any) -> str:
        return '—' if x is None else f'{x:.2f} s'
    def metres(x: Any) -> str:
        return '—' if x is None else f'{x:.1f} m'

    def intervention(iv: dict[str, Any] | None) -> str:
        if iv is None:
            return ''
        if not iv['intervened']:
            return '; stability controller: no intervention'
        rel = ', '.join(f'{g} ×{n}' for g, n in sorted(iv['releases'].items())) or 'none'
        return (f"; stability controller: first intervention {t(iv['first_t'])}, active {iv['active_s']:.2f} s "
                f"(XBR {iv['xbr_s']:.2f} s), releases {rel}")

    lines: list[str] = []
    for r in result['runs']:
        g, b, d = r['node_graph'], r['bag_replay'], r['in_process']
        nodes = 'ekf_observer, stability_controller' if r['mitigation'] else 'ekf_observer'
        lines += [
            f"== {r['scenario']} (seed {r['seed']}), mitigation {'ON' if r['mitigation'] else 'OFF'}: "
            f"{r['description']}",
            f'node graph (truck_plant + brake_controller over virtual CAN, {nodes}, mcap_recorder; lockstep):',
            f"  outcome {g['plant']['outcome']} ({g['plant']['instability']}), max |hitch| "
            f"{g['plant']['max_abs_hitch_deg']:.1f}°, max yaw rate {g['plant']['max_yaw_rate_deg_s']:.1f}°/s, "
            f"end {g['plant']['end_reason']} at {g['plant']['duration_s']:.2f} s, stopping distance "
            f"{metres(g['plant']['stopping_distance_m'])}{intervention(g['intervention'])}",
            f"  live observer: first CAUTION {t(g['first_caution_t'])}, first WARNING {t(g['first_warning_t'])} "
            f"({g['observer_steps']} steps, {g['wall_time_s']:.1f} s wall)",
            'bag replayed offline through the same observer:',
            f"  true hitch state leaves the ±8°, ±8°/s box at {t(b['true_box_exit_t'])}",
        ]
        for name, e in (('EKF', b['ekf']), ('kinematic baseline', b['kinematic_baseline']),
                        ('linear KF baseline', b['linear_kf_baseline'])):
            lead = e['lead_time_s']
            err = e['hitch_angle_rms_error_small_deg']
            lines.append(f"  {name:20s} CAUTION {t(e['first_caution_t'])}, WARNING {t(e['first_warning_t'])}, "
                         f"lead {'—' if lead is None else f'{lead:+.2f} s'}, false alarm {e['false_alarm']}, "
                         f"hitch RMS error {'—' if err is None else f'{err:.2f}°'} while |γ| < 10°")
        lines += [f"in-process run (no ROS, no CAN): outcome {d['outcome']}, max |hitch| "
                  f"{d['max_abs_hitch_deg']:.1f}°, max yaw rate {d['max_yaw_rate_deg_s']:.1f}°/s"
                  f"{intervention(d['intervention'])}",
                  f"bag: {r['bag']}", f"phase plane: {r['phase_plane_png']}", '']
    lines.append('Open a bag\'s .mcap in Foxglove: 3D panel /visualization/rig (frame map); plot /jackknife/hitch '
                 'against /truth/hitch; /jackknife/warning carries the level, /brakes/state the arbitration '
                 '(per axle group: allowed pressure and mode).')
    return '\n'.join(lines)


def warmup(fresh: bool = False) -> dict[str, Any]:
    """Load or compile every numba kernel a scenario, the nodes or the observer use, so that the
    on-disk cache is filled (``make venv`` runs this) and no run pays for compilation.

    ``fresh``: empty the cache first (after editing kernel code: numba does not notice a change in
    a compiled function that another module's kernel calls)."""
    from sim_nodes.warmup import clear_kernel_cache, warm_all

    removed = clear_kernel_cache() if fresh else 0
    return {'warmed': ['brakes', 'plant', 'observer'], 'cache_files_removed': removed, 'seconds': warm_all()}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('demo', help='the node graph on a jackknife without and with mitigation and on a stable run, '
                       'recorded to MCAP and replayed offline',
                       description=__doc__.split('\n\n')[0] + ' Runs the node graph in lockstep, records a '
                       'bag, replays it through the observer and compares with the in-process run.')
    p.add_argument('--scenario', action='append', metavar='NAME',
                   help=f'scenario to run (repeatable; default {JACKKNIFE_SCENARIO} without and with mitigation, '
                   f'{STABLE_SCENARIO} with it)')
    p.add_argument('--mitigation', choices=sorted(MITIGATION_CHOICES), default='both',
                   help='with --scenario: run each without (off), with (on) or without and with (both, the '
                   'default) the stability controller')
    p.add_argument('--seed', type=SEED, default=0)
    p.add_argument('--out', default='demo_output', help='directory for the bag (default demo_output/)')
    p.add_argument('--keep', action='store_true', help='refuse to replace an existing demo bag')
    add_json_flag(p)
    p.set_defaults(func=lambda a: run_demo(demo_runs(a.scenario, a.mitigation), a.seed, a.out, a.keep), text=_text)
    w = sub.add_parser('warmup', help='compile the numba kernels into their on-disk cache (make venv runs it)',
                       description=warmup.__doc__.split('\n\n')[0])
    w.add_argument('--fresh', action='store_true',
                   help="delete numba's cache files first (after editing kernel code, see sim_nodes/warmup.py)")
    add_json_flag(w)
    w.set_defaults(func=lambda a: warmup(a.fresh))

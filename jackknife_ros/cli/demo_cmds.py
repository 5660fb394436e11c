"""``jackknife demo``: the product end to end on one scenario (what ``make demo`` runs).

1. The ROS 2 node graph in one process, in lockstep: ``truck_plant`` and ``brake_controller``
   exchanging J1939-like frames over python-can's ``virtual`` bus, ``ekf_observer`` on the sensor
   topics, ``mcap_recorder`` writing every topic to a rosbag2-compatible MCAP bag.
2. The bag replayed offline through the same observer code and scored against the recorded truth
   (hitch-angle error, CAUTION/WARNING times, lead time before the true box exit).
3. The same scenario in-process (brakes stepped directly, no ROS, no CAN) for comparison.

The default scenario is a jackknife: half-GVW rig braking hard in the 152.4 m curve on a wet road
with both ABS controllers off — the case the warning exists for.
"""
from __future__ import annotations

import argparse
import shutil
from pathlib import Path
from typing import Any

from jackknife_ros.cli import CommandError, add_json_flag

DEFAULT_SCENARIO = 'bit-half-mu055-absoff-drum-full'


def _estimator(block: dict[str, Any], name: str = 'ekf') -> dict[str, Any]:
    e = block['estimators'][name]
    keys = ('first_caution_t', 'first_warning_t', 'lead_time_s', 'false_alarm',
            'hitch_angle_rms_error_deg', 'hitch_angle_rms_error_small_deg')
    return {k: e.get(k) for k in keys}


def run_demo(scenario: str = DEFAULT_SCENARIO, seed: int = 0, out: str = 'demo_output',
             keep: bool = False) -> dict[str, Any]:
    from jackknife_ros.cli.observer_cmds import evaluate
    from jackknife_ros.cli.sim_cmds import _scenario, run_sim
    from sim_nodes.graph import run_graph

    sc = _scenario(scenario)
    bag = Path(out) / f'{scenario}-seed{seed}'
    if bag.exists():
        if keep:
            raise CommandError(f'{bag} exists (drop --keep to replace it)')
        if not (bag / 'metadata.yaml').exists() and any(bag.iterdir()):
            raise CommandError(f'{bag} exists and is not a bag this demo wrote; not replacing it')
        shutil.rmtree(bag)
    bag.parent.mkdir(parents=True, exist_ok=True)

    live = run_graph(scenario, seed, observer=True, record_to=bag)
    if live.summary.get('end_reason') == 'interrupted':
        raise CommandError(f'the node graph did not finish {scenario!r} (see the log above)')
    offline = evaluate(bag=str(bag), vehicle_model=sc.vehicle)
    direct = run_sim(scenario, seed, observer=False)

    obs = offline['observer']
    keys = ('outcome', 'instability', 'max_abs_hitch_deg', 'max_yaw_rate_deg_s', 'stopping_distance_m',
            'end_reason', 'duration_s')
    return {
        'scenario': scenario, 'description': sc.description, 'seed': seed,
        'bag': str(bag),
        'node_graph': {
            'plant': {k: live.summary.get(k) for k in keys},
            'first_caution_t': live.first('CAUTION'), 'first_warning_t': live.first('WARNING'),
            'observer_steps': live.observer_steps, 'wall_time_s': live.wall_time,
            'brake_link': live.brake_link,
        },
        'bag_replay': {
            'true_box_exit_t': obs.get('true_box_exit_t'),
            'ekf': _estimator(obs, 'ekf'),
            'kinematic_baseline': _estimator(obs, 'kinematic'),
            'linear_kf_baseline': _estimator(obs, 'linear_kf'),
            'recovery': offline.get('recovery'),
        },
        'in_process': {k: direct.get(k) for k in keys},
        'open_in_foxglove': f'open {bag}/*.mcap in Foxglove (3D panel: /visualization/rig in frame map; '
                            f'plots: /jackknife/hitch, /truth/hitch; /jackknife/warning for the level)',
    }


def _text(r: dict[str, Any]) -> str:
    def t(x: Any) -> str:
        return '—' if x is None else f'{x:.2f} s'
    g, b, d = r['node_graph'], r['bag_replay'], r['in_process']
    ekf = b['ekf']
    lines = [
        f"jackknife demo: {r['scenario']} (seed {r['seed']})",
        f"  {r['description']}",
        '',
        'node graph (truck_plant + brake_controller over virtual CAN, ekf_observer, mcap_recorder; lockstep):',
        f"  outcome {g['plant']['outcome']} ({g['plant']['instability']}), max |hitch| "
        f"{g['plant']['max_abs_hitch_deg']:.1f}°, max yaw rate {g['plant']['max_yaw_rate_deg_s']:.1f}°/s, "
        f"end {g['plant']['end_reason']} at {g['plant']['duration_s']:.2f} s",
        f"  live observer: first CAUTION {t(g['first_caution_t'])}, first WARNING {t(g['first_warning_t'])} "
        f"({g['observer_steps']} steps, {g['wall_time_s']:.1f} s wall)",
        '',
        f"bag replay through the same observer ({r['bag']}):",
        f"  true hitch state leaves the ±8°, ±8°/s box at {t(b['true_box_exit_t'])}",
    ]
    for name, e in (('EKF', ekf), ('kinematic baseline', b['kinematic_baseline']),
                    ('linear KF baseline', b['linear_kf_baseline'])):
        lead = e['lead_time_s']
        lines.append(f"  {name:20s} CAUTION {t(e['first_caution_t'])}, WARNING {t(e['first_warning_t'])}, "
                     f"lead {'—' if lead is None else f'{lead:+.2f} s'}, hitch RMS error "
                     f"{e['hitch_angle_rms_error_small_deg'] or float('nan'):.2f}° while |γ| < 10°")
    lines += ['', f"in-process run (no ROS, no CAN): outcome {d['outcome']}, max |hitch| "
                  f"{d['max_abs_hitch_deg']:.1f}°, max yaw rate {d['max_yaw_rate_deg_s']:.1f}°/s",
              '', r['open_in_foxglove']]
    return '\n'.join(lines)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('demo', help='the node graph on one scenario, recorded to MCAP and replayed offline',
                       description=__doc__.split('\n\n')[0] + ' Runs the node graph in lockstep, records a '
                       'bag, replays it through the observer and compares with the in-process run.')
    p.add_argument('--scenario', default=DEFAULT_SCENARIO, help=f'(default {DEFAULT_SCENARIO})')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--out', default='demo_output', help='directory for the bag (default demo_output/)')
    p.add_argument('--keep', action='store_true', help='refuse to replace an existing demo bag')
    add_json_flag(p)
    p.set_defaults(func=lambda a: run_demo(a.scenario, a.seed, a.out, a.keep), text=_text)

"""``jackknife scenarios``, ``jackknife sim`` and ``jackknife drive-through``: the in-process plant.

``sim`` runs one scenario with the brake system and both ABS controllers stepped directly (no ROS,
no CAN), then runs the hitch observer and both baselines over the run's sensor frames, and prints
the plant summary with an ``observer`` block. ``drive-through`` searches the highest entry speed
at which the unbraked rig stays in its lane on the brake-in-turn curve (spec §9, Table 4.2).
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from jackknife_ros.cli import SEED, CommandError, add_json_flag, number_arg, setting_arg
from jackknife_ros.common.config import ConfigError

#: Series ``--series`` prints (SI units, 100 Hz).
PRINTED_SERIES = ('hitch_angle', 'hitch_rate', 'yaw_rate', 'lateral_accel', 'speed', 'handwheel', 'treadle',
                  'lane_offset', 'X', 'Y')


#: How the commands that run one scenario describe ``--scenario``.
SCENARIO_HELP = ('a name (`jackknife scenarios` lists them), a YAML file in the schema of config/scenarios '
                 'holding one scenario, or FILE:NAME for one of several')


def scenario_ref(ref: str):
    """The scenario ``--scenario`` names (:func:`sim_nodes.scenarios.resolve_scenario`); any problem
    is a :class:`CommandError` naming the file and key."""
    from sim_nodes.scenarios import resolve_scenario
    try:
        return resolve_scenario(ref)
    except KeyError as exc:
        raise CommandError(str(exc.args[0]) if exc.args else f'no scenario named {ref!r}') from None
    except ConfigError as exc:
        raise CommandError(str(exc)) from None


def list_scenarios(tag: str | None = None) -> dict[str, Any]:
    """Every scenario of ``config/scenarios`` with its description and key settings."""
    from sim_nodes.scenarios import load_scenarios
    try:
        scs = load_scenarios()
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    rows = []
    for sc in scs.values():
        if tag is not None and tag not in sc.tags and not sc.name.startswith(tag):
            continue
        rows.append({'name': sc.name, 'description': sc.description, 'vehicle': sc.vehicle, 'mu': sc.road.mu,
                     'speed_kph': round(sc.speed * 3.6, 2), 'brakes': sc.brakes,
                     'abs': f'{sc.tractor_abs}/{sc.trailer_abs}', 'steering': sc.steering.mode,
                     'braking': None if sc.braking is None else sc.braking.trigger,
                     'duration_s': sc.duration, 'tags': list(sc.tags)})
    return {'count': len(rows), 'scenarios': rows}


def _scenario_table(result: dict[str, Any]) -> str:
    lines = [f"{'name':38s} {'vehicle':9s} {'mu':>5s} {'km/h':>6s} {'brakes':10s} {'ABS':8s}  description"]
    for r in result['scenarios']:
        lines.append(f"{r['name']:38s} {r['vehicle']:9s} {r['mu']:5.2f} {r['speed_kph']:6.1f} {r['brakes']:10s} "
                     f"{r['abs']:8s}  {r['description']}")
    lines.append(f"{result['count']} scenarios")
    return '\n'.join(lines)


def run_sim(name: str, seed: int = 0, observer: bool = True, series: bool = False,
            plot: str | None = None, mitigation: bool = False) -> dict[str, Any]:
    """One scenario in-process; the summary, events and (unless disabled) the observer block. With
    ``mitigation`` the stability controller acts through the brakes from the start (what it did:
    ``out['mitigation']``)."""
    from jackknife_ros.observer.config import load_observer_config
    from sim_nodes.brakes.config import observer_config_for_brakes
    from sim_nodes.simulation import simulate
    sc = scenario_ref(name)
    iv = None
    try:
        # The observer set up for the scenario's brakes, as on a vehicle with those brakes fitted.
        observer_config = (observer_config_for_brakes(load_observer_config(), sc.brakes)
                           if observer or mitigation else None)
        if mitigation:
            from jackknife_ros.mitigation.config import load_stability_config
            from jackknife_ros.mitigation.in_process import StabilityIntervention
            iv = StabilityIntervention(config=load_stability_config(), observer_config=observer_config, t_on=0.0)
        res = simulate(sc, seed, record_frames=observer, intervention=iv)
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    out: dict[str, Any] = dict(res.summary)
    if iv is not None:
        out['mitigation'] = iv.report()
    ev = {k: v for k, v in res.events.items() if k != 'faults'}
    out['events'] = ev
    out['brake_faults'] = res.events.get('faults', [])
    if observer:
        from jackknife_ros.evaluation.scoring import observer_block
        s = res.series
        out['observer'] = observer_block(res.frames, res.t, s['hitch_angle'], s['hitch_rate'], res.vehicle,
                                         observer_config, truth_speed=s['speed'], friction=sc.road.mu)
    if series:
        out['series'] = {'t': res.t.tolist(), **{k: res.series[k].tolist() for k in PRINTED_SERIES}}
    if plot:
        out['plot'] = str(plot_run(res, Path(plot)))
    return out


def plot_run(res: Any, path: Path) -> Path:
    """Figure of one run: the path driven against the lane, the hitch phase plane, speed and
    articulation against time."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from jackknife_ros.studies.figures import phase_plane
    from sim_nodes.simulation import build_path

    s, t = res.series, res.t
    lane = build_path(res.scenario)
    fig = plt.figure(figsize=(12, 6.5), constrained_layout=True)
    gs = fig.add_gridspec(2, 3)
    ax = fig.add_subplot(gs[:, 0:2])
    s_max = float(np.nanmax(s['path_s'])) + 30.0
    sel = lane.s <= s_max
    w = res.scenario.road.lane_width / 2
    nx, ny = -np.sin(lane.heading[sel]), np.cos(lane.heading[sel])
    for side in (-w, w):
        ax.plot(lane.x[sel] + side * nx, lane.y[sel] + side * ny, color='0.6', lw=0.8)
    ax.plot(lane.x[sel], lane.y[sel], color='0.6', lw=0.6, ls='--', label='lane centre')
    ax.plot(s['X'], s['Y'], color='C0', lw=1.2, label='tractor CG')
    if res.events.get('brake_time') is not None:
        k = int(round(res.events['brake_time'] / (t[1] - t[0]))) if len(t) > 1 else 0
        ax.plot(s['X'][k], s['Y'][k], 'v', color='k', label='brakes applied')
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.legend(fontsize=8, loc='best')
    ax.set_title(f"{res.scenario.name}: {res.summary['outcome']} ({res.summary['instability']})", fontsize=10)
    ax2 = fig.add_subplot(gs[0, 2])
    phase_plane(ax2, {'t': t, 'hitch_angle': s['hitch_angle'], 'hitch_rate': s['hitch_rate']},
                res.events.get('brake_time'))
    ax2.set_title('hitch phase plane', fontsize=9)
    ax3 = fig.add_subplot(gs[1, 2])
    ax3.plot(t, s['speed'] * 3.6, label='speed (km/h)')
    ax3.plot(t, np.degrees(s['hitch_angle']), label='hitch angle (deg)')
    ax3.plot(t, np.degrees(s['yaw_rate']), label='yaw rate (deg/s)')
    ax3.set_xlabel('time (s)')
    ax3.grid(alpha=0.3)
    ax3.legend(fontsize=7)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------------------------------
def _curve_scenario(vehicle: str, mu: float, speed_kph: float, radius: float, lane_width: float,
                    duration: float):
    from sim_nodes.scenarios import scenario_from_dict
    return scenario_from_dict({
        'name': f'drive-through-{speed_kph:.2f}', 'vehicle': vehicle,
        'road': {'segments': [{'length': 40.0}, {'length': 45.0, 'radius': radius, 'spiral': True},
                              {'length': 1500.0, 'radius': radius}],
                 'mu': mu, 'lane_width': lane_width},
        'speed_kph': speed_kph, 'speed_mode': 'hold', 'steering': {'mode': 'lane'}, 'duration': duration,
    }, '<drive-through>')


def stays_in_lane(vehicle: str, mu: float, speed_kph: float, radius: float = 152.4, lane_width: float = 3.66,
                  duration: float = 14.0, seed: int = 0) -> tuple[bool, dict[str, Any]]:
    """Run the unbraked rig at a held speed into the curve; True if neither unit's axles leave the
    lane and the run stays stable."""
    from sim_nodes.simulation import simulate
    res = simulate(_curve_scenario(vehicle, mu, speed_kph, radius, lane_width, duration), seed,
                   record_frames=False)
    sm = res.summary
    ok = (not sm['lane_excursion']) and sm['outcome'] == 'stable' and sm['end_reason'] == 'time'
    return ok, sm


def drive_through(vehicle: str, mu: float, radius: float = 152.4, lane_width: float = 3.66,
                  low_kph: float = 20.0, high_kph: float = 130.0, tolerance_kph: float = 0.25,
                  seed: int = 0) -> dict[str, Any]:
    """Highest entry speed (km/h) the unbraked rig holds on the curve without leaving its lane.

    A coarse scan in 5 km/h steps finds the first failing speed (the boundary need not be monotonic
    far above it; the first failure is what a test driver creeping up would find), then bisection
    refines it to ``tolerance_kph``. The source's brake-in-turn entry speed is the speed at 90 % of
    the drive-through lateral acceleration, i.e. ``v_dt·√0.9``.
    """
    try:
        from jackknife_ros.vehicle.params import load_vehicle
        load_vehicle(vehicle)
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    runs = 0

    def stays(v: float) -> bool:
        nonlocal runs
        runs += 1
        return stays_in_lane(vehicle, mu, v, radius, lane_width, seed=seed)[0]

    if not stays(low_kph):
        raise CommandError(f'the rig leaves the lane already at {low_kph} km/h on μ {mu}, R {radius} m')
    lo, hi = low_kph, None
    while hi is None and lo < high_kph:          # 5 km/h steps to the first speed that leaves the lane
        v = min(lo + 5.0, high_kph)
        lo, hi = (v, None) if stays(v) else (lo, v)
    if hi is None:
        return {'vehicle': vehicle, 'mu': mu, 'radius_m': radius, 'drive_through_kph': None,
                'note': f'stays in the lane up to the search limit {high_kph} km/h', 'runs': runs}
    while hi - lo > tolerance_kph:               # then bisection
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stays(mid) else (lo, mid)
    _, sm = stays_in_lane(vehicle, mu, lo, radius, lane_width, seed=seed)
    v_ms = lo / 3.6
    ay = v_ms * v_ms / radius
    return {'vehicle': vehicle, 'mu': mu, 'radius_m': radius, 'lane_width_m': lane_width,
            'drive_through_kph': lo, 'lateral_accel_mps2': ay, 'lateral_accel_g': ay / 9.80665,
            'entry_speed_90pct_ay_kph': lo * math.sqrt(0.9),
            'max_lane_offset_m': sm['max_lane_offset_m'], 'max_abs_hitch_deg': sm['max_abs_hitch_deg'],
            'runs': runs, 'tolerance_kph': tolerance_kph}


def register(sub: argparse._SubParsersAction) -> None:
    from sim_nodes.scenarios import RoadSpec

    p = sub.add_parser('scenarios', help='list the scenarios of config/scenarios',
                       description='List every scenario (brake-in-turn matrix, manoeuvres, linear-range '
                                   'tests, straight stops) with its main settings.')
    p.add_argument('--tag', help='only scenarios with this tag or name prefix (e.g. bit, phase1)')
    add_json_flag(p)
    p.set_defaults(func=lambda a: list_scenarios(a.tag), text=_scenario_table)

    p = sub.add_parser('sim', help='run one scenario in-process (plant, brakes, ABS, driver, observer)',
                       description='Run a scenario with the brake system and both ABS controllers stepped '
                                   'directly (no ROS), then the hitch observer and both baselines over its '
                                   'sensor frames. Deterministic for a given scenario and seed.')
    p.add_argument('--scenario', required=True, metavar='NAME|FILE', help=SCENARIO_HELP)
    p.add_argument('--seed', type=SEED, default=0, help='road-friction and sensor-noise seed (default 0)')
    p.add_argument('--no-observer', action='store_true', help='skip the observer evaluation')
    p.add_argument('--series', action='store_true', help='include the 100 Hz time series (SI units)')
    p.add_argument('--plot', metavar='PNG', help='write a figure of the run (path, phase plane, speeds)')
    p.add_argument('--mitigation', choices=('on', 'off'), default='off',
                   help='on: the stability controller (config/stability.yaml) acts through the brakes over '
                        'the simulated CAN, as the stability_controller node does (default off)')
    add_json_flag(p)
    p.set_defaults(func=lambda a: run_sim(a.scenario, a.seed, not a.no_observer, a.series, a.plot,
                                          a.mitigation == 'on'))

    p = sub.add_parser('drive-through', help='highest unbraked entry speed that stays in the lane on the curve',
                       description='Search the highest held speed at which the unbraked rig follows the '
                                   'brake-in-turn curve without leaving its lane (spec §9, Table 4.2).')
    p.add_argument('--vehicle', default='half_gvw', help='half_gvw | empty | PATH (default half_gvw)')
    p.add_argument('--mu', type=setting_arg(RoadSpec.setting('mu')), required=True, help='road friction')
    p.add_argument('--radius', type=number_arg(ge=5, le=10000, unit='m'), default=152.4,
                   help='curve radius, m (default 152.4)')
    p.add_argument('--lane-width', type=setting_arg(RoadSpec.setting('lane_width')), default=3.66,
                   help='lane width, m (default 3.66)')
    p.add_argument('--tolerance', type=number_arg(gt=0, le=10, unit='km/h'), default=0.25,
                   help='speed resolution, km/h (default 0.25)')
    p.add_argument('--seed', type=SEED, default=0)
    add_json_flag(p)
    p.set_defaults(func=lambda a: drive_through(a.vehicle, a.mu, a.radius, a.lane_width,
                                                tolerance_kph=a.tolerance, seed=a.seed))

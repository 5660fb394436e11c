"""``jackknife evaluate``: the hitch observer and its two baselines scored on one run.

The run is a plant simulation (``--scenario`` name or scenario file,
:func:`sim_nodes.simulation.simulate`), a synthetic truth run of the observer's own model
(``--synthetic``, :mod:`jackknife_ros.evaluation.scoring`), or a recorded bag with a ``/truth/hitch`` topic (``--bag``, :func:`jackknife_ros.bag.sensor_bag.read_sensor_bag`).
The observer may assume another vehicle (``--vehicle-model``) or friction (``--mu``) than the run's,
which is how the wrong-payload and wrong-μ sensitivity questions are answered.
"""
from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from jackknife_ros.cli import SEED, CommandError, add_json_flag, setting_arg
from jackknife_ros.cli.sim_cmds import SCENARIO_HELP, scenario_ref


def _vehicle(ref: str):
    from jackknife_ros.common.config import ConfigError
    from jackknife_ros.vehicle.params import load_vehicle
    try:
        return load_vehicle(ref)
    except ConfigError as exc:
        raise CommandError(str(exc)) from None


def _config(ref: str):
    from jackknife_ros.common.config import ConfigError
    from jackknife_ros.observer.config import load_observer_config
    try:
        return load_observer_config(ref)
    except ConfigError as exc:
        raise CommandError(str(exc)) from None


def _plant_run(name: str, seed: int) -> tuple[dict[str, Any], Any]:
    from jackknife_ros.common.config import ConfigError
    from sim_nodes.simulation import simulate
    sc = scenario_ref(name)
    try:
        res = simulate(sc, seed)
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    except Exception as exc:  # noqa: BLE001 - report a plant failure as a user-facing error
        raise CommandError(f'plant simulation of {name!r} failed: {type(exc).__name__}: {exc}') from None
    s = res.series
    run = {'source': 'plant', 'scenario': sc.name, 'scenario_file': sc.source, 'seed': seed,
           'run_vehicle': res.vehicle.name, 'brakes': sc.brakes, 'plant_summary': res.summary}
    return run, (res.frames, res.t, s['hitch_angle'], s['hitch_rate'], s['speed'], res.vehicle)


def _synthetic_run(name: str, truth_vehicle: str, seed: int) -> tuple[dict[str, Any], Any]:
    from jackknife_ros.evaluation import scoring as ev
    p = _vehicle(truth_vehicle)
    lib = ev.scenario_library(p)
    if name not in lib:
        raise CommandError(f'no synthetic run named {name!r} (known: {", ".join(lib)})')
    scn = lib[name]
    tr = ev.simulate_truth(scn, p)
    frames = ev.make_frames(tr, ev.SensorNoise(seed=seed))
    run = {'source': 'synthetic', 'synthetic': name, 'seed': seed, 'run_vehicle': p.name,
           'designed_stable': scn.stable}
    return run, (frames, tr.t, tr.gamma, tr.q, tr.u, p)


def _bag_run(path: str) -> tuple[dict[str, Any], Any]:
    from jackknife_ros.bag import BagError
    from jackknife_ros.bag.sensor_bag import read_sensor_bag
    try:
        bag = read_sensor_bag(path)
    except (BagError, OSError) as exc:
        raise CommandError(f'{path}: {exc}') from None
    if bag.truth is None or bag.truth.t.size < 2:
        raise CommandError(f'{path}: no /truth/hitch track in the bag: nothing to score the observer against '
                           f'(use `jackknife replay` to run the observer without truth)')
    # Truth in time order, one sample per time (a recorder may duplicate or reorder messages).
    t, idx = np.unique(np.asarray(bag.truth.t, dtype=float), return_index=True)
    ok = np.isfinite(t)
    rep = bag.recovery
    run = {'source': 'bag', 'bag': str(bag.path), 'partial': rep.partial,
           'lost_time_ranges_s': rep.lost_ranges_s(bag.start_time_ns),
           'recovery': rep.as_dict(bag.start_time_ns), 'message_problems': dict(bag.problems)}
    return run, (bag.frames, t[ok], np.asarray(bag.truth.hitch_angle)[idx][ok],
                 np.asarray(bag.truth.hitch_rate)[idx][ok], None, None)


def evaluate(scenario: str | None = None, synthetic: str | None = None, bag: str | None = None,
             seed: int = 0, vehicle_model: str | None = None, mu: float | None = None,
             config: str = 'observer', truth_vehicle: str = 'half_gvw') -> dict[str, Any]:
    """Score the EKF and both baselines on one run; see the module docstring."""
    from jackknife_ros.evaluation.scoring import observer_block

    if sum(x is not None for x in (scenario, synthetic, bag)) != 1:
        raise CommandError('give exactly one of --scenario, --synthetic, --bag (or a BAG path)')
    cfg = _config(config)
    if scenario is not None:
        from sim_nodes.brakes.config import observer_config_for_brakes
        run, data = _plant_run(scenario, seed)
        cfg = observer_config_for_brakes(cfg, run['brakes'])    # its brake-risk set for the brakes fitted
    elif synthetic is not None:
        run, data = _synthetic_run(synthetic, truth_vehicle, seed)
    else:
        run, data = _bag_run(bag)           # type: ignore[arg-type]
    frames, t, g, q, speed, run_vehicle = data
    if vehicle_model is not None:
        observer_vehicle = _vehicle(vehicle_model)
    elif run_vehicle is not None:
        observer_vehicle = run_vehicle
    else:
        observer_vehicle = _vehicle(cfg.vehicle)
    if not frames:
        raise CommandError('the run has no sensor frames')
    try:
        block = observer_block(frames, t, g, q, observer_vehicle, cfg, truth_speed=speed, friction=mu)
    except ValueError as exc:
        raise CommandError(f'cannot score this run: {exc}') from None
    out = {'run': run, 'observer': block}
    if 'partial' in run:          # a bag run: data lost from the bag → exit status 3
        out['partial'] = run['partial']
    return out


# argparse registration: the same shape in every *_cmds module by design.
def register(sub: argparse._SubParsersAction) -> None:
    from jackknife_ros.observer.config import ObserverConfig

    p = sub.add_parser(
        'evaluate', help='score the hitch observer and both baselines on one run',
        description='Run the hitch-angle EKF, the kinematic hitch observer and the linear KF over one '
                    'run and report hitch-angle RMS/max errors (overall and while |γ| < 10°), first '
                    'CAUTION and WARNING, the true box exit, lead time (box exit − CAUTION) and false '
                    'alarms. The observer may assume a different vehicle or friction than the run.')
    p.add_argument('bag_path', nargs='?', metavar='BAG', help='recorded bag (directory or .mcap); same as --bag')
    src = p.add_mutually_exclusive_group()
    src.add_argument('--scenario', metavar='NAME|FILE', help='plant scenario: ' + SCENARIO_HELP)
    src.add_argument('--synthetic', metavar='NAME',
                     help='synthetic truth run of the observer model (jackknife_ros.evaluation.scoring library)')
    src.add_argument('--bag', metavar='PATH', help='recorded bag with sensor topics and /truth/hitch')
    p.add_argument('--seed', type=SEED, default=0, help='plant / sensor-noise seed (default 0)')
    p.add_argument('--vehicle-model', metavar='half_gvw|empty|PATH', default=None,
                   help="vehicle the observer assumes (default: the run's own vehicle)")
    p.add_argument('--mu', type=setting_arg(ObserverConfig.setting('friction')), default=None,
                   help="surface friction the observer assumes "
                   "(default: observer.yaml's friction_mu)")
    p.add_argument('--config', default='observer', help='observer YAML (default config/observer.yaml)')
    p.add_argument('--truth-vehicle', default='half_gvw',
                   help='vehicle of a --synthetic run (default half_gvw)')
    add_json_flag(p)
    p.set_defaults(func=lambda a: evaluate(a.scenario, a.synthetic, _one_bag(a.bag, a.bag_path), a.seed,
                                           a.vehicle_model, a.mu, a.config, a.truth_vehicle))


def _one_bag(option: str | None, positional: str | None) -> str | None:
    if option is not None and positional is not None and option != positional:
        raise CommandError('give the bag once (BAG or --bag)')
    return option if option is not None else positional

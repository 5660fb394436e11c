"""``jackknife no-return``: the point of no return of one run, by bisection.

The latest time at which an intervention (``release``: the driver's brake demand drops to zero and
the air brakes exhaust as modelled; other families of :mod:`sim_nodes.interventions`, or
``module:attribute``) still ends the run ``stable``, to one driver period (10 ms), with the run's
brake application and true box exit beside it. See :mod:`jackknife_ros.evaluation.no_return`.
"""
from __future__ import annotations

import argparse
from typing import Any

from jackknife_ros.cli import SEED, CommandError, add_json_flag, number_arg
from jackknife_ros.cli.sim_cmds import SCENARIO_HELP, scenario_ref


def no_return(scenario: str, seed: int = 0, intervention: str = 'release', probes: int = 2) -> dict[str, Any]:
    """:func:`~jackknife_ros.evaluation.no_return.find_no_return` for a scenario name or file."""
    from jackknife_ros.common.config import ConfigError
    from jackknife_ros.evaluation.no_return import find_no_return

    sc = scenario_ref(scenario)
    try:
        return find_no_return(sc, seed, intervention, probes)
    except (ValueError, ConfigError) as exc:
        raise CommandError(str(exc)) from None


def _text(r: dict[str, Any]) -> str:
    def t(x: Any) -> str:
        return '—' if x is None else f'{x:.2f} s'
    lines = [f"{r['scenario']} (seed {r['seed']}), intervention {r['intervention']}: {r['intervention_description']}",
             f"  without intervention: {r['outcome']}; brakes applied {t(r['brake_t'])}, box exit "
             f"{t(r['box_exit_t'])}, outcome sealed {t(r['sealed_t'])}",
             f"  point of no return: {t(r['no_return_t'])} (resolution {r['resolution_s'] * 1000:.0f} ms, "
             f"{r['trials']} trial runs)",
             f"  {r['message']}"]
    return '\n'.join(lines)


# argparse registration: the same shape in every *_cmds module by design.
def register(sub: argparse._SubParsersAction) -> None:
    from sim_nodes.interventions import INTERVENTIONS

    p = sub.add_parser(
        'no-return', help='point of no return of a run: the latest intervention that still ends it stable',
        description='Bisect the latest time at which an intervention still ends the run stable (to one '
                    'driver period, 10 ms), for a run that ends near-jackknife or jackknife. Prints it as '
                    'no_return_t with the brake application (brake_t), the true box exit (box_exit_t) and '
                    'the outcome without intervention; says so when the run is stable anyway '
                    '(status stable_anyway) or when even an intervention at the brake application does '
                    'not save it (status not_saved). Probes on both sides check the single change of '
                    'outcome the bisection assumes (monotonic).')
    p.add_argument('--scenario', required=True, metavar='NAME|FILE', help=SCENARIO_HELP)
    p.add_argument('--seed', type=SEED, default=0, help='road-friction and sensor-noise seed (default 0)')
    p.add_argument('--intervention', default='release', metavar='|'.join(INTERVENTIONS) + '|MODULE:ATTR',
                   help='intervention family (default release: brake demand to zero)')
    p.add_argument('--probes', type=number_arg(ge=0, le=20, integer=True), default=2,
                   help='monotonicity probes on each side of the change (default 2; 0: none)')
    add_json_flag(p)
    p.set_defaults(func=lambda a: no_return(a.scenario, a.seed, a.intervention, a.probes), text=_text)

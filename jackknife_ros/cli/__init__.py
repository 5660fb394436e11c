"""The ``jackknife`` command: one subcommand per tool, each with ``--help`` and ``--json``.

Every subcommand module defines ``register(subparsers)``, which adds its parser and sets
``func(args) -> dict``. ``main`` prints the returned mapping as one JSON object with ``--json``,
or as readable text otherwise, so that results can be scripted. Exit status: 0; 2 for a
:class:`CommandError`; 3 when the result says ``partial: true`` (it was computed from a damaged or
cut bag: data was lost, and the result names what).
"""
from __future__ import annotations

import argparse
import importlib
import json
import sys
from typing import Any, Sequence

from jackknife_ros.common.jsonable import jsonable

#: Subcommand modules, in the order ``--help`` lists them.
COMMAND_MODULES = (
    'jackknife_ros.cli.model_cmds',
    'jackknife_ros.cli.sim_cmds',
    'jackknife_ros.cli.no_return_cmds',
    'jackknife_ros.cli.brake_cmds',
    'jackknife_ros.cli.bag_cmds',
    'jackknife_ros.cli.study_cmds',
    'jackknife_ros.cli.observer_cmds',
    'jackknife_ros.cli.demo_cmds',
)


#: Exit status of a result computed from partial data (``partial: true`` in it).
EXIT_PARTIAL = 3


class CommandError(Exception):
    """A user-facing failure: printed as one line (or a JSON ``error``), exit status 2."""


def _print_text(result: dict[str, Any], indent: int = 0) -> None:
    pad = '  ' * indent
    for k, v in result.items():
        if isinstance(v, dict):
            print(f'{pad}{k}:')
            _print_text(v, indent + 1)
        elif isinstance(v, float):
            print(f'{pad}{k}: {v:.6g}')
        elif isinstance(v, list) and len(v) > 12:
            print(f'{pad}{k}: [{len(v)} values]')
        else:
            print(f'{pad}{k}: {v}')


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='jackknife',
        description='Tractor-semitrailer jackknife warning: models, simulation, observer and studies.')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def add_json_flag(p: argparse.ArgumentParser) -> None:
    """The common ``--json`` option."""
    p.add_argument('--json', action='store_true', help='print the result as one JSON object')


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = args.func(args)
    except CommandError as exc:
        if getattr(args, 'json', False):
            print(json.dumps({'error': str(exc)}))
        else:
            print(f'jackknife {args.command}: error: {exc}', file=sys.stderr)
        return 2
    if result is None:
        return 0
    if getattr(args, 'json', False):
        print(json.dumps(jsonable(result)))
    elif getattr(args, 'text', None) is not None:
        # A subcommand may render its own table for people; --json stays the scripting interface.
        print(args.text(result))
    else:
        _print_text(jsonable(result))
    return EXIT_PARTIAL if result.get('partial') is True else 0


if __name__ == '__main__':
    sys.exit(main())

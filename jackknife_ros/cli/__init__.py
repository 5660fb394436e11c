"""The ``jackknife`` command: one subcommand per tool, each with ``--help`` and ``--json``.

Every subcommand module defines ``register(subparsers)``, which adds its parser and sets
``func(args) -> dict``. ``main`` prints the returned mapping as one JSON object with ``--json``,
or as readable text otherwise, so that results can be scripted. Exit status: 0; 2 for a
:class:`CommandError`; 3 when the result says ``partial: true`` (it was computed from a damaged or
cut bag: data was lost, and the result names what).

Bad input — an option out of its physical range (:func:`number_arg`, :func:`setting_arg`, the
project's one number check), an unreadable or invalid file, an unknown name — is one line naming
the option or file, the value and what is allowed (a JSON ``error`` with ``--json``) and exit
status 2; never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import json
import sys
from typing import Any, Callable, NoReturn, Sequence

from jackknife_ros.common.config import ConfigError, Setting
from jackknife_ros.common.numbers import number_problem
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


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are :class:`CommandError` (one line, not usage + exit)."""

    def error(self, message: str) -> NoReturn:
        raise CommandError(f'{message} (see {self.prog} --help)')


def number_arg(*, gt: float | None = None, ge: float | None = None, lt: float | None = None,
               le: float | None = None, integer: bool = False, unit: str = '') -> Callable[[str], Any]:
    """An argparse ``type`` for a bounded number: the message names the value and what is allowed."""
    def parse(text: str) -> Any:
        try:
            value: Any = int(text) if integer else float(text)
        except ValueError:
            value = text
        problem = number_problem(value, gt=gt, ge=ge, lt=lt, le=le, integer=integer, unit=unit)
        if problem:
            raise argparse.ArgumentTypeError(problem)
        return value
    parse.__name__ = 'integer' if integer else 'number'
    return parse


def setting_arg(s: Setting) -> Callable[[str], Any]:
    """An argparse ``type`` with the bounds of a declared setting (value in the setting's file unit)."""
    return number_arg(gt=s.gt, ge=s.ge, lt=s.lt, le=s.le, integer=s.kind == 'int', unit=s.unit)


#: Random seeds: numpy takes 0 … 2³² − 1.
SEED = number_arg(ge=0, le=2 ** 32 - 1, integer=True)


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
    parser = _Parser(
        prog='jackknife',
        description='Tractor-semitrailer jackknife warning: models, simulation, observer and studies.')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def add_json_flag(p: argparse.ArgumentParser) -> None:
    """The common ``--json`` option."""
    p.add_argument('--json', action='store_true', help='print the result as one JSON object')


def _fail(message: str, as_json: bool) -> int:
    if as_json:
        print(json.dumps({'error': message}))
    else:
        print(f'error: {message}', file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except CommandError as exc:
        return _fail(str(exc), '--json' in argv)
    as_json = getattr(args, 'json', False)
    try:
        result = args.func(args)
    except CommandError as exc:
        return _fail(f'jackknife {args.command}: {exc}', as_json)
    except (ConfigError, OSError) as exc:
        # A configuration a command reads deep inside (a scenario's vehicle, brakes, ...).
        return _fail(f'jackknife {args.command}: {exc}', as_json)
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

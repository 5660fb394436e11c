"""YAML reading shared by every config loader: YAML 1.2 numbers and errors that name the file."""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``3.8e5`` and ``1e-3`` as floats.

    PyYAML implements YAML 1.1, where an exponent needs a dot and a sign (``3.8e+5``); the
    1.2 form is what people type, and reading it as a string would only fail later, far away.
    """


_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'''^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                   |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                   |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                   |[-+]?\.(?:inf|Inf|INF)
                   |\.(?:nan|NaN|NAN))$''', re.X),
    list('-+0123456789.'))


class YamlError(ValueError):
    """A YAML file cannot be read or parsed; the message names the file and the line."""


def parse_yaml(text: str, source: str = '<string>') -> Any:
    """Parse YAML text with the project's loader."""
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - _Loader is a SafeLoader
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark is not None else ''
        problem = getattr(exc, 'problem', None) or str(exc)
        raise YamlError(f'{source}: not valid YAML{where}: {problem}') from None


def read_yaml(path: str | Path) -> Any:
    """Read and parse a YAML file."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise YamlError(f'{p}: cannot read: {exc.strerror or exc}') from None
    return parse_yaml(text, str(p))

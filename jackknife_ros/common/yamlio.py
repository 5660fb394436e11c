"""YAML reading shared by every config loader: YAML 1.2 numbers, no duplicate keys, errors that
name the file."""
from __future__ import annotations

import copy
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


def _mapping_without_duplicates(loader: _Loader, node: yaml.MappingNode, deep: bool = False) -> dict:
    # PyYAML keeps the last of two equal keys silently; in a config that hides a typo or a
    # half-finished edit, so a repeated key is an error naming its line.
    seen: dict[Any, int] = {}
    for key_node, _value in node.value:
        if key_node.tag == 'tag:yaml.org,2002:merge':
            continue            # `<<: *anchor` entries may be overridden by the keys beside them
        key = loader.construct_object(key_node, deep=deep)
        try:
            first = seen.get(key)
        except TypeError:
            continue            # unhashable key: construct_mapping reports it
        if first is not None:
            raise yaml.constructor.ConstructorError(
                None, None, f'duplicate key {key!r} (first at line {first + 1})', key_node.start_mark)
        seen[key] = key_node.start_mark.line
    return loader.construct_mapping(node, deep=deep)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_without_duplicates)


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


#: Parsed documents by (source, text): a simulation reads its vehicle, plant and brake files on
#: every run, and parsing them cost a quarter of a ten-second scenario. Callers get a deep copy.
_PARSED: dict[tuple[str, str], Any] = {}
_PARSED_MAX = 64


def read_yaml(path: str | Path) -> Any:
    """Read and parse a YAML file (a file whose text is unchanged is parsed once per process)."""
    p = Path(path)
    try:
        text = p.read_text(encoding='utf-8')
    except OSError as exc:
        raise YamlError(f'{p}: cannot read: {exc.strerror or exc}') from None
    except UnicodeDecodeError as exc:
        raise YamlError(f'{p}: not UTF-8 text (byte {exc.start}: {exc.object[exc.start:exc.start + 1]!r})') from None
    key = (str(p), text)
    if key not in _PARSED:
        if len(_PARSED) >= _PARSED_MAX:
            _PARSED.clear()
        _PARSED[key] = parse_yaml(text, str(p))
    return copy.deepcopy(_PARSED[key])

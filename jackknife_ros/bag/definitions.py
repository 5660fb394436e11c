"""Message definitions and type hashes found on disk, without importing ROS.

rosbag2 stores, for every topic type, the ``.msg`` text with all of its dependencies appended: for
each nested type not seen before (depth first, each type's dependencies in sorted order) a line of 80
``=``, a line ``MSG: <name as written in the .msg>`` and that type's file text. :func:`full_text`
rebuilds exactly that string from the ``share/<pkg>/msg/<Type>.msg`` files that the ROS wheels
install, so a bag written here carries the same schema as one written by ``ros2 bag record``.

The type hash (``RIHS01_…``, REP 2011) is read from ``share/<pkg>/msg/<Type>.json``, which rosidl
generates next to every ``.msg``.

Search path: every prefix on ``AMENT_PREFIX_PATH`` in order, then the interpreter's ``sys.prefix``
(the venv, where the PyPI ROS wheels put ``share/``).
"""
from __future__ import annotations

import functools
import json
import os
import re
import sys
from pathlib import Path

from jackknife_ros.bag.errors import DefinitionNotFoundError

#: Schema encodings as rosbag2 names them.
ENCODING_MSG = 'ros2msg'
ENCODING_IDL = 'ros2idl'

DELIMITER = '=' * 80 + '\n'

# The same field-type pattern rosbag2 uses on .msg text (type at the start of a line, optional
# array suffix, then whitespace), so that the dependency set, and hence the text, is identical.
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+', re.ASCII)
_IDL_INCLUDE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)', re.ASCII)
_PRIMITIVES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                         'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string'})
_ROS_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_NAME = re.compile(rf'^({_ROS_NAME})/(?:({_ROS_NAME})/)?({_ROS_NAME})$', re.ASCII)
_MAX_DEPTH = 50


def search_prefixes() -> list[Path]:
    """Install prefixes searched for ``share/<pkg>``: ``AMENT_PREFIX_PATH`` then ``sys.prefix``."""
    prefixes = [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    return prefixes


def split_type_name(msg_type: str) -> tuple[str, str, str]:
    """``'sensor_msgs/msg/Imu'`` or ``'sensor_msgs/Imu'`` → ``('sensor_msgs', 'msg', 'Imu')``."""
    m = _TYPE_NAME.match(msg_type) if isinstance(msg_type, str) else None
    if m is None:
        raise DefinitionNotFoundError(
            f'{msg_type!r} is not a ROS interface type name (expected pkg/msg/Type or pkg/Type)')
    return m.group(1), m.group(2) or 'msg', m.group(3)


def find_interface_file(msg_type: str, suffix: str) -> Path:
    """Path of ``share/<pkg>/<ns>/<Type><suffix>`` on the search path (first prefix wins)."""
    pkg, ns, name = split_type_name(msg_type)
    for prefix in search_prefixes():
        cand = prefix / 'share' / pkg / ns / (name + suffix)
        if cand.is_file():
            return cand
    looked = ', '.join(str(p / 'share' / pkg / ns) for p in search_prefixes())
    raise DefinitionNotFoundError(f'no {name}{suffix} for {msg_type} (looked in {looked})')


def _dependencies(text: str, fmt: str, package: str) -> list[str]:
    """Nested type names referenced by one definition, sorted as rosbag2's std::set orders them."""
    if fmt == ENCODING_MSG:
        deps = {t if '/' in t else f'{package}/{t}' for t in _MSG_FIELD_TYPE.findall(text)
                if t not in _PRIMITIVES}
    else:
        deps = set(_IDL_INCLUDE.findall(text))
    # std::set<std::string> compares bytes; sorting the UTF-8 encodings gives the same order.
    return sorted(deps, key=lambda s: s.encode())


def _tree_text(msg_type: str, fmt: str) -> str:
    """The definition of ``msg_type`` in ``fmt`` with its dependencies appended as rosbag2 does."""
    kind, suffix = ('MSG: ', '.msg') if fmt == ENCODING_MSG else ('IDL: ', '.idl')
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise DefinitionNotFoundError(f'{msg_type}: definitions nest deeper than {_MAX_DEPTH}')
        path = find_interface_file(name, suffix)
        try:
            text = path.read_bytes().decode('utf-8')
        except (OSError, UnicodeDecodeError) as exc:
            raise DefinitionNotFoundError(f'{path}: cannot read: {exc}') from None
        out = [text]
        for dep in _dependencies(text, fmt, split_type_name(name)[0]):
            if dep not in seen:
                seen.add(dep)
                out.append('\n' + DELIMITER + kind + dep + '\n' + append(dep, depth - 1))
        return ''.join(out)

    root = append(msg_type, _MAX_DEPTH)
    return DELIMITER + kind + msg_type + '\n' + root if fmt == ENCODING_IDL else root


def full_text(msg_type: str) -> tuple[str, str]:
    """``(encoding, text)`` of the schema rosbag2 writes for ``msg_type``.

    The ``.msg`` form (encoding ``ros2msg``) when every definition in the tree has a ``.msg`` file,
    else the ``.idl`` form (``ros2idl``), as rosbag2 falls back. Raises
    :class:`DefinitionNotFoundError` when neither exists.
    """
    return _full_text(msg_type, tuple(search_prefixes()))


@functools.lru_cache(maxsize=None)
def _full_text(msg_type: str, prefixes: tuple[Path, ...]) -> tuple[str, str]:
    del prefixes  # part of the cache key only: a changed AMENT_PREFIX_PATH must not hit the cache
    split_type_name(msg_type)
    try:
        return ENCODING_MSG, _tree_text(msg_type, ENCODING_MSG)
    except DefinitionNotFoundError as msg_err:
        try:
            return ENCODING_IDL, _tree_text(msg_type, ENCODING_IDL)
        except DefinitionNotFoundError:
            raise msg_err from None


def type_hash(msg_type: str) -> str:
    """The ``RIHS01_…`` type description hash of ``msg_type`` from its rosidl ``.json`` file."""
    path = find_interface_file(msg_type, '.json')
    want = '/'.join(split_type_name(msg_type))   # the pkg/msg/Type form
    try:
        doc = json.loads(path.read_text(encoding='utf-8'))
        value = next(e['hash_string'] for e in doc['type_hashes'] if e['type_name'] == want)
    except (OSError, ValueError, KeyError, TypeError, StopIteration) as exc:
        raise DefinitionNotFoundError(f'{path}: no type hash for {want}: {exc!r}') from None
    if not (isinstance(value, str) and re.fullmatch(r'RIHS01_[0-9a-f]{64}', value)):
        raise DefinitionNotFoundError(f'{path}: malformed type hash {value!r} for {want}')
    return value

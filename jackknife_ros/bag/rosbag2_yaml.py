"""YAML in the layout rosbag2 writes (yaml-cpp block style), rosbag2's bag metadata, and the
``.mcap`` file of a rosbag2 bag directory.

rosbag2 serialises its metadata with yaml-cpp: block maps and sequences, a sequence under a key
indented by two, ``""`` for the empty string, ``~`` for null, ``[]`` for an empty sequence. Readers
parse it as YAML, so only the structure matters for them; printing the same layout keeps a bag
written here diffable against one written by ``ros2 bag record``.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml

from jackknife_ros.bag.errors import BagError, BagUnreadableError

#: rosbag2 metadata format version of Jazzy (offered QoS as a list, policies as names).
METADATA_VERSION = 9


def _scalar(value: Any) -> str:
    if value is None:
        return '~'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    text = str(value)
    plain_ok = (text != '' and text == text.strip() and '\n' not in text
                and not text.startswith(('"', "'", '-', '[', '{', '&', '*', '!', '|', '>', '%',
                                         '@', '`', '#', '?', ':', ','))
                and ': ' not in text and ' #' not in text)
    if plain_ok:
        try:
            plain_ok = yaml.safe_load(text) == text
        except yaml.YAMLError:
            plain_ok = False
    return text if plain_ok else json.dumps(text, ensure_ascii=False)


def _is_block(value: Any) -> bool:
    return isinstance(value, (dict, list, tuple)) and len(value) > 0


def _emit_map(node: dict[str, Any], col: int, first_prefix: str, lines: list[str]) -> None:
    for i, (key, value) in enumerate(node.items()):
        lead = first_prefix if i == 0 else ' ' * col
        if isinstance(value, dict) and value:
            lines.append(f'{lead}{key}:')
            _emit_map(value, col + 2, ' ' * (col + 2), lines)
        elif isinstance(value, (list, tuple)) and value:
            lines.append(f'{lead}{key}:')
            _emit_seq(value, col + 2, lines)
        elif isinstance(value, (list, tuple)):
            lines.append(f'{lead}{key}: []')
        elif isinstance(value, dict):
            lines.append(f'{lead}{key}: {{}}')
        else:
            lines.append(f'{lead}{key}: {_scalar(value)}')


def _emit_seq(items: Any, col: int, lines: list[str]) -> None:
    for item in items:
        if isinstance(item, dict) and item:
            _emit_map(item, col + 2, ' ' * col + '- ', lines)
        elif _is_block(item):
            raise ValueError('nested sequences are not part of the rosbag2 metadata layout')
        else:
            lines.append(' ' * col + '- ' + _scalar(item))


def dump(node: Any) -> str:
    """``YAML::Dump``-style text of a map or a sequence (no trailing newline, as yaml-cpp)."""
    lines: list[str] = []
    if isinstance(node, dict):
        if not node:
            return '{}'
        _emit_map(node, 0, '', lines)
    elif isinstance(node, (list, tuple)):
        if not node:
            return '[]'
        _emit_seq(node, 0, lines)
    else:
        return _scalar(node)
    return '\n'.join(lines)


def bag_metadata(*, file_name: str, start_ns: int, end_ns: int, message_count: int,
                 topics: list[dict[str, Any]], ros_distro: str) -> dict[str, Any]:
    """rosbag2 ``BagMetadata`` (version 9) of a single-file MCAP bag.

    ``topics``: one dict per topic with ``name``, ``type``, ``serialization_format``,
    ``offered_qos_profiles`` (list of dicts), ``type_description_hash`` and ``message_count``.
    Times in ns; ``start_ns``/``end_ns`` are the first and last log times (0 when empty).
    """
    duration = max(0, end_ns - start_ns)
    return {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start_ns},
        'message_count': message_count,
        'topics_with_message_count': [
            {'topic_metadata': {'name': t['name'], 'type': t['type'],
                                'serialization_format': t['serialization_format'],
                                'offered_qos_profiles': t['offered_qos_profiles'],
                                'type_description_hash': t['type_description_hash']},
             'message_count': t['message_count']}
            for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [file_name],
        'files': [{'path': file_name, 'starting_time': {'nanoseconds_since_epoch': start_ns},
                   'duration': {'nanoseconds': duration}, 'message_count': message_count}],
        'custom_data': None,
        'ros_distro': ros_distro,
    }


def bag_file(path: Path) -> Path:
    """A rosbag2 bag directory → its single ``.mcap`` file; a file → itself."""
    if not path.is_dir():
        return path
    files: list[Path] = []
    meta = path / 'metadata.yaml'
    if meta.is_file():
        from jackknife_ros.common.yamlio import YamlError, read_yaml
        try:
            doc = read_yaml(meta)
            files = [path / str(r) for r in doc['rosbag2_bagfile_information']['relative_file_paths']]
        except (YamlError, KeyError, TypeError) as exc:
            raise BagUnreadableError(f'{meta}: not rosbag2 metadata ({exc})') from None
    else:
        files = sorted(path.glob('*.mcap'))
    if len(files) != 1:
        raise BagError(f'{path}: a bag directory with {len(files)} files '
                       f'({", ".join(f.name for f in files) or "none"}); open one .mcap file')
    return files[0]

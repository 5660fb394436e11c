"""YAML in the layout rosbag2 writes (yaml-cpp block style), and the ``.mcap`` file of a rosbag2
bag directory.

rosbag2 serialises its metadata with yaml-cpp: block maps and sequences, a sequence under a key
indented by two, ``""`` for the empty string, ``~`` for null, ``[]`` for an empty sequence. Readers
parse it as YAML, so only the structure matters to them; PyYAML set up to print the same layout
keeps a bag written here diffable against one written by ``ros2 bag record``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from jackknife_ros.bag.errors import BagError, BagUnreadableError

#: rosbag2 metadata format version of Jazzy (offered QoS as a list, policies as names).
METADATA_VERSION = 9


class _YamlCppDumper(yaml.SafeDumper):
    """PyYAML with yaml-cpp's choices: indented sequences, no anchors, ``~`` and ``""``."""

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        return super().increase_indent(flow, False)

    def ignore_aliases(self, data: Any) -> bool:
        return True


_YamlCppDumper.add_representer(
    type(None), lambda d, _: d.represent_scalar('tag:yaml.org,2002:null', '~'))
_YamlCppDumper.add_representer(
    str, lambda d, s: d.represent_scalar('tag:yaml.org,2002:str', s, style='"' if not s else None))


def dump(node: Any) -> str:
    """``YAML::Dump``-style text of a map or a sequence (no trailing newline, as yaml-cpp)."""
    return yaml.dump(node, Dumper=_YamlCppDumper, sort_keys=False, default_flow_style=False,
                     width=2**31, allow_unicode=True).rstrip('\n')


def bag_file(path: Path) -> Path:
    """A rosbag2 bag directory → its single ``.mcap`` file; a file → itself."""
    if not path.is_dir():
        return path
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

"""Where the package's configuration lives, in a source checkout and in a colcon install."""
from __future__ import annotations

import os
from pathlib import Path

PACKAGE = 'jackknife_ros'


def config_dir() -> Path:
    """The ``config/`` directory: the source tree's when run from a checkout, else ``share/``.

    Looked up without importing ROS: next to the package sources first (editable installs and
    checkouts), then ``<prefix>/share/jackknife_ros/config`` for every prefix on
    ``AMENT_PREFIX_PATH`` (a colcon or apt install), then the running interpreter's prefix.
    """
    here = Path(__file__).resolve().parents[2] / 'config'
    if here.is_dir():
        return here
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(os.sys.prefix)
    for prefix in prefixes:
        cand = Path(prefix) / 'share' / PACKAGE / 'config'
        if cand.is_dir():
            return cand
    raise FileNotFoundError(f'cannot find the {PACKAGE} config directory (looked in {here} and '
                            f'share/{PACKAGE}/config under AMENT_PREFIX_PATH and {os.sys.prefix})')


def resolve_config(name: str | os.PathLike[str], prefix: str = '', subdir: str = '',
                   suffix: str = '.yaml') -> Path:
    """Resolve a user-given config reference.

    An existing path is returned as is. Otherwise ``name`` is looked up in ``config/<subdir>``, with
    and without ``prefix`` and ``suffix``: ``half_gvw`` → ``config/vehicle_half_gvw.yaml``.
    A name that matches nothing is returned unchanged so that the loader reports the missing file.
    """
    p = Path(name)
    if p.exists():
        return p
    try:
        base = config_dir() / subdir
    except FileNotFoundError:
        return p
    stem = p.name
    for cand in (stem, stem + suffix, prefix + stem, prefix + stem + suffix):
        if (base / cand).is_file():
            return base / cand
    return p

"""package.xml names every runtime dependency the code imports (with its rosdep key, or as a
pip-only package in its comment)."""
from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET

from conftest import REPO

#: Import name -> rosdep key.
ROSDEP = {
    'rclpy': 'rclpy', 'rcl_interfaces': 'rcl_interfaces', 'builtin_interfaces': 'builtin_interfaces',
    'std_msgs': 'std_msgs', 'sensor_msgs': 'sensor_msgs', 'geometry_msgs': 'geometry_msgs',
    'nav_msgs': 'nav_msgs', 'diagnostic_msgs': 'diagnostic_msgs', 'visualization_msgs': 'visualization_msgs',
    'rosgraph_msgs': 'rosgraph_msgs', 'numpy': 'python3-numpy', 'scipy': 'python3-scipy',
    'yaml': 'python3-yaml', 'can': 'python3-can', 'matplotlib': 'python3-matplotlib',
    'zstandard': 'python3-zstandard', 'lz4': 'python3-lz4', 'tqdm': 'python3-tqdm', 'numba': 'python3-numba',
    'msgpack': 'python3-msgpack',
}
#: Import name -> pip package without a rosdep key (named in package.xml's comment).
PIP_ONLY = {'cantools': 'cantools', 'mcap': 'mcap', 'mcap_ros2': 'mcap-ros2-support', 'rosbags': 'rosbags'}
#: Optional cluster executors of the studies (docs/studies.md), not dependencies.
OPTIONAL = {'ray', 'dask', 'distributed'}


def _third_party_imports() -> set[str]:
    found: set[str] = set()
    for pkg in ('jackknife_ros', 'sim_nodes'):
        for path in (REPO / pkg).rglob('*.py'):
            for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
                if isinstance(node, ast.Import):
                    found |= {a.name.split('.')[0] for a in node.names}
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    found.add(node.module.split('.')[0])
    return found - set(sys.stdlib_module_names) - {'jackknife_ros', 'sim_nodes', '__future__'} - OPTIONAL


def test_every_runtime_import_is_a_declared_dependency():
    text = (REPO / 'package.xml').read_text(encoding='utf-8')
    exec_depends = {e.text for e in ET.fromstring(text).iter('exec_depend')}
    imports = _third_party_imports()
    unknown = imports - set(ROSDEP) - set(PIP_ONLY)
    assert not unknown, f'imported but not classified here: {unknown}'
    for name in imports & set(ROSDEP):
        assert ROSDEP[name] in exec_depends, f'{name}: <exec_depend>{ROSDEP[name]}</exec_depend> missing'
    runtime_comment = text[text.index('Runtime, pip only'):text.index('<test_depend>')]
    for name in imports & set(PIP_ONLY):
        assert PIP_ONLY[name] in runtime_comment, f'{name}: pip-only runtime dependency not named'

"""`colcon build` installs the ament_python layout that `ros2 run jackknife_ros <exe>` expects."""
from __future__ import annotations

import configparser
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
COLCON = Path(sys.executable).parent / 'colcon'


def _declared_console_scripts() -> list[str]:
    """Console scripts as setuptools sees them (from a fresh egg_info of the sources)."""
    out = subprocess.run([sys.executable, '-c', (
        'import runpy, setuptools, sys\n'
        'captured = {}\n'
        'setuptools.setup = lambda **kw: captured.update(kw)\n'
        'runpy.run_path("setup.py")\n'
        'print("\\n".join(captured["entry_points"]["console_scripts"]))')],
        cwd=REPO, capture_output=True, text=True, check=True)
    return [ln.split('=')[0].strip() for ln in out.stdout.splitlines() if ln.strip()]


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory) -> Path:
    if not COLCON.exists():
        pytest.skip('colcon is not installed in this environment')
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / 'jackknife_ros'
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(
        '.venv', '.git', 'build', 'install', 'log', '__pycache__', '*.egg-info', 'bags', 'docs', 'out'))
    env = dict(os.environ, COLCON_HOME=str(ws / '.colcon'))
    res = subprocess.run([str(COLCON), 'build', '--base-paths', 'src', '--event-handlers',
                          'console_direct-'], cwd=ws, env=env, capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return ws / 'install'


@pytest.mark.slow
def test_every_console_script_is_in_lib_pkg(colcon_install):
    lib = colcon_install / 'jackknife_ros' / 'lib' / 'jackknife_ros'
    declared = _declared_console_scripts()
    assert 'jackknife' in declared
    for exe in declared:
        path = lib / exe
        assert path.is_file(), f'{exe} missing from {lib}'
        assert os.access(path, os.X_OK)


@pytest.mark.slow
def test_share_has_marker_manifest_and_config(colcon_install):
    share = colcon_install / 'jackknife_ros' / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'jackknife_ros').is_file()
    assert (share / 'jackknife_ros' / 'package.xml').is_file()
    for name in ('vehicle_half_gvw.yaml', 'vehicle_empty.yaml'):
        assert (share / 'jackknife_ros' / 'config' / name).is_file()


@pytest.mark.slow
def test_ament_index_finds_the_package(colcon_install):
    prefix = colcon_install / 'jackknife_ros'
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix) + os.pathsep + os.environ.get('AMENT_PREFIX_PATH', ''))
    code = ('from ament_index_python.packages import get_package_share_directory, get_package_prefix\n'
            'print(get_package_prefix("jackknife_ros")); print(get_package_share_directory("jackknife_ros"))')
    res = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True, check=True)
    lines = res.stdout.split()
    assert Path(lines[0]) == prefix
    assert Path(lines[1]) == prefix / 'share' / 'jackknife_ros'


@pytest.mark.slow
def test_installed_cli_runs_from_the_install_tree(colcon_install):
    prefix = colcon_install / 'jackknife_ros'
    site = next(prefix.glob('lib/python3*/site-packages'))
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(prefix))
    res = subprocess.run([sys.executable, str(prefix / 'lib' / 'jackknife_ros' / 'jackknife'),
                          'linear', '--vehicle', 'half_gvw', '--speed', '10', '--json'],
                         env=env, capture_output=True, text=True, timeout=60, cwd='/')
    assert res.returncode == 0, res.stderr
    assert '"eigenvalues"' in res.stdout


def test_setup_cfg_puts_scripts_in_lib_pkg():
    cfg = configparser.ConfigParser()
    cfg.read(REPO / 'setup.cfg')
    assert cfg['develop']['script_dir'] == '$base/lib/jackknife_ros'
    assert cfg['install']['install_scripts'] == '$base/lib/jackknife_ros'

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
    # The checkout's numba cache (``__pycache__/*.nbi, *.nbc``, from ``make venv``'s warmup) comes
    # along: the build installs it, so the node tests start without compiling (setup.py).
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(
        '.venv', '.git', 'build', 'install', 'log', '*.pyc', '*.egg-info', 'bags', 'docs', 'out'))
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


# --------------------------------------------------------------------------------------------------
# Every installed node executable starts, runs, and exits 0 on SIGINT.
# --------------------------------------------------------------------------------------------------
NODE_EXECUTABLES = ('truck_plant', 'brake_controller', 'ekf_observer', 'j1939_bridge',
                    'mcap_recorder', 'bag_player', 'stability_controller')


def _install_env(colcon_install: Path, domain: int) -> dict[str, str]:
    prefix = colcon_install / 'jackknife_ros'
    site = next(prefix.glob('lib/python3*/site-packages'))
    return dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(prefix),
                ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')


def _small_bag(path: Path) -> Path:
    """Two seconds of steady straight driving at 15 m/s as sensor topics (100 Hz)."""
    import numpy as np

    from jackknife_ros.bag.sensor_bag import write_sensor_bag
    from jackknife_ros.observer.sensor_frame import SensorFrame
    frames = [SensorFrame(t=k * 0.01, yaw_rate=0.0, lateral_accel=0.0, longitudinal_accel=0.0,
                          imu_stamp=k * 0.01, handwheel_angle=0.0, steering_stamp=k * 0.01,
                          wheel_speed=np.full(10, 15.0), wheel_speed_stamp=k * 0.01)
              for k in range(200)]
    return write_sensor_bag(path, frames)


def _node_args(exe: str, tmp: Path) -> list[str]:
    """``--ros-args`` each node needs to run on its own (no partner process, no real bus)."""
    channel = f'layout-{exe}-{os.getpid()}'
    return {
        # realtime: free-running without a brake node (lockstep would wait for its answers)
        'truck_plant': ['-p', 'timing_mode:=realtime', '-p', f'can_channel:={channel}'],
        'brake_controller': ['-p', f'can_channel:={channel}'],
        'ekf_observer': ['-p', 'trigger:=imu', '-p', 'vehicle:=half_gvw'],
        'j1939_bridge': ['-p', f'can_channel:={channel}'],
        'mcap_recorder': ['-p', f'output:={tmp / "rec"}'],
        'bag_player': ['-p', f'bag:={_small_bag(tmp / "small.mcap")}', '-p', 'loop:=true'],
        'stability_controller': ['-p', f'can_channel:={channel}'],
    }[exe]


@pytest.mark.slow
def test_the_build_installs_the_checkouts_kernel_cache(colcon_install):
    """numba's cache of the checkout (``jackknife warmup``) is installed next to each module; numba
    takes an index only for the very source it was written for (a hash of the file)."""
    site = next((colcon_install / 'jackknife_ros').glob('lib/python3*/site-packages'))
    cached = sorted(p.relative_to(REPO) for pkg in ('jackknife_ros', 'sim_nodes')
                    for p in (REPO / pkg).rglob('__pycache__/*.nbi'))
    if not cached:
        pytest.skip('the checkout has no numba cache (run `jackknife warmup`)')
    for rel in cached:
        assert (site / rel).is_file(), rel
    sources = {rel.parent.parent / (rel.name.split('.')[0] + '.py') for rel in cached}
    for src in sorted(sources):
        assert (site / src).read_bytes() == (REPO / src).read_bytes(), src


@pytest.mark.slow
def test_installed_python_is_the_install_trees(colcon_install, tmp_path):
    """The node tests below run the installed code, not the editable install of the checkout."""
    res = subprocess.run([sys.executable, '-c', 'import jackknife_ros, sim_nodes; '
                          'print(jackknife_ros.__file__); print(sim_nodes.__file__)'],
                         env=_install_env(colcon_install, 0), capture_output=True, text=True,
                         cwd=tmp_path, check=True)
    for line in res.stdout.split():
        assert Path(line).is_relative_to(colcon_install), line


@pytest.mark.slow
@pytest.mark.parametrize('exe', NODE_EXECUTABLES)
def test_installed_node_starts_and_exits_cleanly_on_sigint(colcon_install, ros_context, tmp_path, exe):
    import signal
    import time

    from _processes import stop_cleanly
    from rclpy.node import Node

    path = colcon_install / 'jackknife_ros' / 'lib' / 'jackknife_ros' / exe
    env = _install_env(colcon_install, ros_context.get_domain_id())
    proc = subprocess.Popen([str(path), '--ros-args', *_node_args(exe, tmp_path)], env=env, cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    probe = Node('layout_probe', context=ros_context)
    try:
        # Running = the node is built: in the ROS graph and publishing /diagnostics, which every
        # node but the recorder creates after loading its kernels (a fresh install compiles them:
        # tens of seconds on a loaded machine).
        def built() -> bool:
            if exe not in probe.get_node_names():
                return False
            if exe == 'mcap_recorder':
                return True
            return any(name == '/diagnostics'
                       for name, _ in probe.get_publisher_names_and_types_by_node(exe, '/'))
        end = time.monotonic() + 240.0
        while proc.poll() is None and time.monotonic() < end and not built():
            time.sleep(0.2)
        assert proc.poll() is None, f'{exe} exited early ({proc.returncode}): {proc.communicate()[0][-3000:]}'
        assert built(), f'{exe} never finished starting'
        time.sleep(2.0)
        assert proc.poll() is None, f'{exe} died while running: {proc.communicate()[0][-3000:]}'
        out = stop_cleanly(proc, signal.SIGINT, timeout=15)
    finally:
        probe.destroy_node()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    if exe == 'mcap_recorder':
        # closed on the signal: a complete bag with rosbag2's metadata
        from jackknife_ros.bag import BagReader
        assert (tmp_path / 'rec' / 'metadata.yaml').is_file()
        with BagReader(tmp_path / 'rec') as reader:
            assert reader.recovery.complete

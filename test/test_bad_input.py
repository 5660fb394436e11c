"""Bad input, tried as a hostile user would: every CLI command and every node gets one clear line
(the option, parameter or file, the value and what is allowed), a non-zero exit, never a
traceback; physically meaningless values are refused at the edge."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import CONFIG, REPO, next_domain_id

from jackknife_ros.cli import main

BAG = REPO / 'bags' / 'bit-half-mu055-abson-drum-full-seed0'
BIN = Path(sys.executable).parent


@pytest.fixture(scope='module')
def files(tmp_path_factory) -> dict[str, Path]:
    """Damaged configuration files and bags, by kind."""
    d = tmp_path_factory.mktemp('bad')
    good_vehicle = (CONFIG / 'vehicle_half_gvw.yaml').read_text()
    out = {}

    def write(name: str, data: bytes | str) -> None:
        p = d / name
        p.write_bytes(data if isinstance(data, bytes) else data.encode())
        out[name.split('.')[0]] = p

    write('latin1.yaml', 'name: café\nm1: 8812\n'.encode('latin-1'))
    write('binary.yaml', bytes(range(256)))
    write('dupkey.yaml', good_vehicle + 'm1: 9000.0\n')
    write('truncated.yaml', good_vehicle[:good_vehicle.index('axles:') + 14])
    write('listroot.yaml', '- 1\n- 2\n')
    write('negmass.yaml', good_vehicle.replace('m1: 8812.0', 'm1: -8812.0'))
    write('hugemass.yaml', good_vehicle.replace('m1: 8812.0', 'm1: 8.812e9'))
    write('nanstiff.yaml', good_vehicle.replace('C1: 3.8193e5', 'C1: .nan'))
    write('geometry.yaml', good_vehicle.replace('b2: 5.452', 'b2: 3.0'))
    write('unknownkey.yaml', good_vehicle + 'wheelbase: 5.0\n')
    write('cycle.yaml', 'derive_from: cycle.yaml\nremove_payload: [{mass: 1, x_behind_kingpin: 1}]\n')
    write('obs_gate.yaml', 'ekf:\n  gate_nis: -1\n')
    write('obs_mu.yaml', 'friction_mu: 40\n')
    write('obs_type.yaml', 'ekf:\n  yaw_rate_std: fast\n')
    write('obs_dup.yaml', 'ekf:\n  gate_nis: 9\n  gate_nis: 10\n')
    write('obs_latin1.yaml', '# réglage\nfriction_mu: 0.5\n'.encode('latin-1'))
    write('obs_hyst.yaml', 'kinematic:\n  speed_enter: 4.0\n  speed_exit: 3.0\n')
    write('obs_unknown.yaml', 'warning:\n  hitch_angle_limit: 8\n')
    write('brakes_latin1.yaml', 'pressure: {reservoir_psi: 110}  # réservoir\n'.encode('latin-1'))
    write('garbage.mcap', os.urandom(4096))
    write('empty.mcap', b'')
    (d / 'emptydir').mkdir()
    out['emptydir'] = d / 'emptydir'
    return out


def _f(files, name):
    return str(files[name])


# (argv, words the error line must contain). `{name}` is replaced by the path of files[name].
CLI_CASES = [
    # linear
    (['linear', '--speed', 'inf'], ['--speed', 'finite', 'inf']),
    (['linear', '--speed', 'nan'], ['--speed', 'nan']),
    (['linear', '--speed', '-3'], ['--speed', '(0, 60]', '-3']),
    (['linear', '--speed', '0'], ['--speed', '0']),
    (['linear', '--speed', '1e9'], ['--speed', '1000000000.0']),
    (['linear', '--speed', 'fast'], ['--speed', "'fast'"]),
    (['linear'], ['--speed', 'required']),
    (['linear', '--speed', '20', '--axles', '4'], ['--axles', '4']),
    (['linear', '--speed', '20', '--vehicle', 'no_such_truck'], ['no_such_truck', 'no such file', 'half_gvw']),
    (['linear', '--speed', '20', '--vehicle', '{latin1}'], ['latin1.yaml', 'not UTF-8']),
    (['linear', '--speed', '20', '--vehicle', '{binary}'], ['binary.yaml', 'not UTF-8']),
    (['linear', '--speed', '20', '--vehicle', '{dupkey}'], ['dupkey.yaml', "duplicate key 'm1'"]),
    (['linear', '--speed', '20', '--vehicle', '{truncated}'], ['truncated.yaml', 'not valid YAML']),
    (['linear', '--speed', '20', '--vehicle', '{listroot}'], ['listroot.yaml', 'mapping']),
    (['linear', '--speed', '20', '--vehicle', '{negmass}'], ['negmass.yaml', 'm1', '-8812']),
    (['linear', '--speed', '20', '--vehicle', '{hugemass}'], ['hugemass.yaml', 'm1', '(0, 100000] (kg)']),
    (['linear', '--speed', '20', '--vehicle', '{nanstiff}'], ['nanstiff.yaml', 'C1', 'finite']),
    (['linear', '--speed', '20', '--vehicle', '{geometry}'], ['geometry.yaml', 'b2', 'behind']),
    (['linear', '--speed', '20', '--vehicle', '{unknownkey}'], ['unknownkey.yaml', 'wheelbase', 'unknown key']),
    (['linear', '--speed', '20', '--vehicle', '{cycle}'], ['cycle.yaml', 'derive_from', 'too deep']),
    (['linear', '--speed', '20', '--vehicle', '{emptydir}'], ['emptydir']),
    # tire
    (['tire', '--tire', 'drive', '--load-lb', '4000', '--slip-deg', '1e300'], ['--slip-deg', '[-90, 90]']),
    (['tire', '--tire', 'drive', '--load-lb', '4000', '--slip-deg', 'nan'], ['--slip-deg', 'nan']),
    (['tire', '--tire', 'drive', '--load-lb', '-1', '--slip-deg', '4'], ['--load-lb', '-1']),
    (['tire', '--tire', 'drive', '--load-lb', '1e9', '--slip-deg', '4'], ['--load-lb', '20000']),
    (['tire', '--tire', 'front', '--load-lb', '4000', '--slip-deg', '4'], ['--tire', 'front']),
    # sim, scenarios, drive-through
    (['sim', '--scenario', 'step-1deg', '--seed', '-1'], ['--seed', '-1', '4294967295']),
    (['sim', '--scenario', 'step-1deg', '--seed', '1.5'], ['--seed', "'1.5'"]),
    (['sim', '--scenario', 'step-1deg', '--seed', str(2 ** 40)], ['--seed']),
    (['sim', '--scenario', 'no-such-scenario'], ['no scenario named']),
    (['sim', '--scenario', ''], ['no scenario named']),
    (['sim'], ['--scenario', 'required']),
    (['drive-through', '--mu', '0'], ['--mu', 'in (0, 1.5]']),
    (['drive-through', '--mu', '7'], ['--mu', '7']),
    (['drive-through', '--mu', 'nan'], ['--mu', 'nan']),
    (['drive-through', '--mu', '0.5', '--radius', '1'], ['--radius', '[5, 10000]']),
    (['drive-through', '--mu', '0.5', '--lane-width', '0'], ['--lane-width']),
    (['drive-through', '--mu', '0.5', '--tolerance', '0'], ['--tolerance']),
    (['drive-through', '--mu', '0.5', '--vehicle', '{latin1}'], ['latin1.yaml', 'not UTF-8']),
    # brake-dyno, stop
    (['brake-dyno', '--brake', 'disc', '--command-psi', 'nan', '--speed-mph', '20'], ['--command-psi', 'nan']),
    (['brake-dyno', '--brake', 'disc', '--command-psi', '1000', '--speed-mph', '20'], ['--command-psi', '130']),
    (['brake-dyno', '--brake', 'disc', '--command-psi', '80', '--speed-mph', 'inf'], ['--speed-mph', 'inf']),
    (['brake-dyno', '--brake', 'disc', '--command-psi', '80', '--speed-mph', '20', '--release-at', '-1'],
     ['--release-at', '-1']),
    (['brake-dyno', '--brake', 'disc', '--command-psi', '80', '--speed-mph', '20', '--duration', '0'],
     ['--duration', '0']),
    (['brake-dyno', '--brake', 'disc', '--command-psi', '80', '--speed-mph', '20', '--inertia-kgm2', '0'],
     ['--inertia-kgm2']),
    (['brake-dyno', '--brake', 'disc', '--command-psi', '80', '--speed-mph', '20', '--hysteresis-ftlb', '-5'],
     ['--hysteresis-ftlb']),
    (['brake-dyno', '--brake', 'abs', '--command-psi', '80', '--speed-mph', '20'], ['--brake', 'abs']),
    (['stop', '--mu', '0.5', '--speed-kph', '1e9'], ['--speed-kph', '(0, 200] (km/h)']),
    (['stop', '--mu', '0.5', '--speed-kph', '-10'], ['--speed-kph', '-10']),
    (['stop', '--mu', '0', '--speed-kph', '50'], ['--mu']),
    (['stop', '--mu', 'inf', '--speed-kph', '50'], ['--mu', 'inf']),
    (['stop', '--mu', '0.5', '--speed-kph', '50', '--abs', 'maybe'], ['--abs', 'maybe']),
    (['stop', '--mu', '0.5', '--speed-kph', '50', '--brakes', 'hydraulic'], ['hydraulic']),
    (['stop', '--mu', '0.5', '--speed-kph', '50', '--brakes', '{brakes_latin1}'], ['brakes_latin1.yaml', 'UTF-8']),
    (['stop', '--mu', '0.5', '--speed-kph', '50', '--vehicle', '{dupkey}'], ['dupkey.yaml', 'duplicate']),
    # evaluate
    (['evaluate'], ['exactly one of']),
    (['evaluate', '--scenario', 'x', '--synthetic', 'y'], ['not allowed with']),
    (['evaluate', '--synthetic', 'step_1deg_60kph', '--mu', '-1'], ['--mu', '-1']),
    (['evaluate', '--synthetic', 'step_1deg_60kph', '--mu', '40'], ['--mu', '1.5']),
    (['evaluate', '--synthetic', 'step_1deg_60kph', '--seed', '-5'], ['--seed', '-5']),
    (['evaluate', '--synthetic', 'nope'], ['no synthetic run', 'nope']),
    (['evaluate', '--scenario', 'no-such-run'], ['no scenario']),
    (['evaluate', '--synthetic', 'step_1deg_60kph', '--config', '{obs_gate}'], ['obs_gate.yaml', 'ekf.gate_nis', '-1']),
    (['evaluate', '--synthetic', 'step_1deg_60kph', '--config', '{obs_mu}'], ['obs_mu.yaml', 'friction_mu', '40']),
    (['evaluate', '--synthetic', 'step_1deg_60kph', '--config', '{obs_type}'], ['obs_type.yaml', "'fast'"]),
    (['evaluate', '--synthetic', 'step_1deg_60kph', '--config', '{obs_dup}'], ['obs_dup.yaml', 'duplicate key']),
    (['evaluate', '--synthetic', 'step_1deg_60kph', '--config', '{obs_latin1}'], ['obs_latin1.yaml', 'UTF-8']),
    (['evaluate', '--synthetic', 'step_1deg_60kph', '--config', '{obs_hyst}'], ['kinematic.speed_exit']),
    (['evaluate', '--synthetic', 'step_1deg_60kph', '--config', '{obs_unknown}'],
     ['warning.hitch_angle_limit', 'unknown key']),
    (['evaluate', '--synthetic', 'step_1deg_60kph', '--vehicle-model', '{binary}'], ['binary.yaml', 'UTF-8']),
    (['evaluate', '--bag', '/nonexistent.mcap'], ['nonexistent']),
    (['evaluate', '--bag', '{garbage}'], ['garbage.mcap']),
    # bag info, replay
    (['bag', 'info', '/nonexistent/bag'], ['nonexistent']),
    (['bag', 'info', '{garbage}'], ['garbage.mcap', 'MCAP']),
    (['bag', 'info', '{empty}'], ['empty.mcap']),
    (['bag', 'info', '{emptydir}'], ['emptydir']),
    (['bag'], ['BAG_COMMAND']),
    (['replay', '{garbage}'], ['garbage.mcap']),
    (['replay', '/nonexistent/bag'], ['nonexistent']),
    (['replay', str(BAG), '--observer-config', '{obs_latin1}'], ['obs_latin1.yaml', 'UTF-8']),
    (['replay', str(BAG), '--observer-config', '{obs_gate}'], ['obs_gate.yaml', 'ekf.gate_nis']),
    (['replay', str(BAG), '--vehicle-model', 'no_such_truck'], ['no_such_truck']),
    (['replay', str(BAG), '--time-source', 'gps'], ['--time-source', 'gps']),
    # study, demo
    (['study', 'brake-in-turn', '--jobs', '0'], ['--jobs', '0']),
    (['study', 'brake-in-turn', '--seed', '-1'], ['--seed']),
    (['study', 'brake-in-turn', '--max-duration', '0'], ['--max-duration']),
    (['study', 'brake-in-turn', '--executor', 'slurm'], ['--executor', 'slurm']),
    (['study', 'detection', '--runs', '-1'], ['--runs', '-1']),
    (['study', 'detection', '--train-runs', 'many'], ['--train-runs', "'many'"]),
    (['study'], ['STUDY']),
    (['demo', '--seed', '-1'], ['--seed']),
    (['demo', '--scenario', 'no-such-scenario'], ['no scenario named']),
    # the command itself
    (['frobnicate'], ['frobnicate', 'invalid choice']),
    ([], ['COMMAND', 'required']),
]


def _argv(files, argv):
    return [a.format(**{k: str(v) for k, v in files.items()}) for a in argv]


@pytest.mark.parametrize('argv, words', CLI_CASES, ids=[' '.join(a)[:60] for a, _ in CLI_CASES])
def test_cli_bad_input_is_one_clear_line(capsys, files, argv, words):
    argv = _argv(files, argv)
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2
    assert 'Traceback' not in out + err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith('error: '), err
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.mark.parametrize('argv, words', CLI_CASES[:12], ids=[' '.join(a)[:60] for a, _ in CLI_CASES[:12]])
def test_cli_bad_input_with_json_is_one_error_object(capsys, files, argv, words):
    rc = main(_argv(files, argv) + ['--json'])
    out, err = capsys.readouterr()
    assert rc == 2 and 'Traceback' not in out + err
    doc = json.loads(out)
    assert set(doc) == {'error'} and all(w in doc['error'] for w in words)


def test_the_installed_command_exits_non_zero_without_a_traceback(files):
    res = subprocess.run([str(BIN / 'jackknife'), 'linear', '--speed', 'inf'], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 2 and 'Traceback' not in res.stderr
    assert res.stderr.strip().splitlines() == [
        'error: argument --speed: must be a finite number in (0, 60] (m/s), got inf (see jackknife linear --help)']


# --------------------------------------------------------------------------------------------------
# nodes, as installed executables (`ros2 run` starts the same console scripts)
# --------------------------------------------------------------------------------------------------
NODE_CASES = [
    ('ekf_observer', ['rate:=fast'], ["parameter 'rate'", "'fast'"]),
    ('ekf_observer', ['rate:=-1.0'], ["parameter 'rate'", '-1.0']),
    ('ekf_observer', ['rate:=.inf'], ["parameter 'rate'", 'finite']),
    ('ekf_observer', ['trigger:=sometimes'], ["parameter 'trigger'", 'timer, imu']),
    ('ekf_observer', ['observer_config:={obs_latin1}'], ['obs_latin1.yaml', 'UTF-8']),
    ('ekf_observer', ['observer_config:={obs_dup}'], ['obs_dup.yaml', 'duplicate key']),
    ('ekf_observer', ['observer_config:={obs_gate}'], ['obs_gate.yaml', 'ekf.gate_nis']),
    ('ekf_observer', ['vehicle:={binary}'], ['binary.yaml', 'UTF-8']),
    ('ekf_observer', ['vehicle:=no_such_truck'], ['no_such_truck']),
    ('mcap_recorder', ['output:=/proc/x'], ["parameter 'output'", '/proc/x']),
    ('mcap_recorder', ['compression:=gzip'], ["parameter 'compression'", 'zstd, lz4, none']),
    ('mcap_recorder', ['chunk_size:=-1'], ["parameter 'chunk_size'"]),
    ('bag_player', [], ["parameter 'bag'", 'missing']),
    ('bag_player', ['bag:={garbage}'], ['garbage.mcap']),
    ('bag_player', ['bag:=' + str(BAG), 'rate:=0.0'], ["parameter 'rate'"]),
    ('j1939_bridge', ['can_port:=0'], ["parameter 'can_port'", '[1, 65535]']),
    ('j1939_bridge', ['can_interface:=pcan'], ["parameter 'can_interface'"]),
    ('j1939_bridge', ['dbc:=/nonexistent.dbc'], ['nonexistent.dbc']),
    ('brake_controller', ['tractor_abs:=maybe'], ["parameter 'tractor_abs'", 'on, slow, off']),
    ('brake_controller', ['brakes:={brakes_latin1}'], ['brakes_latin1.yaml', 'UTF-8']),
    ('truck_plant', ['seed:=-1'], ["parameter 'seed'", '-1']),
    ('truck_plant', ['scenario:=no-such-scenario'], ["parameter 'scenario'", 'no scenario named']),
    ('truck_plant', ['duration:=-5.0'], ["parameter 'duration'"]),
]


NODE_MAINS = {
    'ekf_observer': 'jackknife_ros.nodes.ekf_observer', 'mcap_recorder': 'jackknife_ros.nodes.mcap_recorder',
    'bag_player': 'jackknife_ros.nodes.bag_player', 'j1939_bridge': 'jackknife_ros.nodes.j1939_bridge',
    'brake_controller': 'sim_nodes.nodes.brake_controller', 'truck_plant': 'sim_nodes.nodes.truck_plant',
}


def _ros_args(files, params):
    return ['--ros-args'] + [x for p in _argv(files, params) for x in ('-p', p)]


def _one_error_line(text: str, words) -> None:
    assert 'Traceback' not in text
    errors = [ln for ln in text.splitlines() if ln.startswith('error: ')]
    assert len(errors) == 1, text
    for w in words:
        assert w in errors[0], (w, errors[0])


#: Runs every node case's ``main()`` in one child process (rclpy initialised and shut down per
#: case), stderr captured per case: a child, so that no rclpy state outlives these tests in the
#: pytest process (a process with rclpy state left behind is no place to fork from).
_CHILD = r"""
import importlib, json, os, sys, tempfile
cases, out = json.loads(sys.argv[1]), []
for module, argv in cases:
    with tempfile.TemporaryFile() as f:
        saved = os.dup(2)
        os.dup2(f.fileno(), 2)
        try:
            rc = importlib.import_module(module).main(argv)
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
        f.seek(0)
        out.append((rc, f.read().decode(errors='replace')))
print(json.dumps(out))
"""


@pytest.fixture(scope='module')
def node_results(files):
    cases = [(NODE_MAINS[exe], [exe] + _ros_args(files, params)) for exe, params, _ in NODE_CASES]
    env = {**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_DOMAIN_ID': str(next_domain_id())}
    res = subprocess.run([sys.executable, '-c', _CHILD, json.dumps(cases)], capture_output=True, text=True,
                         timeout=600, env=env)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize('i', range(len(NODE_CASES)),
                         ids=[f'{e} {" ".join(p)}'[:60] for e, p, _ in NODE_CASES])
def test_node_bad_input_is_one_clear_line_and_a_non_zero_exit(node_results, i):
    rc, err = node_results[i]
    assert rc != 0
    _one_error_line(err, NODE_CASES[i][2])


#: The same through the installed executables (what ``ros2 run`` starts): one per node.
EXECUTABLE_CASES = [c for c in NODE_CASES if c[1] in (
    ['rate:=fast'], ['observer_config:={obs_latin1}'], ['output:=/proc/x'], [], ['can_port:=0'],
    ['tractor_abs:=maybe'], ['seed:=-1'])]


@pytest.mark.parametrize('exe, params, words', EXECUTABLE_CASES,
                         ids=[f'{e} {" ".join(p)}'[:60] for e, p, _ in EXECUTABLE_CASES])
def test_installed_node_exits_non_zero_with_one_clear_line(files, exe, params, words):
    env = {**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_DOMAIN_ID': str(next_domain_id())}
    res = subprocess.run([str(BIN / exe)] + _ros_args(files, params), capture_output=True, text=True,
                         timeout=120, env=env)
    assert res.returncode != 0
    assert 'Traceback' not in res.stdout
    _one_error_line(res.stderr, words)

"""The ``jackknife`` command: --help everywhere, --json prints exactly one JSON object."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import run_json

from jackknife_ros.cli import build_parser, main


def test_every_subcommand_has_help():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == 'command')
    assert {'linear', 'tire'} <= set(sub.choices)
    for name in sub.choices:
        res = subprocess.run([sys.executable, '-m', 'jackknife_ros.cli', name, '--help'],
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 0, res.stderr
        assert 'usage: jackknife ' + name in res.stdout


def test_linear_json(capsys):
    rc, out = run_json(capsys, ['linear', '--vehicle', 'half_gvw', '--speed', '16.667'])
    assert rc == 0
    assert len(out['eigenvalues']) == 4 and all(len(e) == 2 for e in out['eigenvalues'])
    assert all(re < 0 for re, _ in out['eigenvalues'])
    assert out['yaw_rate_gain'] > 0 and out['hitch_angle_gain'] < 0
    assert out['lateral_accel_gain'] == pytest.approx(16.667 * out['yaw_rate_gain'])
    rc, out3 = run_json(capsys, ['linear', '--speed', '16.667', '--axles', '3'])
    assert out3['axles'] == 3 and out3['yaw_rate_gain'] != out['yaw_rate_gain']


def test_tire_json(capsys):
    rc, out = run_json(capsys, ['tire', '--tire', 'steer', '--load-lb', '5763', '--slip-deg', '4'])
    assert rc == 0
    assert out['shape']['D_lb'] == pytest.approx(4675, rel=2e-3)
    assert out['lateral_force_n'] > 0
    assert out['lateral_force_lb'] == pytest.approx(out['lateral_force_n'] / 4.4482216152605)
    rc, neg = run_json(capsys, ['tire', '--tire', 'drive', '--load-lb', '2515', '--slip-deg', '-4'])
    assert neg['lateral_force_n'] < 0


def test_user_errors_are_reported_not_raised(capsys, tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('m1: -1\n')
    rc, out = run_json(capsys, ['linear', '--vehicle', str(bad), '--speed', '10'])
    assert rc == 2 and 'bad.yaml' in out['error']
    rc, out = run_json(capsys, ['linear', '--speed', '0'])
    assert rc == 2 and '--speed' in out['error'] and '(0, 60]' in out['error']
    assert main(['linear', '--speed', '-3']) == 2
    assert 'error' in capsys.readouterr().err


def test_json_has_no_nan(capsys):
    rc, out = run_json(capsys, ['tire', '--tire', 'steer', '--load-lb', '0', '--slip-deg', '3'])
    assert rc == 0 and out['lateral_force_n'] == 0.0
    assert np.isfinite(out['shape']['D_lb'])

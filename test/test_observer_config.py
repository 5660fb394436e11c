"""The observer's configuration file (``config/observer.yaml``, :class:`ObserverConfig`): the file
is the declared defaults, every bad value is an error naming the file, the key and the problem."""
from __future__ import annotations

import math
from dataclasses import replace

import pytest

from jackknife_ros.common.config import ConfigError
from jackknife_ros.common.paths import config_dir
from jackknife_ros.observer.config import ObserverConfig, load_observer_config

DEG = math.pi / 180.0


def test_config_file_is_the_documented_defaults():
    cfg = load_observer_config('observer')
    assert cfg.source.endswith('observer.yaml')
    assert replace(cfg, source='<defaults>') == ObserverConfig()


@pytest.mark.parametrize('text, key, problem', [
    ('ekf:\n  gate_nis: [1\n', '<file>', 'not valid YAML'),
    ('ekf:\n  bogus: 1\n', 'ekf.bogus', 'unknown key'),
    ('nonsense: 1\n', 'nonsense', 'unknown key'),
    ('ekf:\n  yaw_rate_std: fast\n', 'ekf.yaw_rate_std', "a positive number (rad/s), got 'fast'"),
    ('ekf:\n  yaw_rate_std: .nan\n', 'ekf.yaw_rate_std', 'finite'),
    ('ekf:\n  yaw_rate_std: 0\n', 'ekf.yaw_rate_std', 'positive'),
    ('ekf:\n  yaw_rate_std: 1\n  yaw_rate_std: 2\n', '<file>', "duplicate key 'yaw_rate_std'"),
    ('ekf:\n  initial_std: [1, 2, 3]\n', 'ekf.initial_std', 'list of 4 numbers'),
    ('ekf:\n  initial_std: [1, 2, 3, -4]\n', 'ekf.initial_std', '[3] must be a positive number'),
    ('ekf:\n  pseudo_measurements: 1\n', 'ekf.pseudo_measurements', 'true or false'),
    ('kinematic:\n  speed_enter: 4.0\n  speed_exit: 3.0\n', 'kinematic.speed_exit', 'hysteresis'),
    ('divergence:\n  max_consecutive_rejections: 2.5\n', 'divergence.max_consecutive_rejections', 'integer'),
    ('warning:\n  hitch_angle_limit_deg: -8\n', 'warning.hitch_angle_limit_deg', 'in (0, 90] (deg), got -8'),
    ('warning:\n  arm_speed: 3.0\n  disarm_speed: 4.0\n', 'warning.arm_speed', 'hysteresis'),
    ('warning:\n  prediction: crystal_ball\n', 'warning.prediction', 'one of model, trend'),
    ('warning: 3\n', 'warning', 'mapping'),
    ('- 1\n- 2\n', '<root>', 'mapping'),
])
def test_bad_config_names_file_key_and_problem(tmp_path, text, key, problem):
    f = tmp_path / 'obs.yaml'
    f.write_text(text)
    with pytest.raises(ConfigError) as ei:
        load_observer_config(f)
    e = ei.value
    assert e.source == str(f) and e.key == key and problem in e.problem
    assert str(f) in str(e) and (key in str(e) or key == '<file>')


def test_truncated_and_missing_files(tmp_path):
    good = (config_dir() / 'observer.yaml').read_text()
    f = tmp_path / 'cut.yaml'
    f.write_text(good[: good.index('max_std:') + 12])   # cut inside a flow list
    with pytest.raises(ConfigError) as ei:
        load_observer_config(f)
    assert ei.value.key == '<file>'
    with pytest.raises(ConfigError) as ei:
        load_observer_config(tmp_path / 'nope.yaml')
    assert 'no such file' in ei.value.problem
    # An empty file is a valid "all defaults" file.
    (tmp_path / 'empty.yaml').write_text('')
    assert replace(load_observer_config(tmp_path / 'empty.yaml'), source='<defaults>') == ObserverConfig()


def test_partial_config_overrides_only_what_it_names():
    cfg = ObserverConfig.from_mapping({'ekf': {'gate_nis': 6.63}, 'warning': {'hitch_angle_limit_deg': 6}})
    assert cfg.gate_nis == 6.63 and cfg.warning.hitch_angle_limit == pytest.approx(6 * DEG)
    assert cfg.yaw_rate_std == ObserverConfig().yaw_rate_std


def test_the_warning_is_disarmed_wherever_the_kinematic_model_runs():
    """The no-slip model has no tire dynamics to warn from: the shipped kinematic band lies inside the
    warning's disarmed band, decelerating (enter ≤ disarm) and accelerating (exit ≤ arm)."""
    c = load_observer_config()
    assert c.kinematic_speed_enter <= c.warning.disarm_speed
    assert c.kinematic_speed_exit <= c.warning.arm_speed

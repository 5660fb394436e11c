"""Road geometry and friction, the preview driver, the sensor models and scenario validation."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from jackknife_ros.common.config import ConfigError
from sim_nodes.scenarios import get_scenario, load_scenarios, scenario_from_dict
from sim_nodes.simulation import simulate
from sim_nodes.world.road import FrictionField, LanePath, LateralOffset, Segment
from sim_nodes.world.sensors import ChannelSpec, SensorConfig, SensorSuite


def test_a_constant_radius_segment_is_a_circle() -> None:
    R = 152.4
    path = LanePath([Segment(300.0, R)])
    # Centre of a left turn starting at the origin heading +x is (0, R).
    r = np.hypot(path.x, path.y - R)
    np.testing.assert_allclose(r, R, atol=1e-9)
    np.testing.assert_allclose(path.heading[-1], 300.0 / R, atol=1e-9)


def test_a_spiral_ramps_curvature_and_keeps_heading_continuous() -> None:
    path = LanePath([Segment(40.0), Segment(45.0, 152.4, spiral=True), Segment(100.0, 152.4)])
    k = path.curvature
    inside = (path.s > 40.5) & (path.s < 84.5)
    assert np.all(np.diff(k[inside]) >= -1e-12)             # monotone ramp
    assert k[path.s < 39.9].max() == 0.0
    assert k[path.s > 86.0].min() == pytest.approx(1 / 152.4)
    # A clothoid turns through half the heading of the arc of the same length.
    h_spiral = np.interp(85.0, path.s, path.heading) - np.interp(40.0, path.s, path.heading)
    assert h_spiral == pytest.approx(0.5 * 45.0 / 152.4, rel=1e-3)


def test_projection_gives_arc_length_and_signed_offset() -> None:
    path = LanePath([Segment(100.0), Segment(200.0, 100.0)])
    x, y, h, _ = path.point(150.0)
    s, e = path.project(x - 0.7 * math.sin(h), y + 0.7 * math.cos(h))   # 0.7 m to the left
    assert s == pytest.approx(150.0, abs=0.05)
    assert e == pytest.approx(0.7, abs=1e-3)


def test_the_lane_change_offset_is_smooth_and_reaches_its_amplitude() -> None:
    lc = LateralOffset(start=10.0, length=60.0, amplitude=1.4)
    s = np.linspace(0, 100, 2001)
    e = lc.offset(s)
    assert e.max() == pytest.approx(1.4, rel=1e-6)
    assert e[s < 10].max() == 0.0 and e[s > 70].max() == pytest.approx(0.0, abs=1e-12)
    slope = np.gradient(e, s)
    assert np.abs(np.diff(slope)).max() < 1e-3              # no slope kinks


def test_friction_is_seeded_varies_little_and_supports_split_mu() -> None:
    a = FrictionField(0.55, relative_std=0.03, seed=7)
    b = FrictionField(0.55, relative_std=0.03, seed=7)
    c = FrictionField(0.55, relative_std=0.03, seed=8)
    s = np.linspace(0, 1500, 5000)
    left = np.zeros_like(s, dtype=int)
    mu = a.mu(s, left)
    np.testing.assert_array_equal(mu, b.mu(s, left))
    assert not np.array_equal(mu, c.mu(s, left))
    assert mu.mean() == pytest.approx(0.55, rel=0.02)
    assert mu.std() / 0.55 == pytest.approx(0.03, rel=0.3)
    split = FrictionField(0.55, relative_std=0.0, split_right_mean=0.2)
    assert split.mu(np.array([10.0, 10.0]), np.array([0, 1])).tolist() == pytest.approx([0.55, 0.2])
    with pytest.raises(ValueError):
        FrictionField(0.0)


def test_the_driver_keeps_the_rig_in_the_lane_on_the_curve_and_in_the_lane_change() -> None:
    res = simulate(get_scenario('dlc-curve'), record_frames=False)
    assert res.summary['outcome'] == 'stable'
    # Measured 0.68 m from the displaced path at the lane change's reversal, 0.35 m on the curve.
    assert abs(res.series['lane_offset']).max() < 0.8
    k_curve = res.series['path_s'] < 125.0
    assert abs(res.series['lane_offset'][k_curve]).max() < 0.5
    assert np.degrees(np.abs(res.series['handwheel'])).max() <= 240.0 + 1e-9
    # The closed loop settles after the lane change: the last 3 s of the 20 s run hold the curve.
    late = res.t > res.t[-1] - 3.0
    assert np.degrees(np.abs(res.series['hitch_rate'][late])).max() < 1.5


def _late_swing_deg_s(res) -> float:
    """Largest |hitch rate| over the last 3 s of a run, deg/s."""
    return float(np.degrees(np.abs(res.series['hitch_rate'][res.t > res.t[-1] - 3.0])).max())


def test_the_abrupt_lane_change_leaves_the_box_and_a_firm_driver_brings_the_rig_back() -> None:
    """The source's abrupt lane change: out of the ±8° box and back, no jackknife (measured 8.75°,
    10.5°/s; 0.95°/s over the last 3 s)."""
    res = simulate(get_scenario('dlc-curve-abrupt'), record_frames=False)
    assert res.summary['outcome'] == 'stable'
    assert np.degrees(np.abs(res.series['hitch_angle'])).max() > 8.0
    assert _late_swing_deg_s(res) < 1.5


def test_a_quick_soft_driver_spins_out_the_rig_a_quick_firm_one_holds() -> None:
    """The same 1.0 s preview at steering gain 1 (the gap closed over the whole preview distance)
    lags the rig's yaw response and the swing grows after the lane change: a driver-made jackknife,
    which is why the detection study draws its quick drivers firm."""
    soft = get_scenario('dlc-curve-abrupt')
    soft = dataclasses.replace(soft, driver={**soft.driver, 'steer_gain': 1.0})
    res = simulate(soft, record_frames=False)
    assert res.summary['outcome'] == 'jackknife'


def test_the_yard_turn_articulates_a_lot_without_being_called_unstable() -> None:
    res = simulate(get_scenario('yard-turn'), record_frames=False)
    assert res.summary['max_abs_hitch_deg'] > 35.0
    assert res.summary['outcome'] == 'stable'
    assert res.summary['max_excess_hitch_deg'] < 10.0


def _suite(cfg: SensorConfig, seed: int = 1) -> SensorSuite:
    return SensorSuite(cfg, 0.01, seed, 25.0)


def test_sensor_noise_has_the_configured_size_and_bandwidth() -> None:
    cfg = SensorConfig(yaw_rate=ChannelSpec(noise_std=0.01, lowpass_hz=10.0))
    suite = _suite(cfg)
    x = np.array([suite.sample(k * 0.01, 0.1, 0.0, 0.0, 0.0, np.full(10, 20.0)).yaw_rate for k in range(20000)])
    err = x - 0.1
    assert err.std() == pytest.approx(0.01, rel=0.1)
    # 10 Hz low-pass at 100 Hz sampling: neighbouring samples are strongly correlated.
    assert np.corrcoef(err[:-1], err[1:])[0, 1] > 0.4


def test_bias_quantisation_latency_and_dropouts() -> None:
    cfg = SensorConfig(
        yaw_rate=ChannelSpec(bias=0.02, quantum=0.01),
        lateral_accel=ChannelSpec(latency=0.03),
        wheel_speed=ChannelSpec(dropout_prob=0.2, lowpass_hz=0.0))
    suite = _suite(cfg)
    frames = [suite.sample(k * 0.01, 0.1234, float(k), 0.0, 0.0, np.full(10, 20.0)) for k in range(400)]
    assert frames[10].yaw_rate == pytest.approx(0.14)                   # 0.1234 + 0.02, on the 0.01 grid
    assert math.isnan(frames[0].lateral_accel) and math.isnan(frames[2].lateral_accel)
    assert frames[10].lateral_accel == pytest.approx(7.0)               # three samples late
    sensed = np.array([f.wheel_speed[0] for f in frames])
    assert 0.1 < np.isnan(sensed).mean() < 0.3
    assert np.isnan(frames[5].wheel_speed[4])                          # L3 has no sensor


def test_sensor_config_errors_name_the_key() -> None:
    def load(data):
        return SensorConfig.from_mapping(data, 'f.yaml', prefix='sensors.')
    with pytest.raises(ConfigError, match='sensors.yaw_rate.noise'):
        load({'yaw_rate': {'noise': 1.0}})
    with pytest.raises(ConfigError, match='sensors.gyro'):
        load({'gyro': {}})
    with pytest.raises(ConfigError, match='non-negative'):
        load({'lateral_accel': {'noise_std': -1.0}})
    with pytest.raises(ConfigError, match=r'sensors.wheel_sensors: \[1\] must be an integer in \[0, 9\]'):
        load({'wheel_sensors': [0, 12]})
    # A partial override keeps the channel's own defaults.
    cfg = load({'yaw_rate': {'bias': 0.01}})
    assert cfg.yaw_rate.bias == 0.01 and cfg.yaw_rate.noise_std == SensorConfig().yaw_rate.noise_std > 0


def _minimal(**over) -> dict:
    d = {'name': 'x', 'vehicle': 'half_gvw', 'road': {'segments': [{'length': 100.0}], 'mu': 0.5},
         'speed_kph': 50.0, 'duration': 5.0}
    d.update(over)
    return d


@pytest.mark.parametrize('over,key', [
    ({'road': {'segments': [], 'mu': 0.5}}, 'road.segments'),
    ({'road': {'segments': [{'length': 100.0, 'radius': 2.0}], 'mu': 0.5}}, 'radius'),
    ({'road': {'segments': [{'length': 100.0, 'spiral': 'yes'}], 'mu': 0.5}}, 'spiral'),
    ({'road': {'segments': [{'length': 100.0}], 'mu': 2.0}}, 'road.mu'),
    ({'speed_kph': 'fast'}, 'speed_kph'),
    ({'abs': {'tractor': 'maybe'}}, 'abs.tractor'),
    ({'braking': {'treadle_psi': 200, 'ramp_s': 0.3, 'trigger': 'time'}}, 'treadle_psi'),
    ({'driver': {'handwheel_limit': 500}}, 'driver.handwheel_limit'),
    ({'colour': 'red'}, 'colour'),
    ({'faults': {'wheel_lost': {12: 1.0}}}, 'faults.wheel_lost.12'),
    ({'faults': {'wheel_lost': {3: -1.0}}}, 'faults.wheel_lost.3'),
    ({'faults': {'tyre_burst': {}}}, 'faults.tyre_burst'),
])
def test_invalid_scenarios_fail_with_the_key(over: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace('.', r'\.')):
        scenario_from_dict(_minimal(**over), 'test.yaml')


def test_a_lost_wheel_signal_is_declared_per_hub() -> None:
    sc = scenario_from_dict(_minimal(faults={'wheel_lost': {3: 1.5, 7: 0}}), 'test.yaml')
    assert sc.wheel_lost_from == {3: 1.5, 7: 0.0}
    assert scenario_from_dict(_minimal(), 'test.yaml').wheel_lost_from == {}


def test_every_shipped_scenario_loads() -> None:
    scs = load_scenarios()
    assert len(scs) >= 60
    assert all(sc.duration > 0 and sc.speed > 0 for sc in scs.values())


def test_matrix_descriptions_read_like_the_run() -> None:
    from sim_nodes.scenarios import MatrixSpec
    m = {'template': 'x-{load}', 'description': 'stop with {load}', 'base': _minimal(),
         'axes': {'load': {'e': {'vehicle': 'empty', 'text': 'an empty trailer'}, 'h': {'vehicle': 'half_gvw'}}}}
    runs = {d['name']: d for d in MatrixSpec.from_mapping(m, 'test.yaml').expand()}
    assert runs['x-e']['description'] == 'stop with an empty trailer' and runs['x-e']['vehicle'] == 'empty'
    assert runs['x-h']['description'] == 'stop with h'           # no text: the axis label
    assert 'text' not in runs['x-e']
    with pytest.raises(ConfigError, match='description: names an unknown axis'):
        MatrixSpec.from_mapping(dict(m, description='{colour}'), 'test.yaml')
    assert get_scenario('bit-half-mu055-abson-drum-full').description.startswith('half-GVW trailer, wet')

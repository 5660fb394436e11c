"""Node parameters from their declarations: descriptors (type, range, read-only), start values
checked, and run-time ``set_parameters`` rejected with a reason or applied."""
from __future__ import annotations

import itertools
import math

import pytest
from conftest import REPO
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter

from jackknife_ros.nodes.bag_player import BagPlayer, BagPlayerParameters
from jackknife_ros.nodes.ekf_observer import EkfObserverNode, EkfObserverParameters
from jackknife_ros.nodes.j1939_bridge import J1939BridgeNode, J1939BridgeParameters
from jackknife_ros.nodes.mcap_recorder import McapRecorder, McapRecorderParameters
from jackknife_ros.nodes.plumbing import NodeConfigError
from sim_nodes.nodes.brake_controller import BrakeControllerNode, BrakeControllerParameters
from sim_nodes.nodes.truck_plant import TruckPlantNode, TruckPlantParameters

SAMPLE_BAG = REPO / 'bags' / 'bit-half-mu055-abson-drum-full-seed0'
_channels = itertools.count()

_TYPE = {'bool': ParameterType.PARAMETER_BOOL, 'int': ParameterType.PARAMETER_INTEGER,
         'float': ParameterType.PARAMETER_DOUBLE, 'str': ParameterType.PARAMETER_STRING,
         'ints': ParameterType.PARAMETER_INTEGER_ARRAY, 'strings': ParameterType.PARAMETER_STRING_ARRAY}


def _start(kind: str, tmp_path) -> dict:
    """Overrides every node needs to start here (its own virtual bus, a bag, an output directory)."""
    if kind == 'bag_player':
        return {'bag': str(SAMPLE_BAG)}
    if kind == 'mcap_recorder':
        return {'output': str(tmp_path / f'bag{next(_channels)}')}
    if kind in ('j1939_bridge', 'brake_controller', 'truck_plant'):
        return {'can_channel': f'node-parameters-{next(_channels)}'}
    return {}


NODES = {
    'ekf_observer': (EkfObserverNode, EkfObserverParameters),
    'j1939_bridge': (J1939BridgeNode, J1939BridgeParameters),
    'mcap_recorder': (McapRecorder, McapRecorderParameters),
    'bag_player': (BagPlayer, BagPlayerParameters),
    'brake_controller': (BrakeControllerNode, BrakeControllerParameters),
    'truck_plant': (TruckPlantNode, TruckPlantParameters),
}


def _make(kind, ctx, tmp_path, **over):
    cls, _ = NODES[kind]
    params = {**_start(kind, tmp_path), **over}
    return cls(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def _close(node) -> None:
    close = getattr(node, 'close', None)
    if callable(close):
        close()
    node.destroy_node()


@pytest.mark.parametrize('kind', NODES)
def test_every_declared_parameter_has_its_descriptor(ros_context, tmp_path, kind):
    node = _make(kind, ros_context, tmp_path)
    try:
        schema = NODES[kind][1]
        for s in schema.settings():
            d = node.describe_parameter(s.key)
            assert d.type == _TYPE[s.kind], s.key
            assert d.read_only == s.read_only, s.key
            assert s.doc in d.description and d.additional_constraints == s.allowed()
            lo = s.gt if s.gt is not None else s.ge
            hi = s.lt if s.lt is not None else s.le
            if s.kind == 'float' and (lo is not None or hi is not None):
                (r,) = d.floating_point_range
                assert (r.from_value, r.to_value) == (float(lo), float(hi)), s.key
            if s.kind in ('int', 'ints') and (lo is not None or hi is not None):
                (r,) = d.integer_range
                assert r.from_value == lo + (1 if s.gt is not None else 0) and r.to_value == hi, s.key
            if s.kind in ('float', 'int', 'ints'):
                assert hi is not None, f'{kind}.{s.key}: a numeric node parameter needs an upper bound'
    finally:
        _close(node)


def _bad_value(s):
    """A value of the right type outside the declared bounds (or not among the choices)."""
    if s.choices:
        return 'no-such-choice'
    if s.kind == 'float':
        return -1.0 if (s.gt is not None and s.gt >= 0) or (s.ge is not None and s.ge >= 0) else 1e300
    if s.kind == 'int':
        return -1 if (s.ge is not None and s.ge >= 0) else 2 ** 62
    return None


@pytest.mark.parametrize('kind', NODES)
def test_run_time_changes_are_checked_and_read_only_ones_refused(ros_context, tmp_path, kind):
    node = _make(kind, ros_context, tmp_path)
    try:
        for s in NODES[kind][1].settings():
            bad = _bad_value(s)
            if s.read_only:
                value = bad if bad is not None else node.get_parameter(s.key).value
                (res,) = node.set_parameters([Parameter(s.key, value=value)])
                assert not res.successful and 'read-only' in res.reason, s.key
            elif bad is not None:
                before = node.get_parameter(s.key).value
                (res,) = node.set_parameters([Parameter(s.key, value=bad)])
                assert not res.successful and res.reason, s.key
                assert node.get_parameter(s.key).value == before
                if s.kind == 'float':
                    # NaN, a wrong type and an exclusive bound are refused too, each with a reason.
                    for v in [math.nan, 'fast'] + ([float(s.gt)] if s.gt is not None else []):
                        (res,) = node.set_parameters([Parameter(s.key, value=v)])
                        assert not res.successful and res.reason, (s.key, v)
    finally:
        _close(node)


def test_ekf_observer_negative_rate_is_refused_and_a_good_one_applied(ros_context, tmp_path):
    node = _make('ekf_observer', ros_context, tmp_path)
    try:
        (res,) = node.set_parameters([Parameter('rate', value=-1.0)])
        assert not res.successful and 'rate' in res.reason
        assert node.rate == 100.0 and node.step_timer.timer_period_ns == 10_000_000
        (res,) = node.set_parameters([Parameter('rate', value=0.0)])
        assert not res.successful and 'must be a number in (0, 1000] (Hz), got 0.0' in res.reason
        res = node.set_parameters([Parameter('rate', value=50.0), Parameter('stale_timeout', value=0.3)])
        assert all(r.successful for r in res)
        assert node.rate == 50.0 and node.step_timer.timer_period_ns == 20_000_000
        assert node.monitor.stale_timeout == 0.3
        (res,) = node.set_parameters([Parameter('diagnostics_period', value=2.5)])
        assert res.successful and node.diag_timer.timer_period_ns == 2_500_000_000
    finally:
        node.destroy_node()


@pytest.mark.parametrize('kind, name, value', [
    ('brake_controller', 'demand_timeout', 0.5),
    ('truck_plant', 'lockstep_timeout', 2.0),
    ('truck_plant', 'rig_period', 0.5),
    ('j1939_bridge', 'diagnostics_period', 3.0),
])
def test_a_run_time_parameter_change_reaches_the_node(ros_context, tmp_path, kind, name, value):
    node = _make(kind, ros_context, tmp_path)
    try:
        (res,) = node.set_parameters([Parameter(name, value=value)])
        assert res.successful
        if name == 'diagnostics_period':
            assert node.diag_timer.timer_period_ns == int(value * 1e9)
        else:
            assert getattr(node, name) == value
    finally:
        _close(node)


def test_an_integer_start_value_for_a_float_parameter_is_accepted(ros_context, tmp_path):
    node = _make('ekf_observer', ros_context, tmp_path, rate=50)
    try:
        assert node.rate == 50.0 and node.get_parameter('rate').type_ == Parameter.Type.DOUBLE
    finally:
        node.destroy_node()


@pytest.mark.parametrize('kind, over, words', [
    ('ekf_observer', {'rate': 'fast'}, "ekf_observer: parameter 'rate': must be a number in (0, 1000] (Hz), "
                                       "got 'fast'"),
    ('ekf_observer', {'rate': -1.0}, "parameter 'rate'"),
    ('ekf_observer', {'rate': math.inf}, 'finite'),
    ('ekf_observer', {'trigger': 'sometimes'}, 'must be one of timer, imu'),
    ('ekf_observer', {'stale_timeout': 0.0}, "parameter 'stale_timeout'"),
    ('ekf_observer', {'diagnostics_period': True}, "parameter 'diagnostics_period'"),
    ('j1939_bridge', {'can_port': 70000}, 'must be an integer in [1, 65535], got 70000'),
    ('j1939_bridge', {'can_port': 'x'}, "parameter 'can_port'"),
    ('j1939_bridge', {'can_interface': 'pcan'}, 'must be one of virtual, udp_multicast, socketcan'),
    ('j1939_bridge', {'use_ebc2': 'yes'}, 'true or false'),
    ('mcap_recorder', {'output': '/proc/x/bag'}, "parameter 'output': cannot create"),
    ('mcap_recorder', {'compression': 'gzip'}, 'must be one of zstd, lz4, none'),
    ('mcap_recorder', {'qos_depth': 0}, "parameter 'qos_depth'"),
    ('mcap_recorder', {'topics': [1, 2]}, "parameter 'topics'"),
    ('bag_player', {'rate': 0.0}, "parameter 'rate'"),
    ('bag_player', {'delay': -1.0}, "parameter 'delay'"),
    ('bag_player', {'bag': ''}, "parameter 'bag': must not be empty"),
    ('brake_controller', {'tractor_abs': 'maybe'}, 'must be one of on, slow, off'),
    ('brake_controller', {'demand_timeout': -0.1}, "parameter 'demand_timeout'"),
    ('truck_plant', {'seed': -1}, "parameter 'seed': must be an integer in [0, 4294967295], got -1"),
    ('truck_plant', {'seed': 1.5}, "parameter 'seed'"),
    ('truck_plant', {'timing_mode': 'fast'}, 'must be one of lockstep, realtime'),
    ('truck_plant', {'duration': -3.0}, "parameter 'duration'"),
    ('truck_plant', {'scenario': 'no-such'}, "parameter 'scenario': no scenario named 'no-such'"),
])
def test_a_bad_start_value_is_one_clear_error(ros_context, tmp_path, kind, over, words):
    with pytest.raises(NodeConfigError) as ei:
        _make(kind, ros_context, tmp_path, **over)
    assert words in str(ei.value) and '\n' not in str(ei.value)


def test_a_missing_required_parameter_is_named(ros_context, tmp_path):
    with pytest.raises(NodeConfigError, match="bag_player: parameter 'bag': missing required key"):
        BagPlayer(context=ros_context)

"""The simulator node graph: truck_plant + brake_controller in one process in lockstep over
``virtual`` CAN (same outcome as simulate(), identical numbers to the bus-less CAN loop, observer
fed through the sensor topics), and across processes over ``udp_multicast`` (the brake node as the
installed console script) in lockstep and realtime."""
from __future__ import annotations

import math
import os
import random
import signal
import subprocess
import time

import pytest
from conftest import REPO

from jackknife_ros import ros_messages as rm
from sim_nodes.can_link import simulate_over_can
from sim_nodes.graph import run_graph
from sim_nodes.scenarios import get_scenario
from sim_nodes.simulation import simulate

SCENARIO = 'bit-half-mu055-abson-drum-full'
BRAKE_EXE = REPO / '.venv' / 'bin' / 'brake_controller'


def test_lockstep_graph_reaches_the_simulate_outcome_and_the_observer_stays_quiet(ros_context):
    sc = get_scenario(SCENARIO)
    ref = simulate(sc, record_frames=False).summary
    over_can, _, _ = simulate_over_can(sc)
    res = run_graph(SCENARIO, observer=True, context=ros_context, timeout=120.0)
    s = res.summary
    assert s['outcome'] == ref['outcome'] == 'stable'
    assert s['end_reason'] == ref['end_reason'] == 'stopped'
    # Lockstep over a reliable bus is deterministic: the node graph computes exactly what the
    # bus-less CAN loop computes (same frames, same quantisation, same brake periods).
    for key in ('max_abs_hitch_deg', 'max_yaw_rate_deg_s', 'stopping_distance_m', 'duration_s'):
        assert s[key] == over_can.summary[key], key
    can = s['can']
    periods = can['brake_link']['periods']
    assert can['brake_link']['answers'] == {'complete': periods - 1, 'ignored_frames': can['brake_link']['answers']['ignored_frames']}
    assert can['brake_link']['problems'] == {} and can['lockstep_timeouts'] == 0
    assert res.brake_link['problems'] == {}
    # The brake node's broadcasts reached the bus at their rates (DM1 1 s, EBC1 100 ms).
    decoded = can['brake_link']['decoded']
    assert decoded['ModulatorCmd_Tractor'] == periods
    assert 'DM1' in decoded and decoded['DM1'] == pytest.approx(s['duration_s'], abs=1.01)
    # The observer got a frame every period through the sensor topics (stamped in simulation
    # time), and the stable run never reached WARNING.
    assert res.observer_steps >= 0.98 * periods
    assert len(res.warnings) >= 0.98 * periods
    assert res.warnings[0].t == 0.0 and res.warnings[-1].t == pytest.approx(s['duration_s'], abs=0.011)
    assert res.first('WARNING') is None


def _port() -> int:
    return random.Random(os.getpid() ^ time.monotonic_ns()).randrange(49000, 54000)


def _spin_plant(ctx, params: dict, timeout: float):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from sim_nodes.nodes.truck_plant import TruckPlantNode

    plant = TruckPlantNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(plant)
    diag: list = []
    from rclpy.node import Node
    listener = Node('diag_listener', context=ctx)
    listener.create_subscription(rm.DiagnosticArray, rm.DIAGNOSTICS_TOPIC, diag.append, rm.DIAGNOSTICS_QOS)
    ex.add_node(listener)
    end = time.monotonic() + timeout
    try:
        while not plant.done and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        for _ in range(10):
            ex.spin_once(timeout_sec=0.02)
        return plant, diag
    finally:
        ex.remove_node(plant)
        ex.remove_node(listener)
        plant.destroy_node()
        listener.destroy_node()
        ex.shutdown()


@pytest.fixture
def brake_process():
    """Start the installed ``brake_controller`` on udp_multicast; yields its port."""
    assert BRAKE_EXE.exists(), 'console script missing: pip install -e the package'
    port = _port()
    env = {**os.environ, 'ROS_DOMAIN_ID': str(100 + port % 100), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    proc = subprocess.Popen([str(BRAKE_EXE), '--ros-args', '-p', 'can_interface:=udp_multicast',
                             '-p', f'can_port:={port}', '-p', 'brakes:=air_drum', '-p', 'vehicle:=half_gvw'],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        yield port, proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _check_stopped_cleanly(proc) -> str:
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=10)
    assert proc.returncode == 0, out
    return out


def test_udp_multicast_cross_process_lockstep_completes(ros_context, brake_process):
    port, proc = brake_process
    plant, _ = _spin_plant(ros_context, {
        'scenario': SCENARIO, 'timing_mode': 'lockstep', 'can_interface': 'udp_multicast',
        'can_port': port, 'duration': 4.0, 'lockstep_timeout': 0.5, 'start_delay': 0.1}, timeout=60.0)
    assert plant.done, 'scenario did not finish'
    s = plant.result.summary
    assert s['duration_s'] == pytest.approx(4.0)
    assert s['brake_time_s'] is not None
    can = s['can']
    periods = can['brake_link']['periods']
    # The process started slower than the plant: the first period may have been sent again.
    assert can['brake_link']['answers'].get('complete', 0) >= periods - 1 - can['lockstep_timeouts'] - 5
    assert can['lockstep_timeouts'] <= 2
    # Braking arrived over UDP: chamber pressures recorded from the answers after the application.
    res = plant.result
    k = int(round((s['brake_time_s'] + 1.0) / 0.01))
    assert res.series['chamber_pressure'][k, 0] > 1.0e5
    # Same start of the run as the in-process loop (deterministic until the first UDP hiccup).
    ref, _, _ = simulate_over_can(get_scenario(SCENARIO))
    i = int(round(3.5 / 0.01))
    assert res.series['speed'][i] == pytest.approx(ref.series['speed'][i], abs=0.3)
    out = _check_stopped_cleanly(proc)
    assert 'brake_controller' in out or out == ''


def test_udp_multicast_cross_process_realtime_holds_and_reports(ros_context, brake_process):
    port, proc = brake_process
    time.sleep(1.5)     # let the brake process come up; realtime does not wait for it
    t0 = time.monotonic()
    plant, diag = _spin_plant(ros_context, {
        'scenario': SCENARIO, 'timing_mode': 'realtime', 'can_interface': 'udp_multicast',
        'can_port': port, 'duration': 3.5, 'start_delay': 0.1, 'diagnostics_period': 0.5}, timeout=30.0)
    wall = time.monotonic() - t0
    assert plant.done
    s = plant.result.summary
    assert s['duration_s'] == pytest.approx(3.5)
    assert wall > 3.0              # realtime: paced by the wall clock, not as fast as possible
    can = s['can']
    assert can['brake_link']['answers'].get('complete', 0) > 0.8 * can['brake_link']['periods']
    res = plant.result
    k = int(round((s['brake_time_s'] + 0.5) / 0.01))
    assert res.series['chamber_pressure'][k, 0] > 5.0e4
    link = [st for d in diag for st in d.status if st.name == 'truck_plant: brake link']
    assert link, 'no brake-link diagnostics'
    assert all(rm.level_of(st) in (rm.Level.OK, rm.Level.WARN, rm.Level.STALE) for st in link)
    # Stop the brake node: the plant (a fresh run) holds the last torque and reports stale data.
    _check_stopped_cleanly(proc)
    plant2, diag2 = _spin_plant(ros_context, {
        'scenario': SCENARIO, 'timing_mode': 'realtime', 'can_interface': 'udp_multicast',
        'can_port': port, 'duration': 0.5, 'start_delay': 0.05, 'diagnostics_period': 0.1}, timeout=10.0)
    assert plant2.done
    assert plant2.result.summary['can']['stale_periods'] > 10
    final = [st for d in diag2 for st in d.status if st.name == 'truck_plant: brake link'][-1]
    assert rm.level_of(final) in (rm.Level.STALE, rm.Level.WARN)


def test_node_topics_have_the_documented_layouts(ros_context):
    """/clock, /truth/hitch, /visualization/rig, /brakes/state and /diagnostics from a short run."""
    import uuid

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState
    from visualization_msgs.msg import Marker, MarkerArray

    from jackknife_ros.common.imu import UNMEASURED_VARIANCE

    from sim_nodes.nodes.brake_controller import BrakeControllerNode
    from sim_nodes.nodes.truck_plant import TruckPlantNode

    ch = f'topics-{uuid.uuid4().hex}'
    P = lambda d: [Parameter(k, value=v) for k, v in d.items()]          # noqa: E731
    brake = BrakeControllerNode(context=ros_context, parameter_overrides=P(
        {'can_channel': ch, 'diagnostics_period': 0.2}))
    listener = Node('topic_listener', context=ros_context)
    got: dict[str, list] = {k: [] for k in ('clock', 'truth', 'rig', 'brakes', 'diag', 'odom', 'imu')}
    listener.create_subscription(Clock, '/clock', got['clock'].append, 100)
    listener.create_subscription(Odometry, '/truth/odom', got['odom'].append, rm.HITCH_QOS)
    listener.create_subscription(Imu, rm.IMU_TOPIC, got['imu'].append, rm.SENSOR_QOS)
    listener.create_subscription(JointState, '/truth/hitch', got['truth'].append, rm.HITCH_QOS)
    listener.create_subscription(MarkerArray, '/visualization/rig', got['rig'].append, 10)
    listener.create_subscription(JointState, '/brakes/state', got['brakes'].append, rm.HITCH_QOS)
    listener.create_subscription(rm.DiagnosticArray, '/diagnostics', got['diag'].append, rm.DIAGNOSTICS_QOS)
    plant = TruckPlantNode(context=ros_context, parameter_overrides=P(
        {'can_channel': ch, 'duration': 3.5, 'diagnostics_period': 0.2}))
    ex = SingleThreadedExecutor(context=ros_context)
    for n in (brake, listener, plant):
        ex.add_node(n)
    try:
        end = time.monotonic() + 30
        while not plant.done and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        stop = time.monotonic() + 0.5
        while time.monotonic() < stop:
            ex.spin_once(timeout_sec=0.02)
    finally:
        for n in (plant, listener, brake):
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()
    assert plant.done
    clocks = [c.clock.sec + c.clock.nanosec * 1e-9 for c in got['clock']]
    assert len(clocks) > 300 and clocks == sorted(clocks)
    assert clocks[-1] == pytest.approx(3.49)   # the period at 3.5 s ends the run, it is not stepped
    truth = got['truth'][-1]
    assert list(truth.name) == ['hitch'] and len(truth.position) == len(truth.velocity) == len(truth.effort) == 1
    k = round((truth.header.stamp.sec + truth.header.stamp.nanosec * 1e-9) / 0.01)
    assert truth.position[0] == plant.run.rec['hitch_angle'][k]
    assert truth.velocity[0] == plant.run.rec['hitch_rate'][k] and math.isnan(truth.effort[0])
    # The tractor's odometry: pose in map, twist in base_link, the plant's state at its stamp.
    od = got['odom'][-1]
    assert (od.header.frame_id, od.child_frame_id) == ('map', rm.TRACTOR_FRAME)
    k = round((od.header.stamp.sec + od.header.stamp.nanosec * 1e-9) / 0.01)
    assert od.twist.twist.linear.x == pytest.approx(plant.run.rec['speed'][k])
    assert od.twist.twist.angular.z == pytest.approx(plant.run.rec['yaw_rate'][k])
    assert 2.0 * math.atan2(od.pose.pose.orientation.z, od.pose.pose.orientation.w) == pytest.approx(
        plant.run.rec['yaw'][k], abs=1e-9)
    # The IMU's covariances come from the scenario's sensor model; unmeasured axes are 0, not nan.
    imu = got['imu'][-1]
    sensors = plant.scenario.sensors
    assert imu.angular_velocity_covariance[8] == pytest.approx(sensors.yaw_rate.variance)
    assert imu.linear_acceleration_covariance[4] == pytest.approx(sensors.lateral_accel.variance)
    assert imu.angular_velocity.x == 0.0 and imu.angular_velocity_covariance[0] == UNMEASURED_VARIANCE
    rig = got['rig'][-1].markers
    assert [m.ns for m in rig] == ['rig/tractor', 'rig/trailer', 'rig/path']
    assert [m.type for m in rig] == [Marker.CUBE, Marker.CUBE, Marker.LINE_STRIP]
    assert all(m.header.frame_id == 'map' for m in rig)
    assert rig[1].scale.x == pytest.approx(plant.run.cfg.trailer_length)
    assert len(rig[2].points) == len(got['rig'])      # one path point per rig message (10 Hz)
    # The tractor box leads the trailer box along the heading (driving +x on a straight entry).
    assert rig[0].pose.position.x > rig[1].pose.position.x
    st = got['brakes'][-1]
    assert list(st.name) == ['L1', 'R1', 'L2', 'R2', 'L3', 'R3', 'L4', 'R4', 'L5', 'R5']
    assert len(st.position) == len(st.velocity) == len(st.effort) == 10
    assert max(st.position) > 1.0e5 and max(st.effort) > 1000.0     # braking since t = 2.87 s
    assert math.isnan(st.velocity[4]) and math.isfinite(st.velocity[0])   # L3 has no sensor
    names = {s.name for d in got['diag'] for s in d.status}
    assert {'truck_plant: brake link', 'truck_plant: CAN', 'brake_controller: tractor ABS',
            'brake_controller: trailer ABS', 'brake_controller: CAN link'} <= names
    final = [s for d in got['diag'] for s in d.status if s.name == 'truck_plant: brake link'][-1]
    assert rm.level_of(final) == rm.Level.OK
    assert {k.key: k.value for k in final.values}['finished'] == 'true'


def test_bad_parameters_are_clear_errors(ros_context):
    from rclpy.parameter import Parameter

    from jackknife_ros.nodes.plumbing import NodeConfigError
    from jackknife_ros.common.config import ConfigError
    from sim_nodes.nodes.brake_controller import BrakeControllerNode
    from sim_nodes.nodes.truck_plant import TruckPlantNode

    with pytest.raises(NodeConfigError, match='timing_mode'):
        TruckPlantNode(context=ros_context, parameter_overrides=[Parameter('timing_mode', value='fast')])
    with pytest.raises(NodeConfigError, match='can_interface'):
        TruckPlantNode(context=ros_context, parameter_overrides=[Parameter('can_interface', value='pcan')])
    with pytest.raises(NodeConfigError, match="scenario.*no scenario named 'no-such'"):
        TruckPlantNode(context=ros_context, parameter_overrides=[Parameter('scenario', value='no-such')])
    with pytest.raises(NodeConfigError, match='tractor_abs'):
        BrakeControllerNode(context=ros_context, parameter_overrides=[Parameter('tractor_abs', value='maybe')])
    with pytest.raises(ConfigError):
        BrakeControllerNode(context=ros_context, parameter_overrides=[Parameter('brakes', value='no_brakes')])

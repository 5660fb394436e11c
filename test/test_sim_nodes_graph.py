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
import threading
import time
from typing import Callable

import pytest
from conftest import REPO, next_domain_id, spin_until, tear_down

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


def test_the_lockstep_graph_runs_the_same_under_either_executor(ros_context):
    # Both executors hand the observer each period's sensor messages in one order (steering, wheel
    # speeds, brake status, then the IMU it steps on), so the run is the same to the last warning.
    # The single-threaded executor used to serve the IMU first: its steps had the previous
    # period's steering and wheel speeds, and the first CAUTION came a period later.
    runs = {ex: run_graph('bit-half-mu055-absoff-drum-half', observer=True, duration=3.5, context=ros_context,
                          plant_params={'start_delay': 0.5}, executor=ex, timeout=120.0)
            for ex in ('events', 'single_threaded')}
    (s_ev, s_st) = ({k: v for k, v in r.summary.items() if k != 'timing'} for r in runs.values())
    assert s_ev == s_st
    assert s_ev['can']['lockstep_timeouts'] == 0
    events, single = runs['events'], runs['single_threaded']
    assert events.observer_steps == single.observer_steps == s_ev['can']['brake_link']['periods']
    assert events.warnings == single.warnings
    assert events.first('CAUTION') is not None     # the comparison covers a warning
    with pytest.raises(ValueError, match='executor'):
        run_graph('bit-half-mu055-absoff-drum-half', context=ros_context, executor='multi_threaded')


def _port() -> int:
    return random.Random(os.getpid() ^ time.monotonic_ns()).randrange(49000, 54000)


def _spin_plant(ctx, params: dict, timeout: float, at_sim_time: tuple[float, Callable[[], None]] | None = None):
    """Run a TruckPlantNode to its end with a /diagnostics listener; ``at_sim_time = (t, fn)``
    calls ``fn`` once the plant has reached simulation time ``t``."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from sim_nodes.nodes.truck_plant import TruckPlantNode

    plant = TruckPlantNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(plant)
    diag: list = []
    listener = Node('diag_listener', context=ctx)
    listener.create_subscription(rm.DiagnosticArray, rm.DIAGNOSTICS_TOPIC, diag.append, rm.DIAGNOSTICS_QOS)
    ex.add_node(listener)
    end = time.monotonic() + timeout
    try:
        while not plant.done and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
            if at_sim_time is not None and plant.run.k * plant.period >= at_sim_time[0]:
                at_sim_time[1]()
                at_sim_time = None
        for _ in range(10):
            ex.spin_once(timeout_sec=0.02)
        return plant, diag
    finally:
        ex.remove_node(plant)
        ex.remove_node(listener)
        plant.destroy_node()
        listener.destroy_node()
        ex.shutdown()


class _Process:
    """A node process whose merged stdout/stderr is read by a thread (``lines``)."""

    def __init__(self, args: list[str], env: dict[str, str]) -> None:
        self.proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)

    def wait_for(self, text: str, timeout: float) -> None:
        end = time.monotonic() + timeout
        while not any(text in line for line in self.lines):
            assert self.proc.poll() is None, ''.join(self.lines)
            assert time.monotonic() < end, f'{text!r} not logged within {timeout:g} s: {"".join(self.lines)}'
            time.sleep(0.05)

    def stop(self) -> str:
        """SIGINT, wait; the output."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(timeout=5)
        return ''.join(self.lines)


@pytest.fixture
def brake_process():
    """Start the installed ``brake_controller`` on udp_multicast; yields its port and process."""
    assert BRAKE_EXE.exists(), 'console script missing: pip install -e the package'
    port = _port()
    env = {**os.environ, 'ROS_DOMAIN_ID': str(next_domain_id()), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    proc = _Process([str(BRAKE_EXE), '--ros-args', '-p', 'can_interface:=udp_multicast',
                     '-p', f'can_port:={port}', '-p', 'brakes:=air_drum', '-p', 'vehicle:=half_gvw'], env)
    try:
        yield port, proc
    finally:
        proc.stop()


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
    answers = can['brake_link']['answers']
    # The process started slower than the plant: the first period was sent again until it
    # answered (each resend closes a period unanswered); after that every period was answered.
    assert answers.get('complete', 0) + answers.get('applied_missing', 0) + answers.get('unanswered', 0) == periods - 1
    assert answers.get('unanswered', 0) == can['resent_start'] + can['lockstep_timeouts']
    assert can['lockstep_timeouts'] <= 2
    # Braking arrived over UDP: chamber pressures recorded from the answers after the application.
    res = plant.result
    k = int(round((s['brake_time_s'] + 1.0) / 0.01))
    assert res.series['chamber_pressure'][k, 0] > 1.0e5
    # Same start of the run as the in-process loop (deterministic until the first UDP hiccup).
    ref, _, _ = simulate_over_can(get_scenario(SCENARIO))
    i = int(round(3.5 / 0.01))
    assert res.series['speed'][i] == pytest.approx(ref.series['speed'][i], abs=0.3)
    out = proc.stop()
    assert proc.proc.returncode == 0, out


#: Realtime answered-in-time fraction the test asks for. On a clean 2-core machine, also with a
#: CPU hog on one core, it is >= 99 % (``bench/bench_graph.py``); a quarter still holds when both
#: cores are saturated by other work, where every wake-up of a process waits milliseconds.
REALTIME_ANSWERED_FLOOR = 0.25


def test_udp_multicast_cross_process_realtime_holds_and_reports(ros_context, brake_process):
    """The brake node up first (it logs once its kernels are loaded and the bus is open), a
    realtime run during which the brake node is stopped: periods paced by the wall clock,
    answers used, every period accounted for (in time / deadline miss), late answers and misses
    on /diagnostics; after the stop the last torque is held and the data reported stale."""
    port, proc = brake_process
    proc.wait_for('brakes on half_gvw', timeout=60.0)
    stop_at = 3.3                    # s of simulation, braking since 2.87 s
    t0 = time.monotonic()
    plant, diag = _spin_plant(ros_context, {
        'scenario': SCENARIO, 'timing_mode': 'realtime', 'can_interface': 'udp_multicast',
        'can_port': port, 'duration': 4.0, 'start_delay': 0.1, 'diagnostics_period': 0.25},
        timeout=30.0, at_sim_time=(stop_at, proc.stop))
    wall = time.monotonic() - t0
    assert plant.done
    s = plant.result.summary
    assert s['duration_s'] == pytest.approx(4.0)
    assert wall > 3.5                # realtime: paced by the wall clock, not as fast as possible
    can = s['can']
    link = can['brake_link']
    answers = link['answers']
    # Every closed period was answered in time or missed its deadline (the last one is not closed).
    closed = answers.get('complete', 0) + answers.get('applied_missing', 0) + answers.get('unanswered', 0)
    assert closed == link['periods'] - 1
    misses = can['deadline_misses'] + can['before_first_answer']
    assert answers.get('unanswered', 0) <= misses <= answers.get('unanswered', 0) + 1
    assert can['before_first_answer'] <= 2           # the brake node was up before the plant
    assert answers.get('late', 0) <= can['deadline_misses']
    stop_k = int(round(stop_at / 0.01))
    assert answers.get('complete', 0) >= REALTIME_ANSWERED_FLOOR * stop_k
    # The answers were used: chamber pressure recorded from them after the application ...
    res = plant.result
    k = int(round((s['brake_time_s'] + 0.3) / 0.01))
    assert res.series['chamber_pressure'][k, 0] > 5.0e4
    # ... and after the brake node stopped, the last torque was held and the data went stale.
    held = res.series['brake_torque'][stop_k + 20:]
    assert held[0].max() > 0.0 and (held == held[0]).all()
    assert can['stale_periods'] > 10
    statuses = [st for d in diag for st in d.status if st.name == 'truck_plant: brake link']
    assert statuses, 'no brake-link diagnostics'
    values = [{kv.key: kv.value for kv in st.values} for st in statuses]
    assert any(rm.level_of(st) == rm.Level.WARN and 'stale' in st.message for st in statuses)
    final = values[-1]
    assert final['finished'] == 'true' and int(final['deadline_misses']) == can['deadline_misses']
    assert float(final['answer_latency_p50_ms']) > 0.0 and final['budget_ms']
    assert 'brake_controller' in proc.stop()


def test_node_topics_have_the_documented_layouts(ros_context):
    """/clock, /truth/hitch, /visualization/rig, /brakes/state and /diagnostics from a short run."""
    import uuid

    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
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
        spin_until(ex, lambda: plant.done, 30.0)
    finally:
        tear_down(ex, (plant, listener, brake))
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
    assert list(st.name) == ['L1', 'R1', 'L2', 'R2', 'L3', 'R3', 'L4', 'R4', 'L5', 'R5',
                             'steer_group', 'drive_group', 'trailer_group']
    assert len(st.position) == len(st.velocity) == len(st.effort) == 13
    assert max(st.position[:10]) > 1.0e5 and max(st.effort[:10]) > 1000.0     # braking since t = 2.87 s
    assert math.isnan(st.velocity[4]) and math.isfinite(st.velocity[0])   # L3 has no sensor
    # No stability controller on the bus: every group on the driver's demand, no XBR.
    assert all(math.isinf(p) for p in st.position[10:]) and list(st.velocity[10:]) == [0.0] * 3
    assert list(st.effort[10:]) == [0.0] * 3
    names = {s.name for d in got['diag'] for s in d.status}
    assert {'truck_plant: brake link', 'truck_plant: CAN', 'brake_controller: tractor ABS',
            'brake_controller: trailer ABS', 'brake_controller: CAN link',
            'brake_controller: stability arbitration'} <= names
    final = [s for d in got['diag'] for s in d.status if s.name == 'truck_plant: brake link'][-1]
    assert rm.level_of(final) == rm.Level.OK
    assert {k.key: k.value for k in final.values}['finished'] == 'true'


def test_bad_parameters_are_clear_errors(ros_context):
    from rclpy.parameter import Parameter

    from jackknife_ros.common.config import ConfigError
    from jackknife_ros.nodes.plumbing import NodeConfigError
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

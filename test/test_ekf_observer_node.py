"""ekf_observer node in one process: synthetic sensor messages in, hitch estimate and warning out.

Each test gets a fresh rclpy Context on its own domain id (``ros_context``) and spins a
SingleThreadedExecutor by hand. The sensor streams come from the observer's synthetic truth
(:mod:`jackknife_ros.evaluation.scoring`), published as the plant would; where the test needs determinism
it publishes ``/clock`` itself and waits for the node to take each message before the next.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Callable

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from jackknife_ros import ros_messages as rm
from jackknife_ros import sensor_messages as sm
from jackknife_ros.evaluation.scoring import box_exit_time, make_frames, scenario_library, simulate_truth
from jackknife_ros.nodes.ekf_observer import EkfObserverNode, main
from jackknife_ros.nodes.plumbing import NodeConfigError
from jackknife_ros.observer.config import load_observer_config
from jackknife_ros.observer.ekf import HitchObserver
from jackknife_ros.observer.output import ObserverStatus
from jackknife_ros.observer.sensor_assembly import ImuSample, Level, SteeringSample, WheelSpeedSample
from jackknife_ros.observer.warning import WarningLevel

NAN = math.nan


class Harness:
    """Test-side node: publishes sensors and /clock, records what the observer publishes."""

    def __init__(self, ctx, observer: EkfObserverNode) -> None:
        self.node = Node('observer_test_harness', context=ctx)
        self.observer = observer
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(observer)
        self.executor.add_node(self.node)
        n = self.node
        self.imu = n.create_publisher(rm.Imu, rm.IMU_TOPIC, rm.SENSOR_QOS)
        self.steer = n.create_publisher(rm.JointState, rm.STEERING_TOPIC, rm.SENSOR_QOS)
        self.wheels = n.create_publisher(rm.JointState, rm.WHEEL_SPEEDS_TOPIC, rm.SENSOR_QOS)
        self.clock = n.create_publisher(Clock, '/clock',
                                        QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
        self.hitch: list = []
        self.warning: list = []
        self.diagnostics: list = []
        n.create_subscription(rm.JointState, rm.HITCH_TOPIC, self.hitch.append, rm.HITCH_QOS)
        n.create_subscription(rm.DiagnosticArray, rm.WARNING_TOPIC, self.warning.append, rm.WARNING_QOS)
        n.create_subscription(rm.DiagnosticArray, rm.DIAGNOSTICS_TOPIC, self.diagnostics.append,
                              rm.DIAGNOSTICS_QOS)
        self.wait(lambda: all(p.get_subscription_count() > 0 for p in (self.imu, self.steer, self.wheels)),
                  5.0, 'discovery')

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)

    def wait(self, cond: Callable[[], bool], timeout: float, what: str = '') -> None:
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                raise AssertionError(f'timed out waiting for {what}')
            self.executor.spin_once(timeout_sec=0.005)

    def deliver(self, pub, msg, cond: Callable[[], bool], what: str) -> None:
        """Publish (best effort) and spin until the observer has it; re-send if a sample was lost."""
        for _ in range(10):
            pub.publish(msg)
            end = time.monotonic() + 0.3
            while time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.002)
                if cond():
                    return
        raise AssertionError(f'observer never received {what}')

    def publish_frame(self, frame) -> None:
        """Publish one frame's steering, wheel speeds and IMU (in the plant's order), best effort."""
        imu, steer, wheels = rm.frame_messages(frame)
        for pub, msg in ((self.steer, steer), (self.wheels, wheels), (self.imu, imu)):
            pub.publish(msg)

    def set_clock(self, t: float) -> None:
        self.clock.publish(Clock(clock=rm.to_time_msg(t)))

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.observer.destroy_node()


def _stamp_is(sample, t: float) -> bool:
    return sample is not None and abs(sample.stamp - t) < 5e-10


def _observer(ctx, **params) -> EkfObserverNode:
    return EkfObserverNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def _diag(msgs: list, name: str):
    """Newest status called ``name`` in the recorded /diagnostics arrays."""
    for arr in reversed(msgs):
        for st in arr.status:
            if st.name == name:
                return st
    return None


def _kv(st) -> dict[str, str]:
    return {k.key: k.value for k in st.values}


# --------------------------------------------------------------------------------------------------
def test_imu_triggered_node_reproduces_the_core_and_warns_on_a_jackknife(ros_context, half_gvw):
    """Step per IMU message: the node's outputs equal HitchObserver on the same frames, and the
    published warning goes CAUTION before the true hitch state leaves the box, then WARNING."""
    scn = scenario_library(half_gvw)['locked_drive_jackknife_mu03']
    run = simulate_truth(scn, half_gvw)
    frames = make_frames(run)
    cfg = load_observer_config('observer')
    offline = HitchObserver(half_gvw, cfg)
    node = _observer(ros_context, trigger='imu', use_sim_time=True, vehicle='half_gvw',
                     observer_config='observer')
    h = Harness(ros_context, node)
    try:
        h.set_clock(0.0)
        expected = []
        for k, f in enumerate(frames):
            imu, steer, wheels = rm.frame_messages(f)
            h.deliver(h.steer, steer, lambda: _stamp_is(node.monitor.steering, f.t), 'steering')
            h.deliver(h.wheels, wheels, lambda: _stamp_is(node.monitor.wheels, f.t), 'wheel speeds')
            h.deliver(h.imu, imu, lambda: node.steps == k + 1, 'imu')
            h.set_clock(f.t)
            expected.append(offline.step(rm.messages_to_frame(sm.from_time_msg(imu.header.stamp),
                                                              imu, steer, wheels)))
            got = node.last_output
            assert got.t == expected[-1].t
            assert _same(got.hitch_angle, expected[-1].hitch_angle), (k, got, expected[-1])
            assert got.warning == expected[-1].warning and got.status == expected[-1].status
        h.wait(lambda: len(h.warning) >= len(frames) and len(h.hitch) >= len(frames), 5.0, 'outputs')
    finally:
        h.close()

    assert node.counts['callback_error'] == 0
    hitch = [rm.parse_hitch(m) for m in h.hitch]
    assert [x.t for x in hitch] == pytest.approx([f.t for f in frames], abs=1e-9)
    # the published estimate is the core's, to the last bit
    np.testing.assert_array_equal(np.array([x.hitch_angle for x in hitch]),
                                  np.array([o.hitch_angle for o in expected]))
    reports = [rm.parse_warning(m) for m in h.warning]
    wc = cfg.warning
    exit_t = box_exit_time(run.t, run.gamma, run.q, wc.hitch_angle_limit, wc.hitch_rate_limit)
    first = {lvl: next((r.t for r in reports if r.warning == lvl), None)
             for lvl in (WarningLevel.CAUTION, WarningLevel.WARNING)}
    assert exit_t is not None and first[WarningLevel.CAUTION] is not None
    assert first[WarningLevel.CAUTION] < exit_t, (first, exit_t)
    assert first[WarningLevel.WARNING] is not None
    # the diagnostic level follows the warning level on the wire
    assert {r.level for r in reports if r.warning == WarningLevel.WARNING} == {Level.ERROR}
    assert {r.level for r in reports if r.warning == WarningLevel.CAUTION} == {Level.WARN}
    # a lead-time estimate is published while cautioning
    assert all(math.isfinite(r.time_to_limit) for r in reports if r.warning == WarningLevel.CAUTION)
    # hitch angle tracks the truth before the lock-up
    g_true = np.interp([x.t for x in hitch], run.t, run.gamma)
    pre = np.array([x.t for x in hitch]) < 3.0
    err = np.array([x.hitch_angle for x in hitch])[pre] - g_true[pre]
    assert np.degrees(np.sqrt(np.mean(err ** 2))) < 1.0


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


@pytest.mark.parametrize('clock_ahead', [None, 1.0])
def test_a_burst_of_samples_during_an_executor_stall_is_stepped_not_dropped(ros_context, half_gvw, clock_ahead):
    """Thirty sample sets published while the node's executor does not spin (a stall on a loaded
    host, a bag player ahead of its consumer): the observer steps on every IMU sample once it spins
    again. With the sensor_data profile's 5-sample history the older samples were dropped (this
    test failed on it).

    ``clock_ahead``: /clock also moved on 1 s during the stall. The executor serves the due
    IMU-timeout timer before the queued IMU samples; a timeout step at the clock's time made them
    older than the last step, here by more than the observer's gap limit, so they read as a clock
    that jumped back and reset the observer (this case failed so). The timeout now waits one more
    timer period for them."""
    scn = replace(scenario_library(half_gvw)['steady_curve_70kph'], duration=0.5)
    frames = make_frames(simulate_truth(scn, half_gvw))[:30]
    node = _observer(ros_context, trigger='imu', use_sim_time=True, vehicle='half_gvw')
    h = Harness(ros_context, node)
    try:
        h.set_clock(0.0)
        h.spin(0.1)
        for f in frames:
            h.publish_frame(f)
        if clock_ahead is not None:
            h.set_clock(frames[-1].t + clock_ahead)
        h.wait(lambda: node.steps >= len(frames), 5.0, f'{len(frames)} steps (got {node.steps}, {node.counts})')
        h.spin(0.1)
    finally:
        h.close()
    assert node.counts['out_of_order'] == 0 and node.counts['imu_timeout_step'] == 0, node.counts
    assert node.steps == len(frames) and node.counts['callback_error'] == 0


def test_timer_node_in_sim_time_on_a_stable_curve_raises_no_warning(ros_context, half_gvw):
    """Fixed-rate stepping driven by /clock: steps happen at simulation times, the estimate tracks
    the truth, no CAUTION/WARNING, and a late subscriber still gets the latched warning state."""
    scn = replace(scenario_library(half_gvw)['steady_curve_70kph'], duration=5.0)
    run = simulate_truth(scn, half_gvw)
    frames = make_frames(run)
    node = _observer(ros_context, trigger='timer', rate=100.0, use_sim_time=True)
    h = Harness(ros_context, node)
    try:
        h.set_clock(0.0)
        h.spin(0.05)
        for f in frames:
            imu, steer, wheels = rm.frame_messages(f)
            before = node.steps
            h.deliver(h.steer, steer, lambda: _stamp_is(node.monitor.steering, f.t), 'steering')
            h.deliver(h.wheels, wheels, lambda: _stamp_is(node.monitor.wheels, f.t), 'wheel speeds')
            h.deliver(h.imu, imu, lambda: _stamp_is(node.monitor.imu, f.t), 'imu')
            if f.t > 0:
                h.deliver(h.clock, Clock(clock=rm.to_time_msg(f.t)), lambda: node.steps > before,
                          'a timer step')
        h.wait(lambda: len(h.hitch) >= node.steps, 5.0, 'hitch messages')
        late = []
        h.node.create_subscription(rm.DiagnosticArray, rm.WARNING_TOPIC, late.append, rm.WARNING_QOS)
        h.wait(lambda: len(late) >= rm.WARNING_QOS.depth, 5.0, 'latched warnings')
        h.spin(0.1)
    finally:
        h.close()

    assert node.steps >= len(frames) - 2
    hitch = [rm.parse_hitch(m) for m in h.hitch]
    t = np.array([x.t for x in hitch])
    # stamped in simulation time, at the timer's 10 ms grid
    assert t.max() <= frames[-1].t + 1e-9 and np.allclose(np.diff(t), 0.01, atol=1e-6)
    g = np.array([x.hitch_angle for x in hitch])
    g_true = np.interp(t, run.t, run.gamma)
    settled = t > 2.5
    assert np.degrees(np.max(np.abs(g[settled] - g_true[settled]))) < 1.0
    assert abs(np.degrees(g_true[-1])) > 2.0   # a real curve, not a straight line
    reports = [rm.parse_warning(m) for m in h.warning]
    assert {r.warning for r in reports} == {WarningLevel.OK}
    assert reports[-1].level == Level.OK and reports[-1].mode == 'dynamic'
    # transient local: the late subscriber got the newest statuses, the current one last
    assert len(late) == rm.WARNING_QOS.depth
    assert rm.parse_warning(late[-1]).t == pytest.approx(reports[-1].t)


def test_nan_malformed_and_stale_inputs_give_diagnostics_not_a_crash(ros_context):
    """Wall-clock timer mode: a NaN yaw rate, a malformed wheel-speed message and an IMU that stops
    are reported on /diagnostics (and the warning goes STALE) while the node keeps stepping."""
    node = _observer(ros_context, trigger='timer', rate=50.0, stale_timeout=0.1,
                     diagnostics_period=0.2)
    h = Harness(ros_context, node)
    rng = np.random.default_rng(2)
    # Real sensors carry noise: a bit-identical value for 0.3 s is a stuck sensor to the observer.
    noise = lambda s: float(s * rng.standard_normal())         # noqa: E731

    def publish(yaw_rate: float, imu: bool = True, wheels=None) -> None:
        now = node.get_clock().now().nanoseconds * 1e-9
        if imu:
            h.imu.publish(rm.imu_message(ImuSample(now, yaw_rate + noise(0.003), noise(0.05), noise(0.05))))
        h.steer.publish(rm.steering_message(SteeringSample(now, noise(0.005))))
        ws = [NAN] * 10
        ws[:4] = [15.0 + noise(0.02) for _ in range(4)]
        h.wheels.publish(wheels if wheels is not None else
                         rm.wheel_speeds_message(WheelSpeedSample(now, tuple(ws))))
        h.spin(0.02)

    imu_name = 'ekf_observer: imu input'
    try:
        for _ in range(25):
            publish(0.0)
        # A timer step more than max_age after the last sample (a loaded host) predicts only;
        # the next fresh sample brings the filter back.
        for _ in range(50):
            if node.last_output.mode == 'dynamic':
                break
            publish(0.0)
        assert rm.level_of(_diag(h.diagnostics, imu_name)) == Level.OK
        assert node.last_output.mode == 'dynamic'
        steps_before = node.steps

        for _ in range(15):
            publish(NAN)
        st = _diag(h.diagnostics, imu_name)
        assert rm.level_of(st) == Level.WARN and 'yaw_rate' in st.message
        assert node.last_output.status & ObserverStatus.YAW_RATE_MISSING
        assert math.isfinite(node.last_output.hitch_angle)   # predicted on, not poisoned

        bad = rm.JointState(name=['L1', 'X9'], position=[0.0, 0.0], velocity=[1.0, 2.0],
                            effort=[0.0, 0.0])
        publish(0.0, wheels=bad)
        h.wait(lambda: int(_kv(_diag(h.diagnostics, 'ekf_observer: wheel_speeds input'))['rejected']) >= 1,
               2.0, 'malformed wheel speeds reported')
        st = _diag(h.diagnostics, 'ekf_observer: wheel_speeds input')
        assert 'X9' in _kv(st)['last_error']

        for _ in range(15):
            publish(0.0, imu=False)   # the IMU stops
        st = _diag(h.diagnostics, imu_name)
        assert rm.level_of(st) == Level.STALE and 'stale' in st.message
        rep = rm.parse_warning(h.warning[-1])
        assert rep.level == Level.STALE and 'imu' in rep.values['stale_inputs']
        assert node.last_output.status & ObserverStatus.YAW_RATE_STALE
        assert node.steps > steps_before + 20

        # A gyro stuck at a constant: flagged with its SPN/FMI on /diagnostics, not used.
        for _ in range(40):
            now = node.get_clock().now().nanoseconds * 1e-9
            h.imu.publish(rm.imu_message(ImuSample(now, 0.2, noise(0.05), noise(0.05))))
            h.steer.publish(rm.steering_message(SteeringSample(now, noise(0.005))))
            h.wheels.publish(rm.wheel_speeds_message(WheelSpeedSample(
                now, tuple([15.0 + noise(0.02) for _ in range(4)] + [NAN] * 6))))
            h.spin(0.02)
        h.wait(lambda: 'yaw_rate' in _kv(_diag(h.diagnostics, 'ekf_observer: sensor faults')), 2.0,
               'sensor fault reported')
        st = _diag(h.diagnostics, 'ekf_observer: sensor faults')
        assert 'SPN 1808' in _kv(st)['yaw_rate']
    finally:
        h.close()
    assert node.counts['callback_error'] == 0


def test_bad_parameters_are_refused_with_the_parameter_name(ros_context):
    with pytest.raises(NodeConfigError, match='rate'):
        _observer(ros_context, rate=-5.0)
    with pytest.raises(NodeConfigError, match='trigger'):
        _observer(ros_context, trigger='sometimes')


def test_main_exits_with_an_error_code_on_a_missing_config(capsys):
    import threading

    import rclpy
    # Safety net: should main() ever start spinning, shut it down so the test fails instead of hanging.
    guard = threading.Timer(10.0, rclpy.try_shutdown)
    guard.start()
    try:
        # argv as a console script gets it (program name first)
        code = main(['ekf_observer', '--ros-args', '-p', 'observer_config:=no_such_tuning'])
    finally:
        guard.cancel()
    assert code == 1
    assert 'no_such_tuning' in capsys.readouterr().err


@pytest.mark.parametrize('sig', ['SIGINT', 'SIGTERM'])
def test_the_observer_process_serves_its_timer_and_stops_on_a_signal(ros_context, tmp_path, sig):
    """The node process spins rclpy's events executor in slices (its ``spin()`` in these wheels
    returns neither on shutdown nor on SIGTERM): it steps on its timer and publishes warnings, and
    either signal ends it with status 0 within a few seconds."""
    import os
    import signal
    import subprocess
    import sys

    from _processes import stop_cleanly
    from diagnostic_msgs.msg import DiagnosticArray

    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_context.get_domain_id()),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.Popen([sys.executable, '-m', 'jackknife_ros.nodes.ekf_observer', '--ros-args', '-p',
                             'vehicle:=half_gvw'], env=env, cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    probe = Node('observer_probe', context=ros_context)
    got: list[DiagnosticArray] = []
    probe.create_subscription(DiagnosticArray, rm.WARNING_TOPIC, got.append, rm.WARNING_QOS)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(probe)
    try:
        # A fresh machine may compile the kernels first: allow minutes to start.
        end = time.monotonic() + 240.0
        while proc.poll() is None and len(got) < 20 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.1)
        assert proc.poll() is None, proc.communicate()[0][-3000:]
        assert len(got) >= 20, 'no warnings from the observer process'
        stop_cleanly(proc, getattr(signal, sig), timeout=20)
    finally:
        ex.shutdown()
        probe.destroy_node()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()

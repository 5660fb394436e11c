"""``stability_controller`` node: topics in, valid axle-group frames out on the CAN bus; a malformed
message is counted, not a crash; ``enabled: false`` at run time stops the intervention."""
from __future__ import annotations

import math
import time
import uuid

import can
import numpy as np
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu, JointState

from jackknife_ros import ros_messages as rm
from jackknife_ros.can.intervention import AxleGroup, AxleGroupIntervention, AxleGroupMode, XbrControlMode
from jackknife_ros.can.intervention_receiver import InterventionReceiver
from jackknife_ros.nodes.stability_controller import StabilityControllerNode
from jackknife_ros.observer.sensor_assembly import BrakeStatusSample, ImuSample, Level, SteeringSample, WheelSpeedSample
from jackknife_ros.observer.sensor_frame import ABS_ACTIVE, ABS_FAILED
from jackknife_ros.topics import HITCH_JOINTS

SPEED = 20.0


def _warning(t: float, level: str, cause: str) -> rm.DiagnosticArray:
    values = {'warning': level, 'time_to_limit_s': 0.4, 'mode': 'dynamic', 'status': 0, 'cause': cause,
              'disarm_reason': ''}
    lvl = Level.WARN if level == 'CAUTION' else Level.OK
    return rm.diagnostic_array(t, [rm.diagnostic_status(rm.WARNING_STATUS_NAME, lvl, level, values)])


def _hitch(t: float) -> JointState:
    return JointState(header=rm.diagnostic_array(t, []).header, name=list(HITCH_JOINTS),
                      position=[-0.05, -0.1], velocity=[-0.1, 0.0], effort=[0.01, 0.01])


def test_the_node_sends_valid_axle_group_and_xbr_frames_and_survives_bad_messages(ros_context):
    """Tractor ABS failed, trailer ABS regulating: a locked drive tandem is released, the steer axle
    held at the driver's demand and the XBR asks for extra (trailer) braking; both frames valid."""
    channel = f'stab-{uuid.uuid4().hex}'
    node = StabilityControllerNode(context=ros_context, parameter_overrides=[
        Parameter('can_channel', value=channel), Parameter('diagnostics_period', value=0.2)])
    src = Node('stab_source', context=ros_context)
    pubs = {'imu': src.create_publisher(Imu, rm.IMU_TOPIC, rm.SENSOR_QOS),
            'steer': src.create_publisher(JointState, rm.STEERING_TOPIC, rm.SENSOR_QOS),
            'wheels': src.create_publisher(JointState, rm.WHEEL_SPEEDS_TOPIC, rm.SENSOR_QOS),
            'brakes': src.create_publisher(JointState, rm.BRAKE_STATUS_TOPIC, rm.SENSOR_QOS),
            'warning': src.create_publisher(rm.DiagnosticArray, rm.WARNING_TOPIC, rm.WARNING_QOS),
            'hitch': src.create_publisher(JointState, rm.HITCH_TOPIC, rm.HITCH_QOS)}
    diags: list = []
    src.create_subscription(rm.DiagnosticArray, rm.DIAGNOSTICS_TOPIC, diags.append, rm.DIAGNOSTICS_QOS)
    brakes_bus = can.Bus(interface='virtual', channel=channel)
    rx = InterventionReceiver()
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(src)
    accepted: list = []

    def drain(t: float) -> None:
        while (msg := brakes_bus.recv(timeout=0.0)) is not None:
            v = rx.receive(msg, t)
            assert v is not None and v.accepted, v
            accepted.append((t, v.value))

    def period(k: int, locked: bool, enabled_warning: bool = True) -> None:
        t = 0.01 * k
        wheels = np.full(10, SPEED)
        if locked:
            wheels[2:6] = 0.0                                       # drive tandem locked
        pubs['imu'].publish(rm.imu_message(ImuSample(t, 0.1, 2.0, -3.0)))
        pubs['steer'].publish(rm.steering_message(SteeringSample(t, math.radians(40.0))))
        pubs['wheels'].publish(rm.wheel_speeds_message(WheelSpeedSample(t, tuple(wheels))))
        pubs['brakes'].publish(rm.brake_status_message(BrakeStatusSample(t, 0.9, ABS_FAILED, ABS_ACTIVE)))
        pubs['warning'].publish(_warning(t, 'CAUTION' if enabled_warning else 'OK', 'tractor_jackknife'))
        for _ in range(4):
            ex.spin_once(timeout_sec=0.01)
        pubs['hitch'].publish(_hitch(t))
        for _ in range(4):
            ex.spin_once(timeout_sec=0.01)
        drain(t)

    try:
        for k in range(30):
            period(k, locked=False)
        assert not accepted                                        # rolling wheels: nothing to do
        for k in range(30, 60):
            period(k, locked=True)
        assert accepted, node.counts
        groups = [v for _, v in accepted if isinstance(v, AxleGroupIntervention)]
        xbrs = [v for _, v in accepted if not isinstance(v, AxleGroupIntervention)]
        assert len(groups) == len(xbrs)
        assert groups[-1].command(AxleGroup.DRIVE).mode == AxleGroupMode.RELEASE
        assert groups[-1].command(AxleGroup.STEER).mode == AxleGroupMode.LIMIT
        assert groups[-1].command(AxleGroup.TRAILER).mode == AxleGroupMode.NONE
        assert xbrs[-1].control_mode == XbrControlMode.MAXIMUM and xbrs[-1].acceleration_demand < 0.0
        # Malformed messages: counted, the node keeps running.
        pubs['hitch'].publish(JointState(name=['nope'], position=[0.0], velocity=[0.0], effort=[0.0]))
        bad = rm.DiagnosticArray()
        bad.status = [rm.diagnostic_status(rm.WARNING_STATUS_NAME, Level.OK, 'x', {'warning': 'SOMETHING'})]
        pubs['warning'].publish(bad)
        end = time.monotonic() + 2.0
        while time.monotonic() < end and not (node.counts['bad_hitch'] and node.counts['bad_warning']):
            ex.spin_once(timeout_sec=0.05)
        assert node.counts['bad_hitch'] == 1 and node.counts['bad_warning'] == 1
        assert node.counts.get('callback_error', 0) == 0
        # Disabled at run time: one all-off pair, then silence.
        node.set_parameters([Parameter('enabled', value=False)])
        n = len(accepted)
        for k in range(60, 80):
            period(k, locked=True)
        assert len(accepted) == n + 2 and not any(v.active for _, v in accepted[-2:])
        assert any(s.name == 'stability_controller: controller' and 'intervening' in s.message
                   for d in diags for s in d.status)
    finally:
        for n_ in (src, node):
            ex.remove_node(n_)
            n_.destroy_node()
        ex.shutdown()
        brakes_bus.shutdown()

"""Shared pieces of the bag tests: real ROS messages with every field filled, written to a bag, and
a comparison of decoded objects (any decoder) against the rclpy originals."""
from __future__ import annotations

import array
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jackknife_ros.bag import BagWriter, OfferedQos


@dataclass(frozen=True)
class Written:
    topic: str
    msg_type: str
    msg: Any           # the rclpy message
    data: bytes        # its CDR serialization
    log_time_ns: int
    publish_time_ns: int


def _header(stamp_ns: int, frame: str):
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header
    return Header(stamp=Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id=frame)


def imu(k: int):
    from sensor_msgs.msg import Imu
    m = Imu(header=_header(1_700_000_000_000_000_000 + k * 10_000_000, 'imu_link'))
    m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w = 0.1, -0.2, 0.3, 0.9
    m.orientation_covariance = [0.01 * (i + 1) for i in range(9)]
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = 0.05 * k, -0.01, 0.25
    m.angular_velocity_covariance = [1e-4 * i for i in range(9)]
    m.linear_acceleration.x, m.linear_acceleration.y = -3.5 + 0.001 * k, 0.4
    m.linear_acceleration.z = 9.80665
    m.linear_acceleration_covariance = [-1.0] + [0.0] * 8
    return m


def joint_state(k: int):
    from sensor_msgs.msg import JointState
    return JointState(header=_header(1_700_000_000_000_000_000 + k * 20_000_000, 'base'),
                      name=['steer', 'drive_left', 'drive_right'],
                      position=[0.01 * k, 1.5, -1.5], velocity=[0.2, 31.4 + k, 31.3],
                      effort=[12.5, -800.0, 801.25])


def diagnostics(k: int):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    return DiagnosticArray(header=_header(1_700_000_000_000_000_000 + k, ''), status=[
        DiagnosticStatus(level=DiagnosticStatus.WARN, name='abs/tractor', message='wheel slip',
                         hardware_id='ecu-0x0b', values=[KeyValue(key='slip', value=f'{k}'),
                                                         KeyValue(key='axle', value='2')]),
        DiagnosticStatus(level=DiagnosticStatus.OK, name='ebs', message='', hardware_id='',
                         values=[])])


def markers(k: int):
    from builtin_interfaces.msg import Duration
    from geometry_msgs.msg import Point
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray, MeshFile, UVCoordinate
    a = Marker(header=_header(1_700_000_000_000_000_000 + k, 'map'), ns='trailer', id=k,
               type=Marker.LINE_STRIP, action=Marker.ADD, frame_locked=True,
               lifetime=Duration(sec=1, nanosec=500_000_000), text='hitch 12 deg',
               mesh_resource='package://x/trailer.dae', texture_resource='tex',
               points=[Point(x=float(i), y=-float(i), z=0.5) for i in range(4)],
               colors=[ColorRGBA(r=0.25, g=0.5, b=0.75, a=1.0) for _ in range(4)],
               uv_coordinates=[UVCoordinate(u=0.125, v=0.875)],
               mesh_file=MeshFile(filename='t.stl', data=[0, 1, 254, 255]),
               mesh_use_embedded_materials=True)
    a.pose.position.x, a.pose.orientation.w = 12.5, 1.0
    a.scale.x, a.scale.y, a.scale.z = 0.1, 0.2, 0.3
    a.color = ColorRGBA(r=1.0, g=0.5, b=0.0, a=0.75)
    a.texture.format, a.texture.data = 'png', [137, 80, 78, 71]
    b = Marker(ns='tractor', id=-1, type=Marker.CUBE, action=Marker.DELETE)
    return MarkerArray(markers=[a, b])


def clock(k: int):
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock
    return Clock(clock=Time(sec=100 + k, nanosec=k * 1000))


SOURCES = [
    ('/imu', 'sensor_msgs/msg/Imu', imu, 10_000_000),
    ('/joint_states', 'sensor_msgs/msg/JointState', joint_state, 20_000_000),
    ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', diagnostics, 100_000_000),
    ('/markers', 'visualization_msgs/msg/MarkerArray', markers, 50_000_000),
    ('/clock', 'rosgraph_msgs/msg/Clock', clock, 1_000_000),
]


def sample_stream(duration_ns: int = 200_000_000, t0: int = 1_000_000_000) -> list[Written]:
    """All topics at their periods over ``duration_ns``, in log-time order."""
    from rclpy.serialization import serialize_message
    out: list[Written] = []
    for topic, msg_type, make, period in SOURCES:
        for k, t in enumerate(range(t0, t0 + duration_ns, period)):
            msg = make(k)
            out.append(Written(topic, msg_type, msg, serialize_message(msg), t + 7 * k % 3,
                               t - 1000 - k))
    out.sort(key=lambda w: w.log_time_ns)
    return out


def write_bag(path: Path, stream: list[Written], **kwargs: Any) -> Path:
    with BagWriter(path, **kwargs) as bag:
        for topic, msg_type, *_ in SOURCES:
            bag.add_topic(topic, msg_type, OfferedQos(history='keep_last', depth=10))
        for w in stream:
            bag.write(w.topic, w.data, w.log_time_ns, w.publish_time_ns)
    return path


def plain(msg: Any) -> Any:
    """An rclpy message as nested dicts/lists of Python scalars (byte fields as ints)."""
    if hasattr(msg, 'get_fields_and_field_types'):
        return {n: plain(getattr(msg, n)) for n in msg.get_fields_and_field_types()}
    if isinstance(msg, (bytes, bytearray)):
        return list(msg) if len(msg) != 1 else msg[0]
    if isinstance(msg, (list, tuple, array.array, np.ndarray)):
        return [plain(x) for x in msg]
    if isinstance(msg, np.generic):
        return msg.item()
    return msg


def plain_like(template: Any, obj: Any) -> Any:
    """A decoded object (mcap_ros2, rosbags, …) in the shape of :func:`plain` of ``template``.

    Walks the field names of the rclpy original, so a missing field raises AttributeError, and
    converts whatever container the decoder used to plain lists.
    """
    if hasattr(template, 'get_fields_and_field_types'):
        return {n: plain_like(getattr(template, n), getattr(obj, n))
                for n in template.get_fields_and_field_types()}
    if isinstance(template, (bytes, bytearray)) and len(template) == 1:
        return obj[0] if isinstance(obj, (bytes, bytearray)) else int(obj)
    if isinstance(template, (bytes, bytearray, list, tuple, array.array, np.ndarray)):
        items = list(obj)
        if len(items) != len(template):
            return ('length', len(items))
        return [plain_like(t, o) for t, o in zip(template, items)]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def frames_equal(a: Any, b: Any, time_tol: float = 0.0) -> bool:
    """Two SensorFrames field by field (``nan`` equals ``nan``); times may differ by ``time_tol`` s."""
    import math

    def same(x: float, y: float, tol: float) -> bool:
        return x == y or (math.isnan(x) and math.isnan(y)) or abs(x - y) <= tol

    for name in ('t', 'imu_stamp', 'steering_stamp', 'wheel_speed_stamp'):
        if not same(getattr(a, name), getattr(b, name), time_tol):
            return False
    for name in ('yaw_rate', 'lateral_accel', 'longitudinal_accel', 'handwheel_angle'):
        if not same(getattr(a, name), getattr(b, name), 0.0):
            return False
    wa, wb = np.asarray(a.wheel_speed, dtype=float), np.asarray(b.wheel_speed, dtype=float)
    return wa.shape == wb.shape and bool(np.all((wa == wb) | (np.isnan(wa) & np.isnan(wb))))

"""Reading the sensor messages by field and joint name, without rclpy.

The one implementation behind :mod:`jackknife_ros.ros_messages` (the nodes) and
:mod:`jackknife_ros.bag.sensor_bag` (offline, on messages decoded from a bag): anything with the
message's attribute names will do. The layouts are documented in :mod:`jackknife_ros.ros_messages`.
"""
from __future__ import annotations

import math
from typing import Any

from jackknife_ros.observer.sensor_assembly import (
    BrakeStatusSample,
    ImuSample,
    MessageError,
    SteeringSample,
    WheelSpeedSample,
)
from jackknife_ros.observer.sensor_frame import HUB_NAMES
from jackknife_ros.topics import BRAKE_STATUS_JOINTS, HANDWHEEL_JOINT


def from_time_msg(stamp: Any) -> float:
    """``builtin_interfaces/Time`` (or anything with ``sec``/``nanosec``) → seconds."""
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


def joint_index(msg: Any, what: str) -> dict[str, int]:
    """Joint name → index in a JointState; :class:`MessageError` on duplicate names."""
    names = list(msg.name)
    if len(set(names)) != len(names):
        raise MessageError(f'{what}: duplicate joint names {names}')
    return {n: i for i, n in enumerate(names)}


def parse_imu(msg: Any) -> ImuSample:
    """``/vehicle/imu`` → :class:`ImuSample` (non-finite values pass through as ``nan``/``inf``;
    the observer and :class:`~jackknife_ros.observer.sensor_assembly.InputMonitor` judge them)."""
    return ImuSample(from_time_msg(msg.header.stamp), float(msg.angular_velocity.z),
                     float(msg.linear_acceleration.y), float(msg.linear_acceleration.x))


def parse_steering(msg: Any) -> SteeringSample:
    """``/vehicle/steering`` → :class:`SteeringSample`. :raises MessageError: no ``handwheel`` joint
    or a ``position`` array that does not match ``name``."""
    idx = joint_index(msg, 'steering')
    if HANDWHEEL_JOINT not in idx:
        raise MessageError(f'steering: no {HANDWHEEL_JOINT!r} joint in {list(msg.name)}')
    if len(msg.position) != len(msg.name):
        raise MessageError(f'steering: {len(msg.name)} names but {len(msg.position)} positions')
    return SteeringSample(from_time_msg(msg.header.stamp), float(msg.position[idx[HANDWHEEL_JOINT]]))


def _named_values(msg: Any, what: str, field: str, names: tuple[str, ...], noun: str) -> tuple[float, ...]:
    """``msg.<field>`` in the order of ``names`` (joints not in the message: nan). :raises
    MessageError: unknown or duplicate names, or ``field`` not matching ``name``."""
    idx = joint_index(msg, what)
    unknown = [n for n in idx if n not in names]
    if unknown:
        raise MessageError(f'{what}: unknown {noun} {unknown} (expected {" ".join(names)})')
    vals = getattr(msg, field)
    if len(vals) != len(msg.name):
        raise MessageError(f'{what}: {len(msg.name)} names but {len(vals)} {field} values')
    return tuple(float(vals[idx[j]]) if j in idx else math.nan for j in names)


def parse_wheel_speeds(msg: Any) -> WheelSpeedSample:
    """``/vehicle/wheel_speeds`` → :class:`WheelSpeedSample`, by joint name; hubs not in the message
    are ``nan``. :raises MessageError: unknown or duplicate names, or ``velocity`` not matching
    ``name``."""
    speeds = _named_values(msg, 'wheel speeds', 'velocity', HUB_NAMES, 'hub names')
    return WheelSpeedSample(from_time_msg(msg.header.stamp), speeds)


def parse_brake_status(msg: Any) -> BrakeStatusSample:
    """``/vehicle/brake_status`` → :class:`BrakeStatusSample`, by joint name (missing joints are
    unknown). :raises MessageError: unknown or duplicate names, or ``position`` not matching
    ``name``."""
    v = _named_values(msg, 'brake status', 'position', BRAKE_STATUS_JOINTS, 'joints')
    return BrakeStatusSample(from_time_msg(msg.header.stamp), *v)

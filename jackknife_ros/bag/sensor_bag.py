"""The observer's sensor topics in a bag, as observer frames (no ROS graph, no rclpy).

:func:`read_sensor_bag` turns the sensor topics (and ``/truth/hitch``) back into
:class:`~jackknife_ros.observer.sensor_frame.SensorFrame` s by the rules of the ``ekf_observer``
node with ``trigger: imu``, so that replay reproduces what the node computed live: one frame per IMU
message from the newest steering and wheel-speed samples before it, each keeping its own stamp; a
message that does not decode or fit the layout is counted in :attr:`SensorBag.problems` and, as in
the node, does not replace the newest sample of its group. :func:`write_sensor_bag` is the inverse
(frames → bag, CDR by ``rosbags``). Topic and joint names are those of :mod:`jackknife_ros.topics`.
A damaged bag gives what could be read, with its :class:`~jackknife_ros.bag.RecoveryReport`.
Running the observer over the frames is :mod:`jackknife_ros.evaluation.replay`.
"""
from __future__ import annotations

import functools
import math
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from jackknife_ros import sensor_messages as sm
from jackknife_ros import topics
from jackknife_ros.bag import BagError, BagReader, BagWriter, DecodeError, OfferedQos, RecoveryReport
from jackknife_ros.bag.decode import decoder_for
from jackknife_ros.bag.definitions import ENCODING_MSG
from jackknife_ros.common.imu import imu_covariances
from jackknife_ros.observer.sensor_assembly import MessageError, assemble_frame
from jackknife_ros.observer.sensor_frame import HUB_NAMES, SensorFrame

_NS = 1_000_000_000
_nan = math.nan


class ReplayError(BagError):
    """The bag cannot be replayed through the observer (no IMU topic, wrong types, bad option)."""


IMU_TYPE = 'sensor_msgs/msg/Imu'
JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
#: SensorFrame attribute ← dotted field path in ``sensor_msgs/Imu`` (ISO axes), as
#: :func:`jackknife_ros.sensor_messages.parse_imu` reads them.
IMU_FIELDS = (('yaw_rate', 'angular_velocity.z'), ('lateral_accel', 'linear_acceleration.y'),
              ('longitudinal_accel', 'linear_acceleration.x'))
#: JointState joint of the true hitch angle (``position``, rad) and rate (``velocity``, rad/s).
HITCH_JOINT = topics.HITCH_JOINTS[0]


@dataclass
class TruthTrack:
    """True hitch angle (rad) and rate (rad/s) at times ``t`` (s), in time order."""

    t: np.ndarray
    hitch_angle: np.ndarray
    hitch_rate: np.ndarray


@dataclass
class SensorBag:
    """What :func:`read_sensor_bag` found in a bag."""

    path: Path
    frames: list[SensorFrame]
    truth: TruthTrack | None
    recovery: RecoveryReport
    time_source: str
    order: str = 'time'
    #: first log time of the bag, ns (the origin of the lost time ranges); None when empty
    start_time_ns: int | None = None
    #: messages read per topic (decoded or not)
    counts: dict[str, int] = field(default_factory=dict)
    #: problem description → number of messages it affected
    problems: Counter = field(default_factory=Counter)


def _stamp_s(header: Any) -> float:
    """Header stamp in s, as the node reads it; raises ValueError for an impossible stamp."""
    if not 0 <= int(header.stamp.nanosec) < _NS:
        raise ValueError(f'stamp nanosec {header.stamp.nanosec} outside 0..1e9-1')
    return sm.from_time_msg(header.stamp)


def _parse_hitch(msg: Any) -> tuple[float, float]:
    """``/truth/hitch`` → (hitch angle rad, hitch rate rad/s) of its ``hitch`` joint."""
    idx = sm.joint_index(msg, 'hitch')
    if HITCH_JOINT not in idx:
        raise MessageError(f'hitch: no {HITCH_JOINT!r} joint in {list(idx)}')
    if not len(msg.position) == len(msg.velocity) == len(idx):
        raise MessageError('hitch: position and velocity must match name')
    i = idx[HITCH_JOINT]
    return float(msg.position[i]), float(msg.velocity[i])


def _check_type(reader: BagReader, topic: str, expected: str) -> bool:
    """Whether the bag has ``topic``; ReplayError if it has another type or a definition that
    does not parse (a damaged bag: said once, not once per message)."""
    info = reader.topics.get(topic)
    if info is None:
        return False
    if info.msg_type.replace('/msg/', '/') != expected.replace('/msg/', '/'):
        raise ReplayError(f'{reader.path}: topic {topic} has type {info.msg_type}, '
                          f'expected {expected}')
    try:
        if info.schema_encoding == ENCODING_MSG:
            decoder_for(info.msg_type, info.schema_text)
    except DecodeError as exc:
        raise ReplayError(f'{reader.path}: topic {topic}: {exc}') from None
    return True


def read_sensor_bag(bag_path: str | os.PathLike[str], *, time_source: str = 'header',
                    order: str = 'time') -> SensorBag:
    """Read a bag's sensor topics into observer frames and its ``/truth/hitch`` into a track.

    :param bag_path: ``.mcap`` file or rosbag2 directory; a truncated or damaged bag is read as far as
        it can be (see :attr:`SensorBag.recovery`).
    :param time_source: ``'header'`` (message stamps) or ``'log'`` (recorder receive times), for the
        frame times and the truth times.
    :param order: ``'time'`` (by those times, sensor inputs before the IMU on a tie) or ``'receive'``
        (the bag's order).

    Raises :class:`ReplayError` when the bag has no IMU topic, a topic has an unexpected type or an
    option is invalid, and :class:`~jackknife_ros.bag.BagError` when the file is not readable.
    """
    if time_source not in ('header', 'log'):
        raise ReplayError(f"time_source must be 'header' or 'log', got {time_source!r}")
    if order not in ('time', 'receive'):
        raise ReplayError(f"order must be 'time' or 'receive', got {order!r}")
    problems: Counter = Counter()
    counts: Counter = Counter()
    parsers = {topics.IMU_TOPIC: sm.parse_imu, topics.STEERING_TOPIC: sm.parse_steering,
               topics.WHEEL_SPEEDS_TOPIC: sm.parse_wheel_speeds,
               topics.BRAKE_STATUS_TOPIC: sm.parse_brake_status, topics.TRUTH_HITCH_TOPIC: _parse_hitch}
    with BagReader(bag_path) as reader:
        if not _check_type(reader, topics.IMU_TOPIC, IMU_TYPE):
            raise ReplayError(f'{reader.path}: no {topics.IMU_TOPIC} topic; the bag has '
                              f'{sorted(reader.topics)}')
        wanted = [topics.IMU_TOPIC] + [t for t in list(parsers)[1:]
                                       if _check_type(reader, t, JOINT_STATE_TYPE)]
        events: list[tuple[float, int, int, str, Any]] = []   # (time, tie priority, bag order, …)
        for seq, m in enumerate(reader.messages(wanted)):
            counts[m.topic] += 1
            try:
                msg = reader.decode(m)
                stamp = _stamp_s(msg.header)
                value = parsers[m.topic](msg)
            except DecodeError:
                problems[f'{m.topic}: message does not decode'] += 1
                continue
            except MessageError as exc:
                problems[f'{m.topic}: {exc}'] += 1
                continue
            except (AttributeError, TypeError, ValueError) as exc:
                problems[f'{m.topic}: unexpected layout ({type(exc).__name__}: {exc})'] += 1
                continue
            t = stamp if time_source == 'header' else m.log_time_ns / _NS
            events.append((t, 1 if m.topic == topics.IMU_TOPIC else 0, seq, m.topic, value))

    if order == 'time':
        events.sort(key=lambda e: (e[0], e[1], e[2]))
    frames: list[SensorFrame] = []
    truth_rows: list[tuple[float, float, float]] = []
    newest: dict[str, Any] = {}     # topic → its newest sample
    for t, _, _, topic, value in events:
        if topic == topics.IMU_TOPIC:
            frames.append(assemble_frame(t, value, newest.get(topics.STEERING_TOPIC),
                                         newest.get(topics.WHEEL_SPEEDS_TOPIC),
                                         newest.get(topics.BRAKE_STATUS_TOPIC)))
        elif topic == topics.TRUTH_HITCH_TOPIC:
            truth_rows.append((t, *value))
        else:
            newest[topic] = value
    truth = None
    if truth_rows:
        arr = np.array(truth_rows, dtype=float)
        truth = TruthTrack(t=arr[:, 0], hitch_angle=arr[:, 1], hitch_rate=arr[:, 2])
    return SensorBag(path=reader.path, frames=frames, truth=truth, recovery=reader.recovery,
                     time_source=time_source, order=order, start_time_ns=reader.start_time_ns,
                     counts=dict(counts), problems=problems)


@functools.lru_cache(maxsize=None)
def _typestore() -> Any:
    """The ``rosbags`` type store of Jazzy's interfaces (the ROS wheels' release here; the
    byte-identity with rclpy's CDR is tested)."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _header(store: Any, stamp_ns: int, frame_id: str) -> Any:
    t = store.types
    return t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](
        sec=stamp_ns // _NS, nanosec=stamp_ns % _NS), frame_id=frame_id)


def imu_cdr(stamp_ns: int, measured: dict[str, float], frame_id: str = topics.TRACTOR_FRAME) -> bytes:
    """CDR bytes of an IMU message laid out as ``ros_messages.imu_message`` lays it out:
    ``measured`` maps dotted fields (``'angular_velocity.z'``) to values (a measured field left out
    is ``nan``); the axes the IMU does not measure are 0 with the unmeasured variance
    (:mod:`jackknife_ros.common.imu`), the measured ones of unknown variance, and the orientation is
    "not provided" (REP 145)."""
    store = _typestore()
    t = store.types
    sensed = {dotted for _attr, dotted in IMU_FIELDS}
    axes = {g: {a: measured.get(f'{g}.{a}', _nan if f'{g}.{a}' in sensed else 0.0) for a in 'xyz'}
            for g in ('angular_velocity', 'linear_acceleration')}
    angular_cov, linear_cov = imu_covariances()
    msg = t[IMU_TYPE](
        header=_header(store, stamp_ns, frame_id),
        orientation=t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.array([-1.0] + [0.0] * 8),
        angular_velocity=t['geometry_msgs/msg/Vector3'](**axes['angular_velocity']),
        angular_velocity_covariance=np.array(angular_cov),
        linear_acceleration=t['geometry_msgs/msg/Vector3'](**axes['linear_acceleration']),
        linear_acceleration_covariance=np.array(linear_cov))
    return store.serialize_cdr(msg, IMU_TYPE)


def joint_state_cdr(stamp_ns: int, name: Sequence[str], position: Sequence[float] = (),
                    velocity: Sequence[float] = (), effort: Sequence[float] = (),
                    frame_id: str = topics.TRACTOR_FRAME) -> bytes:
    """CDR bytes of a JointState (arrays as given, even when they do not match ``name``)."""
    store = _typestore()
    msg = store.types[JOINT_STATE_TYPE](
        header=_header(store, stamp_ns, frame_id), name=[str(n) for n in name],
        position=np.asarray(position, dtype=float), velocity=np.asarray(velocity, dtype=float),
        effort=np.asarray(effort, dtype=float))
    return store.serialize_cdr(msg, JOINT_STATE_TYPE)


def _time_ns(name: str, seconds: float) -> int:
    if not math.isfinite(seconds) or seconds < 0 or seconds >= 2**31:
        raise ReplayError(f'{name} = {seconds!r} s cannot be a ROS stamp (finite, 0 ≤ t < 2**31 s)')
    return int(round(seconds * _NS))


def write_sensor_bag(path: str | os.PathLike[str], frames: Iterable[SensorFrame],
                     truth: TruthTrack | None = None, *, overwrite: bool = False, **writer_options: Any) -> Path:
    """Write frames (and optionally the true hitch track) as the sensor topics of a bag.

    Each frame becomes one steering, one wheel-speed and one IMU message (in that order), stamped
    with the frame's ``steering_stamp``, ``wheel_speed_stamp`` and ``imu_stamp`` and logged at the
    frame time ``t``; the truth is logged at its own times. Every stamp must be finite and ≥ 0
    (a ROS ``Time`` cannot say "missing"). Times are rounded to whole ns. QoS recorded: what
    ``qos_profile_sensor_data`` offers (best effort, volatile). ``writer_options`` go to
    :class:`~jackknife_ros.bag.BagWriter` (``chunk_size``, ``compression``, …). Returns the path.
    """
    sensor_qos = OfferedQos(reliability='best_effort', durability='volatile')
    out = Path(path)
    n = len(HUB_NAMES)
    with BagWriter(out, overwrite=overwrite, **writer_options) as bag:
        for topic, msg_type in ((topics.STEERING_TOPIC, JOINT_STATE_TYPE),
                                (topics.WHEEL_SPEEDS_TOPIC, JOINT_STATE_TYPE),
                                (topics.IMU_TOPIC, IMU_TYPE)):
            bag.add_topic(topic, msg_type, sensor_qos)
        if truth is not None:
            bag.add_topic(topics.TRUTH_HITCH_TOPIC, JOINT_STATE_TYPE,
                          OfferedQos(reliability='reliable', durability='volatile'))
        rows: list[tuple[int, int, str, bytes]] = []
        for i, fr in enumerate(frames):
            log = _time_ns(f'frame {i} t', fr.t)
            s_ns = _time_ns(f'frame {i} steering_stamp', fr.steering_stamp)
            w_ns = _time_ns(f'frame {i} wheel_speed_stamp', fr.wheel_speed_stamp)
            i_ns = _time_ns(f'frame {i} imu_stamp', fr.imu_stamp)
            ws = np.asarray(fr.wheel_speed, dtype=float)
            if ws.shape != (n,):
                raise ReplayError(f'frame {i}: wheel_speed has shape {ws.shape}, expected ({n},)')
            rows.append((log, 0, topics.STEERING_TOPIC, joint_state_cdr(
                s_ns, [topics.HANDWHEEL_JOINT], [fr.handwheel_angle], [_nan], [_nan])))
            rows.append((log, 1, topics.WHEEL_SPEEDS_TOPIC, joint_state_cdr(
                w_ns, HUB_NAMES, [_nan] * n, ws, [_nan] * n)))
            measured = {dotted: float(getattr(fr, attr)) for attr, dotted in IMU_FIELDS}
            rows.append((log, 2, topics.IMU_TOPIC, imu_cdr(i_ns, measured)))
        if truth is not None:
            for t, a, r in zip(truth.t, truth.hitch_angle, truth.hitch_rate):
                ns = _time_ns('truth t', float(t))
                rows.append((ns, -1, topics.TRUTH_HITCH_TOPIC, joint_state_cdr(
                    ns, [HITCH_JOINT], [a], [r], [_nan], 'hitch')))
        rows.sort(key=lambda r: (r[0], r[1]))
        for log, _, topic, data in rows:
            bag.write(topic, data, log)
    return out


__all__ = ['HITCH_JOINT', 'IMU_FIELDS', 'IMU_TYPE', 'JOINT_STATE_TYPE', 'ReplayError', 'SensorBag',
           'TruthTrack', 'imu_cdr', 'joint_state_cdr', 'read_sensor_bag', 'write_sensor_bag']

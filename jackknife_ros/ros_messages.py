"""The one place that says how jackknife_ros talks ROS: topic names, QoS profiles, message layouts.

Every node (observer, J1939 bridge, plant) converts through the functions here, so a layout is
defined once. The topic, joint and frame names (:mod:`jackknife_ros.topics`) and the parsers of the
sensor messages (:mod:`jackknife_ros.sensor_messages`) need no rclpy, so that the offline bag replay
reads the same names the same way. Everything inside is SI; message stamps are ROS time (simulation time under
``use_sim_time``) and carry the time a value was *measured*.

Topics and layouts
------------------
``/vehicle/imu`` — ``sensor_msgs/Imu``, :data:`SENSOR_QOS`, frame ``base_link`` (tractor body, ISO:
    x forward, y left, z up)
    * ``angular_velocity.z`` = yaw rate, rad/s, counter-clockwise positive.
    * ``linear_acceleration.x`` = longitudinal, ``.y`` = lateral acceleration, m/s² (forward, left
      positive).
    * ``angular_velocity.x/y`` and ``linear_acceleration.z`` are not measured: 0 with the variance
      :data:`~jackknife_ros.common.imu.UNMEASURED_VARIANCE` (REP 145); the measured axes carry the
      noise variance of the sensor model (the plant's; 0 = unknown from a real bus).
    * orientation not provided: quaternion identity and ``orientation_covariance[0] = -1``
      (REP 145 "no estimate").
``/vehicle/steering`` — ``sensor_msgs/JointState``, :data:`SENSOR_QOS`
    one joint ``handwheel``: ``position`` = steering-wheel angle, rad, left positive; ``velocity``
    and ``effort`` = ``nan`` (not measured).
``/vehicle/wheel_speeds`` — ``sensor_msgs/JointState``, :data:`SENSOR_QOS`
    ten joints named by :data:`~jackknife_ros.observer.sensor_frame.HUB_NAMES` (``L1 R1 … L5 R5``, axle 1
    steer, 2–3 drive tandem, 4–5 trailer). ``velocity`` = hub *linear* speed ω·r_w in **m/s** (what
    an ABS reports, and what the observer uses; no rolling radius needed downstream — note this
    differs from the rad/s a revolute JointState usually carries). ``nan`` = no sensor on that hub,
    or its signal is lost / not available. ``position`` and ``effort`` are ``nan`` (not measured).
    A reader maps by name, so a publisher may send a subset of the hubs.
``/vehicle/brake_status`` — ``sensor_msgs/JointState``, :data:`SENSOR_QOS` (optional input)
    joints ``brake_pedal`` (``position`` = driver's brake demand, pedal/treadle fraction 0–1, EBC1
    SPN 521), ``tractor_abs`` and ``trailer_abs`` (``position`` = ABS state: 0 not fully
    operational — off or failed, 1 ready, 2 active; EBC1 SPN 1243/563/1836); ``velocity`` and
    ``effort`` ``nan``; ``nan`` position = unknown.
``/jackknife/hitch`` — ``sensor_msgs/JointState``, :data:`HITCH_QOS`
    two joints, each with ``position`` = value, ``velocity`` = its time derivative, ``effort`` =
    the 1-σ standard deviation of ``position``:

    * ``hitch``: position = hitch angle γ (rad), velocity = hitch rate q (rad/s),
      effort = σ(γ) (rad);
    * ``hitch_rate``: position = hitch rate q (rad/s), velocity = hitch acceleration q̇ (rad/s²),
      effort = σ(q) (rad/s).

    Hitch angle γ = ψ_trailer − ψ_tractor (models.md; negative in a steady left turn).
    ``nan`` everywhere while the observer has no estimate.
``/jackknife/warning`` — ``diagnostic_msgs/DiagnosticArray``, :data:`WARNING_QOS` (reliable,
    transient local: a late subscriber gets the current state), one status per observer step named
    :data:`WARNING_STATUS_NAME`:

    * ``level``: ``OK`` (warning OK), ``WARN`` (CAUTION), ``ERROR`` (WARNING), ``STALE`` (no
      estimate: observer uninitialised or sensor inputs stale, and no CAUTION/WARNING active).
    * key/values (SI, numbers as text, ``nan``/``inf`` spelled out): ``warning`` (OK / CAUTION /
      WARNING), ``time_to_limit_s`` (predicted lead time until the hitch state leaves the safe box;
      ``inf`` when not diverging), ``mode`` (dynamic / predict_only / kinematic / uninitialised),
      ``status`` (ObserverStatus bits as an int), ``status_names``, ``hitch_angle_rad``,
      ``hitch_rate_rad_s``, ``hitch_angle_std_rad``, ``hitch_rate_std_rad_s``,
      ``hitch_accel_rad_s2``, ``speed_m_s``, ``steer_rad``, ``nis``, ``nis_dof``, ``stale_inputs``,
      ``diagnostic``, ``disarm_reason`` (why the warning cannot fire, '' when it can), ``cause``
      (tractor_jackknife / trailer_swing / plough_out, '' when none is predicted),
      ``sensor_faults`` (channel: code (SPN, FMI); …), ``friction_mu`` / ``friction_std`` (online
      friction estimate), ``trailer_mass_kg`` / ``trailer_mass_std_kg`` (online mass estimate),
      ``t_s``.
``/diagnostics`` — ``diagnostic_msgs/DiagnosticArray``, :data:`DIAGNOSTICS_QOS`: node health
    (input staleness / non-finite values in the observer, CAN frame problems in the bridge).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Header

from jackknife_ros.common.imu import imu_covariances
from jackknife_ros.observer.output import ObserverOutput
from jackknife_ros.observer.sensor_assembly import (
    BrakeStatusSample,
    ImuSample,
    Level,
    MessageError,
    SteeringSample,
    WheelSpeedSample,
    assemble_frame,
    format_value,
    split_frame,
)
from jackknife_ros.observer.sensor_frame import HUB_NAMES, SensorFrame
from jackknife_ros.observer.warning import WarningLevel
from jackknife_ros.sensor_messages import (
    from_time_msg,
    joint_index,
    parse_brake_status,
    parse_imu,
    parse_steering,
    parse_wheel_speeds,
)
from jackknife_ros.topics import (
    BRAKE_STATUS_JOINTS,
    BRAKE_STATUS_TOPIC,
    DIAGNOSTICS_TOPIC,
    HANDWHEEL_JOINT,
    HITCH_JOINTS,
    HITCH_TOPIC,
    IMU_TOPIC,
    STEERING_TOPIC,
    TRACTOR_FRAME,
    WARNING_TOPIC,
    WHEEL_SPEEDS_TOPIC,
)

__all__ = [
    'IMU_TOPIC', 'STEERING_TOPIC', 'WHEEL_SPEEDS_TOPIC', 'HITCH_TOPIC', 'WARNING_TOPIC',
    'DIAGNOSTICS_TOPIC', 'SENSOR_QOS', 'SENSOR_INPUT_QOS', 'HITCH_QOS', 'WARNING_QOS', 'DIAGNOSTICS_QOS',
    'TRACTOR_FRAME', 'HANDWHEEL_JOINT', 'HITCH_JOINTS', 'WARNING_STATUS_NAME', 'MessageError',
    'to_time_msg', 'imu_message', 'steering_message',
    'wheel_speeds_message', 'frame_messages', 'odometry_message',
    'messages_to_frame', 'hitch_message', 'parse_hitch', 'HitchEstimate', 'warning_message',
    'parse_warning', 'WarningReport', 'WarningMessage', 'warning_level', 'diagnostic_status', 'diagnostic_array',
    'level_of', 'Level', 'HUB_NAMES', 'BRAKE_STATUS_TOPIC', 'brake_status_message',
]

# --------------------------------------------------------------------------------------------------
# Names and QoS

WARNING_STATUS_NAME = 'ekf_observer: jackknife warning'

#: Sensor streams: best effort, volatile, keep last 5 (a late sample is worth less than the next).
SENSOR_QOS: QoSProfile = qos_profile_sensor_data
#: What the consumers of the sensor streams (observer, stability controller) subscribe with: best
#: effort and volatile as published, but half a second of history at 100 Hz instead of 5 samples.
#: They integrate every sample: one dropped in an executor stall (50 ms on a loaded 2-core host) is
#: a gap in the estimate, where a queued one is only late, and a step costs tens of µs, so the
#: backlog clears at once.
SENSOR_INPUT_QOS: QoSProfile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                                          reliability=qos_profile_sensor_data.reliability,
                                          durability=qos_profile_sensor_data.durability)
#: The estimate stream: reliable (so recorders and plots get every step; a reliable publisher also
#: serves best-effort subscribers), volatile, keep last 10.
HITCH_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
#: The warning: reliable + transient local ("latched"). Depth 10 rather than 1 so a subscriber
#: that reads in bursts does not lose a level change; a late joiner gets the last 10 steps, the
#: newest last.
WARNING_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: ``/diagnostics`` as ROS tools expect it: reliable, volatile.
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)

_nan = math.nan
_isfinite = math.isfinite
_NS = 1_000_000_000

# DiagnosticStatus.level is a byte: map the plain levels onto the message constants.
_LEVEL_BYTES = {Level.OK: DiagnosticStatus.OK, Level.WARN: DiagnosticStatus.WARN,
                Level.ERROR: DiagnosticStatus.ERROR, Level.STALE: DiagnosticStatus.STALE}


# --------------------------------------------------------------------------------------------------
# Time

def to_time_msg(t: float) -> Time:
    """Seconds (ROS time) → ``builtin_interfaces/Time``. :raises ValueError: non-finite ``t``."""
    t = float(t)
    if not _isfinite(t):
        raise ValueError(f'cannot stamp a message with time {t!r}')
    sec, nsec = divmod(round(t * _NS), _NS)
    return Time(sec=int(sec), nanosec=int(nsec))


def _header(t: float, frame_id: str = TRACTOR_FRAME) -> Header:
    return Header(stamp=to_time_msg(t), frame_id=frame_id)


def _floats(values: Iterable[Any]) -> list[float]:
    return [float(v) for v in values]


# --------------------------------------------------------------------------------------------------
# Sensor messages

def imu_message(sample: ImuSample, frame_id: str = TRACTOR_FRAME,
                covariances: tuple[list[float], list[float]] | None = None) -> Imu:
    """``/vehicle/imu`` from an :class:`ImuSample` (layout: module docstring). ``covariances``:
    :func:`~jackknife_ros.common.imu.imu_covariances` of the sensor's noise (default: unknown)."""
    m = Imu(header=_header(sample.stamp, frame_id))
    m.orientation.w = 1.0
    m.orientation_covariance[0] = -1.0
    m.angular_velocity.z = float(sample.yaw_rate)
    m.linear_acceleration.x = float(sample.longitudinal_accel)
    m.linear_acceleration.y = float(sample.lateral_accel)
    angular, linear = covariances if covariances is not None else _UNKNOWN_IMU_COVARIANCES
    m.angular_velocity_covariance = angular
    m.linear_acceleration_covariance = linear
    return m


_UNKNOWN_IMU_COVARIANCES = imu_covariances()


def steering_message(sample: SteeringSample, frame_id: str = TRACTOR_FRAME) -> JointState:
    """``/vehicle/steering`` from a :class:`SteeringSample`."""
    return JointState(header=_header(sample.stamp, frame_id), name=[HANDWHEEL_JOINT],
                      position=[float(sample.handwheel_angle)], velocity=[_nan], effort=[_nan])


def wheel_speeds_message(sample: WheelSpeedSample, frame_id: str = TRACTOR_FRAME) -> JointState:
    """``/vehicle/wheel_speeds`` from a :class:`WheelSpeedSample` (all ten hubs, m/s)."""
    n = len(HUB_NAMES)
    return JointState(header=_header(sample.stamp, frame_id), name=list(HUB_NAMES),
                      position=[_nan] * n, velocity=_floats(sample.wheel_speed), effort=[_nan] * n)


def brake_status_message(sample: BrakeStatusSample, frame_id: str = TRACTOR_FRAME) -> JointState:
    """``/vehicle/brake_status`` from a :class:`BrakeStatusSample`."""
    n = len(BRAKE_STATUS_JOINTS)
    return JointState(header=_header(sample.stamp, frame_id), name=list(BRAKE_STATUS_JOINTS),
                      position=[float(sample.brake_demand), float(sample.tractor_abs), float(sample.trailer_abs)],
                      velocity=[_nan] * n, effort=[_nan] * n)


def frame_messages(frame: SensorFrame, frame_id: str = TRACTOR_FRAME,
                   imu_covariance: tuple[list[float], list[float]] | None = None
                   ) -> tuple[Imu, JointState, JointState]:
    """The three sensor messages of a :class:`SensorFrame`: (imu, steering, wheel speeds).

    Each message is stamped with its group's measurement stamp (the frame time if that is ``nan``);
    ``imu_covariance`` as in :func:`imu_message`.
    """
    imu, steering, wheels = split_frame(frame)
    return (imu_message(imu, frame_id, imu_covariance), steering_message(steering, frame_id),
            wheel_speeds_message(wheels, frame_id))


def odometry_message(t: float, x: float, y: float, yaw: float, forward_speed: float,
                     lateral_velocity: float, yaw_rate: float, frame_id: str = 'map',
                     child_frame_id: str = TRACTOR_FRAME) -> Odometry:
    """``nav_msgs/Odometry`` of the tractor: pose of ``child_frame_id`` (the tractor CG) in
    ``frame_id`` (m, rad), twist in ``child_frame_id`` (forward and lateral speed m/s, yaw rate
    rad/s); planar, so z, roll and pitch are 0. Covariances 0: the plant's truth is exact."""
    m = Odometry(header=_header(t, frame_id), child_frame_id=child_frame_id)
    m.pose.pose.position.x, m.pose.pose.position.y = float(x), float(y)
    m.pose.pose.orientation.z, m.pose.pose.orientation.w = math.sin(0.5 * yaw), math.cos(0.5 * yaw)
    m.twist.twist.linear.x, m.twist.twist.linear.y = float(forward_speed), float(lateral_velocity)
    m.twist.twist.angular.z = float(yaw_rate)
    return m


def messages_to_frame(t: float, imu: Imu | None, steering: JointState | None,
                      wheels: JointState | None, brake_status: JointState | None = None) -> SensorFrame:
    """A :class:`SensorFrame` at time ``t`` from the newest message of each sensor topic (or None).

    The stamps of the messages become the frame's per-group stamps, so the observer sees stale data
    as stale. :raises MessageError: a message that cannot be interpreted.
    """
    return assemble_frame(t, parse_imu(imu) if imu is not None else None,
                          parse_steering(steering) if steering is not None else None,
                          parse_wheel_speeds(wheels) if wheels is not None else None,
                          parse_brake_status(brake_status) if brake_status is not None else None)


# --------------------------------------------------------------------------------------------------
# Observer output

@dataclass(frozen=True, slots=True)
class HitchEstimate:
    """What ``/jackknife/hitch`` carries, in SI."""

    t: float
    hitch_angle: float
    hitch_rate: float
    hitch_angle_std: float
    hitch_rate_std: float
    hitch_accel: float


def hitch_message(out: ObserverOutput, frame_id: str = TRACTOR_FRAME) -> JointState:
    """``/jackknife/hitch`` from an observer output (layout: module docstring)."""
    return JointState(header=_header(out.t, frame_id), name=list(HITCH_JOINTS),
                      position=[float(out.hitch_angle), float(out.hitch_rate)],
                      velocity=[float(out.hitch_rate), float(out.hitch_accel)],
                      effort=[float(out.hitch_angle_std), float(out.hitch_rate_std)])


def parse_hitch(msg: JointState) -> HitchEstimate:
    """``/jackknife/hitch`` → :class:`HitchEstimate`. :raises MessageError: not that layout."""
    idx = joint_index(msg, 'hitch')
    if any(j not in idx for j in HITCH_JOINTS):
        raise MessageError(f'hitch: joints {list(HITCH_JOINTS)} expected, got {list(msg.name)}')
    n = len(msg.name)
    if not len(msg.position) == len(msg.velocity) == len(msg.effort) == n:
        raise MessageError('hitch: position, velocity and effort must match name')
    h, r = idx['hitch'], idx['hitch_rate']
    return HitchEstimate(from_time_msg(msg.header.stamp), float(msg.position[h]),
                         float(msg.velocity[h]), float(msg.effort[h]), float(msg.effort[r]),
                         float(msg.velocity[r]))


_WARNING_TEXT = {WarningLevel.OK: 'OK',
                 WarningLevel.CAUTION: 'CAUTION: hitch state diverging towards the limit',
                 WarningLevel.WARNING: 'WARNING: hitch state outside the safe box (jackknife)'}


def warning_level(out: ObserverOutput, stale_inputs: Sequence[str] = ()) -> Level:
    """Diagnostic level of the warning status: the warning's own level when CAUTION or WARNING, else
    STALE while there is no usable estimate (uninitialised, inputs stale, or the warning disarmed
    by a missing, invalid or unsupported estimate), else OK."""
    w = WarningLevel(out.warning)
    if w == WarningLevel.WARNING:
        return Level.ERROR
    if w == WarningLevel.CAUTION:
        return Level.WARN
    if out.mode == 'uninitialised' or stale_inputs or not out.can_warn:
        return Level.STALE
    return Level.OK


#: Keys of the warning status, in the message's order.
_WARNING_KEYS = ('warning', 'time_to_limit_s', 'mode', 'status', 'status_names', 'hitch_angle_rad',
                 'hitch_rate_rad_s', 'hitch_angle_std_rad', 'hitch_rate_std_rad_s', 'hitch_accel_rad_s2',
                 'speed_m_s', 'steer_rad', 'nis', 'nis_dof', 'stale_inputs', 'diagnostic', 'disarm_reason',
                 'cause', 'friction_mu', 'friction_std', 'trailer_mass_kg', 'trailer_mass_std_kg',
                 'sensor_faults', 't_s')


def _warning_values(out: ObserverOutput, stale_inputs: Sequence[str], w: WarningLevel) -> tuple:
    """The values of :data:`_WARNING_KEYS` for one step."""
    return (w.name, out.time_to_limit, out.mode, int(out.status), ','.join(out.status_names),
            out.hitch_angle, out.hitch_rate, out.hitch_angle_std, out.hitch_rate_std, out.hitch_accel,
            out.speed, out.steer, out.nis, int(out.nis_dof), ','.join(stale_inputs), out.diagnostic,
            out.disarm_reason, out.cause, out.friction, out.friction_std, out.trailer_mass,
            out.trailer_mass_std, '; '.join(f.text for f in out.sensor_faults), out.t)


def _warning_text(out: ObserverOutput, stale_inputs: Sequence[str], w: WarningLevel, level: Level) -> str:
    text = _WARNING_TEXT[w]
    if w == WarningLevel.CAUTION and _isfinite(out.time_to_limit):
        text += f' ({out.time_to_limit:.2f} s to limit)'
    if level == Level.STALE:
        if stale_inputs:
            text = f'no hitch estimate: inputs stale ({", ".join(stale_inputs)})'
        elif out.mode == 'uninitialised':
            text = f'no hitch estimate: observer {out.mode}'
        else:
            text = f'warning disarmed: {out.disarm_reason}'
    return text


class WarningMessage:
    """``/jackknife/warning`` (layout: module docstring) kept as one message that :meth:`fill`
    rewrites every step: a publisher serialises the message when it publishes it, so the node
    need not build its two dozen key/value messages anew at 100 Hz.

    :param hardware_id: the status's ``hardware_id`` (the vehicle).
    """

    def __init__(self, hardware_id: str = '') -> None:
        self._values = [KeyValue(key=k) for k in _WARNING_KEYS]
        self._status = DiagnosticStatus(name=WARNING_STATUS_NAME, hardware_id=hardware_id, values=self._values)
        self.msg = DiagnosticArray(header=Header(frame_id=''), status=[self._status])

    def fill(self, out: ObserverOutput, stale_inputs: Sequence[str] = ()) -> DiagnosticArray:
        """The message for one observer step (valid until the next call)."""
        level = warning_level(out, stale_inputs)
        w = WarningLevel(out.warning)
        st = self._status
        st.level = _LEVEL_BYTES[level]
        st.message = _warning_text(out, stale_inputs, w, level)
        for kv, v in zip(self._values, _warning_values(out, stale_inputs, w)):
            kv.value = format_value(v)
        self.msg.header.stamp = to_time_msg(out.t if _isfinite(out.t) else 0.0)
        return self.msg


def warning_message(out: ObserverOutput, stale_inputs: Sequence[str] = (),
                    hardware_id: str = '') -> DiagnosticArray:
    """``/jackknife/warning`` for one observer step (layout: module docstring), a new message."""
    return WarningMessage(hardware_id).fill(out, stale_inputs)


@dataclass(frozen=True, slots=True)
class WarningReport:
    """``/jackknife/warning`` read back: the warning level, lead time and observer state (SI)."""

    t: float
    warning: WarningLevel
    level: Level
    time_to_limit: float
    mode: str
    status: int
    values: Mapping[str, str]


def parse_warning(msg: DiagnosticArray) -> WarningReport:
    """``/jackknife/warning`` → :class:`WarningReport`. :raises MessageError: no warning status or
    a malformed one."""
    for st in msg.status:
        if st.name != WARNING_STATUS_NAME:
            continue
        kv = {k.key: k.value for k in st.values}
        try:
            return WarningReport(from_time_msg(msg.header.stamp), WarningLevel[kv['warning']],
                                 level_of(st), float(kv['time_to_limit_s']), kv['mode'],
                                 int(kv['status']), kv)
        except (KeyError, ValueError) as exc:
            raise MessageError(f'warning status malformed: {exc!r}') from None
    raise MessageError(f'no {WARNING_STATUS_NAME!r} status in the array')


# --------------------------------------------------------------------------------------------------
# Diagnostics

def diagnostic_status(name: str, level: Level | int, message: str,
                      values: Mapping[str, Any] = {}, hardware_id: str = '') -> DiagnosticStatus:
    """A ``DiagnosticStatus``; values are formatted with
    :func:`~jackknife_ros.observer.sensor_assembly.format_value` (SI numbers as text)."""
    return DiagnosticStatus(level=_LEVEL_BYTES[Level(int(level))], name=name, message=message,
                            hardware_id=hardware_id,
                            values=[KeyValue(key=str(k), value=format_value(v)) for k, v in values.items()])


def diagnostic_array(t: float, statuses: Sequence[DiagnosticStatus]) -> DiagnosticArray:
    return DiagnosticArray(header=_header(t, ''), status=list(statuses))


def level_of(status: DiagnosticStatus) -> Level:
    """The level of a ``DiagnosticStatus`` as :class:`Level` (the field is a one-byte ``bytes``)."""
    raw = status.level
    return Level(raw[0] if isinstance(raw, (bytes, bytearray)) else int(raw))

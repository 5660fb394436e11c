"""Message layouts of jackknife_ros.ros_messages: round trips, every array filled, bad messages.

No ROS graph needed: these build and parse messages only (rclpy's field checks are on through
ROS_PYTHON_CHECK_FIELDS=1 in conftest, so a wrong type in a field fails here).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from jackknife_ros import ros_messages as rm
from jackknife_ros import sensor_messages as sm
from jackknife_ros.common.imu import UNMEASURED_VARIANCE, imu_covariances
from jackknife_ros.observer.config import ObserverConfig
from jackknife_ros.observer.ekf import HitchObserver
from jackknife_ros.observer.output import ObserverOutput, ObserverStatus
from jackknife_ros.observer.sensor_assembly import (
    ImuSample,
    InputMonitor,
    Level,
    MessageError,
    SteeringSample,
    WheelSpeedSample,
    assemble_frame,
    split_frame,
)
from jackknife_ros.observer.sensor_frame import HUB_NAMES, SensorFrame
from jackknife_ros.observer.warning import WarningLevel

NAN = math.nan


def _frame(t: float = 12.345678901) -> SensorFrame:
    ws = np.full(10, np.nan)
    ws[[0, 1, 2, 3, 6, 7]] = [20.1, 20.3, 19.9, 20.0, 19.5, 19.6]
    return SensorFrame(t=t, yaw_rate=0.123, lateral_accel=-2.5, longitudinal_accel=-3.25,
                       imu_stamp=t - 0.002, handwheel_angle=-1.75, steering_stamp=t - 0.004,
                       wheel_speed=ws, wheel_speed_stamp=t - 0.006)


def _same(a: float, b: float, tol: float = 0.0) -> bool:
    return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= tol


def _output(**kw) -> ObserverOutput:
    base = dict(t=5.25, hitch_angle=-0.05, hitch_rate=0.02, hitch_angle_std=0.004,
                hitch_rate_std=0.003, lateral_velocity=0.1, yaw_rate_est=0.11, hitch_accel=-0.4,
                speed=17.0, steer=0.02, tire_forces=(NAN,) * 5, nis=1.5, nis_dof=2,
                status=int(ObserverStatus.NONE), mode='dynamic', warning=WarningLevel.OK,
                time_to_limit=math.inf)
    base.update(kw)
    return ObserverOutput(**base)


# --------------------------------------------------------------------------------------------------
def test_time_round_trip_to_the_nanosecond():
    for t in (0.0, 1e-9, 12.345678901, 1.7e9 + 0.5, -0.25):
        m = rm.to_time_msg(t)
        assert 0 <= m.nanosec < 1_000_000_000
        assert abs(sm.from_time_msg(m) - t) <= 1e-9 * max(1.0, abs(t)) * 2
    assert rm.to_time_msg(-0.25).sec == -1 and rm.to_time_msg(-0.25).nanosec == 750_000_000
    with pytest.raises(ValueError):
        rm.to_time_msg(NAN)


def test_sensor_frame_round_trip_through_messages_keeps_values_and_stamps():
    f = _frame()
    imu, steer, wheels = rm.frame_messages(f)
    back = rm.messages_to_frame(f.t, imu, steer, wheels)
    for name in ('yaw_rate', 'lateral_accel', 'longitudinal_accel', 'handwheel_angle'):
        assert getattr(back, name) == getattr(f, name)
    for name in ('imu_stamp', 'steering_stamp', 'wheel_speed_stamp'):
        assert abs(getattr(back, name) - getattr(f, name)) < 1e-9
    np.testing.assert_array_equal(np.isnan(back.wheel_speed), np.isnan(f.wheel_speed))
    np.testing.assert_allclose(back.wheel_speed[~np.isnan(f.wheel_speed)],
                               f.wheel_speed[~np.isnan(f.wheel_speed)], rtol=0, atol=0)


def test_imu_layout_axes_and_unknown_orientation():
    m = rm.imu_message(ImuSample(1.0, yaw_rate=0.2, lateral_accel=3.0, longitudinal_accel=-1.0))
    assert m.angular_velocity.z == 0.2
    assert m.linear_acceleration.y == 3.0 and m.linear_acceleration.x == -1.0
    assert m.orientation_covariance[0] == -1.0
    assert (m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w) == (0, 0, 0, 1)
    assert m.header.frame_id == rm.TRACTOR_FRAME
    # REP 145: what is not measured is 0 with a variance nobody trusts (never nan); the measured
    # axes' variances are unknown (0) unless the sensor model is given.
    assert (m.angular_velocity.x, m.angular_velocity.y, m.linear_acceleration.z) == (0.0, 0.0, 0.0)
    av, la = list(m.angular_velocity_covariance), list(m.linear_acceleration_covariance)
    assert av[0] == av[4] == la[8] == UNMEASURED_VARIANCE and av[8] == la[0] == la[4] == 0.0
    assert all(math.isfinite(x) for x in av + la)
    noisy = rm.imu_message(ImuSample(1.0, 0.2, 3.0, -1.0), covariances=imu_covariances(1e-5, 4e-3, 2.5e-3))
    assert noisy.angular_velocity_covariance[8] == 1e-5
    assert (noisy.linear_acceleration_covariance[0], noisy.linear_acceleration_covariance[4]) == (4e-3, 2.5e-3)


def test_every_joint_state_array_is_filled():
    f = _frame()
    _, steer, wheels = rm.frame_messages(f)
    hitch = rm.hitch_message(_output())
    for m, n in ((steer, 1), (wheels, 10), (hitch, 2)):
        assert len(m.name) == len(m.position) == len(m.velocity) == len(m.effort) == n
    assert list(wheels.name) == list(HUB_NAMES)
    assert list(steer.name) == [rm.HANDWHEEL_JOINT]
    # nothing measured is invented: unmeasured wheel angles and efforts are nan, not 0
    assert all(math.isnan(x) for x in wheels.position) and all(math.isnan(x) for x in wheels.effort)
    # missing hubs stay nan on the wire
    assert math.isnan(wheels.velocity[4]) and wheels.velocity[0] == pytest.approx(20.1)


def test_wheel_speeds_are_read_by_name_and_a_subset_is_allowed():
    m = rm.wheel_speeds_message(WheelSpeedSample(2.0, tuple(float(i) for i in range(10))))
    m.name = ['R5', 'L1']
    m.velocity = [9.5, 0.5]
    m.position = [NAN, NAN]
    m.effort = [NAN, NAN]
    s = sm.parse_wheel_speeds(m)
    assert s.wheel_speed[0] == 0.5 and s.wheel_speed[9] == 9.5
    assert all(math.isnan(x) for x in s.wheel_speed[1:9])


@pytest.mark.parametrize('names, velocity, why', [
    (['L1', 'X9'], [1.0, 2.0], 'unknown hub'),
    (['L1', 'L1'], [1.0, 2.0], 'duplicate'),
    (['L1', 'R1'], [1.0], 'names but'),
])
def test_malformed_wheel_speed_messages_raise_message_error(names, velocity, why):
    m = rm.JointState(name=names, velocity=velocity)
    with pytest.raises(MessageError, match=why):
        sm.parse_wheel_speeds(m)


def test_malformed_steering_messages_raise_message_error():
    with pytest.raises(MessageError, match='handwheel'):
        sm.parse_steering(rm.JointState(name=['wheel'], position=[0.1]))
    with pytest.raises(MessageError, match='positions'):
        sm.parse_steering(rm.JointState(name=['handwheel'], position=[]))


def test_hitch_round_trip_and_layout():
    out = _output()
    m = rm.hitch_message(out)
    assert list(m.name) == list(rm.HITCH_JOINTS)
    # documented layout: effort[i] is the standard deviation of position[i]
    assert list(m.position) == [out.hitch_angle, out.hitch_rate]
    assert list(m.velocity) == [out.hitch_rate, out.hitch_accel]
    assert list(m.effort) == [out.hitch_angle_std, out.hitch_rate_std]
    h = rm.parse_hitch(m)
    assert (h.hitch_angle, h.hitch_rate, h.hitch_angle_std, h.hitch_rate_std, h.hitch_accel) == \
        (out.hitch_angle, out.hitch_rate, out.hitch_angle_std, out.hitch_rate_std, out.hitch_accel)
    assert h.t == pytest.approx(out.t, abs=1e-9)


def test_hitch_message_of_an_uninitialised_observer_is_all_nan_but_filled(half_gvw):
    out = HitchObserver(half_gvw, ObserverConfig()).step(SensorFrame(t=0.0))
    m = rm.hitch_message(out)
    assert len(m.position) == len(m.velocity) == len(m.effort) == 2
    assert all(math.isnan(x) for x in list(m.position) + list(m.effort))


@pytest.mark.parametrize('warning, mode, stale, level', [
    (WarningLevel.OK, 'dynamic', (), Level.OK),
    (WarningLevel.CAUTION, 'dynamic', (), Level.WARN),
    (WarningLevel.WARNING, 'dynamic', (), Level.ERROR),
    (WarningLevel.OK, 'uninitialised', (), Level.STALE),
    (WarningLevel.OK, 'dynamic', ('imu',), Level.STALE),
    (WarningLevel.WARNING, 'dynamic', ('imu',), Level.ERROR),   # a warning is never hidden
])
def test_warning_levels_and_round_trip(warning, mode, stale, level):
    out = _output(warning=warning, mode=mode, time_to_limit=0.8 if warning else math.inf,
                  status=int(ObserverStatus.YAW_RATE_STALE))
    msg = rm.warning_message(out, stale, hardware_id='half_gvw')
    st = msg.status[0]
    assert isinstance(st.level, bytes) and rm.level_of(st) == level
    rep = rm.parse_warning(msg)
    assert rep.warning == warning and rep.level == level and rep.mode == mode
    assert rep.status == int(ObserverStatus.YAW_RATE_STALE)
    assert rep.values['status_names'] == 'YAW_RATE_STALE'
    assert rep.values['stale_inputs'] == ','.join(stale)
    assert rep.time_to_limit == (0.8 if warning else math.inf)
    assert float(rep.values['hitch_angle_rad']) == pytest.approx(out.hitch_angle, rel=1e-5)
    assert rep.t == pytest.approx(out.t, abs=1e-9)


def test_a_refilled_warning_message_carries_nothing_over():
    # The node refills one message every step: after a CAUTION with a diagnostic, stale inputs and
    # a sensor fault, the next step's message is exactly the one built fresh for that step.
    from jackknife_ros.observer import fault_kernels as fk
    from jackknife_ros.observer.faults import FaultRecord
    busy = _output(warning=WarningLevel.CAUTION, time_to_limit=0.6, diagnostic='re-initialised',
                   cause='trailer_swing', sensor_faults=(FaultRecord('yaw_rate', fk.SPIKE, 1808, 10, 1.5),))
    calm = _output(warning=WarningLevel.OK, t=2.0)
    reused = rm.WarningMessage('half_gvw')
    for out, stale in ((busy, ('imu',)), (calm, ()), (busy, ()), (calm, ('wheel_speeds',))):
        assert reused.fill(out, stale) == rm.warning_message(out, stale, hardware_id='half_gvw')
    assert rm.parse_warning(reused.msg).values['sensor_faults'] == ''


def test_parse_warning_rejects_foreign_or_broken_arrays():
    with pytest.raises(MessageError):
        rm.parse_warning(rm.diagnostic_array(0.0, [rm.diagnostic_status('other', Level.OK, 'x')]))
    broken = rm.diagnostic_array(0.0, [rm.diagnostic_status(rm.WARNING_STATUS_NAME, Level.OK, 'x',
                                                            {'warning': 'MAYBE'})])
    with pytest.raises(MessageError):
        rm.parse_warning(broken)


def test_qos_profiles_match_the_issue():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    assert rm.SENSOR_QOS.reliability == ReliabilityPolicy.BEST_EFFORT
    assert rm.WARNING_QOS.reliability == ReliabilityPolicy.RELIABLE
    assert rm.WARNING_QOS.durability == DurabilityPolicy.TRANSIENT_LOCAL


# --------------------------------------------------------------------------------------------------
# the message-free part

def test_split_and_assemble_are_inverse_and_nan_stamps_become_frame_time():
    f = _frame()
    g = assemble_frame(f.t, *split_frame(f))
    assert g.imu_stamp == f.imu_stamp and g.wheel_speed_stamp == f.wheel_speed_stamp
    h = SensorFrame(t=3.0, yaw_rate=0.1)
    imu, steer, wheels = split_frame(h)
    assert imu.stamp == steer.stamp == wheels.stamp == 3.0


def test_assemble_without_data_gives_nan_values_and_stamps():
    f = assemble_frame(1.0, None, None, None)
    assert math.isnan(f.yaw_rate) and math.isnan(f.imu_stamp) and math.isnan(f.steering_stamp)
    assert f.wheel_speed.shape == (10,) and np.isnan(f.wheel_speed).all()


def test_wheel_speed_sample_needs_ten_hubs():
    with pytest.raises(MessageError):
        WheelSpeedSample(0.0, (1.0, 2.0))


def test_input_monitor_levels():
    mon = InputMonitor(stale_timeout=0.1)
    # The brake status is optional: missing, it is not stale (the observer runs without it).
    assert {r.name: r.level for r in mon.reports(0.0)} == {
        **dict.fromkeys(('imu', 'steering', 'wheel_speeds'), Level.STALE), 'brake_status': Level.OK}
    assert mon.stale_inputs(0.0) == ('imu', 'steering', 'wheel_speeds')
    ws = [NAN] * 10
    ws[0] = ws[1] = 10.0
    mon.accept(ImuSample(1.0, 0.1, 0.2, 0.3))
    mon.accept(SteeringSample(1.0, 0.5))
    mon.accept(WheelSpeedSample(1.0, tuple(ws)))
    assert set(mon.levels(1.05).values()) == {Level.OK}
    assert mon.stale_inputs(1.05) == ()
    # stale after the timeout
    assert mon.levels(1.2)['imu'] == Level.STALE and 'imu' in mon.stale_inputs(1.2)
    # non-finite IMU value: WARN with its name
    mon.accept(ImuSample(1.3, NAN, 0.2, 0.3))
    rep = {r.name: r for r in mon.reports(1.3)}
    assert rep['imu'].level == Level.WARN and 'yaw_rate' in rep['imu'].message
    # a hub that was valid and is lost: WARN; no valid hub: ERROR
    ws[1] = NAN
    mon.accept(WheelSpeedSample(1.3, tuple(ws)))
    rep = {r.name: r for r in mon.reports(1.3)}
    assert rep['wheel_speeds'].level == Level.WARN and 'R1' in rep['wheel_speeds'].message
    mon.accept(WheelSpeedSample(1.31, (NAN,) * 10))
    assert mon.levels(1.31)['wheel_speeds'] == Level.ERROR
    # a malformed message is WARN once (in the next report), counted for good
    mon.reject('steering', 'no handwheel joint')
    mon.accept(SteeringSample(1.31, 0.5))
    first = {r.name: r for r in mon.reports(1.31)}['steering']
    again = {r.name: r for r in mon.reports(1.31)}['steering']
    assert first.level == Level.WARN and 'malformed' in first.message
    assert again.level == Level.OK and again.values['rejected'] == '1'
    # a sample from the future (clock mismatch)
    mon.accept(SteeringSample(2.0, 0.5))
    assert mon.levels(1.31)['steering'] == Level.WARN


def test_input_monitor_rejects_bad_timeouts():
    for bad in (0.0, -1.0, NAN):
        with pytest.raises(ValueError):
            InputMonitor(bad)


def test_brake_status_round_trip_and_frame():
    from jackknife_ros.observer.sensor_assembly import BrakeStatusSample, frame_brake_status
    from jackknife_ros.observer.sensor_frame import ABS_ACTIVE, ABS_FAILED
    s = BrakeStatusSample(2.5, 0.42, ABS_FAILED, ABS_ACTIVE)
    msg = rm.brake_status_message(s)
    assert list(msg.name) == ['brake_pedal', 'tractor_abs', 'trailer_abs']
    assert len(msg.velocity) == len(msg.effort) == 3
    assert sm.parse_brake_status(msg) == s
    f = rm.messages_to_frame(2.6, None, None, None, msg)
    assert (f.brake_demand, f.tractor_abs, f.trailer_abs, f.brake_stamp) == (0.42, ABS_FAILED, ABS_ACTIVE, 2.5)
    assert frame_brake_status(f) == s
    assert frame_brake_status(rm.messages_to_frame(2.6, None, None, None)) is None
    bad = rm.JointState(name=['brake_pedal', 'horn'], position=[0.1, 1.0], velocity=[0.0, 0.0], effort=[0.0, 0.0])
    with pytest.raises(rm.MessageError, match='horn'):
        sm.parse_brake_status(bad)

"""What the on-vehicle observer receives: one sample of every sensor it uses, in SI.

The plant's sensor model produces these, the ROS observer node builds them from the sensor topics,
the J1939 bridge from VDC2/HRW/EBC2/CCVS1, and bag replay from recorded messages — so the observer
core sees the same thing whichever way the data came.

A missing or invalid signal is ``nan`` (never a made-up number). Each group carries the time it was
measured, so that the observer can tell stale data from fresh.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: ABS states of :attr:`SensorFrame.tractor_abs` / ``trailer_abs``.
ABS_FAILED, ABS_READY, ABS_ACTIVE = 0.0, 1.0, 2.0

#: Hub order used by every wheel-speed array (spec §0).
HUB_NAMES = ('L1', 'R1', 'L2', 'R2', 'L3', 'R3', 'L4', 'R4', 'L5', 'R5')


def _nan10() -> np.ndarray:
    return np.full(10, np.nan)


@dataclass
class SensorFrame:
    """One observer input sample.

    Attributes
    ----------
    t : time of this sample, s (simulation or bus time; monotonic).
    yaw_rate : tractor yaw rate, rad/s (ISO, counter-clockwise positive).
    lateral_accel, longitudinal_accel : tractor accelerometer, m/s² (ISO: left, forward positive).
    imu_stamp : time the IMU values were measured, s.
    handwheel_angle : steering-wheel angle, rad (left positive); road-wheel steer = this / ratio.
    steering_stamp : time of the steering measurement, s.
    wheel_speed : hub linear speeds ω·r_w, m/s, shape (10,), hub order :data:`HUB_NAMES`;
        ``nan`` where a hub has no sensor or its signal is lost / not available.
    wheel_speed_stamp : time of the wheel-speed measurement, s.
    brake_demand : the driver's brake demand, pedal (treadle) position as a fraction 0–1 (EBC1
        brake pedal position, SPN 521).
    tractor_abs, trailer_abs : each ABS ECU's state, :data:`ABS_FAILED` (not fully operational:
        off or a failed channel; EBC1 SPN 1243 / DM1), :data:`ABS_READY` or :data:`ABS_ACTIVE`
        (controlling a wheel now; SPN 563 / SPN 1836); ``nan`` unknown.
    brake_stamp : time of the brake-status sample, s.
    """

    t: float
    yaw_rate: float = float('nan')
    lateral_accel: float = float('nan')
    longitudinal_accel: float = float('nan')
    imu_stamp: float = float('nan')
    handwheel_angle: float = float('nan')
    steering_stamp: float = float('nan')
    wheel_speed: np.ndarray = field(default_factory=_nan10)
    wheel_speed_stamp: float = float('nan')
    brake_demand: float = float('nan')
    tractor_abs: float = float('nan')
    trailer_abs: float = float('nan')
    brake_stamp: float = float('nan')

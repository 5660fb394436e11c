"""The covariances of ``/vehicle/imu`` (no ROS import: the bag writer builds the same message).

The rig's IMU measures three of the six ``sensor_msgs/Imu`` axes: yaw rate (``angular_velocity.z``)
and the longitudinal and lateral accelerations (``linear_acceleration.x``/``.y``). Following
REP 145, an axis that is not measured is 0 with a variance so large that no consumer trusts it
(``-1`` in element 0 is reserved for a whole quantity without an estimate, the orientation here);
a measured axis carries its noise variance from the sensor model, or 0 where it is not known.
"""
from __future__ import annotations

#: Variance of an axis the sensor does not measure ((rad/s)² or (m/s²)²).
UNMEASURED_VARIANCE = 1.0e6


def imu_covariances(yaw_rate_var: float = 0.0, longitudinal_accel_var: float = 0.0,
                    lateral_accel_var: float = 0.0) -> tuple[list[float], list[float]]:
    """Row-major 3×3 ``angular_velocity_covariance`` and ``linear_acceleration_covariance``
    (diagonal: the axes' errors are independent)."""
    u = UNMEASURED_VARIANCE
    return ([u, 0.0, 0.0, 0.0, u, 0.0, 0.0, 0.0, float(yaw_rate_var)],
            [float(longitudinal_accel_var), 0.0, 0.0, 0.0, float(lateral_accel_var), 0.0, 0.0, 0.0, u])

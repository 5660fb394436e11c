"""Names of the jackknife graph's topics, joints and frame: their one definition, without ROS.

:mod:`jackknife_ros.ros_messages` builds and parses the messages carrying these names (the layouts
are documented there); the offline bag tools (:mod:`jackknife_ros.bag.sensor_bag`), which must run
without rclpy, and the nodes use the same constants.
"""
from __future__ import annotations

IMU_TOPIC = '/vehicle/imu'
STEERING_TOPIC = '/vehicle/steering'
WHEEL_SPEEDS_TOPIC = '/vehicle/wheel_speeds'
BRAKE_STATUS_TOPIC = '/vehicle/brake_status'
HITCH_TOPIC = '/jackknife/hitch'
WARNING_TOPIC = '/jackknife/warning'
DIAGNOSTICS_TOPIC = '/diagnostics'
#: The simulator's true hitch angle and rate (JointState joint ``hitch``), for scoring.
TRUTH_HITCH_TOPIC = '/truth/hitch'
#: The simulator's true tractor pose and twist (nav_msgs/Odometry).
TRUTH_ODOM_TOPIC = '/truth/odom'

#: Tractor body frame (REP 105 ``base_link``; ISO axes x forward, y left, z up).
TRACTOR_FRAME = 'base_link'
HANDWHEEL_JOINT = 'handwheel'
#: Joints of ``/vehicle/brake_status``: pedal fraction, tractor and trailer ABS state.
BRAKE_STATUS_JOINTS = ('brake_pedal', 'tractor_abs', 'trailer_abs')
HITCH_JOINTS = ('hitch', 'hitch_rate')

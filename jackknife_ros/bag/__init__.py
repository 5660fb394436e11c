"""rosbag2-compatible MCAP bag I/O in plain Python (no ROS import).

Write (a recorder node passes the CDR bytes of a ``raw=True`` subscription)::

    from jackknife_ros.bag import BagWriter, OfferedQos
    with BagWriter('run1.mcap') as bag:
        bag.add_topic('/imu', 'sensor_msgs/msg/Imu', OfferedQos())
        bag.write('/imu', cdr_bytes, log_time_ns)

Read (a player node, the offline evaluator)::

    from jackknife_ros.bag import BagReader
    with BagReader('run1.mcap') as bag:
        print(bag.topics, bag.message_count, bag.verify())   # verify: check every byte
        for msg in bag.messages(['/imu'], start_ns=t0):   # (topic, msg_type, data, log_time_ns)
            imu = bag.decode(msg)                        # attribute access, no rclpy

All times are integer nanoseconds. Every deliberate error is a :class:`BagError`.
"""
from jackknife_ros.bag.decode import decode
from jackknife_ros.bag.definitions import full_text as message_definition
from jackknife_ros.bag.definitions import type_hash
from jackknife_ros.bag.errors import (BagError, BagUnreadableError, BagWriteError, DecodeError,
                                      DefinitionNotFoundError)
from jackknife_ros.bag.qos import INFINITE_NS, OfferedQos
from jackknife_ros.bag.reader import BagMessage, BagReader, TopicInfo
from jackknife_ros.bag.salvage import RecoveryReport
from jackknife_ros.bag.writer import BagWriter

__all__ = [
    'BagError', 'BagMessage', 'BagReader', 'BagUnreadableError', 'BagWriteError', 'BagWriter',
    'DecodeError', 'DefinitionNotFoundError', 'INFINITE_NS', 'OfferedQos', 'RecoveryReport',
    'TopicInfo', 'decode', 'message_definition', 'type_hash',
]

"""``mcap_recorder``: record topics to a rosbag2-compatible MCAP bag (like ``ros2 bag record -s mcap``).

Parameters: :class:`McapRecorderParameters` (the README's parameter table). The bag directory
``output`` (``<output>/<name>_0.mcap`` plus rosbag2's ``metadata.yaml``; empty:
``rosbag2_<YYYY_MM_DD-HH_MM_SS>`` in the working directory) must not exist or be empty (as in
rosbag2), so a run never overwrites another; ``all_topics`` records every topic that has a
publisher (except this node's own), ignoring ``topics``; ``discovery_period`` may be changed at run
time.

Each topic is subscribed ``raw=True`` once it has a publisher, with its type from the graph and a
QoS that matches every publisher (:func:`jackknife_ros.bag.playback.recording_qos`); the publishers'
offered QoS and type hash go into the bag. A message is logged at the node's clock (simulation time
under ``use_sim_time``) when its callback runs; its publish time is the DDS source timestamp.

Shutdown: on SIGINT/SIGTERM rclpy shuts the context down, the spin returns, and ``main`` (the
nodes' shared :func:`~jackknife_ros.nodes.plumbing.run`) destroys the node, which closes the bag
(last chunk, summary, footer, ``metadata.yaml``): every message received is in a valid file.
``destroy_node`` closes it in in-process use as well.
"""
from __future__ import annotations

import importlib
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden

from jackknife_ros import topics
from jackknife_ros.bag import INFINITE_NS, BagError, BagWriter, OfferedQos
from jackknife_ros.bag.playback import recording_qos
from jackknife_ros.common.config import Config, setting
from jackknife_ros.nodes.plumbing import NodeConfigError, declare_parameters, run

#: The topics of the jackknife graph: every observer input (replay needs them all), its outputs,
#: the simulator's truth and the brake and visualisation topics.
DEFAULT_TOPICS = (topics.IMU_TOPIC, topics.STEERING_TOPIC, topics.WHEEL_SPEEDS_TOPIC,
                  topics.BRAKE_STATUS_TOPIC, topics.HITCH_TOPIC, topics.WARNING_TOPIC,
                  topics.TRUTH_HITCH_TOPIC, topics.TRUTH_ODOM_TOPIC, '/brakes/state', '/clock',
                  '/visualization/rig', topics.DIAGNOSTICS_TOPIC)

_RELIABILITY = {'reliable': ReliabilityPolicy.RELIABLE, 'best_effort': ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {'volatile': DurabilityPolicy.VOLATILE,
               'transient_local': DurabilityPolicy.TRANSIENT_LOCAL}
_LIVELINESS = {'automatic': LivelinessPolicy.AUTOMATIC,
               'manual_by_topic': LivelinessPolicy.MANUAL_BY_TOPIC}


def to_rclpy_qos(choice: OfferedQos) -> QoSProfile:
    """A keep-last :class:`~jackknife_ros.bag.OfferedQos` (of :mod:`jackknife_ros.bag.playback`) as an
    rclpy profile."""
    def dur(ns: int) -> Duration:
        # 0 = "not set" for rmw; infinite as an explicit value is what rmw prints as unset anyway.
        return Duration(nanoseconds=0 if ns >= INFINITE_NS else ns)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=choice.depth,
                      reliability=_RELIABILITY[choice.reliability],
                      durability=_DURABILITY[choice.durability],
                      deadline=dur(choice.deadline_ns), lifespan=dur(choice.lifespan_ns),
                      liveliness=_LIVELINESS[choice.liveliness],
                      liveliness_lease_duration=dur(choice.liveliness_lease_duration_ns))


def message_class(msg_type: str) -> Any:
    """``'sensor_msgs/msg/Imu'`` → the generated Python class (ImportError/AttributeError if absent)."""
    pkg, ns, name = msg_type.split('/')
    return getattr(importlib.import_module(f'{pkg}.{ns}'), name)


@dataclass(frozen=True)
class McapRecorderParameters(Config):
    """Parameters of the ``mcap_recorder`` node."""

    output: str = setting('', '', 'bag directory to create; empty = rosbag2_<YYYY_MM_DD-HH_MM_SS>')
    topics: tuple[str, ...] = setting(DEFAULT_TOPICS, '', 'topics to record', any_length=True)
    all_topics: bool = setting(False, '', 'record every topic that has a publisher, ignoring topics')
    discovery_period: float = setting(0.1, 's', 'graph polls for topics that appeared', gt=0, le=60,
                                      read_only=False)
    qos_depth: int = setting(1000, '', 'subscription queue depth (deep, so a slow write drops nothing)', ge=1,
                             le=1_000_000)
    chunk_size: int = setting(256 * 1024, 'bytes', 'MCAP chunk size', ge=1024, le=2 ** 30)
    compression: str = setting('zstd', '', 'chunk compression', choices=('zstd', 'lz4', 'none'))
    flush_interval: float = setting(1.0, 's', 'the open chunk is written at least this often', gt=0, le=3600)


class McapRecorder(Node):
    """Records the configured topics into one MCAP bag (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('mcap_recorder', **kwargs)
        p = declare_parameters(self, McapRecorderParameters, self._apply_parameters)
        self.wanted = p.topics
        self.all_topics = p.all_topics
        self.qos_depth = p.qos_depth
        bag_dir = Path(p.output or time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S'))
        if bag_dir.exists() and (not bag_dir.is_dir() or any(bag_dir.iterdir())):
            raise NodeConfigError(f"mcap_recorder: parameter 'output': {bag_dir} already exists (and is not "
                                  'an empty directory)')
        try:
            bag_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise NodeConfigError(f"mcap_recorder: parameter 'output': cannot create {bag_dir}: "
                                  f'{exc.strerror or exc}') from None
        self.bag_dir = bag_dir
        try:
            self.writer = BagWriter(bag_dir / f'{bag_dir.name}_0.mcap', chunk_size=p.chunk_size,
                                    compression=None if p.compression == 'none' else p.compression,
                                    flush_interval_s=p.flush_interval, metadata_yaml=True)
        except BagError as exc:
            raise NodeConfigError(f"mcap_recorder: parameter 'output': {exc}") from None
        self.path = self.writer.path
        #: topic → messages written
        self.counts: dict[str, int] = {}
        self.write_errors = 0
        self._subs: dict[str, Any] = {}
        self._failed: set[str] = set()
        self._poll = self.create_timer(p.discovery_period, self._discover)
        self._flush_timer = self.create_timer(p.flush_interval, self._flush)
        self.get_logger().info(
            f'recording to {self.path}: '
            f'{"all topics" if self.all_topics else ", ".join(self.wanted)}')
        self._discover()

    def _apply_parameters(self, p: McapRecorderParameters) -> None:
        """A run-time change of ``discovery_period``."""
        self._poll.timer_period_ns = int(round(1e9 * p.discovery_period))

    # ----------------------------------------------------------------------------- discovery --
    def _discover(self) -> None:
        if self.writer.closed:
            return
        own = {'/rosout', '/parameter_events'}
        for name, types in self.get_topic_names_and_types():
            if name in self._subs or name in self._failed:
                continue
            # all_topics skips hidden topics, as ``ros2 bag record -a`` does (e.g. the simulator
            # nodes' CAN wake-ups).
            listed = self.all_topics and name not in own and not topic_or_service_is_hidden(name)
            if not (name in self.wanted or listed):
                continue
            pubs = [p for p in self.get_publishers_info_by_topic(name)
                    if p.node_name != self.get_name() or p.node_namespace != self.get_namespace()]
            if not pubs:
                continue    # no publisher yet: its offered QoS is not known, look again later
            self._subscribe(name, types, pubs)

    def _subscribe(self, name: str, types: list[str], pubs: list[Any]) -> None:
        msg_type = pubs[0].topic_type
        if len(set(types)) > 1:
            self.get_logger().warning(f'{name} is published with several types {types}; '
                                      f'recording {msg_type}')
        pubs = [p for p in pubs if p.topic_type == msg_type]
        try:
            cls = message_class(msg_type)
            offers = [OfferedQos.from_profile(p.qos_profile) for p in pubs]
            self.writer.add_topic(name, msg_type, offers, type_hash=str(pubs[0].topic_type_hash))
        except (ImportError, AttributeError, ValueError, BagError) as exc:
            self._failed.add(name)
            self.get_logger().error(f'cannot record {name} ({msg_type}): {exc}')
            return
        qos = to_rclpy_qos(recording_qos(offers, self.qos_depth))
        self.counts[name] = 0

        def on_message(data: bytes, info: Any, _topic: str = name) -> None:
            self._write(_topic, data, info)
        self._subs[name] = self.create_subscription(cls, name, on_message, qos, raw=True)
        self.get_logger().info(f'recording {name} [{msg_type}] '
                               f'({qos.reliability.name.lower()}, {qos.durability.name.lower()}, '
                               f'{len(pubs)} publisher(s))')

    # ------------------------------------------------------------------------------- writing --
    def _write(self, topic: str, data: bytes, info: Any) -> None:
        log = self.get_clock().now().nanoseconds
        pub = None
        try:
            src = int(info['source_timestamp'])
            pub = src if src > 0 else None
        except (KeyError, TypeError, ValueError):
            pass
        try:
            self.writer.write(topic, data, log, pub)
        except BagError as exc:
            self.write_errors += 1
            if self.write_errors == 1 or self.write_errors % 1000 == 0:
                self.get_logger().error(f'{topic}: message not recorded ({exc}); '
                                        f'{self.write_errors} so far')
            return
        self.counts[topic] += 1

    def _flush(self) -> None:
        # The writer flushes by age only when a message arrives; a quiet graph must not leave the
        # last second of messages in memory, where a crash would lose it.
        if not self.writer.closed:
            try:
                self.writer.flush()
            except BagError as exc:
                self.get_logger().error(f'flush failed: {exc}')

    # ------------------------------------------------------------------------------ shutdown --
    def close(self) -> None:
        """Finish the bag (idempotent). Messages arriving afterwards are not recorded."""
        if self.writer.closed:
            return
        self.writer.close()
        text = f'bag closed: {self.writer.message_count} messages in {self.path}'
        if self.context.ok():
            self.get_logger().info(text)
        else:
            # After SIGINT the context is gone and the node logger's /rosout publisher with it.
            print(f'[INFO] [{self.get_name()}]: {text}', file=sys.stderr, flush=True)

    def destroy_node(self) -> None:
        try:
            self.close()
        finally:
            super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Console entry point (``ros2 run jackknife_ros mcap_recorder --ros-args ...``): spun on the
    single-threaded executor (its callbacks take the message info, which the events executor of
    these wheels fails on); the bag is closed on SIGINT/SIGTERM (:func:`~jackknife_ros.nodes.plumbing.run`)."""
    return run(McapRecorder, args)


if __name__ == '__main__':
    raise SystemExit(main())

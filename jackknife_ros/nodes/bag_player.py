"""``bag_player``: republish a recorded MCAP bag with its timing (like ``ros2 bag play``).

Parameters: :class:`BagPlayerParameters` (the README's parameter table). With ``publish_clock``
``/clock`` (``rosgraph_msgs/Clock``) carries the bag time, at ``clock_rate`` Hz and before every
message, so nodes with ``use_sim_time`` follow the bag; a ``/clock`` recorded in the bag is then not
replayed (two clocks would fight), without it it is replayed like any other topic. ``delay`` lets
subscribers discover the player (like ``ros2 bag play --delay``); ``qos_depth`` is the history depth
offered when the recording does not say (discovery carries no depth).

Each topic is published with the QoS its recorded publishers offered (from the bag's
``offered_qos_profiles``; :func:`jackknife_ros.bag.playback.playback_qos`), messages as the recorded
CDR bytes (``publish`` of ``bytes`` is a raw publish), in log-time order at
``(log_time − start) / rate`` after the start.

Damaged bags: a truncated or corrupt bag is read as far as it can be; what was lost is logged as
a warning and reported on ``/diagnostics`` (``bag_player`` status, level WARN, the recovery report
as key/values) at the start and again at the end of each pass (damage found while reading is added
then). A file that is not MCAP or has no readable record at all cannot be opened: ``main`` logs
the error and exits with status 1. A bag whose messages are all lost (only its topic records
survived) is reported (level ERROR), nothing is played, and ``main`` exits with status 1.
"""
from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile

from jackknife_ros.bag import BagError, BagReader
from jackknife_ros.bag.playback import PlaybackError, PlaybackTiming, parse_offered_qos, playback_qos
from jackknife_ros.common.config import Config, required, setting
from jackknife_ros.nodes.mcap_recorder import message_class, to_rclpy_qos
from jackknife_ros.nodes.plumbing import NodeConfigError, declare_parameters

CLOCK_TOPIC = '/clock'
DIAGNOSTICS_TOPIC = '/diagnostics'
_NS = 1_000_000_000


@dataclass(frozen=True)
class BagPlayerParameters(Config):
    """Parameters of the ``bag_player`` node."""

    bag: str = required('', '.mcap file or rosbag2 bag directory', kind='str')
    rate: float = setting(1.0, '', 'playback speed factor (2 = twice as fast)', gt=0, le=1000)
    loop: bool = setting(False, '', 'start again from start_offset at the end')
    start_offset: float = setting(0.0, 's', 'time into the bag to start from', ge=0, le=1e6)
    topics: tuple[str, ...] = setting((), '', 'topics to play; empty = every topic in the bag',
                                      kind='strings', any_length=True)
    publish_clock: bool = setting(True, '', 'publish /clock with the bag time')
    clock_rate: float = setting(100.0, 'Hz', '/clock rate between messages', gt=0, le=10000)
    delay: float = setting(0.0, 's', 'wait before playing', ge=0, le=3600)
    qos_depth: int = setting(10, '', 'history depth offered when the recording does not say', ge=1,
                             le=1_000_000)


class BagPlayer(Node):
    """Plays one bag (see the module docstring). Playback runs on its own thread from construction
    (after ``delay``); :attr:`finished` is set when it is done (never with ``loop``)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('bag_player', **kwargs)
        p = declare_parameters(self, BagPlayerParameters)
        self.loop = p.loop
        self.publish_clock = p.publish_clock
        self.delay = p.delay
        self.clock_period = 1.0 / p.clock_rate

        self.reader = BagReader(p.bag)    # BagUnreadableError: nothing to play
        try:
            #: the bag (or what could be recovered of it) holds no message: nothing to play
            self.empty = self.reader.start_time_ns is None
            self.timing = PlaybackTiming(self.reader.start_time_ns or 0, p.start_offset, p.rate)
            selected = list(p.topics) if p.topics else list(self.reader.topics)
            unknown = sorted(set(selected) - set(self.reader.topics))
            if unknown:
                raise PlaybackError(f'topics {unknown} are not in the bag; it has '
                                    f'{sorted(self.reader.topics)}')
            if self.publish_clock and CLOCK_TOPIC in selected:
                selected.remove(CLOCK_TOPIC)
                self.get_logger().info('the recorded /clock is not replayed: publish_clock is on')
            self._players: dict[str, Any] = {}
            self.qos: dict[str, QoSProfile] = {}
            for name in selected:
                self._make_publisher(name, p.qos_depth)
        except BaseException:
            self.reader.close()
            raise
        self.topics = tuple(self._players)
        self._clock_pub = None
        if self.publish_clock:
            from rosgraph_msgs.msg import Clock
            self._clock_cls = Clock
            self._clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, 10)
        from diagnostic_msgs.msg import DiagnosticArray
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self.published = 0
        self.passes = 0
        self.finished = threading.Event()
        self._stop = threading.Event()
        self._last_clock_ns = -1
        self._report_recovery(initial=True)
        self.get_logger().info(
            f'playing {self.reader.path}: {len(self.topics)} topics, rate {p.rate:g}, '
            f'from {p.start_offset:g} s{", looping" if self.loop else ""}'
            f'{", publishing /clock" if self._clock_pub is not None else ""}')
        self._thread = threading.Thread(target=self._run, name='bag_player', daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------------------- set-up --
    def _make_publisher(self, name: str, depth: int) -> None:
        info = self.reader.topics[name]
        try:
            offers = parse_offered_qos(info.offered_qos_profiles)
        except PlaybackError as exc:
            self.get_logger().warning(f'{name}: recorded QoS unreadable ({exc}); offering the '
                                      f'default')
            offers = []
        try:
            cls = message_class(info.msg_type)
        except (ImportError, AttributeError, ValueError) as exc:
            self.get_logger().error(f'{name}: type {info.msg_type} is not installed ({exc}); '
                                    f'not played')
            return
        qos = to_rclpy_qos(playback_qos(offers, depth))
        self.qos[name] = qos
        self._players[name] = self.create_publisher(cls, name, qos)

    # ---------------------------------------------------------------------------- reporting --
    def _report_recovery(self, initial: bool) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        rep = self.reader.recovery
        if self.empty:
            level = DiagnosticStatus.ERROR
            text = ('no message could be recovered from the bag' if not rep.complete
                    else 'the bag holds no messages')
            if initial:
                self.get_logger().error(f'{self.reader.path}: {text}: {rep}')
        elif rep.complete:
            level, text = DiagnosticStatus.OK, 'bag complete'
        else:
            level = DiagnosticStatus.WARN
            text = (f'bag damaged or truncated: playing what was recovered '
                    f'({rep.messages_recovered} messages)')
            log = self.get_logger().warning
            log(f'{self.reader.path}: {rep}' if initial else f'after pass {self.passes}: {rep}')
        values = {'path': str(self.reader.path), 'complete': str(rep.complete).lower(),
                  'summary_found': str(rep.summary_found).lower(),
                  'truncated': str(rep.truncated).lower(),
                  'messages_recovered': str(rep.messages_recovered),
                  'messages_lost': '?' if rep.messages_lost is None else str(rep.messages_lost),
                  'chunks_skipped': str(rep.chunks_skipped),
                  'bytes_skipped': str(rep.bytes_skipped),
                  'lost_time_ranges_s': str(rep.lost_ranges_s(self.reader.start_time_ns)),
                  'messages_published': str(self.published), 'passes': str(self.passes)}
        for i, p in enumerate(rep.problems):
            values[f'problem_{i}'] = p
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [DiagnosticStatus(level=level, name='bag_player', message=text,
                                       hardware_id=str(self.reader.path),
                                       values=[KeyValue(key=k, value=v) for k, v in values.items()])]
        self._diag_pub.publish(msg)

    # ------------------------------------------------------------------------------ playing --
    def _tick_clock(self, bag_ns: int) -> None:
        if self._clock_pub is None or bag_ns <= self._last_clock_ns:
            return
        self._last_clock_ns = bag_ns
        msg = self._clock_cls()
        msg.clock.sec, msg.clock.nanosec = divmod(bag_ns, _NS)
        self._clock_pub.publish(msg)

    def _wait_until(self, start: float, due: float) -> bool:
        """Sleep until ``due`` s after ``start`` (monotonic), ticking /clock; False if stopped."""
        while True:
            elapsed = time.monotonic() - start
            if elapsed >= due:
                return not self._stop.is_set()
            self._tick_clock(self.timing.bag_time_ns(elapsed))
            if self._stop.wait(min(due - elapsed, self.clock_period)):
                return False

    def _run(self) -> None:
        try:
            if self.delay > 0 and self._stop.wait(self.delay):
                return
            while not self._stop.is_set():
                self._play_once()
                self.passes += 1
                self._report_recovery(initial=False)
                if not self.loop or self.empty:
                    break
                self._last_clock_ns = -1     # looping: the clock jumps back, as ros2 bag play's
        except Exception as exc:  # noqa: BLE001 - report, never die silently on a thread
            if not self._stop.is_set() and self.context.ok():
                self.get_logger().error(f'playback failed: {type(exc).__name__}: {exc}')
        finally:
            self.finished.set()

    def _play_once(self) -> None:
        if not self.topics or self.empty:
            return
        start = time.monotonic()
        self._tick_clock(self.timing.first_ns)
        for m in self.reader.messages(self.topics, start_ns=self.timing.first_ns):
            if not self._wait_until(start, self.timing.due_s(m.log_time_ns)):
                return
            self._tick_clock(m.log_time_ns)
            self._players[m.topic].publish(m.data)
            self.published += 1

    # ----------------------------------------------------------------------------- shutdown --
    def stop(self) -> None:
        """Stop playing and wait for the playback thread (idempotent)."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join()

    def destroy_node(self) -> None:
        self.stop()
        self.reader.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    try:
        node = BagPlayer()
    except (BagError, NodeConfigError, OSError) as exc:   # nothing can be played
        print(f'error: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return 1
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not node.finished.is_set():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        empty = node.empty
        text = f'published {node.published} messages in {node.passes} pass(es)'
        if rclpy.ok():
            node.get_logger().info(text)
        else:
            print(f'[INFO] [{node.get_name()}]: {text}', file=sys.stderr, flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 1 if empty else 0


if __name__ == '__main__':
    raise SystemExit(main())

"""``j1939_bridge`` node: a J1939 CAN bus in, the observer's sensor topics out.

Reads VDC2 (steering-wheel angle, yaw rate, accelerations), HRW and EBC2 (wheel speeds), CCVS1
(vehicle speed, fallback only) and EBC1/DM1 (brake-system state, for diagnostics) and publishes
``/vehicle/imu``, ``/vehicle/steering`` and ``/vehicle/wheel_speeds`` exactly as the simulated
plant does (:mod:`jackknife_ros.ros_messages`), so ``ekf_observer`` runs unchanged on a real truck.
Decoding is :class:`jackknife_ros.can.decoder.J1939Decoder`; merging into samples is
:class:`jackknife_ros.can.sensors.J1939SensorAssembler`; this file only moves data.

Messages are stamped with the node clock at reception (simulation time under ``use_sim_time``):
J1939 frames carry no time of their own.

Groups are matched by PGN, never by priority, and read from configurable source addresses
(``*_sources`` below, most preferred first: a frame from a less preferred sender is used only while
no more preferred one is fresh). Traffic the bridge does not read — other ECUs, groups from a
sender not configured, 11-bit frames, other transport sessions — is counted in one bounded tally
(total plus the most frequent identifiers, with the group and sender named where the DBC knows
the PGN, to help configure the sources) and never changes the level.

Malformed frames of the groups it reads — wrong length, bad checksum or counter, "error" or
reserved signal values — are counted by reason and frame (a table bounded by the DBC) and raise
the level to WARN for one report; "not available" values are legal and only counted. None reaches
a topic as a number ("not available" becomes ``nan``), and none stops the node. Expected frames
that miss three cycles are reported as timed out.

Threading: frames are decoded and published in python-can's notifier thread as they arrive
(lowest latency, and it works under any executor — rclpy's EventsExecutor has no guard conditions
to hand work over with). A lock keeps the diagnostics timer, which runs in the executor, from
reading the decoder's counters mid-update.

Parameters: :class:`J1939BridgeParameters` (the README's parameter table); ``diagnostics_period``
may be changed at run time. The ``*_sources`` parameters list the J1939 source addresses each
group is read from, most preferred first (defaults: :data:`~jackknife_ros.can.sensors.DEFAULT_SOURCES`:
VDC2 from the sensor cluster 0x3E or the brake controller 0x0B, CCVS1 from the brakes, engine,
instrument cluster or cab controller, ...).
"""
from __future__ import annotations

import sys
import threading
from collections import Counter
from dataclasses import dataclass
from typing import Any, Sequence

import can
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import Imu, JointState

from jackknife_ros import ros_messages as rm
from jackknife_ros.can.database import J1939Database, load_database
from jackknife_ros.can.decoder import J1939Decoder
from jackknife_ros.can.health import INFORMATIONAL_REASONS
from jackknife_ros.can.ids import unpack_id
from jackknife_ros.can.sensors import DEFAULT_SOURCES, SENSOR_FRAMES, J1939SensorAssembler, bridge_sources
from jackknife_ros.can.transport import CanEndpoint
from jackknife_ros.common.config import setting
from jackknife_ros.nodes.plumbing import CanNode, CanParameters, NodeConfigError, declare_parameters, run
from jackknife_ros.observer.sensor_assembly import BrakeStatusSample, ImuSample, Level, SteeringSample, WheelSpeedSample

NODE_NAME = 'j1939_bridge'
#: Source-address parameter per frame the bridge reads.
SOURCE_PARAMETERS = {'vdc2_sources': 'VDC2', 'hrw_sources': 'HRW', 'trailer_hrw_sources': 'HRW_Trailer',
                     'ebc2_sources': 'EBC2', 'ccvs1_sources': 'CCVS1', 'ebc1_sources': 'EBC1',
                     'dm1_sources': 'DM1', 'trailer_dm1_sources': 'DM1_Trailer'}
#: How many of the most frequent unread identifiers the diagnostics name.
UNKNOWN_REPORTED = 5


def _sources(frame: str) -> Any:
    return setting(DEFAULT_SOURCES[frame], '', f'J1939 source addresses {frame} is read from, most preferred '
                   'first', ge=0, le=253, any_length=True)


@dataclass(frozen=True)
class J1939BridgeParameters(CanParameters):
    """Parameters of the ``j1939_bridge`` node."""

    dbc: str = setting('', '', 'DBC file; empty = config/j1939.dbc')
    can_log: str = setting('', '', 'candump .log / .blf / .asc / .csv file of the received traffic; '
                           'empty = none')
    use_ebc2: bool = setting(True, '', 'wheel speeds from EBC2 where HRW is missing or stale')
    ccvs1_fallback: bool = setting(True, '', 'with no fresh wheel speed, CCVS1 speed stands for L1/R1')
    diagnostics_period: float = setting(1.0, 's', '/diagnostics period (wall clock)', gt=0, le=3600,
                                        read_only=False)
    vdc2_sources: tuple[int, ...] = _sources('VDC2')
    hrw_sources: tuple[int, ...] = _sources('HRW')
    trailer_hrw_sources: tuple[int, ...] = _sources('HRW_Trailer')
    ebc2_sources: tuple[int, ...] = _sources('EBC2')
    ccvs1_sources: tuple[int, ...] = _sources('CCVS1')
    ebc1_sources: tuple[int, ...] = _sources('EBC1')
    dm1_sources: tuple[int, ...] = _sources('DM1')
    trailer_dm1_sources: tuple[int, ...] = _sources('DM1_Trailer')


class J1939BridgeNode(CanNode):
    """The bridge node. ``kwargs`` go to :class:`rclpy.node.Node`. :raises CanBusError: the bus
    cannot be opened; :raises NodeConfigError, ConfigError: bad parameters or DBC."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        p = declare_parameters(self, J1939BridgeParameters, self._apply_parameters)
        self.interface = p.can_interface

        sources = {frame: getattr(p, name) for name, frame in SOURCE_PARAMETERS.items()}
        self.database: J1939Database = J1939Database(p.dbc) if p.dbc else load_database()
        try:
            bound = bridge_sources(self.database, sources)
            self.decoder = J1939Decoder(self.database, bound)
        except ValueError as exc:
            raise NodeConfigError(f'{NODE_NAME}: source addresses: {exc}') from None
        self.assembler = J1939SensorAssembler(self.database, sources=bound, use_ebc2=p.use_ebc2,
                                              ccvs1_fallback=p.ccvs1_fallback)
        self.decoder.health.expect(SENSOR_FRAMES, now=self._now())
        self.counts: Counter[str] = Counter()       # published messages, dropped frames, errors
        self._reported_faults: Counter[str] = Counter()

        self.imu_pub = self.create_publisher(Imu, rm.IMU_TOPIC, rm.SENSOR_QOS)
        self.steer_pub = self.create_publisher(JointState, rm.STEERING_TOPIC, rm.SENSOR_QOS)
        self.wheel_pub = self.create_publisher(JointState, rm.WHEEL_SPEEDS_TOPIC, rm.SENSOR_QOS)
        self.brake_pub = self.create_publisher(JointState, rm.BRAKE_STATUS_TOPIC, rm.SENSOR_QOS)
        self.diag_pub = self.create_publisher(rm.DiagnosticArray, rm.DIAGNOSTICS_TOPIC, rm.DIAGNOSTICS_QOS)
        #: sample type → (publisher, message builder, count of published messages)
        self._outputs = {ImuSample: (self.imu_pub, rm.imu_message, 'imu_published'),
                         SteeringSample: (self.steer_pub, rm.steering_message, 'steering_published'),
                         WheelSpeedSample: (self.wheel_pub, rm.wheel_speeds_message, 'wheel_speeds_published'),
                         BrakeStatusSample: (self.brake_pub, rm.brake_status_message, 'brake_status_published')}

        self._lock = threading.Lock()
        self.endpoint = CanEndpoint(self.interface, p.can_channel or None, on_message=self._on_frame,
                                    log_path=p.can_log or None, **p.bus_kwargs())
        self.channel_info = str(getattr(self.endpoint.bus, 'channel_info', p.can_channel))
        self.diag_timer = self.create_timer(p.diagnostics_period, self._guarded_diagnostics,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'reading J1939 from {self.interface} {self.channel_info}')

    def _apply_parameters(self, p: J1939BridgeParameters) -> None:
        """A run-time change of ``diagnostics_period``."""
        self.diag_timer.timer_period_ns = int(round(1e9 * p.diagnostics_period))

    # -- CAN notifier thread -------------------------------------------------------------------
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_frame(self, msg: can.Message) -> None:
        with self._lock:
            try:
                self.handle_frame(msg)
            except Exception as exc:  # noqa: BLE001 - one bad frame must not stop the bridge
                self.counts['handler_error'] += 1
                self.get_logger().error(f'frame {msg.arbitration_id:#x} failed: '
                                        f'{type(exc).__name__}: {exc}', throttle_duration_sec=1.0)

    def handle_frame(self, msg: can.Message) -> None:
        """Decode one frame (at node-clock time now) and publish what it yields."""
        now = self._now()
        d = self.decoder.decode(msg, now)
        if d is None:
            return   # counted in decoder.health by reason
        for sample in self.assembler.update(d, now):
            pub, message, count = self._outputs[type(sample)]
            pub.publish(message(sample))
            self.counts[count] += 1

    # -- diagnostics ---------------------------------------------------------------------------
    def _guarded_diagnostics(self) -> None:
        try:
            self.publish_diagnostics()
        except Exception as exc:  # noqa: BLE001
            self.counts['handler_error'] += 1
            self.get_logger().error(f'diagnostics failed: {type(exc).__name__}: {exc}',
                                    throttle_duration_sec=5.0)

    def publish_diagnostics(self) -> None:
        now = self._now()
        with self._lock:
            statuses = [self._bus_status(now), self._wheel_status(now), self._brake_status(now)]
        self.diag_pub.publish(rm.diagnostic_array(now, statuses))

    def _bus_status(self, now: float) -> rm.DiagnosticStatus:
        h = self.decoder.health
        stale = h.stale(now)
        faults = Counter({r: n for r, n in h.problems.items() if r not in INFORMATIONAL_REASONS})
        new = faults - self._reported_faults
        self._reported_faults = faults
        ep = self.endpoint.stats
        values: dict[str, Any] = {
            'interface': self.interface, 'channel': self.channel_info,
            'frames_received': ep.received, 'frames_decoded': sum(h.decoded.values()),
            'frames_not_read': h.unknown.total, 'not_read_most_frequent': self._not_read_top(),
            'stale_frames': ' '.join(stale), 'queue_overflow': ep.queue_overflow,
            'receive_errors': sum(ep.receive_errors.values()),
            'handler_errors': self.counts['handler_error']}
        for name, n in sorted(h.decoded.items()):
            values[f'decoded.{name}'] = n
        for reason, n in sorted(h.problems.items()):
            values[f'problems.{reason}'] = n
        for frame, c in sorted(h.problems_by_frame.items()):
            values[f'problems_by_frame.{frame}'] = ', '.join(f'{r}={k}' for r, k in sorted(c.items()))
        for name, n in sorted(h.timeouts.items()):
            values[f'timeouts.{name}'] = n
        for k in ('imu_published', 'steering_published', 'wheel_speeds_published'):
            values[k] = self.counts[k]
        values['deferred_lower_preference'] = self.assembler.deferred
        # Every finding goes into the message; the level is the worst of them.
        level, parts = Level.OK, []
        if self.endpoint.closed:
            level = Level.ERROR
            parts.append('CAN endpoint closed')
        if 'VDC2' in stale:
            level = Level.ERROR
            parts.append('no VDC2 (yaw rate, steering) for 3 cycles')
        other = [n for n in stale if n != 'VDC2']
        if other:
            level = max(level, Level.WARN)
            parts.append(f'timed out: {" ".join(other)}')
        if new:
            level = max(level, Level.WARN)
            parts.append(f'{sum(new.values())} frame problem(s) since last report '
                         f'({", ".join(f"{r}={k}" for r, k in sorted(new.items()))})')
        if self.counts['handler_error']:
            level = max(level, Level.WARN)
            parts.append(f'{self.counts["handler_error"]} handler error(s)')
        text = '; '.join(parts) if parts else 'ok'
        return rm.diagnostic_status(f'{NODE_NAME}: CAN bus', level, text, values,
                                    hardware_id=self.channel_info)

    def _not_read_top(self) -> str:
        """The most frequent identifiers not read, each with its group and sender if the DBC knows
        the PGN (a group from a sender not configured), e.g. ``0x18FEF100 CCVS1 from 0x00 = 512``."""
        out = []
        for key, n, over in self.decoder.health.unknown.top(UNKNOWN_REPORTED):
            label = key
            if len(key) == 10:   # a plain 29-bit identifier
                ident = unpack_id(int(key, 16))
                names = '/'.join(self.database.group_names(ident.pgn)) or f'PGN 0x{ident.pgn:04X}'
                label = f'{key} {names} from 0x{ident.source:02X}'
            out.append(f'{label} = {"≤" if over else ""}{n}')
        return '; '.join(out)

    def _wheel_status(self, now: float) -> rm.DiagnosticStatus:
        a = self.assembler
        src = a.wheel_source
        values = {f'source.{hub}': s or 'none' for hub, s in zip(rm.HUB_NAMES, src)}
        values.update({'ebc2_saturated': a.ebc2_saturated, 'ebc2_out_of_range': a.ebc2_out_of_range,
                       'ccvs1_speed_m_s': a.ccvs1_speed(now)})
        if not any(src):
            level, text = Level.ERROR, 'no wheel speed'
        elif 'CCVS1' in src:
            level, text = Level.WARN, 'no wheel speeds: CCVS1 vehicle speed used for L1/R1'
        else:
            level, text = Level.OK, 'ok'
        return rm.diagnostic_status(f'{NODE_NAME}: wheel speeds', level, text, values)

    def _brake_status(self, now: float) -> rm.DiagnosticStatus:
        a = self.assembler
        e = a.ebc1
        values: dict[str, Any] = {}
        if e is not None:
            values.update(abs_active=e.abs_active, brake_pedal_position=e.brake_pedal_position,
                          abs_fully_operational=e.abs_fully_operational,
                          amber_warning=e.amber_warning, trailer_abs_active=e.trailer_abs_active)
        faults = []
        for sa, dm in sorted(a.dm1.items()):
            faults += [f'SA{sa:#04x}:SPN{f.spn}/FMI{f.fmi}' for f in dm.faults]
        values['dm1_faults'] = ' '.join(faults)
        if e is None or not a.ebc1_fresh(now):
            level, text = Level.STALE, 'no EBC1'
        elif e.amber_warning or faults or e.abs_fully_operational is False:
            level, text = Level.WARN, 'brake system reports a fault'
        else:
            level, text = Level.OK, 'ok'
        return rm.diagnostic_status(f'{NODE_NAME}: brakes', level, text, values)


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point (``ros2 run jackknife_ros j1939_bridge --ros-args ...``)."""
    return run(J1939BridgeNode, args)


if __name__ == '__main__':
    sys.exit(main())

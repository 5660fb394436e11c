"""``j1939_bridge`` node: a J1939 CAN bus in, the observer's sensor topics out.

Reads VDC2 (steering-wheel angle, yaw rate, accelerations), HRW and EBC2 (wheel speeds), CCVS1
(vehicle speed, fallback only) and EBC1/DM1 (brake-system state, for diagnostics) and publishes
``/vehicle/imu``, ``/vehicle/steering`` and ``/vehicle/wheel_speeds`` exactly as the simulated
plant does (:mod:`jackknife_ros.ros_messages`), so ``ekf_observer`` runs unchanged on a real truck.
Decoding is :class:`jackknife_ros.can.j1939.J1939Decoder`; merging into samples is
:class:`jackknife_ros.can.sensors.J1939SensorAssembler`; this file only moves data.

Messages are stamped with the node clock at reception (simulation time under ``use_sim_time``):
J1939 frames carry no time of their own.

Malformed frames — wrong length, unknown identifier, 11-bit or remote frames, bad checksum or
counter on the control frames, "not available" / "error" signal values — are counted by reason
and frame and reported on ``/diagnostics``; they never reach a topic as a number ("not
available" becomes ``nan``) and never stop the node. Expected frames that miss three cycles are
reported as timed out.

Threading: frames are decoded and published in python-can's notifier thread as they arrive
(lowest latency, and it works under any executor — rclpy's EventsExecutor has no guard conditions
to hand work over with). A lock keeps the diagnostics timer, which runs in the executor, from
reading the decoder's counters mid-update.

Parameters: :class:`J1939BridgeParameters` (the README's parameter table); ``diagnostics_period``
may be changed at run time.
"""
from __future__ import annotations

import sys
import threading
from collections import Counter
from dataclasses import dataclass
from typing import Any, Sequence

import can
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState

from jackknife_ros import ros_messages as rm
from jackknife_ros.can.j1939 import J1939Database, J1939Decoder, load_database
from jackknife_ros.can.sensors import SENSOR_FRAMES, J1939SensorAssembler
from jackknife_ros.can.transport import CanEndpoint
from jackknife_ros.common.config import setting
from jackknife_ros.nodes.plumbing import CanParameters, declare_parameters, run
from jackknife_ros.observer.sensor_assembly import ImuSample, Level, SteeringSample, WheelSpeedSample

NODE_NAME = 'j1939_bridge'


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


class J1939BridgeNode(Node):
    """The bridge node. ``kwargs`` go to :class:`rclpy.node.Node`. :raises CanBusError: the bus
    cannot be opened; :raises NodeConfigError, ConfigError: bad parameters or DBC."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        p = declare_parameters(self, J1939BridgeParameters, self._apply_parameters)
        self.interface = p.can_interface

        self.database: J1939Database = J1939Database(p.dbc) if p.dbc else load_database()
        self.decoder = J1939Decoder(self.database)
        self.assembler = J1939SensorAssembler(self.database, use_ebc2=p.use_ebc2, ccvs1_fallback=p.ccvs1_fallback)
        self.decoder.health.expect(SENSOR_FRAMES, now=self._now())
        self.counts: Counter[str] = Counter()       # published messages, dropped frames, errors
        self._reported_problems: Counter[str] = Counter()

        self.imu_pub = self.create_publisher(Imu, rm.IMU_TOPIC, rm.SENSOR_QOS)
        self.steer_pub = self.create_publisher(JointState, rm.STEERING_TOPIC, rm.SENSOR_QOS)
        self.wheel_pub = self.create_publisher(JointState, rm.WHEEL_SPEEDS_TOPIC, rm.SENSOR_QOS)
        self.diag_pub = self.create_publisher(rm.DiagnosticArray, rm.DIAGNOSTICS_TOPIC, rm.DIAGNOSTICS_QOS)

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
            if isinstance(sample, ImuSample):
                self.imu_pub.publish(rm.imu_message(sample))
                self.counts['imu_published'] += 1
            elif isinstance(sample, SteeringSample):
                self.steer_pub.publish(rm.steering_message(sample))
                self.counts['steering_published'] += 1
            elif isinstance(sample, WheelSpeedSample):
                self.wheel_pub.publish(rm.wheel_speeds_message(sample))
                self.counts['wheel_speeds_published'] += 1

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
        problems = Counter(h.problems)
        new = problems - self._reported_problems
        self._reported_problems = problems
        ep = self.endpoint.stats
        values: dict[str, Any] = {
            'interface': self.interface, 'channel': self.channel_info,
            'frames_received': ep.received, 'frames_decoded': sum(h.decoded.values()),
            'stale_frames': ' '.join(stale), 'queue_overflow': ep.queue_overflow,
            'receive_errors': sum(ep.receive_errors.values()),
            'handler_errors': self.counts['handler_error']}
        for name, n in sorted(h.decoded.items()):
            values[f'decoded.{name}'] = n
        for reason, n in sorted(problems.items()):
            values[f'problems.{reason}'] = n
        for frame, c in sorted(h.problems_by_frame.items()):
            values[f'problems_by_frame.{frame}'] = ', '.join(f'{r}={k}' for r, k in sorted(c.items()))
        for name, n in sorted(h.timeouts.items()):
            values[f'timeouts.{name}'] = n
        for k in ('imu_published', 'steering_published', 'wheel_speeds_published'):
            values[k] = self.counts[k]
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

    def _wheel_status(self, now: float) -> rm.DiagnosticStatus:
        a = self.assembler
        src = a.wheel_source
        values = {f'source.{hub}': s or 'none' for hub, s in zip(rm.HUB_NAMES, src)}
        values.update({'ebc2_saturated': a.ebc2_saturated, 'ccvs1_speed_m_s': a.ccvs1_speed(now)})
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

    # -- lifetime --------------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the CAN reader (idempotent); the node can then be destroyed."""
        self.endpoint.close()

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point (``ros2 run jackknife_ros j1939_bridge --ros-args ...``)."""
    return run(J1939BridgeNode, args)


if __name__ == '__main__':
    sys.exit(main())

"""``truck_plant`` node: the tractor-semitrailer, its driver, road and sensors, braking over CAN.

A shell around :class:`sim_nodes.simulation.ScenarioRun` (everything but the brakes) and the plant
end of :mod:`sim_nodes.can_link`. Every 10 ms driver period it publishes the sensor topics, sends
the wheel-speed and brake-demand frames, and steps the plant ten 1 ms steps with the brake torque
the ``brake_controller`` node answered.

Timing modes (``timing_mode``)
    ``lockstep``: a period is integrated only when the brake node's answer for *that* period
    (both modulator-command frames carrying the period counter) has arrived; deterministic for a
    reliable bus (``virtual``). If no answer comes within ``lockstep_timeout`` (wall clock, s) —
    a lost frame on ``udp_multicast`` — the period runs with the last torque held and the miss is
    counted and reported; before the first answer ever, the period's frames are sent again
    (the brake node may not be up yet).
    ``realtime``: a wall-clock timer runs one period per ``driver_period``; the newest brake answer
    is used, held when none came; answers older than three periods are reported stale.

Publishes (stamps are simulation time; layouts of the sensor topics: :mod:`jackknife_ros.ros_messages`)
    ``/vehicle/imu``, ``/vehicle/steering``, ``/vehicle/wheel_speeds`` (sensor-data QoS);
    ``/truth/hitch`` ``sensor_msgs/JointState``: one joint ``hitch``, position = true hitch angle γ
    (rad, ψ_trailer − ψ_tractor), velocity = hitch rate (rad/s), effort = nan;
    ``/clock`` ``rosgraph_msgs/Clock`` at the start of every period (for ``use_sim_time`` nodes);
    ``/visualization/rig`` ``visualization_msgs/MarkerArray`` in frame ``map`` every ``rig_period``
    (simulation s): ``rig/tractor`` and ``rig/trailer`` CUBEs (outline from the plant
    configuration), ``rig/path`` LINE_STRIP of the tractor's driven path;
    ``/diagnostics``: brake link (answers, stale data, lockstep timeouts, frame problems) and the
    CAN endpoint, every ``diagnostics_period`` wall s and when the run ends.

At the end of the scenario the :class:`~sim_nodes.simulation.SimResult` summary is logged (one line
of JSON) and kept in :attr:`TruckPlantNode.result`; faults the brake node broadcast in DM1 go into
the result's events.

Parameters: ``scenario``, ``seed``, ``timing_mode``, ``can_interface``, ``can_channel`` (virtual bus
name, multicast group or SocketCAN device; empty = default), ``can_port`` (udp_multicast),
``vehicle`` (empty = the scenario's), ``duration`` (s, 0 = the scenario's), ``lockstep_timeout``,
``start_delay`` (wall s before the first period), ``rig_period``, ``diagnostics_period``,
``exit_on_finish`` (shut the context down when the scenario has ended; for ``ros2 run``).
"""
from __future__ import annotations

import json
import math
import sys
import time
from collections import deque
from dataclasses import replace
from types import SimpleNamespace
from typing import Any, Sequence

import can
from geometry_msgs.msg import Point
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray

from jackknife_ros import ros_messages as rm
from jackknife_ros.can.transport import DEFAULT_UDP_PORT, INTERFACES, CanEndpoint
from jackknife_ros.nodes.plumbing import NodeConfigError, choice, declare, positive, run
from jackknife_ros.observer.sensor_assembly import Level
from jackknife_ros.topics import TRUTH_HITCH_TOPIC
from jackknife_ros.vehicle.params import load_vehicle
from sim_nodes.can_link import PlantLink, plant_addresses
from sim_nodes.scenarios import get_scenario
from sim_nodes.simulation import ScenarioRun, SimResult

NODE_NAME = 'truck_plant'
DEFAULT_SCENARIO = 'bit-half-mu055-abson-drum-full'
TIMING_MODES = ('lockstep', 'realtime')
CLOCK_TOPIC = '/clock'
RIG_TOPIC = '/visualization/rig'
MAP_FRAME = 'map'
#: Driven-path points kept in the LINE_STRIP (at rig_period 0.1 s: 100 s of driving).
MAX_PATH_POINTS = 1000


def rig_boxes(plant: Any, cfg: Any) -> tuple[tuple[float, float, float, float, float], ...]:
    """Tractor and trailer outline boxes ``(x, y, yaw, length, width)`` in the road frame, m/rad.

    Tractor: from the front bumper (1 m ahead of the steer axle) to the cab back/frame end at the
    rear axle + 1 m; trailer: ``trailer_length`` from ``trailer_front_overhang`` ahead of the
    kingpin, heading ψ + γ.
    """
    p = plant.vehicle
    psi, gam = plant.yaw, plant.hitch_angle
    front, rear = p.a + 1.0, p.tractor_wheelbase - p.a + 1.0       # ahead / behind the tractor CG
    cx = plant.X + 0.5 * (front - rear) * math.cos(psi)
    cy = plant.Y + 0.5 * (front - rear) * math.sin(psi)
    tractor = (cx, cy, psi, front + rear, 2.0 * cfg.cab_half_width)
    kx, ky = plant.X - p.h * math.cos(psi), plant.Y - p.h * math.sin(psi)
    th = psi + gam
    back = 0.5 * cfg.trailer_length - cfg.trailer_front_overhang     # box centre behind the kingpin
    trailer = (kx - back * math.cos(th), ky - back * math.sin(th), th, cfg.trailer_length,
               2.0 * cfg.trailer_half_width)
    return tractor, trailer


class TruckPlantNode(Node):
    """The plant node (see the module docstring). ``kwargs`` go to :class:`rclpy.node.Node`.

    :raises ConfigError, NodeConfigError, CanBusError: bad parameters or no bus.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        name = declare(self, 'scenario', DEFAULT_SCENARIO, 'scenario name (config/scenarios)')
        seed = declare(self, 'seed', 0, 'random seed (friction field, sensor noise)')
        self.timing_mode = choice('timing_mode', declare(self, 'timing_mode', 'lockstep',
                                                         'lockstep | realtime'), TIMING_MODES)
        interface = choice('can_interface', declare(self, 'can_interface', 'virtual',
                                                    'virtual | udp_multicast | socketcan'), INTERFACES)
        channel = declare(self, 'can_channel', '', 'virtual bus name / multicast group / device; '
                                                   'empty = default')
        port = declare(self, 'can_port', DEFAULT_UDP_PORT, 'udp_multicast port')
        vehicle = declare(self, 'vehicle', '', 'vehicle name or YAML path; empty = the scenario\'s')
        duration = declare(self, 'duration', 0.0, 'run length, s; 0 = the scenario\'s')
        self.lockstep_timeout = positive('lockstep_timeout', declare(
            self, 'lockstep_timeout', 1.0, 'lockstep: wall s to wait for a brake answer'))
        start_delay = float(declare(self, 'start_delay', 0.2, 'wall s before the first period'))
        self.rig_period = positive('rig_period', declare(self, 'rig_period', 0.1,
                                                         '/visualization/rig period, simulation s'))
        diag_period = positive('diagnostics_period', declare(self, 'diagnostics_period', 1.0,
                                                             '/diagnostics period, wall s'))
        self.exit_on_finish = bool(declare(self, 'exit_on_finish', False,
                                           'shut the context down when the scenario has ended'))
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise NodeConfigError(f'parameter \'seed\' must be an integer, got {seed!r}')
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration >= 0):
            raise NodeConfigError(f'parameter \'duration\' must be >= 0, got {duration!r}')
        if not (isinstance(port, int) and 0 < port < 65536):
            raise NodeConfigError(f'parameter \'can_port\' must be a port number, got {port!r}')

        try:
            sc = get_scenario(str(name))
        except KeyError as exc:   # an unknown name: a parameter error, not a crash
            raise NodeConfigError(f'parameter \'scenario\': {exc.args[0]}') from None
        if duration > 0:
            sc = replace(sc, duration=float(duration))
        self.scenario = sc
        self.run = ScenarioRun(sc, seed, vehicle=load_vehicle(vehicle) if vehicle else None,
                               record_frames=False)
        self.period = self.run.cfg.driver_period
        self.link = PlantLink(self.run.vehicle.tires.rolling_radius)

        self.imu_pub = self.create_publisher(Imu, rm.IMU_TOPIC, rm.SENSOR_QOS)
        self.steering_pub = self.create_publisher(JointState, rm.STEERING_TOPIC, rm.SENSOR_QOS)
        self.wheels_pub = self.create_publisher(JointState, rm.WHEEL_SPEEDS_TOPIC, rm.SENSOR_QOS)
        self.truth_pub = self.create_publisher(JointState, TRUTH_HITCH_TOPIC, rm.HITCH_QOS)
        self.clock_pub = self.create_publisher(ClockMsg, CLOCK_TOPIC, 10)
        self.rig_pub = self.create_publisher(MarkerArray, RIG_TOPIC, 10)
        self.diag_pub = self.create_publisher(rm.DiagnosticArray, rm.DIAGNOSTICS_TOPIC, rm.DIAGNOSTICS_QOS)

        self._rx: deque[can.Message] = deque()
        self._wake = self.create_guard_condition(self._on_frames)
        bus_kwargs = {'port': port} if interface == 'udp_multicast' else {}
        self.endpoint = CanEndpoint(interface, channel or None, own_addresses=plant_addresses(),
                                    on_message=self._on_can, **bus_kwargs)
        self.interface = interface

        self.result: SimResult | None = None
        self.done = False
        self.pending = False              # a period has begun and waits for its integration
        self.counts = {'lockstep_timeouts': 0, 'resent_start': 0, 'stale_periods': 0}
        self._sent_at = math.inf
        self._next_rig = 0.0
        self._path: deque[Point] = deque(maxlen=MAX_PATH_POINTS)
        self._answered_once = False
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        if self.timing_mode == 'realtime':
            self._tick = self.create_timer(self.period, self._on_realtime_tick, clock=wall)
            self._tick.cancel()
        else:
            self._tick = self.create_timer(min(0.05, self.lockstep_timeout / 4), self._on_lockstep_watchdog,
                                           clock=wall)
        self._start_timer = self.create_timer(max(start_delay, 1e-3), self._on_start, clock=wall)
        self.diag_timer = self.create_timer(diag_period, self.publish_diagnostics, clock=wall)
        self.get_logger().info(
            f'scenario {sc.name} (seed {seed}, {sc.duration:g} s), {self.timing_mode}, CAN '
            f'{interface} {self.endpoint.bus.channel_info}')

    # -- CAN ---------------------------------------------------------------------------------
    def _on_can(self, msg: can.Message) -> None:
        """Notifier thread: hand the frame to the executor."""
        self._rx.append(msg)
        self._wake.trigger()

    def _on_frames(self) -> None:
        now = self._sim_time()
        while self._rx:
            msg = self._rx.popleft()
            self.link.on_frame(msg, now)
        if self.link.answered:
            self._answered_once = True
        if self.timing_mode == 'lockstep' and self.pending and self.link.answered:
            self._integrate()
            self._begin()

    # -- the period --------------------------------------------------------------------------
    def _sim_time(self) -> float:
        return max(self.run.k, 0) * self.period

    def _on_start(self) -> None:
        self._start_timer.cancel()
        if self.timing_mode == 'realtime':
            self._tick.reset()
        self._begin()

    def _begin(self) -> None:
        """Start the next period: driver, sensors, publish, CAN frames out."""
        run = self.run
        cmd = run.begin_period(self.link if self._answered_once else None)
        if cmd is None:
            self._finish()
            return
        t = cmd.t
        self.clock_pub.publish(ClockMsg(clock=rm.to_time_msg(t)))
        for pub, msg in zip((self.imu_pub, self.steering_pub, self.wheels_pub), rm.frame_messages(run.frame)):
            pub.publish(msg)
        p = run.plant
        self.truth_pub.publish(JointState(header=Header(stamp=rm.to_time_msg(t), frame_id=rm.TRACTOR_FRAME),
                                          name=['hitch'], position=[p.hitch_angle],
                                          velocity=[p.hitch_rate], effort=[math.nan]))
        if t + 1e-9 >= self._next_rig:
            self._next_rig = t + self.rig_period
            self.rig_pub.publish(self._markers(t))
        self.endpoint.send(self.link.period_frames(t, run.abs_wheel_speeds(), cmd.treadle))
        self._sent_at = time.monotonic()
        self.pending = True

    def _integrate(self) -> None:
        """Run the period's plant steps with the brake torque in hand."""
        run = self.run
        torque = self.link.torque
        for _ in range(run.substeps):
            run.step(torque)
        run.end_period()
        self.pending = False

    def _on_lockstep_watchdog(self) -> None:
        if not self.pending or time.monotonic() - self._sent_at < self.lockstep_timeout:
            return
        if not self._answered_once:
            # Nobody answered yet: the brake node may still be starting. Send the period again.
            self.counts['resent_start'] += 1
            cmd = self.run.command
            self.endpoint.send(self.link.period_frames(cmd.t, self.run.abs_wheel_speeds(), cmd.treadle))
            self._sent_at = time.monotonic()
            return
        self.counts['lockstep_timeouts'] += 1
        self.get_logger().warn(f'no brake answer for period {self.run.k} within {self.lockstep_timeout:g} s: '
                               'last torque held', throttle_duration_sec=1.0)
        self._integrate()
        self._begin()

    def _on_realtime_tick(self) -> None:
        if self.done:
            return
        if self.pending:
            if self.link.stale(self._sim_time()):
                self.counts['stale_periods'] += 1
            self._integrate()
        self._begin()

    def _finish(self) -> None:
        if self.done:
            return
        self.done = True
        self.pending = False
        self._tick.cancel()
        faults = [SimpleNamespace(source_address=sa, spn=f.spn, fmi=f.fmi, occurrence_count=f.occurrence_count)
                  for sa, d in sorted(self.link.dm1.items()) for f in d.faults]
        self.result = self.run.finish(faults)
        self.result.summary['can'] = {'brake_link': self.link.summary(), **self.counts}
        self.get_logger().info('scenario finished: ' + json.dumps(self.result.summary, default=str))
        self.publish_diagnostics()
        if self.exit_on_finish:
            self.context.try_shutdown()

    # -- outputs -----------------------------------------------------------------------------
    def _markers(self, t: float) -> MarkerArray:
        stamp = rm.to_time_msg(t)
        tractor, trailer = rig_boxes(self.run.plant, self.run.cfg)
        out = []
        for i, (ns, (x, y, yaw, length, width), rgb) in enumerate(
                (('rig/tractor', tractor, (0.85, 0.2, 0.15)), ('rig/trailer', trailer, (0.7, 0.7, 0.75)))):
            m = Marker(ns=ns, id=i, type=Marker.CUBE, action=Marker.ADD)
            m.header.stamp, m.header.frame_id = stamp, MAP_FRAME
            m.pose.position.x, m.pose.position.y, m.pose.position.z = x, y, 1.5
            m.pose.orientation.z, m.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
            m.scale.x, m.scale.y, m.scale.z = length, width, 3.0
            m.color.r, m.color.g, m.color.b, m.color.a = *rgb, 0.9
            out.append(m)
        plant = self.run.plant
        self._path.append(Point(x=plant.X, y=plant.Y, z=0.0))
        path = Marker(ns='rig/path', id=2, type=Marker.LINE_STRIP, action=Marker.ADD)
        path.header.stamp, path.header.frame_id = stamp, MAP_FRAME
        path.pose.orientation.w = 1.0
        path.scale.x = 0.3
        path.color.r, path.color.g, path.color.b, path.color.a = 0.1, 0.5, 1.0, 1.0
        path.points = list(self._path)
        out.append(path)
        return MarkerArray(markers=out)

    def publish_diagnostics(self) -> None:
        t = self._sim_time()
        link = self.link
        stale = link.stale(t) if not self.done else ()
        summary = link.summary()
        problems = sum(summary['problems'].values())
        if stale and self.timing_mode == 'realtime':
            level, text = Level.WARN, f'brake data stale ({", ".join(stale)}): last torque held'
        elif self.counts['lockstep_timeouts']:
            level, text = Level.WARN, f'{self.counts["lockstep_timeouts"]} periods without a brake answer'
        elif not self._answered_once:
            level, text = Level.STALE, 'no brake answer yet'
        elif problems:
            level, text = Level.WARN, f'{problems} frame problems'
        else:
            level, text = Level.OK, 'brake answers complete'
        values = {'t_s': t, 'periods': link.periods, 'timing_mode': self.timing_mode, 'stale': ','.join(stale),
                  **{f'answers_{k}': v for k, v in sorted(link.counts.items())}, **self.counts,
                  **{f'problem_{k}': v for k, v in sorted(summary['problems'].items())},
                  **{f'timeouts_{k}': v for k, v in sorted(summary['timeouts'].items())},
                  'finished': self.done}
        statuses = [rm.diagnostic_status(f'{NODE_NAME}: brake link', level, text, values)]
        st = self.endpoint.stats
        can_level = Level.WARN if (st.send_errors or st.queue_overflow or st.receive_errors) else Level.OK
        statuses.append(rm.diagnostic_status(
            f'{NODE_NAME}: CAN', can_level, f'{self.interface} {self.endpoint.bus.channel_info}',
            {'sent': st.sent, 'received': st.received, 'own_dropped': st.own_dropped,
             'queue_overflow': st.queue_overflow, 'send_errors': sum(st.send_errors.values()),
             'receive_errors': sum(st.receive_errors.values())}))
        self.diag_pub.publish(rm.diagnostic_array(t, statuses))

    def close(self) -> None:
        self.endpoint.close()

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point (``ros2 run jackknife_ros truck_plant --ros-args ...``)."""
    return run(TruckPlantNode, args)


if __name__ == '__main__':
    sys.exit(main())

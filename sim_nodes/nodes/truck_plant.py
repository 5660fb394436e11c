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
    ``realtime``: one period per ``driver_period`` on a fixed wall-clock grid, with the budget of
    :mod:`sim_nodes.realtime` (frames out within 2 ms of the slot start, the brake answer due by
    the next slot). A period is integrated as soon as its answer is complete; one whose answer is
    incomplete at the next slot is a *deadline miss* and runs with the last torque held; an
    answer arriving after that is a *late answer*. Periods before the first answer ever are
    counted apart (``before_first_answer``); after it, a period whose answer frames are older than
    three periods is *stale*. Ticks more than a period late skip slots (``overruns``).

Threads: on ``udp_multicast``/``socketcan`` the endpoint's receive thread decodes the frames and,
once a period's answer is complete, integrates it (and in lockstep begins the next period), under
the node's lock; the executor only runs the timers. On ``virtual`` (one process, e.g. with the
brake node and the observer on one executor) the endpoint has no thread: a peer's send wakes the
node through the executor (:func:`sim_nodes.nodes.bus.open_endpoint`) and the executor takes the
frames, so the nodes hand over without thread switches and the other nodes' callbacks keep pace
with the plant.

Publishes (stamps are simulation time; layouts of the sensor topics: :mod:`jackknife_ros.ros_messages`)
    ``/vehicle/imu``, ``/vehicle/steering``, ``/vehicle/wheel_speeds``, ``/vehicle/brake_status`` (sensor-data QoS);
    ``/truth/hitch`` ``sensor_msgs/JointState``: one joint ``hitch``, position = true hitch angle γ
    (rad, ψ_trailer − ψ_tractor), velocity = hitch rate (rad/s), effort = nan;
    ``/truth/odom`` ``nav_msgs/Odometry``: the tractor CG in frame ``map`` (pose) and in
    ``base_link`` (forward and lateral speed, yaw rate), every period;
    ``/clock`` ``rosgraph_msgs/Clock`` at the start of every period (for ``use_sim_time`` nodes);
    ``/visualization/rig`` ``visualization_msgs/MarkerArray`` in frame ``map`` every ``rig_period``
    (simulation s): ``rig/tractor`` and ``rig/trailer`` CUBEs (outline from the plant
    configuration), ``rig/path`` LINE_STRIP of the tractor's driven path;
    ``/diagnostics``: brake link (answers, stale data, lockstep timeouts, frame problems) and the
    CAN endpoint, every ``diagnostics_period`` wall s and when the run ends.
    The truth and rig topics are built and published only while they have a subscriber (all
    topics are volatile: nobody else would receive them).

At the end of the scenario the :class:`~sim_nodes.simulation.SimResult` summary is logged (one line
of JSON) and kept in :attr:`TruckPlantNode.result`; faults the brake node broadcast in DM1 go into
the result's events.

Parameters: :class:`TruckPlantParameters` (the README's parameter table); ``lockstep_timeout``,
``rig_period`` and ``diagnostics_period`` may be changed at run time.
"""
from __future__ import annotations

import json
import math
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, replace
from types import SimpleNamespace
from typing import Any, Sequence

import can
from geometry_msgs.msg import Point
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray

from jackknife_ros import ros_messages as rm
from jackknife_ros.common.config import setting
from jackknife_ros.common.imu import imu_covariances
from jackknife_ros.nodes.plumbing import (
    QUIET_PUBLISHER,
    CanNode,
    CanParameters,
    NodeConfigError,
    declare_parameters,
    listened,
    run,
)
from jackknife_ros.observer.sensor_assembly import Level, frame_brake_status
from jackknife_ros.topics import TRUTH_HITCH_TOPIC, TRUTH_ODOM_TOPIC
from jackknife_ros.vehicle.params import load_vehicle
from sim_nodes.can_link import PlantLink, plant_addresses
from sim_nodes.nodes.bus import open_endpoint
from sim_nodes.realtime import BUDGET, PeriodClock, Window
from sim_nodes.scenarios import get_scenario
from sim_nodes.simulation import ScenarioRun, SimResult
from sim_nodes.warmup import warm_plant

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


@dataclass(frozen=True)
class TruckPlantParameters(CanParameters):
    """Parameters of the ``truck_plant`` node."""

    scenario: str = setting(DEFAULT_SCENARIO, '', 'scenario name (jackknife scenarios lists them)',
                            allow_empty=False)
    seed: int = setting(0, '', 'random seed (friction field, sensor noise)', ge=0, le=2 ** 32 - 1)
    timing_mode: str = setting('lockstep', '', 'lockstep: a period runs once the brake node answered it; '
                               'realtime: wall clock', choices=TIMING_MODES)
    vehicle: str = setting('', '', "vehicle name in config/ or a YAML path; empty = the scenario's")
    duration: float = setting(0.0, 's', "run length; 0 = the scenario's", ge=0, le=3600)
    lockstep_timeout: float = setting(1.0, 's', 'lockstep: wall time to wait for a brake answer', gt=0, le=60,
                                      read_only=False)
    start_delay: float = setting(0.2, 's', 'wall time before the first period', ge=0, le=60)
    rig_period: float = setting(0.1, 's', '/visualization/rig period, simulation time', gt=0, le=60,
                                read_only=False)
    diagnostics_period: float = setting(1.0, 's', '/diagnostics period (wall clock)', gt=0, le=3600,
                                        read_only=False)
    exit_on_finish: bool = setting(False, '', 'shut the context down when the scenario has ended (ros2 run)')


class TruckPlantNode(CanNode):
    """The plant node (see the module docstring). ``kwargs`` go to :class:`rclpy.node.Node`.

    :raises ConfigError, NodeConfigError, CanBusError: bad parameters or no bus.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        p = declare_parameters(self, TruckPlantParameters, self._apply_parameters)
        self.timing_mode = p.timing_mode
        self.lockstep_timeout = p.lockstep_timeout
        self.rig_period = p.rig_period
        self.exit_on_finish = p.exit_on_finish
        try:
            sc = get_scenario(p.scenario)
        except KeyError as exc:   # an unknown name: a parameter error, not a crash
            raise NodeConfigError(f"{NODE_NAME}: parameter 'scenario': {exc.args[0]}") from None
        if p.duration > 0:
            sc = replace(sc, duration=p.duration)
        self.scenario = sc
        self.run = ScenarioRun(sc, p.seed, vehicle=load_vehicle(p.vehicle) if p.vehicle else None,
                               record_frames=False)
        self.period = self.run.cfg.driver_period
        self.link = PlantLink(self.run.vehicle.tires.rolling_radius)
        warm_plant(sc.name)

        def publisher(msg_type: Any, topic: str, qos: Any) -> Any:
            return self.create_publisher(msg_type, topic, qos, event_callbacks=QUIET_PUBLISHER)
        self.imu_pub = publisher(Imu, rm.IMU_TOPIC, rm.SENSOR_QOS)
        self.steering_pub = publisher(JointState, rm.STEERING_TOPIC, rm.SENSOR_QOS)
        self.wheels_pub = publisher(JointState, rm.WHEEL_SPEEDS_TOPIC, rm.SENSOR_QOS)
        self.brake_status_pub = publisher(JointState, rm.BRAKE_STATUS_TOPIC, rm.SENSOR_QOS)
        self.truth_pub = publisher(JointState, TRUTH_HITCH_TOPIC, rm.HITCH_QOS)
        self.odom_pub = publisher(Odometry, TRUTH_ODOM_TOPIC, rm.HITCH_QOS)
        noise = sc.sensors
        self._imu_covariance = imu_covariances(noise.yaw_rate.variance, noise.longitudinal_accel.variance,
                                               noise.lateral_accel.variance)
        self.clock_pub = publisher(ClockMsg, CLOCK_TOPIC, 10)
        self.rig_pub = publisher(MarkerArray, RIG_TOPIC, 10)
        self.diag_pub = publisher(rm.DiagnosticArray, rm.DIAGNOSTICS_TOPIC, rm.DIAGNOSTICS_QOS)

        # The link and the run are shared by the CAN receive thread and the executor.
        self._lock = threading.RLock()
        self.result: SimResult | None = None
        self.done = False
        self.pending = False              # a period has begun and waits for its integration
        self.counts = {'lockstep_timeouts': 0, 'resent_start': 0, 'deadline_misses': 0,
                       'before_first_answer': 0, 'stale_periods': 0, 'overruns': 0}
        self._reported_misses = 0
        self.clock = PeriodClock(self.period)
        #: Wall s from a period's frames out to its complete answer; from the slot start to the
        #: frames out (realtime).
        self.answer_latency = Window()
        self.frames_out = Window()
        self._sent_at = math.inf
        self._next_rig = 0.0
        self._path: deque[Point] = deque(maxlen=MAX_PATH_POINTS)
        self._answered_once = False
        self._started: tuple[float, float] | None = None      # wall s, process CPU s at the first period
        self.endpoint = open_endpoint(self, p.can_interface, p.can_channel, p.can_port, plant_addresses(), self._on_can,
                                      p.can_batch)
        self.interface = p.can_interface
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        if self.timing_mode == 'realtime':
            self._tick = self.create_timer(self.period, self._on_realtime_tick, clock=wall)
            self._tick.cancel()
        else:
            self._tick = self.create_timer(min(0.05, self.lockstep_timeout / 4), self._on_lockstep_watchdog,
                                           clock=wall)
        self._start_timer = self.create_timer(max(p.start_delay, 1e-3), self._on_start, clock=wall)
        self.diag_timer = self.create_timer(p.diagnostics_period, self.publish_diagnostics, clock=wall)
        self.get_logger().info(
            f'scenario {sc.name} (seed {p.seed}, {sc.duration:g} s), {self.timing_mode}, CAN '
            f'{self.interface} {self.endpoint.bus.channel_info}')

    def _apply_parameters(self, p: TruckPlantParameters) -> None:
        """A run-time change of ``lockstep_timeout``, ``rig_period`` or ``diagnostics_period``."""
        self.lockstep_timeout = p.lockstep_timeout
        self.rig_period = p.rig_period
        self.diag_timer.timer_period_ns = int(round(1e9 * p.diagnostics_period))

    # -- CAN ---------------------------------------------------------------------------------
    def _on_can(self, msg: can.Message) -> None:
        """Take a frame (receive thread or executor, see the module docstring); once the period's
        answer is in, integrate the period, and in lockstep begin the next one."""
        if not self.context.ok():
            return              # shutting down: nothing to publish to
        outbox: list = []
        with self._lock:
            self.link.on_frame(msg, self._sim_time())
            if not (self.pending and self.link.answered):
                return
            self._answered_once = True
            self.answer_latency.add(time.monotonic() - self._sent_at)
            self._integrate()
            if self.timing_mode == 'lockstep':
                outbox = self._begin()
        self._publish(outbox)

    # -- the period --------------------------------------------------------------------------
    def _sim_time(self) -> float:
        return max(self.run.k, 0) * self.period

    def _on_start(self) -> None:
        with self._lock:
            self._start_timer.cancel()
            self._started = (time.monotonic(), time.process_time())
            if self.timing_mode == 'realtime':
                self._tick.reset()
                self.clock.start(time.monotonic())
            outbox = self._begin()
        self._publish(outbox)

    def _begin(self) -> list[tuple[Any, Any]]:
        """Start the next period: driver and sensors, the CAN frames out (first: the brake node
        works on them while this process builds its messages), then the ROS topics of the period
        start, returned as ``(publisher, message)`` in publishing order.

        The caller holds the node's lock and publishes after releasing it (:meth:`_publish`):
        the messages are a snapshot of the period start, and the brake answer, arriving on the
        receive thread meanwhile, can be integrated while they go out."""
        run = self.run
        cmd = run.begin_period(self.link if self._answered_once else None)
        if cmd is None:
            self._finish()
            return []
        t = cmd.t
        frames = self.link.period_frames(t, run.abs_wheel_speeds(), cmd.treadle)
        self.pending = True
        self._sent_at = time.monotonic()
        self.endpoint.send(frames)
        if self.timing_mode == 'realtime':
            self.frames_out.add(self._sent_at - self.clock.slot_start())
        out: list[tuple[Any, Any]] = [(self.clock_pub, ClockMsg(clock=rm.to_time_msg(t)))]
        imu, steering, wheels = rm.frame_messages(run.frame, imu_covariance=self._imu_covariance)
        # The IMU last of the sensors: an observer stepping on it (trigger imu) then has this
        # period's steering, wheel speeds and brake status, as it does in bag replay.
        out += [(self.steering_pub, steering), (self.wheels_pub, wheels)]
        brakes = frame_brake_status(run.frame)
        if brakes is not None:
            out.append((self.brake_status_pub, rm.brake_status_message(brakes)))
        out.append((self.imu_pub, imu))
        # Truth and visualisation are built only for a subscriber (an Odometry alone took 34 µs).
        p = run.plant
        if listened(self.odom_pub):
            out.append((self.odom_pub, rm.odometry_message(t, p.X, p.Y, p.yaw, p.speed, p.lateral_velocity,
                                                           p.yaw_rate, frame_id=MAP_FRAME)))
        if listened(self.truth_pub):
            out.append((self.truth_pub, JointState(
                header=Header(stamp=rm.to_time_msg(t), frame_id=rm.TRACTOR_FRAME), name=['hitch'],
                position=[p.hitch_angle], velocity=[p.hitch_rate], effort=[math.nan])))
        if t + 1e-9 >= self._next_rig:
            self._next_rig = t + self.rig_period
            self._path.append(Point(x=p.X, y=p.Y, z=0.0))     # the whole path for a late subscriber
            if listened(self.rig_pub):
                out.append((self.rig_pub, self._markers(t)))
        return out

    def _publish(self, outbox: list[tuple[Any, Any]]) -> None:
        if outbox and self.context.ok():
            for pub, msg in outbox:
                pub.publish(msg)

    def _integrate(self) -> None:
        """Run the period's plant steps with the brake torque in hand."""
        run = self.run
        torque = self.link.torque
        for _ in range(run.substeps):
            run.step(torque)
        run.end_period()
        self.pending = False

    def _on_lockstep_watchdog(self) -> None:
        with self._lock:
            if not self.pending or time.monotonic() - self._sent_at < self.lockstep_timeout:
                return
            if self.endpoint.notifier is None:
                # A polled endpoint: an answer may be waiting behind a stalled executor.
                self.endpoint.poll()
                if not self.pending:
                    return
            if not self._answered_once:
                # Nobody answered yet: the brake node may still be starting. Send the period again.
                self.counts['resent_start'] += 1
                cmd = self.run.command
                self._sent_at = time.monotonic()
                self.endpoint.send(self.link.period_frames(cmd.t, self.run.abs_wheel_speeds(), cmd.treadle))
                return
            self.counts['lockstep_timeouts'] += 1
            self.get_logger().warn(f'no brake answer for period {self.run.k} within {self.lockstep_timeout:g} s: '
                                   'last torque held', throttle_duration_sec=1.0)
            self._integrate()
            outbox = self._begin()
        self._publish(outbox)

    def _on_realtime_tick(self) -> None:
        with self._lock:
            if self.done:
                return
            self.clock.tick(time.monotonic())
            self.counts['overruns'] = self.clock.overruns
            if self.pending:                     # the answer missed its deadline
                if not self._answered_once:
                    self.counts['before_first_answer'] += 1
                else:
                    self.counts['deadline_misses'] += 1
                    if self.link.stale(self._sim_time()):
                        self.counts['stale_periods'] += 1
                self._integrate()
            outbox = self._begin()
        self._publish(outbox)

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
        if self.timing_mode == 'realtime':
            self.result.summary['can']['realtime'] = self._realtime_values()
        if self._started is not None:
            wall, cpu = time.monotonic() - self._started[0], time.process_time() - self._started[1]
            self.result.summary['timing'] = {'wall_time_s': wall, 'process_cpu_s': cpu,
                                             'real_time_factor': self.result.summary['duration_s'] / wall}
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
        path = Marker(ns='rig/path', id=2, type=Marker.LINE_STRIP, action=Marker.ADD)
        path.header.stamp, path.header.frame_id = stamp, MAP_FRAME
        path.pose.orientation.w = 1.0
        path.scale.x = 0.3
        path.color.r, path.color.g, path.color.b, path.color.a = 0.1, 0.5, 1.0, 1.0
        path.points = list(self._path)
        out.append(path)
        return MarkerArray(markers=out)

    def _realtime_values(self) -> dict[str, Any]:
        """Schedule figures: answer latency and slot lateness (ms), the budget."""
        return {**self.answer_latency.summary('answer_latency'), **self.frames_out.summary('frames_out'),
                **self.clock.lateness.summary('slot_lateness'),
                'budget_ms': f'frames {BUDGET.plant_frames * 1e3:g} / answer {BUDGET.brake_answer * 1e3:g} / '
                             f'deadline {BUDGET.deadline * 1e3:g}'}

    def publish_diagnostics(self) -> None:
        with self._lock:
            self.diag_pub.publish(rm.diagnostic_array(self._sim_time(), self._statuses()))

    def _statuses(self) -> list[rm.DiagnosticStatus]:
        t = self._sim_time()
        link = self.link
        realtime = self.timing_mode == 'realtime'
        stale = link.stale(t) if not self.done and self._answered_once else ()
        summary = link.summary()
        problems = sum(summary['problems'].values())
        new_misses = self.counts['deadline_misses'] - self._reported_misses
        self._reported_misses = self.counts['deadline_misses']
        if stale and realtime:
            level, text = Level.WARN, f'brake data stale ({", ".join(stale)}): last torque held'
        elif new_misses:
            level = Level.WARN
            text = f'{new_misses} brake answers missed their deadline since the last report'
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
                  **(self._realtime_values() if realtime else {}),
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
        return statuses



def main(args: Sequence[str] | None = None) -> int:
    """Console entry point (``ros2 run jackknife_ros truck_plant --ros-args ...``)."""
    return run(TruckPlantNode, args)


if __name__ == '__main__':
    sys.exit(main())

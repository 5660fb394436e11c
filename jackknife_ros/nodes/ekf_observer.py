"""``ekf_observer`` node: sensor topics in, hitch estimate and jackknife warning out.

A thin shell around :class:`jackknife_ros.observer.ekf.HitchObserver`: it keeps the newest message of each
sensor topic, assembles a :class:`~jackknife_ros.observer.sensor_frame.SensorFrame` on every step and
publishes the observer's output. Layouts and QoS: :mod:`jackknife_ros.ros_messages`.

Subscribes ``/vehicle/imu``, ``/vehicle/steering``, ``/vehicle/wheel_speeds`` and, optional, ``/vehicle/brake_status``
(sensor-data QoS).
Publishes ``/jackknife/hitch`` (JointState, while it has a subscriber), ``/jackknife/warning`` (DiagnosticArray, latched) and
``/diagnostics`` (input and observer health). Its publishers and subscriptions register no QoS-event
handlers (rclpy's default ones log an incompatible QoS or message type): the executor polls every
handler on each wake-up, and the node at the other end of the topic reports the incompatibility too.

Parameters: :class:`EkfObserverParameters` (the README's parameter table). ``rate``,
``stale_timeout`` and ``diagnostics_period`` may be changed at run time; with ``trigger: imu`` the
``rate`` timer only steps when no IMU message came for ``stale_timeout`` and none arrived during
one more timer period, so that a lost IMU is still reported. The extra period is for an executor
that stalled: it serves the due timer before the IMU samples queued behind it, and a step at the
timer's time would make every one of them out of order. The step timer runs on the node clock
(under ``use_sim_time`` it steps in simulation time, driven by ``/clock``); ``/diagnostics`` runs on
the wall clock.

The observer's compiled kernels are loaded (or compiled) while the node is built
(:func:`~jackknife_ros.observer.ekf.warm_observer`), so its first sensor message is not stuck behind seconds of numba start-up.

Never crashes on bad messages: a message that cannot be interpreted is counted and reported on
``/diagnostics``; non-finite values go to the observer, which flags them; an unexpected exception
in a callback is counted and logged. When the clock jumps back by more than ``max_gap`` (a bag
loop, a simulation restart) the observer is reset.
"""
from __future__ import annotations

import math
import sys
from collections import Counter
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState

from jackknife_ros import ros_messages as rm
from jackknife_ros import sensor_messages as sm
from jackknife_ros.common.config import Config, setting
from jackknife_ros.nodes.plumbing import QUIET_PUBLISHER, QUIET_SUBSCRIPTION, declare_parameters, guarded, listened, run
from jackknife_ros.observer.config import ObserverConfig, load_observer_config
from jackknife_ros.observer.ekf import HitchObserver, warm_observer
from jackknife_ros.observer.output import ObserverOutput, ObserverStatus
from jackknife_ros.observer.sensor_assembly import InputMonitor, Level, MessageError
from jackknife_ros.vehicle.params import load_vehicle

NODE_NAME = 'ekf_observer'
TRIGGERS = ('timer', 'imu')


@dataclass(frozen=True)
class EkfObserverParameters(Config):
    """Parameters of the ``ekf_observer`` node."""

    vehicle: str = setting('half_gvw', '', "vehicle the observer assumes: name in config/ or a YAML path; "
                           "empty = the observer configuration's")
    observer_config: str = setting('observer', '', 'observer tuning: name in config/ or a YAML path; empty '
                                   '= the built-in defaults')
    rate: float = setting(100.0, 'Hz', 'observer step rate (trigger timer)', gt=0, le=1000, read_only=False)
    trigger: str = setting('timer', '', 'timer: step at rate, frame time = now; imu: step on every IMU '
                           'message, frame time = its stamp', choices=TRIGGERS)
    stale_timeout: float = setting(0.1, 's', 'an input older than this is reported STALE', gt=0, le=60,
                                   read_only=False)
    diagnostics_period: float = setting(1.0, 's', '/diagnostics period (wall clock)', gt=0, le=3600,
                                        read_only=False)


class EkfObserverNode(Node):
    """The observer node. ``kwargs`` go to :class:`rclpy.node.Node` (``context``,
    ``parameter_overrides``, ...). :raises ConfigError, NodeConfigError: bad parameters."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        p = declare_parameters(self, EkfObserverParameters, self._apply_parameters)
        self.rate = p.rate
        self.trigger = p.trigger
        self.config: ObserverConfig = (load_observer_config(p.observer_config) if p.observer_config
                                       else ObserverConfig())
        self.vehicle = load_vehicle(p.vehicle or self.config.vehicle)
        warm_observer(self.vehicle, self.config)
        self.observer = HitchObserver(self.vehicle, self.config)
        self.monitor = InputMonitor(p.stale_timeout, self.config.future_tolerance)

        self.counts: Counter[str] = Counter()   # out_of_order, clock_reset, callback_error, ...
        # No QoS-event handlers (plumbing.QUIET_PUBLISHER): about half of the node's executor time
        # at 100 Hz went to polling them.
        self.hitch_pub = self.create_publisher(JointState, rm.HITCH_TOPIC, rm.HITCH_QOS,
                                               event_callbacks=QUIET_PUBLISHER)
        self.warning_pub = self.create_publisher(rm.DiagnosticArray, rm.WARNING_TOPIC, rm.WARNING_QOS,
                                                 event_callbacks=QUIET_PUBLISHER)
        self._warning_msg = rm.WarningMessage(hardware_id=self.vehicle.name)   # refilled every step
        self.diag_pub = self.create_publisher(rm.DiagnosticArray, rm.DIAGNOSTICS_TOPIC, rm.DIAGNOSTICS_QOS,
                                              event_callbacks=QUIET_PUBLISHER)
        # The IMU last: a single-threaded executor serves a node's ready subscriptions in the order
        # they were made, and with trigger imu the step then has the steering, wheel speeds and
        # brake status that came with its IMU sample (as the plant publishes them, and as in replay).
        for msg_type, topic, callback in ((JointState, rm.STEERING_TOPIC, self._on_steering),
                                          (JointState, rm.WHEEL_SPEEDS_TOPIC, self._on_wheels),
                                          (JointState, rm.BRAKE_STATUS_TOPIC, self._on_brake_status),
                                          (Imu, rm.IMU_TOPIC, self._on_imu)):
            self.create_subscription(msg_type, topic, self._guard(callback), rm.SENSOR_INPUT_QOS,
                                     event_callbacks=QUIET_SUBSCRIPTION)
        self.step_timer = self.create_timer(1.0 / self.rate, self._guard(self._on_timer))
        self.diag_timer = self.create_timer(p.diagnostics_period, self._guard(self.publish_diagnostics),
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))

        self.last_output: ObserverOutput | None = None
        self.steps = 0
        self._seen_status = 0                   # ObserverStatus bits since the last /diagnostics
        self._seen_faults: dict[str, Any] = {}  # channel -> newest FaultRecord since then
        self._errors_reported = 0
        self._t_last = math.nan
        self._imu_overdue = False               # trigger imu: overdue at the last timer tick
        self._levels: dict[str, Level] = {}
        self.get_logger().info(
            f'observing {self.vehicle.name} with {self.config.source}, {self.rate:g} Hz, '
            f'trigger={self.trigger}')

    def _apply_parameters(self, p: EkfObserverParameters) -> None:
        """A run-time change of ``rate``, ``stale_timeout`` or ``diagnostics_period``."""
        self.rate = p.rate
        self.step_timer.timer_period_ns = int(round(1e9 / p.rate))
        self.monitor.stale_timeout = p.stale_timeout
        self.diag_timer.timer_period_ns = int(round(1e9 * p.diagnostics_period))

    # -- callbacks ---------------------------------------------------------------------------
    def _guard(self, fn: Callable[..., None]) -> Callable[..., None]:
        return guarded(self, self.counts, fn)

    def _on_imu(self, msg: Imu) -> None:
        self._imu_overdue = False
        sample = sm.parse_imu(msg)
        self.monitor.accept(sample)
        if self.trigger == 'imu':
            self.step(sample.stamp)

    def _on_steering(self, msg: JointState) -> None:
        try:
            self.monitor.accept(sm.parse_steering(msg))
        except MessageError as exc:
            self.monitor.reject('steering', str(exc))

    def _on_wheels(self, msg: JointState) -> None:
        try:
            self.monitor.accept(sm.parse_wheel_speeds(msg))
        except MessageError as exc:
            self.monitor.reject('wheel_speeds', str(exc))

    def _on_brake_status(self, msg: JointState) -> None:
        try:
            self.monitor.accept(sm.parse_brake_status(msg))
        except MessageError as exc:
            self.monitor.reject('brake_status', str(exc))

    def _on_timer(self) -> None:
        now = self._now()
        if self.trigger == 'timer':
            self.step(now)
        elif not now - self._t_last <= self.monitor.stale_timeout:
            # IMU-triggered, but no IMU for a while: step anyway so the loss is published, once a
            # whole timer period has passed without one (queued samples are served after this
            # callback). An IMU sample that was only late then arrives older than this step and
            # is counted out of order.
            if self._imu_overdue:
                self.counts['imu_timeout_step'] += 1
                self.step(now)
            self._imu_overdue = True

    # -- the step ----------------------------------------------------------------------------
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def step(self, t: float) -> ObserverOutput | None:
        """Run the observer at frame time ``t`` (s) and publish; None if ``t`` was not usable."""
        if not math.isfinite(t):
            self.counts['time_invalid'] += 1
            return None
        if math.isfinite(self._t_last) and t <= self._t_last:
            if self._t_last - t > self.config.max_gap:
                # The clock went back (bag loop, simulation restart): start over.
                self.get_logger().warn(f'clock jumped back {self._t_last - t:.3f} s: observer reset')
                self.observer.reset()
                self.counts['clock_reset'] += 1
            else:
                self.counts['out_of_order'] += 1
                return None
        self._t_last = t
        out = self.observer.step(self.monitor.frame(t))
        self.steps += 1
        self._seen_status |= int(out.status)
        for f in out.sensor_faults:
            self._seen_faults[f.channel] = f
        self.last_output = out
        stale = self.monitor.stale_inputs(t)
        if listened(self.hitch_pub):
            self.hitch_pub.publish(rm.hitch_message(out))
        self.warning_pub.publish(self._warning_msg.fill(out, stale))
        levels = self.monitor.levels(t)
        if levels != self._levels:
            self._levels = levels
            self.publish_diagnostics()
        return out

    # -- diagnostics ---------------------------------------------------------------------------
    def publish_diagnostics(self) -> None:
        now = self._now()
        statuses = [rm.diagnostic_status(f'{NODE_NAME}: {r.name} input', r.level, r.message, r.values)
                    for r in self.monitor.reports(now)]
        statuses.append(self._observer_status())
        statuses.append(self._sensor_fault_status())
        self.diag_pub.publish(rm.diagnostic_array(now, statuses))

    def _sensor_fault_status(self) -> rm.DiagnosticStatus:
        """The input channels the observer flagged since the last report (SPN/FMI), one key each;
        WARN while any is faulty now, OK once they have all cleared."""
        seen = self._seen_faults
        self._seen_faults = {}
        now = {f.channel for f in self.last_output.sensor_faults} if self.last_output is not None else set()
        values = {ch: f'{f.text} since {f.since:.2f} s' + ('' if ch in now else ' (cleared)')
                  for ch, f in sorted(seen.items())}
        # Level and text from the first condition that holds: the shape of every diagnostic report
        # (alike by design; the conditions are this node's own).
        if now:
            level, text = Level.WARN, f'faulty, not used: {", ".join(sorted(now))}'
        elif seen:
            level, text = Level.OK, f'cleared since the last report: {", ".join(sorted(seen))}'
        else:
            level, text = Level.OK, 'no sensor fault'
        return rm.diagnostic_status(f'{NODE_NAME}: sensor faults', level, text, values)

    def _observer_status(self) -> rm.DiagnosticStatus:
        out = self.last_output
        seen = self._seen_status
        self._seen_status = 0
        values: dict[str, Any] = {'steps': self.steps, 'reinitialisations': self.observer.reinit_count,
                                  **{k: v for k, v in sorted(self.counts.items())}}
        if out is None:
            return rm.diagnostic_status(f'{NODE_NAME}: observer', Level.STALE, 'not stepped yet', values)
        values.update(mode=out.mode, status_since_last_report=','.join(
            m.name for m in ObserverStatus if m.value and seen & m.value))
        if out.diagnostic:
            values['diagnostic'] = out.diagnostic
        new_errors = self.counts['callback_error'] - self._errors_reported
        self._errors_reported = self.counts['callback_error']
        if seen & ObserverStatus.INTERNAL_ERROR or new_errors:
            level, text = Level.ERROR, 'internal error (see diagnostic / log)'
        elif seen & (ObserverStatus.REINITIALISED | ObserverStatus.DIVERGENCE):
            level, text = Level.WARN, f're-initialised: {self.observer.last_reinit_reason}'
        elif out.mode == 'uninitialised':
            level, text = Level.STALE, 'no estimate (no valid forward speed yet)'
        else:
            level, text = Level.OK, f'running ({out.mode})'
        return rm.diagnostic_status(f'{NODE_NAME}: observer', level, text, values)


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point (``ros2 run jackknife_ros ekf_observer --ros-args ...``). Subscriptions,
    publishers and timers only: the events executor serves it (:func:`~jackknife_ros.nodes.plumbing.run`)."""
    return run(EkfObserverNode, args, events=True)


if __name__ == '__main__':
    sys.exit(main())

"""``ekf_observer`` node: sensor topics in, hitch estimate and jackknife warning out.

A thin shell around :class:`jackknife_ros.observer.ekf.HitchObserver`: it keeps the newest message of each
sensor topic, assembles a :class:`~jackknife_ros.observer.sensor_frame.SensorFrame` on every step and
publishes the observer's output. Layouts and QoS: :mod:`jackknife_ros.ros_messages`.

Subscribes ``/vehicle/imu``, ``/vehicle/steering``, ``/vehicle/wheel_speeds`` (sensor-data QoS).
Publishes ``/jackknife/hitch`` (JointState), ``/jackknife/warning`` (DiagnosticArray, latched) and
``/diagnostics`` (input and observer health).

Parameters
----------
``vehicle`` (str, ``half_gvw``)
    Vehicle the observer assumes: a name in ``config/`` (``half_gvw``, ``empty``) or a YAML path.
    Empty: the ``vehicle`` named in the observer configuration.
``observer_config`` (str, ``observer``)
    Observer tuning: name in ``config/`` or a YAML path. Empty: the core's built-in defaults.
``rate`` (float, 100.0 Hz)
    Observer step rate. The step timer runs on the node clock, so under ``use_sim_time`` it steps
    in simulation time, driven by ``/clock``.
``trigger`` (str, ``timer``)
    ``timer``: step at ``rate`` with frame time = now. ``imu``: step on every IMU message with
    frame time = its stamp (lowest latency; bag replay reproduces the recorded step times); the
    ``rate`` timer then only steps when no IMU message came for ``stale_timeout`` so a lost IMU is
    still reported.
``stale_timeout`` (float, 0.1 s)
    An input whose newest sample is older than this is reported STALE on ``/diagnostics`` and on
    the warning status. (The observer core has its own, stricter ``max_age`` for using a value.)
``diagnostics_period`` (float, 1.0 s)
    Period of ``/diagnostics`` (wall clock, so it keeps coming when simulation time stops); a
    change of an input's level is published at once.

Never crashes on bad messages: a message that cannot be interpreted is counted and reported on
``/diagnostics``; non-finite values go to the observer, which flags them; an unexpected exception
in a callback is counted and logged. When the clock jumps back by more than ``max_gap`` (a bag
loop, a simulation restart) the observer is reset.
"""
from __future__ import annotations

import math
import sys
from collections import Counter
from typing import Any, Callable, Sequence

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState

from jackknife_ros import ros_messages as rm
from jackknife_ros.nodes.plumbing import choice, declare, positive, run
from jackknife_ros.observer.config import ObserverConfig, load_observer_config
from jackknife_ros.observer.ekf import HitchObserver
from jackknife_ros.observer.output import ObserverOutput, ObserverStatus
from jackknife_ros.observer.sensor_assembly import InputMonitor, Level, MessageError
from jackknife_ros.vehicle.params import load_vehicle

NODE_NAME = 'ekf_observer'
TRIGGERS = ('timer', 'imu')


class EkfObserverNode(Node):
    """The observer node. ``kwargs`` go to :class:`rclpy.node.Node` (``context``,
    ``parameter_overrides``, ...). :raises ConfigError, NodeConfigError: bad parameters."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        vehicle = declare(self, 'vehicle', 'half_gvw', 'vehicle name in config/ or YAML path')
        cfg_name = declare(self, 'observer_config', 'observer',
                           'observer tuning name in config/ or YAML path; empty = built-in defaults')
        self.rate = positive('rate', declare(self, 'rate', 100.0, 'observer step rate, Hz'))
        self.trigger = choice('trigger', declare(self, 'trigger', 'timer',
                                                 'timer (fixed rate) or imu (step per IMU message)'),
                              TRIGGERS)
        stale_timeout = positive('stale_timeout', declare(
            self, 'stale_timeout', 0.1, 'input older than this is reported stale, s'))
        diag_period = positive('diagnostics_period', declare(
            self, 'diagnostics_period', 1.0, '/diagnostics period, s (wall clock)'))

        self.config: ObserverConfig = load_observer_config(cfg_name) if cfg_name else ObserverConfig()
        self.vehicle = load_vehicle(vehicle or self.config.vehicle)
        self.observer = HitchObserver(self.vehicle, self.config)
        self.monitor = InputMonitor(stale_timeout, self.config.future_tolerance)

        self.hitch_pub = self.create_publisher(JointState, rm.HITCH_TOPIC, rm.HITCH_QOS)
        self.warning_pub = self.create_publisher(rm.DiagnosticArray, rm.WARNING_TOPIC, rm.WARNING_QOS)
        self.diag_pub = self.create_publisher(rm.DiagnosticArray, rm.DIAGNOSTICS_TOPIC, rm.DIAGNOSTICS_QOS)
        self.create_subscription(Imu, rm.IMU_TOPIC, self._guard(self._on_imu), rm.SENSOR_QOS)
        self.create_subscription(JointState, rm.STEERING_TOPIC, self._guard(self._on_steering),
                                 rm.SENSOR_QOS)
        self.create_subscription(JointState, rm.WHEEL_SPEEDS_TOPIC, self._guard(self._on_wheels),
                                 rm.SENSOR_QOS)
        self.step_timer = self.create_timer(1.0 / self.rate, self._guard(self._on_timer))
        self.diag_timer = self.create_timer(diag_period, self._guard(self.publish_diagnostics),
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))

        self.last_output: ObserverOutput | None = None
        self.steps = 0
        self.counts: Counter[str] = Counter()   # out_of_order, clock_reset, callback_error, ...
        self._seen_status = 0                   # ObserverStatus bits since the last /diagnostics
        self._seen_faults: dict[str, Any] = {}  # channel -> newest FaultRecord since then
        self._errors_reported = 0
        self._t_last = math.nan
        self._levels: dict[str, Level] = {}
        self.get_logger().info(
            f'observing {self.vehicle.name} with {self.config.source}, {self.rate:g} Hz, '
            f'trigger={self.trigger}')

    # -- callbacks ---------------------------------------------------------------------------
    def _guard(self, fn: Callable[..., None]) -> Callable[..., None]:
        """Wrap a callback so that no exception reaches the executor (counted and logged)."""
        def wrapped(*args: Any) -> None:
            try:
                fn(*args)
            except Exception as exc:  # noqa: BLE001 - a bad message must not stop the node
                self.counts['callback_error'] += 1
                self.get_logger().error(f'{fn.__name__} failed: {type(exc).__name__}: {exc}',
                                        throttle_duration_sec=1.0)
        wrapped.__name__ = fn.__name__
        return wrapped

    def _on_imu(self, msg: Imu) -> None:
        sample = rm.parse_imu(msg)
        self.monitor.accept(sample)
        if self.trigger == 'imu':
            self.step(sample.stamp)

    def _on_steering(self, msg: JointState) -> None:
        try:
            self.monitor.accept(rm.parse_steering(msg))
        except MessageError as exc:
            self.monitor.reject('steering', str(exc))

    def _on_wheels(self, msg: JointState) -> None:
        try:
            self.monitor.accept(rm.parse_wheel_speeds(msg))
        except MessageError as exc:
            self.monitor.reject('wheel_speeds', str(exc))

    def _on_timer(self) -> None:
        now = self._now()
        if self.trigger == 'timer':
            self.step(now)
        elif not now - self._t_last <= self.monitor.stale_timeout:
            # IMU-triggered, but no IMU for a while: step anyway so the loss is published.
            self.step(now)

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
        self.hitch_pub.publish(rm.hitch_message(out))
        self.warning_pub.publish(rm.warning_message(out, stale, hardware_id=self.vehicle.name))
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
    """Console entry point (``ros2 run jackknife_ros ekf_observer --ros-args ...``)."""
    return run(EkfObserverNode, args)


if __name__ == '__main__':
    sys.exit(main())

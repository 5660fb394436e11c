"""``stability_controller`` node: the jackknife warning acts through the brakes over CAN.

A thin shell around :class:`jackknife_ros.mitigation.controller.StabilityController` (the one
implementation the in-process simulator and the studies run): on every ``/jackknife/hitch``
message it assembles the controller's inputs from the newest messages — the observer's estimate and
``/jackknife/warning`` (level, cause, mode), the sensor topics the observer reads (wheel speeds,
accelerometer, hand wheel, brake status: EBC1 pedal position and ABS states) and, optional,
``/brakes/state`` (chamber pressures per axle group) — steps the controller, and sends its frames:
the axle-group intervention (proprietary A) and the XBR (PGN 1024), both to the tractor brakes 0x0B,
every 20 ms while it intervenes, one all-off pair when it ends (spec ``can.md`` "Stability intervention"). Its source
address is :data:`~jackknife_ros.can.ids.SA_STABILITY` (0xFD, in the DBC).

Subscribes ``/jackknife/hitch``, ``/jackknife/warning``, ``/vehicle/imu``, ``/vehicle/steering``,
``/vehicle/wheel_speeds``, ``/vehicle/brake_status``, ``/brakes/state``.
Publishes ``/diagnostics``: the controller (active or not, cause, per-group mode and allowed
fraction, the XBR's deceleration demand, frames sent, send errors) and its inputs' health.
CAN: ``virtual`` (one process),
``udp_multicast`` (across processes), ``socketcan`` (``vcan0`` or a real bus; not on the build
machines).

Parameters: :class:`StabilityControllerParameters` (the README's parameter table); ``enabled`` and
``diagnostics_period`` may be changed at run time (disabled: the estimators run, nothing is sent
after the all-off frame).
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
from jackknife_ros.can.ids import SA_STABILITY
from jackknife_ros.can.transport import CanEndpoint
from jackknife_ros.common.config import setting
from jackknife_ros.mitigation.config import load_stability_config
from jackknife_ros.mitigation.controller import StabilityController, controller_inputs
from jackknife_ros.mitigation.estimation import GROUP_ORDER, group_pressures
from jackknife_ros.nodes.plumbing import (
    QUIET_PUBLISHER,
    QUIET_SUBSCRIPTION,
    CanParameters,
    declare_parameters,
    guarded,
    run,
)
from jackknife_ros.observer.sensor_assembly import InputMonitor, Level, MessageError
from jackknife_ros.observer.sensor_frame import HUB_NAMES
from jackknife_ros.vehicle.params import load_vehicle

NODE_NAME = 'stability_controller'
BRAKE_STATE_TOPIC = '/brakes/state'
_GROUP_NAMES = tuple(g.name.lower() for g in GROUP_ORDER)


@dataclass(frozen=True)
class StabilityControllerParameters(CanParameters):
    """Parameters of the ``stability_controller`` node."""

    vehicle: str = setting('half_gvw', '', 'vehicle the controller assumes: name in config/ or a YAML path',
                           allow_empty=False)
    stability_config: str = setting('stability', '', 'controller tuning: name in config/ or a YAML path',
                                    allow_empty=False)
    enabled: bool = setting(True, '', 'false: estimate only, send no intervention', read_only=False)
    stale_timeout: float = setting(0.1, 's', 'a sensor input older than this is reported STALE', gt=0, le=60)
    diagnostics_period: float = setting(1.0, 's', '/diagnostics period (wall clock)', gt=0, le=3600,
                                        read_only=False)


class StabilityControllerNode(Node):
    """The stability controller node (see the module docstring). ``kwargs`` go to
    :class:`rclpy.node.Node`. :raises ConfigError, NodeConfigError, CanBusError: bad parameters or
    no bus."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        p = declare_parameters(self, StabilityControllerParameters, self._apply_parameters)
        self.vehicle = load_vehicle(p.vehicle)
        self.controller = StabilityController(self.vehicle, load_stability_config(p.stability_config))
        self.controller.armed = p.enabled
        self.monitor = InputMonitor(p.stale_timeout)
        self.counts: Counter[str] = Counter()
        self._warning: rm.WarningReport | None = None
        self._pressures = (math.nan, math.nan, math.nan)
        self._logged_active = False

        self.diag_pub = self.create_publisher(rm.DiagnosticArray, rm.DIAGNOSTICS_TOPIC, rm.DIAGNOSTICS_QOS,
                                              event_callbacks=QUIET_PUBLISHER)
        def subscribe(msg_type: Any, topic: str, callback: Callable[[Any], None], qos: Any) -> None:
            self.create_subscription(msg_type, topic, self._guard(callback), qos, event_callbacks=QUIET_SUBSCRIPTION)
        subscribe(JointState, rm.HITCH_TOPIC, self._on_hitch, rm.HITCH_QOS)
        subscribe(rm.DiagnosticArray, rm.WARNING_TOPIC, self._on_warning, rm.WARNING_QOS)
        subscribe(Imu, rm.IMU_TOPIC, self._on_imu, rm.SENSOR_INPUT_QOS)
        for topic, name, parse in ((rm.STEERING_TOPIC, 'steering', sm.parse_steering),
                                   (rm.WHEEL_SPEEDS_TOPIC, 'wheel_speeds', sm.parse_wheel_speeds),
                                   (rm.BRAKE_STATUS_TOPIC, 'brake_status', sm.parse_brake_status)):
            subscribe(JointState, topic, self._sensor(name, parse), rm.SENSOR_INPUT_QOS)
        subscribe(JointState, BRAKE_STATE_TOPIC, self._on_brake_state, rm.HITCH_QOS)
        # The node only sends: received frames are not read (no notifier work on virtual).
        self.endpoint = CanEndpoint(p.can_interface, p.can_channel or None, own_addresses=(SA_STABILITY,),
                                    on_message=lambda _msg: None, **p.bus_kwargs())
        self.interface = p.can_interface
        self.diag_timer = self.create_timer(p.diagnostics_period, self._guard(self.publish_diagnostics),
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'stability controller for {self.vehicle.name} ({p.stability_config}), '
                               f'CAN {self.interface} {self.endpoint.bus.channel_info}, '
                               f'{"enabled" if p.enabled else "disabled"}')

    def _apply_parameters(self, p: StabilityControllerParameters) -> None:
        self.controller.armed = p.enabled
        self.diag_timer.timer_period_ns = int(round(1e9 * p.diagnostics_period))

    # -- callbacks ---------------------------------------------------------------------------
    def _guard(self, fn: Callable[..., None]) -> Callable[..., None]:
        return guarded(self, self.counts, fn)

    def _on_imu(self, msg: Imu) -> None:
        self.monitor.accept(sm.parse_imu(msg))

    def _sensor(self, name: str, parse: Callable[[JointState], Any]) -> Callable[[JointState], None]:
        def on_message(msg: JointState) -> None:
            try:
                self.monitor.accept(parse(msg))
            except MessageError as exc:
                self.monitor.reject(name, str(exc))
        return on_message

    def _on_warning(self, msg: rm.DiagnosticArray) -> None:
        try:
            self._warning = rm.parse_warning(msg)
        except MessageError as exc:
            self._bad_message('warning', exc)

    def _bad_message(self, what: str, exc: Exception) -> None:
        self.counts[f'bad_{what}'] += 1
        self.get_logger().warn(f'{what}: {exc}', throttle_duration_sec=1.0)

    def _on_brake_state(self, msg: JointState) -> None:
        idx = {n: i for i, n in enumerate(msg.name)}
        if not all(h in idx for h in HUB_NAMES) or len(msg.position) != len(msg.name):
            self._bad_message('brake_state', MessageError(f'the ten hub joints expected, got {list(msg.name)}'))
            return
        self._pressures = group_pressures([msg.position[idx[h]] for h in HUB_NAMES])

    def _on_hitch(self, msg: JointState) -> None:
        try:
            est = rm.parse_hitch(msg)
        except MessageError as exc:
            self._bad_message('hitch', exc)
            return
        self.step(est.t, est.hitch_angle, est.hitch_rate)

    # -- the step ----------------------------------------------------------------------------
    def step(self, t: float, hitch_angle: float, hitch_rate: float) -> None:
        """One controller step at the estimate's time ``t`` (s); sends what is due."""
        w = self._warning
        if w is None or not math.isfinite(t) or abs(w.t - t) > self.monitor.stale_timeout:
            self.counts['no_current_warning'] += 1
            warning, cause, mode, disarm = None, None, 'uninitialised', 'no current /jackknife/warning'
        else:
            warning, cause, mode = w.warning, w.values.get('cause') or None, w.mode
            disarm = w.values.get('disarm_reason', '')
        frame = self.monitor.frame(t)
        inp = controller_inputs(frame, hitch_angle, hitch_rate, mode, disarm, warning, cause, self._pressures,
                                self.vehicle.steering_ratio, self.controller.config)
        dec = self.controller.step(inp)
        frames = self.controller.frames(t)
        if frames:
            self.endpoint.send(frames)
            self.counts['frames_sent'] += len(frames)
        if dec.active != self._logged_active:
            self._logged_active = dec.active
            self.get_logger().info(f'{"intervening: " + dec.cause.value if dec.active else "intervention ended"} '
                                   f'at t={t:.2f} s')
            self.publish_diagnostics()

    # -- diagnostics ---------------------------------------------------------------------------
    def publish_diagnostics(self) -> None:
        now = self.get_clock().now().nanoseconds * 1e-9
        ctl = self.controller
        dec = ctl.last
        values: dict[str, Any] = {'armed': ctl.armed, **dict(sorted(self.counts.items())),
                                  'send_errors': sum(self.endpoint.stats.send_errors.values()),
                                  'interface': f'{self.interface} {self.endpoint.bus.channel_info}'}
        for name, ch in zip(_GROUP_NAMES, ctl.channels):
            values[f'{name}_mode'] = ch.mode.name.lower()
            values[f'{name}_fraction'] = ch.fraction
        if dec is None:
            level, text = Level.STALE, 'no hitch estimate received yet'
        elif dec.active:
            values['cause'] = dec.cause.value
            values['xbr_deceleration_m_s2'] = -dec.xbr.acceleration_demand if dec.xbr is not None else 0.0
            level, text = Level.WARN, f'intervening ({dec.cause.value})'
        elif self.counts['callback_error']:
            level, text = Level.ERROR, 'callback errors (see the log)'
        else:
            level, text = Level.OK, 'standing by' if ctl.armed else 'disabled (estimating only)'
        statuses = [rm.diagnostic_status(f'{NODE_NAME}: controller', level, text, values)]
        statuses += [rm.diagnostic_status(f'{NODE_NAME}: {r.name} input', r.level, r.message, r.values)
                     for r in self.monitor.reports(now)]
        self.diag_pub.publish(rm.diagnostic_array(now, statuses))

    def destroy_node(self) -> None:
        self.endpoint.close()
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point (``ros2 run jackknife_ros stability_controller --ros-args ...``)."""
    return run(StabilityControllerNode, args)


if __name__ == '__main__':
    sys.exit(main())

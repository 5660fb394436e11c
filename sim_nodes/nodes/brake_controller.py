"""``brake_controller`` node: the rig's air brakes and both ABS ECUs on the CAN bus.

A shell around :class:`sim_nodes.brakes.system.BrakeSystem` and the brake end of
:mod:`sim_nodes.can_link`: each brake-demand frame from the plant (0xFC) advances the brake system
one 10 ms period (ten 1 ms steps, inputs held) and is answered with the applied-brake frames and
the two modulator-command frames carrying the demand's counter. The node also broadcasts what a
real brake controller would, on the brake system's clock: EBC1 (100 ms), HRW from both ECUs
(20 ms), the per-channel ABS status frames (20 ms), EBC3 (100 ms) and DM1 from both ECUs (1 s).

Publishes
    ``/brakes/state`` ``sensor_msgs/JointState``, once per period while it has a subscriber, stamped with the brake system's
    time (s since its start; equal to simulation time while no demand is lost). Ten joints
    ``L1 R1 … L5 R5`` (hub order of the plant):

    * ``position`` = brake chamber pressure, **Pa** (gauge), at the end of the period;
    * ``velocity`` = ABS slip estimate of the hub's sensed wheel (κ, dimensionless, negative when
      braking; ``nan`` for hubs without a sensor — L3 R3 L5 R5 — or before the ECU has a
      reference speed);
    * ``effort`` = applied brake torque, **N·m** (magnitude, period mean: what the plant applies).

    Then, with ``stability_requests`` on, three joints ``steer_group``, ``drive_group``,
    ``trailer_group``: the stability arbitration of the period (:mod:`sim_nodes.brakes.arbitration`)
    — ``position`` = the pressure the axle group is allowed, **Pa** (``inf``: the driver's demand),
    ``velocity`` = the applied request's mode (0 none, 1 limit, 2 release), ``effort`` = the pressure
    a valid XBR asks, Pa (0: none).
    ``/diagnostics`` every ``diagnostics_period`` (wall s) and when an ECU's ABS activity or
    faults change: one status per ECU (mode on/slow/off, channels in an ABS cycle, modulator modes,
    failed channels, active faults as SPN/FMI), one for the CAN link (frames decoded, problems
    by reason, stale plant frames, seconds since the last brake demand) and, with
    ``stability_requests``, one for the stability arbitration (source driver / intervention, group
    modes and limits, each request frame's state and reason, its DM1 codes; also sent when the
    arbitration's source or codes change). The tractor ECU's DM1 carries a refused or timed-out
    request (SPN 2920 XBR, 520192 axle groups; FMI 19 refused, 9 timeout).

A demand is answered where its frame is taken, under the node's lock: demand in, brake steps,
answer out (one datagram on udp_multicast), ``/brakes/state`` published. On ``udp_multicast`` and
``socketcan`` that is the endpoint's receive thread — no hand-over to the executor, whose thread
only serves the diagnostics timer; on ``virtual`` (one process) the endpoint has no thread and the
demand is answered within the plant's send. The compiled brake kernels are loaded
(or compiled) while the node is built, before the bus is opened, so the first demand is answered at
full speed; the first ``/diagnostics`` message says the node is up.

Parameters: :class:`BrakeControllerParameters` (the README's parameter table);
``diagnostics_period`` and ``demand_timeout`` may be changed at run time.
"""
from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Sequence

import can
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from jackknife_ros import ros_messages as rm
from jackknife_ros.can.ids import HUBS
from jackknife_ros.common.config import setting
from jackknife_ros.nodes.plumbing import QUIET_PUBLISHER, CanNode, CanParameters, declare_parameters, listened, run
from jackknife_ros.observer.sensor_assembly import Level
from jackknife_ros.vehicle.params import load_vehicle
from sim_nodes.brakes.abs_controller import ABS_MODES
from sim_nodes.brakes.arbitration import GROUP_NAMES
from sim_nodes.brakes.config import load_brake_config
from sim_nodes.brakes.system import CHANNEL_NAMES, SENSED_HUBS, BrakeSystem
from sim_nodes.can_link import BRAKE_SOURCES, BrakeLink, BrakeReporter
from sim_nodes.nodes.bus import open_endpoint
from sim_nodes.warmup import warm_brakes

NODE_NAME = 'brake_controller'
BRAKE_STATE_TOPIC = '/brakes/state'
PERIOD = 0.01      # s, control period the plant's demands arrive at
SUBSTEPS = 10      # brake steps of 1 ms per period
_MODE_NAMES = {1: 'build', 0: 'hold', -1: 'dump', -2: 'fault'}
_GROUP_MODE_CODE = {'none': 0, 'limit': 1, 'release': 2}


@dataclass(frozen=True)
class BrakeControllerParameters(CanParameters):
    """Parameters of the ``brake_controller`` node."""

    brakes: str = setting('air_drum', '', 'brake configuration in brakes.yaml (air_drum, ecbs_disc) or a YAML '
                          'path', allow_empty=False)
    tractor_abs: str = setting('on', '', 'tractor ABS ECU mode', choices=ABS_MODES)
    trailer_abs: str = setting('on', '', 'trailer ABS ECU mode', choices=ABS_MODES)
    vehicle: str = setting('half_gvw', '', 'vehicle name in config/ or a YAML path', allow_empty=False)
    diagnostics_period: float = setting(1.0, 's', '/diagnostics period (wall clock)', gt=0, le=3600,
                                        read_only=False)
    demand_timeout: float = setting(3 * PERIOD, 's', 'wall time without a brake demand before the link is '
                                    'reported stale', gt=0, le=60, read_only=False)
    stability_requests: bool = setting(True, '', 'arbitrate XBR and axle-group requests of the stability '
                                       'controller (0xFD) against the driver')


class BrakeControllerNode(CanNode):
    """The brake node (see the module docstring). ``kwargs`` go to :class:`rclpy.node.Node`.

    :raises ConfigError, NodeConfigError, CanBusError: bad parameters or no bus.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        p = declare_parameters(self, BrakeControllerParameters, self._apply_parameters)
        self.tractor_abs, self.trailer_abs = p.tractor_abs, p.trailer_abs
        self.demand_timeout = p.demand_timeout

        self.vehicle = load_vehicle(p.vehicle)
        self.config = load_brake_config(p.brakes)
        self.brakes = BrakeSystem(self.config, self.vehicle, self.tractor_abs, self.trailer_abs,
                                  PERIOD / SUBSTEPS)
        warm_brakes(self.config, self.vehicle, self.tractor_abs, self.trailer_abs, PERIOD / SUBSTEPS)
        self.arbitration = self.brakes.accept_interventions() if p.stability_requests else None
        r = self.vehicle.tires.rolling_radius
        self.link = BrakeLink(self.brakes, r, SUBSTEPS)
        self.reporter = BrakeReporter(self.brakes, self.link, self.tractor_abs, self.trailer_abs)

        self.state_pub = self.create_publisher(JointState, BRAKE_STATE_TOPIC, rm.HITCH_QOS,
                                               event_callbacks=QUIET_PUBLISHER)
        self.diag_pub = self.create_publisher(rm.DiagnosticArray, rm.DIAGNOSTICS_TOPIC, rm.DIAGNOSTICS_QOS,
                                              event_callbacks=QUIET_PUBLISHER)
        # The link, the brake system and the reporter are shared by the receive thread and the
        # diagnostics timer.
        self._lock = threading.RLock()
        self._last_demand_wall = math.nan
        self._signature: tuple = ()
        self.endpoint = open_endpoint(self, p.can_interface, p.can_channel, p.can_port, BRAKE_SOURCES, self._on_can,
                                      p.can_batch,
                                      answer_in_sender=True)
        self.interface = p.can_interface
        self.diag_timer = self.create_timer(p.diagnostics_period, self.publish_diagnostics,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f'{self.config.name} brakes on {self.vehicle.name}, tractor ABS {self.tractor_abs}, trailer '
            f'ABS {self.trailer_abs}; CAN {self.interface} {self.endpoint.bus.channel_info}')

    def _apply_parameters(self, p: BrakeControllerParameters) -> None:
        """A run-time change of ``demand_timeout`` or ``diagnostics_period``."""
        self.demand_timeout = p.demand_timeout
        self.diag_timer.timer_period_ns = int(round(1e9 * p.diagnostics_period))

    # -- CAN ---------------------------------------------------------------------------------
    def _on_can(self, msg: can.Message) -> None:
        """Receive thread or executor: a brake demand runs the period and is answered at once."""
        if not self.context.ok():
            return              # shutting down: nothing to publish to
        with self._lock:
            answer = self.link.on_frame(msg, self.brakes.time)
            if not answer:
                return
            self._last_demand_wall = time.monotonic()
            # The reporter runs on the period's start time, so its groups start at t = 0.
            self.endpoint.send(answer + self.reporter.due(self.brakes.time - PERIOD))
            if listened(self.state_pub):
                self.state_pub.publish(self.state_message())
            sig = self._ecu_signature()
            if sig != self._signature:
                self._signature = sig
                self.publish_diagnostics()

    # -- outputs -----------------------------------------------------------------------------
    def state_message(self) -> JointState:
        """``/brakes/state`` for the last period (layout: module docstring)."""
        b = self.brakes
        slip = [math.nan] * len(HUBS)
        for i, h in enumerate(SENSED_HUBS):
            slip[h] = float(b.slip[i])
        names, position = list(HUBS), [float(x) for x in b.chamber_pressure]
        effort = [float(x) for x in self.link.mean_torque]
        if self.arbitration is not None:
            st = self.arbitration.state
            names += [f'{g}_group' for g in GROUP_NAMES]
            position += [float(x) for x in st.group_limit]
            slip += [float(_GROUP_MODE_CODE[m]) for m in st.group_mode]
            effort += [float(st.xbr_pressure)] * len(GROUP_NAMES)
        return JointState(header=Header(stamp=rm.to_time_msg(b.time), frame_id=''), name=names,
                          position=position, velocity=slip, effort=effort)

    def _ecu_signature(self) -> tuple:
        b = self.brakes
        arb = (self.arbitration.state.source, self.arbitration.state.dtcs) if self.arbitration is not None else ()
        return (tuple(bool(a) for a in b.abs_active), tuple(bool(f) for f in b.channel_failed),
                tuple((f.spn, f.fmi, f.active) for f in b.faults), arb)

    def _arbitration_status(self) -> rm.DiagnosticStatus:
        st = self.arbitration.state
        counts = self.arbitration.receiver.counts
        values = {'source': st.source, 'driver_demand_pa': st.driver_demand, 'demand_pa': st.demand,
                  'xbr_pressure_pa': st.xbr_pressure,
                  **{f'{g}_mode': m for g, m in zip(GROUP_NAMES, st.group_mode)},
                  **{f'{g}_limit_pa': x for g, x in zip(GROUP_NAMES, st.group_limit)},
                  **{f'request_{k}': v for k, v in sorted(st.reasons.items())},
                  'dm1': ' '.join(f'SPN{d.spn}/FMI{d.fmi}' for d in st.dtcs),
                  **{f'frames_{k}': v for k, v in sorted(counts.items())}}
        if st.dtcs:
            level = Level.WARN
            text = ('driver demand: stability request ignored (' +
                    '; '.join(f'{k} {v}' for k, v in sorted(st.reasons.items()) if 'rejected' in v or 'timeout' in v) + ')')
        elif st.intervening:
            level, text = Level.OK, 'stability intervention: ' + ', '.join(
                f'{g} {m}' for g, m in zip(GROUP_NAMES, st.group_mode) if m != 'none') + \
                (f', XBR {st.xbr_pressure / 1e3:.0f} kPa' if st.xbr_pressure > 0 else '')
        else:
            level, text = Level.OK, 'driver demand (no stability request)'
        return rm.diagnostic_status(f'{NODE_NAME}: stability arbitration', level, text, values)

    def _ecu_status(self, which: str, ecu: Any, channels: slice, mode: str) -> rm.DiagnosticStatus:
        b = self.brakes
        names = CHANNEL_NAMES[channels]
        active = [n for n, a in zip(names, b.abs_active[channels]) if a]
        failed = [n for n, f in zip(names, b.channel_failed[channels]) if f]
        faults = [f for f in ecu.faults if f.active]
        values = {'mode': mode, 'abs_active': ','.join(active),
                  'modulator_modes': ' '.join(f'{n}:{_MODE_NAMES.get(int(m), "?")}'
                                              for n, m in zip(names, b.modulator_mode[channels])),
                  'failed_channels': ','.join(failed),
                  'faults': ' '.join(f'SPN{f.spn}/FMI{f.fmi}' for f in faults),
                  'reference_speed_m_s': ecu.reference_speed, 'source_address': ecu.params.source_address}
        if failed or faults:
            level = Level.ERROR if failed else Level.WARN
            text = f'faults: {values["faults"] or "-"}; failed channels: {values["failed_channels"] or "-"}'
        elif mode == 'off':
            level, text = Level.WARN, 'ABS off (brakes without anti-lock)'
        elif active:
            level, text = Level.OK, f'ABS cycling on {values["abs_active"]}'
        else:
            level, text = Level.OK, f'ABS {mode}, standing by'
        return rm.diagnostic_status(f'{NODE_NAME}: {which} ABS', level, text, values)

    def publish_diagnostics(self) -> None:
        with self._lock:
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        b = self.brakes
        statuses = [self._ecu_status('tractor', b.tractor_abs, slice(0, 4), self.tractor_abs),
                    self._ecu_status('trailer', b.trailer_abs, slice(4, 6), self.trailer_abs)]
        summary = self.link.summary()
        since = time.monotonic() - self._last_demand_wall
        stale = self.link.stale(b.time)
        problems = sum(summary['problems'].values())
        # Level and text from the first condition that holds: the shape of every diagnostic report
        # (alike by design; the conditions are this node's own).
        if not math.isfinite(since):
            level, text = Level.STALE, 'no brake demand received yet'
        elif since > self.demand_timeout:
            level, text = Level.STALE, f'no brake demand for {since:.2f} s'
        elif stale:
            level, text = Level.WARN, f'plant frames stale: {", ".join(stale)}'
        elif problems:
            level, text = Level.WARN, f'{problems} frame problems'
        else:
            level, text = Level.OK, 'plant frames valid'
        st = self.endpoint.stats
        values = {'t_s': b.time, 'periods': self.link.counts['periods'],
                  's_since_demand': since, 'stale': ','.join(stale),
                  **{f'problem_{k}': v for k, v in sorted(summary['problems'].items())},
                  **{f'timeouts_{k}': v for k, v in sorted(summary['timeouts'].items())},
                  **{f'held_{k}': v for k, v in sorted(summary['counts'].items()) if k != 'periods'},
                  'sent': st.sent, 'received': st.received, 'send_errors': sum(st.send_errors.values()),
                  'interface': f'{self.interface} {self.endpoint.bus.channel_info}'}
        statuses.append(rm.diagnostic_status(f'{NODE_NAME}: CAN link', level, text, values))
        if self.arbitration is not None:
            statuses.append(self._arbitration_status())
        self.diag_pub.publish(rm.diagnostic_array(b.time, statuses))



def main(args: Sequence[str] | None = None) -> int:
    """Console entry point (``ros2 run jackknife_ros brake_controller --ros-args ...``)."""
    return run(BrakeControllerNode, args)


if __name__ == '__main__':
    sys.exit(main())

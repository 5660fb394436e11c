"""The stability controller inside the in-process simulator: an intervention of
:mod:`sim_nodes.interventions` (``jackknife sim --mitigation on``, the mitigation study,
``jackknife no-return --intervention stability``).

The same pieces as the ROS graph, without ROS: the hitch observer steps on every sensor frame (the
``ekf_observer`` node), the :class:`~jackknife_ros.mitigation.controller.StabilityController` on its
output and the frame's wheel speeds and accelerometer (the ``stability_controller`` node), and its
CAN frames go to the brake system's :class:`~sim_nodes.brakes.arbitration.BrakeArbitration` through
the strict receiver (the ``brake_controller`` node). A frame decided on the sensor sample of period
k reaches the brakes at the start of period k+1, as on the bus (observer, controller and bus take
one period). The driver's command is never changed: the intervention acts through the brakes only.

Before ``t_on`` the observer and the controller's estimators run but the controller is disarmed
(no frame is sent), so a copy armed later starts from the same estimates.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import can
import numpy as np

from jackknife_ros.mitigation.config import StabilityConfig
from jackknife_ros.mitigation.controller import StabilityController, controller_inputs
from jackknife_ros.mitigation.estimation import group_pressures
from jackknife_ros.observer.config import ObserverConfig, load_observer_config
from jackknife_ros.observer.ekf import HitchObserver
from jackknife_ros.vehicle.params import VehicleParams, load_vehicle

if TYPE_CHECKING:
    from sim_nodes.brakes.arbitration import BrakeArbitration
    from sim_nodes.brakes.system import BrakeSystem
    from sim_nodes.simulation import PeriodCommand, ScenarioRun

#: Per-period series the intervention records (100 Hz): modes 0 none / 1 limit / 2 release.
SERIES = ('t', 'steer_mode', 'drive_mode', 'trailer_mode', 'steer_fraction', 'drive_fraction',
          'trailer_fraction', 'steer_slip', 'drive_slip', 'trailer_slip', 'reference_speed',
          'hitch_estimate', 'hitch_rate_estimate')
GROUP_NAMES = ('steer', 'drive', 'trailer')


class StabilityIntervention:
    """Axle-selective stability braking over the simulated CAN (observer + stability controller).

    :param vehicle: the vehicle observer and controller assume (default: the scenario's nominal
        vehicle — the real one may differ, e.g. a Monte-Carlo payload).
    :param friction: the μ the observer assumes (default: the scenario's nominal μ).
    :param config: controller tuning; ``observer_config``: observer tuning.
    :param t_on: s from which the controller is armed (``inf``: never, as a family builds it).
    """

    def __init__(self, vehicle: VehicleParams | None = None, friction: float | None = None,
                 config: StabilityConfig | None = None, observer_config: ObserverConfig | None = None,
                 t_on: float = math.inf) -> None:
        self._vehicle, self._friction = vehicle, friction
        self.config = config or StabilityConfig()
        self._observer_config = observer_config
        self.t_on = t_on
        self.controller: StabilityController | None = None
        self.arbitration: BrakeArbitration | None = None
        self._rec: dict[str, list[float]] = {k: [] for k in SERIES}
        self._pending: list[can.Message] = []

    def _attach(self, run: 'ScenarioRun', brakes: 'BrakeSystem') -> None:
        sc = run.scenario
        vehicle = self._vehicle or load_vehicle(sc.vehicle)
        self.arbitration = brakes.accept_interventions()
        self.observer = HitchObserver(vehicle, self._observer_config or load_observer_config())
        self.observer.set_friction(self._friction if self._friction is not None else sc.road.mu)
        self.controller = StabilityController(vehicle, self.config)
        self._ratio = vehicle.steering_ratio
        self._period = run.cfg.driver_period

    def __call__(self, run: 'ScenarioRun', brakes: 'BrakeSystem', command: 'PeriodCommand') -> 'PeriodCommand':
        """One driver period: deliver last period's frames, observe, decide, queue this period's. The
        driver's demand is read from the sensor frame (EBC1 pedal position), as on the bus."""
        if self.controller is None:
            self._attach(run, brakes)
        now = brakes.time
        for msg in self._pending:
            self.arbitration.receive(msg, now)
        frame = run.frame
        out = self.observer.step(frame)
        ctl = self.controller
        ctl.armed = frame.t >= self.t_on - 1e-9
        inp = controller_inputs(frame, out.hitch_angle, out.hitch_rate, out.mode, out.disarm_reason, out.warning,
                                out.cause, group_pressures(brakes.chamber_pressure), self._ratio, ctl.config)
        dec = ctl.step(inp)
        self._pending = ctl.frames(frame.t)
        rec = self._rec
        rec['t'].append(frame.t)
        for ch, name in zip(ctl.channels, GROUP_NAMES):
            sent = dec.intervention.command(ch.group).mode if dec.intervention is not None else 0
            rec[f'{name}_mode'].append(float(int(sent)))
            rec[f'{name}_fraction'].append(ch.fraction)
            rec[f'{name}_slip'].append(dec.slips.of(ch.group))
        rec['reference_speed'].append(dec.slips.speed)
        rec['hitch_estimate'].append(out.hitch_angle)
        rec['hitch_rate_estimate'].append(out.hitch_rate)
        return command

    @property
    def series(self) -> dict[str, np.ndarray]:
        """The recorded per-period series (see :data:`SERIES`)."""
        return {k: np.asarray(v, dtype=float) for k, v in self._rec.items()}

    def report(self) -> dict[str, Any]:
        """JSON-able account of what the intervention did in the run."""
        ctl, arb = self.controller, self.arbitration
        if ctl is None or arb is None:
            return {'intervened': False}
        return {**ctl.log.as_dict(period=self._period), 'brake_periods_limited': arb.periods_intervening,
                'receiver': dict(arb.receiver.counts)}

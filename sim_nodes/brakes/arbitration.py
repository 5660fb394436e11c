"""Brake arbitration of the tractor brake controller: the driver's demand against a stability
intervention received over CAN (spec ``can.md`` "Stability intervention"), per axle group.

Rules, in the order they are applied every brake step:

1. **Only a valid request counts.** :class:`~jackknife_ros.can.intervention_receiver.InterventionReceiver`
   decides validity (checksum, rolling counter, every field in range, a frame at least every three
   cycles). Anything else — never received, withdrawn, timed out, refused — means *no request*:
   the driver's demand passes unchanged, and a fault (timeout, refused frame) is reported as a DM1
   trouble code (SPN 2920 XBR, SPN 520192 axle groups; FMI 9 timeout, FMI 19 refused).
2. **Demand** = the driver's reference pressure, raised by a valid XBR only: ``maximum`` mode takes
   the larger of the driver's pressure and the XBR's, ``addition`` mode their sum (at most the
   reservoir). The XBR's acceleration demand becomes a pressure through the brakes' own torque fits
   at the present wheel speed and the vehicle's mass (a feed-forward; the urgency field is not
   used: the brakes follow as fast as their pneumatics do).
3. **Axle-group limits** from a valid axle-group frame, relative to the *driver's* pressure
   (:meth:`~jackknife_ros.can.intervention.AxleGroupCommand.allowed_pressure`): ``none`` leaves
   the group on the demand, ``limit`` allows at most ``allowed_fraction`` of the driver's pressure,
   ``release`` exhausts the group. A limited group therefore never gets more than the driver asked,
   even under an XBR.
4. **ABS below everything**: the limits bound the modulators' targets from above
   (:class:`~sim_nodes.brakes.pneumatics.AirBrakePneumatics` ``hub_cap`` for the tractor's steer
   and drive modulators, ``trailer_line_cap`` on the trailer control line), so both ECUs keep
   holding and dumping every wheel they supervise.

So the brakes never apply more than the driver asked except what a valid XBR asks, and never less
than the driver asked except where a valid axle-group request says so.

The state (:class:`ArbitrationState`) goes on ``/brakes/state`` and ``/diagnostics``. No ROS here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from jackknife_ros.can.groups import Dtc
from jackknife_ros.can.intervention import (
    AXLE_GROUP_HUBS,
    AxleGroup,
    AxleGroupIntervention,
    AxleGroupMode,
    ExternalBrakeRequest,
    XbrControlMode,
)
from jackknife_ros.can.intervention_receiver import InterventionReceiver, Verdict
from sim_nodes.brakes.torque import pressure_coefficients, static_torque_from_coefficients

#: Axle groups in frame order, with their names on ``/brakes/state`` and ``/diagnostics``.
GROUPS = (AxleGroup.STEER, AxleGroup.DRIVE, AxleGroup.TRAILER)
GROUP_NAMES = ('steer', 'drive', 'trailer')
_TRACTOR_GROUP_HUBS = {g: AXLE_GROUP_HUBS[g] for g in (AxleGroup.STEER, AxleGroup.DRIVE)}
#: Pressure grid of the XBR feed-forward (fraction of the reservoir pressure).
_XBR_GRID = np.linspace(0.0, 1.0, 41)


@dataclass(frozen=True, slots=True)
class ArbitrationState:
    """What the arbitration decided for the present control period (Pa, s).

    ``group_mode``: per axle group ``'none' | 'limit' | 'release'`` of the *applied* request;
    ``group_limit``: per group the pressure allowed by the request at the present driver demand
    (``inf``: no limit); ``xbr_pressure``: the pressure a valid XBR asks (0: none);
    ``demand``: what the unlimited groups receive; ``source``: ``'driver'`` when no valid
    request acts, else ``'intervention'``; ``dtcs``: the DM1 trouble codes of request faults;
    ``reasons``: per frame (``XBR``, ``AxleGroupIntervention``) its receiver state and reason.
    """

    t: float
    driver_demand: float
    xbr_pressure: float
    demand: float
    group_mode: tuple[str, str, str]
    group_limit: tuple[float, float, float]
    source: str
    dtcs: tuple[Dtc, ...]
    reasons: dict[str, str]

    @property
    def intervening(self) -> bool:
        return self.source == 'intervention'


class XbrFeedForward:
    """Brake pressure that decelerates the rig by a demanded amount: the inverse of the brakes'
    static torque fits summed over the ten hubs at the present wheel speed, per unit vehicle mass.

    :param hub_coefficients: (10, 3, 3) SI torque-fit coefficients (``BrakeConfig.hub_coefficients``).
    :param limits: the fits' pressure limits.
    :param rolling_radius: m. :param mass: total vehicle mass, kg.
    """

    def __init__(self, hub_coefficients: np.ndarray, limits: Any, rolling_radius: float, mass: float) -> None:
        self._k = np.asarray(hub_coefficients, dtype=float)
        self.limits = limits
        self._r = float(rolling_radius)
        self._m = float(mass)
        self._pressure = _XBR_GRID * limits.reservoir

    def wheel_surface_speed(self, hub_speed: np.ndarray) -> float:
        """The fastest finite wheel's surface speed, m/s (nan without any): under braking the
        wheel closest to the vehicle's speed."""
        w = np.asarray(hub_speed, dtype=float)
        w = w[np.isfinite(w)]
        return float(np.max(np.abs(w))) * self._r if w.size else math.nan

    def pressure(self, deceleration: float, wheel_speed: float) -> float:
        """Pa giving ``deceleration`` (m/s², ≥ 0) at wheel surface speed ``wheel_speed`` (m/s);
        the reservoir pressure when the brakes cannot give that much, 0 for none."""
        if not deceleration > 0.0:
            return 0.0
        lim = self.limits
        v = min(max(abs(wheel_speed), lim.speed_min), lim.speed_max) if math.isfinite(wheel_speed) else lim.speed_min
        c = pressure_coefficients(self._k, np.full(self._k.shape[0], v))
        decel = np.array([static_torque_from_coefficients(p, c, lim).sum() for p in self._pressure])
        decel /= self._r * self._m
        if deceleration >= decel[-1]:
            return float(self._pressure[-1])
        # decel is non-decreasing in pressure (zero up to push-out): interpolate on its rising part.
        k = int(np.searchsorted(decel, deceleration))
        p0, p1, d0, d1 = self._pressure[k - 1], self._pressure[k], decel[k - 1], decel[k]
        return float(p0 + (p1 - p0) * (deceleration - d0) / (d1 - d0))


class BrakeArbitration:
    """Driver demand against a CAN stability request (module docstring), for one brake system.

    :param feed_forward: the XBR pressure map of this rig.
    :param receiver: the strict intervention receiver (default: from the project's DBC).

    The brake system calls :meth:`step` every brake step with the driver's reference pressure; the
    CAN side hands frames to :meth:`receive`. The request is re-read from the receiver once per
    ``period`` (the control period, 10 ms).
    """

    def __init__(self, feed_forward: XbrFeedForward, receiver: InterventionReceiver | None = None,
                 period: float = 0.01) -> None:
        self.feed_forward = feed_forward
        self.receiver = receiver or InterventionReceiver()
        self.period = float(period)
        self.reset()

    def reset(self) -> None:
        self._next_update = -math.inf
        self._groups: AxleGroupIntervention | None = None
        self._xbr: ExternalBrakeRequest | None = None
        self._xbr_pressure = 0.0
        self._capped = False
        self.state = ArbitrationState(0.0, 0.0, 0.0, 0.0, ('none',) * 3, (math.inf,) * 3, 'driver', (), {})
        #: Control periods in which a valid request acted.
        self.periods_intervening = 0

    # -- CAN ---------------------------------------------------------------------------------
    def handles(self, msg: can.Message) -> bool:
        return self.receiver.handles(msg.arbitration_id, msg.is_extended_id)

    def receive(self, msg: can.Message, now: float) -> Verdict | None:
        """Take one intervention frame at brake-system time ``now`` (s); ``None`` if not ours."""
        return self.receiver.receive(msg, now)

    # -- per step ----------------------------------------------------------------------------
    def step(self, now: float, driver_demand: float, hub_speed: np.ndarray, pneumatics: Any) -> float:
        """Apply the request to one brake step; returns the reference pressure (Pa) to feed the
        pneumatics, and sets their ``hub_cap`` / ``trailer_line_cap``.

        ``now``: brake-system time, s; ``driver_demand``: the driver's reference pressure, Pa;
        ``hub_speed``: (10,) hub spin, rad/s (the XBR feed-forward uses the fastest wheel).
        """
        if now >= self._next_update - 1e-12:
            self._update(now, driver_demand, hub_speed)
        demand = driver_demand
        if self._xbr is not None:
            demand = _combine(self._xbr.control_mode, driver_demand, self._xbr_pressure,
                              self.feed_forward.limits.reservoir)
        groups = self._groups
        if groups is None:
            if self._capped:
                pneumatics.hub_cap.fill(math.inf)
                pneumatics.trailer_line_cap = math.inf
                self._capped = False
            return demand
        cap = pneumatics.hub_cap
        for g, hubs in _TRACTOR_GROUP_HUBS.items():
            c = _cap(groups, g, driver_demand)
            for h in hubs:
                cap[h] = c
        pneumatics.trailer_line_cap = _cap(groups, AxleGroup.TRAILER, driver_demand)
        self._capped = True
        return demand

    def _update(self, now: float, driver_demand: float, hub_speed: np.ndarray) -> None:
        """Re-read the request (once per control period) and record the state."""
        self._next_update = now + self.period
        st = self.receiver.status(now)
        groups, xbr = st.axle_group_request, st.xbr_request
        self._groups, self._xbr = groups, xbr
        self._xbr_pressure = 0.0
        demand = driver_demand
        if xbr is not None:
            a = xbr.acceleration_demand
            self._xbr_pressure = self.feed_forward.pressure(-a if a is not None else 0.0,
                                                            self.feed_forward.wheel_surface_speed(hub_speed))
            demand = _combine(xbr.control_mode, driver_demand, self._xbr_pressure,
                              self.feed_forward.limits.reservoir)
        intervening = groups is not None or xbr is not None
        self.periods_intervening += intervening
        modes = tuple(_MODE_NAMES[groups.command(g).mode] if groups is not None else 'none' for g in GROUPS)
        limits = tuple(_cap(groups, g, driver_demand) if groups is not None else math.inf for g in GROUPS)
        reasons = {s.frame: s.state + (f' ({s.reason})' if s.reason and s.reason != s.state else '')
                   for s in (st.xbr, st.axle_groups)}
        self.state = ArbitrationState(now, driver_demand, self._xbr_pressure, demand, modes, limits,
                                      'intervention' if intervening else 'driver', st.dtcs(), reasons)


def make_arbitration(config: Any, vehicle: Any, receiver: InterventionReceiver | None = None,
                     period: float = 0.01) -> BrakeArbitration:
    """The arbitration of brake configuration ``config`` (a ``BrakeConfig``) on ``vehicle``."""
    ff = XbrFeedForward(config.hub_coefficients(), config.limits, vehicle.tires.rolling_radius,
                        vehicle.total_mass)
    return BrakeArbitration(ff, receiver, period)


_MODE_NAMES = {AxleGroupMode.NONE: 'none', AxleGroupMode.LIMIT: 'limit', AxleGroupMode.RELEASE: 'release'}


def _cap(groups: AxleGroupIntervention, group: AxleGroup, driver_demand: float) -> float:
    cmd = groups.command(group)
    if cmd.mode == AxleGroupMode.NONE:
        return math.inf
    return cmd.allowed_pressure(max(driver_demand, 0.0))


def _combine(mode: XbrControlMode, driver: float, xbr: float, reservoir: float) -> float:
    if mode == XbrControlMode.MAXIMUM:
        return max(driver, xbr)
    if mode == XbrControlMode.ADDITION:
        return min(driver + xbr, reservoir)
    return driver

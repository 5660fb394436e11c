"""The stability controller: the hitch estimate, the warning and the wheels in; an axle-group
intervention out, over CAN (spec ``can.md`` "Stability intervention"). No ROS.

:class:`StabilityController` is the one implementation the ``stability_controller`` node, the
in-process simulator (:mod:`jackknife_ros.mitigation.in_process`) and the studies run. Once per
sensor sample (100 Hz) :meth:`~StabilityController.step` takes :class:`ControllerInputs` and
returns the :class:`Decision`; :meth:`~StabilityController.frames` turns the decisions into the CAN
frames to send: the axle-group intervention and the XBR every ``frame_period`` (20 ms) while
intervening (the XBR with override disabled when the strategy asks no extra braking), then one pair
with everything off before falling silent (the brakes take silence after an active request for a
fault). The strategy and its physics: :mod:`jackknife_ros.mitigation.strategy`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import can
import numpy as np

from jackknife_ros.can.intervention import (
    AxleGroup,
    AxleGroupIntervention,
    AxleGroupMode,
    ExternalBrakeRequest,
    InterventionEncoder,
)
from jackknife_ros.mitigation.config import StabilityConfig
from jackknife_ros.mitigation.estimation import GROUP_ORDER, GroupSlips, SlipEstimator, SteerReference, abs_working
from jackknife_ros.mitigation.strategy import (
    COUNTERMEASURE_GROUP,
    GroupChannel,
    Instability,
    held_at_driver,
    hitch_safe,
    hitch_trend,
    parse_cause,
    xbr_request,
)
from jackknife_ros.observer.output import LOW_SPEED_REASON
from jackknife_ros.observer.sensor_frame import ABS_ACTIVE, SensorFrame
from jackknife_ros.observer.warning import WarningLevel
from jackknife_ros.vehicle.params import VehicleParams

#: Road-wheel steer below which the turn direction is not taken from the steer, rad.
_STRAIGHT_STEER = math.radians(0.2)


@dataclass(slots=True)
class ControllerInputs:
    """One sample of what the controller reads (SI; ``nan`` = not available).

    ``wheel_speed``: (10,) hub surface speeds, m/s; ``longitudinal_accel``: m/s²; ``steer``:
    road-wheel steer of axle 1, rad (left positive); ``hitch_angle`` (rad), ``hitch_rate`` (rad/s):
    the observer's estimate, ``hitch_valid`` False when the observer marks it unusable;
    ``warning``: the observer's level (None: no warning received); ``cause``: the warning's cause
    (None: not given); ``driver_demand``: the driver's brake demand, Pa; ``group_pressure``: the
    application pressure of the steer, drive and trailer groups, Pa (the brakes report it);
    ``abs_working``: per group whether its ABS reports itself fully operational (EBC1 SPN 1243;
    unknown counts as not: then a lock alone is evidence enough); ``yaw_rate``: the tractor's
    measured yaw rate, rad/s; ``trailer_abs_regulating``: the trailer ABS reports itself active
    (regulating its wheels).
    """

    t: float
    wheel_speed: np.ndarray
    longitudinal_accel: float = math.nan
    steer: float = math.nan
    hitch_angle: float = math.nan
    hitch_rate: float = math.nan
    hitch_valid: bool = False
    warning: WarningLevel | None = None
    cause: Instability | None = None
    driver_demand: float = math.nan
    group_pressure: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    abs_working: tuple[bool, bool, bool] = (False, False, False)
    yaw_rate: float = math.nan
    trailer_abs_regulating: bool = False


@dataclass(frozen=True, slots=True)
class Decision:
    """What the controller asks for after one sample: the axle-group intervention (``None``:
    none) and, with it, the XBR (``None``: no extra braking), the instability it answers, the
    evidence behind it."""

    t: float
    intervention: AxleGroupIntervention | None
    cause: Instability
    slips: GroupSlips
    hitch_safe: bool
    braking: bool
    xbr: ExternalBrakeRequest | None = None

    @property
    def active(self) -> bool:
        return self.intervention is not None


@dataclass
class InterventionLog:
    """What a run's controller did: first intervention, time active, locks per group, causes."""

    first_t: float | None = None
    last_t: float | None = None
    samples_active: int = 0
    samples: int = 0
    samples_xbr: int = 0
    causes: dict[str, int] = field(default_factory=dict)
    releases: dict[str, int] = field(default_factory=dict)

    def as_dict(self, period: float) -> dict:
        return {'intervened': self.first_t is not None, 'first_t': self.first_t, 'last_t': self.last_t,
                'active_s': self.samples_active * period, 'xbr_s': self.samples_xbr * period,
                'causes': dict(self.causes), 'releases': dict(self.releases)}


class StabilityController:
    """Axle-group stability intervention for one vehicle (see the module and strategy docstrings).

    :param vehicle: the vehicle the controller assumes (its steady-state articulation per steer).
    :param config: tuning (``config/stability.yaml``).
    """

    def __init__(self, vehicle: VehicleParams, config: StabilityConfig | None = None) -> None:
        self.vehicle = vehicle
        self.config = config or StabilityConfig()
        self.config.validate()
        self.reference = SteerReference(vehicle)
        self.slips = SlipEstimator()
        self.channels = [GroupChannel(g, self.config) for g in GROUP_ORDER]
        self.encoder = InterventionEncoder()
        #: False: the estimators run but no axle group is acted on (the node's ``enabled``
        #: parameter, an intervention before its ``t_on``).
        self.armed = True
        self.reset()

    def reset(self) -> None:
        self.slips.reset()
        for ch in self.channels:
            ch.reset()
        self._t = math.nan
        self._safe_t = 0.0
        self._cause = Instability.NONE
        self._active = False
        self._next_frame = -math.inf
        self._send_off = False
        self._trailer_abs_seen = False
        self.log = InterventionLog()
        self.last: Decision | None = None

    # ----------------------------------------------------------------------------------------------
    def step(self, inp: ControllerInputs) -> Decision:
        """One sample; returns the decision (also kept in :attr:`last`)."""
        c = self.config
        dt = inp.t - self._t if math.isfinite(self._t) and inp.t > self._t else 0.0
        self._t = inp.t
        demand = inp.driver_demand
        braking = bool(math.isfinite(demand) and demand > c.braking_pressure)
        slips = self.slips.update(inp.t, inp.wheel_speed, inp.longitudinal_accel, braking)
        speed = slips.speed
        steer = inp.steer if math.isfinite(inp.steer) else 0.0
        u = speed if math.isfinite(speed) else 0.0
        gamma_ss = self.reference.hitch_angle(steer, u)
        gamma, q = (inp.hitch_angle, inp.hitch_rate) if inp.hitch_valid else (math.nan, math.nan)
        if inp.hitch_valid:
            safe = hitch_safe(gamma, q, gamma_ss, c)
        else:
            # Without a supported hitch estimate (e.g. after every axle slid) the measured yaw rate
            # against the one the steer asks for tells whether the rig follows the driver again.
            r_ss = self.reference.yaw_rate(steer, u)
            safe = math.isfinite(inp.yaw_rate) and abs(inp.yaw_rate - r_ss) < c.safe_yaw_rate_error
        self._safe_t = self._safe_t + dt if safe else 0.0
        turn = 0.0 if abs(steer) < _STRAIGHT_STEER else math.copysign(1.0, steer)
        trend = hitch_trend(gamma, q, gamma_ss, turn, c)
        # Only the observer's warning makes an instability urgent (its false-alarm rate is what the
        # detection study tunes); its cause when it names one, else the hitch state's trend.
        # A warning frozen with an unsupported estimate is no longer evidence of a divergence.
        warned = inp.hitch_valid and inp.warning in (WarningLevel.CAUTION, WarningLevel.WARNING)
        named = inp.cause is not None and inp.cause != Instability.NONE
        cause = (inp.cause if named else trend) if warned else Instability.NONE
        back_in_safe_region = self._safe_t >= c.safe_time - 1e-9
        if not (self.armed and math.isfinite(speed) and speed >= c.min_speed):
            for ch in self.channels:
                ch.reset()
        else:
            urgent_group = COUNTERMEASURE_GROUP.get(cause)
            held_group = COUNTERMEASURE_GROUP.get(self._cause)
            drive_slip = slips.of(AxleGroup.DRIVE)
            # Front lateral force with a sliding rear spins the tractor: the steer axle is eased
            # only while the drive tandem truly rolls (strategy docstring).
            drive_rolls = not (math.isfinite(drive_slip) and drive_slip < -c.steer_ease_drive_slip)
            for ch in self.channels:
                # The cause's group returns to the driver only once the hitch state is back in the
                # safe region (hysteresis: the region is inside the divergence thresholds).
                may_free = back_in_safe_region or ch.group != held_group
                may_act = drive_rolls or ch.group != AxleGroup.STEER
                ch.step(dt, slips.of(ch.group), inp.group_pressure[ch.group], demand, braking,
                        ch.group == urgent_group, may_free, may_act, inp.abs_working[ch.group])
        if cause != Instability.NONE and any(ch.mode != AxleGroupMode.NONE and ch.group == COUNTERMEASURE_GROUP[cause]
                                             for ch in self.channels):
            self._cause = cause
        commands = [ch.command() for ch in self.channels]
        active = any(cmd.mode != AxleGroupMode.NONE for cmd in commands)
        if not any(ch.mode != AxleGroupMode.NONE for ch in self.channels):
            self._cause = Instability.NONE
        # Extra braking relies on the trailer ABS: only one seen regulating its wheels in this run
        # counts (a trailer without an ABS ECU reports no fault either).
        self._trailer_abs_seen = self._trailer_abs_seen or inp.trailer_abs_regulating
        xbr = None
        if active and self._trailer_abs_seen:
            swing = Instability.TRAILER_SWING in (cause, self._cause)
            xbr = xbr_request(braking, swing, inp.abs_working, commands[AxleGroup.TRAILER].mode,
                              slips.of(AxleGroup.TRAILER), c)
        if xbr is not None:
            commands = [held_at_driver(cmd, working) for cmd, working in zip(commands, inp.abs_working)]
        iv = AxleGroupIntervention(*commands) if active else None
        if self._active and not active:
            self._send_off = True
        self._active = active
        dec = Decision(inp.t, iv, self._cause if active else Instability.NONE, slips, safe, braking, xbr)
        self._log(dec)
        self.last = dec
        return dec

    def _log(self, dec: Decision) -> None:
        log = self.log
        log.samples += 1
        if dec.active:
            log.samples_active += 1
            log.first_t = dec.t if log.first_t is None else log.first_t
            log.last_t = dec.t
            log.samples_xbr += dec.xbr is not None
            log.causes[dec.cause.value] = log.causes.get(dec.cause.value, 0) + 1
        for ch in self.channels:
            if ch.locks:
                log.releases[AxleGroup(ch.group).name.lower()] = max(log.releases.get(AxleGroup(ch.group).name.lower(), 0),
                                                                     ch.locks)

    # ----------------------------------------------------------------------------------------------
    def frames(self, now: float) -> list[can.Message]:
        """The CAN frames due at ``now`` (s) for the latest decision: the axle-group intervention
        and the XBR every ``frame_period`` while active; once, the all-off pair after the end."""
        dec = self.last
        if dec is not None and dec.active:
            if now + 1e-9 >= self._next_frame:
                self._next_frame = now + self.config.frame_period
                return self._pair(dec.intervention, dec.xbr or ExternalBrakeRequest())
            return []
        if self._send_off:
            self._send_off = False
            self._next_frame = -math.inf
            return self._pair(AxleGroupIntervention(), ExternalBrakeRequest())
        return []

    def _pair(self, intervention: AxleGroupIntervention, xbr: ExternalBrakeRequest) -> list[can.Message]:
        return [self.encoder.encode_axle_groups(intervention), self.encoder.encode_xbr(xbr)]


def controller_inputs(frame: SensorFrame, hitch_angle: float, hitch_rate: float, mode: str, disarm_reason: str,
                      warning: WarningLevel | None, cause: str | None, group_pressure: tuple[float, float, float],
                      steering_ratio: float, config: StabilityConfig) -> ControllerInputs:
    """The controller's inputs from what both harnesses have: the observer's sensor frame (wheel
    speeds, accelerometer, hand wheel, EBC1 pedal position and ABS states), its hitch estimate and
    warning (mode and disarm reason: the estimate is used only while the observer is dynamic and
    able to warn) and the brakes' group pressures (Pa)."""
    valid = mode == 'dynamic' and (not disarm_reason or disarm_reason.startswith(LOW_SPEED_REASON))
    return ControllerInputs(t=frame.t, wheel_speed=frame.wheel_speed, longitudinal_accel=frame.longitudinal_accel,
                            steer=frame.handwheel_angle / steering_ratio, hitch_angle=hitch_angle,
                            hitch_rate=hitch_rate, hitch_valid=valid, warning=warning, cause=parse_cause(cause),
                            driver_demand=frame.brake_demand * config.full_pedal_pressure,
                            group_pressure=group_pressure, abs_working=abs_working(frame.tractor_abs, frame.trailer_abs),
                            yaw_rate=frame.yaw_rate, trailer_abs_regulating=frame.trailer_abs == ABS_ACTIVE)

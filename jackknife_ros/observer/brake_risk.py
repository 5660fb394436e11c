"""The warning's brake-risk prediction: which axle the driver's brake demand is about to lock, and
what the rig does then (no ROS import).

The hitch phase plane sees a jackknife only once the articulation moves; on the brake-in-turn runs
that was less than 0.3 s before the box exit, while the point after which releasing the brakes no
longer saves the rig came 0.2–0.9 s after the brakes were applied (issue #10). The bus says more,
earlier: the brake demand (EBC1 pedal position) and whether each ABS works (EBC1, DM1). A wheel
whose ABS has failed locks once its brake torque exceeds what its tire can carry,

    T_axle(c) > μ · F_z,axle · r_w,

where ``c`` is the chamber pressure as a fraction of the reservoir's, following the demand with the
chamber's first-order lag after the valve delay (Dunn 2003 §3.5–3.6; the torque is the source's
fit at mid speed, linear above push-out). :class:`BrakeRisk` finds, for each axle on a failed ABS,
whether and when the current demand locks it, integrates the observer's model forward with those
axles' slips going to −1 at those times, and returns the time until the hitch state leaves the
safe box and the cause: a locked drive tandem is a tractor jackknife, a locked trailer tandem a
trailer swing, a locked steer axle a plough-out.

Axles whose ABS works (or whose ABS state is not on the bus) get no predicted lock: their ABS
keeps the slip near the peak, and what slip they do build up is in the measured slips and their
trend, which the divergence prediction already uses. So the prediction adds evidence only where
the bus says the brakes will overpower the tires.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from jackknife_ros.common.config import Config, setting
from jackknife_ros.observer import kernels as core
from jackknife_ros.observer.sensor_frame import ABS_FAILED
from jackknife_ros.vehicle.load_transfer import tire_loads
from jackknife_ros.vehicle.params import VehicleParams

G = 9.80665

_isfinite = math.isfinite
_nan = math.nan
_inf = math.inf

#: Axle group of each axle (0 steer, 1 drive tandem, 2 trailer tandem) and which ABS ECU controls it.
AXLE_GROUP = (0, 1, 1, 2, 2)
CAUSES = ('plough_out', 'tractor_jackknife', 'trailer_swing')


@dataclass(frozen=True)
class BrakeRiskConfig(Config):
    """Brake-risk prediction settings (SI; ``config/observer.yaml`` section ``brake_risk``)."""

    enabled: bool = setting(True, '', 'predict wheel lock from brake demand on an axle whose ABS failed')
    demand_threshold: float = setting(0.05, '', 'pedal fraction from which the prediction runs', ge=0, le=1)
    demand_lookahead: float = setting(0.4, 's', 'the pedal is assumed to keep rising at its rate this long',
                                      ge=0)
    axle_torque_full: tuple[float, ...] = setting((19.2e3, 38.0e3, 27.0e3), 'N·m',
                                                  'brake torque per axle at full demand: steer, drive, trailer',
                                                  ge=0)
    pushout_fraction: float = setting(0.064, '', 'push-out pressure / reservoir pressure (7 / 110 psi)',
                                      ge=0, lt=1)
    valve_delay: tuple[float, ...] = setting((0.02, 0.06, 0.30), 's',
                                             'treadle valve to the modulators: steer, drive, trailer', ge=0)
    chamber_time_constant: float = setting(0.26, 's', 'chamber filling after push-out', gt=0)
    lock_ramp_min: float = setting(0.05, 's', 'the fastest a braked wheel spins down to lock', gt=0)
    axle_spin_inertia: tuple[float, ...] = setting((22.0, 44.0, 44.0), 'kg·m²',
                                                   'spin inertia per axle (both hubs): steer, drive, trailer',
                                                   ge=0)
    load_decel: float = setting(0.5, '', 'the deceleration (× μ g) the axle loads are taken at', ge=0, le=1)
    capacity_margin: float = setting(1.0, '', '× μ·F_z·r_w before a lock is predicted', gt=0)
    period: float = setting(0.05, 's', 'time between predictions', gt=0)
    horizon: float = setting(1.5, 's', 'prediction horizon', gt=0)
    max_age: float = setting(0.3, 's', 'an older brake status is not used', ge=0)


def axle_torque(chamber: float, torque_full: float, cfg: BrakeRiskConfig) -> float:
    """Brake torque of an axle (N·m) at chamber pressure ``chamber`` (fraction of the reservoir's):
    zero to push-out, then linear to ``torque_full`` at full demand."""
    p0 = cfg.pushout_fraction
    return torque_full * max(0.0, chamber - p0) / (1.0 - p0)


def lock_time(demand: float, since_apply: float, torque_full: float, capacity: float,
              cfg: BrakeRiskConfig, delay: float) -> float:
    """Time from now (s) until an axle's brake torque exceeds ``capacity`` (N·m) under a brake
    demand held at ``demand`` (fraction) applied ``since_apply`` s ago, its modulator ``delay`` s
    behind the treadle valve; ``inf`` if it never does."""
    p0 = cfg.pushout_fraction
    need = p0 + (1.0 - p0) * capacity / torque_full if torque_full > 0 else math.inf
    if not need < demand:
        return math.inf
    s = -cfg.chamber_time_constant * math.log(1.0 - need / demand)
    return max(0.0, s + delay - since_apply)


class BrakeRisk:
    """The brake-risk prediction of one observer (module docstring)."""

    def __init__(self, config: BrakeRiskConfig, params: VehicleParams) -> None:
        self.config = config
        self.params = params
        self.radius = float(params.tires.rolling_radius)
        self.reset()

    def reset(self) -> None:
        self.applied_at = math.nan
        self.time_to_limit = math.inf
        self.cause = ''
        self.locking = ()
        self._last_eval = math.nan
        self._ttl_at_eval = math.inf
        self._demand = math.nan
        self._demand_t = math.nan
        self._demand_rate = 0.0

    def update(self, t: float, demand: float, tractor_abs: float, trailer_abs: float, x: tuple, tires: Any,
               ax_f: float, ay_f: float, kappa: tuple, friction: float, consts: Any, steer: float, u: float,
               box: tuple, umin: float) -> tuple[float, str]:
        """Advance to time ``t`` with the brake status (``demand`` fraction, ABS states; nan
        unknown) and the filter's state; returns ``(time to leave the box, s, or inf; cause)``.

        Runs the model prediction at most every ``period`` s; in between the last result counts
        down. ``tires`` is the observer's
        :class:`~jackknife_ros.observer.model_kernel.TireCoefficientCache`, read only when the
        prediction runs; ``ax_f``, ``ay_f`` are the filtered accelerations (m/s²; the prediction
        holds the braking part of ``ax_f``); the axle loads that carry the brake torque are taken at
        the braked deceleration ``load_decel × μ g``; ``box`` is ``(hitch angle limit, hitch rate
        limit)``.
        """
        c = self.config
        # The pedal's rate, low-passed over 0.05 s: a driver pressing on keeps pressing. The filter
        # starts from the pedal's first move off rest: started from zero it read a third of the
        # driver's rate at the first prediction, which then saw the steer axle stay unlocked while
        # the drive and trailer axles locked, and raised a false tractor-jackknife CAUTION.
        if _isfinite(demand) and _isfinite(self._demand) and t > self._demand_t:
            dt = t - self._demand_t
            rate = (demand - self._demand) / dt
            if self._demand < 0.5 * c.demand_threshold:
                self._demand_rate = rate
            else:
                self._demand_rate += dt / (0.05 + dt) * (rate - self._demand_rate)
        elif not _isfinite(demand):
            self._demand_rate = 0.0
        self._demand, self._demand_t = demand, t
        if not (c.enabled and _isfinite(demand) and demand >= c.demand_threshold):
            if not (_isfinite(demand) and demand >= 0.5 * c.demand_threshold):
                self.applied_at = _nan
            self.time_to_limit = self._ttl_at_eval = _inf
            self.cause, self.locking, self._last_eval = '', (), _nan
            return self.time_to_limit, self.cause
        if not math.isfinite(self.applied_at):
            self.applied_at = t
        if math.isfinite(self._last_eval) and t - self._last_eval < c.period - 1e-9:
            # Between predictions the last one counts down.
            self.time_to_limit = max(0.0, self._ttl_at_eval - (t - self._last_eval)) \
                if math.isfinite(self._ttl_at_eval) else math.inf
            return self.time_to_limit, self.cause
        self._last_eval = t
        since = t - self.applied_at
        ax, ay = min(ax_f, 0.0), ay_f
        demand = min(1.0, demand + max(0.0, self._demand_rate) * c.demand_lookahead)
        failed = (tractor_abs == ABS_FAILED, trailer_abs == ABS_FAILED)
        t_lock = [math.inf] * 5
        ramp = [c.lock_ramp_min] * 5
        loads = None
        for i in range(5):
            grp = AXLE_GROUP[i]
            if not failed[0 if grp < 2 else 1]:
                continue
            if loads is None:
                loads = tire_loads(self.params, min(ax, -c.load_decel * friction * G), ay).side
            cap = c.capacity_margin * friction * float(loads[i][0] + loads[i][1]) * self.radius
            t_lock[i] = lock_time(demand, since, c.axle_torque_full[grp], cap, c, c.valve_delay[grp])
            excess = axle_torque(demand, c.axle_torque_full[grp], c) - cap
            if excess > 0.0:
                # The wheel reaches its slip peak (then locks: past it the friction falls) in the
                # time its excess brake torque takes to stop its spin.
                ramp[i] = max(c.lock_ramp_min, (u / self.radius) * c.axle_spin_inertia[grp] / excess)
        first = min(t_lock)
        if not math.isfinite(first):
            self.time_to_limit = self._ttl_at_eval = math.inf
            self.cause, self.locking = '', ()
            return self.time_to_limit, self.cause
        ratio, slip_scale = tires.friction_factors(friction)
        self.time_to_limit = core.predict_brake_risk(
            x, tires.base(ax_f, ay_f), tuple(kappa), (-1.0,) * 5, tuple(t_lock), tuple(ramp), ratio, slip_scale, consts,
            steer, u, ax, box[0], box[1], 0.05, c.horizon, umin)
        # The cause is the group that locks first; the drive tandem before the trailer before the
        # steer axle when they lock together (the order of their effect on the articulation).
        order = sorted(range(5), key=lambda i: (t_lock[i] + ramp[i], (1, 2, 0)[AXLE_GROUP[i]]))
        self.cause = CAUSES[AXLE_GROUP[order[0]]] if math.isfinite(self.time_to_limit) else ''
        self.locking = tuple(i for i in range(5) if math.isfinite(t_lock[i]))
        self._ttl_at_eval = self.time_to_limit
        return self.time_to_limit, self.cause

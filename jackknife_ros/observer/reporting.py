"""From the filter state to what the observer says: the warning's inputs (forward prediction of
the time to leave the safe box, the brake-risk prediction, the slip cause), the reasons a warning
cannot fire, and the :class:`~jackknife_ros.observer.output.ObserverOutput` (mixed into
:class:`~jackknife_ros.observer.ekf.HitchObserver`; no ROS import).
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Sequence

from jackknife_ros.observer import kernels as core
from jackknife_ros.observer.conditioning import ConditionedInputs
from jackknife_ros.observer.output import AXLES_NAN, AXLES_ZERO, ObserverOutput, ObserverStatus
from jackknife_ros.observer.sensor_frame import ABS_ACTIVE, ABS_READY
from jackknife_ros.observer.warning import WarningLevel

_nan = math.nan
_inf = math.inf
_sqrt = math.sqrt
_OK = WarningLevel.OK
_NOT_INITIALISED = int(ObserverStatus.NOT_INITIALISED)
_INTERNAL_ERROR = int(ObserverStatus.INTERNAL_ERROR)
_WARNING_DISARMED = int(ObserverStatus.WARNING_DISARMED)
_LOW_OBSERVABILITY = int(ObserverStatus.LOW_OBSERVABILITY)
_ESTIMATE_UNSUPPORTED = int(ObserverStatus.ESTIMATE_UNSUPPORTED)
_FAULT_BITS = int(ObserverStatus.YAW_RATE_FAULT | ObserverStatus.LATERAL_ACCEL_FAULT | ObserverStatus.HANDWHEEL_FAULT
                  | ObserverStatus.WHEEL_SPEED_FAULT | ObserverStatus.LONGITUDINAL_ACCEL_INVALID
                  | ObserverStatus.YAW_RATE_OUT_OF_RANGE | ObserverStatus.LATERAL_ACCEL_OUT_OF_RANGE)


def _abs_held_trend(krate: tuple, tractor_abs: float, trailer_abs: float) -> tuple:
    """The axle slip rates (1/s) the prediction may extrapolate: none on an axle whose ABS the bus
    reports working (ready or active). A working ABS dumps the chamber at its dump slip, so a slip
    falling fast there is the start of a cycle, not the way to lock; extrapolated to −1 it predicted
    a locked trailer tandem on ABS-on runs that stayed in the box. Axles 1–3 belong to the tractor's
    ECU, 4–5 to the trailer's; with the state unknown (nan) or failed the trend stays."""
    tractor_ok = tractor_abs == ABS_READY or tractor_abs == ABS_ACTIVE
    trailer_ok = trailer_abs == ABS_READY or trailer_abs == ABS_ACTIVE
    if not (tractor_ok or trailer_ok):
        return krate
    k0, k1, k2, k3, k4 = krate
    if tractor_ok:
        k0 = k1 = k2 = 0.0
    if trailer_ok:
        k3 = k4 = 0.0
    return (k0, k1, k2, k3, k4)


class ObserverReporting:
    """The warning and output side of :class:`~jackknife_ros.observer.ekf.HitchObserver` (which
    owns the estimate, the tire cache, the warning and the estimators these methods read)."""

    def _slip_cause(self) -> str:
        """The instability the measured slips point at while the trajectory diverges: the tandem
        whose filtered slip is lower (by 0.05) than the other's and below −0.1 — drive: tractor
        jackknife, trailer: trailer swing; the steer axle alone: plough-out; '' otherwise."""
        k = self._kappa_f
        drive, trailer, steer = min(k[1], k[2]), min(k[3], k[4]), k[0]
        if drive < -0.1 and drive < trailer - 0.05:
            return 'tractor_jackknife'
        if trailer < -0.1 and trailer < drive - 0.05:
            return 'trailer_swing'
        if steer < -0.1 and steer < min(drive, trailer) - 0.05:
            return 'plough_out'
        return ''

    def _predict_time_to_limit(self, horizon: float, delta: float, u: float, ax: float, ax_f: float,
                               ay_f: float, kappa: Sequence[float], mu: float,
                               kappa_rate: Sequence[float] | None = None) -> float:
        """Integrate the model forward from the estimate with steer ``delta`` held, speed ``u``
        following ``ax`` (m/s²) and the tires at the loads of the filtered accelerations ``ax_f``,
        ``ay_f`` with slips ``kappa``; time (s) to leave the box, ``inf`` if not within ``horizon``.

        With ``kappa_rate`` (1/s) the slips falling faster than ``slip_trend_min_rate`` are
        extrapolated along their trend, ``κ(τ) = max(κ + κ̇·τ, −1)`` for the first
        ``slip_trend_horizon`` s, and the tires re-derated every prediction step, so that a wheel on
        its way to lock is predicted locked before it is.
        """
        c = self.config
        wc = c.warning
        use = kappa_rate is not None
        return core.predict_time_to_limit(
            self.x, self.tires.base(ax_f, ay_f), tuple(kappa), *self.tires.friction_factors(mu), self._consts,
            delta, u, ax,
            wc.hitch_angle_limit, wc.hitch_rate_limit, c.prediction_step, horizon, c.kinematic_speed_enter,
            wc.min_outward_rate, use, tuple(kappa_rate) if use else AXLES_ZERO, c.slip_trend_horizon,
            c.slip_trend_min_rate, c.prediction_inflection_fraction)

    def _warning_predictor(self, horizon: float) -> float:
        """The warning's time-to-limit prediction for the step being output (see
        :meth:`_predict_time_to_limit`): current steer, speed, braking deceleration, loads and
        filtered slips, with the slip trend when a slip is falling faster than its threshold."""
        inp, u, kf, mu = self._predictor_args
        c = self.config
        kr = _abs_held_trend(tuple(self._slip_trend[5:].tolist()), inp.tractor_abs, inp.trailer_abs)
        trend = kr if (c.slip_trend_horizon > 0.0 and min(kr) < -c.slip_trend_min_rate) else None
        return self._predict_time_to_limit(horizon, inp.steer, u, min(inp.ax_filtered, 0.0), inp.ax_filtered,
                                           inp.ay_filtered, kf, mu, trend)

    def _make_output(self, t: float, status: int, nis: float, dof: int, forces: tuple, u: float,
                     steer: float, hitch_accel: float, diag: str,
                     inp: ConditionedInputs | None = None) -> ObserverOutput:
        wc = self.config.warning
        if self.initialised and not (status & _NOT_INITIALISED):
            v, r, q, g = x = self.x
            P = self.P
            p33, p22 = P[9], P[7]
            gstd, qstd = _sqrt(0.0 if 0.0 > p33 else p33), _sqrt(0.0 if 0.0 > p22 else p22)   # max(p, 0.0)
            # Low observability (every axle locked) or an unsupported model: the estimate rests on a
            # held articulation, not on evidence; the warning freezes rather than alarm (or clear).
            valid = (gstd <= wc.valid_std_fraction * wc.hitch_angle_limit
                     and not status & (_INTERNAL_ERROR | _LOW_OBSERVABILITY | _ESTIMATE_UNSUPPORTED))
            predictor = None
            risk, cause = _inf, ''
            if inp is not None and not self.kinematic:
                if wc.prediction == 'model':
                    # Called by the warning only while the trajectory diverges.
                    self._predictor_args = (inp, u, self._kappa_f, self.friction)
                    predictor = self._warning_predictor
                if valid:
                    risk, cause = self.brake_risk.update(
                        t, inp.brake_demand, inp.tractor_abs, inp.trailer_abs, x, self.tires, inp.ax_filtered,
                        inp.ay_filtered, self._kappa_f, self.friction, self._consts, inp.steer, u, self._box,
                        self.config.kinematic_speed_enter)
            warning = self.warning
            level = warning.update(t, g, q, hitch_accel, u, valid, predictor, risk, cause)
            ttl = warning.time_to_limit
            cause = warning.cause or (self._slip_cause() if level != _OK else '')
            if not warning.armed:
                disarm = self._low_speed_disarm
            elif not valid:
                if status & _LOW_OBSERVABILITY:
                    disarm = 'every axle locked: articulation barely observable, held'
                elif status & _ESTIMATE_UNSUPPORTED:
                    disarm = f'{self._unsupported_reason_text}: articulation held'
                elif status & _INTERNAL_ERROR:
                    disarm = 'internal error'
                else:
                    disarm = (f'hitch-angle estimate too uncertain (σ {math.degrees(gstd):.1f}° > '
                              f'{math.degrees(wc.valid_std_fraction * wc.hitch_angle_limit):.1f}°)')
            else:
                disarm = ''
        else:
            v = r = q = g = gstd = qstd = _nan
            level = self.warning.level
            ttl = _inf
            disarm = 'no estimate yet (no usable forward speed)'
            cause = ''
        if disarm:
            status |= _WARNING_DISARMED
        faults = self.inputs.monitor.faults() if status & _FAULT_BITS else ()
        friction_std, mass, mass_std = self._estimates
        out = ObserverOutput(t, g, q, gstd, qstd, v, r, hitch_accel, u, steer, forces, nis, dof, int(status),
                             self.mode, level, ttl, diag, disarm, cause, self.friction, friction_std,
                             mass - self._tractor_mass, mass_std, faults)
        self._last_output = out
        return out

    def _repeat_output(self, t: float, status: int, diag: str) -> ObserverOutput:
        last = self._last_output
        if last is None:
            return ObserverOutput(t=t, hitch_angle=_nan, hitch_rate=_nan, hitch_angle_std=_nan,
                                  hitch_rate_std=_nan, lateral_velocity=_nan, yaw_rate_est=_nan,
                                  hitch_accel=_nan, speed=_nan, steer=_nan, tire_forces=AXLES_NAN, nis=_nan,
                                  nis_dof=0, status=int(status | ObserverStatus.NOT_INITIALISED),
                                  mode='uninitialised', warning=self.warning.level, time_to_limit=_inf,
                                  diagnostic=diag)
        return replace(last, t=t, status=int(status | (last.status & ObserverStatus.NOT_INITIALISED)),
                       nis=_nan, nis_dof=0, diagnostic=diag)
